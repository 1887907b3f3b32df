"""The L1 grasp quality Q of Ferrari & Canny (the "epsilon" quality), exact, by the convex hull.

Q(g) is the radius of the largest origin-centred ball inside W = conv{w_ij}, the convex hull of the
grasp's primitive wrenches (:func:`~graspmoduli.grasps.cones.contact_wrenches`). With qhull's facet
equations ``a_k · w + b_k <= 0`` (unit ``a_k``) the distance from the origin to facet k is ``-b_k``, so

    Q = min_k (-b_k)   if every -b_k > 0 (the origin is inside: force closure),   else Q = 0.

Degenerate hulls (wrenches spanning fewer than 6 dimensions, e.g. two hard contacts) give Q = 0
without an exception. The *signed* variant returns, for a grasp that is not force closed, minus the
distance from the origin to W (the min-norm point of W, a small QP solved as an NNLS problem), so an
optimiser has a slope to climb; for force-closed grasps it equals Q.

The hull: a compiled Quickhull (:mod:`graspmoduli.grasps._hull`) that certifies its answer — closed,
locally convex facet complex, nearest plane recomputed from its vertices and checked to support every
wrench — batched over all cores; qhull (scipy, no merging, checked, else scipy's defaults) wherever the
certificate fails. Both agree to rounding (tested on random and symmetric grasps).

Gradients: once the hull has found the minimising facet (vertices V, unit normal â), the gradient of its
distance with respect to vertex j is ``λ_j â`` (λ: barycentric weights of the foot point d·â), which
flows through the wrenches to contacts, normals and centre of mass (see ``facet_value``).
For the outside branch the envelope theorem gives the gradient of ``-|Σ λ_j w_j|`` with the optimal λ
held fixed. Q is piecewise smooth: the gradient is exact away from facet switches and a one-sided
(sub)gradient at ties.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import nnls
from scipy.spatial import ConvexHull, QhullError

from graspmoduli.errors import InvalidPointsError
from graspmoduli.grasps.cones import contact_wrenches
from graspmoduli.grasps.grasp import Grasp

__all__ = ["active_facet", "active_facets", "l1_quality", "min_norm_point", "quality_from_wrenches"]

FC_TOL = 1e-12  # facet offsets above -tol count as "origin on or outside"


def qhull_of(W: np.ndarray) -> ConvexHull | None:
    """qhull without facet merging (``Q0``, about 4x faster here), checked; the default options otherwise.

    Without merging qhull can fail on degenerate (symmetric) input or leave non-convex ridges; the
    result is accepted only if every facet is a supporting hyperplane of all points, else the hull is
    recomputed with scipy's default options (exact merging, ``Qx``). ``None`` for a degenerate set.
    """
    try:
        hull = ConvexHull(W, qhull_options="Qt Q0 Pp")
        scale = max(1.0, float(np.abs(W).max()))
        if float((W @ hull.equations[:, :-1].T + hull.equations[:, -1]).max()) <= 1e-10 * scale:
            return hull
    except (QhullError, ValueError):
        pass
    try:
        return ConvexHull(W)
    except (QhullError, ValueError):
        return None


def _qhull_facet(W: np.ndarray) -> tuple[float, np.ndarray | None, np.ndarray | None]:
    """:func:`active_facet` by qhull (the fallback of the compiled path, and its reference in the tests)."""
    hull = qhull_of(W)
    if hull is None:
        return 0.0, None, None
    d = -hull.equations[:, -1]
    dmin = float(d.min())
    if dmin <= FC_TOL:
        return 0.0, None, None
    # symmetric grasps have many facets at the same distance, and qhull triangulates coplanar facets
    # into simplices that can be nearly flat; for the gradient pick the best-conditioned tied simplex
    tied = np.flatnonzero(d <= dmin + 1e-10 * max(1.0, dmin))
    if tied.size > 1:
        V = W[hull.simplices[tied]]  # (T, 6, 6)
        aug = np.concatenate([V - V.mean(axis=1, keepdims=True), np.ones(V.shape[:2] + (1,))], axis=2)
        k = int(tied[np.argmax(np.linalg.svd(aug, compute_uv=False)[:, -1])])
    else:
        k = int(tied[0])
    return dmin, hull.simplices[k], hull.equations[k, :-1]


def active_facets(W: np.ndarray, threads: int | None = None) -> list[tuple[float, np.ndarray | None, np.ndarray | None]]:
    """:func:`active_facet` of each ``(B, K, 6)`` wrench set: the compiled hull of
    :mod:`graspmoduli.grasps._hull` on all cores, qhull where its certificate fails (rare)."""
    from graspmoduli.grasps import _hull as fast  # numba: imported on first use

    status, q, simplex, normal = fast.nearest_facets(W, fc_tol=FC_TOL, threads=threads)
    out: list[tuple[float, np.ndarray | None, np.ndarray | None]] = []
    for i, st in enumerate(status):
        if st == fast.OK:
            out.append((float(q[i]), simplex[i], normal[i]))
        elif st == fast.FAILED:
            out.append(_qhull_facet(W[i]))
        else:  # origin outside (certified) or a degenerate wrench set
            out.append((0.0, None, None))
    return out


def active_facet(W: np.ndarray) -> tuple[float, np.ndarray | None, np.ndarray | None]:
    """Exact Q of a ``(K, 6)`` wrench set, the vertex indices of its closest facet and that facet's normal.

    Returns:
        ``(Q, simplex, normal)``: Q >= 0, the ``(6,)`` vertex indices of a minimising facet and its unit
        outward normal ``(6,)``; or ``(0.0, None, None)`` for a degenerate hull or a grasp that is not
        force closed. Of several facets at the same distance (symmetric grasps), the best-conditioned.
    """
    return active_facets(np.asarray(W, dtype=np.float64)[None], threads=1)[0]


def min_norm_point(W: np.ndarray) -> tuple[float, np.ndarray]:
    """Distance from the origin to conv(W) and the convex weights λ of the nearest point.

    Solves ``min |W^T λ|  s.t.  λ >= 0, Σ λ = 1`` as the NNLS problem
    ``min |[W^T; s 1^T] λ - [0; s]|`` with a large s, then renormalises λ.
    """
    scale = max(float(np.abs(W).max()), 1e-12)
    s = 1e3 * scale
    A = np.vstack([W.T, np.full((1, W.shape[0]), s)])
    b = np.zeros(W.shape[1] + 1)
    b[-1] = s
    lam, _ = nnls(A, b, maxiter=50 * W.shape[0])
    tot = lam.sum()
    lam = lam / tot if tot > 0 else np.full(W.shape[0], 1.0 / W.shape[0])
    return float(np.linalg.norm(W.T @ lam)), lam


def facet_value(flat_i: torch.Tensor, q: float, simplex: np.ndarray, normal: np.ndarray,
                 Wn: np.ndarray | None = None) -> torch.Tensor:
    """The hull's distance ``q`` carrying the gradient of the facet through ``simplex``'s vertices.

    The facet's distance d moves, when vertex j moves by δ, by ``λ_j â·δ`` (â the unit normal, λ the
    barycentric weights of the foot point d·â in the facet), so ``d_t = Σ_j λ_j â·w_j`` with â and λ held
    fixed has the right gradient. λ comes from a least-squares solve, robust to the nearly flat
    simplices qhull makes when it triangulates a non-simplicial facet. ``Wn``: ``flat_i`` as numpy, if
    the caller has it.
    """
    Vn = (flat_i.detach().cpu().numpy() if Wn is None else Wn)[simplex]  # (6, 6)
    A = np.vstack([Vn.T, np.ones((1, Vn.shape[0]))])
    lam, *_ = np.linalg.lstsq(A, np.append(q * normal, 1.0), rcond=None)
    coef = torch.as_tensor(lam[:, None] * normal[None, :], dtype=flat_i.dtype, device=flat_i.device)
    d_t = (flat_i[torch.as_tensor(simplex, device=flat_i.device)] * coef).sum()
    return q + (d_t - d_t.detach())  # the hull's value, the facet's gradient


def outside_value(flat_i: torch.Tensor, lam: np.ndarray) -> torch.Tensor:
    """-|Σ λ_j w_j| with the optimal weights held fixed (envelope theorem gives the gradient)."""
    lam_t = torch.as_tensor(lam, dtype=flat_i.dtype, device=flat_i.device)
    return -torch.linalg.norm(lam_t @ flat_i)


def quality_from_wrenches(W: torch.Tensor, signed: bool = False, prefilter: bool = True,
                          threads: int | None = None) -> torch.Tensor:
    """Q (or the signed Q) of ``(*B, K, 6)`` wrench sets, differentiable in W; returns ``(*B,)``.

    The hulls run batched in compiled code on ``threads`` threads (default: every core this process may
    use), each result certified, with qhull as the fallback (:func:`active_facets`). With ``prefilter``,
    grasps that are clearly not force closed skip the hull: if every wrench has a positive dot product
    with the mean wrench, the origin is outside W and Q = 0. For ``signed``, grasps that are not force
    closed get minus the origin's distance to W (a 7 x K NNLS, :func:`min_norm_point`).
    """
    if not isinstance(W, torch.Tensor) or W.ndim < 2 or W.shape[-1] != 6 or W.shape[-2] < 1:
        raise InvalidPointsError(f"wrenches must be a tensor of shape (*B, K, 6) with K >= 1; received "
                                 f"{tuple(W.shape) if isinstance(W, torch.Tensor) else type(W).__name__}")
    flat = W.reshape(-1, W.shape[-2], W.shape[-1])
    Wn = np.ascontiguousarray(flat.detach().cpu().numpy(), dtype=np.float64)
    if not np.isfinite(Wn).all():
        raise InvalidPointsError(f"wrenches must be finite; received {int((~np.isfinite(Wn)).sum())} non-finite "
                                 "values")
    need_graph = flat.requires_grad
    n = Wn.shape[0]
    values = np.zeros(n)
    facets: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}
    outside: dict[int, np.ndarray] = {}
    candidates = np.arange(n)
    separated = np.zeros(n, dtype=bool)
    if prefilter and n:
        mean = Wn.mean(axis=1, keepdims=True)  # (n, 1, 6)
        separated = (np.einsum("nkd,nod->nk", Wn, mean).min(axis=1) > 1e-12 * (np.abs(Wn).max(axis=(1, 2)) ** 2))
        candidates = candidates[~separated]
    if candidates.size:
        for i, (q, simplex, normal) in zip(candidates, active_facets(Wn[candidates], threads=threads)):
            if simplex is not None:
                values[i] = q
                facets[i] = (q, simplex, normal)
    if signed:
        for i in range(n):
            if i not in facets:
                dist, lam = min_norm_point(Wn[i])
                if dist > 1e-12:
                    values[i] = -dist
                    outside[i] = lam
    if not need_graph:
        return torch.as_tensor(values, dtype=W.dtype, device=W.device).reshape(W.shape[:-2])
    out = []
    for i in range(n):
        if i in facets:
            out.append(facet_value(flat[i], *facets[i], Wn=Wn[i]))
        elif i in outside:
            out.append(outside_value(flat[i], outside[i]))
        else:
            out.append(flat[i].sum() * 0.0)  # keeps the graph; gradient 0
    return torch.stack(out).reshape(W.shape[:-2])


def l1_quality(grasp: Grasp, *, mu: float = 0.5, n_edges: int = 8, torsion: float | None = None,
               signed: bool = False, phase: float = 0.0, prefilter: bool = True,
               threads: int | None = None) -> torch.Tensor:
    """Exact L1 quality Q_l⁻ of a (batched) grasp with l-edge inscribed cones.

    Args:
        grasp: contacts ``(*B, m, 3)``, outward normals, centre of mass ``(*B, 3)``.
        mu: Coulomb friction coefficient (default 0.5).
        n_edges: cone edges l (default 8, GraspIt!'s).
        torsion: soft-finger torsion length γ in metres (None: hard point contacts).
        signed: return minus the origin's distance to W for grasps that are not force closed.
        phase: rotation of the edge pattern about each normal, radians.
        prefilter: skip the hull for grasps clearly not force closed (see :func:`quality_from_wrenches`).
        threads: hull worker threads (default: every core this process may use).

    Returns:
        ``(*B,)`` qualities (dimensionless: torques are divided by the torque radius ρ).
    """
    W = contact_wrenches(grasp, mu=mu, n_edges=n_edges, torsion=torsion, phase=phase)
    return quality_from_wrenches(W, signed=signed, prefilter=prefilter, threads=threads)
