"""Benchmark: MuJoCo grasp validation, batch mode vs one grasp at a time, one run.

Grasps: SDH touches (approach, close the fingers until the pads meet the mesh) from 8 horizontal
approach directions on box, cylinder, sphere and mug (built-in sizes) — 32 grasps, no planner needed. Each is
validated with the default protocol (approach, squeeze, ±x/±y/±z disturbances, shake).

* reference: one at a time, as a script calling :func:`validate_grasp` per grasp would (scene compiled
  per grasp; the CoACD decomposition cached after the first call, as in the library);
* project: :func:`validate_many` with ``--jobs`` processes (scene compiled once per mesh and worker).

Prints grasps per second for both and the ratio, and checks the verdicts are identical.

Run:  python scripts/bench_validate.py            (about a minute on a 2-core CPU)
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from graspmoduli.hands.touch import SDHTouch
from graspmoduli.objects import make_object
from graspmoduli.sim import ValidationJob, convex_parts, validate_grasp, validate_many


def make_jobs(n_dirs: int) -> list[ValidationJob]:
    jobs = []
    for name in ("box", "cylinder", "sphere", "mug"):
        obj = make_object(name)
        c = obj.centroid
        ang = np.linspace(0, 2 * np.pi, n_dirs, endpoint=False)
        d = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1)
        res = SDHTouch().touch(obj.mesh, c - 0.35 * d, d)
        for k in range(n_dirs):
            jobs.append(ValidationJob(obj.mesh, res.T_world_palm[k], res.q[k], label=f"{name}@{k}"))
    return jobs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dirs", type=int, default=8, help="approach directions per object (default 8)")
    ap.add_argument("--jobs", type=int, default=2, help="processes for the batch (default 2)")
    a = ap.parse_args()
    jobs = make_jobs(a.dirs)
    for j in jobs:  # warm the decomposition cache for both paths alike
        convex_parts(j.mesh)
    t0 = time.perf_counter()
    one = [validate_grasp(j.mesh, j.T_world_palm, j.q) for j in jobs]
    t_one = time.perf_counter() - t0
    t0 = time.perf_counter()
    many = validate_many(jobs, processes=a.jobs)
    t_many = time.perf_counter() - t0
    same = all(x.to_json() | {"time_s": 0} == y.to_json() | {"time_s": 0} for x, y in zip(one, many))
    n = len(jobs)
    print(f"{n} grasps ({sum(r.success for r in one)} pass, {sum(r.rejected is not None for r in one)} rejected), "
          f"identical verdicts and numbers: {same}")
    print("| path | wall (s) | grasps / s |")
    print("|---|---|---|")
    print(f"| one at a time (reference) | {t_one:.2f} | {n / t_one:.1f} |")
    print(f"| validate_many, {a.jobs} processes (project) | {t_many:.2f} | {n / t_many:.1f} |")
    print(f"ratio project / reference throughput: {t_one / t_many:.2f}x")


if __name__ == "__main__":
    main()
