"""The pipeline's grasp steps: plan a grasp from scratch, transfer a grasp to a new shape.

Both report every grasp three ways (:class:`~graspmoduli.pipeline.results.GraspVerdicts`): against the
estimated surface the optimiser saw (``estimate_success``: Q > 0, residual < 2 mm and penetration < 2 mm,
:data:`~graspmoduli.planning.criteria.SUCCESS_RULE`), against the true mesh's geometry (``true_mesh``: the
same rule with the mesh's contacts, normals, centre of mass and radius;
:func:`~graspmoduli.planning.criteria.true_mesh_score`), and in physics (``physics``: the MuJoCo protocol of
:func:`~graspmoduli.validate` on the true mesh, ``physics=True`` by default). The primary verdict
``success`` is the physics one — whether the grasp holds the real object — or, without physics, the true
mesh's.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from graspmoduli._defaults import VERIFY_SIDE_CLOSINGS
from graspmoduli.errors import InvalidArgumentError
from graspmoduli.hands.grasp import HandGrasp
from graspmoduli.hands.hand import Hand, in_hand_order
from graspmoduli.hands.registry import load_hand
from graspmoduli.objects.model import ObjectModel
from graspmoduli.pipeline.results import PlanResult, Reconstruction, TransferResult, texels_json
from graspmoduli.pipeline.sensing import as_object, check_shape_model, fit_pair, reconstruct
from graspmoduli.planning.criteria import best_candidate, check_graspable, succeeded, true_mesh_score
from graspmoduli.planning.objective import COM_RESOLUTION, objective_on
from graspmoduli.planning.planner import plan_grasp, resolve_grasp_types
from graspmoduli.planning.posterior import posterior_quality
from graspmoduli.planning.transfer import HandStep, check_tracking, nearest_texels, transfer_hand
from graspmoduli.planning.verify import VERIFY_TOLERANCE, check_side_closings, verify_grasp
from graspmoduli.surfaces.geometry import path_grid_values, surface_functions, surface_grid_values, volume_centroid
from graspmoduli.surfaces.paths import ShapePath

__all__ = ["GIVEN_GRASP_TOLERANCE", "grasp_fingers", "grasp_texels", "plan", "transfer"]

Progress = Callable[[int, int, str], None]

#: how far (metres) a given grasp's contacts may be from the estimated source surface before the settle on
#: it: a grasp planned on another estimate of the same object is millimetres off, not centimetres
GIVEN_GRASP_TOLERANCE = 0.01


def _planner_info(info: dict) -> dict:
    """The planner's info for metrics.json: without the candidate grasps (their number is ``chains_successful``)."""
    return {k: v for k, v in info.items() if k not in ("candidates", "candidate_texels")}


def grasp_fingers(grasp: HandGrasp, hand: Hand) -> list[str]:
    """The fingers a grasp makes contact with, in the hand's order: recorded by the planner and the transfer
    (``extra["fingers"]``); a grasp without the record (an earlier grasp.json) is taken to touch with every finger
    when it has one contact per finger (or none recorded).

    Raises:
        InvalidArgumentError: fingers the hand does not have, or as many fingers as contacts neither recorded
            nor implied.
    """
    k = grasp.contacts.shape[1]
    fingers = grasp.extra.get("fingers")
    if fingers is None:
        if k not in (0, len(hand.fingers)):
            raise InvalidArgumentError(f"the grasp has {k} contacts and does not say which fingers make them "
                                       f"(a 'fingers' list of the {hand.name}'s {', '.join(hand.fingers)})")
        return list(hand.fingers)
    if (not isinstance(fingers, list) or any(f not in hand.fingers for f in fingers)
            or len(set(fingers)) != len(fingers) or k not in (0, len(fingers))):
        raise InvalidArgumentError(f"the grasp's fingers {fingers!r} do not match the {hand.name}'s fingers "
                                   f"{list(hand.fingers)} and its {k} contacts")
    return in_hand_order(hand, fingers)


