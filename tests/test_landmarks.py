"""Point schemes as data: named groups, derived points, warp lines, outlines."""

import numpy as np
import pytest

from facedetail.landmarks import SCHEME_NAMES, PointScheme, scheme_for


def test_dlib68_groups_cover_every_point_once():
    scheme = scheme_for(68)
    assert scheme.name == "dlib68" and scheme.n_extended == 75
    parts = ("jaw", "brows", "nose", "eyes", "mouth")
    covered = sorted(i for g in parts for i in scheme.groups[g])
    assert covered == list(range(68))
    assert scheme.groups["mouth"] == tuple(range(48, 68))
    assert set(scheme.groups["left_eye"]) | set(scheme.groups["right_eye"]) == set(
        scheme.groups["eyes"]
    )


def test_markers_have_one_group_and_no_derived_points():
    scheme = scheme_for(10)
    assert scheme.name == "markers" and scheme.groups == {"all": tuple(range(10))}
    assert scheme.group("mouth") == tuple(range(10))  # no such group: every point
    pts = np.random.default_rng(0).random((10, 2))
    np.testing.assert_array_equal(scheme.extend(pts), pts)
    assert scheme.inner_features(pts) == []
    assert np.isnan(scheme.mouth_opening(pts))


def test_a_stable_set_makes_68_points_markers():
    scheme = scheme_for(68, stable=(0, 1, 2))
    assert scheme.name == "markers" and scheme.stable == (0, 1, 2)
    with pytest.raises(ValueError, match="at least 2 indices in"):
        scheme_for(5, stable=(7,))
    assert set(SCHEME_NAMES) == {"dlib68", "markers"}


def test_mouth_opening_is_the_inner_lip_gap():
    scheme = scheme_for(68)
    pts = np.zeros((2, 68, 2))
    pts[:, 66, 1] = [0.0, 12.0]
    np.testing.assert_allclose(scheme.mouth_opening(pts), [0.0, 12.0])


def test_dlib68_warp_lines_follow_the_contours_and_close_over_the_forehead():
    scheme = PointScheme("dlib68", 68, (27, 30, 36, 45))
    seg = scheme.segments(np.zeros((75, 2)))
    assert (0, 1) in map(tuple, seg) and (16, 68) in map(tuple, seg)
    assert (74, 0) in map(tuple, seg) and (59, 48) in map(tuple, seg)
    assert seg.max() == 74
