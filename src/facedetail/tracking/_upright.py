"""Why a clip has no face: the refusal, and whether its frames are stored turned.

A clip whose pixels are stored sideways (a phone's portrait video re-encoded
without its display matrix, a photo folder rotated by a tool that dropped the
EXIF orientation) gives dlib no face in any frame.  The refusal then says
which way to turn it, from a few of its frames detected in the three other
orientations.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError

__all__ = ["no_face_error", "turned_hint"]

SAMPLED = 4
"""Frames of a face-less clip tried in the other orientations (the first, then every 10th)."""

_TURNS = {1: "90° counter-clockwise", 2: "upside down", 3: "90° clockwise"}
_TRANSPOSE = {1: "transpose=2", 2: "transpose=1,transpose=1", 3: "transpose=1"}


def no_face_error(path: str | os.PathLike, n_frames: int) -> InputError:
    """The refusal of a clip with no face in any frame, saying how to turn it if that helps.

    Parameters
    ----------
    path : path-like
        The clip (a video or an image folder); anything else (a point file)
        gets the plain refusal.
    n_frames : int
        Its frame count, for the message.

    Returns
    -------
    InputError
        ``"PATH: no face found in any of its N frames"`` and :func:`turned_hint`.

    Example
    -------
    >>> str(no_face_error("markers.csv", 3))
    'markers.csv: no face found in any of its 3 frames'
    """
    return InputError(f"{path}: no face found in any of its {n_frames} frames{turned_hint(path)}")


def turned_hint(path: str | os.PathLike) -> str:
    """``"; turned ... upright)"`` where dlib finds a face in a clip's sampled frames turned a
    quarter or half turn (which turn, and an ffmpeg filter that makes it), else ``""``.

    For the refusals of a clip with no face, or with faces in too few frames.

    Example
    -------
    >>> turned_hint("markers.csv")
    ''
    """
    turns = _turn_with_a_face(path)
    if not turns:
        return ""
    return (
        f"; turned {_TURNS[turns]} its frames show one: the clip is stored turned "
        f"(e.g. ffmpeg -i IN -vf {_TRANSPOSE[turns]} OUT turns it upright)"
    )


def _turn_with_a_face(path: str | os.PathLike) -> int:
    """Quarter turns (1-3, counter-clockwise) that show dlib a face in a few frames, or 0."""
    from ..io import open_source

    try:
        source = open_source(path)
    except InputError:  # a point file, or unreadable: nothing to turn
        return 0
    indices = [i for i in range(0, 10 * SAMPLED, 10) if i < len(source)]
    try:
        frames = source.read(indices)
    except InputError:
        return 0
    import dlib

    detector = dlib.get_frontal_face_detector()
    best, best_score = 0, 0.0
    for turns in (1, 2, 3):
        # The detector's score of its best face in every frame (a half turn also
        # fires at times on a quarter-turned face: the most confident turn wins).
        found = [detector.run(np.ascontiguousarray(np.rot90(_small(f), turns)), 1, 0.0)[1]
                 for f in frames]  # fmt: skip
        score = sum(max(s, default=0.0) for s in found)
        if sum(len(s) > 0 for s in found) * 2 >= len(frames) and score > best_score:
            best, best_score = turns, score
    return best


def _small(frame: np.ndarray, side: int = 320) -> np.ndarray:
    """``frame`` with its shorter side at most ``side`` px (dlib's detector is slow above)."""
    import cv2

    h, w = frame.shape[:2]
    scale = side / min(h, w)
    if scale >= 1:
        return frame
    return cv2.resize(frame, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
