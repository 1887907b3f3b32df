"""Grasps that hold on the real object: the library grasp with and without the GP's uncertainty and verify touches.

Every held-out object of ``bench_grasp.py`` (draws of ``envs/heldout.toml`` and the YCB scans shipped in
``models/meshes/ycb``, none used to build the library) is seen once and touched 5 times with the probe (seed 0),
then grasped by ``graspmoduli.grasp`` in each variant:

  mean            the nearest prototypes' grasps carried onto the mean shape, nothing else;
  spread          + the objective's spread term (contacts drawn to where the surface is known, ``spread_weight``);
  verify          + up to 3 verify touches: the hand closes at the grasp on the real object, the estimate is
                  updated with what it felt and the grasp carried onto the new estimate;
  spread+verify   both;
  ranked by P(fc) both, and the candidates ranked by their probability of force closure over 32 posterior
                  samples after the success rule;
  default         ``graspmoduli grasp``'s defaults: the verify touches, each round with 4 closings 10 mm beside
                  the grasp (``VERIFY_SIDE_CLOSINGS``; no spread term: ``GRASP_SPREAD_WEIGHT`` is 0), the
                  probability of force closure over 32 posterior samples reported (not ranking); the 5
                  probe touches at random (records of earlier runs keep their settings: there the default had the
                  spread term);
                  where no prototype's grasp is force closed on the estimate, every variant plans from scratch (the
                  fallback);
  default, R touches   the 5 probe touches chosen by rule R instead: max_variance (the highest posterior variance
                  on the estimate), grasp_variance (where they remove the most variance at a first grasp's points,
                  carried onto the view alone), grasp_ppo (the policy trained for that task in the touch
                  environment, models/policies/grasp_ppo.zip), grasp_oracle (privileged: where a simulated touch
                  brings the estimate nearest the real surface at that grasp's contacts; the headroom of any rule);
  default, N verify touch(es)   the defaults with a budget of 1, 2, 4 or 5 verify touches instead of 3;
  default, N probe touches   the defaults after 8 or 12 probe touches at random instead of 5;
  default, verify carries from the grasp's texels / felt contacts held (W) / felt contacts held or free (W)
                  the defaults with a variant of the verify rounds' carry (``verify_grasp``'s ``own_texels``,
                  ``anchor_weight`` W, and ``anchor_keep`` 1: see its docstring);
  default, verify polishes the last round only / retries at t = 1 only / both
                  lighter verify carries (``verify_grasp``'s ``polish_last_only`` and ``retry_last_only``);
  default, no side closings   the verify rounds without closings beside the grasp (the default before them);
  default, N side closings D mm beside (, 4 verify touches)
                  N closings beside the grasp in each verify round, the palm moved D mm (``grasp``'s
                  ``side_closings``, ``verify_grasp``'s ``side_offset``; 4 at 10 mm is the default).

``--library DIR`` grasps from another library than the shipped one (e.g. ``models/grasp_library_v1``),
``--carry-texels`` overrides how its carries settle the prototype grasps, ``--builtin NAME ...`` adds built-in
objects at their default sizes (not held out: the README's objects), ``--seeds`` runs every object once per seed.

Columns: physics pass rate in MuJoCo on the true mesh (Wilson 95 % interval), median true-mesh contact residual
and Q, touches used (5 probe touches + the verify touches), median wall time after sensing (GP fit, ranking,
carry and the verify rounds' computation; not the physics check). One object and variant per Ray task
(``--workers``, default 2).

Run:  python scripts/bench_hold.py --json docs/hold_benchmark.json       (~35 min on 2 cores)
      python scripts/bench_hold.py --replot docs/hold_benchmark.json
"""

from __future__ import annotations

import argparse
import functools
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_grasp import YCB, _label, _object, heldout_specs, run_on_ray, wilson  # noqa: E402

from graspmoduli._defaults import (  # noqa: E402
    CARRY_TEXELS,
    GRASP_RISK_SAMPLES,
    GRASP_SPREAD_WEIGHT,
    GRASP_VERIFY_TOUCHES,
    SPREAD_WEIGHT,
    VERIFY_SIDE_CLOSINGS,
)

OFF = {"verify_touches": 0, "spread_weight": 0.0, "risk_samples": 0}
RULES = ("max_variance", "grasp_variance", "grasp_ppo", "grasp_oracle")
VARIANTS = {"mean": OFF, "spread": {**OFF, "spread_weight": SPREAD_WEIGHT},
            "verify": {**OFF, "verify_touches": GRASP_VERIFY_TOUCHES},
            "spread+verify": {**OFF, "spread_weight": SPREAD_WEIGHT, "verify_touches": GRASP_VERIFY_TOUCHES},
            "ranked by P(fc)": {"spread_weight": SPREAD_WEIGHT, "verify_touches": GRASP_VERIFY_TOUCHES,
                                "risk_samples": GRASP_RISK_SAMPLES, "rank_by_posterior": True},
            "default": {"spread_weight": GRASP_SPREAD_WEIGHT, "verify_touches": GRASP_VERIFY_TOUCHES,
                        "risk_samples": GRASP_RISK_SAMPLES, "side_closings": VERIFY_SIDE_CLOSINGS}}
