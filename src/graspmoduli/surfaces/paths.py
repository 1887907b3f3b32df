"""Shape paths γ(t) = (1 - t) m₁ + t m₂ between two GP implicit surfaces (the seed's Sec. III).

Both means must live in **one model frame**: γ(t) mixes function values at the same model point, so
two surfaces fitted in different frames would mix unrelated places. Fit both with a shared frame, e.g.
``ModelFrame.fit(torch.cat([obs1.points, obs2.points]))`` (see :func:`fit_shape_pair`); then γ(0) and
γ(1) are the two objects at their world placement.

Variance along the path: if the two posteriors f₁ ~ GP(m₁, v₁) and f₂ ~ GP(m₂, v₂) are taken as
independent (they are fitted to different data), then f_t = (1 - t) f₁ + t f₂ is a GP with mean γ(t)
and pointwise variance ``(1 - t)² v₁(x) + t² v₂(x)``. It is the uncertainty of the *interpolated
function* at x, not of a physical intermediate object (no such object was observed): it is smallest
near either end's data, and mid-path (t = 0.5) it is a quarter of the sum, so an intermediate shape can
look more certain than either end. Use it as a relative confidence map along the path, not as a
calibrated error bar.
"""

from __future__ import annotations

import torch

from graspmoduli.errors import FrameMismatchError, InvalidArgumentError
from graspmoduli.objects.frame import ModelFrame
from graspmoduli.sensing.observation import Observation
from graspmoduli.surfaces.base import value_and_gradient as _value_and_gradient
from graspmoduli.surfaces.base import value_gradient_hessian
from graspmoduli.surfaces.gp import BlendedExpansion, GPImplicitSurface, KernelName, can_blend

__all__ = ["PathSurface", "ShapePath", "fit_shape_pair"]


def _check_t(t: float) -> float:
    t = float(t)
    if not 0.0 <= t <= 1.0:
        raise InvalidArgumentError(f"t must lie in [0, 1]; received {t}")
    return t


