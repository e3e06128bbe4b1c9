"""The measuring helpers of benchmarks/ (warps that interpolate, similarity fit, features)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
independent = pytest.importorskip("independent")


def test_similarity_fit_recovers_a_known_one():
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 100, (478, 2))
    c, s = np.cos(0.3), np.sin(0.3)
    q = 1.2 * p @ np.array([[c, -s], [s, c]]).T + [5.0, -7.0]
    assert independent.landmark_error(p, q) < 1e-9
    assert independent.landmark_error(p, q, "stable") < 1e-9


def test_features_of_a_drawn_face():
    lm = np.zeros((478, 2))
    for eye, cx in ((independent.RIGHT_EYE, 30.0), (independent.LEFT_EYE, 70.0)):
        lm[list(eye["corners"])] = [[cx - 8, 50], [cx + 8, 50]]
        lm[list(eye["upper"])] = [cx, 47]
        lm[list(eye["lower"])] = [cx, 53]
    lm[list(independent.RIGHT_BROW)] = [30, 40]
    lm[list(independent.LEFT_BROW)] = [70, 38]
    lm[list(independent.INNER_UPPER_LIP)] = [50, 80]
    lm[list(independent.INNER_LOWER_LIP)] = [50, 84]
    lm[10] = [50, 20]
    f = independent.features(lm)
    assert f["mouth"] == pytest.approx(4 / 40)
    assert f["eye_right"] == pytest.approx(6 / 40) and f["eye_left"] == pytest.approx(6 / 40)
    assert f["brow_right"] == pytest.approx(10 / 40)
    assert f["brow_left"] == pytest.approx(12 / 40)


def test_lid_gaps_read_a_shut_eye_shut_where_the_distances_read_it_open():
    lm = np.zeros((478, 2))
    lm[10] = [50, 20]
    for eye, cx in ((independent.RIGHT_EYE, 30.0), (independent.LEFT_EYE, 70.0)):
        lm[list(eye["corners"])] = [[cx - 8, 50], [cx + 8, 50]]
        lm[list(eye["upper"])] = [[cx - 4, 47], [cx, 47], [cx + 4, 47]]
        lm[list(eye["lower"])] = [[cx - 4, 53], [cx, 53], [cx + 4, 53]]
    assert independent.lid_gaps(lm) == pytest.approx((6.0, 6.0))  # open: as the distances
    # Shut: every lid point on the line y = 50, each upper point 3 px along from its lower
    # one, and the left eye's upper lid 1 px below its lower lid (crossed).
    for eye, dy in ((independent.RIGHT_EYE, 0.0), (independent.LEFT_EYE, 1.0)):
        cx = lm[list(eye["corners"])].mean(0)[0]
        lm[list(eye["upper"])] = [[cx - 4, 50 + dy], [cx, 50 + dy], [cx + 4, 50 + dy]]
        lm[list(eye["lower"])] = [[cx - 1, 50], [cx + 3, 50], [cx + 7, 50]]
    right, left = independent.eye_openings(lm)
    assert right == pytest.approx(3.0) and left == pytest.approx(np.hypot(3, 1))
    assert independent.lid_gaps(lm) == pytest.approx((0.0, -1.0))
