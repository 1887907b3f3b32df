import dataclasses

import numpy as np
import pytest
import torch

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.objects import make_object
from graspmoduli.pipeline import grasping as jobs

pytestmark = pytest.mark.slow  # whole transfers: observation, GP pair, planning, the continuation


def _far_plan(*args, **kwargs):
    """A 'plan' with the hand 1 m away (the settle's quality is patched: this tests the re-planning logic)."""
    x = torch.zeros(1, 16, dtype=torch.float64)
    x[0, :9] = torch.tensor([1.0, 1.0, 1.0, 1, 0, 0, 0, 1, 0])
    x[0, 9] = 1.0
    return x, None, {"seed": kwargs.get("seed")}


def _settle_fails_for(monkeypatch, bad_seeds):
    """Make the settle on S_0 of the plans with these seeds report Q = 0 (a planner failure), and of the
    others Q = 0.05."""
    seeds, real = [], jobs.transfer_hand

    def plan(*args, seed=0, **kw):
        seeds.append(seed)
        return _far_plan(seed=seed)

    def transfer_hand(path, x0, ts, **kw):
        trace = real(path, x0, ts, **kw)
        if len(ts) == 1 and ts[0] == 0.0:
            q = 0.0 if seeds[-1] in bad_seeds else 0.05
            trace = [dataclasses.replace(s, quality=np.full_like(s.quality, q)) for s in trace]
        return trace

    monkeypatch.setattr(jobs, "plan_grasp", plan)
    monkeypatch.setattr(jobs, "transfer_hand", transfer_hand)
    return seeds


def test_a_failed_source_plan_is_planned_again(monkeypatch):
    seeds = _settle_fails_for(monkeypatch, {0})
    r = jobs.transfer(make_object("box"), make_object("bottle"), steps=1)
    assert seeds == [0, 1000]
    assert r.failed_source_plans == [0] and r.to_json()["source_quality"] > 0


def test_every_source_plan_failing_is_a_clear_error(monkeypatch):
    seeds = _settle_fails_for(monkeypatch, {0, 1000, 2000})
    with pytest.raises(InvalidArgumentError, match=r"planned \(3 plans, seeds \[0, 1000, 2000\]\).*not force closed"):
        jobs.transfer(make_object("box"), make_object("bottle"), steps=1)
    assert seeds == [0, 1000, 2000]
    with pytest.raises(InvalidArgumentError, match="plan_attempts"):
        jobs.transfer(make_object("box"), make_object("bottle"), plan_attempts=0)


def test_several_candidates_transfer_at_once_and_the_best_is_kept(monkeypatch):
    real, settled = jobs.transfer_hand, []

    def first_candidate_not_closed(path, x0, ts, **kw):  # the settle of candidate 0 "fails": it is dropped
        trace = real(path, x0, ts, **kw)
        if len(ts) == 1 and x0.shape[0] > 1:
            settled.append(x0.shape[0])
            q = trace[0].quality.copy()
            q[0] = 0.0
            trace = [dataclasses.replace(trace[0], quality=q)]
        return trace

    monkeypatch.setattr(jobs, "transfer_hand", first_candidate_not_closed)
    r = jobs.transfer(make_object("box"), make_object("cylinder"), steps=2, candidates=3)
    cands, m = r.candidates, r.to_json()
    assert settled and settled[0] >= 2  # this pair's planner has several successful chains with the same fingers
    assert len(cands) == settled[0] - 1  # the one that did not settle force closed is not transferred
    chosen = cands[r.chosen_candidate]
    assert m["final_quality"] == chosen["final_quality"] and r.estimate_success == chosen["estimate_success"]
    assert all(chosen["final_quality"] >= c["final_quality"] for c in cands
               if c["estimate_success"] == chosen["estimate_success"])
    assert all(st.x.shape == (1, 16) for st in r.trace) and len(r.source_grasp) == 1
    assert m["source_quality"] == chosen["source_quality"] > 0
    with pytest.raises(InvalidArgumentError, match="candidates"):
        jobs.transfer(make_object("box"), make_object("cylinder"), candidates=0)


