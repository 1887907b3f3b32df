"""Loading mesh files (OBJ, STL, PLY, GLB, OFF) into :class:`ObjectModel` with quality checks.

A mesh that cannot represent a solid is never used silently:

* empty files, meshes without faces or with non-finite vertices raise :class:`~graspmoduli.errors.MeshError`;
* degenerate (zero-area) and duplicate faces are removed with a
  :class:`~graspmoduli.errors.MeshQualityWarning` saying how many;
* a mesh that is not watertight after merging coincident vertices gets a ``MeshQualityWarning``: its
  inside/outside is undefined, so volume, centre of mass and inside tests are approximations;
* inconsistent face winding is repaired (outward normals) with a warning;
* a size that is probably a unit error (a bounding box of 100 m or more, or under 1 cm) raises
  :class:`~graspmoduli.errors.MeshUnitsError` naming the ``scale`` that fixes it.

**Placement.** A mesh arrives in its own frame (scans are often centred on their middle, half below the
table). :func:`load_mesh` places it explicitly (``pose``) and records how in :attr:`ObjectModel.placement`:

* ``"table"`` (default): the orientation as in the file, moved so that its lowest point rests on the table
  plane z = 0 and its bounding box is centred on the z axis — where the camera looks and the planner's table is;
* ``"stable"``: turned into its most probable resting pose on a plane first (trimesh's quasi-static
  ``compute_stable_poses``), then placed like ``"table"``;
* ``"as-is"``: the file's frame unchanged. With a table (``table=True``) a mesh that reaches more than 1 mm
  below z = 0 is refused (it would cut through the table the planner keeps the hand above).

``table=False`` places the object the same way but without a table: the planner then lets the hand pass
below z = 0.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import trimesh

from graspmoduli._validation import as_positive_float
from graspmoduli.errors import InvalidArgumentError, MeshError, MeshQualityWarning, MeshUnitsError
from graspmoduli.objects.model import ObjectModel

__all__ = ["MESH_SUFFIXES", "PLACEMENTS", "SIZE_LIMITS", "check_mesh", "check_units", "load_mesh", "place_mesh"]

MESH_SUFFIXES = frozenset({".obj", ".stl", ".ply", ".glb", ".gltf", ".off"})
#: the ways :func:`load_mesh` places a mesh in the world (module docstring)
PLACEMENTS = ("table", "stable", "as-is")
#: (smallest, largest) bounding-box size in metres below / above which a mesh's units are probably wrong
SIZE_LIMITS = (0.01, 100.0)
#: how far (m) an ``"as-is"`` mesh may reach below the table plane
TABLE_TOLERANCE = 0.001


def check_units(mesh: trimesh.Trimesh, *, label: str = "mesh", scale: float = 1.0) -> None:
    """Raise :class:`MeshUnitsError` if the mesh's largest extent is outside :data:`SIZE_LIMITS`, naming the
    scale that brings it to a graspable size (0.001 for millimetres, 0.01 for centimetres, ...)."""
    size = float(np.max(mesh.extents))
    if SIZE_LIMITS[0] <= size < SIZE_LIMITS[1]:
        return
    # the power of ten that brings the largest extent nearest 0.1 m (a hand-sized object)
    fix = 10.0 ** round(np.log10(0.1 / size)) if size > 0 else 1.0
    unit = {0.001: " (millimetres?)", 0.01: " (centimetres?)"}.get(round(fix, 6), "")
    raise MeshUnitsError(
        f"{label} is {size:.4g} m across{' with --scale ' + format(scale, 'g') if scale != 1.0 else ''}: probably "
        f"not metres{unit}; pass --scale {fix * scale:g} (scale={fix * scale:g}) to load it at {size * fix:.3g} m")


def place_mesh(mesh: trimesh.Trimesh, pose: str = "table", *, table: bool = True,
               label: str = "mesh") -> tuple[trimesh.Trimesh, dict]:
    """Place a mesh in the world (module docstring); returns the placed copy and the placement record
    (``pose``, ``T_world_file`` the 4 x 4 transform applied, ``table_height`` 0.0 or None)."""
    if pose not in PLACEMENTS:
        raise InvalidArgumentError(f"pose must be one of {', '.join(PLACEMENTS)}; received {pose!r}")
    mesh = mesh.copy()
    T = np.eye(4)
    if pose == "stable":
        poses, probs = trimesh.poses.compute_stable_poses(mesh, n_samples=1)
        if len(poses):
            T = np.asarray(poses[int(np.argmax(probs))], dtype=float)
            mesh.apply_transform(T)
    if pose in ("table", "stable"):
        lo, hi = mesh.bounds
        shift = np.eye(4)
        shift[:3, 3] = [-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]]
        mesh.apply_transform(shift)
        T = shift @ T
    elif table and mesh.bounds[0, 2] < -TABLE_TOLERANCE:
        raise MeshError(
            f"{label} reaches {-mesh.bounds[0, 2] * 1000:.0f} mm below the table plane z = 0 in its own frame; "
            "place it on the table (--pose table or stable) or plan without a table (--no-table)")
    record = {"pose": pose, "T_world_file": T.round(12).tolist(), "table_height": 0.0 if table else None,
              "bounds_m": mesh.bounds.round(6).tolist()}
    return mesh, record


def load_mesh(path: str | Path, *, scale: float = 1.0, name: str | None = None, pose: str = "table",
              table: bool = True) -> ObjectModel:
    """Load a mesh file as an object in the world frame, placed on the table.

    Args:
        path: a mesh file. A scene with several geometries (GLB) is concatenated into one mesh.
        scale: factor applied to the coordinates, e.g. 0.001 for millimetres to metres.
        name: the object's name (default: the file stem).
        pose: ``"table"`` (default), ``"stable"`` or ``"as-is"`` (module docstring).
        table: whether the object stands on a table plane z = 0 the hand must stay above.

    Returns:
        An :class:`ObjectModel` with ``source`` set to the path and ``placement`` the placement applied.

    Raises:
        MeshError: the file is missing, unreadable, empty, or has non-finite vertices; an ``"as-is"`` mesh
            below the table.
        MeshUnitsError: a size that is probably a unit error (:func:`check_units`).
    """
    path = Path(path)
    scale = as_positive_float(scale, "scale")
    if not path.is_file():
        raise MeshError(f"mesh file not found: {str(path)!r}")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise MeshError(
            f"unsupported mesh format {path.suffix!r} for {str(path)!r}; expected one of {sorted(MESH_SUFFIXES)}"
        )
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds on corrupt files
        raise MeshError(f"could not read mesh {str(path)!r}: {type(exc).__name__}: {exc}") from exc
    if not isinstance(loaded, trimesh.Trimesh):
        raise MeshError(f"{str(path)!r} holds no triangle mesh (got {type(loaded).__name__})")
    mesh = check_mesh(loaded, label=str(path))
    if scale != 1.0:
        mesh.apply_scale(scale)
    check_units(mesh, label=str(path), scale=scale)
    mesh, placement = place_mesh(mesh, pose, table=table, label=str(path))
    return ObjectModel(name=name or path.stem, mesh=mesh, params={"scale": scale}, source=str(path),
                       placement={**placement, "scale": scale})


def check_mesh(mesh: trimesh.Trimesh, *, label: str = "mesh") -> trimesh.Trimesh:
    """Validate and clean a mesh; returns a cleaned copy.

    Raises:
        MeshError: no vertices/faces, or non-finite vertices.

    Warns:
        MeshQualityWarning: removed degenerate/duplicate faces, repaired winding, or not watertight.
    """
    if mesh.vertices is None or len(mesh.vertices) == 0 or mesh.faces is None or len(mesh.faces) == 0:
        raise MeshError(
            f"{label} is empty: expected at least 1 face, received {len(mesh.vertices)} vertices and "
            f"{len(mesh.faces)} faces"
        )
    v = np.asarray(mesh.vertices, dtype=float)
    if not np.isfinite(v).all():
        bad = int((~np.isfinite(v).all(axis=1)).sum())
        raise MeshError(f"{label} has {bad} vertices with NaN or inf coordinates")
    mesh = mesh.copy()
    mesh.merge_vertices()
    n0 = len(mesh.faces)
    keep = mesh.nondegenerate_faces(height=1e-12) & (mesh.area_faces > 1e-16)
    if not keep.all():
        mesh.update_faces(keep)
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    removed = n0 - len(mesh.faces)
    if removed:
        warnings.warn(f"{label}: removed {removed} degenerate or duplicate faces of {n0}", MeshQualityWarning,
                      stacklevel=3)
    if len(mesh.faces) == 0:
        raise MeshError(f"{label} has only degenerate faces ({n0} faces, all of zero area)")
    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
        warnings.warn(f"{label}: face winding was inconsistent and has been repaired", MeshQualityWarning,
                      stacklevel=3)
    if mesh.is_watertight:
        if mesh.volume < 0:
            mesh.invert()
    else:
        warnings.warn(
            f"{label} is not watertight ({len(mesh.faces)} faces, {int(len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)))} "
            "open edges): inside/outside, volume and centre of mass are approximate",
            MeshQualityWarning,
            stacklevel=3,
        )
    return mesh
