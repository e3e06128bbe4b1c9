"""MediaPipe face-mesh points grouped by face part, for a per-part landmark error (benchmarks).

The named parts are the point sets of MediaPipe's ``FACEMESH_*`` connection
sets (``mediapipe.python.solutions.face_mesh_connections``, mediapipe 0.10.21),
copied here because facedetail's Python cannot import MediaPipe::

    from mediapipe.python.solutions import face_mesh_connections as c
    sorted({i for e in c.FACEMESH_LIPS for i in e})

MediaPipe names no set for the rest of the face (316 of the 478 points: the
skin between the features), so :func:`face_parts` splits it by geometry on one
face's landmarks: ``forehead`` above the brows, ``mouth_surround`` (chin,
nasolabial skin) within 0.35 interocular distances of the lips, and ``cheeks``
the remaining skin below the brows (under the eyes, beside the nose, the cheeks).
"""

from __future__ import annotations

import numpy as np

LIPS = (
    0, 13, 14, 17, 37, 39, 40, 61, 78, 80, 81, 82, 84, 87, 88, 91, 95, 146, 178, 181, 185, 191,
    267, 269, 270, 291, 308, 310, 311, 312, 314, 317, 318, 321, 324, 375, 402, 405, 409, 415,
)  # fmt: skip
EYES = (
    249, 263, 362, 373, 374, 380, 381, 382, 384, 385, 386, 387, 388, 390, 398, 466,  # left
    7, 33, 133, 144, 145, 153, 154, 155, 157, 158, 159, 160, 161, 163, 173, 246,  # right
    468, 469, 470, 471, 472, 473, 474, 475, 476, 477,  # irises (centres 468, 473)
)  # fmt: skip
BROWS = (
    276, 282, 283, 285, 293, 295, 296, 300, 334, 336, 46, 52, 53, 55, 63, 65, 66, 70, 105, 107,
)  # fmt: skip
NOSE = (
    1, 2, 4, 5, 6, 19, 45, 48, 64, 94, 97, 98, 115, 168, 195, 197, 220, 275, 278, 294, 326,
    327, 344, 440,
)  # fmt: skip
CONTOUR = (
    10, 21, 54, 58, 67, 93, 103, 109, 127, 132, 136, 148, 149, 150, 152, 162, 172, 176, 234,
    251, 284, 288, 297, 323, 332, 338, 356, 361, 365, 377, 378, 379, 389, 397, 400, 454,
)  # fmt: skip
"""The face oval (jaw line, temples, top of the forehead)."""

NAMED = {"lips": LIPS, "eyes": EYES, "brows": BROWS, "nose": NOSE, "contour": CONTOUR}
PART_NAMES = ("lips", "mouth_surround", "eyes", "brows", "nose", "cheeks", "forehead", "contour")
"""Every part :func:`face_parts` returns; together they hold each of the 478 points once."""

_RIGHT_EYE_CORNERS, _LEFT_EYE_CORNERS = (33, 133), (263, 362)
_FOREHEAD_TOP = 10


def face_parts(lm: np.ndarray) -> dict[str, np.ndarray]:
    """Indices of the 478 points per part of :data:`PART_NAMES`, the skin split on ``lm``.

    Parameters
    ----------
    lm : ndarray, shape (478, 2)
        One face's MediaPipe landmarks (the model's neutral frame, say): only
        the unnamed skin points' split depends on it.

    Returns
    -------
    dict of str to ndarray of int
    """
    right = lm[list(_RIGHT_EYE_CORNERS)].mean(0)
    left = lm[list(_LEFT_EYE_CORNERS)].mean(0)
    io = float(np.linalg.norm(left - right))
    across = (left - right) / io
    up = np.array([across[1], -across[0]])
    if np.dot(up, lm[_FOREHEAD_TOP] - (left + right) / 2) < 0:
        up = -up
    named = {i for v in NAMED.values() for i in v}
    rest = np.array([i for i in range(len(lm)) if i not in named])
    height = (lm[rest] - (left + right) / 2) @ up
    brow_height = float(((lm[list(BROWS)] - (left + right) / 2) @ up).mean())
    to_lips = np.linalg.norm(lm[rest, None] - lm[None, list(LIPS)], axis=2).min(1)
    forehead = height > brow_height
    mouth = ~forehead & (to_lips < 0.35 * io)
    out = {k: np.asarray(v) for k, v in NAMED.items()}
    out["forehead"] = rest[forehead]
    out["mouth_surround"] = rest[mouth]
    out["cheeks"] = rest[~forehead & ~mouth]
    return {k: out[k] for k in PART_NAMES}


def part_errors(points: np.ndarray, real: np.ndarray, parts: dict[str, np.ndarray]) -> np.ndarray:
    """Mean distance (px) per part (in :data:`PART_NAMES` order) of already aligned points."""
    d = np.linalg.norm(points - real, axis=1)
    return np.array([float(d[parts[k]].mean()) for k in PART_NAMES])
