"""A user's mesh is placed in the scene explicitly, and its units and size are checked when it is loaded."""

import json
import warnings

import numpy as np
import pytest
import trimesh

from graspmoduli._resources import data_path
from graspmoduli.cli import main
from graspmoduli.errors import MeshError, MeshUnitsError
from graspmoduli.objects import load_mesh, make_object, resolve_object
from graspmoduli.planning.criteria import GraspabilityWarning, check_graspable

SCANS = ["banana", "cracker_box", "foam_brick", "gelatin_box", "master_chef_can", "mustard_bottle",
         "potted_meat_can", "power_drill", "scissors", "tomato_soup_can"]


def _scan(name: str):
    return data_path(f"models/meshes/ycb/{name}.obj")


@pytest.mark.parametrize("name", SCANS)
def test_every_scan_rests_on_the_table_centred_on_the_z_axis(name):
    raw = trimesh.load(_scan(name), force="mesh")
    obj = load_mesh(_scan(name))
    lo, hi = obj.mesh.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-9)  # its lowest point on the table
    assert (lo[:2] + hi[:2]) == pytest.approx([0.0, 0.0], abs=1e-9)
    assert obj.extent == pytest.approx(raw.extents, rel=1e-9)  # moved, not turned or scaled
    T = np.asarray(obj.placement["T_world_file"])
    assert np.allclose(T[:3, :3], np.eye(3)) and obj.placement["pose"] == "table"
    assert obj.table_height == 0.0
    # the record maps the file's vertices onto the placed ones
    placed = trimesh.transformations.transform_points(raw.vertices, T)
    assert placed.min(axis=0) == pytest.approx(lo, abs=1e-9)


def test_the_scans_arrive_cutting_through_the_table():
    """Why placement matters: as scanned, most of these meshes reach below z = 0."""
    below = [n for n in SCANS if trimesh.load(_scan(n), force="mesh").bounds[0, 2] < -0.001]
    assert len(below) >= 7
    with pytest.raises(MeshError, match="below the table plane"):
        load_mesh(_scan("master_chef_can"), pose="as-is")
    free = load_mesh(_scan("master_chef_can"), pose="as-is", table=False)  # no table: the file's frame is kept
    assert free.table_height is None and free.mesh.bounds[0, 2] < -0.05


def test_stable_pose_rests_on_a_face():
    obj = load_mesh(_scan("mustard_bottle"), pose="stable")
    assert obj.mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-9) and obj.placement["pose"] == "stable"
    R = np.asarray(obj.placement["T_world_file"])[:3, :3]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) == pytest.approx(1.0)
    # at rest: the centre of mass is above the support polygon (the hull's points on the table)
    hull = obj.mesh.convex_hull
    base = hull.vertices[hull.vertices[:, 2] < 1e-4][:, :2]
    com = obj.mesh.center_mass[:2]
    assert base.min(axis=0)[0] <= com[0] <= base.max(axis=0)[0] and base.min(axis=0)[1] <= com[1] <= base.max(axis=0)[1]


def test_builtins_have_a_table_and_no_table_removes_it():
    assert make_object("box").table_height == 0.0
    assert resolve_object("box", table=False).table_height is None
    assert make_object("box").placement_json()["pose"].startswith("built-in")


@pytest.mark.parametrize("scale, fix", [(1000.0, "--scale 0.001"), (0.01, "--scale 100")])
def test_unit_errors_are_named_with_the_scale_that_fixes_them(scale, fix, tmp_path):
    mesh = trimesh.load(_scan("tomato_soup_can"), force="mesh")
    mesh.apply_scale(scale)
    path = tmp_path / "can.stl"
    mesh.export(path)
    with pytest.raises(MeshUnitsError, match=fix.replace(".", r"\.")):
        load_mesh(path)
    fixed = load_mesh(path, scale=float(fix.split()[-1]))
    assert fixed.extent.max() == pytest.approx(0.102, abs=0.002)


def test_a_mesh_in_centimetres_is_warned_about_with_its_scale(tmp_path):
    mesh = trimesh.load(_scan("tomato_soup_can"), force="mesh")
    mesh.apply_scale(100.0)  # 10 m: not impossible, but not graspable
    mesh.export(tmp_path / "can_cm.stl")
    with pytest.warns(GraspabilityWarning, match=r"centimetres, pass --scale 0\.01"):
        check_graspable(load_mesh(tmp_path / "can_cm.stl"))


def test_a_unit_error_is_one_line_before_any_work(tmp_path, capsys):
    mesh = trimesh.load(_scan("tomato_soup_can"), force="mesh")
    mesh.apply_scale(1000.0)  # millimetres
    mesh.export(tmp_path / "can_mm.stl")
    code = main(["plan", "--mesh", str(tmp_path / "can_mm.stl"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--scale 0.001" in err[0] and err[0].startswith("graspmoduli: error:")
    assert not (tmp_path / "out").exists()


def test_an_object_the_hand_cannot_span_is_warned_about_before_planning(tmp_path, capsys, monkeypatch):
    from graspmoduli.pipeline import grasping

    big = trimesh.creation.box(extents=(0.5, 0.5, 0.4))
    big.export(tmp_path / "big.stl")
    with pytest.warns(GraspabilityWarning, match="range the hand can grasp"):
        check_graspable(load_mesh(tmp_path / "big.stl"))
    calls = []

    def reconstruct(*a, **k):  # the first piece of work: the warning must be out before it
        calls.append(capsys.readouterr().err)
        raise MeshError("stop here")

    monkeypatch.setattr(grasping, "reconstruct", reconstruct)
    code = main(["plan", "--mesh", str(tmp_path / "big.stl"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and calls and "graspmoduli: warning:" in calls[0] and "range the hand can grasp" in calls[0]
    assert "graspmoduli: error: stop here" in err  # the job failed; the warning had reached the user anyway


def test_the_placement_is_recorded_in_metrics(tmp_path, capsys):
    code = main(["reconstruct", "--mesh", str(_scan("tomato_soup_can")), "--touches", "0", "--resolution", "24",
                 "--out", str(tmp_path / "r")])
    assert code == 0, capsys.readouterr().err
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert m["placement"]["pose"] == "table" and m["placement"]["table_height"] == 0.0
    assert m["placement"]["bounds_m"][0][2] == pytest.approx(0.0, abs=1e-6)


def test_warnings_are_lines_not_tracebacks(tmp_path, capsys):
    open_box = trimesh.creation.box(extents=(0.06, 0.06, 0.1))
    open_box.update_faces(np.arange(len(open_box.faces)) > 1)  # one side open: not watertight
    open_box.export(tmp_path / "open.ply")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        code = main(["reconstruct", "--mesh", str(tmp_path / "open.ply"), "--touches", "0", "--resolution", "24",
                     "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 0 and err and all(line.startswith("graspmoduli: warning:") for line in err)
    assert any("not watertight" in line for line in err)
