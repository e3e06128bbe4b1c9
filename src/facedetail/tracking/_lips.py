"""Inner lips that cross, closed instead: dlib's lip presses, untangled.

On a pressed or closed mouth dlib's 68-point predictor often puts an upper
inner-lip point (61, 62, 63) *below* the lower one facing it (67, 66, 65):
on man-mouth in 89 of 216 frames.  A real mouth cannot do that; the warp
mesh's thin triangles between the inner lips turn over there and fold the
picture.  :func:`uncross_lips` moves both points of each crossed pair to
their midpoint (the lips closed, neither favoured): the mesh's triangles
between the inner lips then have no area (they cover no pixel) instead of
turning over.  Moving the two only along the face's up direction, to the
same height, was tried first: on man-mouth it left half the turned-over
triangles (259 of 485), the ones spanning a pair and its neighbour, whose
orientation then hangs on the points' small sideways offsets.  Pairs that do
not cross, and every other point, are left alone.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["INNER_PAIRS", "uncross_lips"]

#: The upper and lower inner-lip points facing each other in dlib's 68-point layout.
INNER_PAIRS: tuple[tuple[int, int], ...] = ((61, 67), (62, 66), (63, 65))


def meet_crossed(pts: np.ndarray, pairs, down: np.ndarray, ok: np.ndarray) -> None:
    """In place: each (upper, lower) pair of ``pts`` (..., N, 2) whose lower point lies above
    the upper one along ``down`` (..., 2), where ``ok`` (...) holds, moved to its midpoint.

    The one rule of the lips here and the lids (:func:`~facedetail.tracking.uncross_lids`):
    a crossed pair is a closed one, met where it crosses, neither point favoured.
    """
    for up, lo in pairs:
        gap = ((pts[..., lo, :] - pts[..., up, :]) * down).sum(-1)
        crossed = (ok & (gap < 0))[..., None]
        meet = (pts[..., up, :] + pts[..., lo, :]) / 2
        pts[..., up, :] = np.where(crossed, meet, pts[..., up, :])
        pts[..., lo, :] = np.where(crossed, meet, pts[..., lo, :])


def _down(points: np.ndarray) -> np.ndarray:
    """Unit image-down direction of each face, (..., 2): across the eye line, towards the chin."""
    right = points[..., 36:42, :].mean(axis=-2)
    left = points[..., 42:48, :].mean(axis=-2)
    along = left - right
    along = along / np.maximum(np.linalg.norm(along, axis=-1, keepdims=True), 1e-9)
    down = np.stack([-along[..., 1], along[..., 0]], axis=-1)
    # Orient it from the nose bridge (27) to the chin (8), whatever the eye order.
    flip = ((points[..., 8, :] - points[..., 27, :]) * down).sum(-1) < 0
    return np.where(flip[..., None], -down, down)


def uncross_lips(points: np.ndarray) -> np.ndarray:
    """dlib points with each crossed inner-lip pair moved together to where they meet.

    Parameters
    ----------
    points : ndarray, shape (..., N, 2)
        dlib's 68 points (``N >= 68``; extra points are kept), one face or a track
        of faces; faces with a non-finite point are returned as they are.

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
    >>> p[36:42], p[42:48], p[27], p[8] = [0, 0], [10, 0], [5, 0], [5, 20]
    >>> p[61:64] = [[4, 12], [5, 12], [6, 12]]  # upper inner lip, 1 px below the lower
    >>> p[65:68] = [[6, 11], [5, 11], [3, 11]]
    >>> uncross_lips(p)[[61, 67]].tolist()
    [[3.5, 11.5], [3.5, 11.5]]
    """
    pts = np.array(points, dtype=np.float64)
    if pts.ndim < 2 or pts.shape[-1] != 2 or pts.shape[-2] < 68:
        raise InputError(
            f"need dlib's 68 points (or more) as an (..., N, 2) array to untangle the lips, "
            f"got shape {pts.shape}"
        )
    ok = np.isfinite(pts).all(axis=(-1, -2))
    meet_crossed(pts, INNER_PAIRS, _down(np.where(ok[..., None, None], pts, 0.0)), ok)
    return pts
