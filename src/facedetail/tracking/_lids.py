"""Lids moved to the eye opening the image shows: dlib's loose eyes, tightened.

dlib's 68-point predictor keeps a shut eye's outline open: on man-mouth a
shut eye's lid gap reads 0.55 of his open eye in dlib's points, 0.26-0.32 by
MediaPipe's face mesh; retargeted to another face, such a blink never shuts
her eye.  The image says more than the predictor: an open eye shows the iris's
left and right edges (the limbus) and the corners of the sclera, strong
*horizontal* changes of brightness, over every row of the opening; a shut
eye is a lash line and lid skin, whose brightness changes only from row to
row.  So, on a patch resampled level and :data:`~facedetail.tracking._iris.PATCH_EYE_WIDTH`
pixels per eye width (the iris detector's patch), with the lights' reflections
removed by a grey opening:

1. each row's horizontal gradient strength is the :data:`_ROW_PERCENTILE`
   percentile of ``|d/dx|`` (Sobel) over the columns between the corners,
   divided by the strength of the lid edges in the same patch (the 90th
   percentile over rows of each row's median ``|d/dy|``: the lash line and the
   lid margins, there whether the eye is open or shut), so that it depends
   neither on lighting and skin nor on how sharp the video is;
2. the aperture is the number of rows whose strength passes
   :data:`EDGE_THRESHOLD`, counted softly (a ramp :data:`EDGE_SOFTNESS` wide,
   so that it changes smoothly with the image), in eye widths;
3. dlib's lid gap (mean of its two upper-lower pairs) is only ever reduced,
   to :data:`APERTURE_SCALE` times that aperture where that is smaller: the
   count misses the rows next to the lids where the edges fade (so it reads
   below the real gap of an open eye, hence the scale, and the correction never
   opens an eye dlib has narrower).  The upper lid points move most, the lower
   :data:`LOWER_SHARE` of the way, as in a blink; the corners stay.

The constants were chosen on man-mouth and woman-eyes against MediaPipe's lid
gap (``benchmarks/lids.py``: correlation per eye 0.75/0.71 -> 0.87/0.85 on
man-mouth, 0.98/0.98 -> 0.99/0.99 on woman-eyes) and checked on man-pucker
(0.86/0.84 -> 0.89/0.90, shut eyes 0.45 -> 0.12 of open) and woman-frown, where it
narrows open eyes (her dim, soft eyes show weak iris edges; correlation
0.94/0.95 -> 0.89/0.92, median opening 0.24 -> 0.10): so the correction is off
by default (:data:`facedetail.tracking.LIDS_DEFAULT`).
"""

from __future__ import annotations

import cv2
import numpy as np

from ._iris import EYES, PATCH_EYE_WIDTH, check_eyes, eye_patch

__all__ = [
    "APERTURE_SCALE",
    "EDGE_SOFTNESS",
    "EDGE_THRESHOLD",
    "LOWER_SHARE",
    "LidTracker",
    "correct_lids",
    "eye_apertures",
]

#: Least row strength (horizontal gradient over the lid edges' strength) counted as a row
#: of the open eye.  Chosen on man-mouth and woman-eyes from 0.3-0.8: at 0.6 a shut eye
#: keeps 0.11-0.14 of its open gap, at 0.7 0.04 (and the least correlation of an eye with
#: MediaPipe is 0.886); normalizing by the patch's brightness range instead was worse
#: (0.858 at best, shut 0.17).
EDGE_THRESHOLD = 0.7
#: Width of the soft ramp around :data:`EDGE_THRESHOLD` (half of it).
EDGE_SOFTNESS = 0.35
#: The lid gap allowed, per eye width of aperture counted (1, 1.3, 1.6 tried on the decide
#: clips: 1.3 shuts shut eyes best, 0.04 of open at most, with the same correlation).
APERTURE_SCALE = 1.3
#: How much of a lid pair's closing the lower lid does (in a blink the upper lid drops).
LOWER_SHARE = 0.3
#: Percentile over the columns of each row's horizontal gradient (the limbus spans a few
#: columns of the row, so a high percentile, not the mean).
_ROW_PERCENTILE = 90.0
#: Percentile over the rows of their median vertical gradient: the lid edges' strength.
_LID_PERCENTILE = 90.0
#: Columns between these fractions of the corner-to-corner width count.
_COLUMNS = (0.15, 0.85)
#: How the eye validator's point-count message ends here.
_PURPOSE = "to correct the lids"
#: Upper and lower lid pairs of each eye, dlib's indices (upper, lower) facing each other.
_PAIRS = (((37, 41), (38, 40)), ((43, 47), (44, 46)))


