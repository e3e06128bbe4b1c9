import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from facedetail.regions import (
    face_tiles,
    merge_isolated,
    segment_regions,
    tile_correlation,
    tile_means,
    within_correlation,
)


def test_tile_means_match_a_direct_computation():
    field = np.random.default_rng(0).random((3, 70, 50, 2))
    means = tile_means(field, 8)
    rows = np.linspace(0, 70, 9).round().astype(int)
    cols = np.linspace(0, 50, 9).round().astype(int)
    direct = field[:, rows[2] : rows[3], cols[5] : cols[6]].mean(axis=(1, 2))
    np.testing.assert_allclose(means[:, 2, 5], direct)
    assert means.shape == (3, 8, 8, 2)


def test_face_tiles_threshold():
    mask = np.zeros((64, 64), bool)
    mask[:, :32] = True
    tiles = face_tiles(mask, 4)
    assert tiles[:, :2].all() and not tiles[:, 2:].any()


def test_a_static_tile_gives_no_nan():
    rng = np.random.default_rng(1)
    motion = rng.normal(size=(5, 10, 2))
    motion[2] = 0.7  # does not move
    for mode in ("stacked", "x", "y", "mean"):
        corr = tile_correlation(motion, mode)
        assert np.isfinite(corr).all()
        assert corr[2, 2] == 1.0
        assert np.all(corr[2, [0, 1, 3, 4]] == 0.0)
    with pytest.raises(ValueError, match="correlation mode must be one of"):
        tile_correlation(motion, "magnitude")


def test_stacked_correlation_is_pearson_of_the_stacked_centred_series():
    rng = np.random.default_rng(2)
    motion = rng.normal(size=(2, 12, 2))
    a = (motion[0] - motion[0].mean(axis=0)).ravel()
    b = (motion[1] - motion[1].mean(axis=0)).ravel()
    expected = a @ b / np.linalg.norm(a) / np.linalg.norm(b)
    assert tile_correlation(motion)[0, 1] == pytest.approx(expected)


def _block_motion(seed=3, noise=0.05):
    """A 12x12 face in three vertical bands, each band moving with its own series."""
    rng = np.random.default_rng(seed)
    grid = np.zeros((12, 12), int)
    grid[:, 4:8] = 1
    grid[:, 8:] = 2
    series = rng.normal(size=(3, 20, 2))
    motion = series[grid.ravel()] + rng.normal(0, noise, (144, 20, 2))
    return grid, motion


def test_normalized_cuts_recover_regions_that_move_together():
    truth, motion = _block_motion()
    face = np.ones((12, 12), bool)
    result = segment_regions(tile_correlation(motion), face, max_regions=8)
    assert result.n_regions == 3
    assert adjusted_rand_score(truth.ravel(), result.labels.ravel()) > 0.99
    assert result.within.min() > 0.9
    # Deterministic.
    again = segment_regions(tile_correlation(motion), face, max_regions=8)
    np.testing.assert_array_equal(result.labels, again.labels)


def test_eq5_trades_region_count_against_correlation():
    _truth, motion = _block_motion()
    face = np.ones((12, 12), bool)
    cheap = segment_regions(tile_correlation(motion), face, k1=0.0, max_regions=8)
    costly = segment_regions(tile_correlation(motion), face, k1=1.0, max_regions=8)
    assert costly.n_regions == 2
    assert cheap.n_regions >= 3
    scores = 1.0 * costly.candidates + 0.5 * (1 - costly.mean_within)
    np.testing.assert_allclose(costly.scores, scores)


def test_isolated_pieces_join_their_neighbour():
    labels = np.zeros((6, 6), int)
    labels[:, 3:] = 1
    labels[1, 1] = 1  # an island of region 1 inside region 0
    labels[0, 0] = -1  # outside the face
    merged = merge_isolated(labels)
    assert merged[1, 1] == merged[2, 2]
    assert merged[0, 0] == -1
    assert len(np.unique(merged[merged >= 0])) == 2


def test_within_correlation_excludes_the_tile_itself():
    corr = np.array([[1.0, 0.5, 0.1], [0.5, 1.0, 0.3], [0.1, 0.3, 1.0]])
    out = within_correlation(corr, np.array([0, 0, 1]))
    np.testing.assert_allclose(out, [0.5, 0.5, 1.0])
