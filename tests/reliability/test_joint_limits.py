"""Joint limits: a grasp outside its hand's limits is refused where it enters, and every optimiser keeps them."""

import json
import math

import numpy as np
import pytest
import torch

from graspmoduli.cli import main
from graspmoduli.errors import InvalidArgumentError, JointLimitError
from graspmoduli.hands import HandGrasp, load_sdh
from graspmoduli.hands.grasp import LIMIT_TOLERANCE, joint_limits
from graspmoduli.objects import ModelFrame
from graspmoduli.planning import METHODS, minimize, objective_on, plan_grasp, transfer_hand
from graspmoduli.planning.planner import preshape_states
from graspmoduli.surfaces import EllipsoidSurface, ShapePath, SphereSurface

HAND = load_sdh()
FRAME = ModelFrame(center=(0.0, 0.0, 0.05), scale=1.5 / 0.1)
POSE_9D = [0.1, 0.0, 0.2, 1, 0, 0, 0, 1, 0]


def _within(q: torch.Tensor) -> bool:
    """Every joint of ``q (B, 7)`` within the SDH's limits, exactly (no tolerance)."""
    return bool(((q >= HAND.lower) & (q <= HAND.upper)).all())


def _record(q, **kw) -> dict:
    return {"hand": "sdh", "q": q, "palm_pose_9d": POSE_9D, **kw}


