"""Hand-level grasp transfer along a shape path γ(t): a continuation in the hand's joint space.

The unknowns are the palm pose and the joint angles (the hand's packed state,
:meth:`~graspmoduli.hands.Hand.pack_state`); the contacts are texels on the pads (one per finger, re-chosen
at each t so they can roll along the pad). For each t of the schedule the objective of
:class:`~graspmoduli.planning.objective.HandGraspObjective` is built on S_t (centre of mass and torque
radius of {γ_t < 0}) and minimised from the previous t's solution (or its secant extrapolation) by the
chosen optimiser — with ``track``, only until the grasp is back inside a tracking region, the full
iterations being kept for t = 1. Batches run several transfers at once.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from graspmoduli._threads import reproducible
from graspmoduli.errors import InvalidArgumentError
from graspmoduli.hands.hand import Hand, in_hand_order
from graspmoduli.hands.registry import load_hand
from graspmoduli.planning.criteria import succeeded
from graspmoduli.planning.objective import COM_RESOLUTION, GraspTerms, objective_on
from graspmoduli.planning.optimizers import LBFGSMemory, minimize
from graspmoduli.surfaces.geometry import path_grid_values, surface_functions

__all__ = [
    "CLEARANCE_SLACK",
    "RESTRICT_MARGIN",
    "TRACK_KEEP",
    "TRACK_PENETRATION",
    "TRACK_QUALITY",
    "TRACK_RESIDUAL",
    "HandStep",
    "check_tracking",
    "nearest_texels",
    "transfer_hand",
]

RESTRICT_MARGIN = 0.01  # metres: collision samples this near the surface or table are checked while minimising
CLEARANCE_SLACK = 0.005  # metres: added to the margin when the samples come from the previous t's clearances
#: the tracking region of ``transfer_hand(track=True)``: residual and penetration below half the success
#: tolerances, Q above TRACK_QUALITY and above TRACK_KEEP x the Q at the previous t
TRACK_QUALITY, TRACK_KEEP, TRACK_RESIDUAL, TRACK_PENETRATION = 0.01, 0.75, 0.001, 0.001


@dataclass(frozen=True, eq=False)
class HandStep:
    """One t of a hand-level transfer (batch of B transfers)."""

    t: float
    x: torch.Tensor  # (B, state_dim) the hand's packed states
    quality: np.ndarray  # (B,) Q of the pad contacts on S_t
    signed_quality: np.ndarray
    residual: np.ndarray  # (B,) max contact distance to S_t, metres
    penetration: np.ndarray  # (B,) max penetration of the hand into S_t, metres
    seconds: float  # wall time of this t (the first t's includes the set-up: centre-of-mass grids)
    terms: GraspTerms
    #: the pad texels that make the contacts at this t: one dict for the whole batch (also for a batch of one), or
    #: one per element
    texels: dict[str, tuple[str, int]] | list[dict[str, tuple[str, int]]] | None = None

    def __post_init__(self) -> None:
        if isinstance(self.texels, list) and len(self.texels) == 1:  # one element's texels: the dict itself
            object.__setattr__(self, "texels", self.texels[0])

    def select(self, rows: int | torch.Tensor) -> HandStep:
        """Batch element ``rows`` (an int: a one-element step) or elements (a LongTensor); the wall time is
        the whole batch's."""
        rows = torch.tensor([rows]) if isinstance(rows, int) else rows
        r = rows.numpy()
        texels = self.texels
        if isinstance(texels, list):
            texels = [texels[int(i)] for i in (np.flatnonzero(r) if r.dtype == bool else r)]
        return HandStep(self.t, self.x[rows].clone(), self.quality[r], self.signed_quality[r], self.residual[r],
                        self.penetration[r], self.seconds, self.terms.select(rows), texels)


