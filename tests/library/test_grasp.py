"""`grasp` from a library: its record, its honest failures (objects outside the hand's range), the CLI."""

from __future__ import annotations

import json
import warnings

import pytest
import torch

import graspmoduli as gm
from graspmoduli.cli import EXIT_BAD_INPUT, main
from graspmoduli.errors import InvalidArgumentError
from graspmoduli.objects import make_object
from graspmoduli.pipeline import NoLibraryGraspError
from graspmoduli.planning.criteria import GraspabilityWarning


@pytest.fixture(autouse=True)
def _no_silent_fallback(monkeypatch):
    """A test here that falls back to planning says so (``_short_fallback_plan``): a fallback elsewhere would run the
    full planner unnoticed."""
    from graspmoduli.pipeline import library as lib_mod

    def refuse(*args, **kw):
        raise AssertionError("grasp fell back to planning in a test that does not expect it")

    monkeypatch.setattr(lib_mod, "plan", refuse)


@pytest.fixture(scope="module")
def bottle_grasp(serial_library):
    return gm.grasp(make_object("bottle"), library=serial_library, seed=3)


def test_grasp_records_the_prototype_candidates_and_times(bottle_grasp, serial_library, tmp_path):
    r = bottle_grasp
    assert r.prototype in {c["prototype"] for c in r.candidates}
    assert r.candidates[0]["distance_cm3"] <= r.candidates[-1]["distance_cm3"]
    assert r.success_on == "physics on the true mesh" and r.physics is not None
    assert r.success == bool(r.physics.success)
    assert r.timings["after_sensing_s"] > 0 and r.timings["physics_s"] > 0
    files = r.save(tmp_path / "out")
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["prototype"] == r.prototype and metrics["candidates"] == r.candidates
    assert metrics["true_mesh"] is not None and metrics["success"] == r.success
    rec = json.loads((tmp_path / "out" / files["grasp"]).read_text())
    assert rec["made_by"] == "library" and rec["prototype"] == r.prototype
    proto = next(p for p in gm.GraspLibrary.load(serial_library).prototypes if p.name == r.prototype)
    row = rec["prototype_grasp"]  # the prototype's grasp it was carried from, and that grasp's type
    assert 0 <= row < len(proto.grasps) and rec["grasp_type"] == proto.grasp_info[row]["grasp_type"]
    assert (files["grasp"] == "grasp.json") == r.success
    for f in ("trace.json", "transfer.png", "final.glb", "manifest.json"):
        assert (tmp_path / "out" / f).stat().st_size > 0


def test_grasp_refuses_an_unknown_carry_texels_choice(serial_library):
    with pytest.raises(InvalidArgumentError, match="carry_texels must be one of own, nearest or None"):
        gm.grasp(make_object("bottle"), library=serial_library, carry_texels="closest")