def grasp_texels(grasp: HandGrasp, hand: Hand) -> dict[str, tuple[str, int]] | None:
    """The pad texels that make a planned grasp's contacts (``extra["contact_texels"]``, in the hand's finger order),
    or None where the grasp does not record them (the transfer then picks the texels nearest the surface).

    Raises:
        InvalidArgumentError: a record that names unknown fingers or pads, or texels out of range.
    """
    rec = grasp.extra.get("contact_texels")
    if rec is None:
        return None
    pads = {p.name: p for p in hand.pads}
    fingers = grasp_fingers(grasp, hand)
    try:
        out = {f: (str(rec[f][0]), int(rec[f][1])) for f in fingers}
        ok = (set(rec) == set(fingers) and all(p in pads and 0 <= i < pads[p].points.shape[0]
                                                and p in hand.finger_pads(f) for f, (p, i) in out.items()))
    except (KeyError, TypeError, ValueError, IndexError):
        ok = False
    if not ok:
        raise InvalidArgumentError(f"the grasp's contact_texels {rec!r:.120} do not name a pad texel of each of its "
                                   f"fingers {fingers}")
    return out



def _true_score(hand: Hand, obj: ObjectModel, x: torch.Tensor, contacts: torch.Tensor):
    T, q = hand.split_state(x[:1].detach())
    return true_mesh_score(hand, obj.mesh, T, q, contacts.detach().numpy())


def _physics(grasp: HandGrasp, obj: ObjectModel):
    """The MuJoCo protocol (default numbers) for the grasp on the true mesh, or None for a hand without a model."""
    from graspmoduli.sim import SIM_HANDS, validate_grasp

    if grasp.hand not in SIM_HANDS:
        return None
    return validate_grasp(obj.mesh, grasp.T_world_palm[0].numpy(), grasp.q[0].numpy())


def _verify(hand: Hand, surface, step, obj: ObjectModel, touches: int, table: float | None,
            objective_kw: dict | None, fingers=None, side_closings: int = 0):
    """:func:`~graspmoduli.planning.verify_grasp` on the real ``obj`` and its record for metrics and trace."""
    t0 = time.perf_counter()
    fingers = in_hand_order(hand, fingers)
    v = verify_grasp(hand, surface, step, obj.mesh, touches=touches, table_height=table, fingers=fingers,
                     side_closings=side_closings, **(objective_kw or {}))
    record = {"touches": v.touches, "budget": int(touches), "agreed": v.agreed, "fingers": fingers,
              "side_closings": int(side_closings),
              "tolerance_mm": VERIFY_TOLERANCE * 1e3, "rounds": [r.to_json() for r in v.rounds],
              "seconds": time.perf_counter() - t0,
              "rule": "the hand closes at the grasp on the real object; each finger's predicted contact texel must "
                      "stop within its travel and the fired texels' reach of the prediction, "
                      f"{VERIFY_TOLERANCE * 1e3:g} mm in all, else the estimate is updated with the touch and the "
                      "grasp carried onto it along (1 - t) m_old + t m_new"}
    return v, record


def _posterior(surface, bounds: np.ndarray, contacts: torch.Tensor, samples: int, seed: int):
    """:func:`~graspmoduli.planning.posterior.posterior_quality` of a batch's contacts on ``surface`` (None when
    ``samples`` is 0), with the same centre of mass as the objective's."""
    if not samples:
        return None
    z, rho = volume_centroid(surface_functions(surface)[0], bounds, COM_RESOLUTION,
                             surface_grid_values(surface, bounds, COM_RESOLUTION))
    return posterior_quality(surface, contacts, z, rho, samples=samples, seed=seed)