for _rule in RULES:
    VARIANTS[f"default, {_rule} touches"] = {**VARIANTS["default"], "touch_rule": _rule}
for _n in (1, 2, 4, 5):  # another verify budget: less time after sensing, or more touches
    VARIANTS[f"default, {_n} verify touch{'es' if _n > 1 else ''}"] = {**VARIANTS["default"], "verify_touches": _n}
for _n in (8, 12):  # more probe touches before the grasp (sensing: not counted in the time after sensing)
    VARIANTS[f"default, {_n} probe touches"] = {**VARIANTS["default"], "probe_touches": _n}
#: variants of the verify carry (verify_grasp's options; none is grasp's default)
VERIFY_OPTIONS = {"default, verify carries from the grasp's texels": {"own_texels": True},
                  "default, felt contacts held (0.05)": {"anchor_weight": 0.05},
                  "default, felt contacts held (0.3)": {"anchor_weight": 0.3},
                  "default, felt contacts held or free (0.3)": {"anchor_weight": 0.3, "anchor_keep": 1.0},
                  "default, verify polishes the last round only": {"polish_last_only": True},
                  "default, verify retries at t = 1 only": {"retry_last_only": True},
                  "default, verify polishes the last round and retries at t = 1 only":
                      {"polish_last_only": True, "retry_last_only": True}}
for _name, _opts in VERIFY_OPTIONS.items():
    VARIANTS[_name] = {**VARIANTS["default"], "verify_options": _opts}
#: N closings beside the grasp in every verify round whose fingers disagree, the palm moved D mm (grasp's
#: side_closings; verify_grasp's side_offset)
VARIANTS["default, no side closings"] = {**VARIANTS["default"], "side_closings": 0}
for _n, _mm in ((2, 6), (4, 6), (2, 10), (4, 10), (4, 15)):
    VARIANTS[f"default, {_n} side closings {_mm} mm beside"] = {**VARIANTS["default"], "side_closings": _n,
                                                                "verify_options": {"side_offset": _mm / 1e3}}
VARIANTS["default, 4 verify touches, 4 side closings 6 mm beside"] = {
    **VARIANTS["default"], "verify_touches": 4, "side_closings": 4, "verify_options": {"side_offset": 0.006}}


def run_one(spec, variant: str, seed: int = 0, index: int = 0, library: str | None = None,
            carry_texels: str | None = None) -> dict:
    """One object, one variant: its verdicts, touches and time after sensing."""
    import warnings

    import graspmoduli as gm
    from graspmoduli.pipeline.sensing import reconstruct

    warnings.simplefilter("ignore")
    obj = _object(spec)
    rec = {"object": _label(spec, obj), "variant": variant, "index": index, "seed": seed,
           "extent_m": float(obj.extent.max()),
           "settings": VARIANTS[variant], "carry_texels": carry_texels}
    t0 = time.perf_counter()
    from graspmoduli.pipeline import grasping

    verify = grasping.verify_grasp
    try:
        settings = {**VARIANTS[variant], "carry_texels": carry_texels}
        probes = settings.pop("probe_touches", 5)
        if "verify_options" in settings:  # this task's verify rounds carry with those options (the worker is reused)
            grasping.verify_grasp = functools.partial(verify, **settings.pop("verify_options"))
        if "touch_rule" in settings:  # the touches are chosen inside grasp, for its first grasp
            r = gm.grasp(obj, touches=probes, seed=seed, library=library, **settings)
        else:
            r = gm.grasp(reconstruct(obj, touches=probes, seed=seed), seed=seed, library=library, **settings)
        v = r.chosen.verification
        used = [x.verification for x in (r.transfer, r.fallback) if x is not None and x.verification]
        t = r.true_mesh
        rec.update(after_sensing_s=r.timings["after_sensing_s"], verify_s=r.timings.get("verify_s", 0.0),
                   prototype=r.prototype, touches=probes + sum(x["touches"] for x in used),
                   fallback=r.fallback is not None,
                   verify_agreed=None if v is None else v["agreed"],
                   verify_max_error_mm=None if v is None else [x["max_error_mm"] for x in v["rounds"]],
                   posterior=r.chosen.posterior,
                   touch_choice=r.touch_choice,
                   estimate_success=bool(r.estimate_success), quality=float(r.grasp.quality[0]),
                   true_quality=float(t.quality), true_residual_m=float(t.residual_m), physics=bool(r.physics.success),
                   physics_line=gm.pipeline.results.physics_line(r.physics))
    except Exception as exc:  # noqa: BLE001 - a failure is a row of the table, never a lost run
        import traceback

        rec.update(estimate_success=False, physics=False, error=f"{type(exc).__name__}: {exc}", quality=0.0,
                   true_quality=0.0, true_residual_m=None, touches=VARIANTS[variant].get("probe_touches", 5),
                   after_sensing_s=time.perf_counter() - t0,
                   traceback=None if isinstance(exc, gm.pipeline.NoLibraryGraspError) else traceback.format_exc())
    finally:
        grasping.verify_grasp = verify
    return rec


