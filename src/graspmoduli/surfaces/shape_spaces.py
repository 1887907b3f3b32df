"""The seed's parametrised shape spaces: spherical-harmonic, cylindrical and revolution surfaces.

Each surface is a radius function about a fixed centre (or vertical axis), written as a linear combination of a
fixed basis, and is an :class:`~graspmoduli.surfaces.ImplicitSurface` (negative inside):

* :class:`SphericalHarmonicSurface` (``"sph"``, the space M^sph): a star-shaped surface
  ``r(u) = Σ_{l ≤ L} Σ_m a_lm Y_lm(u)`` about a centre c, ``u = (x − c)/|x − c|``; value ``|x − c| − r(u)``.
* :class:`CylindricalSurface` (``"cyl"``, M^cyl): a surface in cylindrical coordinates about a vertical axis,
  ``r(θ, s) = Σ_k Σ_d (a_kd cos kθ + b_kd sin kθ) P_d(s)`` (Fourier orders k ≤ K in the angle, Legendre
  polynomials P_d, d ≤ D, of the normalised height s ∈ [−1, 1] over [z0, z1]), closed by the planes z = z0 and
  z = z1; value the smooth maximum of ``ρ − r(θ, s)``, ``z0 − z`` and ``z − z1`` (exact farther than
  ``rounding`` from the rims; the side wall's radius continued linearly beyond the planes, so the value is C¹).
* :class:`RevolutionSurface` (``"rev"``, M^rev ⊂ M^cyl): the cylindrical surface with K = 0, ``r(s)``.

Each space is convex: two surfaces of one space and basis that share their centre (or axis) deform into each other
as the seed does it, along the straight line in the space, γ(t) with coefficients (1 − t)·a₁ + t·a₂ (and, for the
cylindrical spaces, closing planes at (1 − t)·z₁ + t·z₂: the height is normalised per surface) —
:class:`CoefficientPath`, :meth:`blend`. For ``sph`` every coefficient enters the value linearly, so that path is
also γ(t) = (1 − t)·m₁ + t·m₂ of the implicit values (a :class:`~graspmoduli.surfaces.ShapePath`); for ``cyl`` and
``rev`` only where the heights agree and the side wall's term is the maximum at both ends (away from the closing
planes: the smooth maximum with them is not linear). :func:`fit_shape_model` fits one surface to an observation (the depth
view's points and the touches) by regularised linear least squares of the radius; :func:`fit_shape_model_pair` fits
two in one frame with one centre (axis), for deformation and transfer. Gradients are exact and in closed form (the
bases' derivatives); the Hessian the planner asks for is exact for ``sph`` (double backward through the value) and
central differences of the closed-form gradient for ``cyl`` and ``rev`` (faster there; ~1e-7 relative).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any

import numpy as np
import torch

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.objects.frame import ModelFrame
from graspmoduli.surfaces.base import hessian_by_differences

__all__ = ["CYL_DEGREE", "CYL_ORDERS", "REV_DEGREE", "SHAPE_MODELS", "SPH_DEGREE", "CoefficientPath",
           "CylindricalSurface",
           "RevolutionSurface", "SphericalHarmonicSurface", "fit_shape_model", "fit_shape_model_pair", "legendre",
           "real_spherical_harmonics"]

#: the shape models a shape can be fitted with: the GP implicit surface and the three parametrised spaces
SHAPE_MODELS = ("gp", "sph", "cyl", "rev")
#: default bases: spherical harmonics to degree 6 (49 coefficients); cylindrical Fourier orders 4 × Legendre
#: degree 4 (45); revolution Legendre degree 6 (7)
SPH_DEGREE, CYL_ORDERS, CYL_DEGREE, REV_DEGREE = 6, 4, 4, 6
#: default smoothing weights of the fits (per data point, on the squared basis roughness; see the fits), chosen by the
#: Chamfer distance on the built-in objects (bottle, box, cylinder, sphere, spray bottle, mug; seed 0) among 1e-6..1e-3
SMOOTHING = {"sph": 1e-4, "cyl": 1e-3, "rev": 1e-4}
#: metres: how far from the rims the closing planes' smooth maximum departs from the exact one
ROUNDING = 0.003
#: metres: points this close to a closing plane's height are not used for the radius (they lie on the cap)
CAP_BAND = 0.005


def _as_tensor(x) -> torch.Tensor:
    t = x if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x, dtype=float))
    return t.to(torch.float64)


def _check_points(x: torch.Tensor) -> torch.Tensor:
    if x.ndim == 0 or x.shape[-1] != 3:
        raise InvalidArgumentError(f"points must have shape (*B, 3); received {tuple(x.shape)}")
    return x


# ------------------------------------------------------------------------------------------------- bases
def real_spherical_harmonics(u: torch.Tensor, degree: int, *, gradient: bool = False):
    """``(*B, (degree + 1)²)`` orthonormal real spherical harmonics at ``(*B, 3)`` unit vectors, index
    ``l² + l + m`` for m = −l..l: ``Y_l0 = N_l0 P_l(z)``, ``Y_lm = √2 N_lm Q_lm(z) Re (x + iy)^m`` and
    ``Y_l,−m = √2 N_lm Q_lm(z) Im (x + iy)^m`` (m > 0), with ``Q_lm = d^m P_l / dz^m`` and
    ``N_lm = √((2l + 1)/(4π) (l − m)!/(l + m)!)`` — polynomials in (x, y, z), smooth at the poles (no angles), equal
    to ``√2 (−1)^m Re`` / ``Im`` of SciPy's complex ``sph_harm_y`` (its Condon–Shortley phase removed).

    With ``gradient`` also ``(*B, (degree + 1)², 3)``: the gradient of each polynomial in (x, y, z) (∂/∂x (x + iy)^m =
    m (x + iy)^(m−1), ∂/∂y = i m (x + iy)^(m−1), ∂Q_lm/∂z = Q_l,m+1); its tangential part at u is the gradient on
    the sphere."""
    if int(degree) != degree or degree < 0:
        raise InvalidArgumentError(f"degree must be a non-negative integer; received {degree!r}")
    L = int(degree)
    x, y, z = u[..., 0], u[..., 1], u[..., 2]
    C, S = [torch.ones_like(x)], [torch.zeros_like(x)]
    for _ in range(L):  # (x + iy)^m = C_m + i S_m, from m − 1
        c, s = C[-1], S[-1]
        C.append(x * c - y * s)
        S.append(x * s + y * c)
    Q: dict[tuple[int, int], torch.Tensor] = {}
    for m in range(L + 1):
        q_prev, q = None, torch.full_like(z, float(np.prod(np.arange(1, 2 * m, 2)) if m else 1.0))  # (2m − 1)!!
        for l in range(m, L + 1):  # noqa: E741 - the degree's usual name
            if l == m + 1:
                q_prev, q = q, (2 * m + 1) * z * q
            elif l > m + 1:
                q_prev, q = q, ((2 * l - 1) * z * q - (l + m - 1) * q_prev) / (l - m)
            Q[l, m] = q
    zero = torch.zeros_like(z)
    M = (L + 1) ** 2
    out: list = [None] * M
    gx: list = [zero] * M
    gy: list = [zero] * M
    gz: list = [zero] * M
    for l in range(L + 1):  # noqa: E741
        for m in range(l + 1):
            n = math.sqrt((2 * l + 1) / (4 * math.pi) * math.factorial(l - m) / math.factorial(l + m))
            q = Q[l, m]
            if m == 0:
                out[l * l + l] = n * q
                if gradient and l > 0:
                    gz[l * l + l] = n * Q[l, 1]  # dQ_l0/dz = Q_l1
                continue
            w = math.sqrt(2.0) * n
            i, j = l * l + l + m, l * l + l - m
            out[i], out[j] = w * q * C[m], w * q * S[m]
            if gradient:
                wq = w * m * q
                gx[i], gy[i] = wq * C[m - 1], -wq * S[m - 1]
                gx[j], gy[j] = wq * S[m - 1], wq * C[m - 1]
                if m < l:  # dQ_lm/dz = Q_l,m+1 (0 for m = l)
                    gz[i], gz[j] = w * Q[l, m + 1] * C[m], w * Q[l, m + 1] * S[m]
    Y = torch.stack(out, dim=-1)
    if not gradient:
        return Y
    return Y, torch.stack([torch.stack(gx, -1), torch.stack(gy, -1), torch.stack(gz, -1)], -1)


def legendre(s: torch.Tensor, degree: int, *, derivative: bool = False):
    """``(*B, degree + 1)`` Legendre polynomials P_0 … P_degree at ``s`` (Bonnet's recurrence); with ``derivative``
    also their derivatives (P'_d = P'_(d−2) + (2d − 1) P_(d−1))."""
    P = [torch.ones_like(s)]
    if degree >= 1:
        P.append(s)
    for d in range(2, int(degree) + 1):
        P.append(((2 * d - 1) * s * P[-1] - (d - 1) * P[-2]) / d)
    if not derivative:
        return torch.stack(P, dim=-1)
    D = [torch.zeros_like(s)] + ([torch.ones_like(s)] if degree >= 1 else [])
    for d in range(2, int(degree) + 1):
        D.append(D[-2] + (2 * d - 1) * P[d - 1])
    return torch.stack(P, dim=-1), torch.stack(D, dim=-1)


def _legendre_extended(h: torch.Tensor, degree: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Legendre polynomials of ``h`` on [−1, 1], continued linearly beyond (``P(±1) + P'(±1) (h ∓ 1)``: C¹ in h, and
    tame far outside, where the closing planes decide the value anyway); ``(values, derivatives)``."""
    hc = h.clamp(-1.0, 1.0)
    P, D = legendre(hc, degree, derivative=True)
    return P + D * (h - hc).unsqueeze(-1), D


def _fourier(c: torch.Tensor, s: torch.Tensor, orders: int) -> torch.Tensor:
    """``(*B, 2K + 1)`` [1, cos θ, sin θ, …, cos Kθ, sin Kθ] from ``c = cos θ``, ``s = sin θ`` (Chebyshev recurrence:
    no angle, smooth wherever (c, s) is)."""
    cols, ck, sk = [torch.ones_like(c)], torch.ones_like(c), torch.zeros_like(c)
    for _ in range(int(orders)):
        ck, sk = ck * c - sk * s, sk * c + ck * s
        cols += [ck, sk]
    return torch.stack(cols, dim=-1)


def _smooth_max(a: torch.Tensor, b: torch.Tensor, k: float) -> torch.Tensor:
    """max(a, b) rounded where they are within ``k`` (the quadratic polynomial smooth maximum; C¹, exact beyond:
    within k it is (a + b)/2 + k/4 + (a − b)²/(4k))."""
    h = (k - (a - b).abs()).clamp_min(0.0) / k
    return torch.maximum(a, b) + 0.25 * k * h * h


def _smooth_max_weight(a: torch.Tensor, b: torch.Tensor, k: float) -> torch.Tensor:
    """∂ smooth_max(a, b) / ∂a (and 1 − it is ∂/∂b): 1 beyond k above, 0 beyond k below, 1/2 + (a − b)/(2k) within."""
    return (0.5 + (a - b) / (2 * k)).clamp(0.0, 1.0)


class _RadiusSurface(ABC):
    """What the three spaces share: a linear radius model and its implicit value, the checks of points and blends.
    Each space gives its value (differentiable by autograd: the Hessians and the tests go through it) and the value
    with its closed-form gradient."""

    name = ""
    frame: ModelFrame
    coefficients: torch.Tensor

    @abstractmethod
    def _value(self, x: torch.Tensor) -> torch.Tensor:
        """``(*B,)`` the implicit value at checked ``(*B, 3)`` float64 points."""

    def value(self, x) -> torch.Tensor:
        """``(*B,)`` implicit value at ``(*B, 3)`` world points (negative inside, metres near the surface)."""
        x = _check_points(_as_tensor(x))
        return self._value(x)

    def value_and_gradient(self, x) -> tuple[torch.Tensor, torch.Tensor]:
        """``((*B,), (*B, 3))`` value and its exact world gradient (closed form: the basis's derivatives and the chain
        rule; tested equal to autograd through :meth:`value`)."""
        x = _check_points(_as_tensor(x)).detach()
        with torch.no_grad():
            return self._value_and_gradient(x)

    @abstractmethod
    def _value_and_gradient(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``((*B,), (*B, 3))`` the value and its closed-form world gradient at checked points."""

    def gradient(self, x) -> torch.Tensor:
        """``(*B, 3)`` world gradient of :meth:`value`."""
        return self.value_and_gradient(x)[1]

    def value_gradient_hessian(self, x) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``((*B,), (*B, 3), (*B, 3, 3))`` value, gradient and Hessian, exact (double backward through the basis;
        the points are independent, so one backward per gradient component gives every point's row)."""
        x = _check_points(_as_tensor(x)).detach().requires_grad_(True)
        with torch.enable_grad():
            f = self._value(x)
            (g,) = torch.autograd.grad(f.sum(), x, create_graph=True)
            rows = [torch.autograd.grad(g[..., i].sum(), x, retain_graph=i < 2)[0] for i in range(3)]
        H = torch.stack(rows, dim=-2)
        return f.detach(), g.detach(), 0.5 * (H + H.transpose(-1, -2))

    def normals(self, x) -> torch.Tensor:
        """``(*B, 3)`` outward unit normals."""
        g = self.gradient(x)
        return g / torch.linalg.norm(g, dim=-1, keepdim=True).clamp_min(1e-12)

    def _same_space(self, other, t: float) -> None:
        if not (isinstance(t, (int, float)) and 0.0 <= t <= 1.0):
            raise InvalidArgumentError(f"t must lie in [0, 1]; received {t!r}")
        if type(other) is not type(self) or other.coefficients.shape != self.coefficients.shape:
            raise InvalidArgumentError(
                f"blend needs two {type(self).__name__}s of one basis; received {type(other).__name__} with "
                f"coefficients {tuple(other.coefficients.shape)} against {tuple(self.coefficients.shape)}")

    @property
    def n_coefficients(self) -> int:
        return int(self.coefficients.numel())


# ------------------------------------------------------------------------------------------------- M^sph
class SphericalHarmonicSurface(_RadiusSurface):
    """A star-shaped surface ``|x − c| = r(u)``, ``r(u) = Σ a_lm Y_lm(u)`` (:func:`real_spherical_harmonics`).

    Args:
        coefficients: ``((L + 1)²,)`` a_lm (metres), index ``l² + l + m``.
        centre: ``(3,)`` world point the radius is measured from (inside the shape).
        frame: the model frame (level sets are extracted on its cube); default: one fitted around the sphere of the
            largest radius on a fine sample of directions.
    """

    name = "sph"

    def __init__(self, coefficients, centre, *, frame: ModelFrame | None = None) -> None:
        a = _as_tensor(coefficients).reshape(-1)
        L = math.isqrt(a.numel()) - 1
        if (L + 1) ** 2 != a.numel() or L < 0:
            raise InvalidArgumentError(f"spherical-harmonic coefficients come in (L + 1)² = 1, 4, 9, ...; "
                                       f"received {a.numel()}")
        self.coefficients, self.degree = a, L
        self.centre = _as_tensor(centre).reshape(3)
        self.frame = frame if frame is not None else _frame_around(self)

    def radius(self, u) -> torch.Tensor:
        """``(*B,)`` r at ``(*B, 3)`` unit directions."""
        return real_spherical_harmonics(_as_tensor(u), self.degree) @ self.coefficients

    def _value(self, x: torch.Tensor) -> torch.Tensor:
        d = x - self.centre
        rho = torch.sqrt((d * d).sum(-1).clamp_min(1e-24))
        return rho - self.radius(d / rho.unsqueeze(-1))

    def _value_and_gradient(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        d = x - self.centre
        rho = torch.sqrt((d * d).sum(-1).clamp_min(1e-24))
        u = d / rho.unsqueeze(-1)
        Y, dY = real_spherical_harmonics(u, self.degree, gradient=True)
        r = Y @ self.coefficients
        gu = torch.einsum("...mi,m->...i", dY, self.coefficients)  # (*B, 3) ∇ of Σ a Y in (x, y, z), at u
        gr = (gu - u * (u * gu).sum(-1, keepdim=True)) / rho.unsqueeze(-1)  # ∇_x r(u(x)): (I − u uᵀ) ∇ / ρ
        return rho - r, u - gr

    def sample_surface(self, n: int = 2000) -> torch.Tensor:
        """``(n, 3)`` surface points on a Fibonacci sphere of directions."""
        u = _fibonacci(n)
        return self.centre + self.radius(u).unsqueeze(-1) * u

    def blend(self, other: SphericalHarmonicSurface, t: float) -> SphericalHarmonicSurface:
        """The surface with coefficients ``(1 − t) a_self + t a_other`` (same centre, same degree)."""
        self._same_space(other, t)
        if not torch.allclose(self.centre, other.centre, atol=1e-12, rtol=0):
            raise InvalidArgumentError("blend needs one centre for both surfaces (fit_shape_model_pair shares it)")
        return SphericalHarmonicSurface((1 - t) * self.coefficients + t * other.coefficients, self.centre,
                                        frame=self.frame)

    def to_json(self) -> dict[str, Any]:
        return {"model": self.name, "degree": self.degree, "centre": self.centre.tolist(),
                "coefficients": self.coefficients.tolist(), "units": "m"}


# ------------------------------------------------------------------------------------------------- M^cyl, M^rev
class CylindricalSurface(_RadiusSurface):
    """A surface in cylindrical coordinates about the vertical axis through ``axis`` (x, y), between heights ``z0``
    and ``z1``: ``ρ = r(θ, s)``, ``s = 2 (z − z0)/(z1 − z0) − 1``, closed by the two planes.

    Args:
        coefficients: ``(2K + 1, D + 1)`` (metres): row 0 the constant term, rows 2k − 1 and 2k cos kθ and sin kθ;
            column d the Legendre polynomial P_d(s).
        axis: ``(2,)`` the axis's world (x, y).
        z0, z1: the closing planes' heights (z0 < z1).
        rounding: how far from the rims the smooth maximum departs from the exact one (metres).
    """

    name = "cyl"

    def __init__(self, coefficients, axis, z0: float, z1: float, *, rounding: float = ROUNDING,
                 frame: ModelFrame | None = None) -> None:
        a = _as_tensor(coefficients)
        if a.ndim != 2 or a.shape[0] % 2 != 1:
            raise InvalidArgumentError(f"cylindrical coefficients are (2K + 1, D + 1); received {tuple(a.shape)}")
        if not (np.isfinite(z0) and np.isfinite(z1) and z1 > z0):
            raise InvalidArgumentError(f"the closing planes need z0 < z1; received z0={z0!r}, z1={z1!r}")
        if not rounding > 0:
            raise InvalidArgumentError(f"rounding must be a positive distance; received {rounding!r}")
        self.coefficients, self.orders, self.degree = a, (a.shape[0] - 1) // 2, a.shape[1] - 1
        self.axis = _as_tensor(axis).reshape(2)
        self.z0, self.z1, self.rounding = float(z0), float(z1), float(rounding)
        self.frame = frame if frame is not None else _frame_around(self)

    def _height(self, z: torch.Tensor) -> torch.Tensor:
        return 2 * (z - self.z0) / (self.z1 - self.z0) - 1

    def _basis(self, c: torch.Tensor, s: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """``(*B, 2K + 1, D + 1)`` the products of the angle's and the height's basis (the Legendre polynomials
        continued linearly beyond the closing planes: the side wall's term is C¹ across them)."""
        P, _ = _legendre_extended(self._height(z), self.degree)
        return _fourier(c, s, self.orders).unsqueeze(-1) * P.unsqueeze(-2)

    def radius(self, theta, z) -> torch.Tensor:
        """``(*B,)`` r at angles ``theta`` (rad) and heights ``z`` (metres; continued linearly beyond [z0, z1])."""
        theta, z = _as_tensor(theta), _as_tensor(z)
        return (self._basis(torch.cos(theta), torch.sin(theta), z) * self.coefficients).sum((-1, -2))

    def _wall(self, x: torch.Tensor):
        """What the value and its gradient share at ``(*B, 3)`` points: ``(cos θ, sin θ, ρ, z, F, P, dP)`` — the angle
        and radius about the axis, the height, the Fourier terms and the (continued) Legendre polynomials with their
        derivatives in the normalised height."""
        dx, dy, z = x[..., 0] - self.axis[0], x[..., 1] - self.axis[1], x[..., 2]
        rho = torch.sqrt((dx * dx + dy * dy).clamp_min(1e-24))
        c, s = dx / rho, dy / rho
        P, dP = _legendre_extended(self._height(z), self.degree)
        return c, s, rho, z, _fourier(c, s, self.orders), P, dP

    def _value(self, x: torch.Tensor) -> torch.Tensor:
        _, _, rho, z, F, P, _ = self._wall(x)
        side = rho - torch.einsum("...k,kd,...d->...", F, self.coefficients, P)
        k = self.rounding
        return _smooth_max(_smooth_max(side, self.z0 - z, k), z - self.z1, k)

    def _value_and_gradient(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        c, s, rho, z, F, P, dP = self._wall(x)
        kk = torch.arange(1, self.orders + 1, dtype=F.dtype)
        dF = torch.zeros_like(F)  # d/dθ: cos kθ -> −k sin kθ, sin kθ -> k cos kθ
        dF[..., 1::2], dF[..., 2::2] = -kk * F[..., 2::2], kk * F[..., 1::2]
        A = self.coefficients
        r = torch.einsum("...k,kd,...d->...", F, A, P)
        r_theta = torch.einsum("...k,kd,...d->...", dF, A, P)
        r_h = torch.einsum("...k,kd,...d->...", F, A, dP) * (2.0 / (self.z1 - self.z0))
        side = rho - r
        # ∇ρ = (c, s, 0), ∇θ = (−s, c, 0)/ρ, ∇z = (0, 0, 1)
        g_side = torch.stack([c + r_theta * s / rho, s - r_theta * c / rho, -r_h], -1)
        k = self.rounding
        lo, hi = self.z0 - z, z - self.z1
        f1 = _smooth_max(side, lo, k)
        w1 = _smooth_max_weight(side, lo, k)
        w2 = _smooth_max_weight(f1, hi, k)
        e_z = torch.zeros_like(g_side)
        e_z[..., 2] = 1.0
        g1 = w1.unsqueeze(-1) * g_side - (1 - w1).unsqueeze(-1) * e_z
        g = w2.unsqueeze(-1) * g1 + (1 - w2).unsqueeze(-1) * e_z
        return _smooth_max(f1, hi, k), g

    def value_gradient_hessian(self, x) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``((*B,), (*B, 3), (*B, 3, 3))`` value, gradient and Hessian; the Hessian by symmetrised central differences
        (1 µm) of the closed-form gradient — here three times faster than double backward through the basis and the
        smooth maxima, and within ~1e-7 of it relative to its largest entry (tested)."""
        x = _check_points(_as_tensor(x)).detach()
        f, g = self.value_and_gradient(x)
        return f, g, hessian_by_differences(self.gradient, x, 1e-6)

    def sample_surface(self, n: int = 2000) -> torch.Tensor:
        """``(≈ n, 3)`` points on the side wall, a grid of angles and heights."""
        m = max(4, int(math.sqrt(n)))
        th, z = torch.meshgrid(torch.linspace(0, 2 * math.pi, m + 1, dtype=torch.float64)[:-1],
                               torch.linspace(self.z0, self.z1, m, dtype=torch.float64), indexing="ij")
        r = self.radius(th, z)
        return torch.stack([self.axis[0] + r * torch.cos(th), self.axis[1] + r * torch.sin(th), z], -1).reshape(-1, 3)

    def blend(self, other: CylindricalSurface, t: float) -> CylindricalSurface:
        """The surface with coefficients ``(1 − t) a_self + t a_other`` and closing planes at ``(1 − t) z_self +
        t z_other`` (same axis and basis; the radius is a function of the normalised height, so the blend is the
        straight line in the space)."""
        self._same_space(other, t)
        if not torch.allclose(self.axis, other.axis, atol=1e-12, rtol=0) or self.rounding != other.rounding:
            raise InvalidArgumentError("blend needs one axis and one rounding for both surfaces "
                                       "(fit_shape_model_pair shares them)")
        a = (1 - t) * self.coefficients + t * other.coefficients
        return type(self)(a if type(self) is CylindricalSurface else a[0], self.axis,
                          (1 - t) * self.z0 + t * other.z0, (1 - t) * self.z1 + t * other.z1,
                          rounding=self.rounding, frame=self.frame)

    def to_json(self) -> dict[str, Any]:
        return {"model": self.name, "orders": self.orders, "degree": self.degree, "axis": self.axis.tolist(),
                "z0": self.z0, "z1": self.z1, "rounding": self.rounding,
                "coefficients": self.coefficients.tolist(), "units": "m"}


class RevolutionSurface(CylindricalSurface):
    """A surface of revolution about the vertical axis through ``axis``: ``ρ = r(s)``, ``coefficients (D + 1,)``
    on the Legendre polynomials of the normalised height (:class:`CylindricalSurface` with no angular terms)."""

    name = "rev"

    def __init__(self, coefficients, axis, z0: float, z1: float, *, rounding: float = ROUNDING,
                 frame: ModelFrame | None = None) -> None:
        a = _as_tensor(coefficients)
        super().__init__(a.reshape(1, -1), axis, z0, z1, rounding=rounding, frame=frame)


# ------------------------------------------------------------------------------------------------- paths
class CoefficientPath:
    """The straight path between two surfaces of one parametrised space, γ(t) = ``start.blend(end, t)``: the seed's
    deformation in M^sph, M^cyl, M^rev, the shape path that :func:`~graspmoduli.transfer` carries a grasp along.

    It offers what the transfer asks of a path — ``value(x, t)``, ``value_and_gradient(x, t)``, ``at(t)`` (the
    blended surface, an :class:`~graspmoduli.surfaces.ImplicitSurface`), ``frame``, ``start`` and ``end`` — and no
    variance (the parametrised shapes are mean shapes). ``linear`` says whether it is also the blend of its ends'
    implicit values (true for ``sph``; not for ``cyl`` and ``rev``, whose closing planes meet the side wall in a smooth
    maximum): only then may their grid values be mixed.

    Raises:
        InvalidArgumentError: the two are not of one space, basis and centre (axis), or their frames differ.
    """

    def __init__(self, start, end) -> None:
        if not isinstance(start, _RadiusSurface):
            raise InvalidArgumentError(f"a coefficient path joins two parametrised shapes; received "
                                       f"{type(start).__name__}")
        start.blend(end, 0.5)  # the same space, basis and centre, or a clear error now
        if not start.frame.same_as(end.frame):
            raise InvalidArgumentError("the two shapes live in different model frames; fit them with "
                                       "fit_shape_model_pair")
        self.start, self.end, self.frame = start, end, start.frame
        self.linear = isinstance(start, SphericalHarmonicSurface)
        self._last: tuple[float, _RadiusSurface] | None = None

    def at(self, t: float):
        t = float(t)
        if not 0.0 <= t <= 1.0:
            raise InvalidArgumentError(f"t must lie in [0, 1]; received {t}")
        if self._last is None or self._last[0] != t:
            self._last = (t, self.start if t == 0.0 else self.end if t == 1.0 else self.start.blend(self.end, t))
        return self._last[1]

    def value(self, x, t: float) -> torch.Tensor:
        return self.at(t).value(x)

    def gradient(self, x, t: float) -> torch.Tensor:
        return self.at(t).gradient(x)

    def value_and_gradient(self, x, t: float) -> tuple[torch.Tensor, torch.Tensor]:
        return self.at(t).value_and_gradient(x)


# ------------------------------------------------------------------------------------------------- fitting
def _fibonacci(n: int) -> torch.Tensor:
    """``(n, 3)`` near-uniform unit vectors (a Fibonacci sphere)."""
    i = torch.arange(n, dtype=torch.float64) + 0.5
    z = 1 - 2 * i / n
    r = torch.sqrt((1 - z * z).clamp_min(0))
    phi = math.pi * (3 - math.sqrt(5)) * i
    return torch.stack([r * torch.cos(phi), r * torch.sin(phi), z], -1)


def _frame_around(surface) -> ModelFrame:
    """A model frame whose cube holds the surface with room around it (the GP's fill: 2/3 of the half side)."""
    return ModelFrame.fit(surface.sample_surface(4000).detach())


def _points_of(observation) -> torch.Tensor:
    if hasattr(observation, "visual"):
        pts = torch.cat([_as_tensor(observation.visual).reshape(-1, 3), _as_tensor(observation.haptic).reshape(-1, 3)])
    else:
        pts = _as_tensor(observation).reshape(-1, 3)
    if pts.shape[0] < 10 or not bool(torch.isfinite(pts).all()):
        raise InvalidArgumentError(f"a shape model needs at least 10 finite surface points; received {pts.shape[0]}")
    return pts


def _solve(A: torch.Tensor, y: torch.Tensor, rough: torch.Tensor, smoothing: float) -> torch.Tensor:
    """argmin ‖A a − y‖² / N + smoothing · Σ rough_j a_j², by the normal equations (a tiny ridge keeps them
    definite where a basis function has no data)."""
    n = A.shape[0]
    M = A.T @ A / n + torch.diag(smoothing * rough + 1e-10)
    return torch.linalg.solve(M, A.T @ y / n)


def fit_shape_model(observation, model: str, *, centre=None, heights: tuple[float, float] | None = None,
                    degree: int | None = None, orders: int | None = None, smoothing: float | None = None,
                    frame: ModelFrame | None = None):
    """Fit a parametrised shape to an observation's points (the depth view's and the touches').

    The radius of every point about the centre (``"sph"``) or the vertical axis (``"cyl"``, ``"rev"``) is
    regressed on the basis by least squares, with a roughness penalty ``smoothing · Σ w_j a_j²`` that fills the
    unseen side smoothly: ``w = (l (l + 1))²`` for the harmonics, ``(k² + d (d + 1))²`` for the cylindrical terms,
    nothing on the constant. For the cylindrical spaces the closing planes are at the lowest and highest point
    (``heights`` to set them), and points within 5 mm of either (the caps) are not used for the radius.

    Args:
        observation: an :class:`~graspmoduli.sensing.Observation` or ``(N, 3)`` world points.
        model: ``"sph"``, ``"cyl"`` or ``"rev"``.
        centre: ``(3,)`` the centre (sph) or ``(2,)`` / ``(3,)`` a point of the axis (cyl, rev); default the centre
            of the points' bounding box.
        degree: harmonic degree L (sph, default 6) or Legendre degree D (cyl 4, rev 6); ``orders``: Fourier orders K
            (cyl, default 4).
        smoothing: the roughness penalty's weight (default per model, :data:`SMOOTHING`).
        frame: the model frame for level sets (default: one fitted around the surface).
    """
    if model == "gp":
        raise InvalidArgumentError("fit_shape_model fits the parametrised shapes (sph, cyl, rev); the GP is "
                                   "GPImplicitSurface(observation)")
    if model not in SMOOTHING:
        raise InvalidArgumentError(f"unknown shape model {model!r}; choose one of {', '.join(SHAPE_MODELS)}")
    for name, v in (("degree", degree), ("orders", orders)):
        if v is not None and (int(v) != v or v < 0):
            raise InvalidArgumentError(f"{name} must be a non-negative integer; received {v!r}")
    if orders is not None and model != "cyl":
        raise InvalidArgumentError(f"orders (the Fourier orders in the angle) are the cylindrical model's; {model} "
                                   "has none")
    if heights is not None and model == "sph":
        raise InvalidArgumentError("heights (the closing planes) are the cylindrical models'; sph has none")
    smoothing = SMOOTHING[model] if smoothing is None else float(smoothing)
    if not (np.isfinite(smoothing) and smoothing >= 0):
        raise InvalidArgumentError(f"smoothing must be a non-negative number; received {smoothing!r}")
    pts = _points_of(observation)
    lo, hi = pts.min(0).values, pts.max(0).values
    c = (lo + hi) / 2 if centre is None else _as_tensor(centre).reshape(-1)
    if model == "sph":
        L = SPH_DEGREE if degree is None else int(degree)
        if c.numel() != 3:
            raise InvalidArgumentError(f"a spherical-harmonic centre is a (3,) point; received {c.numel()} values")
        d = pts - c
        rho = torch.linalg.norm(d, dim=-1)
        if bool((rho < 1e-6).any()):
            raise InvalidArgumentError("an observed point lies at the centre of the spherical-harmonic fit")
        A = real_spherical_harmonics(d / rho.unsqueeze(-1), L)
        ls = torch.cat([torch.full((2 * l + 1,), float(l), dtype=torch.float64) for l in range(L + 1)])  # noqa: E741
        a = _solve(A, rho, (ls * (ls + 1)) ** 2, smoothing)
        return SphericalHarmonicSurface(a, c, frame=frame)
    K = 0 if model == "rev" else (CYL_ORDERS if orders is None else int(orders))
    D = (REV_DEGREE if model == "rev" else CYL_DEGREE) if degree is None else int(degree)
    if K < 0 or D < 0:
        raise InvalidArgumentError(f"orders and degree must be non-negative; received {K}, {D}")
    z0, z1 = (float(lo[2]), float(hi[2])) if heights is None else (float(heights[0]), float(heights[1]))
    if not z1 > z0:
        raise InvalidArgumentError(f"the points span no height (z {z0:.4f}..{z1:.4f} m): a cylindrical or revolution "
                                   "shape needs a side wall between its closing planes")
    axis = c[:2]
    cls = RevolutionSurface if model == "rev" else CylindricalSurface
    proto = cls(torch.zeros((2 * K + 1, D + 1)) if model == "cyl" else torch.zeros(D + 1), axis, z0, z1,
                frame=ModelFrame.fit(pts))
    wall = (pts[:, 2] > z0 + CAP_BAND) & (pts[:, 2] < z1 - CAP_BAND)
    if int(wall.sum()) < 10:
        raise InvalidArgumentError(f"fewer than 10 points lie between the closing planes (z {z0:.3f}..{z1:.3f} m, "
                                   f"{CAP_BAND * 1e3:g} mm away from each): nothing to fit the side wall to")
    p = pts[wall]
    dx, dy = p[:, 0] - axis[0], p[:, 1] - axis[1]
    rho = torch.sqrt(dx * dx + dy * dy).clamp_min(1e-9)
    B = proto._basis(dx / rho, dy / rho, p[:, 2]).reshape(p.shape[0], -1)
    k = torch.cat([torch.zeros(1), torch.arange(1, K + 1).repeat_interleave(2)]).to(torch.float64)
    dd = torch.arange(D + 1, dtype=torch.float64)
    rough = ((k[:, None] ** 2 + (dd * (dd + 1))[None, :]) ** 2).reshape(-1)
    a = _solve(B, rho, rough, smoothing).reshape(2 * K + 1, D + 1)
    return cls(a if model == "cyl" else a[0], axis, z0, z1, frame=frame)


def fit_shape_model_pair(obs1, obs2, model: str, **kw):
    """Fit two observations with one model in one shared frame and with one centre (sph) or one vertical axis (cyl,
    rev; each keeps its own closing planes), so that :class:`CoefficientPath` joins them. The centre (axis) is the
    first's own (its bounding-box centre, unless ``centre`` is given), so the first is fitted exactly as
    :func:`fit_shape_model` fits it alone: a grasp planned on it starts on the same surface. Returns the two
    surfaces."""
    p1, p2 = _points_of(obs1), _points_of(obs2)
    c = kw.pop("centre", None)
    if c is None:
        c = (p1.min(0).values + p1.max(0).values) / 2
    s1 = fit_shape_model(p1, model, centre=c, **kw)
    s2 = fit_shape_model(p2, model, centre=c, **kw)
    frame = ModelFrame.fit(torch.cat([s1.sample_surface(4000), s2.sample_surface(4000)]).detach())
    s1.frame = s2.frame = frame
    return s1, s2
