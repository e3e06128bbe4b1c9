"""Piecewise-affine warping on a fixed triangle mesh (the target warp that reaches the points).

The reference points and a ring of points on the canvas border are
triangulated once (Delaunay, :func:`mesh`); a target shape moves the same
vertices, and every destination pixel inside a target triangle takes the
source position that the triangle's affine map gives it.  Unlike Beier–Neely
fields, the map is exact at every control point (its vertices) and costs one
pass over the pixels; unlike thin-plate splines it cannot overshoot between
points, so closed lips stay closed.  Keeping the reference's triangulation
for every target (rather than triangulating each target anew) keeps the mesh,
and so the map, continuous from one frame to the next.

:func:`piecewise_affine_map` is one compiled pass;
:func:`piecewise_affine_map_reference` computes the same map in plain numpy
(barycentric coordinates of every pixel in every triangle).  The tests hold
the two equal, and equal to scikit-image's
:class:`~skimage.transform.PiecewiseAffineTransform` where its own
triangulation (of the target) is the mesh's.
"""

from __future__ import annotations

import itertools

import numba
import numpy as np
from scipy.spatial import Delaunay

__all__ = ["Mesh", "mesh", "piecewise_affine_map", "piecewise_affine_map_reference"]

RING_PER_SIDE = 4
"""Ring points per canvas side (corners included once): they pin the border, as
Beier–Neely's border lines do."""

_DEGENERATE = 1e-9  # |twice the area| (px²) below which a target triangle covers no pixel
_EDGE = -1e-7  # barycentric tolerance: pixels on a shared edge belong to both triangles


class Mesh:
    """A triangulation of reference points plus a ring on the canvas border.

    Attributes
    ----------
    shape : tuple of int
        ``(height, width)`` of the canvas.
    ring : ndarray, shape (K, 2)
        The border points, appended after the control points.
    triangles : ndarray of int, shape (T, 3)
        Vertex indices into ``concatenate([points, ring])``.
    """

    def __init__(self, shape: tuple[int, int], ring: np.ndarray, triangles: np.ndarray) -> None:
        self.shape = (int(shape[0]), int(shape[1]))
        self.ring = ring
        self.triangles = triangles
        self.identity = _identity(self.shape)  # copied per map: no per-frame grid building

    def vertices(self, points: np.ndarray) -> np.ndarray:
        """The mesh's vertices for a shape: its points, then the ring."""
        return np.concatenate([np.asarray(points, dtype=np.float64), self.ring])


def _ring(shape: tuple[int, int]) -> np.ndarray:
    h, w = shape
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1], [0, 0]], float)
    t = np.linspace(0.0, 1.0, RING_PER_SIDE + 1)[:-1]
    return np.concatenate([c0 + t[:, None] * (c1 - c0) for c0, c1 in itertools.pairwise(corners)])


def mesh(reference: np.ndarray, shape: tuple[int, int]) -> Mesh:
    """Delaunay triangulation of the reference points and the canvas's border ring.

    Parameters
    ----------
    reference : ndarray, shape (P, 2)
        Reference points, canvas coordinates ``(x, y)``.
    shape : tuple of int
        ``(height, width)`` of the canvas.

    Returns
    -------
    Mesh

    Example
    -------
    >>> import numpy as np
    >>> m = mesh(np.array([[10.0, 10.0], [20.0, 12.0], [15.0, 20.0]]), (32, 32))
    >>> m.triangles.shape[1], len(m.ring)
    (3, 16)
    """
    ring = _ring(shape)
    tri = Delaunay(np.concatenate([np.asarray(reference, dtype=np.float64), ring]))
    return Mesh(shape, ring, np.ascontiguousarray(tri.simplices, dtype=np.int64))


