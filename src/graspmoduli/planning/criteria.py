"""When a grasp counts as a success, and how a grasp is scored against the true object.

**On a surface** (the estimate the optimiser saw, or any implicit surface): a grasp succeeds when its pad
contacts are force closed (L1 quality Q > 0), every contact lies within :data:`SUCCESS_RESIDUAL` of the
surface and no hand collision sample is deeper than :data:`SUCCESS_PENETRATION` inside it
(:func:`succeeded`).

**On the true mesh** (:func:`true_mesh_score`, where the object is known: built-in objects and mesh files):
the same rule, measured against the mesh — the contacts' distance to the mesh, the deepest collision sample
inside it (watertight meshes only), and Q with the contacts moved to their closest mesh points, the mesh's
face normals there, its centre of mass and radius.

:func:`check_graspable` warns when an object is outside the size range the hand can grasp (wrong units).
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass

import numpy as np
import torch
import trimesh

from graspmoduli.grasps import Grasp, l1_quality

__all__ = ["GRASPABLE_RANGE", "SUCCESS_PENETRATION", "SUCCESS_RESIDUAL", "SUCCESS_RULE", "GraspabilityWarning",
           "TrueMeshScore", "check_graspable", "succeeded", "true_mesh_score"]

SUCCESS_RESIDUAL = 0.002  # metres
SUCCESS_PENETRATION = 0.002  # metres
#: the success rule, as written into every result file
SUCCESS_RULE = "Q > 0, contact residual < 2 mm and penetration < 2 mm"
#: object sizes (largest extent, metres) a hand of the SDH's size can reasonably grasp: its fingertips span ~0.25 m
GRASPABLE_RANGE = (0.02, 0.25)


class GraspabilityWarning(UserWarning):
    """The object is outside the size range the hand can grasp (wrong units?)."""


def check_graspable(obj) -> None:
    """Warn if the object's largest extent is outside :data:`GRASPABLE_RANGE`, naming the ``--scale`` that
    would bring a mesh in other units (centimetres, inches) into it."""
    size = float(obj.extent.max())
    if GRASPABLE_RANGE[0] <= size <= GRASPABLE_RANGE[1]:
        return
    hint = ""
    for factor, unit in ((0.01, "centimetres"), (0.0254, "inches"), (0.001, "millimetres")):
        if GRASPABLE_RANGE[0] <= size * factor <= GRASPABLE_RANGE[1] and obj.source != "builtin":
            hint = f"; if the mesh is in {unit}, pass --scale {factor:g}"
            break
    warnings.warn(
        f"{obj.name} is {size:.3g} m across, outside the range the hand can grasp ({GRASPABLE_RANGE[0]:g}-"
        f"{GRASPABLE_RANGE[1]:g} m){hint}", GraspabilityWarning, stacklevel=2)


def succeeded(quality, residual, penetration) -> np.ndarray:
    """The success rule, elementwise: Q > 0, residual < 2 mm and penetration < 2 mm."""
    return ((np.asarray(quality) > 0) & (np.asarray(residual) < SUCCESS_RESIDUAL)
            & (np.asarray(penetration) < SUCCESS_PENETRATION))


@dataclass(frozen=True)
class TrueMeshScore:
    """A grasp scored against the true mesh (metres)."""

    residual_m: float  # largest distance of a contact to the mesh
    penetration_m: float  # deepest collision sample inside the mesh (0 when the mesh is not watertight)
    quality: float  # Q at the closest mesh points with the mesh's normals
    success: bool  # :func:`succeeded` on these three
    watertight: bool  # whether penetration could be measured

    def to_json(self) -> dict:
        return asdict(self)


def true_mesh_score(hand, mesh: trimesh.Trimesh, T_world_palm: torch.Tensor, q: torch.Tensor,
                    contacts: np.ndarray, *, mu: float = 0.5, n_edges: int = 8,
                    torsion: float | None = 0.005) -> TrueMeshScore:
    """Residual, penetration and Q of one hand grasp (``T_world_palm (1, 4, 4)``, ``q (1, n_act)``, pad
    ``contacts (K, 3)``) against a true mesh."""
    cp, dist, tri = trimesh.proximity.closest_point(mesh, np.asarray(contacts, dtype=float))
    samples = hand.collision_samples(q, T_world_palm, limits="ignore")[0].detach().numpy()
    inside = mesh.contains(samples) if mesh.is_watertight else np.zeros(len(samples), dtype=bool)
    pen = 0.0
    if inside.any():
        _, d_in, _ = trimesh.proximity.closest_point(mesh, samples[inside])
        pen = float(d_in.max())
    z = mesh.center_mass if mesh.is_watertight else mesh.bounds.mean(axis=0)
    rho = float(np.linalg.norm(mesh.vertices - z, axis=1).max())
    g = Grasp(torch.from_numpy(cp), torch.from_numpy(mesh.face_normals[tri].copy()), torch.from_numpy(np.asarray(z)),
              torque_radius=rho)
    Q = float(l1_quality(g, mu=mu, n_edges=n_edges, torsion=torsion))
    return TrueMeshScore(float(dist.max()), pen, Q, bool(succeeded(Q, dist.max(), pen)), bool(mesh.is_watertight))
