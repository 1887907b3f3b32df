import json
import subprocess
import sys

import numpy as np
import pytest
import torch

import graspmoduli as gm
from graspmoduli.errors import InvalidArgumentError
from graspmoduli.pipeline import GraspObjectMismatchWarning


def _hand_grasp(T, q, contacts, hand="sdh"):
    sdh = gm.load_hand("sdh")
    c = torch.tensor(np.array([x.point for x in contacts]))[None]
    n = torch.tensor(np.array([x.normal for x in contacts]))[None]
    return gm.HandGrasp(hand, sdh.actuated, torch.from_numpy(np.asarray(T))[None], torch.from_numpy(np.asarray(q))[None],
                        c, n, torch.tensor([0.1]), object="small_box", made_by="test")


def test_validate_a_closed_grasp_passes_and_one_side_fails(small_box, three_finger_grasp, one_side_grasp, tmp_path):
    good = _hand_grasp(*three_finger_grasp[:2], three_finger_grasp[3])
    report = gm.validate(good, small_box, shake=False)
    assert report.passed and report.results[0].success and not report.warnings
    d = report.to_json()
    assert d["passed"] and d["n_success"] == 1 and d["hand"] == "sdh" and d["object"] == small_box.name
    assert [x["direction"] for x in d["directions"]] == ["+x", "-x", "+y", "-y", "+z", "-z"]
    assert max(x["displacement_m"] for x in d["directions"]) < 0.05
    files = report.save(tmp_path / "v", frames=False)
    assert json.loads((tmp_path / "v" / "metrics.json").read_text())["passed"] and files["displacement"]
    bad = _hand_grasp(*one_side_grasp[:2], one_side_grasp[3])
    assert not gm.validate(bad, small_box, shake=False).passed


def test_validate_warns_for_another_objects_grasp(small_box, three_finger_grasp):
    g = _hand_grasp(*three_finger_grasp[:2], three_finger_grasp[3])
    moved = gm.HandGrasp(g.hand, g.joint_names, g.T_world_palm, g.q, g.contacts + 0.1, g.normals, g.quality)
    with pytest.warns(GraspObjectMismatchWarning, match="mm from"):
        report = gm.validate(moved, small_box, shake=False)
    assert report.warnings and "mm from" in report.warnings[0]


def test_validate_refuses_a_hand_without_a_mujoco_model(small_box, three_finger_grasp):
    g = _hand_grasp(*three_finger_grasp[:2], three_finger_grasp[3], hand="allegro")
    with pytest.raises(InvalidArgumentError, match="no MuJoCo model for hand 'allegro'"):
        gm.validate(g, small_box)


def test_the_top_level_exports_resolve_and_import_lazily():
    for name in gm.__all__:
        assert getattr(gm, name) is not None
    out = subprocess.run([sys.executable, "-c", "import sys, graspmoduli; print('torch' in sys.modules)"],
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"  # the command line's --help and errors stay fast
