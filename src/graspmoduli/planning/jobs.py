"""End-to-end planning and transfer jobs (what ``graspmoduli plan`` and ``graspmoduli transfer`` run).

Both sense the objects (one depth view + random probe touches), fit GP surfaces (thin plate), and
report every grasp twice: against the estimated surface the optimiser saw, and — where the true mesh
is known (built-in objects, mesh files) — against the true mesh: contact residual (distance of the pad
contacts to the mesh), penetration (deepest hand collision sample inside the mesh) and Q with the mesh's
normals, centre of mass and radius. Success means Q > 0, residual < 2 mm and penetration < 2 mm.
"""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import trimesh

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.grasps import Grasp, l1_quality
from graspmoduli.hands.hand import palm_pose_to_matrix
from graspmoduli.hands.sdh import SDH, load_sdh
from graspmoduli.objects.model import ObjectModel
from graspmoduli.planning.hand_transfer import (
    HandStep,
    _objective,
    check_tracking,
    grasp_record,
    nearest_texels,
    plan_grasp,
    succeeded,
    transfer_hand,
)
from graspmoduli.sensing.observation import observe
from graspmoduli.surfaces.gp import GPImplicitSurface
from graspmoduli.surfaces.paths import ShapePath, fit_shape_pair

__all__ = ["GraspabilityWarning", "TransferResult", "check_graspable", "load_grasp", "mesh_metrics",
           "plan_job", "trace_records", "transfer_job"]

#: how far (metres) a given grasp's contacts may be from the estimated source surface before the settle on
#: it: a grasp planned on another estimate of the same object is millimetres off, not centimetres
GIVEN_GRASP_TOLERANCE = 0.01

#: object sizes (largest extent, metres) the SDH can reasonably grasp: its fingertips span ~0.25 m
GRASPABLE_RANGE = (0.02, 0.25)


class GraspabilityWarning(UserWarning):
    """The object is outside the size range the SDH can grasp (wrong units?)."""


def check_graspable(obj: ObjectModel) -> None:
    """Warn if the object's largest extent is outside :data:`GRASPABLE_RANGE`."""
    size = float(obj.extent.max())
    if not GRASPABLE_RANGE[0] <= size <= GRASPABLE_RANGE[1]:
        warnings.warn(
            f"{obj.name} is {size:.3g} m across, outside the SDH's graspable range {GRASPABLE_RANGE} m; "
            "is the mesh in other units? (use --scale)", GraspabilityWarning, stacklevel=2)


def mesh_metrics(hand: SDH, mesh: trimesh.Trimesh, x: torch.Tensor, contacts: np.ndarray, *, mu: float = 0.5,
                 n_edges: int = 8, torsion: float | None = 0.005) -> dict:
    """Residual, penetration and Q of one hand grasp against a true mesh (metres)."""
    cp, dist, tri = trimesh.proximity.closest_point(mesh, contacts)
    samples = hand.collision_samples(x[:, 9:], palm_pose_to_matrix(x[:, :9]), limits="ignore")[0].detach().numpy()
    inside = mesh.contains(samples) if mesh.is_watertight else np.zeros(len(samples), dtype=bool)
    pen = 0.0
    if inside.any():
        _, d_in, _ = trimesh.proximity.closest_point(mesh, samples[inside])
        pen = float(d_in.max())
    z = mesh.center_mass if mesh.is_watertight else mesh.bounds.mean(axis=0)
    rho = float(np.linalg.norm(mesh.vertices - z, axis=1).max())
    g = Grasp(torch.from_numpy(cp), torch.from_numpy(mesh.face_normals[tri].copy()), torch.from_numpy(np.asarray(z)),
              torque_radius=rho)
    Q = float(l1_quality(g, mu=mu, n_edges=n_edges, torsion=torsion))
    return {"residual_m": float(dist.max()), "penetration_m": pen, "quality": Q,
            "success": bool(succeeded(Q, dist.max(), pen))}


def load_grasp(path: str | Path, hand: SDH) -> torch.Tensor:
    """Read a ``grasp.json`` written by ``plan``/``transfer`` into a ``(1, 16)`` state.

    Raises:
        InvalidArgumentError: unreadable file, another hand, wrong sizes or non-finite values.
    """
    try:
        rec = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise InvalidArgumentError(f"cannot read grasp file {str(path)!r}: {exc}") from exc
    if rec.get("hand") != hand.name:
        raise InvalidArgumentError(f"grasp file {str(path)!r} is for hand {rec.get('hand')!r}, not {hand.name!r}")
    pose, q = np.asarray(rec.get("palm_pose_9d", []), dtype=float), np.asarray(rec.get("q", []), dtype=float)
    if pose.shape != (9,) or q.shape != (hand.n_act,):
        raise InvalidArgumentError(
            f"grasp file {str(path)!r} needs palm_pose_9d (9 values) and q ({hand.n_act}); received "
            f"{pose.shape[0] if pose.ndim else 0} and {q.shape[0] if q.ndim else 0}")
    if not (np.isfinite(pose).all() and np.isfinite(q).all()):
        raise InvalidArgumentError(f"grasp file {str(path)!r} contains NaN or inf")
    return torch.from_numpy(np.concatenate([pose, q]))[None]


