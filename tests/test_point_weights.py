"""Point weights in eq 12-15: a point of weight k counts as k copies of itself."""

import numpy as np
import pytest

from facedetail.synthesis.weights import (
    FrameWeights,
    clip_weights,
    frame_weights,
    simplex_least_squares,
)

RNG = np.random.default_rng(7)
PROTOS = RNG.normal(size=(5, 9, 2)) * 10
TARGET = RNG.normal(size=(9, 2)) * 10
SETS = [np.arange(9), np.array([0, 2, 4, 6, 8])]
WEIGHTS = np.array([1, 1, 2, 1, 3, 1, 1, 1, 1], float)


def test_every_path_agrees_and_weight_k_is_k_copies():
    w_frame, miss = frame_weights(PROTOS, SETS, TARGET, WEIGHTS)
    w_fixed, miss_fixed = FrameWeights(PROTOS, SETS, WEIGHTS)(TARGET)
    w_clip, _ = clip_weights(PROTOS, SETS, TARGET[None], 0.0, point_weights=WEIGHTS)
    np.testing.assert_array_equal(w_frame, w_fixed)
    np.testing.assert_array_equal(w_frame, w_clip[0])
    np.testing.assert_allclose(miss, miss_fixed)
    # point 2 twice and point 4 three times, unweighted
    copies = [0, 1, 2, 2, 3, 4, 4, 4, 5, 6, 7, 8]
    a = PROTOS[:, copies].reshape(5, -1).T
    np.testing.assert_allclose(w_frame[0], simplex_least_squares(a, TARGET[copies].ravel()),
                               atol=1e-9)  # fmt: skip
    # the reported miss stays the plain RMS distance over the set's points
    blend = np.einsum("n,npk->pk", w_frame[0], PROTOS)
    np.testing.assert_allclose(miss[0], np.sqrt(((blend - TARGET) ** 2).sum(1).mean()))
    # with λ > 0 the temporal solve uses the same weights (a tiny λ: nearly eq 12)
    w_t, _ = clip_weights(PROTOS, SETS, np.stack([TARGET] * 2), 1e-9, point_weights=WEIGHTS)
    np.testing.assert_allclose(w_t[0], w_frame, atol=1e-5)


def test_a_heavy_point_draws_the_blend_to_it():
    protos = np.zeros((2, 3, 2))
    protos[1, :, 0] = 1.0  # prototype 1: every point 1 px to the right
    target = np.zeros((3, 2))
    target[0, 0] = 1.0  # only point 0 moved
    plain, _ = FrameWeights(protos, [np.arange(3)])(target)
    heavy, _ = FrameWeights(protos, [np.arange(3)], np.array([8.0, 1, 1]))(target)
    assert plain[0, 1] == pytest.approx(1 / 3) and heavy[0, 1] == pytest.approx(0.8)
    np.testing.assert_array_equal(
        FrameWeights(protos, [np.arange(3)], np.ones(3))(target)[0], plain
    )


@pytest.mark.parametrize("bad", [np.ones(8), np.r_[np.ones(8), 0.0], np.r_[np.ones(8), np.nan]])
def test_bad_point_weights_are_refused(bad):
    with pytest.raises(ValueError, match="point_weights must be 9 positive numbers"):
        FrameWeights(PROTOS, SETS, bad)
