"""The planner from scratch: its grasp types, the chains it refines, the approach directions it samples."""

import math

import numpy as np
import pytest
import torch

from graspmoduli._defaults import SDH_GRASP_TYPES
from graspmoduli.errors import InvalidArgumentError
from graspmoduli.hands import GraspType, load_sdh
from graspmoduli.hands.sdh import GRASP_TYPES
from graspmoduli.objects import ModelFrame
from graspmoduli.planning import objective_on, plan_grasp
from graspmoduli.planning.planner import _refined_chains, preshape_states, resolve_grasp_types
from graspmoduli.surfaces import SphereSurface

FRAME = ModelFrame(center=(0.0, 0.0, 0.05), scale=1.5 / 0.1)


@pytest.fixture(scope="module")
def sphere():
    return SphereSurface(center=(0.0, 0.0, 0.05), radius=0.04, frame=FRAME)


def test_the_sdh_grasp_types_touch_with_the_pads_they_name():
    hand = load_sdh()
    assert list(hand.grasp_types) == list(SDH_GRASP_TYPES) == ["three_finger", "precision", "power", "pinch"]
    assert hand.default_contact_texels == GRASP_TYPES["three_finger"].contact_texels
    pads = {p.name: p for p in hand.pads}
    for t in GRASP_TYPES.values():
        assert sorted(t.contact_texels) == (["F1", "F3"] if t.name == "pinch" else ["F1", "F2", "F3"])
        for finger, (pad, i) in t.contact_texels.items():
            assert pad.startswith(finger) and 0 <= i < pads[pad].points.shape[0]
    # the precision texel lies on the curved part toward the tip; the power texel on the proximal link
    tip = pads["F1_distal"].points[GRASP_TYPES["precision"].contact_texels["F1"][1]]
    flat = pads["F1_distal"].points[GRASP_TYPES["three_finger"].contact_texels["F1"][1]]
    tip_normal = pads["F1_distal"].normals[GRASP_TYPES["precision"].contact_texels["F1"][1]]
    assert tip[2] > flat[2] + 0.02 and tip_normal[2] > 0.2
    assert GRASP_TYPES["power"].contact_texels["F1"][0] == "F1_proximal"


def test_grasp_type_selection_and_its_errors():
    hand = load_sdh()
    assert [t.name for t in resolve_grasp_types(hand, None, None)] == list(GRASP_TYPES)
    assert [t.name for t in resolve_grasp_types(hand, "precision", None)] == ["precision"]
    assert [t.name for t in resolve_grasp_types(hand, ["power", "three_finger"], None)] == ["power", "three_finger"]
    given = {"F1": ("F1_distal", 0), "F2": ("F2_distal", 0), "F3": ("F3_distal", 0)}
    (custom,) = resolve_grasp_types(hand, ["power"], given)  # texels override the types
    assert custom.contact_texels == given
    with pytest.raises(InvalidArgumentError, match="unknown grasp type 'grip'"):
        resolve_grasp_types(hand, ["grip"], None)
    with pytest.raises(InvalidArgumentError, match="at least one"):
        resolve_grasp_types(hand, [], None)
    two = GraspType("two", "F1 and F3", {"F1": ("F1_distal", 0), "F3": ("F3_distal", 0)})
    assert resolve_grasp_types(hand, [two, "precision"], None) == [two, GRASP_TYPES["precision"]]


def test_the_pinch_faces_f1_and_f3_and_folds_the_thumb_away():
    hand = load_sdh()
    pinch = GRASP_TYPES["pinch"]
    p = torch.tensor([[0.0, -math.pi / 2, 0.0, 0.15, 0.0, 0.0, 0.0]], dtype=torch.float64)  # fingers straight
    x = preshape_states(hand, np.zeros(3), p, [pinch.fixed_joints])
    T, q = hand.split_state(x)
    tex = hand.texels(q, T)
    (c1, n1), (c3, n3) = ((tex[pinch.contact_texels[f][0]][0][0, pinch.contact_texels[f][1]],
                           tex[pinch.contact_texels[f][0]][1][0, pinch.contact_texels[f][1]]) for f in ("F1", "F3"))
    h1, h3 = n1[:2] / n1[:2].norm(), n3[:2] / n3[:2].norm()
    assert float(h1 @ h3) < -0.99  # the two pads face each other (each tilted toward its tip)
    assert float(n1 @ (c3 - c1)) > 0.0
    tips = hand.fingertips(q, T)[0]
    # the thumb's tip is far above the two fingertips (folded back toward the palm's plane)
    assert float(tips[1, 2] - tips[[0, 2], 2].max()) > 0.08


