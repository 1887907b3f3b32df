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

__all__ = ["ImplicitSurface"]


@runtime_checkable
class ImplicitSurface(Protocol):
    """A signed implicit function on world points (negative inside)."""

    frame: ModelFrame

    def value(self, x: torch.Tensor) -> torch.Tensor:
        """``(*B,)`` implicit value at ``(*B, 3)`` world points."""

    def gradient(self, x: torch.Tensor) -> torch.Tensor:
        """``(*B, 3)`` world-frame gradient of :meth:`value`."""
