"""The thin-plate covariance of Williams & Fitzgibbon (2007), as used by the seed paper.

    k(r) = 2 r^3 - 3 R r^2 + R^3,      r = |x - x'|

It is positive definite for points whose distances stay below R; the seed sets R = sqrt(3) * L, the
diagonal of the model cube of side L (the seed's caption prints sqrt(3L); the text's sqrt(3)*L is
what keeps k >= 0 on the cube: k(R) = 0 and k is decreasing on [0, R]). There is no length-scale to
learn; R is a fixed buffer, not a parameter.

In three dimensions this function is *not* strictly positive definite: on point sets that fill the
cube, kernel matrices show a few small negative eigenvalues (measured here: -0.11 against a largest
eigenvalue of 2.9e4 for 300 random points plus the 8 corners; -0.024 against 2.8e5 for 3000 random
points). With the 8 cube corners among the points even ``K + 0.1 I`` is indefinite, so
:class:`~graspmoduli.surfaces.GPImplicitSurface` keeps data and anchors inside the ball of radius
0.97 L/2, where no negative eigenvalue was seen (tests cover both facts). If a factorisation still
fails the GP adds jitter and warns.
"""

from __future__ import annotations

import math

import torch
from gpytorch.kernels import Kernel

from graspmoduli.errors import InvalidArgumentError

__all__ = ["ThinPlateKernel"]


class ThinPlateKernel(Kernel):
    r"""Thin-plate kernel :math:`k(r) = 2r^3 - 3Rr^2 + R^3`.

    Args:
        R: the kernel's support radius, at least the largest distance between any two points it is
            evaluated on. Default ``sqrt(3) * 3``, the diagonal of the seed's cube of side L = 3.

    Example:
        >>> k = ThinPlateKernel(R=3 * 3**0.5)
        >>> x = torch.zeros(1, 3, dtype=torch.float64)
        >>> float(k(x, x).to_dense())  # = R^3
        140.29611541307906
    """

    is_stationary = True
    has_lengthscale = False

    def __init__(self, R: float = math.sqrt(3.0) * 3.0, **kwargs):
        super().__init__(**kwargs)
        if not (isinstance(R, (int, float)) and math.isfinite(R) and R > 0):
            raise InvalidArgumentError(f"ThinPlateKernel R must be a positive finite number; received {R!r}")
        self.register_buffer("R", torch.tensor(float(R), dtype=torch.float64))

    @property
    def dtype(self) -> torch.dtype:
        """The dtype of ``R`` (gpytorch's ``Kernel.dtype`` looks at parameters only, and this kernel has none:
        it would report the default float32, and LOVE's Lanczos vectors would be made in it)."""
        return self.R.dtype

    def forward(self, x1: torch.Tensor, x2: torch.Tensor, diag: bool = False, last_dim_is_batch: bool = False,
                **params) -> torch.Tensor:
        r = self.covar_dist(x1, x2, diag=diag, last_dim_is_batch=last_dim_is_batch, **params)
        R = self.R.to(dtype=r.dtype, device=r.device)
        return (2.0 * r - 3.0 * R) * r * r + R**3

    def profile(self, r: torch.Tensor) -> torch.Tensor:
        """k as a function of the distance ``r``."""
        R = float(self.R)
        return r.mul(2.0).sub_(3.0 * R).mul_(r).mul_(r).add_(R**3)  # one allocation: a hot loop

    def dprofile_over_r(self, r: torch.Tensor) -> torch.Tensor:
        """k'(r) / r = 6 r - 6 R (finite at r = 0)."""
        return r.sub(float(self.R)).mul_(6.0)

    def d2profile_weight(self, r: torch.Tensor) -> torch.Tensor:
        """(k''(r) - k'(r)/r) / r² = 6 / r (k'' = 12 r - 6 R); times (x - x')(x - x')ᵀ it vanishes like r."""
        return 6.0 / r
