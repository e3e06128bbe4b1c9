"""What the control points mean: stable points, contour lines, the face outline.

Three schemes exist.  ``dlib68`` is the 68-point iBUG layout that dlib's
predictor returns: its stable points (eye corners, nose) drive pose removal,
its contours (jaw, brows, nose, eyes, lips) give the Beier–Neely line pairs,
and seven forehead points are added, placed rigidly from the eyes (68 points
stop at the brows), so that the face mask reaches over the forehead and the
forehead stretches between the moving brows and a still hairline.

``dlib68_iris`` is ``dlib68`` with the two iris centres appended (68: the
subject's right iris, inside points 36-41; 69: the left, inside 42-47), in
their own ``irises`` group: gaze as control points.  They are vertices of the
piecewise-affine mesh and take part in the weights (with :data:`IRIS_WEIGHT`);
four derived ring points around each iris (77-84, after the forehead's 70-76)
make the mesh carry the whole iris disc, and Beier–Neely lines through them
align the prototypes' irises onto the reference's.  They are not part of the
eye outlines (the inner-feature polygons, which stay the lids).  It has 70
points, a count that marker files can have too, so it is only ever chosen by
its name (stored in track and model files), never by the count.

``markers`` is any other set of points (a user's mocap markers, say): the
stable points are the ones the marker file names, all points otherwise; the
line pairs are the edges of a Delaunay triangulation of the reference shape
and the face mask is the points' convex hull, dilated by 8 %.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, Delaunay

__all__ = ["SCHEME_NAMES", "PointScheme", "check_scheme_name", "layout_points", "scheme_for"]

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
#: Named index groups of the iBUG 68-point layout ("right" is the subject's right,
#: the image's left).  Front ends (figures, zooms, the studio's group drag) use these
#: names instead of literal index ranges.
_DLIB_GROUPS: dict[str, tuple[int, ...]] = {
    "jaw": tuple(range(0, 17)),
    "right_brow": tuple(range(17, 22)),
    "left_brow": tuple(range(22, 27)),
    "brows": tuple(range(17, 27)),
    "nose": tuple(range(27, 36)),
    "right_eye": tuple(range(36, 42)),
    "left_eye": tuple(range(42, 48)),
    "eyes": tuple(range(36, 48)),
    "outer_lips": tuple(range(48, 60)),
    "inner_lips": tuple(range(60, 68)),
    "mouth": tuple(range(48, 68)),
}
#: dlib68_iris: dlib68's groups, and the two iris centres appended after its 68 points.
_IRIS_GROUPS: dict[str, tuple[int, ...]] = {
    **_DLIB_GROUPS,
    "right_iris": (68,),
    "left_iris": (69,),
    "irises": (68, 69),
}
#: dlib68_iris's warp lines: dlib68's, and in each eye corner -> ring -> iris -> ring ->
#: corner and ring -> iris -> ring from lid to lid (the ring points 77-84 follow the
#: forehead's 70-76), so that the field warp that
#: aligns the prototypes carries each one's iris onto the reference iris (without them every
#: prototype keeps its own gaze in the model, a blend of several shows ghost irises, and the
#: target warp moves an iris that is not where its point is).
_IRIS_CHAINS: tuple[tuple[int, ...], ...] = (
    *_DLIB_CHAINS,
    (36, 77, 68, 78, 39),
    (79, 68, 80),
    (42, 81, 69, 82, 45),
    (83, 69, 84),
)
#: Ring points beside each iris, along its eye, in eye widths from the iris centre (a little
#: more than the iris radius, :data:`facedetail.tracking._iris.IRIS_RADIUS` = 0.24), and
#: above and below it near the lids (:data:`_RING_V`): the warp mesh's triangles between
#: them carry the whole iris disc with its centre, and only thin bands along the lids shear.
#: With the centre alone the disc's edges lie in triangles of the lids and corners, which do
#: not move: the pupil followed a gaze sweep, the iris's outline stayed (MediaPipe's gaze in
#: the output moved 0.03-0.25 of the commanded change on woman-eyes and man-pucker); with
#: the side points only, the iris moved as a parallelogram sheared between the lids.
IRIS_RING = 0.28
#: Heights (fractions of the lid gap from the upper lid) of the ring points above and below.
_RING_V = (0.1, 0.9)
#: The ring points stay this far (eye widths) inside the corners.
_RING_MARGIN = 0.04
#: dlib68's upper and lower inner-lip midpoints (the mouth opening is their distance).
_DLIB_LIP_GAP = (62, 66)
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
#: Weight of each iris centre in eq 12 (:attr:`PointScheme.point_weights`), against 1 for
#: every other point.  Measured (benchmarks/gaze.py, held-out frames, MediaPipe's iris):
#: 4 is at least as good as 1 and 16 on woman-eyes and man-pucker, and best on their
#: most-aside frames; 1 leaves a gaze of 2-4 px among 20-odd moving points of a region.
IRIS_WEIGHT = 4.0
#: A marker set's face outline is its convex hull, enlarged by this factor about its centre
#: (markers sit on the skin, not at its edge).
_HULL_GROWTH = 1.08


@dataclass(frozen=True)
class _Layout:
    """What a named point layout knows beyond its count (None: derive from the points)."""

    n_points: int
    stable: tuple[int, ...]
    groups: dict[str, tuple[int, ...]]
    chains: tuple[tuple[int, ...], ...] | None  # warp line chains (None: Delaunay edges)
    forehead: np.ndarray | None  # derived forehead points (None: no derived points)
    outline: tuple[int, ...] | None  # face outline before the derived points (None: hull)
    inner: tuple[str, ...]  # groups that are not skin (eyes, mouth opening)
    lip_gap: tuple[int, int] | None
    by_count: bool = True  # chosen for its point count when no name is given
    iris_ring: bool = False  # derived ring points beside the irises (after the forehead)


_DLIB68 = _Layout(
    n_points=68,
    stable=_DLIB_STABLE,
    groups=_DLIB_GROUPS,
    chains=_DLIB_CHAINS,
    forehead=_FOREHEAD,
    outline=tuple(range(17)),
    inner=("right_eye", "left_eye", "inner_lips"),
    lip_gap=_DLIB_LIP_GAP,
)
_LAYOUTS: dict[str, _Layout] = {
    "dlib68": _DLIB68,
    # dlib68 and the two irises: its own groups and warp lines, the derived iris ring.
    "dlib68_iris": dataclasses.replace(
        _DLIB68,
        n_points=70,
        groups=_IRIS_GROUPS,
        chains=_IRIS_CHAINS,
        by_count=False,  # 70 points are as often a marker set
        iris_ring=True,
    ),
}
#: The known scheme names: the named layouts, and "markers" for any other point set.
SCHEME_NAMES: tuple[str, ...] = (*_LAYOUTS, "markers")


@dataclass(frozen=True)
class PointScheme:
    """The meaning of a set of control points.

    Attributes
    ----------
    name : str
        One of :data:`SCHEME_NAMES`: ``"dlib68"``, ``"dlib68_iris"`` or ``"markers"``.
    n_points : int
        Control points per frame, as tracked or read from a file.
    stable : tuple of int
        Indices of the points that the head-pose similarity is fitted on.

    Examples
    --------
    >>> scheme = scheme_for(68)
    >>> scheme.name, scheme.groups["mouth"][:3]
    ('dlib68', (48, 49, 50))
    """

    name: str
    n_points: int
    stable: tuple[int, ...]

    @property
    def _layout(self) -> _Layout | None:
        return _LAYOUTS.get(self.name)

    @property
    def groups(self) -> dict[str, tuple[int, ...]]:
        """Named index groups (jaw, brows, eyes, nose, mouth, ...); ``{"all": ...}`` for markers."""
        layout = self._layout
        return dict(layout.groups) if layout else {"all": tuple(range(self.n_points))}

    def group(self, name: str) -> tuple[int, ...]:
        """The indices of a named group, or all points when the scheme has no such group."""
        return self.groups.get(name, tuple(range(self.n_points)))

    @property
    def irises(self) -> tuple[int, ...]:
        """Indices of the iris centres (right, left), or ``()`` for a scheme without gaze."""
        return self.groups.get("irises", ())

    @property
    def point_weights(self) -> np.ndarray:
        """Weight of every point in eq 12's least squares, shape (n_extended,).

        1 for every point but the iris centres, which get :data:`IRIS_WEIGHT`: gaze
        moves them a few pixels where a smile moves the lips tens, so at weight 1
        they would hardly choose a prototype.  The derived points (1) are in no
        point set of eq 12; they are counted so that the weights index like the
        model's canvas points.
        """
        w = np.ones(self.n_extended)
        w[list(self.irises)] = IRIS_WEIGHT
        return w

    @property
    def _n_forehead(self) -> int:
        layout = self._layout
        return len(layout.forehead) if layout and layout.forehead is not None else 0

    @property
    def n_extended(self) -> int:
        """Points per frame after :meth:`extend` (forehead and iris-ring points added)."""
        layout = self._layout
        ring = 8 if layout is not None and layout.iris_ring else 0
        return self.n_points + self._n_forehead + ring

    def extend(self, points: np.ndarray) -> np.ndarray:
        """Add the derived points: the forehead (dlib68), then the iris rings (dlib68_iris).

        The ring points lie beside each iris along its eye (:data:`IRIS_RING` eye widths
        from the centre, at the centre's height between the lids), image-left then
        image-right, then above and below it near the lids: 77-80 for the subject's
        right eye, 81-84 for the left, in ``dlib68_iris``.

        Parameters
        ----------
        points : ndarray, shape (..., n_points, 2)

        Returns
        -------
        ndarray, shape (..., n_extended, 2)
        """
        points = np.asarray(points, dtype=np.float64)
        layout = self._layout
        if layout is None or layout.forehead is None:
            return points
        out = self._with_forehead(points, layout)
        if layout.iris_ring:
            out = np.concatenate([out, _iris_ring(points)], axis=-2)
        return out

    def _with_forehead(self, points: np.ndarray, layout: _Layout) -> np.ndarray:
        right = points[..., list(layout.groups["right_eye"]), :].mean(axis=-2)
        left = points[..., list(layout.groups["left_eye"]), :].mean(axis=-2)
        mid = (left + right) / 2.0
        along = left - right
        up = np.stack([along[..., 1], -along[..., 0]], axis=-1)
        forehead = (
            mid[..., None, :]
            + layout.forehead[:, 0, None] * along[..., None, :]
            + layout.forehead[:, 1, None] * up[..., None, :]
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
        layout = self._layout
        if layout is not None and layout.chains is not None:
            pairs = [(c[i], c[i + 1]) for c in layout.chains for i in range(len(c) - 1)]
            f = list(range(self.n_points, self.n_points + self._n_forehead))
            if f and layout.outline:
                pairs += [(f[i], f[i + 1]) for i in range(len(f) - 1)]
                pairs += [(layout.outline[-1], f[0]), (f[-1], layout.outline[0])]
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
        layout = self._layout
        if layout is not None and layout.outline is not None:
            forehead = points[self.n_points : self.n_points + self._n_forehead]
            return np.concatenate([points[list(layout.outline)], forehead])
        hull = points[ConvexHull(points).vertices]
        centre = hull.mean(axis=0)
        return centre + (hull - centre) * _HULL_GROWTH

    def inner_features(self, points: np.ndarray) -> list[np.ndarray]:
        """Polygons of the eyes and the mouth opening (not skin); none for markers."""
        layout = self._layout
        if layout is None:
            return []
        return [points[list(layout.groups[g])] for g in layout.inner]

    @property
    def lip_gap(self) -> tuple[int, int] | None:
        """The upper and lower inner-lip midpoints, whose distance is the mouth opening
        (dlib's 62 and 66); None for a scheme without lips."""
        layout = self._layout
        return None if layout is None else layout.lip_gap

    def mouth_opening(self, points: np.ndarray) -> np.ndarray:
        """Distance between the inner lips' midpoints, px (..., ); NaN without a lip layout."""
        points = np.asarray(points, dtype=np.float64)
        if self.lip_gap is None:
            return np.full(points.shape[:-2], np.nan)
        top, bottom = self.lip_gap
        return np.linalg.norm(points[..., bottom, :] - points[..., top, :], axis=-1)


def _iris_ring(points: np.ndarray) -> np.ndarray:
    """Four points around each iris (68, 69) in its eye, (..., 8, 2); see :data:`IRIS_RING`."""
    from .tracking._iris import eye_coordinates, from_eye_coordinates

    eyes = points[..., :68, :]
    local = eye_coordinates(eyes, points[..., 68:70, :])  # (..., 2 eyes, (u, v))
    out = []
    for du, v in ((-IRIS_RING, None), (IRIS_RING, None), (0.0, _RING_V[0]), (0.0, _RING_V[1])):
        at = local.copy()
        at[..., 0] = np.clip(at[..., 0] + du, _RING_MARGIN, 1.0 - _RING_MARGIN)
        if v is not None:
            at[..., 1] = v
        out.append(from_eye_coordinates(eyes, at))  # (..., 2 eyes, 2)
    ring = np.stack(out, axis=-3)  # (..., 4 kinds, 2 eyes, 2)
    return np.concatenate([ring[..., :, 0, :], ring[..., :, 1, :]], axis=-2)


def layout_points(name: str) -> int | None:
    """Points per frame of a named layout; None for ``markers`` (any count) or an unknown name.

    Examples
    --------
    >>> layout_points("dlib68_iris"), layout_points("markers")
    (70, None)
    """
    layout = _LAYOUTS.get(name)
    return layout.n_points if layout else None


def check_scheme_name(name: str, n_points: int) -> None:
    """Refuse a scheme name that is unknown or does not fit ``n_points`` points per frame.

    Files store the name beside the points; a name that contradicts the count
    is a damaged or hand-edited file, and reading it either way would give the
    points a wrong meaning.

    Raises
    ------
    ValueError
        With a message saying what is wrong (callers add the file's name).

    Examples
    --------
    >>> check_scheme_name("dlib68_iris", 70)
    >>> check_scheme_name("dlib68_iris", 68)
    Traceback (most recent call last):
    ...
    ValueError: scheme dlib68_iris has 70 points per frame, but the points have 68
    """
    if name not in SCHEME_NAMES:
        raise ValueError(f"unknown point scheme {name!r} (known: {', '.join(SCHEME_NAMES)})")
    layout = _LAYOUTS.get(name)
    if layout is not None and layout.n_points != n_points:
        raise ValueError(
            f"scheme {name} has {layout.n_points} points per frame, but the points have {n_points}"
        )


def scheme_for(
    n_points: int, stable: tuple[int, ...] | None = None, name: str | None = None
) -> PointScheme:
    """The scheme for ``n_points`` control points per frame.

    Parameters
    ----------
    n_points : int
        Without ``name``: 68 selects ``dlib68``; any other count (at least 3)
        ``markers`` (``dlib68_iris`` is never chosen by its count).
    stable : tuple of int, optional
        Indices of the points to fit the head pose on (default: the layout's,
        all points for ``markers``).  Without ``name``, giving them selects
        ``markers``, as a marker file that names its stable points is one.
    name : str, optional
        The scheme's name (:data:`SCHEME_NAMES`), as a track or model file stores it.

    Returns
    -------
    PointScheme

    Raises
    ------
    ValueError
        For fewer than 3 points, bad stable indices, or a name that is unknown
        or contradicts ``n_points`` (:func:`check_scheme_name`).

    Examples
    --------
    >>> scheme_for(70).name, scheme_for(70, name="dlib68_iris").group("irises")
    ('markers', (68, 69))
    """
    if n_points < 3:
        raise ValueError(f"need at least 3 control points per frame, got {n_points}")
    if name is not None:
        check_scheme_name(name, n_points)
        layout = _LAYOUTS.get(name)
        if layout is not None:
            chosen = layout.stable if stable is None else tuple(int(i) for i in stable)
            _check_stable(chosen, n_points)
            return PointScheme(name, n_points, chosen)
    elif stable is None:
        for key, layout in _LAYOUTS.items():
            if layout.by_count and layout.n_points == n_points:
                return PointScheme(key, n_points, layout.stable)
    if stable is None:
        stable = tuple(range(n_points))
    stable = tuple(int(i) for i in stable)
    _check_stable(stable, n_points)
    return PointScheme("markers", n_points, stable)


def _check_stable(stable: tuple[int, ...], n_points: int) -> None:
    if len(stable) < 2 or min(stable) < 0 or max(stable) >= n_points:
        raise ValueError(f"stable point indices must be at least 2 indices in [0, {n_points - 1}]")
