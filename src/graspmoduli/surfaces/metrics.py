"""Shape metrics between a reconstructed mesh and the ground truth, in world units (metres).

Definitions (stated once, used in every report):

* **Chamfer distance** — the *mean L2* (not squared) nearest-neighbour distance, averaged over both
  directions: ``CD = ½ (mean_{p∈P} d(p, Q) + mean_{q∈Q} d(q, P))`` where P and Q are ``n_samples``
  points sampled uniformly by area on each mesh and ``d`` is the distance to the nearest sample of the
  other set (a KD-tree). Metres.
* **F-score@τ** — ``2 P R / (P + R)`` with precision P = fraction of reconstructed samples within τ of
  the ground truth and recall R = fraction of ground-truth samples within τ of the reconstruction.
  τ defaults to 5 mm; 2 mm is reported too by the CLI.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from graspmoduli.errors import DegenerateInputError, InvalidArgumentError

__all__ = ["ShapeMetrics", "chamfer_distance", "fscore", "shape_metrics"]


@dataclass(frozen=True)
class ShapeMetrics:
    """Chamfer (m), F-scores at the given thresholds, and the two directional means (m)."""

    chamfer: float
    fscore: dict[float, float]
    accuracy: float  # mean distance reconstruction -> ground truth
    completeness: float  # mean distance ground truth -> reconstruction


def _samples(mesh: trimesh.Trimesh, n: int, seed: int, name: str) -> np.ndarray:
    if mesh is None or len(mesh.faces) == 0 or mesh.area <= 0:
        raise DegenerateInputError(f"{name} mesh is empty (no faces of positive area)")
    if int(n) < 1:
        raise InvalidArgumentError(f"n_samples must be >= 1; received {n}")
    pts, _ = trimesh.sample.sample_surface(mesh, int(n), seed=seed)
    return np.asarray(pts, dtype=float)


def _directional(pred: trimesh.Trimesh, true: trimesh.Trimesh, n_samples: int, seed: int):
    p = _samples(pred, n_samples, seed, "reconstructed")
    q = _samples(true, n_samples, seed + 1, "ground-truth")
    d_pq, _ = cKDTree(q).query(p)
    d_qp, _ = cKDTree(p).query(q)
    return d_pq, d_qp


def shape_metrics(pred: trimesh.Trimesh, true: trimesh.Trimesh, *, thresholds: tuple[float, ...] = (0.002, 0.005),
                  n_samples: int = 20000, seed: int = 0) -> ShapeMetrics:
    """Chamfer distance and F-scores of ``pred`` against ``true`` (both world frame, metres).

    Raises:
        DegenerateInputError: either mesh is empty.
    """
    d_pq, d_qp = _directional(pred, true, n_samples, seed)
    fs = {}
    for tau in thresholds:
        if tau <= 0:
            raise InvalidArgumentError(f"F-score thresholds must be positive; received {tau}")
        P, R = float((d_pq < tau).mean()), float((d_qp < tau).mean())
        fs[float(tau)] = 0.0 if P + R == 0 else 2 * P * R / (P + R)
    return ShapeMetrics(chamfer=0.5 * (float(d_pq.mean()) + float(d_qp.mean())), fscore=fs,
                        accuracy=float(d_pq.mean()), completeness=float(d_qp.mean()))


def chamfer_distance(pred: trimesh.Trimesh, true: trimesh.Trimesh, *, n_samples: int = 20000, seed: int = 0) -> float:
    """Symmetric mean-L2 Chamfer distance in metres (see the module docstring)."""
    return shape_metrics(pred, true, thresholds=(0.005,), n_samples=n_samples, seed=seed).chamfer


def fscore(pred: trimesh.Trimesh, true: trimesh.Trimesh, *, threshold: float = 0.005, n_samples: int = 20000,
           seed: int = 0) -> float:
    """F-score at ``threshold`` metres (see the module docstring)."""
    return shape_metrics(pred, true, thresholds=(threshold,), n_samples=n_samples, seed=seed).fscore[float(threshold)]
