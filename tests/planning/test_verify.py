"""Verify touches: the hand closes at a grasp on the real object, the estimate is updated and the grasp carried."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.hands import load_hand
from graspmoduli.objects.model import ObjectModel
from graspmoduli.planning import VERIFY_TOLERANCE, close_along, verify_grasp
from graspmoduli.planning.criteria import true_mesh_score
from graspmoduli.planning.verify import _opened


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
