"""When a grasp counts as a success, and how a grasp is scored against the true object.

**On a surface** (the estimate the optimiser saw, or any implicit surface): a grasp succeeds when its pad
contacts are force closed (L1 quality Q > 0), every contact lies within :data:`SUCCESS_RESIDUAL` of the
surface and no hand collision sample is deeper than :data:`SUCCESS_PENETRATION` inside it
(:func:`succeeded`).

**On the true mesh** (:func:`true_mesh_score`, where the object is known: built-in objects and mesh files):
the same rule, measured against the mesh — the contacts' distance to the mesh, the deepest collision sample
inside it, and Q with the contacts moved to their closest mesh points, the mesh's face normals there, its
centre of mass and radius. What is inside an open (not watertight) mesh is decided on a repaired copy or by
the generalized winding number (:class:`TrueMeshScore`); where neither defines an inside, the penetration is
reported as not measured (``None``) and the grasp does not succeed.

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
           "TrueMeshScore", "best_candidate", "check_graspable", "succeeded", "true_mesh_score"]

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


def best_candidate(quality, residual, penetration, p_force_closure=None) -> tuple[int, np.ndarray]:
    """The best of a batch of grasps: the successful ones first (:func:`succeeded`), then (given) the highest
    estimated probability of force closure over the GP's posterior, then the highest Q.

    Returns:
        ``(index, ok)``: the chosen grasp's index and the elementwise success rule.
    """
    ok = succeeded(quality, residual, penetration)
    q = np.asarray(quality, dtype=float)
    p = np.zeros_like(q) if p_force_closure is None else np.asarray(p_force_closure, dtype=float)
    keys = list(zip(ok, p, q))
    return max(range(len(keys)), key=lambda i: keys[i]), ok


@dataclass(frozen=True)
class TrueMeshScore:
    """A grasp scored against the true mesh (metres).

    Attributes:
        residual_m: largest distance of a pad contact to the mesh.
        penetration_m: deepest hand collision sample inside the object: its distance to the surface of the
            solid named by ``penetration_measured_on``. ``None`` when no inside could be decided (never a
            silent 0).
        quality: Q at the contacts' closest mesh points, with the mesh's face normals there and the centre of
            mass of the same solid (the bounding-box centre when there is none).
        success: :func:`succeeded` on ``quality``, ``residual_m`` and ``penetration_m``; ``False`` whenever
            ``penetration_m`` is ``None`` (an unmeasured penetration does not pass).
        watertight: whether the mesh itself is watertight.
        penetration_measured_on: how the inside was decided, the first of these that applies:

            * ``"mesh"`` — the mesh is watertight: ``mesh.contains``, its centre of mass;
            * ``"repaired mesh"`` — :func:`trimesh.repair.fill_holes` with fans made a watertight copy:
              the same on the copy, the depth to the copy's surface (the caps included). Triangle and quad
              holes are filled exactly, larger ones by a fan from one of their corners: exact for a convex
              hole such as the missing lid of a can, whose interior then counts as inside; a strongly
              non-convex hole's fan overlaps itself and the inside near that hole may be wrong;
            * ``"winding number"`` — no watertight copy (a broken boundary): a point is inside where the
              generalized winding number of the mesh's faces, w(p) = Σ Ω_f(p) / 4π (Ω_f the signed solid
              angle of face f seen from p; Jacobson et al. 2013), has |w| > 1/2. For a closed surface w is
              1 inside and 0 outside; a hole lowers w only near it (a can without its lid: w = 0.89 at its
              centre), and for a planar hole the level w = 1/2 is the hole's plane, so this agrees with
              the fan above. The depth is the distance to the mesh's faces (near a hole: to the faces
              around it, more than to the missing surface); the centre of mass is that of the cells of a
              16³ grid over the bounding box that are inside. Summed face by face, so only for meshes with
              (4,096 + hand samples) × faces ≤ 2·10⁷;
            * ``None`` — none of these applies (a flat mesh, one that encloses no grid cell, or one too
              large for the winding number): the penetration is not measured.

            An open mesh is read as the surface of a solid with holes (a scan that missed part of the
            object), not as a thin shell: a thin-walled object needs a closed mesh with its wall.
    """

    residual_m: float
    penetration_m: float | None
    quality: float
    success: bool
    watertight: bool
    penetration_measured_on: str | None = "mesh"

    def to_json(self) -> dict:
        return asdict(self)


#: grid cells per axis over the bounding box for the centre of mass of a winding-number solid
_WINDING_GRID = 16
#: most (query point, face) pairs the winding number is summed over (a few seconds)
_WINDING_BUDGET = 20_000_000


def _winding_number(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Generalized winding number of a triangle soup at ``points (N, 3)``; ``triangles (F, 3, 3)``.

    w(p) = Σ_f Ω_f(p) / 4π with the signed solid angle of triangle (a, b, c) seen from p (Van Oosterom and
    Strackee): tan(Ω / 2) = a·(b × c) / (|a||b||c| + (a·b)|c| + (b·c)|a| + (c·a)|b|), a, b, c the corners
    relative to p. 1 inside a closed outward-oriented surface, 0 outside, −1 inside an inward-oriented one.
    Returns ``(N,)``.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    tri = np.asarray(triangles, dtype=float).reshape(-1, 3, 3)
    out = np.zeros(len(p))
    chunk = max(1, 400_000 // max(1, len(tri)))
    for i in range(0, len(p), chunk):
        r = tri[None] - p[i : i + chunk, None, None, :]  # (n, F, 3 corners, 3)
        a, b, c = r[:, :, 0], r[:, :, 1], r[:, :, 2]
        la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
        det = np.einsum("nfk,nfk->nf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("nfk,nfk->nf", a, b) * lc + np.einsum("nfk,nfk->nf", b, c) * la
               + np.einsum("nfk,nfk->nf", c, a) * lb)
        out[i : i + chunk] = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)
    return out


def _inside_open(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """``|w| > 1/2`` for ``points (N, 3)``; points outside the mesh's bounding box are outside."""
    lo, hi = mesh.bounds
    inside = np.zeros(len(points), dtype=bool)
    box = np.all((points >= lo) & (points <= hi), axis=1)
    if box.any():
        inside[box] = np.abs(_winding_number(points[box], mesh.triangles)) > 0.5
    return inside


