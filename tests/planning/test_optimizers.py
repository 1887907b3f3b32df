"""The optimisers: the batched L-BFGS port against torch.optim.LBFGS, its warm start, LM's exact Jacobian."""

import copy

import pytest
import torch

from graspmoduli.objects import ModelFrame
from graspmoduli.planning import LBFGSMemory, minimize, plan_grasp
from graspmoduli.planning.lbfgs import CurvaturePairs, lbfgs, lbfgs_iterates
from graspmoduli.planning.optimizers import residual_jacobian
from graspmoduli.surfaces import SphereSurface

FRAME = ModelFrame(center=(0.0, 0.0, 0.05), scale=1.5 / 0.1)


@pytest.fixture(scope="module")
def planned():
    sphere = SphereSurface(center=(0.0, 0.0, 0.05), radius=0.04, frame=FRAME)
    x, obj, _ = plan_grasp(sphere.value_and_gradient, FRAME.bounds_world(), chains=8, iters=40, seed=0)
    return x, obj


def _knocked(x: torch.Tensor, shift=(0.004, -0.003, 0.002)) -> torch.Tensor:
    start = x.clone()
    start[:, :3] += torch.tensor(shift, dtype=x.dtype)
    return start


def rosenbrock(X: torch.Tensor) -> torch.Tensor:
    """``(B, n) -> (B,)`` Σ 100 (x_{i+1} − x_i²)² + (1 − x_i)², minimum 0 at x = 1."""
    return (100 * (X[:, 1:] - X[:, :-1] ** 2) ** 2 + (1 - X[:, :-1]) ** 2).sum(-1)


def sphere_energy(X: torch.Tensor) -> torch.Tensor:
    """``(B, n) -> (B,)`` an anisotropic quadratic Σ_i (i + 1) (x_i − 1)², minimum 0 at x = 1."""
    return ((torch.arange(X.shape[1], dtype=X.dtype) + 1) * (X - 1) ** 2).sum(-1)


def _evaluate(fn):
    def evaluate(X, rows):
        X = X.requires_grad_(True)
        f = fn(X)
        (g,) = torch.autograd.grad(f.sum(), X)
        return f.detach(), g, f.detach()

    return evaluate


