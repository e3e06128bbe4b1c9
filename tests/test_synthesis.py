import warnings

import numpy as np
import pytest

from facedetail.synthesis import (
    ClampWarning,
    Synthesizer,
    simplex_least_squares,
    synthesize_bands_reference,
)


@pytest.fixture(scope="module")
def synth(small_model):
    return Synthesizer(small_model)


def test_simplex_least_squares_recovers_a_convex_combination():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(40, 6))
    truth = np.array([0.5, 0.0, 0.3, 0.0, 0.2, 0.0])
    w = simplex_least_squares(a, a @ truth)
    np.testing.assert_allclose(w, truth, atol=1e-6)
    far = simplex_least_squares(a, a @ truth + 50 * rng.normal(size=40))
    assert far.min() >= 0 and far.sum() == pytest.approx(1.0)


def test_region_weights_obey_the_constraints_and_recover_known_weights(synth, small_model):
    protos = small_model.canvas_points
    truth = np.zeros(small_model.n_prototypes)
    truth[[1, 3, 6]] = [0.6, 0.3, 0.1]
    target = np.tensordot(truth, protos, axes=1)
    w, residual = synth.weights(target)
    assert w.shape == (small_model.n_regions, small_model.n_prototypes)
    assert (w >= 0).all()
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-9)
    assert residual.max() < 1e-3  # every region reproduces the target exactly
    whole, _ = synth.weights(target, whole_face=True)
    np.testing.assert_allclose(whole[0], truth, atol=1e-4)  # 136 coordinates: unique


def test_every_region_fits_its_weights_on_enough_points(small_model):
    n = small_model.n_prototypes
    synth = Synthesizer(small_model)
    assert synth.min_points == max(4, -(-(n - 1) // 2))
    assert all(2 * len(p) >= n - 1 for p in synth.point_sets)  # eq 12 is not underdetermined
    more = Synthesizer(small_model, min_points=12)
    assert all(len(p) >= 12 for p in more.point_sets)
    assert all(set(a) <= set(b) for a, b in zip(synth.point_sets, more.point_sets, strict=True))


def test_statistics_matching_picks_the_closest_sigma(small_model):
    synth = Synthesizer(small_model, stats_group="band")
    rng = np.random.default_rng(1)
    w = rng.dirichlet(np.ones(small_model.n_prototypes), size=small_model.n_regions)
    sel = synth.select(w, "stats")
    sigma = small_model.sigma
    for r in (0, small_model.n_regions - 1):
        for tile in synth.support[r][::7]:
            ty, tx = divmod(int(tile), small_model.config.grid)
            for f in (0, 5, 15):
                target = w[r] @ sigma[:, f, ty, tx]
                best = np.argmin(np.abs(target - sigma[:, f, ty, tx]))
                assert sel.first[f, r, ty, tx] == best


def test_blend_with_one_weight_vector_is_the_weighted_average(synth, small_model):
    rng = np.random.default_rng(2)
    w = rng.dirichlet(np.ones(small_model.n_prototypes))
    sel = synth.select(np.repeat(w[None], small_model.n_regions, 0), "blend")
    canvas = synth.canvas(sel)
    average = np.tensordot(w, small_model.images.astype(np.float64), axes=1)
    np.testing.assert_allclose(canvas[..., 0], average[..., 0], atol=2e-5)
    # Chroma is blended at half resolution (as 4:2:0 video stores it).
    assert np.abs(canvas[..., 1:] - average[..., 1:]).mean() < 2e-3


@pytest.mark.parametrize("mode", ["enhance", "stats", "auto", "matched", "regional_blend", "blend"])
def test_fast_path_equals_the_reference_path(synth, small_model, mode):
    rng = np.random.default_rng(3)
    w = rng.dirichlet(np.ones(small_model.n_prototypes) * 0.3, size=small_model.n_regions)
    if mode == "blend":
        w[:] = w[0]
    sel = synth.select(w, mode)
    reference = synth.pyramid.collapse(synthesize_bands_reference(synth, sel))
    fast = synth.canvas(sel)[..., 0]
    np.testing.assert_allclose(fast, reference, atol=5e-5)
    # ... with and without the pre-collapsed enhance regions, and under cross-fades.
    np.testing.assert_allclose(synth.canvas(sel, precollapse=False)[..., 0], reference, atol=5e-5)
    sel.second = (sel.first + 1) % small_model.n_prototypes
    sel.fade[:] = 0.25
    reference = synth.pyramid.collapse(synthesize_bands_reference(synth, sel))
    np.testing.assert_allclose(synth.canvas(sel)[..., 0], reference, atol=5e-5)


def test_auto_follows_its_threshold(small_model):
    synth = Synthesizer(small_model, auto_threshold=0.6)
    n = small_model.n_prototypes
    w = np.full((small_model.n_regions, n), 1.0 / n)
    w[0] = 0.0
    w[0, 2] = 1.0
    modes = synth.select(w, "auto").modes
    assert modes[0] == "enhance" and set(modes[1:]) == {"stats"}


def test_synthesize_a_real_frame(synth, small_model, short_track):
    points, _ = short_track
    frame, sel = synth.synthesize(points[5], "auto")
    assert frame.shape == small_model.neutral_frame.shape and frame.dtype == np.uint8
    x0, y0, w, h = small_model.box
    outside = np.ones(frame.shape[:2], bool)
    outside[y0 : y0 + h, x0 : x0 + w] = False
    np.testing.assert_array_equal(frame[outside], small_model.neutral_frame[outside])
    assert sel.residual.max() < 10


def test_bad_target_points(synth, small_model, short_track):
    points, _ = short_track
    with pytest.raises(ValueError, match="target has 41 control points, the model 68"):
        synth.synthesize(points[0][:41])
    bad = points[0].copy()
    bad[12, 1] = np.nan
    with pytest.raises(ValueError, match="target control point 12 is not a number"):
        synth.synthesize(bad)
    far = points[0].copy()
    far[48:68] += np.array([0.0, 80.0])  # the mouth 80 px below the chin
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frame, sel = synth.synthesize(far, "enhance")
    assert any(issubclass(c.category, ClampWarning) for c in caught)
    assert (sel.weights >= 0).all() and np.allclose(sel.weights.sum(1), 1)
    assert frame.dtype == np.uint8


def test_matched_reaches_the_target_sigma(synth, small_model):
    rng = np.random.default_rng(4)
    w = rng.dirichlet(np.ones(small_model.n_prototypes), size=small_model.n_regions)
    sel = synth.select(w, "matched")
    blended = synthesize_bands_reference(synth, synth.select(w, "regional_blend"))
    matched = synthesize_bands_reference(synth, sel)
    from facedetail.statistics import tile_sigma

    grid = small_model.config.grid
    face = small_model.tile_face
    before = tile_sigma(blended[:4], small_model.canvas_shape, grid)[:, face].mean()
    after = tile_sigma(matched[:4], small_model.canvas_shape, grid)[:, face].mean()
    regional = np.einsum("rgk,rn->ngk", synth.tile_masks, w)
    target = np.einsum("ngk,nfgk->fgk", regional, small_model.sigma)[:4][:, face].mean()
    assert before < 0.9 * target  # blending loses σ...
    assert abs(after - target) < 0.15 * target  # ...the gain brings it back
    np.testing.assert_allclose(matched[-1], blended[-1])  # L3 untouched
