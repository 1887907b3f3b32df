"""The typed results of the pipeline's jobs, each with ``to_json()`` (what ``metrics.json`` holds) and
``save(out)`` (the files the command line writes).

========================  ===================================  =============================================
result                    made by                              holds
========================  ===================================  =============================================
:class:`Reconstruction`   :func:`~graspmoduli.reconstruct`     the observation, the GP surface, its zero
                                                               level set and its scores against the truth
:class:`Deformation`      :func:`~graspmoduli.deform`          level sets of γ(t) per kernel
:class:`PlanResult`       :func:`~graspmoduli.plan`            a :class:`~graspmoduli.hands.HandGrasp` and
                                                               its verdicts (estimate, true mesh)
:class:`TransferResult`   :func:`~graspmoduli.transfer`        the final grasp, the trace along γ(t), verdicts
:class:`ValidationReport` :func:`~graspmoduli.validate`        the MuJoCo protocol's results per grasp
:class:`ExplorationReport` :func:`~graspmoduli.explore`        Chamfer curves per touch strategy
========================  ===================================  =============================================
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.hands.grasp import HandGrasp
from graspmoduli.hands.hand import Hand
from graspmoduli.objects.model import ObjectModel
from graspmoduli.pipeline.outputs import current_command, run_folder
from graspmoduli.planning.criteria import SUCCESS_RULE, TrueMeshScore
from graspmoduli.planning.transfer import HandStep
from graspmoduli.sensing.observation import Observation
from graspmoduli.surfaces.base import ImplicitSurface
from graspmoduli.surfaces.gp import GPImplicitSurface
from graspmoduli.surfaces.level_sets import LevelSet, extract_level_set
from graspmoduli.surfaces.metrics import ShapeMetrics, shape_metrics
from graspmoduli.surfaces.paths import ShapePath

__all__ = ["Deformation", "ExplorationReport", "LibraryGraspResult", "PlanResult", "Reconstruction", "TransferResult",
           "ValidationReport", "odd_resolution"]


def odd_resolution(n: int) -> int:
    """Round a marching-cubes resolution to 4k + 1 so the narrow band's coarse grid aligns with the fine one."""
    n = int(n)
    if n < 8:
        raise InvalidArgumentError(f"resolution must be >= 8; received {n}")
    return 4 * round((n - 1) / 4) + 1


