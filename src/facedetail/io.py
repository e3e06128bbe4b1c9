"""Input and output at the edges: videos, image folders, point files, atomic writes.

Point files
-----------
Wherever a track is accepted, three formats are read:

``.npz``
    A track written by ``facedetail track``: ``points`` (N, P, 2),
    ``found`` (N,), ``fps``, ``frame_size`` (height, width), ``source``.
``.csv``
    One row per frame, ``frame,x0,y0,x1,y1,...``; an optional header row
    (any row whose first cell is not a number) is skipped.  Every row has
    the same number of points.
``.json``
    ``{"points": [[[x, y], ...], ...], "frames": [...], "stable": [...],
    "fps": 30}``; only ``points`` is required.  ``frames`` gives the video
    frame index of every row (default 0, 1, 2, ...), ``stable`` the indices
    of the points that do not move with expression, used for pose removal
    (default: all points).

Coordinates are pixels, x to the right, y down, origin at the top-left
corner of the top-left pixel's centre.  Any number of points per frame is
accepted: 68 are read as dlib's layout, any other count as markers.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError

__all__ = [
    "FrameSource",
    "Track",
    "atomic_path",
    "open_source",
    "read_track",
    "write_track",
    "write_video",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success.

    An exception (or an interrupt) removes the temporary file, so a partial
    file never appears under the target name.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.stem}.", suffix=f".part{target.suffix}", dir=target.parent
    )
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()


@dataclass
class FrameSource:
    """A video file or a folder of images, read lazily.

    Attributes
    ----------
    path : Path
    kind : str
        ``"video"`` or ``"images"``.
    names : list of str
        A label for every frame (``"frame 12"`` or the file name).
    fps : float
    size : tuple of int
        ``(height, width)`` of every frame.
    """

    path: Path
    kind: str
    names: list[str]
    fps: float
    size: tuple[int, int]
    files: list[Path] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.names)

    def iter_frames(self) -> Iterator[np.ndarray]:
        """Every frame in order, RGB uint8 (H, W, 3), C-contiguous."""
        if self.kind == "images":
            for f in self.files:
                yield _read_image(f)
            return
        import av

        with av.open(str(self.path)) as container:
            for frame in container.decode(video=0):
                yield np.ascontiguousarray(frame.to_ndarray(format="rgb24"))

    def read(self, indices: Sequence[int]) -> list[np.ndarray]:
        """The frames at ``indices`` (in the order given)."""
        wanted = {int(i) for i in indices}
        got: dict[int, np.ndarray] = {}
        if self.kind == "images":
            got = {i: _read_image(self.files[i]) for i in wanted}
        else:
            for i, frame in enumerate(self.iter_frames()):
                if i in wanted:
                    got[i] = frame
                if len(got) == len(wanted):
                    break
        return [got[int(i)] for i in indices]


def _read_image(path: Path) -> np.ndarray:
    import imageio.v3 as iio

    try:
        img = iio.imread(path)
    except Exception as exc:
        raise InputError(f"{path}: not a readable image ({exc.__class__.__name__})") from None
    if img.ndim == 2:
        img = np.stack([img] * 3, axis=-1)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise InputError(f"{path}: unsupported image layout {img.shape}")
    if img.dtype != np.uint8:
        scale = 255.0 / np.iinfo(img.dtype).max if img.dtype.kind in "ui" else 255.0
        img = np.clip(img.astype(np.float64) * scale, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img[..., :3])


def _open_video(path: Path) -> FrameSource:
    import av

    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise InputError(f"{path}: has no video stream")
            stream = container.streams.video[0]
            fps = float(stream.average_rate or stream.guessed_rate or 30.0)
            count = 0
            size = None
            for frame in container.decode(video=0):
                if size is None:
                    size = (frame.height, frame.width)
                count += 1
    except InputError:
        raise
    except Exception as exc:
        raise InputError(f"{path}: not a readable video ({exc.__class__.__name__})") from None
    if count == 0 or size is None:
        raise InputError(f"{path}: the video has no frames")
    return FrameSource(path, "video", [f"frame {i}" for i in range(count)], fps, size)


def _open_folder(path: Path) -> FrameSource:
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise InputError(f"{path}: no images in the folder ({', '.join(IMAGE_SUFFIXES)})")
    import imageio.v3 as iio

    size = None
    for f in files:
        try:
            props = iio.improps(f)
        except Exception as exc:
            raise InputError(f"{f}: not a readable image ({exc.__class__.__name__})") from None
        shape = tuple(props.shape[:2])
        if size is None:
            size = shape
        elif shape != size:
            raise InputError(
                f"{path}: images differ in size: {files[0].name} is {size[1]}x{size[0]}, "
                f"{f.name} is {shape[1]}x{shape[0]}"
            )
    return FrameSource(path, "images", [f.name for f in files], 30.0, size, files)


def open_source(path: str | os.PathLike) -> FrameSource:
    """Open a video file or a folder of images.

    Raises
    ------
    InputError
        If the path does not exist or is neither a readable video nor a folder
        of images of one size.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    if path.is_dir():
        return _open_folder(path)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        img = _read_image(path)
        return FrameSource(path.parent, "images", [path.name], 30.0, img.shape[:2], [path])
    return _open_video(path)


