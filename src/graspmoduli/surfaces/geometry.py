"""Geometry of implicit surfaces that grasp planning and transfer share.

* :func:`surface_functions` — ``(f, ∇f)`` and ``(f, ∇f, ∇²f)`` of an implicit surface or of a bare
  ``x -> (f, ∇f)`` callable;
* :func:`normalised_distance` and :class:`SurfaceDistance` — the first-order distance ``d = f / |∇f|``
  (metres, negative inside) and the normal ``n = ∇f / |∇f|``, the latter with exact derivatives from the
  surface's Hessian;
* :func:`project_to_surface` — Newton projection of points onto the zero level set;
* :func:`volume_centroid` — the centroid of {f < 0} and the largest distance from it to the surface
  (the centre of mass and torque radius of a grasped shape);
* :func:`path_grid_values` — the grid values of a linear shape path γ(t), from its two cached end grids;
  :func:`surface_grid_values` — one surface's (a GP's kept while it is unchanged).

Sign convention: f < 0 inside, f = 0 on the surface, f > 0 outside.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable

import numpy as np
import torch

from graspmoduli.errors import EmptyLevelSetError, InvalidArgumentError
from graspmoduli.surfaces.base import hessian_by_differences, value_and_gradient, value_gradient_hessian
from graspmoduli.surfaces.gp import GPImplicitSurface
from graspmoduli.surfaces.level_sets import grid_points

__all__ = ["SurfaceDistance", "normalised_distance", "path_grid_values", "project_to_surface", "surface_functions",
           "surface_grid_values", "volume_centroid"]

ValueGrad = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


def normalised_distance(f: torch.Tensor, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(f/|g|, g/|g|, |g|)`` with |g| clamped at 1e-12."""
    gn = torch.linalg.norm(g, dim=-1).clamp_min(1e-12)
    return f / gn, g / gn.unsqueeze(-1), gn


class SurfaceDistance(torch.autograd.Function):
    """``d = f / |∇f|`` and ``n = ∇f / |∇f|`` at points x, with exact derivatives from the surface's Hessian H.

    ``forward(x (M, 3), f (M,), g (M, 3), H (M, 3, 3))`` → ``(d (M,), n (M, 3))``; the backward uses

        ∂d/∂x = n − f H n / |g|²,        ∂n/∂x = (I − n nᵀ) H / |g|,

    so the objective's gradient is that of the energy it evaluates (the line search relies on it).
    """

    @staticmethod
    def forward(ctx, x: torch.Tensor, f: torch.Tensor, g: torch.Tensor, H: torch.Tensor):
        d, n, gn = normalised_distance(f, g)
        ctx.save_for_backward(f, gn, n, H)
        return d, n

    @staticmethod
    def backward(ctx, grad_d: torch.Tensor, grad_n: torch.Tensor):
        f, gn, n, H = ctx.saved_tensors
        Hn = (H @ n.unsqueeze(-1)).squeeze(-1)
        gx = grad_d.unsqueeze(-1) * (n - (f / gn**2).unsqueeze(-1) * Hn)
        if grad_n is not None:
            v = grad_n - (grad_n * n).sum(-1, keepdim=True) * n  # (I − n nᵀ) grad_n
            gx = gx + (H @ v.unsqueeze(-1)).squeeze(-1) / gn.unsqueeze(-1)
        return gx, None, None, None


def surface_functions(surface) -> tuple[Callable, Callable]:
    """``(vg, fgh)`` of an implicit surface, or of a bare ``x -> (f, ∇f)`` callable: ``vg(x) -> (f, ∇f)`` and
    ``fgh(x, hessian=True) -> (f, ∇f, ∇²f)`` (``(f, ∇f)`` with ``hessian=False``). A callable's Hessian
    comes from central differences of ∇f (step 10 µm)."""
    if hasattr(surface, "gradient") or hasattr(surface, "value_gradient_hessian"):
        def vg(x: torch.Tensor):
            return value_and_gradient(surface, x)

        def fgh(x: torch.Tensor, hessian: bool = True):
            return value_gradient_hessian(surface, x) if hessian else value_and_gradient(surface, x)

        return vg, fgh
    if not callable(surface):
        raise InvalidArgumentError(
            f"expected an implicit surface or an x -> (f, grad f) callable; received {surface!r}")

    def fgh_fd(x: torch.Tensor, hessian: bool = True):
        f, g = surface(x)
        return (f, g, hessian_by_differences(lambda p: surface(p)[1], x)) if hessian else (f, g)

    return surface, fgh_fd