@reproducible
def nearest_texels(hand: Hand, surface, x: torch.Tensor, current: dict[str, tuple[str, int]] | None = None,
                   hysteresis: float = 0.0, fingers=None) -> dict[str, tuple[str, int]]:
    """Per finger, the texel (on either of its pads) closest to the surface with its normal facing it, at
    the hand state ``x (1, state_dim)``: lets a contact roll along the pad as the shape changes. With
    ``current`` texels, a finger switches only if the new texel scores ``hysteresis`` (metres) better.
    ``surface``: an implicit surface or an ``x -> (f, ∇f)`` callable. ``fingers``: the fingers in contact
    (default: the keys of ``current`` if given, else every finger of the hand), in the hand's order."""
    fingers = in_hand_order(hand, list(current) if fingers is None and current is not None else fingers)
    vg = surface_functions(surface)[0]
    T_palm, q = hand.split_state(x[:1])
    tex = hand.texels(q, T_palm, limits="ignore")
    pads = [pad for finger in fingers for pad in hand.finger_pads(finger)]
    p = torch.cat([tex[pad][0][0] for pad in pads])
    n = torch.cat([tex[pad][1][0] for pad in pads])
    with torch.no_grad():  # every pad's texels in one surface evaluation
        f, g = vg(p)
    gn = torch.linalg.norm(g, dim=-1).clamp_min(1e-12)
    facing = (n * g / gn.unsqueeze(-1)).sum(-1)  # -1 when the pad faces the surface
    scores = dict(zip(pads, torch.split((f / gn).abs() + 0.01 * (1 + facing), [tex[pad][0].shape[1] for pad in pads])))
    out = {}
    for finger in fingers:
        best = None
        for pad in hand.finger_pads(finger):
            score = scores[pad]
            i = int(torch.argmin(score))
            if best is None or float(score[i]) < best[0]:
                best = (float(score[i]), pad, i)
            if current is not None and current.get(finger, ("", -1))[0] == pad:
                cur_score = float(score[current[finger][1]])
        if current is not None and finger in current and best[0] > cur_score - hysteresis:
            out[finger] = current[finger]
        else:
            out[finger] = (best[1], best[2])
    return out


def check_tracking(track: bool, method: str) -> None:
    """Raise :class:`InvalidArgumentError` unless ``track`` is off or the method is L-BFGS (the tracking
    stop is tested inside L-BFGS's evaluations)."""
    if track and method != "lbfgs":
        raise InvalidArgumentError(f"track needs method='lbfgs'; received method={method!r}")