@dataclass
class Track:
    """Control points for every frame of a clip.

    Attributes
    ----------
    points : ndarray, shape (N, P, 2)
        Pixel positions; NaN where ``found`` is False.
    found : ndarray of bool, shape (N,)
    fps : float
    frame_size : tuple of int or None
        ``(height, width)`` of the frames, when known.
    source : str
    stable : tuple of int or None
        Indices of the points for pose removal, when the file names them.
    frames : ndarray of int, shape (N,)
        Video frame index of every row.
    """

    points: np.ndarray
    found: np.ndarray
    fps: float = 30.0
    frame_size: tuple[int, int] | None = None
    source: str = ""
    stable: tuple[int, ...] | None = None
    frames: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.frames is None:
            self.frames = np.arange(len(self.points))

    @property
    def n_points(self) -> int:
        return int(self.points.shape[1])


def _check_points(points: np.ndarray, path: Path, frames: np.ndarray) -> None:
    bad = np.argwhere(~np.isfinite(points).all(axis=-1))
    if len(bad):
        row, point = bad[0]
        raise InputError(
            f"{path}: point {point} of frame {frames[row]} is not a number "
            f"({len(bad)} such points in all)"
        )


def _read_csv(path: Path) -> Track:
    rows: list[list[float]] = []
    with open(path, newline="") as fh:
        for line_no, row in enumerate(csv.reader(fh), start=1):
            if not row or all(not c.strip() for c in row):
                continue
            try:
                values = [float(c) if c.strip() else np.nan for c in row]
            except ValueError:
                if rows:
                    raise InputError(f"{path}: line {line_no} is not numbers") from None
                continue  # header
            rows.append(values)
    if not rows:
        raise InputError(f"{path}: no rows of points")
    widths = {len(r) for r in rows}
    first = len(rows[0])
    if (first - 1) % 2 or first < 7:
        raise InputError(f"{path}: a row must be frame,x0,y0,x1,y1,... (at least 3 points)")
    if len(widths) > 1:
        bad = next(i for i, r in enumerate(rows) if len(r) != first)
        raise InputError(
            f"{path}: row {bad + 1} has {(len(rows[bad]) - 1) / 2:g} points, "
            f"the first row {(first - 1) // 2}"
        )
    data = np.array(rows)
    frames = data[:, 0].astype(int)
    points = data[:, 1:].reshape(len(rows), -1, 2)
    _check_points(points, path, frames)
    return Track(points, np.ones(len(points), bool), source=str(path), frames=frames)


