import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.grasps import (
    Grasp,
    certified_radius,
    default_tangents,
    l1_quality,
    linearisation_error_bound,
    lipschitz_bound,
    quality_bounds,
    transport_tangents,
)

from .test_quality import OCTA, TETRA, sphere_grasp


def _fc_grasp(seed):
    g = np.random.default_rng(seed)
    while True:
        n = g.normal(size=(4, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        c = n * g.uniform(0.04, 0.06, size=(4, 1))
        n_t = torch.from_numpy(n)
        gr = Grasp(torch.from_numpy(c), n_t, torch.zeros(3, dtype=torch.float64), tangents=default_tangents(n_t))
        if float(l1_quality(gr)) > 0.02:
            return gr


def _perturb(gr, seed, dmax, amax):
    g = np.random.default_rng(seed + 77)
    dc = g.normal(size=(4, 3))
    dc *= g.uniform(0, dmax, size=(4, 1)) / np.linalg.norm(dc, axis=1, keepdims=True)
    n2 = gr.normals.numpy() + g.normal(size=(4, 3)) * g.uniform(0, amax, size=(4, 1))
    n2 /= np.linalg.norm(n2, axis=1, keepdims=True)
    n2 = torch.from_numpy(n2)
    return Grasp(gr.contacts + torch.from_numpy(dc), n2, gr.center_of_mass,
                 tangents=transport_tangents(gr.normals, n2, gr.tangents), torque_radius=gr.rho())


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 100_000), st.sampled_from([0.002, 0.01, 0.03]), st.sampled_from([0.0, 0.05, 0.3]))
def test_lipschitz_bound_is_never_violated(seed, dmax, amax):
    g = _fc_grasp(seed)
    g2 = _perturb(g, seed, dmax, amax)
    dq = abs(float(l1_quality(g2)) - float(l1_quality(g)))
    assert dq <= float(lipschitz_bound(g, g2)) + 1e-12


def test_certified_radius_keeps_force_closure():
    for seed in range(5):
        g = _fc_grasp(seed)
        r = float(certified_radius(g))
        assert r > 0
        for k in range(10):
            g2 = _perturb(g, seed * 10 + k, 0.999 * r, 0.0)  # normals fixed, contacts within r
            assert float(l1_quality(g2)) > 0
    # a curved surface certifies a smaller radius
    g = _fc_grasp(0)
    assert float(certified_radius(g, curvature=20.0)) < float(certified_radius(g))
    assert float(certified_radius(sphere_grasp([[1, 0, 0], [-1, 0, 0]]))) == 0.0


@pytest.mark.parametrize("pts,continuous", [(TETRA, 0.5 / math.sqrt(2)), (OCTA, 0.5 * math.sqrt(2 / 3))])
@pytest.mark.parametrize("l", [4, 8, 16])
def test_inscribed_and_circumscribed_sandwich_the_true_quality(pts, continuous, l):
    lo, hi = quality_bounds(sphere_grasp(pts), mu=0.5, n_edges=l)
    assert float(lo) <= continuous + 1e-9 <= float(hi) + 2e-9
    assert float(hi - lo) <= linearisation_error_bound(0.5, l) + 1e-12


def test_invalid_arguments():
    g = _fc_grasp(1)
    with pytest.raises(InvalidArgumentError):
        lipschitz_bound(g, sphere_grasp(TETRA[:3]))
    with pytest.raises(InvalidArgumentError):
        certified_radius(g, curvature=-1)
    with pytest.raises(InvalidArgumentError):
        linearisation_error_bound(0.5, 2)
