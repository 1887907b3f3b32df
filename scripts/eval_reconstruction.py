"""Reconstruction accuracy of the built-in objects: Chamfer (mm) and F-score@5 mm by kernel and touches.

One simulated Kinect view (200 points) plus K random probe touches, K in --touches, averaged over
--seeds seeds; prints a Markdown table (docs/benchmarks.md's). Thin wrapper over
``graspmoduli.reconstruct``.

Run:  python scripts/eval_reconstruction.py            (about 2 minutes)
"""

from __future__ import annotations

import argparse

import numpy as np

from graspmoduli.objects import list_objects, make_object
from graspmoduli.pipeline import reconstruct

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--touches", default="0,5,10")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--resolution", type=int, default=64)
    a = ap.parse_args()
    ks = [int(k) for k in a.touches.split(",")]
    kernels = ("thin_plate", "matern32")
    head = " | ".join(f"{kern} K={k}" for kern in kernels for k in ks)
    print(f"Chamfer distance in mm (mean L2, both directions), F-score@5 mm in brackets; mean of {a.seeds} seeds\n")
    print(f"| object | {head} |")
    print("|---" * (1 + len(ks) * len(kernels)) + "|")
    totals = {(kern, k): [] for kern in kernels for k in ks}
    for name in list_objects():
        obj = make_object(name)
        cells = []
        for kern in kernels:
            for k in ks:
                ms = [reconstruct(obj, kernel=kern, touches=k, resolution=a.resolution, seed=s).metrics
                      for s in range(a.seeds)]
                cd = np.mean([m.chamfer for m in ms]) * 1000
                fs = np.mean([m.fscore[0.005] for m in ms])
                totals[(kern, k)].append((cd, fs))
                cells.append(f"{cd:.2f} ({fs:.2f})")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    mean_cells = [f"**{np.mean([c for c, _ in v]):.2f}** ({np.mean([f for _, f in v]):.2f})" for v in totals.values()]
    print("| mean | " + " | ".join(mean_cells) + " |")
