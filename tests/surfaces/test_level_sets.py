import numpy as np
import pytest

from graspmoduli.errors import EmptyLevelSetError, InvalidArgumentError
from graspmoduli.surfaces import extract_level_set

from ..conftest import AnalyticSphere


def test_sphere_level_set_volume_and_orientation():
    s = AnalyticSphere(center=(0.1, -0.2, 0.3), radius=0.05)
    ls = extract_level_set(s, resolution=65)
    m = ls.mesh
    assert m.is_watertight
    assert m.volume == pytest.approx(4 / 3 * np.pi * 0.05**3, rel=0.01)  # positive: outward faces
    r = np.linalg.norm(m.vertices - [0.1, -0.2, 0.3], axis=1)
    assert np.abs(r - 0.05).max() < 0.05 * 0.02
    radial = (m.triangles_center - [0.1, -0.2, 0.3])
    assert (np.einsum("ij,ij->i", m.face_normals, radial) > 0).all()


def test_narrow_band_equals_dense():
    s = AnalyticSphere(radius=0.04)
    dense = extract_level_set(s, resolution=49, narrow_band=False)
    band = extract_level_set(s, resolution=49, narrow_band=True)
    assert band.n_evaluated < 0.6 * dense.n_evaluated
    assert np.allclose(np.sort(dense.mesh.vertices, axis=0), np.sort(band.mesh.vertices, axis=0), atol=1e-12)


def test_narrow_band_equals_dense_on_a_gp(box_obs):
    from graspmoduli.surfaces import GPImplicitSurface

    gp = GPImplicitSurface(box_obs)
    dense = extract_level_set(gp, resolution=33, narrow_band=False)
    band = extract_level_set(gp, resolution=33)
    assert dense.mesh.vertices.shape == band.mesh.vertices.shape
    assert np.allclose(dense.mesh.vertices, band.mesh.vertices, atol=1e-9)


def test_empty_level_set_raises():
    s = AnalyticSphere(radius=0.05)
    with pytest.raises(EmptyLevelSetError, match="does not cross"):
        extract_level_set(s, value_fn=lambda x: s.value(x) + 10.0, resolution=17)


def test_bad_arguments():
    s = AnalyticSphere()
    with pytest.raises(InvalidArgumentError):
        extract_level_set(s, resolution=4)
    with pytest.raises(InvalidArgumentError):
        extract_level_set(s, bounds=np.array([[0, 0, 0], [0, 1, 1.0]]))