# ---------------------------------------------------------------------------------------- where a grasp enters
@pytest.mark.parametrize("joint, value", [(0, 3.0), (3, -3.0), (0, -0.01)])
def test_a_grasp_file_past_a_limit_is_refused_naming_the_joint(tmp_path, joint, value):
    q = [0.5] * 7
    q[joint] = value
    path = tmp_path / "grasp.json"
    path.write_text(json.dumps(_record(q)))
    lo, hi = (float(v) for v in (HAND.lower[joint], HAND.upper[joint]))
    with pytest.raises(JointLimitError) as info:
        HandGrasp.load(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg and HAND.actuated[joint] in msg
    assert f"{value:.4f} rad" in msg and f"[{lo:.4f}, {hi:.4f}]" in msg
    assert isinstance(info.value, ValueError)  # a GraspModuliError + ValueError: the CLI's one-line error


def test_round_off_past_a_limit_is_put_onto_it():
    q = [math.pi / 2 + 0.5 * LIMIT_TOLERANCE, 0, 0, 0, 0, 0, -math.pi / 2 - 0.5 * LIMIT_TOLERANCE]
    g = HandGrasp.from_json(_record(q))
    assert float(g.q[0, 0]) == float(HAND.upper[0]) and float(g.q[0, 6]) == float(HAND.lower[6])
    q[0] = math.pi / 2 + 2 * LIMIT_TOLERANCE
    with pytest.raises(JointLimitError, match="sdh_knuckle_joint"):
        HandGrasp.from_json(_record(q))


@pytest.mark.parametrize("content, needle", [
    (json.dumps(_record(["0.5"] * 7)), "'q' must be numbers"),
    (json.dumps(_record(["a", 0, 0, 0, 0, 0, 0])), "'q' must be numbers"),
    (json.dumps(_record([True, 0, 0, 0, 0, 0, 0])), "'q' must be numbers"),
    (json.dumps(_record("0 0 0 0 0 0 0")), "'q' must be numbers"),
    (json.dumps(_record([0.5] * 7, contacts="abc", normals="abc")), "'contacts' and 'normals'"),
    (json.dumps(_record([0.5] * 7, quality="0.1")), "'quality' must be a number"),
    (json.dumps([_record([0.5] * 7)]), "must be a JSON object; received a JSON list"),
])
def test_a_grasp_file_with_strings_or_a_list_is_an_invalid_argument(tmp_path, content, needle):
    path = tmp_path / "grasp.json"
    path.write_text(content)
    with pytest.raises(InvalidArgumentError, match=needle) as info:
        HandGrasp.load(path)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("command", ["validate", "transfer"])
def test_the_cli_refuses_a_3_rad_joint_in_one_line(tmp_path, capsys, command):
    path = tmp_path / "grasp.json"
    path.write_text(json.dumps(_record([0.5, 3.0, 0, 0, 0, 0, 0])))
    args = (["validate", "--grasp", str(path), "--object", "box"] if command == "validate" else
            ["transfer", "--source", "box", "--target", "bottle", "--grasp", str(path)])
    code = main([*args, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("graspmoduli: error:")
    assert "sdh_finger_22_joint = 3.0000 rad" in err[0] and "[-1.5708, 1.5708]" in err[0]
    assert not (tmp_path / "out").exists()


def test_constructing_a_grasp_checks_the_limits():
    T = torch.eye(4, dtype=torch.float64).expand(2, 4, 4)
    c = torch.zeros(2, 3, 3, dtype=torch.float64)
    q = torch.zeros(2, 7, dtype=torch.float64)
    q[1, 2] = 2.0
    with pytest.raises(JointLimitError, match=r"grasp 1 of 2: joint sdh_finger_23_joint = 2\.0000 rad"):
        HandGrasp("sdh", HAND.actuated, T, q, c, c, torch.zeros(2))
    x = HAND.pack_state(T, q)
    with pytest.raises(JointLimitError, match="sdh_finger_23_joint"):
        HandGrasp.from_state(HAND, x, c, c, [0.0, 0.0])
    assert len(HandGrasp.from_state(HAND, HAND.project_state(x), c, c, [0.0, 0.0])) == 2
    # a hand graspmoduli does not know is not checked (its grasps are refused when used with a known hand)
    HandGrasp("other", tuple(f"j{i}" for i in range(7)), T, q, c, c, torch.zeros(2))


def test_the_limits_are_read_once_per_hand():
    T = torch.eye(4, dtype=torch.float64)[None]
    c = torch.zeros(1, 3, 3, dtype=torch.float64)
    HandGrasp("sdh", HAND.actuated, T, torch.zeros(1, 7), c, c, torch.zeros(1))
    misses = joint_limits.cache_info().misses
    for _ in range(50):
        HandGrasp("sdh", HAND.actuated, T, torch.zeros(1, 7), c, c, torch.zeros(1))
    assert joint_limits.cache_info().misses == misses
    assert joint_limits("sdh") == {j: (float(lo), float(hi)) for j, lo, hi in zip(HAND.actuated, HAND.lower, HAND.upper)}


def test_project_state_is_the_identity_within_the_limits():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(5, HAND.state_dim, generator=g, dtype=torch.float64)
    x[:, 9:] = HAND.lower + (HAND.upper - HAND.lower) * torch.rand(5, 7, generator=g, dtype=torch.float64)
    assert torch.equal(HAND.project_state(x), x)
    x[0, 9], x[1, 10] = 1.7, -2.0
    p = HAND.project_state(x)
    assert _within(p[:, 9:]) and torch.equal(p[:, :9], x[:, :9])
    assert float(p[0, 9]) == float(HAND.upper[0]) and float(p[1, 10]) == float(HAND.lower[1])


# ---------------------------------------------------------------------------------------- the optimisers keep them
@pytest.fixture(scope="module")
def sphere():
    return SphereSurface(center=(0.0, 0.0, 0.05), radius=0.04, frame=FRAME)


@pytest.fixture(scope="module")
def starts() -> torch.Tensor:
    """Two preshapes in front of the sphere with the knuckle on its limit (the planner's preshapes clamp it
    there: spread amplitude 0.8), the second pushed past its limits: knuckle 1.75, F1 distal −1.8 rad."""
    p = torch.tensor([[0.0, 0.3, 0.0, 0.12, 0.8, 0.6, 0.6], [1.0, 0.5, 0.5, 0.11, 0.8, 1.2, 1.2]], dtype=torch.float64)
    x = preshape_states(HAND, np.array([0.0, 0.0, 0.05]), p)
    assert float(x[0, 9]) == float(HAND.upper[0])
    x[1, 9], x[1, 11] = 1.75, -1.8
    return x


@pytest.mark.parametrize("method", METHODS)
def test_every_optimiser_keeps_the_limits(sphere, starts, method):
    """From a start on a limit and one past two: the result is within the limits, with some joint on one
    (before, with the soft penalty alone, the start past them ended 0.23–0.25 rad past a limit after gradient
    descent, Adam and L-BFGS, and LM ended 0.33 and 1.25 rad past from both starts)."""
    obj = objective_on(HAND, sphere, FRAME.bounds_world(), HAND.default_contact_texels)
    x, hist = minimize(obj, starts, method=method, iters=6 if method == "lm" else 20)
    q = x[:, 9:]
    assert _within(q)
    if method != "gd":  # the limits were active, kept and not just unvisited (gradient descent steps off them here)
        assert bool(((q == HAND.upper) | (q == HAND.lower)).any())
    with torch.no_grad():
        e0 = obj.terms(HAND.project_state(starts)).energy
        e1 = obj.terms(x).energy
    assert bool((e1 < e0).all()) and bool(x.isfinite().all())


def test_the_objective_sees_clamped_kinematics_and_penalises_the_excess(sphere, starts):
    """Past a limit E = E_kin(clamp(q)) + w_l · penalty(q): the contacts are those of the clamped joints, and
    E's gradient in that joint is the penalty's alone, pointing back onto the limit."""
    obj = objective_on(HAND, sphere, FRAME.bounds_world(), HAND.default_contact_texels)
    x = starts[1:].clone().requires_grad_(True)
    t = obj.terms(x)
    (g,) = torch.autograd.grad(t.energy.sum(), x)
    with torch.no_grad():
        tp = obj.terms(HAND.project_state(starts[1:]))
    assert torch.equal(t.contacts.detach(), tp.contacts)
    pen = obj.w_limits * HAND.limit_penalty(starts[1:, 9:])
    assert torch.allclose(t.energy.detach() - tp.energy, pen, rtol=1e-12)
    assert float(g[0, 9]) == pytest.approx(2 * obj.w_limits * (1.75 - float(HAND.upper[0])), rel=1e-12)
    assert float(g[0, 11]) == pytest.approx(2 * obj.w_limits * (-1.8 - float(HAND.lower[2])), rel=1e-12)


@pytest.mark.parametrize("method", ["lbfgs", "lm"])
def test_transfer_from_a_start_past_the_limits_stays_within_them(sphere, starts, method):
    """Before, the L-BFGS transfer of the second start ended with the knuckle at 1.658 rad (limit 1.571)."""
    path = ShapePath(sphere, EllipsoidSurface(center=(0.0, 0.0, 0.05), axes=(0.03, 0.045, 0.06), frame=FRAME))
    trace = transfer_hand(path, starts, [0.0, 0.5, 1.0], method=method, iters=10 if method == "lbfgs" else 4)
    assert all(_within(step.x[:, 9:]) for step in trace)


@pytest.mark.parametrize("method", ["lbfgs", "lm"])
def test_planned_grasps_are_within_the_limits(sphere, method):
    x, _, info = plan_grasp(sphere, FRAME.bounds_world(), chains=4, iters=10, refine=20 if method == "lbfgs" else 6,
                            seed=1, method=method)
    assert _within(x[:, 9:]) and _within(info["candidates"][:, 9:])
