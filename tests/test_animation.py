"""Animation: the temporal QP, holds, retargeting, and plan + render on the synthetic actor."""

import dataclasses
import pickle
import warnings

import numpy as np
import pytest
from _synthetic_model import synthetic_model

from facedetail.animation import (
    AnimationSettings,
    Plan,
    animate,
    hold_choices,
    plan,
    render,
    retarget,
    temporal_weights,
)
from facedetail.errors import ClampWarning, InputError
from facedetail.landmarks import scheme_for
from facedetail.synthesis import SynthesisSettings, Synthesizer, simplex_least_squares
from facedetail.synthesis.weights import solve_temporal

N_FRAMES = 60


def _problem(seed=0, t=30, m=20, n=6):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(m, n))
    w = rng.dirichlet(np.ones(n), size=t)
    b = w @ a.T + rng.normal(0, 0.3, (t, m))
    return a, b


@pytest.fixture(scope="module")
def syn():
    return synthetic_model()


@pytest.fixture(scope="module")
def synth(syn):
    return Synthesizer(syn.model)


@pytest.fixture(scope="module")
def clip_plan(synth, syn):
    with warnings.catch_warnings():
        warnings.simplefilter("error", ClampWarning)  # the actor's own clip: inside the span
        return plan(synth, syn.points[:N_FRAMES], "auto", AnimationSettings(lam=1.0))


# ---------------------------------------------------------------- the QP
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


def test_a_second_solver_takes_over_when_piqp_stops_short(monkeypatch):
    import qpsolvers

    from facedetail.synthesis import _simplex

    real = qpsolvers.solve_qp
    tried = []

    def flaky(*args, solver=None, **kwargs):
        tried.append(solver)
        return (
            None if solver == "piqp" and len(tried) == 1 else real(*args, solver=solver, **kwargs)
        )

    monkeypatch.setattr(qpsolvers, "solve_qp", flaky)
    monkeypatch.setattr(_simplex, "temporal_qp", lambda *args: -1)  # the compiled one fails
    a, b = _problem(4)
    w = solve_temporal(a, b, 0.0)
    assert tried[:2] == ["piqp", "clarabel"]
    np.testing.assert_allclose(w, np.stack([simplex_least_squares(a, bt) for bt in b]), atol=1e-5)


def test_temporal_weights_are_the_per_frame_weights_at_lambda_zero(synth, syn):
    targets = np.stack([synth.canvas_points(p) for p in syn.points[:12]])
    w0 = temporal_weights(synth, targets, 0.0)
    w1 = temporal_weights(synth, targets, 2.0)
    assert w0.shape == (12, syn.model.n_regions, syn.model.n_prototypes)
    for t in (0, 7):
        np.testing.assert_array_equal(w0[t], synth.weights(targets[t])[0])
    assert np.abs(np.diff(w1, axis=0)).mean() < np.abs(np.diff(w0, axis=0)).mean()
    whole = temporal_weights(synth, targets, 0.0, whole_face=True)
    np.testing.assert_array_equal(whole[3], synth.weights(targets[3], whole_face=True)[0])


# ------------------------------------------------------------------ holds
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
    defaults = hold_choices(raw)  # AnimationSettings' hold and fade
    explicit = hold_choices(raw, AnimationSettings.hold, AnimationSettings.fade)
    for a, b in zip(defaults, explicit, strict=True):
        np.testing.assert_array_equal(a, b)


def _hold_reference(raw, hold, fade):
    """hold_choices as a numpy loop over frames (the definition the compiled one keeps)."""
    fade = min(fade, hold)
    current, previous = raw[0].copy(), raw[0].copy()
    since = np.full(raw.shape[1:], hold, dtype=np.int64)
    first, second = np.empty_like(raw), np.empty_like(raw)
    alpha = np.zeros(raw.shape, dtype=np.float32)
    for t in range(len(raw)):
        change = (raw[t] != current) & (since >= hold)
        previous = np.where(change, current, previous)
        current = np.where(change, raw[t], current)
        since = np.where(change, 0, since + 1)
        fading = since < fade
        first[t] = np.where(fading, previous, current)
        second[t] = current
        alpha[t] = np.where(fading, (since + 1) / (fade + 1), 0.0)
    return first, second, alpha


@pytest.mark.parametrize(
    ("shape", "hold", "fade", "dtype"),
    [((200, 7), 4, 4, np.int64), ((50,), 1, 0, np.int32), ((30, 3, 2), 3, 5, np.int64),
     ((1, 4), 2, 2, np.int64), ((100, 5), 7, 2, np.uint8), ((40, 1, 3, 4, 4), 4, 4, np.uint8)],
)  # fmt: skip
def test_held_choices_equal_the_numpy_definition(shape, hold, fade, dtype):
    rng = np.random.default_rng(hold * 10 + fade)
    raw = rng.integers(0, 4, size=shape).astype(dtype)
    for r in (raw, np.asfortranarray(raw), raw[::-1]):  # any memory layout
        got, want = hold_choices(r, hold, fade), _hold_reference(r, hold, fade)
        for x, y in zip(got, want, strict=True):
            assert x.dtype == y.dtype and x.shape == y.shape
            np.testing.assert_array_equal(x, y)
    empty = hold_choices(raw[:0], hold, fade)
    assert all(e.shape == raw[:0].shape for e in empty)
    with pytest.raises(ValueError, match="hold must be at least 1"):
        hold_choices(raw, 0, fade)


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


