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
3. a missing row is no proof of a shut eye: a lowered or squinting eye's slit
   can show only the dark iris, or a pupil a few rows high, and no edge across
   (woman-frown looking down, man-pucker squinting; MediaPipe and dlib agree
   they are open about 0.2 and 0.13 of the eye width).  What such an eye does
   show is something bright and small inside its outline, brighter than what
   is around it: a catchlight on the wet cornea, the tear film along the lower
   lid, a sliver of sclera; lid skin and lashes are matt and the shut eyes of
   all four clips show next to none (:func:`eye_reflections`: what the grey
   opening removed, over the patch's mean brightness; shut 0.01-0.2, open with a
   catchlight 0.25-2).  The stronger it is, the more of the closing is taken back,
   all of it above :data:`REFLECTION_THRESHOLD` ``+ REFLECTION_SOFTNESS / 2``;
4. dlib's lid gap (mean of its two upper-lower pairs) is only ever reduced,
   to :data:`APERTURE_SCALE` times that aperture where that is smaller (less
   what the reflection takes back): the count misses the rows next to the lids
   where the edges fade (so it reads below the real gap of an open eye, hence
   the scale, and the correction never opens an eye dlib has narrower).  The
   upper lid points move most, the lower :data:`LOWER_SHARE` of the way, as in
   a blink; the corners stay.

The row constants were chosen on man-mouth and woman-eyes against MediaPipe's lid
gap (``benchmarks/lids.py``) and checked on man-pucker and woman-frown, where
they shut her lowered, open eyes (correlation 0.94/0.95 -> 0.89/0.92, median
opening 0.24 -> 0.10 against MediaPipe's 0.21).  Her eye patches (dark iris
slits with a catchlight, no edge across) gave the reflection rule; its ramp was
placed on the decide clips' distributions (shut eyes up to 0.12 at the 90th
percentile, open eyes 0.67 and more at the 10th) and is the same for every face.
With it (correlation R/L with MediaPipe, dlib -> corrected): man-mouth
0.75/0.71 -> 0.88/0.85, woman-eyes 0.98/0.98 -> 0.99/0.99, man-pucker
0.86/0.84 -> 0.91/0.88, woman-frown 0.94/0.95 -> 0.96/0.97; shut eyes close
(0.35-0.57 of the median opening -> 0.05-0.21) and open ones keep dlib's opening
(median over MediaPipe's open frames within 1% of dlib's on all four).  Where no
reflection shows, a lowered eye still reads shut: the rule fails safe only where
the lights reach the eye.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..errors import InputError
from ._iris import EYES, PATCH_EYE_WIDTH, _eye_frames, check_eyes, eye_patch
from ._lips import meet_crossed

