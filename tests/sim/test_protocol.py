import numpy as np
import pytest

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.sim import (
    DIRECTIONS,
    Protocol,
    RenderUnavailableError,
    ValidationJob,
    build_scene,
    render_keyframes,
    validate_grasp,
    validate_many,
)


def _summary(r):
    d = r.to_json()
    d.pop("time_s")
    return d


def test_centred_squeezed_three_finger_box_grasp_passes(small_box, three_finger_grasp):
    T, q, Q, contacts = three_finger_grasp
    assert len(contacts) == 3 and Q > 0.1  # force closed by construction
    r = validate_grasp(small_box.mesh, T, q)
    assert r.rejected is None and r.initial_penetration_m < 2e-3
    assert [d["direction"] for d in r.directions] == list(DIRECTIONS)
    assert all(d["passed"] and d["held"] for d in r.directions), r.directions
    assert r.success and r.hold_success and r.shake_success and r.failure_reasons == {}
    assert r.contacts_after_squeeze >= 3
    assert r.contact_groups_after_squeeze == ["finger_1", "finger_2", "thumb"] and r.held_after_squeeze
    assert max(d["displacement_m"] for d in r.directions) < 0.01  # it barely moves
    assert r.shake["displacement_m"] < 0.25 * Protocol().shake_max_displacement  # it follows the palm


def test_two_fingers_on_one_side_fail(small_box, one_side_grasp):
    T, q, Q, contacts = one_side_grasp
    assert len(contacts) == 2 and Q == 0.0  # not force closed by construction
    r = validate_grasp(small_box.mesh, T, q)
    assert r.rejected is None
    assert not r.success and not r.hold_success and not r.shake_success
    assert max(d["displacement_m"] for d in r.directions) >= 0.05


def test_no_squeeze_no_disturbance_leaves_a_free_object_where_it_is(small_box):
    """With the hand far away, nothing touches the object: it moves only under the applied force,
    x = F t^2 / (2 m) — the force and mass are applied as stated (closed form, 2 s at 0.981 N, 0.1 kg)."""
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.6]
    r = validate_grasp(small_box.mesh, T, np.zeros(7), protocol=Protocol(shake=False))
    assert r.squeeze_displacement_m < 1e-9
    assert not r.success and not r.held_after_squeeze and r.contact_groups_after_squeeze == []
    assert "not held" in r.failure_reasons["success"] and "not run" in r.failure_reasons["shake_success"]
    # early stop at the first check past 5 cm: displacement = F t^2 / 2m at a multiple of 25 steps
    P = Protocol()
    for d in r.directions:
        t = np.sqrt(2 * d["displacement_m"] * P.mass / P.force)
        assert d["displacement_m"] >= P.max_displacement
        assert abs(t / (25 * P.timestep) - round(t / (25 * P.timestep))) < 0.05


def test_penetrating_grasp_is_rejected_without_simulating(small_box):
    T = np.eye(4)
    T[:3, 3] = small_box.centroid - np.array([0.0, 0.0, 0.03])  # palm inside the box
    r = validate_grasp(small_box.mesh, T, np.zeros(7))
    assert r.rejected is not None and "penetration" in r.rejected
    assert r.initial_penetration_m > 0.01 and not r.success and not r.directions
    assert set(r.failure_reasons) == {"success", "hold_success", "shake_success"}
    assert all(v.startswith("rejected") for v in r.failure_reasons.values())


def test_deterministic_and_batch_equals_one_at_a_time(small_box, three_finger_grasp, one_side_grasp):
    grasps = [three_finger_grasp[:2], one_side_grasp[:2]]
    looped = [validate_grasp(small_box.mesh, T, q) for T, q in grasps]
    again = [validate_grasp(small_box.mesh, T, q) for T, q in grasps]
    assert [_summary(a) for a in looped] == [_summary(b) for b in again]
    jobs = [ValidationJob(small_box.mesh, T, q, label=str(i)) for i, (T, q) in enumerate(grasps)]
    seen = []
    batched = validate_many(jobs, processes=2, progress=lambda done, total, label: seen.append(done))
    assert [_summary(a) for a in looped] == [_summary(b) for b in batched]
    assert sorted(seen) == [1, 2]
    in_process = validate_many(jobs, processes=1)
    assert [_summary(a) for a in looped] == [_summary(b) for b in in_process]


def test_keyframes_and_rendering(small_box, three_finger_grasp):
    T, q, _, _ = three_finger_grasp
    scene = build_scene(small_box.mesh)
    r = validate_grasp(small_box.mesh, T, q, scene=scene, keyframes=True)
    assert {"pre-grasp", "grasp", "squeezed", "force -z", "shake"} <= set(r.keyframes)
    try:
        imgs = render_keyframes(scene, {k: r.keyframes[k] for k in ("pre-grasp", "squeezed")}, width=64, height=48)
    except RenderUnavailableError as exc:
        pytest.skip(str(exc))
    for img in imgs.values():
        assert img.shape == (48, 64, 3) and img.dtype == np.uint8 and img.std() > 1.0
    assert not np.array_equal(imgs["pre-grasp"], imgs["squeezed"])


def test_bad_input(small_box, three_finger_grasp):
    T, q, _, _ = three_finger_grasp
    with pytest.raises(InvalidArgumentError, match="NaN"):
        validate_grasp(small_box.mesh, T, np.full(7, np.nan))
    with pytest.raises(InvalidArgumentError, match=r"q must have shape \(7,\)"):
        validate_grasp(small_box.mesh, T, q[:6])
    with pytest.raises(InvalidArgumentError, match=r"\(4, 4\)"):
        validate_grasp(small_box.mesh, T[:3], q)
    bad = T.copy()
    bad[:3, :3] *= 2.0
    with pytest.raises(InvalidArgumentError, match="rotation"):
        validate_grasp(small_box.mesh, bad, q)
    with pytest.raises(InvalidArgumentError, match="mass"):
        Protocol(mass=-1.0)
    with pytest.raises(InvalidArgumentError, match="below shake_amplitude"):
        Protocol(shake_max_displacement=0.05)  # an object left behind would pass
    with pytest.raises(InvalidArgumentError, match="free object"):
        Protocol(disturb_time=0.1, max_displacement=0.05)  # g t^2 / 2 = 4.9 cm
    with pytest.raises(InvalidArgumentError, match="at least one"):
        validate_many([])
    with pytest.raises(InvalidArgumentError, match="processes"):
        validate_many([ValidationJob(small_box.mesh, T, q)], processes=0)
