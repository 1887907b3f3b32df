"""Benchmark: batched hand-grasp optimisation (one L-BFGS run per element, evaluated together) vs one run per element.

A batch ``x (B, 16)`` given to ``minimize(method="lbfgs")`` runs one L-BFGS coroutine per element
(:mod:`graspmoduli.planning.lbfgs`); every round of their evaluations is one batched call of the objective. The reference is the same
optimisation looped element by element. Shown for the planner's successful source chains of one
built-in pair (box -> cylinder, seed 0), on the target's GP surface:

* the transfer's regime: t = 1, 60 iterations, penetration checked on the samples near the grasps;
* the planner's regime: every one of the 3,911 collision samples checked (the planner's refinement);
* a whole 20-step transfer (``transfer_hand``, tracking) of the batch vs one transfer per element.

Medians of ``--repeats`` runs for the first two; one run for the third (it is seconds long). The results
agree per element up to the rounding of batched evaluation, which a long chaotic run amplifies; the
``max |dx|`` column says by how much.

Run:  python scripts/bench_batch.py          (about 3 minutes on a 2-core CPU)
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from bench_gp import timed  # scripts/ is on sys.path when this runs as a script

from graspmoduli.hands.sdh import load_sdh
from graspmoduli.objects import make_object
from graspmoduli.planning import minimize, nearest_texels, objective_on, plan_grasp, transfer_hand
from graspmoduli.planning.objective import COM_RESOLUTION
from graspmoduli.planning.transfer import RESTRICT_MARGIN
from graspmoduli.sensing.observation import observe
from graspmoduli.surfaces.geometry import path_grid_values
from graspmoduli.surfaces.paths import fit_shape_pair


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    hand = load_sdh()
    path = fit_shape_pair(observe(make_object("box").mesh, touches=5, seed=0),
                          observe(make_object("cylinder").mesh, touches=5, seed=1))
    bounds = path.frame.bounds_world()
    _, _, info = plan_grasp(path.at(0.0), bounds, seed=0, grasp_types="three_finger")  # one batch: the same fingers
    X = info["candidates"]
    B = X.shape[0]
    if B < 2:
        raise SystemExit(f"the planner found only {B} successful chain; nothing to batch")
    S1 = path.at(1.0)
    texels = [nearest_texels(hand, S1, X[i : i + 1]) for i in range(B)]
    obj = objective_on(hand, S1, bounds, texels, path_grid_values(path, bounds, COM_RESOLUTION)(1.0))
    print(f"{B} source grasps (box -> cylinder, seed 0), on the target's GP surface\n")
    print("| regime | samples checked | batched (s) | one run per element (s) | looped / batched | max abs dx |")
    print("|---|---|---|---|---|---|")
    for regime, iters in (("transfer (t = 1, 60 it)", 60), ("planner (all samples, 60 it)", 60)):
        if regime.startswith("transfer"):
            obj.restrict_to_near(X, RESTRICT_MARGIN)
        else:
            obj.active = None
        n = int(obj.active.sum()) if obj.active is not None else sum(p.shape[0] for p in hand.collision_points.values())
        minimize(obj, X, method="lbfgs", iters=2)  # warm-up (first-call costs)
        t_b, (xb, _) = timed(lambda iters=iters: minimize(obj, X, method="lbfgs", iters=iters), a.repeats)

        def looped(iters=iters):
            return torch.cat([minimize(obj.subset(torch.tensor([i])), X[i : i + 1], method="lbfgs", iters=iters)[0]
                              for i in range(B)])

        t_l, xl = timed(looped, a.repeats)
        print(f"| {regime} | {n} | {t_b:.2f} | {t_l:.2f} | {t_l / t_b:.2f}x | {float((xb - xl).abs().max()):.1e} |",
              flush=True)
    ts = np.linspace(0, 1, 21)
    t0 = time.perf_counter()
    tb = transfer_hand(path, X, ts, track=True, final_iters=60)
    t_b = time.perf_counter() - t0
    t0 = time.perf_counter()
    tl = [transfer_hand(path, X[i : i + 1], ts, track=True, final_iters=60) for i in range(B)]
    t_l = time.perf_counter() - t0
    print(f"| whole transfer (20 steps, tracking) | near the grasps | {t_b:.2f} | {t_l:.2f} | {t_l / t_b:.2f}x | "
          f"{float(max((tb[-1].x[i] - tl[i][-1].x[0]).abs().max() for i in range(B))):.1e} |")
    print(f"\nfinal Q batched {np.round(tb[-1].quality, 3).tolist()}, looped "
          f"{[round(float(t[-1].quality[0]), 3) for t in tl]}")


if __name__ == "__main__":
    main()
