"""Verify touches: the hand closes at a grasp on the real object, the estimate is updated and the grasp carried."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from graspmoduli._defaults import VERIFY_SIDE_CLOSINGS_MAX
from graspmoduli.errors import InvalidArgumentError
from graspmoduli.hands import load_hand
from graspmoduli.objects.model import ObjectModel
from graspmoduli.planning import VERIFY_TOLERANCE, close_along, verify_grasp
from graspmoduli.planning.criteria import true_mesh_score
from graspmoduli.planning.verify import SIDE_SHIFTS, _opened, close_beside


@pytest.fixture(scope="module")
def hand():
    return load_hand("sdh")


def test_closing_through_a_grasp_that_touches_agrees(hand, small_box, three_finger_grasp):
    """The fixture's fingers were closed until their pads met the box: closing again along the line through those
    joint angles stops there, at the same contacts, within the tolerance."""
    T, q, _, contacts = three_finger_grasp
    pred = np.array([c.point for c in contacts])
    touches = close_along(hand, small_box.mesh, T, _opened(q, hand.fingers, 0.25, hand.lower.numpy()), q,
                          predicted=pred)
    assert [t.finger for t in touches] == list(hand.fingers)
    for t, p in zip(touches, pred):
        assert t.point is not None and t.error <= VERIFY_TOLERANCE
        assert np.linalg.norm(t.point - p) < 0.004  # the same contact, to a texel pitch
        assert 0.9 < t.s <= 1.05
        assert t.swept.shape[0] > 0 and not small_box.mesh.contains(t.swept).any()  # swept through free space


def test_a_finger_opened_wide_meets_nothing(hand, small_box, one_side_grasp):
    T, q, _, _ = one_side_grasp
    q_open = _opened(q, hand.fingers, 0.25, hand.lower.numpy())
    thumb = close_along(hand, small_box.mesh, T, q_open, q, fingers=("F2",), s_max=1.0,
                        predicted=np.zeros((3, 3)))[0]
    assert thumb.point is None and thumb.error == float("inf")


def test_close_beside_touch_beside_the_grasp(hand, small_box, three_finger_grasp):
    """Each side closing is the closing at the grasp with the palm moved: across the closing (palm y, along the box's
    face) its pads meet the box beside the grasp's contacts, moved with the palm; one whose start has the palm
    inside an obstacle is not made."""
    T, q, _, _ = three_finger_grasp
    q_open = _opened(q, hand.fingers, 0.25, hand.lower.numpy())
    at = close_along(hand, small_box.mesh, T, q_open, q)
    d = 0.004
    side, made = close_beside(hand, small_box.mesh, T, q_open, q, 4, d)
    assert made == 4
    assert [t.finger for t in side] == list(hand.fingers) * 4
    for k, sign in enumerate((1.0, -1.0)):  # +y, -y: the same contacts, moved with the palm
        for t, a in zip(side[3 * k : 3 * k + 3], at):
            assert t.point is not None and a.point is not None
            np.testing.assert_allclose(t.point - a.point, sign * d * T[:3, 1], atol=5e-4)
    back = side[6:9]  # backed off along the approach: the contacts move back with the palm, or the pads miss
    assert all(t.point is None or np.dot(t.point - a.point, T[:3, 2]) < 0 for t, a in zip(back, at))
    obstacle = trimesh.creation.box((0.02, 0.02, 0.02))
    obstacle.apply_translation(T[:3, 3] + 0.09 * T[:3, 1])  # at the palm's +y edge once it moves 3 cm that way
    walled = trimesh.util.concatenate([small_box.mesh, obstacle])
    kept, made = close_beside(hand, walled, T, q_open, q, 2, 0.03)
    assert made == 1
    assert len(kept) == len(hand.fingers)  # the +y closing would start with the palm in the obstacle: only -y
    np.testing.assert_allclose(kept[1].point - at[1].point, -0.03 * T[:3, 1], atol=5e-4)  # F2, beside its contact
    # the table blocks as the object does: a closing whose palm would start below it is not made
    assert close_beside(hand, small_box.mesh, T, q_open, q, 2, 0.03)[1] == 2
    assert close_beside(hand, small_box.mesh, T, q_open, q, 2, 0.03, table_height=-0.02)[1] == 1  # only -y
    assert len(SIDE_SHIFTS) == VERIFY_SIDE_CLOSINGS_MAX  # what the command line accepts is what is made
    with pytest.raises(InvalidArgumentError, match="count"):
        close_beside(hand, small_box.mesh, T, q_open, q, 5, d)
    with pytest.raises(InvalidArgumentError, match="offset"):
        close_beside(hand, small_box.mesh, T, q_open, q, 1, -d)


def test_a_closing_stops_at_the_floor(hand, small_box, three_finger_grasp):
    """With a floor a finger stops where it would go below it — no contact there, no stall — and a finger that
    stays above it closes as without one."""
    T, q, _, contacts = three_finger_grasp
    q_open = _opened(q, hand.fingers, 0.25, hand.lower.numpy())
    free = close_along(hand, small_box.mesh, T, q_open, q)
    floored = close_along(hand, small_box.mesh, T, q_open, q, floor=0.03)
    low = [k for k, c in enumerate(contacts) if c.point[2] < 0.03]
    high = [k for k, c in enumerate(contacts) if c.point[2] > 0.07]
    assert low and high
    for k in low:
        assert floored[k].point is None and floored[k].stall is None and floored[k].step < free[k].step
        assert (floored[k].swept[:, 2] >= 0.03).all()  # what it swept before the stop is above the floor
    for k in high:
        np.testing.assert_array_equal(floored[k].point, free[k].point)
        assert floored[k].step == free[k].step


def _stepped_box() -> ObjectModel:
    """A 7 x 7 x 11 cm box on the table whose back quarter — x < 0, y > 0, the side the default camera (from +x, -y)
    does not see — is cut 3 cm in: the GP's guess of the unseen side is a full box."""
    a, c = 0.035, 0.005
    poly = np.array([[-a, -a], [a, -a], [a, a], [c, a], [c, c], [-a, c]])
    mesh = trimesh.creation.extrude_triangulation(poly, np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [0, 4, 5]]), 0.11)
    assert mesh.is_watertight
    return ObjectModel(name="stepped_box", mesh=mesh, params={}, source="tests")


