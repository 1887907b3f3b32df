"""The model frame: a similarity transform from the world into the GP's cube of side L.

Convention (written once, used everywhere)::

    x_model = scale * (x_world - center)        T_model_world = [[scale*I, -scale*center], [0, 1]]
    x_world = x_model / scale + center

No rotation: the model axes are the world axes, so normals (directions of ∇f) are the same in both
frames and a gradient converts as ``∇_world f = scale * ∇_model f``. The cube is
``[-L/2, L/2]^3``. :meth:`ModelFrame.fit` places the data's bounding sphere (centre = bounding-box
centre) at radius ``fill * L / 2`` so that the exterior anchors, on a sphere of radius
``anchor_radius * L / 2``, lie outside the object and inside the cube.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from graspmoduli._validation import as_points, as_positive_float
from graspmoduli.errors import InvalidArgumentError, OutOfModelCubeError

__all__ = ["ModelFrame"]


@dataclass(frozen=True)
class ModelFrame:
    """A similarity transform world → model cube.

    Attributes:
        center: ``(3,)`` world point mapped to the cube's centre (metres).
        scale: model units per metre.
        side: the cube's side L in model units (the seed's L = 3).
    """

    center: tuple[float, float, float]
    scale: float
    side: float = 3.0

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=float)
        if c.shape != (3,) or not np.isfinite(c).all():
            raise InvalidArgumentError(f"center must be 3 finite numbers; received {self.center!r}")
        as_positive_float(self.scale, "scale")
        as_positive_float(self.side, "side")
        object.__setattr__(self, "center", tuple(float(x) for x in c))

    @classmethod
    def fit(cls, points: torch.Tensor | np.ndarray, *, side: float = 3.0, fill: float = 2.0 / 3.0) -> "ModelFrame":
        """Fit the transform to one or more point sets (e.g. the union of two objects' observations).

        Args:
            points: ``(N, 3)`` world points, N >= 2.
            side: cube side L.
            fill: the data's bounding sphere radius as a fraction of L/2 (0 < fill < 1).
        """
        pts = as_points(points, "points", min_count=2)
        if not 0 < fill < 1:
            raise InvalidArgumentError(f"fill must be in (0, 1); received {fill}")
        lo, hi = pts.min(dim=0).values, pts.max(dim=0).values
        center = (lo + hi) / 2
        radius = float(torch.linalg.norm(pts - center, dim=1).max())
        if radius <= 1e-9:
            raise InvalidArgumentError(f"points span no volume (bounding radius {radius:.3g} m); cannot fit a frame")
        return cls(center=tuple(center.tolist()), scale=fill * side / 2 / radius, side=side)

    @property
    def T_model_world(self) -> np.ndarray:
        """``(4, 4)`` homogeneous matrix with ``p_model = T_model_world @ p_world``."""
        T = np.eye(4) * self.scale
        T[3, 3] = 1.0
        T[:3, 3] = -self.scale * np.asarray(self.center)
        return T

    def _center(self, like: torch.Tensor) -> torch.Tensor:
        return torch.tensor(self.center, dtype=like.dtype, device=like.device)

    def to_model(self, x_world: torch.Tensor) -> torch.Tensor:
        """``(..., 3)`` world points → model points."""
        return (x_world - self._center(x_world)) * self.scale

    def to_world(self, x_model: torch.Tensor) -> torch.Tensor:
        """``(..., 3)`` model points → world points."""
        return x_model / self.scale + self._center(x_model)

    def bounds_world(self) -> np.ndarray:
        """``(2, 3)`` the cube's lower and upper corners in world coordinates."""
        c = np.asarray(self.center)
        h = self.side / 2 / self.scale
        return np.stack([c - h, c + h])

    def check_inside(self, x_world: torch.Tensor, name: str = "points") -> None:
        """Raise :class:`OutOfModelCubeError` if any point maps outside the cube."""
        xm = self.to_model(x_world)
        outside = (xm.abs() > self.side / 2 + 1e-9).any(dim=-1)
        if bool(outside.any()):
            idx = int(torch.nonzero(outside)[0])
            raise OutOfModelCubeError(
                f"{int(outside.sum())} of {outside.numel()} {name} fall outside the model cube "
                f"[-{self.side / 2}, {self.side / 2}]^3 (first: index {idx}, model coordinates "
                f"{[round(float(v), 4) for v in xm.reshape(-1, 3)[idx]]}); fit the frame to all observations, "
                "e.g. ModelFrame.fit(union of both point sets)"
            )

    def same_as(self, other: "ModelFrame", tol: float = 1e-12) -> bool:
        """True if both frames describe the same transform (to ``tol``)."""
        return (
            abs(self.scale - other.scale) <= tol * max(1.0, self.scale)
            and abs(self.side - other.side) <= tol
            and np.allclose(self.center, other.center, atol=tol, rtol=0)
        )
