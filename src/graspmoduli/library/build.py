"""Build a grasp library from an object set, on Ray (a local cluster by default) or serially.

The build, in four stages (every result written atomically under ``OUT/build/`` as it arrives, so a killed
build resumes where it stopped):

1. **shapes**: draw ``shapes`` objects from the set (shape i from seed ``[seed, i]``), see each once and touch
   it, fit its GP and embed its mean (:mod:`graspmoduli.library.embedding`).
2. **plans**: k-medoids (FasterPAM) on the yaw-aligned shape distances picks ``candidates`` candidate
   prototypes; each gets the planner's force-closed chains, thinned to ``grasps`` diverse ones (approach
   axes ≥ 30° apart or palms ≥ 3 cm apart), each checked in MuJoCo on the candidate's true mesh; only grasps
   that hold are kept.
3. **transfers**: every shape gets the grasps of its ``neighbours`` nearest candidates (by the embedding) and of
   its nearest by bounding box, carried as one batch per candidate (:func:`~graspmoduli.library.matching.carry`);
   the best on the estimate is checked in MuJoCo on the shape's true mesh.
4. **selection**: greedy cover — add the candidate that most raises the share of shapes for which the
   ``tries`` nearest chosen prototypes give a grasp that holds in MuJoCo — against random prototypes and against
   the same prototypes ranked by bounding box; the first ``prototypes`` of the greedy order form the library.

Every stage's function depends on its arguments alone (seeded; the planner, transfer and GP run with one
thread), so the serial build and the Ray build write the same library.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from graspmoduli._defaults import CARRY_TEXELS
from graspmoduli.errors import InvalidArgumentError
from graspmoduli.library.embedding import Embedding, distances, embed
from graspmoduli.library.store import GraspLibrary, LibraryError, Prototype, write_text_atomic
from graspmoduli.sensing.observation import Observation

__all__ = ["BuildSettings", "build_library", "coverage_curve"]


@dataclass(frozen=True)
class BuildSettings:
    """What a build does (recorded in ``library.json``; a resumed build must have the same)."""

    shapes: int = 200
    candidates: int = 24
    neighbours: int = 3
    grasps: int = 4
    prototypes: int = 12
    tries: int = 2
    touches: int = 5
    chains: int = 16
    iters: int = 100
    refine: int = 150
    steps: int = 5
    transfer_iters: int = 20
    final_iters: int = 40
    seed: int = 0
    #: the pad texels a carry settles each prototype grasp with: ``"own"`` (those its grasp type makes contact
    #: with, as planned) or ``"nearest"`` (the texels nearest the aligned prototype's surface)
    carry_texels: str = "own"

    def check(self) -> None:
        if self.carry_texels not in CARRY_TEXELS:
            raise InvalidArgumentError(f"library build setting carry_texels must be one of {', '.join(CARRY_TEXELS)}; "
                                       f"received {self.carry_texels!r}")
        for k, v in asdict(self).items():
            if k == "carry_texels":
                continue
            if int(v) != v or v < (0 if k in ("seed", "touches", "iters") else 1):
                raise InvalidArgumentError(f"library build setting {k} must be a positive integer; received {v!r}")
        if self.candidates > self.shapes:
            raise InvalidArgumentError(f"candidates ({self.candidates}) cannot exceed shapes ({self.shapes})")


def _seed(settings: BuildSettings, i: int) -> int:
    return int(np.random.SeedSequence([settings.seed, i]).generate_state(1)[0])


# ---------------------------------------------------------------------------------------------- stage functions
def sense_shape(set_spec: str, i: int, settings: BuildSettings) -> dict[str, Any]:
    """Stage 1 for shape ``i``: draw it, see and touch it, embed its GP mean."""
    from graspmoduli.exploration.object_sets import load_object_set

    objects = load_object_set(set_spec)
    obj = objects.sample(np.random.default_rng(_seed(settings, i)))
    return _shape_record(i, obj, settings.touches, _seed(settings, i) % 2**31, 0.0)


def _shape_record(i: int, obj, touches: int, seed: int, table_height: float | None) -> dict[str, Any]:
    """See ``obj`` once, touch it ``touches`` times (probe), fit its GP and embed it at every yaw."""
    from graspmoduli.sensing.observation import observe
    from graspmoduli.surfaces.gp import GPImplicitSurface

    o = observe(obj.mesh, n_visual=200, touches=touches, seed=seed)
    e = embed(GPImplicitSurface(o), o.points.numpy(), table_height)
    return {"index": i, "name": obj.name, "params": obj.params, "vertices": np.asarray(obj.mesh.vertices),
            "faces": np.asarray(obj.mesh.faces), "visual": o.visual.numpy(), "haptic": o.haptic.numpy(),
            "haptic_normals": o.haptic_normals.numpy(), "T_world_camera": np.asarray(o.T_world_camera),
            "origin": e.origin, "bits": e.bits, "extent": e.extent}


def _object(shape: dict[str, Any]):
    import trimesh

    from graspmoduli.objects.model import ObjectModel

    return ObjectModel(name=shape["name"], mesh=trimesh.Trimesh(shape["vertices"], shape["faces"], process=False),
                       params=shape["params"], source="grasp library build")


def _observation(shape: dict[str, Any]) -> Observation:
    return Observation.from_arrays(shape["visual"], shape["haptic"], shape["haptic_normals"], shape["T_world_camera"])


def _embedding(shape: dict[str, Any]) -> Embedding:
    return Embedding(np.asarray(shape["origin"]), np.asarray(shape["bits"]), np.asarray(shape["extent"]))


def _physics_summary(r) -> dict[str, Any]:
    return {"success": bool(r.success), "rejected": r.rejected,
            "directions_passed": sum(d["passed"] for d in r.directions),
            "worst_displacement_m": max((d["displacement_m"] for d in r.directions), default=None)}


def library_grasp_types(hand) -> list[str]:
    """The grasp types a library holds: those that touch with every finger of the hand (a prototype's grasps
    are carried as one batch, which needs one set of contact fingers)."""
    return [name for name, t in hand.grasp_types.items() if sorted(t.contact_texels) == sorted(hand.fingers)]


def _approach(T: np.ndarray) -> str:
    return "top" if T[2, 2] < -math.cos(math.radians(45)) else "side"


def _diverse(T: np.ndarray, k: int) -> list[int]:
    """Indices (best first) of up to ``k`` palms whose approach axes are ≥ 30° apart or positions ≥ 3 cm apart."""
    kept: list[int] = []
    for i in range(len(T)):
        if all(np.degrees(np.arccos(np.clip(T[i, :3, 2] @ T[j, :3, 2], -1, 1))) >= 30
               or np.linalg.norm(T[i, :3, 3] - T[j, :3, 3]) >= 0.03 for j in kept):
            kept.append(i)
        if len(kept) == k:
            break
    return kept


def plan_prototype(shape: dict[str, Any], settings: BuildSettings) -> dict[str, Any]:
    """Stage 2 for a candidate: its planner's force-closed chains, thinned to diverse ones, checked in MuJoCo."""
    from graspmoduli.hands.grasp import HandGrasp
    from graspmoduli.hands.registry import load_hand
    from graspmoduli.planning.criteria import succeeded
    from graspmoduli.planning.planner import plan_grasp
    from graspmoduli.sim import validate_grasp
    from graspmoduli.surfaces.gp import GPImplicitSurface

    t0 = time.perf_counter()
    hand = load_hand(None)
    gp = GPImplicitSurface(_observation(shape))
    _, obj, info = plan_grasp(gp, gp.frame.bounds_world(), chains=settings.chains, iters=settings.iters,
                              refine=settings.refine, seed=_seed(settings, shape["index"]) % 2**31, hand=hand,
                              table_height=0.0, grasp_types=library_grasp_types(hand))
    cands = info["candidates"]
    with torch.no_grad():
        terms = obj.with_texels(info["candidate_texels"]).terms(cands) if len(cands) else obj.terms(cands)
    q = obj.quality(terms)
    ok = succeeded(q, terms.contact_residual.numpy(), terms.penetration.numpy())
    rows = np.flatnonzero(ok)
    T, _ = hand.split_state(cands)
    pick = rows[_diverse(T[rows].numpy(), settings.grasps)] if len(rows) else rows
    mesh = _object(shape).mesh
    grasps = []
    for r in pick:
        g = HandGrasp.from_state(hand, cands[r : r + 1], terms.contacts[r : r + 1], terms.normals[r : r + 1], [q[r]],
                                 object=shape["name"], made_by="plan")
        sim = validate_grasp(mesh, g.T_world_palm[0].numpy(), g.q[0].numpy())
        g.extra["grasp_type"] = info["candidate_types"][r]
        grasps.append({"grasp": g.to_json(), "approach": _approach(g.T_world_palm[0].numpy()),
                       "grasp_type": info["candidate_types"][r],
                       "estimate_quality": float(q[r]), "physics": _physics_summary(sim)})
    return {"index": shape["index"], "chains_force_closed": len(rows), "grasps": grasps,
            "seconds": time.perf_counter() - t0}


