import pytest
import torch

from graspmoduli.objects import ModelFrame
from graspmoduli.surfaces import EllipsoidSurface, ShapePath, SphereSurface
from graspmoduli.surfaces.geometry import path_grid_values, project_to_surface, volume_centroid
from graspmoduli.surfaces.level_sets import grid_points

FRAME = ModelFrame(center=(0.0, 0.0, 0.0), scale=1.5 / 0.09)


def test_projection_and_volume_centroid():
    s = SphereSurface(center=(0.01, 0.0, 0.02), radius=0.04, frame=FRAME)
    x = torch.tensor([[0.2, 0.1, 0.0], [0.0, 0.0, 0.03]], dtype=torch.float64)
    p, res = project_to_surface(s.value_and_gradient, x)
    assert torch.allclose(torch.linalg.norm(p - s.c, dim=-1), torch.full((2,), 0.04, dtype=torch.float64), atol=1e-12)
    assert float(res.max()) < 1e-12
    z, rho = volume_centroid(s.value_and_gradient, FRAME.bounds_world(), 40)
    assert torch.allclose(z, s.c, atol=1e-3) and rho == pytest.approx(0.04 + float(torch.linalg.norm(z - s.c)), abs=2e-5)


def test_path_grid_values_are_mixed_from_cached_end_grids(monkeypatch):
    a, b = SphereSurface(radius=0.05, frame=FRAME), EllipsoidSurface(axes=(0.05, 0.05, 0.08), frame=FRAME)
    p = ShapePath(a, b)
    bounds = FRAME.bounds_world()
    gv = path_grid_values(p, bounds, 12)
    pts = grid_points(bounds, 12).reshape(-1, 3)
    assert torch.allclose(gv(0.3), p.value(pts, 0.3), atol=1e-12)  # linear path: the mix is γ(t) itself
    calls = []
    monkeypatch.setattr(type(a), "value", lambda self, x: calls.append(1) or torch.zeros(x.shape[:-1]))
    again = path_grid_values(p, bounds, 12)  # the transfer after the settle: nothing evaluated again
    assert not calls and torch.equal(again(0.6), gv(0.6))
    path_grid_values(p, bounds, 10)  # another resolution is evaluated
    assert calls


def _sphere_gp(n: int = 60):
    from graspmoduli.surfaces import GPImplicitSurface

    g = torch.Generator().manual_seed(0)
    d = torch.randn(n, 3, generator=g, dtype=torch.float64)
    pts = 0.04 * d / torch.linalg.norm(d, dim=-1, keepdim=True) + torch.tensor([0.0, 0.0, 0.05], dtype=torch.float64)
    frame = ModelFrame.fit(pts)
    return GPImplicitSurface(pts, frame=frame), pts


def test_a_gp_surfaces_grid_is_evaluated_once_for_every_path_that_shares_it(monkeypatch):
    """A verify round's new estimate is the next round's start: its centre-of-mass grid is evaluated once, and again
    only when the surface changes (an added observation gives it a new α)."""
    import copy

    from graspmoduli.surfaces import GPImplicitSurface
    from graspmoduli.surfaces.geometry import surface_grid_values

    a, pts = _sphere_gp()
    b = copy.deepcopy(a)
    b.add_observations(pts[:4] * 1.05)
    c = copy.deepcopy(b)
    c.add_observations(pts[4:8] * 0.95)
    bounds = a.frame.bounds_world()
    grid = grid_points(bounds, 10).reshape(-1, 3)
    expect = {id(s): s.value(grid) for s in (a, b, c)}
    calls = []
    real = GPImplicitSurface.value
    monkeypatch.setattr(GPImplicitSurface, "value", lambda self, x: calls.append(id(self)) or real(self, x))
    first = path_grid_values(ShapePath(a, b), bounds, 10)
    assert calls == [id(a), id(b)]
    second = path_grid_values(ShapePath(b, c), bounds, 10)  # another path that starts where the first ended
    assert calls == [id(a), id(b), id(c)]
    torch.testing.assert_close(first(0.25), 0.75 * expect[id(a)] + 0.25 * expect[id(b)], rtol=0, atol=0)
    torch.testing.assert_close(second(1.0), expect[id(c)], rtol=0, atol=0)
    assert torch.equal(surface_grid_values(b, bounds, 10), expect[id(b)]) and len(calls) == 3
    d = copy.deepcopy(c)  # a copy is another surface: its own grid
    d.add_observations(pts[8:10] * 1.1)
    assert torch.equal(surface_grid_values(d, bounds, 10), real(d, grid)) and calls[-1] == id(d)
    c.add_observations(pts[10:12] * 1.1)  # a surface changed in place is evaluated afresh
    n = len(calls)
    assert torch.equal(surface_grid_values(c, bounds, 10), real(c, grid)) and len(calls) == n + 1
    surface_grid_values(a, bounds, 12)  # another grid is another entry
    assert calls[-1] == id(a)
    for change in (lambda s: setattr(s, "prior_mean", s.prior_mean + 0.25),  # everything the mean depends on
                   lambda s: s.alpha.mul_(1.01),
                   lambda s: s.kernel.R.mul_(1.01)):
        with torch.no_grad():
            change(c)
        n = len(calls)
        assert torch.equal(surface_grid_values(c, bounds, 10), real(c, grid)) and len(calls) == n + 1
        assert torch.equal(surface_grid_values(c, bounds, 10), real(c, grid)) and len(calls) == n + 1  # kept again
