"""Radial profiles of stationary kernels, for analytic gradients.

For a kernel k(x, x') = k(r), r = |x - x'|, the gradient in the first argument is

    ∇_x k = (k'(r) / r) (x - x')

and ``k'(r)/r`` is finite at r = 0 for the kernels here (unlike autograd through ``sqrt``). The
Hessian in the first argument is

    ∇²_x k = (k'(r) / r) I + w(r) (x - x')(x - x')ᵀ,      w(r) = (k''(r) - k'(r)/r) / r²

where w is finite at r = 0 for Matérn 5/2 and RBF and grows like 1/r for the thin plate (w = 6/r) and
Matérn 3/2 (w = a³ e^{-a r} / r), so ``w (x - x')(x - x')ᵀ`` still vanishes like r there; callers evaluate
w at ``max(r, tiny)``. This module returns these functions for the supported gpytorch kernels (ThinPlate,
Matérn ν = 3/2 and 5/2, RBF, each optionally inside a ``ScaleKernel``), or None, in which case callers
fall back to autograd.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from gpytorch.kernels import Kernel, MaternKernel, RBFKernel, ScaleKernel

from graspmoduli.surfaces.kernels.thin_plate import ThinPlateKernel

__all__ = ["d2profile_weight", "dprofile_over_r", "matern32_kernel", "radial_profile"]


def matern32_kernel(lengthscale: float = 1.0) -> MaternKernel:
    """Matérn ν = 3/2, ``k(r) = (1 + sqrt(3) r / l) exp(-sqrt(3) r / l)``, with outputscale 1 (the seed's)."""
    k = MaternKernel(nu=1.5)
    k.lengthscale = torch.tensor(float(lengthscale))
    return k.double()


Radial = Callable[[torch.Tensor], torch.Tensor]


def _base_profiles(kernel: Kernel) -> tuple[Radial, Radial, Radial] | None:
    """``(r -> k(r), r -> k'(r)/r, r -> w(r))`` of a supported base kernel (no ScaleKernel), else None."""
    if isinstance(kernel, ThinPlateKernel):
        return kernel.profile, kernel.dprofile_over_r, kernel.d2profile_weight
    if getattr(kernel, "lengthscale", None) is None or kernel.lengthscale.numel() != 1:
        return None
    k = kernel
    if isinstance(k, MaternKernel) and k.nu in (1.5, 2.5):

        def value(r: torch.Tensor) -> torch.Tensor:
            a = math.sqrt(2 * k.nu) / k.lengthscale.reshape(()).to(r)
            poly = 1 + a * r if k.nu == 1.5 else 1 + a * r + (a * r) ** 2 / 3
            return poly * torch.exp(-a * r)

        def dover_r(r: torch.Tensor) -> torch.Tensor:
            a = math.sqrt(2 * k.nu) / k.lengthscale.reshape(()).to(r)
            if k.nu == 1.5:  # k = (1 + a r) e^{-a r}  ->  k'/r = -a^2 e^{-a r}
                return -a * a * torch.exp(-a * r)
            # k = (1 + a r + a^2 r^2 / 3) e^{-a r}  ->  k'/r = -(a^2/3)(1 + a r) e^{-a r}
            return -(a * a / 3.0) * (1 + a * r) * torch.exp(-a * r)

        def weight(r: torch.Tensor) -> torch.Tensor:
            a = math.sqrt(2 * k.nu) / k.lengthscale.reshape(()).to(r)
            if k.nu == 1.5:  # k'' - k'/r = a³ r e^{-a r}
                return a**3 * torch.exp(-a * r) / r
            # k'' - k'/r = (a⁴ r² / 3) e^{-a r}
            return (a**4 / 3.0) * torch.exp(-a * r)

        return value, dover_r, weight
    if isinstance(k, RBFKernel):
        def rbf(r: torch.Tensor) -> torch.Tensor:
            return torch.exp(-0.5 * r * r / k.lengthscale.reshape(()).to(r) ** 2)

        def rbf_d(r: torch.Tensor) -> torch.Tensor:
            l2 = k.lengthscale.reshape(()).to(r) ** 2
            return -torch.exp(-0.5 * r * r / l2) / l2

        def rbf_w(r: torch.Tensor) -> torch.Tensor:  # k'' - k'/r = r² k / l⁴
            l2 = k.lengthscale.reshape(()).to(r) ** 2
            return torch.exp(-0.5 * r * r / l2) / (l2 * l2)

        return rbf, rbf_d, rbf_w
    return None


def _profiles(kernel: Kernel) -> tuple[Radial, Radial, Radial] | None:
    """The base kernel's profiles, multiplied by a ``ScaleKernel``'s output scale (read at call time, so
    a fitted scale is honoured) when there is one."""
    if not isinstance(kernel, ScaleKernel):
        return _base_profiles(kernel)
    base = _base_profiles(kernel.base_kernel)
    if base is None:
        return None
    outer = kernel
    return tuple((lambda r, f=f: outer.outputscale * f(r)) for f in base)


def dprofile_over_r(kernel: Kernel) -> Radial | None:
    """``r -> k'(r)/r`` for supported stationary isotropic kernels, else None."""
    p = _profiles(kernel)
    return None if p is None else p[1]


def radial_profile(kernel: Kernel) -> Radial | None:
    """``r -> k(r)`` for the kernels :func:`dprofile_over_r` supports (so k and ∇k share one distance
    computation), else None."""
    p = _profiles(kernel)
    return None if p is None else p[0]


def d2profile_weight(kernel: Kernel) -> Radial | None:
    """``r -> w(r) = (k''(r) - k'(r)/r) / r²`` (see the module docstring) for the kernels
    :func:`dprofile_over_r` supports, else None. Evaluate it at ``r.clamp_min(tiny)``."""
    p = _profiles(kernel)
    return None if p is None else p[2]
