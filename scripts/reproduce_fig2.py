"""Reproduce Fig. 2 of the seed paper from scratch: box -> spray bottle, Matérn and thin-plate rows.

Senses both built-in objects (one simulated Kinect view, 200 points, plus 5 random probe touches),
fits both GPs in one shared model frame, and extracts the zero level sets of
γ(t) = (1 - t) m_box + t m_spray for t = 0, 0.06, 0.12, 0.5, 1. A thin wrapper over
``graspmoduli deform``; writes the figure, the meshes and metrics.json to --out and copies the figure
to --figure (default docs/figures/fig2.png, the one docs/design/reconstruction.md shows).

Run:  python scripts/reproduce_fig2.py
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from graspmoduli.cli import main as cli

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="out/fig2")
    ap.add_argument("--figure", default=str(Path(__file__).resolve().parents[1] / "docs" / "figures" / "fig2.png"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--resolution", type=int, default=64)
    a = ap.parse_args()
    code = cli(["deform", "--source", "box", "--target", "spray_bottle", "--t", "0,0.06,0.12,0.5,1",
                "--kernel", "both", "--touches", "5", "--seed", str(a.seed), "--resolution", str(a.resolution),
                "--out", a.out])
    if code == 0:
        Path(a.figure).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(Path(a.out) / "deformation.png", a.figure)
        print(f"figure -> {a.figure}")
    sys.exit(code)