def _holding(plan: dict[str, Any]):
    from graspmoduli.hands.grasp import HandGrasp

    gs = [HandGrasp.from_json(g["grasp"]) for g in plan["grasps"] if g["physics"]["success"]]
    if not gs:
        return None
    return HandGrasp.concat(gs, made_by="library")


def _as_prototype(shape: dict[str, Any], plan: dict[str, Any]) -> Prototype | None:
    grasps = _holding(plan)
    if grasps is None:
        return None
    info = [{k: g[k] for k in ("approach", "grasp_type", "estimate_quality", "physics") if k in g}
            for g in plan["grasps"] if g["physics"]["success"]]
    return Prototype(f"{shape['index']}:{shape['name']}", _object(shape), _observation(shape), _embedding(shape),
                     grasps, info)


def transfer_pair(proto_shape: dict[str, Any], plan: dict[str, Any], shape: dict[str, Any], yaw_row: int,
                  settings: BuildSettings) -> dict[str, Any]:
    """Stage 3 for one (candidate, shape) pair: carry the candidate's holding grasps, check the best in MuJoCo."""
    from graspmoduli.hands.registry import load_hand
    from graspmoduli.library.matching import carry
    from graspmoduli.planning.criteria import best_candidate, true_mesh_score
    from graspmoduli.sim import validate_grasp

    t0 = time.perf_counter()
    hand = load_hand(None)
    proto = _as_prototype(proto_shape, plan)
    rec: dict[str, Any] = {"prototype": proto_shape["index"], "shape": shape["index"], "yaw_row": yaw_row}
    c = carry(hand, proto, _embedding(shape), yaw_row, _observation(shape), table_height=0.0, steps=settings.steps,
              iters=settings.transfer_iters, final_iters=settings.final_iters,
              own_texels=settings.carry_texels == "own")
    if not c.trace:
        return {**rec, "estimate_success": False, "physics_success": False, "quality": 0.0, "grasp": None,
                "true_residual_m": None, "seconds": time.perf_counter() - t0}
    end = c.trace[-1]
    best, ok = best_candidate(end.quality, end.residual, end.penetration)
    T, q = hand.split_state(end.x[best : best + 1])
    mesh = _object(shape).mesh
    true = true_mesh_score(hand, mesh, T, q, end.terms.contacts[best].numpy())
    sim = validate_grasp(mesh, T[0].numpy(), q[0].numpy())
    return {**rec, "estimate_success": bool(ok[best]), "physics_success": bool(sim.success),
            "quality": float(end.quality[best]), "grasp": int(best), "true_residual_m": float(true.residual_m),
            "true_quality": float(true.quality), "seconds": time.perf_counter() - t0}


