import json
import math

import gpytorch
import pytest
import torch

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.surfaces import GPImplicitSurface
from graspmoduli.surfaces.hyperparameters import HyperparameterFit


def _exact_nll(X, y, lengthscale, noise):
    """-log p(y | X, l) / N of the zero-mean Matérn-3/2 GP, from the formula (no gpytorch)."""
    a = math.sqrt(3.0) * torch.cdist(X, X) / lengthscale
    K = (1 + a) * torch.exp(-a) + noise * torch.eye(X.shape[0], dtype=X.dtype)
    L = torch.linalg.cholesky(K)
    z = torch.linalg.solve_triangular(L, y.unsqueeze(-1), upper=False).squeeze(-1)
    n = X.shape[0]
    return float(0.5 * (z @ z) + torch.log(L.diagonal()).sum() + 0.5 * n * math.log(2 * math.pi)) / n


def _adam(gp, n_iter=100, lr=0.05):
    """The Adam loop L-BFGS replaced (100 iterations at lr 0.05)."""
    gp.model.train()
    gp.likelihood.train()
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(gp.likelihood, gp.model)
    opt = torch.optim.Adam([gp.kernel.raw_lengthscale], lr=lr)
    with gpytorch.settings.max_cholesky_size(10**6):
        for _ in range(n_iter):
            opt.zero_grad()
            (-mll(gp.model(gp.train_x), gp.train_y)).backward()
            opt.step()
    gp.model.eval()
    gp.likelihood.eval()
    return float(gp.kernel.lengthscale.detach())


@pytest.fixture(scope="module")
def small_obs(sphere_obs):
    # a small problem: 40 depth points and the 5 touches (+ 16 anchors)
    return type(sphere_obs)(sphere_obs.visual[::4][:40], sphere_obs.haptic, sphere_obs.haptic_normals)


@pytest.mark.slow
def test_lbfgs_reaches_the_grid_optimum_and_beats_adam(small_obs):
    gp = GPImplicitSurface(small_obs, kernel="matern32")
    X, y, noise = gp.train_x, gp.train_y, gp.noise
    fit = gp.fit_hyperparameters()
    l_fit = float(gp.kernel.lengthscale.detach())
    nll_fit = _exact_nll(X, y, l_fit, noise)
    # the reported loss is the same exact objective
    assert fit.loss == pytest.approx(nll_fit, abs=1e-9)
    # a fine log grid over l (0.5 % steps) brackets the optimum: L-BFGS is at least as good as its best point
    grid = torch.logspace(math.log10(0.1), math.log10(10.0), 925, dtype=torch.float64).tolist()
    nlls = [_exact_nll(X, y, ls, noise) for ls in grid]
    i = min(range(len(grid)), key=nlls.__getitem__)
    assert 0 < i < len(grid) - 1  # an interior optimum
    assert nll_fit <= nlls[i] + 1e-10
    assert l_fit == pytest.approx(grid[i], rel=0.01)
    # and at least as good as the former Adam loop
    ref = GPImplicitSurface(small_obs, kernel="matern32")
    l_adam = _adam(ref)
    assert nll_fit <= _exact_nll(X, y, l_adam, noise) + 1e-12


def test_fit_result_is_typed_and_serialises(small_obs):
    gp = GPImplicitSurface(small_obs, kernel="matern32")
    fit = gp.fit_hyperparameters()
    assert isinstance(fit, HyperparameterFit)
    assert fit.converged and 1 <= fit.n_iterations <= 100 and fit.n_evaluations >= fit.n_iterations
    assert len(fit.losses) == fit.n_iterations + 1
    assert all(b <= a + 1e-12 for a, b in zip(fit.losses, fit.losses[1:]))  # monotone
    assert fit.parameters["covar_module.lengthscale"] == pytest.approx(float(gp.kernel.lengthscale.detach()))
    assert json.loads(json.dumps(fit.to_json()))["losses"] == list(fit.losses)
    # the fast path is refactorised with the fitted length-scale and the model is back in eval mode
    assert not gp.model.training and not gp.kernel.raw_lengthscale.grad
    x = gp.data_points[:10]
    with gpytorch.settings.max_cholesky_size(10_000):
        m_ref, v_ref = gp.predict_gpytorch(x)
    m, v = gp.mean_and_variance(x)
    assert torch.allclose(m, m_ref, atol=1e-10) and torch.allclose(v, v_ref, atol=1e-10)


def test_max_iter_bounds_the_iterations(small_obs):
    gp = GPImplicitSurface(small_obs, kernel="matern32")
    fit = gp.fit_hyperparameters(max_iter=1)
    assert fit.n_iterations == 1 and not fit.converged
    assert fit.losses[-1] < fit.losses[0]
    with pytest.raises(InvalidArgumentError, match="max_iter"):
        gp.fit_hyperparameters(max_iter=0)


def test_noise_fit_on_thin_plate(small_obs):
    gp = GPImplicitSurface(small_obs, kernel="thin_plate")
    fit = gp.fit_hyperparameters(learn_noise=True)
    sigma2 = fit.parameters["likelihood.noise_covar.noise"]
    assert sigma2 != pytest.approx(0.1) and gp.noise == pytest.approx(sigma2)
    assert fit.losses[-1] < fit.losses[0]
    assert not gp.likelihood.raw_noise.requires_grad  # fixed again afterwards
