"""A shape distance computable from what the robot has: the occupancy of the GP mean on a fixed grid.

The embedding of an estimated surface is the set of cells of a fixed object-centred grid where the GP
mean is negative (inside), on a cube of side :data:`SIDE` standing on the table, centred on the occupied
cells' centroid. Two shapes' distance is the volume of their symmetric difference (cm³), minimised over
rotations of one of them about the vertical axis (:data:`YAWS` steps): objects lie on the table at any yaw,
and the grasp of the nearest prototype is carried over rotated by the yaw that matches best
(:func:`alignment`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["CELLS", "SIDE", "YAWS", "Embedding", "alignment", "distances", "embed", "yaw_matrix"]

#: the grid's cells per axis and its side (metres): 40 cells of 7.5 mm; larger than any SDH object
CELLS, SIDE = 40, 0.30
#: rotations about the vertical axis tried when two shapes are compared (every 15 degrees)
YAWS = 24


def yaw_matrix(yaw: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``yaw`` radians about the vertical (z) axis."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _offsets() -> np.ndarray:
    """``(CELLS³, 3)`` cell centres relative to the grid's origin (centre of its floor)."""
    h = SIDE / CELLS
    xy = (np.arange(CELLS) + 0.5) * h - SIDE / 2
    z = (np.arange(CELLS) + 0.5) * h
    g = np.stack(np.meshgrid(xy, xy, z, indexing="ij"), axis=-1)
    return g.reshape(-1, 3)


@dataclass(frozen=True, eq=False)
class Embedding:
    """The occupancy of one estimated shape at every yaw.

    Attributes:
        origin: ``(3,)`` world point the grid stands on (occupied centroid in x, y; the table in z).
        bits: ``(YAWS, CELLS³ / 8)`` uint8, the packed occupancy of the shape rotated by ``-2π j / YAWS``
            (row 0: as it stands); :func:`distances` compares a row 0 with every row of another.
        extent: ``(3,)`` occupied extent (metres: the smallest horizontal bounding box of the occupied cells over
            the yaws, its sides sorted, then the height): the bounding-box shape descriptor of the baseline.
    """

    origin: np.ndarray
    bits: np.ndarray
    extent: np.ndarray

    def occupancy(self, j: int = 0) -> np.ndarray:
        """``(CELLS³,)`` bool occupancy at yaw row ``j``."""
        return np.unpackbits(self.bits[j])[: CELLS**3].astype(bool)

    @property
    def volume_cm3(self) -> float:
        return float(self.occupancy().sum()) * (SIDE / CELLS * 100) ** 3


def _inside(surface, points: np.ndarray) -> np.ndarray:
    out = np.empty(len(points), dtype=bool)
    with torch.no_grad():
        for i in range(0, len(points), 32768):
            x = torch.as_tensor(points[i : i + 32768], dtype=torch.float64)
            out[i : i + 32768] = (surface.value(x) < 0).numpy()
    return out


def embed(surface, observed: np.ndarray, table_height: float | None = None, *, yaws: int = YAWS) -> Embedding:
    """The :class:`Embedding` of ``surface`` (an implicit surface, negative inside) seen as ``observed`` points.

    The grid is first centred on the observed points' bounding box (x, y), then re-centred on the occupied
    cells' centroid; its floor is the table (or the lowest observed point). The mean is evaluated once, on a
    grid wide enough for every rotation (√2 × the side, same cells); each yaw row looks its cells up there
    (nearest cell). ``yaws = 1`` computes row 0 only.
    """
    observed = np.asarray(observed, dtype=float)
    z0 = float(observed[:, 2].min()) if table_height is None else float(table_height)
    h = SIDE / CELLS
    g = _offsets()
    origin = np.array([*(observed[:, :2].min(axis=0) + observed[:, :2].max(axis=0)) / 2, z0])
    occ = _inside(surface, g + origin)
    if occ.any():
        origin = origin + np.array([*g[occ, :2].mean(axis=0), 0.0])
    n = 2 * math.ceil(CELLS * math.sqrt(2) / 2) + 2  # the wide grid's cells across (even: centres align)
    if yaws > 1:
        xy = (np.arange(n) - n / 2 + 0.5) * h
        wide = np.stack(np.meshgrid(xy, xy, (np.arange(CELLS) + 0.5) * h, indexing="ij"), axis=-1).reshape(-1, 3)
        occ_wide = _inside(surface, wide + origin).reshape(n, n, CELLS)
        iz = np.tile(np.arange(CELLS), CELLS * CELLS)
    rows, best = [], None
    for j in range(yaws):
        if j == 0:
            occ = occ0 = _inside(surface, g + origin)
        else:
            r = g @ yaw_matrix(-2 * math.pi * j / YAWS).T
            ij = np.clip(np.floor(r[:, :2] / h + n / 2).astype(int), 0, n - 1)
            occ = occ_wide[ij[:, 0], ij[:, 1], iz]
        rows.append(np.packbits(occ))
        if occ.any():  # the extent: the smallest horizontal bounding box over the yaws, then the height
            e = g[occ].max(axis=0) - g[occ].min(axis=0) + h
            if best is None or e[0] * e[1] < best[0] * best[1]:
                best = e
    extent = np.zeros(3) if best is None else np.array(
        [*sorted(best[:2], reverse=True), g[occ0, 2].max() + h / 2 if occ0.any() else best[2]])
    return Embedding(origin, np.stack(rows), extent)


def distances(queries: list[Embedding], protos: list[Embedding]) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric-difference volumes (cm³) between each query as it stands and each prototype at its best yaw.

    Returns:
        ``(D (Q, P), yaw_index (Q, P))``: the distance and the prototype's yaw row that achieves it (rotate the
        prototype by ``2π j / YAWS`` about its origin to match the query).
    """
    cell = (SIDE / CELLS * 100) ** 3
    A = np.stack([q.occupancy(0) for q in queries]).astype(np.float32)  # (Q, n)
    na = A.sum(axis=1)
    D = np.full((len(queries), len(protos)), np.inf)
    J = np.zeros((len(queries), len(protos)), dtype=int)
    for p, e in enumerate(protos):
        B = np.unpackbits(e.bits, axis=1)[:, : CELLS**3].astype(np.float32)  # (yaws, n)
        d = na[:, None] + B.sum(axis=1)[None, :] - 2 * A @ B.T  # |A xor B| = |A| + |B| - 2 A.B
        J[:, p] = d.argmin(axis=1)
        D[:, p] = d.min(axis=1) * cell
    return D, J


def alignment(proto: Embedding, query: Embedding, j: int) -> np.ndarray:
    """``(4, 4)`` world transform that carries the prototype onto the query: rotate it by ``2π j / YAWS`` about
    the vertical through its origin, then move its origin onto the query's."""
    T = np.eye(4)
    R = yaw_matrix(2 * math.pi * j / YAWS)
    T[:3, :3] = R
    T[:3, 3] = query.origin - R @ proto.origin
    return T