# --------------------------------------------------------------- settings
@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        ({"lam": -1.0}, "--lambda must be a number from 0 to 1e"),
        ({"lam": float("nan")}, "--lambda must be a number from 0 to 1e"),
        ({"lam": 1e7}, "--lambda must be a number from 0 to 1e"),
        ({"hold": 0}, "--hold must be a whole number of frames from 1 to 1000, got 0"),
        ({"hold": 2.5}, "--hold must be a whole number of frames"),
        ({"fade": -1}, "--fade must be a whole number of frames from 0 to 1000, got -1"),
        ({"fade": 1001}, "--fade must be a whole number of frames"),
    ],
)
def test_bad_animation_settings_are_refused_before_any_work(change, pattern, synth, syn):
    with pytest.raises(InputError, match=pattern):
        AnimationSettings(**change).validate()
    with pytest.raises(InputError, match=pattern):
        animate(synth, syn.points[:3], "auto", **change)  # at the call, not at the first frame


# ----------------------------------------------------------- plan + render
def test_the_plan_is_a_small_plain_picklable_value(clip_plan, synth, syn):
    p = clip_plan
    r, g = syn.model.n_regions, syn.model.config.grid
    assert p.n_frames == N_FRAMES and p.synthesis == synth.settings
    assert p.weights.shape == (N_FRAMES, r, syn.model.n_prototypes)
    units = r + sum(len(t) for t in synth.support)
    assert p.held.shape == (N_FRAMES, 1, units) and p.held.dtype == np.uint8
    assert p.support.shape == (units - r,) and p.grid == g
    assert p.clamped.shape == (N_FRAMES, r) and not p.clamped.any()
    for f in dataclasses.fields(Plan):
        value = getattr(p, f.name)
        assert isinstance(
            value, np.ndarray | str | int | tuple | SynthesisSettings | AnimationSettings
        ), f.name
    data = pickle.dumps(p)
    # No model inside: per frame, the held choice of every region and of its tiles
    # in its support in one byte each, and the weights and targets.
    per_frame = units + p.weights[0].nbytes + p.targets[0].nbytes + p.residual[0].nbytes
    assert len(data) < N_FRAMES * per_frame * 1.2 + 50_000
    back = pickle.loads(data)
    for f in dataclasses.fields(Plan):
        a, b = getattr(p, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        else:
            assert a == b


def test_choices_outside_a_regions_support_are_one_value(clip_plan, synth):
    """Why the plan may keep one column per region for all its tiles outside its support."""
    cells = synth.model.config.grid**2
    some_outside = False
    for mode in ("auto", "stats", "enhance"):
        for w in clip_plan.weights[::6]:
            _, first = synth.choices(w, mode)
            flat = first.reshape(first.shape[0], synth.n_regions, cells)
            for r, tiles in enumerate(synth.support):
                values = np.delete(flat[:, r], tiles, axis=1)
                some_outside |= values.size > 0
                assert (values == values[:, :1]).all()
    assert some_outside


@pytest.mark.parametrize(("hold", "fade"), [(1, 0), (1, 1), (3, 1), (4, 4), (6, 3), (2, 2)])
def test_plan_units_give_back_what_hold_choices_fades(clip_plan, hold, fade):
    """Only the held choices are kept: the faded-from choice and the step follow from them."""
    rng = np.random.default_rng(hold * 10 + fade)
    raw = rng.integers(0, 3, (40, *clip_plan.held.shape[1:])).astype(np.uint8)
    first, second, alpha = hold_choices(raw, hold, fade)
    held = dataclasses.replace(clip_plan, held=second, fade_frames=min(fade, hold))
    assert alpha.max() > 0 or fade == 0
    for t in range(len(raw)):
        got_first, got_second, step = held.units(t)
        np.testing.assert_array_equal(got_first, first[t])
        np.testing.assert_array_equal(got_second, second[t])
        want = np.where(step > 0, step / (fade + 1), 0.0).astype(np.float32)
        np.testing.assert_array_equal(want, alpha[t])


def test_frames_rendered_in_any_order_equal_animate(clip_plan, synth, syn):
    frames = list(animate(synth, syn.points[:N_FRAMES], "auto", AnimationSettings(lam=1.0)))
    assert len(frames) == N_FRAMES
    order = np.random.default_rng(6).permutation(N_FRAMES)
    fresh = Synthesizer(syn.model)  # another process's synthesizer: its own cache
    for t in order[:20]:
        np.testing.assert_array_equal(render(fresh, clip_plan, int(t)), frames[t])
    for t in order[20:]:
        np.testing.assert_array_equal(
            render(synth, pickle.loads(pickle.dumps(clip_plan)), t), frames[t]
        )
    assert not all(np.array_equal(frames[0], f) for f in frames[1:])  # it does move


def test_plan_holds_choices_and_follows_the_weights(clip_plan, synth, syn):
    p = clip_plan
    stiff = plan(
        synth, syn.points[:N_FRAMES], "enhance", AnimationSettings(lam=0.0, hold=8, fade=0)
    )
    r = syn.model.n_regions
    held = stiff.held[:, 0, :r].astype(int)  # enhance: one choice per region
    assert all((stiff.tiles(u) == u[:, :r, None, None]).all() for u in stiff.held)
    for r in range(held.shape[1]):
        changes = np.flatnonzero(np.diff(held[:, r])) + 1
        assert np.all(np.diff(changes) >= 8)
    assert all((stiff.units(t)[2] == 0).all() for t in range(N_FRAMES))
    # The fades are exactly hold_choices' weights (kept as steps).
    raw = np.stack([synth.select(w, "auto").first for w in p.weights])
    modes, first = synth.choices(p.weights[7], "auto")  # what the plan keeps of select
    assert modes == synth.select(p.weights[7], "auto").modes == p.region_modes[7].tolist()
    np.testing.assert_array_equal(first, raw[7])
    first, second, alpha = hold_choices(raw, p.animation.hold, p.animation.fade)
    assert alpha.max() > 0
    # Kept as the held choices at the region columns and support units; what a frame
    # fades from and how far follow from the frames before, spread back onto every tile.
    for t in range(N_FRAMES):
        sel = p.selection(t)
        np.testing.assert_array_equal(sel.first, first[t])
        np.testing.assert_array_equal(sel.second, second[t])
        np.testing.assert_array_equal(sel.fade, alpha[t])
    # The plan's weights are what synthesize solves for that frame at λ = 0 (to rounding:
    # the plan poses the whole drive's points in one call, synthesize one frame's, and
    # these prototypes' QP splits equal ones, which moves 1e-14 in a point by 1e-7).
    np.testing.assert_array_equal(
        stiff.weights[10], synth.synthesize(syn.points[10], "enhance")[1].weights
    )
    assert p.region_modes.shape == (N_FRAMES, syn.model.n_regions)
    assert set(np.unique(p.region_modes)) <= {"enhance", "stats"}


def test_render_refuses_a_synthesizer_with_other_settings(clip_plan, synth):
    with pytest.raises(ValueError, match="the plan was made with SynthesisSettings"):
        render(synth.replace(auto_threshold=0.9), clip_plan, 0)
    with pytest.raises(IndexError, match="frame 60 is outside the plan's 60 frames"):
        render(synth, clip_plan, N_FRAMES)


def test_frames_outside_the_span_give_one_clamp_warning(synth, syn):
    points = syn.points[:20].copy()
    points[5:9, 48:68] += np.array([0.0, 40.0])  # the mouth 40 px below the chin, 4 frames
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        p = plan(synth, points, "enhance", AnimationSettings(lam=1.0))
    clamps = [str(c.message) for c in caught if issubclass(c.category, ClampWarning)]
    assert len(clamps) == 1
    frames = np.flatnonzero(p.clamped.any(axis=1))
    np.testing.assert_array_equal(frames, [5, 6, 7, 8])
    regions = np.flatnonzero(p.clamped.any(axis=0))
    assert 0 < len(regions) < syn.model.n_regions
    assert clamps[0].startswith("4 of 20 frames: target points lie outside what the prototypes")
    assert f"in regions {', '.join(map(str, regions))} " in clamps[0]
    # The same frames alone are clamped in the same regions as synthesize finds.
    for t in frames:
        target = synth.canvas_points(points[t])
        found = synth.check_span(synth.weights(target)[1], target)
        np.testing.assert_array_equal(p.clamped[t], found.clamped)


def test_the_clamp_warning_counts_the_frames_rendered(synth, syn):
    points = syn.points[:20].copy()
    points[5:9, 48:68] += np.array([0.0, 40.0])  # frames 5-8 out of the span
    settings = AnimationSettings(lam=1.0)
    for rendered, said in ((range(0, 7), "2 of 7 frames: "), (range(8, 20), "1 of 12 frames: ")):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            p = plan(synth, points, "enhance", settings, rendered=rendered)
        clamps = [str(c.message) for c in caught if issubclass(c.category, ClampWarning)]
        assert len(clamps) == 1 and clamps[0].startswith(said), clamps
        assert p.n_frames == 20 and p.clamped[5:9].any(axis=1).all()  # the plan is whole
    with warnings.catch_warnings():
        warnings.simplefilter("error", ClampWarning)  # none of the rendered frames is clamped
        plan(synth, points, "enhance", settings, rendered=range(10, 20))
    with pytest.raises(ValueError, match=r"rendered frames range\(15, 25\) are not within"):
        plan(synth, points, "enhance", settings, rendered=range(15, 25))
