"""Optimisers for the hand-grasp objective, behind one interface (the seed's first open question).

``minimize(objective, x0, method=..., iters=...)`` minimises :class:`HandGraspObjective` energies of a
batch ``x (B, 16)`` (independent problems, summed) and returns the final x and the energy history.

* ``"gd"`` — plain gradient descent with a fixed step (the seed's gradient ascent on -E);
* ``"adam"`` — Adam (per-coordinate step sizes);
* ``"lbfgs"`` — L-BFGS with a strong-Wolfe line search (``torch.optim.LBFGS``). A batch ``B > 1`` runs
  one optimiser per element in lockstep (:func:`_lbfgs_lockstep`): each element keeps its own curvature
  pairs and line search — L-BFGS on the sum of independent problems would share one line search and mix
  their curvature — while every round of evaluations is one batched call of the objective;
* ``"lm"`` — Levenberg–Marquardt on the residual vector (contacts, opposition, penetration, limits),
  Jacobian by central differences, with the quality as secondary objective: a step along ∇Q projected
  onto the residual Jacobian's approximate null space, kept only if E does not increase.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import torch

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.planning.objective import GraspTerms, HandGraspObjective

__all__ = ["METHODS", "LBFGSMemory", "minimize"]

METHODS = ("gd", "adam", "lbfgs", "lm")


class _Reached(Exception):
    """Raised from the L-BFGS closure to stop at the first point where ``until`` holds."""


class _Aborted(Exception):
    """Raised from a lockstep L-BFGS closure whose batched evaluation failed (the error is re-raised)."""


_ROW0 = torch.tensor([0])


class LBFGSMemory:
    """The curvature pairs of one element's last L-BFGS run, to warm-start its next run on a nearby problem.

    A continuation's corrector at t + Δt solves nearly the problem it solved at t; started fresh, L-BFGS
    takes a steepest-descent step of length min(1, 1/|g|₁) and rebuilds its inverse-Hessian estimate from
    nothing. Seeded with the previous run's pairs (``torch.optim.LBFGS``'s ``old_dirs``, ``old_stps``,
    ``ro``, ``H_diag``), its first step is already quasi-Newton with unit length. Pairs made under another
    residual scale σ (a retry's 4× penalties change the curvature) are not used. :func:`minimize` reads and
    rewrites it (``memory=``, one per batch element)."""

    def __init__(self) -> None:
        self.sigma: float | None = None
        self.pairs: dict | None = None

    def seed(self, opt: torch.optim.LBFGS, sigma: float) -> bool:
        """Put the kept pairs into a fresh optimiser (True), unless there are none or σ differs (False)."""
        if self.pairs is None or self.sigma != sigma:
            return False
        x = opt.param_groups[0]["params"][0]
        zero = torch.zeros(x.numel(), dtype=x.dtype, device=x.device)
        # n_iter = 1: the next iteration is not the first, so it uses the memory; s = d t = 0 adds no pair
        opt.state[x].update(func_evals=0, n_iter=1, d=zero.clone(), t=0.0, prev_flat_grad=zero, prev_loss=None,
                            old_dirs=[v.clone() for v in self.pairs["old_dirs"]],
                            old_stps=[v.clone() for v in self.pairs["old_stps"]],
                            ro=list(self.pairs["ro"]), H_diag=self.pairs["H_diag"])
        return True

    def keep(self, opt: torch.optim.LBFGS, sigma: float) -> None:
        """Keep the optimiser's pairs after its run (if it made any)."""
        st = opt.state[opt.param_groups[0]["params"][0]]
        if st.get("old_dirs"):
            self.sigma = sigma
            self.pairs = {"old_dirs": [v.clone() for v in st["old_dirs"]],
                          "old_stps": [v.clone() for v in st["old_stps"]], "ro": list(st["ro"]),
                          "H_diag": st["H_diag"]}


def _energy(obj: HandGraspObjective, x: torch.Tensor) -> torch.Tensor:
    return obj.terms(x).energy


def minimize(obj: HandGraspObjective, x0: torch.Tensor, *, method: str = "adam", iters: int = 30,
             lr: float | None = None, until: Callable[[GraspTerms], bool] | None = None,
             memory: list[LBFGSMemory] | None = None) -> tuple[torch.Tensor, list[float]]:
    """Minimise the objective from ``x0 (B, 16)``; returns ``(x, [mean energy per evaluation])`` (one
    evaluation per iteration except for L-BFGS, whose line search may take several).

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
    x = x0.detach().clone()
    hist: list[float] = []
    if method in ("gd", "adam"):
        x.requires_grad_(True)
        opt = torch.optim.Adam([x], lr=lr or 1e-3) if method == "adam" else torch.optim.SGD([x], lr=lr or 2e-7)
        for _ in range(iters):
            opt.zero_grad()
            e = _energy(obj, x)
            e.sum().backward()
            opt.step()
            hist.append(float(e.detach().mean()))
        return x.detach(), hist
    if method == "lbfgs" and x.shape[0] > 1:
        return _lbfgs_lockstep(obj, x, iters, lr or 1.0, until, hist, memory)
    if method == "lbfgs":
        x.requires_grad_(True)
        opt = torch.optim.LBFGS([x], lr=lr or 1.0, max_iter=iters, line_search_fn="strong_wolfe")
        if memory is not None:
            memory[0].seed(opt, obj.sigma)
        reached: list[torch.Tensor] = []

        def closure():
            opt.zero_grad()
            terms = obj.terms(x)
            e = terms.energy.sum()
            e.backward()
            hist.append(float(e.detach()) / x.shape[0])
            if until is not None and len(hist) > 1 and bool(until(terms, _ROW0)[0]):
                reached.append(x.detach().clone())
                raise _Reached
            return e

        try:
            opt.step(closure)
        except _Reached:
            pass
        if memory is not None:
            memory[0].keep(opt, obj.sigma)
        return (reached[0] if reached else x.detach()), hist
    return _levenberg_marquardt(obj, x, iters, hist)


def _lbfgs_lockstep(obj: HandGraspObjective, x: torch.Tensor, iters: int, lr: float,
                    until: Callable[[GraspTerms, torch.Tensor], torch.Tensor] | None, hist: list[float],
                    memory: list[LBFGSMemory] | None = None):
    """One ``torch.optim.LBFGS`` per batch element, each in its own thread, evaluated in lockstep.

    Every optimiser's closure posts its element and waits; once each optimiser still running has posted,
    the caller's thread evaluates all posted elements in one batched call of the objective (energies,
    gradients and ``until``) and hands each its own result. So every element follows exactly the
    iterates its own L-BFGS run would (up to the rounding of batched evaluation), while the evaluations
    are batched; the threads never compute at the same time (the GIL is not the point: batching is).
    An error in an evaluation is raised here, after every thread has stopped."""
    B = x.shape[0]
    xs = [x[i : i + 1].detach().clone().requires_grad_(True) for i in range(B)]
    opts = [torch.optim.LBFGS([xi], lr=lr, max_iter=iters, line_search_fn="strong_wolfe") for xi in xs]
    if memory is not None:
        for m, opt in zip(memory, opts):
            m.seed(opt, obj.sigma)
    cond = threading.Condition()
    posted: set[int] = set()
    results: dict[int, tuple] = {}
    running = set(range(B))
    out: list[torch.Tensor | None] = [None] * B  # each element's final point, set by its own thread
    errors: list[BaseException] = []

    def work(i: int) -> None:
        evals = 0

        def closure():
            nonlocal evals
            opts[i].zero_grad()
            with cond:
                posted.add(i)
                cond.notify_all()
                while i not in results:
                    cond.wait()
                r = results.pop(i)
            if isinstance(r, BaseException):
                raise _Aborted from r
            e, hit = r
            evals += 1
            if hit and evals > 1:
                out[i] = xs[i].detach().clone()
                raise _Reached
            return e

        try:
            opts[i].step(closure)
            out[i] = xs[i].detach().clone()
        except (_Reached, _Aborted):  # stopped at a point (out[i] is set) / the evaluation error is re-raised below
            pass
        except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
            errors.append(exc)
        finally:
            with cond:
                running.discard(i)
                cond.notify_all()

    threads = [threading.Thread(target=work, args=(i,), daemon=True) for i in range(B)]
    for th in threads:
        th.start()
    while True:
        with cond:
            while running and not running <= posted:
                cond.wait()
            if not running:
                break
            rows = sorted(posted)
            posted.clear()
        try:
            idx = torch.tensor(rows)
            sub = obj.subset(idx)
            with torch.enable_grad():
                terms = sub.terms(torch.cat([xs[i] for i in rows]))
                terms.energy.sum().backward()
            hit = until(terms, idx) if until is not None else torch.zeros(len(rows), dtype=torch.bool)
            hist.append(float(terms.energy.detach().mean()))
            res = {i: (terms.energy[j].detach(), bool(hit[j])) for j, i in enumerate(rows)}
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting optimisers, then re-raised
            errors.append(exc)
            res = dict.fromkeys(rows, exc)
        with cond:
            results.update(res)
            cond.notify_all()
    for th in threads:
        th.join()
    if errors:
        raise errors[0]
    if memory is not None:
        for m, opt in zip(memory, opts):
            m.keep(opt, obj.sigma)
    return torch.cat(out), hist


def _jacobian(obj: HandGraspObjective, x: torch.Tensor, h: float = 1e-6) -> tuple[torch.Tensor, torch.Tensor]:
    r0 = obj.residuals(x).detach()
    cols = []
    for i in range(x.shape[1]):
        e = torch.zeros_like(x)
        e[:, i] = h
        cols.append((obj.residuals(x + e).detach() - obj.residuals(x - e).detach()) / (2 * h))
    return r0, torch.stack(cols, dim=-1)  # (B, R), (B, R, n)


def _levenberg_marquardt(obj: HandGraspObjective, x: torch.Tensor, iters: int, hist: list[float]):
    lam = torch.full((x.shape[0],), 1e-3, dtype=x.dtype)
    with torch.no_grad():
        e = _energy(obj, x)
    for _ in range(iters):
        r, J = _jacobian(obj, x)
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
            x_try = x + delta
            e_try = _energy(obj, x_try)
            better = e_try < e
            x = torch.where(better[:, None], x_try, x)
            e = torch.where(better, e_try, e)
            lam = torch.where(better, lam / 3, lam * 4).clamp(1e-9, 1e9)
            x_q = x + step_q
            e_q = _energy(obj, x_q)
            keep = e_q <= e
            x = torch.where(keep[:, None], x_q, x)
            e = torch.where(keep, e_q, e)
        hist.append(float(e.mean()))
    return x.detach(), hist
