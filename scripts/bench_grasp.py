"""The grasp library against planning from scratch, on held-out objects: time, success, physics.

For every held-out object — draws of ``envs/heldout.toml`` (mugs, spray bottles, flat wide boxes, the frustum)
and the YCB scans shipped in ``models/meshes/ycb`` (none of them used to build the library) — one depth view
and 5 probe touches (seed 0), then:

  (a) library:   ``graspmoduli.grasp`` as shipped: the nearest prototypes' grasps carried to the estimate, then
                 checked by the default verify touches (the hand closes at the grasp on the real object; each
                 disagreement updates the estimate and the grasp is carried onto it); where no prototype's grasp
                 is force closed on the estimate, a grasp planned from scratch instead (the fallback);
  (a') library_carry: the library alone: no verify touches, no fallback (the library's grasp synthesis, what (b)
                 does from scratch);
  (b) planner:   ``graspmoduli.plan`` from scratch on the same estimate (16 chains x 100 steps);
  (c) true mesh: the same planner on a GP fitted to 400 points all over the true mesh (no unseen side; an
                 upper reference for what the planner can do with a perfect view).

Each grasp is scored on the estimate (force closed: Q > 0, residual and penetration < 2 mm), against the true
mesh (Q, contact residual) and in MuJoCo on the true mesh (the project's protocol). Wall time is after sensing
(GP fit and everything after it; not the physics check). Prints the table (medians, rates with Wilson 95 %
intervals, the time ratio (b)/(a)) and writes every record with ``--json``.

The jobs run on a local Ray cluster (``--workers``, default 2): one object and one method per task, so on a
2-core machine two grasps are timed side by side; every method runs under the same load.

Run:  python scripts/bench_grasp.py --json docs/grasp_benchmark.json          (~30 min on 2 cores)
      python scripts/bench_grasp.py --replot docs/grasp_benchmark.json        (the table from the records)
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path

import numpy as np

YCB = ["banana", "cracker_box", "foam_brick", "gelatin_box", "master_chef_can", "mustard_bottle",
       "potted_meat_can", "power_drill", "scissors", "tomato_soup_can"]
METHODS = ("library", "library_carry", "planner", "true_mesh")


def _object(spec):
    from graspmoduli._resources import data_path
    from graspmoduli.exploration.object_sets import load_object_set
    from graspmoduli.objects import load_mesh

    kind, value = spec
    if kind == "ycb":
        return load_mesh(data_path(f"models/meshes/ycb/{value}.obj"))
    if kind == "builtin":  # a built-in object at its default size (not held out: the README's objects)
        from graspmoduli.objects import resolve_object

        return resolve_object(value)
    obj = load_object_set("heldout").sample(np.random.default_rng([7, value]))
    return obj


def full_surface_observation(obj, seed: int = 0):
    """400 points all over the true mesh (300 seen, 100 touched with their normals): no unseen side."""
    from graspmoduli.sensing.observation import Observation

    pts, faces = obj.mesh.sample(400, return_index=True, seed=seed)
    return Observation.from_arrays(pts[:300], pts[300:], obj.mesh.face_normals[faces][300:])


def _label(spec, obj) -> str:
    return f"{spec[0]}:{spec[1]}" if spec[0] in ("ycb", "builtin") else f"heldout{spec[1]}:{obj.name}"


def run_one(spec, method: str, seed: int = 0, index: int = 0, library: str | None = None) -> dict:
    """One object, one method: the grasp's verdicts and its time after sensing."""
    import warnings

    import graspmoduli as gm
    from graspmoduli.pipeline.sensing import reconstruct

    warnings.simplefilter("ignore")
    obj = _object(spec)
    t0 = time.perf_counter()
    rec = {"object": _label(spec, obj), "method": method, "extent_m": float(obj.extent.max()), "index": index}
    try:
        if method == "true_mesh":
            r_obs = reconstruct(obj, observation=full_surface_observation(obj, seed))
        else:
            r_obs = reconstruct(obj, touches=5, seed=seed)
        t0 = time.perf_counter()
        if method in ("library", "library_carry"):
            alone = {"verify_touches": 0, "fallback": False} if method == "library_carry" else {}
            r = gm.grasp(r_obs, seed=seed, library=library, **alone)
            rec["after_sensing_s"] = r.timings["after_sensing_s"]
            rec.update(prototype=r.prototype, prototypes_tried=len(r.candidates), transfers_s=r.timings["transfers_s"],
                       fallback=r.fallback is not None, fallback_plan_s=r.timings["fallback_plan_s"],
                       verify_s=r.timings["verify_s"], grasp_type=r.grasp.extra.get("grasp_type"))
        else:
            r = gm.plan(r_obs, seed=seed)
            rec["after_sensing_s"] = r.time_s + r_obs.timings["fit_s"]
            rec["grasp_type"] = r.planner.get("grasp_type")
        rec["wall_incl_physics_s"] = time.perf_counter() - t0
        t = r.true_mesh
        rec.update(estimate_success=bool(r.estimate_success), quality=float(r.grasp.quality[0]),
                   true_quality=float(t.quality), true_residual_m=float(t.residual_m),
                   physics=bool(r.physics.success), physics_line=gm.pipeline.results.physics_line(r.physics))
    except Exception as exc:  # noqa: BLE001 - a failure is a row of the table (no grasp, an error), never a lost run
        import traceback

        rec.update(estimate_success=False, physics=False, error=f"{type(exc).__name__}: {exc}", quality=0.0,
                   true_quality=0.0, true_residual_m=None, after_sensing_s=time.perf_counter() - t0,
                   traceback=None if isinstance(exc, gm.pipeline.NoLibraryGraspError) else traceback.format_exc())
    return rec