@pytest.mark.slow
def test_verify_touches_correct_a_grasp_on_a_wrong_unseen_side(hand):
    import graspmoduli as gm
    from graspmoduli.pipeline.sensing import reconstruct

    obj = _stepped_box()
    rec = reconstruct(obj, touches=0, seed=0)
    r = gm.grasp(rec, physics=False, verify_touches=0, spread_weight=0.0, risk_samples=0, fallback=False)
    before = r.true_mesh.residual_m
    assert before > 0.01  # the mean-shape grasp sits on the guessed back: centimetres off the real one
    step = r.transfer.trace[-1]
    runs = [verify_grasp(hand, r.transfer.path.end, step, obj.mesh, touches=3, table_height=0.0, w_spread=0.01)
            for _ in range(2)]
    v = runs[0]
    assert v.touches == 3 and len(v.rounds) == 3
    for rd in v.rounds:  # the update as a deformation keeps contact on each new estimate
        assert rd.agreed or rd.residual_after <= 0.002
        assert rd.added_surface >= 5  # at least one pad contact and its patch
    T, q = hand.split_state(v.step.x)
    after = true_mesh_score(hand, obj.mesh, T, q, v.step.terms.contacts[0].numpy()).residual_m
    assert after < 0.5 * before
    torch.testing.assert_close(runs[1].step.x, v.step.x, rtol=0, atol=0)  # deterministic
    assert r.transfer.path.end.n_data == rec.surface.n_data  # the input estimate is not changed


def test_verify_refuses_bad_budgets(hand, small_box, three_finger_grasp):
    from graspmoduli.planning.transfer import HandStep

    step = HandStep(1.0, torch.zeros(2, hand.state_dim, dtype=torch.float64), np.zeros(2), np.zeros(2),
                    np.zeros(2), np.zeros(2), 0.0, None)
    with pytest.raises(InvalidArgumentError, match="one grasp"):
        verify_grasp(hand, None, step, small_box.mesh, touches=1)
    with pytest.raises(InvalidArgumentError, match="non-negative"):
        verify_grasp(hand, None, step, small_box.mesh, touches=-1)


def _capture_carries(monkeypatch):
    """Record the keywords of every carry the verify rounds start (the real carry still runs)."""
    from graspmoduli.planning import verify as verify_mod

    calls = []
    real = verify_mod.transfer_hand

    def spy(path, x0, ts, **kw):
        calls.append({"x0": x0.clone(), **kw})
        trace = real(path, x0, ts, **kw)
        calls[-1]["trace"] = trace
        return trace

    monkeypatch.setattr(verify_mod, "transfer_hand", spy)
    return calls


