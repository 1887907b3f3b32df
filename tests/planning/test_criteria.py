import numpy as np
import pytest
import torch
import trimesh

from graspmoduli.hands import load_sdh
from graspmoduli.objects import ObjectModel, make_object
from graspmoduli.planning.criteria import GraspabilityWarning, check_graspable, succeeded, true_mesh_score


def test_graspability_warning_for_objects_in_wrong_units():
    big = trimesh.creation.box(extents=(70.0, 50.0, 160.0))  # a box in millimetres read as metres
    with pytest.warns(GraspabilityWarning, match=r"in millimetres, pass --scale 0\.001"):
        check_graspable(ObjectModel("mm_box", big, source="mm_box.stl"))
    check_graspable(make_object("box"))  # a built-in object is in range: no warning


def test_success_rule_elementwise():
    ok = succeeded([0.1, 0.0, 0.1, 0.1], [0.001, 0.001, 0.003, 0.001], [0.0, 0.0, 0.0, 0.0021])
    assert ok.tolist() == [True, False, False, False]


def test_true_mesh_score_of_contacts_on_a_sphere():
    """Contacts exactly on the mesh: residual 0; a hand 1 m away penetrates nothing."""
    hand = load_sdh()
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    c = mesh.vertices[[0, 5, 9]]
    far = torch.eye(4, dtype=torch.float64)[None]
    far[0, :3, 3] = 1.0
    s = true_mesh_score(hand, mesh, far, torch.zeros(1, 7, dtype=torch.float64), c)
    assert s.residual_m < 1e-9 and s.penetration_m == 0.0 and s.watertight and s.penetration_measured_on == "mesh"
    assert s.success == bool(succeeded(s.quality, s.residual_m, s.penetration_m))
    assert set(s.to_json()) == {"residual_m", "penetration_m", "quality", "success", "watertight",
                                "penetration_measured_on"}
    assert np.isfinite(s.quality)


def _far_hand():
    T = torch.eye(4, dtype=torch.float64)[None]
    T[0, :3, 3] = 1.0
    return T, torch.zeros(1, 7, dtype=torch.float64)


def _without_top(mesh):
    """The mesh without its faces on the plane z = max z (a cylinder: the lid)."""
    top = np.isclose(mesh.triangles[:, :, 2], mesh.bounds[1, 2]).all(axis=1)
    out = trimesh.Trimesh(mesh.vertices, mesh.faces[~top], process=False)
    out.remove_unreferenced_vertices()
    return out


def test_winding_number_closed_form():
    """1 inside and 0 outside a closed surface; at the centre of a can without its lid, 1 - Ω/4π with Ω the
    lid disc's solid angle, 2π (1 - d / sqrt(d² + R²)) at distance d."""
    from graspmoduli.planning.criteria import _winding_number

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    w = _winding_number(np.array([[0.0, 0.0, 0.0], [0.01, -0.02, 0.01], [0.1, 0.0, 0.0]]), sphere.triangles)
    assert np.allclose(w, [1.0, 1.0, 0.0], atol=1e-9)
    R, h = 0.04, 0.1
    can = _without_top(trimesh.creation.cylinder(radius=R, height=h, sections=256))
    d = h / 2
    expected = 1.0 - 2 * np.pi * (1 - d / np.hypot(d, R)) / (4 * np.pi)
    assert abs(_winding_number(np.zeros((1, 3)), can.triangles)[0] - expected) < 1e-3  # 0.891
    flipped = _winding_number(np.zeros((1, 3)), can.triangles[:, ::-1])  # inward faces: the sign flips
    assert abs(flipped[0] + expected) < 1e-3


def test_a_small_hole_is_repaired_and_measured_the_same():
    hand = load_sdh()
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    holed = trimesh.Trimesh(sphere.vertices, sphere.faces[1:], process=False)
    assert not holed.is_watertight
    T, q = _far_hand()
    c = sphere.vertices[[0, 5, 9]]
    a, b = true_mesh_score(hand, sphere, T, q, c), true_mesh_score(hand, holed, T, q, c)
    assert a.penetration_measured_on == "mesh" and b.penetration_measured_on == "repaired mesh"
    assert b.penetration_m == a.penetration_m == 0.0 and not b.watertight
    assert abs(a.quality - b.quality) < 1e-6


def test_a_flat_mesh_has_no_inside_penetration_not_measured_and_no_success():
    """A square sheet encloses nothing: the penetration is None (not 0), and the grasp cannot succeed."""
    hand = load_sdh()
    sheet = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], [[0, 1, 2], [0, 2, 3]])
    T, q = _far_hand()
    s = true_mesh_score(hand, sheet, T, q, np.array([[0.05, 0.05, 0.0]]))
    assert s.penetration_m is None and s.penetration_measured_on is None and not s.success
    assert s.to_json()["penetration_m"] is None