_TEXELS_WORDS = {"own": "the pad texels of its grasp type", "nearest": "the pad texels nearest the prototype's surface"}


# ---------------------------------------------------------------------------------------------- coverage
def _covered(pairs: dict[tuple[int, int], dict], order: np.ndarray, protos: list[int], shapes: list[int],
             key: str, tries: int, self_ok: set[int]) -> np.ndarray:
    """Per shape, what ``graspmoduli grasp`` would get with prototypes ``protos`` (``order[s]``: candidates nearest
    first): the first of the ``tries`` nearest whose carried grasp is force closed on the estimate is the one
    chosen, and the shape is covered if that grasp succeeds by ``key`` (``"physics_success"``; with
    ``"estimate_success"``: if there is one). A prototype's own shape is covered (its grasps held on it); a pair
    the build never carried counts as a failure."""
    chosen = set(protos)
    out = np.zeros(len(shapes), dtype=bool)
    for n, s in enumerate(shapes):
        if s in chosen and s in self_ok:
            out[n] = True
            continue
        near = [p for p in order[n] if p in chosen and p != s][:tries]
        first = next((pairs[(p, s)] for p in near if pairs.get((p, s), {}).get("estimate_success")), None)
        out[n] = first is not None and bool(first[key])
    return out


def coverage_curve(pairs, order_gp, order_box, candidates: list[int], shapes: list[int], tries: int,
                   self_ok: set[int], seed: int = 0, random_draws: int = 20) -> dict[str, Any]:
    """Coverage (share of ``shapes`` held in MuJoCo) against the number of prototypes k: greedy cover (the
    library's order), ``random_draws`` random prototype sets per k, and the greedy prototypes ranked by bounding
    box instead of the embedding; also the estimate's coverage of the greedy order."""
    def cov(protos, order, key="physics_success"):
        return float(_covered(pairs, order, protos, shapes, key, tries, self_ok).mean()) if protos else 0.0

    greedy: list[int] = []
    rest = list(candidates)
    curve = []
    while rest:
        gains = [cov(greedy + [c], order_gp) for c in rest]
        b = int(np.argmax(gains))  # first best: deterministic
        greedy.append(rest.pop(b))
        curve.append(gains[b])
    rng = np.random.default_rng(seed)
    rand = []
    for k in range(1, len(candidates) + 1):
        rand.append(float(np.mean([cov(list(rng.choice(candidates, k, replace=False)), order_gp)
                                   for _ in range(random_draws)])))
    box = [cov(greedy[:k], order_box) for k in range(1, len(greedy) + 1)]
    est = [cov(greedy[:k], order_gp, "estimate_success") for k in range(1, len(greedy) + 1)]
    return {"k": list(range(1, len(greedy) + 1)), "greedy_order": greedy, "greedy": curve, "random": rand,
            "bounding_box": box, "greedy_estimate": est, "shapes": len(shapes), "tries": tries,
            "random_draws": random_draws}