def _read_json(path: Path) -> Track:
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or "points" not in doc:
        raise InputError(f"{path}: expected an object with a 'points' list")
    rows = doc["points"]
    if not isinstance(rows, list) or not rows:
        raise InputError(f"{path}: 'points' must be a non-empty list of frames")
    counts = [len(r) if isinstance(r, list) else -1 for r in rows]
    if counts[0] < 3:
        raise InputError(f"{path}: a frame needs at least 3 points")
    if any(c != counts[0] for c in counts):
        bad = next(i for i, c in enumerate(counts) if c != counts[0])
        raise InputError(f"{path}: frame {bad} has {counts[bad]} points, frame 0 {counts[0]}")
    try:
        points = np.array(
            [[[np.nan if v is None else float(v) for v in p] for p in r] for r in rows]
        )
    except (TypeError, ValueError):
        raise InputError(f"{path}: every point must be [x, y] numbers") from None
    if points.ndim != 3 or points.shape[2] != 2:
        raise InputError(f"{path}: every point must be [x, y]")
    frames = np.asarray(doc.get("frames", range(len(points))), dtype=int)
    if len(frames) != len(points):
        raise InputError(f"{path}: 'frames' has {len(frames)} entries, 'points' {len(points)}")
    _check_points(points, path, frames)
    stable = doc.get("stable")
    return Track(
        points,
        np.ones(len(points), bool),
        float(doc.get("fps", 30.0)),
        source=str(path),
        frames=frames,
        stable=tuple(int(i) for i in stable) if stable is not None else None,
    )


def read_track(path: str | os.PathLike) -> Track:
    """Read control points from a track (``.npz``) or marker file (``.csv``/``.json``).

    Raises
    ------
    InputError
        On a missing or malformed file, NaN points in a marker file, or rows
        with different point counts.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return _read_csv(path)
    if suffix == ".json":
        return _read_json(path)
    if suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                points = z["points"].astype(np.float64)
                found = z["found"].astype(bool)
                frame_size = tuple(int(v) for v in z["frame_size"]) if "frame_size" in z else None
                return Track(points, found, float(z["fps"]), frame_size, str(z["source"]))
        except (KeyError, ValueError, OSError) as exc:
            raise InputError(f"{path}: not a facedetail track ({exc})") from None
    raise InputError(f"{path}: unknown point file type (use .npz, .csv or .json)")


def write_track(path: str | os.PathLike, track: Track) -> None:
    """Write a track as ``.npz`` (atomically)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(
            fh,
            points=track.points,
            found=track.found,
            fps=track.fps,
            frame_size=np.array(track.frame_size or (0, 0)),
            source=track.source,
        )


def write_video(
    path: str | os.PathLike,
    frames: Iterator[np.ndarray] | Sequence[np.ndarray],
    fps: float,
    crf: int = 16,
) -> int:
    """Encode RGB uint8 frames as H.264 (yuv420p) with PyAV, atomically.

    Parameters
    ----------
    path : str or PathLike
        Output file (``.mp4``, ``.mov`` or ``.mkv``).
    frames : iterable of ndarray, shape (H, W, 3), uint8
        Frames of one size; odd sizes are padded by one pixel (H.264 needs even).
    fps : float
    crf : int
        x264 quality (lower is better; 16 is visually lossless for faces).

    Returns
    -------
    int
        Number of frames written.
    """
    from fractions import Fraction

    import av

    count = 0
    with atomic_path(path) as tmp:
        with av.open(str(tmp), mode="w") as container:
            stream = None
            for frame in frames:
                frame = np.asarray(frame, dtype=np.uint8)
                if stream is None:
                    h, w = frame.shape[:2]
                    stream = container.add_stream(
                        "libx264", rate=Fraction(fps).limit_denominator(1001)
                    )
                    stream.width, stream.height = w + w % 2, h + h % 2
                    stream.pix_fmt = "yuv420p"
                    stream.options = {"crf": str(crf)}
                if frame.shape[0] % 2 or frame.shape[1] % 2:
                    frame = np.pad(
                        frame, ((0, frame.shape[0] % 2), (0, frame.shape[1] % 2), (0, 0)), "edge"
                    )
                video_frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), "rgb24")
                container.mux(stream.encode(video_frame))
                count += 1
            if stream is None:
                raise InputError(f"{path}: no frames to write")
            container.mux(stream.encode(None))
    return count
