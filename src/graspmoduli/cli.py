"""The ``graspmoduli`` command line.

Every command writes ``DIR/metrics.json`` (keys documented in the README), the meshes it made and a
PNG figure, and exits non-zero with one line on bad input::

    graspmoduli objects
    graspmoduli reconstruct --object spray_bottle --kernel thin_plate --touches 5 --out out/recon
    graspmoduli deform --source box --target spray_bottle --t 0,0.06,0.12,0.5,1 --out out/deform
    graspmoduli validate --grasp out/plan/grasp.json --object box --out out/validate
    graspmoduli explore --strategy random max_variance --objects heldout --touches 10 --episodes 20 --out out/explore
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from graspmoduli import __version__
from graspmoduli.errors import GraspModuliError, InvalidArgumentError

__all__ = ["main"]


class _ArgumentParser(argparse.ArgumentParser):
    """argparse that reports errors as one line with exit code 2."""

    def error(self, message: str) -> None:  # pragma: no cover - exercised through main
        self.exit(2, f"graspmoduli: error: {message}\n")


def _progress(label: str):
    """A tqdm bar on stderr, or a silent callback when tqdm is unavailable."""
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return lambda done, total, what: None, lambda: None
    bar = tqdm(total=0, desc=label, unit="step", file=sys.stderr, leave=False)

    def update(done: int, total: int, what: str) -> None:
        bar.total = total
        bar.set_postfix_str(what)
        bar.n = done
        bar.refresh()

    return update, bar.close


def _out_dir(path: str) -> Path:
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidArgumentError(f"cannot create output folder {path!r}: {exc.strerror}") from exc
    return out


def _write_json(path: Path, data: dict[str, Any]) -> None:
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


def _parse_ts(text: str) -> list[float]:
    try:
        ts = [float(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise InvalidArgumentError(f"--t must be comma-separated numbers in [0, 1]; received {text!r}") from exc
    if not ts or any(not 0.0 <= t <= 1.0 for t in ts):
        raise InvalidArgumentError(f"--t values must lie in [0, 1]; received {text!r}")
    return ts


def _cmd_objects(args: argparse.Namespace) -> int:
    from graspmoduli.objects import BUILTIN_OBJECTS, default_params, make_object

    rows = []
    for name in sorted(BUILTIN_OBJECTS):
        obj = make_object(name)
        ext = "x".join(f"{e * 1000:.0f}" for e in obj.extent)
        rows.append((name, ext, BUILTIN_OBJECTS[name][1], default_params(name)))
    if args.json:
        print(json.dumps([{"name": n, "extent_mm": e, "description": d, "params_m": p} for n, e, d, p in rows], indent=2))
        return 0
    w = max(len(r[0]) for r in rows)
    for n, e, d, p in rows:
        params = ", ".join(f"{k}={v:g}" for k, v in p.items())
        print(f"{n:<{w}}  {e:>12} mm  {d}\n{'':<{w}}  parameters (m): {params}")
    return 0


def _object_from(args: argparse.Namespace):
    from graspmoduli.objects import load_mesh, resolve_object

    if getattr(args, "mesh", None):
        return load_mesh(args.mesh, scale=args.scale)
    return resolve_object(args.object, scale=args.scale)


def _cmd_reconstruct(args: argparse.Namespace) -> int:
    from graspmoduli.figures import save_reconstruction_figure
    from graspmoduli.surfaces.reconstruction import reconstruct

    obj = _object_from(args)
    out = _out_dir(args.out)
    t0 = time.perf_counter()
    sensor = None
    if args.hand != "none":
        from graspmoduli.hands.touch import SDHTouch

        sensor = SDHTouch(hand=_hand(args.hand))
    observation = None
    if args.strategy != "random":  # touches chosen by a strategy on the GP's candidates (graspmoduli.exploration)
        from graspmoduli.exploration import make_strategy
        from graspmoduli.exploration.evaluate import explore_object

        explorer = explore_object(obj, make_strategy(args.strategy, seed=args.seed), touches=args.touches,
                                  seed=args.seed, n_visual=args.n_visual, kernel=args.kernel,
                                  sensor="sdh" if args.hand != "none" else "probe")
        observation = explorer.observation_with_touches()
    rec = reconstruct(obj, kernel=args.kernel, touches=args.touches, n_visual=args.n_visual,
                      resolution=args.resolution, seed=args.seed, fit_hyperparameters=args.fit_hyperparameters,
                      sensor=sensor, observation=observation)
    mesh_path = out / "surface.ply"
    rec.level_set.mesh.export(mesh_path)
    rec.level_set.mesh.export(out / "surface.glb")
    vis, hap = rec.observation.visual.numpy(), rec.observation.haptic.numpy()
    fig = save_reconstruction_figure(out / "reconstruction.png", visual=vis, haptic=hap, surface=rec.level_set.mesh,
                                     truth=obj.mesh, title=f"{obj.name}: {args.kernel}, {rec.observation.n_haptic} touches, "
                                     f"Chamfer {rec.metrics.chamfer * 1000:.2f} mm")
    m = rec.metrics
    metrics = {
        "object": obj.name,
        "source": obj.source,
        "kernel": args.kernel,
        "touches": args.touches,
        "strategy": args.strategy,
        "hand": args.hand,
        "seed": args.seed,
        "n_visual": rec.observation.n_visual,
        "n_haptic": rec.observation.n_haptic,
        "chamfer": m.chamfer,
        "chamfer_mm": m.chamfer * 1000,
        "accuracy_mm": m.accuracy * 1000,
        "completeness_mm": m.completeness * 1000,
        "fscore": m.fscore[0.005],
        "fscore_2mm": m.fscore[0.002],
        "fscore_threshold_m": 0.005,
        "resolution": rec.level_set.values.shape[0],
        "n_vertices": len(rec.level_set.mesh.vertices),
        "watertight": bool(rec.level_set.mesh.is_watertight),
        "lengthscale": float(rec.surface.kernel.lengthscale.detach()) if hasattr(rec.surface.kernel, "lengthscale") and
        rec.surface.kernel.lengthscale is not None else None,
        "units": {"chamfer": "m", "chamfer_mm": "mm", "fscore": "F-score at 5 mm (0..1)"},
        "timings_s": {**rec.timings, "total_s": time.perf_counter() - t0},
        "files": {"surface": mesh_path.name, "surface_glb": "surface.glb", "figure": fig.name},
    }
    _write_json(out / "metrics.json", metrics)
    print(f"{obj.name}: Chamfer {m.chamfer * 1000:.2f} mm, F@5mm {m.fscore[0.005]:.3f} "
          f"({rec.observation.n_visual} visual + {rec.observation.n_haptic} haptic points) -> {out}")
    return 0


def _parse_floats(text: str, n: int, name: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError as exc:
        raise InvalidArgumentError(f"{name} must be {n} comma-separated numbers; received {text!r}") from exc
    if len(vals) != n:
        raise InvalidArgumentError(f"{name} must have {n} values; received {len(vals)} in {text!r}")
    return vals


def _hand(name: str):
    if name != "sdh":
        raise InvalidArgumentError(f"unknown hand {name!r}; available: sdh")
    from graspmoduli.hands import load_sdh

    return load_sdh()


def _cmd_hand(args: argparse.Namespace) -> int:
    import numpy as np
    import torch
    import trimesh

    from graspmoduli.figures import save_hand_figure

    hand = _hand(args.hand)
    q = torch.tensor([_parse_floats(args.q, hand.n_act, "--q")], dtype=torch.float64)
    q = hand.check_q(q, limits="raise")
    out = _out_dir(args.out)
    tex = {k: v[0][0].numpy() for k, v in hand.texels(q).items()}
    tips = hand.fingertips(q)[0].numpy()
    meshes = hand.meshes(q)
    scene = trimesh.Scene()
    for i, m in enumerate(meshes):
        scene.add_geometry(m, geom_name=f"link_part_{i}")
    pts = np.vstack(list(tex.values()))
    scene.add_geometry(trimesh.PointCloud(pts, colors=np.tile([30, 80, 220, 255], (len(pts), 1))), geom_name="texels")
    scene.export(out / "hand.glb")
    fig = save_hand_figure(out / "hand.png", meshes=meshes, texels=tex, tips=tips,
                           title=f"SDH-2 at q = [{', '.join(f'{v:.2f}' for v in q[0].tolist())}] rad")
    _write_json(out / "metrics.json", {
        "hand": args.hand, "q": q[0].tolist(), "actuated_joints": list(hand.actuated),
        "fingertips_m": {f: tips[i].tolist() for i, f in enumerate(("F1", "F2", "F3"))},
        "n_texels": len(pts), "pads": {k: len(v) for k, v in tex.items()},
        "files": {"figure": fig.name, "glb": "hand.glb"},
    })
    print(f"{args.hand}: fingertips at z = {', '.join(f'{t[2]:.4f}' for t in tips)} m -> {out}")
    return 0


def _run_job(label: str, job, **kwargs):
    """Run ``job(progress=..., **kwargs)`` with a progress bar; its warnings become one line each."""
    update, close = _progress(label)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = job(progress=update, **kwargs)
        finally:
            close()
    for w in caught:
        print(f"graspmoduli: warning: {w.message}", file=sys.stderr)
    return result


def _export_hand_scene(path: Path, hand, x, surface_mesh) -> None:
    import trimesh

    from graspmoduli.hands.hand import palm_pose_to_matrix

    scene = trimesh.Scene()
    scene.add_geometry(surface_mesh, geom_name="surface")
    for i, m in enumerate(hand.meshes(x[:1, 9:], palm_pose_to_matrix(x[:1, :9]))):
        scene.add_geometry(m, geom_name=f"hand_part_{i}")
    scene.export(path)


def _cmd_plan(args: argparse.Namespace) -> int:
    from graspmoduli.planning.jobs import plan_job
    from graspmoduli.surfaces.level_sets import extract_level_set

    hand = _hand(args.hand)
    obj = _object_from(args)
    out = _out_dir(args.out)
    r = _run_job("plan", plan_job, obj=obj, touches=args.touches, seed=args.seed, chains=args.chains,
                 iters=args.iters)
    _write_json(out / "grasp.json", r["grasp"])
    surf = extract_level_set(r["surface"], resolution=49).mesh
    _export_hand_scene(out / "grasp.glb", hand, r["x"], surf)
    metrics = {k: r[k] for k in ("quality", "residual_m", "penetration_m", "success", "true_mesh", "time_s", "planner")}
    metrics.update({"object": obj.name, "hand": hand.name, "seed": args.seed,
                    "success_rule": "Q > 0, residual < 2 mm and penetration < 2 mm",
                    "files": {"grasp": "grasp.json", "glb": "grasp.glb"}})
    _write_json(out / "metrics.json", metrics)
    verdict = "success" if r["success"] else "FAILED"
    print(f"{obj.name}: planned grasp {verdict}: Q {r['quality']:.3f}, residual {r['residual_m'] * 1000:.2f} mm, "
          f"penetration {r['penetration_m'] * 1000:.2f} mm (true mesh: Q {r['true_mesh']['quality']:.3f}) "
          f"in {r['time_s']:.1f} s -> {out}")
    return 0


def _cmd_transfer(args: argparse.Namespace) -> int:
    from graspmoduli.figures import save_transfer_figure
    from graspmoduli.hands.hand import palm_pose_to_matrix
    from graspmoduli.objects import resolve_object
    from graspmoduli.planning.jobs import load_grasp, trace_records, transfer_job
    from graspmoduli.surfaces.level_sets import extract_level_set

    hand = _hand(args.hand)
    src = resolve_object(args.source, scale=args.scale)
    tgt = resolve_object(args.target, scale=args.scale)
    x0 = load_grasp(args.grasp, hand) if args.grasp else None
    out = _out_dir(args.out)
    r = _run_job("transfer", transfer_job, source=src, target=tgt, steps=args.steps, grasp=x0,
                 method=args.method, iters=args.iters, final_iters=args.final_iters,
                 track=False if args.no_track else None, warm_start=not args.no_warm_start, seed=args.seed,
                 touches=args.touches, candidates=args.candidates)
    recs = trace_records(r.trace)
    _write_json(out / "trace.json", {"steps": recs, "units": {"residual": "m", "penetration": "m", "q": "rad"}})
    _write_json(out / "grasp.json", r.grasp)
    picks = sorted({0, len(r.trace) // 2, len(r.trace) - 1})
    snaps = []
    for i in picks:
        st = r.trace[i]
        surf = extract_level_set(r.path.at(st.t), resolution=41).mesh
        snaps.append((st.t, surf, hand.meshes(st.x[:1, 9:], palm_pose_to_matrix(st.x[:1, :9]))))
    _export_hand_scene(out / "final.glb", hand, r.trace[-1].x, extract_level_set(r.path.at(1.0), resolution=49).mesh)
    fig = save_transfer_figure(out / "transfer.png", ts=[s["t"] for s in recs], quality=[s["quality"] for s in recs],
                               residual_mm=[s["max_contact_residual_m"] * 1000 for s in recs],
                               penetration_mm=[s["max_penetration_m"] * 1000 for s in recs], snapshots=snaps,
                               title=f"{src.name} -> {tgt.name}: SDH grasp transfer ({args.method})")
    m = dict(r.metrics)
    m["files"] = {"trace": "trace.json", "grasp": "grasp.json", "figure": fig.name, "glb": "final.glb"}
    _write_json(out / "metrics.json", m)
    verdict = "success" if m["success"] else "FAILED"
    print(f"{src.name} -> {tgt.name}: transfer {verdict}: Q {m['final_quality']:.3f}, residual "
          f"{m['final_residual_m'] * 1000:.2f} mm, penetration {m['final_penetration_m'] * 1000:.2f} mm "
          f"(true mesh: Q {m['true_mesh']['quality']:.3f}, residual {m['true_mesh']['residual_m'] * 1000:.1f} mm), "
          f"transfer {m['transfer_time_s']:.1f} s -> {out}")
    return 0


def _cmd_deform(args: argparse.Namespace) -> int:
    from graspmoduli.figures import save_deformation_figure
    from graspmoduli.objects import resolve_object
    from graspmoduli.surfaces.reconstruction import deform

    ts = _parse_ts(args.t)
    src = resolve_object(args.source, scale=args.scale)
    tgt = resolve_object(args.target, scale=args.scale)
    kernels = ["matern32", "thin_plate"] if args.kernel == "both" else [args.kernel]
    out = _out_dir(args.out)
    t0 = time.perf_counter()
    d = _run_job("deform", deform, source=src, target=tgt, ts=ts, kernels=kernels, touches=args.touches,
                 n_visual=args.n_visual, resolution=args.resolution, seed=args.seed)
    files = {}
    for k, sets in d.level_sets.items():
        for t, ls in zip(ts, sets):
            name = f"{k}_t{t:.2f}.ply"
            ls.mesh.export(out / name)
            files[f"{k}@{t:g}"] = name
    obs = [(o.visual.numpy(), o.haptic.numpy()) for o in d.observations]
    fig = save_deformation_figure(out / "deformation.png", observations=obs,
                                  rows={k: [ls.mesh for ls in v] for k, v in d.level_sets.items()}, ts=ts,
                                  row_labels={"matern32": "Matérn 3/2", "thin_plate": "thin plate"},
                                  title=f"γ(t) = (1-t) m_{src.name} + t m_{tgt.name}")
    per_t = {k: [{"t": t, "n_vertices": len(ls.mesh.vertices), "area_m2": float(ls.mesh.area),
                  "volume_m3": float(ls.mesh.volume) if ls.mesh.is_watertight else None}
                 for t, ls in zip(ts, v)] for k, v in d.level_sets.items()}
    ends = {k: {which: {"chamfer": m.chamfer, "chamfer_mm": m.chamfer * 1000, "fscore": m.fscore[0.005]}
                for which, m in v.items()} for k, v in d.end_metrics.items()}
    _write_json(out / "metrics.json", {
        "source": src.name, "target": tgt.name, "t": ts, "kernels": kernels, "touches": args.touches,
        "seed": args.seed, "n_visual": [o.n_visual for o in d.observations],
        "n_haptic": [o.n_haptic for o in d.observations], "levels": per_t, "end_metrics": ends,
        "units": {"chamfer": "m", "area_m2": "m^2", "volume_m3": "m^3", "fscore": "F-score at 5 mm"},
        "files": {**files, "figure": fig.name}, "total_s": time.perf_counter() - t0,
    })
    summary = ", ".join(f"{k}: t=0 {v['source']['chamfer_mm']:.1f} mm / t=1 {v['target']['chamfer_mm']:.1f} mm"
                        for k, v in ends.items() if "source" in v and "target" in v)
    print(f"{src.name} -> {tgt.name}: {len(ts)} shapes per kernel ({summary}) -> {out}")
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    import numpy as np
    import trimesh

    from graspmoduli.figures import save_image_strip, save_validation_figure
    from graspmoduli.hands.hand import palm_pose_to_matrix
    from graspmoduli.planning.jobs import load_grasp
    from graspmoduli.sim import (
        Protocol,
        RenderUnavailableError,
        ValidationJob,
        build_scene,
        convex_parts,
        render_keyframes,
        validate_grasp,
        validate_many,
    )

    hand = _hand("sdh")
    obj = _object_from(args)
    protocol = Protocol(mass=args.mass, friction=(args.friction, args.torsional_friction, 1e-4), squeeze=args.squeeze,
                        shake=not args.no_shake, decomposition=args.decomposition)
    states = []
    for path in args.grasp:
        x = load_grasp(path, hand)
        rec = json.loads(Path(path).read_text())
        contacts = np.asarray(rec.get("contacts", []), dtype=float).reshape(-1, 3)
        if len(contacts) and np.isfinite(contacts).all():
            far = float(trimesh.proximity.closest_point(obj.mesh, contacts)[1].max())
            if far > 0.02:
                print(f"graspmoduli: warning: {path}: the grasp's contacts are up to {far * 1000:.0f} mm from "
                      f"{obj.name}; is it the object the grasp was made for?", file=sys.stderr)
        states.append((palm_pose_to_matrix(x[:, :9])[0].numpy(), x[0, 9:].numpy()))
    out = _out_dir(args.out)
    t0 = time.perf_counter()
    files: dict[str, Any] = {}
    if len(states) == 1:
        scene = build_scene(obj.mesh, mass=protocol.mass, friction=protocol.friction, kp=protocol.kp,
                            timestep=protocol.timestep, decomposition=protocol.decomposition)
        results = [validate_grasp(obj.mesh, *states[0], protocol=protocol, scene=scene, keyframes=True)]
        r = results[0]
        if r.rejected is None:
            try:
                picks = ["pre-grasp", "grasp", "squeezed", "force -z", "shake"]
                imgs = render_keyframes(scene, {k: r.keyframes[k] for k in picks if k in r.keyframes})
                files["frames"] = save_image_strip(out / "frames.png", imgs, title=f"{obj.name}: validation").name
            except RenderUnavailableError as exc:
                files["frames"] = None
                files["frames_note"] = str(exc)
                print(f"graspmoduli: warning: no frames: {exc}", file=sys.stderr)
    else:
        update, close = _progress("validate")
        try:
            results = validate_many([ValidationJob(obj.mesh, T, q, label=p) for (T, q), p in zip(states, args.grasp)],
                                    protocol=protocol, processes=args.jobs, progress=update)
        finally:
            close()
    for i, r in enumerate(results):
        name = "displacement.png" if len(results) == 1 else f"displacement_{i}.png"
        if r.traces:
            save_validation_figure(out / name, traces=r.traces, max_displacement=protocol.max_displacement,
                                   max_rotation_deg=protocol.max_rotation_deg, directions=r.directions,
                                   title=f"{obj.name}: {args.grasp[i]}")
            files.setdefault("displacement", []).append(name)
    wall = time.perf_counter() - t0
    per = [dict(r.to_json(), grasp=str(p)) for r, p in zip(results, args.grasp)]
    for rec in per:
        rec.pop("protocol")
    metrics: dict[str, Any] = {"object": obj.name, "hand": hand.name, "protocol": protocol.describe(),
                               "decomposition_parts": len(convex_parts(obj.mesh, method=protocol.decomposition)),
                               "n_grasps": len(per), "n_success": sum(r.success for r in results),
                               "n_hold_success": sum(r.hold_success for r in results),
                               "n_shake_success": sum(r.shake_success for r in results), "wall_s": wall,
                               "grasps_per_s": len(per) / wall, "files": files,
                               "units": {"displacement": "m", "rotation": "deg", "time": "s"}}
    if len(per) == 1:
        metrics.update(per[0])
    else:
        metrics["grasps"] = per
    _write_json(out / "metrics.json", metrics)
    for r, p in zip(results, args.grasp):
        if r.rejected:
            print(f"{obj.name}: {p}: REJECTED ({r.rejected})")
            continue
        worst = max(r.directions, key=lambda d: d["displacement_m"])
        verdict = "PASS" if r.success else "FAIL"
        shake = "" if r.shake is None else f", shake {'pass' if r.shake_success else 'fail'}"
        print(f"{obj.name}: {p}: {verdict} ({sum(d['passed'] for d in r.directions)}/6 directions, worst "
              f"{worst['displacement_m'] * 1000:.1f} mm / {max(d['rotation_deg'] for d in r.directions):.1f} deg "
              f"from the placed pose; holds once closed: {'yes' if r.hold_success else 'no'}{shake})")
    print(f"{metrics['n_success']}/{len(per)} pass the disturbance test ({metrics['n_hold_success']} hold once closed, "
          f"{metrics['n_shake_success']} pass the shake) in {wall:.1f} s -> {out}")
    return 0


def _cmd_explore(args: argparse.Namespace) -> int:
    from graspmoduli.exploration import ObjectSet, load_object_set, make_strategy
    from graspmoduli.exploration.evaluate import evaluate_strategies
    from graspmoduli.figures import save_exploration_figure
    from graspmoduli.objects import MESH_SUFFIXES

    if args.episodes < 1 or args.touches < 1:
        raise InvalidArgumentError(f"--episodes and --touches must be >= 1; received {args.episodes} and {args.touches}")
    if all(Path(o).suffix.lower() in MESH_SUFFIXES for o in args.objects):
        objects = ObjectSet.from_meshes(args.objects)
    elif len(args.objects) == 1:
        objects = load_object_set(args.objects[0])
    else:
        raise InvalidArgumentError(f"--objects takes one object set (name or TOML) or mesh files; received {args.objects}")
    strategies = {}
    for spec in args.strategy:
        st = make_strategy(spec, seed=args.seed)
        strategies[st.name] = st
    out = _out_dir(args.out)
    r = _run_job("explore", lambda progress: evaluate_strategies(
        strategies, objects, touches=args.touches, episodes=args.episodes, seed=args.seed,
        n_directions=args.n_directions, sensor=args.sensor, progress=progress))
    fig = save_exploration_figure(out / "exploration.png", r.summary,
                                  title=f"touch strategies on '{objects.name}' ({args.episodes} episodes, mean and 95 % CI)")
    at = min(5, args.touches)
    _write_json(out / "metrics.json", {
        "object_set": objects.name, "object_set_source": objects.source, "strategies": list(strategies),
        "touches": args.touches, "episodes": args.episodes, "seed": args.seed, "sensor": args.sensor,
        "n_directions": args.n_directions, "objects": r.objects, "episode_seeds": r.seeds,
        "per_strategy": r.summary, "chamfer_mm": {k: v.tolist() for k, v in r.chamfer_mm.items()},
        "env_steps_per_s": r.env_steps_per_s, "wall_s": r.wall_s,
        "units": {"chamfer": "mm, mean L2 both directions", "ratio": "% of the Chamfer before the first touch"},
        "files": {"figure": fig.name}})
    for name, s in r.summary.items():
        print(f"{name}: Chamfer {s['mean_mm'][0]:.2f} mm -> {s[f'after_{at}_mm']:.2f} mm after {at} touches "
              f"(95% CI {s[f'after_{at}_ci95_mm'][0]:.2f}-{s[f'after_{at}_ci95_mm'][1]:.2f}; "
              f"{s[f'ratio_after_{at}']:.0f}% of no touch)")
    print(f"{args.episodes} episodes on '{objects.name}', env {r.env_steps_per_s:.0f} steps/s, {r.wall_s:.0f} s -> {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for documentation and tests)."""
    p = _ArgumentParser(prog="graspmoduli", description="Learning-augmented grasp transfer: GP shapes from "
                        "vision and touch, deformed through the Grasp Moduli Space.")
    p.add_argument("--version", action="version", version=f"graspmoduli {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_ArgumentParser)

    s = sub.add_parser("objects", help="list the built-in objects")
    s.add_argument("--json", action="store_true", help="print as JSON")
    s.set_defaults(func=_cmd_objects)

    s = sub.add_parser("reconstruct", help="GP implicit surface of one object from a depth view and touches")
    g = s.add_mutually_exclusive_group(required=True)
    g.add_argument("--object", help="built-in object name (see `graspmoduli objects`) or a mesh path")
    g.add_argument("--mesh", help="mesh file (OBJ, STL, PLY, GLB)")
    s.add_argument("--scale", type=float, default=1.0, help="scale applied to a mesh file (0.001 for mm)")
    s.add_argument("--kernel", choices=["thin_plate", "matern32"], default="thin_plate")
    s.add_argument("--touches", type=int, default=5, help="number of haptic touches (default 5)")
    s.add_argument("--strategy", default="random",
                   help="touch selection: random (random approach rays), max_variance, oracle or a policy .zip")
    s.add_argument("--hand", default="none", help="touch with a hand ('sdh': close the fingers) or 'none' (probe)")
    s.add_argument("--n-visual", type=int, default=200, help="depth points after subsampling (default 200)")
    s.add_argument("--resolution", type=int, default=64, help="marching-cubes grid per axis (default 64, rounded to 4k+1 = 65 for the narrow band)")
    s.add_argument("--fit-hyperparameters", action="store_true", help="fit the Matérn length-scale first")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True, help="output folder")
    s.set_defaults(func=_cmd_reconstruct)

    s = sub.add_parser("plan", help="plan an SDH grasp from scratch (simulated annealing; the baseline)")
    g = s.add_mutually_exclusive_group(required=True)
    g.add_argument("--object", help="built-in object name or a mesh path")
    g.add_argument("--mesh", help="mesh file (OBJ, STL, PLY, GLB)")
    s.add_argument("--scale", type=float, default=1.0, help="scale applied to a mesh file (0.001 for mm)")
    s.add_argument("--hand", default="sdh")
    s.add_argument("--touches", type=int, default=5)
    s.add_argument("--chains", type=int, default=16, help="annealing chains (default 16)")
    s.add_argument("--iters", type=int, default=100, help="annealing iterations (default 100)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True)
    s.set_defaults(func=_cmd_plan)

    s = sub.add_parser("transfer", help="carry an SDH grasp from one shape to another along γ(t)")
    s.add_argument("--source", required=True, help="built-in name or mesh path")
    s.add_argument("--target", required=True, help="built-in name or mesh path")
    s.add_argument("--hand", default="sdh")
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
    s.add_argument("--touches", type=int, default=5)
    s.add_argument("--scale", type=float, default=1.0, help="scale applied to mesh files")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True)
    s.set_defaults(func=_cmd_transfer)

    s = sub.add_parser("hand", help="pose a hand and write its figure (PNG), GLB and fingertip positions")
    s.add_argument("--hand", default="sdh", help="hand model (sdh)")
    s.add_argument("--q", default="1.0472,0.3,0.3,0.3,0.3,0.3,0.3",
                   help="joint angles in rad, SDHLibrary axis order (default: spherical preshape, fingers half closed)")
    s.add_argument("--out", required=True)
    s.set_defaults(func=_cmd_hand)

    s = sub.add_parser("deform", help="deform one GP shape into another: γ(t) = (1-t) m1 + t m2 (Fig. 2)")
    s.add_argument("--source", required=True, help="built-in name or mesh path")
    s.add_argument("--target", required=True, help="built-in name or mesh path")
    s.add_argument("--t", default="0,0.06,0.12,0.5,1", help="comma-separated t values (default the seed's)")
    s.add_argument("--kernel", choices=["both", "thin_plate", "matern32"], default="both")
    s.add_argument("--touches", type=int, default=5)
    s.add_argument("--n-visual", type=int, default=200)
    s.add_argument("--resolution", type=int, default=64)
    s.add_argument("--scale", type=float, default=1.0, help="scale applied to mesh files")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True)
    s.set_defaults(func=_cmd_deform)

    s = sub.add_parser("validate", help="check grasps in MuJoCo: approach, squeeze, disturb along +-x/y/z, shake")
    s.add_argument("--grasp", required=True, nargs="+", help="grasp.json file(s) written by plan or transfer")
    g = s.add_mutually_exclusive_group(required=True)
    g.add_argument("--object", help="built-in object name or a mesh path (the object the grasp was made for)")
    g.add_argument("--mesh", help="mesh file (OBJ, STL, PLY, GLB)")
    s.add_argument("--scale", type=float, default=1.0, help="scale applied to a mesh file (0.001 for mm)")
    s.add_argument("--mass", type=float, default=0.1, help="object mass in kg (default 0.1); the force is its weight")
    s.add_argument("--friction", type=float, default=0.6, help="sliding friction (default 0.6)")
    s.add_argument("--torsional-friction", type=float, default=0.02, help="torsional friction (default 0.02)")
    s.add_argument("--squeeze", type=float, default=0.2,
                   help="joint targets past the grasp on the 6 flexion joints, rad (default 0.2: ~1 N·m per joint)")
    s.add_argument("--decomposition", choices=["auto", "coacd", "hull"], default="auto",
                   help="object collision shape: auto (convex as is, else CoACD parts), coacd, hull")
    s.add_argument("--no-shake", action="store_true", help="skip the harder shake tier")
    s.add_argument("--jobs", type=int, default=2, help="processes for several grasps (default 2)")
    s.add_argument("--out", required=True)
    s.set_defaults(func=_cmd_validate)

    s = sub.add_parser("explore", help="compare touch strategies: Chamfer after each touch, same objects and seeds")
    s.add_argument("--strategy", nargs="+", default=["random", "max_variance"],
                   help="random, max_variance, oracle (privileged reference), touch_ppo (the shipped policy) and/or "
                   "policy .zip files (default: random max_variance)")
    s.add_argument("--objects", nargs="+", default=["heldout"],
                   help="an object set (train, heldout, or a TOML file) or mesh files (default heldout)")
    s.add_argument("--touches", type=int, default=10)
    s.add_argument("--episodes", type=int, default=20)
    s.add_argument("--n-directions", type=int, default=48, help="candidate touches (must match a policy's)")
    s.add_argument("--sensor", choices=["probe", "sdh"], default="probe")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True)
    s.set_defaults(func=_cmd_explore)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 success, 2 bad input, 1 unexpected failure)."""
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