# ---------------------------------------------------------------------------------------------- the build
class _Store:
    """``OUT/build``: one file per finished task, written to a temporary name and renamed."""

    def __init__(self, root: Path, settings: BuildSettings, set_spec: str) -> None:
        self.root = root
        for d in ("shapes", "plans", "transfers"):
            (root / d).mkdir(parents=True, exist_ok=True)
        want = {"settings": asdict(settings), "set": set_spec}
        f = root / "settings.json"
        if f.exists():
            have = json.loads(f.read_text())
            if isinstance(have.get("settings"), dict):  # a build begun before the choice was recorded
                have["settings"].setdefault("carry_texels", "nearest")
            if have != want:
                raise LibraryError(f"{str(root)!r} holds a build with other settings ({have}); use another --out or "
                                   "delete it")
        else:
            write_text_atomic(f, json.dumps(want, indent=1, sort_keys=True))

    def shape_file(self, i: int) -> Path:
        return self.root / "shapes" / f"{i:04d}.npz"

    def plan_file(self, i: int) -> Path:
        return self.root / "plans" / f"{i:04d}.json"

    def pair_file(self, p: int, s: int) -> Path:
        return self.root / "transfers" / f"{p:04d}-{s:04d}.json"

    def put_shape(self, rec: dict[str, Any]) -> None:
        arrays = {k: np.asarray(v) for k, v in rec.items() if k not in ("name", "params")}
        arrays["meta"] = np.array(json.dumps({"name": rec["name"], "params": rec["params"]}))
        tmp = self.shape_file(rec["index"]).with_suffix(".tmp.npz")
        np.savez_compressed(tmp, **arrays)
        tmp.replace(self.shape_file(rec["index"]))

    def shape(self, i: int) -> dict[str, Any]:
        z = np.load(self.shape_file(i))
        rec = {k: z[k] for k in z.files if k != "meta"}
        rec.update(json.loads(str(z["meta"])))
        rec["index"] = int(rec["index"])
        return rec

    def put_json(self, path: Path, rec: dict[str, Any]) -> None:
        write_text_atomic(path, json.dumps(rec, indent=1, sort_keys=True))

    @staticmethod
    def get_json(path: Path) -> dict[str, Any]:
        return json.loads(path.read_text())


