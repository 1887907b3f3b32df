"""The compiled nearest-facet hull (graspmoduli.grasps._hull) against qhull: naive vs fast."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from graspmoduli.grasps import Grasp, contact_wrenches
from graspmoduli.grasps._hull import DEGENERATE, FAILED, OK, OUTSIDE, nearest_facets
from graspmoduli.grasps.quality import _qhull_facet, quality_from_wrenches


def random_wrenches(seed, b, m, torsion=None, n_edges=8, com_spread=0.0):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(b, m, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    z = rng.normal(scale=com_spread, size=(b, 3))
    g = Grasp(torch.from_numpy(n.copy()), torch.from_numpy(n), torch.from_numpy(z))
    return contact_wrenches(g, mu=0.5, n_edges=n_edges, torsion=torsion).numpy()


def _check_against_qhull(W, status, q, simplex, normal):
    """Assert the compiled answer equals qhull's for every set; returns how many were force closed."""
    for i in range(len(W)):
        ref_q, ref_s, _ = _qhull_facet(W[i])
        assert status[i] != FAILED
        if status[i] == OK:
            assert q[i] == pytest.approx(ref_q, abs=1e-12)
            # the returned facet is a supporting plane at distance q through its six vertices
            assert np.linalg.norm(normal[i]) == pytest.approx(1.0, abs=1e-12)
            assert np.abs(W[i][simplex[i]] @ normal[i] - q[i]).max() < 1e-12
            assert (W[i] @ normal[i]).max() <= q[i] + 1e-12
        else:
            assert ref_s is None and ref_q == 0.0
    return int((status == OK).sum())


@pytest.mark.parametrize("m,torsion", [(3, None), (4, None), (5, None), (4, 0.2), (6, None)])
def test_random_grasps_equal_qhull(m, torsion):
    W = random_wrenches(m, 150, m, torsion=torsion, com_spread=0.2)
    status, q, simplex, normal = nearest_facets(W, threads=1)
    assert (status == OK).any() and (status == OUTSIDE).any()
    _check_against_qhull(W, status, q, simplex, normal)


def test_points_in_general_position_equal_qhull():
    rng = np.random.default_rng(0)
    W = rng.normal(size=(100, 40, 6)) + rng.normal(scale=0.5, size=(100, 1, 6))
    status, q, simplex, normal = nearest_facets(W, threads=1)
    assert _check_against_qhull(W, status, q, simplex, normal) > 10  # some of them contain the origin


def test_symmetric_grasps_tie_and_pick_a_well_conditioned_facet():
    for pts in ([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]],
                [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]):
        p = torch.tensor(pts, dtype=torch.float64)
        n = p / p.norm(dim=1, keepdim=True)
        W = contact_wrenches(Grasp(n, n, torch.zeros(3, dtype=torch.float64))).numpy()[None]
        status, q, simplex, _ = nearest_facets(W, threads=1)
        ref_q = _qhull_facet(W[0])[0]
        assert status[0] == OK and q[0] == pytest.approx(ref_q, abs=1e-12)
        V = W[0][simplex[0]]
        aug = np.c_[V - V.mean(0), np.ones(6)]
        assert np.linalg.svd(aug, compute_uv=False)[-1] > 1e-3  # not one of the nearly flat triangles


def test_degenerate_and_outside_sets():
    # two antipodal hard contacts: the wrenches span five dimensions
    n = torch.tensor([[1.0, 0, 0], [-1.0, 0, 0]], dtype=torch.float64)
    W = contact_wrenches(Grasp(n, n, torch.zeros(3, dtype=torch.float64))).numpy()
    rng = np.random.default_rng(1)
    sets = [W, np.zeros((10, 6)), rng.normal(size=(5, 6)), rng.normal(size=(20, 6)) + 10.0,
            np.repeat(rng.normal(size=(1, 6)), 12, axis=0)]
    out = [nearest_facets(w[None], threads=1) for w in sets]
    assert [int(o[0][0]) for o in out] == [DEGENERATE, DEGENERATE, DEGENERATE, OUTSIDE, OUTSIDE]
    assert all(o[1][0] == 0.0 for o in out)


def test_too_many_points_fall_back_to_qhull():
    W = np.random.default_rng(2).normal(size=(1, 70, 6))
    status, *_ = nearest_facets(W, threads=1)
    assert status[0] == FAILED
    W = random_wrenches(3, 6, 8)  # 8 contacts x 8 edges = 64 wrenches: the qhull path
    assert (nearest_facets(W, threads=1)[0] == FAILED).all()
    got = quality_from_wrenches(torch.from_numpy(W)).numpy()
    np.testing.assert_allclose(got, [_qhull_facet(w)[0] for w in W], atol=1e-12)


def test_threads_and_batching_equal_one_at_a_time():
    W = random_wrenches(7, 80, 4)
    a = nearest_facets(W, threads=1)
    b = nearest_facets(W, threads=2)
    looped = [nearest_facets(w[None], threads=1) for w in W]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    for i, one in enumerate(looped):
        for x, y in zip(a, one):
            np.testing.assert_array_equal(x[i], y[0])


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 5), st.sampled_from([3, 4, 6, 8]))
def test_property_equals_qhull(seed, m, n_edges):
    W = random_wrenches(seed, 4, m, n_edges=n_edges, com_spread=0.3)
    assert 0 <= _check_against_qhull(W, *nearest_facets(W, threads=1)) <= 4
