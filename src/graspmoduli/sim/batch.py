"""Batch validation of many grasps in several processes.

Grasps are grouped by object mesh: the convex decomposition runs once per mesh in the parent, each
worker compiles the scene once per mesh and reuses it (``mj_resetData``) for its share of that mesh's
grasps. Workers are forked on Linux (no re-import of torch in each worker: start-up in milliseconds; the
workers use MuJoCo and NumPy only, never torch) and spawned elsewhere; results come back in input
order and equal :func:`~graspmoduli.sim.protocol.validate_grasp` run one at a time (MuJoCo is
deterministic for a fixed model and initial state; a test checks it).
"""

from __future__ import annotations

import multiprocessing as mp
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
import trimesh

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.sim.protocol import Protocol, ValidationResult, check_state, validate_grasp
from graspmoduli.sim.scene import build_scene, convex_parts, mesh_key

__all__ = ["ValidationJob", "validate_many"]


@dataclass(eq=False)
class ValidationJob:
    """One grasp to validate: the true mesh (world, m), ``T_world_palm`` (4, 4), ``q`` (7,), a label."""

    mesh: trimesh.Trimesh
    T_world_palm: np.ndarray
    q: np.ndarray
    label: str = ""


def _worker(vertices: np.ndarray, faces: np.ndarray, parts: list[tuple[np.ndarray, np.ndarray]],
            grasps: list[tuple[int, np.ndarray, np.ndarray]], protocol: Protocol
            ) -> list[tuple[int, ValidationResult]]:
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    pm = [trimesh.Trimesh(v, f, process=False) for v, f in parts]
    P = protocol
    scene = build_scene(mesh, mass=P.mass, friction=P.friction, kp=P.kp, timestep=P.timestep, parts=pm)
    return [(i, validate_grasp(mesh, T, q, protocol=P, scene=scene)) for i, T, q in grasps]


def validate_many(jobs: list[ValidationJob], *, protocol: Protocol | None = None, processes: int = 2,
                  progress=None, start_method: str | None = None) -> list[ValidationResult]:
    """Validate ``jobs`` with the protocol; ``processes=1`` runs in this process.

    Args:
        jobs: the grasps.
        protocol: the numbers (default :class:`~graspmoduli.sim.protocol.Protocol`).
        processes: worker processes (>= 1).
        progress: optional ``callback(done, total, label)``.
        start_method: multiprocessing start method (default ``"fork"`` on Linux, else ``"spawn"``).

    Raises:
        InvalidArgumentError: no jobs, processes < 1, or a job with a malformed pose (before any work).
    """
    P = protocol or Protocol()
    if not jobs:
        raise InvalidArgumentError("validate_many needs at least one job; received none")
    if int(processes) < 1:
        raise InvalidArgumentError(f"processes must be >= 1; received {processes!r}")
    checked = [check_state(j.T_world_palm, j.q) for j in jobs]
    groups: dict[str, list[int]] = {}
    meshes: dict[str, trimesh.Trimesh] = {}
    for i, j in enumerate(jobs):
        k = mesh_key(j.mesh)
        groups.setdefault(k, []).append(i)
        meshes[k] = j.mesh
    tasks = []
    for k, idx in groups.items():
        m = meshes[k]
        parts = [(np.asarray(p.vertices), np.asarray(p.faces)) for p in convex_parts(m, method=P.decomposition)]
        n_chunks = min(len(idx), int(processes))
        for chunk in np.array_split(np.asarray(idx), n_chunks):
            grasps = [(int(i), checked[i][0], checked[i][1]) for i in chunk]
            tasks.append((np.asarray(m.vertices), np.asarray(m.faces), parts, grasps, P))
    results: list[ValidationResult | None] = [None] * len(jobs)
    done = 0
    if int(processes) == 1:
        for t in tasks:
            for i, r in _worker(*t):
                results[i] = r
                done += 1
                if progress:
                    progress(done, len(jobs), jobs[i].label)
    else:
        method = start_method or ("fork" if sys.platform.startswith("linux") else "spawn")
        with ProcessPoolExecutor(max_workers=int(processes), mp_context=mp.get_context(method)) as ex:
            futures = [ex.submit(_worker, *t) for t in tasks]
            for f in futures:
                for i, r in f.result():
                    results[i] = r
                    done += 1
                    if progress:
                        progress(done, len(jobs), jobs[i].label)
    return results  # type: ignore[return-value]
