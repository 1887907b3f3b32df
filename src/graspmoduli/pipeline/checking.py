"""The pipeline's check: a grasp validated in MuJoCo on the true mesh (:mod:`graspmoduli.sim`)."""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import trimesh

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.hands.grasp import HandGrasp
from graspmoduli.objects.model import ObjectModel
from graspmoduli.pipeline.results import ValidationReport
from graspmoduli.pipeline.sensing import as_object

__all__ = ["MISMATCH_DISTANCE", "GraspObjectMismatchWarning", "validate"]

#: a grasp whose contacts are farther than this (metres) from the mesh was probably made for another object
MISMATCH_DISTANCE = 0.02


class GraspObjectMismatchWarning(UserWarning):
    """A grasp's contacts are far from the object it is validated on (another object's grasp?)."""


def _as_grasps(grasp) -> tuple[list[HandGrasp], list[str]]:
    items = grasp if isinstance(grasp, (list, tuple)) else [grasp]
    grasps, labels = [], []
    for g in items:
        if isinstance(g, (str, Path)):
            grasps.append(HandGrasp.load(g))
            labels.append(str(g))
        elif isinstance(g, HandGrasp):
            for i in range(len(g)):
                grasps.append(g[i])
                labels.append(g.made_by or "grasp" if len(g) == 1 else f"{g.made_by or 'grasp'}[{i}]")
        else:
            raise InvalidArgumentError(f"validate takes HandGrasps or grasp.json paths; received {type(g).__name__}")
    if not grasps:
        raise InvalidArgumentError("validate needs at least one grasp")
    return grasps, labels


def validate(grasp: HandGrasp | str | Path | Sequence[HandGrasp | str | Path], obj: ObjectModel | str | Path, *,
             mass: float = 0.1, friction: float = 0.6, torsional_friction: float = 0.02, squeeze: float = 0.2,
             shake: bool = True, decomposition: str = "auto", jobs: int = 2, keyframes: bool = True,
             progress: Callable[[int, int, str], None] | None = None) -> ValidationReport:
    """Check grasps in MuJoCo on the true mesh of ``obj``: approach, squeeze, disturb along ±x/y/z, shake.

    Args:
        grasp: a :class:`~graspmoduli.hands.HandGrasp` (each of a batch is validated), a ``grasp.json`` path, or a
            list of them.
        obj: the object the grasp was made for (its true mesh), a built-in name or a mesh path.
        mass, friction, torsional_friction, squeeze, shake, decomposition: the protocol
            (:class:`graspmoduli.sim.Protocol`).
        jobs: processes when there are several grasps.
        keyframes: keep MuJoCo states for rendering (one grasp).

    Returns:
        a :class:`ValidationReport`; ``passed`` when every grasp passes the disturbance test. Its ``warnings``
        list (also issued as :class:`GraspObjectMismatchWarning`) names grasps whose contacts are over
        :data:`MISMATCH_DISTANCE` from the mesh.

    Raises:
        InvalidArgumentError: unreadable grasps, a hand without a MuJoCo model, bad protocol numbers.
    """
    from graspmoduli.sim import (
        SIM_HANDS,
        Protocol,
        ValidationJob,
        build_scene,
        convex_parts,
        validate_grasp,
        validate_many,
    )

    obj = as_object(obj)
    grasps, labels = _as_grasps(grasp)
    for g in grasps:
        if g.hand not in SIM_HANDS:
            raise InvalidArgumentError(f"no MuJoCo model for hand {g.hand!r}; available: {', '.join(SIM_HANDS)}")
    protocol = Protocol(mass=mass, friction=(friction, torsional_friction, 1e-4), squeeze=squeeze, shake=shake,
                        decomposition=decomposition)
    notes = []
    for g, label in zip(grasps, labels):
        c = g.contacts[0].numpy()
        if len(c):
            far = float(trimesh.proximity.closest_point(obj.mesh, c)[1].max())
            if far > MISMATCH_DISTANCE:
                notes.append(f"{label}: the grasp's contacts are up to {far * 1000:.0f} mm from {obj.name}; is it the "
                             "object the grasp was made for?")
                warnings.warn(notes[-1], GraspObjectMismatchWarning, stacklevel=2)
    states = [(g.T_world_palm[0].numpy(), g.q[0].numpy()) for g in grasps]
    t0 = time.perf_counter()
    scene = None
    if len(states) == 1:  # the scene is kept for rendering the keyframes
        scene = build_scene(obj.mesh, mass=protocol.mass, friction=protocol.friction, kp=protocol.kp,
                            timestep=protocol.timestep, decomposition=protocol.decomposition)
        results = [validate_grasp(obj.mesh, *states[0], protocol=protocol, scene=scene, keyframes=keyframes)]
    else:
        results = validate_many([ValidationJob(obj.mesh, T, q, label=p) for (T, q), p in zip(states, labels)],
                                protocol=protocol, processes=jobs, progress=progress)
    parts = len(convex_parts(obj.mesh, method=protocol.decomposition))
    return ValidationReport(obj, grasps[0].hand, protocol, results, labels, parts, time.perf_counter() - t0, notes,
                            scene)
