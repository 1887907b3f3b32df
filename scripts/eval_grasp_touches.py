"""Touches for a grasp, compared in the touch environment's grasp task on held-out objects.

Every start is one held-out object (draws of ``envs/heldout.toml`` and the YCB scans shipped in
``models/meshes/ycb``; none used for training or for building the library), seen once, with the grasp the library
carries onto the view (``HapticExploration-v0``, ``task="grasp"``). From the same start each touch rule makes
``--touches`` probe touches; after each, the grasp error (how far the estimate's surface is, to first order,
from the real surface points nearest the grasp's contacts: ``TouchExplorer.grasp_error``) is recorded. The
table: the mean fraction of the grasp error removed after the last touch (the environment's return; 95 %
bootstrap interval), the median final grasp error, and each rule's paired difference of that fraction against
the best hand-written rule (the policy and the privileged oracle included). What happens to the grasp itself
(carried onto the touched estimate, verified, held in MuJoCo) is ``scripts/bench_hold.py``'s table.

Run:  python scripts/eval_grasp_touches.py --policy models/policies/grasp_ppo.zip --json docs/grasp_touches.json
      (~5 min on 2 cores; the starts dominate)
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_grasp import YCB, _label, _object  # noqa: E402

RULES = ("random", "max_variance", "grasp_variance", "grasp_oracle")
HAND_WRITTEN = ("random", "max_variance", "grasp_variance")


def bootstrap(x: np.ndarray, n: int = 4000, seed: int = 0) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    means = rng.choice(x, size=(n, len(x)), replace=True).mean(axis=1)
    return float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


def run(specs, rules: dict, touches: int, object_set: str = "heldout") -> list[dict]:
    import torch

    from graspmoduli.envs.haptic import HapticExplorationEnv

    torch.set_num_threads(1)
    env = HapticExplorationEnv(object_set, task="grasp", touches=touches)
    records = []
    for i, spec in enumerate(specs):
        obj = None if spec[0] == "draw" else _object(spec)
        label = f"{object_set}{spec[1]}" if obj is None else _label(spec, obj)
        t0 = time.perf_counter()
        try:  # a draw of the object set: the environment's own (seeds 5000 + i, none used in training)
            _, info = (env.reset(seed=5000 + spec[1]) if obj is None else
                       env.reset(seed=1000 + i, options={"object": obj}))
        except Exception as exc:  # noqa: BLE001 - an object without a first grasp is a row, not a lost run
            records.append({"object": label, "error": f"{type(exc).__name__}: {exc}"})
            print(f"{label}: no start ({exc})", flush=True)
            continue
        start = env.explorer
        if obj is None:
            label += f":{info['object']}"
        rec = {"object": label, "prototype": info["prototype"], "start_s": time.perf_counter() - t0,
               "errors_m": {}}
        for name, strategy in rules.items():
            ex = copy.deepcopy(start)
            strategy.reset(1000 + i)
            errs = [ex.grasp_error()]
            for _ in range(touches):
                ex.touch(strategy.choose(ex))
                errs.append(ex.grasp_error())
            rec["errors_m"][name] = errs
        records.append(rec)
        print(f"{rec['object']}: " + ", ".join(f"{k} {v[0] * 1000:.1f}->{v[-1] * 1000:.1f} mm"
                                               for k, v in rec["errors_m"].items()), flush=True)
    return records


def table(records: list[dict]) -> str:
    ok = [r for r in records if "errors_m" in r]
    names = list(ok[0]["errors_m"]) if ok else []

    def frac(r, k):
        e = r["errors_m"][k]
        return (e[0] - e[-1]) / max(e[0], 1e-3)  # the environment's return

    F = {k: np.array([frac(r, k) for r in ok]) for k in names}
    best = max((k for k in names if k in HAND_WRITTEN), key=lambda k: F[k].mean())
    rows = [f"{len(ok)} starts ({len(records) - len(ok)} without a first grasp); best hand-written rule: {best}", "",
            "| rule | grasp error removed after the last touch (95 % CI) | median final grasp error | "
            f"paired difference vs {best} (95 % CI) | better / worse starts |", "|---|---|---|---|---|"]
    for k in names:
        lo, hi = bootstrap(F[k])
        d = F[k] - F[best]
        dlo, dhi = bootstrap(d)
        med = np.median([r["errors_m"][k][-1] for r in ok]) * 1000
        rows.append(f"| {k} | {F[k].mean() * 100:.1f} % ({lo * 100:.1f}–{hi * 100:.1f}) | {med:.1f} mm | "
                    + ("-" if k == best else f"{d.mean() * 100:+.1f} pp ({dlo * 100:+.1f} to {dhi * 100:+.1f})")
                    + f" | {int((d > 1e-9).sum())} / {int((d < -1e-9).sum())} |")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--heldout-draws", type=int, default=30, help="objects drawn from envs/heldout.toml")
    ap.add_argument("--ycb", nargs="*", default=YCB, help="YCB scans (models/meshes/ycb)")
    ap.add_argument("--touches", type=int, default=5)
    ap.add_argument("--validation", type=int, default=0,
                    help="instead: this many fresh draws of the training set (envs/train.toml; environment seeds "
                         "5000 + i), to choose between policies or checkpoints without the held-out objects")
    ap.add_argument("--policy", nargs="*", default=[], help="policy .zip files trained for the grasp task")
    ap.add_argument("--json", type=Path, help="write every record here")
    ap.add_argument("--replot", type=Path, help="print the table from a --json file")
    args = ap.parse_args()
    if args.replot:
        print(table(json.loads(args.replot.read_text())["records"]))
        return
    from graspmoduli.exploration import make_strategy

    rules = {r: make_strategy(r, seed=0) for r in RULES}
    for p in args.policy:
        s = make_strategy(p)
        if s.task != "grasp":
            raise SystemExit(f"eval_grasp_touches: {p} is a policy for the shape task")
        rules[s.name] = s
    if args.validation:
        records = run([("draw", i) for i in range(args.validation)], rules, args.touches, "train")
    else:
        specs = [("heldout", i) for i in range(args.heldout_draws)] + [("ycb", n) for n in args.ycb]
        records = run(specs, rules, args.touches)
    print(table(records))
    if args.json:
        args.json.write_text(json.dumps({"records": records, "touches": args.touches, "policies": args.policy,
                                         "command": "python scripts/eval_grasp_touches.py " + " ".join(sys.argv[1:])},
                                        indent=1) + "\n")


if __name__ == "__main__":
    main()
