import numpy as np
import pytest
import torch

from graspmoduli.errors import InvalidArgumentError, OutOfModelCubeError
from graspmoduli.objects import ModelFrame


def test_roundtrip_and_matrix(rng):
    pts = torch.from_numpy(rng.normal(size=(50, 3)) * 0.05 + [0.3, -0.1, 0.2])
    f = ModelFrame.fit(pts)
    xm = f.to_model(pts)
    assert torch.allclose(f.to_world(xm), pts, atol=1e-14)
    T = f.T_model_world
    hom = np.c_[pts.numpy(), np.ones(len(pts))] @ T.T
    assert np.allclose(hom[:, :3], xm.numpy(), atol=1e-12)


def test_fit_places_data_inside_fill_sphere(rng):
    pts = torch.from_numpy(rng.uniform(-1, 1, size=(200, 3)) * [0.1, 0.02, 0.3])
    f = ModelFrame.fit(pts, side=3.0, fill=2 / 3)
    r = torch.linalg.norm(f.to_model(pts), dim=1)
    assert float(r.max()) == pytest.approx(1.0, rel=1e-12)  # fill * L / 2
    f.check_inside(pts)  # no raise


def test_outside_cube_raises():
    f = ModelFrame(center=(0, 0, 0), scale=10.0, side=3.0)  # cube half-side 0.15 m
    with pytest.raises(OutOfModelCubeError, match="outside the model cube"):
        f.check_inside(torch.tensor([[0.0, 0.0, 0.2]], dtype=torch.float64))


def test_invalid_frames():
    with pytest.raises(InvalidArgumentError):
        ModelFrame(center=(0, 0), scale=1.0)
    with pytest.raises(InvalidArgumentError):
        ModelFrame(center=(0, 0, 0), scale=-1.0)
    with pytest.raises(InvalidArgumentError):
        ModelFrame.fit(torch.zeros(5, 3, dtype=torch.float64))