class _Runner:
    """Runs a stage's tasks serially or on Ray, handing each result to ``done`` as it arrives."""

    def __init__(self, address: str | None, workers: int | None, serial: bool) -> None:
        self.serial = serial
        self.ray = None
        self.started = False  # shut down only a cluster connection this build made
        if not serial:
            import os

            import ray

            os.environ.setdefault("RAY_ACCEL_ENV_VAR_OVERRIDE_ON_ZERO", "0")
            if not ray.is_initialized():
                if address:
                    ray.init(address=address, log_to_driver=False)
                else:
                    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
                self.started = True
            self.ray = ray

    def run(self, fn: Callable, argss: list[tuple], done: Callable[[Any], None], what: str, progress: bool) -> None:
        from tqdm import tqdm

        if not argss:
            return
        bar = tqdm(total=len(argss), desc=what, unit="task", file=sys.stderr, disable=not progress)
        if self.serial:
            for a in argss:
                done(fn(*a))
                bar.update()
        else:
            ray = self.ray
            remote = ray.remote(num_cpus=1, max_retries=0)(fn)
            refs = {}
            shared: dict[int, Any] = {}
            for a in argss:
                ra = []
                for v in a:  # put each large record once
                    if isinstance(v, dict):
                        key = id(v)
                        if key not in shared:
                            shared[key] = ray.put(v)
                        ra.append(shared[key])
                    else:
                        ra.append(v)
                refs[remote.remote(*ra)] = a
            pending = list(refs)
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                done(ray.get(ready[0]))
                bar.update()
        bar.close()

    def close(self) -> None:
        if self.started and self.ray.is_initialized():
            self.ray.shutdown()


def _orders(D: np.ndarray, cand: list[int]) -> np.ndarray:
    """Per shape (rows of ``D``), the candidates nearest first."""
    sub = D[:, cand]
    return np.asarray(cand)[np.argsort(sub, axis=1, kind="stable")]


