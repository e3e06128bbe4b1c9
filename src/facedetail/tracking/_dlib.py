"""dlib's 68-point landmark predictor behind the :class:`~facedetail.tracking.Tracker` interface.

The face is detected with dlib's HOG detector on a copy of the frame reduced
to ``detect_size`` pixels on its short side (at full size if nothing is found
there), and the 68 landmarks are predicted on the full-resolution frame.  When
several faces are found, the one nearest the previous frame's face (the
largest on the first frame) is kept.

The detector is most of the time (about 20 ms a 480-px frame; the predictor
about 2 ms), so it runs on the whole frame only every ``redetect_every``
frames, or when the followed face is lost.  In between, the predictor's box
follows the previous frame's landmarks: the last detected box, kept in its
place and size relative to the bounding box of the brows, nose and eyes (not
the jaw, which moves with the mouth while the detector's box does not).
Before the box is used, the same detector is run on a small crop around it,
scaled so that the box is :data:`CHECK_SIZE` pixels (about a millisecond):
the face counts as still there only if dlib finds a face in the crop that
overlaps the followed box by :data:`MIN_OVERLAP` (intersection over union)
and is within one step of the detector's image pyramid of its size.  A face
that left, was covered or was replaced is thus noticed on the frame it
happens, and that frame is detected on the whole frame, exactly as when
detecting on every frame.

dlib is given C-contiguous arrays: decoded video frames often are not, and
dlib then returns wrong, run-to-run different points.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["CHECK_SIZE", "DETECT_SIZE", "REDETECT_EVERY", "DlibTracker"]

#: Short side, in pixels, of the reduced frame the HOG detector runs on: the detector is
#: most of the tracking time and finds 480-512 px faces as well at this size.
DETECT_SIZE = 320

#: Frames between two runs of the detector on the whole frame while a face is followed
#: (1: detect on every frame).  Chosen on man-mouth and woman-eyes, confirmed on man-pucker
#: and woman-frown (``benchmarks/animate.py``): with it, the stabilized points differ from
#: detecting every frame by less than detecting every frame differs from itself when its
#: ``detect_size`` changes by 10 %, and no further from MediaPipe's independent points.
REDETECT_EVERY = 10

#: Side, in pixels, the followed box is scaled to in the crop the face is checked in.  dlib's
#: frontal detector scans an 80-px window over a pyramid whose levels shrink by 5/6, so a
#: face of 88 px (between the 80 and 96 px levels) is found when it grows or shrinks by a
#: step; a larger crop costs more pyramid levels.
CHECK_SIZE = 88
#: Side of the checked crop, as a multiple of the followed box's side (room for the motion
#: of one frame: 17 % of the face's size each way).
CHECK_MARGIN = 1.35
#: Least overlap (intersection over union, the usual criterion for "the same detection")
#: between the followed box and a face found in the crop for the face to count as there.
MIN_OVERLAP = 0.5
#: Largest size ratio between the followed box and the face found in the crop: one level
#: of dlib's detection pyramid (``pyramid_down<6>``).
SIZE_STEP = 6 / 5

_UPPER_FACE = slice(17, 48)  # dlib68's brows (17-26), nose (27-35) and eyes (36-47)

Box = tuple[float, float, float, float]  # left, top, right, bottom


class DlibTracker:
    """dlib 68-point landmark detector for RGB frames, following the face between detections.

    Parameters
    ----------
    detect_size : int
        Short side, in pixels, of the reduced frame the face detector runs on.
    redetect_every : int
        Run the detector on the whole frame on every ``redetect_every``-th
        frame of a followed face (and whenever it is lost); in between, follow
        the previous landmarks, checked on a crop.  1 detects on every frame.

    Attributes
    ----------
    detections : int
        Detector runs on a whole frame so far (for measuring).
    checks : int
        Checks of a followed face on a crop so far.

    Examples
    --------
    >>> tracker = DlibTracker()  # doctest: +SKIP
    >>> tracker(frame).shape  # doctest: +SKIP
    (68, 2)
    >>> DlibTracker(redetect_every=1)  # the detector on every frame  # doctest: +SKIP
    """

    #: Points per frame, and the point scheme they follow.
    n_points = 68
    scheme_name = "dlib68"

    def __init__(
        self, detect_size: int = DETECT_SIZE, redetect_every: int = REDETECT_EVERY
    ) -> None:
        if isinstance(redetect_every, bool) or not isinstance(redetect_every, int | np.integer):
            raise ValueError(f"redetect_every must be a positive integer, got {redetect_every!r}")
        if redetect_every < 1:
            raise ValueError(f"redetect_every must be a positive integer, got {redetect_every!r}")
        import dlib
        import face_recognition_models

        self._detector = dlib.get_frontal_face_detector()
        self._predictor = dlib.shape_predictor(
            face_recognition_models.pose_predictor_model_location()
        )
        self._rect = dlib.rectangle
        self.detect_size = detect_size
        self.redetect_every = int(redetect_every)
        self.detections = 0
        self.checks = 0
        self.reset()

    def reset(self) -> None:
        """Forget the previous face (call between unrelated clips)."""
        self._previous: np.ndarray | None = None
        self._relative: np.ndarray | None = None  # detected box in landmark-box units
        self._since = 0  # frames followed since the last detection

    def _detect(self, frame: np.ndarray) -> list[Box]:
        self.detections += 1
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
            An RGB frame (the next of a sequence: the face found in the
            previous call is followed).

        Returns
        -------
        ndarray, shape (68, 2), or None
            ``(x, y)`` pixel positions, or None where no face is found.
        """
        frame = np.ascontiguousarray(frame, dtype=np.uint8)
        if self._relative is not None and self._since < self.redetect_every - 1:
            box = _from_landmarks(self._previous, self._relative)
            if self._still_there(frame, box):
                pts = self._predict(frame, box)
                self._since += 1
                self._previous = pts
                return pts
        box = self._detected_box(frame)
        if box is None:  # nothing to follow; the last face still picks among several later
            self._relative = None
            return None
        pts = self._predict(frame, box)
        self._relative = _to_landmarks(pts, box)
        self._previous = pts
        self._since = 0
        return pts

    def _predict(self, frame: np.ndarray, box: Box) -> np.ndarray:
        shape = self._predictor(frame, self._rect(*(round(v) for v in box)))
        return np.array([[p.x, p.y] for p in shape.parts()], dtype=np.float64)

    def _detected_box(self, frame: np.ndarray) -> Box | None:
        """The detector's box of the face: nearest the previous face, else the largest."""
        boxes = self._detect(frame)
        if not boxes:
            return None
        if self._previous is not None and len(boxes) > 1:
            centre = self._previous.mean(axis=0)
            return min(
                boxes,
                key=lambda b: np.hypot(
                    (b[0] + b[2]) / 2 - centre[0], (b[1] + b[3]) / 2 - centre[1]
                ),
            )
        return max(boxes, key=lambda b: (b[2] - b[0]) * (b[3] - b[1]))

    def _still_there(self, frame: np.ndarray, box: Box) -> bool:
        """Whether the detector finds the followed face on a small crop around ``box``."""
        self.checks += 1
        found = self._crop_faces(frame, box)
        side = box[2] - box[0]
        return any(
            _overlap(f, box) >= MIN_OVERLAP and 1 / SIZE_STEP <= (f[2] - f[0]) / side <= SIZE_STEP
            for f in found
        )

    def _crop_faces(self, frame: np.ndarray, box: Box) -> list[Box]:
        """Faces the detector finds on the crop around ``box`` scaled to :data:`CHECK_SIZE`."""
        side = max(box[2] - box[0], box[3] - box[1], 1.0)
        cx, cy, half = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2, CHECK_MARGIN * side / 2
        h, w = frame.shape[:2]
        x0, y0 = max(0, int(np.floor(cx - half))), max(0, int(np.floor(cy - half)))
        x1, y1 = min(w, int(np.ceil(cx + half))), min(h, int(np.ceil(cy + half)))
        s = CHECK_SIZE / side
        size = (round((x1 - x0) * s), round((y1 - y0) * s))
        if min(size) < 1:
            return []
        crop = cv2.resize(frame[y0:y1, x0:x1], size, interpolation=cv2.INTER_AREA)
        sx, sy = size[0] / (x1 - x0), size[1] / (y1 - y0)
        return [
            (x0 + r.left() / sx, y0 + r.top() / sy, x0 + r.right() / sx, y0 + r.bottom() / sy)
            for r in self._detector(np.ascontiguousarray(crop), 0)
        ]


