"""Tracking stage: control points for every frame of a clip.

A :class:`Tracker` turns one RGB frame into control points (or None where it
finds no face); :class:`DlibTracker` is dlib's 68-point predictor, and
:class:`IrisTracker` adds the two iris centres to its points (the
``dlib68_iris`` layout: gaze as control points, ``gaze=True`` below).
:func:`track_frames` runs a tracker through a sequence and, for video,
stabilizes the points along their optical flow (:func:`smooth_track`);
:func:`track_source` does it for a whole :class:`~facedetail.io.FrameSource`,
and :func:`align_track` lays a point file over a source instead.

A face whose points are not all inside the frame (a head half out of the
picture; a chin a few pixels below the edge is tolerated, :data:`OUTSIDE_TOLERANCE`)
counts as not found: its frame would be aligned from smeared border pixels.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from .._types import Progress, no_progress
from ..errors import InputError
from ._dlib import DlibTracker
from ._iris import IrisTracker
from ._lids import (
    LidTracker,
    check_eye_shapes,
    correct_lids,
    eye_apertures,
    eye_reflections,
    uncross_lids,
)
from ._lips import uncross_lips
from ._stabilize import DEFAULT_SMOOTH, interpolate_missing, landmark_flow, smooth_track
from ._upright import no_face_error, turned_hint

__all__ = [
    "DEFAULT_SMOOTH",
    "GAZE_DEFAULT",
    "LIDS_DEFAULT",
    "LIPS_DEFAULT",
    "MAX_SMOOTH",
    "OUTSIDE_TOLERANCE",
    "DlibTracker",
    "IrisTracker",
    "LidTracker",
    "Tracker",
    "align_track",
    "check_eye_shapes",
    "check_smooth",
    "check_track_eyes",
    "correct_lids",
    "eye_apertures",
    "eye_reflections",
    "gaze_tracker",
    "how_tracked",
    "inside_frame",
    "interpolate_missing",
    "landmark_flow",
    "no_face_error",
    "smooth_track",
    "track_around",
    "track_frames",
    "track_source",
    "turned_hint",
    "uncross_lids",
    "uncross_lips",
    "wants_gaze",
    "wants_lids",
]

#: Largest stabilization strength: at S the detections are averaged over about
#: 2·sqrt(S) frames (60 at 1000); beyond that the path is the flow alone and the
#: tridiagonal system loses precision.
MAX_SMOOTH = 1000.0
#: Whether ``track``, ``build`` and ``evaluate`` find the irises when ``--gaze`` is not given.
GAZE_DEFAULT = False
#: Whether tracking corrects dlib's lids from the image (:func:`correct_lids`) when not told:
#: on.  Against MediaPipe's eye opening (``benchmarks/lids.py``) it raises the correlation
#: over frames on all four clips (R/L: man-mouth .75/.71 -> .88/.85, woman-eyes .98/.98 ->
#: .99/.99, man-pucker .86/.84 -> .91/.88, woman-frown .94/.95 -> .96/.97), closes shut eyes
#: from about half of the median opening to 0.05-0.2 of it, and keeps open eyes open (median
#: on open frames within 1 % of dlib's).  A lowered eye in shadow can still read narrower.
LIDS_DEFAULT = True
#: Whether tracking moves dlib's crossed inner lips together (:func:`uncross_lips`) when not
#: told: on, because a real mouth cannot cross them and the warp mesh turns over there
#: (``benchmarks/lips.py``: turned-over triangles 485 -> 10 on man-mouth, 196 -> 4 on
#: woman-eyes, 186 -> 1 on man-pucker, 515 -> 264 on woman-frown), while
#: ``warp_accuracy.py``'s landmark error stays within 0.01 px on all four clips.
LIPS_DEFAULT = True
#: dlib's point layouts: the ones whose lips :func:`uncross_lips` and eyes
#: :func:`check_eye_shapes` know.
_DLIB_SCHEMES = ("dlib68", "dlib68_iris")
#: Frames on each side of a chosen frame that ``track_around`` tracks for stabilization.
AROUND = 7


@runtime_checkable
class Tracker(Protocol):
    """What :func:`track_frames` needs of a landmark tracker.

    Attributes
    ----------
    n_points : int
        Points it returns per frame.
    scheme_name : str
        The point layout they follow (:data:`facedetail.landmarks.SCHEME_NAMES`).
    """

    n_points: int
    scheme_name: str

    def __call__(self, frame: np.ndarray) -> np.ndarray | None:
        """Points of the face in an RGB uint8 frame, shape (n_points, 2), or None."""

    def reset(self) -> None:
        """Forget any state carried from frame to frame."""

    # Optional: ``finish(points) -> points``, applied to the whole track after smoothing
    # (:class:`IrisTracker` moves its irises back inside the eyes there).


#: How far, as a fraction of the face's size, points may lie outside the frame and the face
#: still count as inside: dlib puts the chin a few pixels below the frame edge when it is cut
#: (up to 6 px in 123 frames of woman-frown, a 0.03 fraction), a half-visible face is far out.
OUTSIDE_TOLERANCE = 0.1


def inside_frame(
    points: np.ndarray, size: tuple[int, int], tolerance: float = OUTSIDE_TOLERANCE
) -> bool:
    """Whether a face's points lie inside a frame of ``size`` = (height, width).

    Points may lie outside by ``tolerance`` times the face's size (the larger
    spread of the points' 10th to 90th percentiles in x and y, which one wild
    point does not change).
    """
    return not _outside(points, size, tolerance).any()


def _outside(points: np.ndarray, size: tuple[int, int], tolerance: float) -> np.ndarray:
    """Which points lie outside the frame by more than the tolerance (all, if any is NaN)."""
    p = np.asarray(points, dtype=np.float64)
    if not np.isfinite(p).all():
        return np.ones(len(p), bool)
    lo, hi = np.percentile(p, [10, 90], axis=0)
    margin = tolerance * float((hi - lo).max())
    h, w = size
    return (
        (p[:, 0] < -0.5 - margin)
        | (p[:, 0] > w - 0.5 + margin)
        | (p[:, 1] < -0.5 - margin)
        | (p[:, 1] > h - 0.5 + margin)
    )


def check_smooth(strength: float | None, kind: str) -> float:
    """The stabilization strength for a source of ``kind`` ("video" or "images"), checked.

    None gives the default: :data:`DEFAULT_SMOOTH` for a video, 0 (off) for an
    image folder, whose images need not be consecutive.

    Raises
    ------
    InputError
        For a negative, non-finite or too large strength.
    """
    if strength is None:
        return DEFAULT_SMOOTH if kind == "video" else 0.0
    if not (np.isfinite(strength) and 0 <= strength <= MAX_SMOOTH):
        raise InputError(f"--smooth must be a number from 0 to {MAX_SMOOTH:g}, got {strength}")
    return float(strength)


def track_frames(
    frames: Iterable[np.ndarray],
    tracker: Tracker | None = None,
    progress: Progress | None = None,
    smooth: float = 0.0,
    lips: bool | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Track the landmarks through a sequence of frames.

    Parameters
    ----------
    frames : iterable of ndarray, shape (H, W, 3), uint8
        RGB frames, in time order when ``smooth`` is used.
    tracker : Tracker, optional
        A tracker to reuse (by default a new :class:`DlibTracker`, with the lids corrected
        from the image when :data:`LIDS_DEFAULT`: :func:`gaze_tracker`).
    progress : callable, optional
        ``progress(iterable, description)`` wrapping the frame loop.
    smooth : float
        Strength of the flow-guided smoothing (:func:`smooth_track`); 0 keeps
        the tracker's points as they are.
    lips : bool, optional
        Move crossed inner-lip pairs of a ``dlib68`` or ``dlib68_iris`` track
        together, after the smoothing (:func:`uncross_lips`; default
        :data:`LIPS_DEFAULT`).

    Returns
    -------
    points : ndarray, shape (N, n_points, 2)
        Landmarks; NaN in frames where no face was found, or where the face
        was not wholly inside the frame.
    found : ndarray of bool, shape (N,)

    Examples
    --------
    >>> points, found = track_frames(source.iter_frames(), smooth=10)  # doctest: +SKIP
    """
    tracker = tracker or gaze_tracker()
    n = tracker.n_points
    loop = frames if progress is None else progress(frames, "track")
    points, found, flows = [], [], []
    flow = _Flow(n)
    # The optical flow of frame t (OpenCV, without the GIL) runs in a thread while the
    # tracker (dlib, which holds the GIL) works on frame t+1: the same numbers, sooner.
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="flow") as pool:
        for frame in loop:
            pts = tracker(frame)
            if pts is not None and not inside_frame(pts, frame.shape[:2]):
                pts = None
            if smooth:
                follows = pts is not None and found and found[-1]
                if len(flows) > 1:
                    flows[-2].result()  # at most two frames waiting for their flow
                grey = cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY)
                flows.append(pool.submit(flow, grey, points[-1] if follows else None))
            found.append(pts is not None)
            points.append(pts if pts is not None else np.full((n, 2), np.nan))
        motions = [f.result() for f in flows]
    if not points:
        raise InputError("no frames to track")
    points, found = np.stack(points), np.array(found)
    if smooth:
        motion, motion_ok = (np.stack(m) for m in zip(*motions, strict=True))
        points = smooth_track(points, found, motion, motion_ok, smooth)
        finish = getattr(tracker, "finish", None)
        if finish is not None:
            points = finish(points)
    if (LIPS_DEFAULT if lips is None else lips) and tracker.scheme_name in _DLIB_SCHEMES:
        points = uncross_lips(points)
    return points, found


