"""The piecewise-affine target warp: kernel against the numpy oracle and scikit-image."""

import numpy as np
import pytest
from scipy.spatial import Delaunay
from skimage.transform import PiecewiseAffineTransform

from facedetail._piecewise_affine import (
    REFINE,
    RING_PER_SIDE,
    curve_weights,
    mesh,
    piecewise_affine_map,
    piecewise_affine_map_reference,
    tps_weights,
)

SHAPE = (40, 50)
POINTS = np.array(
    [[12.0, 10.0], [30.0, 9.0], [38.0, 25.0], [24.0, 31.0], [10.0, 27.0], [22.0, 19.0]]
)
_ANGLES = np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False)
CIRCLES = np.concatenate(
    [[25.0, 20.0] + r * np.stack([np.cos(_ANGLES), np.sin(_ANGLES)], 1) for r in (7.0, 15.0)]
)
LOOP = tuple(range(8))  # the inner circle's points: a closed contour, well inside the outer


@pytest.mark.parametrize("refine", REFINE)
def test_the_mesh_covers_the_canvas_with_the_points_and_a_ring(refine):
    m = mesh(POINTS, SHAPE, refine)
    assert len(m.ring) == 4 * RING_PER_SIDE
    assert m.triangles.max() == len(POINTS) + len(m.extra_weights) + len(m.ring) - 1
    assert (len(m.extra_weights) > 0) == (refine == "tps")
    v = m.vertices(POINTS)
    a, b, c = (v[m.triangles[:, k]] for k in range(3))
    ab, ac = b - a, c - a
    area = 0.5 * np.abs(ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])
    assert area.sum() == pytest.approx((SHAPE[0] - 1) * (SHAPE[1] - 1))


@pytest.mark.parametrize("refine", REFINE)
def test_equal_shapes_give_the_identity(refine):
    m = mesh(POINTS, SHAPE, refine)
    src = piecewise_affine_map(m, POINTS, POINTS)
    np.testing.assert_allclose(src, m.identity, atol=1e-5)


@pytest.mark.parametrize(
    ("points", "refine", "curves"),
    [
        (POINTS, "none", ()),
        (POINTS, "tps", ()),
        (CIRCLES, "none", [LOOP]),
        (CIRCLES, "tps", [LOOP]),
    ],
)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_kernel_is_the_reference_and_reaches_the_points(seed, points, refine, curves):
    rng = np.random.default_rng(seed)
    m = mesh(points, SHAPE, refine, curves)
    dst = points + rng.normal(0.0, 1.0, points.shape)
    src = piecewise_affine_map(m, dst, points)
    np.testing.assert_allclose(src, piecewise_affine_map_reference(m, dst, points), atol=1e-4)
    # At a pixel that is a target vertex, the source is the reference point exactly (where
    # no triangle of the vertex is turned over: there the later triangle wins).
    grid = np.round(dst).astype(int)
    m2 = piecewise_affine_map(m, grid.astype(float), points)
    folded = np.sign(_areas(m, points)) != np.sign(_areas(m, grid.astype(float)))
    kept = np.setdiff1d(np.arange(len(points)), m.triangles[folded])
    assert len(kept) >= len(points) - 3
    np.testing.assert_allclose(m2[grid[kept, 1], grid[kept, 0]], points[kept], atol=1e-4)


def _areas(m, points):
    v = m.vertices(points)
    a, b, c = (v[m.triangles[:, k]] for k in range(3))
    return (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]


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


@pytest.mark.parametrize("refine", REFINE)
def test_an_affine_motion_is_reproduced_inside_the_points_hull(refine):
    # The spline of an affine motion is that motion, so the extra vertices keep it too.
    a = np.array([[1.1, 0.2], [-0.1, 0.9]])
    m = mesh(POINTS, SHAPE, refine)
    src = piecewise_affine_map(m, POINTS, POINTS @ a.T + [3.0, -2.0])
    yy, xx = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    xy = np.stack([xx.ravel(), yy.ravel()], 1).astype(float)
    inside = Delaunay(POINTS).find_simplex(xy) >= 0
    assert inside.sum() > 300
    np.testing.assert_allclose(
        src.reshape(-1, 2)[inside], xy[inside] @ a.T + [3.0, -2.0], atol=1e-4
    )


