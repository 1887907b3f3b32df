"""Incremental L1 quality for optimisation loops, where consecutive grasps differ little.

:class:`IncrementalQuality` keeps the boundary triangulation (qhull's simplices) of the last hull and,
for the next grasp, certifies the new Q from it without a new hull when it can:

1. **Covering.** Every cached simplex whose 6 wrenches are affinely independent must keep the sign of
   ``det[w_1 … w_6]`` it had when cached (and the flat ones stay flat). Then the radial projection of
   the cached complex onto the unit sphere is orientation preserving on every simplex, its degree is
   at least 1, and *every* ray from the origin meets some cached simplex σ ⊂ conv(W') — so the origin
   is inside and the boundary along that ray is at least the distance d_σ from the origin to σ's
   hyperplane: Q' >= L = min_σ d_σ.
2. **Attainment.** If the simplex attaining L is still a supporting hyperplane of the new wrench set
   (all wrenches on the origin's side), its hyperplane is a facet plane of the new hull, so Q' <= L.

Both together give Q' = L exactly, at the cost of one batched solve and one batched determinant
(no hull). Otherwise — a facet switch near the minimum, loss of force closure, a changed wrench count
— it falls back to a full qhull call and caches the new structure. ``hits``/``misses`` count the two.
Simplices that qhull's triangulation left flat (several edges of one friction cone lie in one 2-flat,
so this is structural) cover no part of the boundary and are only checked to stay flat.
"""

from __future__ import annotations

import numpy as np
import torch

from graspmoduli.errors import InvalidPointsError
from graspmoduli.grasps.cones import contact_wrenches
from graspmoduli.grasps.grasp import Grasp
from graspmoduli.grasps.quality import _facet_value, _hull, _outside_value, min_norm_point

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
        self._S: torch.Tensor | None = None  # (F, 6) non-flat cached simplices
        self._K = -1
        self.hits = 0
        self.misses = 0

    def reset(self) -> None:
        """Forget the cached structure."""
        self._S = None

    def _cache(self, W: np.ndarray, simplices: np.ndarray) -> None:
        V = torch.as_tensor(W[simplices])  # (F, 6, 6)
        det = torch.linalg.det(V)
        scale = float(np.abs(W).max()) ** 6
        flat = det.abs() <= 1e-10 * scale
        self._S = torch.as_tensor(simplices[~flat.numpy()])
        self._sign = torch.sign(det[~flat])
        self._flat = torch.as_tensor(simplices[flat.numpy()])
        self._K = W.shape[0]

    def _certify(self, Wd: torch.Tensor) -> tuple[float, int, torch.Tensor] | None:
        if self._S is None or Wd.shape[0] != self._K or self._S.shape[0] == 0:
            return None
        V = Wd[self._S]  # (F, 6, 6)
        scale = float(Wd.abs().max()) ** 6
        LU, piv, info = torch.linalg.lu_factor_ex(V)  # one factorisation gives the signs and the planes
        if bool((info != 0).any()):
            return None
        swaps = (piv != torch.arange(1, 7, dtype=piv.dtype)).sum(-1)
        sign = torch.sign(LU.diagonal(dim1=-2, dim2=-1).prod(-1)) * (1 - 2 * (swaps % 2))
        if bool((sign != self._sign).any()):
            return None  # a simplex flipped: the covering argument fails
        if self._flat.shape[0] and float(torch.linalg.det(Wd[self._flat]).abs().max()) > 1e-10 * scale:
            return None
        a = torch.linalg.lu_solve(LU, piv, torch.ones(V.shape[:2] + (1,), dtype=V.dtype)).squeeze(-1)
        # a: the plane a·w = 1 through each simplex
        d = 1.0 / torch.linalg.norm(a, dim=1)
        k = int(torch.argmin(d))
        proj = Wd @ a[k]
        if float(proj.max()) > 1.0 + self.tol * max(1.0, float(proj.abs().max())):
            return None  # the closest cached plane is no longer supporting
        return float(d[k]), k, a[k] * d[k]

    def __call__(self, grasp: Grasp) -> torch.Tensor:
        if grasp.contacts.ndim != 2:
            raise InvalidPointsError(
                f"IncrementalQuality takes one grasp (contacts (m, 3)); received {tuple(grasp.contacts.shape)}"
            )
        Wt = contact_wrenches(grasp, mu=self.mu, n_edges=self.n_edges, torsion=self.torsion)
        Wd = Wt.detach()
        hit = self._certify(Wd)
        if hit is not None:
            self.hits += 1
            q, k, normal = hit
            return _facet_value(Wt, q, self._S[k].numpy(), normal.numpy())
        self.misses += 1
        W = Wd.cpu().numpy()
        hull = _hull(W)
        if hull is not None and float((-hull.equations[:, -1]).min()) > 1e-12:
            self._cache(W, hull.simplices)
            d = -hull.equations[:, -1]
            k = int(np.argmin(d))
            return _facet_value(Wt, float(d[k]), hull.simplices[k], hull.equations[k, :-1])
        self._S = None
        if self.signed:
            dist, lam = min_norm_point(W)
            if dist > 1e-12:
                return _outside_value(Wt, lam)
        return Wt.sum() * 0.0