def _percentiles(values: np.ndarray, qs: tuple[float, ...]) -> list[float]:
    """``np.percentile(values, qs)`` (linear), by partial sorting: a fifth of the time."""
    pos = [q / 100.0 * (len(values) - 1) for q in qs]
    ranks = sorted(
        {int(np.floor(x)) for x in pos} | {min(int(np.floor(x)) + 1, len(values) - 1) for x in pos}
    )
    part = np.partition(values, ranks)
    out = []
    for x in pos:
        i = int(np.floor(x))
        j = min(i + 1, len(values) - 1)
        out.append(float(part[i] + (x - i) * (part[j] - part[i])))
    return out


def _row_percentile(a: np.ndarray, q: float) -> np.ndarray:
    """``np.percentile(a, q, axis=1)`` (linear) of a small 2-D array, by sorting its rows."""
    s = np.sort(a, axis=1)
    x = q / 100.0 * (a.shape[1] - 1)
    i = int(np.floor(x))
    j = min(i + 1, a.shape[1] - 1)
    return s[:, i] + (x - i) * (s[:, j] - s[:, i])


def _aperture(grey: np.ndarray, contour: np.ndarray) -> float:
    """Open rows of one eye (its six dlib points) in a grey image, in eye widths (NaN: tiny)."""
    made = eye_patch(grey, contour)
    if made is None:
        return float("nan")
    patch = made[0]
    pw = patch.shape[1]
    gx = np.abs(cv2.Sobel(patch, cv2.CV_32F, 1, 0, ksize=3))
    gy = np.abs(cv2.Sobel(patch, cv2.CV_32F, 0, 1, ksize=3))
    x0 = (pw - PATCH_EYE_WIDTH) / 2
    lo, hi = (int(x0 + f * PATCH_EYE_WIDTH) for f in _COLUMNS)
    lids = _percentiles(_row_percentile(gy[:, lo:hi], 50.0), (_LID_PERCENTILE,))[0]
    strength = _row_percentile(gx[:, lo:hi], _ROW_PERCENTILE) / max(lids, 1e-3)
    rows = np.clip((strength - EDGE_THRESHOLD) / EDGE_SOFTNESS + 0.5, 0.0, 1.0)
    return float(rows.sum() / PATCH_EYE_WIDTH)


def eye_apertures(frame: np.ndarray, points: np.ndarray) -> np.ndarray:
    """How open each eye looks in the image, in eye widths: (right, left).

    Parameters
    ----------
    frame : ndarray, shape (H, W, 3), uint8
        RGB frame.
    points : ndarray, shape (N, 2)
        dlib's 68 points (``N >= 48``); the eye contours 36-41 and 42-47 place the patches.

    Returns
    -------
    ndarray, shape (2,)
        The rows of each eye with iris or sclera edges, over the eye width (0 for a
        shut eye; an open one reads a little under its lid gap); NaN for an eye under
        6 px wide.

    Raises
    ------
    InputError
        For a frame that is not RGB uint8, or eye points of the wrong shape or not finite.

    Examples
    --------
    >>> import numpy as np
    >>> frame = np.full((40, 60, 3), 150, np.uint8)
    >>> points = np.zeros((68, 2))
    >>> points[36:42] = points[42:48] = [[10, 20], [20, 15], [30, 15], [40, 20], [30, 25], [20, 25]]
    >>> eye_apertures(frame, points).tolist()  # flat skin: no opening
    [0.0, 0.0]
    """
    return _apertures(frame, check_eyes(frame, points, _PURPOSE, inside=False))