def plan_job(obj: ObjectModel, *, touches: int = 5, seed: int = 0, chains: int = 16, iters: int = 100,
             progress=None) -> dict:
    """Plan a grasp from scratch on the GP surface of one observed object."""
    check_graspable(obj)
    hand = load_sdh()
    t0 = time.perf_counter()
    gp = GPImplicitSurface(observe(obj.mesh, touches=touches, seed=seed))
    x, o, info = plan_grasp(gp, gp.frame.bounds_world(), chains=chains, iters=iters, seed=seed,
                            progress=progress)
    terms = o.terms(x)
    q = float(o.quality(terms)[0])
    res, pen = float(terms.contact_residual[0]), float(terms.penetration[0])
    true = mesh_metrics(hand, obj.mesh, x, terms.contacts[0].detach().numpy())
    return {"x": x, "surface": gp, "grasp": grasp_record(hand, x, terms, q), "quality": q, "residual_m": res,
            "penetration_m": pen, "success": bool(succeeded(q, res, pen)), "true_mesh": true,
            "time_s": time.perf_counter() - t0, "planner": _json_info(info)}


def _json_info(info: dict) -> dict:
    """The planner's info for metrics.json: without the candidate grasps (a tensor; their number is
    ``chains_successful``)."""
    return {k: v for k, v in info.items() if k != "candidates"}


@dataclass(frozen=True, eq=False)
class TransferResult:
    """A transfer's trace, final grasp and metrics."""

    path: ShapePath
    trace: list[HandStep]
    source_x: torch.Tensor
    metrics: dict = field(default_factory=dict)
    grasp: dict = field(default_factory=dict)


