"""Synthesis: the modes table, eq 12, the fast path against the oracle, settings, threads.

Model-based tests run on the synthetic actor (``syn``, no data needed); the
real-clip tests (``small_model``) stay on top of them.
"""

import dataclasses
import pickle
import threading
import warnings
from typing import get_args

import numpy as np
import pytest
from _synthetic_model import synthetic_model

from facedetail.errors import InputError
from facedetail.statistics import tile_sigma
from facedetail.synthesis import (
    MODES,
    ClampWarning,
    Mode,
    SynthesisSettings,
    Synthesizer,
    simplex_least_squares,
)
from facedetail.synthesis._reference import synthesize_bands_reference
from facedetail.synthesis.modes import MODE_TABLE, spec
from facedetail.synthesis.weights import FrameWeights, frame_weights


@pytest.fixture(scope="module")
def syn():
    return synthetic_model()


@pytest.fixture(scope="module")
def synth(syn):
    return Synthesizer(syn.model)


@pytest.fixture(scope="module")
def real_synth(small_model):
    return Synthesizer(small_model)


# ----------------------------------------------------------------- the table
def test_the_modes_table_is_the_one_list_of_modes():
    assert MODES == ("enhance", "stats", "auto", "matched", "regional_blend", "blend", "nearest")
    assert get_args(Mode) == MODES == tuple(m.name for m in MODE_TABLE)
    assert [m.name for m in MODE_TABLE if m.whole_face] == ["blend", "nearest"]
    assert all(m.description for m in MODE_TABLE)
    w = np.array([[0.2, 0.7, 0.1], [0.5, 0.1, 0.4]])
    np.testing.assert_array_equal(spec("nearest").weights(w), [[0, 1, 0], [1, 0, 0]])
    assert spec("enhance").weights(w) is w
    assert spec("auto").regions(w, 0.6) == ["enhance", "stats"]
    assert spec("regional_blend").regions(w, 0.6) == ["blend", "blend"]
    with pytest.raises(InputError, match=r"mode must be one of enhance, stats, .*got 'sharp'"):
        spec("sharp")


def test_synthesizer_reads_every_mode_rule_from_the_table(synth, syn):
    n, r = syn.model.n_prototypes, syn.model.n_regions
    w = np.random.default_rng(5).dirichlet(np.ones(n), size=r)
    for m in MODE_TABLE:
        assert Synthesizer.whole_face(m.name) == m.whole_face
        np.testing.assert_array_equal(Synthesizer.mode_weights(w, m.name), m.weights(w))
        assert synth.select(w, m.name).modes == m.regions(w, synth.auto_threshold)
    with pytest.raises(InputError, match="mode must be one of"):
        synth.synthesize(syn.points[3], "sharp")


# --------------------------------------------------------------------- eq 12
def test_simplex_least_squares_recovers_a_convex_combination():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(40, 6))
    truth = np.array([0.5, 0.0, 0.3, 0.0, 0.2, 0.0])
    w = simplex_least_squares(a, a @ truth)
    np.testing.assert_allclose(w, truth, atol=1e-6)
    far = simplex_least_squares(a, a @ truth + 50 * rng.normal(size=40))
    assert far.min() >= 0 and far.sum() == pytest.approx(1.0)
    # The solver's constraint arrays are shared by every solve: it must not write them.
    from facedetail.synthesis.weights import _simplex_constraints

    sense = np.zeros(7, dtype=np.intc)
    sense[6] = 5
    fresh = (np.ones((1, 6)), np.r_[np.full(6, 1e30), 1.0], np.r_[np.zeros(6), 1.0], sense)
    for used, made in zip(_simplex_constraints(6), fresh, strict=True):
        np.testing.assert_array_equal(used, made)


def test_region_weights_obey_the_constraints_and_recover_known_weights(synth, syn):
    model = syn.model
    truth = np.zeros(model.n_prototypes)
    truth[[1, 3, 6]] = [0.6, 0.3, 0.1]
    target = np.tensordot(truth, model.canvas_points, axes=1)
    w, residual = synth.weights(target)
    assert w.shape == (model.n_regions, model.n_prototypes)
    assert (w >= 0).all()
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-9)
    assert residual.max() < 1e-3  # every region reproduces the target exactly
    whole, _ = synth.weights(target, whole_face=True)
    np.testing.assert_allclose(whole[0], truth, atol=1e-4)  # 136 coordinates: unique


