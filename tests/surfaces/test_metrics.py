import pytest
import trimesh

from graspmoduli.errors import DegenerateInputError
from graspmoduli.surfaces import chamfer_distance, fscore, shape_metrics


def test_identical_meshes():
    m = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    s = shape_metrics(m, m, n_samples=20000)
    assert s.chamfer < 1e-3  # only the sampling resolution
    assert s.fscore[0.005] == pytest.approx(1.0)


def test_concentric_spheres_closed_form():
    a = trimesh.creation.icosphere(subdivisions=5, radius=0.05)
    b = trimesh.creation.icosphere(subdivisions=5, radius=0.06)
    # every point of either sphere is 1 cm from the other
    assert chamfer_distance(a, b, n_samples=20000) == pytest.approx(0.01, rel=0.05)
    assert fscore(a, b, threshold=0.005) == 0.0
    assert fscore(a, b, threshold=0.015) == pytest.approx(1.0)


def test_empty_mesh_raises():
    empty = trimesh.Trimesh()
    with pytest.raises(DegenerateInputError):
        chamfer_distance(empty, trimesh.creation.box())