__all__ = [
    "APERTURE_SCALE",
    "EDGE_SOFTNESS",
    "EDGE_THRESHOLD",
    "LOWER_SHARE",
    "MIN_EYE_WIDTH",
    "REFLECTION_SOFTNESS",
    "REFLECTION_THRESHOLD",
    "LidTracker",
    "check_eye_shapes",
    "closed_gaps",
    "correct_lids",
    "eye_apertures",
    "eye_reflections",
    "keep_closed",
    "uncross_lids",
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
#: Reflection strength (:func:`eye_reflections`) at which an eye counts as seen open, half
#: way up a ramp :data:`REFLECTION_SOFTNESS` wide.  Placed on the decide clips (man-mouth,
#: woman-eyes: shut eyes' 90th percentiles 0.04-0.12, open eyes' 10th percentiles
#: 0.67-0.74) so that the ramp starts above the shut eyes' skin texture and is full well
#: below the open eyes: about twice the texture, so that weak, soft catchlights count.
#: The decide clips cannot tell 0.15-0.4 apart; woman-frown (a confirm clip, whose open
#: eyes' 10th percentiles are 0.22-0.24) keeps her open eyes up to 0.3 and loses them
#: again by 0.4 (``benchmarks/lids.py``).
REFLECTION_THRESHOLD = 0.25
#: Width of the ramp around :data:`REFLECTION_THRESHOLD`: from 0.15 (closing as the
#: aperture says) to 0.35 (dlib's lids kept).
REFLECTION_SOFTNESS = 0.2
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
#: Narrowest corner-to-corner eye a point file may give, over the face size (the RMS
#: distance of the points from their centroid).  A sanity bound, not a fit: dlib's eyes
#: on the four clips are 0.34-0.51 face sizes wide, and a head turned 80 degrees still
#: shows about 0.08; an eye under 0.05 is points typed on top of each other.
MIN_EYE_WIDTH = 0.05


def _ramp(x, threshold: float, width: float):
    """0 below ``threshold - width / 2``, 1 above ``threshold + width / 2``, linear between."""
    return np.clip((x - threshold) / width + 0.5, 0.0, 1.0)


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


def _measure(grey: np.ndarray, contour: np.ndarray) -> tuple[float, float]:
    """Aperture (eye widths) and reflection strength of one eye (its six dlib points).

    Both NaN for an eye too small to measure.
    """
    made = eye_patch(grey, contour)
    if made is None:
        return float("nan"), float("nan")
    patch, to_frame = made
    ph, pw = patch.shape
    gx = np.abs(cv2.Sobel(patch, cv2.CV_32F, 1, 0, ksize=3))
    gy = np.abs(cv2.Sobel(patch, cv2.CV_32F, 0, 1, ksize=3))
    x0 = (pw - PATCH_EYE_WIDTH) / 2
    lo, hi = (int(x0 + f * PATCH_EYE_WIDTH) for f in _COLUMNS)
    lids = _percentiles(_row_percentile(gy[:, lo:hi], 50.0), (_LID_PERCENTILE,))[0]
    strength = _row_percentile(gx[:, lo:hi], _ROW_PERCENTILE) / max(lids, 1e-3)
    aperture = float(_ramp(strength, EDGE_THRESHOLD, EDGE_SOFTNESS).sum() / PATCH_EYE_WIDTH)
    # The reflections the patch's grey opening removed (a white top-hat): the same
    # resampling without the opening, minus the opened patch, inside the eye outline.
    raw = cv2.warpAffine(
        grey,
        to_frame,
        (pw, ph),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )
    # The outline in patch pixels, with 4 fraction bits for fillPoly (an empty mask reads 0).
    local = cv2.transform(contour[None].astype(np.float32), cv2.invertAffineTransform(to_frame))
    inside = np.zeros((ph, pw), np.uint8)
    cv2.fillPoly(inside, [np.rint(local[0] * 16).astype(np.int32)], 1, shift=4)
    tophat = cv2.minMaxLoc(cv2.subtract(raw, patch), inside)[1]
    return aperture, tophat / max(cv2.mean(patch)[0], 1.0)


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
    return _measures(frame, check_eyes(frame, points, _PURPOSE, inside=False))[:, 0]


def eye_reflections(frame: np.ndarray, points: np.ndarray) -> np.ndarray:
    """How bright the lights' reflections inside each eye outline are: (right, left).

    The cornea and the tear film are wet and mirror the lights as small bright
    spots (catchlights, and a line along the lower lid's margin), and a slit of
    sclera is a thin bright band between the dark lashes and iris; lid skin and
    lashes are matt.  A reflection is what the eye patch's grey opening
    (:func:`~facedetail.tracking._iris.eye_patch`, :data:`~facedetail.tracking._iris._HIGHLIGHT`
    px at :data:`~facedetail.tracking._iris.PATCH_EYE_WIDTH` px per eye width) removes:
    the brightest pixel of the unopened patch minus the opened one (a white top-hat)
    inside the dlib outline, over the patch's mean brightness (mostly the skin
    around the eye, so that it does not depend on the exposure).

    Parameters
    ----------
    frame : ndarray, shape (H, W, 3), uint8
        RGB frame.
    points : ndarray, shape (N, 2)
        dlib's 68 points (``N >= 48``).

    Returns
    -------
    ndarray, shape (2,)
        0 where nothing in the outline is brighter than its surroundings; on the four
        clips a shut eye reads 0.01-0.2 (the skin's texture), an open eye 0.22-2 (10th
        to 90th percentiles); NaN for an eye under 6 px wide.

    Raises
    ------
    InputError
        As :func:`eye_apertures`.

    Examples
    --------
    >>> import numpy as np
    >>> frame = np.full((40, 60, 3), 100, np.uint8)
    >>> frame[19:21, 24:26] = 200  # a 2 px catchlight, 100 grey levels over the skin
    >>> points = np.zeros((68, 2))
    >>> points[36:42] = points[42:48] = [[10, 20], [20, 15], [30, 15], [40, 20], [30, 25], [20, 25]]
    >>> bool(eye_reflections(frame, points)[0] > 0.5)
    True
    """
    return _measures(frame, check_eyes(frame, points, _PURPOSE, inside=False))[:, 1]


def _measures(frame: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(2, 2): each eye's aperture and reflection strength, of checked input."""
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
    return np.array([_measure(grey, pts[list(eye)] - offset) for eye in EYES])


def correct_lids(frame: np.ndarray, points: np.ndarray) -> np.ndarray:
    """dlib's points with each eye's lids closed down to the opening the image shows.

    Where :data:`APERTURE_SCALE` times :func:`eye_apertures` is below dlib's lid
    gap (the mean of the gaps 37-41 and 38-40, or 43-47 and 44-46, across the
    corner line, in eye widths), the four lid points of that eye move towards each
    other until the gap is that (the upper lid ``1 - LOWER_SHARE``
    of the way); the corners and every other point stay.  An eye the image shows
    open as wide as dlib has it, or wider, is left as it is.

    Rows without iris or sclera edges do not prove a shut eye: a lowered or
    squinting eye's slit can show only the dark iris, or a pupil a few rows high,
    and reads as shut.  A reflection of the lights does (:func:`eye_reflections`:
    only the wet cornea and tear film mirror them), so the closing is scaled by
    ``1 - open`` where ``open`` ramps from 0 to 1 as the reflection strength
    passes :data:`REFLECTION_THRESHOLD` (:data:`REFLECTION_SOFTNESS` wide): an eye
    with a clear catchlight keeps dlib's lids.  A lid pair dlib crossed (the upper
    point below the lower) meets where it crosses (:func:`uncross_lids`).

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
    for eye, (aperture, reflection) in zip(EYES, _measures(frame, pts), strict=True):
        if not np.isfinite(aperture):
            continue
        seen_open = _ramp(reflection, REFLECTION_THRESHOLD, REFLECTION_SOFTNESS)
        if seen_open >= 1.0:
            continue
        c0, c1 = pts[eye[0]], pts[eye[3]]
        width = float(np.linalg.norm(c1 - c0))
        across = np.array([-(c1 - c0)[1], (c1 - c0)[0]]) / width  # image-down for a level eye
        pairs = _PAIRS[0] if eye[0] == 36 else _PAIRS[1]
        gaps = [max(float((pts[lo] - pts[up]) @ across), 0.0) for up, lo in pairs]
        gap = np.mean(gaps) / width
        allowed = APERTURE_SCALE * aperture
        if gap <= 0 or allowed >= gap:
            continue
        keep = (allowed + seen_open * (gap - allowed)) / gap
        for up, lo in pairs:
            d = float((pts[lo] - pts[up]) @ across)
            if d <= 0:
                continue
            closing = (1.0 - keep) * d
            out[up] = pts[up] + (1.0 - LOWER_SHARE) * closing * across
            out[lo] = pts[lo] - LOWER_SHARE * closing * across
    return uncross_lids(out)


def closed_gaps(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """The lid gaps (eye widths) of the pairs that :func:`correct_lids` closed, NaN elsewhere.

    Parameters
    ----------
    before, after : ndarray, shape (N, 2)
        dlib's points and :func:`correct_lids`'s (``N >= 48``).

    Returns
    -------
    ndarray, shape (4,)
        For 37-41, 38-40, 43-47 and 44-46: the corrected gap across the corner
        line over the eye width where it is narrower than dlib's, else NaN.

    Example
    -------
    >>> import numpy as np
    >>> p = np.zeros((68, 2))
    >>> p[36:42] = p[42:48] = [[0, 0], [3, -2], [6, -2], [9, 0], [6, 2], [3, 2]]
    >>> q = p.copy()
    >>> q[[37, 41], 1] = [-0.5, 0.4]  # the first pair of each eye closed to 0.9 px
    >>> q[[43, 47], 1] = [-0.5, 0.4]
    >>> closed_gaps(p, q).round(2).tolist()
    [0.1, nan, 0.1, nan]
    """
    out = np.full(4, np.nan)
    k = 0
    for (_, _, across, width), pairs in zip(_eye_frames(after), _PAIRS, strict=True):
        for up, lo in pairs:
            now = float((after[lo] - after[up]) @ across)
            was = float((before[lo] - before[up]) @ across)
            if width >= 1.0 and now < was:
                out[k] = max(now, 0.0) / width
            k += 1
    return out


def keep_closed(points: np.ndarray, closed: np.ndarray) -> np.ndarray:
    """A track's lid pairs closed to at most the given gaps (eye widths), where given.

    Parameters
    ----------
    points : ndarray, shape (T, N, 2)
        dlib's points (``N >= 48``), a track.
    closed : ndarray, shape (T, 4)
        Per frame, the largest gap of 37-41, 38-40, 43-47 and 44-46 over the eye
        width (:func:`closed_gaps`); NaN: no bound.

    Returns
    -------
    ndarray, shape (T, N, 2)
        A copy: a wider pair's upper point moves ``1 - LOWER_SHARE`` of the
        excess down across the corner line, the lower point the rest up.

    Example
    -------
    >>> import numpy as np
    >>> p = np.zeros((1, 68, 2))
    >>> p[0, 36:42] = p[0, 42:48] = [[0, 0], [3, -2], [6, -2], [9, 0], [6, 2], [3, 2]]
    >>> out = keep_closed(p, np.array([[0.0, np.nan, np.nan, np.nan]]))
    >>> out[0, [37, 41], 1].round(2).tolist(), out[0, [38, 40], 1].tolist()
    ([0.8, 0.8], [-2.0, 2.0])
    """
    out = np.array(points, dtype=np.float64)
    bound = np.asarray(closed, dtype=np.float64)
    ok = np.isfinite(out[:, 36:48]).all(axis=(-1, -2))
    frames = _eye_frames(np.where(ok[:, None, None], out, 0.0))  # corners: never moved here
    k = 0
    for (_, _, across, width), pairs in zip(frames, _PAIRS, strict=True):
        for up, lo in pairs:
            excess = ((out[:, lo] - out[:, up]) * across).sum(-1) - bound[:, k] * width
            move = ok & (width >= 1.0) & np.isfinite(bound[:, k]) & (excess > 0)
            excess = np.where(move, excess, 0.0)[:, None]
            out[:, up] += (1.0 - LOWER_SHARE) * excess * across
            out[:, lo] -= LOWER_SHARE * excess * across
            k += 1
    return out


def uncross_lids(points: np.ndarray) -> np.ndarray:
    """dlib points with each crossed lid pair (upper lid below the lower) met where they cross.

    An upper lid point below the lower one facing it (37-41, 38-40, 43-47, 44-46,
    across the corner line) is no eye: the warp mesh folds there and tears the
    synthesized eye.  dlib gives such pairs when something covers the eye (a
    glare, a hand), and the track's smoothing can cross a shut eye's pairs by a
    fraction of a pixel; both points of a crossed pair move to their midpoint, a
    shut lid line.  Pairs that do not cross, eyes under a pixel wide and faces with
    a non-finite eye point are kept as they are.

    Parameters
    ----------
    points : ndarray, shape (..., N, 2)
        dlib's 68 points (``N >= 48``; extra points are kept), one face or a track.

    Returns
    -------
    ndarray, shape (..., N, 2)
        A copy.

    Raises
    ------
    InputError
        For points of the wrong shape.

    Examples
    --------
    >>> import numpy as np
    >>> p = np.zeros((68, 2))
    >>> p[36:42] = p[42:48] = [[0, 0], [3, 2], [6, -2], [9, 0], [6, 2], [3, -2]]
    >>> uncross_lids(p)[[37, 41, 38, 40]].tolist()  # 37-41 crossed: they meet; 38-40 kept
    [[3.0, 0.0], [3.0, 0.0], [6.0, -2.0], [6.0, 2.0]]
    """
    pts = np.array(points, dtype=np.float64)
    if pts.ndim < 2 or pts.shape[-1] != 2 or pts.shape[-2] < 48:
        raise InputError(
            f"need dlib's 68 points (or more) as an (..., N, 2) array to uncross the lids, "
            f"got shape {pts.shape}"
        )
    ok = np.isfinite(pts[..., 36:48, :]).all(axis=(-1, -2))
    frames = _eye_frames(np.where(ok[..., None, None], pts, 0.0))  # corners: never moved here
    for (_, _, across, width), pairs in zip(frames, _PAIRS, strict=True):
        meet_crossed(pts, pairs, across, ok & (width >= 1.0))
    return pts


def check_eye_shapes(
    points: np.ndarray,
    found: np.ndarray | None = None,
    path: str = "the points",
    frames: np.ndarray | None = None,
) -> None:
    """Refuse a point file whose dlib eyes are no eyes: squashed to a point, or turned round.

    The lid correction, the iris search, the eye retargeting and the warp all
    measure along each eye's corner line (36 to 39, 42 to 45), which runs the
    same way as the line from the right eye (36-41, image left) to the left eye
    (42-47).  A file with an eye under :data:`MIN_EYE_WIDTH` face sizes wide (all
    its points typed on one place), with the corners swapped, or with both eyes
    at one place gives a face that synthesizes torn: it is refused, naming the
    frame and the points.  For ``dlib68`` and ``dlib68_iris`` points only.

    Parameters
    ----------
    points : ndarray, shape (T, N, 2) or (N, 2)
        dlib's 68 points (``N >= 48``) of every frame.
    found : ndarray of bool, shape (T,), optional
        Frames with a face (default: frames whose points are all finite); others are
        not checked.
    path : str
        The file, for the message.
    frames : ndarray of int, shape (T,), optional
        The frame number of each row, for the message (default the row).

    Raises
    ------
    InputError
        For a degenerate eye, or points of the wrong shape.

    Examples
    --------
    >>> import numpy as np
    >>> p = np.zeros((68, 2))
    >>> p[:, 0], p[:, 1] = np.arange(68) % 9 * 10.0, np.arange(68) // 9 * 10.0
    >>> p[36:42] = [[0, 0], [3, -2], [6, -2], [9, 0], [6, 2], [3, 2]]
    >>> p[42:48] = p[36:42] + [20, 0]
    >>> check_eye_shapes(p)  # fine
    >>> p[[42, 45]] = p[[45, 42]]
    >>> check_eye_shapes(p, path="drive.csv")
    Traceback (most recent call last):
    ...
    facedetail.errors.InputError: drive.csv: frame 0: the left eye's corners 42 and 45 are swapped (45 lies 9.0 px before 42 along the line from the right eye 36-41 to the left eye 42-47)
    """  # noqa: E501
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim == 2:
        pts = pts[None]
    if pts.ndim != 3 or pts.shape[-1] != 2 or pts.shape[-2] < 48:
        raise InputError(
            f"{path}: need dlib's 68 points (or more) per frame to check the eyes, "
            f"got shape {np.shape(points)}"
        )
    rows = np.isfinite(pts).all(axis=(-1, -2))
    if found is not None:
        rows &= np.asarray(found, dtype=bool)
    names = np.arange(len(pts)) if frames is None else np.asarray(frames)
    for t in np.flatnonzero(rows):
        p = pts[t]
        where = f"{path}: frame {int(names[t])}"
        size = float(np.sqrt(((p - p.mean(axis=0)) ** 2).sum(-1).mean()))
        if size <= 0:
            raise InputError(f"{where}: all {len(p)} points lie at ({p[0, 0]:.1f}, {p[0, 1]:.1f})")
        axis = p[42:48].mean(axis=0) - p[36:42].mean(axis=0)
        if np.linalg.norm(axis) < MIN_EYE_WIDTH * size:
            raise InputError(
                f"{where}: the eyes 36-41 and 42-47 lie on top of each other "
                f"(centres {np.linalg.norm(axis):.1f} px apart)"
            )
        axis = axis / np.linalg.norm(axis)
        for eye, name in zip(EYES, ("right", "left"), strict=True):
            a, b = eye[0], eye[3]
            d = p[b] - p[a]
            width = float(np.linalg.norm(d))
            if width < MIN_EYE_WIDTH * size:
                raise InputError(
                    f"{where}: the {name} eye's corners {a} and {b} are {width:.1f} px apart, "
                    f"under {MIN_EYE_WIDTH:g} of the face size ({size:.1f} px): no eye"
                )
            along = float(d @ axis)
            if along <= 0:
                raise InputError(
                    f"{where}: the {name} eye's corners {a} and {b} are swapped ({b} lies "
                    f"{-along:.1f} px before {a} along the line from the right eye 36-41 "
                    "to the left eye 42-47)"
                )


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
        self._closed: list[np.ndarray] = []

    def __call__(self, frame: np.ndarray) -> np.ndarray | None:
        """dlib's 68 points of the face in ``frame`` with corrected lids, or None."""
        pts = self.base(frame)
        shut = np.full(4, np.nan)
        self._closed.append(shut)
        if pts is None:
            return None
        pts = np.asarray(pts, dtype=np.float64)
        if not np.isfinite(pts[36:48]).all():
            return pts
        out = correct_lids(frame, pts)
        shut[:] = closed_gaps(pts, out)
        return out

    def reset(self) -> None:
        """Forget the base tracker's state and the frames tracked so far."""
        self.base.reset()
        self._closed = []

    def finish(self, points: np.ndarray) -> np.ndarray:
        """A smoothed track's lids closed as far as the image closed them, then uncrossed.

        The smoothing (:func:`~facedetail.tracking.smooth_track`) moves every point
        on its own: it pulls a short blink's corrected lids back towards the
        open frames around it (a blink of 2-4 frames, as man-mouth's, keeps
        0.13-0.27 of the open gap instead of the 0-0.14 the correction gave),
        and it can cross a shut eye's lids.  So where :func:`correct_lids`
        closed a lid pair in a frame tracked since the last ``finish`` (or
        :meth:`reset`), the smoothed pair is closed to the corrected gap (in
        eye widths) if it is wider, the upper lid moving ``1 - LOWER_SHARE``
        of the way (:func:`keep_closed`); pairs the correction left as dlib had
        them keep the smoothing.  Then crossed pairs meet (:func:`uncross_lids`).
        ``points`` are taken to be the track of the last ``len(points)`` frames
        tracked (as :func:`~facedetail.tracking.track_frames` calls it); with fewer
        frames tracked than that, only the uncrossing applies.
        """
        closed, self._closed = self._closed, []
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim == 3 and 0 < len(pts) <= len(closed):
            # track_frames calls the tracker once per frame, then finishes: the last frames.
            pts = keep_closed(pts, np.stack(closed[-len(pts) :]))
        return uncross_lids(pts)
