"""composite: moving a frame by a head pose without holes, and driver | result."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from facedetail.composite import IDENTITY, hole_fraction, posed, side_by_side


def _frame(h: int = 60, w: int = 80, seed: int = 0) -> np.ndarray:
    """A smooth, textured frame with no black pixel (values 60..200)."""
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.uniform(0, 1, (h, w, 3)).astype(np.float32), (0, 0), 2.0)
    noise = (noise - noise.min()) / (noise.max() - noise.min())
    return (60 + 140 * noise).astype(np.uint8)


def test_identity_changes_no_pixel():
    img = _frame()
    out = posed(img, IDENTITY)
    assert np.array_equal(out, img) and out is not img


@pytest.mark.parametrize("fill", ["blur", "reflect"])
def test_integer_shift_moves_the_interior_exactly(fill):
    img = _frame()
    m = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, 3.0]])
    out = posed(img, m, fill)
    # Away from the uncovered strip (and the blur's feather), every pixel moved by (5, 3).
    assert np.array_equal(out[3 + 8 :, 5 + 8 :], img[8:-3, 8:-5])


@pytest.mark.parametrize("fill", ["blur", "reflect"])
def test_no_holes_where_a_constant_border_would_leave_them(fill):
    img = _frame()
    h, w = img.shape[:2]
    m = cv2.getRotationMatrix2D((w / 2, h / 2), 8.0, 0.9)  # turn and shrink: holes all round
    m[:, 2] += (4.0, -3.0)
    black = cv2.warpAffine(img, m, (w, h), borderValue=(0, 0, 0))
    hole = (black == 0).all(axis=2)
    assert hole.mean() > 0.1  # the test means something: a fill is needed
    out = posed(img, m, fill)
    assert out.shape == img.shape
    # The fill comes from the frame: no black pixel, and it looks like the frame.
    assert out[hole].min() >= 60
    assert abs(out[hole].mean() - img.mean()) < 20


def test_the_blurred_fill_shows_the_edge_not_what_lies_inside_it():
    # A dark band 10-20 px below the top edge (hair above a forehead), the frame moved down
    # by 40 px: a mirror at the edge brings the band into the uncovered strip, the extended
    # edge does not.
    img = np.full((120, 80, 3), 200, np.uint8)
    img[10:20] = 30
    down = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 40.0]])
    mirrored = posed(img, down, "reflect")
    assert mirrored[21:31].max() <= 30  # the band (source rows 19..10), mirrored into the strip
    blurred = posed(img, down, "blur")
    assert blurred[:25].min() >= 190  # the edge's grey; the moved band starts at row 50
    np.testing.assert_array_equal(blurred[60:], img[20:-40])


def test_hole_fraction_counts_the_uncovered_pixels():
    assert hole_fraction(IDENTITY, (10, 10)) == 0.0
    assert hole_fraction(np.array([[1.0, 0, 2], [0, 1.0, 0]]), (10, 10)) == pytest.approx(0.2)
    img = np.full((40, 50, 3), 255, np.uint8)
    m = cv2.getRotationMatrix2D((25, 20), 10.0, 0.95)
    black = cv2.warpAffine(img, m, (50, 40), flags=cv2.INTER_LINEAR, borderValue=(0, 0, 0))
    reference = float((black < 255).any(axis=2).mean())  # any share of the fill colour
    assert hole_fraction(m, (40, 50)) == pytest.approx(reference, abs=0.02)


def test_bad_similarity_is_refused():
    with pytest.raises(ValueError, match="2x3"):
        posed(_frame(), np.eye(3))
    with pytest.raises(ValueError, match="not a number"):
        posed(_frame(), np.full((2, 3), np.nan))
    with pytest.raises(ValueError, match="fill"):
        posed(_frame(), np.array([[1.0, 0, 1], [0, 1.0, 0]]), "mirror")


def test_side_by_side_puts_the_resized_driver_on_the_left():
    driver = _frame(120, 90, seed=1)
    result = _frame(60, 80, seed=2)
    both = side_by_side(driver, result)
    assert both.shape == (60, 45 + 80, 3)
    expected = cv2.resize(driver, (45, 60), interpolation=cv2.INTER_AREA)
    assert np.array_equal(both[:, :45], expected)
    assert np.array_equal(both[:, 45:], result)
    # Enlarging interpolates; the same height passes the driver through unchanged.
    small = _frame(30, 20, seed=3)
    assert np.array_equal(
        side_by_side(small, result)[:, :40],
        cv2.resize(small, (40, 60), interpolation=cv2.INTER_LINEAR),
    )
    same = _frame(60, 30, seed=4)
    assert np.array_equal(side_by_side(same, result)[:, :30], same)