@pytest.mark.slow
def test_verify_carry_options_reach_the_carry(hand, monkeypatch):
    """own_texels starts each round's carry from the texels that make the grasp's contacts (the step's, then the
    previous carry's last); anchor_weight holds each finger with a pad contact at its felt point (NaN where a finger
    felt none), and anchor_keep carries a free copy beside it and keeps one of the two."""
    import dataclasses

    import graspmoduli as gm
    from graspmoduli.pipeline.sensing import reconstruct

    obj = _stepped_box()
    rec = reconstruct(obj, touches=0, seed=0)
    r = gm.grasp(rec, physics=False, verify_touches=0, risk_samples=0, fallback=False)
    step, gp = r.transfer.trace[-1], r.transfer.path.end
    assert isinstance(step.texels, dict) and list(step.texels) == list(hand.fingers)

    calls = _capture_carries(monkeypatch)
    v = verify_grasp(hand, gp, step, obj.mesh, touches=2, table_height=0.0, own_texels=True)
    assert len(calls) == len(v.rounds) == 2
    assert calls[0]["texels"] == step.texels and calls[0]["keep_start_texels"]
    assert calls[1]["texels"] == calls[0]["trace"][-1].texels and calls[1]["keep_start_texels"]
    assert "anchors" not in calls[0]
    with pytest.raises(InvalidArgumentError, match="own_texels needs"):
        verify_grasp(hand, gp, dataclasses.replace(step, texels=None), obj.mesh, touches=1, own_texels=True)

    calls.clear()
    v = verify_grasp(hand, gp, step, obj.mesh, touches=1, table_height=0.0, anchor_weight=0.3)
    felt = v.rounds[0].felt
    a = calls[0]["anchors"]
    assert a.shape == (1, 3, 3) and calls[0]["w_anchor"] == 0.3 and "texels" not in calls[0]
    assert np.isfinite(felt).all(-1).any()
    for k in range(3):  # the felt contact, or NaN for a finger that felt no pad contact
        assert (torch.isnan(a[0, k]).all() if not np.isfinite(felt[k]).all() else
                torch.equal(a[0, k], torch.from_numpy(felt[k])))

    calls.clear()
    v = verify_grasp(hand, gp, step, obj.mesh, touches=1, table_height=0.0, anchor_weight=0.3, anchor_keep=1.0)
    a, x0 = calls[0]["anchors"], calls[0]["x0"]
    assert a.shape == (2, 3, 3) and torch.isnan(a[1]).all() and x0.shape[0] == 2 and torch.equal(x0[0], x0[1])
    assert v.step.x.shape[0] == 1
    plain = verify_grasp(hand, gp, dataclasses.replace(step), obj.mesh, touches=1, table_height=0.0)
    np.testing.assert_array_equal(plain.rounds[0].felt, v.rounds[0].felt)  # the same first touch
    from graspmoduli.planning import verify as verify_mod

    end = calls[0]["trace"][-1]
    for q_pair, kept in (((0.05, 0.04), 0), ((0.03, 0.04), 1)):  # the anchored is kept at a Q at least the free one's

        def fixed(path, x0, ts, q_pair=q_pair, **kw):
            return [dataclasses.replace(end, quality=np.array(q_pair), residual=np.zeros(2), penetration=np.zeros(2))]

        monkeypatch.setattr(verify_mod, "transfer_hand", fixed)
        v = verify_grasp(hand, gp, step, obj.mesh, touches=1, table_height=0.0, anchor_weight=0.3, anchor_keep=1.0)
        assert torch.equal(v.step.x, end.x[kept : kept + 1]) and v.step.quality.tolist() == [q_pair[kept]]


