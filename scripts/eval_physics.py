"""Does the L1 quality predict physical success? Planner and transfer grasps validated in MuJoCo.

1. **Grasps** (cached under ``OUT/grasps/*/grasp.json``; delete the folder to regenerate):
   the planner from scratch (``graspmoduli.plan``: one depth view + 5 probe touches, GP, simulated annealing) on
   each built-in object with seeds 0..S-1, and the final grasps of the six transfer pairs of
   ``bench_transfer.py`` (``graspmoduli.transfer``, 20 steps, L-BFGS). Each record keeps the object it belongs
   to (the transfer's *target*), Q on the estimated surface and Q against the true mesh.
2. **Validation** of every grasp on its true mesh with :func:`graspmoduli.sim.validate_many` (the
   lift-and-disturb protocol of ``graspmoduli.sim.protocol``, default numbers), in ``--jobs`` processes.
3. **Tables**: fraction passing by Q bin, for Q on the estimated surface and for Q on the true mesh,
   planner and transfer apart and together; written to ``OUT/physics.json`` and printed as Markdown.

Run:  python scripts/eval_physics.py --out out/physics      (grasp generation ~20 min the first time)
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from bench_transfer import PAIRS  # scripts/ is on sys.path when this runs as a script

from graspmoduli.objects import BUILTIN_OBJECTS, make_object

TRANSFER_PAIRS = PAIRS  # the six pairs of bench_transfer.py
BINS = [(-np.inf, 1e-12, "Q = 0"), (1e-12, 0.01, "0 < Q < 0.01"), (0.01, 0.03, "0.01 <= Q < 0.03"),
        (0.03, np.inf, "Q >= 0.03")]


def _label(spec) -> str:
    name, params = spec
    return name if not params else name + "_" + "_".join(f"{k}{v:g}" for k, v in params.items())


def generate(out: Path, seeds: int) -> list[dict]:
    """Plan and transfer grasps (cached); returns one record per grasp."""
    from graspmoduli.pipeline import plan, reconstruct, transfer

    records = []
    jobs = [("planner", (name, {}), None, s) for name in sorted(BUILTIN_OBJECTS) for s in range(seeds)]
    jobs += [("transfer", tgt, src, 0) for src, tgt in TRANSFER_PAIRS]
    for i, (kind, tgt, src, seed) in enumerate(jobs):
        tag = f"{kind}_{_label(tgt)}_s{seed}" if src is None else f"{kind}_{_label(src)}_to_{_label(tgt)}"
        folder = out / "grasps" / tag
        f = folder / "record.json"
        if not f.exists():
            t0 = time.perf_counter()
            obj = make_object(tgt[0], **tgt[1])
            if kind == "planner":
                r = plan(reconstruct(obj, seed=seed))
                q_est = r.quality
            else:
                r = transfer(make_object(src[0], **src[1]), obj, steps=20)
                q_est = r.quality
            grasp, true = r.grasp, r.true_mesh.to_json()
            folder.mkdir(parents=True, exist_ok=True)
            grasp.save(folder / "grasp.json")
            f.write_text(json.dumps({"tag": tag, "kind": kind, "object": list(tgt), "quality": q_est,
                                     "true_mesh": true, "grasp": "grasp.json"}, indent=1))
            print(f"[{i + 1}/{len(jobs)}] {tag}: Q {q_est:.3f} (true mesh {true['quality']:.3f}) "
                  f"in {time.perf_counter() - t0:.0f} s", flush=True)
        rec = json.loads(f.read_text())
        rec["grasp_path"] = str(folder / "grasp.json")
        records.append(rec)
    return records


def table(rows: list[dict], key: str) -> list[dict]:
    out = []
    for lo, hi, name in BINS:
        sel = [r for r in rows if lo <= r[key] < hi]
        n_ok = sum(r["success"] for r in sel)
        n_shake = sum(r["shake_success"] for r in sel)
        n_hold = sum(r["hold_success"] for r in sel)
        out.append({"bin": name, "n": len(sel), "pass": n_ok, "fraction": n_ok / len(sel) if sel else None,
                    "hold_pass": n_hold, "shake_pass": n_shake})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="out/physics")
    ap.add_argument("--seeds", type=int, default=3, help="planner seeds per built-in object (default 3)")
    ap.add_argument("--jobs", type=int, default=2, help="validation processes (default 2)")
    ap.add_argument("--generate-only", action="store_true")
    a = ap.parse_args()
    out = Path(a.out)
    records = generate(out, a.seeds)
    if a.generate_only:
        return
    from graspmoduli.hands import HandGrasp
    from graspmoduli.sim import ValidationJob, validate_many

    jobs = []
    for r in records:
        g = HandGrasp.load(r["grasp_path"])
        jobs.append(ValidationJob(mesh=make_object(r["object"][0], **r["object"][1]).mesh,
                                  T_world_palm=g.T_world_palm[0].numpy(), q=g.q[0].numpy(), label=r["tag"]))
    t0 = time.perf_counter()
    results = validate_many(jobs, processes=a.jobs)
    wall = time.perf_counter() - t0
    rows = []
    for r, v in zip(records, results):
        rows.append({"tag": r["tag"], "kind": r["kind"], "quality": r["quality"], "true_quality": r["true_mesh"]["quality"],
                     "success": v.success, "hold_success": v.hold_success, "shake_success": v.shake_success,
                     "rejected": v.rejected,
                     "initial_penetration_m": v.initial_penetration_m,
                     "squeeze_displacement_m": v.squeeze_displacement_m,
                     "worst_displacement_m": max((d["displacement_m"] for d in v.directions), default=float("nan")),
                     "worst_rotation_deg": max((d["rotation_deg"] for d in v.directions), default=float("nan"))})
    summary = {"n_grasps": len(rows), "validation_wall_s": wall, "processes": a.jobs, "grasps": rows,
               "by_estimated_Q": {k: table([r for r in rows if k == "all" or r["kind"] == k], "quality")
                                  for k in ("planner", "transfer", "all")},
               "by_true_mesh_Q": {k: table([r for r in rows if k == "all" or r["kind"] == k], "true_quality")
                                  for k in ("planner", "transfer", "all")}}
    (out / "physics.json").write_text(json.dumps(summary, indent=1))
    for r in rows:
        print(f"{r['tag']:<55} Q {r['quality']:.3f} true {r['true_quality']:.3f} -> "
              f"{'PASS' if r['success'] else 'fail'}{' (' + r['rejected'] + ')' if r['rejected'] else ''} "
              f"hold {'yes' if r['hold_success'] else 'no'} shake {'pass' if r['shake_success'] else 'fail'}")
    for key, title in (("by_estimated_Q", "Q on the estimated (GP) surface"), ("by_true_mesh_Q", "Q on the true mesh")):
        print(f"\n{title}: grasps passing the disturbance test / all (holding once closed; passing the shake)\n")
        print("| Q bin | planner | transfer | all |")
        print("|---|---|---|---|")
        for i, (_, _, name) in enumerate(BINS):
            cells = []
            for k in ("planner", "transfer", "all"):
                b = summary[key][k][i]
                cells.append(f"{b['pass']}/{b['n']} ({b['hold_pass']}; {b['shake_pass']})" if b["n"] else "–")
            print(f"| {name} | " + " | ".join(cells) + " |")
    print(f"\n{len(rows)} grasps validated in {wall:.1f} s with {a.jobs} processes")


if __name__ == "__main__":
    main()
