"""Point schemes as data: named groups, derived points, warp lines, outlines."""

import numpy as np
import pytest

from facedetail.landmarks import (
    IRIS_RING,
    IRIS_WEIGHT,
    SCHEME_NAMES,
    PointScheme,
    check_scheme_name,
    layout_points,
    scheme_for,
)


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
    assert set(SCHEME_NAMES) == {"dlib68", "dlib68_iris", "markers"}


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


def test_dlib68_iris_is_chosen_by_its_name_only():
    assert scheme_for(70).name == "markers"  # 70 markers stay markers
    scheme = scheme_for(70, name="dlib68_iris")
    assert scheme.name == "dlib68_iris" and scheme.stable == scheme_for(68).stable
    assert scheme.irises == (68, 69) and scheme_for(68).irises == ()
    assert scheme.group("right_iris") == (68,) and scheme.group("mouth") == tuple(range(48, 68))
    assert scheme.n_extended == 85 and layout_points("dlib68_iris") == 70
    assert scheme_for(68, name="dlib68").name == "dlib68"
    assert scheme_for(70, name="markers").name == "markers"
    assert scheme_for(70, (68, 69, 1), name="dlib68_iris").stable == (68, 69, 1)
    with pytest.raises(ValueError, match="scheme dlib68_iris has 70 points per frame, but the "):
        scheme_for(68, name="dlib68_iris")
    with pytest.raises(ValueError, match="unknown point scheme 'dlib70'"):
        scheme_for(70, name="dlib70")
    check_scheme_name("markers", 70)
    with pytest.raises(ValueError, match="scheme dlib68 has 68 points"):
        check_scheme_name("dlib68", 70)


def test_the_irises_are_no_part_of_the_eye_outlines_and_carry_a_ring():
    from facedetail.tracking._iris import eye_coordinates

    iris, plain = scheme_for(70, name="dlib68_iris"), scheme_for(68)
    pts = np.random.default_rng(1).random((70, 2)) * 100
    eye = np.array([[0, 0], [10, -6], [20, -6], [30, 0], [20, 6], [10, 6]], float)
    pts[36:42], pts[42:48] = np.add(eye, [20, 50]), np.add(eye, [60, 50])
    pts[68:70] = [[33, 51], [77, 49]]
    ext = iris.extend(pts)
    # the forehead follows the 68 points: the same as dlib68's, after the irises
    np.testing.assert_allclose(ext[70:77], plain.extend(pts[:68])[68:])
    np.testing.assert_array_equal(ext[68:70], pts[68:70])
    # the ring: beside each iris along its eye, at the iris's height between the lids
    centre = eye_coordinates(pts[:68], pts[68:70])
    for k, (du, v) in enumerate([(-IRIS_RING, None), (IRIS_RING, None), (0, 0.1), (0, 0.9)]):
        ring = eye_coordinates(pts[:68], ext[[77 + k, 81 + k]])
        np.testing.assert_allclose(ring[:, 0], centre[:, 0] + du)
        np.testing.assert_allclose(ring[:, 1], centre[:, 1] if v is None else v)
    features = iris.inner_features(pts)
    assert [len(f) for f in features] == [6, 6, 8]
    for f, g in zip(features, plain.inner_features(pts[:68]), strict=True):
        np.testing.assert_array_equal(f, g)
    seg = iris.segments(ext)
    # Beier–Neely lines: dlib68's, and corner -> ring -> iris -> ring -> corner in each eye
    through = {tuple(pair) for pair in seg if np.isin(pair, [68, 69, *range(77, 85)]).any()}
    assert through == {(36, 77), (77, 68), (68, 78), (78, 39), (79, 68), (68, 80),
                       (42, 81), (81, 69), (69, 82), (82, 45), (83, 69), (69, 84)}  # fmt: skip
    plain_seg = {tuple(p) for p in plain.segments(plain.extend(pts[:68]))}
    shifted = {tuple(int(i) + 2 if i >= 68 else int(i) for i in p) for p in plain_seg}
    assert {tuple(p) for p in seg} - through == shifted  # forehead indices 2 further on
    np.testing.assert_array_equal(iris.outline(ext), np.concatenate([ext[:17], ext[70:77]]))
    w = iris.point_weights
    assert w.shape == (85,) and (w[:68] == 1).all() and (w[68:70] == IRIS_WEIGHT).all()
    assert (w[70:] == 1).all()
    np.testing.assert_array_equal(plain.point_weights, np.ones(75))


def test_a_shut_eyes_ring_lies_on_its_lid_line():
    iris = scheme_for(70, name="dlib68_iris")
    pts = np.zeros((70, 2))
    shut = np.array([[0, 0], [10, 3], [20, 3], [30, 0], [20, 3], [10, 3]], float)
    pts[36:42], pts[42:48] = shut, np.add(shut, [50, 0])
    pts[68:70] = [[15, 3], [65, 3]]
    ring = iris.extend(pts)[77:]
    assert ring.shape == (8, 2)
    lid_y = np.interp(ring[:, 0] % 50, [0, 10, 20, 30], [0, 3, 3, 0])
    np.testing.assert_allclose(ring[:, 1], lid_y, atol=1e-9)
