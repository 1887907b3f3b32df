"""Radial profiles of stationary kernels, for analytic gradients.

For a kernel k(x, x') = k(r), r = |x - x'|, the gradient in the first argument is

    ∇_x k = (k'(r) / r) (x - x')

and ``k'(r)/r`` is finite at r = 0 for the kernels here (unlike autograd through ``sqrt``). This
module returns that function for the supported gpytorch kernels (ThinPlate, Matérn ν = 3/2 and 5/2,
RBF, each optionally inside a ``ScaleKernel``), or None, in which case callers fall back to autograd.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from gpytorch.kernels import Kernel, MaternKernel, RBFKernel, ScaleKernel

from graspmoduli.surfaces.kernels.thin_plate import ThinPlateKernel

__all__ = ["dprofile_over_r", "matern32_kernel", "radial_profile"]


def matern32_kernel(lengthscale: float = 1.0) -> MaternKernel:
    """Matérn ν = 3/2, ``k(r) = (1 + sqrt(3) r / l) exp(-sqrt(3) r / l)``, with outputscale 1 (the seed's)."""
    k = MaternKernel(nu=1.5)
    k.lengthscale = torch.tensor(float(lengthscale))
    return k.double()


def _unwrap(kernel: Kernel) -> tuple[Kernel, Callable[[], torch.Tensor | float]]:
    """The base kernel of an optional ``ScaleKernel`` and a getter of its output scale (1 without)."""
    if isinstance(kernel, ScaleKernel):
        outer = kernel
        return kernel.base_kernel, lambda: outer.outputscale
    return kernel, lambda: 1.0


def dprofile_over_r(kernel: Kernel) -> Callable[[torch.Tensor], torch.Tensor] | None:
    """``r -> k'(r)/r`` for supported stationary isotropic kernels, else None."""
    kernel, scale = _unwrap(kernel)
    if isinstance(kernel, ThinPlateKernel):
        if scale() == 1.0:
            return kernel.dprofile_over_r
        return lambda r: scale() * kernel.dprofile_over_r(r)
    ls_ok = getattr(kernel, "lengthscale", None) is not None and kernel.lengthscale.numel() == 1
    if isinstance(kernel, MaternKernel) and ls_ok and kernel.nu in (1.5, 2.5):
        k = kernel
        if k.nu == 1.5:
            # k = (1 + a r) e^{-a r}, a = sqrt(3)/l  ->  k'/r = -a^2 e^{-a r}
            def f(r: torch.Tensor) -> torch.Tensor:
                a = math.sqrt(3.0) / k.lengthscale.reshape(()).to(r)
                return -scale() * a * a * torch.exp(-a * r)
        else:
            # k = (1 + a r + a^2 r^2 / 3) e^{-a r}, a = sqrt(5)/l  ->  k'/r = -(a^2/3)(1 + a r) e^{-a r}
            def f(r: torch.Tensor) -> torch.Tensor:
                a = math.sqrt(5.0) / k.lengthscale.reshape(()).to(r)
                return -scale() * (a * a / 3.0) * (1 + a * r) * torch.exp(-a * r)
        return f
    if isinstance(kernel, RBFKernel) and ls_ok:
        k = kernel

        def g(r: torch.Tensor) -> torch.Tensor:
            l2 = k.lengthscale.reshape(()).to(r) ** 2
            return -scale() / l2 * torch.exp(-0.5 * r * r / l2)

        return g
    return None


def radial_profile(kernel: Kernel) -> Callable[[torch.Tensor], torch.Tensor] | None:
    """``r -> k(r)`` for the kernels :func:`dprofile_over_r` supports (so k and ∇k share one distance
    computation), else None."""
    kernel, scale = _unwrap(kernel)
    if isinstance(kernel, ThinPlateKernel):
        if scale() == 1.0:
            return kernel.profile
        return lambda r: scale() * kernel.profile(r)
    ls_ok = getattr(kernel, "lengthscale", None) is not None and kernel.lengthscale.numel() == 1
    if isinstance(kernel, MaternKernel) and ls_ok and kernel.nu in (1.5, 2.5):
        k = kernel

        def f(r: torch.Tensor) -> torch.Tensor:
            a = math.sqrt(2 * k.nu) / k.lengthscale.reshape(()).to(r)
            poly = 1 + a * r if k.nu == 1.5 else 1 + a * r + (a * r) ** 2 / 3
            return scale() * poly * torch.exp(-a * r)

        return f
    if isinstance(kernel, RBFKernel) and ls_ok:
        k = kernel
        return lambda r: scale() * torch.exp(-0.5 * r * r / k.lengthscale.reshape(()).to(r) ** 2)
    return None
