"""Benchmark: GP posterior mean + variance on a dense grid, against two references, in one run.

For N = 300, 1000, 3000 surface observations of the spray bottle (one depth view at 640 x 480), the
posterior mean and variance of the latent f on a 64^3 grid (262,144 points) are computed by

* **project**  — ``GPImplicitSurface.mean_and_variance`` (fast path on GPyTorch's kernel objects);
* **dense**    — a plain dense-Cholesky reference written here from the formulas with torch only
                 (distances by the |a|² + |b|² - 2 a·b matrix product, the kernel's closed form,
                 ``cholesky``, ``solve_triangular``), the hardware limit of an exact GP, in the same
                 chunks of test points as the project (~2 MiB of kernel matrix each);
* **gpytorch** — GPyTorch's default ``ExactGP`` prediction path (``model(x).mean`` / ``.variance``, its
                 default settings: for N > 800 it solves with conjugate gradients). It is evaluated in
                 chunks of 4096 points (a full grid in one call does not fit in memory) and, because it
                 is slow, on the first ``--gpytorch-points`` grid points only; its time is scaled to the
                 full grid linearly (prediction cost is linear in the number of test points once the
                 caches are built, which happens on the first chunk and is included).

The results of the three paths are compared (max |Δ|) so a fast but wrong path cannot win. Level-set
extraction (marching cubes at 65^3) is timed dense and with the narrow band.

Run:  python scripts/bench_gp.py            (about 5 minutes on a 2-core CPU)
      python scripts/bench_gp.py --sizes 300,1000 --repeats 3
Prints medians over ``--repeats`` runs and the ratios; machines are noisy, so read the ratios.
"""

from __future__ import annotations

import argparse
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
        t_proj, (m_p, v_p) = timed(lambda: gp.mean_and_variance(grid), args.repeats)
        chunk = max(256, gp_module._CHUNK_ELEMENTS // N)  # the project's chunking: compare formulas, not cache use
        R = math.sqrt(3.0) * gp.frame.side
        t_dense, (m_d, v_d) = timed(
            lambda: dense_reference(gp.train_x, gp.train_y, args.kernel, R, gp.noise, Xs, chunk), args.repeats)
        sub = grid[: args.gpytorch_points]
        gp.model.prediction_strategy = None  # drop caches: the first call builds them, as for a new model
        t_g, (m_g, v_g) = timed(lambda: gp.predict_gpytorch(sub), 1)
        t_gpy = t_g * grid.shape[0] / sub.shape[0]
        dm = float((m_p - m_d).abs().max())
        dv = float((v_p - v_d).abs().max())
        dmg = float((m_p[: sub.shape[0]] - m_g).abs().max())
        dvg = float((v_p[: sub.shape[0]] - v_g).abs().max())
        t_ls_dense, _ = timed(lambda: extract_level_set(gp, resolution=args.grid + 1, narrow_band=False), args.repeats)
        t_ls_band, ls = timed(lambda: extract_level_set(gp, resolution=args.grid + 1), args.repeats)
        rows.append((N, t_proj, t_dense, t_gpy, dm, dv, dmg, dvg, t_ls_dense, t_ls_band, ls.n_evaluated))
        print(f"N={N:5d}: project {t_proj:8.2f} s | dense reference {t_dense:8.2f} s | gpytorch default "
              f"{t_gpy:9.2f} s (scaled from {sub.shape[0]} points) | max|Δmean| vs dense {dm:.1e}, "
              f"vs gpytorch {dmg:.1e}; max|Δvar| vs dense {dv:.1e}, vs gpytorch {dvg:.1e}", flush=True)
    print()
    print("| N | project (s) | dense ref. (s) | project / dense | GPyTorch default (s) | GPyTorch / project "
          "| level set dense (s) | narrow band (s) | band speed-up |")
    print("|---|---|---|---|---|---|---|---|---|")
    for N, tp, td, tg, _, _, _, _, tld, tlb, _ in rows:
        print(f"| {N} | {tp:.2f} | {td:.2f} | {tp / td:.2f}x | {tg:.1f} | {tg / tp:.1f}x | {tld:.2f} | {tlb:.2f} "
              f"| {tld / tlb:.1f}x |")
    print("\ntargets: project / dense <= 1.3x; GPyTorch / project >= 10x at N = 1000")
    ok = [r for r in rows if r[0] >= 1000]
    if ok:
        r = min(ok, key=lambda r: r[0])
        print(f"at N = {r[0]}: project/dense = {r[1] / r[2]:.2f}x, GPyTorch/project = {r[3] / r[1]:.1f}x")


if __name__ == "__main__":
    main()
