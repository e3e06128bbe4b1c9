"""Where an actor's target points come from: a point file, a tracked frame, a driving clip.

Front ends (the command line, the batch runner) call these so that every one
reads, tracks, checks and retargets a drive the same way.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from ._types import Progress
from .actor import ActorModel
from .alignment import apply_affine, fit_similarity, invert_affine
from .composite import FILLS, Fill
from .errors import InputError
from .landmarks import scheme_for

if TYPE_CHECKING:
    from .animation import Plan
    from .io import AudioSource
    from .synthesis import Synthesizer

__all__ = [
    "POINT_SUFFIXES",
    "POSES",
    "TRANSFERS",
    "Drive",
    "Pose",
    "Retarget",
    "Transfer",
    "check_in_actor_frame",
    "check_point_count",
    "check_side_by_side",
    "driver_frames",
    "driver_pose",
    "frame_range",
    "load_drive",
    "render_drive",
    "retarget_features",
    "target_from_file",
]

#: Suffixes read as point files (anything else is a video or image folder to track).
POINT_SUFFIXES = (".npz", ".csv", ".json")
Retarget = Literal["auto", "yes", "no"]
#: ``neutral``: the head stays in the actor's neutral position; ``driver``: it follows
#: the driver's in-plane head motion.
Pose = Literal["neutral", "driver"]
POSES = ("neutral", "driver")
#: How a driver's motion becomes the actor's: ``features`` (:func:`retarget_features`, the
#: default) or ``similarity`` (:func:`facedetail.animation.retarget` alone).
Transfer = Literal["features", "similarity"]
TRANSFERS = ("features", "similarity")

# dlib68's gaps that close: (upper, lower) point pairs of each eye's lids and of the inner lips.
# An eye's gap is scaled to the actor's eye (a full blink closes it, not crosses it); every gap
# is kept from turning over (closed lids and lips stay closed instead of folding the warp).
_LID_PAIRS = {"right_eye": ((1, 5), (2, 4)), "left_eye": ((1, 5), (2, 4))}
_LIP_PAIRS = {"inner_lips": ((1, 7), (2, 6), (3, 5))}
#: Bounds of an eye's scale (actor's lid gap over the driver's, both in the actor's frame):
#: beyond them the driver's neutral eye is nearly shut and its ratio means nothing.
EYE_SCALE = (0.25, 4.0)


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


def _read_points(path: Path):
    """:func:`facedetail.io.read_track`, its eyes checked (swapped or collapsed ones tear the
    face: :func:`facedetail.tracking.check_track_eyes`)."""
    from .io import read_track
    from .tracking import check_track_eyes

    track = read_track(path)
    check_track_eyes(track, path)
    return track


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
    track = _read_points(Path(path))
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
    pose : ndarray, shape (T, 2, 3)
        Per frame, the similarity from the actor's neutral framing (where
        :func:`facedetail.animation.render` puts the head) to the driver's head
        pose (:func:`driver_pose`); the identity with ``pose="neutral"``.
        :func:`facedetail.composite.posed` applies it.
    source : Path, optional
        The driving video or image folder (None for a point file): the frames of
        ``--side-by-side``.
    span : range
        The frames to render (``--start``/``--end``); the plan covers all of them.
    audio : AudioSource, optional
        The driving video's audio over ``span`` (None: no audio).
    path : str
        The drive as given, for messages.
    """

    points: np.ndarray
    fps: float
    names: list[str]
    found: np.ndarray
    retargeted: bool
    pose: np.ndarray | None = None
    source: Path | None = None
    span: range | None = None
    audio: AudioSource | None = None
    path: str = field(default="drive")

    def __post_init__(self) -> None:
        n = len(self.points)
        if self.pose is None:
            self.pose = np.broadcast_to(_IDENTITY, (n, 2, 3)).copy()
        if self.span is None:
            self.span = range(n)

    @property
    def n_frames(self) -> int:
        return len(self.points)


