"""The ``graspmoduli`` command line: argument parsing and printing over :mod:`graspmoduli.pipeline`.

Every command calls one pipeline function, saves its typed result (``metrics.json``, the meshes, a figure,
``manifest.json``) into a fresh folder that replaces ``--out`` whole, and prints its summary. Exit status: 0
when the verdict holds (or the command has none), 1 when the command ran but its verdict failed (plan,
transfer, grasp, validate), 2 for bad input — one ``graspmoduli: error:`` line. Every warning is printed as it
happens, as one ``graspmoduli: warning:`` line::

    graspmoduli objects
    graspmoduli reconstruct --object spray_bottle --touches 5 --out out/recon
    graspmoduli grasp --object bottle --out out/grasp
    graspmoduli plan --object box --out out/plan
    graspmoduli transfer --source box --target spray_bottle --out out/transfer
    graspmoduli validate --grasp out/transfer/grasp.json --object spray_bottle --out out/validate
    graspmoduli explore --strategy random max_variance --objects heldout --touches 10 --episodes 20 --out out/explore
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

from graspmoduli import __version__
from graspmoduli._defaults import (
    CARRY_TEXELS,
    GRASP_RISK_SAMPLES,
    GRASP_SPREAD_WEIGHT,
    GRASP_VERIFY_TOUCHES,
    SDH_GRASP_TYPES,
    VERIFY_SIDE_CLOSINGS,
    VERIFY_SIDE_CLOSINGS_MAX,
    VERIFY_SIDE_OFFSET,
)
from graspmoduli.errors import GraspModuliError, InvalidArgumentError

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILED", "EXIT_OK", "build_parser", "main"]

#: the shape models a shape can be fitted with (graspmoduli.surfaces.shape_spaces.SHAPE_MODELS; kept here so that
#: parsing imports nothing heavy)
SHAPE_MODEL_CHOICES = ("gp", "sph", "cyl", "rev")
SHAPE_MODEL_HELP = ("the shape fitted to the view and the touches: gp (the GP implicit surface, default), sph "
                    "(spherical harmonics), cyl (cylindrical coordinates), rev (a surface of revolution); the "
                    "parametrised ones are mean shapes, without the GP's uncertainty options")

EXIT_OK = 0  #: the verdict holds (or the command has none)
EXIT_FAILED = 1  #: the command ran; its verdict failed
EXIT_BAD_INPUT = 2  #: bad input: one ``graspmoduli: error:`` line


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
    """``job(progress=..., **kwargs)`` with a progress bar."""
    update, close = _progress(label)
    try:
        return job(progress=update, **kwargs)
    finally:
        close()


def _warning_printer() -> Callable:
    """A ``warnings.showwarning`` that prints each distinct warning once, as it happens, as one line."""
    seen: set[str] = set()

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        text = " ".join(str(message).split())
        if text in seen:
            return
        seen.add(text)
        print(f"graspmoduli: warning: {text}", file=sys.stderr, flush=True)

    return show


# ---------------------------------------------------------------------------------------------- argument types
def _number(kind: type, *, lo: float | None = None, hi: float | None = None, lo_open: bool = False) -> Callable:
    """An argparse type: a finite ``kind`` (int or float) in [lo, hi] (``lo_open``: > lo)."""

    def parse(text: str):
        try:
            v = kind(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"must be {'an integer' if kind is int else 'a number'}; "
                                             f"received {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"must be finite; received {text!r}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise argparse.ArgumentTypeError(f"must be {'>' if lo_open else '>='} {lo:g}; received {text!r}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"must be <= {hi:g}; received {text!r}")
        return v

    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


_POS_INT = _number(int, lo=1)
_NONNEG_INT = _number(int, lo=0)
_SIDE_CLOSINGS = _number(int, lo=0, hi=VERIFY_SIDE_CLOSINGS_MAX)
_POS_FLOAT = _number(float, lo=0.0, lo_open=True)
_NONNEG_FLOAT = _number(float, lo=0.0)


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


def _placed(args: argparse.Namespace) -> dict:
    return {"scale": args.scale, "pose": args.pose, "table": not args.no_table}


def _object(args: argparse.Namespace):
    from graspmoduli.pipeline import as_object

    return as_object(args.mesh or args.object, **_placed(args))


def _verdict(ok: bool) -> int:
    return EXIT_OK if ok else EXIT_FAILED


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

    rec = gm.reconstruct(_object(args), touches=args.touches, seed=args.seed, kernel=args.kernel,
                         strategy=args.strategy, hand=None if args.hand == "none" else args.hand,
                         n_visual=args.n_visual, resolution=args.resolution,
                         fit_hyperparameters=args.fit_hyperparameters, shape_model=args.shape_model)
    rec.save(args.out)
    print(f"{rec.summary()} -> {args.out}")
    return 0


def _cmd_deform(args: argparse.Namespace) -> int:
    import graspmoduli as gm
    from graspmoduli.pipeline import as_object

    ts = _parse_floats(args.t, "--t", lo=0.0, hi=1.0)
    kernels = ["matern32", "thin_plate"] if args.kernel == "both" else [args.kernel]
    d = _run("deform", gm.deform, source=as_object(args.source, **_placed(args)),
             target=as_object(args.target, **_placed(args)), ts=ts, kernels=kernels,
             touches=args.touches, n_visual=args.n_visual, resolution=args.resolution, seed=args.seed,
             shape_models=list(dict.fromkeys(args.shape_model)))
    d.save(args.out)
    print(f"{d.summary()} -> {args.out}")
    return 0


def _risk(args: argparse.Namespace) -> dict:
    out = {"verify_touches": args.verify_touches, "side_closings": args.side_closings,
           "spread_weight": args.spread_weight, "kappa": args.kappa, "risk_samples": args.risk_samples}
    if hasattr(args, "rank_by_risk"):
        out["rank_by_posterior"] = args.rank_by_risk
    return out


def _cmd_plan(args: argparse.Namespace) -> int:
    import graspmoduli as gm
    hand = gm.load_hand(args.hand)
    r = _run("plan", gm.plan, reconstruction=_object(args), hand=hand, chains=args.chains, iters=args.iters,
             seed=args.seed, touches=args.touches, physics=not args.no_physics, grasp_types=args.grasp_type,
             shape_model=args.shape_model, **_risk(args))
    files = r.save(args.out)
    print(f"{r.summary()} -> {Path(args.out) / files['grasp']}")
    return _verdict(r.success)


def _cmd_transfer(args: argparse.Namespace) -> int:
    import graspmoduli as gm
    from graspmoduli.pipeline import as_object

    hand = gm.load_hand(args.hand)
    grasp = gm.HandGrasp.load(args.grasp) if args.grasp else None
    src, tgt = as_object(args.source, **_placed(args)), as_object(args.target, **_placed(args))
    r = _run("transfer", gm.transfer, source=src, target=tgt, grasp=grasp, hand=hand, steps=args.steps,
             method=args.method, iters=args.iters, final_iters=args.final_iters,
             track=False if args.no_track else None, warm_start=not args.no_warm_start, seed=args.seed,
             touches=args.touches, candidates=args.candidates, physics=not args.no_physics,
             grasp_types=args.grasp_type, shape_model=args.shape_model, **_risk(args))
    files = r.save(args.out)
    print(f"{r.summary()} -> {Path(args.out) / files['grasp']}")
    return _verdict(r.success)


def _cmd_grasp(args: argparse.Namespace) -> int:
    import graspmoduli as gm
    from graspmoduli.pipeline import NoLibraryGraspError
    from graspmoduli.pipeline.outputs import run_folder
    from graspmoduli.pipeline.results import write_json

    lib = gm.GraspLibrary.load(args.library)
    try:
        r = _run("grasp", gm.grasp, obj=_object(args), library=lib, hand=args.hand, touches=args.touches,
                 seed=args.seed, tries=args.tries, physics=not args.no_physics, touch_rule=args.touch_rule,
                 fallback=not args.no_fallback, carry_texels=args.carry_texels, **_risk(args))
    except NoLibraryGraspError as exc:
        with run_folder(args.out, kind="grasp", seeds={"seed": args.seed}) as tmp:
            write_json(tmp / "metrics.json", {"success": False, "reason": str(exc), "candidates": exc.candidates})
        print(f"graspmoduli: {' '.join(str(exc).split())} -> {Path(args.out) / 'metrics.json'}")
        return EXIT_FAILED
    files = r.save(args.out)
    print(f"{r.summary()} -> {Path(args.out) / files['grasp']}")
    return _verdict(r.success)


def _cmd_library_build(args: argparse.Namespace) -> int:
    from graspmoduli.library import BuildSettings, build_library
    from graspmoduli.pipeline.outputs import current_command

    settings = BuildSettings(shapes=args.shapes, candidates=args.candidates, neighbours=args.neighbours,
                             grasps=args.grasps, prototypes=args.prototypes, tries=args.tries, touches=args.touches,
                             chains=args.chains, iters=args.iters, refine=args.refine, seed=args.seed,
                             carry_texels=args.carry_texels)
    lib = build_library(args.set, args.library_out, settings, address=args.address, workers=args.workers,
                        serial=args.serial, name=args.name, version=args.version, command=current_command())
    print(lib.info())
    return 0


def _cmd_library_info(args: argparse.Namespace) -> int:
    from graspmoduli.library import GraspLibrary

    lib = GraspLibrary.load(args.library)
    print(json.dumps(lib.meta, indent=1, sort_keys=True) if args.json else lib.info())
    return 0


def _cmd_library_add(args: argparse.Namespace) -> int:
    from graspmoduli.library import GraspLibrary
    from graspmoduli.library.build import add_prototype

    lib = GraspLibrary.load(args.library)
    p = add_prototype(lib, _object(args), touches=args.touches, seed=args.seed, chains=args.chains,
                      iters=args.iters)
    if p is None:
        print(f"graspmoduli: no grasp planned on {args.mesh or args.object} held in MuJoCo; nothing added to {lib.path}")
        return EXIT_FAILED
    print(f"{p.name}: {len(p.grasps)} grasp(s) that hold in MuJoCo added -> {lib.path} ({len(lib)} prototypes)")
    return 0


def _cmd_hand(args: argparse.Namespace) -> int:
    import torch

    import graspmoduli as gm
    from graspmoduli.figures import save_hand_pose

    hand = gm.load_hand(args.hand)
    q = hand.check_q(torch.tensor([_parse_floats(args.q, "--q", n=hand.n_act)], dtype=torch.float64), limits="raise")
    from graspmoduli.pipeline.outputs import run_folder

    with run_folder(args.out, kind="hand") as tmp:
        info = save_hand_pose(tmp, hand, q)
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
    return _verdict(report.passed)


def _cmd_explore(args: argparse.Namespace) -> int:
    import graspmoduli as gm

    r = _run("explore", gm.explore, strategies=args.strategy, objects=args.objects, touches=args.touches,
             episodes=args.episodes, seed=args.seed, n_directions=args.n_directions, sensor=args.sensor)
    r.save(args.out)
    print(f"{r.summary()} -> {args.out}")
    return 0


# ---------------------------------------------------------------------------------------------- the parser
def _risk_options(verify_touches: int, spread_weight: float, risk_samples: int, *, side_closings: int = 0,
                  rank: bool = True) -> argparse.ArgumentParser:
    """The uncertainty options (verify touches, the GP's spread in the objective), with these defaults."""
    risk = argparse.ArgumentParser(add_help=False)
    risk.add_argument("--verify-touches", type=_NONNEG_INT, default=verify_touches, metavar="N",
                      help="before the grasp is committed, close the hand at it on the object up to N times; a finger "
                           "whose touch is more than 2 mm from the prediction updates the estimate and the grasp is "
                           f"carried onto it (default {verify_touches}; 0: none)")
    risk.add_argument("--side-closings", type=_SIDE_CLOSINGS, default=side_closings, metavar="N",
                      help="in each verify round whose fingers disagree, also close the hand N times "
                           f"(0-{VERIFY_SIDE_CLOSINGS_MAX}) beside the grasp: the palm moved {VERIFY_SIDE_OFFSET * 1e3:g} mm along its y axis, both ways, then "
                           "back and forward along the approach; what those closings feel joins the update "
                           f"(default {side_closings})")
    risk.add_argument("--spread-weight", type=_NONNEG_FLOAT, default=spread_weight, metavar="W",
                      help="weight of the GP's positional spread at the contacts in the grasp objective: contacts "
                           f"drawn to where the surface is known (default {spread_weight:g}; 0: off)")
    risk.add_argument("--kappa", type=_NONNEG_FLOAT, default=0.0,
                      help="keep the hand clear of the level set m - kappa*sigma, the region the surface may occupy "
                           "(default 0: off)")
    risk.add_argument("--risk-samples", type=_NONNEG_INT, default=risk_samples, metavar="K",
                      help="joint posterior samples of the estimate: the grasp's probability of force closure over "
                           f"them is reported (default {risk_samples}; 0: none)")
    if rank:
        risk.add_argument("--rank-by-risk", action="store_true",
                          help="rank the candidate grasps by that probability after the success rule (default: by Q)")
    return risk


def _parents() -> dict[str, argparse.ArgumentParser]:
    """The option groups several commands share."""
    obj = argparse.ArgumentParser(add_help=False)
    g = obj.add_mutually_exclusive_group(required=True)
    g.add_argument("--object", help="built-in object name (see `graspmoduli objects`) or a mesh path")
    g.add_argument("--mesh", help="mesh file (OBJ, STL, PLY, GLB, OFF)")
    scale = argparse.ArgumentParser(add_help=False)
    scale.add_argument("--scale", type=_POS_FLOAT, default=1.0, help="scale applied to mesh files (0.001 for mm)")
    scale.add_argument("--pose", choices=["table", "stable", "as-is"], default="table",
                       help="how a mesh file is placed: table (default: its lowest point on the table z = 0, centred "
                            "on the z axis), stable (its most probable resting pose, then on the table), as-is "
                            "(its own frame)")
    scale.add_argument("--no-table", action="store_true", help="no table plane: the hand may pass below z = 0")
    seed = argparse.ArgumentParser(add_help=False)
    seed.add_argument("--seed", type=int, default=0, help="seeds the sensing and the optimisers (default 0)")
    out = argparse.ArgumentParser(add_help=False)
    out.add_argument("--out", required=True,
                     help="output folder: new, empty, or an earlier run's (replaced whole); other files are refused")
    hand = argparse.ArgumentParser(add_help=False)
    hand.add_argument("--hand", default="sdh", help="hand model (available: sdh)")
    touches = argparse.ArgumentParser(add_help=False)
    touches.add_argument("--touches", type=_NONNEG_INT, default=5, help="haptic touches per object (default 5)")
    pair = argparse.ArgumentParser(add_help=False)
    pair.add_argument("--source", required=True, help="built-in name or mesh path")
    pair.add_argument("--target", required=True, help="built-in name or mesh path")
    return {"object": obj, "scale": scale, "seed": seed, "out": out, "hand": hand, "touches": touches, "pair": pair,
            "risk": _risk_options(0, 0.0, 0, side_closings=VERIFY_SIDE_CLOSINGS),
            "risk_plan": _risk_options(0, 0.0, 0, side_closings=VERIFY_SIDE_CLOSINGS, rank=False),
            "risk_grasp": _risk_options(GRASP_VERIFY_TOUCHES, GRASP_SPREAD_WEIGHT, GRASP_RISK_SAMPLES,
                                        side_closings=VERIFY_SIDE_CLOSINGS)}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for documentation and tests)."""
    P = _parents()
    p = _ArgumentParser(prog="graspmoduli", description="Learning-augmented grasp transfer: GP shapes from "
                        "vision and touch, deformed through the Grasp Moduli Space.",
                        epilog="exit status: 0 the verdict holds (or the command has none), 1 the command ran but its "
                        "verdict failed, 2 bad input")
    p.add_argument("--version", action="version", version=f"graspmoduli {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_ArgumentParser)

    s = sub.add_parser("objects", help="list the built-in objects")
    s.add_argument("--json", action="store_true", help="print as JSON")
    s.set_defaults(func=_cmd_objects)

    s = sub.add_parser("reconstruct", help="GP implicit surface (or a parametrised shape) of one object from a depth "
                       "view and touches", parents=[P["object"], P["scale"], P["touches"], P["seed"], P["out"]])
    s.add_argument("--shape-model", choices=SHAPE_MODEL_CHOICES, default="gp", help=SHAPE_MODEL_HELP)
    s.add_argument("--kernel", choices=["thin_plate", "matern32"], default="thin_plate", help="the GP's kernel")
    s.add_argument("--strategy", default="random",
                   help="touch selection: random (random approach rays), max_variance, oracle or a policy .zip")
    s.add_argument("--hand", default="none", help="touch with a hand ('sdh': close the fingers) or 'none' (probe)")
    s.add_argument("--n-visual", type=_POS_INT, default=200, help="depth points after subsampling (default 200)")
    s.add_argument("--resolution", type=_number(int, lo=8), default=64,
                   help="marching-cubes grid per axis (default 64, rounded to 4k+1 = 65 for the narrow band)")
    s.add_argument("--fit-hyperparameters", action="store_true", help="fit the kernel's hyper-parameters first")
    s.set_defaults(func=_cmd_reconstruct)

    s = sub.add_parser("plan", help="plan a grasp from scratch (simulated annealing; the baseline)",
                       parents=[P["object"], P["scale"], P["hand"], P["touches"], P["seed"], P["out"], P["risk_plan"]])
    s.add_argument("--shape-model", choices=SHAPE_MODEL_CHOICES, default="gp", help=SHAPE_MODEL_HELP)
    s.add_argument("--chains", type=_POS_INT, default=16, help="annealing chains (default 16)")
    s.add_argument("--iters", type=_NONNEG_INT, default=100, help="annealing iterations (default 100)")
    s.add_argument("--grasp-type", nargs="+", choices=SDH_GRASP_TYPES, metavar="TYPE",
                   help=f"search only these grasp types of the SDH ({', '.join(SDH_GRASP_TYPES)}; default all)")
    s.add_argument("--no-physics", action="store_true",
                   help="skip the MuJoCo check on the true mesh (the verdict is then the true mesh's geometry)")
    s.set_defaults(func=_cmd_plan)

    s = sub.add_parser("transfer", help="carry a grasp from one shape to another along γ(t)",
                       parents=[P["pair"], P["scale"], P["hand"], P["touches"], P["seed"], P["out"], P["risk"]])
    s.add_argument("--shape-model", choices=SHAPE_MODEL_CHOICES, default="gp",
                   help=SHAPE_MODEL_HELP + "; both shapes share it, fitted with one centre or axis")
    s.add_argument("--steps", type=_POS_INT, default=20, help="steps in t (default 20)")
    s.add_argument("--grasp", help="source grasp.json (default: plan one on the source)")
    s.add_argument("--method", choices=["lbfgs", "adam", "gd", "lm"], default="lbfgs", help="optimiser per step")
    s.add_argument("--iters", type=_POS_INT, default=20, help="optimiser iterations per step (default 20)")
    s.add_argument("--final-iters", type=_POS_INT, default=None, help="iterations at t = 1 (default 3 x --iters)")
    s.add_argument("--no-track", action="store_true",
                   help="run every step's iterations in full (default with lbfgs: stop a step once the grasp is "
                        "back within half the success tolerances)")
    s.add_argument("--no-warm-start", action="store_true",
                   help="start every step's L-BFGS afresh (default: from the previous step's curvature pairs)")
    s.add_argument("--no-physics", action="store_true",
                   help="skip the MuJoCo check on the true target (the verdict is then the true mesh's geometry)")
    s.add_argument("--candidates", type=_POS_INT, default=1,
                   help="transfer up to this many of the planner's source grasps at once and keep the best at "
                        "t = 1 (slower, higher Q; default 1)")
    s.add_argument("--grasp-type", nargs="+", choices=SDH_GRASP_TYPES, metavar="TYPE",
                   help="the source grasp planned on the source: search only these grasp types of the SDH "
                        f"({', '.join(SDH_GRASP_TYPES)}; default all; not with --grasp)")
    s.set_defaults(func=_cmd_transfer)

    s = sub.add_parser("grasp", help="a grasp for a new object from the grasp library's nearest prototypes (seconds)",
                       parents=[P["object"], P["scale"], P["hand"], P["touches"], P["seed"], P["out"], P["risk_grasp"]])
    s.add_argument("--library", help="grasp library folder (default: the shipped models/grasp_library)")
    s.add_argument("--tries", type=_POS_INT, default=2,
                   help="prototypes tried, nearest first, until one's grasp is force closed on the estimate (default 2)")
    s.add_argument("--no-fallback", action="store_true",
                   help="when no tried prototype's grasp is force closed on the estimate, report the library's best "
                        "attempt (or, if none settled, exit 1 with the prototypes tried) instead of planning one from "
                        "scratch on the estimate (the default falls back to `plan`: slower)")
    s.add_argument("--touch-rule", default="random", metavar="RULE",
                   help="where the --touches probe touches go: random rays (default), max_variance (the highest "
                        "posterior variance), or for a first grasp carried onto the view alone: grasp_variance (where "
                        "they remove the most variance at its points), grasp_ppo (the shipped policy trained for that "
                        "task; or a policy .zip trained with --task grasp), grasp_oracle (privileged reference: uses "
                        "the true mesh)")
    s.add_argument("--carry-texels", choices=CARRY_TEXELS, default=None,
                   help="pad texels each prototype grasp settles with before it is carried: those of its grasp type "
                        "(own) or those nearest the surface (nearest); default: as the library was built")
    phys = s.add_mutually_exclusive_group()
    phys.add_argument("--validate", action="store_true",
                      help="check the grasp in MuJoCo on the true mesh (the default; the primary verdict)")
    phys.add_argument("--no-physics", action="store_true",
                      help="skip the MuJoCo check (the verdict is then the true mesh's geometry)")
    s.set_defaults(func=_cmd_grasp)

    s = sub.add_parser("library", help="build, inspect or extend a grasp library (prototype shapes with grasps)")
    lsub = s.add_subparsers(dest="library_command", required=True, parser_class=_ArgumentParser)
    b = lsub.add_parser("build", help="build (or resume) a library from an object set, on Ray")
    b.add_argument("--set", required=True, help="object set: library, train, or a TOML file (see envs/)")
    b.add_argument("--out", required=True, dest="library_out",
                   help="library folder; its build/ keeps every finished task, so a killed build resumes")
    b.add_argument("--address", help="an existing Ray cluster (default: a local one on this machine's cores)")
    b.add_argument("--workers", type=_POS_INT, help="CPUs of the local Ray cluster (default: all)")
    b.add_argument("--serial", action="store_true", help="run in this process without Ray (the same library)")
    b.add_argument("--shapes", type=_POS_INT, default=200, help="training shapes drawn from the set (default 200)")
    b.add_argument("--candidates", type=_POS_INT, default=24, help="candidate prototypes by k-medoids (default 24)")
    b.add_argument("--neighbours", type=_POS_INT, default=3,
                   help="nearest candidates each shape's grasp is carried from (default 3)")
    b.add_argument("--grasps", type=_POS_INT, default=4, help="diverse grasps planned per candidate (default 4)")
    b.add_argument("--prototypes", type=_POS_INT, default=12, help="prototypes kept, greedy order (default 12)")
    b.add_argument("--tries", type=_POS_INT, default=2, help="prototypes `grasp` tries, for the coverage (default 2)")
    b.add_argument("--touches", type=_NONNEG_INT, default=5, help="touches per training shape (default 5)")
    b.add_argument("--chains", type=_POS_INT, default=16, help="planner chains per candidate (default 16)")
    b.add_argument("--iters", type=_NONNEG_INT, default=100, help="planner annealing steps (default 100)")
    b.add_argument("--refine", type=_POS_INT, default=150, help="planner refinement iterations (default 150)")
    b.add_argument("--seed", type=_NONNEG_INT, default=0, help="seeds the shapes, sensing and planner (default 0)")
    b.add_argument("--carry-texels", choices=CARRY_TEXELS, default=CARRY_TEXELS[0],
                   help="pad texels a carry settles each prototype grasp with: those of its grasp type (default) or "
                        "those nearest the surface")
    b.add_argument("--name", help="library name (default SET-SHAPES)")
    b.add_argument("--version", default="1", help="library version recorded in library.json (default 1)")
    b.set_defaults(func=_cmd_library_build)
    i = lsub.add_parser("info", help="what a library holds, how it was built and its coverage")
    i.add_argument("library", nargs="?", help="library folder (default: the shipped one)")
    i.add_argument("--json", action="store_true", help="print library.json's metadata")
    i.set_defaults(func=_cmd_library_info)
    a = lsub.add_parser("add", help="add an object of one's own as a prototype: plan grasps, keep those that hold",
                        parents=[P["object"], P["scale"], P["touches"], P["seed"]])
    a.add_argument("library", help="library folder to extend (written in place)")
    a.add_argument("--chains", type=_POS_INT, default=16, help="planner chains (default 16)")
    a.add_argument("--iters", type=_NONNEG_INT, default=100, help="planner annealing steps (default 100)")
    a.set_defaults(func=_cmd_library_add)

    s = sub.add_parser("hand", help="pose a hand and write its figure (PNG), GLB and fingertip positions",
                       parents=[P["hand"], P["out"]])
    s.add_argument("--q", default="1.0472,0.3,0.3,0.3,0.3,0.3,0.3",
                   help="joint angles in rad, the hand's axis order (default: spherical preshape, fingers half closed)")
    s.set_defaults(func=_cmd_hand)

    s = sub.add_parser("deform", help="deform one shape into another along γ(t) (Fig. 2): GP or parametrised shapes",
                       parents=[P["pair"], P["scale"], P["touches"], P["seed"], P["out"]])
    s.add_argument("--t", default="0,0.06,0.12,0.5,1", help="comma-separated t values (default the seed's)")
    s.add_argument("--kernel", choices=["both", "thin_plate", "matern32"], default="both",
                   help="the GP rows' kernels (default both)")
    s.add_argument("--shape-model", nargs="+", choices=SHAPE_MODEL_CHOICES, default=["gp"], metavar="MODEL",
                   help="one row of γ(t) per model: gp (one per --kernel), sph, cyl, rev (the two shapes fitted with "
                        "one centre or axis: γ(t) is the convex combination of their coefficients; default gp)")
    s.add_argument("--n-visual", type=_POS_INT, default=200)
    s.add_argument("--resolution", type=_number(int, lo=8), default=64)
    s.set_defaults(func=_cmd_deform)

    s = sub.add_parser("validate", help="check grasps in MuJoCo: approach, squeeze, disturb along +-x/y/z, shake",
                       parents=[P["object"], P["scale"], P["out"]])
    s.add_argument("--grasp", required=True, nargs="+", help="grasp.json file(s) written by plan or transfer")
    s.add_argument("--mass", type=_POS_FLOAT, default=0.1, help="object mass in kg (default 0.1); the force is its weight")
    s.add_argument("--friction", type=_POS_FLOAT, default=0.6, help="sliding friction (default 0.6)")
    s.add_argument("--torsional-friction", type=_NONNEG_FLOAT, default=0.02, help="torsional friction (default 0.02)")
    s.add_argument("--squeeze", type=_NONNEG_FLOAT, default=0.2,
                   help="joint targets past the grasp on the 6 flexion joints, rad (default 0.2: ~1 N·m per joint)")
    s.add_argument("--decomposition", choices=["auto", "coacd", "hull"], default="auto",
                   help="object collision shape: auto (convex as is, else CoACD parts), coacd, hull")
    s.add_argument("--no-shake", action="store_true", help="skip the harder shake tier")
    s.add_argument("--jobs", type=_POS_INT, default=2, help="processes for several grasps (default 2)")
    s.set_defaults(func=_cmd_validate)

    s = sub.add_parser("explore", help="compare touch strategies: Chamfer after each touch, same objects and seeds",
                       parents=[P["seed"], P["out"]])
    s.add_argument("--strategy", nargs="+", default=["random", "max_variance"],
                   help="random, max_variance, oracle (privileged reference), touch_ppo (the shipped policy) and/or "
                   "policy .zip files (default: random max_variance)")
    s.add_argument("--objects", nargs="+", default=["heldout"],
                   help="an object set (train, heldout, or a TOML file) or mesh files (default heldout)")
    s.add_argument("--touches", type=_NONNEG_INT, default=10)
    s.add_argument("--episodes", type=_POS_INT, default=20)
    s.add_argument("--n-directions", type=_POS_INT, default=48, help="candidate touches (must match a policy's)")
    s.add_argument("--sensor", choices=["probe", "sdh"], default="probe")
    s.set_defaults(func=_cmd_explore)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (:data:`EXIT_OK` 0 the verdict holds, :data:`EXIT_FAILED`
    1 it failed, :data:`EXIT_BAD_INPUT` 2 bad input). The pipeline (torch and the rest) is imported only once the
    arguments parse: ``--help``, ``--version`` and a bad argument answer at once."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or one bad-argument line (printed already)
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    for key, value in vars(args).items():
        if isinstance(value, list) and not value:  # argparse's reading of `--option=--`
            print(f"graspmoduli: error: argument --{key.replace('_', '-')}: expected a value", file=sys.stderr)
            return EXIT_BAD_INPUT
    from graspmoduli.pipeline.outputs import check_out, run_command

    token = run_command.set(shlex.join(["graspmoduli", *argv]))
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = _warning_printer()
        try:
            if getattr(args, "out", None) is not None:
                check_out(args.out)  # before the work: a folder holding other files is refused now, not after it
            return int(args.func(args))
        except GraspModuliError as exc:
            print(f"graspmoduli: error: {' '.join(str(exc).split())}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except OSError as exc:  # the file system refused (a full disk, a read-only folder)
            where = f": {exc.filename}" if getattr(exc, "filename", None) else ""
            print(f"graspmoduli: error: {exc.strerror or exc}{where}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except KeyboardInterrupt:  # pragma: no cover
            print("graspmoduli: interrupted; no output was written", file=sys.stderr)
            return 130
        finally:
            run_command.reset(token)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