def _apertures(frame: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """:func:`eye_apertures` of checked input."""
    # Only the region around the eyes is made grey (the patches reach 0.8 eye widths out).
    eyes = pts[36:48]
    reach = 0.5 * max(float(np.ptp(eyes[:, 0])), 1.0)  # about 1.2 eye widths
    h, w = frame.shape[:2]
    x0, y0 = (max(int(np.floor(v - reach)), 0) for v in eyes.min(axis=0))
    x1, y1 = int(np.ceil(eyes[:, 0].max() + reach)) + 1, int(np.ceil(eyes[:, 1].max() + reach)) + 1
    x0, y0, x1, y1 = (
        min(x0, w - 1),
        min(y0, h - 1),
        min(max(x1, x0 + 1), w),
        min(max(y1, y0 + 1), h),
    )
    crop = np.ascontiguousarray(frame[y0:y1, x0:x1])
    grey = cv2.cvtColor(crop, cv2.COLOR_RGB2GRAY).astype(np.float32)
    offset = np.array([x0, y0], dtype=np.float64)
    return np.array([_aperture(grey, pts[list(eye)] - offset) for eye in EYES])


def correct_lids(frame: np.ndarray, points: np.ndarray) -> np.ndarray:
    """dlib's points with each eye's lids closed down to the opening the image shows.

    Where :data:`APERTURE_SCALE` times :func:`eye_apertures` is below dlib's lid
    gap (the mean of the gaps 37-41 and 38-40, or 43-47 and 44-46, across the
    corner line, in eye widths), the four lid points of that eye move towards each
    other until the gap is that (the upper lid ``1 - LOWER_SHARE``
    of the way); the corners and every other point stay.  An eye the image shows
    open as wide as dlib has it, or wider, is left as it is.

    Parameters
    ----------
    frame : ndarray, shape (H, W, 3), uint8
        RGB frame.
    points : ndarray, shape (N, 2)
        dlib's 68 points (``N >= 68``; extra points are kept).

    Returns
    -------
    ndarray, shape (N, 2)
        A corrected copy.

    Raises
    ------
    InputError
        As :func:`eye_apertures`.

    Examples
    --------
    >>> import numpy as np
    >>> frame = np.full((40, 60, 3), 150, np.uint8)  # flat skin: the eyes are shut
    >>> points = np.zeros((68, 2))
    >>> points[36:42] = points[42:48] = [[10, 20], [20, 15], [30, 15], [40, 20], [30, 25], [20, 25]]
    >>> correct_lids(frame, points)[[37, 41], 1].round(2).tolist()
    [22.0, 22.0]
    """
    pts = check_eyes(frame, points, _PURPOSE, inside=False)
    out = pts.copy()
    for eye, aperture in zip(EYES, _apertures(frame, pts), strict=True):
        if not np.isfinite(aperture):
            continue
        c0, c1 = pts[eye[0]], pts[eye[3]]
        width = float(np.linalg.norm(c1 - c0))
        across = np.array([-(c1 - c0)[1], (c1 - c0)[0]]) / width  # image-down for a level eye
        pairs = _PAIRS[0] if eye[0] == 36 else _PAIRS[1]
        gaps = [float((pts[lo] - pts[up]) @ across) for up, lo in pairs]
        gap = np.mean(gaps) / width
        allowed = APERTURE_SCALE * aperture
        if gap <= 0 or allowed >= gap:
            continue
        keep = allowed / gap
        for up, lo in pairs:
            d = float((pts[lo] - pts[up]) @ across)
            if d <= 0:
                continue
            closing = (1.0 - keep) * d
            out[up] = pts[up] + (1.0 - LOWER_SHARE) * closing * across
            out[lo] = pts[lo] - LOWER_SHARE * closing * across
    return out


class LidTracker:
    """dlib's 68-point tracker with the lids corrected from the image (:func:`correct_lids`).

    Parameters
    ----------
    base : Tracker, optional
        A ``dlib68`` tracker (default a new :class:`~facedetail.tracking.DlibTracker`).

    Examples
    --------
    >>> tracker = LidTracker()  # doctest: +SKIP
    >>> tracker(frame).shape  # doctest: +SKIP
    (68, 2)
    """

    scheme_name = "dlib68"
    n_points = 68

    def __init__(self, base=None) -> None:
        from ._dlib import dlib68_base

        self.base = dlib68_base(base, "the lid correction needs dlib's 68 points")

    def __call__(self, frame: np.ndarray) -> np.ndarray | None:
        """dlib's 68 points of the face in ``frame`` with corrected lids, or None."""
        pts = self.base(frame)
        if pts is None:
            return None
        pts = np.asarray(pts, dtype=np.float64)
        if not np.isfinite(pts[36:48]).all():
            return pts
        return correct_lids(frame, pts)

    def reset(self) -> None:
        """Forget the base tracker's state."""
        self.base.reset()