def build_library(set_spec: str, out: str | Path, settings: BuildSettings | None = None, *, address: str | None = None,
                  workers: int | None = None, serial: bool = False, progress: bool = True,
                  name: str | None = None, version: str = "1", command: str = "") -> GraspLibrary:
    """Build (or resume) a grasp library from the object set ``set_spec`` into ``out`` (module docstring).

    Args:
        set_spec: a shipped object set's name or a TOML path (:func:`~graspmoduli.exploration.load_object_set`).
        out: the library folder; its ``build/`` subfolder keeps every finished task (resumable).
        settings: what to build (:class:`BuildSettings`).
        address: an existing Ray cluster's address (default: start a local one).
        workers: CPUs of the local Ray cluster (default: all of this machine's).
        serial: run every task in this process instead of on Ray (the same library).
    """
    from graspmoduli.exploration.object_sets import load_object_set

    settings = settings or BuildSettings()
    settings.check()
    objects = load_object_set(set_spec)  # a bad set fails now
    set_spec = str(set_spec)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    store = _Store(out / "build", settings, set_spec)
    t_start = time.perf_counter()
    runner = _Runner(address, workers, serial)
    try:
        # 1. shapes
        todo = [(set_spec, i, settings) for i in range(settings.shapes) if not store.shape_file(i).exists()]
        runner.run(sense_shape, todo, store.put_shape, "shapes", progress)
        shapes = [store.shape(i) for i in range(settings.shapes)]
        embs = [_embedding(s) for s in shapes]
        D, J = distances(embs, embs)
        # 2. candidates and their grasps
        import kmedoids

        sym = np.minimum(D, D.T)
        np.fill_diagonal(sym, 0.0)
        km = kmedoids.fasterpam(sym, settings.candidates, random_state=settings.seed, n_cpu=1)
        cand = sorted(int(c) for c in km.medoids)
        todo = [(shapes[c], settings) for c in cand if not store.plan_file(c).exists()]
        runner.run(plan_prototype, todo, lambda r: store.put_json(store.plan_file(r["index"]), r), "plans", progress)
        plans = {c: store.get_json(store.plan_file(c)) for c in cand}
        valid = [c for c in cand if any(g["physics"]["success"] for g in plans[c]["grasps"])]
        if not valid:
            raise LibraryError("no candidate prototype has a grasp that holds in MuJoCo; nothing to build from")
        # 3. transfers to the nearest candidates
        ext = np.stack([e.extent for e in embs])
        Dbox = np.linalg.norm(ext[:, None, :] - ext[None, :, :], axis=-1)
        order_gp, order_box = _orders(D, valid), _orders(Dbox, valid)
        wanted = set()
        for s in range(settings.shapes):
            near = [p for p in order_gp[s] if p != s][: settings.neighbours]
            near += [p for p in order_box[s] if p != s][:1]
            wanted.update((p, s) for p in near)
        wanted = sorted(wanted)
        todo = [(shapes[p], plans[p], shapes[s], int(J[s, p]), settings) for p, s in wanted
                if not store.pair_file(p, s).exists()]
        runner.run(transfer_pair, todo, lambda r: store.put_json(store.pair_file(r["prototype"], r["shape"]), r),
                   "transfers", progress)
        pairs = {(p, s): store.get_json(store.pair_file(p, s)) for p, s in wanted}
    finally:
        runner.close()
    # 4. selection
    self_ok = set(valid)
    curve = coverage_curve(pairs, order_gp, order_box, valid, list(range(settings.shapes)), settings.tries, self_ok,
                           seed=settings.seed)
    k = min(settings.prototypes, len(curve["greedy_order"]))
    chosen = curve["greedy_order"][:k]
    protos = []
    for c in chosen:
        p = _as_prototype(shapes[c], plans[c])
        carried = [v for (pp, _), v in pairs.items() if pp == c]
        for gi, info in enumerate(p.grasp_info):
            info["transfers"] = {"neighbours": len(carried),
                                 "chosen_and_held": sum(1 for v in carried if v["grasp"] == gi and v["physics_success"])}
        protos.append(p)
    plan_recs = list(plans.values())
    per_size = _planner_rates(shapes, plans)
    meta = {
        "name": name or f"{objects.name}-{settings.shapes}", "version": version, "set": set_spec,
        "set_description": objects.description, "seed": settings.seed, "n_shapes": settings.shapes,
        "settings": asdict(settings), "command": command,
        "coverage": {"physics": curve["greedy"][k - 1], "estimate": curve["greedy_estimate"][k - 1], "k": k},
        "candidates": {"count": len(cand), "with_holding_grasp": len(valid),
                       "force_closed_chains": [r["chains_force_closed"] for r in plan_recs],
                       "grasps_planned": sum(len(r["grasps"]) for r in plan_recs),
                       "grasps_held": sum(sum(g["physics"]["success"] for g in r["grasps"]) for r in plan_recs),
                       "planner_by_size": per_size},
        "transfers": {"pairs": len(pairs), "estimate_success": sum(v["estimate_success"] for v in pairs.values()),
                      "physics_success": sum(v["physics_success"] for v in pairs.values()),
                      "median_seconds": float(np.median([v["seconds"] for v in pairs.values()]))},
        "build_seconds_this_run": time.perf_counter() - t_start,
        "runner": "serial" if serial else ("ray " + (address or "local")),
    }
    lib = GraspLibrary(protos, meta, out)
    lib.save(out)
    write_text_atomic(out / "coverage.json", json.dumps(curve, indent=1))
    _coverage_figure(curve, out / "coverage.png")
    write_text_atomic(out / "MODEL_CARD.md", _model_card(lib, curve))
    return GraspLibrary.load(out)


