"""The planner from scratch, one attempt per object: how often it finds a force-closed grasp, by size and type.

For every object — draws of an object set (default ``envs/library.toml``, the training shapes, small to large;
``--ycb NAME ...`` adds YCB scans of ``models/meshes/ycb``, which ``bench_grasp.py`` already plans on) — the object
is seen once and touched five times (seed 0), and the planner (16 chains x 100 steps, seed 0) runs once on

  estimate:  the GP fitted to that view and those touches (what a robot has);
  full:      a GP fitted to 400 points all over the true mesh (no unseen side).

A plan succeeds when its grasp is force closed on the surface it was planned on (Q > 0, contact residual and
penetration < 2 mm); each grasp is also checked in MuJoCo on the true mesh. Prints the success rate by size
(largest extent) with Wilson 95 % intervals, the grasp types chosen, the physics pass rate and the median time of
a plan, and writes every record with ``--json``. Runs on a local Ray cluster (``--workers``; ``--serial`` in
this process).

Run:  python scripts/bench_planner.py --json docs/planner_benchmark.json        (~8 min on 2 cores)
      python scripts/bench_planner.py --replot docs/planner_benchmark.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_grasp import _object as heldout_object  # noqa: E402
from bench_grasp import full_surface_observation, run_on_ray, wilson  # noqa: E402

SIZES = ((0.0, 0.08, "< 8 cm"), (0.08, 0.14, "8-14 cm"), (0.14, 1.0, ">= 14 cm"))


def _object(spec):
    from graspmoduli.exploration.object_sets import load_object_set

    kind, value = spec
    if kind == "ycb":
        return heldout_object(spec), f"ycb:{value}"
    obj = load_object_set(kind).sample(np.random.default_rng([11, value]))
    return obj, f"{kind}{value}:{obj.name}"


def plan_one(spec, surface: str, seed: int = 0) -> dict:
    """One object, one surface: a single plan, its verdict on that surface and in MuJoCo on the true mesh."""
    import warnings

    import torch

    from graspmoduli.hands import HandGrasp, load_sdh
    from graspmoduli.pipeline.sensing import reconstruct
    from graspmoduli.planning import plan_grasp
    from graspmoduli.planning.criteria import succeeded
    from graspmoduli.sim import validate_grasp

    warnings.simplefilter("ignore")
    obj, label = _object(spec)
    if surface == "full":
        r = reconstruct(obj, observation=full_surface_observation(obj, seed))
    else:
        r = reconstruct(obj, touches=5, seed=seed)
    gp, hand = r.surface, load_sdh()
    t0 = time.perf_counter()
    x, o, info = plan_grasp(gp, gp.frame.bounds_world(), seed=seed, hand=hand, table_height=obj.table_height)
    seconds = time.perf_counter() - t0
    with torch.no_grad():
        terms = o.terms(x)
    q = float(o.quality(terms)[0])
    ok = bool(succeeded(q, float(terms.contact_residual[0]), float(terms.penetration[0])))
    g = HandGrasp.from_state(hand, x, terms.contacts, terms.normals, [q])
    sim = validate_grasp(obj.mesh, g.T_world_palm[0].numpy(), g.q[0].numpy())
    return {"object": label, "surface": surface, "extent_m": float(obj.extent.max()), "success": ok, "quality": q,
            "residual_m": float(terms.contact_residual[0]), "penetration_m": float(terms.penetration[0]),
            "grasp_type": info.get("grasp_type", "three_finger"), "physics": bool(sim.success), "seconds": seconds,
            "chains_successful": info["chains_successful"]}


def table(records: list[dict]) -> str:
    out = ["| surface | objects | force closed | " + " | ".join(s[2] for s in SIZES) + " | YCB scans | holds in MuJoCo "
           "| median time | grasp types chosen |", "|---" * (len(SIZES) + 7) + "|"]
    for surface in ("estimate", "full"):
        rs = [r for r in records if r["surface"] == surface]
        if not rs:
            continue

        def rate(sub):
            k, n = sum(r["success"] for r in sub), len(sub)
            if not n:
                return "-"
            lo, hi = wilson(k, n)
            return f"{k}/{n} ({lo * 100:.0f}–{hi * 100:.0f} %)"

        by = [rate([r for r in rs if lo <= r["extent_m"] < hi]) for lo, hi, _ in SIZES]
        ycb = rate([r for r in rs if r["object"].startswith("ycb:")])
        types = {}
        for r in rs:
            if r["success"]:
                types[r["grasp_type"]] = types.get(r["grasp_type"], 0) + 1
        held = sum(r["physics"] for r in rs)
        out.append(f"| {surface} | {len(rs)} | {rate(rs)} | " + " | ".join(by) + f" | {ycb} | {held}/{len(rs)} | "
                   f"{statistics.median(r['seconds'] for r in rs):.1f} s | "
                   + ", ".join(f"{k} {v}" for k, v in sorted(types.items())) + " |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--set", default="library", help="object set drawn from (default the training set)")
    ap.add_argument("--draws", type=int, default=12, help="objects drawn from the set")
    ap.add_argument("--ycb", nargs="*", default=[], help="YCB scans too (models/meshes/ycb; bench_grasp.py plans on them)")
    ap.add_argument("--surfaces", nargs="+", default=["estimate", "full"], choices=["estimate", "full"])
    ap.add_argument("--workers", type=int, default=2, help="local Ray cluster CPUs")
    ap.add_argument("--serial", action="store_true", help="run in this process, one plan after another")
    ap.add_argument("--json", type=Path, help="write every record here")
    ap.add_argument("--replot", type=Path, help="print the table from a --json file")
    args = ap.parse_args()
    if args.replot:
        print(table(json.loads(args.replot.read_text())["records"]))
        return
    specs = [(args.set, i) for i in range(args.draws)] + [("ycb", n) for n in args.ycb]
    jobs = [(s, surface) for s in specs for surface in args.surfaces]
    t0 = time.perf_counter()
    if args.serial:
        records = [plan_one(*job) for job in jobs]
    else:
        records = run_on_ray(plan_one, jobs, args.workers, "bench_planner")
    records.sort(key=lambda r: (r["surface"], r["object"]))
    print(table(records))
    print(f"\n{len(records)} plans in {time.perf_counter() - t0:.0f} s")
    if args.json:
        args.json.write_text(json.dumps({"records": records, "command": " ".join(sys.argv)}, indent=1) + "\n")


if __name__ == "__main__":
    main()