def wants_gaze(asked: str | None) -> bool:
    """Whether ``--gaze`` (``"on"``, ``"off"``, or None when not given) asks for the irises.

    Example
    -------
    >>> wants_gaze("on"), wants_gaze(None) == GAZE_DEFAULT
    (True, True)
    """
    return GAZE_DEFAULT if asked is None else asked == "on"


def wants_lids(asked: str | None) -> bool:
    """Whether ``--lids`` (``"image"``, ``"dlib"``, or None when not given) asks for
    :func:`correct_lids`.

    Example
    -------
    >>> wants_lids("image"), wants_lids(None) == LIDS_DEFAULT
    (True, True)
    """
    return LIDS_DEFAULT if asked is None else asked == "image"


def how_tracked(smooth: float | None, kind: str, gaze: bool, lids: bool = LIDS_DEFAULT) -> str:
    """How :func:`track_source` tracks, in a report's words (the smoothing it resolves to).

    Example
    -------
    >>> how_tracked(None, "video", False, lids=False)
    'dlib, stabilized along optical flow (--smooth 10)'
    >>> how_tracked(None, "video", True, lids=True)
    'dlib, stabilized along optical flow (--smooth 10), lids from the image (--lids image), with the irises (--gaze on)'
    """  # noqa: E501
    note = f"dlib, stabilized along optical flow (--smooth {check_smooth(smooth, kind):g})"
    note += ", lids from the image (--lids image)" if lids else ""
    return note + (", with the irises (--gaze on)" if gaze else "")