def _solid(mesh: trimesh.Trimesh, n_points: int) -> tuple[str | None, trimesh.Trimesh, np.ndarray | None]:
    """``(how, surface, centre of mass)``: what decides the inside of ``mesh`` for ``n_points`` queries
    (:class:`TrueMeshScore`), the surface whose distance is the depth, the solid's centre of mass (``None``
    without a solid)."""
    if mesh.is_watertight:
        return "mesh", mesh, np.asarray(mesh.center_mass, dtype=float)
    repaired = mesh.copy()
    trimesh.repair.fill_holes(repaired, use_fan=True)
    if repaired.is_watertight and abs(repaired.volume) > 0:
        return "repaired mesh", repaired, np.asarray(repaired.center_mass, dtype=float)
    lo, hi = mesh.bounds
    n = _WINDING_GRID
    if (n**3 + n_points) * len(mesh.faces) > _WINDING_BUDGET:
        return None, mesh, None  # too large to sum the solid angles face by face
    if not np.all(hi - lo > 1e-6 * max(float((hi - lo).max()), 1e-12)):
        return None, mesh, None  # flat: no volume to be inside
    axes = [lo[k] + (np.arange(n) + 0.5) * (hi[k] - lo[k]) / n for k in range(3)]
    cells = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = _inside_open(mesh, cells)
    if not inside.any():
        return None, mesh, None
    return "winding number", mesh, cells[inside].mean(axis=0)


def true_mesh_score(hand, mesh: trimesh.Trimesh, T_world_palm: torch.Tensor, q: torch.Tensor,
                    contacts: np.ndarray, *, mu: float = 0.5, n_edges: int = 8,
                    torsion: float | None = 0.005) -> TrueMeshScore:
    """Residual, penetration and Q of one hand grasp (``T_world_palm (1, 4, 4)``, ``q (1, n_act)``, pad
    ``contacts (K, 3)``) against a true mesh (world frame, metres; open meshes as in :class:`TrueMeshScore`)."""
    cp, dist, tri = trimesh.proximity.closest_point(mesh, np.asarray(contacts, dtype=float))
    samples = hand.collision_samples(q, T_world_palm, limits="ignore")[0].detach().numpy()
    how, surface, com = _solid(mesh, len(samples))
    pen: float | None = None
    if how is not None:
        inside = surface.contains(samples) if how != "winding number" else _inside_open(mesh, samples)
        pen = 0.0
        if inside.any():
            _, d_in, _ = trimesh.proximity.closest_point(surface, samples[inside])
            pen = float(d_in.max())
    z = com if com is not None else mesh.bounds.mean(axis=0)
    rho = float(np.linalg.norm(mesh.vertices - z, axis=1).max())
    g = Grasp(torch.from_numpy(cp), torch.from_numpy(mesh.face_normals[tri].copy()), torch.from_numpy(np.asarray(z)),
              torque_radius=rho)
    Q = float(l1_quality(g, mu=mu, n_edges=n_edges, torsion=torsion))
    ok = pen is not None and bool(succeeded(Q, dist.max(), pen))
    return TrueMeshScore(float(dist.max()), pen, Q, ok, bool(mesh.is_watertight), how)
