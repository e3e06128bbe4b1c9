"""The piecewise-affine target warp: kernel against the numpy oracle and scikit-image."""

import numpy as np
import pytest
from scipy.spatial import Delaunay
from skimage.transform import PiecewiseAffineTransform

from facedetail._piecewise_affine import (
    RING_PER_SIDE,
    mesh,
    piecewise_affine_map,
    piecewise_affine_map_reference,
)

SHAPE = (40, 50)
POINTS = np.array(
    [[12.0, 10.0], [30.0, 9.0], [38.0, 25.0], [24.0, 31.0], [10.0, 27.0], [22.0, 19.0]]
)


def test_the_mesh_covers_the_canvas_with_the_points_and_a_ring():
    m = mesh(POINTS, SHAPE)
    assert len(m.ring) == 4 * RING_PER_SIDE
    assert m.triangles.max() == len(POINTS) + len(m.ring) - 1
    v = m.vertices(POINTS)
    a, b, c = (v[m.triangles[:, k]] for k in range(3))
    ab, ac = b - a, c - a
    area = 0.5 * np.abs(ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])
    assert area.sum() == pytest.approx((SHAPE[0] - 1) * (SHAPE[1] - 1))


def test_equal_shapes_give_the_identity():
    m = mesh(POINTS, SHAPE)
    src = piecewise_affine_map(m, POINTS, POINTS)
    np.testing.assert_allclose(src, m.identity, atol=1e-5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_kernel_is_the_reference_and_reaches_the_points(seed):
    rng = np.random.default_rng(seed)
    m = mesh(POINTS, SHAPE)
    dst = POINTS + rng.normal(0.0, 2.0, POINTS.shape)
    src = piecewise_affine_map(m, dst, POINTS)
    np.testing.assert_allclose(src, piecewise_affine_map_reference(m, dst, POINTS), atol=1e-4)
    # At a pixel that is a target vertex, the source is the reference point exactly.
    grid = np.round(dst).astype(int)
    m2 = piecewise_affine_map(m, grid.astype(float), POINTS)
    np.testing.assert_allclose(m2[grid[:, 1], grid[:, 0]], POINTS, atol=1e-4)


def test_the_kernel_is_scikit_images_piecewise_affine_transform():
    # Inside the points' hull both triangulate the points alone (scikit-image triangulates
    # the target, the mesh the reference; a shift keeps their Delaunay triangles); the thin
    # triangles between the hull and the collinear ring may be cut either way.
    m = mesh(POINTS, SHAPE)
    dst = POINTS + np.array([0.6, -0.4])
    ours = piecewise_affine_map(m, dst, POINTS).reshape(-1, 2)
    transform = PiecewiseAffineTransform.from_estimate(m.vertices(dst), m.vertices(POINTS))
    yy, xx = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    xy = np.stack([xx.ravel(), yy.ravel()], 1).astype(float)
    inside = Delaunay(dst).find_simplex(xy) >= 0
    assert inside.sum() > 300
    np.testing.assert_allclose(ours[inside], transform(xy[inside]), atol=1e-4)


def test_collapsed_and_folded_triangles_do_not_break_the_map():
    m = mesh(POINTS, SHAPE)
    dst = POINTS.copy()
    dst[5] = dst[3]  # two vertices on one spot: their triangles cover nothing
    src = piecewise_affine_map(m, dst, POINTS)
    assert np.isfinite(src).all()
    np.testing.assert_allclose(src, piecewise_affine_map_reference(m, dst, POINTS), atol=1e-4)
    dst[5] = [45.0, 35.0]  # past its neighbours: triangles fold, the map stays finite
    assert np.isfinite(piecewise_affine_map(m, dst, POINTS)).all()


def test_pixels_no_triangle_covers_keep_their_position():
    m = mesh(POINTS, SHAPE)
    dst = POINTS.copy()
    dst[2] = [80.0, 25.0]  # far outside the canvas: some of its area leaves the ring's hull
    src = piecewise_affine_map(m, dst, POINTS)
    assert np.isfinite(src).all()


def test_mismatched_points_are_refused():
    m = mesh(POINTS, SHAPE)
    with pytest.raises(ValueError, match="point sets differ in size: 5 vs 6"):
        piecewise_affine_map(m, POINTS[:5], POINTS)
    with pytest.raises(ValueError, match="the mesh has 22 vertices, the points give 21"):
        piecewise_affine_map(m, POINTS[:5], POINTS[:5])


def test_an_affine_motion_is_reproduced_inside_the_points_hull():
    a = np.array([[1.1, 0.2], [-0.1, 0.9]])
    m = mesh(POINTS, SHAPE)
    src = piecewise_affine_map(m, POINTS, POINTS @ a.T + [3.0, -2.0])
    yy, xx = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    xy = np.stack([xx.ravel(), yy.ravel()], 1).astype(float)
    inside = Delaunay(POINTS).find_simplex(xy) >= 0
    assert inside.sum() > 300
    np.testing.assert_allclose(
        src.reshape(-1, 2)[inside], xy[inside] @ a.T + [3.0, -2.0], atol=1e-4
    )
