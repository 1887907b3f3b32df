"""The :class:`ImplicitSurface` protocol that every shape representation implements.

Convention: ``value(x) < 0`` inside, ``= 0`` on the surface, ``> 0`` outside; ``gradient(x)`` is ∇ value
with respect to **world** coordinates, so the outward unit normal is ``gradient / |gradient|``. Inputs are
``(*B, 3)`` world points in metres; ``value`` returns ``(*B,)`` and ``gradient`` ``(*B, 3)``.
``frame`` is the model frame the representation lives in (level sets are extracted on its cube).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch

from graspmoduli.objects.frame import ModelFrame

__all__ = ["ImplicitSurface", "hessian_by_differences", "value_and_gradient", "value_gradient_hessian"]


@runtime_checkable
class ImplicitSurface(Protocol):
    """A signed implicit function on world points (negative inside)."""

    frame: ModelFrame

    def value(self, x: torch.Tensor) -> torch.Tensor:
        """``(*B,)`` implicit value at ``(*B, 3)`` world points."""

    def gradient(self, x: torch.Tensor) -> torch.Tensor:
        """``(*B, 3)`` world-frame gradient of :meth:`value`."""


def value_and_gradient(surface, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``((*B,), (*B, 3))`` value and gradient of any implicit surface (its fused method when it has one)."""
    if hasattr(surface, "value_and_gradient"):
        return surface.value_and_gradient(x)
    return surface.value(x), surface.gradient(x)


def value_gradient_hessian(surface, x: torch.Tensor,
                           h: float = 1e-5) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``((*B,), (*B, 3), (*B, 3, 3))`` value, gradient and Hessian of any implicit surface at world points.

    Uses the surface's own ``value_gradient_hessian`` when it has one (GP surfaces: closed form; paths;
    analytic shapes), else central differences of its gradient with step ``h`` metres (symmetrised).
    """
    if hasattr(surface, "value_gradient_hessian"):
        return surface.value_gradient_hessian(x)
    f, g = value_and_gradient(surface, x)
    return f, g, hessian_by_differences(surface.gradient, x, h)


def hessian_by_differences(gradient, x: torch.Tensor, h: float = 1e-5) -> torch.Tensor:
    """``(*B, 3, 3)`` symmetrised central differences (step ``h``) of a gradient function ``(*B, 3) -> (*B, 3)``."""
    eye = torch.eye(3, dtype=x.dtype, device=x.device)
    H = torch.stack([(gradient(x + h * eye[i]) - gradient(x - h * eye[i])) / (2 * h) for i in range(3)], dim=-1)
    return 0.5 * (H + H.transpose(-1, -2))
