import numpy as np
import pytest
import trimesh

from graspmoduli.errors import DegenerateInputError, InvalidArgumentError
from graspmoduli.objects import make_object
from graspmoduli.sensing import CameraIntrinsics, DepthCamera, kinect_depth_sigma, look_at


def test_look_at_is_a_proper_rotation_facing_the_target():
    T = look_at((1.0, 0.5, 0.3), (0.0, 0.0, 0.0))
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
    fwd = -np.array([1.0, 0.5, 0.3]) / np.linalg.norm([1.0, 0.5, 0.3])
    assert np.allclose(R[:, 2], fwd)
    with pytest.raises(DegenerateInputError):
        look_at((0, 0, 1), (0, 0, 0))  # parallel to up


def test_intrinsics_rescale_keeps_field_of_view():
    k = CameraIntrinsics()
    s = k.at_resolution(320, 240)
    assert s.fx == pytest.approx(262.5) and s.width == 320
    # the image corner ray direction is unchanged
    assert (0 - s.cx - 0.5) / s.fx == pytest.approx((0 - k.cx - 0.5) / k.fx)


def test_only_the_visible_side_is_seen():
    obj = make_object("sphere", radius=0.05)
    c = obj.centroid
    cam = DepthCamera.orbit(c, distance=0.6, azimuth_deg=0, elevation_deg=0, noise=False)
    scan = cam.capture(obj.mesh, n_points=None)
    to_cam = scan.camera_position - c
    to_cam /= np.linalg.norm(to_cam)
    assert ((scan.points - c) @ to_cam > -1e-6).all()  # only the hemisphere facing the camera
    # noiseless points lie on the surface
    assert np.abs(np.linalg.norm(scan.points - c, axis=1) - 0.05).max() < 2e-4


def test_depth_noise_matches_the_kinect_model():
    plane = trimesh.creation.box(extents=(1.0, 1.0, 0.01))
    plane.apply_translation((0, 0, -0.005))
    cam = DepthCamera(T_world_camera=look_at((0, 0, 1.0), (0, 0, 0), up=(0, 1, 0)))
    scan = cam.capture(plane, n_points=None, seed=0)
    d = scan.depth[scan.depth > 0]
    assert d.std() == pytest.approx(float(kinect_depth_sigma(1.0)), rel=0.1)
    assert d.mean() == pytest.approx(1.0, abs=1e-3)


def test_subsampling_and_determinism():
    mesh = make_object("box").mesh
    cam = DepthCamera.orbit(mesh.bounds.mean(0))
    a = cam.capture(mesh, n_points=100, seed=5)
    b = cam.capture(mesh, n_points=100, seed=5)
    c = cam.capture(mesh, n_points=100, seed=6)
    assert a.points.shape == (100, 3) and a.n_valid > 100
    assert np.array_equal(a.points, b.points) and not np.array_equal(a.points, c.points)


def test_object_out_of_view_raises():
    mesh = make_object("box").mesh
    cam = DepthCamera(T_world_camera=look_at((0, 0, 1.0), (0, 0, 2.0), up=(0, 1, 0)))  # looking away
    with pytest.raises(DegenerateInputError):
        cam.capture(mesh)
    with pytest.raises(InvalidArgumentError):
        DepthCamera(T_world_camera=np.eye(3))
    with pytest.raises(InvalidArgumentError):
        DepthCamera.orbit(mesh.bounds.mean(0)).capture(mesh, n_points=0)
