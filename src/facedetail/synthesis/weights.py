"""Blending weights on the simplex: eq 12 for one frame, eq 13-15 for a clip.

Both are the same least-squares problem on control points,

    min  ||A w - b||²   s.t.  Σ_i w_i = 1,  w >= 0,

``A``'s columns the prototypes' control-point vectors of a point set (a
region's points, or all of them) and ``b`` the target's; the clip's version
adds λ Σ_t ||y_{t+1} - y_t||² over frames (``b`` per frame, the data term
divided by the number of coordinates ``m`` so that λ means the same for small
and large regions: one unit of λ trades a weight jump of 1 against a mean
squared miss of 1 px²).  They share the formulation here: centring, ridge,
the projection back onto the simplex, and the loop over point sets.

Both are solved exactly by compiled active-set methods (:mod:`._simplex`):
eq 12 for every region of a frame in one call, eq 13-15 as one
block-tridiagonal KKT system per active-set step.  daqp and piqp, the
general solvers they replaced, are their fallbacks and, in the tests, their
oracles (daqp at a primal tolerance of 1e-12: at its default, 1e-6, it stops
up to 1.6e-5 short on a weight in the clips' rank-deficient regions, where
ours meets the KKT conditions to 1e-14; piqp stops up to 7e-6 short on the
clips, ours equals an exact dense active-set solve to 3e-13).

Every point may carry a weight in the least squares (``point_weights``,
:attr:`facedetail.landmarks.PointScheme.point_weights`): its two coordinates'
rows of ``A`` and ``b`` are multiplied by the weight's square root, so that a
point of weight 2 counts as two points there.  The reported misses stay the
plain RMS distance in pixels.

Example
-------
>>> import numpy as np
>>> a = np.array([[0.0, 1.0], [0.0, 1.0]])
>>> simplex_least_squares(a, np.array([0.25, 0.25])).round(6)
array([0.75, 0.25])
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .. import _threads

__all__ = [
    "RIDGE",
    "FrameWeights",
    "clip_weights",
    "frame_weights",
    "rms_miss",
    "simplex_least_squares",
    "solve_temporal",
]

RIDGE = 1e-9
"""Ridge, relative to the mean diagonal of the Gram matrix (or λ if larger): it makes the
QP strictly convex, so that its solution is unique when prototypes are collinear on a
point set, and is far below anything the data can resolve."""

_RIDGE_FLOOR = 1e-12  # the ridge's scale when every prototype is the same (a zero Gram)

# The temporal QP is always feasible and convex; an interior-point solver can still stop
# short on badly scaled data, so a second solver and then looser tolerances are tried.
_TEMPORAL_SOLVERS: tuple[tuple[str, dict[str, float]], ...] = (
    ("piqp", {"eps_abs": 1e-10, "eps_rel": 1e-10}),
    ("clarabel", {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}),
    ("piqp", {"eps_abs": 1e-7, "eps_rel": 1e-7}),
)
_DAQP_PRIMAL_TOL = 1e-12  # daqp's default, 1e-6, stops up to 1e-5 short in rank-deficient regions
_TEMPORAL_ITERATIONS = 100  # primal-dual active-set steps before the interior-point fallback
_FRAME_SOLVERS: tuple[tuple[str, dict[str, float]], ...] = (("daqp", {}),)  # exact active set

Progress = Callable[[Iterable, str], Iterable]


def _centred(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shift every column of ``a`` and ``b`` by ``a``'s mean column.

    On the simplex a common shift changes nothing; centring keeps the problem
    well scaled (pixel differences, not positions).
    """
    centre = a.mean(axis=1)
    return a - centre[:, None], b - centre


def _ridge(gram: np.ndarray, lam: float = 0.0) -> float:
    return RIDGE * max(np.trace(gram) / gram.shape[0], lam, _RIDGE_FLOOR)


def _solve(p, q, solvers: Sequence[tuple[str, dict]], what: str, **constraints) -> np.ndarray:
    """The first solution of ``min ½ xᵀPx + qᵀx`` under ``constraints`` that a solver finds."""
    from qpsolvers import solve_qp

    for solver, tolerances in solvers:
        x = solve_qp(p, q, solver=solver, **constraints, **tolerances)
        if x is not None:
            return x
    raise RuntimeError(f"the {what} QP found no solution")  # pragma: no cover - not seen


def _onto_simplex(w: np.ndarray) -> np.ndarray:
    """Remove the solver's round-off outside the simplex (rows sum to 1, no negative)."""
    w = np.clip(w, 0.0, None)
    return w / w.sum(axis=-1, keepdims=True)


