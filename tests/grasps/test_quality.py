import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from graspmoduli.errors import InvalidArgumentError, InvalidPointsError
from graspmoduli.grasps import Grasp, contact_wrenches, default_tangents, l1_quality, quality_from_wrenches

EQUATOR = [[math.cos(a), math.sin(a), 0.0] for a in (0.0, 2 * math.pi / 3, 4 * math.pi / 3)]
TETRA = [[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]
OCTA = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]


def sphere_grasp(pts, radius=1.0, center=(0.0, 0.0, 0.0)):
    p = torch.tensor(pts, dtype=torch.float64)
    n = p / p.norm(dim=1, keepdim=True)
    c = torch.tensor(center, dtype=torch.float64)
    return Grasp(c + radius * n, n, c.clone())


# the reference file's table (shared/reference/grasp-quality.md §4): Q_4, Q_8, Q_16
REFERENCE = [
    (EQUATOR, 0.3, (0.15306, 0.16221, 0.16449)),
    (EQUATOR, 0.5, (0.25790, 0.27593, 0.28491)),
    (EQUATOR, 1.0, (0.48845, 0.55469, 0.56782)),
    (TETRA, 0.3, (0.18593, 0.20700, 0.21071)),
    (TETRA, 0.5, (0.31501, 0.34303, 0.35143)),
    (TETRA, 1.0, (0.63001, 0.68919, 0.70323)),
    (OCTA, 0.3, (0.3 / math.sqrt(3), 0.3 * math.sqrt(2 / 3), 0.3 * math.sqrt(2 / 3))),
    (OCTA, 0.5, (0.5 / math.sqrt(3), 0.5 * math.sqrt(2 / 3), 0.5 * math.sqrt(2 / 3))),
    (OCTA, 1.0, (1.0 / math.sqrt(3), math.sqrt(2 / 3), math.sqrt(2 / 3))),
]


@pytest.mark.parametrize("pts,mu,expected", REFERENCE)
def test_reference_values(pts, mu, expected):
    g = sphere_grasp(pts)
    got = [float(l1_quality(g, mu=mu, n_edges=l)) for l in (4, 8, 16)]
    assert got == pytest.approx(list(expected), abs=6e-6)


def _independent_q(contacts, normals, com, mu, l):
    """Q from hand-built wrenches (numpy only): the reference file's convention."""
    W = []
    rho = max(np.linalg.norm(c - com) for c in contacts)
    for c, n in zip(contacts, normals):
        a = np.array([1.0, 0, 0]) if abs(n[2]) > 0.9 else np.array([0, 0, 1.0])
        t1 = a - a.dot(n) * n
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n, t1)
        for j in range(l):
            th = 2 * np.pi * j / l
            f = -n + mu * (np.cos(th) * t1 + np.sin(th) * t2)
            W.append(np.r_[f, np.cross(c - com, f) / rho])
    d = -ConvexHull(np.array(W)).equations[:, -1]
    return max(float(d.min()), 0.0)