def gaze_tracker(
    tracker: Tracker | None = None, gaze: bool = False, lids: bool | None = None
) -> Tracker:
    """The tracker to use: ``tracker`` (a new :class:`DlibTracker` by default), with irises.

    With ``gaze`` a tracker without irises is wrapped in :class:`IrisTracker`; one that
    has them already is used as it is.  With ``lids`` (default :data:`LIDS_DEFAULT`) a
    :class:`DlibTracker` is first wrapped in :class:`LidTracker`, whose lids follow the
    image (:func:`correct_lids`), so that the irises are looked for in the corrected eyes;
    other trackers are not: the correction is for dlib's loose eye outlines.

    Examples
    --------
    >>> gaze_tracker(gaze=True).scheme_name  # doctest: +SKIP
    'dlib68_iris'
    """
    tracker = tracker or DlibTracker()
    if (LIDS_DEFAULT if lids is None else lids) and isinstance(tracker, DlibTracker):
        tracker = LidTracker(tracker)
    if gaze and tracker.scheme_name != IrisTracker.scheme_name:
        tracker = IrisTracker(tracker)
    return tracker


class _Flow:
    """The motion of the previous frame's points into each grey frame, frame after frame.

    Called in frame order (by one worker thread): it keeps the previous grey frame.
    """

    def __init__(self, n_points: int) -> None:
        self.n, self.grey = n_points, None

    def __call__(self, grey: np.ndarray, before: np.ndarray | None):
        previous, self.grey = self.grey, grey
        if before is None:
            return np.zeros((self.n, 2)), np.zeros(self.n, bool)
        return landmark_flow(previous, grey, before)


