"""The grasp planner from scratch: simulated annealing over approach and preshape, then local refinement.

The seed's contrast to transfer: GraspIt!-style sampling re-run for every object. Simulated annealing over
the approach direction (2 angles), the palm's roll and distance, and the hand's eigengrasp amplitudes, on
the energy of :class:`~graspmoduli.planning.objective.HandGraspObjective`, with parallel chains; the best 4
chains are each refined by the local optimiser and the best successful one is returned. It supplies source
grasps and is the baseline the transfer is measured against.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import torch

from graspmoduli._threads import reproducible
from graspmoduli.hands.hand import Hand
from graspmoduli.hands.registry import load_hand
from graspmoduli.hands.touch import palm_frame_along
from graspmoduli.planning.criteria import succeeded
from graspmoduli.planning.objective import HandGraspObjective, objective_on
from graspmoduli.planning.optimizers import minimize

__all__ = ["plan_grasp", "preshape_states"]


def preshape_states(hand: Hand, center: np.ndarray, params: torch.Tensor) -> torch.Tensor:
    """Packed states from ``(B, 4 + E)`` [azimuth, elevation, roll, distance, E eigengrasp amplitudes]: the palm
    ``distance`` metres from ``center`` along the approach direction, looking at it, rolled by ``roll``."""
    xs = []
    for p in params.numpy():
        az, el, roll, dist = p[:4]
        u = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])  # palm -> object
        T = palm_frame_along(center - dist * u, u)
        c, s = math.cos(roll), math.sin(roll)
        Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        T[:3, :3] = T[:3, :3] @ Rz
        xs.append(torch.from_numpy(T))
    return hand.pack_state(torch.stack(xs), hand.from_eigengrasps(params[:, 4:]))


@reproducible
def plan_grasp(surface, bounds: np.ndarray, *, chains: int = 16, iters: int = 100, refine: int = 150,
               seed: int = 0, texels: dict[str, tuple[str, int]] | None = None, hand: Hand | str | None = None,
               method: str = "lbfgs", progress: Callable[[int, int, str], None] | None = None,
               **objective_kw) -> tuple[torch.Tensor, HandGraspObjective, dict]:
    """Simulated annealing over approach, roll, distance and eigengrasps, then local refinement.

    Args:
        surface: the implicit surface (or an ``x -> (f, ∇f)`` callable; its Hessian then by differences).
        bounds: ``(2, 3)`` world box for the centre of mass grid (the model cube).
        chains: parallel annealing chains; iters: annealing steps; refine: optimiser iterations for each of
            the best 4 chains after.
        seed: seeds the proposals. The result depends on it alone, not on ``torch.set_num_threads``: the
            planner runs with one thread (:func:`~graspmoduli._threads.reproducible`).

    Returns:
        ``(x (1, state_dim) best grasp's packed state, its objective, info)`` with the energies and timings in ``info``, and
        ``info["candidates"]`` ``(k, state_dim)``: the refined chains that succeeded, best first (the first is x).
    """
    hand = load_hand(hand)
    texels = texels or hand.default_contact_texels
    t0 = time.perf_counter()
    obj = objective_on(hand, surface, bounds, texels, **objective_kw)
    g = torch.Generator().manual_seed(seed)
    center = obj.z.numpy()
    (d_lo, d_hi), (e_lo, e_hi) = hand.approach_distance, hand.eigengrasp_bounds
    lo = torch.tensor([-math.pi, -0.3, -math.pi, d_lo, *e_lo], dtype=torch.float64)
    hi = torch.tensor([math.pi, 1.2, math.pi, d_hi, *e_hi], dtype=torch.float64)
    scale = (hi - lo) * 0.08
    state = lo + (hi - lo) * torch.rand(chains, lo.numel(), generator=g, dtype=torch.float64)
    with torch.no_grad():
        e = obj.terms(preshape_states(hand, center, state)).energy
    best_state, best_e = state.clone(), e.clone()
    for k in range(iters):
        T = 50.0 * 0.97**k
        prop = state + scale * torch.randn(chains, lo.numel(), generator=g, dtype=torch.float64)
        prop = torch.maximum(torch.minimum(prop, hi), lo)
        with torch.no_grad():
            e_new = obj.terms(preshape_states(hand, center, prop)).energy
        accept = (e_new < e) | (torch.rand(chains, generator=g, dtype=torch.float64) < torch.exp(-(e_new - e) / T))
        state = torch.where(accept[:, None], prop, state)
        e = torch.where(accept, e_new, e)
        improved = e < best_e
        best_state = torch.where(improved[:, None], state, best_state)
        best_e = torch.where(improved, e, best_e)
        if progress is not None and (k + 1) % 10 == 0:
            progress(k + 1, iters + refine, f"anneal E={float(best_e.min()):.2f}")
    t_anneal = time.perf_counter() - t0
    top = torch.argsort(best_e)[: max(1, min(4, chains))]  # refine the best few chains only
    x = preshape_states(hand, center, best_state[top])
    # one optimiser run per chain: L-BFGS on the sum of independent problems shares one line search and
    # mixes their curvature pairs (measured: 1 of 4 GP objects planned successfully that way, 3 of 4 so)
    refined = []
    for i in range(x.shape[0]):
        refined.append(minimize(obj, x[i : i + 1], method=method, iters=refine)[0])
        if progress is not None:
            progress(iters + (i + 1) * refine // x.shape[0], iters + refine, f"refine chain {i + 1}/{x.shape[0]}")
    x = torch.cat(refined)
    with torch.no_grad():
        terms = obj.terms(x)
    q = obj.quality(terms)
    ok = succeeded(q, terms.contact_residual.numpy(), terms.penetration.numpy())
    score = np.where(ok, q, -1.0) - 1e-3 * terms.energy.numpy()
    i = int(np.argmax(score))
    order = np.argsort(-score, kind="stable")
    info = {"anneal_s": t_anneal, "total_s": time.perf_counter() - t0, "energy": float(terms.energy[i]),
            "chains_successful": int(ok.sum()), "chains": chains,
            "candidates": x[torch.from_numpy(order[ok[order]].copy())]}
    return x[i : i + 1], obj, info
