"""Carry a prototype's grasps to a new shape: align the prototype by yaw, fit the pair, transfer as one batch."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from graspmoduli._defaults import CARRY_TEXELS
from graspmoduli.hands.hand import Hand
from graspmoduli.library.embedding import Embedding, embed
from graspmoduli.library.store import Prototype
from graspmoduli.planning.criteria import best_candidate
from graspmoduli.planning.planner import resolve_grasp_types
from graspmoduli.planning.transfer import HandStep, transfer_hand
from graspmoduli.sensing.observation import Observation
from graspmoduli.surfaces.paths import ShapePath, fit_shape_pair

__all__ = ["CARRY_TEXELS", "TRANSFER_SETTINGS", "Carried", "aim_at_first_grasp", "built_steps", "carry",
           "carry_nearest", "grasp_points"]

#: the library's transfer: a near prototype's path is short, so few steps
TRANSFER_SETTINGS = {"steps": 5, "iters": 20, "final_iters": 40}


def built_steps(lib) -> dict:
    """The transfer settings ``lib`` was built with (its coverage is measured with them), as :func:`carry`'s
    ``steps`` / ``iters`` / ``final_iters`` / ``own_texels``; :data:`TRANSFER_SETTINGS` where the library does not
    say, and the nearest texels (``carry_texels`` ``"nearest"``) for a library that does not record them."""
    built = lib.meta.get("settings", {})
    return {"steps": built.get("steps", TRANSFER_SETTINGS["steps"]),
            "iters": built.get("transfer_iters", TRANSFER_SETTINGS["iters"]),
            "final_iters": built.get("final_iters", TRANSFER_SETTINGS["final_iters"]),
            "own_texels": built.get("carry_texels", "nearest") == "own"}


@dataclass(frozen=True, eq=False)
class Carried:
    """A prototype's grasps carried to a target estimate (a batch; ``trace`` is empty when no grasp was still
    force closed after the settle on the aligned prototype; ``rows``: the prototype's grasps the batch holds, in
    its order; the pad texels each was settled with are ``trace[0].texels``)."""

    T_align: np.ndarray
    path: ShapePath
    x0: torch.Tensor
    trace: list[HandStep]
    seconds: float
    rows: np.ndarray


def carry(hand: Hand, proto: Prototype, query: Embedding, yaw_row: int, target: Observation, *,
          table_height: float | None = 0.0, kernel: str = "thin_plate", steps: int = TRANSFER_SETTINGS["steps"],
          iters: int = TRANSFER_SETTINGS["iters"], final_iters: int = TRANSFER_SETTINGS["final_iters"],
          own_texels: bool = False, retry_until: str = "all", **objective_kw) -> Carried:
    """Rotate ``proto`` onto ``query`` (yaw row ``yaw_row``), fit its observation and ``target`` as one GP pair,
    settle its grasps on the aligned prototype (t = 0) and carry the force-closed ones along γ(t) as one batch
    (``objective_kw``: e.g. the uncertainty terms ``w_spread`` / ``kappa`` of the objective, on the carry).

    ``own_texels``: each grasp settles with the pad texels of its grasp type (``grasp_info``'s ``grasp_type``, the
    contact points it was planned with) and rolls from them; otherwise every texel is re-chosen nearest the aligned
    prototype at the settle (see :data:`CARRY_TEXELS`). ``retry_until``: :func:`transfer_hand`'s, along the path
    (the settle retries as the build did)."""
    t0 = time.perf_counter()
    T, obs, grasps = proto.aligned(query, yaw_row)
    path = fit_shape_pair(obs, target, kernel=kernel)
    x0 = hand.pack_state(grasps.T_world_palm, grasps.q)
    ts = np.linspace(0.0, 1.0, steps + 1)
    texels = _own_texels(hand, proto) if own_texels else None
    first = transfer_hand(path, x0, ts[:1], iters=iters, hand=hand, table_height=table_height, texels=texels,
                          keep_start_texels=own_texels, **objective_kw)[0]
    closed = first.quality > 0
    if not closed.any():
        return Carried(T, path, x0, [], time.perf_counter() - t0, np.zeros(0, dtype=int))
    keep = torch.from_numpy(np.flatnonzero(closed))
    x0, first = x0[keep], first.select(keep)
    if texels is not None:
        texels = [texels[int(i)] for i in keep]
    trace = [first] + transfer_hand(path, first.x, ts[1:], iters=iters, final_iters=final_iters, track=True,
                                    warm_start=True, hand=hand, table_height=table_height, texels=texels,
                                    keep_start_texels=own_texels, retry_until=retry_until, **objective_kw)
    return Carried(T, path, x0, trace, time.perf_counter() - t0, keep.numpy())


def _own_texels(hand: Hand, proto: Prototype) -> list[dict]:
    """Per grasp of ``proto``, the pad texels of its grasp type (``grasp_info``; ``three_finger`` where a grasp
    records none) as the planner orders them (:func:`~graspmoduli.planning.planner.resolve_grasp_types`, which
    refuses a type the hand does not have)."""
    info = proto.grasp_info
    kinds = [info[i].get("grasp_type", "three_finger") if i < len(info) else "three_finger"
             for i in range(len(proto.grasps))]
    return [dict(t.contact_texels) for t in resolve_grasp_types(hand, kinds, None)]


def carry_nearest(lib, hand: Hand, surface, observation: Observation, table_height: float | None, tries: int,
                  steps: dict | None = None, objective_kw: dict | None = None,
                  progress: Callable[[int, int, str], None] | None = None):
    """Embed the estimate ``surface`` (fitted to ``observation``), rank ``lib``'s prototypes and carry the nearest
    ones' grasps until one is force closed on the estimate, up to ``tries`` prototypes:
    ``(best (key, Carried, Prototype) or None, one record per prototype tried, the ranking, the time it was done)``;
    ``key`` is ``(force closed on the estimate, Q)`` of the batch's best grasp at t = 1 (``best_candidate``)."""
    steps = steps or {}
    objective_kw = objective_kw or {}
    query = embed(surface, observation.points.numpy(), table_height, yaws=1)
    ranked = lib.rank(query)
    t_rank = time.perf_counter()
    tried, best = [], None
    for n, (idx, dist, j) in enumerate(ranked[: int(tries)]):
        proto = lib.prototypes[idx]
        if progress is not None:
            progress(n, int(tries), f"carrying {proto.name}'s grasps")
        c = carry(hand, proto, query, j, observation, table_height=table_height, **steps, **objective_kw)
        record = {"prototype": proto.name, "distance_cm3": dist, "yaw_deg": 360.0 * j / len(proto.embedding.bits),
                  "grasps": len(proto.grasps), "settled_force_closed": len(c.trace[0].quality) if c.trace else 0,
                  "seconds": c.seconds}
        key = None
        if c.trace:
            end = c.trace[-1]
            i, ok = best_candidate(end.quality, end.residual, end.penetration)
            record.update(estimate_success=bool(ok.any()), quality=float(end.quality.max()))
            key = (bool(ok[i]), float(end.quality[i]))
        else:
            record.update(estimate_success=False, quality=0.0)
        tried.append(record)
        if key is not None and (best is None or key > best[0]):
            best = (key, c, proto)
        if key is not None and key[0]:
            break
    return best, tried, ranked, t_rank