def _planner_rates(shapes, plans) -> list[dict[str, Any]]:
    """The planner's rate of candidates with a force-closed chain, by largest extent."""
    bins = [(0.0, 0.08), (0.08, 0.14), (0.14, 0.30)]
    out = []
    for lo, hi in bins:
        rows = [c for c in plans if lo <= float(np.max(shapes[c]["extent"])) < hi]
        if rows:
            out.append({"largest_extent_m": [lo, hi], "candidates": len(rows),
                        "force_closed": sum(plans[c]["chains_force_closed"] > 0 for c in rows),
                        "holding_grasp": sum(any(g["physics"]["success"] for g in plans[c]["grasps"]) for c in rows)})
    return out


def _coverage_figure(curve: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    k = curve["k"]
    ax.plot(k, np.array(curve["greedy"]) * 100, "o-", label="greedy cover, ranked by GP embedding")
    ax.plot(k, np.array(curve["bounding_box"]) * 100, "s--", label="same prototypes, ranked by bounding box")
    ax.plot(k, np.array(curve["random"]) * 100, "^:", label=f"random prototypes (mean of {curve['random_draws']})")
    ax.plot(k, np.array(curve["greedy_estimate"]) * 100, "-", color="grey", alpha=0.6,
            label="greedy, force closed on the estimate")
    ax.set_xlabel("prototypes k")
    ax.set_ylabel(f"training shapes covered (%), nearest {curve['tries']} tried")
    ax.set_title(f"Grasp library coverage ({curve['shapes']} shapes; held in MuJoCo)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)


def _model_card(lib: GraspLibrary, curve: dict[str, Any]) -> str:
    m = lib.meta
    s = m["settings"]
    c = m["candidates"]
    t = m["transfers"]
    k = m["coverage"]["k"]
    rows = "\n".join(f"| {kk} | {g * 100:.0f} % | {b * 100:.0f} % | {r * 100:.0f} % |"
                     for kk, g, b, r in zip(curve["k"], curve["greedy"], curve["bounding_box"], curve["random"]))
    protos = "\n".join(f"| {p.name} | {len(p.grasps)} | "
                       f"{', '.join(g['approach'] + ' ' + g.get('grasp_type', 'three_finger') for g in p.grasp_info)} | "
                       + " x ".join(f"{v * 100:.1f}" for v in p.embedding.extent) + " |" for p in lib.prototypes)
    sizes = "\n".join(f"| {r['largest_extent_m'][0] * 100:.0f}–{r['largest_extent_m'][1] * 100:.0f} cm | "
                      f"{r['candidates']} | {r['force_closed']} | {r['holding_grasp']} |"
                      for r in c["planner_by_size"])
    return f"""# Grasp library `{m['name']}` v{m['version']} (format {m.get('format_version', 1)})

Prototype shapes with SDH grasps, each grasp checked in MuJoCo on its prototype's true mesh; `graspmoduli grasp`
ranks them by the distance of a new object's GP estimate and carries the nearest prototypes' grasps to it.

## How it was built
- Shapes: {m['n_shapes']} drawn from object set `{m['set']}` ({m.get('set_description', '')}), seed {m['seed']};
  each seen once by the depth camera and touched {s['touches']} times (probe), GP fitted (thin-plate kernel).
- Distance: symmetric-difference volume of the GP means' occupancy on a 40³ grid (7.5 mm cells), minimised over
  24 yaws about the vertical.
- Candidates: {c['count']} by k-medoids (FasterPAM) on that distance; planner {s['chains']} chains × {s['iters']} steps,
  {s['refine']} refinement iterations; up to {s['grasps']} diverse force-closed grasps each, checked in MuJoCo:
  {c['grasps_held']} of {c['grasps_planned']} held; {c['with_holding_grasp']} candidates have at least one.
- Transfers: every shape from its {s['neighbours']} nearest candidates and its nearest by bounding box
  ({t['pairs']} pairs, {s['steps']} steps, {s['transfer_iters']} / {s['final_iters']} iterations, each grasp settled
  with {_TEXELS_WORDS[s.get('carry_texels', 'nearest')]}; median
  {t['median_seconds']:.1f} s each): {t['estimate_success']} force closed on the estimate, {t['physics_success']} held in MuJoCo.
- Selection: greedy cover of "the nearest {s['tries']} prototypes give a grasp that holds in MuJoCo"; the first {k} kept.
- Rebuild: `{m['command'] or 'graspmoduli library build'}` ({m['runner']}).

## Coverage of the training shapes
With k = {k} prototypes: {m['coverage']['physics'] * 100:.0f} % of the {m['n_shapes']} shapes get a grasp that holds in
MuJoCo ({m['coverage']['estimate'] * 100:.0f} % force closed on the estimate). A pair the build did not carry counts as a
failure, which favours the embedding's own ranking over the other two curves.

| k | greedy (GP embedding) | same prototypes, bounding box | random prototypes |
|---|---|---|---|
{rows}

## The planner on the candidates, by size (largest extent)
| size | candidates | with a force-closed chain | with a grasp that holds |
|---|---|---|---|
{sizes}

## Prototypes
| prototype | grasps | approaches and grasp types | extent (cm) |
|---|---|---|---|
{protos}

## Limits
- Training shapes are built-in families and project meshes only; objects far from all of them (thin, large,
  non-convex) get a distant prototype and a long, less reliable transfer.
- Every verdict above is in simulation (MuJoCo, the project's protocol), not on a robot.
"""


def add_prototype(lib: GraspLibrary, obj, *, touches: int = 5, seed: int = 0, chains: int = 16, iters: int = 100,
                  refine: int = 150, grasps: int = 4) -> Prototype | None:
    """Add one's own object to ``lib`` as a prototype (see and touch it, plan up to ``grasps`` diverse grasps, keep
    those that hold in MuJoCo on its mesh) and save the library in place; None (nothing written) if none holds."""
    from graspmoduli.planning.criteria import check_graspable

    check_graspable(obj)
    shape = _shape_record(10_000 + len(lib), obj, touches, seed, obj.table_height)
    settings = BuildSettings(chains=chains, iters=iters, refine=refine, grasps=grasps, seed=seed)
    plan = plan_prototype(shape, settings)
    p = _as_prototype(shape, plan)
    if p is None:
        return None
    p = Prototype(f"added:{obj.name}", obj, p.observation, p.embedding, p.grasps, p.grasp_info)
    lib.prototypes.append(p)
    lib.meta.setdefault("added", []).append({"name": p.name, "object_source": obj.source, "seed": seed,
                                             "grasps": len(p.grasps)})
    lib.save(lib.path)
    return p
