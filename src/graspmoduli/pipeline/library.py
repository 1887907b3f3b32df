"""The pipeline's library step: a grasp for a new object from the nearest prototypes of a grasp library."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

from graspmoduli._defaults import (
    CARRY_RETRY_UNTIL,
    GRASP_RISK_SAMPLES,
    GRASP_SPREAD_WEIGHT,
    GRASP_VERIFY_TOUCHES,
    VERIFY_SIDE_CLOSINGS,
)
from graspmoduli.errors import GraspModuliError, InvalidArgumentError
from graspmoduli.hands.hand import Hand
from graspmoduli.hands.registry import load_hand
from graspmoduli.library.matching import CARRY_TEXELS, aim_at_first_grasp, built_steps, carry_nearest
from graspmoduli.objects.model import ObjectModel
from graspmoduli.pipeline.grasping import _physics, _risk, plan, transfer_result
from graspmoduli.pipeline.results import LibraryGraspResult, Reconstruction
from graspmoduli.pipeline.sensing import as_object, reconstruct
from graspmoduli.planning.criteria import check_graspable

__all__ = ["NoLibraryGraspError", "grasp"]

Progress = Callable[[int, int, str], None]


class NoLibraryGraspError(GraspModuliError):
    """None of the prototypes tried has a grasp that stays force closed once settled on the new object's path.

    ``candidates`` holds one record per prototype tried (the same as :attr:`LibraryGraspResult.candidates`).
    """

    def __init__(self, message: str, candidates: list[dict]) -> None:
        super().__init__(message)
        self.candidates = candidates


def _touches_for_the_grasp(lib, hand: Hand, obj: ObjectModel, strategy, rule: str, touches: int, seed: int, table,
                           tries: int, steps: dict, risk: dict):
    """See the object once, aim an explorer at the nearest prototypes' best grasp carried onto the view alone
    (:func:`~graspmoduli.library.aim_at_first_grasp`) and make ``touches`` probe touches chosen by ``strategy`` for
    that grasp; the reconstruction with those touches and the touches' record (``rule`` as given)."""
    from graspmoduli.exploration import TouchExplorer

    t0 = time.perf_counter()
    explorer = TouchExplorer(obj, touches=max(int(touches), 1), seed=seed)
    t_sense = time.perf_counter() - t0
    first = reconstruct(obj, observation=explorer.observation)
    aimed = aim_at_first_grasp(explorer, lib, hand, first.surface, table, tries=tries, steps=steps, objective_kw=risk)
    record = {"rule": rule, "touches": 0, "first_grasp": None}
    if aimed is not None and touches:
        strategy.reset(seed)
        for _ in range(int(touches)):
            explorer.touch(strategy.choose(explorer))
        record.update(touches=int(touches), touched=list(explorer.touched), misses=explorer.misses,
                      first_grasp={"prototype": aimed[0], "quality": aimed[1]})
    rec = reconstruct(obj, observation=explorer.observation_with_touches())
    rec = dataclasses.replace(rec, touches=int(touches), strategy=strategy.name,
                              timings={**rec.timings, "sense_s": t_sense})
    return rec, record


