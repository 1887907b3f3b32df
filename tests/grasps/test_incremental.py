import numpy as np
import pytest
import torch

from graspmoduli.errors import InvalidPointsError
from graspmoduli.grasps import Grasp, IncrementalQuality, contact_wrenches, default_tangents, l1_quality

from .test_quality import OCTA, TETRA, sphere_grasp


def _ascent(quality_fn, steps=60, lr=0.002, seed=3):
    g = np.random.default_rng(seed)
    n = g.normal(size=(4, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    nt = torch.from_numpy(n)
    z = torch.zeros(3, dtype=torch.float64)
    T = default_tangents(nt)
    c = torch.tensor(n, requires_grad=True)
    opt = torch.optim.SGD([c], lr=lr)
    qs, grads = [], []
    for _ in range(steps):
        opt.zero_grad()
        q = quality_fn(Grasp(c, nt, z, tangents=T, torque_radius=1.0))
        (-q).backward()
        qs.append(float(q.detach()))
        grads.append(c.grad.clone())
        opt.step()
    return np.array(qs), torch.stack(grads)


def test_incremental_equals_scratch_along_an_ascent():
    inc = IncrementalQuality()
    q_inc, g_inc = _ascent(inc)
    q_ref, g_ref = _ascent(lambda g: l1_quality(g))
    assert np.abs(q_inc - q_ref).max() < 1e-12
    assert torch.allclose(g_inc, g_ref, atol=1e-9)
    assert q_inc[-1] > q_inc[0]  # the ascent climbs
    assert inc.hits > inc.misses > 0  # the certificate works most steps, qhull runs on facet switches


def test_incremental_reacts_to_big_changes():
    inc = IncrementalQuality(signed=True)
    t = sphere_grasp(TETRA)
    assert float(inc(t)) == pytest.approx(float(l1_quality(t)), abs=1e-12)
    # a different grasp: two contacts on one side, not force closed -> the cache must not be trusted
    n = torch.tensor([[1.0, 0, 0], [0.8, 0.6, 0], [0.6, 0.8, 0], [0.8, 0, 0.6]], dtype=torch.float64)
    bad = Grasp(n.clone(), n, torch.zeros(3, dtype=torch.float64))
    assert float(inc(bad)) == pytest.approx(float(l1_quality(bad, signed=True)), abs=1e-9)
    assert float(inc(bad)) < 0
    with pytest.raises(InvalidPointsError):
        inc(Grasp(t.contacts[None], t.normals[None], t.center_of_mass[None]))
    W = contact_wrenches(t)
    for bad in (W[:, :5], W[None], torch.full_like(W, float("nan"))):
        with pytest.raises(InvalidPointsError):
            inc.quality_of_wrenches(bad)


def test_incremental_with_soft_contacts_and_larger_steps():
    # bigger steps move the reference often (the bound-only set grows past a quarter of the complex)
    inc = IncrementalQuality(torsion=0.05)
    q_inc, g_inc = _ascent(inc, steps=40, lr=0.01)
    q_ref, g_ref = _ascent(lambda g: l1_quality(g, torsion=0.05), steps=40, lr=0.01)
    assert np.abs(q_inc - q_ref).max() < 1e-12
    assert torch.allclose(g_inc, g_ref, atol=1e-9)
    assert inc.hits > 0


@pytest.mark.parametrize("pts", ["TETRA", "OCTA"])
def test_incremental_on_a_qhull_cache_with_flat_simplices(monkeypatch, pts):
    # when the compiled hull fails its certificate the cache is qhull's; scipy's default options
    # triangulate merged facets into simplices of which some are flat (four edges of one cone in one
    # 2-flat): those stay flat by structure and the certificate must still give the scratch answer
    from scipy.spatial import ConvexHull

    from graspmoduli.grasps import _hull as fast
    from graspmoduli.grasps import incremental

    monkeypatch.setattr(fast, "hull_facets", lambda W, **kw: (fast.FAILED, 0.0, None, None, None))
    monkeypatch.setattr(incremental, "qhull_of", lambda W: ConvexHull(W))
    g = sphere_grasp({"TETRA": TETRA, "OCTA": OCTA}[pts])
    inc = IncrementalQuality()
    rng = np.random.default_rng(0)
    for k in range(6):
        moved = Grasp(g.contacts + 1e-4 * k * torch.from_numpy(rng.normal(size=(len(g.contacts), 3))), g.normals,
                      g.center_of_mass)
        assert float(inc(moved)) == pytest.approx(float(l1_quality(moved)), abs=1e-12)
        if k == 0:
            assert inc._S.shape[0] < len(ConvexHull(contact_wrenches(moved).numpy()).simplices)  # flats set apart
            if pts == "TETRA":
                assert inc._flat.shape[0] == 0  # ... all of them flat by structure (OCTA has others, checked)
    # OCTA's other flats (its antipodal cones) do not stay flat when contacts move: a full hull then
    assert inc.hits + inc.misses == 6 and inc.hits >= (5 if pts == "TETRA" else 1)
