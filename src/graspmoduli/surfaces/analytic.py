"""Analytic implicit surfaces (sphere, ellipsoid) with the :class:`ImplicitSurface` interface.

Used as closed-form references in tests and as simple shapes for transfer experiments. Values are
negative inside; the sphere's is the signed distance in metres, the ellipsoid's
``f(x) = r_min (|A⁻¹(x − c)| − 1)`` (r_min the smallest semi-axis) is a signed distance only on the
sphere but has the same zero set, sign and scale as one near the surface.
"""

from __future__ import annotations

import torch

from graspmoduli._validation import as_positive_float
from graspmoduli.errors import InvalidArgumentError
from graspmoduli.objects.frame import ModelFrame

__all__ = ["EllipsoidSurface", "SphereSurface"]


class EllipsoidSurface:
    """Axis-aligned ellipsoid ``|A⁻¹(x − c)| = 1`` with semi-axes ``axes`` (metres).

    Args:
        center: ``(3,)`` centre, metres.
        axes: ``(3,)`` semi-axes, metres.
        frame: the model frame whose cube bounds level-set extraction (default: a cube of side 3 around
            the ellipsoid with the usual fill).
    """

    def __init__(self, center=(0.0, 0.0, 0.0), axes=(0.05, 0.05, 0.05), frame: ModelFrame | None = None) -> None:
        self.c = torch.as_tensor(center, dtype=torch.float64).reshape(3)
        self.a = torch.as_tensor(axes, dtype=torch.float64).reshape(3)
        for i in range(3):
            as_positive_float(float(self.a[i]), "axes")
        if not bool(torch.isfinite(self.c).all()):
            raise InvalidArgumentError(f"center must be finite; received {center!r}")
        self.r_min = float(self.a.min())
        self.frame = frame or ModelFrame(center=tuple(self.c.tolist()), scale=1.0 / float(self.a.max()))

    def value(self, x: torch.Tensor) -> torch.Tensor:
        u = (x - self.c) / self.a
        return self.r_min * (torch.linalg.norm(u, dim=-1) - 1.0)

    def gradient(self, x: torch.Tensor) -> torch.Tensor:
        u = (x - self.c) / self.a
        n = torch.linalg.norm(u, dim=-1, keepdim=True).clamp_min(1e-300)
        return self.r_min * u / n / self.a

    def value_and_gradient(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.value(x), self.gradient(x)

    def value_gradient_hessian(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Value, gradient and ``(*B, 3, 3)`` Hessian ``r_min / |u| · A⁻¹ (I − û ûᵀ) A⁻¹`` (û = u / |u|)."""
        u = (x - self.c) / self.a
        n = torch.linalg.norm(u, dim=-1, keepdim=True).clamp_min(1e-300)
        uh = u / n
        P = torch.eye(3, dtype=x.dtype, device=x.device) - uh.unsqueeze(-1) * uh.unsqueeze(-2)
        inv_a = 1.0 / self.a
        H = (self.r_min / n).unsqueeze(-1) * inv_a.unsqueeze(-1) * P * inv_a
        return self.r_min * (n.squeeze(-1) - 1.0), self.r_min * uh / self.a, H


class SphereSurface(EllipsoidSurface):
    """Sphere of ``radius`` (metres) at ``center``; its value is the signed distance."""

    def __init__(self, center=(0.0, 0.0, 0.0), radius: float = 0.05, frame: ModelFrame | None = None) -> None:
        r = as_positive_float(radius, "radius")
        super().__init__(center, (r, r, r), frame)
