"""Iris centres inside dlib's eye contours: where each eye looks, or that it is closed.

dlib's 68 points outline each eye (points 36-41 and 42-47) but say nothing
about gaze.  The iris is the dark disc inside that outline, of a size fixed
by anatomy (its radius is about :data:`IRIS_RADIUS` of the corner-to-corner
eye width), usually cut by the lids and dotted with bright reflections of the
lights.  Each eye is found in three steps, all on a small patch resampled so
that the eye is :data:`PATCH_EYE_WIDTH` pixels wide and level (so the
constants below do not depend on the face's size or roll):

1. Reflections are removed with a grey-scale opening (OpenCV), and every
   pixel inside the eye outline gets a darkness between 0 (the bright
   sclera, the outline's 90th brightness percentile) and 1 (its 5th).
2. The disc of iris size that covers the most dark and the least bright
   pixels of the outline (a box filter of ``2 * darkness - 1`` with a disc
   kernel, :func:`cv2.filter2D`) gives the iris to a pixel.
3. Its centre is refined to a fraction of a pixel by a few mean-shift steps:
   the centroid of the darkness squared inside an anti-aliased iris disc,
   which leans towards the pupil, the darkest and most central part.

An eye counts as visible when enough of the iris disc lies inside the eye
outline (:data:`MIN_COVER`: a closed or nearly closed eye leaves a sliver)
and the disc is clearly darker than the rest of the eye (:data:`MIN_CONTRAST`:
a flat patch of skin has no iris).  Where it is not visible there is no
centre (NaN): a closed eye has no gaze, and inventing one would drive the
warp with noise.

Coordinates are pixels with pixel centres at integers, like dlib's.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import InputError

__all__ = [
    "GAZE_U_RANGE",
    "GAZE_V_RANGE",
    "IRIS_RADIUS",
    "MIN_CONTRAST",
    "MIN_COVER",
    "PATCH_EYE_WIDTH",
    "SHUT_EYE",
    "IrisEstimate",
    "IrisTracker",
    "eye_coordinates",
    "from_eye_coordinates",
    "iris_centres",
    "iris_track",
    "keep_irises_inside",
    "measure_irises",
    "place_irises",
    "transfer_gaze",
]

#: The eye contours of the iBUG 68-point layout: the subject's right eye (image left)
#: first; in each, points 0 and 3 of the six are the corners.
EYES: tuple[tuple[int, ...], tuple[int, ...]] = (tuple(range(36, 42)), tuple(range(42, 48)))
#: Corner-to-corner eye width, in pixels, of the resampled eye patch.
PATCH_EYE_WIDTH = 48.0
#: Iris radius as a fraction of the corner-to-corner eye width.  The iris is about
#: 11.7 mm across in adults; MediaPipe's iris radius over dlib's eye width has medians of
#: 0.23-0.26 on the four shared clips.
IRIS_RADIUS = 0.24
#: Patch size (width, height) in eye widths around the eye contour's centroid.
_PATCH_SIZE = (1.6, 1.0)
#: Side, in patch pixels, of the grey opening that removes the lights' reflections (they
#: are 2-5 px across at 48 px per eye width; the iris is 23).
_HIGHLIGHT = 5
#: Outline pixels trimmed (patch pixels) so that the lashes on the lid margins do not count.
_ERODE = 1
#: Brightness percentiles inside the outline that map to darkness 1 and 0.
_DARK_PERCENTILE, _BRIGHT_PERCENTILE = 5.0, 90.0
#: Exponent of the darkness in the centroid (2: the pupil pulls harder than the iris).
_POWER = 2.0
_MEAN_SHIFT_STEPS = 3
#: Least fraction of the iris disc's area inside the (trimmed) eye outline for a visible iris.
#: Chosen on man-pucker and woman-eyes against MediaPipe's lid gap: open eyes cover 0.35-1,
#: shut ones 0.1-0.4 (dlib leaves a shut eye's outline a little open); 0.33-0.37 misclassify
#: about as few, 0.34 keeps a narrow-eyed man's open eyes.
MIN_COVER = 0.34
#: Least Weber contrast, (rest - disc) / rest, of the eye's brightness outside and inside the
#: iris disc for a visible iris: a flat patch has none, open eyes on the clips 0.1-0.5.  It
#: does not tell a shut eye's dark lash line from an iris.
MIN_CONTRAST = 0.05
#: Eyes narrower than this (frame pixels) are too small to hold a measurable iris.
_MIN_EYE_WIDTH = 6.0
_OPENING = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (_HIGHLIGHT, _HIGHLIGHT))


@dataclass(frozen=True)
class IrisEstimate:
    """One eye's iris, with the evidence behind its visibility.

    Attributes
    ----------
    centre : ndarray, shape (2,)
        Iris centre (x, y) in frame pixels; NaN when not visible.
    visible : bool
        Whether the eye is open enough, and the iris dark enough, to locate it.
    radius : float
        The iris radius assumed, in frame pixels (:data:`IRIS_RADIUS` of the eye width).
    cover : float
        Fraction of the iris disc's area inside the eye outline (0 for a shut eye).
    contrast : float
        Weber contrast of the rest of the eye against the iris disc.
    """

    centre: np.ndarray
    visible: bool
    radius: float
    cover: float
    contrast: float


def check_eyes(frame, points, purpose: str, inside: bool = True) -> np.ndarray:
    """``points`` as float64 after checking a frame and its eye points; InputError otherwise.

    ``purpose`` ends the point-count message ("to find the irises"); with
    ``inside`` the eye points must lie in the frame too.  The validator of
    everything that reads dlib's eyes from an image (this module and the lid
    correction).
    """
    if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8:
        kind = frame.dtype if isinstance(frame, np.ndarray) else type(frame).__name__
        raise InputError(f"the frame must be an RGB uint8 array, got {kind}")
    if frame.ndim != 3 or frame.shape[2] != 3 or min(frame.shape[:2]) < 1:
        raise InputError(f"the frame must have shape (H, W, 3), got {frame.shape}")
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 48:
        raise InputError(
            f"need dlib's 68 points (or more) as an (N, 2) array {purpose}, got shape {pts.shape}"
        )
    h, w = frame.shape[:2]
    for k in range(36, 48):
        x, y = pts[k]
        if not (np.isfinite(x) and np.isfinite(y)):
            raise InputError(f"eye point {k} is not a finite number: ({x}, {y})")
        if inside and not (-0.5 <= x <= w - 0.5 and -0.5 <= y <= h - 0.5):
            raise InputError(f"eye point {k} at ({x:.1f}, {y:.1f}) lies outside the {w}x{h} frame")
    return pts


def eye_patch(grey: np.ndarray, contour: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """One eye's level patch, reflections removed, and its patch-to-frame affine.

    The patch is :data:`PATCH_EYE_WIDTH` pixels per corner-to-corner eye width,
    ``_PATCH_SIZE`` eye widths around the contour's centroid, level along the
    corners, after a grey opening of ``_HIGHLIGHT`` pixels; None for an eye
    narrower than ``_MIN_EYE_WIDTH`` frame pixels.  Shared by the iris search and
    the lid correction, so both read the same pixels.

    Parameters
    ----------
    grey : ndarray, shape (H, W), float32
    contour : ndarray, shape (6, 2)
        The eye's six dlib points in ``grey``'s pixels (0 and 3 the corners).
    """
    c0, c1 = contour[0], contour[3]
    width = float(np.linalg.norm(c1 - c0))
    if width < _MIN_EYE_WIDTH:
        return None
    along = (c1 - c0) / width
    a = (width / PATCH_EYE_WIDTH) * np.array([[along[0], -along[1]], [along[1], along[0]]])
    pw = round(_PATCH_SIZE[0] * PATCH_EYE_WIDTH)
    ph = round(_PATCH_SIZE[1] * PATCH_EYE_WIDTH)
    t = contour.mean(axis=0) - a @ np.array([(pw - 1) / 2, (ph - 1) / 2])
    to_frame = np.hstack([a, t[:, None]])
    patch = cv2.warpAffine(
        grey,
        to_frame,
        (pw, ph),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return cv2.morphologyEx(patch, cv2.MORPH_OPEN, _OPENING), to_frame


def _disc(radius: float) -> np.ndarray:
    n = int(np.ceil(radius))
    y, x = np.mgrid[-n : n + 1, -n : n + 1]
    return (x * x + y * y <= radius * radius).astype(np.float32)


def _eye(grey: np.ndarray, contour: np.ndarray) -> IrisEstimate:
    """The iris of one eye (``contour``: its six dlib points) in a float32 grey frame."""
    radius = IRIS_RADIUS * float(np.linalg.norm(contour[3] - contour[0]))
    none = IrisEstimate(np.full(2, np.nan), False, radius, 0.0, 0.0)
    made = eye_patch(grey, contour)
    if made is None:
        return none
    patch, to_frame = made
    ph, pw = patch.shape
    a, t = to_frame[:, :2], to_frame[:, 2]
    local = (contour - t) @ np.linalg.inv(a).T
    mask = np.zeros((ph, pw), np.uint8)
    cv2.fillPoly(mask, [np.round(local * 16).astype(np.int32)], 1, shift=4)
    if _ERODE:
        mask = cv2.erode(mask, np.ones((2 * _ERODE + 1,) * 2, np.uint8))
    inside = mask.astype(bool)
    if inside.sum() < 4:
        return none
    lo, hi = np.percentile(patch[inside], [_DARK_PERCENTILE, _BRIGHT_PERCENTILE])
    dark = np.clip((hi - patch) / max(hi - lo, 1.0), 0.0, 1.0)
    r = IRIS_RADIUS * PATCH_EYE_WIDTH
    maskf = mask.astype(np.float32)
    score = cv2.filter2D((2 * dark - 1) * maskf, -1, _disc(r), borderType=cv2.BORDER_CONSTANT)
    score[~inside] = -np.inf
    v, u = np.unravel_index(int(np.argmax(score)), score.shape)
    centre = np.array([u, v], dtype=np.float64)
    yy, xx = np.mgrid[:ph, :pw].astype(np.float64)
    weight = dark.astype(np.float64) ** _POWER * maskf
    for _ in range(_MEAN_SHIFT_STEPS):
        disc = np.clip(r + 0.5 - np.hypot(xx - centre[0], yy - centre[1]), 0.0, 1.0)
        wd = disc * weight
        total = wd.sum()
        if total <= 0:
            break
        centre = np.array([(wd * xx).sum(), (wd * yy).sum()]) / total
    disc = np.clip(r + 0.5 - np.hypot(xx - centre[0], yy - centre[1]), 0.0, 1.0) * maskf
    rest = maskf - disc
    cover = float(disc.sum() / (np.pi * r * r))
    contrast = 0.0
    if disc.sum() > 0 and rest.sum() > 0:
        mean_in = float((disc * patch).sum() / disc.sum())
        mean_out = float((rest * patch).sum() / rest.sum())
        contrast = (mean_out - mean_in) / max(mean_out, 1.0)
    visible = cover >= MIN_COVER and contrast >= MIN_CONTRAST
    at = to_frame[:, :2] @ centre + to_frame[:, 2]
    return IrisEstimate(at if visible else np.full(2, np.nan), visible, radius, cover, contrast)


def measure_irises(frame: np.ndarray, points: np.ndarray) -> tuple[IrisEstimate, IrisEstimate]:
    """Both irises of a tracked frame, with the evidence for each eye's visibility.

    Parameters
    ----------
    frame : ndarray, shape (H, W, 3), uint8
        RGB frame.
    points : ndarray, shape (N, 2)
        dlib's 68 landmarks of the frame (``N >= 68``; extra points such as the derived
        forehead are ignored).  Only the eye contours, 36-41 and 42-47, are used.

    Returns
    -------
    tuple of IrisEstimate
        The subject's right eye (image left, points 36-41), then the left.

    Raises
    ------
    InputError
        For a frame that is not RGB uint8, points of the wrong shape, or an eye point
        that is not finite or lies outside the frame.

    Examples
    --------
    >>> right, left = measure_irises(frame, points)  # doctest: +SKIP
    >>> right.visible, right.cover  # doctest: +SKIP
    (True, 0.71)
    """
    pts = check_eyes(frame, points, "to find the irises")
    grey = cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY).astype(np.float32)
    right, left = (_eye(grey, pts[list(eye)]) for eye in EYES)
    return right, left


def iris_centres(frame: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The iris centre of each eye, and whether each eye shows its iris.

    Parameters
    ----------
    frame : ndarray, shape (H, W, 3), uint8
        RGB frame.
    points : ndarray, shape (N, 2)
        dlib's 68 landmarks of the frame (``N >= 68``); eye contours 36-41 and 42-47.

    Returns
    -------
    centres : ndarray, shape (2, 2)
        (x, y) of the subject's right iris (image left), then the left; NaN for an eye
        that is not visible.
    visible : ndarray of bool, shape (2,)
        False for a closed eye (or one whose iris cannot be told from its surroundings).

    Raises
    ------
    InputError
        As :func:`measure_irises`.

    Examples
    --------
    A drawn eye: a white almond with a dark disc 1.3 px right of its middle.

    >>> import cv2, numpy as np
    >>> frame = np.full((60, 80, 3), 170, np.uint8)
    >>> eye = np.array([[20, 30], [30, 22], [50, 22], [60, 30], [50, 38], [30, 38]])
    >>> _ = cv2.fillPoly(frame, [eye], (235, 235, 235))
    >>> iris = np.zeros((60, 80), np.uint8)
    >>> _ = cv2.circle(iris, (41, 30), 9, 1, -1)
    >>> frame[(iris > 0) & (frame[..., 0] == 235)] = 60
    >>> points = np.zeros((68, 2))
    >>> points[36:42] = points[42:48] = eye
    >>> centres, visible = iris_centres(frame, points)
    >>> np.round(centres[0]).tolist(), visible.tolist()
    ([41.0, 30.0], [True, True])
    """
    estimates = measure_irises(frame, points)
    return np.stack([e.centre for e in estimates]), np.array([e.visible for e in estimates])


