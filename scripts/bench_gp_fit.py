"""Benchmark: Matérn-3/2 length-scale by L-BFGS-B (the project) against the former Adam loop and a grid.

For each object, one depth view and 5 touches (``observe(obj.mesh, touches=5, seed=0)``, the CLI's
``graspmoduli reconstruct --kernel matern32 --fit-hyperparameters``), the exact marginal likelihood of the
Matérn-3/2 GP is maximised over its length-scale l by

* **project** — ``GPImplicitSurface.fit_hyperparameters()`` (scipy L-BFGS-B on GPyTorch's exact MLL);
* **adam**    — the loop it replaced: ``torch.optim.Adam(lr=0.05)``, 100 iterations, same objective;
* **grid**    — the closed-form objective -log p(y | X, l) / N written here from the formula (dense
                Cholesky, no gpytorch), on a log grid of ``--grid`` length-scales: the reference optimum.

Prints the final length-scale, -log p / N and the wall time of each (median of ``--repeats``) and the
ratios, from one run.

Run:  python scripts/bench_gp_fit.py                    (about a minute on a 2-core CPU)
      python scripts/bench_gp_fit.py --objects box,mug --repeats 5
"""

from __future__ import annotations

import argparse
import math

import gpytorch
import torch
from bench_gp import timed  # scripts/ is on sys.path when this runs as a script

from graspmoduli.objects import make_object
from graspmoduli.sensing import observe
from graspmoduli.surfaces import GPImplicitSurface


def adam_fit(gp: GPImplicitSurface, n_iter: int = 100, lr: float = 0.05) -> float:
    """The former ``fit_hyperparameters``: Adam on the exact MLL; returns the final -log p / N."""
    params = [p for p in gp.kernel.parameters() if p.requires_grad]
    gp.model.train()
    gp.likelihood.train()
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(gp.likelihood, gp.model)
    opt = torch.optim.Adam(params, lr=lr)
    with gpytorch.settings.max_cholesky_size(100_000):
        for _ in range(n_iter):
            opt.zero_grad()
            loss = -mll(gp.model(gp.train_x), gp.train_y)
            loss.backward()
            opt.step()
    gp.model.eval()
    gp.likelihood.eval()
    gp.refit()
    return exact_nll(gp.train_x, gp.train_y, float(gp.kernel.lengthscale.detach()), gp.noise)


def exact_nll(X: torch.Tensor, y: torch.Tensor, lengthscale: float, noise: float) -> float:
    """-log p(y | X, l) / N of a zero-mean Matérn-3/2 GP, from the formula."""
    r = torch.cdist(X, X)
    a = math.sqrt(3.0) * r / lengthscale
    K = (1 + a) * torch.exp(-a) + noise * torch.eye(X.shape[0], dtype=X.dtype)
    L = torch.linalg.cholesky(K)
    z = torch.linalg.solve_triangular(L, y.unsqueeze(-1), upper=False).squeeze(-1)
    n = X.shape[0]
    return float(0.5 * (z @ z) + torch.log(L.diagonal()).sum() + 0.5 * n * math.log(2 * math.pi)) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default="box,mug,spray_bottle")
    ap.add_argument("--repeats", type=int, default=3, help="runs per measurement (median reported)")
    ap.add_argument("--grid", type=int, default=400, help="length-scales on the log grid 0.05 .. 20")
    args = ap.parse_args()
    print(f"torch {torch.__version__}, gpytorch {gpytorch.__version__}, threads {torch.get_num_threads()}, "
          f"kernel matern32 (start l = 1), median of {args.repeats}")
    rows = []
    for name in args.objects.split(","):
        obs = observe(make_object(name).mesh, touches=5, seed=0)

        def project():
            gp = GPImplicitSurface(obs, kernel="matern32")
            fit = gp.fit_hyperparameters()
            return gp, fit

        def adam():
            gp = GPImplicitSurface(obs, kernel="matern32")
            return gp, adam_fit(gp)

        t_p, (gp_p, fit) = timed(project, args.repeats)
        t_a, (gp_a, nll_a) = timed(adam, args.repeats)
        t_build, gp0 = timed(lambda: GPImplicitSurface(obs, kernel="matern32"), args.repeats)
        X, y, noise = gp0.train_x, gp0.train_y, gp0.noise
        grid = torch.logspace(math.log10(0.05), math.log10(20.0), args.grid, dtype=torch.float64).tolist()
        t_g, nlls = timed(lambda: [exact_nll(X, y, ls, noise) for ls in grid], 1)
        i = min(range(len(grid)), key=nlls.__getitem__)
        l_p, l_a = float(gp_p.kernel.lengthscale.detach()), float(gp_a.kernel.lengthscale.detach())
        nll_p = exact_nll(X, y, l_p, noise)
        rows.append((name, X.shape[0], l_p, nll_p, t_p - t_build, fit.n_iterations, fit.n_evaluations,
                     l_a, nll_a, t_a - t_build, grid[i], nlls[i], exact_nll(X, y, 1.0, noise)))
        print(f"{name}: N={X.shape[0]}  project l={l_p:.4f} nll={nll_p:.6f} {t_p - t_build:.3f} s "
              f"({fit.n_iterations} it, {fit.n_evaluations} ev) | adam l={l_a:.4f} nll={nll_a:.6f} "
              f"{t_a - t_build:.3f} s | grid ({args.grid}) l={grid[i]:.4f} nll={nlls[i]:.6f}", flush=True)
    print("\n| object | N | -log p/N at l = 1 | L-BFGS l | L-BFGS -log p/N | L-BFGS (s) | it / evals | Adam l "
          "| Adam -log p/N | Adam (s) | Adam / L-BFGS time | grid l | grid -log p/N |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, n, lp, nlp, tp, it, ev, la, nla, ta, lg, nlg, nl1 in rows:
        print(f"| {name} | {n} | {nl1:.5f} | {lp:.4f} | {nlp:.5f} | {tp:.3f} | {it} / {ev} | {la:.4f} | {nla:.5f} "
              f"| {ta:.3f} | {ta / tp:.1f}x | {lg:.4f} | {nlg:.5f} |")
    print("\ntimes exclude building the GP (median "
          f"{t_build * 1e3:.1f} ms for the last object); -log p/N of all three from the same formula")


if __name__ == "__main__":
    main()