class ShapePath:
    """The linear path γ(t) = (1 - t) m₁ + t m₂ between two surfaces in one model frame.

    Args:
        start, end: :class:`~graspmoduli.surfaces.ImplicitSurface` objects (GP surfaces, analytic ones)
            sharing ``frame``; ``variance`` works when both have one.

    Raises:
        FrameMismatchError: the two surfaces have different model frames.
    """

    #: the values at t are the blend of the ends' values (what :func:`~graspmoduli.surfaces.geometry.path_grid_values`
    #: mixes the ends' grids by)
    linear = True

    def __init__(self, start, end) -> None:
        if not start.frame.same_as(end.frame):
            raise FrameMismatchError(
                "the two surfaces live in different model frames "
                f"(center {start.frame.center} scale {start.frame.scale:.6g} vs center {end.frame.center} "
                f"scale {end.frame.scale:.6g}); fit both with one shared frame, e.g. fit_shape_pair(...)"
            )
        self.start, self.end = start, end
        self.frame: ModelFrame = start.frame
        self._blend: tuple | None = None  # (t, BlendedExpansion or None) of the last t

    def _blended(self, t: float) -> BlendedExpansion | None:
        """The one-expansion evaluator of γ(t) when both ends can blend (:func:`can_blend`), else None; kept
        for the last t and rebuilt when t changes or an end changes (:meth:`BlendedExpansion.current`). Ends that
        cannot blend are re-checked at every call when either is a GP (its kernel may be changed to match)."""
        ends = [self.start, self.end]
        cached = getattr(self, "_blend", None)  # (absent on paths unpickled from before it existed)
        if cached is not None and cached[0] == t and (cached[1].current(ends) if cached[1] is not None else
                                                      not any(isinstance(s, GPImplicitSurface) for s in ends)):
            return cached[1]
        blend = BlendedExpansion(ends, [1 - t, t]) if can_blend(ends) else None
        self._blend = (t, blend)
        return blend

    def value(self, x: torch.Tensor, t: float) -> torch.Tensor:
        """``(*B,)`` γ(t)(x) at ``(*B, 3)`` world points."""
        t = _check_t(t)
        if t in (0.0, 1.0):
            return (self.start if t == 0.0 else self.end).value(x)
        return (1 - t) * self.start.value(x) + t * self.end.value(x)

    def gradient(self, x: torch.Tensor, t: float) -> torch.Tensor:
        """``(*B, 3)`` ∇_world γ(t)(x)."""
        t = _check_t(t)
        if t in (0.0, 1.0):
            return (self.start if t == 0.0 else self.end).gradient(x)
        return (1 - t) * self.start.gradient(x) + t * self.end.gradient(x)

    def value_and_gradient(self, x: torch.Tensor, t: float) -> tuple[torch.Tensor, torch.Tensor]:
        """Both at once: one kernel expansion over both ends' training points when they are GP surfaces
        with the same radial kernel (:func:`~graspmoduli.surfaces.gp.can_blend`), else one per end."""
        t = _check_t(t)
        if t == 0.0:
            return _value_and_gradient(self.start, x)
        if t == 1.0:
            return _value_and_gradient(self.end, x)
        blend = self._blended(t)
        if blend is not None:
            return blend(x, hessian=False)[:2]
        m1, g1 = _value_and_gradient(self.start, x)
        m2, g2 = _value_and_gradient(self.end, x)
        return (1 - t) * m1 + t * m2, (1 - t) * g1 + t * g2

    def value_gradient_hessian(self, x: torch.Tensor, t: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """γ(t), ∇γ(t) and ∇²γ(t) at ``(*B, 3)`` world points (see :func:`value_gradient_hessian`)."""
        t = _check_t(t)
        if t in (0.0, 1.0):
            return value_gradient_hessian(self.start if t == 0.0 else self.end, x)
        blend = self._blended(t)
        if blend is not None:
            return blend(x)
        a, b = value_gradient_hessian(self.start, x), value_gradient_hessian(self.end, x)
        return tuple((1 - t) * u + t * v for u, v in zip(a, b))

    def variance(self, x: torch.Tensor, t: float) -> torch.Tensor:
        """``(*B,)`` ``(1 - t)² v₁ + t² v₂`` (see the module docstring for its meaning; at either end only that
        end's)."""
        t = _check_t(t)
        if t in (0.0, 1.0):
            return (self.start if t == 0.0 else self.end).variance(x)
        return (1 - t) ** 2 * self.start.variance(x) + t**2 * self.end.variance(x)

    def variance_gradient(self, x: torch.Tensor, t: float) -> torch.Tensor:
        """``(*B, 3)`` ∇ of :meth:`variance`."""
        t = _check_t(t)
        if t in (0.0, 1.0):
            return (self.start if t == 0.0 else self.end).variance_gradient(x)
        return (1 - t) ** 2 * self.start.variance_gradient(x) + t**2 * self.end.variance_gradient(x)

    def dvalue_dt(self, x: torch.Tensor) -> torch.Tensor:
        """``(*B,)`` ∂γ/∂t = m₂ - m₁ (constant in t), for predictor steps along the path."""
        return self.end.value(x) - self.start.value(x)

    def at(self, t: float) -> PathSurface:
        """The surface S_t = {γ(t) = 0} as an :class:`~graspmoduli.surfaces.ImplicitSurface`."""
        return PathSurface(self, _check_t(t))


class PathSurface:
    """γ(t) at a fixed t, with the :class:`~graspmoduli.surfaces.ImplicitSurface` interface."""

    def __init__(self, path: ShapePath, t: float) -> None:
        self.path, self.t, self.frame = path, float(t), path.frame

    def value(self, x: torch.Tensor) -> torch.Tensor:
        return self.path.value(x, self.t)

    def gradient(self, x: torch.Tensor) -> torch.Tensor:
        return self.path.gradient(x, self.t)

    def value_and_gradient(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.path.value_and_gradient(x, self.t)

    def value_gradient_hessian(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.path.value_gradient_hessian(x, self.t)

    def variance(self, x: torch.Tensor) -> torch.Tensor:
        return self.path.variance(x, self.t)

    def variance_gradient(self, x: torch.Tensor) -> torch.Tensor:
        return self.path.variance_gradient(x, self.t)

    @property
    def prior_variance(self) -> float:
        t = self.t
        return (1 - t) ** 2 * self.path.start.prior_variance + t**2 * self.path.end.prior_variance


def fit_shape_pair(obs1: Observation, obs2: Observation, *, kernel: KernelName = "thin_plate",
                   side: float = 3.0, **gp_kwargs) -> ShapePath:
    """Fit two GP surfaces in one frame fitted to the union of both observations and join them.

    Args:
        obs1, obs2: observations of the source and the target, world frame.
        kernel: the kernel for both.
        side: cube side L.
        **gp_kwargs: further :class:`GPImplicitSurface` arguments (``noise``, ``n_exterior``, ...).
    """
    frame = ModelFrame.fit(torch.cat([obs1.points, obs2.points]), side=side)
    s1 = GPImplicitSurface(obs1, kernel=kernel, frame=frame, **gp_kwargs)
    s2 = GPImplicitSurface(obs2, kernel=kernel, frame=frame, **gp_kwargs)
    return ShapePath(s1, s2)
