"""dlib's 68-point landmark predictor behind the :class:`~facedetail.tracking.Tracker` interface.

The face is detected with dlib's HOG detector on a copy of the frame reduced
to ``detect_size`` pixels on its short side (at full size if nothing is found
there), and the 68 landmarks are predicted on the full-resolution frame.  When
several faces are found, the one nearest the previous frame's face (the
largest on the first frame) is kept.  dlib is given C-contiguous arrays:
decoded video frames often are not, and dlib then returns wrong, run-to-run
different points.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["DlibTracker"]

#: Short side, in pixels, of the reduced frame the HOG detector runs on: the detector is
#: most of the tracking time and finds 480-512 px faces as well at this size.
DETECT_SIZE = 320


class DlibTracker:
    """dlib 68-point landmark detector for single RGB frames.

    Parameters
    ----------
    detect_size : int
        Short side, in pixels, of the reduced frame the face detector runs on.

    Examples
    --------
    >>> tracker = DlibTracker()  # doctest: +SKIP
    >>> tracker(frame).shape  # doctest: +SKIP
    (68, 2)
    """

    #: Points per frame, and the point scheme they follow.
    n_points = 68
    scheme_name = "dlib68"

    def __init__(self, detect_size: int = DETECT_SIZE) -> None:
        import dlib
        import face_recognition_models

        self._detector = dlib.get_frontal_face_detector()
        self._predictor = dlib.shape_predictor(
            face_recognition_models.pose_predictor_model_location()
        )
        self._rect = dlib.rectangle
        self.detect_size = detect_size
        self._previous: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous face (call between unrelated clips)."""
        self._previous = None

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
