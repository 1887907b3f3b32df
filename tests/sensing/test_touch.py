import numpy as np
import pytest
import torch

from graspmoduli.errors import DegenerateInputError, InvalidPointsError
from graspmoduli.objects import make_object
from graspmoduli.sensing import Observation, ProbeTouch, TouchSensor, observe, random_approach_rays


def test_probe_on_a_sphere_returns_radial_normals():
    obj = make_object("sphere", radius=0.05)
    c = obj.centroid
    o, d = random_approach_rays(c, 0.3, 20, seed=0)
    res = ProbeTouch().touch(obj.mesh, o, d)
    assert isinstance(ProbeTouch(), TouchSensor)
    assert res.hit.all()
    r = np.linalg.norm(res.points - c, axis=1)
    assert np.allclose(r, 0.05, atol=3e-4)
    radial = (res.points - c) / r[:, None]
    assert (np.einsum("ij,ij->i", res.normals, radial) > 0.99).all()  # outward
    assert np.allclose(np.linalg.norm(res.normals, axis=1), 1.0)


def test_miss_and_bad_rays():
    obj = make_object("sphere", radius=0.05)
    res = ProbeTouch().touch(obj.mesh, np.array([[1.0, 0, 0]]), np.array([[1.0, 0, 0]]))  # pointing away
    assert not res.hit[0] and np.isnan(res.points[0]).all()
    with pytest.raises(DegenerateInputError):
        ProbeTouch().touch(obj.mesh, np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(InvalidPointsError):
        ProbeTouch().touch(obj.mesh, np.zeros((2, 3)), np.ones((3, 3)))
    far = ProbeTouch(max_travel=0.01).touch(obj.mesh, np.array([[0.5, 0, 0.05]]), np.array([[-1.0, 0, 0]]))
    assert not far.hit[0]


def test_observe_keeps_visual_and_haptic_apart():
    obj = make_object("box")
    obs = observe(obj.mesh, n_visual=80, touches=4, seed=2)
    assert obs.n_visual == 80 and obs.n_haptic == 4
    assert obs.points.shape == (84, 3) and obs.visual.dtype == torch.float64
    again = observe(obj.mesh, n_visual=80, touches=4, seed=2)
    assert torch.equal(obs.points, again.points)


def test_observation_validation():
    with pytest.raises(InvalidPointsError, match="unit"):
        Observation.from_arrays(np.zeros((3, 3)), haptic=np.zeros((1, 3)), haptic_normals=np.ones((1, 3)))
    with pytest.raises(InvalidPointsError, match="shape"):
        Observation.from_arrays(np.zeros((3, 3)), haptic=np.zeros((2, 3)), haptic_normals=np.eye(3))
    with pytest.raises(InvalidPointsError, match="finite"):
        Observation.from_arrays([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]])
    with pytest.raises(InvalidPointsError, match=r"\(N, 3\)"):
        Observation.from_arrays(np.zeros((4, 2)))


def test_reach_a_point_on_the_surface():
    obj = make_object("sphere", radius=0.05)
    c = obj.centroid
    dirs = np.array([[1.0, 0, 0], [0, 1.0, 0], [0.6, 0, 0.8]])
    targets = c + 0.05 * dirs
    res = ProbeTouch().reach(obj.mesh, targets, -dirs, standoff=0.2)
    assert res.hit.all()
    assert np.abs(res.points - targets).max() < 1e-3  # the faceted sphere is within 1 mm
    with pytest.raises(InvalidPointsError):
        ProbeTouch().reach(obj.mesh, targets, -dirs[:2])
