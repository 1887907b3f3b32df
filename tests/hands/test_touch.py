import numpy as np
import pytest

from graspmoduli.errors import InvalidPointsError
from graspmoduli.hands.touch import SDHTouch, palm_frame_along
from graspmoduli.objects import make_object
from graspmoduli.sensing import TouchSensor, observe


@pytest.fixture(scope="module")
def sphere():
    return make_object("sphere", radius=0.04)


def test_palm_frame_along_is_a_rotation():
    T = palm_frame_along(np.zeros(3), np.array([1.0, 2.0, -0.5]))
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    assert np.allclose(R[:, 2], np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5]))


def test_sdh_touch_on_a_sphere(sphere):
    sensor = SDHTouch()
    assert isinstance(sensor, TouchSensor)
    c = sphere.centroid
    o = c + np.array([[0.4, 0, 0], [0, 0.4, 0], [0, 0, 0.4]])
    res = sensor.touch(sphere.mesh, o, c - o)
    assert res.hit.all()
    p, n = res.contacts
    assert len(p) == 9  # every finger's pad meets the sphere on every approach
    r = np.linalg.norm(p - c, axis=1)
    assert np.abs(r - 0.04).max() < 1e-3  # on the (faceted) surface
    radial = (p - c) / r[:, None]
    assert (np.einsum("ij,ij->i", n, radial) > 0.98).all()  # outward normals
    for touch in res.touches:
        assert sorted(ct.finger for ct in touch) == ["F1", "F2", "F3"]
        for ct in touch:
            assert ct.pad.startswith(ct.finger) and len(ct.texels) > 0
    assert res.q.shape == (3, 7) and (res.q[:, [1, 3, 5]] > -0.5).all()  # fingers closed from the preshape


def test_sdh_touch_misses_and_is_deterministic(sphere):
    res = SDHTouch().touch(sphere.mesh, np.array([[0.5, 0.5, 0.5]]), np.array([[1.0, 0, 0]]))
    assert not res.hit[0] and len(res.contacts[0]) == 0
    a = SDHTouch().touch(sphere.mesh, np.array([[0.3, 0.1, 0.04]]), np.array([[-1.0, -0.3, 0.0]]))
    b = SDHTouch().touch(sphere.mesh, np.array([[0.3, 0.1, 0.04]]), np.array([[-1.0, -0.3, 0.0]]))
    assert np.array_equal(a.contacts[0], b.contacts[0])
    with pytest.raises(InvalidPointsError):
        SDHTouch(fingers=("F4",))


def test_sdh_touch_plugs_into_observe():
    obj = make_object("cylinder")
    obs = observe(obj.mesh, n_visual=50, touches=2, sensor=SDHTouch(), seed=0)
    assert obs.n_haptic >= 2
    import trimesh

    _, dist, _ = trimesh.proximity.closest_point(obj.mesh, obs.haptic.numpy())
    assert dist.max() < 1e-6  # contacts are surface points (closest points of the mesh)