def table(records: list[dict]) -> str:
    rows = ["| variant | objects | holds in MuJoCo (95 % CI) | median true-mesh residual | median true-mesh Q | "
            "median touches | median time after sensing | verify agreed | planned (library fallback) |",
            "|---|---|---|---|---|---|---|---|---|"]
    names = list(VARIANTS) + [v for v in dict.fromkeys(r["variant"] for r in records) if v not in VARIANTS]
    for v in names:  # (records of variants defined otherwise, e.g. in an earlier run, after the script's own)
        rs = [r for r in records if r["variant"] == v]
        if not rs:
            continue
        n, k = len(rs), sum(r["physics"] for r in rs)
        lo, hi = wilson(k, n)
        res = [r["true_residual_m"] for r in rs if r.get("true_residual_m") is not None]
        agreed = [r.get("verify_agreed") for r in rs if r.get("verify_agreed") is not None]
        rows.append(f"| {v} | {n} | {k}/{n} ({lo * 100:.0f}–{hi * 100:.0f} %) | {np.median(res) * 1000:.1f} mm | "
                    f"{np.median([r['true_quality'] for r in rs]):.3f} | {np.median([r['touches'] for r in rs]):.0f} | "
                    f"{np.median([r['after_sensing_s'] for r in rs]):.1f} s | "
                    + (f"{sum(agreed)}/{len(agreed)}" if agreed else "-") + " | "
                    + (f"{sum(bool(r.get('fallback')) for r in rs)}/{n}" if any("fallback" in r for r in rs) else "-")
                    + " |")
    present = [v for v in names if any(r["variant"] == v for r in records)]
    seeds = sorted({r.get("seed", 0) for r in records})
    per = ["", "| object | " + " | ".join(present) + " |", "|---|" + "---|" * len(present)]
    for name, seed in dict.fromkeys((r["object"], r.get("seed", 0)) for r in records):
        cells = []
        for v in present:
            r = next((r for r in records if r["object"] == name and r.get("seed", 0) == seed and r["variant"] == v),
                     None)
            if r is None:
                cells.append("")
                continue
            verdict = "holds" if r["physics"] else ("fails" if r["estimate_success"] else "no grasp")
            res = r.get("true_residual_m")
            cells.append(verdict + ("" if res is None else f", {res * 1000:.1f} mm"))
        per.append(f"| {name}{f' (seed {seed})' if len(seeds) > 1 else ''} | " + " | ".join(cells) + " |")
    return "\n".join(rows + per)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--heldout-draws", type=int, default=8, help="objects drawn from envs/heldout.toml")
    ap.add_argument("--ycb", nargs="*", default=YCB, help="YCB scans (models/meshes/ycb)")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0],
                    help="sensing and grasp seeds, each object once per seed (default 0)")
    ap.add_argument("--workers", type=int, default=2, help="local Ray cluster CPUs")
    ap.add_argument("--library", help="grasp library folder (default: the shipped models/grasp_library)")
    ap.add_argument("--carry-texels", choices=CARRY_TEXELS,
                    help="the texels a carry settles each prototype grasp with (default: as the library was built)")
    ap.add_argument("--builtin", nargs="*", default=[],
                    help="built-in objects at their default sizes, after the held-out ones (e.g. mug box bottle "
                         "spray_bottle: the README's objects, not held out)")
    ap.add_argument("--json", type=Path, help="write every record here")
    ap.add_argument("--replot", type=Path, nargs="+", help="print the table from --json files (records joined)")
    args = ap.parse_args()
    if args.replot:
        print(table([r for f in args.replot for r in json.loads(f.read_text())["records"]]))
        return
    specs = heldout_specs(args.heldout_draws, args.ycb) + [("builtin", n) for n in args.builtin]
    records = run_on_ray(run_one, [(s, v, seed, i, args.library, args.carry_texels) for seed in args.seeds
                                   for i, s in enumerate(specs) for v in args.variants], args.workers, "bench_hold")
    order = list(VARIANTS)
    records.sort(key=lambda r: (r.get("seed", 0), r["index"], order.index(r["variant"])))
    print(table(records))
    if args.json:
        args.json.write_text(json.dumps({"records": records, "workers": args.workers,
                                         "command": shlex.join(["python", "scripts/bench_hold.py", *sys.argv[1:]])},
                                        indent=1) + "\n")


if __name__ == "__main__":
    main()
