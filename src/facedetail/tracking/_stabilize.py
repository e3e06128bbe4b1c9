"""Stabilizing tracked landmarks along their optical flow, and filling gaps.

dlib places its landmarks independently in every frame, so they jitter by
about a pixel around the face's real motion; warped through Beier–Neely, that
jitter moves the skin texture.  :func:`facedetail.tracking.track_frames` can also measure every
landmark's motion between consecutive frames with pyramidal Lucas–Kanade
optical flow (kept where the forward and backward flows agree), and
:func:`smooth_track` then keeps the positions near dlib's while making their
frame-to-frame steps follow the measured motion: jitter goes, a blink's fast
close stays.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["DEFAULT_SMOOTH", "interpolate_missing", "landmark_flow", "smooth_track"]


#: Default strength of :func:`smooth_track` for video: about the ratio of
#: dlib's jitter variance (0.17-0.30 px² per coordinate, from the innovations
#: z_t - z_{t-1} - m_t on the real clips) to the Lucas–Kanade error variance
#: (0.021-0.033 px², robust and plain estimates, measured on real frames moved
#: by known smooth warps): 5-14.
DEFAULT_SMOOTH = 10.0

# Pyramidal Lucas–Kanade: 21x21 windows over 4 levels, at most 30 iterations of 0.01 px.
_LUCAS_KANADE = {
    "winSize": (21, 21),
    "maxLevel": 3,
    "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
}


def interpolate_missing(points: np.ndarray, found: np.ndarray) -> np.ndarray:
    """Fill frames without points by linear interpolation between found frames.

    Frames before the first (after the last) found frame take its points.

    Parameters
    ----------
    points : ndarray, shape (N, P, 2)
    found : ndarray of bool, shape (N,)

    Returns
    -------
    ndarray, shape (N, P, 2)
    """
    found = np.asarray(found, dtype=bool)
    if not found.any():
        raise ValueError("no frame has control points to interpolate from")
    t = np.arange(len(points))
    flat = points.reshape(len(points), -1)
    out = np.empty_like(flat)
    for c in range(flat.shape[1]):
        out[:, c] = np.interp(t, t[found], flat[found, c])
    return out.reshape(points.shape)


def landmark_flow(
    previous: np.ndarray, current: np.ndarray, points: np.ndarray, max_error: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """Motion of points from one frame to the next, by Lucas–Kanade optical flow.

    Parameters
    ----------
    previous, current : ndarray, shape (H, W), uint8
        Consecutive grey frames.
    points : ndarray, shape (P, 2)
        Positions in ``previous``.
    max_error : float
        Largest forward–backward disagreement, in pixels, of a kept motion.

    Returns
    -------
    motion : ndarray, shape (P, 2)
        Displacement of every point (0 where not kept).
    ok : ndarray of bool, shape (P,)
        Whether the forward and the backward flow agree within ``max_error``.
    """
    p0 = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 1, 2)
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(previous, current, p0, None, **_LUCAS_KANADE)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(current, previous, p1, None, **_LUCAS_KANADE)
    error = np.linalg.norm((back - p0).reshape(-1, 2), axis=1)
    ok = (st1.ravel() == 1) & (st2.ravel() == 1) & (error <= max_error)
    motion = np.where(ok[:, None], (p1 - p0).reshape(-1, 2), 0.0).astype(np.float64)
    return motion, ok


def smooth_track(
    points: np.ndarray,
    found: np.ndarray,
    motion: np.ndarray,
    motion_ok: np.ndarray,
    strength: float = DEFAULT_SMOOTH,
) -> np.ndarray:
    """Landmark paths that stay near the detections and move as the image does.

    For every point and coordinate, over each run of consecutive found frames,
    the path p minimizes ``Σ_t (p_t - z_t)² + strength · Σ_t c_t (p_t - p_{t-1} - m_t)²``
    with z the detected positions, m the measured motion from frame t-1 to t
    and c_t = 1 where that motion was measured reliably (0 elsewhere: the path
    is then free to follow the detections).  A tridiagonal least-squares
    problem, solved exactly.  Detector jitter, independent from frame to frame,
    is averaged out over about ``2·sqrt(strength)`` frames; motion the flow
    sees is kept at full speed.

    Parameters
    ----------
    points : ndarray, shape (N, P, 2)
        Detected positions z; NaN where ``found`` is False.
    found : ndarray of bool, shape (N,)
    motion : ndarray, shape (N, P, 2)
        ``motion[t]``: displacement of each point from frame t-1 to t (row 0 unused).
    motion_ok : ndarray of bool, shape (N, P)
        Whether ``motion[t]`` was measured reliably.
    strength : float
        Weight of the motion term (the ratio of detector to flow noise
        variance, :data:`DEFAULT_SMOOTH` by default); 0 returns the detections.

    Returns
    -------
    ndarray, shape (N, P, 2)
    """
    from scipy.linalg import solve_banded

    points = np.asarray(points, dtype=np.float64)
    found = np.asarray(found, dtype=bool)
    if strength < 0 or not np.isfinite(strength):
        raise ValueError(f"the smoothing strength must be finite and >= 0, got {strength}")
    if motion.shape != points.shape or motion_ok.shape != points.shape[:2]:
        raise ValueError(
            f"motion {motion.shape} and motion_ok {motion_ok.shape} do not match "
            f"points {points.shape}"
        )
    out = points.copy()
    if strength == 0:
        return out
    edges = np.flatnonzero(np.diff(np.concatenate([[0], found.astype(np.int8), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        n = stop - start
        if n < 2:
            continue
        z = points[start:stop]  # (n, P, 2)
        c = strength * motion_ok[start + 1 : stop].astype(np.float64)  # (n-1, P): edge t-1 -> t
        m = motion[start + 1 : stop]  # (n-1, P, 2)
        for j in range(points.shape[1]):
            cj = c[:, j]
            ab = np.zeros((3, n))
            ab[1] = 1.0
            ab[1, 1:] += cj
            ab[1, :-1] += cj
            ab[0, 1:] = -cj
            ab[2, :-1] = -cj
            rhs = z[:, j].copy()
            rhs[1:] += cj[:, None] * m[:, j]
            rhs[:-1] -= cj[:, None] * m[:, j]
            out[start:stop, j] = solve_banded((1, 1), ab, rhs)
    return out
