"""Incremental L1 quality for optimisation loops, where consecutive grasps differ little.

:class:`IncrementalQuality` keeps the boundary triangulation (the hull's simplices) of a reference wrench
set W₀ and, for the next set W, certifies the new Q from it without a new hull when it can:

1. **Covering.** Every cached simplex whose 6 wrenches are affinely independent must keep the sign of
   ``det[w_1 … w_6]`` it had at W₀ (and the flat ones stay flat). Then the radial projection of the cached
   complex onto the unit sphere is orientation preserving on every simplex, its degree is at least 1, and
   *every* ray from the origin meets some cached simplex σ ⊂ conv(W) — so the origin is inside and the
   boundary along that ray is at least the distance d_σ from the origin to σ's hyperplane:
   Q >= L = min_σ d_σ.
2. **Attainment.** If the simplex attaining L is still a supporting hyperplane of W (all wrenches on the
   origin's side), its hyperplane is a facet plane of the new hull, so Q <= L.

Both together give Q = L exactly. Most simplices need not even be looked at: with V the simplex's 6 x 6
vertex matrix at W₀, E its change and ε = |E|_F / σ_min(V) (σ_min bounded below by 1/|V⁻¹|_F, computed
when the reference is set), V + tE stays non-singular for ε < 1 — no sign flip — and the plane distance
moves within ``d (1 - ε) <= d' <= d (1 - ε) / (1 - 2ε)`` for ε < 1/2. So each step computes only the
vertex displacements, the bounds of every simplex (a gather and a sum), and exact planes (a batched 6 x 6
solve) for the few simplices that could be the nearest or might flip; the others are certified by the
bound. When that set grows past a quarter of the complex, the reference moves to W (all planes and bounds
recomputed, still no hull). A facet switch at the minimum, loss of force closure or a changed wrench count
fall back to a full hull (the compiled one of :mod:`graspmoduli.grasps._hull`, qhull if it fails), which
is cached. ``hits``/``misses`` count the two. Flat simplices (qhull's triangulation can leave some, when
several edges of one friction cone lie in one 2-flat) cover no part of the boundary; those that are flat
by that structure stay flat by construction, any others are checked every step.
"""

from __future__ import annotations

import numpy as np
import torch

from graspmoduli.errors import InvalidPointsError
from graspmoduli.grasps.cones import contact_wrenches
from graspmoduli.grasps.grasp import Grasp
from graspmoduli.grasps.quality import FC_TOL, facet_value, min_norm_point, outside_value, qhull_of

__all__ = ["IncrementalQuality"]