_IDENTITY = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The 2x3 affine ``a ∘ b`` (``b`` first)."""
    out = a[:, :2] @ b
    out[:, 2] += a[:, 2]
    return out


def driver_pose(
    driver: np.ndarray, model: ActorModel, driver_neutral: int | None = None
) -> np.ndarray:
    """Per frame, the similarity taking the actor's neutral framing to the driver's head pose.

    Fitted on the stable points (those that do not move with expression), as
    the pose removal of synthesis and retargeting is, so that applying it to
    a rendered frame (:func:`facedetail.composite.posed`) puts back exactly the
    head motion that was taken out.

    Parameters
    ----------
    driver : ndarray, shape (T, n_points, 2)
        The driver's points as tracked (before retargeting).
    model : ActorModel
    driver_neutral : int, optional
        None when the points are the actor's own (its clip, a marker file, or
        ``--retarget no``): the pose of frame t is the inverse of
        :meth:`ActorModel.pose_similarity`, the frame's own head position.
        Otherwise the driver's neutral frame: the driver's motion relative
        to it (``S_t``, from its neutral to frame t), carried into the
        actor's frame by the similarity ``A`` between the two neutral faces,
        ``A ∘ S_t ∘ A⁻¹`` (same rotation and scale as the driver's; its
        translation turned and scaled like :func:`facedetail.animation.retarget`
        turns the expression motion).

    Returns
    -------
    ndarray, shape (T, 2, 3)

    Example
    -------
    >>> pose = driver_pose(track.points, model)  # doctest: +SKIP
    >>> frame = posed(render(synth, plan, t), pose[t])  # doctest: +SKIP
    """
    stable = list(model.scheme.stable)
    driver = np.asarray(driver, dtype=np.float64)
    if driver_neutral is None:
        return np.stack([invert_affine(model.pose_similarity(p)) for p in driver])
    base = driver[driver_neutral][stable]
    to_actor = fit_similarity(base, model.points[0][stable])
    from_actor = invert_affine(to_actor)
    return np.stack(
        [
            _compose(to_actor, _compose(invert_affine(fit_similarity(p[stable], base)), from_actor))
            for p in driver
        ]
    )


def _up(points: np.ndarray, scheme) -> np.ndarray:
    """The face's up direction (unit, image y grows down), perpendicular to the eye line."""
    right = points[list(scheme.group("right_eye"))].mean(0)
    left = points[list(scheme.group("left_eye"))].mean(0)
    across = (left - right) / np.linalg.norm(left - right)
    up = np.array([across[1], -across[0]])
    brows = points[list(scheme.group("brows"))].mean(0)
    return up if np.dot(up, brows - (left + right) / 2) >= 0 else -up


def _gap_pairs(scheme, groups: dict) -> list[tuple[int, int]]:
    if not all(g in scheme.groups for g in (*groups, "right_eye", "left_eye", "brows")):
        return []
    return [
        (scheme.group(g)[a], scheme.group(g)[b]) for g, pairs in groups.items() for a, b in pairs
    ]


