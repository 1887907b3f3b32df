"""Haptic touches: an approach ray that stops at first contact with the object.

A *touch sensor* is anything with the :class:`TouchSensor` interface: given the object mesh and K
approach rays it returns, per ray, whether it made contact, the contact point and the outward surface
normal there. :class:`ProbeTouch` is a point probe; the SDH finger-closing touch (hands issue) plugs in
through the same interface.

Choosing *which* rays to make is a separate concern (touch-selection strategies);
:func:`random_approach_rays` is the simplest: random directions on a sphere, aimed at a centre estimate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import trimesh

from graspmoduli._validation import as_points, as_positive_float
from graspmoduli.errors import DegenerateInputError, InvalidPointsError

__all__ = ["ProbeTouch", "TouchResult", "TouchSensor", "check_rays", "random_approach_rays"]


def check_rays(origins, directions, names: tuple[str, str] = ("origins", "directions")) -> tuple[np.ndarray, np.ndarray]:
    """Validate ``(K, 3)`` ray origins and directions; returns them with unit directions.

    Raises:
        InvalidPointsError: wrong or mismatched shapes, NaN/inf.
        DegenerateInputError: a zero direction.
    """
    o = as_points(origins, names[0]).numpy()
    d = as_points(directions, names[1]).numpy()
    if o.shape != d.shape:
        raise InvalidPointsError(f"{names[0]} and {names[1]} must have the same shape; received {o.shape} and {d.shape}")
    nrm = np.linalg.norm(d, axis=1, keepdims=True)
    if (nrm < 1e-12).any():
        raise DegenerateInputError(f"{int((nrm < 1e-12).sum())} approach directions have zero length")
    return o, d / nrm


@dataclass(frozen=True, eq=False)
class TouchResult:
    """Result of K touches.

    Attributes:
        hit: ``(K,)`` bool, whether each approach made contact.
        points: ``(K, 3)`` contact points (world, metres); NaN where ``hit`` is False.
        normals: ``(K, 3)`` outward unit surface normals at the contacts; NaN where no hit.
        origins, directions: ``(K, 3)`` the approach rays (directions unit length).
    """

    hit: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    origins: np.ndarray
    directions: np.ndarray

    @property
    def contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """``((H, 3), (H, 3))`` the points and normals of the H touches that hit."""
        return self.points[self.hit], self.normals[self.hit]


@runtime_checkable
class TouchSensor(Protocol):
    """Anything that can execute approach rays against a mesh."""

    def touch(self, mesh: trimesh.Trimesh, origins: np.ndarray, directions: np.ndarray) -> TouchResult:
        """Execute ``(K, 3)`` approach rays; see :class:`TouchResult`."""


@dataclass(frozen=True)
class ProbeTouch:
    """A point probe moving along each approach ray until first contact.

    Attributes:
        max_travel: the probe gives up after this distance (metres) without contact.
        noise_std: Gaussian noise (metres) added to the contact position (0 = exact).
    """

    max_travel: float = 1.0
    noise_std: float = 0.0

    def touch(self, mesh: trimesh.Trimesh, origins: np.ndarray, directions: np.ndarray,
              seed: int | np.random.Generator | None = 0) -> TouchResult:
        """Execute the touches.

        Args:
            mesh: the object, world frame.
            origins: ``(K, 3)`` start points of the approach, metres.
            directions: ``(K, 3)`` approach directions (normalised here).
            seed: for the contact noise.
        """
        o, d = check_rays(origins, directions)
        K = o.shape[0]
        hit = np.zeros(K, dtype=bool)
        pts = np.full((K, 3), np.nan)
        nrms = np.full((K, 3), np.nan)
        locs, ridx, tri = mesh.ray.intersects_location(o, d, multiple_hits=False)
        if len(ridx):
            travel = np.einsum("ij,ij->i", locs - o[ridx], d[ridx])
            ok = (travel >= 0) & (travel <= as_positive_float(self.max_travel, "max_travel"))
            ridx, locs, tri = ridx[ok], locs[ok], tri[ok]
            hit[ridx] = True
            pts[ridx] = locs
            nrms[ridx] = mesh.face_normals[tri]
            if self.noise_std > 0:
                rng = np.random.default_rng(seed)
                pts[ridx] += rng.normal(0.0, self.noise_std, size=locs.shape)
        return TouchResult(hit=hit, points=pts, normals=nrms, origins=o, directions=d)

    def reach(self, mesh: trimesh.Trimesh, targets: np.ndarray, approach: np.ndarray, *, standoff: float = 0.1,
              seed: int | np.random.Generator | None = 0) -> TouchResult:
        """Touch towards points to reach: start ``standoff`` metres before each target along its approach
        direction and move along it until first contact (which may come before the target if something
        is in the way, or after it if the target lies off the surface).

        Args:
            targets: ``(K, 3)`` points to reach, world frame.
            approach: ``(K, 3)`` approach directions (e.g. minus an estimated outward normal).
        """
        t, a = check_rays(targets, approach, names=("targets", "approach"))
        return self.touch(mesh, t - as_positive_float(standoff, "standoff") * a, a, seed=seed)


def random_approach_rays(center: np.ndarray, standoff: float, k: int,
                         seed: int | np.random.Generator | None = 0,
                         min_elevation_deg: float = -10.0) -> tuple[np.ndarray, np.ndarray]:
    """K approach rays from random directions on a sphere, aimed at ``center``.

    Directions below ``min_elevation_deg`` (under the table) are not drawn.

    Args:
        center: ``(3,)`` aim point, e.g. the centre of the visual cloud's bounding box.
        standoff: start distance from ``center``, metres (outside the object).
        k: number of rays.
        seed: seed or generator.

    Returns:
        ``(origins (k, 3), directions (k, 3))``.
    """
    rng = np.random.default_rng(seed)
    c = np.asarray(center, dtype=float).reshape(3)
    zmin = np.sin(np.radians(min_elevation_deg))
    u = rng.uniform(zmin, 1.0, size=k)  # uniform on the sphere cap above the elevation limit
    phi = rng.uniform(0.0, 2 * np.pi, size=k)
    s = np.sqrt(1 - u**2)
    out = np.column_stack([s * np.cos(phi), s * np.sin(phi), u])
    return c + standoff * out, -out