@pytest.mark.parametrize("whole_face", [False, True])
def test_prepared_eq12_equals_the_general_solver(synth, syn, whole_face):
    # The synthesizer's prepared QPs (Gram matrices once) solve the very problem that
    # simplex_least_squares does, with the same daqp call.
    model = syn.model
    sets = synth.weight_sets(whole_face)
    prepared = FrameWeights(model.canvas_points, sets)
    for t in range(6):
        target = synth.canvas_points(syn.points[t])
        w, miss = prepared(target)
        w0, miss0 = frame_weights(model.canvas_points, sets, target)
        # The misses are computed on centred points here: equal to round-off.
        np.testing.assert_array_equal(w, w0)  # one solver call for every eq 12 path
        np.testing.assert_allclose(miss, miss0, atol=1e-6)
        np.testing.assert_allclose(synth.weights(target, whole_face)[0][0], w0[0], atol=1e-6)


def test_every_region_fits_its_weights_on_enough_points(syn):
    n = syn.model.n_prototypes
    synth = Synthesizer(syn.model)
    assert synth.min_points == max(4, -(-(n - 1) // 2))
    assert all(2 * len(p) >= n - 1 for p in synth.point_sets)  # eq 12 is not underdetermined
    more = synth.replace(min_points=12)
    assert all(len(p) >= 12 for p in more.point_sets)
    assert all(set(a) <= set(b) for a, b in zip(synth.point_sets, more.point_sets, strict=True))


# ------------------------------------------------------------------ the modes
def test_statistics_matching_picks_the_closest_sigma(syn):
    model = syn.model
    synth = Synthesizer(model, stats_group="band")
    rng = np.random.default_rng(1)
    w = rng.dirichlet(np.ones(model.n_prototypes), size=model.n_regions)
    sel = synth.select(w, "stats")
    sigma = model.sigma
    for r in (0, model.n_regions // 2, model.n_regions - 1):
        for tile in synth.support[r][::7]:
            ty, tx = divmod(int(tile), model.config.grid)
            for f in (0, 5, synth.n_high - 1):
                target = w[r] @ sigma[:, f, ty, tx]
                best = np.argmin(np.abs(target - sigma[:, f, ty, tx]))
                assert sel.first[f, r, ty, tx] == best


@pytest.mark.parametrize("group", ["tile", "level", "band"])
def test_the_stats_kernel_is_eq_10_11(group):
    """Tiny exact inputs: the compiled choice is numpy's argmin of the grouped L1 cost."""
    from facedetail.synthesis import _kernels

    rng = np.random.default_rng(7)
    n_tiles, n, n_bands, n_regions = 6, 5, 8, 3
    # float32, as the model stores σ and the synthesizer passes it (the sums in float64)
    sigma = rng.random((n_tiles, n, n_bands)).astype(np.float32)
    w = rng.dirichlet(np.ones(n), size=n_regions)
    w[1, [0, 2]] = 0.0  # weights of 0 are skipped, not miscounted
    w[1] /= w[1].sum()
    groups = {"tile": np.zeros(n_bands), "level": np.arange(n_bands) // 4}.get(
        group, np.arange(n_bands)
    ).astype(np.int64)
    regions = np.repeat(np.arange(n_regions), n_tiles).astype(np.int64)
    tiles = np.tile(np.arange(n_tiles), n_regions).astype(np.int64)
    out = np.full((int(groups.max()) + 1, n_regions, n_tiles), -1, np.int32)
    _kernels._stats_kernel(w, sigma, regions, tiles, groups, out)
    for r, t in zip(regions, tiles, strict=True):
        target = w[r] @ sigma[t].astype(np.float64)  # (bands,)
        dist = np.abs(target[None] - sigma[t])  # (n, bands)
        for q in range(out.shape[0]):
            assert out[q, r, t] == np.argmin(dist[:, groups == q].sum(axis=1))


def test_the_compose_and_paste_kernels_are_their_definitions():
    from facedetail.alignment import _YCC_TO_RGB
    from facedetail.synthesis import _kernels

    rng = np.random.default_rng(13)
    ycc = rng.uniform(-0.2, 1.2, (7, 6, 3)).astype(np.float32)  # some clip
    alpha = rng.random((7, 6)).astype(np.float32)
    alpha[0] = 0.0
    alpha[1] = 1.0
    neutral = rng.random((7, 6, 3)).astype(np.float32)
    out = np.empty_like(ycc)
    rgb = np.clip((ycc - [0.0, 0.5, 0.5]) @ _YCC_TO_RGB.T, 0, 1)
    want = alpha[..., None] * rgb + (1 - alpha[..., None]) * neutral
    for matrix in (_YCC_TO_RGB, _YCC_TO_RGB.astype(np.float32)):  # the synthesizer's: float32
        _kernels._compose_kernel(ycc, matrix, alpha, neutral, out)
        np.testing.assert_allclose(out, want, atol=1e-6)
    frame = rng.integers(0, 256, (7, 6, 3)).astype(np.uint8)
    pasted = frame.copy()
    _kernels._paste_kernel(out, alpha, pasted)
    want = alpha[..., None] * out * 255 + (1 - alpha[..., None]) * frame
    assert np.abs(pasted.astype(float) - want).max() <= 0.5 + 1e-3  # rounded to nearest


@pytest.mark.parametrize("shape", [(6, 5), (3, 5)])  # (3, 5): a tile row with no pixel
def test_the_blend_by_tile_rows_is_the_definition(shape):
    from facedetail.synthesis import _masks
    from facedetail.synthesis.synthesizer import _blend_rows

    rng = np.random.default_rng(11)
    n_regions, n, grid = 3, 5, 4
    labels = rng.integers(0, n_regions, (grid, grid))
    grid_ = _masks._band_grid(_masks.region_tile_masks(labels, 1.0), (12, 10), shape, grid)
    stacks = rng.random((2, n, *shape)).astype(np.float32)
    w = rng.dirichlet(np.ones(n), size=n_regions)
    w[2, [0, 3]] = 0.0  # sparse weights
    blend = np.array([True, False, True])
    ref = np.zeros((2, *shape))
    for b in range(2):
        for r in np.flatnonzero(blend):
            ref[b] += grid_.dense[r] * np.tensordot(w[r], stacks[b], axes=1)
    np.testing.assert_allclose(_blend_rows(stacks, grid_, blend, w), ref, rtol=1e-5, atol=1e-6)
    serial = _blend_rows(stacks, grid_, blend, w, parallel=False)
    np.testing.assert_array_equal(serial, _blend_rows(stacks, grid_, blend, w))


@pytest.mark.parametrize("group", [0, 1])
def test_the_six_plane_gather_is_the_generic_one_bit_for_bit(group):
    """The interleaved full-resolution gather against the generic kernel and a numpy sum."""
    from facedetail.synthesis import _kernels

    rng = np.random.default_rng(12 + group)
    n, h, w, r, g = 5, 9, 11, 3, 4
    planes = rng.standard_normal((6, n, h, w)).astype(np.float32)
    index = rng.integers(0, r, (3, h, w)).astype(np.int32)
    weight = rng.random((3, h, w)).astype(np.float32)
    weight[2, :4] = 0.0  # pixels of two regions only
    weight[1:, :, :2] = 0.0  # and of one
    weight[:, 0, 0] = 0.0  # and of none
    first = rng.integers(0, n, (2, r, g, g)).astype(np.int32)
    second = rng.integers(0, n, (2, r, g, g)).astype(np.int32)
    fade = rng.choice([0.0, 0.25, 0.5], (2, r, g, g)).astype(np.float32)
    tile_row = (np.arange(h) * g // h).astype(np.int32)
    tile_col = (np.arange(w) * g // w).astype(np.int32)
    skip = np.array([False, True, False])
    args = (index, weight, tile_row, tile_col, first, second, fade, skip)
    generic, six = np.empty((6, h, w), np.float32), np.empty((6, h, w), np.float32)
    _kernels._gather_bands_kernel(planes, np.full(6, group), *args, generic)
    _kernels._gather_six_kernel(
        np.ascontiguousarray(planes.transpose(1, 2, 3, 0)), group, *args, six
    )
    np.testing.assert_array_equal(six, generic)
    ref = np.zeros((6, h, w))
    for j in range(3):
        for y in range(h):
            for x in range(w):
                rr, ty, tx = index[j, y, x], tile_row[y], tile_col[x]
                if weight[j, y, x] == 0 or weight[: j + 1, y, x].min() == 0 or skip[rr]:
                    continue
                a = fade[group, rr, ty, tx]
                v = planes[:, first[group, rr, ty, tx], y, x]
                u = planes[:, second[group, rr, ty, tx], y, x]
                ref[:, y, x] += weight[j, y, x] * ((1 - a) * v + a * u)
    np.testing.assert_allclose(six, ref, rtol=1e-5, atol=1e-6)
    assert np.abs(ref).max() > 0.5 and (ref == 0).any()


def test_the_serial_blend_kernel_is_the_parallel_one():
    from facedetail.synthesis import _kernels

    rng = np.random.default_rng(11)
    stack = rng.random((5, 9, 7)).astype(np.float32)
    index = rng.integers(0, 3, (2, 9, 7)).astype(np.int32)
    weight = rng.random((2, 9, 7)).astype(np.float32)
    weight[1, :3] = 0.0  # pixels covered by one region only
    w = rng.dirichlet(np.ones(5), size=3)
    skip = np.array([False, True, False])
    out = [np.empty((9, 7), np.float32) for _ in range(2)]
    _kernels._blend_kernel(stack, index, weight, w, skip, out[0])
    _kernels._blend_kernel_serial(stack, index, weight, w, skip, out[1])
    np.testing.assert_array_equal(out[0], out[1])
    ref = np.zeros((9, 7))
    for j in range(2):
        for y in range(9):
            for x in range(7):
                r = index[j, y, x]
                if weight[j, y, x] > 0 and not skip[r] and (j == 0 or weight[0, y, x] > 0):
                    ref[y, x] += weight[j, y, x] * (w[r] @ stack[:, y, x])
    np.testing.assert_allclose(out[1], ref, rtol=1e-5, atol=1e-6)


# ------------------------------------------------------------------ the warp
def test_a_face_near_one_prototype_costs_one_collapse_not_one_a_region(syn, monkeypatch):
    # Every region enhanced from prototype p: the cached sum is p's high bands collapsed
    # (the masks sum to one), equal to the regions' images summed to float rounding.
    synth = Synthesizer(syn.model)  # its own caches
    made = []
    real = Synthesizer._enhanced
    monkeypatch.setattr(
        Synthesizer, "_enhanced", lambda self, r, p: made.append((r, p)) or real(self, r, p)
    )
    regions = np.arange(synth.n_regions)
    for p in (0, 2):
        got = synth._enhanced_sum(regions, np.full(synth.n_regions, p))
        assert made == []  # no region's own image was made
        want = sum(real(synth, int(r), p) for r in regions)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    mixed = np.zeros(synth.n_regions, np.int64)
    mixed[1] = 2
    synth._enhanced_sum(regions, mixed)  # two prototypes: the regions' images, as before
    assert len(made) == synth.n_regions


def test_the_default_warp_reaches_every_target_point(synth, syn):
    model = syn.model
    # A prototype's own shape, on whole pixels: the map at a vertex's pixel is its affine
    # value there, exactly.
    target = np.round(model.canvas_points[3])
    h, w = model.canvas_shape
    inside = ((target >= 0) & (target <= [w - 1, h - 1])).all(axis=1)
    # Closed lips put inner-lip triangles on one line: there the map is ambiguous (the
    # reference's lip gap folds to nothing), so their vertices are left out.
    tri = synth._arrays.mesh.triangles
    v = synth._arrays.mesh.vertices(target)
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    flat = ((b - a)[:, 0] * (c - a)[:, 1] - (c - a)[:, 0] * (b - a)[:, 1]) == 0
    on_a_line = np.unique(tri[flat])
    inside[on_a_line[on_a_line < len(target)]] = False
    assert inside.sum() > 50
    tx, ty = target[inside].astype(int).T
    src = synth.warp_map(target)
    np.testing.assert_allclose(src[ty, tx], model.reference[inside], atol=1e-3)
    # The thesis's field warp is smooth between the lines, so it does not reach them.
    field = synth.replace(warp="beier_neely", warp_step=1).warp_map(target)
    assert np.abs(field[ty, tx] - model.reference[inside]).max() > 0.05


@pytest.mark.parametrize("shape", [(40, 30), (5, 4)])  # (5, 4): windows widened, overlapping
def test_the_tile_sigma_kernel_is_tile_sigma(shape):
    from facedetail.statistics import band_tile_windows, tile_sigma
    from facedetail.synthesis import _kernels

    band = np.random.default_rng(5).normal(size=shape).astype(np.float32)
    rows, cols = band_tile_windows((40, 30), shape, 8)
    out = np.empty((8, 8), np.float32)
    _kernels._tile_sigma_kernel(band, rows, cols, out)
    np.testing.assert_allclose(out, tile_sigma([band], (40, 30), 8)[0], rtol=1e-5, atol=1e-7)


def test_the_eq10_sigma_kernel_is_the_dense_contraction():
    from facedetail.synthesis import _kernels

    rng = np.random.default_rng(11)
    weights = rng.random((4, 5)).astype(np.float32)
    weights[rng.random((4, 5)) < 0.6] = 0.0  # a few prototypes per region
    weights[:, 2] = 0.0  # one no region uses
    masks = rng.random((4, 12)).astype(np.float32)
    sigma = rng.random((5, 3, 12)).astype(np.float32)
    out = np.full((3, 12), np.nan, np.float32)
    _kernels._eq10_sigma_kernel(weights, masks, sigma, out)
    want = np.einsum("rk,rn,nfk->fk", masks, weights, sigma)
    np.testing.assert_allclose(out, want, rtol=1e-5)
    _kernels._eq10_sigma_kernel(np.zeros_like(weights), masks, sigma, out)
    assert not out.any()


def test_blend_with_one_weight_vector_is_the_weighted_average(synth, syn):
    model = syn.model
    w = np.random.default_rng(2).dirichlet(np.ones(model.n_prototypes))
    sel = synth.select(np.repeat(w[None], model.n_regions, 0), "blend")
    canvas = synth.canvas(sel)
    average = np.tensordot(w, model.images.astype(np.float64), axes=1)
    np.testing.assert_allclose(canvas[..., 0], average[..., 0], atol=2e-5)
    # Chroma is blended at half resolution (as 4:2:0 video stores it).
    assert np.abs(canvas[..., 1:] - average[..., 1:]).mean() < 5e-3


def _fast_equals_reference(synth, n_prototypes, n_regions, mode, seed=3):
    rng = np.random.default_rng(seed)
    w = rng.dirichlet(np.ones(n_prototypes) * 0.3, size=n_regions)
    if mode == "blend":
        w[:] = w[0]
    sel = synth.select(w, mode)
    reference = synth.pyramid.collapse(synthesize_bands_reference(synth, sel))
    np.testing.assert_allclose(synth.canvas(sel)[..., 0], reference, atol=5e-5)
    # ... with and without the pre-collapsed enhance regions, and under cross-fades.
    exact = synth.canvas(sel, precollapse=False)
    np.testing.assert_allclose(exact[..., 0], reference, atol=5e-5)
    np.testing.assert_allclose(synth.canvas(sel)[..., 1:], exact[..., 1:], atol=5e-5)
    sel.second = (sel.first + 1) % n_prototypes
    sel.fade[:] = 0.25
    reference = synth.pyramid.collapse(synthesize_bands_reference(synth, sel))
    np.testing.assert_allclose(synth.canvas(sel)[..., 0], reference, atol=5e-5)


@pytest.mark.parametrize("mode", ["enhance", "stats", "auto", "matched", "regional_blend", "blend"])
def test_fast_path_equals_the_reference_path(synth, syn, mode):
    _fast_equals_reference(synth, syn.model.n_prototypes, syn.model.n_regions, mode)


@pytest.mark.parametrize("group", ["level", "band"])
@pytest.mark.parametrize("mode", ["stats", "auto"])
def test_fast_path_equals_the_reference_path_when_bands_choose_apart(synth, syn, group, mode):
    # Every group its own prototypes per tile (a level's four bands choose apart under
    # "band", levels apart under "level"): the fast path gathers steered sums only where a
    # level's bands share their choice, and must still be the definition.
    n = syn.model.n_prototypes
    grouped = synth.replace(stats_group=group)
    rng = np.random.default_rng(11)
    w = rng.dirichlet(np.ones(n) * 0.3, size=syn.model.n_regions)
    sel = grouped.select(w, mode)
    sel.first = rng.integers(0, n, sel.first.shape).astype(sel.first.dtype)
    sel.second = rng.integers(0, n, sel.first.shape).astype(sel.first.dtype)
    sel.fade = rng.choice([0.0, 0.25, 0.5], sel.first.shape).astype(np.float32)
    reference = grouped.pyramid.collapse(synthesize_bands_reference(grouped, sel))
    np.testing.assert_allclose(grouped.canvas(sel)[..., 0], reference, atol=5e-5)


def test_auto_follows_its_threshold(synth, syn):
    n, r = syn.model.n_prototypes, syn.model.n_regions
    w = np.full((r, n), 1.0 / n)
    w[0] = 0.0
    w[0, 2] = 1.0
    w[1] = 0.0
    w[1, [0, 4]] = [0.7, 0.3]
    modes = synth.select(w, "auto").modes
    assert modes[0] == "enhance" and modes[1] == "enhance" and set(modes[2:]) == {"stats"}
    assert synth.replace(auto_threshold=0.8).select(w, "auto").modes[:2] == ["enhance", "stats"]


def test_matched_reaches_the_target_sigma(synth, syn):
    model = syn.model
    w = np.random.default_rng(4).dirichlet(np.ones(model.n_prototypes), size=model.n_regions)
    sel = synth.select(w, "matched")
    blended = synthesize_bands_reference(synth, synth.select(w, "regional_blend"))
    matched = synthesize_bands_reference(synth, sel)
    grid, face, canvas = model.config.grid, model.tile_face, model.canvas_shape
    before = tile_sigma(blended[:4], canvas, grid)[:, face].mean()
    after = tile_sigma(matched[:4], canvas, grid)[:, face].mean()
    regional = np.einsum("rgk,rn->ngk", synth.tile_masks, w)
    target = np.einsum("ngk,nfgk->fgk", regional, model.sigma)[:4][:, face].mean()
    assert before < 0.9 * target  # blending loses σ...
    assert abs(after - target) < 0.15 * target  # ...the gain brings it back
    np.testing.assert_allclose(matched[-1], blended[-1])  # L3 untouched


# ------------------------------------------------- a prototype gives itself back
@pytest.mark.parametrize("mode", ["blend", "nearest"])
def test_a_prototypes_own_points_give_it_back_whole_face(synth, syn, mode):
    """Whole-face eq 12 on 136 coordinates is unique: weight 1 on the prototype, so
    the canvas is the prototype (luma to 1e-5; chroma through its half resolution)
    and the frame is the prototype's canvas rendered (0.5 levels mean: the chroma's
    half resolution, which moves colour edges by up to ~20 levels on 5% of pixels)."""
    model = syn.model
    for i in range(1, model.n_prototypes):
        target = synth.canvas_points(model.points[i])
        frame, sel = synth.synthesize(model.points[i], mode)
        np.testing.assert_allclose(
            sel.weights, np.eye(model.n_prototypes)[[i] * len(sel.weights)], atol=1e-4
        )
        canvas = synth.canvas(sel)
        np.testing.assert_allclose(canvas[..., 0], model.images[i][..., 0], atol=1e-5)
        assert np.abs(canvas[..., 1:] - model.images[i][..., 1:]).mean() < 5e-3
        own = synth.render(model.images[i], target)
        difference = np.abs(frame.astype(int) - own)
        assert difference.mean() < 0.5 and (difference > 2).mean() < 0.05


def test_a_prototypes_own_points_give_it_back_enhance(synth, syn):
    """Per region, eq 12 reproduces the prototype's points exactly (miss < 1e-3 px).
    Where other prototypes have the same points in a region, its weights are shared
    among them and enhance may take another's texture: so the canvas is the prototype
    to 0.005 mean luma where the region's weight is on it (>= 0.99), 0.025 over the face
    (measured: at most 0.0032 and 0.0156)."""
    model = syn.model
    full = synth.grids[model.canvas_shape].dense
    for i in range(1, model.n_prototypes):
        w, miss = synth.weights(synth.canvas_points(model.points[i]))
        assert miss.max() < 1e-3
        own = w[:, i] >= 0.99
        assert own.any()
        error = np.abs(synth.canvas(synth.select(w, "enhance"))[..., 0] - model.images[i][..., 0])
        inside = (full[own].sum(axis=0) > 0.999) & model.face_mask
        assert error[model.face_mask].mean() < 0.025
        assert error[inside].mean() < 0.005


# ---------------------------------------------------------------- target checks
def test_bad_target_points_and_the_clamp_warning(synth, syn):
    points = syn.points[5]
    with pytest.raises(InputError, match="target has 41 control points, the model 68"):
        synth.synthesize(points[:41])
    bad = points.copy()
    bad[12, 1] = np.nan
    with pytest.raises(InputError, match="target control point 12 is not a number"):
        synth.synthesize(bad)
    track = syn.points[3:7].copy()  # a drive's points in one call, as the plan makes them
    np.testing.assert_allclose(
        synth.canvas_points(track),
        [synth.canvas_points(p) for p in track],
        rtol=0,
        atol=1e-9,
    )
    track[2, 30, 0] = np.inf
    with pytest.raises(InputError, match="target control point 30 of frame 2 is not a number"):
        synth.canvas_points(track)
    with pytest.raises(InputError, match="target has 41 control points, the model 68"):
        synth.canvas_points(track[:, :41])
    with pytest.raises(InputError, match=r"target points have shape \(4, 68, 3\)"):
        synth.canvas_points(np.zeros((4, 68, 3)))
    with pytest.raises(InputError, match=r"target points have shape \(4, 68, 2\): one frame"):
        synth.synthesize(track)  # a drive's points: canvas_points takes them, synthesize not
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        synth.synthesize(points, "enhance")  # a frame of the clip: no warning
    far = points.copy()
    far[48:68] += np.array([0.0, 40.0])  # the mouth 40 px below the chin
    target = synth.canvas_points(far)
    found = synth.check_span(synth.weights(target)[1], target)
    assert found.clamped.any() and not found.clamped.all()
    with pytest.warns(ClampWarning) as caught:
        frame, sel = synth.synthesize(far, "enhance")
    (message,) = [str(c.message) for c in caught]
    assert message.startswith("target points lie outside what the prototypes span")
    assert f"regions {', '.join(map(str, found.regions))} " in message
    assert (sel.weights >= 0).all() and np.allclose(sel.weights.sum(1), 1)
    assert frame.dtype == np.uint8


# --------------------------------------------------- settings, sharing, threads
@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        ({"auto_threshold": 1.5}, r"--auto-threshold must be in \[0, 1\], got 1.5"),
        ({"auto_threshold": float("nan")}, r"--auto-threshold must be in \[0, 1\], got nan"),
        ({"min_points": 0}, "--min-points must be an integer of at least 1"),
        ({"min_points": 2.5}, "--min-points must be an integer of at least 1"),
        ({"warp_step": 0}, "--warp-step must be an integer from 1 to 16, got 0"),
        ({"warp_step": 17}, "--warp-step must be an integer from 1 to 16, got 17"),
        ({"warp_step": 2.0}, "--warp-step must be an integer from 1 to 16, got 2.0"),
        ({"interpolation": "cubic"}, "interpolation must be one of bicubic, lanczos, bilinear"),
        ({"warp": "tps"}, "warp must be one of piecewise_affine, beier_neely, got .tps."),
        ({"colour": "rgb"}, "colour must be one of blend, select, got .rgb."),
        ({"stats_group": "region"}, "stats_group must be one of tile, level, band"),
        ({"feather": -1.0}, "feather must be a finite number >= 0"),
        ({"feather": float("inf")}, "feather must be a finite number >= 0"),
        ({"cache_mb": 0.0}, "cache_mb must be a finite number > 0"),
        ({"max_gain": 0.5}, "max_gain must be a finite number >= 1"),
        ({"max_gain": float("nan")}, "max_gain must be a finite number >= 1"),
    ],
)
def test_bad_settings_are_refused_before_any_work(change, pattern):
    with pytest.raises(InputError, match=pattern):
        SynthesisSettings(**change).validate()
    with pytest.raises(InputError, match=pattern):
        Synthesizer(None, **change)  # refused before the model is touched


def test_settings_are_frozen_and_replace_shares_the_arrays(synth, syn):
    assert synth.settings == SynthesisSettings()
    for name in ("auto_threshold", "warp_step", "model", "stacks", "settings"):
        with pytest.raises(AttributeError):
            setattr(synth, name, None)
    with pytest.raises(AttributeError):
        synth.anything = 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        synth.settings.auto_threshold = 0.1
    other = synth.replace(auto_threshold=0.9, warp_step=1)
    assert other.settings == SynthesisSettings(auto_threshold=0.9, warp_step=1)
    assert synth.auto_threshold == 0.6 and synth.warp_step == 3  # unchanged
    assert other.stacks is synth.stacks and other.grids is synth.grids
    assert other.model is synth.model
    assert synth.replace(feather=0.5).grids is not synth.grids
    assert pickle.loads(pickle.dumps(synth.settings)) == synth.settings
    with pytest.raises(InputError, match="--warp-step"):
        synth.replace(warp_step=0)


def test_one_synthesizer_serves_four_threads(syn):
    """The same images from 4 threads at once as one after the other (cache shared)."""
    jobs = [(k, mode) for k in (3, 11, 23, 37, 41, 52) for mode in ("enhance", "auto", "stats")]
    sequential = Synthesizer(syn.model, cache_mb=1.0)  # a small cache: evictions as well
    expected = [sequential.synthesize(syn.points[k], mode)[0] for k, mode in jobs]
    shared = Synthesizer(syn.model, cache_mb=1.0)
    results: list = [None] * len(jobs)
    start = threading.Barrier(4)

    def work(worker: int) -> None:
        start.wait()
        for j in range(worker, len(jobs), 4):
            k, mode = jobs[j]
            results[j] = shared.synthesize(syn.points[k], mode)[0]

    threads = [threading.Thread(target=work, args=(w,)) for w in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not any(t.is_alive() for t in threads)
    for got, want in zip(results, expected, strict=True):
        np.testing.assert_array_equal(got, want)


# ------------------------------------------------------------ on a real clip
def test_fast_path_equals_the_reference_path_on_a_real_model(real_synth, small_model):
    _fast_equals_reference(real_synth, small_model.n_prototypes, small_model.n_regions, "auto")


def test_synthesize_a_real_frame(real_synth, small_model, short_track):
    points, _ = short_track
    frame, sel = real_synth.synthesize(points[5], "auto")
    assert frame.shape == small_model.neutral_frame.shape and frame.dtype == np.uint8
    x0, y0, w, h = small_model.box
    outside = np.ones(frame.shape[:2], bool)
    outside[y0 : y0 + h, x0 : x0 + w] = False
    np.testing.assert_array_equal(frame[outside], small_model.neutral_frame[outside])
    assert sel.residual.max() < 10


def test_far_points_on_a_real_model_clamp_with_a_warning(real_synth, short_track):
    far = short_track[0][0].copy()
    far[48:68] += np.array([0.0, 80.0])  # the mouth 80 px below the chin
    with pytest.warns(ClampWarning, match="clamped to the simplex in regions"):
        _, sel = real_synth.synthesize(far, "enhance")
    assert (sel.weights >= 0).all() and np.allclose(sel.weights.sum(1), 1)


def test_stage_times_name_where_a_frame_goes(synth, syn):
    times: dict[str, float] = {}
    synth.synthesize(syn.points[1], "auto", times=times)
    assert {"weights", "selection", "low band", "collapse", "colour", "compose"} <= set(times)
    assert {"warp map", "remap", "paste"} <= set(times)
    assert all(v >= 0 for v in times.values())
    times.clear()
    synth.synthesize(syn.points[1], "blend", times=times)
    assert "image blend" in times and "collapse" not in times


# ----------------------------------------------------------------- the colour
@pytest.mark.parametrize("mode", ["enhance", "stats", "auto", "matched", "regional_blend", "blend"])
def test_selected_colour_is_its_definition(synth, syn, mode):
    from facedetail.synthesis._reference import synthesize_colour_reference

    chosen = synth.replace(colour="select")
    rng = np.random.default_rng(11)
    w = rng.dirichlet(np.ones(syn.model.n_prototypes) * 0.3, size=syn.model.n_regions)
    if mode == "blend":
        w[:] = w[0]
    sel = chosen.select(w, mode)
    reference = synthesize_colour_reference(chosen, sel)
    np.testing.assert_allclose(
        np.moveaxis(chosen.canvas(sel)[..., 1:], -1, 0), reference, atol=5e-5
    )
    sel.second = (sel.first + 1) % syn.model.n_prototypes
    sel.fade[:] = 0.25
    reference = synthesize_colour_reference(chosen, sel)
    np.testing.assert_allclose(
        np.moveaxis(chosen.canvas(sel)[..., 1:], -1, 0), reference, atol=5e-5
    )


def test_selected_colour_gives_a_prototype_back_whole(synth, syn):
    # One prototype's weight 1 everywhere: its own chroma, at full resolution.
    chosen = synth.replace(colour="select")
    w = np.zeros((syn.model.n_regions, syn.model.n_prototypes))
    w[:, 3] = 1.0
    canvas = chosen.canvas(chosen.select(w, "enhance"))
    np.testing.assert_allclose(canvas[..., 1:], syn.model.images[3, ..., 1:], atol=1e-4)
    # Blended colour is blurred by its half resolution.
    blurred = synth.canvas(synth.select(w, "enhance"))
    assert np.abs(blurred[..., 1:] - syn.model.images[3, ..., 1:]).max() > 1e-3


def test_closed_target_lids_and_lips_show_nothing_from_between_them(synth, syn):
    # The default warp carries the lids' and lips' skin onto a closed target: no output
    # pixel is taken from inside the reference's eye or mouth opening.
    from matplotlib.path import Path as Polygon

    model = syn.model
    target = model.reference.copy()
    for upper, lower in ((37, 41), (38, 40), (61, 67), (62, 66), (63, 65)):
        target[[upper, lower]] = (target[upper] + target[lower]) / 2
    src = synth.warp_map(target).reshape(-1, 2)
    field = synth.replace(warp="beier_neely").warp_map(target).reshape(-1, 2)
    for outline in (range(36, 42), range(60, 68)):
        ring = model.reference[list(outline)]
        centre = ring.mean(axis=0)
        inner = Polygon(centre + 0.6 * (ring - centre))  # well inside the opening
        assert inner.contains_points(centre[None])[0]
        assert not inner.contains_points(src).any()
        assert inner.contains_points(field).any()  # the thesis's field warp leaves some
