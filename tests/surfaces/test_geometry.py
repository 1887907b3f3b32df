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
