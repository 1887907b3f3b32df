"""The MuJoCo protocol never passes a hand that holds nothing.

Every tier (``success``, ``hold_success``, ``shake_success``) must fail for a hand that does not hold the
object: fingers opened wide around it, the palm 20 cm away, a Q = 0 grasp with its fingers on one face.
The positive control, a three-finger grasp closed on the box, passes every tier. Each validation runs the
whole protocol (≈ 0.3 s); one scene is compiled for the box and reused.
"""

import numpy as np
import pytest

from graspmoduli.hands import load_sdh
from graspmoduli.sim import Protocol, build_scene, validate_grasp

TIERS = ("success", "hold_success", "shake_success")
P = Protocol()


@pytest.fixture(scope="module")
def box_scene(small_box):
    return build_scene(small_box.mesh)


def _fully_open(q):
    """The grasp's knuckle, the six flexion joints at their opening limit (−π/2)."""
    lower = load_sdh().lower.numpy()
    q_open = np.asarray(q, dtype=float).copy()
    q_open[1:] = lower[1:]
    return q_open


def _backed_off(T, distance):
    T = T.copy()
    T[:3, 3] -= distance * T[:3, 2]  # along the approach axis, palm -z
    return T


def _fails_every_tier(r):
    assert not r.success and not r.hold_success and not r.shake_success, r.failure_reasons
    assert set(r.failure_reasons) == set(TIERS)


def test_a_closed_three_finger_grasp_passes_every_tier(small_box, box_scene, three_finger_grasp):
    T, q, Q, _ = three_finger_grasp
    assert Q > 0.1
    r = validate_grasp(small_box.mesh, T, q, scene=box_scene)
    assert r.success and r.hold_success and r.shake_success and r.failure_reasons == {}
    assert r.held_after_squeeze and r.contact_groups_after_squeeze == ["finger_1", "finger_2", "thumb"]
    assert r.shake["displacement_m"] < P.shake_max_displacement / 4  # it follows the palm, with margin


@pytest.mark.parametrize("back", [0.0, 0.02], ids=["at the grasp", "palm 2 cm back"])
def test_fully_open_fingers_around_the_object_fail_every_tier(small_box, box_scene, three_finger_grasp, back):
    """The passing grasp with its six flexion joints opened to the limit: nothing holds the object."""
    T, q, _, _ = three_finger_grasp
    r = validate_grasp(small_box.mesh, _backed_off(T, back), _fully_open(q), scene=box_scene)
    assert r.rejected is None and r.initial_penetration_m == 0.0
    assert not r.held_after_squeeze and r.contact_groups_after_squeeze == []
    _fails_every_tier(r)
    assert all("not held" in r.failure_reasons[t] for t in TIERS)
    # the measurements fail on their own too: the object does not follow the palm
    assert r.shake["displacement_m"] >= P.shake_max_displacement and not r.shake["passed"]
    away = {d["direction"]: d for d in r.directions}["+y"]  # pulls the box away from the palm (palm z = +y)
    assert away["displacement_m"] >= P.max_displacement and not away["passed"] and not away["held"]


def test_object_left_standing_while_the_palm_shakes_is_not_following_it(small_box, box_scene, three_finger_grasp):
    """With the palm 2 cm back and the fingers open the palm never touches the box: the box stands still and
    the palm moves the full amplitude around it, so relative to the palm it moves about the amplitude (5 cm),
    and fails the shake's 2 cm by its measurement alone."""
    T, q, _, _ = three_finger_grasp
    r = validate_grasp(small_box.mesh, _backed_off(T, 0.02), _fully_open(q), scene=box_scene)
    assert r.squeeze_displacement_m < 1e-9  # untouched
    assert 0.9 * P.shake_amplitude < r.shake["displacement_m"] < 1.1 * P.shake_amplitude
    assert P.shake_max_displacement < 0.5 * P.shake_amplitude


def test_palm_20_cm_away_fails_every_tier(small_box, box_scene, three_finger_grasp):
    T, q, _, _ = three_finger_grasp
    r = validate_grasp(small_box.mesh, _backed_off(T, 0.20), q, scene=box_scene)
    assert r.rejected is None and r.squeeze_displacement_m < 1e-9
    assert not r.held_after_squeeze and r.contact_groups_after_squeeze == []
    _fails_every_tier(r)
    # with gravity off the force alone moves the free object g t^2 / 2 = 19.6 m in 2 s; the protocol stops each
    # direction once past its limit, at F t^2 / 2m >= 5 cm
    assert P.describe()["free_object_displacement_m"] > 100 * P.max_displacement
    for d in r.directions:
        assert d["displacement_m"] >= P.max_displacement and not d["passed"] and not d["held"]
    assert r.shake["displacement_m"] >= P.shake_max_displacement


def test_q_zero_grasp_with_fingers_on_one_face_fails_every_tier(small_box, box_scene, one_side_grasp):
    T, q, Q, contacts = one_side_grasp
    assert Q == 0.0 and len(contacts) == 2
    r = validate_grasp(small_box.mesh, T, q, scene=box_scene)
    assert r.rejected is None
    _fails_every_tier(r)
    assert not r.held_after_squeeze  # the squeeze pushed the box off the two fingers