def retarget_features(
    driver: np.ndarray, driver_neutral: int, actor_neutral: np.ndarray, scheme
) -> np.ndarray:
    """The driver's motion on the actor's neutral, with lids and lips that close as the driver's.

    :func:`facedetail.animation.retarget` carries every point's motion by the
    one similarity between the two neutral faces.  A face's eyes are not its
    size, though: a driver whose neutral lids are 0.16 eye distances apart
    closes them by 0.16, which on an actor whose lids are 0.09 apart pushes
    the upper lid 0.07 below the lower one; a driver whose neutral lips are
    parted closes them past the actor's closed lips, and an actor whose
    neutral lips are parted keeps them parted when the driver's close.  The
    warp then folds the eye or the mouth over, or shows the mouth's interior,
    instead of closing it.  So, for the schemes that name eyes and lips
    (``dlib68``), along the face's up direction:

    - each lid pair's motion is scaled by the actor's neutral lid gap over
      the driver's (both measured in the actor's frame, the scale bounded by
      :data:`EYE_SCALE`): the actor's eye opens and closes by the driver's
      fraction of it, and a full blink closes it;
    - each inner-lip pair's gap is the driver's gap above closed lips, added
      to the actor's closed lips (closed: a gap of zero, or a neutral's own
      when its tracked lips cross): the actor's lips part as far as the
      driver's and close when they close, whatever either neutral did;
    - no lid or inner-lip pair ends up turned over, past closed: where it
      would, both points meet at their midpoint.

    Everything else (brows, jaw, lip corners, the motion across the face) is
    :func:`facedetail.animation.retarget`'s; a scheme without eyes and lips
    gets exactly that.

    Parameters
    ----------
    driver : ndarray, shape (T, P, 2)
        The driver's control points.
    driver_neutral : int
        Index of the driver's neutral frame.
    actor_neutral : ndarray, shape (P, 2)
        The actor's neutral control points (frame coordinates).
    scheme : PointScheme

    Returns
    -------
    ndarray, shape (T, P, 2)

    Example
    -------
    >>> out = retarget_features(driver_points, 0, model.points[0], model.scheme)  # doctest: +SKIP
    """
    from .animation import retarget

    out = retarget(driver, driver_neutral, actor_neutral, scheme)
    lids, lips = _gap_pairs(scheme, _LID_PAIRS), _gap_pairs(scheme, _LIP_PAIRS)
    if not lids and not lips:
        return out
    actor = np.asarray(actor_neutral, dtype=np.float64)
    up = _up(actor, scheme)
    stable = list(scheme.stable)
    base = np.asarray(driver[driver_neutral], dtype=np.float64)
    # The driver's neutral in the actor's frame: the one motion retarget() adds is out - actor.
    seen = apply_affine(fit_similarity(base[stable], actor[stable]), base)
    motion = out - actor
    for top, bottom in lids:
        driver_gap = float(np.dot(seen[top] - seen[bottom], up))
        actor_gap = float(np.dot(actor[top] - actor[bottom], up))
        if driver_gap <= 0 or actor_gap <= 0:
            continue  # a shut neutral eye: nothing to scale by
        k = float(np.clip(actor_gap / driver_gap, *EYE_SCALE))
        for i in (top, bottom):
            along = motion[:, i] @ up
            out[:, i] += np.outer((k - 1.0) * along, up)
    for top, bottom in lips:
        # retarget() adds the driver's gap change since its neutral to the actor's neutral
        # gap; measured from closed instead, the gap differs by this constant.
        driver_gap = float(np.dot(seen[top] - seen[bottom], up))
        actor_gap = float(np.dot(actor[top] - actor[bottom], up))
        shift = max(driver_gap, 0.0) - max(actor_gap, 0.0)
        out[:, top] += shift / 2 * up
        out[:, bottom] -= shift / 2 * up
    for top, bottom in lids + lips:
        # Not below zero, nor below the actor's own neutral gap (its tracked lips may cross).
        floor = min(float(np.dot(actor[top] - actor[bottom], up)), 0.0)
        gap = (out[:, top] - out[:, bottom]) @ up
        shut = np.minimum(gap - floor, 0.0)
        out[:, top] -= np.outer(shut / 2, up)
        out[:, bottom] += np.outer(shut / 2, up)
    return out


