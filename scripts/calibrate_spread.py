"""How wide the GP's posterior is against the real error of the estimate, on training shapes (envs/library.toml).

For draws of the library's training set (never the held-out objects), seen once and touched 5 times (seed 0):
the true surface's distance to the estimate, |d| = |m| / |∇m| at points sampled on the real mesh, against the
posterior's positional spread σ_d = √v / |∇m| there. For a calibrated Gaussian the median of |d| / σ_d is 0.674
(the half-normal's median); the printed scale, median(|d| / σ_d) / 0.674, is the factor
:data:`graspmoduli.planning.posterior.POSTERIOR_SCALE` applies to the posterior's standard deviation.

Run:  python scripts/calibrate_spread.py --draws 12
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--draws", type=int, default=12)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    from graspmoduli.exploration.object_sets import load_object_set
    from graspmoduli.pipeline.sensing import reconstruct

    objs = load_object_set("library")
    ratios = []
    for i in range(args.draws):
        obj = objs.sample(np.random.default_rng([11, i]))
        gp = reconstruct(obj, touches=5, seed=0).surface
        pts = torch.from_numpy(obj.mesh.sample(1000, seed=i))
        f, g = gp.value_and_gradient(pts)
        gn = g.norm(dim=-1)
        r = ((f / gn).abs() / (gp.variance(pts).clamp_min(0).sqrt() / gn)).numpy()
        ratios.append(r)
        print(f"{obj.name:>12}: median |d| / sigma_d = {np.median(r):.3f}")
    all_r = np.concatenate(ratios)
    print(f"\nall {args.draws} shapes: median |d| / sigma_d = {np.median(all_r):.3f} (a calibrated Gaussian: 0.674); "
          f"posterior scale = {np.median(all_r) / 0.674:.3f}")


if __name__ == "__main__":
    main()
