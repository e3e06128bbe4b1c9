"""Where an actor's target points come from: a point file, a tracked frame, a driving clip.

Front ends (the command line, the batch runner) call these so that every one
reads, tracks, checks and retargets a drive the same way.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from ._types import Progress
from .actor import ActorModel
from .errors import InputError

__all__ = [
    "POINT_SUFFIXES",
    "Drive",
    "Retarget",
    "check_in_actor_frame",
    "check_point_count",
    "load_drive",
    "target_from_file",
]

#: Suffixes read as point files (anything else is a video or image folder to track).
POINT_SUFFIXES = (".npz", ".csv", ".json")
Retarget = Literal["auto", "yes", "no"]


def check_point_count(points: np.ndarray, model: ActorModel, what: str) -> None:
    """Refuse points whose count per frame is not the model's."""
    if points.shape[-2] != model.scheme.n_points:
        raise InputError(
            f"{what} has {points.shape[-2]} control points per frame, the model "
            f"{model.scheme.n_points}"
        )


def check_in_actor_frame(track, model: ActorModel, path) -> None:
    """Refuse points meant for the actor's own frames that cannot be: another frame size
    recorded in the file, a point count other than the model's, or a point outside the frame.
    """
    from .tracking import inside_frame

    check_point_count(track.points, model, str(path))
    h, w = model.frame_size
    if track.frame_size is not None and tuple(track.frame_size) != (h, w):
        fh, fw = track.frame_size
        raise InputError(
            f"{path}: the points are for {fw}x{fh} frames, but the model's are {w}x{h} "
            "(a track of another clip? retarget it with --retarget yes)"
        )
    for row in np.flatnonzero(track.found):
        if not inside_frame(track.points[row], (h, w)):
            raise InputError(
                f"{path}: frame {int(track.frames[row])} has points outside the model's "
                f"{w}x{h} frame"
            )


def target_from_file(
    path: str | os.PathLike, frame: int | None = None, model: ActorModel | None = None
) -> np.ndarray:
    """One frame's points from a point file (the only frame, or the row of video ``frame``).

    With ``model``, the file is checked to be in the actor's frame
    (:func:`check_in_actor_frame`).

    Raises
    ------
    InputError
        If the file holds several frames and none is chosen, or not the one chosen.
    """
    from .io import read_track

    track = read_track(path)
    if model is not None:
        check_in_actor_frame(track, model, path)
    rows = np.flatnonzero(track.found)
    if frame is None:
        if len(rows) != 1:
            raise InputError(f"{path} holds {len(rows)} frames: choose one with --frame N")
        return track.points[rows[0]]
    hits = np.flatnonzero((np.asarray(track.frames) == frame) & track.found)
    if not hits.size:
        raise InputError(f"{path}: no points for frame {frame}")
    return track.points[hits[0]]


@dataclass
class Drive:
    """A driving performance, ready for :func:`facedetail.animation.animate`.

    Attributes
    ----------
    points : ndarray, shape (T, n_points, 2)
        The actor's target points of every frame (missing frames interpolated,
        retargeted when asked).
    fps : float
    names : list of str
        A label for every frame.
    found : ndarray of bool, shape (T,)
        Where the driver had a face (elsewhere the points are interpolated).
    retargeted : bool
    """

    points: np.ndarray
    fps: float
    names: list[str]
    found: np.ndarray
    retargeted: bool


def _same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    try:
        return Path(a).resolve() == Path(b).resolve()
    except OSError:
        return False


def load_drive(
    path: str | os.PathLike,
    model: ActorModel,
    retarget: Retarget = "auto",
    driver_neutral: int = 0,
    smooth: float | None = None,
    progress: Progress | None = None,
) -> Drive:
    """Read or track a driving performance and turn it into the actor's target points.

    Parameters
    ----------
    path : str or PathLike
        A track (``.npz``), a marker file (``.csv``, ``.json``) or a video or
        image folder, tracked on the fly.
    model : ActorModel
    retarget : {"auto", "yes", "no"}
        Apply the driver's motion to the actor's neutral (:func:`facedetail.animation.retarget`).
        ``auto``: unless the drive is the model's own clip (or its track) or a
        marker file (the actor's own motion).
    driver_neutral : int
        The driver's neutral frame, for retargeting.
    smooth : float, optional
        Stabilization strength for a tracked video (:func:`facedetail.tracking.check_smooth`).
    progress : callable, optional

    Returns
    -------
    Drive

    Raises
    ------
    InputError
        For an unreadable drive, a point count other than the model's, no face
        in any frame, a driver neutral out of range, or ``smooth`` with a point file.

    Examples
    --------
    >>> drive = load_drive("other.mp4", model)  # doctest: +SKIP
    >>> frames = animate(Synthesizer(model), drive.points)  # doctest: +SKIP
    """
    from .animation import retarget as apply_retarget
    from .io import open_source, read_track
    from .tracking import interpolate_missing, track_source

    path = Path(path)
    if path.suffix.lower() in POINT_SUFFIXES:
        if smooth is not None:
            raise InputError(
                "--smooth applies to dlib's tracking of a driving video, not to "
                f"the points of {path.name}"
            )
        track = read_track(path)
        names = [f"row {i}" for i in range(len(track.points))]
        # A marker file is the actor's own motion; a track is when it tracked the model's clip.
        own = path.suffix.lower() != ".npz" or _same_file(track.source, model.source)
    else:
        source = open_source(path)
        track = track_source(source, smooth, progress=progress)
        names = source.names
        own = _same_file(source.path, model.source)
    check_point_count(track.points, model, str(path))
    found = track.found
    if not found.any():
        raise InputError(f"{path}: no face found in any of its {len(found)} frames")
    if not 0 <= driver_neutral < len(found):
        raise InputError(
            f"--driver-neutral {driver_neutral} is out of range: {path} has {len(found)} frames"
        )
    do_retarget = {"yes": True, "no": False, "auto": not own}[retarget]
    if not do_retarget:
        check_in_actor_frame(track, model, path)
    points = track.points if found.all() else interpolate_missing(track.points, found)
    if do_retarget:
        if not found[driver_neutral]:
            raise InputError(f"--driver-neutral: {path} has no face in frame {driver_neutral}")
        points = apply_retarget(points, driver_neutral, model.points[0], model.scheme)
    return Drive(points, track.fps or 30.0, names, found, do_retarget)