def frame_range(
    n_frames: int, start: int | None, end: int | None, what: str = "the drive"
) -> range:
    """The frames ``[start, end)`` of a drive of ``n_frames``, checked.

    Parameters
    ----------
    n_frames : int
    start, end : int, optional
        First frame and one past the last (None: 0 and ``n_frames``).
    what : str
        The drive, for the message.

    Returns
    -------
    range

    Raises
    ------
    InputError
        Naming the drive's frame count, for a start or end outside it or an
        empty range.

    Example
    -------
    >>> frame_range(100, 10, None)
    range(10, 100)
    """
    lo = 0 if start is None else start
    hi = n_frames if end is None else end
    for flag, value in (("--start", start), ("--end", end)):
        if value is not None and (
            not isinstance(value, int | np.integer) or isinstance(value, bool)
        ):
            raise InputError(f"{flag} must be a whole frame number, got {value!r}")
    if not 0 <= lo < n_frames:
        raise InputError(
            f"--start {lo} is out of range: {what} has {n_frames} frames (0..{n_frames - 1})"
        )
    if not 0 < hi <= n_frames:
        raise InputError(
            f"--end {hi} is out of range: {what} has {n_frames} frames (end at most {n_frames})"
        )
    if hi <= lo:
        raise InputError(f"--end {hi} must be after --start {lo} (the end frame is not rendered)")
    return range(int(lo), int(hi))


