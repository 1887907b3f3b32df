"""Type-II maximum likelihood for an exact GPyTorch GP: L-BFGS-B on the exact marginal log-likelihood.

The objective is GPyTorch's ``ExactMarginalLogLikelihood`` divided by N (its convention), evaluated with a
dense Cholesky factor at every size (``max_cholesky_size``: no conjugate gradients, no stochastic log-det),
so the loss and its autograd gradient are exact. scipy's L-BFGS-B (the optimiser behind botorch's
``fit_gpytorch_mll``) works on the *raw*, unconstrained parameters of GPyTorch (``raw_lengthscale``,
``raw_noise``: the positive values are softplus images of them), inside a box ``raw_bounds`` that keeps
the kernel matrix representable.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import gpytorch
import numpy as np
import torch
from linear_operator.utils.errors import NotPSDError
from scipy.optimize import minimize

__all__ = ["HyperparameterFit", "fit_exact_mll"]

#: Cholesky for any N the fit meets: the marginal likelihood and its gradient are then exact
_DENSE = 10**6
#: the objective returned where the Cholesky factorisation fails (L-BFGS-B backtracks from it)
_FAILED = 1e10


@dataclass(frozen=True)
class HyperparameterFit:
    """The result of :func:`fit_exact_mll`.

    Attributes:
        losses: the negative marginal log-likelihood per training point, -log p(y | X, θ) / N, at the
            start and after each L-BFGS iteration (``losses[0]`` the start, ``losses[-1]`` the end).
        n_iterations: L-BFGS iterations taken.
        n_evaluations: objective + gradient evaluations (one Cholesky factorisation each).
        converged: scipy's success flag (a tolerance was met before ``max_iter``).
        message: scipy's termination message.
        parameters: the fitted values by name, in GPyTorch's constrained (positive) space, e.g.
            ``{"covar_module.lengthscale": 0.62}``.
    """

    losses: tuple[float, ...]
    n_iterations: int
    n_evaluations: int
    converged: bool
    message: str
    parameters: dict[str, float | list[float]]

    @property
    def loss(self) -> float:
        """The final negative marginal log-likelihood per training point."""
        return self.losses[-1]

    def to_json(self) -> dict:
        return asdict(self) | {"losses": list(self.losses)}


def _constrained_values(model: torch.nn.Module, names: list[str]) -> dict[str, float | list[float]]:
    """``{"covar_module.lengthscale": value, ...}``: each raw parameter's constrained value (GPyTorch names
    ``raw_x`` the parameter behind the property ``x``); a parameter without such a property under its own name."""
    out: dict[str, float | list[float]] = {}
    for name in names:
        owner_name, _, attr = name.rpartition(".")
        owner = model.get_submodule(owner_name)
        public = attr.removeprefix("raw_")
        if public == attr or not hasattr(owner, public):
            public = attr
        t = getattr(owner, public).detach().reshape(-1)
        out[f"{owner_name}.{public}" if owner_name else public] = float(t[0]) if t.numel() == 1 else t.tolist()
    return out


def fit_exact_mll(model: gpytorch.models.ExactGP, params: list[tuple[str, torch.nn.Parameter]], *,
                  max_iter: int = 100, raw_bounds: tuple[float, float] = (-15.0, 15.0), gtol: float = 1e-6,
                  ftol: float = 1e-10) -> HyperparameterFit:
    """Maximise the exact marginal log-likelihood of ``model`` over ``params`` with L-BFGS-B.

    Args:
        model: an ExactGP with its training data set; left in train mode (the caller switches back).
        params: ``(name, parameter)`` pairs to optimise (names as in ``model.named_parameters()``), all
            float64; the others stay as they are.
        max_iter: L-BFGS iterations at most.
        raw_bounds: box on every raw parameter entry (softplus(-15) = 3e-7, softplus(15) = 15).
        gtol, ftol: scipy L-BFGS-B tolerances on the projected gradient and the relative loss decrease.

    Returns:
        A :class:`HyperparameterFit`; the parameters hold the best point L-BFGS-B returned.
    """
    tensors = [p for _, p in params]
    sizes = [p.numel() for p in tensors]
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
    x_train, y_train = model.train_inputs[0], model.train_targets
    model.train()
    model.likelihood.train()
    n_eval = 0

    def assign(theta: np.ndarray) -> None:
        chunks = torch.as_tensor(theta, dtype=tensors[0].dtype, device=tensors[0].device).split(sizes)
        with torch.no_grad():
            for p, c in zip(tensors, chunks):
                p.copy_(c.reshape(p.shape))

    def objective(theta: np.ndarray) -> tuple[float, np.ndarray]:
        nonlocal n_eval
        n_eval += 1
        assign(theta)
        for p in tensors:
            p.grad = None
        try:
            with gpytorch.settings.max_cholesky_size(_DENSE):
                loss = -mll(model(x_train), y_train)
            loss.backward()
        except (NotPSDError, torch.linalg.LinAlgError):
            return _FAILED, np.zeros_like(theta)
        value = float(loss.detach())
        if not math.isfinite(value):
            return _FAILED, np.zeros_like(theta)
        grad = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in tensors])
        return value, grad.detach().cpu().numpy().astype(np.float64)

    theta0 = torch.cat([p.detach().reshape(-1) for p in tensors]).cpu().numpy().astype(np.float64)
    losses = [objective(theta0)[0]]
    res = minimize(objective, theta0, jac=True, method="L-BFGS-B", bounds=[raw_bounds] * theta0.size,
                   callback=lambda intermediate_result: losses.append(float(intermediate_result.fun)),
                   options={"maxiter": max_iter, "gtol": gtol, "ftol": ftol})
    assign(res.x)
    for p in tensors:
        p.grad = None
    return HyperparameterFit(losses=tuple(losses), n_iterations=int(res.nit), n_evaluations=n_eval,
                             converged=bool(res.success), message=str(res.message),
                             parameters=_constrained_values(model, [n for n, _ in params]))
