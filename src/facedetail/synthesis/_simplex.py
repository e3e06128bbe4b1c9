"""Compiled solvers of the simplex QPs of eq 12-15 (numba, ``nogil``).

Eq 12 is ``min ½ wᵀPw + qᵀw`` subject to ``w >= 0, Σ w = 1`` with ``P``
positive definite (the ridge), 20-odd weights, once per region and frame:
daqp solves one in ~0.1 ms, almost all of it the Python call.
:func:`simplex_qp` is a primal active-set method (Lawson-Hanson style: start
at the best vertex, solve the equality-constrained problem on the free set by
Cholesky, step back to the boundary when it leaves the simplex, free the
bound with the most negative multiplier when it does not); it is exact (the
KKT conditions hold to round-off) and takes a few microseconds.

Eq 13-15 couples the frames of a clip: the Hessian is ``I ⊗ P + λ DᵀD ⊗ I``,
block tridiagonal, one simplex per frame.  :func:`temporal_qp` is a
primal-dual active-set method (Hintermüller, Ito and Kunisch 2002) started
from every frame's own eq 12 support: each step solves the
equality-constrained problem on the free set (one block-tridiagonal KKT
system, frame after frame, blocks the size of a frame's support) and frees or
fixes every weight whose multiplier or value has the wrong sign; a fixed point
is the exact solution.  It is not guaranteed to converge, so the caller checks
the returned status and falls back to an interior-point solver.

The callers (:mod:`.weights`) hold the results equal to daqp and piqp.
"""

from __future__ import annotations

import numba
import numpy as np

__all__: list[str] = []

# Relative tolerance of a multiplier's sign (times the problem's scale): below round-off of
# the gradient, far above what changes a weight by 1e-12.
_DUAL_TOL = 1e-14


@numba.njit(cache=True, nogil=True)
def _cholesky_solve(p, idx, k, chol, y1, y2, q):  # pragma: no cover - compiled
    """Solve ``P_FF y1 = 1`` and ``P_FF y2 = q_F`` for the free set ``idx[:k]``.

    Returns False when ``P_FF`` is not numerically positive definite.
    """
    for i in range(k):
        for j in range(i + 1):
            s = p[idx[i], idx[j]]
            for m in range(j):
                s -= chol[i, m] * chol[j, m]
            if i == j:
                if s <= 0.0:
                    return False
                chol[i, i] = np.sqrt(s)
            else:
                chol[i, j] = s / chol[j, j]
    for i in range(k):  # forward
        s1, s2 = 1.0, q[idx[i]]
        for m in range(i):
            s1 -= chol[i, m] * y1[m]
            s2 -= chol[i, m] * y2[m]
        y1[i] = s1 / chol[i, i]
        y2[i] = s2 / chol[i, i]
    for i in range(k - 1, -1, -1):  # backward
        s1, s2 = y1[i], y2[i]
        for m in range(i + 1, k):
            s1 -= chol[m, i] * y1[m]
            s2 -= chol[m, i] * y2[m]
        y1[i] = s1 / chol[i, i]
        y2[i] = s2 / chol[i, i]
    return True


