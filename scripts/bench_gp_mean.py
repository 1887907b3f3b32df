"""Benchmark: the thin-plate GP mean with its gradient (and Hessian) at the queries grasp optimisation makes.

A GP of the spray bottle from one depth view and 5 touches (N training points with its 16 anchors) is evaluated,
in one run, by

* **compiled** — :func:`graspmoduli.surfaces.gp.thin_plate_mean`: one pass over the training points per block of
                 test points (numba, :mod:`graspmoduli.surfaces._thin_plate`), the project's path;
* **torch**    — :func:`~graspmoduli.surfaces.gp.thin_plate_mean_expansion`: the (m, N) distance matrix and the
                 r² parts from moments of the training points, each pass one torch operation;
* **generic**  — :func:`~graspmoduli.surfaces.gp.radial_expansion`: the kernel matrix K(c, X) from the distance
                 matrix, ``K @ α``, the gradient from the same matrix (any radial kernel),

at the three kinds of query of a grasp: the hand's ~1,100 collision samples and contacts (mean and gradient:
every evaluation of the grasp objective), the contacts' Hessians (3 points) and the 40³ centre-of-mass grid (the
mean alone), each in the chunks the surface uses. One thread, medians of ``--repeats`` timings, and the largest
difference of the compiled and the torch paths from the generic expansion, relative to its largest value (so a
fast but wrong path cannot win: more than 1e-9 stops the run).

Run:  python scripts/bench_gp_mean.py            (about a minute on a 2-core CPU)
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from graspmoduli.objects import make_object
from graspmoduli.sensing import observe
from graspmoduli.surfaces import GPImplicitSurface
from graspmoduli.surfaces.gp import (
    _chunked,
    radial_expansion,
    thin_plate_mean,
    thin_plate_mean_expansion,
    thin_plate_moments,
)


def timed(fn, repeats: int) -> tuple[float, tuple]:
    out = fn()  # warm: numba compiles (or loads its cache) on the first call
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="250,450,1000", help="training points N (comma separated)")
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    torch.set_num_threads(1)
    obj = make_object("spray_bottle")
    g = torch.Generator().manual_seed(0)
    print("| N | query | points | compiled (ms) | torch expansion (ms) | ratio | generic (ms) | ratio "
          "| max rel diff: compiled / torch |")
    print("|---|---|---|---|---|---|---|---|---|")
    for N in (int(s) for s in args.sizes.split(",")):
        touches = 5
        gp = GPImplicitSurface(observe(obj.mesh, n_visual=max(N - 16 - touches, 50), touches=touches, seed=0))
        X, alpha, R, profiles = gp.train_x, gp.alpha, gp.thin_plate_radius, gp.radial_profiles
        moments = thin_plate_moments(X, alpha)
        lo, hi = (torch.from_numpy(b) for b in gp.frame.bounds_world())
        hand = gp.frame.to_model(lo + (hi - lo) * (0.3 + 0.4 * torch.rand(1100, 3, generator=g, dtype=torch.float64)))
        axes = [torch.linspace(-1.2, 1.2, 40, dtype=torch.float64)] * 3
        grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        queries = [("hand points: mean + gradient", hand, True, False),
                   ("contacts: mean + gradient + Hessian", hand[:3], True, True),
                   ("40³ grid: mean", grid, False, False)]
        for name, c, grad, hess in queries:
            def run(kind, c=c, grad=grad, hess=hess):
                parts = []
                for ch in _chunked(c, X.shape[0]):
                    if kind == "compiled":
                        parts.append(thin_plate_mean(ch, X, alpha, R, hess, grad))
                    elif kind == "torch":  # with the training-side moments kept, as the surface keeps them
                        parts.append(thin_plate_mean_expansion(ch, X, alpha, R, hess, moments, grad))
                    else:
                        K, G, H = radial_expansion(ch, X, alpha, profiles, grad, hess)
                        parts.append((K @ alpha, G, H))
                return tuple(None if p[0] is None else torch.cat(p) for p in zip(*parts))

            t = {}
            outs = {}
            for kind in ("compiled", "torch", "generic"):
                t[kind], outs[kind] = timed(lambda kind=kind: run(kind), args.repeats)
            ref = outs["generic"]
            diff = {kind: max(float((a - b).abs().max() / b.abs().max()) for a, b in zip(outs[kind], ref)
                              if b is not None) for kind in ("compiled", "torch")}
            if max(diff.values()) > 1e-9:
                raise SystemExit(f"bench_gp_mean: a path differs from the generic expansion by {max(diff.values()):.1e}")
            print(f"| {X.shape[0]} | {name} | {c.shape[0]:,} | {t['compiled'] * 1e3:.2f} | {t['torch'] * 1e3:.2f} | "
                  f"{t['torch'] / t['compiled']:.1f}x | {t['generic'] * 1e3:.2f} | {t['generic'] / t['compiled']:.1f}x "
                  f"| {diff['compiled']:.1e} / {diff['torch']:.1e} |")


if __name__ == "__main__":
    main()
