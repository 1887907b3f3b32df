import numpy as np
import pytest
import trimesh

from graspmoduli.errors import MeshError, MeshQualityWarning
from graspmoduli.objects import load_mesh, make_object, resolve_object


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply", ".glb"])
def test_roundtrip_formats(tmp_path, suffix):
    ref = make_object("cylinder").mesh
    path = tmp_path / f"cyl{suffix}"
    ref.export(path)
    obj = load_mesh(path)
    assert obj.mesh.is_watertight
    assert obj.mesh.volume == pytest.approx(ref.volume, rel=1e-5)
    assert obj.source == str(path) and obj.name == "cyl"


def test_scale_converts_units(tmp_path):
    m = trimesh.creation.box(extents=(100.0, 50.0, 20.0))  # millimetres
    m.export(tmp_path / "mm.stl")
    obj = resolve_object(str(tmp_path / "mm.stl"), scale=0.001)
    assert np.allclose(obj.extent, [0.1, 0.05, 0.02])


def test_not_watertight_warns(tmp_path):
    m = trimesh.creation.box()
    m.update_faces(np.arange(len(m.faces)) != 0)  # punch a hole
    m.export(tmp_path / "open.ply")
    with pytest.warns(MeshQualityWarning, match="not watertight"):
        obj = load_mesh(tmp_path / "open.ply")
    assert not obj.mesh.is_watertight


def test_degenerate_faces_removed_with_warning(tmp_path):
    m = trimesh.creation.box()
    v = np.vstack([m.vertices, [[0, 0, 0], [1, 1, 1]]])
    f = np.vstack([m.faces, [[0, 0, 1], [8, 8, 9]]])  # two zero-area faces
    trimesh.Trimesh(v, f, process=False).export(tmp_path / "deg.obj")
    with pytest.warns(MeshQualityWarning, match="degenerate"):
        obj = load_mesh(tmp_path / "deg.obj")
    assert len(obj.mesh.faces) == 12 and obj.mesh.is_watertight


def test_nan_vertices_raise(tmp_path):
    (tmp_path / "nan.obj").write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    with pytest.raises(MeshError, match="NaN"):
        load_mesh(tmp_path / "nan.obj")


def test_empty_and_missing_files_raise(tmp_path):
    (tmp_path / "empty.obj").write_text("")
    with pytest.raises(MeshError):
        load_mesh(tmp_path / "empty.obj")
    with pytest.raises(MeshError, match="not found"):
        load_mesh(tmp_path / "missing.stl")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(MeshError, match="unsupported"):
        load_mesh(tmp_path / "notes.txt")