@numba.njit(cache=True, nogil=True)
def simplex_qp(p, q, w, free, work_chol, work_vec):  # pragma: no cover - compiled
    """``min ½ wᵀpw + qᵀw`` on the simplex, into ``w`` (n,); ``free`` (n,) bool: the support.

    ``work_chol`` (n, n) and ``work_vec`` (5, n) are scratch.  Returns the
    number of iterations, or -1 when it did not converge (the caller falls
    back to another solver).
    """
    n = len(q)
    idx = np.empty(n, dtype=np.int64)
    y1, y2, z = work_vec[0], work_vec[1], work_vec[2]
    scale = 0.0
    best, best_value = 0, np.inf
    for j in range(n):
        scale = max(scale, abs(p[j, j]), abs(q[j]))
        value = 0.5 * p[j, j] + q[j]
        if value < best_value:
            best, best_value = j, value
        w[j] = 0.0
        free[j] = False
    tol = _DUAL_TOL * max(scale, 1e-300)
    w[best] = 1.0
    free[best] = True
    for it in range(20 * n + 20):
        k = 0
        for j in range(n):
            if free[j]:
                idx[k] = j
                k += 1
        if not _cholesky_solve(p, idx, k, work_chol, y1, y2, q):
            return -1
        s1, s2 = 0.0, 0.0
        for i in range(k):
            s1 += y1[i]
            s2 += y2[i]
        mu = (1.0 + s2) / s1
        for i in range(k):
            z[i] = mu * y1[i] - y2[i]
        feasible = True
        for i in range(k):
            if z[i] < 0.0:
                feasible = False
        if feasible:
            for i in range(k):
                w[idx[i]] = z[i]
            worst, worst_nu = -1, -tol
            for j in range(n):
                if free[j]:
                    continue
                g = q[j] - mu
                for i in range(k):
                    g += p[j, idx[i]] * z[i]
                if g < worst_nu:
                    worst, worst_nu = j, g
            if worst < 0:
                return it + 1
            free[worst] = True
        else:  # step from w towards z until the first weight reaches 0
            alpha, block = 1.0, -1
            for i in range(k):
                if z[i] < 0.0:
                    r = w[idx[i]] / (w[idx[i]] - z[i])
                    if r < alpha:
                        alpha, block = r, idx[i]
            for i in range(k):
                j = idx[i]
                w[j] += alpha * (z[i] - w[j])
                if w[j] <= 0.0 and k > 1:
                    w[j] = 0.0
                    free[j] = False
            if block >= 0:
                w[block] = 0.0
                free[block] = False
    return -1