def simplex_least_squares(
    a: np.ndarray, b: np.ndarray, row_weights: np.ndarray | None = None
) -> np.ndarray:
    """``argmin ||a w - b||²`` subject to ``sum(w) = 1, w >= 0`` (eq 12).

    Parameters
    ----------
    a : ndarray, shape (m, n)
        Columns are the prototypes' control-point vectors.
    b : ndarray, shape (m,)
        The target's control-point vector.
    row_weights : ndarray, shape (m,), optional
        Weight of every row's squared miss (default: all 1).

    Returns
    -------
    ndarray, shape (n,)
        The weights (a tiny ridge, :data:`RIDGE` of the mean diagonal, makes
        the problem strictly convex so that the solution is unique).

    Example
    -------
    >>> import numpy as np
    >>> simplex_least_squares(np.eye(3), np.array([0.2, 0.3, 0.5])).round(6)
    array([0.2, 0.3, 0.5])
    """
    b = np.asarray(b, dtype=np.float64)
    solver = _Eq12([_Eq12Set.of(np.asarray(a, dtype=np.float64), row_weights)])
    return solver.solve(b[None])[0][0, 0]


@functools.lru_cache(maxsize=8)
def _simplex_constraints(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """daqp's form of the simplex for n weights, made once per n.

    daqp reads them through writable buffers but does not write (a test holds them
    unchanged), so one set serves every solve.
    """
    upper, lower = np.r_[np.full(n, 1e30), 1.0], np.r_[np.zeros(n), 1.0]
    sense = np.zeros(n + 1, dtype=np.intc)
    sense[n] = 5  # the last row is an equality
    return np.ones((1, n)), upper, lower, sense


def _simplex_qp(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``min ½ wᵀpw + qᵀw`` on the simplex by daqp (simple bounds, one equality).

    The reference of the compiled solver (:func:`._simplex.simplex_qp`, which
    every eq 12 path uses) and its fallback where that one does not converge;
    qpsolvers' general form is daqp's own fallback.
    """
    import daqp

    n = len(q)
    eq, upper, lower, sense = _simplex_constraints(n)
    x, _, flag, _ = daqp.solve(p, q, eq, upper, lower, sense, primal_tol=_DAQP_PRIMAL_TOL)
    if flag <= 0:  # pragma: no cover - not seen
        g, h, eq, one = -np.eye(n), np.zeros(n), np.ones((1, n)), np.ones(1)
        x = _solve(p, q, _FRAME_SOLVERS, "weight", G=g, h=h, A=eq, b=one)
    return _onto_simplex(np.asarray(x))


@dataclass(frozen=True)
class _Eq12Set:
    """One point set's target-independent half of eq 12: centred matrix, Gram, centre."""

    a: np.ndarray  # (m, n) the prototypes' centred coordinates
    wa: np.ndarray  # (m, n) a times the rows' root weights
    root: np.ndarray  # (m,) square roots of the rows' weights
    centre: np.ndarray  # (m,)
    p: np.ndarray  # (n, n) wa.T @ wa plus the ridge

    @classmethod
    def of(cls, a: np.ndarray, row_weights: np.ndarray | None) -> _Eq12Set:
        """From the raw prototype matrix ``a`` (m, n) and the rows' weights (or None)."""
        centre = a.mean(axis=1)
        a = a - centre[:, None]
        if row_weights is None:
            root, wa = np.ones(len(a)), a
        else:
            root = np.sqrt(np.asarray(row_weights, dtype=np.float64))
            wa = a * root[:, None]
        p = wa.T @ wa
        p += np.eye(a.shape[1]) * _ridge(p)
        return cls(a, wa, root, centre, p)


class _Eq12:
    """Eq 12 on several point sets of a flat target vector, by the compiled solver.

    Every eq 12 path (:func:`simplex_least_squares`, :func:`frame_weights`,
    :class:`FrameWeights`, :func:`clip_weights` at λ = 0) builds its sets with
    :meth:`_Eq12Set.of` and solves here, so they agree to the last bit.
    """

    def __init__(self, sets: Sequence[_Eq12Set], rows: Sequence[np.ndarray] | None = None):
        if rows is None:
            rows = [np.arange(len(s.a)) for s in sets]
        self._sets = list(sets)
        self._n = sets[0].a.shape[1]
        self._rows = np.concatenate([np.asarray(r, dtype=np.int64) for r in rows])
        self._offsets = np.cumsum([0] + [len(s.a) for s in sets]).astype(np.int64)
        self._a = np.ascontiguousarray(np.concatenate([s.a for s in sets]))
        self._wa = np.ascontiguousarray(np.concatenate([s.wa for s in sets]))
        self._root = np.concatenate([s.root for s in sets])
        self._centre = np.concatenate([s.centre for s in sets])
        self._p = np.ascontiguousarray(np.stack([s.p for s in sets]))

    def solve(self, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Weights (T, S, n) and RMS misses (T, S) of flat targets (T, L)."""
        from ._simplex import eq12_frames

        targets = np.ascontiguousarray(targets, dtype=np.float64)
        n_frames, n_sets = len(targets), len(self._sets)
        weights = np.empty((n_frames, n_sets, self._n))
        miss = np.empty((n_frames, n_sets))
        status = np.empty((n_frames, n_sets), dtype=np.int64)
        eq12_frames(
            targets, self._rows, self._offsets, self._a, self._wa, self._root, self._centre,
            self._p, weights, miss, status,
        )  # fmt: skip
        for t, s in zip(*np.nonzero(status < 0), strict=True):  # daqp where it did not converge
            st, rows = self._sets[s], self._rows[self._offsets[s] : self._offsets[s + 1]]
            b = targets[t, rows] - st.centre
            weights[t, s] = _simplex_qp(st.p, -st.wa.T @ (b * st.root))
            miss[t, s] = rms_miss(st.a, weights[t, s], b)
        return weights, miss


def solve_temporal(
    a: np.ndarray, b: np.ndarray, lam: float, row_weights: np.ndarray | None = None
) -> np.ndarray:
    """The banded QP of eq 13-15 for one point set, all frames at once.

    One QP over the ``T x n`` weights with a block-tridiagonal Hessian, solved
    exactly by the compiled active-set method (:func:`._simplex.temporal_qp`,
    a few milliseconds for a thousand frames); where its iteration does not
    settle or its result fails the KKT check, by piqp (clarabel if piqp stops
    short).  λ = 0 is every frame on its own.

    Parameters
    ----------
    a : ndarray, shape (m, n)
        Prototype control-point vectors (columns).
    b : ndarray, shape (T, m)
        Every frame's control-point vector.
    lam : float
        Smoothness weight λ >= 0.
    row_weights : ndarray, shape (m,), optional
        Weight of every row's squared miss (default: all 1; ``m`` still divides
        the data term).

    Returns
    -------
    ndarray, shape (T, n)
        Weights on the simplex for every frame.

    Example
    -------
    >>> import numpy as np
    >>> solve_temporal(np.eye(2), np.array([[1.0, 0.0], [0.0, 1.0]]), 0.0).round(4)
    array([[1., 0.],
           [0., 1.]])
    """
    from ._simplex import temporal_qp

    p, q = _temporal_problem(a, b, lam, row_weights)
    w = np.empty_like(q)
    if temporal_qp(p, q, float(lam), w, _TEMPORAL_ITERATIONS) < 0:
        return _solve_temporal_qp(p, q, lam)
    return _onto_simplex(w)


def _temporal_problem(
    a: np.ndarray, b: np.ndarray, lam: float, row_weights: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """Eq 13-15's per-frame Hessian block (n, n) (ridge included) and linear terms (T, n)."""
    if lam < 0:
        raise ValueError(f"lambda must not be negative, got {lam}")
    m = a.shape[0]
    a, b = _centred(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    if row_weights is not None:
        root = np.sqrt(np.asarray(row_weights, dtype=np.float64))
        a, b = a * root[:, None], b * root
    ata = a.T @ a / m
    p = ata + _ridge(ata, lam) * np.eye(a.shape[1])
    return np.ascontiguousarray(p), np.ascontiguousarray(-(b @ a) / m)


def _solve_temporal_qp(p: np.ndarray, q: np.ndarray, lam: float) -> np.ndarray:
    """Eq 13-15 as one sparse QP over the ``T x n`` weights: piqp, then clarabel.

    The reference of the compiled solver (:func:`._simplex.temporal_qp`) and
    its fallback where that one's active-set iteration does not settle.
    """
    t, n = q.shape
    data = sp.kron(sp.eye(t), sp.csc_matrix(p))
    if t > 1 and lam > 0:
        diff = sp.diags([-np.ones(t - 1), np.ones(t - 1)], [0, 1], shape=(t - 1, t))
        smooth = sp.kron(diff.T @ diff, sp.eye(n)) * lam
        p = (data + smooth).tocsc()
    else:
        p = data.tocsc()
    eq = sp.kron(sp.eye(t), sp.csc_matrix(np.ones((1, n)))).tocsc()
    y = _solve(
        p, q.ravel(), _TEMPORAL_SOLVERS, "temporal weight", A=eq, b=np.ones(t), lb=np.zeros(t * n)
    )
    return _onto_simplex(y.reshape(t, n))


def rms_miss(a: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    """RMS distance (px) between target points ``b`` and their blend ``a w``.

    ``w`` of shape (n,) with ``b`` (m,), or (T, n) with (T, m): one value per frame.
    """
    blend = (a @ w.T).T
    return np.sqrt(((blend - b) ** 2).reshape(*b.shape[:-1], -1, 2).sum(-1).mean(-1))


def _rows(point_weights: np.ndarray | None, idx: np.ndarray) -> np.ndarray | None:
    """The weights of a point set's coordinate rows (x, y of each point), or None for all 1."""
    if point_weights is None:
        return None
    w = np.asarray(point_weights, dtype=np.float64)[np.asarray(idx)]
    return None if (w == 1.0).all() else np.repeat(w, 2)


def _check_point_weights(point_weights, n_points: int) -> np.ndarray | None:
    if point_weights is None:
        return None
    w = np.asarray(point_weights, dtype=np.float64)
    if w.shape != (n_points,) or not (np.isfinite(w).all() and (w > 0).all()):
        raise ValueError(f"point_weights must be {n_points} positive numbers, got shape {w.shape}")
    return w


def _per_set(
    protos: np.ndarray,
    sets: Sequence[np.ndarray],
    points: np.ndarray,
    solve: Callable[[np.ndarray, np.ndarray, np.ndarray | None], np.ndarray],
    progress: Progress | None = None,
    point_weights: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``solve(a, b, row_weights)`` on every point set; weights and misses on axis -2 / -1.

    ``points`` is one frame (P, 2) or a clip (T, P, 2); ``a`` is the set's
    prototype matrix (m, n), ``b`` the set's target vector(s) (m,) or (T, m),
    ``row_weights`` the set's points' weights, one per coordinate (m,), or None.
    """

    def one(s: int) -> tuple[np.ndarray, np.ndarray]:
        idx = sets[s]
        a = protos[:, idx].reshape(len(protos), -1).T
        b = points[..., idx, :].reshape(*points.shape[:-2], -1)
        w = solve(a, b, _rows(point_weights, idx))
        return w, rms_miss(a, w, b)

    loop: Iterable = range(len(sets)) if progress is None else progress(range(len(sets)), "weights")
    if points.ndim == 2:  # one frame: a few microseconds a set, no threads
        solved = [one(s) for s in loop]
    else:  # a clip: the compiled QP releases the GIL, so two sets at a time (24 on man-mouth:
        # 0.47 -> 0.29 s for 1008 frames); each set on its own, so the same weights
        with ThreadPoolExecutor(_threads.pair()) as pool:
            solved = [w for _, w in zip(loop, pool.map(one, range(len(sets))), strict=True)]
    weights = [w for w, _ in solved]
    misses = [miss for _, miss in solved]
    return np.stack(weights, axis=-2), np.stack(misses, axis=-1)


def frame_weights(
    protos: np.ndarray,
    sets: Sequence[np.ndarray],
    target: np.ndarray,
    point_weights: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq 12 on every point set for one frame.

    Parameters
    ----------
    protos : ndarray, shape (n, P, 2)
        The prototypes' points.
    sets : sequence of int arrays
        Indices of every point set (one per region, or one of all points).
    target : ndarray, shape (P, 2)
    point_weights : ndarray, shape (P,), optional
        Weight of every point's squared miss (default: all 1).

    Returns
    -------
    weights : ndarray, shape (S, n)
    miss : ndarray, shape (S,)
        RMS distance (px) between the target points and their blend.

    Example
    -------
    >>> import numpy as np
    >>> protos = np.array([[[0.0, 0.0], [1.0, 0.0]], [[0.0, 2.0], [1.0, 2.0]]])
    >>> w, miss = frame_weights(protos, [np.arange(2)], protos.mean(axis=0))
    >>> w.round(6), miss.round(6)
    (array([[0.5, 0.5]]), array([0.]))
    """
    return FrameWeights(protos, sets, point_weights)(target)


class FrameWeights:
    """Eq 12 on fixed point sets, with everything that does not depend on the target done once.

    Per point set, the centred prototype matrix, its Gram matrix with the
    ridge and the centre are fixed by the model; a frame then costs one
    compiled call (``nogil``) for every set: the matrix-vector product, the
    exact active-set solve (:func:`._simplex.simplex_qp`, a few microseconds a
    set; daqp where it does not converge) and the miss, as in
    :func:`simplex_least_squares`, so it equals :func:`frame_weights` exactly.
    22 regions of 22 prototypes: 0.15 ms a frame (daqp region by region: 3.8).

    Parameters
    ----------
    protos : ndarray, shape (n, P, 2)
    sets : sequence of int arrays
    point_weights : ndarray, shape (P,), optional
        Weight of every point's squared miss (default: all 1).

    Example
    -------
    >>> import numpy as np
    >>> protos = np.array([[[0.0, 0.0], [1.0, 0.0]], [[0.0, 2.0], [1.0, 2.0]]])
    >>> w, miss = FrameWeights(protos, [np.arange(2)])(protos.mean(axis=0))
    >>> w.round(6)
    array([[0.5, 0.5]])
    """

    def __init__(
        self,
        protos: np.ndarray,
        sets: Sequence[np.ndarray],
        point_weights: np.ndarray | None = None,
    ) -> None:
        n = len(protos)
        pw = _check_point_weights(point_weights, protos.shape[1])
        idxs = [np.asarray(idx) for idx in sets]
        parts = [_Eq12Set.of(protos[:, idx].reshape(n, -1).T, _rows(pw, idx)) for idx in idxs]
        rows = [(2 * idx[:, None] + np.arange(2)).ravel() for idx in idxs]  # (x, y) of each
        self._eq12 = _Eq12(parts, rows)

    def __call__(self, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Weights (S, n) and RMS misses (S,) for one frame's points ``target`` (P, 2)."""
        w, miss = self._eq12.solve(np.asarray(target, dtype=np.float64).reshape(1, -1))
        return w[0], miss[0]

    def clip(self, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Weights (T, S, n) and misses (T, S) of every frame ``targets`` (T, P, 2), in one call.

        Example
        -------
        >>> import numpy as np
        >>> protos = np.array([[[0.0, 0.0], [1.0, 0.0]], [[0.0, 2.0], [1.0, 2.0]]])
        >>> FrameWeights(protos, [np.arange(2)]).clip(protos)[0].round(6)[:, 0]
        array([[1., 0.],
               [0., 1.]])
        """
        targets = np.asarray(targets, dtype=np.float64)
        return self._eq12.solve(targets.reshape(len(targets), -1))


def clip_weights(
    protos: np.ndarray,
    sets: Sequence[np.ndarray],
    targets: np.ndarray,
    lam: float,
    progress: Progress | None = None,
    point_weights: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq 13-15 on every point set for a whole clip (λ = 0: eq 12 frame by frame).

    Parameters
    ----------
    protos : ndarray, shape (n, P, 2)
    sets : sequence of int arrays
    targets : ndarray, shape (T, P, 2)
    lam : float
        Smoothness weight λ >= 0.
    progress : callable, optional
        Wraps the loop over point sets.
    point_weights : ndarray, shape (P,), optional
        Weight of every point's squared miss (default: all 1).

    Returns
    -------
    weights : ndarray, shape (T, S, n)
    miss : ndarray, shape (T, S)

    Example
    -------
    >>> import numpy as np
    >>> protos = np.array([[[0.0, 0.0], [1.0, 0.0]], [[0.0, 2.0], [1.0, 2.0]]])
    >>> w, _ = clip_weights(protos, [np.arange(2)], protos, 0.0)
    >>> w.round(6)[:, 0]
    array([[1., 0.],
           [0., 1.]])
    """
    if lam < 0:
        raise ValueError(f"lambda must not be negative, got {lam}")

    pw = _check_point_weights(point_weights, protos.shape[1])
    if lam == 0:  # every frame on its own: all frames of a set in one compiled call
        loop: Iterable = range(len(sets))
        weights, misses = [], []
        for s in loop if progress is None else progress(loop, "weights"):
            w, miss = FrameWeights(protos, [sets[s]], pw).clip(targets)
            weights.append(w[:, 0])
            misses.append(miss[:, 0])
        return np.stack(weights, axis=-2), np.stack(misses, axis=-1)
    return _per_set(
        protos, sets, targets, lambda a, b, rows: solve_temporal(a, b, lam, rows), progress, pw
    )
