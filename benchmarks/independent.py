"""Measuring facedetail's outputs with tools facedetail does not use (benchmarks only).

facedetail tracks with dlib's 68 points and warps to them, so its own points
cannot tell whether a synthesized face reached them.  These helpers re-track
real and synthesized frames with MediaPipe's face mesh (478 points, run in its
own virtual environment through ``_mediapipe_tracker.py``, because it pins
numpy 1.26) and compare the two, and measure identity with dlib's face
descriptor (``face-recognition-models``).

The MediaPipe venv is looked up at ``$FACEDETAIL_MP_PYTHON`` (a python
executable) or ``/tmp/mp-venv/bin/python``; :func:`skip_reason` says how to
make it when it is missing.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
TRACKER = HERE / "_mediapipe_tracker.py"
DEFAULT_VENV_PYTHON = Path("/tmp/mp-venv/bin/python")
MAKE_VENV = (
    "python -m venv /tmp/mp-venv && /tmp/mp-venv/bin/pip install "
    "mediapipe==0.10.21 opencv-contrib-python==4.11.0.86"
)

# MediaPipe face-mesh indices (subject's right = image left).
RIGHT_EYE = {"corners": (33, 133), "upper": (160, 159, 158), "lower": (144, 145, 153)}
LEFT_EYE = {"corners": (263, 362), "upper": (387, 386, 385), "lower": (373, 374, 380)}
INNER_UPPER_LIP = (82, 13, 312)
INNER_LOWER_LIP = (87, 14, 317)
RIGHT_BROW = (70, 63, 105, 66, 107, 46, 53, 52, 65, 55)
LEFT_BROW = (300, 293, 334, 296, 336, 276, 283, 282, 295, 285)
RIGHT_IRIS, LEFT_IRIS = 468, 473
STABLE = (
    10, 151, 9, 8, 168, 6, 197, 195, 5, 4, 1,  # midline: forehead, nose bridge, tip
    234, 454, 127, 356, 21, 251, 54, 284, 103, 332, 67, 297, 109, 338,  # temples, forehead
    33, 133, 263, 362,  # eye corners
)  # fmt: skip
"""Points that expressions barely move: a similarity fitted on them removes head pose only."""


def mediapipe_python() -> Path | None:
    """The MediaPipe venv's python, or None when there is none."""
    env = os.environ.get("FACEDETAIL_MP_PYTHON")
    path = Path(env) if env else DEFAULT_VENV_PYTHON
    return path if path.exists() else None


def skip_reason() -> str | None:
    """Why the independent measurements cannot run (None when they can)."""
    py = mediapipe_python()
    if py is None:
        return "no MediaPipe venv (set FACEDETAIL_MP_PYTHON or create /tmp/mp-venv): " + MAKE_VENV
    check = subprocess.run(
        [str(py), "-c", "import mediapipe as mp; mp.solutions.face_mesh"],
        capture_output=True,
        text=True,
    )
    if check.returncode != 0:
        last = (check.stderr.strip().splitlines() or ["?"])[-1]
        return f"{py} cannot import mediapipe.solutions.face_mesh ({last}): {MAKE_VENV}"
    return None


def track(images: list[np.ndarray], batch: int = 200) -> np.ndarray:
    """MediaPipe landmarks of RGB uint8 images, each tracked on its own.

    Parameters
    ----------
    images : list of ndarray, shape (H, W, 3), uint8 RGB
    batch : int
        Images per subprocess call (one model load each).

    Returns
    -------
    ndarray, shape (N, 478, 2)
        Pixel coordinates; NaN rows where no face was found.

    Example
    -------
    >>> marks = track([frame])  # doctest: +SKIP
    """
    py = mediapipe_python()
    if py is None:
        raise RuntimeError(skip_reason())
    out = np.full((len(images), 478, 2), np.nan)
    with tempfile.TemporaryDirectory(prefix="fd-mp-") as tmp:
        for start in range(0, len(images), batch):
            chunk = images[start : start + batch]
            paths = []
            for k, img in enumerate(chunk):
                p = Path(tmp) / f"{start + k:06d}.png"
                cv2.imwrite(str(p), cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR))
                paths.append(str(p))
            listing = Path(tmp) / "list.txt"
            listing.write_text("\n".join(paths))
            result = Path(tmp) / "out.json"
            subprocess.run(
                [str(py), str(TRACKER), str(result), "--list", str(listing)],
                check=True,
                capture_output=True,
            )
            marks = json.loads(result.read_text())["landmarks"]
            for k, m in enumerate(marks):
                if m is not None:
                    out[start + k] = np.asarray(m)
            for p in paths:
                os.unlink(p)
    return out


