"""Benchmark: GP posterior mean + variance on a dense grid, against two references, in one run.

For N = 300, 1000, 3000 surface observations of the spray bottle (one depth view at 640 x 480), the
posterior mean and variance of the latent f on a 64^3 grid (262,144 points) are computed by

* **project**  — ``GPImplicitSurface.mean_and_variance`` (fast path on GPyTorch's kernel objects);
* **dense**    — a plain dense-Cholesky reference written here from the formulas with torch only
                 (distances by the |a|² + |b|² - 2 a·b matrix product, the kernel's closed form,
                 ``cholesky``, ``solve_triangular``), the hardware limit of an exact GP, in the same
                 chunks of test points as the project (~2 MiB of kernel matrix each);
* **gpytorch** — GPyTorch's default ``ExactGP`` prediction path (``model(x).mean`` / ``.variance``, its
                 default settings: for N > 800 it solves with conjugate gradients), in chunks of 4096
                 points, caches dropped first (their build on the first chunk is included);
* **cholesky** — GPyTorch with ``max_cholesky_size(10**6)``: exact dense Cholesky solves, no CG;
* **LOVE**     — GPyTorch with ``fast_pred_var()`` (LOVE: a cached rank-``max_root_decomposition_size``
                 Lanczos root of K^{-1} for the variance; default settings, so CG for the mean at N > 800);
* **LOVE+chol**— ``fast_pred_var()`` with ``max_cholesky_size(10**6)``: the cached root is the exact
                 inverse Cholesky factor, the variance one dense product per chunk.

The three tuned GPyTorch configurations run as a GPyTorch user would: ``model.eval()``,
``torch.no_grad()``, the prediction caches built once by a warm-up call on 16 points (timed and printed
apart: the project's factorisation is made at construction and not timed either), then the chunk size
that is fastest for that configuration (a sweep over 256 .. 4096 points per call on 4096 grid points:
GPyTorch 1.15's ``ExactGP`` evaluates the m x m test-test kernel block of every call densely, and without
LOVE it refactorises K per call, so the best chunk is an interior one). The GPyTorch paths are timed on
the first ``--gpytorch-points`` grid points and scaled to the full grid linearly (their cost is linear in
the number of test points once the caches exist).

The results of all paths are compared against the dense reference (max |Δ|) so a fast but wrong path cannot win. Level-set
extraction (marching cubes at 65^3) is timed dense and with the narrow band.

Run:  python scripts/bench_gp.py            (about 10 minutes on a 2-core CPU)
      python scripts/bench_gp.py --sizes 300,1000 --repeats 3
Prints medians over ``--repeats`` runs and the ratios; machines are noisy, so read the ratios.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import math
import statistics
import time

import gpytorch
import torch

import graspmoduli.surfaces.gp as gp_module
from graspmoduli.objects import make_object
from graspmoduli.sensing import DepthCamera, observe
from graspmoduli.surfaces import GPImplicitSurface, extract_level_set, grid_points


def dense_reference(X: torch.Tensor, y: torch.Tensor, kernel: str, R: float, noise: float, Xs: torch.Tensor,
                    chunk: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Exact GP mean and latent variance from the formulas (no gpytorch)."""

    def k(r: torch.Tensor) -> torch.Tensor:
        if kernel == "thin_plate":
            return (2 * r - 3 * R) * r * r + R**3
        a = math.sqrt(3.0) * r
        return (1 + a) * torch.exp(-a)

    def dist(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        sq = (a * a).sum(-1, keepdim=True) + (b * b).sum(-1) - 2.0 * a @ b.T
        return sq.clamp_min_(0.0).sqrt_()

    K = k(dist(X, X)) + noise * torch.eye(X.shape[0], dtype=X.dtype)
    L = torch.linalg.cholesky(K)
    alpha = torch.cholesky_solve(y.unsqueeze(-1), L).squeeze(-1)
    k0 = float(k(torch.zeros((), dtype=X.dtype)))
    means, variances = [], []
    for i in range(0, Xs.shape[0], chunk):
        Ks = k(dist(Xs[i : i + chunk], X))
        means.append(Ks @ alpha)
        V = torch.linalg.solve_triangular(L, Ks.T, upper=False)
        variances.append(torch.clamp(k0 - (V * V).sum(0), min=0.0))
    return torch.cat(means), torch.cat(variances)


def timed(fn, repeats: int):
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="300,1000,3000")
    ap.add_argument("--grid", type=int, default=64)
    ap.add_argument("--kernel", default="thin_plate", choices=["thin_plate", "matern32"])
    ap.add_argument("--repeats", type=int, default=1, help="runs per measurement (median reported)")
    ap.add_argument("--points", type=int, default=0,
                    help="grid points given to the project and dense paths (0: all; else scaled to the grid)")
    ap.add_argument("--gpytorch-points", type=int, default=16384,
                    help="grid points given to the GPyTorch path (its time is scaled to the full grid)")
    args = ap.parse_args()
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, gpytorch {gpytorch.__version__}, threads {torch.get_num_threads()}, "
          f"kernel {args.kernel}, grid {args.grid}^3 = {args.grid ** 3} points, median of {args.repeats}")
    mesh = make_object("spray_bottle").mesh
    cam = DepthCamera.orbit(mesh.bounds.mean(0)).with_resolution(640, 480)
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        obs = observe(mesh, camera=cam, n_visual=n - 16, touches=0, seed=0)  # + 16 anchors = N
        gp = GPImplicitSurface(obs, kernel=args.kernel)
        N = gp.train_x.shape[0]
        grid = grid_points(gp.frame.bounds_world(), args.grid).reshape(-1, 3)
        Xs = gp.frame.to_model(grid)
        pts = grid[: args.points] if args.points else grid
        scale_p = grid.shape[0] / pts.shape[0]
        Xp = gp.frame.to_model(pts)
        chunk = max(256, gp_module._CHUNK_ELEMENTS // N)  # the project's chunking: compare formulas, not cache use
        R = math.sqrt(3.0) * gp.frame.side
        sub = grid[: min(args.gpytorch_points, pts.shape[0])]
        scale = grid.shape[0] / sub.shape[0]
        xs = Xs[: sub.shape[0]]
        # the tuned GPyTorch configurations: caches built once, chunk chosen (not timed in the rounds below)
        tuned = {name: gpytorch_setup(gp, settings, xs) for name, settings in GPYTORCH_CONFIGS.items()}
        # rounds: every path once per round, so a change of machine load hits all of them alike
        times: dict[str, list[float]] = {k: [] for k in ("project", "dense", *tuned)}
        for _ in range(args.repeats):
            t, (m_p, v_p) = timed(lambda: gp.mean_and_variance(pts), 1)
            times["project"].append(t * scale_p)
            t, (m_d, v_d) = timed(lambda: dense_reference(gp.train_x, gp.train_y, args.kernel, R, gp.noise, Xp, chunk), 1)
            times["dense"].append(t * scale_p)
            for name, (run, c, _) in tuned.items():
                t, _ = timed(lambda: run(xs, c), 1)
                times[name].append(t * scale)
        t_proj, t_dense = statistics.median(times["project"]), statistics.median(times["dense"])
        m_ds, v_ds = m_d[: sub.shape[0]], v_d[: sub.shape[0]]
        gp.model.prediction_strategy = None  # drop caches: the first call builds them, as for a new model
        t_g, (m_g, v_g) = timed(lambda: gp.predict_gpytorch(sub), 1)
        paths = {"default": (t_g * scale, float("nan"), 4096, m_g, v_g)}
        for name, (run, c, t_warm) in tuned.items():
            m, v = run(xs, c)
            paths[name] = (statistics.median(times[name]), t_warm, c, m, v)
        errors = {k: (float((m - m_ds).abs().max()), float((v - v_ds).abs().max())) for k, (_, _, _, m, v) in
                  paths.items()}
        dm = float((m_p - m_d).abs().max())
        dv = float((v_p - v_d).abs().max())
        t_ls_dense, _ = timed(lambda: extract_level_set(gp, resolution=args.grid + 1, narrow_band=False), args.repeats)
        t_ls_band, ls = timed(lambda: extract_level_set(gp, resolution=args.grid + 1), args.repeats)
        rows.append((N, t_proj, t_dense, dm, dv, paths, errors, t_ls_dense, t_ls_band))
        print(f"N={N:5d}: project {t_proj:8.2f} s | dense reference {t_dense:8.2f} s (from {pts.shape[0]} points) | "
              f"max|Δmean| {dm:.1e}, "
              f"max|Δvar| {dv:.1e} vs dense", flush=True)
        for k, (t, t_warm, c, _, _) in paths.items():
            warm = "cache build included" if math.isnan(t_warm) else f"cache build {t_warm:.3f} s apart"
            print(f"         gpytorch {k:10s} {t:9.2f} s (scaled from {sub.shape[0]} points; chunk {c}, {warm}) "
                  f"= {t / t_proj:5.1f}x project | max|Δmean| {errors[k][0]:.1e}, "
                  f"max|Δvar| {errors[k][1]:.1e} vs dense", flush=True)
    names = list(rows[0][5]) if rows else []
    print()
    print("| N | project (s) | dense ref. (s) | project / dense | "
          + " | ".join(f"GPyTorch {k} (s) | ÷ project" for k in names) + " |")
    print("|---|---|---|---|" + "---|---|" * len(names))
    for N, tp, td, _, _, paths, _, _, _ in rows:
        print(f"| {N} | {tp:.2f} | {td:.2f} | {tp / td:.2f}x | "
              + " | ".join(f"{paths[k][0]:.2f} | {paths[k][0] / tp:.1f}x" for k in names) + " |")
    print()
    print("| N | max abs Δ vs dense: project mean / var | " + " | ".join(f"{k} mean / var" for k in names) + " |")
    print("|---|---|" + "---|" * len(names))
    for N, _, _, dm, dv, _, errors, _, _ in rows:
        print(f"| {N} | {dm:.0e} / {dv:.0e} | " + " | ".join(f"{errors[k][0]:.0e} / {errors[k][1]:.0e}" for k in names)
              + " |")
    print()
    print("| N | level set dense (s) | narrow band (s) | band speed-up |")
    print("|---|---|---|---|")
    for N, *_, tld, tlb in rows:
        print(f"| {N} | {tld:.2f} | {tlb:.2f} | {tld / tlb:.1f}x |")
    print("\ntargets: project / dense <= 1.3x; GPyTorch default / project >= 10x at N = 1000")


GPYTORCH_CONFIGS = {
    "cholesky": (gpytorch.settings.max_cholesky_size(10**6),),
    "LOVE": (gpytorch.settings.fast_pred_var(),),
    "LOVE+chol": (gpytorch.settings.fast_pred_var(), gpytorch.settings.max_cholesky_size(10**6)),
}


def gpytorch_setup(gp: GPImplicitSurface, settings, xm: torch.Tensor, chunks=(256, 512, 1024, 2048, 4096),
                   sweep_points: int = 4096):
    """GPyTorch's ``model(x)`` under ``settings``, set up as a GPyTorch user would: eval mode, no_grad, the
    caches built once by a 16-point warm-up (timed), the fastest chunk of ``chunks`` (swept on the first
    ``sweep_points`` of ``xm``). Returns ``(run(x, chunk) -> (mean, variance), chunk, warm-up time)``; the
    caches stay on the model for the calls of ``run``."""
    gp.model.prediction_strategy = None
    model = copy.deepcopy(gp.model)  # its own caches, kept between calls
    model.eval()

    def run(x: torch.Tensor, c: int) -> tuple[torch.Tensor, torch.Tensor]:
        means, variances = [], []
        with contextlib.ExitStack() as stack, torch.no_grad():
            for s in settings:
                stack.enter_context(s)
            for i in range(0, x.shape[0], c):
                f = model(x[i : i + c])
                means.append(f.mean)
                variances.append(f.variance)
        return torch.cat(means), torch.cat(variances)

    t_warm, _ = timed(lambda: run(xm[:16], 16), 1)
    sweep = {c: timed(lambda: run(xm[:sweep_points], c), 1)[0] for c in chunks}
    return run, min(sweep, key=sweep.get), t_warm

if __name__ == "__main__":
    main()