def grasp_points(hand: Hand, carried: Carried, surface, near: float = 0.01) -> tuple[np.ndarray, np.ndarray, float]:
    """The best grasp of a carried batch at t = 1 (``best_candidate``) as touch targets: its contacts ``(K, 3)``, the
    hand's collision samples within ``near`` metres of ``surface`` ``(M, 3)`` (world frame), and its Q."""
    end = carried.trace[-1]
    i, _ = best_candidate(end.quality, end.residual, end.penetration)
    contacts = end.terms.contacts[i].detach()
    T, q = hand.split_state(end.x[i : i + 1])
    samples = hand.collision_samples(hand.clamp_q(q), T, limits="ignore")[0].detach()
    f, g = surface.value_and_gradient(samples)
    close = samples[(f.abs() / g.norm(dim=-1).clamp_min(1e-12)) < near]
    return contacts.numpy(), close.numpy(), float(end.quality[i])


def aim_at_first_grasp(explorer, lib, hand: Hand, surface, table_height: float | None, *, tries: int = 2,
                       steps: dict | None = None, objective_kw: dict | None = None):
    """Carry ``lib``'s nearest prototypes' grasps onto ``surface`` (the estimate from ``explorer``'s view) and aim
    the explorer at the best (:meth:`~graspmoduli.exploration.TouchExplorer.aim`: its contacts, the hand's collision
    samples within 1 cm of the estimate, and — privileged, for the grasp oracle and the grasp task's reward — the
    real surface points nearest the contacts). ``steps`` default to those the library was built with. What
    ``graspmoduli grasp`` does before touches chosen for the grasp, and the touch environment's grasp task at reset:
    ``(prototype name, Q)`` of that grasp, or None when no prototype's grasp settled (the explorer is left as it was)."""
    import trimesh

    steps = built_steps(lib) if steps is None else steps
    best, _, _, _ = carry_nearest(lib, hand, surface, explorer.observation, table_height, tries, steps, objective_kw)
    if best is None:
        return None
    _, carried, proto = best
    contacts, near, quality = grasp_points(hand, carried, surface)
    explorer.aim(contacts, near, truth=trimesh.proximity.closest_point(explorer.obj.mesh, contacts)[0])
    return proto.name, quality
