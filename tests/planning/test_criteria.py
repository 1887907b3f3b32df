import numpy as np
import pytest
import torch
import trimesh

from graspmoduli.hands import load_sdh
from graspmoduli.objects import ObjectModel, make_object
from graspmoduli.planning.criteria import GraspabilityWarning, check_graspable, succeeded, true_mesh_score


def test_graspability_warning_for_objects_in_wrong_units():
    big = trimesh.creation.box(extents=(70.0, 50.0, 160.0))  # a box in millimetres read as metres
    with pytest.warns(GraspabilityWarning, match="units"):
        check_graspable(ObjectModel("mm_box", big))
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
    assert s.residual_m < 1e-9 and s.penetration_m == 0.0 and s.watertight
    assert s.success == bool(succeeded(s.quality, s.residual_m, s.penetration_m))
    assert set(s.to_json()) == {"residual_m", "penetration_m", "quality", "success", "watertight"}
    assert np.isfinite(s.quality)