def test_refined_chains_take_every_types_best_then_the_lowest_energies():
    energy = torch.tensor([5.0, 1.0, 9.0, 0.5, 2.0, 8.0, 0.1])
    kind = [0, 1, 2, 0, 1, 2, 0]
    # type 0's best is chain 6, type 1's chain 1, type 2's chain 5; then chains 3 and 4 by energy
    assert _refined_chains(energy, kind, 5).tolist() == [6, 1, 5, 3, 4]
    assert _refined_chains(energy, kind, 3).tolist() == [6, 1, 5]
    assert _refined_chains(energy[:2], kind[:2], 4).tolist() == [0, 1]  # each its type's best, in type order
    # one type: simply the lowest energies
    assert _refined_chains(energy, [0] * 7, 4).tolist() == torch.argsort(energy)[:4].tolist()


def test_preshape_states_look_at_the_centre_from_straight_above_and_hold_fixed_joints():
    hand = load_sdh()
    center = np.array([0.0, 0.0, 0.1])
    p = torch.tensor([[0.3, -math.pi / 2, 0.0, 0.15, 0.0, 0.2, 0.1],
                      [0.3, 0.0, 0.0, 0.15, 0.0, 0.2, 0.1]], dtype=torch.float64)
    x = preshape_states(hand, center, p, [{3: -1.0}, {}])
    T, q = hand.split_state(x)
    assert torch.allclose(T[0, :3, 3], torch.tensor([0.0, 0.0, 0.25], dtype=torch.float64), atol=1e-9)
    assert torch.allclose(T[0, :3, 2], torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64), atol=1e-9)
    assert float(q[0, 3]) == pytest.approx(-1.0) and float(q[1, 3]) == pytest.approx(float(q[1, 1]))
    free = hand.from_eigengrasps(p[:, 4:])
    assert torch.equal(q[1], free[1]) and torch.equal(q[0, [0, 1, 2, 4, 5, 6]], free[0, [0, 1, 2, 4, 5, 6]])


def test_with_texels_scores_as_an_objective_built_with_them(sphere):
    hand = load_sdh()
    bounds = FRAME.bounds_world()
    per = [GRASP_TYPES["three_finger"].contact_texels, GRASP_TYPES["precision"].contact_texels]
    base = objective_on(hand, sphere.value_and_gradient, bounds, GRASP_TYPES["power"].contact_texels)
    p = torch.tensor([[0.3, -0.2, 0.1, 0.12, 0.0, 0.4, 0.3], [2.0, -1.0, 0.5, 0.13, 0.3, 0.2, 0.5]],
                     dtype=torch.float64)
    x = preshape_states(hand, base.z.numpy(), p)
    a = base.with_texels(per).terms(x)
    b = objective_on(hand, sphere.value_and_gradient, bounds, per).terms(x)
    assert torch.allclose(a.energy, b.energy) and torch.allclose(a.contacts, b.contacts)
    one = base.with_texels(per[1]).terms(x[1:])
    assert torch.allclose(one.energy, b.energy[1:]) and torch.allclose(one.contacts, b.contacts[1:])
    assert base.contact_texels == GRASP_TYPES["power"].contact_texels  # the original is unchanged


def test_plan_records_the_grasp_types_it_searched(sphere):
    x, obj, info = plan_grasp(sphere.value_and_gradient, FRAME.bounds_world(), chains=6, iters=30, refine=60, seed=0)
    assert info["grasp_types"] == list(GRASP_TYPES)
    assert [r["grasp_type"] for r in info["refined"]] == list(GRASP_TYPES)  # one chain of each type refined
    assert info["grasp_type"] in GRASP_TYPES and obj.contact_texels == GRASP_TYPES[info["grasp_type"]].contact_texels
    k = info["candidates"].shape[0]
    assert k == info["chains_successful"] == len(info["candidate_types"]) == len(info["candidate_texels"]) >= 1
    assert info["candidate_types"][0] == info["grasp_type"] and torch.equal(info["candidates"][:1], x)
    for name, tex in zip(info["candidate_types"], info["candidate_texels"]):
        assert tex == GRASP_TYPES[name].contact_texels
    # one type only: every refined chain is of it
    _, obj1, info1 = plan_grasp(sphere.value_and_gradient, FRAME.bounds_world(), chains=4, iters=10, refine=20,
                                seed=0, grasp_types="precision")
    assert {r["grasp_type"] for r in info1["refined"]} == {"precision"}
    assert obj1.contact_texels == GRASP_TYPES["precision"].contact_texels


