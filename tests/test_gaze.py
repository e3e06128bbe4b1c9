"""Gaze through the warp: the iris control point moves the iris, a shut eye shows none.

The piecewise-affine warp's mesh is a Delaunay triangulation of every
reference point, so an iris centre inside the eye outline is a vertex whose
triangles carry the iris: moving the target iris point moves the pupil, and
with dlib68_iris's two ring points beside each iris the whole disc,
and closing the lids onto the lid line (where :func:`place_irises` puts a
shut eye's iris point) leaves no iris, only a sliver along the lid line.

The sliver is the price of the iris vertex: with the lids on one bent line,
the triangles from the iris vertex to the corners keep the area between
their chords and the lid line, upper and lower ones folded over each other
(without the vertex, upper and lower lid points meet pairwise and every
triangle of the eye collapses).
"""

from __future__ import annotations

import itertools

import cv2
import numpy as np

from facedetail._piecewise_affine import mesh, piecewise_affine_map
from facedetail.tracking._iris import eye_coordinates, place_irises

SHAPE = (90, 120)
#: dlib's order: 0 outer corner, 1-2 upper lid, 3 inner corner, 4-5 lower lid (48 px wide).
EYE = np.array([(36, 45), (52, 33), (68, 33), (84, 45), (68, 57), (52, 57)], float)
IRIS_CENTRE = np.array([60.0, 45.0])
IRIS_RADIUS = 11.0
#: Skin points around the eye (brow, cheek, temples), fixed in every target.
SKIN = np.array([(20, 45), (100, 45), (36, 15), (60, 12), (84, 15), (36, 75), (60, 78), (84, 75)])


def _eye_image(iris_centre=IRIS_CENTRE) -> np.ndarray:
    img = np.full(SHAPE, 170, np.uint8)
    cv2.fillPoly(img, [np.round(EYE).astype(np.int32)], 235)
    inside = np.zeros(SHAPE, np.uint8)
    cv2.fillPoly(inside, [np.round(EYE).astype(np.int32)], 1)
    disc = np.zeros(SHAPE, np.uint8)
    cv2.circle(disc, tuple(int(v) for v in np.round(iris_centre)), int(IRIS_RADIUS), 1, -1)
    img[(disc > 0) & (inside > 0)] = 60
    pupil = np.zeros(SHAPE, np.uint8)
    cv2.circle(pupil, tuple(int(v) for v in np.round(iris_centre)), 3, 1, -1)
    img[pupil > 0] = 10
    return img


def _points(eye: np.ndarray, iris: np.ndarray) -> np.ndarray:
    return np.concatenate([eye, iris[None], SKIN]).astype(np.float64)


def _warp(image: np.ndarray, reference: np.ndarray, target: np.ndarray) -> np.ndarray:
    m = mesh(reference, SHAPE)
    src = piecewise_affine_map(m, target, reference)
    return cv2.remap(image, src[..., 0], src[..., 1], cv2.INTER_LINEAR)


def _dark(image: np.ndarray) -> np.ndarray:
    return image < 100


def _pupil_x(image: np.ndarray) -> float:
    return float(np.nonzero(image < 35)[1].mean())


def _to_polyline(p: np.ndarray, line: np.ndarray) -> float:
    """Distance of a point to a polyline."""
    best = np.inf
    for a, b in itertools.pairwise(line):
        t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(p - (a + t * (b - a)))))
    return best


def test_moving_the_iris_point_moves_the_iris():
    reference = _points(EYE, IRIS_CENTRE)
    image = _eye_image()
    for shift in (-6.0, -3.0, 3.0, 6.0):
        target = reference.copy()
        target[6, 0] += shift  # the iris point only: the eye outline stays where it was
        out = _warp(image, reference, target)
        # the pupil, around the vertex, follows the point (its far side a little less)
        assert abs(_pupil_x(out) - _pupil_x(image) - shift) <= 1.0
        # the disc's edges, between the vertex and the fixed corners, by about half as much
        # (the warp is affine in each triangle): the iris is carried over, stretched
        row, row0 = np.flatnonzero(_dark(out)[45]), np.flatnonzero(_dark(image)[45])
        edges = np.array([row.min() - row0.min(), row.max() - row0.max()])
        assert (np.sign(edges) == np.sign(shift)).all()
        assert np.abs(edges).mean() >= 0.35 * abs(shift) and (np.abs(edges) <= abs(shift)).all()
        # the eye's outline is where the target says: sclera and skin unchanged outside it
        outside = np.ones(SHAPE, np.uint8)
        cv2.fillPoly(outside, [np.round(EYE).astype(np.int32)], 0)
        outside = cv2.erode(outside, np.ones((3, 3), np.uint8)).astype(bool)
        assert np.abs(out[outside].astype(int) - image[outside]).max() <= 1


