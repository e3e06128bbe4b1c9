import numpy as np
import pytest

from facedetail.animation import (
    hold_choices,
    retarget,
    solve_temporal,
    temporal_weights,
)
from facedetail.landmarks import scheme_for
from facedetail.synthesis import Synthesizer, simplex_least_squares


def _problem(seed=0, t=30, m=20, n=6):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(m, n))
    w = rng.dirichlet(np.ones(n), size=t)
    b = w @ a.T + rng.normal(0, 0.3, (t, m))
    return a, b


def test_lambda_zero_equals_per_frame_solves():
    a, b = _problem()
    joint = solve_temporal(a, b, 0.0)
    single = np.stack([simplex_least_squares(a, bt) for bt in b])
    np.testing.assert_allclose(joint, single, atol=1e-5)


def test_smoothing_lowers_frame_to_frame_change():
    a, b = _problem(1)
    change = []
    for lam in (0.0, 0.5, 5.0):
        w = solve_temporal(a, b, lam)
        assert (w >= -1e-9).all() and np.allclose(w.sum(1), 1, atol=1e-8)
        change.append(np.abs(np.diff(w, axis=0)).sum(1).mean())
    assert change[0] > change[1] > change[2]
    with pytest.raises(ValueError, match="lambda must not be negative"):
        solve_temporal(a, b, -1.0)


def test_held_choices_last_at_least_hold_frames():
    rng = np.random.default_rng(2)
    raw = rng.integers(0, 5, size=(200, 7))  # a choice that flickers every frame
    first, second, alpha = hold_choices(raw, hold=4, fade=4)
    for unit in range(raw.shape[1]):
        held = second[:, unit]
        changes = np.flatnonzero(np.diff(held)) + 1
        runs = np.diff(np.concatenate([[0], changes, [len(held)]]))
        assert runs[1:-1].min() >= 4  # the first and the last run may be cut by the clip
        for c in changes:  # every change fades in over the next frames
            assert first[c, unit] == held[c - 1] and 0 < alpha[c, unit] < 1
    steady = hold_choices(np.full((10, 3), 2), 4, 4)
    assert (steady[2] == 0).all() and (steady[0] == 2).all()


def test_retargeting_moves_the_actor_like_the_driver():
    scheme = scheme_for(68)
    rng = np.random.default_rng(3)
    actor = rng.uniform(100, 300, (68, 2))
    driver0 = (actor - 200) * 0.5 + 60  # a smaller face elsewhere in the frame
    smile = np.zeros((68, 2))
    smile[48:60, 0] = np.linspace(-4, 4, 12)  # mouth widens by 8 px in the driver
    driver = np.stack([driver0, driver0 + smile])
    out = retarget(driver, 0, actor, scheme)
    np.testing.assert_allclose(out[0], actor, atol=1e-9)
    np.testing.assert_allclose(out[1] - actor, smile * 2.0, atol=1e-6)  # scaled to the actor


def test_temporal_weights_on_a_real_track(small_model, short_track):
    points, _ = short_track
    synth = Synthesizer(small_model)
    targets = np.stack([synth.canvas_points(p) for p in points[:12]])
    w0 = temporal_weights(synth, targets, 0.0)
    w1 = temporal_weights(synth, targets, 2.0)
    assert w0.shape == (12, small_model.n_regions, small_model.n_prototypes)
    assert np.abs(np.diff(w1, axis=0)).mean() < np.abs(np.diff(w0, axis=0)).mean()


def test_a_second_solver_takes_over_when_piqp_stops_short(monkeypatch):
    import qpsolvers

    real = qpsolvers.solve_qp
    tried = []

    def flaky(*args, solver=None, **kwargs):
        tried.append(solver)
        return (
            None if solver == "piqp" and len(tried) == 1 else real(*args, solver=solver, **kwargs)
        )

    monkeypatch.setattr(qpsolvers, "solve_qp", flaky)
    a, b = _problem(4)
    w = solve_temporal(a, b, 0.0)
    assert tried[:2] == ["piqp", "clarabel"]
    np.testing.assert_allclose(w, np.stack([simplex_least_squares(a, bt) for bt in b]), atol=1e-5)