def texels_json(texels: dict[str, tuple[str, int]]) -> dict[str, list]:
    """``{finger: (pad, texel index)}`` as JSON: ``{finger: [pad, index]}``."""
    return {f: [pad, int(i)] for f, (pad, i) in texels.items()}


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as indented JSON (to a temporary file, then renamed)."""
    import json

    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    tmp.replace(path)


def _export_hand_scene(path: Path, hand: Hand, grasp: HandGrasp, surface_mesh) -> None:
    import trimesh

    scene = trimesh.Scene()
    scene.add_geometry(surface_mesh, geom_name="surface")
    for i, m in enumerate(hand.meshes(grasp.q[:1], grasp.T_world_palm[:1])):
        scene.add_geometry(m, geom_name=f"hand_part_{i}")
    scene.export(path)


# ---------------------------------------------------------------------------------------------- shapes
#: the parametrised shape models' names in summaries and figures
SHAPE_MODEL_NAMES = {"sph": "spherical harmonics", "cyl": "cylindrical", "rev": "revolution"}


@dataclass(frozen=True, eq=False)
class Reconstruction:
    """One object seen once and touched: its observation and the surface fitted to it — a GP implicit surface
    (``shape_model`` ``"gp"``, with ``kernel``), or a parametrised shape (``"sph"``, ``"cyl"``, ``"rev"``:
    :mod:`graspmoduli.surfaces.shape_spaces`; ``kernel`` is then the model's name too).

    The zero level set (``level_set``, marching cubes at ``resolution``) and its scores against the true
    mesh (``metrics``) are computed on first use.
    """

    object: ObjectModel
    observation: Observation
    surface: GPImplicitSurface | ImplicitSurface
    kernel: str
    touches: int
    seed: int
    strategy: str = "random"
    hand: str | None = None
    resolution: int = 65
    timings: dict[str, float] = field(default_factory=dict)
    shape_model: str = "gp"

    @property
    def gp_kernel(self) -> str | None:
        """The GP's kernel, or None for a parametrised shape."""
        return self.kernel if self.shape_model == "gp" else None

    @property
    def label(self) -> str:
        """The surface's name in summaries and figures: the GP's kernel, or the shape model's name."""
        return self.kernel if self.shape_model == "gp" else SHAPE_MODEL_NAMES[self.shape_model]

    @cached_property
    def level_set(self) -> LevelSet:
        t0 = time.perf_counter()
        ls = extract_level_set(self.surface, resolution=self.resolution)
        self.timings["level_set_s"] = time.perf_counter() - t0
        return ls

    @cached_property
    def metrics(self) -> ShapeMetrics:
        ls = self.level_set
        t0 = time.perf_counter()
        m = shape_metrics(ls.mesh, self.object.mesh, seed=self.seed)
        self.timings["metrics_s"] = time.perf_counter() - t0
        return m

    def to_json(self) -> dict[str, Any]:
        m, ls = self.metrics, self.level_set
        ell = getattr(getattr(self.surface, "kernel", None), "lengthscale", None)
        model = {} if self.shape_model == "gp" else {"shape": self.surface.to_json()}
        return {
            "object": self.object.name, "source": self.object.source, "placement": self.object.placement_json(),
            "shape_model": self.shape_model, "kernel": self.gp_kernel, **model,
            "touches": self.touches,
            "strategy": self.strategy, "hand": self.hand or "none", "seed": self.seed,
            "n_visual": self.observation.n_visual, "n_haptic": self.observation.n_haptic,
            "chamfer": m.chamfer, "chamfer_mm": m.chamfer * 1000, "accuracy_mm": m.accuracy * 1000,
            "completeness_mm": m.completeness * 1000, "fscore": m.fscore[0.005], "fscore_2mm": m.fscore[0.002],
            "fscore_threshold_m": 0.005, "resolution": ls.values.shape[0], "n_vertices": len(ls.mesh.vertices),
            "watertight": bool(ls.mesh.is_watertight),
            "lengthscale": float(ell.detach()) if ell is not None else None,
            "units": {"chamfer": "m", "chamfer_mm": "mm", "fscore": "F-score at 5 mm (0..1)"},
            "timings_s": dict(self.timings),
        }

    def summary(self) -> str:
        m = self.metrics
        how = "" if self.shape_model == "gp" else f" ({self.label})"
        return (f"{self.object.name}{how}: Chamfer {m.chamfer * 1000:.2f} mm, F@5mm {m.fscore[0.005]:.3f} "
                f"({self.observation.n_visual} visual + {self.observation.n_haptic} haptic points)")

    def save(self, out: str | Path) -> dict[str, str]:
        """Write ``metrics.json``, ``surface.ply``, ``surface.glb`` and ``reconstruction.png``."""
        with run_folder(out, kind="reconstruction", seeds={"seed": self.seed}) as tmp:
            return self._write(tmp)

    def _write(self, out: Path) -> dict[str, str]:
        from graspmoduli.figures import save_reconstruction_figure

        mesh = self.level_set.mesh
        mesh.export(out / "surface.ply")
        mesh.export(out / "surface.glb")
        fig = save_reconstruction_figure(
            out / "reconstruction.png", visual=self.observation.visual.numpy(), haptic=self.observation.haptic.numpy(),
            surface=mesh, truth=self.object.mesh,
            title=f"{self.object.name}: {self.label}, "
            f"{self.observation.n_haptic} touches, Chamfer {self.metrics.chamfer * 1000:.2f} mm")
        files = {"surface": "surface.ply", "surface_glb": "surface.glb", "figure": fig.name}
        write_json(out / "metrics.json", {**self.to_json(), "files": files})
        return files


@dataclass(frozen=True, eq=False)
class Deformation:
    """Level sets of γ(t) for several t, one row per GP kernel or parametrised shape model, between two observed
    objects."""

    source: ObjectModel
    target: ObjectModel
    observations: tuple[Observation, Observation]
    paths: dict[str, ShapePath]
    ts: tuple[float, ...]
    level_sets: dict[str, list[LevelSet]]
    end_metrics: dict[str, dict[str, ShapeMetrics]]
    touches: int = 5
    seed: int = 0
    time_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        per_t = {k: [{"t": t, "n_vertices": len(ls.mesh.vertices), "area_m2": float(ls.mesh.area),
                      "volume_m3": float(ls.mesh.volume) if ls.mesh.is_watertight else None}
                     for t, ls in zip(self.ts, v)] for k, v in self.level_sets.items()}
        return {"source": self.source.name, "target": self.target.name, "t": list(self.ts),
                "placement": {"source": self.source.placement_json(), "target": self.target.placement_json()},
                "kernels": list(self.level_sets),
                "shape_models": ["gp" if k not in SHAPE_MODEL_NAMES else k for k in self.level_sets],
                "touches": self.touches, "seed": self.seed,
                "n_visual": [o.n_visual for o in self.observations], "n_haptic": [o.n_haptic for o in self.observations],
                "levels": per_t, "end_metrics": self._ends(), "total_s": self.time_s,
                "units": {"chamfer": "m", "area_m2": "m^2", "volume_m3": "m^3", "fscore": "F-score at 5 mm"}}

    def _ends(self) -> dict:
        return {k: {which: {"chamfer": m.chamfer, "chamfer_mm": m.chamfer * 1000, "fscore": m.fscore[0.005]}
                    for which, m in v.items()} for k, v in self.end_metrics.items()}

    def _title(self) -> str:
        a, b = self.source.name, self.target.name
        models = [k in SHAPE_MODEL_NAMES for k in self.level_sets]
        if not any(models):
            return f"γ(t) = (1-t) m_{a} + t m_{b}"
        coef = f"(1-t) a_{a} + t a_{b} of the shape models' coefficients"
        return f"γ(t) = {coef}" if all(models) else f"γ(t): (1-t) m_{a} + t m_{b} of the GP means, {coef}"

    def summary(self) -> str:
        ends = ", ".join(f"{k}: t=0 {v['source']['chamfer_mm']:.1f} mm / t=1 {v['target']['chamfer_mm']:.1f} mm"
                         for k, v in self._ends().items() if "source" in v and "target" in v)
        return f"{self.source.name} -> {self.target.name}: {len(self.ts)} shapes per row ({ends})"

    def save(self, out: str | Path) -> dict[str, str]:
        """Write ``{kernel}_t{t}.ply`` per t, ``deformation.png`` and ``metrics.json``."""
        with run_folder(out, kind="deformation", seeds={"seed": self.seed}) as tmp:
            return self._write(tmp)

    def _write(self, out: Path) -> dict[str, str]:
        from graspmoduli.figures import save_deformation_figure

        files = {}
        for k, sets in self.level_sets.items():
            for t, ls in zip(self.ts, sets):
                name = f"{k}_t{t:.2f}.ply"
                ls.mesh.export(out / name)
                files[f"{k}@{t:g}"] = name
        fig = save_deformation_figure(
            out / "deformation.png", observations=[(o.visual.numpy(), o.haptic.numpy()) for o in self.observations],
            rows={k: [ls.mesh for ls in v] for k, v in self.level_sets.items()}, ts=list(self.ts),
            row_labels={"matern32": "Matérn 3/2", "thin_plate": "thin plate", **SHAPE_MODEL_NAMES},
            title=self._title())
        files["figure"] = fig.name
        write_json(out / "metrics.json", {**self.to_json(), "files": files})
        return files


# ---------------------------------------------------------------------------------------------- grasps
#: what the primary verdict of a grasp result is measured on, most trusted first
VERDICT_SOURCES = ("physics on the true mesh", "true mesh", "estimated surface")


def physics_line(r) -> str:
    """One MuJoCo validation (:class:`graspmoduli.sim.ValidationResult`) in words: ``"PASS (6/6 directions, worst
    …)"``, or why it failed."""
    if r.rejected:
        return f"REJECTED ({r.rejected})"
    head = "PASS" if r.success else "FAIL"
    not_held = None if r.held_after_squeeze else r.failure_reasons.get("success", "the object is not held")
    if not r.directions:
        return f"{head} ({not_held or 'not simulated'})"
    worst = max(r.directions, key=lambda d: d["displacement_m"])
    shake = "" if r.shake is None else f", shake {'pass' if r.shake_success else 'fail'}"
    why = f"; {not_held}" if not_held else ""
    return (f"{head} ({sum(d['passed'] for d in r.directions)}/6 directions, worst "
            f"{worst['displacement_m'] * 1000:.1f} mm / {max(d['rotation_deg'] for d in r.directions):.1f} deg from "
            f"the placed pose; holds once closed: {'yes' if r.hold_success else 'no'}{shake}{why})")


def _physics_json(r) -> dict[str, Any] | None:
    if r is None:
        return None
    rec = r.to_json()
    rec["success_rule"] = rec.get("protocol", {}).get("success_rule")
    return rec


@dataclass(frozen=True)
class GraspVerdicts:
    """A grasp's verdicts side by side: on the estimated surface the optimiser saw, on the true mesh
    (geometry: :class:`~graspmoduli.planning.criteria.TrueMeshScore`) and in physics on the true mesh (MuJoCo:
    :func:`graspmoduli.validate`'s protocol).

    ``success`` is the primary verdict: the physics one where it was run, else the true mesh's, else the
    estimate's (``success_on`` says which; :data:`VERDICT_SOURCES`).
    """

    estimate_success: bool
    quality: float
    residual_m: float
    penetration_m: float
    true_mesh: TrueMeshScore | None = None
    physics: Any = None  # graspmoduli.sim.ValidationResult

    @property
    def success_on(self) -> str:
        return VERDICT_SOURCES[0 if self.physics is not None else 1 if self.true_mesh is not None else 2]

    @property
    def success(self) -> bool:
        if self.physics is not None:
            return bool(self.physics.success)
        if self.true_mesh is not None:
            return bool(self.true_mesh.success)
        return bool(self.estimate_success)

    def success_means(self, at: str = "") -> str:
        on = self.success_on
        if on == VERDICT_SOURCES[0]:
            return ("the grasp holds the real object in MuJoCo: " + self.physics.protocol.get("success_rule", "")
                    + "; the estimate's and the true mesh's geometric verdicts are reported beside it")
        if on == VERDICT_SOURCES[1]:
            return f"{SUCCESS_RULE}{at}, measured against the true mesh (physics not run)"
        return f"{SUCCESS_RULE}{at}, on the estimated surface (no true mesh known)"

    def to_json(self, at: str = "") -> dict[str, Any]:
        return {"success": self.success, "success_on": self.success_on, "success_means": self.success_means(at),
                "estimate": {"success": self.estimate_success, "quality": self.quality, "residual_m": self.residual_m,
                             "penetration_m": self.penetration_m, "rule": SUCCESS_RULE + at},
                "true_mesh": None if self.true_mesh is None else {**self.true_mesh.to_json(), "rule": SUCCESS_RULE
                                                                  + at + " against the true mesh"},
                "physics": _physics_json(self.physics)}

    def lines(self, what: str) -> str:
        """Two lines: the primary verdict, then the others with their numbers."""
        if self.physics is not None:
            head = f"{what} {'HOLDS' if self.success else 'FAILED'} in MuJoCo on the true mesh: " + \
                physics_line(self.physics)
        elif self.true_mesh is not None:
            head = f"{what} {'success' if self.success else 'FAILED'} on the true mesh (physics not run)"
        else:
            head = f"{what} {'success' if self.success else 'FAILED'} on the estimated surface"
        est = (f"estimate: {'success' if self.estimate_success else 'FAILED'}, Q {quality_text(self.quality)}, residual "
               f"{self.residual_m * 1000:.2f} mm, penetration {self.penetration_m * 1000:.2f} mm")
        tm = ""
        if self.true_mesh is not None:
            t = self.true_mesh
            pen_txt = "not measured" if t.penetration_m is None else f"{t.penetration_m * 1000:.1f} mm"
            tm = (f"; true mesh: {'success' if t.success else 'FAILED'}, Q {quality_text(t.quality)}, residual "
                  f"{t.residual_m * 1000:.1f} mm, penetration {pen_txt}")
        return f"{head}\n  {est}{tm}"


def quality_text(q: float) -> str:
    """Q for a summary line: three decimals, or two significant digits where a Q above 0 would print as 0.000 (a
    force-closed grasp whose margin is tiny is not shown as having none)."""
    return f"{q:.1e}" if 0 < q < 5e-4 else f"{q:.3f}"


def _grasp_record(grasp: HandGrasp, obj: ObjectModel, verdicts: GraspVerdicts) -> dict[str, Any]:
    """The ``grasp.json`` record: the grasp, its object, hand, verdict and the command that made it."""
    return {**grasp.to_json(), "object_source": obj.source, "placement": obj.placement_json(),
            "success": verdicts.success, "success_on": verdicts.success_on, "command": current_command()}


def _save_grasp(out: Path, grasp: HandGrasp, obj: ObjectModel, verdicts: GraspVerdicts) -> str:
    """``grasp.json`` when the primary verdict holds, else ``failed_grasp.json`` (never a file that looks usable)."""
    name = "grasp.json" if verdicts.success else "failed_grasp.json"
    write_json(out / name, _grasp_record(grasp, obj, verdicts))
    return name


class _Verdicts:
    """``success`` and ``success_on`` of a grasp result, from its ``verdicts``."""

    verdicts: GraspVerdicts

    @property
    def success(self) -> bool:
        """The primary verdict (:class:`GraspVerdicts`)."""
        return self.verdicts.success

    @property
    def success_on(self) -> str:
        """What :attr:`success` is measured on (one of :data:`VERDICT_SOURCES`)."""
        return self.verdicts.success_on


@dataclass(frozen=True, eq=False)
class PlanResult(_Verdicts):
    """A grasp planned from scratch on a reconstructed surface.

    ``success`` is the primary verdict (:class:`GraspVerdicts`: in MuJoCo on the true mesh where that was run);
    ``estimate_success`` the estimated surface's (:data:`~graspmoduli.planning.criteria.SUCCESS_RULE` on the GP
    surface the planner saw); ``true_mesh`` scores the same grasp's geometry against the real object and
    ``physics`` holds the MuJoCo validation.
    """

    grasp: HandGrasp
    estimate_success: bool
    quality: float
    residual_m: float
    penetration_m: float
    true_mesh: TrueMeshScore | None
    reconstruction: Reconstruction
    hand: Hand
    planner: dict[str, Any]
    time_s: float
    seed: int = 0
    physics: Any = None  # graspmoduli.sim.ValidationResult
    #: the verify touches' record (None: none made); the grasp and its figures are then the ones on the touched
    #: estimate ``verified_surface``
    verification: dict[str, Any] | None = None
    verified_surface: Any = field(default=None, repr=False)
    #: the grasp's quality over posterior samples of its estimate (None: not asked for)
    posterior: dict[str, Any] | None = None

    @property
    def verdicts(self) -> GraspVerdicts:
        return GraspVerdicts(self.estimate_success, self.quality, self.residual_m, self.penetration_m,
                             self.true_mesh, self.physics)

    def to_json(self) -> dict[str, Any]:
        obj = self.reconstruction.object
        return {"object": obj.name, "object_source": obj.source, "placement": obj.placement_json(),
                "hand": self.hand.name, "seed": self.seed,
                "shape_model": self.reconstruction.shape_model, "kernel": self.reconstruction.gp_kernel,
                **self.verdicts.to_json(),
                "quality": self.quality, "residual_m": self.residual_m, "penetration_m": self.penetration_m,
                "time_s": self.time_s, "planner": self.planner, "verification": self.verification,
                "posterior": self.posterior,
                "units": {"quality": "L1 (Ferrari-Canny), unitless", "residual_m": "m", "penetration_m": "m"}}

    def summary(self) -> str:
        kind = self.grasp.extra.get("grasp_type")
        what = f"planned {kind.replace('_', '-')} grasp" if kind else "planned grasp"
        return (f"{self.verdicts.lines(f'{self.reconstruction.object.name}: {what}')} ({self.time_s:.1f} s)"
                + _verify_line(self.verification))

    def save(self, out: str | Path) -> dict[str, str]:
        """Write ``grasp.json`` (``failed_grasp.json`` when the verdict fails), ``grasp.glb`` (the hand on the
        estimated surface), ``metrics.json`` and ``manifest.json``."""
        with run_folder(out, kind="plan", seeds={"seed": self.seed}) as tmp:
            return self._write(tmp)

    def _write(self, out: Path) -> dict[str, str]:
        grasp_file = _save_grasp(out, self.grasp, self.reconstruction.object, self.verdicts)
        est = self.reconstruction.surface if self.verified_surface is None else self.verified_surface
        surf = extract_level_set(est, resolution=49).mesh
        _export_hand_scene(out / "grasp.glb", self.hand, self.grasp, surf)
        files = {"grasp": grasp_file, "glb": "grasp.glb"}
        write_json(out / "metrics.json", {**self.to_json(), "files": files})
        return files


@dataclass(frozen=True, eq=False)
class TransferResult(_Verdicts):
    """A grasp carried from a source shape to a target shape along γ(t).

    ``success`` is the primary verdict (:class:`GraspVerdicts`: in MuJoCo on the real target where that was
    run); ``estimate_success`` the estimated target surface's at t = 1 (:data:`SUCCESS_RULE` on S_1);
    ``true_mesh`` scores the final grasp's geometry against the real target, ``physics`` holds its MuJoCo
    validation. ``trace`` has one :class:`~graspmoduli.planning.HandStep` per t (the chosen candidate's);
    ``source_grasp`` is the grasp the transfer started from (planned or given, before its settle on S_0;
    contacts and Q on S_0), so ``transfer(..., grasp=result.source_grasp)`` repeats the transfer from the same
    start.
    """

    grasp: HandGrasp
    estimate_success: bool
    source_grasp: HandGrasp
    trace: list[HandStep]
    path: ShapePath
    true_mesh: TrueMeshScore | None
    source: ObjectModel
    target: ObjectModel
    hand: Hand
    settings: dict[str, Any]
    timings: dict[str, float]
    candidates: list[dict[str, Any]]
    chosen_candidate: int = 0
    planner: dict[str, Any] | None = None
    failed_source_plans: list[int] = field(default_factory=list)
    physics: Any = None  # graspmoduli.sim.ValidationResult
    #: the verify touches' record (None: none made); the last trace step is then the grasp after them, on the
    #: touched estimate (``path.end``)
    verification: dict[str, Any] | None = None
    #: ``(estimate, HandStep)`` before the verify touches (None without them)
    before_verify: tuple | None = field(default=None, repr=False)
    #: the final grasp's quality over posterior samples of its estimate (None: not asked for)
    posterior: dict[str, Any] | None = None

    @property
    def quality(self) -> float:
        return float(self.grasp.quality[0])

    @property
    def verdicts(self) -> GraspVerdicts:
        last = self.trace[-1]
        return GraspVerdicts(self.estimate_success, self.quality, float(last.residual[0]),
                             float(last.penetration[0]), self.true_mesh, self.physics)

    def to_json(self) -> dict[str, Any]:
        last = self.trace[-1]
        return {
            "source": self.source.name, "target": self.target.name, "source_object": self.source.source,
            "target_object": self.target.source, "placement": {"source": self.source.placement_json(),
                                                               "target": self.target.placement_json()},
            "hand": self.hand.name, **self.settings, **self.verdicts.to_json(" at t = 1"),
            "final_quality": self.quality, "final_residual_m": float(last.residual[0]),
            "final_penetration_m": float(last.penetration[0]),
            "source_quality": float(self.trace[0].quality[0]), "source_planned": self.planner is not None,
            "planner": self.planner, "failed_source_plans": self.failed_source_plans,
            "candidates": self.candidates, "chosen_candidate": self.chosen_candidate, **self.timings,
            "verification": None if self.verification is None else
            {k: v for k, v in self.verification.items() if k != "rounds"},
            "posterior": self.posterior,
        }

    def trace_json(self) -> dict[str, Any]:
        """The per-step records of ``trace.json`` (``stage``: the transfer, or the grasp after the verify touches),
        and every verify round."""
        steps = []
        n = len(self.trace) - (self.verification is not None)
        for i, s in enumerate(self.trace):
            T, q = self.hand.split_state(s.x[:1])
            steps.append({"t": s.t, "stage": "transfer" if i < n else "after verify touches",
                          "quality": float(s.quality[0]), "signed_quality": float(s.signed_quality[0]),
                          "max_contact_residual_m": float(s.residual[0]), "max_penetration_m": float(s.penetration[0]),
                          "q": q[0].tolist(), "T_world_palm": T[0].tolist(), "time_s": s.seconds,
                          "contact_texels": None if s.texels is None else texels_json(s.texels)})  # on the pads
        out = {"steps": steps, "units": {"residual": "m", "penetration": "m", "q": "rad"}}
        if self.verification is not None:
            out["verify"] = self.verification
        return out

    def summary(self) -> str:
        return (f"{self.verdicts.lines(f'{self.source.name} -> {self.target.name}: transferred grasp')} "
                f"(transfer {self.timings['transfer_time_s']:.1f} s)" + _verify_line(self.verification))

    def save(self, out: str | Path) -> dict[str, str]:
        """Write ``trace.json``, ``grasp.json`` (``failed_grasp.json`` when the verdict fails), ``transfer.png``,
        ``final.glb``, ``metrics.json`` and ``manifest.json``."""
        with run_folder(out, kind="transfer", seeds={"seed": self.settings["seed"]}) as tmp:
            return self._write(tmp)

    def _write(self, out: Path) -> dict[str, str]:
        from graspmoduli.figures import save_transfer_figure

        tr = self.trace_json()
        write_json(out / "trace.json", tr)
        grasp_file = _save_grasp(out, self.grasp, self.target, self.verdicts)
        snaps = []
        for i in sorted({0, len(self.trace) // 2, len(self.trace) - 1}):
            st = self.trace[i]
            T, q = self.hand.split_state(st.x[:1])
            label = st.t if tr["steps"][i]["stage"] == "transfer" else f"t = 1, {tr['steps'][i]['stage']}"
            snaps.append((label, extract_level_set(self.path.at(st.t), resolution=41).mesh, self.hand.meshes(q, T)))
        _export_hand_scene(out / "final.glb", self.hand, self.grasp,
                           extract_level_set(self.path.at(1.0), resolution=49).mesh)
        recs = [s for s in tr["steps"] if s["stage"] == "transfer"]
        verified = [s for s in tr["steps"] if s["stage"] != "transfer"]
        fig = save_transfer_figure(
            out / "transfer.png", ts=[s["t"] for s in recs], quality=[s["quality"] for s in recs],
            residual_mm=[s["max_contact_residual_m"] * 1000 for s in recs],
            penetration_mm=[s["max_penetration_m"] * 1000 for s in recs], snapshots=snaps,
            title=f"{self.source.name} -> {self.target.name}: {self.hand.name.upper()} grasp transfer "
                  f"({self.settings['method']})",
            after=None if not verified else (verified[-1]["quality"], verified[-1]["max_contact_residual_m"] * 1000,
                                             verified[-1]["max_penetration_m"] * 1000))
        files = {"trace": "trace.json", "grasp": grasp_file, "figure": fig.name, "glb": "final.glb"}
        if self.before_verify is not None:
            files["verify_figure"] = self._verify_figure(out / "verify.png").name
        write_json(out / "metrics.json", {**self.to_json(), "files": files})
        return files

    def _verify_figure(self, path: Path) -> Path:
        """The estimate and the grasp before the verify touches, after them (felt contacts in red, those of the
        closings beside the grasp in orange), the real object with the final grasp."""
        from graspmoduli.figures import save_verify_figure

        old_surface, old_step = self.before_verify
        T0, q0 = self.hand.split_state(old_step.x[:1])
        T1, q1 = self.hand.split_state(self.trace[-1].x[:1])
        felt = [p for r in self.verification["rounds"] for p in r["felt"] if p is not None]
        beside = [p for r in self.verification["rounds"] for p in r.get("side_felt", [])]
        v = self.verification
        res = "" if self.true_mesh is None else f"\n(contacts {self.true_mesh.residual_m * 1000:.1f} mm off)"
        was = v.get("true_residual_before_m")
        was = "" if was is None else f"\n(contacts {was * 1000:.1f} mm off the real object)"
        return save_verify_figure(path, [
            (f"the estimate before the touches{was}", extract_level_set(old_surface, resolution=41).mesh, self.hand.meshes(q0, T0), None),
            (f"after {v['touches']} touch{'es' if v['touches'] != 1 else ''}\n(felt contacts in red"
             + (", beside the grasp in orange)" if beside else ")"),
             extract_level_set(self.path.end, resolution=41).mesh, self.hand.meshes(q1, T1), np.array(felt),
             np.array(beside) if beside else None),
            (f"the real object and the final grasp{res}", self.target.mesh, self.hand.meshes(q1, T1), None)],
            title=f"{self.target.name}: verify touches ({'contacts agreed' if v['agreed'] else 'budget spent'})")


# ---------------------------------------------------------------------------------------------- checks
@dataclass(frozen=True, eq=False)
class ValidationReport:
    """MuJoCo validation of one or more grasps on the true mesh (:mod:`graspmoduli.sim`).

    ``passed``: every grasp passed the disturbance test (:attr:`graspmoduli.sim.ValidationResult.success`).
    """

    object: ObjectModel
    hand: str
    protocol: Any  # graspmoduli.sim.Protocol
    results: list  # of graspmoduli.sim.ValidationResult
    labels: list[str]
    decomposition_parts: int
    wall_s: float
    warnings: list[str] = field(default_factory=list)
    scene: Any = field(default=None, repr=False)  # the MuJoCo scene of a single grasp's run, for its frames

    @property
    def passed(self) -> bool:
        return all(r.success for r in self.results)

    def to_json(self) -> dict[str, Any]:
        per = []
        for r, label in zip(self.results, self.labels):
            rec = dict(r.to_json(), grasp=label)
            rec.pop("protocol")
            per.append(rec)
        d: dict[str, Any] = {
            "object": self.object.name, "object_source": self.object.source,
            "placement": self.object.placement_json(), "hand": self.hand, "protocol": self.protocol.describe(),
            "success": self.passed, "success_on": VERDICT_SOURCES[0],
            "success_means": "every grasp passes the disturbance test in MuJoCo on the true mesh: "
                             + self.protocol.describe()["success_rule"],
            "decomposition_parts": self.decomposition_parts, "n_grasps": len(per),
            "n_success": sum(r.success for r in self.results), "n_hold_success": sum(r.hold_success for r in self.results),
            "n_shake_success": sum(r.shake_success for r in self.results), "passed": self.passed,
            "wall_s": self.wall_s, "grasps_per_s": len(per) / max(self.wall_s, 1e-9), "warnings": self.warnings,
            "units": {"displacement": "m", "rotation": "deg", "time": "s"}}
        if len(per) == 1:
            d.update(per[0])
        else:
            d["grasps"] = per
        return d

    def summary(self) -> str:
        lines = [f"{self.object.name}: {p}: {physics_line(r)}" for r, p in zip(self.results, self.labels)]
        n = len(self.results)
        lines.append(f"{sum(r.success for r in self.results)}/{n} pass the disturbance test "
                     f"({sum(r.hold_success for r in self.results)} hold once closed, "
                     f"{sum(r.shake_success for r in self.results)} pass the shake) in {self.wall_s:.1f} s")
        return "\n".join(lines)

    def save(self, out: str | Path, *, frames: bool = True) -> dict[str, Any]:
        """Write ``metrics.json`` and ``displacement.png`` (``displacement_{i}.png`` for several grasps); for one
        simulated grasp with keyframes, ``frames.png`` where OpenGL works."""
        with run_folder(out, kind="validation", seeds={}) as tmp:
            return self._write(tmp, frames=frames)

    def _write(self, out: Path, *, frames: bool = True) -> dict[str, Any]:
        from graspmoduli.figures import save_image_strip, save_validation_figure

        files: dict[str, Any] = {}
        P = self.protocol
        for i, (r, label) in enumerate(zip(self.results, self.labels)):
            name = "displacement.png" if len(self.results) == 1 else f"displacement_{i}.png"
            if r.traces:
                save_validation_figure(out / name, traces=r.traces, max_displacement=P.max_displacement,
                                       max_rotation_deg=P.max_rotation_deg, directions=r.directions,
                                       title=f"{self.object.name}: {label}",
                                       shake_max_displacement=P.shake_max_displacement)
                files.setdefault("displacement", []).append(name)
        if frames and len(self.results) == 1 and self.results[0].rejected is None and self.results[0].keyframes:
            from graspmoduli.sim import RenderUnavailableError, build_scene, render_keyframes

            r = self.results[0]
            try:
                scene = self.scene if self.scene is not None else build_scene(
                    self.object.mesh, mass=P.mass, friction=P.friction, kp=P.kp, timestep=P.timestep,
                    decomposition=P.decomposition)
                picks = ["pre-grasp", "grasp", "squeezed", "force -z", "shake"]
                imgs = render_keyframes(scene, {k: r.keyframes[k] for k in picks if k in r.keyframes})
                files["frames"] = save_image_strip(out / "frames.png", imgs, title=f"{self.object.name}: validation").name
            except RenderUnavailableError as exc:
                files["frames"] = None
                files["frames_note"] = str(exc)
        write_json(out / "metrics.json", {**self.to_json(), "files": files})
        return files


@dataclass(frozen=True, eq=False)
class ExplorationReport:
    """Touch strategies compared on the same objects and seeds: Chamfer (mm) after each touch."""

    object_set: str
    object_set_source: str | None
    strategies: list[str]
    touches: int
    episodes: int
    seed: int
    sensor: str
    n_directions: int
    objects: list[str]
    episode_seeds: list[int]
    chamfer_mm: dict[str, np.ndarray]  # per strategy (episodes, touches + 1)
    summary_table: dict[str, Any]
    touches_per_s: float  # TouchExplorer.touch calls per second (sensing + the GP update)
    wall_s: float

    def to_json(self) -> dict[str, Any]:
        return {"object_set": self.object_set, "object_set_source": self.object_set_source,
                "strategies": self.strategies, "touches": self.touches, "episodes": self.episodes, "seed": self.seed,
                "sensor": self.sensor, "n_directions": self.n_directions, "objects": self.objects,
                "episode_seeds": self.episode_seeds, "per_strategy": self.summary_table,
                "chamfer_mm": {k: v.tolist() for k, v in self.chamfer_mm.items()},
                "touches_per_s": self.touches_per_s, "wall_s": self.wall_s,
                "units": {"chamfer": "mm, mean L2 both directions", "ratio": "% of the Chamfer before the first touch"}}

    def summary(self) -> str:
        at = min(5, self.touches)
        lines = [f"{name}: Chamfer {s['mean_mm'][0]:.2f} mm -> {s[f'after_{at}_mm']:.2f} mm after {at} touches "
                 f"(95% CI {s[f'after_{at}_ci95_mm'][0]:.2f}-{s[f'after_{at}_ci95_mm'][1]:.2f}; "
                 f"{s[f'ratio_after_{at}']:.0f}% of no touch)" for name, s in self.summary_table.items()]
        lines.append(f"{self.episodes} episodes on '{self.object_set}', {self.touches_per_s:.0f} touches/s, "
                     f"{self.wall_s:.0f} s")
        return "\n".join(lines)

    def save(self, out: str | Path) -> dict[str, str]:
        """Write ``exploration.png`` and ``metrics.json``."""
        with run_folder(out, kind="exploration",
                        seeds={"seed": self.seed, "episode_seeds": self.episode_seeds}) as tmp:
            return self._write(tmp)

    def _write(self, out: Path) -> dict[str, str]:
        from graspmoduli.figures import save_exploration_figure

        fig = save_exploration_figure(out / "exploration.png", self.summary_table,
                                      title=f"touch strategies on '{self.object_set}' ({self.episodes} episodes, "
                                            "mean and 95 % CI")
        files = {"figure": fig.name}
        write_json(out / "metrics.json", {**self.to_json(), "files": files})
        return files


def _verify_line(v: dict | None) -> str:
    """The verify touches in one line of a summary ("" without them): "confirmed" only where a touch agreed with the
    prediction; otherwise the grasp kept is the one carried onto the last update, which no touch has felt."""
    if v is None:
        return ""
    n = v["touches"]
    side = sum(r.get("side_closings", 0) for r in v["rounds"])
    beside = f", and {side} closing{'s' if side != 1 else ''} beside it" if side else ""
    if v["agreed"]:
        tol = v.get("tolerance_mm", 2.0)
        return (f"\n  confirmed by touch {n} of {v['budget']} on the object{beside} "
                f"(every finger within {tol:g} mm of the prediction)")
    errs = v["rounds"][-1]["error_mm"] if v["rounds"] else []
    per = ", ".join(f"{f} {'no pad contact' if e is None else f'{e:.1f} mm'}" for f, e in zip(v["fingers"], errs))
    last = v["rounds"][-1] if v["rounds"] else {}
    moved = last.get("quality_after") is not None  # the last round updated the estimate and carried the grasp
    after = ("carried onto what they felt; not confirmed by touch" if moved
             else "the last touch felt nothing to update the estimate with; not confirmed by touch")
    return (f"\n  checked by {n} touch{'es' if n != 1 else ''} on the object{beside}, {after} "
            f"(last touch off by {per})")


# ---------------------------------------------------------------------------------------------- library grasps
@dataclass(frozen=True, eq=False)
class LibraryGraspResult(_Verdicts):
    """A grasp for a new object from a grasp library: the nearest prototypes' grasps carried to its estimate.

    ``transfer`` is the chosen prototype's transfer (its ``source`` the prototype, rotated onto the object);
    ``success`` its primary verdict (:class:`GraspVerdicts`: in MuJoCo on the true mesh where that was run).
    ``candidates`` has one record per prototype tried, nearest first; ``timings`` the wall time of each stage,
    ``after_sensing_s`` from the fitted estimate to the chosen grasp (embedding, ranking, transfers, verify touches,
    a fallback plan; not the physics check).

    ``fallback``: when no tried prototype gave a grasp force closed on the estimate, the grasp planned from scratch
    on the same estimate instead (a :class:`PlanResult`); the verdicts, the grasp and the files are then its, and
    ``transfer`` is the library's best attempt (None when no prototype's grasp even settled) and ``prototype`` None.
    """

    transfer: TransferResult | None
    reconstruction: Reconstruction
    library: dict[str, Any]
    prototype: str | None
    candidates: list[dict[str, Any]]
    timings: dict[str, float]
    seed: int = 0
    #: the touches chosen for a first grasp (``touch_rule`` other than random / max_variance), else None
    touch_choice: dict[str, Any] | None = None
    #: the plan made when the library had no force-closed grasp (None: the library's grasp is the result)
    fallback: PlanResult | None = None

    @property
    def chosen(self) -> TransferResult | PlanResult:
        """The result whose grasp this is: the fallback plan where one was made, else the library's transfer."""
        return self.fallback if self.fallback is not None else self.transfer

    @property
    def grasp(self) -> HandGrasp:
        return self.chosen.grasp

    @property
    def verdicts(self) -> GraspVerdicts:
        return self.chosen.verdicts

    @property
    def physics(self):
        return self.chosen.physics

    @property
    def estimate_success(self) -> bool:
        return self.chosen.estimate_success

    @property
    def true_mesh(self) -> TrueMeshScore | None:
        return self.chosen.true_mesh

    def to_json(self) -> dict[str, Any]:
        obj = self.reconstruction.object
        head = {"object": obj.name, "object_source": obj.source, "placement": obj.placement_json(),
                "hand": self.chosen.hand.name, "seed": self.seed}
        tail = {"touches": {"count": self.reconstruction.touches, "rule": self.reconstruction.strategy,
                            "chosen_for": self.touch_choice},
                "timings": self.timings,
                "units": {"distance_cm3": "cm^3 (symmetric difference of the estimated shapes)", "time": "s"}}
        if self.fallback is not None:
            p = self.fallback
            lib_best = None
            if self.transfer is not None:
                tr = self.transfer
                lib_best = {k: tr.grasp.extra.get(k) for k in ("prototype", "prototype_grasp", "grasp_type")}
                lib_best.update(estimate_success=tr.estimate_success, final_quality=float(tr.grasp.quality[0]),
                                verification=tr.verification)
            return {**head, **self.verdicts.to_json(), "made_by": "plan (library fallback)",
                    "library": self.library, "prototype": None, "candidates": self.candidates, "transfer": None,
                    "fallback": {"reason": "no grasp of the prototypes tried was force closed on the estimate",
                                 "library_best": lib_best, "planner": p.planner, "time_s": p.time_s},
                    "verification": p.verification, "posterior": p.posterior, **tail}
        t = self.transfer.to_json()
        return {**head, **self.verdicts.to_json(" at t = 1"), "made_by": "library", "fallback": None,
                "library": self.library, "prototype": self.prototype, "candidates": self.candidates,
                "transfer": {k: t[k] for k in ("steps", "iters", "final_iters", "final_quality", "final_residual_m",
                                               "final_penetration_m", "source_quality", "verify_touches",
                                               "spread_weight", "kappa")},
                "verification": t["verification"], "posterior": t["posterior"], **tail}

    def summary(self) -> str:
        name = self.reconstruction.object.name
        if self.fallback is not None:
            kind = self.grasp.extra.get("grasp_type")
            tried = ", ".join(c["prototype"] for c in self.candidates) or "none"
            what = f"{name}: planned {kind.replace('_', '-') + ' ' if kind else ''}grasp (library fallback)"
            return (f"{self.verdicts.lines(what)}"
                    f"\n  no grasp of the {len(self.candidates)} nearest prototype(s) ({tried}) was force closed on the "
                    f"estimate: planned from scratch; {self.timings['after_sensing_s']:.1f} s after sensing"
                    + _verify_line(self.fallback.verification))
        c = next(c for c in self.candidates if c["prototype"] == self.prototype)
        return (f"{self.verdicts.lines(f'{name}: library grasp')}\n  from prototype "
                f"{self.prototype} ({c['distance_cm3']:.0f} cm^3 away, turned {c['yaw_deg']:.0f} deg; "
                f"{len(self.candidates)} prototype(s) tried) in {self.timings['after_sensing_s']:.1f} s after sensing"
                + _verify_line(self.transfer.verification))

    def save(self, out: str | Path) -> dict[str, str]:
        """Write ``grasp.json`` (``failed_grasp.json`` when the verdict fails), ``metrics.json``, ``manifest.json``
        and the figures: of the library's transfer ``trace.json``, ``transfer.png``, ``final.glb``; of a fallback
        plan ``grasp.glb``."""
        with run_folder(out, kind="grasp", seeds={"seed": self.seed}) as tmp:
            files = self.chosen._write(tmp)
            write_json(tmp / "metrics.json", {**self.to_json(), "files": files})
            return files