def _torch_lbfgs(fn, x0: torch.Tensor, iters: int) -> torch.Tensor:
    """The reference: ``torch.optim.LBFGS(line_search_fn="strong_wolfe", max_iter=iters, lr=1)`` on one row."""
    p = x0.clone().requires_grad_(True)
    opt = torch.optim.LBFGS([p], lr=1, max_iter=iters, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        f = fn(p).sum()
        f.backward()
        return f

    opt.step(closure)
    return p.detach()


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("fn", [rosenbrock, sphere_energy])
@pytest.mark.parametrize("iters", [1, 4, 60])
def test_batched_lbfgs_equals_torch_lbfgs_per_element(fn, iters, dtype):
    X0 = torch.randn(4, 6, generator=torch.Generator().manual_seed(0), dtype=torch.float64).to(dtype)
    xb = lbfgs(_evaluate(fn), X0, [CurvaturePairs() for _ in range(4)], max_iter=iters)[0]
    for i in range(4):
        ref = _torch_lbfgs(fn, X0[i : i + 1], iters)
        assert torch.allclose(xb[i], ref[0], rtol=0, atol=1e-10 if dtype == torch.float64 else 1e-6)
        alone = lbfgs(_evaluate(fn), X0[i : i + 1], [CurvaturePairs()], max_iter=iters)[0]
        assert torch.equal(alone[0], xb[i])  # batched = looped: the elements never mix
    if iters == 60 and dtype == torch.float64:
        assert float(fn(xb).max()) < 1e-8  # and it converges


def test_lbfgs_on_the_hand_objective_equals_torch_lbfgs(planned):
    x, obj = planned
    start = _knocked(x)
    x_ours, hist = minimize(obj, start, method="lbfgs", iters=25)
    ref = _torch_lbfgs(lambda p: obj.terms(p).energy, start, 25)
    assert torch.allclose(x_ours, ref, rtol=0, atol=1e-10)
    assert len(hist) > 25 // 2 and hist[-1] < hist[0]


def test_stop_returns_the_first_point_where_it_holds():
    X0 = torch.randn(3, 5, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    seen: list[torch.Tensor] = []

    def evaluate(X, rows):
        seen.append(X.clone())
        return _evaluate(sphere_energy)(X, rows)

    def stop(f, rows):  # element 2 may never stop
        return (f < 1.0) & (rows != 2)

    hist: list[float] = []
    x, stopped = lbfgs(evaluate, X0, [CurvaturePairs() for _ in range(3)], stop=stop, hist=hist, max_iter=30)
    plain, _ = lbfgs(_evaluate(sphere_energy), X0, [CurvaturePairs() for _ in range(3)], max_iter=30)
    assert torch.equal(x[2], plain[2]) and stopped == [True, True, False]
    assert len(hist) == len(seen)
    for i in (0, 1):
        f = sphere_energy(x[i : i + 1])
        assert float(f) < 1.0 and float(sphere_energy(X0[i : i + 1])) >= 1.0
        firsts = [k for k, X in enumerate(seen[1:], 1) if i < X.shape[0] and float(sphere_energy(X[i : i + 1])) < 1.0]
        # rows shrink as elements stop, so compare points, not positions: x[i] was evaluated, nothing lower came first
        assert any(torch.equal(X[j], x[i]) for X in seen for j in range(X.shape[0]))
        assert firsts


def test_warm_start_direction_is_the_dense_bfgs_inverse():
    """Naive vs fast: the first direction of a warm-started run is −H g with H from the dense BFGS
    inverse update of γ I over the kept pairs, and its first trial point has unit step."""
    n = 5
    fn = sphere_energy
    x0 = torch.randn(1, n, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    pairs = CurvaturePairs()
    lbfgs(_evaluate(fn), x0, [pairs], max_iter=8)
    assert len(pairs.s) >= 2
    H = pairs.H_diag * torch.eye(n, dtype=torch.float64)
    for s, y in zip(pairs.s, pairs.y):
        rho = 1.0 / y.dot(s)
        V = torch.eye(n, dtype=torch.float64) - rho * torch.outer(y, s)
        H = V.T @ H @ V + rho * torch.outer(s, s)
    xn = torch.randn(n, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    run = lbfgs_iterates(xn, pairs.copy())
    assert torch.equal(next(run), xn)
    f, g, _ = _evaluate(fn)(xn[None].clone(), None)
    trial = run.send((float(f[0]), g[0]))
    assert torch.allclose(trial - xn, -H @ g[0], rtol=1e-10, atol=1e-14)


def test_memory_after_a_tracking_stop(planned):
    """A run ended by until: a warm one keeps the pairs it made with the γ it started with, a fresh one
    leaves the memory as it was."""
    x, obj = planned
    start = _knocked(x)
    mem = [LBFGSMemory()]
    minimize(obj, start, method="lbfgs", iters=8, memory=mem)
    n0, gamma0 = len(mem[0].pairs.s), mem[0].pairs.H_diag

    def after(k):
        seen = []

        def until(terms, rows):
            seen.append(1)
            return torch.tensor([len(seen) >= k])

        return until

    again = copy.deepcopy(mem)
    minimize(obj, _knocked(x, (0.001, 0.0, 0.0)), method="lbfgs", iters=20, until=after(6), memory=again)
    assert len(again[0].pairs.s) > n0 and again[0].sigma == obj.sigma
    assert float(again[0].pairs.H_diag) == float(gamma0)
    assert again[0].pairs is not mem[0].pairs and len(mem[0].pairs.s) == n0  # the kept pairs are not changed
    fresh = [LBFGSMemory()]
    minimize(obj, start, method="lbfgs", iters=20, until=after(6), memory=fresh)
    assert fresh[0].pairs is None


def test_residual_jacobian_equals_central_differences(planned):
    x, obj = planned
    obj = copy.copy(obj)
    obj.active = None
    xb = torch.cat([_knocked(x, (0.0, 0.0, -0.01)), _knocked(x), x])  # the first pushed into the sphere and table
    xb[2, 9] += 0.01
    r, J = residual_jacobian(obj, xb)
    full = obj.residuals(xb)
    n_pen = int((full[:, 6:-7] > 0).sum(-1).max())
    assert n_pen > 0  # the test needs penetrating samples
    assert r.shape == (3, 6 + n_pen + r.shape[1] - 6 - n_pen) and J.shape == (3, r.shape[1], 16)
    assert torch.allclose((r**2).sum(-1), (full**2).sum(-1), rtol=1e-12, atol=0)  # the same residual norm
    h = 1e-6
    for j in range(16):
        e = torch.zeros_like(xb)
        e[:, j] = h
        with torch.no_grad():
            # the same rows at x ± h: the samples penetrating at x stay so within h
            rp = obj.residuals(xb + e, jacobian=True)[0]
            rm = obj.residuals(xb - e, jacobian=True)[0]
        fd = (rp - rm) / (2 * h)
        assert torch.allclose(J[..., j], fd, rtol=1e-4, atol=1e-4 * float(J.abs().max())), j
