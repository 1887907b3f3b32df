"""Batched L-BFGS with a strong-Wolfe line search: one coroutine per batch element, one objective call per round.

:func:`lbfgs_iterates` is ``torch.optim.LBFGS.step`` (``line_search_fn="strong_wolfe"``) rewritten as a
generator over one flat vector ``x (n,)``: it *yields* each point it wants evaluated and is *sent* back
``(loss, flat_grad)``; it returns its final point. The arithmetic is torch's, operation for operation, so
with ``lr``, ``max_iter`` and the tolerances of ``torch.optim.LBFGS`` its iterates are that optimiser's
(tested to 1e-10 on closed-form problems and on the hand objective). :func:`lbfgs` drives one such
coroutine per batch element: each round it gathers the pending point of every element still running and
evaluates them in **one** batched call of the objective, so each element keeps its own curvature pairs and
line search (L-BFGS on the summed energies would share one line search and mix their curvature) while the
evaluations stay batched — no thread per element, no optimizer state of torch's to read or write.

The limited memory is this module's own :class:`CurvaturePairs` (steps ``s_i``, gradient changes ``y_i``,
``ρ_i = 1 / yᵢ·sᵢ`` and the initial inverse-Hessian scale ``γ``); given non-empty pairs, a run starts from
them — its first direction is the two-loop recursion's, with unit step — instead of from a steepest-descent
step of length ``min(1, 1/|g|₁)``. :class:`LBFGSMemory` keeps one element's pairs between runs.

Ported from PyTorch's ``torch/optim/lbfgs.py`` (``LBFGS.step``, ``_strong_wolfe``, ``_cubic_interpolate``;
BSD-3-Clause, Copyright (c) 2016- Facebook, Inc. and the PyTorch contributors), which was itself ported
from minFunc and from torch/optim's ``lswolfe.lua`` and ``polyinterp.lua``.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass, field

import torch

__all__ = ["CurvaturePairs", "LBFGSMemory", "lbfgs", "lbfgs_iterates"]

# a coroutine yields the point (n,) to evaluate, is sent (loss, flat_grad (n,)), returns its final point (n,)
Iterates = Generator[torch.Tensor, tuple[float, torch.Tensor], torch.Tensor]


@dataclass
class CurvaturePairs:
    """L-BFGS's limited memory, oldest pair first: steps ``s`` (each ``(n,)``), gradient changes ``y``,
    ``rho = 1 / (y·s)`` (0-dim tensors) and ``H_diag`` = γ = ``s·y / y·y`` of the newest pair (the initial
    inverse Hessian γ I). A run appends to the lists and updates ``H_diag`` as it goes; the tensors in
    the lists are never modified."""

    s: list[torch.Tensor] = field(default_factory=list)
    y: list[torch.Tensor] = field(default_factory=list)
    rho: list[torch.Tensor] = field(default_factory=list)
    H_diag: torch.Tensor | float = 1.0

    def copy(self) -> CurvaturePairs:
        """New lists holding the same (immutable) tensors."""
        return CurvaturePairs(list(self.s), list(self.y), list(self.rho), self.H_diag)


class LBFGSMemory:
    """The curvature pairs of one element's last L-BFGS run, to warm-start its next run on a nearby problem.

    A continuation's corrector at t + Δt solves nearly the problem it solved at t; started fresh, L-BFGS
    takes a steepest-descent step of length min(1, 1/|g|₁) and rebuilds its inverse-Hessian estimate from
    nothing. Started from the previous run's :class:`CurvaturePairs`, its first step is already
    quasi-Newton with unit length. Pairs made under another residual scale σ (a retry's 4× penalties
    change the curvature) are not used. :func:`~graspmoduli.planning.optimizers.minimize` reads and
    rewrites it (``memory=``, one per batch element): after a run to its end it holds the pairs that run
    ended with (if any). A run ended by a tracking stop (``until``) updates it only if it started from
    kept pairs, with the pairs it made but the scale γ it started with, and a fresh run ended so leaves
    it as it was: the rule of the earlier ``torch.optim.LBFGS``-based memory, kept so that transfers are
    unchanged (docs/design/optimizers.md).

    Attributes:
        sigma: the σ the pairs were made under (None: no pairs yet).
        pairs: the pairs (None: none yet).
    """

    def __init__(self) -> None:
        self.sigma: float | None = None
        self.pairs: CurvaturePairs | None = None

    def start(self, sigma: float) -> CurvaturePairs:
        """The pairs a run under ``sigma`` starts from: a copy of the kept ones, or empty ones (a fresh run)
        when there are none or they were made under another σ."""
        if self.pairs is None or self.sigma != sigma:
            return CurvaturePairs()
        return self.pairs.copy()

    def keep(self, pairs: CurvaturePairs, sigma: float, *, started: CurvaturePairs | None = None) -> None:
        """Keep a run's pairs (unless it has none: then the memory is left as it was). For a run ended by a
        tracking stop, ``started`` is what it started from: a fresh run's pairs are not kept, a warm run's
        are, with the γ it started with."""
        if started is not None:
            if not started.s:
                return
            pairs = CurvaturePairs(pairs.s, pairs.y, pairs.rho, started.H_diag)
        if pairs.s:
            self.sigma, self.pairs = sigma, pairs


def _cubic_interpolate(x1, f1, g1, x2, f2, g2, bounds=None):
    """Minimiser of the cubic through (x1, f1, g1) and (x2, f2, g2), clamped to ``bounds`` (torch's, verbatim)."""
    if bounds is not None:
        xmin_bound, xmax_bound = bounds
    else:
        xmin_bound, xmax_bound = (x1, x2) if x1 <= x2 else (x2, x1)
    d1 = g1 + g2 - 3 * (f1 - f2) / (x1 - x2)
    d2_square = d1**2 - g1 * g2
    if d2_square >= 0:
        d2 = d2_square.sqrt()
        if x1 <= x2:
            min_pos = x2 - (x2 - x1) * ((g2 + d2 - d1) / (g2 - g1 + 2 * d2))
        else:
            min_pos = x1 - (x1 - x2) * ((g1 + d2 - d1) / (g1 - g2 + 2 * d2))
        return min(max(min_pos, xmin_bound), xmax_bound)
    return (xmin_bound + xmax_bound) / 2.0


def _strong_wolfe(x, t, d, f, g, gtd, c1=1e-4, c2=0.9, tolerance_change=1e-9, max_ls=25):
    """Line search along ``d`` from ``x`` (loss f, gradient g, g·d = gtd) for a step t satisfying the strong
    Wolfe conditions; yields each trial point ``x + t d`` and returns ``(f_new, g_new, t, evaluations)``."""
    d_norm = d.abs().max()
    g = g.clone(memory_format=torch.contiguous_format)
    f_new, g_new = yield x.add(d, alpha=t)
    ls_func_evals = 1
    gtd_new = g_new.dot(d)

    # bracket an interval containing a point satisfying the Wolfe criteria
    t_prev, f_prev, g_prev, gtd_prev = 0, f, g, gtd
    done = False
    ls_iter = 0
    bracket_gtd = None
    while ls_iter < max_ls:
        if f_new > (f + c1 * t * gtd) or (ls_iter > 1 and f_new >= f_prev):
            bracket, bracket_f = [t_prev, t], [f_prev, f_new]
            bracket_g = [g_prev, g_new.clone(memory_format=torch.contiguous_format)]
            bracket_gtd = [gtd_prev, gtd_new]
            break
        if abs(gtd_new) <= -c2 * gtd:
            bracket, bracket_f, bracket_g = [t], [f_new], [g_new]
            done = True
            break
        if gtd_new >= 0:
            bracket, bracket_f = [t_prev, t], [f_prev, f_new]
            bracket_g = [g_prev, g_new.clone(memory_format=torch.contiguous_format)]
            bracket_gtd = [gtd_prev, gtd_new]
            break
        # interpolate
        min_step = t + 0.01 * (t - t_prev)
        max_step = t * 10
        tmp = t
        t = _cubic_interpolate(t_prev, f_prev, gtd_prev, t, f_new, gtd_new, bounds=(min_step, max_step))
        # next step
        t_prev, f_prev = tmp, f_new
        g_prev = g_new.clone(memory_format=torch.contiguous_format)
        gtd_prev = gtd_new
        f_new, g_new = yield x.add(d, alpha=t)
        ls_func_evals += 1
        gtd_new = g_new.dot(d)
        ls_iter += 1

    if ls_iter == max_ls:  # reached the most evaluations
        bracket, bracket_f, bracket_g = [0, t], [f, f_new], [g, g_new]

    # zoom: refine the bracket until a point satisfies the criteria
    insuf_progress = False
    low_pos, high_pos = (0, 1) if bracket_f[0] <= bracket_f[-1] else (1, 0)
    while not done and ls_iter < max_ls:
        if abs(bracket[1] - bracket[0]) * d_norm < tolerance_change:  # the bracket is too small
            break
        t = _cubic_interpolate(bracket[0], bracket_f[0], bracket_gtd[0], bracket[1], bracket_f[1], bracket_gtd[1])
        # sufficient progress: a t too close to a bracket end, twice or at the end, moves 0.1 of its length in
        eps = 0.1 * (max(bracket) - min(bracket))
        if min(max(bracket) - t, t - min(bracket)) < eps:
            if insuf_progress or t >= max(bracket) or t <= min(bracket):
                t = max(bracket) - eps if abs(t - max(bracket)) < abs(t - min(bracket)) else min(bracket) + eps
                insuf_progress = False
            else:
                insuf_progress = True
        else:
            insuf_progress = False
        f_new, g_new = yield x.add(d, alpha=t)
        ls_func_evals += 1
        gtd_new = g_new.dot(d)
        ls_iter += 1

        if f_new > (f + c1 * t * gtd) or f_new >= bracket_f[low_pos]:
            # Armijo condition not satisfied or not lower than the lowest point
            bracket[high_pos], bracket_f[high_pos] = t, f_new
            bracket_g[high_pos] = g_new.clone(memory_format=torch.contiguous_format)
            bracket_gtd[high_pos] = gtd_new
            low_pos, high_pos = (0, 1) if bracket_f[0] <= bracket_f[1] else (1, 0)
        else:
            if abs(gtd_new) <= -c2 * gtd:  # Wolfe conditions satisfied
                done = True
            elif gtd_new * (bracket[high_pos] - bracket[low_pos]) >= 0:  # old high becomes new low
                bracket[high_pos], bracket_f[high_pos] = bracket[low_pos], bracket_f[low_pos]
                bracket_g[high_pos], bracket_gtd[high_pos] = bracket_g[low_pos], bracket_gtd[low_pos]
            # new point becomes new low
            bracket[low_pos], bracket_f[low_pos] = t, f_new
            bracket_g[low_pos] = g_new.clone(memory_format=torch.contiguous_format)
            bracket_gtd[low_pos] = gtd_new

    return bracket_f[low_pos], bracket_g[low_pos], bracket[low_pos], ls_func_evals


def lbfgs_iterates(x: torch.Tensor, pairs: CurvaturePairs | None = None, *, lr: float = 1.0, max_iter: int = 20,
                   max_eval: int | None = None, tolerance_grad: float = 1e-7, tolerance_change: float = 1e-9,
                   history_size: int = 100) -> Iterates:
    """One L-BFGS run from ``x (n,)`` as a coroutine: yields each point ``(n,)`` to evaluate (the first is
    ``x``), is sent ``(loss: float, flat_grad (n,))`` of it, and returns the final point ``(n,)``.

    The arguments are ``torch.optim.LBFGS``'s, and a run equals one ``LBFGS(..., line_search_fn="strong_wolfe")
    .step(closure)`` on the same problem. ``pairs`` is updated in place as the run makes pairs (also when
    the caller stops it early); non-empty pairs warm-start it: its first direction comes from them, with
    step ``lr``. Empty or None: a fresh run.
    """
    if max_eval is None:
        max_eval = max_iter * 5 // 4
    mem = CurvaturePairs() if pairs is None else pairs
    warm = bool(mem.s)
    loss, flat_grad = yield x
    current_evals = 1
    if flat_grad.abs().max() <= tolerance_grad:  # already optimal
        return x
    d = t = prev_flat_grad = None
    n_iter = 0
    while n_iter < max_iter:
        n_iter += 1
        # the descent direction
        if n_iter == 1 and not warm:
            d = flat_grad.neg()
            mem.s.clear(), mem.y.clear(), mem.rho.clear()
            mem.H_diag = 1
        else:
            if n_iter > 1:  # a warm start's first iteration has no step of its own to add
                y = flat_grad.sub(prev_flat_grad)
                s = d.mul(t)
                ys = y.dot(s)
                if ys > 1e-10:
                    if len(mem.y) == history_size:  # limited memory: drop the oldest pair
                        mem.y.pop(0), mem.s.pop(0), mem.rho.pop(0)
                    mem.y.append(y)
                    mem.s.append(s)
                    mem.rho.append(1.0 / ys)
                    mem.H_diag = ys / y.dot(y)
            # two-loop recursion: d = −H g
            num_old = len(mem.y)
            al = [None] * num_old
            q = flat_grad.neg()
            for i in range(num_old - 1, -1, -1):
                al[i] = mem.s[i].dot(q) * mem.rho[i]
                q.add_(mem.y[i], alpha=-al[i])
            d = r = torch.mul(q, mem.H_diag)
            for i in range(num_old):
                be_i = mem.y[i].dot(r) * mem.rho[i]
                r.add_(mem.s[i], alpha=al[i] - be_i)
        if prev_flat_grad is None:
            prev_flat_grad = flat_grad.clone(memory_format=torch.contiguous_format)
        else:
            prev_flat_grad.copy_(flat_grad)
        prev_loss = loss
        # the step length
        t = min(1.0, 1.0 / flat_grad.abs().sum()) * lr if (n_iter == 1 and not warm) else lr
        gtd = flat_grad.dot(d)
        if gtd > -tolerance_change:  # the directional derivative is below tolerance
            break
        loss, flat_grad, t, ls_func_evals = yield from _strong_wolfe(
            x, t, d, loss, flat_grad, gtd, max_ls=max_eval - current_evals)
        x = x.add(d, alpha=t)
        current_evals += ls_func_evals
        # stopping conditions
        if n_iter == max_iter or current_evals >= max_eval or flat_grad.abs().max() <= tolerance_grad:
            break
        if d.mul(t).abs().max() <= tolerance_change or abs(loss - prev_loss) < tolerance_change:  # no progress
            break
    return x


def lbfgs(evaluate: Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor, object]],
          x0: torch.Tensor, pairs: list[CurvaturePairs], *,
          stop: Callable[[object, torch.Tensor], torch.Tensor] | None = None, hist: list[float] | None = None,
          **options) -> tuple[torch.Tensor, list[bool]]:
    """One :func:`lbfgs_iterates` run per row of ``x0 (B, n)``, evaluated together; returns the final points
    ``(B, n)`` and, per element, whether ``stop`` ended it.

    Args:
        evaluate: ``(X (b, n), rows (b,) LongTensor) -> (loss (b,), grad (b, n), info)``: the losses and
            gradients of the b still-running elements ``rows`` at their points ``X`` (one call per round).
        pairs: one :class:`CurvaturePairs` per element, updated in place (warm starts where non-empty).
        stop: ``(info, rows) -> (b,) bool``, tested on every round after the first; an element stops at
            the first point where it holds, and that point is its result.
        hist: gets the mean loss of each round.
        options: :func:`lbfgs_iterates`'s (``lr``, ``max_iter``, tolerances, ``history_size``).
    """
    B = x0.shape[0]
    runs = [lbfgs_iterates(x0[i], pairs[i], **options) for i in range(B)]
    pending = {i: next(run) for i, run in enumerate(runs)}  # each element's next point to evaluate
    out: list[torch.Tensor | None] = [None] * B
    stopped = [False] * B
    first = True
    while pending:
        rows = sorted(pending)
        idx = torch.tensor(rows)
        loss, grad, info = evaluate(torch.stack([pending[i] for i in rows]), idx)
        hit = stop(info, idx).tolist() if (stop is not None and not first) else [False] * len(rows)
        if hist is not None:
            hist.append(float(loss.mean()))
        with torch.no_grad():  # the optimiser's own arithmetic records no graph (as torch's step)
            for j, (i, f) in enumerate(zip(rows, loss.tolist())):
                if hit[j]:
                    out[i] = pending.pop(i)
                    stopped[i] = True
                    continue
                try:
                    pending[i] = runs[i].send((f, grad[j]))
                except StopIteration as done:
                    out[i] = done.value
                    del pending[i]
        first = False
    return torch.stack(out), stopped
