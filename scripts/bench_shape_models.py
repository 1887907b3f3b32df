"""The parametrised shape spaces against the GP implicit surface: shape error, fit time, and grasps planned on them.

Every object — the built-in objects at their default sizes, draws of ``envs/heldout.toml`` (mugs, spray bottles, flat
wide boxes, the frustum) and the YCB scans shipped in ``models/meshes/ycb`` — is seen once and touched 5 times with
the probe (``--seeds``), and the same observation is fitted with each shape
model: ``gp`` (the thin-plate GP, the reference), ``sph`` (spherical harmonics to degree 6), ``cyl`` (cylindrical
coordinates, Fourier orders 4 × Legendre degree 4), ``rev`` (a surface of revolution, Legendre degree 6). For each:

* the fit's wall time (median of 5 fits) and the zero level set's Chamfer distance and F-score at 5 mm to the true
  mesh (marching cubes at 65³);
* ``graspmoduli.plan`` on that shape (16 chains × 100 steps, no verify touches: the parametrised shapes have no
  posterior to update), scored on the estimate (force closed: Q > 0, residual and penetration < 2 mm), against the
  true mesh (contact residual) and in MuJoCo on the true mesh (the project's protocol), with its wall time.

Prints the table (medians, rates with Wilson 95 % intervals, each model's fit time and Chamfer against the GP's as
ratios) and writes every record with ``--json``. One object and model per task on a local Ray cluster
(``--workers``, default 2).

Run:  python scripts/bench_shape_models.py --json docs/shape_models_benchmark.json     (~15 min on 2 cores)
      python scripts/bench_shape_models.py --replot docs/shape_models_benchmark.json
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_grasp import YCB, _label, _object, heldout_specs, run_on_ray, wilson  # noqa: E402

MODELS = ("gp", "sph", "cyl", "rev")
BUILTIN = ("bottle", "box", "cylinder", "sphere", "spray_bottle", "mug")


def run_one(spec: tuple[str, object], model: str, seed: int = 0, plan: bool = True, index: int = 0) -> dict:
    """One object and shape model: the fit's time and shape error, and a grasp planned on it."""
    import warnings

    import graspmoduli as gm
    from graspmoduli.pipeline.results import physics_line
    from graspmoduli.surfaces import GPImplicitSurface, fit_shape_model

    warnings.simplefilter("ignore")
    obj = _object(spec)
    rec = {"object": _label(spec, obj), "model": model, "seed": seed, "index": index,
           "extent_m": float(obj.extent.max())}
    try:
        r = gm.reconstruct(obj, touches=5, seed=seed, shape_model=model)
        fits = []
        for _ in range(5):
            t0 = time.perf_counter()
            if model == "gp":
                GPImplicitSurface(r.observation)
            else:
                fit_shape_model(r.observation, model)
            fits.append(time.perf_counter() - t0)
        m = r.metrics
        rec.update(fit_s=float(np.median(fits)), chamfer_m=float(m.chamfer), fscore_5mm=float(m.fscore[0.005]))
        if plan:
            p = gm.plan(r, seed=seed)
            rec.update(plan_s=p.time_s - (p.physics.time_s if p.physics is not None else 0.0),
                       estimate_success=bool(p.estimate_success), true_residual_m=float(p.true_mesh.residual_m),
                       true_quality=float(p.true_mesh.quality), physics=bool(p.physics.success),
                       physics_line=physics_line(p.physics), grasp_type=p.planner.get("grasp_type"))
    except Exception as exc:  # noqa: BLE001 - a failure is a row of the table, never a lost run
        rec.update(error=f"{type(exc).__name__}: {exc}", estimate_success=False, physics=False)
    return rec