def _risk(verify_touches: int, spread_weight: float, kappa: float, risk_samples: int = 0,
          rank_by_posterior: bool = False, side_closings: int = 0, shape_model: str = "gp") -> dict:
    """Check the uncertainty options; the objective's keywords for them. They need the GP's posterior (its variance,
    samples, rank-k update): on a parametrised ``shape_model``, a mean shape only, any of them is refused."""
    check_side_closings(side_closings)
    if rank_by_posterior and not risk_samples:
        raise InvalidArgumentError("rank_by_posterior needs risk_samples > 0 (the posterior samples it ranks by)")
    for name, v in (("verify_touches", verify_touches), ("risk_samples", risk_samples)):
        if int(v) != v or v < 0:
            raise InvalidArgumentError(f"{name} must be a non-negative integer; received {v!r}")
    for name, v in (("spread_weight", spread_weight), ("kappa", kappa)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise InvalidArgumentError(f"{name} must be a finite number >= 0; received {v!r}")
    used = [n for n, v in (("verify touches", verify_touches), ("a spread weight", spread_weight), ("kappa", kappa),
                           ("risk samples", risk_samples)) if v]
    if shape_model != "gp" and used:
        raise InvalidArgumentError(f"{', '.join(used)} need the GP's posterior; the {shape_model} shape model is a "
                                   "mean shape only (use the gp shape model, or leave them off)")
    return {k: float(v) for k, v in (("w_spread", spread_weight), ("kappa", kappa)) if v}


def _shape_model_of(shape_model: str | None, *given) -> str:
    """The shape model of a job: ``shape_model`` (default ``"gp"``), or the given reconstructions' own, which must agree
    with it and with each other."""
    if shape_model is not None:
        check_shape_model(shape_model)
    own = {g.shape_model for g in given if isinstance(g, Reconstruction)}
    if len(own) > 1 or (own and shape_model is not None and shape_model not in own):
        raise InvalidArgumentError(f"the shape models disagree: {', '.join(sorted(own | {shape_model} - {None}))} "
                                   "(a reconstruction keeps the model it was fitted with)")
    return next(iter(own)) if own else (shape_model or "gp")


def _table(*objs: ObjectModel) -> float | None:
    """The table plane the hand must stay above: None if any object has none."""
    heights = [o.table_height for o in objs]
    return None if any(h is None for h in heights) else max(heights)


def plan(reconstruction: Reconstruction | ObjectModel | str | Path, *, hand: str | Hand | None = None,
         chains: int = 16, iters: int = 100, seed: int | None = None, touches: int = 5, physics: bool = True,
         verify_touches: int = 0, spread_weight: float = 0.0, kappa: float = 0.0, risk_samples: int = 0,
         grasp_types=None, side_closings: int = VERIFY_SIDE_CLOSINGS, shape_model: str | None = None,
         progress: Progress | None = None) -> PlanResult:
    """Plan a grasp from scratch on a reconstructed surface (simulated annealing + L-BFGS refinement).

    Args:
        reconstruction: from :func:`~graspmoduli.reconstruct` (an object or name is reconstructed with
            ``touches`` random touches and ``seed``, after the graspability check, fitted with ``shape_model``:
            ``"gp"`` (default), or a parametrised shape ``"sph"``, ``"cyl"``, ``"rev"``; a reconstruction has its
            own, and a ``shape_model`` that differs from it is refused).
        hand: the hand (default the SDH).
        chains, iters: annealing chains and steps.
        seed: seeds the planner (default the reconstruction's seed).
        physics: check the grasp in MuJoCo on the true mesh (the primary verdict; ≈ 1 s, more the first time a
            non-convex mesh is decomposed).
        verify_touches: up to this many touches at the planned grasp on the real object before it is committed
            (:func:`~graspmoduli.planning.verify_grasp`; 0: none).
        side_closings: in each verify round whose fingers disagree, this many more closings beside the grasp (0-4;
            :func:`~graspmoduli.planning.verify.close_beside`), whose contacts join the update.
        spread_weight, kappa: the objective's uncertainty terms (``w_spread``, ``kappa`` of
            :class:`~graspmoduli.planning.HandGraspObjective`; 0: the mean shape's objective).
        risk_samples: K > 0 reports the grasp's probability of force closure and lower Q quantile over K joint
            posterior samples of its estimate (:func:`~graspmoduli.planning.posterior.posterior_quality`, seed
            ``seed``).
        grasp_types: the grasp types searched (names of the hand's :attr:`~graspmoduli.hands.SDH.grasp_types`;
            None: all of them); the grasp records its type and fingers (``grasp.extra``).

    Raises:
        InvalidArgumentError: ``chains`` or ``iters`` < 1, an unknown hand or grasp type.
    """
    shape_model = _shape_model_of(shape_model, reconstruction)
    risk = _risk(verify_touches, spread_weight, kappa, risk_samples, side_closings=side_closings,
                 shape_model=shape_model)
    if int(chains) != chains or chains < 1 or int(iters) != iters or iters < 0:
        raise InvalidArgumentError(f"chains must be >= 1 and iters >= 0; received chains={chains!r}, iters={iters!r}")
    hand = load_hand(hand)
    resolve_grasp_types(hand, grasp_types, None)  # an unknown type is refused before any work
    obj = reconstruction.object if isinstance(reconstruction, Reconstruction) else as_object(reconstruction)
    check_graspable(obj)  # before any work: a mesh in other units is named now, not after the planning
    if not isinstance(reconstruction, Reconstruction):
        reconstruction = reconstruct(obj, touches=touches, seed=0 if seed is None else seed, shape_model=shape_model)
    seed = reconstruction.seed if seed is None else seed
    obj = reconstruction.object
    t0 = time.perf_counter()
    gp = reconstruction.surface
    x, o, info = plan_grasp(gp, gp.frame.bounds_world(), chains=chains, iters=iters, seed=seed, hand=hand,
                            grasp_types=grasp_types, progress=progress, table_height=obj.table_height, **risk)
    fingers = list(o.contact_texels)
    with torch.no_grad():
        terms = o.terms(x)
    q = float(o.quality(terms)[0])
    verification, surface = None, None
    if verify_touches:
        step = HandStep(1.0, x.detach(), np.array([q]), terms.signed_quality.detach().numpy(),
                        terms.contact_residual.numpy(), terms.penetration.numpy(), 0.0, terms, dict(o.contact_texels))
        v, verification = _verify(hand, gp, step, obj, verify_touches, obj.table_height, risk, fingers, side_closings)
        verification["true_residual_before_m"] = _true_score(hand, obj, x, terms.contacts[0]).residual_m
        x, terms, q, surface = v.step.x, v.step.terms, float(v.step.quality[0]), v.surface
    res, pen = float(terms.contact_residual[0]), float(terms.penetration[0])
    ok = bool(succeeded(q, res, pen))
    pq = _posterior(gp if surface is None else surface, gp.frame.bounds_world(), terms.contacts, risk_samples, seed)
    texels = o.contact_texels if surface is None else v.step.texels  # after verify carries: where they rolled to
    grasp = HandGrasp.from_state(hand, x, terms.contacts, terms.normals, [q], object=obj.name, made_by="plan",
                                 extra={"grasp_type": info["grasp_type"], "fingers": fingers,
                                        **({} if texels is None else {"contact_texels": texels_json(texels)})})
    true = _true_score(hand, obj, x, terms.contacts[0])
    sim = _physics(grasp, obj) if physics else None
    return PlanResult(grasp, ok, q, res, pen, true, reconstruction, hand, _planner_info(info),
                      time.perf_counter() - t0, seed, sim, verification, surface, None if pq is None else pq.to_json())


def _start_objective(hand: Hand, path, x0: torch.Tensor, table_height: float | None = 0.0, fingers=None,
                     texels=None):
    """The objective on S_0 with ``texels``, or else the texels of ``fingers`` (default all) nearest the surface at
    ``x0``; the centre-of-mass grid comes from the path's cached end grids (the ones the transfer itself uses)."""
    s0, bounds = path.at(0.0), path.frame.bounds_world()
    return objective_on(hand, s0, bounds, texels or nearest_texels(hand, s0, x0, fingers=fingers),
                        path_grid_values(path, bounds, COM_RESOLUTION)(0.0), table_height=table_height)


def transfer(source: PlanResult | Reconstruction | ObjectModel | str | Path,
             target: Reconstruction | ObjectModel | str | Path, *, grasp: HandGrasp | None = None,
             hand: str | Hand | None = None, steps: int = 20, method: str = "lbfgs", iters: int = 20,
             final_iters: int | None = None, track: bool | None = None, warm_start: bool = True, seed: int = 0,
             touches: int = 5, plan_attempts: int = 3, candidates: int = 1, physics: bool = True,
             verify_touches: int = 0, spread_weight: float = 0.0, kappa: float = 0.0, risk_samples: int = 0,
             rank_by_posterior: bool = False, grasp_types=None, side_closings: int = VERIFY_SIDE_CLOSINGS,
             shape_model: str | None = None, progress: Progress | None = None) -> TransferResult:
    """Carry a grasp from the source shape to the target shape along γ(t) = (1 − t)·m_source + t·m_target.

    Both reconstructions' observations are fitted again as one pair in a shared model frame (a GP pair, or with a
    parametrised shape model two shapes about one centre or axis); the grasp is
    settled on S_0 and then transferred by :func:`~graspmoduli.planning.transfer_hand` over ``steps`` equal steps
    in t, ``iters`` optimiser iterations per step and ``final_iters`` (default ``3 * iters``) at t = 1; ``track``
    (default: on for L-BFGS) stops each intermediate step once the grasp is back in the tracking region;
    ``warm_start`` (L-BFGS) starts each step from the previous step's curvature pairs.

    The source grasp: ``grasp`` if given, else the grasp of a :class:`PlanResult` ``source``; either must have its
    contacts within 1 cm of the estimated source surface (it may have been planned on another estimate of the
    object) and be force closed once settled on it. With neither (``source`` a reconstruction or an object) the
    source grasp is planned on S_0 with ``seed``; a plan that does not settle force closed (the planner's failure,
    not the transfer's) is planned again with seeds ``seed + 1000 k``, up to ``plan_attempts`` plans. With
    ``candidates = k > 1`` (planned source grasps only) up to k of the planner's successful chains are transferred
    as one batch and the best at t = 1 (successful first, then the highest Q) is returned. ``grasp_types``: the
    grasp types the source plan searches (as in :func:`plan`; default all of the hand's); a given grasp has its own.

    Objects or names given as ``source`` / ``target`` are reconstructed with ``touches`` random touches, seeds
    ``seed`` and ``seed + 1``, and ``shape_model`` (default ``"gp"``; a reconstruction given keeps its own, and the
    two must share one).
    With a parametrised shape (``"sph"``, ``"cyl"``, ``"rev"``) both are fitted with one centre (or axis) and the
    path is the straight line of their coefficients (:class:`~graspmoduli.surfaces.shape_spaces.CoefficientPath`):
    the seed's deformation in M^sph, M^cyl, M^rev. ``physics`` checks the final grasp in MuJoCo on the real target
    (the primary verdict). ``verify_touches``, ``side_closings``, ``spread_weight``, ``kappa`` and ``risk_samples`` as in
    :func:`plan` (the uncertainty terms act on the transfer and on the verify rounds' carries); ``rank_by_posterior`` ranks the
    candidates at t = 1 by their probability of force closure over the ``risk_samples`` after the success rule.

    Raises:
        InvalidArgumentError: bad settings, a grasp for another hand, or a source grasp (given, or every planned
            one) that is not force closed on the source.
    """
    shape_model = _shape_model_of(shape_model, source.reconstruction if isinstance(source, PlanResult) else source,
                                  target)
    risk = _risk(verify_touches, spread_weight, kappa, risk_samples, rank_by_posterior, side_closings, shape_model)
    if steps < 1:
        raise InvalidArgumentError(f"steps must be >= 1; received {steps}")
    track = method == "lbfgs" if track is None else track
    final_iters = 3 * iters if final_iters is None else final_iters
    if iters < 1 or final_iters < 1:
        raise InvalidArgumentError(f"iters and final_iters must be >= 1; received {iters} and {final_iters}")
    check_tracking(track, method)
    if plan_attempts < 1:
        raise InvalidArgumentError(f"plan_attempts must be >= 1; received {plan_attempts}")
    if int(candidates) != candidates or candidates < 1:
        raise InvalidArgumentError(f"candidates must be a positive integer; received {candidates!r}")
    hand = load_hand(hand if hand is not None or grasp is None else grasp.hand)
    if grasp_types is not None:
        if grasp is not None or isinstance(source, PlanResult):
            raise InvalidArgumentError("grasp_types chooses the types of the source grasp planned here; a given "
                                       "source grasp has its own")
        resolve_grasp_types(hand, grasp_types, None)  # an unknown type is refused before any work
    x_given, fingers, start_texels = None, None, None
    if grasp is not None:
        x_given, fingers, start_texels = grasp.state(hand)[:1], grasp_fingers(grasp, hand), grasp_texels(grasp, hand)
    elif isinstance(source, PlanResult):
        source.grasp.check_hand(hand)
        x_given, fingers = source.grasp.state(hand)[:1], grasp_fingers(source.grasp, hand)
        start_texels = grasp_texels(source.grasp, hand)
    src = source.reconstruction if isinstance(source, PlanResult) else source
    src_obj = src.object if isinstance(src, Reconstruction) else as_object(src)
    tgt_obj = target.object if isinstance(target, Reconstruction) else as_object(target)
    for o in (src_obj, tgt_obj):
        check_graspable(o)
    if not isinstance(src, Reconstruction):
        kernel = target.gp_kernel if isinstance(target, Reconstruction) else None
        src = reconstruct(src_obj, touches=touches, seed=seed, shape_model=shape_model, kernel=kernel or "thin_plate")
    if not isinstance(target, Reconstruction):
        target = reconstruct(tgt_obj, touches=touches, seed=seed + 1, shape_model=src.shape_model,
                             kernel=src.gp_kernel or "thin_plate")
    table = _table(src.object, target.object)
    t0 = time.perf_counter()
    path = fit_pair(src, target)
    bounds = path.frame.bounds_world()
    if x_given is not None:
        with torch.no_grad():
            res_given = float(_start_objective(hand, path, x_given, table, fingers).terms(x_given, with_quality=False)
                              .contact_residual[0])
        if res_given > GIVEN_GRASP_TOLERANCE:
            raise InvalidArgumentError(
                f"the given source grasp is not force closed on the source surface: its contacts are up to "
                f"{res_given * 1000:.0f} mm from it (at most {GIVEN_GRASP_TOLERANCE * 1000:.0f} mm); plan one with "
                "`graspmoduli plan` or omit --grasp")
    ts = np.linspace(0.0, 1.0, steps + 1)
    t_plan, failed_plans, planned = 0.0, [], None
    x0 = x_given
    for attempt in range(1 if x_given is not None else plan_attempts):
        if x_given is None:
            x0, _, info = plan_grasp(path.at(0.0), bounds, seed=seed + 1000 * attempt, hand=hand,
                                     progress=progress, table_height=table, grasp_types=grasp_types)
            fingers, start_texels = info.get("fingers"), None
            if "candidate_texels" in info and info["candidates"].shape[0]:
                start_texels = info["candidate_texels"][0]
            if candidates > 1 and info["candidates"].shape[0] > 1:  # the candidates with the best one's fingers
                same = [i for i, t in enumerate(info["candidate_texels"]) if list(t) == list(fingers)]
                x0 = info["candidates"][torch.tensor(same[:candidates])]
                start_texels = [info["candidate_texels"][i] for i in same[:candidates]]
                if len(start_texels) == 1:
                    start_texels = start_texels[0]
            planned = _planner_info(info)
        # the settle starts from the planner's own contact points where known, else from the texels nearest S_0
        keep = start_texels is not None
        t_plan = time.perf_counter() - t0
        trace = transfer_hand(path, x0, ts[:1], method=method, iters=iters, hand=hand,  # settle on S_0 first
                              table_height=table, texels=start_texels, fingers=fingers, keep_start_texels=keep)
        first = trace[0]
        closed = first.quality > 0
        if bool(closed.any()):
            if not bool(closed.all()):  # carry on with the force-closed candidates only
                rows = torch.from_numpy(np.flatnonzero(closed))
                x0, first = x0[rows], first.select(rows)
                if isinstance(start_texels, list):
                    start_texels = [start_texels[int(i)] for i in rows]
                trace = [first]
            break
        failed_plans.append(seed + 1000 * attempt)
    if first.quality.max() <= 0:
        what = "given" if x_given is not None else f"planned ({len(failed_plans)} plans, seeds {failed_plans})"
        raise InvalidArgumentError(
            f"the {what} source grasp is not force closed on the source surface (Q = {first.quality[0]:.3g}); "
            "plan one with `graspmoduli plan` or omit --grasp")
    trace += transfer_hand(path, first.x, ts[1:], method=method, iters=iters, final_iters=final_iters, track=track,
                           warm_start=warm_start, hand=hand, progress=progress, table_height=table,
                           texels=start_texels, fingers=fingers, keep_start_texels=keep, **risk)
    settings = {"shape_model": src.shape_model, "kernel": src.gp_kernel,
                "steps": steps, "method": method, "iters": iters, "final_iters": final_iters, "track": track,
                "warm_start": warm_start, "seed": seed, "verify_touches": int(verify_touches),
                "side_closings": int(side_closings), "spread_weight": float(spread_weight), "kappa": float(kappa),
                "risk_samples": int(risk_samples),
                "rank_by_posterior": bool(rank_by_posterior)}
    return transfer_result(hand, path, trace, x0, src.object, target.object, table, settings, t0, t_plan,
                           planned=planned, failed_plans=failed_plans, physics=physics,
                           verify_touches=verify_touches, objective_kw=risk, risk_samples=risk_samples,
                           rank_by_posterior=rank_by_posterior, fingers=fingers, start_texels=start_texels,
                           side_closings=side_closings)


def transfer_result(hand: Hand, path, trace, x0: torch.Tensor, source: ObjectModel, target: ObjectModel,
                    table: float | None, settings: dict, t0: float, t_plan: float, *, planned: dict | None = None,
                    failed_plans: list[int] | None = None, physics: bool = True, made_by: str = "transfer",
                    source_made_by: str | None = None, extra: dict | None = None, verify_touches: int = 0,
                    objective_kw: dict | None = None, risk_samples: int = 0,
                    rank_by_posterior: bool = False, fingers=None, start_texels=None,
                    side_closings: int = 0) -> TransferResult:
    """The :class:`TransferResult` of a batch of transfers ``trace`` (from starts ``x0``) along ``path``: the best
    candidate at t = 1 (successful on the estimate first, then — with ``rank_by_posterior`` and ``risk_samples`` K > 0
    — the highest probability of force closure over K posterior samples of the estimate, then the highest Q; K > 0
    also reports the final grasp's), checked by up to
    ``verify_touches``
    touches at it (:func:`~graspmoduli.planning.verify_grasp`: the hand closes at the grasp on the real target, the
    estimate is updated and the grasp carried onto it), scored on the true target mesh and, with ``physics``,
    checked in MuJoCo on it. ``fingers``: the grasps' fingers in contact (default every finger of the hand);
    ``start_texels``: the texels the starts were settled with (one dict, or one per start; default the texels
    nearest S_0), for the source grasp's record."""
    fingers = in_hand_order(hand, fingers)
    end = trace[-1]
    pq = _posterior(path.end, path.frame.bounds_world(), end.terms.contacts, risk_samples, settings.get("seed", 0))
    chosen, ok_end = best_candidate(end.quality, end.residual, end.penetration,
                                    pq.p_force_closure if (pq is not None and rank_by_posterior) else None)
    first = trace[0]
    cand = [{"final_quality": float(end.quality[i]), "estimate_success": bool(ok_end[i]),
             "source_quality": float(first.quality[i]),
             **({} if pq is None else {"p_force_closure": float(pq.p_force_closure[i])})}
            for i in range(end.x.shape[0])]
    settled = trace[0]  # every candidate, settled on S_0
    trace = [st.select(chosen) for st in trace]
    last = trace[-1]
    ok = bool(ok_end[chosen])
    verification, before = None, None
    if verify_touches:
        v, verification = _verify(hand, path.end, last, target, verify_touches, table, objective_kw, fingers,
                                  side_closings)
        verification["true_residual_before_m"] = _true_score(hand, target, last.x, last.terms.contacts[0]).residual_m
        before = (path.end, last)
        path = ShapePath(path.start, v.surface)  # S_1 is now the touched estimate
        last = dataclasses.replace(v.step, t=1.0)
        ok = bool(succeeded(last.quality, last.residual, last.penetration)[0])
        verification["recarried"] = False
        trace = trace + [last]
        if not ok:  # the touched estimate lost the grasp (the success rule fails there): carry every candidate afresh
            again = transfer_hand(path, settled.x, np.linspace(0.0, 1.0, int(settings["steps"]) + 1)[1:],
                                  method=settings.get("method", "lbfgs"), iters=int(settings["iters"]),
                                  final_iters=int(settings["final_iters"]), track=settings.get("track", True),
                                  warm_start=settings.get("warm_start", True), hand=hand, table_height=table,
                                  fingers=fingers,
                                  **(objective_kw or {}))
            i, ok_again = best_candidate(again[-1].quality, again[-1].residual, again[-1].penetration)
            verification["recarried"] = True
            verification["recarried_success"] = bool(ok_again[i])
            if ok_again[i]:  # that candidate's carry along the path to the touched estimate is the result's trace
                chosen, ok = int(i), True
                trace = [st.select(chosen) for st in [settled, *again]]
                last = trace[-1]
    if pq is not None and verification is not None:  # the final grasp on the touched estimate
        pq = _posterior(path.end, path.frame.bounds_world(), last.terms.contacts, risk_samples, settings.get("seed", 0))
        chosen_pq = 0
    else:
        chosen_pq = chosen
    posterior = None if pq is None else pq.to_json(chosen_pq)
    final = HandGrasp.from_state(hand, last.x, last.terms.contacts, last.terms.normals, last.quality,
                                 object=target.name, made_by=made_by,
                                 extra={"source": source.name, "fingers": fingers, **(extra or {}),
                                        **({} if last.texels is None else
                                           {"contact_texels": texels_json(last.texels)})})
    x_start = x0[chosen : chosen + 1]
    tex = start_texels[chosen] if isinstance(start_texels, list) else start_texels
    obj0 = _start_objective(hand, path, x_start, table, fingers, tex)
    with torch.no_grad():
        t_start = obj0.terms(x_start)
    source_grasp = HandGrasp.from_state(hand, x_start, t_start.contacts, t_start.normals, obj0.quality(t_start),
                                        object=source.name, made_by=source_made_by or
                                        ("plan" if planned is not None else "given"),
                                        extra={"fingers": fingers, **({} if tex is None else
                                                                      {"contact_texels": texels_json(tex)})})
    true = _true_score(hand, target, last.x, last.terms.contacts[0])
    sim = _physics(final, target) if physics else None
    timings = {"plan_time_s": t_plan, "transfer_time_s": float(sum(s.seconds for s in trace)),
               "total_time_s": time.perf_counter() - t0}
    if verification is not None:
        timings["verify_time_s"] = verification["seconds"]
    return TransferResult(final, ok, source_grasp, trace, path, true, source, target, hand, settings, timings, cand,
                          chosen, planned, failed_plans or [], sim, verification, before, posterior)
