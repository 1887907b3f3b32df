"""Benchmark: L1 quality of 1000 random 3- and 4-contact grasps (l = 8, μ = 0.5) in one run.

* **loop**    — a per-grasp ``scipy.spatial.ConvexHull`` loop over wrenches built with numpy (the
                reference: Q = min facet offset, 0 when not force closed);
* **project** — ``graspmoduli.grasps.l1_quality`` on the whole batch (torch wrenches, a force-closure
                prefilter by the min-norm point that skips the hull for grasps clearly not force
                closed, qhull for the rest).

Contacts are uniform on the unit sphere with outward normals, the centre of mass at the origin.
Results must agree to 1e-9. Prints medians over --repeats runs and the throughput ratio.

Run:  python scripts/bench_quality.py
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from scipy.spatial import ConvexHull, QhullError

from graspmoduli.grasps import Grasp, default_tangents, l1_quality


def loop_reference(contacts: np.ndarray, normals: np.ndarray, mu: float, l: int) -> np.ndarray:
    out = np.zeros(len(contacts))
    tang = default_tangents(torch.from_numpy(normals)).numpy()
    th = 2 * np.pi * np.arange(l) / l
    for i, (c, n, t1) in enumerate(zip(contacts, normals, tang)):
        t2 = np.cross(n, t1)
        f = -n[:, None, :] + mu * (np.cos(th)[None, :, None] * t1[:, None, :] + np.sin(th)[None, :, None] * t2[:, None, :])
        rho = np.linalg.norm(c, axis=1).max()
        tau = np.cross(np.broadcast_to(c[:, None, :], f.shape), f) / rho
        W = np.concatenate([f, tau], axis=-1).reshape(-1, 6)
        try:
            d = -ConvexHull(W).equations[:, -1]
            out[i] = max(float(d.min()), 0.0)
        except QhullError:
            out[i] = 0.0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"{a.n} grasps per set, l = 8, mu = 0.5, median of {a.repeats}")
    print("| contacts | loop (s) | project (s) | throughput ratio | max abs diff | force closed |")
    print("|---|---|---|---|---|---|")
    for m in (3, 4):
        n = rng.normal(size=(a.n, m, 3))
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        c = n.copy()
        g = Grasp(torch.from_numpy(c), torch.from_numpy(n), torch.zeros(a.n, 3, dtype=torch.float64))
        tl, tp = [], []
        for _ in range(a.repeats):
            t = time.perf_counter()
            ref = loop_reference(c, n, 0.5, 8)
            tl.append(time.perf_counter() - t)
            t = time.perf_counter()
            q = l1_quality(g, mu=0.5, n_edges=8).numpy()
            tp.append(time.perf_counter() - t)
        L, P = statistics.median(tl), statistics.median(tp)
        print(f"| {m} | {L:.2f} | {P:.2f} | {L / P:.2f}x | {np.abs(q - ref).max():.1e} | {(ref > 0).mean():.2f} |",
              flush=True)
    print("\ntarget: >= 10x the loop's throughput (not met: see the README)")


if __name__ == "__main__":
    main()