def test_plan_and_transfer_verify_by_touch_and_report_the_posterior(tmp_path):
    p = jobs.plan(make_object("bottle"), chains=4, iters=20, physics=False, verify_touches=2, risk_samples=8,
                  spread_weight=0.01)
    v = p.verification
    assert 1 <= v["touches"] <= 2 and p.verified_surface is not None
    grew = p.verified_surface.n_data > p.reconstruction.surface.n_data  # the touches are in the estimate...
    assert grew == any(r["added_surface_points"] + r["added_free_points"] for r in v["rounds"])
    assert v["agreed"] == (v["rounds"][-1]["max_error_mm"] is not None and v["rounds"][-1]["max_error_mm"] <= 2.0)
    assert p.posterior["samples"] == 8 and p.to_json()["verification"] == v
    assert p.true_mesh is not None and ("checked by" in p.summary() or "confirmed by touch" in p.summary())
    p.save(tmp_path / "plan")
    t = jobs.transfer(make_object("box"), make_object("bottle"), steps=2, physics=False, verify_touches=1,
                      risk_samples=4)
    assert t.verification["touches"] == 1 and len(t.trace_json()["verify"]["rounds"]) == 1
    assert all("p_force_closure" in c for c in t.candidates)
    assert t.settings["verify_touches"] == 1 and t.settings["risk_samples"] == 4
    with pytest.raises(InvalidArgumentError, match="spread_weight"):
        jobs.plan(make_object("bottle"), spread_weight=-1.0)


def test_a_verify_that_loses_force_closure_carries_every_candidate_again(monkeypatch):
    from graspmoduli.planning import verify as verify_module

    real = verify_module.verify_grasp

    def lost(*args, **kw):  # the touched estimate as measured, but the carry onto it "lost" the grasp
        v = real(*args, **kw)
        return dataclasses.replace(v, step=dataclasses.replace(v.step, quality=np.zeros(1)))

    monkeypatch.setattr(jobs, "verify_grasp", lost)
    t = jobs.transfer(make_object("box"), make_object("bottle"), steps=2, physics=False, verify_touches=1,
                      candidates=2)
    v = t.verification
    assert v["recarried"] is True
    assert t.estimate_success == v["recarried_success"]
    if t.estimate_success:  # the fresh carry's grasp, on the touched estimate
        assert t.trace[-1].quality[0] > 0 and t.trace[-1].t == 1.0


def test_a_pinch_plan_keeps_its_two_fingers_through_verify_save_and_transfer(tmp_path):
    """plan --grasp-type pinch on the sphere: the grasp records its type and fingers, the verify touch closes those
    two only, grasp.json keeps them, and a transfer of the saved grasp carries two contacts."""
    from graspmoduli.hands import HandGrasp

    p = jobs.plan(make_object("sphere"), chains=4, iters=30, physics=False, verify_touches=1, grasp_types=["pinch"])
    g = p.grasp
    assert g.extra["grasp_type"] == "pinch" and g.extra["fingers"] == ["F1", "F3"] and g.contacts.shape[1] == 2
    assert p.planner["grasp_type"] == "pinch" and p.verification["fingers"] == ["F1", "F3"]
    assert all(len(r["predicted"]) == 2 for r in p.verification["rounds"])
    assert "pinch grasp" in p.summary()
    files = p.save(tmp_path / "plan")
    back = HandGrasp.load(tmp_path / "plan" / files["grasp"])
    assert back.extra["fingers"] == ["F1", "F3"] and back.extra["grasp_type"] == "pinch"
    assert jobs.grasp_fingers(back, load_hand_sdh()) == ["F1", "F3"]
    from graspmoduli.planning import objective_on

    tex = jobs.grasp_texels(back, load_hand_sdh())  # where the verify carry rolled the two contacts
    s = p.verified_surface
    at = objective_on(load_hand_sdh(), s, s.frame.bounds_world(), tex).terms(back.state(load_hand_sdh()),
                                                                             with_quality=False)
    torch.testing.assert_close(at.contacts, back.contacts, rtol=0, atol=1e-9)
    assert p.estimate_success  # (a transfer takes only a source grasp force closed on the source)
    t = jobs.transfer(make_object("sphere"), make_object("cylinder"), grasp=back, steps=2, physics=False)
    assert t.grasp.contacts.shape[1] == 2 and t.grasp.extra["fingers"] == ["F1", "F3"]
    assert t.source_grasp.contacts.shape[1] == 2 and t.source_grasp.extra["fingers"] == ["F1", "F3"]
    with pytest.raises(InvalidArgumentError, match="unknown grasp type"):
        jobs.plan(make_object("sphere"), grasp_types=["grip"])
    for extra, match in (({"fingers": ["F1", "F2", "F3"]}, "do not match"), ({"fingers": ["F1", "F9"]}, "do not match"),
                         ({}, "does not say which fingers")):
        bad = HandGrasp(g.hand, g.joint_names, g.T_world_palm, g.q, g.contacts, g.normals, g.quality, extra=extra)
        with pytest.raises(InvalidArgumentError, match=match):
            jobs.grasp_fingers(bad, load_hand_sdh())
    empty = HandGrasp(g.hand, g.joint_names, g.T_world_palm, g.q, g.contacts[:, :0], g.normals[:, :0], g.quality,
                      extra={"fingers": ["F3", "F1"]})
    assert jobs.grasp_fingers(empty, load_hand_sdh()) == ["F1", "F3"]  # no contacts recorded: the fingers say