def check_side_by_side(path: str | os.PathLike) -> None:
    """Refuse ``--side-by-side`` for a point file (it has no frames to show).

    Cheap (the name only): call it before any long work.

    Example
    -------
    >>> check_side_by_side("drive.json")
    Traceback (most recent call last):
    ...
    facedetail.errors.InputError: --side-by-side needs a driving video; drive.json is a point file
    """
    if Path(path).suffix.lower() in POINT_SUFFIXES:
        raise InputError(f"--side-by-side needs a driving video; {Path(path).name} is a point file")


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
    *,
    pose: Pose = "neutral",
    start: int | None = None,
    end: int | None = None,
    tracker=None,
    ahead: int | None = None,
    transfer: Transfer = "features",
    lids: bool | None = None,
    gaze: bool = False,
) -> Drive:
    """Read or track a driving performance and turn it into the actor's target points.

    Parameters
    ----------
    path : str or PathLike
        A track (``.npz``), a marker file (``.csv``, ``.json``) or a video or
        image folder, tracked on the fly.
    model : ActorModel
    retarget : {"auto", "yes", "no"}
        Apply the driver's motion to the actor's neutral (``transfer``).
        ``auto``: unless the drive is the model's own clip (or its track) or a
        marker file (the actor's own motion).
    driver_neutral : int
        The driver's neutral frame, for retargeting.
    smooth : float, optional
        Stabilization strength for a tracked video (:func:`facedetail.tracking.check_smooth`).
    progress : callable, optional
    pose : {"neutral", "driver"}
        ``driver``: :attr:`Drive.pose` follows the driver's head (:func:`driver_pose`).
    start, end : int, optional
        The frames to render, ``end`` exclusive (:attr:`Drive.span`); checked
        before a video is tracked.  The whole drive is still read, so that a
        plan over it renders these frames exactly as a full render would.
    tracker : Tracker, optional
        For a video: the landmark tracker (default dlib's).
    ahead : int, optional
        For a video: frames decoded ahead of the tracker in a worker thread
        (:func:`facedetail.tracking.track_source`; 0: none).
    transfer : {"features", "similarity"}
        When retargeting: :func:`retarget_features` (lids scaled to the actor's
        eyes, closed lids and lips kept closed) or the plain similarity
        transfer :func:`facedetail.animation.retarget` (for comparison).
    lids : bool, optional
        For a video: the lids from the image (:func:`facedetail.tracking.correct_lids`;
        default :data:`facedetail.tracking.LIDS_DEFAULT`).  A driver whose blinks dlib
        leaves half open then shuts the actor's eyes.
    gaze : bool
        For a video: track the irises too (:func:`facedetail.tracking.gaze_tracker`),
        as a gaze model's points need.

    Returns
    -------
    Drive

    Raises
    ------
    InputError
        For an unreadable drive, a point count other than the model's, no face
        in any frame, a driver neutral out of range, ``smooth`` or ``lids`` with a
        point file, an unknown pose or transfer, or a frame range outside the drive.

    Examples
    --------
    >>> drive = load_drive("other.mp4", model, pose="driver", start=30)  # doctest: +SKIP
    >>> p = plan(Synthesizer(model), drive.points)  # doctest: +SKIP
    >>> frames = render_drive(synth, p, drive)  # doctest: +SKIP
    """
    from .animation import retarget as by_similarity
    from .io import audio_source, open_source
    from .tracking import interpolate_missing, no_face_error, track_source

    if pose not in POSES:
        raise InputError(f"--pose must be one of {', '.join(POSES)}, got {pose!r}")
    if transfer not in TRANSFERS:
        raise InputError(f"transfer must be one of {', '.join(TRANSFERS)}, got {transfer!r}")
    path = Path(path)
    video = None
    if path.suffix.lower() in POINT_SUFFIXES:
        for option, value in (("smooth", smooth), ("lids", lids)):
            if value is not None:
                raise InputError(
                    f"--{option} applies to dlib's tracking of a driving video, not to "
                    f"the points of {path.name}"
                )
        track = _read_points(path)
        span = frame_range(len(track.points), start, end, str(path))
        names = [f"row {i}" for i in range(len(track.points))]
        # A marker file is the actor's own motion; a track is when it tracked the model's clip.
        own = path.suffix.lower() != ".npz" or _same_file(track.source, model.source)
    else:
        source = open_source(path)
        span = frame_range(len(source), start, end, str(path))
        track = track_source(
            source, smooth, tracker=tracker, progress=progress, ahead=ahead, gaze=gaze, lids=lids
        )
        names = source.names
        own = _same_file(source.path, model.source)
        video = source.path
    check_point_count(track.points, model, str(path))
    # 70 points are dlib68_iris only by name: an unnamed 70-point file is a marker set.
    named = track.scheme or scheme_for(track.points.shape[-2], track.stable).name
    if "dlib68_iris" in (named, model.scheme.name) and named != model.scheme.name:
        raise InputError(
            f"{path}: its points are {named}, the model's {model.scheme.name} "
            "(the same count, another meaning)"
        )
    found = track.found
    if not found.any():
        raise no_face_error(path, len(found))
    if not 0 <= driver_neutral < len(found):
        raise InputError(
            f"--driver-neutral {driver_neutral} is out of range: {path} has {len(found)} frames"
        )
    do_retarget = {"yes": True, "no": False, "auto": not own}[retarget]
    if not do_retarget:
        check_in_actor_frame(track, model, path)
    points = track.points if found.all() else interpolate_missing(track.points, found)
    driven = points
    if do_retarget:
        if not found[driver_neutral]:
            raise InputError(f"--driver-neutral: {path} has no face in frame {driver_neutral}")
        apply_retarget = retarget_features if transfer == "features" else by_similarity
        driven = apply_retarget(points, driver_neutral, model.points[0], model.scheme)
        irises = list(model.scheme.irises)
        if irises:
            # Gaze as a fraction of the eye, placed inside the actor's (retargeted) eyes.
            from .tracking._iris import transfer_gaze

            driven[:, irises] = transfer_gaze(points, driver_neutral, driven, model.points[0])
    head = None
    if pose == "driver":
        head = driver_pose(points, model, driver_neutral if do_retarget else None)
    audio = None
    if video is not None and video.is_file():
        audio = audio_source(video, span.start, span.stop)
    return Drive(
        driven,
        track.fps or 30.0,
        names,
        found,
        do_retarget,
        pose=head,
        source=video,
        span=span,
        audio=audio,
        path=str(path),
    )