def transfer_job(source: ObjectModel, target: ObjectModel, *, steps: int = 20, grasp: torch.Tensor | None = None,
                 method: str = "lbfgs", iters: int = 20, final_iters: int | None = None, track: bool | None = None,
                 warm_start: bool = True,
                 touches: int = 5, seed: int = 0, plan_attempts: int = 3, candidates: int = 1,
                 progress=None) -> TransferResult:
    """Observe both objects, fit one shared-frame GP pair, plan (or take) a source grasp, transfer it.

    The transfer is :func:`transfer_hand` over ``steps`` equal steps in t with ``iters`` optimiser
    iterations per step and ``final_iters`` (default ``3 * iters``) at t = 1; ``track`` (default: on for
    L-BFGS) stops each intermediate step's corrector once the grasp is back in the tracking region;
    ``warm_start`` (L-BFGS) starts each step from the previous step's curvature pairs (:func:`transfer_hand`).

    A given ``grasp`` must have its contacts within 1 cm of the estimated source surface (it may have
    been planned on another estimate of the object) and be force closed once settled on it (one step
    of the optimiser at t = 0). Without ``grasp``, the source grasp is planned with ``seed``; if the
    plan, settled on the source surface, is not force closed (the planner's failure, not the
    transfer's), it is planned again with seeds ``seed + 1000 k``, up to ``plan_attempts`` plans in all
    (their time counts as planning time).

    With ``candidates = k > 1`` (planned source grasps only) up to k of the planner's successful refined
    chains are transferred at once, as one batch, and the one best at t = 1 (successful first, then the
    highest Q) is returned: the transfer is a local method, and which source grasp carries over best
    is not known before (the source grasp with the best Q on the target before any deformation was
    measured to be no better a choice than the planner's best). Its trace, grasp and metrics are the
    chosen one's; ``metrics["candidates"]`` has every candidate's final Q and success; the transfer
    time is the whole batch's.

    Raises:
        InvalidArgumentError: ``steps < 1``, ``iters`` or ``final_iters < 1``, ``track`` with another
            method than L-BFGS, ``plan_attempts < 1``, ``candidates < 1``, or a source grasp (given,
            or every planned one) that is not force closed on the source.
    """
    if steps < 1:
        raise InvalidArgumentError(f"steps must be >= 1; received {steps}")
    track = method == "lbfgs" if track is None else track
    final_iters = 3 * iters if final_iters is None else final_iters
    if iters < 1 or final_iters < 1:
        raise InvalidArgumentError(f"iters and final_iters must be >= 1; received {iters} and {final_iters}")
    check_tracking(track, method)  # before any work
    if plan_attempts < 1:
        raise InvalidArgumentError(f"plan_attempts must be >= 1; received {plan_attempts}")
    if int(candidates) != candidates or candidates < 1:
        raise InvalidArgumentError(f"candidates must be a positive integer; received {candidates!r}")
    for o in (source, target):
        check_graspable(o)
    hand = load_sdh()
    t0 = time.perf_counter()
    path = fit_shape_pair(observe(source.mesh, touches=touches, seed=seed),
                          observe(target.mesh, touches=touches, seed=seed + 1))
    bounds = path.frame.bounds_world()
    planned = None
    if grasp is not None:
        x0 = grasp
        s0 = path.at(0.0)
        obj0 = _objective(hand, s0, bounds, nearest_texels(hand, s0, x0))
        with torch.no_grad():
            res_given = float(obj0.terms(x0, with_quality=False).contact_residual[0])
        if res_given > GIVEN_GRASP_TOLERANCE:
            raise InvalidArgumentError(
                f"the given source grasp is not force closed on the source surface: its contacts are up to "
                f"{res_given * 1000:.0f} mm from it (at most {GIVEN_GRASP_TOLERANCE * 1000:.0f} mm); plan one with "
                "`graspmoduli plan` or omit --grasp")
    ts = np.linspace(0.0, 1.0, steps + 1)
    t_plan, failed_plans = 0.0, []
    for attempt in range(1 if grasp is not None else plan_attempts):
        if grasp is None:
            x0, _, planned = plan_grasp(path.at(0.0), bounds, seed=seed + 1000 * attempt,
                                        progress=progress)
            if candidates > 1 and planned["candidates"].shape[0] > 1:
                x0 = planned["candidates"][:candidates]
            planned = _json_info(planned)
        t_plan = time.perf_counter() - t0
        trace = transfer_hand(path, x0, ts[:1], method=method, iters=iters)  # settle on S_0 first
        first = trace[0]
        closed = first.quality > 0
        if bool(closed.any()):
            if not bool(closed.all()):  # carry on with the force-closed candidates only
                keep = torch.from_numpy(np.flatnonzero(closed))
                x0 = x0[keep]
                first = first.select(keep)
                trace = [first]
            break
        failed_plans.append(seed + 1000 * attempt)
    if first.quality.max() <= 0:
        what = "given" if grasp is not None else f"planned ({len(failed_plans)} plans, seeds {failed_plans})"
        raise InvalidArgumentError(
            f"the {what} source grasp is not force closed on the source surface (Q = {first.quality[0]:.3g}); "
            "plan one with `graspmoduli plan` or omit --grasp")
    trace += transfer_hand(path, first.x, ts[1:], method=method, iters=iters, final_iters=final_iters, track=track,
                           warm_start=warm_start, progress=progress)
    end = trace[-1]
    ok_end = succeeded(end.quality, end.residual, end.penetration)
    chosen = int(np.argmax(np.where(ok_end, end.quality, -1.0 + end.quality)))  # successful first, then Q
    n_cand = end.x.shape[0]
    cand = [{"final_quality": float(end.quality[i]), "success": bool(ok_end[i]),
             "source_quality": float(first.quality[i])} for i in range(n_cand)]
    trace = [st.select(chosen) for st in trace]
    x0, first, last = x0[chosen : chosen + 1], trace[0], trace[-1]
    q, res, pen = float(last.quality[0]), float(last.residual[0]), float(last.penetration[0])
    true = mesh_metrics(hand, target.mesh, last.x, last.terms.contacts[0].detach().numpy())
    metrics = {
        "source": source.name, "target": target.name, "hand": hand.name, "steps": steps, "method": method,
        "final_quality": q, "final_residual_m": res, "final_penetration_m": pen, "success": bool(succeeded(q, res, pen)),
        "true_mesh": true, "source_quality": float(first.quality[0]),
        "source_planned": planned is not None, "planner": planned, "failed_source_plans": failed_plans,
        "plan_time_s": t_plan, "transfer_time_s": float(sum(s.seconds for s in trace)),
        "iters": iters, "final_iters": final_iters, "track": track, "warm_start": warm_start,
        "candidates": cand, "chosen_candidate": chosen,
        "total_time_s": time.perf_counter() - t0,
        "success_rule": "Q > 0, residual < 2 mm and penetration < 2 mm at t = 1",
    }
    return TransferResult(path, trace, x0, metrics, grasp_record(hand, last.x, last.terms, q))


def trace_records(trace: list[HandStep]) -> list[dict]:
    """The per-step records of ``trace.json``."""
    return [{"t": s.t, "quality": float(s.quality[0]), "signed_quality": float(s.signed_quality[0]),
             "max_contact_residual_m": float(s.residual[0]), "max_penetration_m": float(s.penetration[0]),
             "q": s.x[0, 9:].tolist(), "T_world_palm": palm_pose_to_matrix(s.x[:1, :9])[0].tolist(),
             "time_s": s.seconds} for s in trace]
