"""Zero level sets of implicit surfaces by marching cubes (scikit-image), as world-frame meshes.

:func:`extract_level_set` samples the surface's value on a regular grid over its model cube (or given
bounds) and runs ``skimage.measure.marching_cubes``. The triangles are oriented so that their normals
point outward (toward increasing value, i.e. along ∇f, f < 0 inside).

Narrow band: with ``narrow_band=True`` the value is first computed on a grid ``band_factor`` times
coarser; only fine grid points inside coarse cells that contain (or neighbour) a sign change or a small
|value| are then evaluated exactly; the rest take the trilinear interpolation of the coarse grid, which
has the right sign there. On smooth GP means this gives the same mesh as the dense grid (tested) at a
fraction of the evaluations.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
import trimesh
from scipy import ndimage
from skimage import measure

from graspmoduli.errors import EmptyLevelSetError, InvalidArgumentError

__all__ = ["LevelSet", "extract_level_set", "grid_points"]


@dataclass(frozen=True, eq=False)
class LevelSet:
    """A level set and how it was computed.

    Attributes:
        mesh: triangle mesh in world coordinates (metres), outward-oriented.
        values: ``(n, n, n)`` grid of implicit values (exact in the band, interpolated elsewhere).
        bounds: ``(2, 3)`` world-frame grid corners.
        n_evaluated: how many grid points were evaluated exactly.
    """

    mesh: trimesh.Trimesh
    values: np.ndarray
    bounds: np.ndarray
    n_evaluated: int


def grid_points(bounds: np.ndarray, resolution: int) -> torch.Tensor:
    """``(n, n, n, 3)`` world points of a regular grid over ``bounds`` (``(2, 3)``), float64, 'ij' order."""
    axes = [torch.linspace(float(bounds[0, i]), float(bounds[1, i]), resolution, dtype=torch.float64) for i in range(3)]
    return torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1)


def _evaluate(fn: Callable[[torch.Tensor], torch.Tensor], pts: torch.Tensor) -> np.ndarray:
    return fn(pts.reshape(-1, 3)).reshape(pts.shape[:-1]).detach().cpu().numpy()


def extract_level_set(
    surface,
    *,
    resolution: int = 64,
    bounds: np.ndarray | None = None,
    level: float = 0.0,
    narrow_band: bool = True,
    band_factor: int = 4,
    value_fn: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> LevelSet:
    """Extract {value = level} as a mesh.

    Args:
        surface: an :class:`~graspmoduli.surfaces.ImplicitSurface` (its ``frame`` gives default bounds).
        resolution: grid points per axis (>= 8).
        bounds: ``(2, 3)`` world-frame box (default: the model cube).
        level: the iso-value.
        narrow_band: evaluate exactly only near the level set (see the module docstring).
        band_factor: coarse-to-fine factor of the narrow band.
        value_fn: evaluate this instead of ``surface.value`` (e.g. a path at some t).

    Raises:
        EmptyLevelSetError: the value does not cross ``level`` on the grid.
    """
    if int(resolution) != resolution or resolution < 8:
        raise InvalidArgumentError(f"resolution must be an integer >= 8; received {resolution!r}")
    fn = value_fn or surface.value
    b = np.asarray(surface.frame.bounds_world() if bounds is None else bounds, dtype=float)
    if b.shape != (2, 3) or not (b[1] > b[0]).all():
        raise InvalidArgumentError(f"bounds must be (2, 3) with upper > lower; received {b.tolist()}")
    n = int(resolution)
    fine = grid_points(b, n)
    coarse_n = (n - 1) // band_factor + 1 if narrow_band else 0
    if narrow_band and coarse_n >= 5 and (n - 1) % band_factor == 0:
        coarse = fine[::band_factor, ::band_factor, ::band_factor]
        vc = _evaluate(fn, coarse)
        vt = torch.from_numpy(vc)[None, None]
        values = F.interpolate(vt, size=(n, n, n), mode="trilinear", align_corners=True)[0, 0].numpy()
        # coarse cells with a sign change (or a small |value|) and their neighbours form the band
        s = vc - level
        stack = np.stack([s[i : s.shape[0] - 1 + i, j : s.shape[1] - 1 + j, k : s.shape[2] - 1 + k]
                          for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        cell_min, cell_max = stack.min(axis=0), stack.max(axis=0)
        spread = float(np.abs(s).max()) or 1.0
        near = (cell_min <= 0) & (cell_max >= 0) | (np.minimum(np.abs(cell_min), np.abs(cell_max)) < 0.05 * spread)
        near = ndimage.binary_dilation(near, iterations=1)
        mask = np.zeros((n, n, n), dtype=bool)
        for idx in np.argwhere(near):
            lo = idx * band_factor
            hi = lo + band_factor + 1
            mask[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = True
        sel = torch.from_numpy(mask)
        if bool(sel.any()):
            values[mask] = fn(fine[sel]).detach().cpu().numpy()
        n_eval = int(mask.sum()) + coarse.shape[0] ** 3
    else:
        values = _evaluate(fn, fine)
        n_eval = n**3
    if not (values.min() < level < values.max()):
        raise EmptyLevelSetError(
            f"the implicit function does not cross {level} on the {n}^3 grid (range "
            f"{values.min():.4g}..{values.max():.4g}): no surface to extract"
        )
    spacing = (b[1] - b[0]) / (n - 1)
    verts, faces, _, _ = measure.marching_cubes(values, level=level, spacing=tuple(spacing))
    verts = verts + b[0]
    mesh = trimesh.Trimesh(vertices=verts, faces=faces, process=True)
    # marching cubes emits zero-area triangles where the surface passes through grid points; after
    # merging coincident vertices they are degenerate and would make the mesh look open
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    _orient_outward(mesh, fn)
    return LevelSet(mesh=mesh, values=values, bounds=b, n_evaluated=n_eval)


def _orient_outward(mesh: trimesh.Trimesh, fn: Callable[[torch.Tensor], torch.Tensor]) -> None:
    """Flip the faces if their normals point toward decreasing value (inward)."""
    if len(mesh.faces) == 0:
        return
    c = mesh.triangles_center
    nrm = mesh.face_normals
    h = 1e-3 * float(np.linalg.norm(mesh.extents))
    pick = np.linspace(0, len(c) - 1, min(len(c), 256)).astype(int)
    probe = torch.from_numpy(np.concatenate([c[pick] + h * nrm[pick], c[pick] - h * nrm[pick]]))
    v = fn(probe).detach().cpu().numpy()
    out, inn = v[: len(pick)], v[len(pick):]
    if np.mean(out > inn) < 0.5:
        mesh.invert()
