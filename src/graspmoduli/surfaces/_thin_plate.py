"""The thin-plate GP mean, its gradient and Hessian in one pass over the training points, compiled with numba.

The mean of a thin-plate GP is ``Σ_j α_j k(r_j)``, k(r) = 2r³ − 3Rr² + R³, r_j = |c − X_j|; its gradient
``Σ_j 6 α_j (r_j − R) δ_j`` and its Hessian ``Σ_j α_j [6 (r_j − R) I + (6 / r_j) δ_j δ_jᵀ]``, δ_j = c − X_j. The
grasp objective evaluates them at about a thousand hand points against a few hundred training points, hundreds of
times per grasp; the torch expansion (:func:`~graspmoduli.surfaces.gp.thin_plate_mean_expansion`) forms the
``(m, N)`` distance matrix and passes over it several times, each pass one torch operation. Here each pair is
visited once: for a block of test points held in the first-level cache, one training point at a time is added to
every point of the block (the inner loop runs over test points, so it vectorises without reordering any sum).

Every point's sums run over the training points in their order, j = 0, 1, …, whatever the block size, the
thread count or the vector width: the result is deterministic. It is not the torch expansion's bit for bit
(that one takes r from |c|² + |X|² − 2 c·X and the r² part from moments; here r comes from δ, which is the more
accurate); the two agree to rounding (tests/surfaces/test_gp.py). The Hessian's weight 6/r is taken at
max(r, ``r_floor``), as the torch path does.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["BLOCK", "thin_plate_hessian", "thin_plate_value_gradient"]

#: test points per block: seven float64 arrays of this length stay in a core's first-level cache
BLOCK = 256


@njit(cache=True, nogil=True)
def thin_plate_value_gradient(c, X, alpha, R, gradient, f, G):
    """Write the mean part ``f (m,)`` and (``gradient``) ``G (m, 3)`` at ``c (m, 3)`` for training points ``X (N, 3)``
    with weights ``alpha (N,)`` (model units, float64, C-contiguous)."""
    m, N = c.shape[0], X.shape[0]
    R3 = R * R * R
    fv = np.empty(BLOCK)
    gx, gy, gz = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
    cx, cy, cz = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
    for b0 in range(0, m, BLOCK):
        n = min(BLOCK, m - b0)
        for i in range(n):
            cx[i], cy[i], cz[i] = c[b0 + i, 0], c[b0 + i, 1], c[b0 + i, 2]
            fv[i] = gx[i] = gy[i] = gz[i] = 0.0
        for j in range(N):
            xj, yj, zj, a = X[j, 0], X[j, 1], X[j, 2], alpha[j]
            if gradient:
                for i in range(n):
                    dx, dy, dz = cx[i] - xj, cy[i] - yj, cz[i] - zj
                    r2 = dx * dx + dy * dy + dz * dz
                    r = math.sqrt(r2)
                    fv[i] += a * (r2 * (2.0 * r - 3.0 * R) + R3)
                    w = 6.0 * a * (r - R)
                    gx[i] += w * dx
                    gy[i] += w * dy
                    gz[i] += w * dz
            else:
                for i in range(n):
                    dx, dy, dz = cx[i] - xj, cy[i] - yj, cz[i] - zj
                    r2 = dx * dx + dy * dy + dz * dz
                    fv[i] += a * (r2 * (2.0 * math.sqrt(r2) - 3.0 * R) + R3)
        for i in range(n):
            f[b0 + i] = fv[i]
            if gradient:
                G[b0 + i, 0], G[b0 + i, 1], G[b0 + i, 2] = gx[i], gy[i], gz[i]


@njit(cache=True, nogil=True)
def thin_plate_hessian(c, X, alpha, R, r_floor, H):
    """Write the Hessian ``H (m, 3, 3)`` of the mean part at ``c (m, 3)`` (as :func:`thin_plate_value_gradient`)."""
    m, N = c.shape[0], X.shape[0]
    for i in range(m):
        ci0, ci1, ci2 = c[i, 0], c[i, 1], c[i, 2]
        d_ = h00 = h01 = h02 = h11 = h12 = h22 = 0.0
        for j in range(N):
            dx, dy, dz = ci0 - X[j, 0], ci1 - X[j, 1], ci2 - X[j, 2]
            r = math.sqrt(dx * dx + dy * dy + dz * dz)
            a = alpha[j]
            d_ += a * (r - R)
            w = a / max(r, r_floor)
            h00 += w * dx * dx
            h01 += w * dx * dy
            h02 += w * dx * dz
            h11 += w * dy * dy
            h12 += w * dy * dz
            h22 += w * dz * dz
        H[i, 0, 0], H[i, 0, 1], H[i, 0, 2] = 6.0 * (h00 + d_), 6.0 * h01, 6.0 * h02
        H[i, 1, 0], H[i, 1, 1], H[i, 1, 2] = 6.0 * h01, 6.0 * (h11 + d_), 6.0 * h12
        H[i, 2, 0], H[i, 2, 1], H[i, 2, 2] = 6.0 * h02, 6.0 * h12, 6.0 * (h22 + d_)
