"""Benchmark: L1 quality of 1000 random 3- and 4-contact grasps (l = 8, μ = 0.5) in one run.

* **loop**    — a per-grasp ``scipy.spatial.ConvexHull`` loop over wrenches built with numpy (the
                reference: Q = min facet offset, 0 when not force closed; scipy's default qhull options);
* **project** — ``graspmoduli.grasps.l1_quality`` on the whole batch (torch wrenches, a vectorised
                force-closure prefilter, the compiled certified Quickhull of ``graspmoduli.grasps._hull``,
                qhull where its certificate fails), on 1 thread and on every core this process may use.

Contacts are uniform on the unit sphere with outward normals, the centre of mass at the origin.
Results must agree to 1e-9. Prints medians over --repeats runs and the throughput ratios.

Then a 200-step gradient ascent on Q over the contacts of a 4-contact grasp (SGD, lr 0.002), three
ways, each step computing Q and its gradient from the step's wrenches: **scipy from scratch** (a per-step
scipy ``ConvexHull`` with its default options, the active facet's gradient in torch), **project from
scratch** (``quality_from_wrenches`` each step) and **incremental** (``IncrementalQuality``, certified
cached hull). The quality evaluation alone is timed; building the wrenches (and the backward pass) is
common to all three and reported apart. The three trajectories must agree.

Run:  python scripts/bench_quality.py
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from scipy.spatial import ConvexHull, QhullError

from graspmoduli.grasps import Grasp, IncrementalQuality, _hull, contact_wrenches, default_tangents, l1_quality
from graspmoduli.grasps.quality import facet_value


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
    ap.add_argument("--repeats", type=int, default=3, help="runs of the batch timings (median)")
    ap.add_argument("--ascent-repeats", type=int, default=7, help="runs of the ascent timings (median)")
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"{a.n} grasps per set, l = 8, mu = 0.5, median of {a.repeats}")
    print("| contacts | loop (s) | project, 1 thread (s) | ratio | project, all cores (s) | ratio | max abs diff "
          "| force closed |")
    print("|---|---|---|---|---|---|---|---|")
    for m in (3, 4):
        n = rng.normal(size=(a.n, m, 3))
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        c = n.copy()
        g = Grasp(torch.from_numpy(c), torch.from_numpy(n), torch.zeros(a.n, 3, dtype=torch.float64))
        _hull.nearest_facets(np.zeros((1, 8, 6)))  # compile, or load numba's cache, outside the timings
        tl, t1, tp = [], [], []
        for _ in range(a.repeats):
            t = time.perf_counter()
            ref = loop_reference(c, n, 0.5, 8)
            tl.append(time.perf_counter() - t)
            t = time.perf_counter()
            q1 = l1_quality(g, mu=0.5, n_edges=8, threads=1).numpy()
            t1.append(time.perf_counter() - t)
            t = time.perf_counter()
            q = l1_quality(g, mu=0.5, n_edges=8).numpy()
            tp.append(time.perf_counter() - t)
        L, P1, P = statistics.median(tl), statistics.median(t1), statistics.median(tp)
        diff = max(np.abs(q - ref).max(), np.abs(q1 - ref).max())
        print(f"| {m} | {L:.2f} | {P1:.2f} | {L / P1:.1f}x | {P:.2f} | {L / P:.1f}x | {diff:.1e} "
              f"| {(ref > 0).mean():.2f} |", flush=True)
    print(f"(all cores = {_hull._threads(a.n, None)} threads here)")
    print("target: >= 10x the loop's throughput")
    ascent(a.ascent_repeats)


def _scipy_scratch(Wt: torch.Tensor) -> torch.Tensor:
    W = Wt.detach().numpy()
    try:
        hull = ConvexHull(W)
    except QhullError:
        return Wt.sum() * 0.0
    d = -hull.equations[:, -1]
    k = int(np.argmin(d))
    if d[k] <= 0:
        return Wt.sum() * 0.0
    return facet_value(Wt, float(d[k]), hull.simplices[k], hull.equations[k, :-1])


def ascent(repeats: int, steps: int = 200) -> None:
    rng = np.random.default_rng(3)
    n = rng.normal(size=(4, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    nt, z = torch.from_numpy(n), torch.zeros(3, dtype=torch.float64)
    T = default_tangents(nt)
    names = ("scipy from scratch", "project from scratch", "incremental")
    evals: dict[str, list[float]] = {k: [] for k in names}
    totals: dict[str, list[float]] = {k: [] for k in names}
    traces: dict[str, np.ndarray] = {}
    counts: dict[str, tuple[int, int]] = {}
    wrench_times: list[float] = []
    for _ in range(repeats):  # the three paths interleaved, so machine noise hits them alike
        for name in names:
            inc = IncrementalQuality()
            fn = {"scipy from scratch": _scipy_scratch, "project from scratch": quality_of,
                  "incremental": inc.quality_of_wrenches}[name]
            c = torch.tensor(n, requires_grad=True)
            opt = torch.optim.SGD([c], lr=0.002)
            t_eval, t_w, qs = 0.0, 0.0, []
            t0 = time.perf_counter()
            for _ in range(steps):
                opt.zero_grad()
                t = time.perf_counter()
                W = contact_wrenches(Grasp(c, nt, z, tangents=T, torque_radius=1.0))
                t_w += time.perf_counter() - t
                t = time.perf_counter()
                q = fn(W)
                t_eval += time.perf_counter() - t
                (-q).backward()
                opt.step()
                qs.append(float(q.detach()))
            totals[name].append(time.perf_counter() - t0)
            evals[name].append(t_eval)
            wrench_times.append(t_w)
            traces[name] = np.array(qs)
            counts[name] = (inc.hits, inc.misses)
    results = {k: (statistics.median(evals[k]), statistics.median(totals[k]), traces[k],
                   counts[k] if k == "incremental" else None) for k in names}
    ref = results["scipy from scratch"][2]
    print(f"\n{steps}-step gradient ascent on Q (4 contacts, l = 8), Q {ref[0]:.4f} -> {ref[-1]:.4f}")
    print("| path | quality evaluations (s) | per step (ms) | speed-up vs scipy from scratch | whole steps (s) "
          "| max |ΔQ| |")
    print("|---|---|---|---|---|---|")
    base = results["scipy from scratch"][0]
    for name, (te, tt, qs, hm) in results.items():
        extra = f" ({hm[0]} certified, {hm[1]} full hulls)" if hm else ""
        print(f"| {name}{extra} | {te:.3f} | {1e3 * te / steps:.2f} | {base / te:.1f}x | {tt:.3f} "
              f"| {np.abs(qs - ref).max():.1e} |")
    print(f"building the wrenches (common to all): {1e3 * statistics.median(wrench_times) / steps:.2f} ms per step")
    inc_t, proj_t = results["incremental"][0], results["project from scratch"][0]
    print(f"target: incremental >= 10x faster than recomputing from scratch: {base / inc_t:.1f}x vs scipy's hull, "
          f"{proj_t / inc_t:.1f}x vs the project's own (compiled) hull")


def quality_of(W: torch.Tensor) -> torch.Tensor:
    from graspmoduli.grasps import quality_from_wrenches

    return quality_from_wrenches(W)


if __name__ == "__main__":
    main()
