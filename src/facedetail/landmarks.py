"""What the control points mean: stable points, contour lines, the face outline.

Two schemes exist.  ``dlib68`` is the 68-point iBUG layout that dlib's
predictor returns: its stable points (eye corners, nose) drive pose removal,
its contours (jaw, brows, nose, eyes, lips) give the Beier–Neely line pairs,
and seven forehead points are added, placed rigidly from the eyes (68 points
stop at the brows), so that the face mask reaches over the forehead and the
forehead stretches between the moving brows and a still hairline.

``markers`` is any other set of points (a user's mocap markers, say): the
stable points are the ones the marker file names, all points otherwise; the
line pairs are the edges of a Delaunay triangulation of the reference shape
and the face mask is the points' convex hull, dilated by 8 %.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, Delaunay

__all__ = ["PointScheme", "scheme_for"]

_DLIB_CHAINS: tuple[tuple[int, ...], ...] = (
    tuple(range(0, 17)),  # jaw
    tuple(range(17, 22)),  # right brow (image left)
    tuple(range(22, 27)),  # left brow
    tuple(range(27, 31)),  # nose bridge
    (*range(31, 36),),  # nostrils
    (30, 33),
    (*range(36, 42), 36),  # right eye
    (*range(42, 48), 42),  # left eye
    (*range(48, 60), 48),  # outer lips
    (*range(60, 68), 60),  # inner lips
)
_DLIB_STABLE: tuple[int, ...] = (27, 28, 29, 30, 31, 33, 35, 36, 39, 42, 45)
# Forehead points as (along the eye line, up) in units of the eye distance,
# from the image-right temple to the image-left temple.
_FOREHEAD = np.array(
    [
        (1.05, 0.55),
        (0.85, 1.0),
        (0.45, 1.25),
        (0.0, 1.32),
        (-0.45, 1.25),
        (-0.85, 1.0),
        (-1.05, 0.55),
    ]
)


@dataclass(frozen=True)
class PointScheme:
    """The meaning of a set of control points.

    Attributes
    ----------
    name : str
        ``"dlib68"`` or ``"markers"``.
    n_points : int
        Control points per frame, as tracked or read from a file.
    stable : tuple of int
        Indices of the points that the head-pose similarity is fitted on.
    """

    name: str
    n_points: int
    stable: tuple[int, ...]

    @property
    def n_extended(self) -> int:
        """Points per frame after :meth:`extend` (forehead points added)."""
        return self.n_points + (len(_FOREHEAD) if self.name == "dlib68" else 0)

    def extend(self, points: np.ndarray) -> np.ndarray:
        """Add the derived points (the forehead, for ``dlib68``).

        Parameters
        ----------
        points : ndarray, shape (..., n_points, 2)

        Returns
        -------
        ndarray, shape (..., n_extended, 2)
        """
        points = np.asarray(points, dtype=np.float64)
        if self.name != "dlib68":
            return points
        right = points[..., 36:42, :].mean(axis=-2)
        left = points[..., 42:48, :].mean(axis=-2)
        mid = (left + right) / 2.0
        along = left - right
        up = np.stack([along[..., 1], -along[..., 0]], axis=-1)
        forehead = (
            mid[..., None, :]
            + _FOREHEAD[:, 0, None] * along[..., None, :]
            + _FOREHEAD[:, 1, None] * up[..., None, :]
        )
        return np.concatenate([points, forehead], axis=-2)

    def segments(self, reference: np.ndarray) -> np.ndarray:
        """Index pairs of the line segments used for field warping.

        Parameters
        ----------
        reference : ndarray, shape (n_extended, 2)
            The reference shape (used by ``markers`` to triangulate).

        Returns
        -------
        ndarray of int, shape (L, 2)
        """
        if self.name == "dlib68":
            pairs = [(c[i], c[i + 1]) for c in _DLIB_CHAINS for i in range(len(c) - 1)]
            f = list(range(self.n_points, self.n_extended))
            pairs += [(f[i], f[i + 1]) for i in range(len(f) - 1)]
            pairs += [(16, f[0]), (f[-1], 0)]
            return np.array(pairs, dtype=np.int64)
        tri = Delaunay(np.asarray(reference, dtype=np.float64))
        edges = set()
        for simplex in tri.simplices:
            for i in range(3):
                a, b = sorted((int(simplex[i]), int(simplex[(i + 1) % 3])))
                edges.add((a, b))
        return np.array(sorted(edges), dtype=np.int64)

    def outline(self, points: np.ndarray) -> np.ndarray:
        """Polygon of the face (jaw and forehead) for the face mask.

        Parameters
        ----------
        points : ndarray, shape (n_extended, 2)

        Returns
        -------
        ndarray, shape (M, 2)
            Polygon vertices in order.
        """
        points = np.asarray(points, dtype=np.float64)
        if self.name == "dlib68":
            return np.concatenate([points[:17], points[self.n_points :]])
        hull = points[ConvexHull(points).vertices]
        centre = hull.mean(axis=0)
        return centre + (hull - centre) * 1.08

    def inner_features(self, points: np.ndarray) -> list[np.ndarray]:
        """Polygons of the eyes and the mouth opening (not skin), ``dlib68`` only."""
        if self.name != "dlib68":
            return []
        return [points[36:42], points[42:48], points[60:68]]


def scheme_for(n_points: int, stable: tuple[int, ...] | None = None) -> PointScheme:
    """The scheme for ``n_points`` control points per frame.

    Parameters
    ----------
    n_points : int
        68 selects ``dlib68``; any other count (at least 3) ``markers``.
    stable : tuple of int, optional
        Indices of the points to fit the head pose on (``markers`` only;
        default: all points).

    Returns
    -------
    PointScheme
    """
    if n_points < 3:
        raise ValueError(f"need at least 3 control points per frame, got {n_points}")
    if n_points == 68 and stable is None:
        return PointScheme("dlib68", 68, _DLIB_STABLE)
    if stable is None:
        stable = tuple(range(n_points))
    stable = tuple(int(i) for i in stable)
    if len(stable) < 2 or min(stable) < 0 or max(stable) >= n_points:
        raise ValueError(f"stable point indices must be at least 2 indices in [0, {n_points - 1}]")
    return PointScheme("markers", n_points, stable)
