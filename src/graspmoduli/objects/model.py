"""The :class:`ObjectModel` value type: a ground-truth object as a watertight mesh in the world frame."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

__all__ = ["ObjectModel"]


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """An object with known ground truth.

    Attributes:
        name: the built-in family name (``"box"``) or the mesh file's stem.
        mesh: triangle mesh in the **world frame, metres**. Built-in objects stand on the table plane
            z = 0, centred on the z axis.
        params: the size parameters the object was made with (metres), for the record.
        source: ``"builtin"`` or the path of the mesh file.
    """

    name: str
    mesh: trimesh.Trimesh
    params: dict[str, Any] = field(default_factory=dict)
    source: str = "builtin"

    @property
    def centroid(self) -> np.ndarray:
        """``(3,)`` centre of mass of the solid (uniform density), metres, world frame."""
        if self.mesh.is_watertight and self.mesh.volume > 0:
            return np.asarray(self.mesh.center_mass, dtype=float)
        return np.asarray(self.mesh.bounds.mean(axis=0), dtype=float)

    @property
    def extent(self) -> np.ndarray:
        """``(3,)`` side lengths of the axis-aligned bounding box, metres."""
        return np.asarray(self.mesh.extents, dtype=float)

    @property
    def radius(self) -> float:
        """Largest distance from :attr:`centroid` to a vertex, metres (GraspIt!'s ``maxRadius``)."""
        return float(np.linalg.norm(self.mesh.vertices - self.centroid, axis=1).max())

    def __repr__(self) -> str:
        ext = ", ".join(f"{e * 1000:.0f}" for e in self.extent)
        return f"ObjectModel(name={self.name!r}, extent_mm=({ext}), faces={len(self.mesh.faces)})"