def driver_frames(drive: Drive, span: range | None = None) -> Iterator[np.ndarray]:
    """The driving video's frames over ``span`` (default :attr:`Drive.span`), in order.

    Raises
    ------
    InputError
        For a drive read from a point file (no frames to show).

    Example
    -------
    >>> left = next(driver_frames(drive))  # doctest: +SKIP
    """
    from .io import open_source

    if drive.source is None:
        check_side_by_side(drive.path)
        raise InputError(f"--side-by-side needs a driving video; {drive.path} has no frames")
    span = drive.span if span is None else span
    source = open_source(drive.source)
    if len(source) != drive.n_frames:
        raise InputError(
            f"{drive.source}: has {len(source)} frames now, {drive.n_frames} when it was tracked"
        )
    if source.kind == "images":
        for i in span:
            yield source.read([i])[0]
        return
    for i, frame in enumerate(source.iter_frames()):
        if i >= span.stop:
            return
        if i >= span.start:
            yield frame


def render_drive(
    synth: Synthesizer,
    plan: Plan,
    drive: Drive,
    side_by_side: bool = False,
    progress: Progress | None = None,
    fill: Fill = "blur",
    threads: int | None = None,
) -> Iterator[np.ndarray]:
    """The output frames of a drive: :attr:`Drive.span` rendered, posed, beside the driver.

    Frame t is ``posed(render(synth, plan, t), drive.pose[t])`` (and with
    ``side_by_side`` the driver's frame t on its left): nothing depends on
    the frames before it, so workers may split the span between them.

    Parameters
    ----------
    synth : Synthesizer
    plan : Plan
        Made over the whole drive (:func:`facedetail.animation.plan` of ``drive.points``).
    drive : Drive
    side_by_side : bool
        Driver | result (:func:`facedetail.composite.side_by_side`).
    progress : callable, optional
        Wraps the frame loop.
    fill : {"blur", "reflect"}
        How :func:`facedetail.composite.posed` fills the border a head motion uncovers.
    threads : int, optional
        Frames rendered at once (:func:`facedetail.io.map_frames`; by default 2
        on a machine with 2 cores or more), or 1 where numba's threading layer
        cannot run two at once (:func:`facedetail.io.frame_threads`).  The frames
        are the same whatever the count, and come in order.

    Yields
    ------
    ndarray, shape (H, W, 3), uint8

    Raises
    ------
    InputError
        ``side_by_side`` for a drive read from a point file (raised at the call).

    Example
    -------
    >>> frames = render_drive(synth, p, drive, side_by_side=True)  # doctest: +SKIP
    >>> write_video("out.mp4", frames, drive.fps, audio=drive.audio)  # doctest: +SKIP
    """
    if plan.n_frames != drive.n_frames:
        raise ValueError(f"the plan has {plan.n_frames} frames, the drive {drive.n_frames}")
    if side_by_side and drive.source is None:
        check_side_by_side(drive.path)
        raise InputError(f"--side-by-side needs a driving video; {drive.path} has no frames")
    if fill not in FILLS:
        raise ValueError(f"fill must be one of {FILLS}, got {fill!r}")
    if threads is not None and (
        isinstance(threads, bool) or not isinstance(threads, int) or threads < 1
    ):
        raise ValueError(f"threads must be a positive integer or None, got {threads!r}")
    return _render_span(synth, plan, drive, side_by_side, progress, fill, threads)


def _render_span(
    synth, plan, drive: Drive, side_by_side: bool, progress, fill: Fill, threads: int | None
) -> Iterator[np.ndarray]:
    from .animation import render
    from .composite import posed
    from .composite import side_by_side as beside
    from .io import map_frames

    def one(t: int) -> np.ndarray:
        return posed(render(synth, plan, t), drive.pose[t], fill)

    made = map_frames(one, drive.span, threads)
    loop = made if progress is None else progress(made, "frames", total=len(drive.span))
    left = driver_frames(drive) if side_by_side else None
    try:
        for frame in loop:
            if left is not None:
                frame = beside(next(left), frame)
            yield frame
    finally:  # left midway (closed, interrupted): the frame threads stop here, not at collection
        made.close()
