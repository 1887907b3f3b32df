"""Benchmark: SDH forward kinematics + fingertip Jacobians for 10 000 configurations, batch vs loop.

The project's batched path (one ``SDH.frames`` call and one ``point_jacobian`` per finger for all
configurations) against a Python loop that does the same one configuration at a time, in one run;
prints configurations per second for both and the ratio, and checks that the results agree.

Run:  python scripts/bench_hand.py [--n 10000]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from graspmoduli.hands import load_sdh
from graspmoduli.hands.sdh import FINGERS, TIP


def batched(hand, q):
    tip = torch.tensor([TIP], dtype=torch.float64)
    T = hand.frames(q)
    J = torch.stack([hand.point_jacobian(q, FINGERS[f][1], tip)[:, 0] for f in ("F1", "F2", "F3")], dim=1)
    return T, J


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--loop-n", type=int, default=1000, help="configurations timed in the loop (scaled to --n)")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    hand = load_sdh()
    g = torch.Generator().manual_seed(0)
    q = hand.lower + (hand.upper - hand.lower) * torch.rand(a.n, 7, generator=g, dtype=torch.float64)
    tb = []
    for _ in range(a.repeats):
        t = time.perf_counter()
        T, J = batched(hand, q)
        tb.append(time.perf_counter() - t)
    tl = []
    for _ in range(a.repeats):
        t = time.perf_counter()
        loop = [batched(hand, q[i : i + 1]) for i in range(a.loop_n)]
        tl.append((time.perf_counter() - t) * a.n / a.loop_n)
    err = max(float((loop[i][1][0] - J[i]).abs().max()) for i in range(a.loop_n))
    B, L = statistics.median(tb), statistics.median(tl)
    print(f"{a.n} configurations, FK of all {len(hand.link_names)} links + 3 fingertip Jacobians (3 x 7), "
          f"median of {a.repeats}; the loop timed on {a.loop_n} and scaled")
    print("| path | time (s) | configurations / s |")
    print("|---|---|---|")
    print(f"| batched | {B:.3f} | {a.n / B:,.0f} |")
    print(f"| loop | {L:.3f} | {a.n / L:,.0f} |")
    print(f"\nbatched / loop throughput: {L / B:.0f}x; max |ΔJ| = {err:.1e}")


if __name__ == "__main__":
    main()