def test_close_fingers_stops_each_finger_where_its_texel_meets_the_surface(sphere):
    """Against a plain loop over the closing steps, finger by finger: where the texel's path crosses the surface
    the finger stops on it (first-order distance < 1 mm), elsewhere at the step of the smallest distance."""
    from graspmoduli.hands.touch import PROXIMAL_JOINT
    from graspmoduli.planning.planner import close_fingers

    hand = load_sdh()
    per = [GRASP_TYPES[n].contact_texels for n in ("three_finger", "precision", "three_finger", "power")]
    obj = objective_on(hand, sphere.value_and_gradient, FRAME.bounds_world(), per)
    # the pinch: two contact fingers; the thumb it holds folded away does not move
    pinch = GRASP_TYPES["pinch"]
    two = obj.with_texels(pinch.contact_texels)
    xp = preshape_states(hand, two.z.numpy(), torch.tensor([[0.0, -math.pi / 2, 0.0, 0.23, 0.0, 0.0, 0.0]],
                                                           dtype=torch.float64), [pinch.fixed_joints])
    xpc = close_fingers(two, xp)
    qp0, qp1 = hand.split_state(xp)[1], hand.split_state(xpc)[1]
    assert torch.equal(qp0[:, [0, 3, 4]], qp1[:, [0, 3, 4]]) and not torch.equal(qp0, qp1)
    tp = two.terms(xpc, with_quality=False)
    assert tp.contacts.shape == (1, 2, 3) and float(tp.contact_residual[0]) < 1e-3
    p = torch.tensor([[0.0, -math.pi / 2, 0.0, 0.12, 0.0, -0.3, -0.3], [1.0, -1.2, 0.4, 0.15, 0.2, -0.3, 0.0],
                      [0.0, -math.pi / 2, 0.0, 0.30, 0.0, 0.0, 0.0], [2.0, -0.2, 0.0, 0.11, -0.5, 0.0, 0.3]],
                     dtype=torch.float64)
    x = preshape_states(hand, obj.z.numpy(), p)
    xc = close_fingers(obj, x)
    T0, q0 = hand.split_state(x)
    T1, q1 = hand.split_state(xc)
    assert torch.allclose(T0, T1, atol=1e-12)  # only the fingers move
    assert torch.all(q1 >= hand.lower - 1e-12) and torch.all(q1 <= hand.upper + 1e-12)
    d_closed = obj.terms(xc, with_quality=False)
    crossed = 0
    for b in range(4):
        one = obj.with_texels(per[b])
        for k, f in enumerate(("F1", "F2", "F3")):
            j = PROXIMAL_JOINT[f]
            ds = []
            for sv in torch.linspace(-0.6, 1.2, 19, dtype=torch.float64):
                qq = q0[b : b + 1].clone()
                qq[0, j] += sv
                qq[0, j + 1] += sv
                xx = hand.pack_state(T0[b : b + 1], hand.clamp_q(qq))
                c = one.terms(xx, with_quality=False).contacts[0, k]
                fv, gv = sphere.value_and_gradient(c[None])
                ds.append(float(fv[0] / gv[0].norm()))
            ds = np.array(ds)
            c = d_closed.contacts[b, k]
            fv, gv = sphere.value_and_gradient(c[None])
            here = float(fv[0] / gv[0].norm())
            first = np.flatnonzero(ds <= 0)
            if first.size and first[0] > 0:
                crossed += 1
                assert abs(here) < 1e-3
            else:
                assert here == pytest.approx(ds[np.argmin(np.abs(ds))], abs=1e-9)
    assert 3 <= crossed < 12  # some fingers meet the sphere, some (the palm 30 cm away) cannot
