"""Loading mesh files (OBJ, STL, PLY, GLB, OFF) into :class:`ObjectModel` with quality checks.

A mesh that cannot represent a solid is never used silently:

* empty files, meshes without faces or with non-finite vertices raise :class:`~graspmoduli.errors.MeshError`;
* degenerate (zero-area) and duplicate faces are removed with a
  :class:`~graspmoduli.errors.MeshQualityWarning` saying how many;
* a mesh that is not watertight after merging coincident vertices gets a ``MeshQualityWarning``: its
  inside/outside is undefined, so volume, centre of mass and inside tests are approximations;
* inconsistent face winding is repaired (outward normals) with a warning.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import trimesh

from graspmoduli._validation import as_positive_float
from graspmoduli.errors import MeshError, MeshQualityWarning
from graspmoduli.objects.model import ObjectModel

__all__ = ["MESH_SUFFIXES", "check_mesh", "load_mesh"]

MESH_SUFFIXES = frozenset({".obj", ".stl", ".ply", ".glb", ".gltf", ".off"})


def load_mesh(path: str | Path, *, scale: float = 1.0, name: str | None = None) -> ObjectModel:
    """Load a mesh file as an object in the world frame.

    Args:
        path: a mesh file. A scene with several geometries (GLB) is concatenated into one mesh.
        scale: factor applied to the coordinates, e.g. 0.001 for millimetres to metres.
        name: the object's name (default: the file stem).

    Returns:
        An :class:`ObjectModel` with ``source`` set to the path.

    Raises:
        MeshError: the file is missing, unreadable, empty, or has non-finite vertices.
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
    return ObjectModel(name=name or path.stem, mesh=mesh, params={"scale": scale}, source=str(path))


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
