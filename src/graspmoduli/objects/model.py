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
        placement: how the mesh was put in the world (:func:`~graspmoduli.objects.load_mesh`: ``pose``,
            ``T_world_file``, ``table_height``); ``None`` for built-in objects, which are made standing on the
            table.
    """

    name: str
    mesh: trimesh.Trimesh
    params: dict[str, Any] = field(default_factory=dict)
    source: str = "builtin"
    placement: dict[str, Any] | None = None

    @property
    def table_height(self) -> float | None:
        """z of the table plane the object stands on and the hand must stay above (``None``: no table)."""
        return 0.0 if self.placement is None else self.placement.get("table_height", 0.0)

    def placement_json(self) -> dict[str, Any]:
        """The placement as written into ``metrics.json``."""
        if self.placement is None:
            return {"pose": "built-in (made standing on the table)", "table_height": 0.0,
                    "bounds_m": np.asarray(self.mesh.bounds).round(6).tolist()}
        return dict(self.placement)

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
