"""Carry a prototype's grasps to a new shape: align the prototype by yaw, fit the pair, transfer as one batch."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from graspmoduli.hands.hand import Hand
from graspmoduli.library.embedding import Embedding
from graspmoduli.library.store import Prototype
from graspmoduli.planning.transfer import HandStep, transfer_hand
from graspmoduli.sensing.observation import Observation
from graspmoduli.surfaces.paths import ShapePath, fit_shape_pair

__all__ = ["TRANSFER_SETTINGS", "Carried", "carry"]

#: the library's transfer: a near prototype's path is short, so few steps
TRANSFER_SETTINGS = {"steps": 5, "iters": 20, "final_iters": 40}


@dataclass(frozen=True, eq=False)
class Carried:
    """A prototype's grasps carried to a target estimate (a batch; ``trace`` is empty when no grasp was still
    force closed after the settle on the aligned prototype)."""

    T_align: np.ndarray
    path: ShapePath
    x0: torch.Tensor
    trace: list[HandStep]
    seconds: float


def carry(hand: Hand, proto: Prototype, query: Embedding, yaw_row: int, target: Observation, *,
          table_height: float | None = 0.0, kernel: str = "thin_plate", steps: int = TRANSFER_SETTINGS["steps"],
          iters: int = TRANSFER_SETTINGS["iters"], final_iters: int = TRANSFER_SETTINGS["final_iters"],
          **objective_kw) -> Carried:
    """Rotate ``proto`` onto ``query`` (yaw row ``yaw_row``), fit its observation and ``target`` as one GP pair,
    settle its grasps on the aligned prototype (t = 0) and carry the force-closed ones along γ(t) as one batch
    (``objective_kw``: e.g. the uncertainty terms ``w_spread`` / ``kappa`` of the objective, on the carry)."""
    t0 = time.perf_counter()
    T, obs, grasps = proto.aligned(query, yaw_row)
    path = fit_shape_pair(obs, target, kernel=kernel)
    x0 = hand.pack_state(grasps.T_world_palm, grasps.q)
    ts = np.linspace(0.0, 1.0, steps + 1)
    first = transfer_hand(path, x0, ts[:1], iters=iters, hand=hand, table_height=table_height, **objective_kw)[0]
    closed = first.quality > 0
    if not closed.any():
        return Carried(T, path, x0, [], time.perf_counter() - t0)
    keep = torch.from_numpy(np.flatnonzero(closed))
    x0, first = x0[keep], first.select(keep)
    trace = [first] + transfer_hand(path, first.x, ts[1:], iters=iters, final_iters=final_iters, track=True,
                                    warm_start=True, hand=hand, table_height=table_height, **objective_kw)
    return Carried(T, path, x0, trace, time.perf_counter() - t0)
