"""Tracking stage: 68 facial landmarks per frame from dlib's predictor.

The face is detected with dlib's HOG detector on a copy of the frame reduced
to ``detect_size`` pixels on its short side (at full size if nothing is found
there), and the 68 landmarks are predicted on the full-resolution frame.  When
several faces are found, the one nearest the previous frame's face (the
largest on the first frame) is kept.  dlib is given C-contiguous arrays:
decoded video frames often are not, and dlib then returns wrong, run-to-run
different points.

dlib places its landmarks independently in every frame, so they jitter by
about a pixel around the face's real motion; warped through Beier–Neely, that
jitter moves the skin texture.  :func:`track_frames` can also measure every
landmark's motion between consecutive frames with pyramidal Lucas–Kanade
optical flow (kept where the forward and backward flows agree), and
:func:`smooth_track` then keeps the positions near dlib's while making their
frame-to-frame steps follow the measured motion: jitter goes, a blink's fast
close stays.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import cv2
import numpy as np

__all__ = [
    "DEFAULT_SMOOTH",
    "LandmarkTracker",
    "interpolate_missing",
    "landmark_flow",
    "smooth_track",
    "track_frames",
]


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


class LandmarkTracker:
    """dlib 68-point landmark detector for single RGB frames.

    Parameters
    ----------
    detect_size : int
        Short side, in pixels, of the reduced frame the face detector runs on.
    """

    def __init__(self, detect_size: int = 320) -> None:
        import dlib
        import face_recognition_models

        self._detector = dlib.get_frontal_face_detector()
        self._predictor = dlib.shape_predictor(
            face_recognition_models.pose_predictor_model_location()
        )
        self._rect = dlib.rectangle
        self.detect_size = detect_size
        self._previous: np.ndarray | None = None

    def _detect(self, frame: np.ndarray) -> list[tuple[float, float, float, float]]:
        h, w = frame.shape[:2]
        scale = min(1.0, self.detect_size / min(h, w))
        attempts = [(scale, 0)] + ([(1.0, 0)] if scale < 1.0 else []) + [(1.0, 1)]
        for s, upsample in attempts:
            img = (
                frame
                if s == 1.0
                else cv2.resize(frame, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA)
            )
            rects = self._detector(np.ascontiguousarray(img), upsample)
            if len(rects):
                return [(r.left() / s, r.top() / s, r.right() / s, r.bottom() / s) for r in rects]
        return []

    def __call__(self, frame: np.ndarray) -> np.ndarray | None:
        """Landmarks of the face in ``frame``.

        Parameters
        ----------
        frame : ndarray, shape (H, W, 3), uint8
            An RGB frame.

        Returns
        -------
        ndarray, shape (68, 2), or None
            ``(x, y)`` pixel positions, or None where no face is found.
        """
        frame = np.ascontiguousarray(frame, dtype=np.uint8)
        boxes = self._detect(frame)
        if not boxes:
            return None
        if self._previous is not None and len(boxes) > 1:
            centre = self._previous.mean(axis=0)
            box = min(
                boxes,
                key=lambda b: np.hypot(
                    (b[0] + b[2]) / 2 - centre[0], (b[1] + b[3]) / 2 - centre[1]
                ),
            )
        else:
            box = max(boxes, key=lambda b: (b[2] - b[0]) * (b[3] - b[1]))
        rect = self._rect(*(round(v) for v in box))
        shape = self._predictor(frame, rect)
        pts = np.array([[p.x, p.y] for p in shape.parts()], dtype=np.float64)
        self._previous = pts
        return pts


def track_frames(
    frames: Iterable[np.ndarray],
    tracker: LandmarkTracker | None = None,
    progress: Callable[[Iterable, str], Iterable] | None = None,
    smooth: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Track the 68 landmarks through a sequence of frames.

    Parameters
    ----------
    frames : iterable of ndarray, shape (H, W, 3), uint8
        RGB frames, in time order when ``smooth`` is used.
    tracker : LandmarkTracker, optional
        A tracker to reuse (a new one by default).
    progress : callable, optional
        ``progress(iterable, description)`` wrapping the frame loop.
    smooth : float
        Strength of the flow-guided smoothing (:func:`smooth_track`); 0 keeps
        dlib's points as they are.

    Returns
    -------
    points : ndarray, shape (N, 68, 2)
        Landmarks; NaN in frames where no face was found.
    found : ndarray of bool, shape (N,)
        Whether a face was found in each frame.
    """
    tracker = tracker or LandmarkTracker()
    loop = frames if progress is None else progress(frames, "track")
    points, found, motion, motion_ok = [], [], [], []
    grey_before = None
    for frame in loop:
        pts = tracker(frame)
        grey = cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY) if smooth else None
        m, ok = np.zeros((68, 2)), np.zeros(68, bool)
        if smooth and pts is not None and found and found[-1]:
            m, ok = landmark_flow(grey_before, grey, points[-1])
        motion.append(m)
        motion_ok.append(ok)
        grey_before = grey
        found.append(pts is not None)
        points.append(pts if pts is not None else np.full((68, 2), np.nan))
    if not points:
        raise ValueError("no frames to track")
    points, found = np.stack(points), np.array(found)
    if smooth:
        points = smooth_track(points, found, np.stack(motion), np.stack(motion_ok), smooth)
    return points, found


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