def iris_track(
    frames: Iterable[np.ndarray], points: np.ndarray, found: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`iris_centres` for every frame of a track.

    Parameters
    ----------
    frames : iterable of ndarray, shape (H, W, 3), uint8
        The track's RGB frames, one per row of ``points``.
    points : ndarray, shape (N, n_points, 2)
        dlib68 points of every frame.
    found : ndarray of bool, shape (N,), optional
        Frames with a face (default: frames whose eye points are all finite).

    Returns
    -------
    centres : ndarray, shape (N, 2, 2)
        NaN where an eye is not visible or the frame has no face.
    visible : ndarray of bool, shape (N, 2)

    Raises
    ------
    InputError
        When the frames and the points do not pair up, or as :func:`measure_irises`
        (the message names the frame).

    Examples
    --------
    >>> frames = source.iter_frames()  # doctest: +SKIP
    >>> centres, visible = iris_track(frames, track.points, track.found)  # doctest: +SKIP
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 3 or points.shape[-1] != 2:
        raise InputError(f"points must have shape (N, n_points, 2), got {points.shape}")
    n = len(points)
    if found is None:
        found = np.isfinite(points[:, 36:48] if points.shape[1] >= 48 else points).all(axis=(1, 2))
    found = np.asarray(found, dtype=bool)
    if found.shape != (n,):
        raise InputError(f"found must have shape ({n},), got {found.shape}")
    centres = np.full((n, 2, 2), np.nan)
    visible = np.zeros((n, 2), bool)
    count = 0
    for k, frame in enumerate(frames):
        if k >= n:
            raise InputError(f"more frames than the {n} rows of points")
        count += 1
        if not found[k]:
            continue
        try:
            centres[k], visible[k] = iris_centres(frame, points[k])
        except InputError as exc:
            raise InputError(f"frame {k}: {exc}") from None
    if count != n:
        raise InputError(f"{count} frames for {n} rows of points")
    return centres, visible


# ------------------------------------------------------------------ irises as control points
#: The lids of each eye in dlib's layout: (outer-to-inner corner pair, upper lid, lower lid),
#: every lid listed from the corner the eye's ``u`` axis starts at (image left) to the other.
_LIDS: tuple[tuple[tuple[int, int], tuple[int, int], tuple[int, int]], ...] = (
    ((36, 39), (37, 38), (41, 40)),
    ((42, 45), (43, 44), (47, 46)),
)
#: Where an iris control point may lie in its eye's coordinates (:func:`eye_coordinates`):
#: ``u`` along the corners, ``v`` from the upper lid (0) to the lower (1).  The margins keep
#: the point off the outline, so that the triangles of the warp mesh around it keep an area
#: and their orientation while the lids move (an iris centre half under the upper lid, as
#: the detector finds in a squint, would otherwise lie above the upper lid's points).
GAZE_U_RANGE = (0.15, 0.85)
GAZE_V_RANGE = (0.2, 0.8)
#: The eye coordinates of an iris that is not visible (a shut eye): the middle of the lid
#: line, between the upper and the lower lid's midpoints.
SHUT_EYE = (0.5, 0.5)


def _eye_frames(points: np.ndarray):
    """Per eye: the corner c0, the along and across unit vectors and the width, (..., 2)."""
    out = []
    for (a, b), _, _ in _LIDS:
        c0, c1 = points[..., a, :], points[..., b, :]
        width = np.maximum(np.linalg.norm(c1 - c0, axis=-1), 1e-9)
        along = (c1 - c0) / width[..., None]
        across = np.stack([-along[..., 1], along[..., 0]], axis=-1)  # image-down for a level eye
        out.append((c0, along, across, width))
    return out


def _lid_heights(points: np.ndarray, eye: int, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heights (in eye widths, across the corner line) of the upper and lower lid at ``u``."""
    c0, along, across, width = _eye_frames(points)[eye]
    _, upper, lower = _LIDS[eye]
    flat_u = np.reshape(u, -1)
    lead = points.shape[:-2]
    heights = []
    for lid in (upper, lower):
        q = [(points[..., k, :] - c0) for k in lid]
        zero, one = np.zeros(lead), np.ones(lead)
        xs = np.stack([zero, *[(d * along).sum(-1) / width for d in q], one], -1)
        ys = np.stack([zero, *[(d * across).sum(-1) / width for d in q], zero], -1)
        xs = np.clip(np.maximum.accumulate(xs, axis=-1), 0.0, 1.0)  # knots in order along u
        xs2, ys2 = xs.reshape(-1, 4), ys.reshape(-1, 4)
        h = np.array([np.interp(flat_u[i], xs2[i], ys2[i]) for i in range(len(flat_u))])
        heights.append(h.reshape(np.shape(u)))
    return heights[0], heights[1]


def eye_coordinates(points: np.ndarray, irises: np.ndarray) -> np.ndarray:
    """Where each iris lies in its eye: ``(u, v)``, u along the corners, v from lid to lid.

    ``u`` is 0 at the image-left corner of the eye (point 36 or 42) and 1 at the
    other (39 or 45), measured along the corner line; ``v`` is 0 on the upper
    lid and 1 on the lower, at that ``u`` (the lids are the polylines through
    dlib's lid points).  Both eyes' ``u`` grow towards the image's right, so a
    gaze to one side moves both the same way: these coordinates carry a gaze
    from one face to another (:func:`from_eye_coordinates`).

    Parameters
    ----------
    points : ndarray, shape (..., N, 2)
        dlib68 points (``N >= 48``).
    irises : ndarray, shape (..., 2, 2)
        The right then the left iris centre (NaN allowed: NaN out).

    Returns
    -------
    ndarray, shape (..., 2, 2)
        ``(u, v)`` of the right, then the left iris (v is 0.5 where the eye is shut
        to a line, whose lids give no height).

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.zeros((48, 2))
    >>> pts[36:42] = pts[42:48] = [[0, 0], [3, -2], [6, -2], [9, 0], [6, 2], [3, 2]]
    >>> eye_coordinates(pts, np.array([[6.0, 1.0], [4.5, 0.0]])).round(3).tolist()
    [[0.667, 0.75], [0.5, 0.5]]
    """
    points = np.asarray(points, dtype=np.float64)
    irises = np.asarray(irises, dtype=np.float64)
    out = np.empty(irises.shape)
    for eye, (c0, along, across, width) in enumerate(_eye_frames(points)):
        d = irises[..., eye, :] - c0
        u = (d * along).sum(-1) / width
        h = (d * across).sum(-1) / width
        top, bottom = _lid_heights(points, eye, np.nan_to_num(u, nan=0.5))
        gap = bottom - top
        v = np.where(np.abs(gap) > 1e-9, (h - top) / np.where(np.abs(gap) > 1e-9, gap, 1.0), 0.5)
        out[..., eye, 0], out[..., eye, 1] = u, np.where(np.isfinite(u), v, np.nan)
    return out


def from_eye_coordinates(points: np.ndarray, coordinates: np.ndarray) -> np.ndarray:
    """Frame positions of eye coordinates ``(u, v)`` (:func:`eye_coordinates`) in ``points``' eyes.

    Parameters
    ----------
    points : ndarray, shape (..., N, 2)
        dlib68 points (``N >= 48``).
    coordinates : ndarray, shape (..., 2, 2)
        ``(u, v)`` of the right, then the left iris.

    Returns
    -------
    ndarray, shape (..., 2, 2)

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.zeros((48, 2))
    >>> pts[36:42] = pts[42:48] = [[0, 0], [3, -2], [6, -2], [9, 0], [6, 2], [3, 2]]
    >>> from_eye_coordinates(pts, np.array([[2 / 3, 0.75], [0.5, 0.5]])).round(3).tolist()
    [[6.0, 1.0], [4.5, 0.0]]
    """
    points = np.asarray(points, dtype=np.float64)
    coordinates = np.asarray(coordinates, dtype=np.float64)
    out = np.empty(coordinates.shape)
    for eye, (c0, along, across, width) in enumerate(_eye_frames(points)):
        u, v = coordinates[..., eye, 0], coordinates[..., eye, 1]
        top, bottom = _lid_heights(points, eye, u)
        h = top + v * (bottom - top)
        out[..., eye, :] = c0 + width[..., None] * (u[..., None] * along + h[..., None] * across)
    return out


def place_irises(
    points: np.ndarray, centres: np.ndarray, visible: np.ndarray | None = None
) -> np.ndarray:
    """The iris control points of a frame (or frames): inside each eye, valid for the warp mesh.

    A visible iris keeps its centre, moved inside the eye's opening
    (:data:`GAZE_U_RANGE`, :data:`GAZE_V_RANGE`) where the detector put it
    under a lid; an eye that shows no iris gets the middle of its lid line
    (:data:`SHUT_EYE`), which a closing eye's lids close over, so that the
    warp closes the eye over the iris and a shut eye shows none.

    Parameters
    ----------
    points : ndarray, shape (..., N, 2)
        dlib68 points (``N >= 48``).
    centres : ndarray, shape (..., 2, 2)
        Iris centres, right then left; NaN for an eye not visible.
    visible : ndarray of bool, shape (..., 2), optional
        Default: where ``centres`` is finite.

    Returns
    -------
    ndarray, shape (..., 2, 2)

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.zeros((48, 2))
    >>> pts[36:42] = pts[42:48] = [[0, 0], [3, -2], [6, -2], [9, 0], [6, 2], [3, 2]]
    >>> centres = np.array([[4.0, -3.0], [np.nan, np.nan]])
    >>> place_irises(pts, centres).round(2).tolist()  # above the lid: moved in; shut: middle
    [[4.0, -1.2], [4.5, 0.0]]
    """
    centres = np.asarray(centres, dtype=np.float64)
    if visible is None:
        visible = np.isfinite(centres).all(axis=-1)
    visible = np.asarray(visible, dtype=bool) & np.isfinite(centres).all(axis=-1)
    local = eye_coordinates(points, np.where(visible[..., None], centres, 0.0))
    local[..., 0] = np.clip(local[..., 0], *GAZE_U_RANGE)
    local[..., 1] = np.clip(local[..., 1], *GAZE_V_RANGE)
    local = np.where(visible[..., None], local, np.array(SHUT_EYE))
    return from_eye_coordinates(points, local)


def keep_irises_inside(points: np.ndarray) -> np.ndarray:
    """Move the irises (68, 69) of ``dlib68_iris`` points inside the eyes, as :func:`place_irises`.

    Used after the track is smoothed: the smoothing moves every point on its own,
    and may take an iris point a little over a lid.

    Parameters
    ----------
    points : ndarray, shape (..., 70, 2)

    Returns
    -------
    ndarray, shape (..., 70, 2)
        A copy; NaN rows (no face) stay NaN.
    """
    points = np.array(points, dtype=np.float64)
    ok = np.isfinite(points).all(axis=(-1, -2))
    if not ok.any():
        return points
    inner = points[ok]
    local = eye_coordinates(inner, inner[..., 68:70, :])
    local[..., 0] = np.clip(local[..., 0], *GAZE_U_RANGE)
    local[..., 1] = np.clip(local[..., 1], *GAZE_V_RANGE)
    inner[..., 68:70, :] = from_eye_coordinates(inner, local)
    points[ok] = inner
    return points


class IrisTracker:
    """A dlib68 tracker that adds the two iris centres: the ``dlib68_iris`` layout.

    Each frame is tracked by ``base``, then its irises found inside dlib's eye
    outlines (:func:`measure_irises`) and placed by :func:`place_irises`
    (a shut eye's point on its lid line).  ``track_frames`` smooths the iris
    points along their optical flow with the rest, then calls :meth:`finish`.

    Parameters
    ----------
    base : Tracker, optional
        A ``dlib68`` tracker (default a new :class:`~facedetail.tracking.DlibTracker`).

    Examples
    --------
    >>> tracker = IrisTracker()  # doctest: +SKIP
    >>> tracker(frame).shape  # doctest: +SKIP
    (70, 2)
    """

    scheme_name = "dlib68_iris"
    n_points = 70

    def __init__(self, base=None) -> None:
        from ._dlib import dlib68_base

        self.base = dlib68_base(base, "gaze needs dlib's 68 points to find the irises in")

    def __call__(self, frame: np.ndarray) -> np.ndarray | None:
        """dlib's 68 points of the face in ``frame`` and its two irises, (70, 2), or None."""
        pts = self.base(frame)
        if pts is None:
            return None
        pts = np.asarray(pts, dtype=np.float64)
        try:
            centres, visible = iris_centres(frame, pts)
        except InputError:  # an eye point outside the frame: its iris cannot be seen
            centres, visible = np.full((2, 2), np.nan), np.zeros(2, bool)
        return np.concatenate([pts, place_irises(pts, centres, visible)])

    def reset(self) -> None:
        """Forget the base tracker's state."""
        self.base.reset()

    def finish(self, points: np.ndarray) -> np.ndarray:
        """A smoothed track's irises moved back inside their eyes (:func:`keep_irises_inside`).

        The base tracker's own ``finish`` (a :class:`~facedetail.tracking.LidTracker`'s
        uncrossing of the lids) comes first, so that the irises go inside the final lids.
        """
        finish = getattr(self.base, "finish", None)
        if finish is not None:
            points = finish(points)
        return keep_irises_inside(points)


def transfer_gaze(
    driver: np.ndarray, driver_neutral: int, actor: np.ndarray, actor_neutral: np.ndarray
) -> np.ndarray:
    """The actor's iris points for a driver's gaze: eye coordinates moved as the driver's moved.

    Retargeting moves every point by the driver's motion, scaled to the
    actor's face; for the irises that is wrong in two ways: the actor's eyes
    are shaped otherwise (an iris moved 3 px in a narrow eye is a glance, in a
    wide one a nudge), and when the lids close over a retargeted iris point
    it need not lie on the actor's lid line.  Here each iris keeps the
    driver's change of eye coordinates (:func:`eye_coordinates`) since the
    driver's neutral, added to the actor's neutral ones, and is placed in the
    actor's (retargeted) eyes inside the opening (:data:`GAZE_U_RANGE`,
    :data:`GAZE_V_RANGE`), so it follows the actor's lids.

    Parameters
    ----------
    driver : ndarray, shape (T, 70, 2)
        The driver's ``dlib68_iris`` points.
    driver_neutral : int
        The driver's neutral frame.
    actor : ndarray, shape (T, N, 2)
        The actor's target points (``N >= 48``: dlib68's eyes), e.g. retargeted.
    actor_neutral : ndarray, shape (70, 2)
        The actor's neutral ``dlib68_iris`` points.

    Returns
    -------
    ndarray, shape (T, 2, 2)
        The actor's right and left iris points in every frame.

    Examples
    --------
    >>> irises = transfer_gaze(drv, 0, retargeted, model.points[0])  # doctest: +SKIP
    >>> retargeted[:, 68:70] = irises  # doctest: +SKIP
    """
    driver = np.asarray(driver, dtype=np.float64)
    local = eye_coordinates(driver[..., :68, :], driver[..., 68:70, :])
    change = local - local[driver_neutral]
    neutral = np.asarray(actor_neutral, dtype=np.float64)
    base = eye_coordinates(neutral[:68], neutral[68:70])
    moved = base + change
    moved[..., 0] = np.clip(moved[..., 0], *GAZE_U_RANGE)
    moved[..., 1] = np.clip(moved[..., 1], *GAZE_V_RANGE)
    return from_eye_coordinates(np.asarray(actor, dtype=np.float64), moved)