def test_matches_an_independent_computation(rng):
    for _ in range(10):
        n = rng.normal(size=(4, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        c = n * rng.uniform(0.03, 0.06, size=(4, 1))
        com = rng.normal(scale=0.005, size=3)
        g = Grasp(torch.from_numpy(c), torch.from_numpy(n), torch.from_numpy(com))
        assert float(l1_quality(g, mu=0.5, n_edges=8)) == pytest.approx(_independent_q(c, n, com, 0.5, 8), abs=1e-12)


def test_degenerate_cases_give_zero_without_exception():
    # two antipodal hard contacts: rank-deficient wrench set
    g = sphere_grasp([[1, 0, 0], [-1, 0, 0]])
    assert float(l1_quality(g)) == 0.0
    # soft fingers resist the torsion and close the grasp
    assert float(l1_quality(g, torsion=0.2)) > 0.0
    # frictionless contacts on a sphere exert no torque
    assert float(l1_quality(sphere_grasp(OCTA), mu=0.0)) == 0.0
    # one contact
    assert float(l1_quality(sphere_grasp([[1, 0, 0]]))) == 0.0


def test_scale_invariance_and_batching():
    big = sphere_grasp(TETRA)
    small = sphere_grasp(TETRA, radius=0.05, center=(0.3, -0.2, 0.1))
    assert float(l1_quality(small)) == pytest.approx(float(l1_quality(big)), abs=1e-12)
    batch = Grasp(torch.stack([big.contacts, small.contacts]), torch.stack([big.normals, small.normals]),
                  torch.stack([big.center_of_mass, small.center_of_mass]))
    q = l1_quality(batch)
    assert q.shape == (2,)
    assert torch.allclose(q, torch.stack([l1_quality(big), l1_quality(small)]), atol=1e-14)


def test_nesting_and_continuous_bound():
    for pts, cont in ((TETRA, 0.5 / math.sqrt(2)), (OCTA, 0.5 * math.sqrt(2 / 3))):
        qs = [float(l1_quality(sphere_grasp(pts), mu=0.5, n_edges=l)) for l in (4, 8, 16, 32)]
        assert all(b >= a - 1e-12 for a, b in zip(qs, qs[1:]))
        assert qs[-1] <= cont + 1e-9


def _random_grasp(seed, m=4):
    g = np.random.default_rng(seed)
    n = g.normal(size=(m, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    c = n * g.uniform(0.8, 1.2, size=(m, 1))
    com = g.normal(scale=0.05, size=3)
    return Grasp(torch.from_numpy(c), torch.from_numpy(n), torch.from_numpy(com))


def _random_rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return torch.from_numpy(q)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(0, 10_000))
def test_rigid_motion_and_permutation_invariance(seed, rot_seed):
    g0 = _random_grasp(seed)
    g = Grasp(g0.contacts, g0.normals, g0.center_of_mass, tangents=default_tangents(g0.normals))
    q = float(l1_quality(g))
    R = _random_rotation(rot_seed)
    moved = g.transformed(R, torch.tensor([0.3, -1.0, 2.0], dtype=torch.float64))
    assert float(l1_quality(moved)) == pytest.approx(q, abs=1e-9)
    perm = torch.randperm(4, generator=torch.Generator().manual_seed(seed))
    permuted = Grasp(g.contacts[perm], g.normals[perm], g.center_of_mass, g.tangents[perm])
    assert float(l1_quality(permuted)) == pytest.approx(q, abs=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_doubling_edges_never_decreases_quality(seed):
    g = _random_grasp(seed)
    qs = [float(l1_quality(g, n_edges=l)) for l in (4, 8, 16)]
    assert qs[0] <= qs[1] + 1e-12 and qs[1] <= qs[2] + 1e-12


def _grad_fn(normals_raw, com):
    def f(contacts):
        n = normals_raw / normals_raw.norm(dim=-1, keepdim=True)
        return l1_quality(Grasp(contacts, n, com, tangents=default_tangents(n).detach(), torque_radius=1.0))
    return f


def test_gradcheck_away_from_facet_switches():
    checked = 0
    for seed in range(40):
        g = _random_grasp(seed)
        if float(l1_quality(g)) <= 1e-3:
            continue
        f = _grad_fn(g.normals, g.center_of_mass)
        c = g.contacts.clone().requires_grad_(True)
        assert torch.autograd.gradcheck(f, (c,), eps=1e-7, atol=1e-6, rtol=1e-4)
        checked += 1
        if checked == 3:
            break
    assert checked == 3


def test_signed_quality_gives_a_slope_outside_force_closure():
    # two fingers on the same side: not force closed
    n = torch.tensor([[1.0, 0, 0], [0.8, 0.6, 0]], dtype=torch.float64)
    g = Grasp(n.clone(), n, torch.zeros(3, dtype=torch.float64))
    assert float(l1_quality(g)) == 0.0
    s = l1_quality(g, signed=True)
    assert float(s) < 0
    c = g.contacts.clone().requires_grad_(True)
    out = l1_quality(Grasp(c, g.normals, g.center_of_mass), signed=True)
    out.backward()
    assert float(c.grad.abs().sum()) > 0
    # signed equals Q for a force-closed grasp
    t = sphere_grasp(TETRA)
    assert float(l1_quality(t, signed=True)) == pytest.approx(float(l1_quality(t)), abs=1e-12)


def test_wrench_shapes():
    g = sphere_grasp(TETRA)
    assert contact_wrenches(g, n_edges=8).shape == (32, 6)
    assert contact_wrenches(g, n_edges=8, torsion=0.01).shape == (40, 6)


def test_invalid_grasps_and_arguments():
    z = torch.zeros(3, dtype=torch.float64)
    with pytest.raises(InvalidPointsError, match="unit"):
        Grasp(torch.zeros(2, 3), torch.ones(2, 3), z)
    with pytest.raises(InvalidPointsError, match="finite"):
        Grasp(torch.tensor([[0.0, 0, float("nan")]]), torch.tensor([[1.0, 0, 0]]), z)
    with pytest.raises(InvalidPointsError, match="m >= 1"):
        Grasp(torch.zeros(0, 3), torch.zeros(0, 3), z)
    with pytest.raises(InvalidPointsError, match="shape"):
        Grasp(torch.zeros(2, 3), torch.tensor([[1.0, 0, 0]]), z)
    with pytest.raises(InvalidPointsError, match="orthogonal"):
        Grasp(torch.zeros(1, 3), torch.tensor([[1.0, 0, 0]]), z, tangents=torch.tensor([[1.0, 0, 0]]))
    with pytest.raises(InvalidArgumentError):
        l1_quality(sphere_grasp(TETRA), mu=-1)
    with pytest.raises(InvalidArgumentError):
        l1_quality(sphere_grasp(TETRA), n_edges=0)
    W = contact_wrenches(sphere_grasp(TETRA))
    for bad, needle in ((W[:, :5], "shape"), (W[:0], "K >= 1"), (W.numpy(), "tensor"),
                        (torch.where(W > 0.5, float("nan"), W), "finite")):
        with pytest.raises(InvalidPointsError, match=needle):
            quality_from_wrenches(bad)


def test_prefilter_gives_the_same_answers():
    gs = [_random_grasp(s, m=3) for s in range(30)]
    batch = Grasp(torch.stack([g.contacts for g in gs]), torch.stack([g.normals for g in gs]),
                  torch.stack([g.center_of_mass for g in gs]))
    a = l1_quality(batch, prefilter=True)
    b = l1_quality(batch, prefilter=False)
    assert torch.allclose(a, b, atol=1e-12)
    assert 0 < int((a > 0).sum()) < 30  # both branches exercised
