"""Optimisers for the hand-grasp objective, behind one interface (the seed's first open question).

``minimize(objective, x0, method=..., iters=...)`` minimises :class:`HandGraspObjective` energies of a
batch ``x (B, state_dim)`` (independent problems) and returns the final x and the energy history.

* ``"gd"`` — plain gradient descent with a fixed step (the seed's gradient ascent on -E);
* ``"adam"`` — Adam (per-coordinate step sizes);
* ``"lbfgs"`` — L-BFGS with a strong-Wolfe line search, :mod:`graspmoduli.planning.lbfgs` (a port of
  ``torch.optim.LBFGS`` with the same iterates): each batch element keeps its own curvature pairs and
  line search — L-BFGS on the sum of independent problems would share one line search and mix their
  curvature — while every round of evaluations is one batched call of the objective; B = 1 is the same
  code. ``until`` stops elements early (a tracking stop), ``memory`` warm-starts them;
* ``"lm"`` — Levenberg–Marquardt on the residual vector (contacts, opposition, penetration, limits) with
  its exact Jacobian (:func:`residual_jacobian`), and the quality as secondary objective: a step along ∇Q
  projected onto the residual Jacobian's approximate null space, kept only if E does not increase.

Joint limits: every method returns states within the hand's limits. The start is projected onto them
(:meth:`~graspmoduli.hands.Hand.project_state`: the joints clamped, the palm pose kept) and so is the result;
gradient descent and Adam project after every step (projected gradient), LM projects each trial point
before evaluating it. L-BFGS's points are not projected — its line search needs a straight line — but the
objective it minimises is the clamped-kinematics energy (:mod:`~graspmoduli.planning.objective`), whose
gradient beyond a limit points back onto it; its result is projected (the same kinematics, no penalty).
Within the limits each projection is the identity, so a run that never leaves them is unchanged.

docs/design/optimizers.md compares them.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from graspmoduli._threads import reproducible
from graspmoduli.errors import InvalidArgumentError
from graspmoduli.planning.lbfgs import CurvaturePairs, LBFGSMemory, lbfgs
from graspmoduli.planning.objective import GraspTerms, HandGraspObjective

__all__ = ["METHODS", "LBFGSMemory", "minimize", "residual_jacobian"]

METHODS = ("gd", "adam", "lbfgs", "lm")


def _energy(obj: HandGraspObjective, x: torch.Tensor) -> torch.Tensor:
    return obj.terms(x).energy


@reproducible
def minimize(obj: HandGraspObjective, x0: torch.Tensor, *, method: str = "adam", iters: int = 30,
             lr: float | None = None, until: Callable[[GraspTerms, torch.Tensor], torch.Tensor] | None = None,
             memory: list[LBFGSMemory] | None = None) -> tuple[torch.Tensor, list[float]]:
    """Minimise the objective from ``x0 (B, 16)``; returns ``(x (B, state_dim), [mean energy per evaluation])`` (one
    evaluation per iteration except for L-BFGS, whose line search may take several; for L-BFGS one entry
    per round of batched evaluation, the mean over the elements still running).

    ``until(terms, rows) -> (b,) bool`` (L-BFGS only) is tested on the terms of every point the optimiser
    evaluates after the start (line-search trial points included; no extra evaluations); ``rows`` are the
    batch positions (LongTensor) of the terms' b elements. Each element stops at the first of its points
    where it holds: a continuation's corrector needs only to bring the grasp back into a region, not to
    converge. When it never holds the run is exactly the plain one.

    ``memory`` (L-BFGS only): one :class:`LBFGSMemory` per batch element; each element's run starts from
    its curvature pairs (when made under the same σ) and leaves its own there.
    """
    if method not in METHODS:
        raise InvalidArgumentError(f"method must be one of {METHODS}; received {method!r}")
    if until is not None and method != "lbfgs":
        raise InvalidArgumentError(f"until needs method='lbfgs'; received method={method!r}")
    if memory is not None and (method != "lbfgs" or len(memory) != x0.shape[0]):
        raise InvalidArgumentError(f"memory needs method='lbfgs' and one LBFGSMemory per batch element ({x0.shape[0]}); "
                                   f"received method={method!r} and {len(memory)}")
    project = obj.hand.project_state
    x = project(x0.detach()).clone()
    hist: list[float] = []
    if method in ("gd", "adam"):
        x.requires_grad_(True)
        opt = torch.optim.Adam([x], lr=lr or 1e-3) if method == "adam" else torch.optim.SGD([x], lr=lr or 2e-7)
        for _ in range(iters):
            opt.zero_grad()
            e = _energy(obj, x)
            e.sum().backward()
            opt.step()
            with torch.no_grad():  # projected gradient: back onto the joint limits
                x.copy_(project(x))
            hist.append(float(e.detach().mean()))
        return x.detach(), hist
    if method == "lbfgs":
        return project(_lbfgs(obj, x, iters, lr or 1.0, until, memory, hist)), hist
    return _levenberg_marquardt(obj, x, iters, hist)


def _lbfgs(obj: HandGraspObjective, x: torch.Tensor, iters: int, lr: float,
           until: Callable[[GraspTerms, torch.Tensor], torch.Tensor] | None, memory: list[LBFGSMemory] | None,
           hist: list[float]) -> torch.Tensor:
    """:func:`~graspmoduli.planning.lbfgs.lbfgs` on the objective: each round's still-running elements in one
    call of ``obj.terms`` (the objective for just those rows, rebuilt only when they change)."""
    pairs = [CurvaturePairs() for _ in range(x.shape[0])] if memory is None else [m.start(obj.sigma) for m in memory]
    sub: list = [None, None]  # (rows, objective for those rows)

    def evaluate(X: torch.Tensor, rows: torch.Tensor):
        if sub[0] is None or not torch.equal(sub[0], rows):
            sub[:] = rows, obj.subset(rows)
        X = X.requires_grad_(True)
        with torch.enable_grad():
            terms = sub[1].terms(X)
            (grad,) = torch.autograd.grad(terms.energy.sum(), X)
        return terms.energy.detach(), grad, terms

    starts = [p.copy() for p in pairs]
    out, stopped = lbfgs(evaluate, x, pairs, stop=until, hist=hist, lr=lr, max_iter=iters)
    if memory is not None:
        for m, p, p0, st in zip(memory, pairs, starts, stopped):
            m.keep(p, obj.sigma, started=p0 if st else None)
    return out


@reproducible
def residual_jacobian(obj: HandGraspObjective, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(r (B, R'), J (B, R', state_dim))``: the objective's residual rows that can be non-zero at ``x (B, state_dim)`` and
    their exact Jacobian (``obj.residuals(x, jacobian=True)``: contacts, opposition, penetrating samples,
    violated limits — a few dozen rows, where central differences took 2 × 16 evaluations of all of them)."""
    return obj.residuals(x, jacobian=True)