@numba.njit(cache=True, nogil=True)
def eq12_frames(
    targets, rows, offsets, a, wa, root, centre, p, weights, miss, status
):  # pragma: no cover - compiled
    """Eq 12 for every frame and point set: ``weights`` (T, S, n), ``miss`` (T, S), ``status``.

    ``targets`` (T, L) are the frames' flat target vectors; set ``s`` reads
    rows ``rows[offsets[s]:offsets[s+1]]`` of them, with the set's centred
    prototype matrix ``a`` (those rows of the (M, n) array), ``wa`` = ``a``
    times the rows' ``root`` (square roots of the point weights), ``centre``,
    and its ridged Gram matrix ``p[s]``.  ``status[t, s]`` < 0 where the
    solver did not converge (``weights`` is then not set).
    """
    n_frames = targets.shape[0]
    n_sets, n = p.shape[0], p.shape[1]
    q = np.empty(n)
    w = np.empty(n)
    free = np.empty(n, dtype=np.bool_)
    chol = np.empty((n, n))
    vec = np.empty((5, n))
    b = np.empty(rows.shape[0])
    for t in range(n_frames):
        for s in range(n_sets):
            r0, r1 = offsets[s], offsets[s + 1]
            for r in range(r0, r1):
                b[r] = targets[t, rows[r]] - centre[r]
            for j in range(n):
                acc = 0.0
                for r in range(r0, r1):
                    acc += wa[r, j] * (b[r] * root[r])
                q[j] = -acc
            st = simplex_qp(p[s], q, w, free, chol, vec)
            status[t, s] = st
            if st < 0:
                continue
            total, sq = 0.0, 0.0
            for j in range(n):
                w[j] = max(w[j], 0.0)
                total += w[j]
            for j in range(n):
                weights[t, s, j] = w[j] / total
            for r in range(r0, r1):
                blend = 0.0
                for j in range(n):
                    blend += a[r, j] * weights[t, s, j]
                sq += (blend - b[r]) ** 2
            miss[t, s] = np.sqrt(sq / ((r1 - r0) // 2))


@numba.njit(cache=True, nogil=True)
def _gauss_solve(m, rhs, k, ncol):  # pragma: no cover - compiled
    """Solve ``m[:k, :k] x = rhs[:k, :ncol]`` in place (partial pivoting); False if singular."""
    for c in range(k):
        piv, best = c, abs(m[c, c])
        for r in range(c + 1, k):
            if abs(m[r, c]) > best:
                piv, best = r, abs(m[r, c])
        if best == 0.0:
            return False
        if piv != c:
            for j in range(k):
                m[c, j], m[piv, j] = m[piv, j], m[c, j]
            for j in range(ncol):
                rhs[c, j], rhs[piv, j] = rhs[piv, j], rhs[c, j]
        inv = 1.0 / m[c, c]
        for r in range(c + 1, k):
            f = m[r, c] * inv
            if f != 0.0:
                for j in range(c + 1, k):
                    m[r, j] -= f * m[c, j]
                for j in range(ncol):
                    rhs[r, j] -= f * rhs[c, j]
    for c in range(k - 1, -1, -1):
        inv = 1.0 / m[c, c]
        for j in range(ncol):
            s = rhs[c, j]
            for i in range(c + 1, k):
                s -= m[c, i] * rhs[i, j]
            rhs[c, j] = s * inv
    return True


@numba.njit(cache=True, nogil=True)
def _banded_eqp(
    p, q, lam, free, z, mu, idx, count, pos, gmat, gvec, work, rhs
):  # pragma: no cover - compiled
    """The equality-constrained QP of eq 13-15 with the weights outside ``free`` fixed at 0.

    Unknowns per frame: the free weights and the frame's multiplier ``mu``;
    the KKT matrix is block tridiagonal, eliminated frame after frame (block
    Thomas: the Schur complement of the frames before is carried forward).
    Writes ``z`` (T, n; 0 outside ``free``) and ``mu`` (T,).  False if singular.
    """
    n_frames, n = q.shape
    for t in range(n_frames):
        k = 0
        for j in range(n):
            if free[t, j]:
                idx[t, k] = j
                pos[t, j] = k
                k += 1
            else:
                pos[t, j] = -1
        count[t] = k
    for t in range(n_frames):
        k = count[t]
        c = 0.0 if n_frames == 1 else (1.0 if t == 0 or t == n_frames - 1 else 2.0)
        for a in range(k):
            for b in range(k):
                work[a, b] = p[idx[t, a], idx[t, b]]
            work[a, a] += lam * c
            work[a, k] = -1.0
            work[k, a] = -1.0
        work[k, k] = 0.0
        ncol = 1
        kn = 0
        if t + 1 < n_frames:
            kn = count[t + 1]
            ncol = kn + 1
        # right-hand sides: column 0 the vector, columns 1.. the coupling to frame t+1
        for a in range(k + 1):
            for j in range(ncol):
                rhs[a, j] = 0.0
        for a in range(k):
            rhs[a, 0] = -q[t, idx[t, a]]
        rhs[k, 0] = -1.0
        if t > 0:  # minus E_{t-1}ᵀ Ŝ⁻¹ [E | y] of the frame before
            for a in range(k):
                ap = pos[t - 1, idx[t, a]]
                if ap < 0:
                    continue
                rhs[a, 0] += lam * gvec[t - 1, ap]
                for b in range(k):
                    work[a, b] += lam * gmat[t - 1, ap, b]
        for b in range(kn):
            ap = pos[t, idx[t + 1, b]]
            if ap >= 0:
                rhs[ap, 1 + b] = -lam
        if not _gauss_solve(work, rhs, k + 1, ncol):
            return False
        for a in range(k + 1):
            gvec[t, a] = rhs[a, 0]
            for b in range(kn):
                gmat[t, a, b] = rhs[a, 1 + b]
    for t in range(n_frames - 1, -1, -1):  # back substitution
        k = count[t]
        for j in range(n):
            z[t, j] = 0.0
        for a in range(k + 1):
            v = gvec[t, a]
            if t + 1 < n_frames:
                for b in range(count[t + 1]):
                    v -= gmat[t, a, b] * z[t + 1, idx[t + 1, b]]
            if a < k:
                z[t, idx[t, a]] = v
            else:
                mu[t] = v
    return True


@numba.njit(cache=True, nogil=True)
def _temporal_gradient(p, q, lam, z, mu, grad):  # pragma: no cover - compiled
    """``grad[t, j]`` = the (t, j) entry of the gradient minus ``mu[t]`` (the multiplier)."""
    n_frames, n = q.shape
    for t in range(n_frames):
        for j in range(n):
            g = q[t, j] - mu[t]
            for i in range(n):
                g += p[j, i] * z[t, i]
            if t > 0:
                g += lam * (z[t, j] - z[t - 1, j])
            if t + 1 < n_frames:
                g += lam * (z[t, j] - z[t + 1, j])
            grad[t, j] = g


@numba.njit(cache=True, nogil=True)
def temporal_qp(p, q, lam, w, max_iter):  # pragma: no cover - compiled
    """Eq 13-15 for one point set: ``min Σ_t ½ w_tᵀpw_t + q_tᵀw_t + λ/2 ||w_{t+1} - w_t||²``.

    ``p`` (n, n) positive definite, ``q`` (T, n); every ``w_t`` on the
    simplex.  Writes ``w`` (T, n) and returns the number of iterations, or
    -1 when the active-set iteration did not settle or the result fails the
    KKT check (primal feasibility, stationarity on the support, multipliers'
    signs, to round-off); the caller then uses another solver.
    """
    n_frames, n = q.shape
    free = np.zeros((n_frames, n), dtype=np.bool_)
    work1 = np.empty(n)
    chol = np.empty((n, n))
    vec = np.empty((5, n))
    scale = 4.0 * lam
    for j in range(n):
        scale = max(scale, abs(p[j, j]))
    for t in range(n_frames):  # start: every frame's own support
        if simplex_qp(p, q[t], work1, free[t], chol, vec) < 0:
            return -1
        for j in range(n):
            scale = max(scale, abs(q[t, j]))
    tol = _DUAL_TOL * scale
    z = np.empty((n_frames, n))
    mu = np.empty(n_frames)
    grad = np.empty((n_frames, n))
    idx = np.empty((n_frames, n), dtype=np.int64)
    count = np.empty(n_frames, dtype=np.int64)
    pos = np.empty((n_frames, n), dtype=np.int64)
    gmat = np.empty((n_frames, n + 1, n))
    gvec = np.empty((n_frames, n + 1))
    work = np.empty((n + 1, n + 1))
    rhs = np.empty((n + 1, n + 1))
    for it in range(max_iter):
        if not _banded_eqp(p, q, lam, free, z, mu, idx, count, pos, gmat, gvec, work, rhs):
            return -1
        _temporal_gradient(p, q, lam, z, mu, grad)
        changed = False
        for t in range(n_frames):
            for j in range(n):
                if free[t, j]:
                    if z[t, j] < 0.0:
                        free[t, j] = False
                        changed = True
                elif grad[t, j] < -tol:
                    free[t, j] = True
                    changed = True
        if not changed:
            # KKT check: the support's stationarity and the sums (the solve's accuracy)
            for t in range(n_frames):
                total = 0.0
                for j in range(n):
                    if free[t, j]:
                        if abs(grad[t, j]) > 1e-8 * scale:
                            return -1
                        total += z[t, j]
                    w[t, j] = z[t, j]
                if abs(total - 1.0) > 1e-9:
                    return -1
            return it + 1
        for t in range(n_frames):  # keep one weight free in every frame
            any_free = False
            for j in range(n):
                any_free = any_free or free[t, j]
            if not any_free:
                best, best_z = 0, -np.inf
                for j in range(n):
                    if z[t, j] > best_z:
                        best, best_z = j, z[t, j]
                free[t, best] = True
    return -1