class IncrementalQuality:
    """Callable ``q(grasp) -> Q`` for one (unbatched) grasp at a time, differentiable, with a cached hull.

    Args:
        mu, n_edges, torsion: as in :func:`~graspmoduli.grasps.l1_quality`.
        signed: return the signed variant (minus the origin's distance to W when not force closed).
        tol: relative tolerance of the supporting-hyperplane certificate.
    """

    def __init__(self, *, mu: float = 0.5, n_edges: int = 8, torsion: float | None = None, signed: bool = False,
                 tol: float = 1e-9) -> None:
        self.mu, self.n_edges, self.torsion, self.signed, self.tol = mu, n_edges, torsion, signed, tol
        self._S: np.ndarray | None = None  # (F, 6) non-flat cached simplices
        self._K = -1
        self.hits = 0
        self.misses = 0

    def reset(self) -> None:
        """Forget the cached structure."""
        self._S = None

    # ---- the cache
    def _cache(self, W: np.ndarray, simplices: np.ndarray, *, may_be_flat: bool = True) -> None:
        """Cache a hull's simplices; ``may_be_flat=False`` for the compiled hull's, never degenerate."""
        self._K = W.shape[0]
        if not may_be_flat:
            self._S, self._flat = simplices, simplices[:0]
            self._reference(W)
            return
        det = np.linalg.det(W[simplices])  # (F,)
        scale = float(np.abs(W).max())
        flat = np.abs(det) <= 1e-10 * scale**6
        self._S = simplices[~flat]
        # flat simplices that hold more points of one contact than that contact's wrenches span affinely
        # stay flat whatever the contacts do; the others are checked every step
        groups = self._groups(W.shape[0])
        rank = np.array([np.linalg.matrix_rank(W[groups == c] - W[groups == c].mean(0), tol=1e-9 * scale)
                         for c in range(groups.max() + 1)])
        Fl = simplices[flat]
        counts = np.stack([(groups[Fl] == c).sum(1) for c in range(groups.max() + 1)], 1) if len(Fl) else \
            np.zeros((0, 1), int)
        structural = (counts > rank[None, :] + 1).any(1) if len(Fl) else np.zeros(0, bool)
        self._flat = Fl[~structural]
        self._reference(W)

    def _groups(self, K: int) -> np.ndarray:
        """Contact index of each wrench (cone edges contact by contact, then the torsion pairs)."""
        l = self.n_edges
        m = K // (l + (2 if self.torsion else 0))
        g = np.repeat(np.arange(m), l)
        if self.torsion:
            g = np.concatenate([g, np.arange(m), np.arange(m)])
        return g

    def _reference(self, W: np.ndarray) -> None:
        """Plane distances, σ_min bounds and orientations of every cached simplex at W."""
        from graspmoduli.grasps import _hull as fast

        F = self._S.shape[0]
        self._S = np.ascontiguousarray(self._S, dtype=np.int64)
        self._d, self._smin, sign = np.empty(F), np.empty(F), np.empty(F)
        if not fast.simplex_planes(W, self._S, self._d, self._smin, sign):
            self._S = None  # a cached simplex is singular at its own reference: do not trust the cache
            return
        self._sign = sign
        self._W0 = W.copy()

    def _certify(self, W: np.ndarray) -> tuple[float, int, np.ndarray] | None:
        if self._S is None or W.shape[0] != self._K or self._S.shape[0] == 0:
            return None
        scale = float(np.abs(W).max())
        if self._flat.shape[0] and float(np.abs(np.linalg.det(W[self._flat])).max()) > 1e-10 * scale**6:
            return None
        from graspmoduli.grasps import _hull as fast

        a = np.empty(W.shape[1])
        k, d, n_exact = fast.certify(W, self._W0, self._S, self._smin, self._d, self._sign, self.tol, a)
        if k < 0:
            return None
        if n_exact > self._S.shape[0] // 4:
            self._reference(W)  # every simplex was checked or bounded: W is a valid new reference
        return float(d), int(k), a * d

    # ---- evaluation
    def quality_of_wrenches(self, Wt: torch.Tensor) -> torch.Tensor:
        """Q of one ``(K, 6)`` wrench set (the same value and gradient as
        :func:`~graspmoduli.grasps.quality_from_wrenches`), certified from the cache when possible."""
        if Wt.ndim != 2 or Wt.shape[-1] != 6 or Wt.shape[0] < 1:
            raise InvalidPointsError(f"IncrementalQuality takes one wrench set (K, 6), K >= 1; received "
                                     f"{tuple(Wt.shape)}")
        W = np.ascontiguousarray(Wt.detach().cpu().numpy(), dtype=np.float64)
        if not np.isfinite(W).all():
            raise InvalidPointsError(f"wrenches must be finite; received {int((~np.isfinite(W)).sum())} non-finite "
                                     "values")
        hit = self._certify(W)
        if hit is not None:
            self.hits += 1
            q, k, normal = hit
            return facet_value(Wt, q, self._S[k], normal, Wn=W)
        self.misses += 1
        from graspmoduli.grasps import _hull as fast

        st, q, simplex, normal, simplices = fast.hull_facets(W, fc_tol=FC_TOL)
        if st == fast.OK:
            self._cache(W, simplices, may_be_flat=False)
            return facet_value(Wt, q, simplex, normal, Wn=W)
        if st == fast.FAILED:  # qhull
            hull = qhull_of(W)
            if hull is not None and float((-hull.equations[:, -1]).min()) > FC_TOL:
                d = -hull.equations[:, -1]
                k = int(np.argmin(d))
                self._cache(W, hull.simplices)
                return facet_value(Wt, float(d[k]), hull.simplices[k], hull.equations[k, :-1], Wn=W)
        self._S = None
        if self.signed:
            dist, lam = min_norm_point(W)
            if dist > 1e-12:
                return outside_value(Wt, lam)
        return Wt.sum() * 0.0

    def __call__(self, grasp: Grasp) -> torch.Tensor:
        if grasp.contacts.ndim != 2:
            raise InvalidPointsError(
                f"IncrementalQuality takes one grasp (contacts (m, 3)); received {tuple(grasp.contacts.shape)}"
            )
        return self.quality_of_wrenches(contact_wrenches(grasp, mu=self.mu, n_edges=self.n_edges,
                                                         torsion=self.torsion))