def heldout_specs(draws: int, ycb) -> list[tuple[str, object]]:
    """The held-out objects: ``draws`` draws of envs/heldout.toml, then the named YCB scans."""
    return [("heldout", i) for i in range(draws)] + [("ycb", n) for n in ycb]


def run_on_ray(fn, jobs: list[tuple], workers: int, desc: str) -> list[dict]:
    """``fn(*job)`` for every job on a local Ray cluster of ``workers`` CPUs (one CPU per task), with a progress
    bar; the records in the order they finish."""
    import ray
    from tqdm import tqdm

    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    task = ray.remote(num_cpus=1, max_retries=0)(fn)
    pending, records = [task.remote(*job) for job in jobs], []
    with tqdm(total=len(pending), desc=desc) as bar:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            records.append(ray.get(ready[0]))
            bar.update()
    ray.shutdown()
    return records


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def table(records: list[dict]) -> str:
    head = ("| method | objects | force closed on the estimate | holds in MuJoCo | median true-mesh Q | "
            "median true-mesh residual | median time after sensing |")
    rows = [head, "|---|---|---|---|---|---|---|"]
    med_t = {}
    for m in METHODS:
        rs = [r for r in records if r["method"] == m]
        if not rs:
            continue
        n = len(rs)
        k_est, k_phys = sum(r["estimate_success"] for r in rs), sum(r["physics"] for r in rs)
        lo, hi = wilson(k_est, n)
        plo, phi = wilson(k_phys, n)
        res = [r["true_residual_m"] for r in rs if r.get("true_residual_m") is not None]
        med_t[m] = float(np.median([r["after_sensing_s"] for r in rs]))
        rows.append(f"| {m} | {n} | {k_est}/{n} ({lo * 100:.0f}–{hi * 100:.0f} %) | {k_phys}/{n} "
                    f"({plo * 100:.0f}–{phi * 100:.0f} %) | {np.median([r['true_quality'] for r in rs]):.3f} | "
                    f"{np.median(res) * 1000:.1f} mm | {med_t[m]:.1f} s |")
    out = "\n".join(rows)
    for m in ("library", "library_carry"):
        if m in med_t and "planner" in med_t:
            out += (f"\n\n{m} median {med_t[m]:.2f} s vs planner {med_t['planner']:.2f} s: "
                    f"{med_t['planner'] / med_t[m]:.1f}x faster (target >= 5x, and <= 3 s)")
    bins = [(0.0, 0.08, "< 8 cm"), (0.08, 0.14, "8-14 cm"), (0.14, 1.0, ">= 14 cm")]
    size = ["", "force closed on the estimate by size (largest extent):", "",
            "| method | " + " | ".join(b[2] for b in bins) + " |", "|---|" + "---|" * len(bins)]
    for m in METHODS:
        rs = [r for r in records if r["method"] == m]
        if rs:
            cells = []
            for lo, hi, _ in bins:
                b = [r for r in rs if lo <= r["extent_m"] < hi]
                cells.append(f"{sum(r['estimate_success'] for r in b)}/{len(b)}" if b else "-")
            size.append(f"| {m} | " + " | ".join(cells) + " |")
    out += "\n" + "\n".join(size)
    per = ["", "| object | " + " | ".join(METHODS) + " |", "|---|" + "---|" * len(METHODS)]
    for name in dict.fromkeys(r["object"] for r in records):
        cells = []
        for m in METHODS:
            r = next((r for r in records if r["object"] == name and r["method"] == m), None)
            if r is None:
                cells.append("")
                continue
            verdict = "holds" if r["physics"] else ("fails" if r["estimate_success"] else "no grasp")
            how = f" ({r['prototype']})" if r.get("prototype") else (" (planned: library fallback)"
                                                                     if r.get("fallback") else "")
            cells.append(f"{verdict}, {r['after_sensing_s']:.1f} s{how}")
        per.append(f"| {name} | " + " | ".join(cells) + " |")
    return out + "\n" + "\n".join(per)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--heldout-draws", type=int, default=8, help="objects drawn from envs/heldout.toml")
    ap.add_argument("--ycb", nargs="*", default=YCB, help="YCB scans (models/meshes/ycb)")
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    ap.add_argument("--workers", type=int, default=2, help="local Ray cluster CPUs")
    ap.add_argument("--library", help="grasp library folder (default: the shipped models/grasp_library)")
    ap.add_argument("--json", type=Path, help="write every record here")
    ap.add_argument("--replot", type=Path, help="print the table from a --json file")
    args = ap.parse_args()
    if args.replot:
        doc = json.loads(args.replot.read_text())
        print(table(doc["records"]))
        print(f"\nGraspLibrary.load(): median {doc['load_s'] * 1000:.0f} ms of 5 (target < 1 s)")
        return
    from graspmoduli.library import GraspLibrary

    loads = []
    for _ in range(5):
        t0 = time.perf_counter()
        GraspLibrary.load()
        loads.append(time.perf_counter() - t0)
    specs = heldout_specs(args.heldout_draws, args.ycb)
    records = run_on_ray(run_one, [(s, m, 0, i, args.library) for i, s in enumerate(specs) for m in args.methods],
                         args.workers, "bench_grasp")
    records.sort(key=lambda r: (r["index"], METHODS.index(r["method"])))
    print(table(records))
    print(f"\nGraspLibrary.load(): median {np.median(loads) * 1000:.0f} ms of 5 (target < 1 s)")
    if args.json:
        args.json.write_text(json.dumps({"records": records, "workers": args.workers, "load_s": np.median(loads),
                                         "command": shlex.join(["python", "scripts/bench_grasp.py", *sys.argv[1:]])},
                                        indent=1) + "\n")


if __name__ == "__main__":
    main()