def test_cli_grasp_passes_the_carry_texels_choice(serial_library, tmp_path, monkeypatch, capsys):
    """`grasp --carry-texels own|nearest` reaches gm.grasp (default None: as the library was built); another word
    is refused by the parser with exit 2."""
    seen = []

    class Stop(Exception):
        pass

    def spy(**kw):
        seen.append(kw["carry_texels"])
        raise Stop

    monkeypatch.setattr(gm, "grasp", spy)
    base = ["grasp", "--object", "box", "--library", str(serial_library), "--out", str(tmp_path / "g")]
    for extra, want in (([], None), (["--carry-texels", "nearest"], "nearest"), (["--carry-texels", "own"], "own")):
        with pytest.raises(Stop):
            main(base + extra)
        assert seen[-1] == want
    capsys.readouterr()
    assert main(base + ["--carry-texels", "closest"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "closest" in err[0] and err[0].startswith("graspmoduli: error:")


def test_a_library_carries_with_the_texels_it_was_built_with(serial_library):
    """A build records how its carries settled the prototype grasps; a library that does not say (built before
    the choice existed) carries with the nearest texels, as it was built."""
    from graspmoduli.library import built_steps

    lib = gm.GraspLibrary.load(serial_library)
    assert lib.meta["settings"]["carry_texels"] == "own" and built_steps(lib)["own_texels"] is True
    lib.meta["settings"].pop("carry_texels")
    assert built_steps(lib)["own_texels"] is False


def test_carry_says_which_of_the_prototypes_grasps_it_holds(serial_library):
    import torch

    from graspmoduli.library import embed
    from graspmoduli.library.matching import carry

    lib, hand = gm.GraspLibrary.load(serial_library), gm.load_hand(None)
    obj = make_object("bottle")
    rec = gm.reconstruct(obj, touches=5, seed=3)
    query = embed(rec.surface, rec.observation.points.numpy(), obj.table_height, yaws=1)
    idx, _, j = lib.rank(query)[0]
    c = carry(hand, lib.prototypes[idx], query, j, rec.observation, table_height=obj.table_height)
    grasps = lib.prototypes[idx].aligned(query, j)[2]
    assert len(c.rows) == c.x0.shape[0] and list(c.rows) == sorted(set(c.rows.tolist()))
    assert torch.equal(c.x0, hand.pack_state(grasps.T_world_palm, grasps.q)[torch.from_numpy(c.rows)])


@pytest.mark.parametrize("name", ["107:hex_prism", "128:cylinder"])
def test_carry_onto_the_prototype_itself_keeps_each_grasp_where_it_was_planned(name):
    """A prototype's grasps carried onto its own estimate (a path of length zero) settle where they were planned —
    each with the pad texels of its grasp type — and keep their Q; settled with the texels nearest the surface a
    precision grasp's fingertip contacts jump to the flat of the pads (tens of mm) and it loses most of its Q."""
    import torch

    from graspmoduli._resources import data_path
    from graspmoduli.library.matching import carry

    lib, hand = gm.GraspLibrary.load(data_path("models/grasp_library_v2")), gm.load_hand(None)
    proto = next(p for p in lib.prototypes if p.name == name)
    planned = proto.aligned(proto.embedding, 0)[2].contacts  # yaw row 0 onto itself
    c = carry(hand, proto, proto.embedding, 0, proto.observation, table_height=0.0, steps=1, iters=20,
              final_iters=20, own_texels=True)
    assert c.rows.tolist() == list(range(len(proto.grasps)))
    for step in c.trace:
        moved = (step.terms.contacts - planned).norm(dim=-1).amax(-1)
        assert float(moved.max()) < 0.003, (step.t, moved)
        assert (step.quality > 0.5 * torch.as_tensor(proto.grasps.quality).numpy()).all()
    near = carry(hand, proto, proto.embedding, 0, proto.observation, table_height=0.0, steps=1, iters=20,
                 final_iters=20, own_texels=False).trace[0]
    precision = [i for i, g in enumerate(proto.grasp_info) if g["grasp_type"] == "precision"]
    assert float((near.terms.contacts[precision] - planned[precision]).norm(dim=-1).max()) > 0.01


def test_grasp_verifies_by_touch_and_records_every_round(bottle_grasp, tmp_path):
    from graspmoduli._defaults import GRASP_RISK_SAMPLES, GRASP_VERIFY_TOUCHES
    from tests.test_cli import _figure

    r = bottle_grasp
    v = r.transfer.verification
    assert 1 <= v["touches"] <= GRASP_VERIFY_TOUCHES and len(v["rounds"]) == v["touches"]
    assert v["agreed"] == (v["rounds"][-1]["max_error_mm"] is not None and v["rounds"][-1]["max_error_mm"] <= 2.0)
    assert r.transfer.trace[-1].t == 1.0 and r.transfer.path.end is not r.transfer.before_verify[0]
    assert r.transfer.posterior["samples"] == GRASP_RISK_SAMPLES
    assert 0.0 <= r.transfer.posterior["p_force_closure"] <= 1.0
    files = r.save(tmp_path / "out")
    trace = json.loads((tmp_path / "out" / "trace.json").read_text())
    assert trace["verify"]["rounds"] == v["rounds"]
    assert trace["steps"][-1]["stage"] == "after verify touches"
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["verification"]["touches"] == v["touches"] and metrics["posterior"] == r.transfer.posterior
    _figure(tmp_path / "out" / files["verify_figure"])
    assert "checked by" in r.summary() or "confirmed by touch" in r.summary()
    from graspmoduli.hands import load_hand
    from graspmoduli.pipeline.grasping import grasp_texels
    from graspmoduli.planning import objective_on

    hand = load_hand("sdh")
    saved = gm.HandGrasp.load(tmp_path / "out" / files["grasp"])
    tex = grasp_texels(saved, hand)  # grasp.json names the texels the final contacts are made with
    assert tex is not None and list(tex) == v["fingers"]
    end = r.transfer.path.end  # the touched estimate: the verify carries rolled the texels there
    at = objective_on(hand, end, end.frame.bounds_world(), tex).terms(saved.state(hand), with_quality=False)
    torch.testing.assert_close(at.contacts, saved.contacts, rtol=0, atol=1e-9)
    assert trace["steps"][-1]["contact_texels"] == {f: [p, i] for f, (p, i) in tex.items()}


def test_grasp_without_verify_touches_is_the_mean_shapes(serial_library):
    r = gm.grasp(make_object("bottle"), library=serial_library, seed=3, physics=False, verify_touches=0,
                 spread_weight=0.0, risk_samples=0)
    assert r.transfer.verification is None and r.transfer.posterior is None and r.transfer.before_verify is None


def test_grasp_carries_retrying_only_grasps_that_could_be_kept(serial_library, monkeypatch):
    """The library's carry retries at t = 1 only failed grasps above the best success's Q ("better"); ranked by the
    posterior, where another than the highest-Q success may be kept, it retries them all. The choice is recorded."""
    from graspmoduli._defaults import CARRY_RETRY_UNTIL
    from graspmoduli.pipeline import library as lib_mod

    seen = []
    real = lib_mod.carry_nearest

    def spy(*args, **kw):
        seen.append(dict(args[6]))
        return real(*args, **kw)

    monkeypatch.setattr(lib_mod, "carry_nearest", spy)
    r = gm.grasp(make_object("bottle"), library=serial_library, seed=3, physics=False, verify_touches=0,
                 risk_samples=0)
    assert CARRY_RETRY_UNTIL == "better" and seen[-1]["retry_until"] == "better"
    assert r.transfer.settings["retry_until"] == "better"
    gm.grasp(make_object("bottle"), library=serial_library, seed=3, physics=False, verify_touches=0,
             rank_by_posterior=True)
    assert seen[-1]["retry_until"] == "all"


def test_grasp_is_deterministic(bottle_grasp, serial_library):
    again = gm.grasp(make_object("bottle"), library=serial_library, seed=3, physics=False)
    assert again.prototype == bottle_grasp.prototype
    assert again.grasp.q.tolist() == bottle_grasp.grasp.q.tolist()


@pytest.mark.parametrize("obj", [make_object("box", width=0.5, depth=0.4, height=0.45),
                                 make_object("sphere", radius=0.006)], ids=["too_large", "too_small"])
@pytest.mark.parametrize("fallback", [False, True], ids=["library_alone", "with_fallback"])
def test_object_outside_the_hands_range_is_never_a_silent_success(serial_library, obj, fallback, monkeypatch):
    calls = _short_fallback_plan(monkeypatch)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            r = gm.grasp(obj, library=serial_library, fallback=fallback)
        except NoLibraryGraspError as exc:
            assert not fallback and exc.candidates and "force closed" in str(exc)
        else:
            assert not r.success
            assert (r.fallback is not None) == (fallback and len(calls) == 1)
    assert any(issubclass(w.category, GraspabilityWarning) for w in caught)


def _short_fallback_plan(monkeypatch):
    """The fallback's planner with 4 chains x 30 steps (a test's time); records its calls."""
    from graspmoduli.pipeline import grasping
    from graspmoduli.pipeline import library as lib_mod

    calls, real = [], grasping.plan

    def short(*args, **kw):
        calls.append(kw)
        return real(*args, **{**kw, "chains": 4, "iters": 30})

    monkeypatch.setattr(lib_mod, "plan", short)
    return calls


def test_no_prototype_grasp_falls_back_to_planning(serial_library, monkeypatch, tmp_path):
    """No tried prototype's grasp settles: `grasp` plans on the same estimate (with the same verify touches) and says
    so; with fallback off it raises NoLibraryGraspError, as before, and plans nothing."""
    from graspmoduli.pipeline import library as lib_mod

    calls = _short_fallback_plan(monkeypatch)
    real = lib_mod.carry_nearest

    def nothing_settles(*args, **kw):
        _, tried, ranked, t = real(*args, **kw)
        return None, tried, ranked, t

    monkeypatch.setattr(lib_mod, "carry_nearest", nothing_settles)
    obj = make_object("sphere")
    with pytest.raises(NoLibraryGraspError):
        gm.grasp(obj, library=serial_library, physics=False, fallback=False)
    out = tmp_path / "cli"
    code = main(["grasp", "--object", "sphere", "--library", str(serial_library), "--no-fallback", "--no-physics",
                 "--out", str(out)])
    assert code == 1 and json.loads((out / "metrics.json").read_text())["reason"].startswith("no grasp of the")
    assert calls == []
    r = gm.grasp(obj, library=serial_library, physics=False, verify_touches=1)
    assert len(calls) == 1 and calls[0]["verify_touches"] == 1 and calls[0]["seed"] == 0
    assert r.fallback is not None and r.transfer is None and r.prototype is None
    assert r.grasp is r.fallback.grasp and r.verdicts == r.fallback.verdicts and r.grasp.extra["library_fallback"]
    assert r.timings["fallback_plan_s"] > 0 and r.timings["after_sensing_s"] >= r.timings["fallback_plan_s"]
    assert "library fallback" in r.summary() and "planned from scratch" in r.summary()
    files = r.save(tmp_path / "out")
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["made_by"] == "plan (library fallback)" and m["prototype"] is None and m["candidates"] == r.candidates
    assert m["fallback"]["library_best"] is None and m["fallback"]["planner"] == r.fallback.planner
    assert m["success"] == r.success and (tmp_path / "out" / files["grasp"]).exists()
    assert (tmp_path / "out" / "grasp.glb").stat().st_size > 0


def test_a_library_grasp_not_force_closed_falls_back_and_one_that_is_does_not(serial_library, monkeypatch):
    import dataclasses

    from graspmoduli.pipeline import library as lib_mod

    calls = _short_fallback_plan(monkeypatch)
    obj = make_object("bottle")
    r = gm.grasp(obj, library=serial_library, seed=3, physics=False, verify_touches=0)
    assert r.estimate_success and r.fallback is None and calls == []  # force closed: the library's grasp stands
    real = lib_mod.transfer_result
    monkeypatch.setattr(lib_mod, "transfer_result",
                        lambda *a, **k: dataclasses.replace(real(*a, **k), estimate_success=False))
    r = gm.grasp(obj, library=serial_library, seed=3, physics=False, verify_touches=0)
    assert len(calls) == 1 and r.fallback is not None and r.prototype is None
    m = r.to_json()
    best = m["fallback"]["library_best"]
    assert best["estimate_success"] is False and best["verification"] is None and m["transfer"] is None
    proto = next(p for p in gm.GraspLibrary.load(serial_library).prototypes if p.name == best["prototype"])
    assert best["grasp_type"] == proto.grasp_info[best["prototype_grasp"]]["grasp_type"]
    r = gm.grasp(obj, library=serial_library, seed=3, physics=False, verify_touches=0, fallback=False)
    assert r.fallback is None and not r.estimate_success and r.prototype is not None and len(calls) == 1


def test_bad_arguments(serial_library, monkeypatch):
    with pytest.raises(InvalidArgumentError, match="tries"):
        gm.grasp("box", library=serial_library, tries=0)
    with pytest.raises(InvalidArgumentError, match="touch_rule"):
        gm.grasp("box", library=serial_library, touch_rule="nearest")
    with pytest.raises(InvalidArgumentError, match="verify_touches"):
        gm.grasp("box", library=serial_library, verify_touches=1.5)
    with pytest.raises(InvalidArgumentError, match="touches already"):
        gm.grasp(gm.reconstruct("box", touches=1), library=serial_library, touch_rule="grasp_variance")
    import graspmoduli.pipeline.library as pl

    def no_sensing(*a, **k):
        raise AssertionError("sensed before the touch rule was checked")

    monkeypatch.setattr(pl, "reconstruct", no_sensing)
    with pytest.raises(InvalidArgumentError, match="shape task"):  # refused before any sensing
        gm.grasp("box", library=serial_library, touch_rule="touch_ppo.zip")
    with pytest.raises(InvalidArgumentError, match="not found"):
        gm.grasp("box", library=serial_library, touch_rule="no_such_policy.zip")


def test_touches_chosen_for_the_grasp(serial_library):
    r = gm.grasp(make_object("bottle"), library=serial_library, seed=3, physics=False, touches=3,
                 touch_rule="grasp_variance", verify_touches=0)
    t = r.touch_choice
    assert t["rule"] == "grasp_variance" and t["touches"] == 3 and len(t["touched"]) == 3
    assert len(set(t["touched"])) == 3  # each touch goes somewhere new for the grasp
    assert r.reconstruction.strategy == "grasp_variance" and r.reconstruction.touches == 3
    assert r.reconstruction.observation.n_haptic == 3 - t["misses"]
    assert r.timings["touch_choice_s"] > 0
    assert r.to_json()["touches"]["chosen_for"] == t
    p = gm.grasp(make_object("bottle"), library=serial_library, seed=3, physics=False, touches=2,
                 touch_rule="grasp_ppo", verify_touches=0)  # the shipped policy trained for the grasp task
    assert p.touch_choice["rule"] == "grasp_ppo" and len(p.touch_choice["touched"]) == 2
    assert p.reconstruction.strategy == "grasp_ppo"


def test_cli_grasp_and_library_info(serial_library, tmp_path, capsys):
    code = main(["grasp", "--object", "box", "--library", str(serial_library), "--out", str(tmp_path / "g"),
                 "--no-physics", "--no-fallback"])  # (the fallback: test_no_prototype_grasp_falls_back_to_planning)
    out = capsys.readouterr().out
    assert code in (0, 1) and "library grasp" in out and "from prototype" in out
    assert (tmp_path / "g" / "metrics.json").exists()
    assert main(["library", "info", str(serial_library)]) == 0
    info = capsys.readouterr().out
    assert "prototypes" in info and " from " in info  # each grasp's type and approach, e.g. "precision from above"
    assert " 1 grasps " not in info
    assert main(["library", "info", str(tmp_path / "nothing")]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a grasp library" in err


def test_cli_library_add_extends_a_copy(serial_library, tmp_path, capsys):
    import shutil

    from graspmoduli.library import GraspLibrary

    lib = shutil.copytree(serial_library, tmp_path / "lib")
    before = len(GraspLibrary.load(lib))
    code = main(["library", "add", str(lib), "--object", "cylinder", "--chains", "8", "--iters", "40"])
    out = capsys.readouterr().out
    after = GraspLibrary.load(lib)
    if code == 0:
        assert len(after) == before + 1 and after.prototypes[-1].name == "added:cylinder"
        assert all(g["physics"]["success"] for g in after.prototypes[-1].grasp_info)
    else:  # nothing held: nothing written
        assert code == 1 and "nothing added" in out and len(after) == before