def _levenberg_marquardt(obj: HandGraspObjective, x: torch.Tensor, iters: int, hist: list[float]):
    lam = torch.full((x.shape[0],), 1e-3, dtype=x.dtype)
    with torch.no_grad():
        e = _energy(obj, x)
    for _ in range(iters):
        r, J = residual_jacobian(obj, x)
        JtJ = J.transpose(1, 2) @ J
        g = (J.transpose(1, 2) @ r.unsqueeze(-1)).squeeze(-1)
        A = JtJ + lam[:, None, None] * torch.diag_embed(JtJ.diagonal(dim1=1, dim2=2) + 1e-9)
        delta = -torch.linalg.solve(A, g.unsqueeze(-1)).squeeze(-1)
        # quality as secondary objective, in the residuals' approximate null space
        xq = x.clone().requires_grad_(True)
        (gq,) = torch.autograd.grad(obj.terms(xq).signed_quality.sum(), xq)
        P = torch.eye(x.shape[1], dtype=x.dtype) - torch.linalg.pinv(J, rtol=1e-6) @ J
        step_q = (P @ gq.unsqueeze(-1)).squeeze(-1)
        nq = torch.linalg.norm(step_q, dim=-1, keepdim=True).clamp_min(1e-12)
        step_q = 1e-3 * step_q / nq
        with torch.no_grad():
            x_try = obj.hand.project_state(x + delta)
            e_try = _energy(obj, x_try)
            better = e_try < e
            x = torch.where(better[:, None], x_try, x)
            e = torch.where(better, e_try, e)
            lam = torch.where(better, lam / 3, lam * 4).clamp(1e-9, 1e9)
            x_q = obj.hand.project_state(x + step_q)
            e_q = _energy(obj, x_q)
            keep = e_q <= e
            x = torch.where(keep[:, None], x_q, x)
            e = torch.where(keep, e_q, e)
        hist.append(float(e.mean()))
    return x.detach(), hist