@pytest.mark.slow
def test_side_closings_join_the_update(hand, monkeypatch):
    """With side closings a round's update holds the patches of every pad contact they felt beside the closing at
    the grasp's (whose touch alone decides the agreement), the carry starts from the same grasp, and the result
    is deterministic; bad counts are refused."""
    import graspmoduli as gm
    from graspmoduli.pipeline.sensing import reconstruct

    obj = _stepped_box()
    rec = reconstruct(obj, touches=0, seed=0)
    r = gm.grasp(rec, physics=False, verify_touches=0, risk_samples=0, fallback=False)
    step, gp = r.transfer.trace[-1], r.transfer.path.end
    plain = verify_grasp(hand, gp, step, obj.mesh, touches=1, table_height=0.0)
    runs = [verify_grasp(hand, gp, step, obj.mesh, touches=1, table_height=0.0, side_closings=2) for _ in range(2)]
    a, b = plain.rounds[0], runs[0].rounds[0]
    np.testing.assert_array_equal(a.felt, b.felt)  # the closing at the grasp is the same touch
    np.testing.assert_array_equal(a.error, b.error)
    assert a.side_closings == a.side_contacts == 0 and b.side_closings == 2 and b.side_contacts >= 1
    assert b.added_surface > a.added_surface  # the side contacts' patches too
    assert runs[0].surface.n_data > plain.surface.n_data
    torch.testing.assert_close(runs[1].step.x, runs[0].step.x, rtol=0, atol=0)
    for bad in (-1, 5, 1.5):
        with pytest.raises(InvalidArgumentError, match="side_closings"):
            verify_grasp(hand, gp, step, obj.mesh, touches=1, side_closings=bad)
    with pytest.raises(InvalidArgumentError, match="side_offset"):
        verify_grasp(hand, gp, step, obj.mesh, touches=1, side_closings=1, side_offset=0.0)


@pytest.mark.slow
def test_polish_last_only_polishes_the_grasp_that_is_kept(hand, monkeypatch):
    """With polish_last_only the rounds that another touch follows end their carries unpolished and the last round
    polishes; a grasp the fingers agree with is kept as touched; when a touch feels nothing to update the estimate
    with, the grasp is polished on the final estimate."""
    import dataclasses

    import graspmoduli as gm
    from graspmoduli.pipeline.sensing import reconstruct
    from graspmoduli.planning import verify as verify_mod

    obj = _stepped_box()
    rec = reconstruct(obj, touches=0, seed=0)
    r = gm.grasp(rec, physics=False, verify_touches=0, risk_samples=0, fallback=False)
    step, gp = r.transfer.trace[-1], r.transfer.path.end
    calls = []
    real = verify_mod.transfer_hand

    def spy(path, x0, ts, **kw):
        trace = real(path, x0, ts, **kw)
        calls.append({"ts": list(ts), "polish": kw.get("polish", True), "retry": kw.get("retry_last_only", False),
                      "path": path, "end": trace[-1]})
        return trace

    monkeypatch.setattr(verify_mod, "transfer_hand", spy)
    v = verify_grasp(hand, gp, step, obj.mesh, touches=2, table_height=0.0, polish_last_only=True,
                     retry_last_only=True)
    assert len(v.rounds) == 2 and not any(rd.agreed for rd in v.rounds)
    assert [c["polish"] for c in calls] == [False, True] and all(c["retry"] for c in calls)
    assert v.step is calls[-1]["end"]

    real_close = verify_mod.close_along
    n_close = []

    def second_touch(change):
        def close(*a, **k):
            touches = real_close(*a, **k)
            n_close.append(1)
            return [change(t) for t in touches] if len(n_close) % 2 == 0 else touches
        return close

    calls.clear()  # the second touch agrees: the grasp it confirmed is kept, unpolished
    monkeypatch.setattr(verify_mod, "close_along", second_touch(lambda t: dataclasses.replace(t, error=0.0)))
    v = verify_grasp(hand, gp, step, obj.mesh, touches=3, table_height=0.0, polish_last_only=True)
    assert [rd.agreed for rd in v.rounds] == [False, True]
    assert [c["polish"] for c in calls] == [False] and v.step is calls[0]["end"]

    calls.clear()  # the second touch feels nothing: the grasp is polished on the final estimate
    n_close.clear()
    nothing = lambda t: dataclasses.replace(t, point=None, normal=None, stall=None, swept=np.zeros((0, 3)))  # noqa: E731
    monkeypatch.setattr(verify_mod, "close_along", second_touch(nothing))
    v = verify_grasp(hand, gp, step, obj.mesh, touches=3, table_height=0.0, polish_last_only=True)
    assert len(v.rounds) == 2 and v.rounds[-1].added_surface == 0 and v.rounds[-1].quality_after is None
    assert [c["polish"] for c in calls] == [False, True] and calls[-1]["ts"] == [1.0]
    assert calls[-1]["path"].start is v.surface and calls[-1]["path"].end is v.surface  # on the final estimate
    assert v.step is calls[-1]["end"]