@numba.njit(cache=True, nogil=True)
def _map_kernel(dst, src, triangles, out):  # pragma: no cover - compiled
    """Every pixel inside a (non-degenerate) target triangle: its affine source position.

    One compiled pass: per triangle, the barycentric coordinates as linear
    functions ``λ_k(x, y) = a_k x + b_k y + c_k`` of the pixel (edge functions
    over twice the signed area), hence the affine coefficients of the source
    position; per row, the span of pixels inside is found from the three
    ``λ_k >= 0`` (linear in x), so each pixel is visited once per triangle whose
    span holds it, not once per bounding box.  Triangles go in order, so where
    target triangles fold over one another the later one wins.
    """
    h, w, _ = out.shape
    for t in range(triangles.shape[0]):
        v0, v1, v2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        xs = (dst[v0, 0], dst[v1, 0], dst[v2, 0])
        ys = (dst[v0, 1], dst[v1, 1], dst[v2, 1])
        area = (xs[1] - xs[0]) * (ys[2] - ys[0]) - (xs[2] - xs[0]) * (ys[1] - ys[0])
        if abs(area) <= _DEGENERATE:
            continue
        # λ_k = a_k x + b_k y + c_k (edge k, opposite vertex k), and the source's
        # x_src = cxx x + cxy y + cx1 (and y_src) as Σ_k λ_k src_k.
        cxx = cxy = cx1 = cyx = cyy = cy1 = 0.0
        a_ = np.empty(3)
        b_ = np.empty(3)
        c_ = np.empty(3)
        for k in range(3):
            i, j = (k + 1) % 3, (k + 2) % 3
            a_[k] = (ys[i] - ys[j]) / area
            b_[k] = (xs[j] - xs[i]) / area
            c_[k] = (xs[i] * ys[j] - xs[j] * ys[i]) / area
            sx = src[triangles[t, k], 0]
            sy = src[triangles[t, k], 1]
            cxx += a_[k] * sx
            cxy += b_[k] * sx
            cx1 += c_[k] * sx
            cyx += a_[k] * sy
            cyy += b_[k] * sy
            cy1 += c_[k] * sy
        y0 = max(int(np.ceil(min(ys[0], ys[1], ys[2]))), 0)
        y1 = min(int(np.floor(max(ys[0], ys[1], ys[2]))), h - 1)
        x_lo = max(int(np.ceil(min(xs[0], xs[1], xs[2]))), 0)
        x_hi = min(int(np.floor(max(xs[0], xs[1], xs[2]))), w - 1)
        for y in range(y0, y1 + 1):
            lo, hi = x_lo, x_hi
            for k in range(3):  # a_k x + (b_k y + c_k - edge) >= 0
                a = a_[k]
                b = b_[k] * y + c_[k] - _EDGE
                if a > 0.0:
                    lo = max(lo, int(np.ceil(-b / a)))
                elif a < 0.0:
                    hi = min(hi, int(np.floor(-b / a)))
                elif b < 0.0:
                    hi = -1
            bx = cxy * y + cx1
            by = cyy * y + cy1
            for x in range(lo, hi + 1):
                out[y, x, 0] = cxx * x + bx
                out[y, x, 1] = cyx * x + by


def _check(m: Mesh, dst_points: np.ndarray, src_points: np.ndarray):
    dst = m.vertices(dst_points)
    src = m.vertices(src_points)
    if dst.shape != src.shape:
        raise ValueError(f"point sets differ in size: {len(dst_points)} vs {len(src_points)}")
    if dst.shape[0] <= int(m.triangles.max()):
        raise ValueError(
            f"the mesh has {int(m.triangles.max()) + 1} vertices, the points give {dst.shape[0]}"
        )
    return dst, src


def _identity(shape: tuple[int, int]) -> np.ndarray:
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float32)
    return np.stack([xx, yy], axis=-1)


def piecewise_affine_map(m: Mesh, dst_points: np.ndarray, src_points: np.ndarray) -> np.ndarray:
    """Source position of every destination pixel under the mesh's piecewise-affine warp.

    Parameters
    ----------
    m : Mesh
        From :func:`mesh` (its triangles index ``points`` then the ring).
    dst_points, src_points : ndarray, shape (P, 2)
        The shape in the destination (the target) and in the source (the
        reference), canvas coordinates.

    Returns
    -------
    ndarray, shape (H, W, 2), float32
        ``map[y, x] = (x_src, y_src)``, ready for :func:`cv2.remap`.  A pixel
        that no target triangle covers (a target point moved past the canvas
        border) keeps its own position.  Where target triangles fold over one
        another the later triangle wins.

    Example
    -------
    >>> import numpy as np
    >>> ref = np.array([[10.0, 10.0], [20.0, 12.0], [15.0, 20.0]])
    >>> m = mesh(ref, (32, 32))
    >>> src = piecewise_affine_map(m, ref + [1.0, 0.0], ref)
    >>> [round(float(v), 3) for v in src[12, 16]]
    [15.0, 12.0]
    """
    dst, src = _check(m, dst_points, src_points)
    out = m.identity.copy()
    _map_kernel(dst, src, m.triangles, out)
    return out


def piecewise_affine_map_reference(
    m: Mesh, dst_points: np.ndarray, src_points: np.ndarray
) -> np.ndarray:
    """The same map in plain numpy: barycentric coordinates of every pixel in every triangle
    (slow; for tests)."""
    dst, src = _check(m, dst_points, src_points)
    xy = m.identity.reshape(-1, 2).astype(np.float64)
    out = xy.copy()
    for tri in m.triangles:
        a, b, c = dst[tri]
        t = np.array([b - a, c - a]).T
        if abs(np.linalg.det(t)) <= _DEGENERATE:
            continue
        lam = np.linalg.solve(t, (xy - a).T).T  # (N, 2): weights of b and c
        inside = (lam >= _EDGE).all(axis=1) & (1.0 - lam.sum(axis=1) >= _EDGE)
        s = src[tri]
        out[inside] = (
            s[0] * (1.0 - lam[inside].sum(1, keepdims=True))
            + s[1] * lam[inside, :1]
            + s[2] * lam[inside, 1:]
        )
    return out.reshape(*m.shape, 2).astype(np.float32)