# ----------------------------------------------------------------- geometry
def fit_similarity(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares similarity (2, 3) taking ``src`` points onto ``dst`` (Umeyama)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    s, d = src - mu_s, dst - mu_d
    u, sig, vt = np.linalg.svd(d.T @ s)
    e = np.diag([1.0, np.sign(np.linalg.det(u @ vt))])
    r = u @ e @ vt
    scale = np.trace(np.diag(sig) @ e) / (s**2).sum()
    a = scale * r
    return np.hstack([a, (mu_d - a @ mu_s)[:, None]])


def align(points: np.ndarray, onto: np.ndarray, fit_on: str = "all") -> np.ndarray:
    """``points`` moved by the similarity that best fits them onto ``onto``.

    ``fit_on``: ``"all"`` 478 points, or ``"stable"`` (:data:`STABLE`).
    """
    idx = np.arange(len(points)) if fit_on == "all" else np.asarray(STABLE)
    m = fit_similarity(points[idx], onto[idx])
    return points @ m[:, :2].T + m[:, 2]


def landmark_error(points: np.ndarray, real: np.ndarray, fit_on: str = "all") -> float:
    """Mean distance (px) over the 478 points after removing a similarity."""
    return float(np.linalg.norm(align(points, real, fit_on) - real, axis=1).mean())


def interocular(lm: np.ndarray) -> float:
    """Distance (px) between the eye centres (mean of each eye's corners)."""
    r = lm[list(RIGHT_EYE["corners"])].mean(0)
    left = lm[list(LEFT_EYE["corners"])].mean(0)
    return float(np.linalg.norm(left - r))


def mouth_opening(lm: np.ndarray) -> float:
    """Inner-lip gap (px): mean distance of three upper/lower inner-lip pairs."""
    up, lo = lm[list(INNER_UPPER_LIP)], lm[list(INNER_LOWER_LIP)]
    return float(np.linalg.norm(up - lo, axis=1).mean())


def eye_openings(lm: np.ndarray) -> tuple[float, float]:
    """(right, left) lid gap (px): mean distance of three upper/lower lid pairs."""
    out = []
    for eye in (RIGHT_EYE, LEFT_EYE):
        up, lo = lm[list(eye["upper"])], lm[list(eye["lower"])]
        out.append(float(np.linalg.norm(up - lo, axis=1).mean()))
    return out[0], out[1]


def lid_gaps(lm: np.ndarray) -> tuple[float, float]:
    """(right, left) signed lid gap (px): the three upper/lower lid pairs along the face's up.

    :func:`eye_openings` takes each pair's distance, which on a shut eye is what
    the mesh leaves between two points on the one lid line: their offset along
    it (the pairs are not one above the other when the lids meet) and any
    crossing.  On man-mouth's own shut eyes that reads 0.29-0.37 of his neutral
    opening, where woman-eyes' shut eyes read a median 0.13-0.19 of hers: the
    smaller eye's shut lids read a third open.  Along the up direction (perpendicular to the line
    between the eye centres, as :func:`brow_heights`), the offset counts for
    nothing and crossed lids read below zero.
    """
    r = lm[list(RIGHT_EYE["corners"])].mean(0)
    left = lm[list(LEFT_EYE["corners"])].mean(0)
    across = (left - r) / np.linalg.norm(left - r)
    up = np.array([across[1], -across[0]])
    if np.dot(up, lm[10] - (r + left) / 2) < 0:  # 10: forehead
        up = -up
    out = []
    for eye in (RIGHT_EYE, LEFT_EYE):
        up_pts, lo_pts = lm[list(eye["upper"])], lm[list(eye["lower"])]
        out.append(float(((up_pts - lo_pts) @ up).mean()))
    return out[0], out[1]


def brow_heights(lm: np.ndarray) -> tuple[float, float]:
    """(right, left) brow height (px): brow centroid above its eye's centre.

    Measured along the face's up direction (perpendicular to the line
    between the eye centres), so in-plane head rotation does not count.
    """
    r = lm[list(RIGHT_EYE["corners"])].mean(0)
    left = lm[list(LEFT_EYE["corners"])].mean(0)
    across = (left - r) / np.linalg.norm(left - r)
    up = np.array([across[1], -across[0]])  # image y grows downwards
    if np.dot(up, lm[10] - (r + left) / 2) < 0:  # 10: forehead
        up = -up
    out = []
    for brow, eye in ((RIGHT_BROW, r), (LEFT_BROW, left)):
        out.append(float(np.dot(lm[list(brow)].mean(0) - eye, up)))
    return out[0], out[1]


def features(lm: np.ndarray) -> dict[str, float]:
    """Mouth, eye openings and brow heights, each divided by the interocular distance."""
    io = interocular(lm)
    er, el = eye_openings(lm)
    br, bl = brow_heights(lm)
    return {
        "mouth": mouth_opening(lm) / io,
        "eye_right": er / io,
        "eye_left": el / io,
        "brow_right": br / io,
        "brow_left": bl / io,
    }


# ----------------------------------------------------------------- identity
class Identity:
    """dlib's 128-d face descriptor (face-recognition-models), for identity distances.

    Two frames of one person are about 0.14-0.26 apart, two people here 0.87;
    dlib's own threshold for "same person" is 0.6.
    """

    def __init__(self) -> None:
        import dlib
        import face_recognition_models as frm

        self._detector = dlib.get_frontal_face_detector()
        self._shape = dlib.shape_predictor(frm.pose_predictor_five_point_model_location())
        self._net = dlib.face_recognition_model_v1(frm.face_recognition_model_location())

    def descriptor(self, rgb: np.ndarray) -> np.ndarray | None:
        """The descriptor of the largest face, or None when dlib finds none."""
        img = np.ascontiguousarray(rgb, dtype=np.uint8)  # dlib misreads non-contiguous arrays
        boxes = self._detector(img, 1)
        if not boxes:
            return None
        box = max(boxes, key=lambda b: b.width() * b.height())
        shape = self._shape(img, box)
        return np.asarray(self._net.compute_face_descriptor(img, shape))

    @staticmethod
    def distance(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.linalg.norm(a - b))
