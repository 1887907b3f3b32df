"""Benchmark: SDH grasp transfer vs planning from scratch on six pairs of built-in objects, one run.

For each pair (source -> target): observe both (one depth view + 5 probe touches), fit the GP pair in
one frame, plan a source grasp (simulated annealing + L-BFGS), transfer it along γ(t) in 20 steps
(the default: L-BFGS, at most 20 iterations per step with the tracking stop, 60 at t = 1), and — the
seed's contrast — plan from scratch on the target surface; beside it the same source grasp transferred
in 10 steps, and (``--candidates``, default 3) the planner's best source grasps transferred at once as
one batch, the best at t = 1 kept. Transfer times are wall times of the whole transfer: the settle at
t = 0 and its set-up (centre-of-mass grids) included.
Success: Q > 0, contact residual < 2 mm and penetration < 2 mm at t = 1 on the estimated surface; the
true-mesh Q and residual are printed beside. Then the optimiser table: the first pair transferred with
each optimiser.
One setting of each method against the other: scripts/bench_transfer_frontier.py runs both at several
settings (their Q-time trade-offs).

Run:  python scripts/bench_transfer.py          (about 12 minutes on a 2-core CPU)
      python scripts/bench_transfer.py --robustness-seeds 3   (transfer success over 3 sensing seeds per pair, ~13 min)
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from graspmoduli.objects import make_object
from graspmoduli.pipeline import transfer
from graspmoduli.planning import plan_grasp, succeeded

PAIRS = [
    (("box", {}), ("spray_bottle", {})),
    (("bottle", {}), ("cylinder", {})),
    (("mug", {"radius": 0.035, "height": 0.085}), ("mug", {"radius": 0.045, "height": 0.105})),
    (("cylinder", {}), ("bottle", {})),
    (("box", {}), ("cylinder", {})),
    (("sphere", {}), ("box", {"width": 0.06, "depth": 0.06, "height": 0.09})),
]


def label(spec) -> str:
    name, params = spec
    return name if not params else f"{name}({', '.join(f'{k}={v:g}' for k, v in params.items())})"


def plan_on_target(path, **planner_kw) -> tuple[bool, float, float]:
    """Plan from scratch on the path's target surface S_1 (seed 1) and score the grasp:
    ``(success, Q, seconds)``, the seconds including the scoring."""
    t0 = time.perf_counter()
    x, obj, _ = plan_grasp(path.at(1.0), path.frame.bounds_world(), seed=1, **planner_kw)
    terms = obj.terms(x)
    q = float(obj.quality(terms)[0])
    ok = bool(succeeded(q, float(terms.contact_residual[0]), float(terms.penetration[0])))
    return ok, q, time.perf_counter() - t0


def robustness(seeds: int, pairs: int, steps: int) -> None:
    """Transfer success per pair over sensing seeds 0..seeds-1 (different depth noise, touches, source plan)."""
    print("| pair | successes | final Q per seed |")
    print("|---|---|---|")
    total = n = 0
    for src_spec, tgt_spec in PAIRS[:pairs]:
        src, tgt = make_object(src_spec[0], **src_spec[1]), make_object(tgt_spec[0], **tgt_spec[1])
        oks, qs = [], []
        for seed in range(seeds):
            try:
                m = transfer(src, tgt, steps=steps, seed=seed, physics=False).to_json()
                oks.append(m["estimate"]["success"])
                qs.append(f"{m['final_quality']:.3f}")
            except Exception as exc:  # noqa: BLE001 - a failed source plan counts as a failed transfer
                oks.append(False)
                qs.append(f"error ({type(exc).__name__})")
        total += sum(oks)
        n += len(oks)
        print(f"| {label(src_spec)} -> {label(tgt_spec)} | {sum(oks)}/{len(oks)} | {', '.join(qs)} |", flush=True)
    print(f"\ntransfer success over seeds: {total}/{n} = {total / n:.0%}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", type=int, default=len(PAIRS))
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--short", type=int, default=10, help="the shorter schedule reported beside (same source grasp)")
    ap.add_argument("--candidates", type=int, default=3, help="source grasps of the batched column (0: skip it)")
    ap.add_argument("--robustness-seeds", type=int, default=0,
                    help="instead of the benchmark: transfer success over this many sensing seeds per pair")
    a = ap.parse_args()
    if a.robustness_seeds:
        robustness(a.robustness_seeds, a.pairs, a.steps)
        return
    rows = []
    print(f"| pair | transfer ({a.steps} steps): success, Q, true-mesh Q / residual | transfer (s) | "
          f"plan from scratch: success, Q | plan (s) | plan / transfer time | transfer ({a.short} steps): success, Q, "
          f"time (s), plan / transfer | transfer, best of {a.candidates} source grasps: success, Q, time (s), "
          "plan / transfer |")
    print("|---|---|---|---|---|---|---|---|")
    for src_spec, tgt_spec in PAIRS[: a.pairs]:
        src, tgt = make_object(src_spec[0], **src_spec[1]), make_object(tgt_spec[0], **tgt_spec[1])
        r = transfer(src, tgt, steps=a.steps, physics=False)
        m = r.to_json()
        ok_plan, q_plan, t_plan = plan_on_target(r.path)
        ms = transfer(src, tgt, steps=a.short, grasp=r.source_grasp, physics=False).to_json()  # same GP pair, same source grasp
        mc = (transfer(src, tgt, steps=a.steps, candidates=a.candidates, physics=False).to_json() if a.candidates
              else {"estimate": {"success": np.nan}, "final_quality": np.nan, "transfer_time_s": np.nan, "candidates": []})
        rows.append((m["estimate"]["success"], m["final_quality"], m["transfer_time_s"], ok_plan, q_plan, t_plan,
                     ms["estimate"]["success"], ms["final_quality"], ms["transfer_time_s"],
                     mc["estimate"]["success"], mc["final_quality"], mc["transfer_time_s"]))
        print(f"| {label(src_spec)} -> {label(tgt_spec)} | {'yes' if m['estimate']['success'] else 'no'}, {m['final_quality']:.3f}, "
              f"{m['true_mesh']['quality']:.3f} / {m['true_mesh']['residual_m'] * 1000:.1f} mm | "
              f"{m['transfer_time_s']:.1f} | {'yes' if ok_plan else 'no'}, {q_plan:.3f} | {t_plan:.1f} | "
              f"{t_plan / m['transfer_time_s']:.1f}x | {'yes' if ms['estimate']['success'] else 'no'}, {ms['final_quality']:.3f}, "
              f"{ms['transfer_time_s']:.1f}, {t_plan / ms['transfer_time_s']:.1f}x | "
              f"{'yes' if mc['estimate']['success'] else 'no'}, {mc['final_quality']:.3f} (of {len(mc['candidates'])}), "
              f"{mc['transfer_time_s']:.1f}, {t_plan / mc['transfer_time_s']:.1f}x |", flush=True)
    s = np.array(rows, dtype=float)
    print(f"\ntransfer ({a.steps} steps) success {s[:, 0].mean():.0%} (target >= 90 %), mean Q {s[:, 1].mean():.3f}; "
          f"planner success {s[:, 3].mean():.0%}, mean Q {s[:, 4].mean():.3f}; median time ratio plan/transfer "
          f"{np.median(s[:, 5] / s[:, 2]):.1f}x (target >= 10x)")
    print(f"transfer ({a.short} steps) success {s[:, 6].mean():.0%}, mean Q {s[:, 7].mean():.3f}; median time ratio "
          f"plan/transfer {np.median(s[:, 5] / s[:, 8]):.1f}x")
    if a.candidates:
        print(f"transfer (best of {a.candidates} source grasps) success {s[:, 9].mean():.0%}, mean Q {s[:, 10].mean():.3f}; "
              f"median time ratio plan/transfer {np.median(s[:, 5] / s[:, 11]):.1f}x")
    src_spec, tgt_spec = PAIRS[0]
    src, tgt = make_object(src_spec[0], **src_spec[1]), make_object(tgt_spec[0], **tgt_spec[1])
    base = transfer(src, tgt, steps=1, physics=False)
    x0 = base.source_grasp
    print(f"\noptimisers on {label(src_spec)} -> {label(tgt_spec)} ({a.steps} steps, same source grasp)")
    print("| optimiser | success | final Q | max residual (mm) | max penetration (mm) | transfer time (s) |")
    print("|---|---|---|---|---|---|")
    for method, track in (("gd", False), ("adam", False), ("lbfgs", False), ("lbfgs", True), ("lm", False)):
        iters = 8 if method == "lm" else 20
        r = transfer(src, tgt, steps=a.steps, grasp=x0, method=method, iters=iters, track=track, physics=False)
        m = r.to_json()
        how = f"at most {iters} it/step, tracking" if track else f"{iters} it/step"
        print(f"| {method} ({how}, {3 * iters} at t = 1) | {'yes' if m['estimate']['success'] else 'no'} | {m['final_quality']:.3f} | "
              f"{m['final_residual_m'] * 1000:.2f} | {m['final_penetration_m'] * 1000:.2f} | {m['transfer_time_s']:.1f} |",
              flush=True)


if __name__ == "__main__":
    main()
