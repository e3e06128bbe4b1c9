"""Tracking stage: 68 facial landmarks per frame from dlib's predictor.

The face is detected with dlib's HOG detector on a copy of the frame reduced
to ``detect_size`` pixels on its short side (at full size if nothing is found
there), and the 68 landmarks are predicted on the full-resolution frame.  When
several faces are found, the one nearest the previous frame's face (the
largest on the first frame) is kept.  dlib is given C-contiguous arrays:
decoded video frames often are not, and dlib then returns wrong, run-to-run
different points.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import cv2
import numpy as np

__all__ = ["LandmarkTracker", "interpolate_missing", "track_frames"]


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
) -> tuple[np.ndarray, np.ndarray]:
    """Track the 68 landmarks through a sequence of frames.

    Parameters
    ----------
    frames : iterable of ndarray, shape (H, W, 3), uint8
        RGB frames.
    tracker : LandmarkTracker, optional
        A tracker to reuse (a new one by default).
    progress : callable, optional
        ``progress(iterable, description)`` wrapping the frame loop.

    Returns
    -------
    points : ndarray, shape (N, 68, 2)
        Landmarks; NaN in frames where no face was found.
    found : ndarray of bool, shape (N,)
        Whether a face was found in each frame.
    """
    tracker = tracker or LandmarkTracker()
    loop = frames if progress is None else progress(frames, "track")
    points, found = [], []
    for frame in loop:
        pts = tracker(frame)
        found.append(pts is not None)
        points.append(pts if pts is not None else np.full((68, 2), np.nan))
    if not points:
        raise ValueError("no frames to track")
    return np.stack(points), np.array(found)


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