def test_a_shut_target_eye_shows_no_iris():
    reference = _points(EYE, IRIS_CENTRE)
    image = _eye_image()
    assert _dark(image).sum() > 300
    shut = EYE.copy()
    shut[1:3, 1] = shut[5:3:-1, 1] = 51.0  # both lids on one line below the corner line
    pts68 = np.zeros((68, 2))
    pts68[36:42] = shut
    pts68[42:48] = np.add(shut, [200, 0])  # the other eye, not drawn here
    iris = place_irises(pts68, np.full((2, 2), np.nan), np.zeros(2, bool))[0]
    target = _points(shut, iris)
    out = _warp(image, reference, target)
    # No iris, only a line along the lids: the triangles from the iris vertex to the corners
    # keep a sliver between their chord and the bent lid line (2 px here, the bend's
    # sagitta), which shows the eye's inside squeezed flat, as dark as a lash line.
    ys, xs = np.nonzero(_dark(out))
    lid = shut[[0, 1, 2, 3]]
    sagitta = max(_to_polyline(shut[1], np.stack([shut[0], iris])), 1.0)
    near = [_to_polyline(np.array([x, y], float), lid) for x, y in zip(xs, ys, strict=True)]
    assert len(ys) < 0.05 * _dark(image).sum() and max(near, default=0.0) <= sagitta
    assert eye_coordinates(pts68, np.stack([iris, iris]))[0, 0] == 0.5


def test_a_half_shut_eye_hides_the_iris_under_the_lid():
    """The upper lid halfway down: the iris point stays inside, the disc is cut, not folded."""
    reference = _points(EYE, IRIS_CENTRE)
    image = _eye_image()
    half = EYE.copy()
    half[1:3, 1] = 45.0  # the upper lid down to the corner line
    pts68 = np.zeros((68, 2))
    pts68[36:42], pts68[42:48] = half, np.add(half, [200, 0])
    iris = place_irises(pts68, np.stack([IRIS_CENTRE, np.add(IRIS_CENTRE, [200, 0])]))[0]
    assert half[1, 1] < iris[1] < half[5, 1]
    out = _warp(image, reference, _points(half, iris))
    rows = np.nonzero(_dark(out).any(axis=1))[0]
    assert 0 < _dark(out).sum() < _dark(image).sum() and rows.min() >= 45


def _with_ring(eye: np.ndarray, iris: np.ndarray) -> np.ndarray:
    """The drawn eye's points, its iris and the two ring points dlib68_iris derives."""
    from facedetail.landmarks import scheme_for

    pts = np.zeros((70, 2))
    pts[36:42], pts[42:48] = eye, np.add(eye, [200, 0])
    pts[68:70] = iris, np.add(iris, [200, 0])
    ring = scheme_for(70, name="dlib68_iris").extend(pts)[77:81]
    return np.concatenate([eye, iris[None], SKIN, ring]).astype(np.float64)


def test_with_the_ring_points_the_whole_iris_moves():
    """dlib68_iris's ring points carry the disc: its edges move with the centre."""
    reference = _with_ring(EYE, IRIS_CENTRE)
    image = _eye_image()
    for shift in (-4.0, 4.0):
        target = _with_ring(EYE, np.add(IRIS_CENTRE, [shift, 0.0]))
        out = _warp(image, reference, target)
        assert abs(_pupil_x(out) - _pupil_x(image) - shift) <= 0.5
        row, row0 = np.flatnonzero(_dark(out)[45]), np.flatnonzero(_dark(image)[45])
        edges = np.array([row.min() - row0.min(), row.max() - row0.max()])
        np.testing.assert_allclose(edges, shift, atol=1.0)  # translated, not stretched
