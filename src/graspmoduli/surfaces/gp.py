"""Gaussian-process implicit surfaces (GPIS) on GPyTorch model objects, with a fast exact path.

Sign convention (the seed's, used everywhere in graspmoduli): the GP regresses an implicit function f
with f < 0 inside, f = 0 on the surface and f > 0 outside. Observed surface points (visual and haptic)
are targets 0, one interior anchor is -1 and ``n_exterior`` anchors on a sphere around the data are +1.
The outward normal is n = ∇m / |∇m| of the posterior mean m.

Frames: the GP lives in a *model frame* (:class:`~graspmoduli.objects.ModelFrame`), the world mapped by a
similarity transform into the cube of side L (default 3) centred at the origin. Public methods take and
return **world** coordinates (metres); values of m and its variance are in the model's dimensionless
units (targets ±1), gradients are with respect to world coordinates (``∇_world m = scale * ∇_model m``).

Two prediction paths give the same numbers:

* :meth:`GPImplicitSurface.predict_gpytorch` — GPyTorch's own ``ExactGP`` prediction (the reference);
* the fast path (:meth:`mean`, :meth:`variance`, :meth:`gradient`, ...) — one dense Cholesky factor
  ``L L^T = K + σ² I`` of the kernel matrix that the *library's kernel module* computes, cached
  ``α = K^{-1} y``, and chunked BLAS products: ``m(x) = k(x, X) α`` and
  ``v(x) = k(x, x) - |L^{-1} k(X, x)|²``. New observations extend ``L`` by a rank-k block update
  (:meth:`add_observations`) instead of a refactorisation.

Hyper-parameters (the Matérn length-scale, optionally σ²) are fitted by type-II maximum likelihood with
L-BFGS-B on GPyTorch's exact marginal likelihood (:meth:`GPImplicitSurface.fit_hyperparameters`,
:mod:`graspmoduli.surfaces.hyperparameters`). How this is built and how each hand-written part measures
against GPyTorch's own configurations: ``docs/design/gp.md``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator
from typing import Literal

import gpytorch
import torch
from gpytorch.kernels import Kernel

from graspmoduli._threads import fixed_threads, reproducible
from graspmoduli._validation import as_points, check_spread
from graspmoduli.errors import (
    DegenerateInputError,
    InputDataWarning,
    InvalidArgumentError,
    InvalidPointsError,
    NumericalError,
)
from graspmoduli.objects.frame import ModelFrame
from graspmoduli.sensing.observation import Observation
from graspmoduli.surfaces import _thin_plate as _tp
from graspmoduli.surfaces.base import hessian_by_differences
from graspmoduli.surfaces.hyperparameters import HyperparameterFit, fit_exact_mll
from graspmoduli.surfaces.kernels import (
    ThinPlateKernel,
    d2profile_weight,
    dprofile_over_r,
    matern32_kernel,
    radial_profile,
)

__all__ = ["BlendedExpansion", "GPImplicitSurface", "blend_value_gradient_hessian", "can_blend", "fibonacci_sphere",
           "make_kernel", "radial_expansion", "thin_plate_mean", "thin_plate_mean_expansion", "thin_plate_moments"]

KernelName = Literal["thin_plate", "matern32"]

#: kernel-matrix elements per prediction chunk (m test points x N training points): 2**18 doubles = 2 MiB, so a
#: chunk's distance matrix stays in a core's L2 cache through the passes over it. Measured against 32 MiB chunks
#: (2-core CPU, 110,592 grid points, N = 221): mean 3.2x, mean + variance 2.1x, mean + gradient 1.5x faster.
_CHUNK_ELEMENTS = 1 << 18
_R_FLOOR = 1e-6  # model units: where radial_expansion stops evaluating the Hessian weight w(r)


def fibonacci_sphere(n: int, radius: float = 1.0, dtype: torch.dtype = torch.float64, z_min: float = -1.0
                     ) -> torch.Tensor:
    """``(n, 3)`` nearly uniform points on a sphere of ``radius`` centred at the origin (golden spiral),
    restricted to the cap ``z >= z_min * radius`` (equal area; ``z_min = -1``: the whole sphere)."""
    i = torch.arange(n, dtype=dtype) + 0.5
    z = 1 - (1 - z_min) * i / n
    rho = torch.sqrt(torch.clamp(1 - z * z, min=0))
    phi = math.pi * (3 - math.sqrt(5)) * i
    return radius * torch.stack([rho * torch.cos(phi), rho * torch.sin(phi), z], dim=-1)


def make_kernel(kernel: KernelName | Kernel, side: float = 3.0) -> Kernel:
    """The seed's kernels by name: ``"thin_plate"`` (R = sqrt(3) * side) or ``"matern32"`` (l = 1).

    A gpytorch ``Kernel`` instance is returned unchanged.
    """
    if isinstance(kernel, Kernel):
        return kernel
    if kernel == "thin_plate":
        return ThinPlateKernel(R=math.sqrt(3.0) * side)
    if kernel == "matern32":
        return matern32_kernel(lengthscale=1.0)
    raise InvalidArgumentError(f"kernel must be 'thin_plate', 'matern32' or a gpytorch Kernel; received {kernel!r}")


def _chunked(xm: torch.Tensor, n_train: int, chunk_size: int | None = None) -> Iterator[torch.Tensor]:
    """Rows of ``xm`` in chunks of ``chunk_size`` (default: ~2 MiB of an (m, n_train) kernel matrix, >= 256 rows)."""
    m = chunk_size or max(256, _CHUNK_ELEMENTS // max(n_train, 1))
    for i in range(0, xm.shape[0], m):
        yield xm[i : i + m]


def _hessian_by_moments(c: torch.Tensor, X: torch.Tensor, Bw: torch.Tensor, Da: torch.Tensor) -> torch.Tensor:
    """``(m, 3, 3)`` Σ_i Bw_i δ_i δ_iᵀ + Da I, δ_i = c − X_i, by moments: s0 c cᵀ − c s1ᵀ − s1 cᵀ + S2 (68x
    faster than forming δ)."""
    s1 = Bw @ X
    cs1 = c.unsqueeze(-1) * s1.unsqueeze(-2)
    H = (Bw @ (X.unsqueeze(-1) * X.unsqueeze(-2)).reshape(-1, 9)).reshape(-1, 3, 3) - cs1 - cs1.transpose(1, 2)
    H += Bw.sum(-1)[:, None, None] * (c.unsqueeze(-1) * c.unsqueeze(-2))
    H.diagonal(dim1=-2, dim2=-1).add_(Da.unsqueeze(-1))
    return H


def radial_expansion(c: torch.Tensor, X: torch.Tensor, alpha: torch.Tensor, profiles, gradient: bool = True,
                     hessian: bool = False) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
    """``K(c, X)``, ``∇ Σ_i α_i k(|c − X_i|)`` and its Hessian at model points ``c (m, 3)``, from one distance
    matrix (|a|² + |b|² − 2ab: faster than cdist here). ``profiles``: ``(k, k'/r, w)`` of
    :mod:`graspmoduli.surfaces.kernels.radial`; the Hessian is Σ_i α_i [(k'/r)_i I + w_i δ_i δ_iᵀ],
    δ_i = c − X_i, with w evaluated at max(r, 1e-6) (model units; below that w δδᵀ is at most ~6e-6 |α_i|,
    and the floor keeps the moment form free of inf − inf). Returns ``(K (m, N), G (m, 3) or None,
    H (m, 3, 3) or None)``, model units."""
    k, dk, w = profiles
    r = ((c * c).sum(-1, keepdim=True) + (X * X).sum(-1) - 2.0 * c @ X.T).clamp_min_(0.0).sqrt_()
    Ks = k(r)
    G = H = None
    if gradient or hessian:
        D = dk(r)
        Da = D @ alpha
        if gradient:
            G = c * Da.unsqueeze(-1) - D @ (alpha.unsqueeze(-1) * X)
        if hessian:
            H = _hessian_by_moments(c, X, w(r.clamp_min(_R_FLOOR)) * alpha, Da)
    return Ks, G, H


@reproducible  # Xᵀα sums over the training points: MKL splits that among threads
def thin_plate_moments(X: torch.Tensor, alpha: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The training-side constants of :func:`thin_plate_mean_expansion`: ``(Σα, Xᵀα, |X_i|², [α, α X], Σ α|X|²)``."""
    xx = (X * X).sum(-1)
    return alpha.sum(), X.T @ alpha, xx, torch.cat([alpha.unsqueeze(-1), alpha.unsqueeze(-1) * X], dim=-1), xx @ alpha


def thin_plate_mean_expansion(c: torch.Tensor, X: torch.Tensor, alpha: torch.Tensor, R: float,
                              hessian: bool = False, moments: tuple[torch.Tensor, ...] | None = None,
                              gradient: bool = True) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
    """``Σ_i α_i k(r_i)``, its gradient and (``hessian``) Hessian at model points ``c (m, 3)`` for the thin-plate
    kernel k(r) = 2r³ − 3Rr² + R³ — what :func:`radial_expansion` gives through ``K @ α``, with fewer passes
    over the (m, N) distance matrix (the hot loop of grasp optimisation): the r² parts are moments of the
    training points in closed form,

        Σ α_i r_i² = |c|² Σα − 2 c·(Σ α_i X_i) + Σ α_i |X_i|²,    k'/r = 6 (r − R),

    so only r and r³ are formed, and one product ``r @ [α, α X]`` gives the gradient. ``moments``: those of
    :func:`thin_plate_moments` (X, α), if the caller keeps them. Returns ``(mean part (m,), G (m, 3) or None
    (``gradient=False``), H (m, 3, 3) or None)``, model units."""
    sa, aX, xx, A, xxa = thin_plate_moments(X, alpha) if moments is None else moments
    cc = (c * c).sum(-1)
    r2 = torch.addmm(xx.unsqueeze(0), c, X.T, alpha=-2.0).add_(cc.unsqueeze(-1)).clamp_min_(0.0)
    r = r2.sqrt()
    G = H = None
    if gradient or hessian:
        rA = r @ A  # (m, 4): r α and r (α X)
        G = 6.0 * (c * (rA[:, :1] - R * sa) - (rA[:, 1:] - R * aX)) if gradient else None
        if hessian:
            H = _hessian_by_moments(c, X, alpha * 6.0 / r.clamp_min(_R_FLOOR), 6.0 * (rA[:, 0] - R * sa))
    r3a = r2.mul_(r) @ alpha  # r2 is r³ from here
    r2a = cc * sa - 2.0 * (c @ aX) + xxa
    return 2.0 * r3a - 3.0 * R * r2a + R**3 * sa, G, H


def _compiled(*tensors: torch.Tensor) -> bool:
    """Whether :func:`thin_plate_mean` takes the compiled pass for these tensors (CPU, float64)."""
    return all(t.device.type == "cpu" and t.dtype == torch.float64 for t in tensors)


def thin_plate_mean(c: torch.Tensor, X: torch.Tensor, alpha: torch.Tensor, R: float, hessian: bool = False,
                    gradient: bool = True, moments: tuple[torch.Tensor, ...] | None = None
                    ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
    """What :func:`thin_plate_mean_expansion` gives, by the compiled single pass over the training points
    (:mod:`graspmoduli.surfaces._thin_plate`) for CPU float64 tensors — the mean's hot path, about 4-12x faster than
    the torch expansion, values only — and by the torch expansion otherwise (``moments`` are that one's): other
    dtypes or devices, and inputs that need a graph (gradients on and an input that requires them)."""
    if not _compiled(c, X, alpha) or (torch.is_grad_enabled() and (c.requires_grad or X.requires_grad
                                                                   or alpha.requires_grad)):
        return thin_plate_mean_expansion(c, X, alpha, R, hessian, moments, gradient)
    cn, Xn, an = (t.detach().contiguous().numpy() for t in (c, X, alpha))
    m = cn.shape[0]
    f = torch.empty(m, dtype=torch.float64)
    G = torch.empty(m, 3, dtype=torch.float64) if gradient else None
    _tp.thin_plate_value_gradient(cn, Xn, an, float(R), bool(gradient), f.numpy(),
                                  (G if gradient else torch.empty(0, 3, dtype=torch.float64)).numpy())
    H = None
    if hessian:
        H = torch.empty(m, 3, 3, dtype=torch.float64)
        _tp.thin_plate_hessian(cn, Xn, an, float(R), _R_FLOOR, H.numpy())
    return f, G, H


class _ImplicitGP(gpytorch.models.ExactGP):
    """The GPyTorch model: constant prior mean (fixed) and the given kernel, no output scaling."""

    def __init__(self, train_x: torch.Tensor, train_y: torch.Tensor, likelihood, kernel: Kernel, prior_mean: float):
        super().__init__(train_x, train_y, likelihood)
        self.mean_module = gpytorch.means.ConstantMean()
        self.mean_module.constant.data.fill_(prior_mean)
        self.mean_module.constant.requires_grad_(False)
        self.covar_module = kernel

    def forward(self, x: torch.Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


class GPImplicitSurface(torch.nn.Module):
    """A GP implicit surface fitted to an observation.

    Args:
        observation: an :class:`~graspmoduli.sensing.Observation`, or an ``(N, 3)`` array of world surface
            points (N >= 3, not all collinear).
        kernel: ``"thin_plate"`` (default, R = sqrt(3) L), ``"matern32"`` (l = 1) or a gpytorch ``Kernel``
            acting on model coordinates.
        noise: Gaussian observation noise variance σ² (the seed's 0.1), in model units², on every
            training value (data and anchors).
        frame: the model frame. Default: :meth:`ModelFrame.fit` to the observation's points. Pass one
            shared frame to surfaces that will be compared or deformed into each other.
        side: cube side L for the default frame and the default kernels.
        interior_point: ``(3,)`` world point with target -1. Default: the centre of the data's bounding box.
        n_exterior: number of +1 anchors (the seed's 15), on a sphere around the cube centre.
        exterior_radius: their radius as a fraction of L/2 (inside the cube, outside the data's sphere).
        interior_value, exterior_value, surface_value: the regression targets (-1, +1, 0).
        prior_mean: the GP's constant prior mean (0: the seed's plain GP regression).

    Raises:
        InvalidPointsError: empty, NaN/inf or mis-shaped points.
        DegenerateInputError: fewer than 3 points, all duplicated or collinear.
        OutOfModelCubeError: with an explicit ``frame``, data that map outside its cube.
        NumericalError: the kernel matrix is not positive definite even with jitter.
    """

    def __init__(
        self,
        observation: Observation | torch.Tensor,
        *,
        kernel: KernelName | Kernel = "thin_plate",
        noise: float = 0.1,
        frame: ModelFrame | None = None,
        side: float = 3.0,
        interior_point: torch.Tensor | None = None,
        n_exterior: int = 15,
        exterior_radius: float = 0.97,
        interior_value: float = -1.0,
        exterior_value: float = 1.0,
        surface_value: float = 0.0,
        prior_mean: float = 0.0,
    ) -> None:
        super().__init__()
        if isinstance(observation, Observation):
            pts = observation.points
        else:
            if isinstance(observation, torch.Tensor) and observation.dtype != torch.float64:
                warnings.warn(
                    f"points given as {observation.dtype}; the GP computes in float64", InputDataWarning, stacklevel=2
                )
            pts = as_points(observation, "points", min_count=0)
        if pts.shape[0] < 3:
            raise DegenerateInputError(
                f"a GP implicit surface needs at least 3 surface points; received {pts.shape[0]}"
            )
        pts = as_points(pts, "observation points", min_count=3)
        check_spread(pts, "observation points")
        if not (noise > 0 and math.isfinite(noise)):
            raise InvalidArgumentError(f"noise must be a positive variance; received {noise!r}")
        if n_exterior < 0:
            raise InvalidArgumentError(f"n_exterior must be >= 0; received {n_exterior}")
        if frame is None:
            frame = ModelFrame.fit(pts, side=side)
        else:
            frame.check_inside(pts, "observation points")
        if not 0 < exterior_radius <= 1:
            raise InvalidArgumentError(f"exterior_radius must be in (0, 1]; received {exterior_radius}")
        self.frame = frame
        self.noise = float(noise)
        self.surface_value = float(surface_value)
        self.prior_mean = float(prior_mean)
        dtype = torch.float64
        xm = frame.to_model(pts)
        if interior_point is None:
            inner = ((xm.min(dim=0).values + xm.max(dim=0).values) / 2).reshape(1, 3)
        else:
            ip = as_points(torch.as_tensor(interior_point, dtype=dtype).reshape(1, 3), "interior_point")
            frame.check_inside(ip, "interior_point")
            inner = frame.to_model(ip)
        outer = fibonacci_sphere(n_exterior, exterior_radius * frame.side / 2, dtype=dtype)
        self.n_data = int(xm.shape[0])
        self.n_anchor = 1 + n_exterior
        train_x = torch.cat([xm, inner, outer], dim=0)
        train_y = torch.cat(
            [
                torch.full((self.n_data,), self.surface_value, dtype=dtype),
                torch.full((1,), float(interior_value), dtype=dtype),
                torch.full((n_exterior,), float(exterior_value), dtype=dtype),
            ]
        )
        # index of each training row: True for surface data, False for anchors
        self.register_buffer("is_data", torch.cat([torch.ones(self.n_data, dtype=torch.bool),
                                                   torch.zeros(self.n_anchor, dtype=torch.bool)]))
        likelihood = gpytorch.likelihoods.GaussianLikelihood(
            noise_constraint=gpytorch.constraints.GreaterThan(1e-8)
        ).to(dtype)
        likelihood.noise = torch.tensor(self.noise, dtype=dtype)
        likelihood.raw_noise.requires_grad_(False)
        self.model = _ImplicitGP(train_x, train_y, likelihood, make_kernel(kernel, side=frame.side).to(dtype),
                                 self.prior_mean).to(dtype)
        self.model.eval()
        self._dk = dprofile_over_r(self.kernel)
        self._k = radial_profile(self.kernel)
        self._w = d2profile_weight(self.kernel)
        #: ``(k, k'/r, w)`` of the kernel when it is radial with closed-form derivatives (else None)
        self.radial_profiles = None if self._dk is None or self._k is None else (self._k, self._dk, self._w)
        self.register_buffer("L", torch.empty(0, 0, dtype=dtype))
        self.register_buffer("alpha", torch.empty(0, dtype=dtype))
        self.register_buffer("z", torch.empty(0, dtype=dtype))
        self.refit()

    # ------------------------------------------------------------------ training data
    @property
    def kernel(self) -> Kernel:
        """The gpytorch kernel (acting on model coordinates)."""
        return self.model.covar_module

    @property
    def likelihood(self) -> gpytorch.likelihoods.GaussianLikelihood:
        """The gpytorch Gaussian likelihood holding the noise σ²."""
        return self.model.likelihood

    @property
    def train_x(self) -> torch.Tensor:
        """``(N, 3)`` all training inputs in model coordinates (data, then anchors, then added data)."""
        return self.model.train_inputs[0]

    @property
    def train_y(self) -> torch.Tensor:
        """``(N,)`` training targets."""
        return self.model.train_targets

    @property
    def data_points(self) -> torch.Tensor:
        """``(n, 3)`` the observed surface points in world coordinates."""
        return self.frame.to_world(self.train_x[self.is_data])

    @property
    def anchor_points(self) -> torch.Tensor:
        """``(1 + n_exterior, 3)`` the interior and exterior anchors in world coordinates."""
        return self.frame.to_world(self.train_x[~self.is_data])

    def _kernel_matrix(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """Dense ``k(a, b)`` from the kernel module.

        Calls the module's ``forward`` directly when it has no ``active_dims``: ``Kernel.__call__`` wraps
        the result in a lazily evaluated tensor whose bookkeeping cost about twice the arithmetic on a
        4096 x 1000 block (measured), and it is evaluated at once anyway.
        """
        with torch.no_grad():
            if self.kernel.active_dims is None:
                return self.kernel.forward(a, b)
            return self.kernel(a, b).to_dense()

    def _kernel_diag(self, a: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            if self.kernel.active_dims is None:
                return self.kernel.forward(a, a, diag=True)
            return self.kernel(a, a, diag=True)

    def refit(self) -> None:
        """Factorise ``K + σ² I`` from scratch (after changing hyperparameters)."""
        X, y = self.train_x, self.train_y
        K = self._kernel_matrix(X, X)
        self.noise = float(self.likelihood.noise.detach().reshape(()))
        self.L = self._cholesky(K + self.noise * torch.eye(K.shape[0], dtype=K.dtype, device=K.device))
        self.z = torch.linalg.solve_triangular(self.L, (y - self.prior_mean).unsqueeze(-1), upper=False).squeeze(-1)
        self.alpha = torch.linalg.solve_triangular(self.L.T, self.z.unsqueeze(-1), upper=True).squeeze(-1)

    @staticmethod
    def _cholesky(A: torch.Tensor) -> torch.Tensor:
        """The lower Cholesky factor of ``A`` (with jitter if needed), computed with one thread
        (:func:`~graspmoduli._threads.fixed_threads`): MKL's factor depends on the thread count in the last
        bits, and the planner amplifies that into another grasp."""
        with fixed_threads():
            L, info = torch.linalg.cholesky_ex(A)
            if int(info) == 0:
                return L
            scale = float(A.diagonal().abs().mean())
            for rel in (1e-10, 1e-8, 1e-6):
                L, info = torch.linalg.cholesky_ex(A + rel * scale * torch.eye(A.shape[0], dtype=A.dtype,
                                                                                device=A.device))
                if int(info) == 0:
                    warnings.warn(f"kernel matrix needed jitter {rel * scale:.2e} to factorise", InputDataWarning,
                                  stacklevel=3)
                    return L
        raise NumericalError(
            f"the {A.shape[0]}x{A.shape[0]} kernel matrix is not positive definite (Cholesky failed at minor "
            f"{int(info)}); for the thin-plate kernel every point must lie within R of every other"
        )

    @reproducible  # the triangular solves and Bᵀ B sum over the N training points
    def add_observations(self, points: torch.Tensor, value: float | None = None) -> None:
        """Add k surface points (e.g. new touches) by a rank-k extension of the Cholesky factor.

        With ``L L^T = K + σ² I`` and new inputs X_n, the factor of the grown matrix is
        ``[[L, 0], [B^T, C]]`` with ``B = L^{-1} K(X, X_n)`` and ``C C^T = K(X_n, X_n) + σ² I - B^T B``:
        O(N² k) instead of O(N³). The result equals a refit (tested).

        Args:
            points: ``(k, 3)`` world points inside the model cube.
            value: their target (default: the surface value 0).

        Raises:
            InvalidPointsError: bad shape or non-finite values.
            OutOfModelCubeError: a point maps outside the model cube.
        """
        p = as_points(points, "points", min_count=1, device=self.L.device)
        self.frame.check_inside(p, "new observation points")
        xn = self.frame.to_model(p)
        yn = torch.full((xn.shape[0],), self.surface_value if value is None else float(value),
                        dtype=xn.dtype, device=xn.device)
        X = self.train_x
        B = torch.linalg.solve_triangular(self.L, self._kernel_matrix(X, xn), upper=False)  # (N, k)
        S = self._kernel_matrix(xn, xn) + self.noise * torch.eye(xn.shape[0], dtype=xn.dtype, device=xn.device)
        C = self._cholesky(S - B.T @ B)
        N, k = self.L.shape[0], xn.shape[0]
        L = torch.zeros(N + k, N + k, dtype=self.L.dtype, device=self.L.device)
        L[:N, :N] = self.L
        L[N:, :N] = B.T
        L[N:, N:] = C
        zn = torch.linalg.solve_triangular(C, (yn - self.prior_mean - B.T @ self.z).unsqueeze(-1), upper=False)
        self.L = L
        self.z = torch.cat([self.z, zn.squeeze(-1)])
        self.alpha = torch.linalg.solve_triangular(L.T, self.z.unsqueeze(-1), upper=True).squeeze(-1)
        self.is_data = torch.cat([self.is_data, torch.ones(k, dtype=torch.bool, device=self.is_data.device)])
        self.n_data += k
        self.model.set_train_data(torch.cat([X, xn]), torch.cat([self.train_y, yn]), strict=False)

    def fit_hyperparameters(self, max_iter: int = 100, learn_noise: bool = False) -> HyperparameterFit:
        """Maximise the exact marginal log-likelihood over the kernel's hyperparameters (L-BFGS-B).

        Type-II maximum likelihood, ``θ* = argmax_θ log p(y | X, θ)`` with
        ``log p = -½ (y - μ)ᵀ (K_θ + σ² I)⁻¹ (y - μ) - ½ log|K_θ + σ² I| - (N/2) log 2π`` over all training
        rows (data and anchors), by :func:`~graspmoduli.surfaces.hyperparameters.fit_exact_mll`: scipy's
        L-BFGS-B on GPyTorch's raw parameters, the likelihood and its gradient from a dense Cholesky
        factor. Meant for the Matérn kernel's length-scale; the thin-plate kernel has none (only
        ``learn_noise``). Refactorises afterwards.

        Args:
            max_iter: L-BFGS iterations at most (it usually stops on its tolerances well before).
            learn_noise: also fit the noise variance σ².

        Returns:
            A :class:`~graspmoduli.surfaces.hyperparameters.HyperparameterFit`: the loss -log p / N per
            iteration, the iteration and evaluation counts, convergence and the fitted values.

        Raises:
            InvalidArgumentError: nothing to fit, or ``max_iter < 1``.
        """
        if max_iter < 1:
            raise InvalidArgumentError(f"max_iter must be >= 1; received {max_iter}")
        params = [(f"covar_module.{n}", p) for n, p in self.kernel.named_parameters() if p.requires_grad]
        if learn_noise:
            self.likelihood.raw_noise.requires_grad_(True)
            params.append(("likelihood.noise_covar.raw_noise", self.likelihood.raw_noise))
        if not params:
            raise InvalidArgumentError(
                f"{type(self.kernel).__name__} has no hyperparameters to fit; use learn_noise=True to fit σ²"
            )
        try:
            with fixed_threads():  # its Cholesky factors: one result whatever the thread count
                result = fit_exact_mll(self.model, params, max_iter=max_iter)
        finally:
            self.likelihood.raw_noise.requires_grad_(False)
            self.model.eval()
            self.likelihood.eval()
        self.refit()
        return result

    # ------------------------------------------------------------------ prediction (fast path)
    def _chunks(self, xm: torch.Tensor, chunk_size: int | None) -> Iterator[torch.Tensor]:
        return _chunked(xm, self.L.shape[0], chunk_size)

    def _prep(self, x: torch.Tensor) -> tuple[torch.Tensor, tuple[int, ...]]:
        """Validate ``(*B, 3)`` (or ``(3,)``) world points; return ``(M, 3)`` model points and ``B``."""
        t = x if isinstance(x, torch.Tensor) else torch.as_tensor(x)
        single = t.ndim == 1
        if single and tuple(t.shape) != (3,):
            raise InvalidPointsError(f"x must have shape (*B, 3) or (3,); received shape {tuple(t.shape)}")
        t = as_points(t.reshape(1, 3) if single else t, "x", min_count=0, batched=True, device=self.L.device)
        return self.frame.to_model(t.reshape(-1, 3)), (() if single else tuple(t.shape[:-1]))

    @torch.no_grad()
    def predict(
        self, x: torch.Tensor, *, mean: bool = True, variance: bool = False, gradient: bool = False,
        hessian: bool = False, chunk_size: int | None = None,
    ) -> dict[str, torch.Tensor]:
        """Posterior quantities at world points, chunked over the points.

        Args:
            x: ``(*B, 3)`` world points (or one ``(3,)`` point, giving scalars).
            mean, variance, gradient, hessian: which quantities to return.
            chunk_size: test points per chunk (default: ~2 MiB of kernel matrix per chunk, at least 256 points).

        Returns:
            A dict with ``"mean"`` ``(*B,)``, ``"variance"`` ``(*B,)`` (of the latent f, noise excluded),
            ``"gradient"`` ``(*B, 3)`` (∇_world of the mean) and ``"hessian"`` ``(*B, 3, 3)`` (∇²_world of
            the mean), as requested.
        """
        xm, batch = self._prep(x)
        X = self.train_x
        out: dict[str, list[torch.Tensor]] = {k: [] for k, w in (("mean", mean), ("variance", variance),
                                                                  ("gradient", gradient), ("hessian", hessian)) if w}
        fused = (gradient or hessian) and self.radial_profiles is not None
        R = self.thin_plate_radius
        tp = R is not None and not variance  # the mean's fast path
        moments = thin_plate_moments(X, self.alpha) if tp and not _compiled(X, self.alpha) else None
        s = self.frame.scale
        for c in self._chunks(xm, chunk_size):
            f = Ks = G = H = None
            if tp:
                f, G, H = thin_plate_mean(c, X, self.alpha, R, hessian, gradient, moments)
            elif fused:
                Ks, G, H = radial_expansion(c, X, self.alpha, self.radial_profiles, gradient, hessian)
            elif mean or variance:
                Ks = self._kernel_matrix(c, X)  # (m, N)
            if mean:
                out["mean"].append((Ks @ self.alpha if f is None else f) + self.prior_mean)
            if variance:  # (never on the thin-plate mean path: Ks is set)
                V = torch.linalg.solve_triangular(self.L, Ks.T, upper=False)  # (N, m)
                out["variance"].append(torch.clamp(self._kernel_diag(c) - (V * V).sum(0), min=0.0))
            if gradient:
                out["gradient"].append((self._mean_gradient_model(c, X) if G is None else G) * s)
            if hessian:
                out["hessian"].append((self._mean_hessian_model(c, X) if H is None else H) * (s * s))
        res = {}
        for k, parts in out.items():
            t = torch.cat(parts) if parts else torch.empty(0, dtype=X.dtype)
            shape = batch + {"gradient": (3,), "hessian": (3, 3)}.get(k, ())
            res[k] = t.reshape(shape)
        return res

    @property
    def thin_plate_radius(self) -> float | None:
        """R of a plain :class:`ThinPlateKernel` (the mean then has the fast path
        :func:`thin_plate_mean_expansion`), else None."""
        return float(self.kernel.R) if type(self.kernel) is ThinPlateKernel else None

    def mean_state(self) -> tuple:
        """What the posterior mean depends on, to tell later whether it changed (:meth:`mean_unchanged`): α and the
        training inputs (the tensors, and their in-place versions), the prior mean, the kernel's hyperparameters and
        the frame. A refit or an added observation replaces α; a hyperparameter set by hand changes the kernel's."""
        kernel = tuple(t.detach().clone() for t in (*self.kernel.parameters(), *self.kernel.buffers()))
        return (self.alpha, self.alpha._version, self.train_x, self.train_x._version, float(self.prior_mean), kernel,
                self.frame)

    def mean_unchanged(self, state: tuple) -> bool:
        """True while the mean is the one :meth:`mean_state` gave ``state`` for."""
        alpha, alpha_v, x, x_v, prior, kernel, frame = state
        live = (*self.kernel.parameters(), *self.kernel.buffers())
        return (self.alpha is alpha and self.alpha._version == alpha_v and self.train_x is x
                and self.train_x._version == x_v and float(self.prior_mean) == prior and self.frame == frame
                and len(live) == len(kernel) and all(torch.equal(t, v) for t, v in zip(live, kernel)))

    def _mean_gradient_model(self, c: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
        """``(m, 3)`` ∇_model m at model points ``c``."""
        if self._dk is not None:
            D = self._dk(torch.cdist(c, X))  # (m, N): k'(r)/r (only for kernels without a profile)
            # Σ_i α_i (k'/r)_i (c - X_i) = c (D α) - D (α ⊙ X)
            return c * (D @ self.alpha).unsqueeze(-1) - D @ (self.alpha.unsqueeze(-1) * X)
        c = c.detach().clone().requires_grad_(True)
        with torch.enable_grad():
            m = self.kernel(c, X).to_dense() @ self.alpha
            (g,) = torch.autograd.grad(m.sum(), c)
        return g

    def _mean_hessian_model(self, c: torch.Tensor, X: torch.Tensor, h: float = 1e-5) -> torch.Tensor:
        """``(m, 3, 3)`` ∇²_model m at model points ``c`` by central differences (step ``h`` model units) of
        :meth:`_mean_gradient_model`: any kernel (gpytorch's distance has no double backward), and the
        reference the radial closed form is tested against."""
        return hessian_by_differences(lambda p: self._mean_gradient_model(p, X), c, h).detach()

    def mean(self, x: torch.Tensor) -> torch.Tensor:
        """``(*B,)`` posterior mean m(x) of f at ``(*B, 3)`` world points (negative inside)."""
        return self.predict(x)["mean"]

    value = mean  # the ImplicitSurface protocol's name

    def variance(self, x: torch.Tensor) -> torch.Tensor:
        """``(*B,)`` posterior variance of the latent f at ``(*B, 3)`` world points."""
        return self.predict(x, mean=False, variance=True)["variance"]

    @property
    def prior_variance(self) -> float:
        """The prior variance k(x, x) of f (the kernels are stationary: the same everywhere), model units²."""
        z = torch.zeros(1, 3, dtype=self.L.dtype, device=self.L.device)
        return float(self._kernel_diag(z).reshape(()))

    def mean_and_variance(self, x: torch.Tensor, chunk_size: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``((*B,), (*B,))`` posterior mean and variance at ``(*B, 3)`` world points."""
        r = self.predict(x, variance=True, chunk_size=chunk_size)
        return r["mean"], r["variance"]

    def gradient(self, x: torch.Tensor) -> torch.Tensor:
        """``(*B, 3)`` ∇_world m at ``(*B, 3)`` world points."""
        return self.predict(x, mean=False, gradient=True)["gradient"]

    def value_and_gradient(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``((*B,), (*B, 3))`` mean and its world gradient."""
        r = self.predict(x, gradient=True)
        return r["mean"], r["gradient"]

    def value_gradient_hessian(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``((*B,), (*B, 3), (*B, 3, 3))`` mean, world gradient and world Hessian, from one distance matrix."""
        r = self.predict(x, gradient=True, hessian=True)
        return r["mean"], r["gradient"], r["hessian"]

    def normals(self, x: torch.Tensor) -> torch.Tensor:
        """``(*B, 3)`` outward unit normals ∇m/|∇m| (zero where the gradient vanishes)."""
        g = self.gradient(x)
        n = torch.linalg.norm(g, dim=-1, keepdim=True)
        return torch.where(n > 1e-12, g / n.clamp_min(1e-300), torch.zeros_like(g))

    @torch.no_grad()
    def posterior_covariance(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``((M,), (M, M))`` the posterior mean and the joint covariance of the latent f at ``(M, 3)`` world points:
        ``k(x, x) − Bᵀ B`` with ``B = L⁻¹ k(X, x)`` (model units)."""
        xm, _ = self._prep(x)
        B = torch.linalg.solve_triangular(self.L, self._kernel_matrix(self.train_x, xm), upper=False)
        cov = self._kernel_matrix(xm, xm) - B.T @ B
        return B.T @ self.z + self.prior_mean, (cov + cov.T) / 2

    @torch.no_grad()
    def sample_posterior(self, x: torch.Tensor, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """``(n, M)`` joint posterior samples of the latent f at ``(M, 3)`` world points (negative eigenvalues of
        the covariance, round-off, clipped to 0)."""
        mean, cov = self.posterior_covariance(x)
        w, V = torch.linalg.eigh(cov)
        root = V * w.clamp_min(0.0).sqrt()
        eps = torch.randn(int(n), mean.shape[0], dtype=mean.dtype, generator=generator)
        return mean + eps @ root.T

    @torch.no_grad()
    def variance_gradient(self, x: torch.Tensor) -> torch.Tensor:
        """``(*B, 3)`` ∇_world of the posterior variance (for variance-seeking touch strategies).

        ``∇v(x) = -2 Σ_i w_i ∇k(x, X_i)`` with ``w = K^{-1} k(X, x)``.
        """
        xm, batch = self._prep(x)
        X = self.train_x
        parts = []
        for c in self._chunks(xm, None):
            Ks = self._kernel_matrix(c, X)
            W = torch.cholesky_solve(Ks.T, self.L).T  # (m, N) = k(x, X) K^{-1}
            if self._dk is not None:
                D = self._dk(torch.cdist(c, X)) * W
                g = -2.0 * (c * D.sum(-1, keepdim=True) - D @ X)
            else:
                cc = c.detach().clone().requires_grad_(True)
                with torch.enable_grad():
                    kx = self.kernel(cc, X).to_dense()
                    (g,) = torch.autograd.grad((kx * W).sum(), cc)
                g = -2.0 * g
            parts.append(g * self.frame.scale)
        return torch.cat(parts).reshape(batch + (3,))

    # ------------------------------------------------------------------ reference path
    def predict_gpytorch(self, x: torch.Tensor, *, chunk_size: int = 4096) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and variance through GPyTorch's default ``ExactGP`` prediction (the slow reference).

        Uses the library's settings as they are (for N > 800 GPyTorch solves with conjugate gradients
        unless ``gpytorch.settings.max_cholesky_size`` says otherwise).
        """
        xm, batch = self._prep(x)
        self.model.eval()
        self.likelihood.eval()
        means, variances = [], []
        with torch.no_grad(), fixed_threads():  # GPyTorch factorises the training covariance here
            for i in range(0, xm.shape[0], chunk_size):
                f = self.model(xm[i : i + chunk_size])
                means.append(f.mean)
                variances.append(f.variance)
        return torch.cat(means).reshape(batch), torch.cat(variances).reshape(batch)

    def extra_repr(self) -> str:
        return (f"kernel={type(self.kernel).__name__}, n_data={self.n_data}, n_anchor={self.n_anchor}, "
                f"noise={self.noise}, side={self.frame.side}, scale={self.frame.scale:.4g}")


def can_blend(surfaces) -> bool:
    """Whether :func:`blend_value_gradient_hessian` can evaluate these GP surfaces in one expansion: all
    :class:`GPImplicitSurface` in one frame, with the same radial kernel (same class and equal parameters
    and buffers — compared as they are now, so a refitted hyperparameter is seen)."""
    if not surfaces or not all(isinstance(s, GPImplicitSurface) and s.radial_profiles is not None for s in surfaces):
        return False
    first = surfaces[0]
    ref = list(first.kernel.state_dict().values())
    for s in surfaces[1:]:
        if type(s.kernel) is not type(first.kernel) or not s.frame.same_as(first.frame):
            return False
        state = list(s.kernel.state_dict().values())
        if len(state) != len(ref) or not all(torch.equal(a, b) for a, b in zip(state, ref)):
            return False
    return True


def _shared_expansion(surfaces, weights) -> tuple[torch.Tensor, torch.Tensor]:
    """The training points and weighted α of ``Σ_j w_j m_j``: concatenated, except that of two surfaces where one's
    training points begin with all of the other's (a surface and its copy updated by
    :meth:`GPImplicitSurface.add_observations`, as a verify round's path joins them) each shared point appears once
    with the sum of its two weighted α — the same function with half the kernel evaluations."""
    if len(surfaces) == 2:
        (a, wa), (b, wb) = sorted(zip(surfaces, weights), key=lambda p: p[0].train_x.shape[0])
        n = a.train_x.shape[0]
        if b.train_x.shape[0] >= n and torch.equal(b.train_x[:n], a.train_x):
            alpha = float(wb) * b.alpha  # a new tensor: the surfaces' own α are not changed
            alpha[:n] += float(wa) * a.alpha
            return b.train_x, alpha  # b's own training points, read only
    return (torch.cat([s.train_x for s in surfaces]),
            torch.cat([float(w) * s.alpha for s, w in zip(surfaces, weights)]))


class BlendedExpansion:
    """``Σ_j w_j m_j`` of GP surfaces (see :func:`can_blend`) prepared for repeated evaluation: the training
    points and weighted α are joined once (concatenated; a point two surfaces share as a prefix once, see
    :func:`_shared_expansion`), and (thin plate, torch expansion) the training-side moments taken of them.

    Calling it is :func:`blend_value_gradient_hessian`. :meth:`current` says whether the surfaces are still
    the ones it was built from, with the means it was built from (:meth:`GPImplicitSurface.mean_unchanged`)."""

    def __init__(self, surfaces, weights) -> None:
        if not can_blend(surfaces):
            raise InvalidArgumentError("BlendedExpansion needs GP surfaces in one frame with the same radial kernel "
                                       f"(see can_blend); received {[type(s).__name__ for s in surfaces]}")
        self.first = surfaces[0]
        self._surfaces, self._states = list(surfaces), [s.mean_state() for s in surfaces]
        self.X, self.alpha = _shared_expansion(surfaces, weights)
        self.prior = sum(float(w) * s.prior_mean for s, w in zip(surfaces, weights))
        self.R = self.first.thin_plate_radius
        self.moments = (None if self.R is None or _compiled(self.X, self.alpha)
                        else thin_plate_moments(self.X, self.alpha))

    def current(self, surfaces) -> bool:
        """True while these are the surfaces this expansion was built from, each with the same mean."""
        return (len(surfaces) == len(self._surfaces)
                and all(s is s0 and s.mean_unchanged(st) for s, s0, st in zip(surfaces, self._surfaces, self._states)))

    @torch.no_grad()
    def __call__(self, x: torch.Tensor, hessian: bool = True):
        xm, batch = self.first._prep(x)
        X, alpha, sc = self.X, self.alpha, self.first.frame.scale
        fs, gs, hs = [], [], []
        for c in _chunked(xm, X.shape[0]):
            if self.R is not None:
                f, G, H = thin_plate_mean(c, X, alpha, self.R, hessian, True, self.moments)
            else:
                Ks, G, H = radial_expansion(c, X, alpha, self.first.radial_profiles, True, hessian)
                f = Ks @ alpha
            fs.append(f + self.prior)
            gs.append(G * sc)
            if hessian:
                hs.append(H * (sc * sc))

        def joined(parts, *tail):
            return parts[0] if len(parts) == 1 else (torch.cat(parts) if parts else torch.empty(0, *tail, dtype=X.dtype))

        H = joined(hs, 3, 3).reshape(batch + (3, 3)) if hessian else None
        return joined(fs).reshape(batch), joined(gs, 3).reshape(batch + (3,)), H


def blend_value_gradient_hessian(surfaces, weights, x: torch.Tensor, hessian: bool = True):
    """``Σ_j w_j m_j`` of GP surfaces (see :func:`can_blend`), its world gradient and (``hessian``) Hessian
    at ``(*B, 3)`` world points, from one kernel expansion over all their training points (shared ones once): the path
    γ(t) = (1 − t) m₁ + t m₂ in one pass instead of two. Returns ``(f, g, H or None)``. For repeated calls
    with the same surfaces and weights keep a :class:`BlendedExpansion`."""
    return BlendedExpansion(surfaces, weights)(x, hessian)
