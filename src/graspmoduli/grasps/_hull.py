"""Nearest facet of the convex hull of a small point set, compiled with numba (the batched fast path).

The L1 quality needs one thing from the hull of the ``(K, 6)`` wrench set W: the facet nearest the
origin. qhull (through scipy) builds the whole hull with general-purpose machinery; this module builds it
with a lean Quickhull specialised to what wrench sets are (K <= 63 points, dimension 6), compiled, with
the GIL released so a batch runs on every core:

* **Quickhull, simplicial facets.** Start from a greedy full-dimensional simplex (each vertex the point
  farthest from the affine span of the ones before; a rank < d set is *degenerate*: Q = 0), keep for every
  unprocessed point the facet it is above ("outside set"), repeatedly add the point farthest above its
  facet: the visible facets (BFS over neighbours, distance > eps) die, each horizon ridge plus the point
  makes a new facet, new facets are linked across the ridges that contain the point by a hash of the
  ridge's vertex bitmask, and the dead facets' outside points are reassigned.
* **Planes by the pencil.** A new facet's hyperplane contains the horizon ridge, so its normal lies in the
  pencil of the two facets that met there: ``n = -d_u n_f + d_f n_u`` (d: the new point's signed distances
  to the visible facet f and the hidden facet u; both weights >= 0, so n points outwards), O(d) instead
  of an elimination. Each facet carries a bound on its normal's error, which the combination amplifies
  by (d_f - d_u) / |n|; past 1e-13 the plane is recomputed by elimination (full pivoting) from its
  vertices, which resets the bound.
* **Coplanar points** (several edges of one friction cone span only a 2-flat, so a facet through three of
  them contains all of them) count as not visible (distance <= eps = rtol · max|W|): the hull is then a
  triangulation of the merged facets, qhull's ``Qt``.

The result is **certified**, not trusted: the facet complex is closed by construction (every ridge in
exactly two live facets), every ridge must be locally convex (the neighbour's opposite vertex at most
``cvx_tol`` above the facet), and the nearest facet's plane — recomputed by elimination from its vertices —
must support all of W (both to ``cvx_rtol`` · max|W|). A closed, connected, locally convex polyhedral
surface bounds a convex polytope P_s = conv(its vertices) ⊂ conv(W); so with d_min > 0 the smallest facet
offset, the ball of radius d_min lies in P_s ⊂ conv(W) (Q >= d_min), and the nearest plane, supporting
W, gives Q <= d_min: Q = d_min.
Anything else — a near-degenerate new facet, a ridge shared by three facets, a reflex ridge, a nearest
plane that does not support W, more than 63 points — returns FAILED, and the caller uses qhull.

Grasps far from force closure skip the hull: a few Frank–Wolfe (Gilbert) steps towards the min-norm point
of conv(W) find a hyperplane through the origin with every wrench strictly on one side (Q = 0, OUTSIDE).

Statuses: OK (force closed, Q > 0), OUTSIDE (a hyperplane through the origin, or a facet with the origin on
or outside it, supports W: Q = 0), DEGENERATE (W spans fewer than d dimensions: Q = 0), FAILED (use qhull).

The module also holds the compiled kernels of :class:`~graspmoduli.grasps.IncrementalQuality`'s certificate
(:func:`simplex_planes`, :func:`certify`).
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

__all__ = ["DEGENERATE", "FAILED", "OK", "OUTSIDE", "certify", "hull_facets", "nearest_facets", "simplex_planes"]

OK, OUTSIDE, DEGENERATE, FAILED = 0, 1, 2, 3
MAX_POINTS = 63  # vertex sets are int64 bitmasks


@njit(cache=True, nogil=True)
def _plane(W, vs, c, A, perm, n):
    """Unit normal (written into ``n``) and offset of the hyperplane through ``W[vs]``, oriented so the
    interior point ``c`` lies below (``n·c < offset``); returns ``(offset, smallest pivot)``, pivot 0 when
    the points are affinely dependent. Gaussian elimination with full pivoting on the d-1 differences."""
    d = W.shape[1]
    for i in range(d - 1):
        for j in range(d):
            A[i, j] = W[vs[i + 1], j] - W[vs[0], j]
    for j in range(d):
        perm[j] = j
    minpiv = np.inf
    for r in range(d - 1):
        bi, bj, bv = r, r, -1.0
        for i in range(r, d - 1):
            for j in range(r, d):
                v = abs(A[i, perm[j]])
                if v > bv:
                    bv, bi, bj = v, i, j
        if bv <= 0.0:
            return 0.0, 0.0
        minpiv = min(minpiv, bv)
        if bi != r:
            for j in range(d):
                t = A[r, j]
                A[r, j] = A[bi, j]
                A[bi, j] = t
        if bj != r:
            t2 = perm[r]
            perm[r] = perm[bj]
            perm[bj] = t2
        pr = perm[r]
        for i in range(d - 1):
            if i != r:
                f = A[i, pr] / A[r, pr]
                if f != 0.0:
                    for j in range(d):
                        A[i, j] -= f * A[r, j]
    fc = perm[d - 1]
    for j in range(d):
        n[j] = 0.0
    n[fc] = 1.0
    for r in range(d - 1):
        n[perm[r]] = -A[r, fc] / A[r, perm[r]]
    nn = 0.0
    for j in range(d):
        nn += n[j] * n[j]
    nn = np.sqrt(nn)
    o = 0.0
    oc = 0.0
    for j in range(d):
        n[j] /= nn
        o += n[j] * W[vs[0], j]
        oc += n[j] * c[j]
    if oc > o:
        for j in range(d):
            n[j] = -n[j]
        o = -o
    return o, minpiv


@njit(cache=True, nogil=True)
def _dist(Nrm, Off, f, W, k):
    s = -Off[f]
    for j in range(W.shape[1]):
        s += Nrm[f, j] * W[k, j]
    return s


@njit(cache=True, nogil=True)
def _separated(W, scale, iters):
    """Gilbert's (Frank–Wolfe) min-norm-point iteration on conv(W), stopped early: True when it finds x
    with w·x > 0 for every point — a hyperplane through the origin with all of W strictly on one side, so
    the origin is outside (Q = 0). False proves nothing (the hull decides)."""
    K, d = W.shape
    x = np.empty(d)
    bk, bn = 0, np.inf
    for k in range(K):
        s = 0.0
        for j in range(d):
            s += W[k, j] * W[k, j]
        if s < bn:
            bn, bk = s, k
    for j in range(d):
        x[j] = W[bk, j]
    margin = 1e-9 * scale * scale
    for _ in range(iters):
        xx = 0.0
        for j in range(d):
            xx += x[j] * x[j]
        if xx <= margin:
            return False  # the min-norm point is (nearly) the origin: inside or on the boundary
        sk, sv = 0, np.inf
        for k in range(K):
            s = 0.0
            for j in range(d):
                s += W[k, j] * x[j]
            if s < sv:
                sv, sk = s, k
        if sv > margin:
            return True
        num, den = 0.0, 0.0
        for j in range(d):
            t = x[j] - W[sk, j]
            num += x[j] * t
            den += t * t
        if den <= 0.0:
            return False
        g = min(1.0, max(0.0, num / den))
        for j in range(d):
            x[j] += g * (W[sk, j] - x[j])
    return False


@njit(cache=True, nogil=True)
def _nearest(W, rtol, cvx_rtol, fc_tol, tie_rtol, out_simplex, out_normal, V, N, Nrm, Off, err, alive, vis, stack,
             visl, newf, keys, fs, ss, hkey, hval, hgen, gen):
    """Status and Q of one ``(K, d)`` point set; the nearest facet's vertices and unit outward normal are
    written into ``out_simplex`` / ``out_normal`` (for OK and OUTSIDE). The remaining arguments are
    workspace (see :func:`_nearest_batch`); running out of it returns FAILED."""
    K, d = W.shape
    if K > MAX_POINTS or K < d + 1:
        return (FAILED if K > MAX_POINTS else DEGENERATE), 0.0
    scale = 0.0
    for k in range(K):
        for j in range(d):
            scale = max(scale, abs(W[k, j]))
    if not scale > 0.0:
        return DEGENERATE, 0.0
    if _separated(W, scale, 64):
        return OUTSIDE, 0.0
    eps = rtol * scale
    cap = V.shape[0]
    A = np.empty((d - 1, d))
    perm = np.empty(d, np.int64)
    # ---- initial simplex: each vertex the point farthest from the affine span of the previous ones
    chosen = np.empty(d + 1, np.int64)
    best, bk = -1.0, 0
    for k in range(K):
        s = 0.0
        for j in range(d):
            s += W[k, j] * W[k, j]
        if s > best:
            best, bk = s, k
    chosen[0] = bk
    basis = np.zeros((d, d))
    v = np.empty(d)
    bv = np.empty(d)  # the farthest point's residual
    for r in range(1, d + 1):
        best, bk = -1.0, -1
        for k in range(K):
            for j in range(d):
                v[j] = W[k, j] - W[chosen[0], j]
            for q in range(r - 1):
                p = 0.0
                for j in range(d):
                    p += v[j] * basis[q, j]
                for j in range(d):
                    v[j] -= p * basis[q, j]
            s = 0.0
            for j in range(d):
                s += v[j] * v[j]
            if s > best:
                best, bk = s, k
                bv[:] = v
        if np.sqrt(best) <= 1e3 * eps:
            return DEGENERATE, 0.0
        chosen[r] = bk
        nv_ = np.sqrt(best)
        for j in range(d):
            basis[r - 1, j] = bv[j] / nv_
    c = np.zeros(d)  # interior point: the simplex's centroid stays inside every later hull
    for i in range(d + 1):
        for j in range(d):
            c[j] += W[chosen[i], j] / (d + 1)
    for i in range(d + 1):
        s_ = 0
        for jj in range(d + 1):
            if jj != i:
                V[i, s_] = chosen[jj]
                N[i, s_] = jj  # the facet omitting chosen[jj] is facet jj
                s_ += 1
        o, piv = _plane(W, V[i], c, A, perm, Nrm[i])
        if piv <= 0.0:
            return FAILED, 0.0
        Off[i] = o
        err[i] = 1e-15
        alive[i] = True
    nf = d + 1
    # ---- outside sets
    pf = -np.ones(K, np.int64)
    pd = np.zeros(K)
    done = np.zeros(K, np.bool_)
    for i in range(d + 1):
        done[chosen[i]] = True
    for k in range(K):
        if done[k]:
            continue
        bd, bf = eps, -1
        for f in range(nf):
            s = _dist(Nrm, Off, f, W, k)
            if s > bd:
                bd, bf = s, f
        pf[k] = bf
        pd[k] = bd
    while True:
        bp, bd = -1, 0.0
        for k in range(K):
            if not done[k] and pf[k] >= 0 and pd[k] > bd:
                bd, bp = pd[k], k
        if bp < 0:
            break
        p = bp
        done[p] = True
        # visible region (connected) by BFS from the point's facet
        nv = 1
        ns = 1
        stack[0] = pf[p]
        visl[0] = pf[p]
        vis[pf[p]] = True
        while ns > 0:
            ns -= 1
            f = stack[ns]
            for s in range(d):
                u = N[f, s]
                if not vis[u] and _dist(Nrm, Off, u, W, p) > eps:
                    vis[u] = True
                    stack[ns] = u
                    ns += 1
                    visl[nv] = u
                    nv += 1
        # every horizon ridge (visible f | hidden u) plus p makes a new facet
        nn = 0
        for a in range(nv):
            f = visl[a]
            for s in range(d):
                u = N[f, s]
                if vis[u]:
                    continue
                if nf >= cap:
                    return FAILED, 0.0
                g = nf
                nf += 1
                for j in range(d):
                    V[g, j] = V[f, j]
                    N[g, j] = -1
                V[g, s] = p
                N[g, s] = u
                for t in range(d):
                    if N[u, t] == f:
                        N[u, t] = g
                # the pencil of hyperplanes through the ridge: n = -d_u n_f + d_f n_u (weights >= 0);
                # err bounds the normal's error, which the combination amplifies by (w_a + w_b) / |n|
                wa = -_dist(Nrm, Off, u, W, p)
                wb = _dist(Nrm, Off, f, W, p)
                n2 = 0.0
                for j in range(d):
                    x = wa * Nrm[f, j] + wb * Nrm[u, j]
                    Nrm[g, j] = x
                    n2 += x * x
                nrm = np.sqrt(n2)
                e = (wa * err[f] + wb * err[u]) / nrm + 1e-15 if nrm > 0.0 else 1.0
                if e <= 1e-13:
                    for j in range(d):
                        Nrm[g, j] /= nrm
                    Off[g] = (wa * Off[f] + wb * Off[u]) / nrm
                    err[g] = e
                else:
                    o, piv = _plane(W, V[g], c, A, perm, Nrm[g])
                    if piv <= 1e-3 * eps:
                        return FAILED, 0.0
                    Off[g] = o
                    err[g] = 1e-15
                alive[g] = True
                newf[nn] = g
                nn += 1
        # link the new facets across the ridges that contain p (hash of the ridge's vertex bitmask)
        m = nn * (d - 1)
        if m > keys.shape[0]:
            return FAILED, 0.0
        q = 0
        for a in range(nn):
            g = newf[a]
            mask = 0
            for j in range(d):
                mask |= 1 << V[g, j]
            for s in range(d):
                if V[g, s] != p:
                    keys[q] = mask & ~(1 << V[g, s])
                    fs[q] = g
                    ss[q] = s
                    q += 1
        T = 1
        while T < 4 * m:
            T *= 2
        if T > hkey.shape[0]:
            return FAILED, 0.0
        gen[0] += 1
        gg = gen[0]
        paired = 0
        for e in range(m):
            key = keys[e]
            h = ((key * 0x9E3779B97F4A7C1) >> 20) & (T - 1)
            while True:
                if hgen[h] != gg:
                    hgen[h] = gg
                    hkey[h] = key
                    hval[h] = e
                    break
                if hkey[h] == key:
                    e2 = hval[h]
                    if e2 < 0:
                        return FAILED, 0.0  # a third facet on one ridge
                    N[fs[e], ss[e]] = fs[e2]
                    N[fs[e2], ss[e2]] = fs[e]
                    hval[h] = -1
                    paired += 1
                    break
                h = (h + 1) & (T - 1)
        if 2 * paired != m:
            return FAILED, 0.0
        for a in range(nv):
            alive[visl[a]] = False
        for k in range(K):  # reassign the dead facets' outside points
            if done[k] or pf[k] < 0 or alive[pf[k]]:
                continue
            bd, bf = eps, -1
            for a in range(nn):
                s2 = _dist(Nrm, Off, newf[a], W, k)
                if s2 > bd:
                    bd, bf = s2, newf[a]
            pf[k] = bf
            pd[k] = bd
        for a in range(nv):
            vis[visl[a]] = False
    # ---- certificate: closed and locally convex; nearest plane exact and supporting
    cvx = cvx_rtol * scale
    fmin, dmin = -1, np.inf
    for f in range(nf):
        if not alive[f]:
            continue
        for s in range(d):
            u = N[f, s]
            if u < 0 or not alive[u]:
                return FAILED, 0.0
            for t in range(d):
                if N[u, t] == f:
                    if _dist(Nrm, Off, f, W, V[u, t]) > cvx:
                        return FAILED, 0.0
                    break
        if Off[f] < dmin:
            dmin, fmin = Off[f], f
    # symmetric grasps tie: of the facets within tie_rtol of the nearest, take the best-conditioned
    # simplex (largest smallest singular value of [V - mean, 1]) for a stable gradient
    tie = dmin + tie_rtol * max(1.0, abs(dmin))
    ntied = 0
    for f in range(nf):
        if alive[f] and Off[f] <= tie:
            ntied += 1
    if ntied > 1:
        aug = np.empty((d, d + 1))
        bsig = -1.0
        for f in range(nf):
            if not (alive[f] and Off[f] <= tie):
                continue
            for j in range(d):
                mu_ = 0.0
                for i in range(d):
                    mu_ += W[V[f, i], j]
                mu_ /= d
                for i in range(d):
                    aug[i, j] = W[V[f, i], j] - mu_
            for i in range(d):
                aug[i, d] = 1.0
            sig = np.linalg.svd(aug)[1][d - 1]
            if sig > bsig:
                bsig, fmin = sig, f
    for j in range(d):
        out_simplex[j] = V[fmin, j]
    o, piv = _plane(W, V[fmin], c, A, perm, out_normal)
    if piv <= 0.0:
        return FAILED, 0.0
    for k in range(K):
        s = -o
        for j in range(d):
            s += out_normal[j] * W[k, j]
        if s > cvx:
            return FAILED, 0.0
    if o <= fc_tol:
        return OUTSIDE, 0.0
    return OK, o


@njit(cache=True, nogil=True)
def _workspace(K, d):
    """Room for 16 K² facets (about 8x what random 4-contact wrench sets create) and a ridge hash table
    of 2^15 slots."""
    cap = min(1 << 16, max(2048, 16 * K * K))
    V = np.empty((cap, d), np.int64)  # facet vertices
    N = np.empty((cap, d), np.int64)  # N[f, s]: the facet across the ridge opposite V[f, s]
    Nrm = np.empty((cap, d))  # unit outward normals
    Off = np.empty(cap)  # offsets: the plane is Nrm[f]·x = Off[f]; the origin's distance when positive
    err = np.empty(cap)  # error bound of the normal
    alive = np.zeros(cap, np.bool_)
    vis = np.zeros(cap, np.bool_)
    stack = np.empty(cap, np.int64)
    visl = np.empty(cap, np.int64)
    newf = np.empty(cap, np.int64)
    keys = np.empty(4 * cap, np.int64)
    fs = np.empty(4 * cap, np.int64)
    ss = np.empty(4 * cap, np.int64)
    hkey = np.empty(1 << 15, np.int64)
    hval = np.empty(1 << 15, np.int64)
    hgen = np.zeros(1 << 15, np.int64)
    gen = np.zeros(1, np.int64)
    return V, N, Nrm, Off, err, alive, vis, stack, visl, newf, keys, fs, ss, hkey, hval, hgen, gen


@njit(cache=True, nogil=True)
def _nearest_batch(W, rtol, cvx_rtol, fc_tol, tie_rtol, status, q, simplex, normal, ws):
    """:func:`_nearest` over a ``(B, K, d)`` batch, with one workspace ``ws`` (:func:`_workspace`)."""
    V, N, Nrm, Off, err, alive, vis, stack, visl, newf, keys, fs, ss, hkey, hval, hgen, gen = ws
    B = W.shape[0]
    for b in range(B):
        alive[:] = False
        vis[:] = False
        st, val = _nearest(W[b], rtol, cvx_rtol, fc_tol, tie_rtol, simplex[b], normal[b], V, N, Nrm, Off, err,
                           alive, vis, stack, visl, newf, keys, fs, ss, hkey, hval, hgen, gen)
        status[b] = st
        q[b] = val


@njit(cache=True, nogil=True)
def _all_facets(W, rtol, cvx_rtol, fc_tol, tie_rtol, simplex, normal, ws):
    V, N, Nrm, Off, err, alive, vis, stack, visl, newf, keys, fs, ss, hkey, hval, hgen, gen = ws
    alive[:] = False
    vis[:] = False
    st, val = _nearest(W, rtol, cvx_rtol, fc_tol, tie_rtol, simplex, normal, V, N, Nrm, Off, err,
                       alive, vis, stack, visl, newf, keys, fs, ss, hkey, hval, hgen, gen)
    if st != OK:
        return st, val, V[:0].copy()
    return st, val, V[np.flatnonzero(alive)]


def hull_facets(W: np.ndarray, *, rtol: float = 1e-12, cvx_rtol: float = 1e-10, fc_tol: float = 1e-12,
                tie_rtol: float = 1e-10):
    """Like :func:`nearest_facets` for one ``(K, d)`` set, also returning every facet's vertices
    ``(F, d)`` (empty unless the status is OK): the triangulated boundary, for caching."""
    W = np.ascontiguousarray(W, dtype=np.float64)
    simplex = np.zeros(W.shape[1], np.int64)
    normal = np.zeros(W.shape[1])
    ws = _take(W.shape[0], W.shape[1])
    try:
        st, q, facets = _all_facets(W, rtol, cvx_rtol, fc_tol, tie_rtol, simplex, normal, ws[:-1])
    finally:
        _give(ws)
    return int(st), float(q), simplex, normal, facets


_pool: dict[tuple[int, int], list] = {}
_pool_lock = threading.Lock()


def _take(K: int, d: int) -> tuple:
    """A workspace for K points in d dimensions, reused across calls (allocating one costs more than a hull)."""
    with _pool_lock:
        free = _pool.get((K, d))
        if free:
            return free.pop()
    return _workspace(K, d) + ((K, d),)


def _give(ws: tuple) -> None:
    with _pool_lock:
        _pool.setdefault(ws[-1], []).append(ws)


def _threads(n: int, threads: int | None) -> int:
    if threads is None:
        try:
            threads = len(os.sched_getaffinity(0))
        except AttributeError:  # not Linux
            threads = os.cpu_count() or 1
    return max(1, min(int(threads), n // 16 or 1))


def nearest_facets(W: np.ndarray, *, rtol: float = 1e-12, cvx_rtol: float = 1e-10, fc_tol: float = 1e-12,
                   tie_rtol: float = 1e-10, threads: int | None = None):
    """Nearest hull facet of each of the ``(B, K, d)`` point sets in ``W`` (float64).

    Args:
        rtol: visibility tolerance, relative to max|W| (points within it of a plane are coplanar).
        cvx_rtol: tolerance of the local-convexity and supporting-plane certificates, relative to max|W|.
        fc_tol: a nearest facet at distance <= fc_tol means the origin is not inside (status OUTSIDE).
        tie_rtol: facets within this relative distance of the nearest count as tied.
        threads: worker threads (default: the cores this process may use; the compiled loop releases the GIL).

    Returns:
        ``(status (B,) int64, q (B,), simplex (B, d) int64, normal (B, d))``; see the module docstring.
    """
    W = np.ascontiguousarray(W, dtype=np.float64)
    B, _, d = W.shape
    status = np.full(B, FAILED, np.int64)
    q = np.zeros(B)
    simplex = np.zeros((B, d), np.int64)
    normal = np.zeros((B, d))
    if B == 0:
        return status, q, simplex, normal
    nt = _threads(B, threads)
    K = W.shape[1]
    bounds = np.linspace(0, B, nt + 1).astype(int)
    spaces = [_take(K, d) for _ in range(nt)]
    try:
        if nt == 1:
            _nearest_batch(W, rtol, cvx_rtol, fc_tol, tie_rtol, status, q, simplex, normal, spaces[0][:-1])
        else:
            with ThreadPoolExecutor(nt) as ex:
                jobs = [ex.submit(_nearest_batch, W[a:b], rtol, cvx_rtol, fc_tol, tie_rtol, status[a:b], q[a:b],
                                  simplex[a:b], normal[a:b], ws[:-1])
                        for a, b, ws in zip(bounds[:-1], bounds[1:], spaces)]
                for j in jobs:
                    j.result()
    finally:
        for ws in spaces:
            _give(ws)
    return status, q, simplex, normal


# ---- kernels of the incremental certificate (graspmoduli.grasps.incremental)

@njit(cache=True, nogil=True)
def _lu(M, piv):
    """In-place LU with partial pivoting of a small square matrix; returns the determinant (0 if singular)."""
    n = M.shape[0]
    det = 1.0
    for r in range(n):
        p, bv = r, abs(M[r, r])
        for i in range(r + 1, n):
            if abs(M[i, r]) > bv:
                p, bv = i, abs(M[i, r])
        piv[r] = p
        if bv == 0.0:
            return 0.0
        if p != r:
            det = -det
            for j in range(n):
                t = M[r, j]
                M[r, j] = M[p, j]
                M[p, j] = t
        det *= M[r, r]
        for i in range(r + 1, n):
            f = M[i, r] / M[r, r]
            M[i, r] = f
            for j in range(r + 1, n):
                M[i, j] -= f * M[r, j]
    return det


@njit(cache=True, nogil=True)
def _lu_solve(M, piv, b):
    """Solve in place with the factors of :func:`_lu`."""
    n = M.shape[0]
    for r in range(n):
        p = piv[r]
        if p != r:
            t = b[r]
            b[r] = b[p]
            b[p] = t
    for i in range(n):
        for j in range(i):
            b[i] -= M[i, j] * b[j]
    for i in range(n - 1, -1, -1):
        for j in range(i + 1, n):
            b[i] -= M[i, j] * b[j]
        b[i] /= M[i, i]


@njit(cache=True, nogil=True)
def _simplex_plane(W, vs, M, piv, b):
    """LU-factor V = W[vs] into ``M``/``piv`` and solve V a = 1 into ``b`` (the plane a·w = 1 through the
    simplex); returns ``(det V, the origin's distance 1/|a|)``, ``(0, 0)`` when V is singular."""
    d = M.shape[0]
    for i in range(d):
        for j in range(d):
            M[i, j] = W[vs[i], j]
    det = _lu(M, piv)
    if det == 0.0:
        return 0.0, 0.0
    for i in range(d):
        b[i] = 1.0
    _lu_solve(M, piv, b)
    n2 = 0.0
    for i in range(d):
        n2 += b[i] * b[i]
    return det, 1.0 / np.sqrt(n2)


@njit(cache=True, nogil=True)
def simplex_planes(W, S, dist, smin, sign):
    """For each simplex S[f] (vertex matrix V = W[S[f]]): the origin's distance to its plane, a lower bound
    1/|V⁻¹|_F of σ_min(V) and sign(det V). Returns False if one is singular."""
    F, d = S.shape
    M = np.empty((d, d))
    piv = np.empty(d, np.int64)
    b = np.empty(d)
    for f in range(F):
        det, df = _simplex_plane(W, S[f], M, piv, b)
        if det == 0.0:
            return False
        sign[f] = 1.0 if det > 0 else -1.0
        dist[f] = df
        fro = 0.0
        for j in range(d):  # column j of V⁻¹
            for i in range(d):
                b[i] = 1.0 if i == j else 0.0
            _lu_solve(M, piv, b)
            for i in range(d):
                fro += b[i] * b[i]
        smin[f] = 1.0 / np.sqrt(fro)
    return True


@njit(cache=True, nogil=True)
def certify(W, W0, S, smin, dist, sign, tol, a_out):
    """The incremental certificate (see graspmoduli.grasps.incremental): returns ``(k, d_k, n_exact)`` with
    k the cached simplex whose plane a_out (a·w = 1) is the new nearest facet, or k = -1 when the
    certificate fails. n_exact counts the simplices that needed an exact plane."""
    F, d = S.shape
    K = W.shape[0]
    delta2 = np.empty(K)
    for k in range(K):
        s = 0.0
        for j in range(d):
            s += (W[k, j] - W0[k, j]) ** 2
        delta2[k] = s
    eps = np.empty(F)
    ub = np.inf
    for f in range(F):
        e = 0.0
        for i in range(d):
            e += delta2[S[f, i]]
        e = np.sqrt(e) / smin[f]
        eps[f] = e
        if e < 0.5:
            ub = min(ub, dist[f] * (1 - e) / (1 - 2 * e))
    M = np.empty((d, d))
    piv = np.empty(d, np.int64)
    b = np.empty(d)
    best, bk, nex = np.inf, -1, 0
    for f in range(F):
        e = eps[f]
        if e < 0.5 and dist[f] * (1 - e) > ub:
            continue  # provably farther than some simplex, and not flipped
        nex += 1
        det, df = _simplex_plane(W, S[f], M, piv, b)
        if det == 0.0 or (e >= 1.0 and (det > 0) != (sign[f] > 0)):
            return -1, 0.0, nex  # singular or flipped: the covering argument fails
        if df < best:
            best, bk = df, f
            for i in range(d):
                a_out[i] = b[i]
    # attainment: the nearest plane still supports every wrench
    amax, pmax = 0.0, -np.inf
    for k in range(K):
        s = 0.0
        for j in range(d):
            s += W[k, j] * a_out[j]
        pmax = max(pmax, s)
        amax = max(amax, abs(s))
    if pmax > 1.0 + tol * max(1.0, amax):
        return -1, 0.0, nex
    return bk, best, nex