def dlib68_base(base, needs: str):
    """``base`` (a new :class:`DlibTracker` by default) for a stage that needs dlib's 68 points.

    ``needs`` starts the refusal: "gaze needs dlib's 68 points to find the irises in".
    """
    from ..errors import InputError

    if base is None:
        base = DlibTracker()
    if getattr(base, "scheme_name", None) != "dlib68" or base.n_points != 68:
        raise InputError(
            f"{needs}, not the {getattr(base, 'scheme_name', '?')} tracker's {base.n_points}"
        )
    return base


def _overlap(a: Box, b: Box) -> float:
    """Intersection over union of two boxes."""
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _landmark_box(pts: np.ndarray) -> tuple[float, float, float, float]:
    """Bounding box (x, y, w, h) of the brows, nose and eyes."""
    upper = pts[_UPPER_FACE]
    (x0, y0), (x1, y1) = upper.min(axis=0), upper.max(axis=0)
    return float(x0), float(y0), max(float(x1 - x0), 1.0), max(float(y1 - y0), 1.0)


def _to_landmarks(pts: np.ndarray, box: Box) -> np.ndarray:
    """A box in units of the landmarks' bounding box (origin its corner, unit its size)."""
    x, y, w, h = _landmark_box(pts)
    return np.array([(box[0] - x) / w, (box[1] - y) / h, (box[2] - x) / w, (box[3] - y) / h])


def _from_landmarks(pts: np.ndarray, relative: np.ndarray) -> Box:
    x, y, w, h = _landmark_box(pts)
    return x + relative[0] * w, y + relative[1] * h, x + relative[2] * w, y + relative[3] * h
