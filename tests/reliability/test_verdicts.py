"""Verdicts that mean what they say: one primary ``success`` (physics on the true mesh, else the true mesh's
geometry, else the estimate), reported beside the others, and the exit status that follows it."""

import json
from types import SimpleNamespace

import pytest
import torch

import graspmoduli as gm
from graspmoduli.cli import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, main
from graspmoduli.hands import HandGrasp, load_hand
from graspmoduli.objects import make_object
from graspmoduli.pipeline.outputs import run_folder
from graspmoduli.pipeline.results import VERDICT_SOURCES, GraspVerdicts, _save_grasp
from graspmoduli.planning.criteria import TrueMeshScore
from graspmoduli.sim import Protocol, ValidationResult

GOOD_TRUE = TrueMeshScore(0.001, 0.0, 0.05, True, True)
BAD_TRUE = TrueMeshScore(0.043, 0.0, 0.0, False, True)


def _physics(success: bool) -> ValidationResult:
    d = [{"direction": k, "displacement_m": 0.01 if success else 0.2, "rotation_deg": 1.0, "passed": success,
          "hold_displacement_m": 0.0, "hold_rotation_deg": 0.0, "held": success} for k in "xyzXYZ"]
    return ValidationResult(success=success, rejected=None, initial_penetration_m=0.0, directions=d,
                            held_after_squeeze=True,
                            hold_success=success, protocol=Protocol().describe())


@pytest.mark.parametrize("est, true, phys, want, on", [
    (True, BAD_TRUE, _physics(False), False, VERDICT_SOURCES[0]),  # box -> spray bottle: estimate only
    (True, BAD_TRUE, _physics(True), True, VERDICT_SOURCES[0]),  # holds although the geometry is off
    (False, GOOD_TRUE, _physics(False), False, VERDICT_SOURCES[0]),
    (True, BAD_TRUE, None, False, VERDICT_SOURCES[1]),  # never a true-mesh failure called a success
    (False, GOOD_TRUE, None, True, VERDICT_SOURCES[1]),
    (True, None, None, True, VERDICT_SOURCES[2]),
    (False, None, None, False, VERDICT_SOURCES[2]),
])
def test_the_primary_verdict_and_its_source(est, true, phys, want, on):
    v = GraspVerdicts(est, 0.04, 0.0005, 0.0, true, phys)
    assert v.success is want and v.success_on == on
    j = v.to_json()
    assert j["success"] is want and j["success_on"] == on and j["success_means"]
    assert j["estimate"]["success"] is est and j["estimate"]["rule"].startswith("Q > 0")
    assert (j["true_mesh"] is None) == (true is None) and (j["physics"] is None) == (phys is None)
    head = v.lines("box: planned grasp").splitlines()[0]
    assert ("FAILED" in head) is (not want)  # the headline leads with the primary verdict
    if true is not None and not true.success:
        assert "true mesh: FAILED" in v.lines("x")


def _grasp():
    hand = load_hand("sdh")
    x = torch.zeros(1, hand.state_dim, dtype=torch.float64)
    x[0, :9] = torch.tensor([0.0, 0.0, 0.2, 1, 0, 0, 0, 1, 0], dtype=torch.float64)
    return HandGrasp.from_state(hand, x, torch.zeros(1, 3, 3), torch.zeros(1, 3, 3), [0.0], object="box",
                                made_by="plan")


@pytest.mark.parametrize("ok, name", [(True, "grasp.json"), (False, "failed_grasp.json")])
def test_a_failed_grasp_is_never_written_as_grasp_json(tmp_path, ok, name):
    with run_folder(tmp_path / "out", kind="plan") as tmp:
        written = _save_grasp(tmp, _grasp(), make_object("box"),
                              GraspVerdicts(True, 0.04, 0.0, 0.0, BAD_TRUE, _physics(ok)))
    assert written == name and (tmp_path / "out" / name).exists()
    assert not (tmp_path / "out" / ("failed_grasp.json" if ok else "grasp.json")).exists()
    rec = json.loads((tmp_path / "out" / name).read_text())
    assert rec["success"] is ok and rec["success_on"] == VERDICT_SOURCES[0]
    assert rec["object"] == "box" and rec["hand"] == "sdh" and rec["format_version"] == 1 and rec["command"]
    assert HandGrasp.load(tmp_path / "out" / name).hand == "sdh"  # still readable, e.g. by validate


class _FakeResult:
    """What the CLI needs of a PlanResult / TransferResult."""

    def __init__(self, ok):
        self.success = ok

    def summary(self):
        return f"fake {'HOLDS' if self.success else 'FAILED'}"

    def save(self, out):
        with run_folder(out, kind="plan") as tmp:
            (tmp / "metrics.json").write_text(json.dumps({"success": self.success}))
        return {"grasp": "grasp.json" if self.success else "failed_grasp.json"}


@pytest.mark.parametrize("ok, code", [(True, EXIT_OK), (False, EXIT_FAILED)])
def test_plan_and_transfer_exit_with_the_verdict(monkeypatch, tmp_path, capsys, ok, code):
    monkeypatch.setattr(gm, "reconstruct", lambda *a, **k: SimpleNamespace())
    monkeypatch.setattr(gm, "plan", lambda *a, **k: _FakeResult(ok))
    monkeypatch.setattr(gm, "transfer", lambda *a, **k: _FakeResult(ok))
    assert main(["plan", "--object", "box", "--out", str(tmp_path / "p")]) == code
    assert main(["transfer", "--source", "box", "--target", "bottle", "--out", str(tmp_path / "t")]) == code
    assert capsys.readouterr().out.count("fake") == 2


def test_validate_exits_1_when_a_grasp_fails_and_2_on_bad_input(tmp_path, capsys, small_box, one_side_grasp):
    from graspmoduli.hands.hand import matrix_to_palm_pose

    mesh = tmp_path / "small_box.stl"
    small_box.mesh.export(mesh)
    T, q = one_side_grasp[:2]
    pose = matrix_to_palm_pose(torch.as_tensor(T, dtype=torch.float64)[None])[0]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"hand": "sdh", "palm_pose_9d": pose.tolist(), "q": list(map(float, q))}))
    code = main(["validate", "--grasp", str(bad), "--mesh", str(mesh), "--no-shake", "--out", str(tmp_path / "v")])
    assert code == EXIT_FAILED and "FAIL" in capsys.readouterr().out
    assert json.loads((tmp_path / "v" / "metrics.json").read_text())["success"] is False
    assert main(["validate", "--grasp", str(tmp_path / "nope.json"), "--mesh", str(mesh), "--out",
                 str(tmp_path / "v2")]) == EXIT_BAD_INPUT


def test_the_command_table_documents_the_exit_status():
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    assert "exit status" in readme.lower() and "| 1 |" in readme and "| 2 |" in readme