def table(records: list[dict]) -> str:
    rows = ["| shape model | objects | median Chamfer | Chamfer / GP's (median of ratios) | median F@5 mm | median fit "
            "| force closed on the estimate | holds in MuJoCo (95 % CI) | median true-mesh residual | median plan time |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    gp = {(r["object"], r["seed"]): r for r in records if r["model"] == "gp" and "chamfer_m" in r}
    for m in MODELS:
        rs = [r for r in records if r["model"] == m]
        if not rs:
            continue
        ok = [r for r in rs if "chamfer_m" in r]
        n = len(rs)
        ratio = [r["chamfer_m"] / gp[(r["object"], r["seed"])]["chamfer_m"] for r in ok if (r["object"], r["seed"]) in gp]
        k_est, k_phys = sum(r.get("estimate_success", False) for r in rs), sum(r.get("physics", False) for r in rs)
        lo, hi = wilson(k_phys, n)
        planned = any("plan_s" in r or "error" in r for r in rs)
        res = [r["true_residual_m"] for r in rs if r.get("true_residual_m") is not None]
        plan_s = [r["plan_s"] for r in rs if "plan_s" in r]
        med = (lambda v, f, unit: f"{np.median(v) * f:.1f} {unit}" if v else "–")
        rows.append(f"| {m} | {n} | {med([r['chamfer_m'] for r in ok], 1000, 'mm')} | "
                    f"{np.median(ratio):.2f} | {np.median([r['fscore_5mm'] for r in ok]):.2f} | "
                    f"{np.median([r['fit_s'] for r in ok]) * 1000:.1f} ms | "
                    + (f"{k_est}/{n} | {k_phys}/{n} ({lo * 100:.0f}–{hi * 100:.0f} %) | {med(res, 1000, 'mm')} | "
                       f"{med(plan_s, 1, 's')} |" if planned else "– | – | – | – |"))
    per = ["", "| object | " + " | ".join(MODELS) + " |", "|---|" + "---|" * len(MODELS)]
    for name, seed in dict.fromkeys((r["object"], r["seed"]) for r in records):
        cells = []
        for m in MODELS:
            r = next((r for r in records if (r["object"], r["seed"], r["model"]) == (name, seed, m)), None)
            if r is None or "chamfer_m" not in r:
                cells.append("" if r is None else f"error: {r.get('error', '')[:40]}")
                continue
            verdict = "" if "physics" not in r or "plan_s" not in r else (
                ", holds" if r["physics"] else (", fails" if r["estimate_success"] else ", no grasp"))
            cells.append(f"{r['chamfer_m'] * 1000:.1f} mm{verdict}")
        per.append(f"| {name}{f' (seed {seed})' if len({r['seed'] for r in records}) > 1 else ''} | "
                   + " | ".join(cells) + " |")
    return "\n".join(rows + per)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--builtin", nargs="*", default=list(BUILTIN), help="built-in objects at their default sizes")
    ap.add_argument("--heldout-draws", type=int, default=8, help="objects drawn from envs/heldout.toml")
    ap.add_argument("--ycb", nargs="*", default=YCB, help="YCB scans (models/meshes/ycb)")
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="sensing seeds (default 0)")
    ap.add_argument("--no-plan", action="store_true", help="shape error and fit time only")
    ap.add_argument("--workers", type=int, default=2, help="local Ray cluster CPUs")
    ap.add_argument("--json", type=Path, help="write every record here")
    ap.add_argument("--replot", type=Path, help="print the table from a --json file")
    args = ap.parse_args()
    if args.replot:
        print(table(json.loads(args.replot.read_text())["records"]))
        return
    specs = [("builtin", n) for n in args.builtin] + heldout_specs(args.heldout_draws, args.ycb)
    jobs = [(s, m, seed, not args.no_plan, i) for seed in args.seeds for i, s in enumerate(specs) for m in args.models]
    records = run_on_ray(run_one, jobs, args.workers, "bench_shape_models")
    records.sort(key=lambda r: (r["seed"], r["index"], MODELS.index(r["model"])))
    print(table(records))
    if args.json:
        args.json.write_text(json.dumps({"records": records, "workers": args.workers,
                                         "command": shlex.join(["python", "scripts/bench_shape_models.py",
                                                                *sys.argv[1:]])}, indent=1) + "\n")


if __name__ == "__main__":
    main()