def test_transfer_plans_its_source_with_the_grasp_types_asked_for(monkeypatch):
    """transfer(grasp_types=["pinch"]) plans a pinch on the source and carries its two contacts; a type with a given
    source grasp, or an unknown type, is refused before any work."""
    real, asked = jobs.plan_grasp, []

    def short_plan(*args, **kw):
        asked.append(kw.get("grasp_types"))
        return real(*args, **{**kw, "chains": 4, "iters": 30})

    monkeypatch.setattr(jobs, "plan_grasp", short_plan)
    t = jobs.transfer(make_object("sphere"), make_object("cylinder"), steps=2, physics=False, grasp_types=["pinch"])
    assert asked[0] == ["pinch"] and t.planner["grasp_type"] == "pinch"
    assert t.grasp.contacts.shape[1] == 2 and t.grasp.extra["fingers"] == ["F1", "F3"]
    n = len(asked)
    with pytest.raises(InvalidArgumentError, match="a given source grasp has its own"):
        jobs.transfer(make_object("sphere"), make_object("cylinder"), grasp=t.source_grasp, grasp_types=["pinch"])
    with pytest.raises(InvalidArgumentError, match="unknown grasp type"):
        jobs.transfer(make_object("sphere"), make_object("cylinder"), grasp_types=["grip"])
    assert len(asked) == n  # nothing was planned for the refused calls


def load_hand_sdh():
    from graspmoduli.hands import load_sdh

    return load_sdh()


def test_grasp_texels_reads_the_planners_contact_points_and_refuses_bad_records():
    import torch as _torch

    from graspmoduli.hands import HandGrasp
    from graspmoduli.hands.sdh import GRASP_TYPES

    hand = load_hand_sdh()
    T = _torch.eye(4, dtype=_torch.float64)[None]
    q = _torch.zeros(1, 7, dtype=_torch.float64)
    c = _torch.zeros(1, 3, 3, dtype=_torch.float64)
    n = _torch.tensor([[[1.0, 0, 0]] * 3], dtype=_torch.float64)

    def grasp(**extra):
        return HandGrasp("sdh", tuple(hand.actuated), T, q, c, n, _torch.zeros(1), extra=extra)

    assert jobs.grasp_texels(grasp(), hand) is None  # an earlier grasp.json: the transfer picks the nearest
    rec = {f: [p, i] for f, (p, i) in GRASP_TYPES["precision"].contact_texels.items()}
    assert jobs.grasp_texels(grasp(contact_texels=rec), hand) == GRASP_TYPES["precision"].contact_texels
    for bad in ({"F1": ["F1_distal", 20]}, {**rec, "F2": ["F1_distal", 20]}, {**rec, "F3": ["F3_distal", 999]},
                {**rec, "F1": "F1_distal"}):
        with pytest.raises(InvalidArgumentError, match="contact_texels"):
            jobs.grasp_texels(grasp(contact_texels=bad), hand)