def track_source(
    source,
    smooth: float | None = None,
    tracker: Tracker | None = None,
    progress: Progress | None = None,
    ahead: int | None = None,
    gaze: bool = False,
    lids: bool | None = None,
    lips: bool | None = None,
):
    """Track every frame of a video or image folder.

    The frames are decoded in a worker thread (:func:`facedetail.io.read_ahead`)
    while the previous ones are tracked; the points are the same as when they
    are decoded one by one (``ahead=0``).

    Parameters
    ----------
    source : FrameSource
        From :func:`facedetail.io.open_source`.
    smooth : float, optional
        Stabilization strength (:func:`check_smooth`; default by the source's kind).
    tracker : Tracker, optional
    progress : callable, optional
    ahead : int, optional
        Frames decoded ahead of the tracker (default :data:`facedetail.io.AHEAD`;
        0: decode in this thread).
    gaze : bool
        Add the iris centres (:class:`IrisTracker`, scheme ``dlib68_iris``).
    lids : bool, optional
        Correct a :class:`DlibTracker`'s lids from the image (:class:`LidTracker`;
        default :data:`LIDS_DEFAULT`).
    lips : bool, optional
        Move crossed inner lips together (:func:`uncross_lips`; default
        :data:`LIPS_DEFAULT`).

    Returns
    -------
    Track
        Points of every frame (NaN and ``found`` False where no whole face),
        with the source's fps, frame size and resolved path, and the tracker's
        scheme name.

    Examples
    --------
    >>> from facedetail.io import open_source
    >>> track = track_source(open_source("clip.mp4"))  # doctest: +SKIP
    """
    from ..io import AHEAD, Track, read_ahead

    strength = check_smooth(smooth, source.kind)
    tracker = gaze_tracker(tracker, gaze, lids)
    wrap = progress or no_progress
    with read_ahead(source.iter_frames(), AHEAD if ahead is None else ahead) as decoded:
        frames = wrap(decoded, "track", total=len(source))
        points, found = track_frames(frames, tracker, smooth=strength, lips=lips)
    path = _resolved(source.path)
    return Track(points, found, source.fps, source.size, path, scheme=tracker.scheme_name)