def project_to_surface(value_and_gradient: ValueGrad, x: torch.Tensor, *, iters: int = 30, tol: float = 1e-9
                       ) -> tuple[torch.Tensor, torch.Tensor]:
    """Newton-project ``(m, 3)`` points onto the zero level set; returns the points and ``(m,)`` residuals (m)."""
    x = x.detach().clone()
    res = torch.full(x.shape[:-1], float("inf"), dtype=x.dtype)
    for _ in range(iters):
        f, g = value_and_gradient(x)
        g2 = (g * g).sum(-1).clamp_min(1e-300)
        res = f.abs() / g2.sqrt()
        if bool((res < tol).all()):
            break
        x = x - (f / g2).unsqueeze(-1) * g
    f, g = value_and_gradient(x)
    return x, f.abs() / torch.linalg.norm(g, dim=-1).clamp_min(1e-300)


def volume_centroid(value_and_gradient: ValueGrad, bounds: np.ndarray, resolution: int = 40,
                    grid_values: torch.Tensor | None = None) -> tuple[torch.Tensor, float]:
    """Centroid z of {value < 0} on a grid over ``bounds``, and the largest distance from z to the surface.

    The distance is refined: the 64 interior grid points farthest from z are Newton-projected onto the
    surface and the farthest projection counts (exact for a sphere, not limited by the grid).

    Args:
        grid_values: the values on that grid if already known (e.g. a linear path's mix of two cached
            grids), to skip evaluating the surface there.

    Raises:
        EmptyLevelSetError: no grid point is inside.
    """
    pts = grid_points(bounds, resolution).reshape(-1, 3)
    inside = (value_and_gradient(pts)[0] if grid_values is None else grid_values.reshape(-1)) < 0
    if not bool(inside.any()):
        raise EmptyLevelSetError(f"the surface encloses no volume on the {resolution}^3 grid (the path tears?)")
    p = pts[inside]
    z = p.mean(0)
    d = torch.linalg.norm(p - z, dim=-1)
    far = p[torch.topk(d, min(64, d.numel())).indices]
    proj, _ = project_to_surface(value_and_gradient, far)
    return z, float(torch.linalg.norm(proj - z, dim=-1).max())


#: surface -> {(bounds, resolution): (state, values)}: GP surfaces' grid values while the surface is unchanged
_GRIDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def surface_grid_values(surface, bounds: np.ndarray, resolution: int) -> torch.Tensor:
    """``(resolution³,)`` values of ``surface`` on :func:`~graspmoduli.surfaces.level_sets.grid_points` ``(bounds,
    resolution)``, flattened (``surface.value``). A GP surface's are kept (on a weak reference to it) and reused
    while its mean is the one they were computed with (:meth:`GPImplicitSurface.mean_unchanged
    <graspmoduli.surfaces.GPImplicitSurface.mean_unchanged>`: a refit, an added observation or an in-place change of
    α is seen) — the centre-of-mass grid of every path and posterior check that shares the surface (a verify round's
    new estimate is the next round's start) is evaluated once. The tensor
    returned may be the kept one: read it, do not modify it."""
    key = (np.asarray(bounds, dtype=float).tobytes(), int(resolution))
    gp = isinstance(surface, GPImplicitSurface)
    if gp:
        hit = _GRIDS.get(surface, {}).get(key)
        if hit is not None and surface.mean_unchanged(hit[0]):
            return hit[1]
    values = surface.value(grid_points(bounds, resolution).reshape(-1, 3))
    if gp:
        _GRIDS.setdefault(surface, {})[key] = (surface.mean_state(), values)
    return values


def path_grid_values(path, bounds: np.ndarray, resolution: int) -> Callable[[float], torch.Tensor | None]:
    """``t -> values of γ(t) on the grid``: for a linear :class:`~graspmoduli.surfaces.ShapePath` both ends
    are evaluated once and mixed per t; for any other path it returns None (evaluate per t).

    A GP end's grid is kept on the surface (:func:`surface_grid_values`), so a second call — the transfer after
    the source grasp's settle, or another path that shares the end — evaluates nothing while that surface is
    unchanged; any other end's grid is kept on the path (keyed by the end, the bounds and the resolution)."""
    if not (hasattr(path, "start") and hasattr(path, "end")) or not getattr(path, "linear", True):
        return lambda t: None
    cache = path.__dict__.setdefault("_grid_values_cache", {})

    def end_values(surface):
        if isinstance(surface, GPImplicitSurface):
            return surface_grid_values(surface, bounds, resolution)
        key = (id(surface), np.asarray(bounds, dtype=float).tobytes(), int(resolution))
        if key not in cache:
            cache[key] = surface_grid_values(surface, bounds, resolution)
        return cache[key]

    v1, v2 = end_values(path.start), end_values(path.end)
    return lambda t: (1 - t) * v1 + t * v2