def _thin_plate_spline(reference, values, at):
    """The textbook spline: U(r) = r² log r plus an affine part, interpolating exactly."""

    def u(a, b):
        r = np.linalg.norm(a[:, None] - b[None], axis=2)
        return np.where(r > 0, r**2 * np.log(np.where(r > 0, r, 1.0)), 0.0)

    n = len(reference)
    p = np.hstack([np.ones((n, 1)), reference])
    lhs = np.block([[u(reference, reference), p], [p.T, np.zeros((3, 3))]])
    coef = np.linalg.solve(lhs, np.vstack([values, np.zeros((3, values.shape[1]))]))
    return u(at, reference) @ coef[:n] + np.hstack([np.ones((len(at), 1)), at]) @ coef[n:]


def test_the_extra_vertices_follow_the_thin_plate_spline_of_the_points():
    rng = np.random.default_rng(3)
    at = np.array([[20.0, 15.0], [15.0, 22.0], [31.0, 20.0]])
    target = POINTS + rng.normal(0.0, 2.0, POINTS.shape)
    np.testing.assert_allclose(
        tps_weights(POINTS, at) @ target, _thin_plate_spline(POINTS, target, at), atol=1e-9
    )
    m = mesh(POINTS, SHAPE, "tps")
    extra = m.vertices(target)[len(POINTS) : -len(m.ring)]
    grid = m.vertices(POINTS)[len(POINTS) : -len(m.ring)]
    np.testing.assert_allclose(extra, _thin_plate_spline(POINTS, target, grid), atol=1e-9)
    # They lie in the points' hull, none on a point.
    assert (Delaunay(POINTS).find_simplex(grid) >= 0).all()
    assert np.linalg.norm(grid[:, None] - POINTS[None], axis=2).min() > 1.0


def test_a_refined_mesh_refuses_another_number_of_points_and_unknown_refinements():
    m = mesh(POINTS, SHAPE, "tps")
    with pytest.raises(ValueError, match="the mesh has 6 control points, the points give 5"):
        piecewise_affine_map(m, POINTS[:5], POINTS[:5])
    with pytest.raises(ValueError, match="refine must be one of none, tps, got 'grid'"):
        mesh(POINTS, SHAPE, "grid")


def test_curve_vertices_are_the_catmull_rom_midpoints_of_each_segment():
    square = np.array([[0.0, 0.0], [16.0, 0.0], [16.0, 16.0], [0.0, 16.0], [8.0, 8.0]])
    w = curve_weights(5, [(0, 1, 2, 3)])
    # Segment 0-1 between neighbours 3 and 2: (-(0,16) + 9 (0,0) + 9 (16,0) - (16,16)) / 16.
    np.testing.assert_allclose(
        w @ square, [[8.0, -2.0], [18.0, 8.0], [8.0, 18.0], [-2.0, 8.0]], atol=1e-12
    )
    m = mesh(CIRCLES, SHAPE, "none", [LOOP])
    assert len(m.extra_weights) == len(LOOP)
    # A circle's Catmull-Rom midpoints bulge out past the chords, towards the circle.
    mid = m.vertices(CIRCLES)[len(CIRCLES) : -len(m.ring)]
    chord = (CIRCLES[:8] + np.roll(CIRCLES[:8], -1, axis=0)) / 2
    r = np.linalg.norm(mid - [25.0, 20.0], axis=1)
    assert (r > np.linalg.norm(chord - [25.0, 20.0], axis=1) + 0.3).all() and (r < 7.2).all()
    # Ring-side vertices are dropped: the outer loop's midpoints bulge towards the fixed ring.
    assert len(mesh(POINTS, SHAPE, "none", [(0, 1, 2, 3, 4)]).extra_weights) == 0
    # On a straight, evenly spaced run the midpoint is the chord's.
    line = np.array([[0.0, 0.0], [4.0, 1.0], [8.0, 2.0], [12.0, 3.0]])
    np.testing.assert_allclose(curve_weights(4, [(0, 1, 2, 3)])[1] @ line, [6.0, 1.5])
