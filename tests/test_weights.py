"""The compiled simplex solvers of eq 12-15 against daqp, piqp and an exact rational solve.

daqp (an exact active-set solver, at a primal tolerance of 1e-12) is the
oracle wherever the problem is well posed.  Where it is not (duplicate
prototype columns, fewer coordinates than prototypes: the ridge alone makes
the QP strictly convex, condition ~1e10), no double-precision solver pins the
weights below ~1e-6, daqp included; there the oracle is the KKT system on the
found support solved in exact rational arithmetic (``fractions``), with the
multipliers' signs checked exactly: the true optimum of the rounded problem.
"""

from fractions import Fraction

import daqp
import numpy as np
import pytest

from facedetail.synthesis import _simplex
from facedetail.synthesis import weights as W
from facedetail.synthesis.weights import (
    FrameWeights,
    clip_weights,
    frame_weights,
    simplex_least_squares,
    solve_temporal,
)


def _qp(a, b, row_weights=None):
    """eq 12's P and q of ``a`` (m, n), ``b`` (m,), as every eq 12 path makes them."""
    part = W._Eq12Set.of(np.asarray(a, float), row_weights)
    return part.p, -part.wa.T @ ((np.asarray(b, float) - part.centre) * part.root)


def _daqp(p, q):
    return W._simplex_qp(p, q)  # daqp, primal tolerance 1e-12


def _exact(p, q, support):
    """The KKT point on ``support`` in exact arithmetic: weights, least weight, least multiplier."""
    f = [int(i) for i in support]
    k = len(f)
    m = [[Fraction(p[i, j]) for j in f] + [Fraction(-1)] for i in f]
    m.append([Fraction(-1)] * k + [Fraction(0)])
    r = [-Fraction(q[i]) for i in f] + [Fraction(-1)]
    for c in range(k + 1):  # Gauss-Jordan, exact (any non-zero pivot will do)
        piv = next(i for i in range(c, k + 1) if m[i][c] != 0)
        m[c], m[piv], r[c], r[piv] = m[piv], m[c], r[piv], r[c]
        for i in range(k + 1):
            if i != c and m[i][c] != 0:
                g = m[i][c] / m[c][c]
                m[i] = [x - g * y for x, y in zip(m[i], m[c], strict=True)]
                r[i] -= g * r[c]
    x = [r[i] / m[i][i] for i in range(k + 1)]
    w = [Fraction(0)] * len(q)
    for i, j in enumerate(f):
        w[j] = x[i]
    mu = x[k]
    nu = [
        sum(Fraction(p[j, i]) * w[i] for i in f) + Fraction(q[j]) - mu
        for j in range(len(q))
        if j not in f
    ]
    return np.array([float(v) for v in w]), min(x[:k]), min(nu, default=Fraction(0))


def _check_exact(p, q, w, a):
    """``w`` is the exact optimum: its support's exact KKT point is feasible and optimal, the
    weights equal it to the conditioning's bound (a backward-stable solve's forward error,
    eps x cond(P)) and the blends ``a w`` (what the data determines) to round-off."""
    exact, least_w, least_nu = _exact(p, q, np.flatnonzero(w > 0))
    assert least_w >= 0
    assert least_nu >= -1e-12 * np.abs(p).max()  # a multiplier below round-off of the gradient
    np.testing.assert_allclose(w, exact, rtol=0, atol=max(1e-12, 1e-16 * np.linalg.cond(p)))
    np.testing.assert_allclose(a @ w, a @ exact, rtol=0, atol=1e-12 * np.abs(a).max())


def _random(rng, m, n, scale=10.0):
    a = rng.normal(size=(m, n)) * scale
    return a, a @ rng.dirichlet(np.full(n, 0.5)) + rng.normal(0, 0.3 * scale, m)


# --------------------------------------------------------------------- eq 12
def test_the_compiled_solver_equals_daqp_on_well_posed_problems():
    rng = np.random.default_rng(0)
    worst = 0.0
    for trial in range(300):
        n = int(rng.integers(2, 45))
        a, b = _random(rng, int(rng.integers(n + 2, 2 * n + 10)), n)
        if trial % 3 == 1:
            b = a[:, rng.integers(n)].copy()  # a vertex
        w = simplex_least_squares(a, b)
        ref = _daqp(*_qp(a, b))
        worst = max(worst, np.abs(w - ref).max())
        assert w.min() >= 0 and w.sum() == pytest.approx(1.0, abs=1e-15)
    assert worst <= 1e-9


