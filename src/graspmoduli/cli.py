"""The ``graspmoduli`` command line: argument parsing and printing over :mod:`graspmoduli.pipeline`.

Every command calls one pipeline function, saves its typed result (``metrics.json``, the meshes, a figure)
and prints one summary line; bad input gives one ``graspmoduli: error:`` line and exit code 2::

    graspmoduli objects
    graspmoduli reconstruct --object spray_bottle --touches 5 --out out/recon
    graspmoduli plan --object box --out out/plan
    graspmoduli transfer --source box --target spray_bottle --out out/transfer
    graspmoduli validate --grasp out/transfer/grasp.json --object spray_bottle --out out/validate
    graspmoduli explore --strategy random max_variance --objects heldout --touches 10 --episodes 20 --out out/explore
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Sequence

from graspmoduli import __version__
from graspmoduli.errors import GraspModuliError, InvalidArgumentError

__all__ = ["build_parser", "main"]


class _ArgumentParser(argparse.ArgumentParser):
    """argparse that reports errors as one line with exit code 2."""

    def error(self, message: str) -> None:  # pragma: no cover - exercised through main
        self.exit(2, f"graspmoduli: error: {message}\n")


def _progress(label: str):
    """A tqdm bar on stderr, made on the first report (so bad input fails before any bar is drawn):
    ``(update(done, total, what), close())``."""
    bar = None

    def update(done: int, total: int, what: str) -> None:
        nonlocal bar
        if bar is None:
            from tqdm import tqdm

            bar = tqdm(total=total, desc=label, unit="step", file=sys.stderr, leave=False)
        bar.total = total
        bar.set_postfix_str(what)
        bar.n = done
        bar.refresh()

    def close() -> None:
        if bar is not None:
            bar.close()

    return update, close


def _run(label: str, job, **kwargs):
    """``job(progress=..., **kwargs)`` with a progress bar; the warnings it raises are printed, one line each."""
    update, close = _progress(label)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            return job(progress=update, **kwargs)
        finally:
            close()
            for w in caught:
                print(f"graspmoduli: warning: {w.message}", file=sys.stderr)


def _parse_floats(text: str, name: str, n: int | None = None, lo: float | None = None, hi: float | None = None
                  ) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise InvalidArgumentError(f"{name} must be comma-separated numbers; received {text!r}") from exc
    if not vals or (n is not None and len(vals) != n):
        raise InvalidArgumentError(f"{name} must have {n or 'some'} values; received {len(vals)} in {text!r}")
    if lo is not None and any(not lo <= v <= hi for v in vals):
        raise InvalidArgumentError(f"{name} values must lie in [{lo:g}, {hi:g}]; received {text!r}")
    return vals


def _object(args: argparse.Namespace):
    from graspmoduli.pipeline import as_object

    return as_object(args.mesh or args.object, scale=args.scale)


# ---------------------------------------------------------------------------------------------- commands
def _cmd_objects(args: argparse.Namespace) -> int:
    from graspmoduli.objects import BUILTIN_OBJECTS, default_params, make_object

    rows = []
    for name in sorted(BUILTIN_OBJECTS):
        ext = "x".join(f"{e * 1000:.0f}" for e in make_object(name).extent)
        rows.append((name, ext, BUILTIN_OBJECTS[name][1], default_params(name)))
    if args.json:
        print(json.dumps([{"name": n, "extent_mm": e, "description": d, "params_m": p} for n, e, d, p in rows], indent=2))
        return 0
    w = max(len(r[0]) for r in rows)
    for n, e, d, p in rows:
        params = ", ".join(f"{k}={v:g}" for k, v in p.items())
        print(f"{n:<{w}}  {e:>12} mm  {d}\n{'':<{w}}  parameters (m): {params}")
    return 0


def _cmd_reconstruct(args: argparse.Namespace) -> int:
    import graspmoduli as gm

    if args.touches < 0:
        raise InvalidArgumentError(f"--touches must be >= 0; received {args.touches}")
    rec = gm.reconstruct(_object(args), touches=args.touches, seed=args.seed, kernel=args.kernel,
                         strategy=args.strategy, hand=None if args.hand == "none" else args.hand,
                         n_visual=args.n_visual, resolution=args.resolution,
                         fit_hyperparameters=args.fit_hyperparameters)
    rec.save(args.out)
    print(f"{rec.summary()} -> {args.out}")
    return 0


def _cmd_deform(args: argparse.Namespace) -> int:
    import graspmoduli as gm
    from graspmoduli.pipeline import as_object

    ts = _parse_floats(args.t, "--t", lo=0.0, hi=1.0)
    kernels = ["matern32", "thin_plate"] if args.kernel == "both" else [args.kernel]
    d = _run("deform", gm.deform, source=as_object(args.source, scale=args.scale),
             target=as_object(args.target, scale=args.scale), ts=ts, kernels=kernels,
             touches=args.touches, n_visual=args.n_visual, resolution=args.resolution, seed=args.seed)
    d.save(args.out)
    print(f"{d.summary()} -> {args.out}")
    return 0


def _cmd_plan(args: argparse.Namespace) -> int:
    import graspmoduli as gm

    if args.chains < 1 or args.iters < 0:
        raise InvalidArgumentError(f"--chains must be >= 1 and --iters >= 0; received {args.chains} and {args.iters}")
    hand = gm.load_hand(args.hand)
    rec = gm.reconstruct(_object(args), touches=args.touches, seed=args.seed)
    r = _run("plan", gm.plan, reconstruction=rec, hand=hand, chains=args.chains, iters=args.iters, seed=args.seed)
    r.save(args.out)
    print(f"{r.summary()} -> {args.out}")
    return 0


def _cmd_transfer(args: argparse.Namespace) -> int:
    import graspmoduli as gm
    from graspmoduli.pipeline import as_object

    hand = gm.load_hand(args.hand)
    grasp = gm.HandGrasp.load(args.grasp) if args.grasp else None
    src, tgt = as_object(args.source, scale=args.scale), as_object(args.target, scale=args.scale)
    r = _run("transfer", gm.transfer, source=src, target=tgt, grasp=grasp, hand=hand, steps=args.steps,
             method=args.method, iters=args.iters, final_iters=args.final_iters,
             track=False if args.no_track else None, warm_start=not args.no_warm_start, seed=args.seed,
             touches=args.touches, candidates=args.candidates)
    r.save(args.out)
    print(f"{r.summary()} -> {args.out}")
    return 0


def _cmd_hand(args: argparse.Namespace) -> int:
    import torch

    import graspmoduli as gm
    from graspmoduli.figures import save_hand_pose

    hand = gm.load_hand(args.hand)
    q = hand.check_q(torch.tensor([_parse_floats(args.q, "--q", n=hand.n_act)], dtype=torch.float64), limits="raise")
    info = save_hand_pose(args.out, hand, q)
    print(f"{hand.name}: fingertips at z = {', '.join(f'{t[2]:.4f}' for t in info['fingertips_m'].values())} m "
          f"-> {args.out}")
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    import graspmoduli as gm

    report = _run("validate", gm.validate, grasp=list(args.grasp), obj=_object(args), mass=args.mass, friction=args.friction,
                  torsional_friction=args.torsional_friction, squeeze=args.squeeze, shake=not args.no_shake,
                  decomposition=args.decomposition, jobs=args.jobs)
    files = report.save(args.out)
    if files.get("frames_note"):
        print(f"graspmoduli: warning: no frames: {files['frames_note']}", file=sys.stderr)
    print(f"{report.summary()} -> {args.out}")
    return 0


def _cmd_explore(args: argparse.Namespace) -> int:
    import graspmoduli as gm

    r = _run("explore", gm.explore, strategies=args.strategy, objects=args.objects, touches=args.touches,
             episodes=args.episodes, seed=args.seed, n_directions=args.n_directions, sensor=args.sensor)
    r.save(args.out)
    print(f"{r.summary()} -> {args.out}")
    return 0


# ---------------------------------------------------------------------------------------------- the parser
def _parents() -> dict[str, argparse.ArgumentParser]:
    """The option groups several commands share."""
    obj = argparse.ArgumentParser(add_help=False)
    g = obj.add_mutually_exclusive_group(required=True)
    g.add_argument("--object", help="built-in object name (see `graspmoduli objects`) or a mesh path")
    g.add_argument("--mesh", help="mesh file (OBJ, STL, PLY, GLB, OFF)")
    scale = argparse.ArgumentParser(add_help=False)
    scale.add_argument("--scale", type=float, default=1.0, help="scale applied to mesh files (0.001 for mm)")
    seed = argparse.ArgumentParser(add_help=False)
    seed.add_argument("--seed", type=int, default=0, help="seeds the sensing and the optimisers (default 0)")
    out = argparse.ArgumentParser(add_help=False)
    out.add_argument("--out", required=True, help="output folder")
    hand = argparse.ArgumentParser(add_help=False)
    hand.add_argument("--hand", default="sdh", help="hand model (available: sdh)")
    touches = argparse.ArgumentParser(add_help=False)
    touches.add_argument("--touches", type=int, default=5, help="haptic touches per object (default 5)")
    pair = argparse.ArgumentParser(add_help=False)
    pair.add_argument("--source", required=True, help="built-in name or mesh path")
    pair.add_argument("--target", required=True, help="built-in name or mesh path")
    return {"object": obj, "scale": scale, "seed": seed, "out": out, "hand": hand, "touches": touches, "pair": pair}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for documentation and tests)."""
    P = _parents()
    p = _ArgumentParser(prog="graspmoduli", description="Learning-augmented grasp transfer: GP shapes from "
                        "vision and touch, deformed through the Grasp Moduli Space.")
    p.add_argument("--version", action="version", version=f"graspmoduli {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_ArgumentParser)

    s = sub.add_parser("objects", help="list the built-in objects")
    s.add_argument("--json", action="store_true", help="print as JSON")
    s.set_defaults(func=_cmd_objects)

    s = sub.add_parser("reconstruct", help="GP implicit surface of one object from a depth view and touches",
                       parents=[P["object"], P["scale"], P["touches"], P["seed"], P["out"]])
    s.add_argument("--kernel", choices=["thin_plate", "matern32"], default="thin_plate")
    s.add_argument("--strategy", default="random",
                   help="touch selection: random (random approach rays), max_variance, oracle or a policy .zip")
    s.add_argument("--hand", default="none", help="touch with a hand ('sdh': close the fingers) or 'none' (probe)")
    s.add_argument("--n-visual", type=int, default=200, help="depth points after subsampling (default 200)")
    s.add_argument("--resolution", type=int, default=64,
                   help="marching-cubes grid per axis (default 64, rounded to 4k+1 = 65 for the narrow band)")
    s.add_argument("--fit-hyperparameters", action="store_true", help="fit the kernel's hyper-parameters first")
    s.set_defaults(func=_cmd_reconstruct)

    s = sub.add_parser("plan", help="plan a grasp from scratch (simulated annealing; the baseline)",
                       parents=[P["object"], P["scale"], P["hand"], P["touches"], P["seed"], P["out"]])
    s.add_argument("--chains", type=int, default=16, help="annealing chains (default 16)")
    s.add_argument("--iters", type=int, default=100, help="annealing iterations (default 100)")
    s.set_defaults(func=_cmd_plan)

    s = sub.add_parser("transfer", help="carry a grasp from one shape to another along γ(t)",
                       parents=[P["pair"], P["scale"], P["hand"], P["touches"], P["seed"], P["out"]])
    s.add_argument("--steps", type=int, default=20, help="steps in t (default 20)")
    s.add_argument("--grasp", help="source grasp.json (default: plan one on the source)")
    s.add_argument("--method", choices=["lbfgs", "adam", "gd", "lm"], default="lbfgs", help="optimiser per step")
    s.add_argument("--iters", type=int, default=20, help="optimiser iterations per step (default 20)")
    s.add_argument("--final-iters", type=int, default=None, help="iterations at t = 1 (default 3 x --iters)")
    s.add_argument("--no-track", action="store_true",
                   help="run every step's iterations in full (default with lbfgs: stop a step once the grasp is "
                        "back within half the success tolerances)")
    s.add_argument("--no-warm-start", action="store_true",
                   help="start every step's L-BFGS afresh (default: from the previous step's curvature pairs)")
    s.add_argument("--candidates", type=int, default=1,
                   help="transfer up to this many of the planner's source grasps at once and keep the best at "
                        "t = 1 (slower, higher Q; default 1)")
    s.set_defaults(func=_cmd_transfer)

    s = sub.add_parser("hand", help="pose a hand and write its figure (PNG), GLB and fingertip positions",
                       parents=[P["hand"], P["out"]])
    s.add_argument("--q", default="1.0472,0.3,0.3,0.3,0.3,0.3,0.3",
                   help="joint angles in rad, the hand's axis order (default: spherical preshape, fingers half closed)")
    s.set_defaults(func=_cmd_hand)

    s = sub.add_parser("deform", help="deform one GP shape into another: γ(t) = (1-t) m1 + t m2 (Fig. 2)",
                       parents=[P["pair"], P["scale"], P["touches"], P["seed"], P["out"]])
    s.add_argument("--t", default="0,0.06,0.12,0.5,1", help="comma-separated t values (default the seed's)")
    s.add_argument("--kernel", choices=["both", "thin_plate", "matern32"], default="both")
    s.add_argument("--n-visual", type=int, default=200)
    s.add_argument("--resolution", type=int, default=64)
    s.set_defaults(func=_cmd_deform)

    s = sub.add_parser("validate", help="check grasps in MuJoCo: approach, squeeze, disturb along +-x/y/z, shake",
                       parents=[P["object"], P["scale"], P["out"]])
    s.add_argument("--grasp", required=True, nargs="+", help="grasp.json file(s) written by plan or transfer")
    s.add_argument("--mass", type=float, default=0.1, help="object mass in kg (default 0.1); the force is its weight")
    s.add_argument("--friction", type=float, default=0.6, help="sliding friction (default 0.6)")
    s.add_argument("--torsional-friction", type=float, default=0.02, help="torsional friction (default 0.02)")
    s.add_argument("--squeeze", type=float, default=0.2,
                   help="joint targets past the grasp on the 6 flexion joints, rad (default 0.2: ~1 N·m per joint)")
    s.add_argument("--decomposition", choices=["auto", "coacd", "hull"], default="auto",
                   help="object collision shape: auto (convex as is, else CoACD parts), coacd, hull")
    s.add_argument("--no-shake", action="store_true", help="skip the harder shake tier")
    s.add_argument("--jobs", type=int, default=2, help="processes for several grasps (default 2)")
    s.set_defaults(func=_cmd_validate)

    s = sub.add_parser("explore", help="compare touch strategies: Chamfer after each touch, same objects and seeds",
                       parents=[P["seed"], P["out"]])
    s.add_argument("--strategy", nargs="+", default=["random", "max_variance"],
                   help="random, max_variance, oracle (privileged reference), touch_ppo (the shipped policy) and/or "
                   "policy .zip files (default: random max_variance)")
    s.add_argument("--objects", nargs="+", default=["heldout"],
                   help="an object set (train, heldout, or a TOML file) or mesh files (default heldout)")
    s.add_argument("--touches", type=int, default=10)
    s.add_argument("--episodes", type=int, default=20)
    s.add_argument("--n-directions", type=int, default=48, help="candidate touches (must match a policy's)")
    s.add_argument("--sensor", choices=["probe", "sdh"], default="probe")
    s.set_defaults(func=_cmd_explore)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 success, 2 bad input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except GraspModuliError as exc:
        print(f"graspmoduli: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # pragma: no cover
        print("graspmoduli: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
