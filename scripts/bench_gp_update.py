"""Benchmark: adding k touches to a GP — the project's rank-k update against GPyTorch's fantasy model and a refit.

For N = 200, 500, 1000 training points (a depth view of the spray bottle, thin-plate kernel, 16 anchors
included) and k = 1, 2, 5, 10 new surface points (probe touches of the same object, other seed), one
update is timed by

* **project**  — ``GPImplicitSurface.add_observations`` (extends the Cholesky factor by a k-row block,
                 O(N² k), and α by the bordered solve);
* **fantasy**  — GPyTorch's ``ExactGP.get_fantasy_model(x_new, y_new)`` on a model whose prediction caches
                 were built first (its requirement), under ``fast_pred_var()`` and
                 ``max_cholesky_size(10**6)``: exact Cholesky roots, and the fantasy strategy updates both the
                 mean cache and LOVE's variance cache, so the returned model predicts mean and variance
                 without another factorisation (without ``fast_pred_var`` its variance would refactorise
                 K at every call);
* **refit**    — the project's factorisation from scratch on the N + k points (``refit``).

After the update, mean and latent variance on 4096 grid points are compared (max |Δ|) with the dense
formula reference of ``bench_gp.py`` on the N + k points. Times are medians of ``--repeats`` updates of a
fresh copy, in rounds (the three methods once per round) after one untimed warm-up round (the copy
is not timed; GPyTorch's own deep copy inside ``get_fantasy_model`` is).

Run:  python scripts/bench_gp_update.py                  (about 2 minutes on a 2-core CPU)
      python scripts/bench_gp_update.py --sizes 200,1000 --ks 1,10 --repeats 9
"""

from __future__ import annotations

import argparse
import copy
import math
import statistics
import time

import gpytorch
import torch
from bench_gp import dense_reference

from graspmoduli.objects import make_object
from graspmoduli.sensing import DepthCamera, observe
from graspmoduli.surfaces import GPImplicitSurface, grid_points


def rounds(cases: dict, repeats: int) -> tuple[dict[str, float], dict]:
    """Median times of ``fn(make())`` for each ``name: (make, fn)`` of ``cases``, run in rounds (every case once
    per round, so a change of machine load hits all alike) after one untimed warm-up round; ``make`` is not
    timed. Returns ``({name: median s}, {name: last output})``."""
    times: dict[str, list[float]] = {k: [] for k in cases}
    out = {k: fn(make()) for k, (make, fn) in cases.items()}
    for _ in range(repeats):
        for k, (make, fn) in cases.items():
            x = make()
            t = time.perf_counter()
            out[k] = fn(x)
            times[k].append(time.perf_counter() - t)
    return {k: statistics.median(v) for k, v in times.items()}, out


def exact_settings():
    return gpytorch.settings.fast_pred_var(), gpytorch.settings.max_cholesky_size(10**6)


def gpytorch_predict(model, xm: torch.Tensor, chunk: int = 512) -> tuple[torch.Tensor, torch.Tensor]:
    means, variances = [], []
    a, b = exact_settings()
    with torch.no_grad(), a, b:
        for i in range(0, xm.shape[0], chunk):
            f = model(xm[i : i + chunk])
            means.append(f.mean)
            variances.append(f.variance)
    return torch.cat(means), torch.cat(variances)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="200,500,1000")
    ap.add_argument("--ks", default="1,2,5,10")
    ap.add_argument("--repeats", type=int, default=15, help="updates per measurement (median reported)")
    args = ap.parse_args()
    print(f"torch {torch.__version__}, gpytorch {gpytorch.__version__}, threads {torch.get_num_threads()}, "
          f"kernel thin_plate, median of {args.repeats}")
    mesh = make_object("spray_bottle").mesh
    cam = DepthCamera.orbit(mesh.bounds.mean(0)).with_resolution(640, 480)
    ks = [int(k) for k in args.ks.split(",")]
    touches = observe(mesh, camera=cam, n_visual=100, touches=max(ks), seed=1).haptic
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        obs = observe(mesh, camera=cam, n_visual=n - 16, touches=0, seed=0)
        base = GPImplicitSurface(obs, kernel="thin_plate")
        N = base.train_x.shape[0]
        test = grid_points(base.frame.bounds_world(), 16).reshape(-1, 3)[:4096]
        test_m = base.frame.to_model(test)
        # GPyTorch's caches, built once on the base model (get_fantasy_model requires them)
        gpytorch_predict(base.model, test_m[:16])
        R = math.sqrt(3.0) * base.frame.side
        for k in ks:
            new = touches[:k]
            new_m = base.frame.to_model(new)
            y_new = torch.zeros(k, dtype=torch.float64)

            def fantasy(model):
                a, b = exact_settings()
                with a, b:
                    return model.get_fantasy_model(new_m, y_new)

            def refit(g):
                g.model.set_train_data(torch.cat([g.train_x, new_m]), torch.cat([g.train_y, y_new]), strict=False)
                g.refit()
                return g

            t, out = rounds({"project": (lambda: copy.deepcopy(base), lambda g: (g.add_observations(new), g)[1]),
                             "fantasy": (lambda: base.model, fantasy),
                             "refit": (lambda: copy.deepcopy(base), refit)}, args.repeats)
            t_p, t_f, t_r = t["project"], t["fantasy"], t["refit"]
            gp_p, fant = out["project"], out["fantasy"]
            m_d, v_d = dense_reference(gp_p.train_x, gp_p.train_y, "thin_plate", R, base.noise, test_m, 4096)
            m_p, v_p = gp_p.mean_and_variance(test)
            m_f, v_f = gpytorch_predict(fant, test_m)
            err_p = (float((m_p - m_d).abs().max()), float((v_p - v_d).abs().max()))
            err_f = (float((m_f - m_d).abs().max()), float((v_f - v_d).abs().max()))
            rows.append((N, k, t_p, t_f, t_r, err_p, err_f))
            print(f"N={N:5d} k={k:2d}: project {t_p * 1e3:8.2f} ms | fantasy {t_f * 1e3:8.2f} ms "
                  f"({t_f / t_p:5.1f}x) | refit {t_r * 1e3:8.2f} ms ({t_r / t_p:5.1f}x) | max|Δ| vs dense: project "
                  f"{err_p[0]:.0e}/{err_p[1]:.0e}, fantasy {err_f[0]:.0e}/{err_f[1]:.0e} (mean/var)", flush=True)
    print("\n| N | k | project (ms) | GPyTorch fantasy (ms) | fantasy ÷ project | refit (ms) | refit ÷ project "
          "| max abs Δ vs dense, project mean / var | fantasy mean / var |")
    print("|---|---|---|---|---|---|---|---|---|")
    for N, k, tp, tf, tr, ep, ef in rows:
        print(f"| {N} | {k} | {tp * 1e3:.2f} | {tf * 1e3:.2f} | {tf / tp:.1f}x | {tr * 1e3:.2f} | {tr / tp:.1f}x "
              f"| {ep[0]:.0e} / {ep[1]:.0e} | {ef[0]:.0e} / {ef[1]:.0e} |")


if __name__ == "__main__":
    main()