def track_around(
    source,
    index: int,
    smooth: float | None = None,
    tracker: Tracker | None = None,
    gaze: bool = False,
    lids: bool | None = None,
    lips: bool | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Points of one frame, stabilized over the frames around it.

    Stabilizing needs the neighbours, so the :data:`AROUND` frames on each side
    are tracked too (just the one frame when ``smooth`` is 0).  ``gaze`` adds
    the iris centres (:class:`IrisTracker`); ``lids`` and ``lips`` as :func:`track_source`.

    Returns
    -------
    points : ndarray, shape (n_points, 2)
    frame : ndarray, shape (H, W, 3), uint8
        The frame itself.

    Raises
    ------
    InputError
        If the index is out of range or the frame has no whole face.
    """
    if not 0 <= index < len(source):
        raise InputError(f"frame {index} is out of range: {source.path} has {len(source)} frames")
    strength = check_smooth(smooth, source.kind)
    lo, hi = (max(0, index - AROUND), min(len(source), index + AROUND + 1))
    if not strength:
        lo, hi = index, index + 1
    frames = source.read(list(range(lo, hi)))
    points, found = track_frames(
        frames, gaze_tracker(tracker, gaze, lids), smooth=strength, lips=lips
    )
    if not found[index - lo]:
        raise InputError(f"{source.path}: no whole face in frame {index}")
    return points[index - lo], frames[index - lo]


def align_track(track, source, path: str | Path):
    """Lay the rows of a point file over the frames of ``source``.

    Parameters
    ----------
    track : Track
        As read by :func:`facedetail.io.read_track` from ``path``.
    source : FrameSource
    path : str or Path
        The point file, for messages.

    Returns
    -------
    Track
        One row per frame of ``source`` (NaN and not found where the file has none).

    Raises
    ------
    InputError
        For a frame index outside the source, a stored frame size other than
        the source's, or a point outside the frame.
    """
    from ..io import Track, match_frame_size

    match_frame_size(track, source, path)  # first: another clip's track says so plainly
    frames = np.asarray(track.frames)
    bad = [int(f) for f in frames if not 0 <= f < len(source)]
    if bad:
        raise InputError(
            f"{path}: frame {bad[0]} is out of range: {source.path} has {len(source)} frames"
        )
    _check_inside(track, source.size, path)
    check_track_eyes(track, path)  # before the spikes: a collapsed eye is named as one
    _check_spikes(track, path)
    points = np.full((len(source), track.n_points, 2), np.nan)
    found = np.zeros(len(source), bool)
    points[frames] = np.where(track.found[:, None, None], track.points, np.nan)
    found[frames] = track.found
    path = _resolved(source.path)
    return Track(points, found, source.fps, source.size, path, track.stable, scheme=track.scheme)


#: A point that leaves its path by more than this many face sizes (the RMS distance of the
#: points from their centroid) for one frame and comes back is a mistyped or mis-detected
#: point, not motion.  Real mouths come near a quarter: dlib's inner lip on man-mouth
#: sampled at 7.5 fps jumps 0.26 and back; a wild point is usually many face sizes off.
SPIKE_FRACTION = 1.0


def _check_inside(track, size: tuple[int, int], path) -> None:
    for row in np.flatnonzero(track.found):
        outside = np.flatnonzero(_outside(track.points[row], size, OUTSIDE_TOLERANCE))
        if outside.size:
            k = int(outside[0])
            x, y = track.points[row, k]
            raise InputError(
                f"{path}: point {k} of frame {int(track.frames[row])} at "
                f"({x:.1f}, {y:.1f}) lies outside the {size[1]}x{size[0]} frame"
            )


def check_track_eyes(track, path: str | Path) -> None:
    """:func:`check_eye_shapes` of a point file's track when its points are dlib's layout
    (named so, or 68 unnamed points); other layouts (markers) have no eyes to check.

    Example
    -------
    >>> check_track_eyes(read_track("drive.csv"), "drive.csv")  # doctest: +SKIP
    """
    from ..landmarks import scheme_for

    named = track.scheme or scheme_for(track.points.shape[-2], track.stable).name
    if named in _DLIB_SCHEMES:
        check_eye_shapes(track.points, track.found, str(path), track.frames)


def _check_spikes(track, path) -> None:
    """Refuse a point that jumps away for one frame and back (see :data:`SPIKE_FRACTION`)."""
    order = np.argsort(track.frames)
    frames = np.asarray(track.frames)[order]
    pts = track.points[order]
    ok = track.found[order]
    consecutive = np.diff(frames) == 1
    triple = ok[:-2] & ok[1:-1] & ok[2:] & consecutive[:-1] & consecutive[1:]
    if not triple.any():
        return
    scale = np.sqrt(((pts - pts.mean(axis=1, keepdims=True)) ** 2).sum(-1).mean(-1))
    middle = pts[1:-1] - (pts[:-2] + pts[2:]) / 2
    jump = np.linalg.norm(middle, axis=-1) / np.maximum(scale[1:-1, None], 1e-9)
    through = np.linalg.norm(pts[2:] - pts[:-2], axis=-1) / np.maximum(scale[1:-1, None], 1e-9)
    spikes = triple[:, None] & (jump > SPIKE_FRACTION) & (through < jump)
    if spikes.any():
        t, k = np.argwhere(spikes)[0]
        x, y = pts[t + 1, k]
        raise InputError(
            f"{path}: point {int(k)} of frame {int(frames[t + 1])} at ({x:.1f}, {y:.1f}) jumps "
            f"{jump[t, k]:.2f} face sizes away from its path and back: a wild point"
        )


def _resolved(path) -> str:
    try:
        return str(Path(path).resolve())
    except OSError:
        return str(path)


def frames_named(names: Sequence[str], mask: np.ndarray, limit: int = 8) -> str:
    """The names of the frames where ``mask`` is true, at most ``limit`` of them."""
    chosen = [names[i] for i in np.flatnonzero(mask)]
    shown = ", ".join(chosen[:limit])
    return shown + (f", ... ({len(chosen) - limit} more)" if len(chosen) > limit else "")