@pytest.mark.parametrize("case", ["duplicate", "collinear", "underdetermined", "vertex_of_few"])
def test_the_compiled_solver_is_the_exact_optimum_where_the_problem_is_degenerate(case):
    rng = np.random.default_rng(["duplicate", "collinear", "underdetermined"].index(case) + 10
                                if case != "vertex_of_few" else 20)  # fmt: skip
    for _ in range(12):
        n = int(rng.integers(4, 12))
        m = int(rng.integers(3, n)) if case in ("underdetermined", "vertex_of_few") else 3 * n
        a, b = _random(rng, m, n)
        if case == "duplicate":
            a[:, 1] = a[:, 0]
        if case == "collinear":
            a[:, -1] = 0.5 * (a[:, 0] + a[:, 1])
        if case == "vertex_of_few":
            b = a[:, 0].copy()
        p, q = _qp(a, b)
        w = simplex_least_squares(a, b)
        _check_exact(p, q, w, a)
        # daqp is held to the same bound (it meets it too): the two agree to it
        np.testing.assert_allclose(w, _daqp(p, q), atol=2e-16 * np.linalg.cond(p))


def test_ties_and_tiny_exact_examples():
    # midway between two prototypes, the third off the line: an even split
    a = np.array([[-1.0, 1.0, 0.0], [0.0, 0.0, 5.0]])
    w = simplex_least_squares(a, np.zeros(2))
    np.testing.assert_allclose(w, [0.5, 0.5, 0.0], atol=1e-9)  # the ridge: 1.2e-10 on the third
    np.testing.assert_allclose(w, _daqp(*_qp(a, np.zeros(2))), atol=1e-15)
    assert w[0] == pytest.approx(w[1], abs=1e-15)  # the tie stays even
    # three prototypes on a line, the target on the middle one: every split of the outer two
    # reaches it too; the ridge picks the smallest norm, exactly as daqp does
    a = np.array([[0.0, 1.0, 2.0], [0.0, 0.0, 0.0]])
    w = simplex_least_squares(a, np.array([1.0, 0.0]))
    np.testing.assert_allclose(w, _daqp(*_qp(a, [1.0, 0.0])), atol=1e-9)
    _check_exact(*_qp(a, [1.0, 0.0]), w, a)
    np.testing.assert_allclose(w, np.full(3, 1 / 3), atol=1e-6)  # the least norm on a w = 1
    # outside the span: the nearest vertex
    a = np.eye(3)
    np.testing.assert_allclose(simplex_least_squares(a, np.array([5.0, 0, 0])), [1, 0, 0])
    np.testing.assert_allclose(simplex_least_squares(a, np.array([0.2, 0.3, 0.5])),
                               [0.2, 0.3, 0.5], atol=1e-12)  # fmt: skip
    # every prototype the same: the ridge splits evenly
    np.testing.assert_allclose(simplex_least_squares(np.ones((4, 5)), np.ones(4)), np.full(5, 0.2))


def test_every_region_of_a_frame_in_one_call_equals_daqp_region_by_region():
    rng = np.random.default_rng(3)
    protos = rng.normal(size=(22, 40, 2)) * 8
    sets = [np.arange(40), np.arange(0, 40, 3), np.arange(11), np.arange(20, 40)]  # 11 points
    pw = rng.uniform(0.5, 3, 40)
    targets = np.einsum("tn,npk->tpk", rng.dirichlet(np.ones(22) * 0.3, 15), protos)
    targets += rng.normal(0, 2, targets.shape)
    fw = FrameWeights(protos, sets, pw)
    w_clip, miss_clip = fw.clip(targets)
    for t in range(len(targets)):
        w, miss = fw(targets[t])
        np.testing.assert_array_equal(w, w_clip[t])
        np.testing.assert_array_equal(miss, miss_clip[t])
        np.testing.assert_array_equal(w, frame_weights(protos, sets, targets[t], pw)[0])
        for s, idx in enumerate(sets):
            a = protos[:, idx].reshape(22, -1).T
            b = targets[t, idx].ravel()
            p, q = _qp(a, b, np.repeat(pw[idx], 2))
            if len(idx) > 11:
                np.testing.assert_allclose(w[s], _daqp(p, q), atol=1e-9)
            else:  # 22 coordinates, 22 prototypes: rank deficient, as the clips' regions
                _check_exact(p, q, w[s], a)
            np.testing.assert_allclose(miss[s], W.rms_miss(a - a.mean(1, keepdims=True), w[s],
                                                           b - a.mean(1)), rtol=1e-12)  # fmt: skip
    np.testing.assert_array_equal(clip_weights(protos, sets, targets, 0.0, point_weights=pw)[0],
                                  w_clip)  # fmt: skip