@reproducible
def transfer_hand(path, x0: torch.Tensor, ts: Sequence[float], *, method: str = "lbfgs", iters: int = 20,
                  final_iters: int | None = None, track: bool = False, retries: int = 2,
                  polish: bool = True, retry_last_only: bool = False, retry_until: str = "all",
                  texels: dict[str, tuple[str, int]] | None = None, hand: Hand | str | None = None,
                  fingers=None, rolling: bool = True, keep_start_texels: bool = False, hysteresis: float = 0.0,
                  predictor: bool = True, warm_start: bool = True,
                  progress: Callable[[int, int, str], None] | None = None, **objective_kw) -> list[HandStep]:
    """Carry hand grasps ``x0 (B, state_dim)`` (packed states of ``hand``, default the SDH) along ``path`` over the
    increasing ``ts``.

    Each t is one predictor-corrector step of a continuation: the objective is built on S_t and
    minimised (the corrector, ``method`` with ``iters`` iterations; ``final_iters`` at the last t, default
    ``iters``) from the previous t's solution or its extrapolation.

    With ``track`` (L-BFGS only) the corrector stops, at every t but the last, as soon as the grasp is back
    inside the tracking region — contact residual and penetration below ``TRACK_RESIDUAL`` /
    ``TRACK_PENETRATION`` (half the success tolerances), Q above ``TRACK_QUALITY`` and above
    ``TRACK_KEEP`` (3/4) of the previous t's Q, tested at every point the optimiser evaluates — rather
    than spending all ``iters`` on raising Q; the last t (the grasp that is returned) gets the full
    ``final_iters``. Without ``polish`` the last t is treated as the others (``iters``, and with ``track`` the
    same stop): for a carry whose grasp is carried again before it is used.

    With ``rolling`` (default) each finger's contact texel is re-chosen at every t as the one nearest the
    surface and facing it (:func:`nearest_texels`), so contacts roll along the pads. Without it the texels stay those given.
    The fingers in contact are ``fingers`` (default those of ``texels``, else every finger; a two-finger pinch
    passes its two), rolled or not. With ``keep_start_texels`` the first t uses ``texels`` as given (one dict,
    or one per element: e.g. the planner's own contact points) and the rolling starts from them at the next t;
    otherwise the first t re-chooses every texel from scratch.

    With ``predictor`` (default) each t after the second starts from the secant extrapolation
    ``x_k + (t − t_k)/(t_k − t_{k−1}) (x_k − x_{k−1})`` where its energy on S_t is lower than that of x_k
    (a continuation method's predictor; the optimiser is the corrector).

    With ``warm_start`` (default; L-BFGS) each element's corrector starts from the curvature pairs its run at
    the previous t left (:class:`~graspmoduli.planning.optimizers.LBFGSMemory`): the problem at t + Δt is
    nearly the one at t, so the first step is already quasi-Newton instead of a short steepest-descent step.

    Penetration is minimised on the collision samples near the start (within 1 cm, plus
    ``CLEARANCE_SLACK`` for the shape's change over one step, of the previous t's clearances, which the
    report computes anyway) and reported, at every t, against every sample.

    At a t where a grasp is not yet successful (Q <= 0, residual or penetration >= 2 mm) the optimiser
    is restarted from where it stopped, at most ``retries`` more times, each time with the residual
    scale σ halved (contact and penetration penalties 4× stronger) and the samples re-selected: a penalty
    method trades a violation ∝ σ² against quality, and the restart also drops L-BFGS's stale curvature. With
    ``retry_last_only`` only the last t retries; every t before it makes one attempt. ``retry_until``: ``"all"``
    (default) retries every element that failed; ``"better"`` retries at the last t, once an element succeeds there,
    only the failed elements whose Q is above the best successful one's — for a batch of which only the highest-Q
    success is kept (the library's carry): a retry tightens the contact penalties, which tends to lower Q, so a
    failed element already below the best success seldom overtakes it. The steps before the last retry as with
    ``"all"``.

    Joint limits: a start past a limit is projected onto it (:meth:`~graspmoduli.hands.Hand.project_state`),
    and every step's states are within the limits (the optimisers keep them). The result does not depend on
    ``torch.set_num_threads``: the transfer runs with one thread (:func:`~graspmoduli._threads.reproducible`).
    """
    hand = load_hand(hand)
    if fingers is None:
        fingers = in_hand_order(hand, texels[0] if isinstance(texels, list) else texels)
    fingers = in_hand_order(hand, fingers)  # the fingers in contact stay these
    texels = texels or {f: hand.default_contact_texels[f] for f in fingers}
    ts = [float(t) for t in ts]
    if not ts or any(not 0 <= t <= 1 for t in ts) or any(b <= a for a, b in zip(ts, ts[1:])):
        raise InvalidArgumentError(f"ts must increase within [0, 1]; received {ts}")
    check_tracking(track, method)
    if retry_until not in ("all", "better"):
        raise InvalidArgumentError(f"retry_until must be 'all' or 'better'; received {retry_until!r}")
    t_setup = time.perf_counter()  # the set-up counts in the first step's time
    x = hand.project_state(x0.reshape(-1, hand.state_dim).detach().to(torch.float64)).clone()
    sigma = objective_kw.pop("sigma", 0.002)
    bounds = path.frame.bounds_world()
    grid_value = path_grid_values(path, bounds, COM_RESOLUTION)

    B = x.shape[0]
    if B == 1 and isinstance(texels, list):  # one element's texels as a list of one: the dict itself
        texels = texels[0]
    q_floor = torch.full((B,), TRACK_QUALITY, dtype=x.dtype)  # re-bound after every t

    def tracked(terms: GraspTerms, rows: torch.Tensor) -> torch.Tensor:
        return ((terms.signed_quality > q_floor[rows]) & (terms.contact_residual < TRACK_RESIDUAL)
                & (terms.penetration < TRACK_PENETRATION))

    def roll(surface_t, x: torch.Tensor, current, first: bool):
        """The rolled texels at x: one dict for B = 1, one per element otherwise."""
        if B == 1:
            return nearest_texels(hand, surface_t, x, None if first else current, hysteresis, fingers)
        per = current if isinstance(current, list) else [current] * B
        return [nearest_texels(hand, surface_t, x[i : i + 1], None if first else per[i], hysteresis, fingers)
                for i in range(B)]

    trace: list[HandStep] = []
    clearance = None  # of every collision sample at the previous t's solution
    memory = [LBFGSMemory() for _ in range(B)] if warm_start and method == "lbfgs" else None
    for k, t in enumerate(ts):
        t0 = time.perf_counter() if k else t_setup
        last = k == len(ts) - 1
        polished = last and polish  # the returned grasp's full optimisation (no tracking stop)
        surface_t = path.at(t)
        if rolling and not (k == 0 and keep_start_texels):
            texels = roll(surface_t, x, texels, k == 0)
        obj = objective_on(hand, surface_t, bounds, texels, grid_value(t), **objective_kw)
        obj.sigma = sigma
        if clearance is None:
            obj.restrict_to_near(x, RESTRICT_MARGIN)
        else:
            obj.restrict_by_clearance(clearance, RESTRICT_MARGIN + CLEARANCE_SLACK)
        if predictor and len(trace) >= 2:  # secant predictor, kept where it starts lower
            (t1, x1), (t2, x2) = ((s.t, s.x) for s in trace[-2:])
            x_pred = x2 + (t - t2) / (t2 - t1) * (x2 - x1)
            with torch.no_grad():  # both starts in one evaluation (per-element texels: one each)
                if obj.per_element:
                    e_pred, e_x = obj.terms(x_pred).energy, obj.terms(x).energy
                else:
                    e_pred, e_x = obj.terms(torch.cat([x_pred, x])).energy.split(x.shape[0])
                better = e_pred < e_x
            if bool(better.any()):
                x = torch.where(better[:, None], x_pred, x)
                if clearance is None:
                    obj.restrict_to_near(x, RESTRICT_MARGIN)
        todo = torch.arange(B)  # the elements still to optimise at this t
        for attempt in range(1 + max(0, retries) if (last or not retry_last_only) else 1):
            sub = obj.subset(todo)
            if attempt:
                sub.sigma = sigma * 0.5**attempt  # a retry tightens the contact and penetration penalties 4x
                sub.restrict_to_near(x[todo], RESTRICT_MARGIN)
            until = None if (polished or not track) else (lambda terms, rows, todo=todo: tracked(terms, todo[rows]))
            x_new, _ = minimize(sub, x[todo], method=method, iters=final_iters if (polished and final_iters) else iters,
                                until=until, memory=None if memory is None else [memory[int(i)] for i in todo])
            x = x.clone()
            x[todo] = x_new
            obj.active = None  # report against every sample
            with torch.no_grad():
                terms = obj.terms(x)
            q = terms.signed_quality.clamp_min(0.0).numpy()  # = obj.quality(terms): the same hull, unsigned
            ok = succeeded(q, terms.contact_residual.numpy(), terms.penetration.numpy())
            if bool(ok.all()):
                break
            again = ~ok  # a retry re-runs only the elements that failed ...
            if retry_until == "better" and last and bool(ok.any()):  # ... and, with "better", at t = 1 beat every success
                again &= terms.signed_quality.numpy() > q[ok].max()
            if not again.any():
                break
            todo = torch.from_numpy(np.flatnonzero(again))
        clearance = terms.clearance
        q_floor = torch.clamp(TRACK_KEEP * terms.signed_quality.detach(), min=TRACK_QUALITY)
        trace.append(HandStep(t, x.clone(), q, terms.signed_quality.detach().numpy(), terms.contact_residual.numpy(),
                              terms.penetration.numpy(), time.perf_counter() - t0, terms,
                              [dict(d) for d in texels] if isinstance(texels, list) else dict(texels)))
        if progress is not None:
            progress(k + 1, len(ts), f"t={t:.2f} Q={q.max():.3f} res={terms.contact_residual.min() * 1000:.1f}mm")
    return trace