def grasp(obj: Reconstruction | ObjectModel | str | Path, *, library=None, hand: str | Hand | None = None,
          touches: int = 5, seed: int = 0, tries: int = 2, physics: bool = True,
          verify_touches: int = GRASP_VERIFY_TOUCHES, spread_weight: float = GRASP_SPREAD_WEIGHT,
          kappa: float = 0.0, risk_samples: int = GRASP_RISK_SAMPLES, rank_by_posterior: bool = False,
          touch_rule: str = "random", fallback: bool = True, carry_texels: str | None = None,
          side_closings: int = VERIFY_SIDE_CLOSINGS, progress: Progress | None = None) -> LibraryGraspResult:
    """A grasp for ``obj`` from a grasp library, in seconds instead of a plan from scratch.

    The object is seen once and touched ``touches`` times (seed ``seed``; or a given reconstruction is used), its GP
    mean is embedded (:func:`~graspmoduli.library.embed`) and the library's prototypes ranked by distance. The
    nearest prototype is rotated onto it, and its grasps (each held in MuJoCo on the prototype) carried as one batch
    along γ(t) from the prototype's estimate to the object's (:func:`~graspmoduli.library.carry`, with the steps and
    iterations the library was built with); the best at
    t = 1 (force closed on the estimate first, then the highest Q) is kept. If none is force closed on the
    estimate, the next prototype is tried, up to ``tries`` prototypes, and the best of all is returned. ``physics``
    checks it in MuJoCo on the true mesh (the primary verdict).

    ``fallback``: when no tried prototype gives a grasp force closed on the estimate (after the verify touches, where
    they run), a grasp is planned from scratch on the estimate the touches were made on — the view and the probe
    touches, not the library grasp's verify touches — (:func:`~graspmoduli.plan`, the planner's defaults and seed
    ``seed``, with the same verify touches and uncertainty terms) and returned instead, whatever its own verdict,
    recorded as :attr:`LibraryGraspResult.fallback` beside the library's best attempt (slower: the planner's time is
    added). Off: such an object raises :class:`NoLibraryGraspError` when no prototype's grasp even settles, else the
    library's best grasp is returned with its failed verdict.

    ``verify_touches`` (N > 0): before the grasp is committed the hand closes at it on the real object, up to N
    times; each disagreement between felt and predicted contacts updates the estimate and carries the grasp onto
    it (:func:`~graspmoduli.planning.verify_grasp`); in each round whose fingers disagree the hand also closes
    ``side_closings`` times beside the grasp (:func:`~graspmoduli.planning.verify.close_beside`: the palm moved
    10 mm across the closing or along the approach), and what those closings feel joins the update.
    ``spread_weight`` and ``kappa``: the objective's uncertainty
    terms (:class:`~graspmoduli.planning.HandGraspObjective`'s ``w_spread`` and ``kappa``) on the carry and the
    verify rounds (0: the mean shape's objective). ``risk_samples`` K > 0: the final grasp's probability of force
    closure and lower Q quantile over K joint posterior samples of the estimate are reported (seed ``seed``;
    :func:`~graspmoduli.planning.posterior.posterior_quality`); with ``rank_by_posterior`` they also rank each
    prototype's batch after the success rule (off by default: on the held-out benchmark it held one object fewer).

    ``touch_rule`` chooses the ``touches`` probe touches: ``"random"`` (random approach rays), ``"max_variance"``
    (the highest posterior variance on the estimate, :class:`~graspmoduli.exploration.MaxVarianceStrategy`), or
    for the grasp that will be executed — a first grasp is carried onto the view alone and the touches go where they
    remove the most variance at its contacts (``"grasp_variance"``), or, privileged, where a simulated touch brings
    the estimate nearest the real surface at them (``"grasp_oracle"``, a reference, not for a robot), or where a
    policy trained for that task in the touch environment (``task="grasp"``) sends them (``"grasp_ppo"``, the shipped
    one, or a policy ``.zip``). The time of that first grasp and of choosing the touches counts after sensing.

    ``carry_texels``: the pad texels each prototype grasp settles with before it is carried, ``"own"`` (those of
    its grasp type) or ``"nearest"`` (:data:`~graspmoduli.library.CARRY_TEXELS`); None: as the library was built
    (its coverage was measured that way).

    Args:
        library: a :class:`~graspmoduli.library.GraspLibrary`, a library folder, or None (the shipped library).

    Raises:
        LibraryError: the library is missing, of another format version, or empty.
        NoLibraryGraspError: (``fallback`` off) no tried prototype's grasp stayed force closed once settled on the
            object's path.
        InvalidArgumentError: ``tries`` < 1, a hand the library's grasps are not for, an unknown touch rule (or a
            policy file that cannot be loaded, or one trained for the shape task) or ``carry_texels``.
    """
    from graspmoduli.library import GraspLibrary

    if int(tries) != tries or tries < 1:
        raise InvalidArgumentError(f"tries must be a positive integer; received {tries!r}")
    if carry_texels is not None and carry_texels not in CARRY_TEXELS:
        raise InvalidArgumentError(f"carry_texels must be one of {', '.join(CARRY_TEXELS)} or None; "
                                   f"received {carry_texels!r}")
    risk = _risk(verify_touches, spread_weight, kappa, risk_samples, rank_by_posterior, side_closings)
    lib = library if isinstance(library, GraspLibrary) else GraspLibrary.load(library)
    hand = load_hand(hand)
    lib.prototypes[0].grasps.check_hand(hand)
    object_model = obj.object if isinstance(obj, Reconstruction) else as_object(obj)
    check_graspable(object_model)
    rules = ("random", "max_variance", "grasp_variance", "grasp_oracle", "grasp_ppo")
    touch_rule = str(touch_rule)
    if touch_rule not in rules and not touch_rule.endswith(".zip"):
        raise InvalidArgumentError(f"touch_rule must be one of {', '.join(rules)} or a policy .zip trained for the "
                                   f"grasp task; received {touch_rule!r}")
    if isinstance(obj, Reconstruction) and touch_rule != "random":
        raise InvalidArgumentError("a given reconstruction has its touches already; touch_rule needs an object")
    if isinstance(obj, Reconstruction) and obj.shape_model != "gp":
        raise InvalidArgumentError(f"the grasp library compares and carries GP estimates; received a reconstruction "
                                   f"with the {obj.shape_model} shape model (reconstruct with the gp shape model)")
    strategy = None
    if touch_rule not in ("random", "max_variance"):  # touches for the grasp: the rule or policy, before any sensing
        from graspmoduli.exploration import make_strategy

        strategy = make_strategy(touch_rule, seed=seed)
        if getattr(strategy, "task", "shape") != "grasp":
            raise InvalidArgumentError(f"touch rule {touch_rule!r} is a policy for the shape task, not for a grasp; "
                                       "use grasp_ppo or a policy trained with --task grasp")
        if getattr(strategy, "n_directions", 48) != 48:
            raise InvalidArgumentError(f"touch rule {touch_rule!r} was trained with {strategy.n_directions} candidate "
                                       "touches; grasp's explorer has 48")
    rec = obj if isinstance(obj, Reconstruction) else None
    if rec is None and touch_rule in ("random", "max_variance"):
        rec = reconstruct(object_model, touches=touches, seed=seed, strategy=touch_rule)
    table = object_model.table_height
    steps = built_steps(lib)  # carry as the build did: its coverage is measured with these
    if carry_texels is not None:
        steps["own_texels"] = carry_texels == "own"
    # the carry keeps its batch's highest-Q success; ranked by the posterior another may be kept: retry them all
    steps["retry_until"] = "all" if rank_by_posterior else CARRY_RETRY_UNTIL
    t_touch = 0.0
    touch_record = None
    if strategy is not None:  # touches chosen for the grasp: a first grasp on the view alone
        t_a = time.perf_counter()
        rec, touch_record = _touches_for_the_grasp(lib, hand, object_model, strategy, touch_rule, touches, seed, table,
                                                   tries, steps, risk)
        # the first grasp and the choice of the touches; the view and the final fit are counted as usual
        t_touch = time.perf_counter() - t_a - rec.timings.get("sense_s", 0.0) - rec.timings.get("fit_s", 0.0)
    t0 = time.perf_counter()
    # the bar's stages: each prototype tried, then the verify touches, then the physics check
    stages = int(tries) + bool(verify_touches) + bool(physics)

    def stage(done: int, what: str) -> None:
        if progress is not None:
            progress(done, stages, what)

    best, tried, ranked, t_rank = carry_nearest(lib, hand, rec.surface, rec.observation, table, tries, steps, risk,
                                                None if progress is None else (lambda n, _, what: stage(n, what)))
    result, proto = None, None
    if best is None and not fallback:
        raise NoLibraryGraspError(
            f"no grasp of the {len(tried)} nearest prototypes ({', '.join(r['prototype'] for r in tried)}) stayed "
            f"force closed on {object_model.name}'s estimate; try `graspmoduli plan`, or --tries {len(ranked)}",
            tried)
    if best is not None:
        _, c, proto = best
        source = ObjectModel(name=f"prototype {proto.name}", mesh=proto.object.mesh.copy().apply_transform(c.T_align),
                             params=proto.object.params, source=f"grasp library {lib.meta.get('name')}")
        if verify_touches:
            stage(int(tries), f"{proto.name}'s grasp carried; checking it by touch (up to {int(verify_touches)} "
                              "closings at it)")
        settings = {**steps, "method": "lbfgs", "track": True, "warm_start": True, "seed": seed,
                    "verify_touches": int(verify_touches), "side_closings": int(side_closings),
                    "spread_weight": float(spread_weight),
                    "kappa": float(kappa), "risk_samples": int(risk_samples),
                    "rank_by_posterior": bool(rank_by_posterior)}
        result = transfer_result(hand, c.path, c.trace, c.x0, source, object_model, table, settings, t0, 0.0,
                                 physics=False, made_by="library", source_made_by="library",
                                 verify_touches=verify_touches, side_closings=side_closings, objective_kw=risk,
                                 risk_samples=risk_samples,
                                 rank_by_posterior=rank_by_posterior, start_texels=c.trace[0].texels,
                                 extra={"prototype": proto.name, "library": f"{lib.meta.get('name')} "
                                                                            f"v{lib.meta.get('version')}"})
        row = int(c.rows[result.chosen_candidate])  # the prototype's grasp this one was carried from
        result.grasp.extra.update(prototype_grasp=row,
                                  grasp_type=proto.grasp_info[row].get("grasp_type", "three_finger"))
    planned = None
    t_fallback = time.perf_counter()
    if fallback and (result is None or not result.estimate_success):  # the library has no grasp for it: plan one
        if progress is not None:
            progress(len(tried), len(tried) + 1, "no prototype's grasp is force closed: planning from scratch")
        planned = plan(rec, hand=hand, seed=seed, physics=False, verify_touches=verify_touches,
                       side_closings=side_closings,
                       spread_weight=spread_weight, kappa=kappa, risk_samples=risk_samples, progress=progress)
        planned.grasp.extra["library_fallback"] = True
    t_done = time.perf_counter()
    chosen = planned if planned is not None else result
    if physics and planned is None:
        stage(stages - 1, "checking the grasp in MuJoCo on the true mesh")
    sim = _physics(chosen.grasp, object_model) if physics else None
    t_phys = time.perf_counter()
    if planned is not None:
        planned = dataclasses.replace(planned, physics=sim)
    else:
        result = dataclasses.replace(result, physics=sim)
    verify_s = 0.0 if result is None else result.timings.get("verify_time_s", 0.0)  # the library grasp's rounds
    timings = {"sense_s": rec.timings.get("sense_s"), "fit_s": rec.timings.get("fit_s"),
               "embed_and_rank_s": t_rank - t0, "transfers_s": sum(r["seconds"] for r in tried),
               "touch_choice_s": t_touch,  # the fallback plan's time includes its own verify rounds
               "fallback_plan_s": t_done - t_fallback if planned is not None else 0.0,
               "after_sensing_s": t_done - t0 + rec.timings.get("fit_s", 0.0) + t_touch, "physics_s": t_phys - t_done,
               "verify_s": verify_s}
    meta = {"name": lib.meta.get("name"), "version": lib.meta.get("version"), "path": str(lib.path),
            "prototypes": len(lib), "grasps": lib.n_grasps}
    return LibraryGraspResult(result, rec, meta, None if planned is not None else proto.name, tried, timings, seed,
                              touch_record, planned)