def test_daqp_takes_over_where_the_compiled_solver_does_not_converge(monkeypatch):
    rng = np.random.default_rng(4)
    protos = rng.normal(size=(6, 8, 2))
    sets = [np.arange(8), np.arange(4)]
    targets = rng.normal(size=(3, 8, 2))
    real = _simplex.eq12_frames
    good = FrameWeights(protos, sets).clip(targets)

    def failing(*args):
        real(*args)
        args[-1][1, 0] = -1  # frame 1, set 0: "did not converge"
        args[-3][1, 0] = np.nan

    monkeypatch.setattr(_simplex, "eq12_frames", failing)
    w, miss = FrameWeights(protos, sets).clip(targets)
    a = protos[:, sets[0]].reshape(6, -1).T
    np.testing.assert_allclose(w[1, 0], _daqp(*_qp(a, targets[1, sets[0]].ravel())), atol=1e-15)
    np.testing.assert_allclose(w, good[0], atol=1e-9)
    np.testing.assert_allclose(miss, good[1], atol=1e-9)


# ---------------------------------------------------------------- eq 13-15
def _dense_temporal(p, q, lam):
    """Eq 13-15 as one dense QP, by daqp: the exact active-set oracle."""
    t, n = q.shape
    d = np.diff(np.eye(t), axis=0)
    h = np.kron(np.eye(t), p) + lam * np.kron(d.T @ d, np.eye(n))
    eq = np.kron(np.eye(t), np.ones((1, n)))
    upper = np.r_[np.full(t * n, 1e30), np.ones(t)]
    lower = np.r_[np.zeros(t * n), np.ones(t)]
    sense = np.r_[np.zeros(t * n), np.full(t, 5)].astype(np.intc)
    x, _, flag, _ = daqp.solve(h, q.ravel(), eq, upper, lower, sense, primal_tol=1e-12)
    assert flag == 1
    return W._onto_simplex(np.asarray(x).reshape(t, n))


def _objective(p, q, lam, w):
    return (
        0.5 * np.einsum("ti,ij,tj->", w, p, w)
        + (q * w).sum()
        + lam / 2 * (np.diff(w, axis=0) ** 2).sum()
    )


@pytest.mark.parametrize("lam", [0.0, 1e-9, 0.3, 1.0, 5.0, 300.0, 1e6])
def test_the_temporal_solver_equals_the_dense_active_set_oracle_and_piqp(lam):
    rng = np.random.default_rng(int(lam * 7) % 1000)
    for t, m, n in ((1, 12, 5), (2, 10, 4), (25, 16, 7), (40, 8, 9)):
        a, _ = _random(rng, m, n)
        w_true = rng.dirichlet(np.full(n, 0.4), t)
        b = w_true @ a.T + rng.normal(0, 2.0, (t, m))
        p, q = W._temporal_problem(a, b, lam, None)
        w_new = np.empty_like(q)
        assert _simplex.temporal_qp(p, q, lam, w_new, 100) > 0  # no fallback here
        w = solve_temporal(a, b, lam)
        np.testing.assert_array_equal(w, W._onto_simplex(w_new))
        np.testing.assert_allclose(w, _dense_temporal(p, q, lam), atol=1e-9)
        # piqp (interior point, eps 1e-10) stops short by up to 1e-4 on a weight here: its
        # objective is never below ours
        piqp = W._solve_temporal_qp(p, q, lam)
        assert _objective(p, q, lam, w) <= _objective(p, q, lam, piqp) + 1e-12
        np.testing.assert_allclose(w, piqp, atol=1e-3)


def test_the_temporal_solver_with_rank_deficient_regions_and_point_weights():
    rng = np.random.default_rng(8)
    a, _ = _random(rng, 10, 12)  # 5 points, 12 prototypes: as the clips' smallest regions
    b = rng.dirichlet(np.full(12, 0.4), 30) @ a.T + rng.normal(0, 1.0, (30, 10))
    rows = rng.uniform(0.5, 3.0, 10)
    for lam in (0.0, 1.0):
        p, q = W._temporal_problem(a, b, lam, rows)
        w = solve_temporal(a, b, lam, rows)
        np.testing.assert_allclose(w, _dense_temporal(p, q, lam), atol=1e-9)


def test_piqp_takes_over_where_the_active_set_iteration_does_not_settle(monkeypatch):
    import qpsolvers

    real = qpsolvers.solve_qp
    tried = []

    def recording(*args, solver=None, **kwargs):
        tried.append(solver)
        return real(*args, solver=solver, **kwargs)

    monkeypatch.setattr(qpsolvers, "solve_qp", recording)
    rng = np.random.default_rng(9)
    a, _ = _random(rng, 14, 5)
    b = rng.normal(size=(12, 14)) * 10
    fast = solve_temporal(a, b, 2.0)
    assert tried == []  # the compiled solver settled
    monkeypatch.setattr(_simplex, "temporal_qp", lambda *args: -1)  # did not settle
    slow = solve_temporal(a, b, 2.0)
    assert tried == ["piqp"]
    np.testing.assert_allclose(slow, fast, atol=1e-6)
    np.testing.assert_allclose(slow, W._solve_temporal_qp(*W._temporal_problem(a, b, 2.0, None),
                                                          2.0))  # fmt: skip
