"""Benchmark: the quality-time trade-off of grasp transfer and of planning from scratch, side by side.

bench_transfer.py compares one transfer setting with one planner setting. Both methods buy quality with
optimiser work, so one ratio says little on its own: this script runs each method at several settings
on the same cases and prints, per setting, the success rate, the mean final Q (a failure counts 0) and
the median wall time — the two methods' Q-time curves — and the time ratio of every transfer setting to
the planner's default. With ``--figure`` it plots both methods' settings (Q against time).

Cases: the six pairs of bench_transfer.py for each sensing seed (``--seeds``, default 0-4). Per case one
``transfer`` (the default: 20 steps, 60 iterations at t = 1) fits the GP pair and plans the source
grasp; every other transfer setting carries that same source grasp over the same GP pair
(``transfer(grasp=...)``), and every planner setting plans on the same target surface S_1 (seed 1, as
bench_transfer.py). Transfer times are ``transfer_time_s`` (the settle at t = 0 and its set-up
included); planner times the whole ``plan_grasp``.

Run:  python scripts/bench_transfer_frontier.py --json frontier.json --figure docs/figures/transfer_frontier.png
      (about 30 minutes on a 2-core CPU; --seeds 1 about 6); --replot frontier.json redraws without running
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from bench_transfer import PAIRS, label, plan_on_target  # scripts/ is on sys.path when this runs as a script

from graspmoduli.objects import make_object
from graspmoduli.pipeline import transfer

#: (steps, iterations at t = 1) of the transfer; the first, transfer's default, also plans the source grasp
TRANSFERS = [(20, 60), (5, 60), (7, 100), (10, 60), (10, 120), (20, 120)]
#: (annealing chains, annealing steps, refinement iterations per refined chain); the first is the default
PLANNERS = [(16, 100, 150), (4, 25, 40), (8, 50, 75), (16, 200, 300)]


def run(seeds: int, pairs: int) -> dict:
    """Every setting of both methods on every case: ``{"transfer"|"planner": {setting: [[success, Q, s], ...]}}``
    (settings as strings, e.g. ``"20,60"``), with the case labels."""
    T = {s: [] for s in TRANSFERS}  # setting -> [(success, Q, seconds)] per case
    P = {s: [] for s in PLANNERS}
    cases = []
    for seed in range(seeds):
        for src_spec, tgt_spec in PAIRS[:pairs]:
            src, tgt = make_object(src_spec[0], **src_spec[1]), make_object(tgt_spec[0], **tgt_spec[1])
            base = transfer(src, tgt, seed=seed, steps=TRANSFERS[0][0], final_iters=TRANSFERS[0][1])
            for steps, fin in TRANSFERS:
                m = (base if (steps, fin) == TRANSFERS[0] else
                     transfer(src, tgt, seed=seed, steps=steps, final_iters=fin, grasp=base.source_grasp)).to_json()
                T[(steps, fin)].append((bool(m["estimate"]["success"]), float(m["final_quality"]), float(m["transfer_time_s"])))
            for chains, iters, refine in PLANNERS:
                P[(chains, iters, refine)].append(plan_on_target(base.path, chains=chains, iters=iters, refine=refine))
            cases.append(f"seed {seed}, {label(src_spec)} -> {label(tgt_spec)}")
            print(f"{cases[-1]}: transfer Q {' '.join(f'{T[s][-1][1]:.3f}' for s in TRANSFERS)}; planner Q "
                  f"{' '.join(f'{P[s][-1][1]:.3f}' for s in PLANNERS)}", flush=True)
    return {"cases": cases, "seeds": seeds, "pairs": pairs,
            "transfer": {",".join(map(str, k)): v for k, v in T.items()},
            "planner": {",".join(map(str, k)): v for k, v in P.items()}}


def summary(rows) -> tuple[float, float, float]:
    """``(success rate, mean Q with a failure counted 0, median seconds)`` of ``[[success, Q, s], ...]``."""
    r = np.array(rows, dtype=float)
    return r[:, 0].mean(), np.where(r[:, 0] > 0, r[:, 1], 0.0).mean(), np.median(r[:, 2])


def report(res: dict, figure: str | None) -> None:
    """The table (and the figure) of :func:`run`'s results."""
    default = ",".join(map(str, PLANNERS[0]))
    n = len(res["cases"])
    _, q_ref, t_ref = summary(res["planner"][default])
    c, i, r = PLANNERS[0]
    print(f"\n{n} cases ({res['pairs']} pairs x {res['seeds']} sensing seeds); mean Q counts a failure as 0; the "
          f"ratios are to the planner's default ({c} chains x {i} steps, {r} refinement iterations: mean Q "
          f"{q_ref:.3f}, median {t_ref:.1f} s)")
    print("| method | setting | success | mean Q | Q / planner default's | median time (s) | "
          "planner default's time / this |")
    print("|---|---|---|---|---|---|---|")
    points = {}
    for name, fmt in (("transfer", "{} steps, {} it at t = 1"), ("planner", "{} chains x {} steps, {} refinement it")):
        points[name] = []
        for key, rows in res[name].items():
            setting = tuple(int(v) for v in key.split(","))
            ok, q, t = summary(rows)
            points[name].append((t, q, setting))
            rel = f"{q / q_ref:.2f}" if q_ref > 0 else "-"
            print(f"| {name} | {fmt.format(*setting)} | {ok:.0%} | {q:.3f} | {rel} | {t:.2f} | {t_ref / t:.1f}x |")
    if figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7.5, 4.8))
        for name, style, legend, short in (
                ("transfer", "o", "transfer (steps / iterations at t = 1)", "{}/{}"),
                ("planner", "s", "planner (chains x annealing steps / refinement iterations)", "{}x{}/{}")):
            pts = points[name]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], style, label=legend)
            for t, q, setting in pts:  # of two neighbouring points, the higher labelled above, the lower below
                near = min((p for p in pts if p[2] != setting), default=(t, q - 1, None),
                           key=lambda p: (np.log(p[0] / t) / 2) ** 2 + ((p[1] - q) / 0.09) ** 2)
                ax.annotate(short.format(*setting), (t, q), textcoords="offset points",
                            xytext=(5, 3 if q >= near[1] else -10), fontsize=7)
        ax.axvline(t_ref / 10, color="0.5", ls="--", lw=1)
        ax.text(t_ref / 10, ax.get_ylim()[0], " 10x faster than\n the default planner", fontsize=7, va="bottom")
        ax.axhline(q_ref, color="0.5", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_xlabel("median wall time per case (s, log scale; 2-core CPU)")
        ax.set_ylabel("mean final Q (failure = 0)")
        ax.set_title(f"Transfer vs planning from scratch: {n} cases ({res['pairs']} pairs x {res['seeds']} sensing seeds)")
        ax.legend(loc="lower right", fontsize=8)
        fig.tight_layout()
        fig.savefig(figure, dpi=130)
        print(f"\nfigure: {figure}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5, help="sensing seeds 0..N-1 per pair")
    ap.add_argument("--pairs", type=int, default=len(PAIRS))
    ap.add_argument("--figure", default=None, help="write the Q-time figure here (PNG)")
    ap.add_argument("--json", default=None, help="write every case's results here")
    ap.add_argument("--replot", default=None, metavar="JSON", help="print the table (and --figure) of a saved --json "
                    "instead of running")
    a = ap.parse_args()
    if a.replot:
        with open(a.replot) as fh:
            res = json.load(fh)
    else:
        res = run(a.seeds, a.pairs)
        if a.json:
            with open(a.json, "w") as fh:
                json.dump(res, fh, indent=1)
    report(res, a.figure)


if __name__ == "__main__":
    main()
