"""Input and output at the edges: videos, image folders, point files, safe writes.

Point files
-----------
Wherever a track is accepted, three formats are read, and
:func:`write_points` writes all three (what it writes reads back):

``.npz``
    A track written by ``facedetail track``: ``points`` (N, P, 2) float,
    ``found`` (N,) bool, ``fps``, ``source`` and, when known,
    ``frame_size`` (height, width), ``frames`` (N,), ``stable`` and
    ``scheme`` (the point layout's name, :data:`facedetail.landmarks.SCHEME_NAMES`).
    Points must be finite in every found row.
``.csv``
    UTF-8 (a byte-order mark is allowed), one row per frame,
    ``frame,x0,y0,x1,y1,...`` with the same number of points on every row.
    Only the first row may be a header, and only if none of its cells is a
    number (``frame,x0,y0,...``); any other text cell is an error naming
    its line and column.  Frame numbers are distinct whole numbers >= 0.
``.json``
    ``{"points": [[[x, y], ...], ...], "frames": [...], "stable": [...],
    "fps": 30, "frame_size": [height, width], "scheme": "dlib68"}``; only
    ``points`` is required.  ``frames`` gives the video frame index of every row (distinct
    whole numbers >= 0, default 0, 1, 2, ...), ``stable`` the indices of the
    points that do not move with expression, used for pose removal (default:
    all points), ``fps`` is in (0, 1000].  A row of ``points`` may be
    ``null``: no face in that frame; a ``null`` coordinate is refused like
    any other non-number.

Coordinates are pixels, x to the right, y down, origin at the top-left
corner of the top-left pixel's centre, and must lie within ±1e6 pixels.
Any number of points (at least 3) per frame is accepted.  A file that names
its ``scheme`` is read as that layout (a name that contradicts the point count
is refused); one that does not, as before names were stored, reads 68 points
as dlib's layout and any other count as markers (a CSV file cannot name its
scheme, so ``dlib68_iris``'s 70 points are written as ``.npz`` or ``.json``).

Outputs
-------
Every output is written to a temporary file (``.NAME.XXXXXXXX.part.EXT``)
or folder beside its target and renamed onto it only when complete, so a
failure or a signal never leaves a partial output:

- :func:`check_output` refuses, before any work, an output that is one of
  the inputs (same file by inode, also through links), has the wrong
  suffix, is a folder, lies under a file, in a folder that cannot be
  written, or has a name too long for the file system.
- An existing output file is replaced; the new file gets the permissions
  the umask gives a new file (``0o666 & ~umask``), not the old file's.  A
  symbolic link at the output is kept and the file it points to is
  replaced.
- A multi-file output (:func:`atomic_dir`) appears complete or not at all.
  An existing folder is replaced only if it is empty or was written by
  facedetail (it holds the marker file ``.facedetail-output``); any other
  existing folder is refused.
- :func:`terminate_on_signals` turns SIGTERM and SIGHUP (and SIGINT) into
  :class:`Terminated`, so every temporary file is removed on the way out.
"""

from __future__ import annotations

import collections
import contextlib
import csv
import errno
import functools
import io as _stdio
import json
import math
import os
import queue
import secrets
import shutil
import signal
import threading
import typing
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Generic, Literal, TypeVar

import numpy as np

from . import _threads
from .errors import InputError

__all__ = [
    "AHEAD",
    "IMAGE_SUFFIXES",
    "MAX_COORDINATE",
    "OUTPUT_MARKER",
    "PRESETS",
    "TRACK_SUFFIXES",
    "VIDEO_OUTPUT_SUFFIXES",
    "AudioSource",
    "FrameSource",
    "ReadAhead",
    "Terminated",
    "Track",
    "atomic_dir",
    "atomic_path",
    "audio_source",
    "check_output",
    "check_points_suffix",
    "display_turns",
    "frame_threads",
    "map_ordered",
    "match_frame_size",
    "open_source",
    "read_ahead",
    "read_track",
    "terminate_on_signals",
    "write_image",
    "write_points",
    "write_track",
    "write_video",
]

#: x264's speed presets, fastest first (:func:`write_video`).
Preset = Literal[
    "ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow"
]
PRESETS: tuple[str, ...] = typing.get_args(Preset)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
#: Suffixes :func:`read_track` and :func:`write_points` know.
TRACK_SUFFIXES = (".npz", ".csv", ".json")
#: Containers :func:`write_video` writes H.264 into.
VIDEO_OUTPUT_SUFFIXES = (".mp4", ".mov", ".mkv")
#: Coordinates beyond ±this many pixels are refused: no frame is that large,
#: and such a point makes every box and canvas computed from it absurd.
MAX_COORDINATE = 1e6
#: Highest frame rate accepted from a point file.
MAX_FPS = 1000.0
#: Highest frame number accepted from a point file (beyond any real clip).
MAX_FRAME = 10**9
#: The file :func:`atomic_dir` leaves in every folder it writes, so that a
#: later run may replace that folder (and no folder of the user's).
OUTPUT_MARKER = ".facedetail-output"


# --------------------------------------------------------------------------- signals


class Terminated(KeyboardInterrupt):
    """The process received SIGTERM, SIGHUP or SIGINT inside :func:`terminate_on_signals`.

    A subclass of :class:`KeyboardInterrupt`, so that code which already
    handles an interrupt (``except KeyboardInterrupt``, every ``finally``)
    handles a termination the same way.

    Attributes
    ----------
    signum : int
    exit_code : int
        ``128 + signum``, the status a shell expects from a killed process.
    """

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(f"terminated by {signal.Signals(self.signum).name}")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


#: Signals besides SIGTERM and SIGINT whose default action ends the process: each is turned
#: into :class:`Terminated` too, so that no signal that ends facedetail leaves a temporary.
_ENDING_SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGHUP", "SIGQUIT", "SIGUSR1", "SIGUSR2")
    if hasattr(signal, name)
)  # fmt: skip


class _SignalState:
    installed = 0
    raised = False
    deferring = 0
    pending: int | None = None


_STATE = _SignalState()


def _on_signal(signum: int, _frame) -> None:
    if _STATE.deferring:
        _STATE.pending = signum
        return
    if _STATE.raised:
        return  # a second signal while cleaning up: let the finally blocks finish
    _STATE.raised = True
    raise Terminated(signum)


@contextlib.contextmanager
def terminate_on_signals() -> Iterator[None]:
    """Turn SIGTERM, SIGHUP, SIGQUIT, SIGUSR1/2 and SIGINT into :class:`Terminated` inside.

    Python dies on SIGTERM and SIGHUP without running ``finally`` blocks,
    which left a temporary file behind per kill; as an exception, the
    cleanup of :func:`atomic_path` and :func:`atomic_dir` runs.  After the
    first signal, further ones are ignored until the context ends so the
    cleanup is not cut short.  A signal that is ignored when entering
    (``nohup``) stays ignored; SIGINT is taken over only from Python's
    default handler.  Outside the main thread this does nothing (Python
    delivers signals to the main thread only).

    Example
    -------
    >>> with terminate_on_signals():
    ...     pass
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous: dict[int, object] = {}
    for sig in (signal.SIGTERM, signal.SIGINT, *_ENDING_SIGNALS):
        if sig is None:
            continue
        current = signal.getsignal(sig)
        if current is signal.SIG_IGN:
            continue
        if sig == signal.SIGINT and current is not signal.default_int_handler:
            continue
        previous[sig] = current
        signal.signal(sig, _on_signal)
    _STATE.installed += 1
    try:
        yield
    finally:
        _STATE.installed -= 1
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if not _STATE.installed:
            _STATE.raised = False
            _STATE.pending = None


@contextlib.contextmanager
def _deferred_signals() -> Iterator[None]:
    """Hold a signal back while a few renames must all happen (raised after them)."""
    _STATE.deferring += 1
    try:
        yield
    finally:
        _STATE.deferring -= 1
    if not _STATE.deferring and _STATE.pending is not None and not _STATE.raised:
        signum, _STATE.pending = _STATE.pending, None
        _STATE.raised = True
        raise Terminated(signum)


# --------------------------------------------------------------------------- outputs

_WRITE_ERRNOS = {
    errno.ENOSPC: "no space left on device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.EFBIG: "file too large",
    errno.ENAMETOOLONG: "file name too long",
    errno.EIO: "input/output error",
    errno.ENOTDIR: "a parent is not a folder",
    errno.EISDIR: "is a folder",
    errno.EEXIST: "a parent exists and is not a folder",
    errno.ELOOP: "too many levels of symbolic links",
}


def _write_error(exc: OSError, target: Path, tmp: Path | None = None) -> InputError | None:
    """The one-line error for an OSError met while writing ``target``, else None.

    Only errors about writing are converted: an OSError about another file
    (an input read inside the ``with`` block) is left as it is.
    """
    reason = _WRITE_ERRNOS.get(exc.errno)
    if reason is None:
        return None
    name = getattr(exc, "filename", None)
    if name is not None and not isinstance(name, int):
        n = os.path.abspath(os.fsdecode(name))
        ours = [os.path.abspath(p) for p in (target, _final_location(target), tmp) if p]
        beside = os.path.dirname(n) == os.path.dirname(ours[1]) and ".part" in n  # a temp
        if not beside and not any(
            n == p or p.startswith(n + os.sep) or n.startswith(p + os.sep) for p in ours
        ):
            return None
    return InputError(f"{reason} writing {target}")


def _final_location(target: Path) -> Path:
    """Where the bytes go: through a symbolic link to the file it names."""
    return Path(os.path.realpath(target)) if os.path.islink(target) else target


def _temp_name(folder: Path, final: Path, suffix: str) -> Path:
    # The stem is cut so that the temporary name is never longer than a
    # name the target itself could have.
    return folder / f".{final.stem[:100]}.{secrets.token_hex(4)}.part{suffix}"


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success.

    An exception, an interrupt, or (inside :func:`terminate_on_signals`)
    SIGTERM/SIGHUP removes the temporary file, so a partial file never
    appears under the target name and none is left beside it.  An existing
    ``target`` is replaced; the new file has the permissions the umask gives
    (the temporary file is created ``0o666 & ~umask`` by the kernel).  A
    symbolic link at ``target`` is kept and the file it points to replaced.
    An OSError about the write (full disk, read-only file system, no
    permission, name too long) becomes a one-line :class:`InputError`
    naming ``target``.

    Example
    -------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> with atomic_path(folder / "a.txt") as tmp:
    ...     _ = tmp.write_text("whole")
    >>> (folder / "a.txt").read_text()
    'whole'
    """
    target = Path(target)
    final = _final_location(target)
    if os.path.isdir(final):
        raise InputError(f"{target}: is a folder; give a file name")
    tmp: Path | None = None
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(100):
            tmp = _temp_name(final.parent, final, final.suffix)  # named before it exists,
            try:  # so that a signal right after the creation still finds it
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
            except FileExistsError:
                tmp = None
                continue
            except OSError:
                tmp = None
                raise
            os.close(fd)
            break
        if tmp is None:
            raise InputError(f"{target}: no free temporary name beside it")
        yield tmp
        os.replace(tmp, final)
        tmp = None
    except OSError as exc:
        err = _write_error(exc, target, tmp)
        if err is None:
            raise
        raise err from None
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                tmp.unlink()


def _replaceable_folder_error(folder: Path, shown: Path) -> InputError | None:
    """Why ``folder`` may not be replaced by a folder output, or None."""
    if not folder.exists():
        return None
    if not folder.is_dir():
        return InputError(f"{shown}: exists and is not a folder")
    names = sorted(os.listdir(folder))
    if not names or OUTPUT_MARKER in names:
        return None
    return InputError(
        f"{shown}: the folder exists and holds {len(names)} "
        f"{'entry' if len(names) == 1 else 'entries'} facedetail did not "
        f"write (e.g. {names[0]}); remove it or choose another folder"
    )


@contextlib.contextmanager
def atomic_dir(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary folder beside ``target``; it becomes ``target`` when complete.

    For outputs of several files (a report, inspection pictures, frames):
    they appear all together or not at all.  On success an existing
    ``target`` folder is set aside, the new one renamed in and the old one
    removed (signals are held back during these steps); on any exception or
    signal the temporary folder is removed and ``target`` is untouched.
    Only an empty folder or one written by facedetail (holding
    :data:`OUTPUT_MARKER`, which this writes) is replaced: any other
    existing folder is refused with :class:`InputError` before any work.  A
    symbolic link at ``target`` is kept and the folder it points to replaced.

    Example
    -------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> with atomic_dir(folder / "frames") as tmp:
    ...     _ = (tmp / "0.txt").write_text("0")
    >>> sorted(p.name for p in (folder / "frames").iterdir())
    ['.facedetail-output', '0.txt']
    """
    target = Path(target)
    final = _final_location(target)
    err = _replaceable_folder_error(final, target)
    if err is not None:
        raise err
    tmp: Path | None = None
    aside: Path | None = None
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(100):
            tmp = _temp_name(final.parent, final, "")
            try:
                os.mkdir(tmp, 0o777)
            except FileExistsError:
                tmp = None
                continue
            except OSError:
                tmp = None
                raise
            break
        if tmp is None:
            raise InputError(f"{target}: no free temporary name beside it")
        (tmp / OUTPUT_MARKER).write_text("written by facedetail: may be replaced by it\n")
        try:
            yield tmp
        except InputError as exc:  # a file inside failed: name the output, not the temporary
            raise InputError(str(exc).replace(str(tmp), str(target))) from None
        with _deferred_signals():
            err = _replaceable_folder_error(final, target)
            if err is not None:
                raise err
            if final.exists():
                aside = _temp_name(final.parent, final, ".old")
                os.rename(final, aside)
            os.rename(tmp, final)
            tmp = None
            if aside is not None:
                shutil.rmtree(aside, ignore_errors=True)
                aside = None
    except OSError as exc:
        err = _write_error(exc, target, tmp)
        if err is None:
            raise
        raise err from None
    finally:
        if aside is not None and not final.exists():
            with contextlib.suppress(OSError):
                os.rename(aside, final)  # put the old folder back
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def save_npz(fh, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` to the open binary file ``fh`` as a compressed ``.npz`` (no pickle).

    What :func:`numpy.savez_compressed` writes, but a termination
    (:class:`Terminated`) that lands while :mod:`zipfile` opens or closes a
    member is held back until that bookkeeping is done: cut short there, the
    archive refuses to close ("an open writing handle") and that error
    replaced the termination (seen as "internal error" when ``build`` was
    killed during its save).  The data itself is written undeferred, so a
    kill during a long save still acts at once.

    Example
    -------
    >>> buffer = _stdio.BytesIO()
    >>> save_npz(buffer, {"a": np.arange(3)})
    >>> np.load(_stdio.BytesIO(buffer.getvalue()))["a"].tolist()
    [0, 1, 2]
    """
    import zipfile

    archive = zipfile.ZipFile(fh, mode="w", compression=zipfile.ZIP_DEFLATED, allowZip64=True)
    member = None
    try:
        for name, value in arrays.items():
            with _deferred_signals():
                member = archive.open(f"{name}.npy", "w", force_zip64=True)
            np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
            with _deferred_signals():
                member.close()
    finally:
        # One cleanup for every way out, the open member first: a termination that lands
        # as a finally block starts skips that block, and an inner one that closed the
        # member was skipped so (CI: "internal error: Can't close the ZIP file while there
        # is an open writing handle" instead of the exit status of the signal).
        with _deferred_signals():
            if member is not None and not member.closed:
                member.close()
            archive.close()


def not_a_file(path: Path) -> str:
    """Why an input that must be a regular file is not one: missing, a folder, a device..."""
    try:
        if path.is_dir():
            return "is a folder, not a file"
        if os.path.lexists(path) and not path.exists():
            return "is a broken symbolic link"
        if path.exists():
            return "is not a regular file"
    except OSError as exc:  # a symbolic link loop, say
        return os.strerror(exc.errno or 0).lower()
    return "no such file"


def _nearest_existing(path: Path) -> Path:
    path = Path(os.path.abspath(path))
    while not os.path.lexists(path):
        path = path.parent
    return path


def check_output(
    output: str | os.PathLike,
    inputs: Iterable[str | os.PathLike | None] = (),
    suffixes: Sequence[str] | None = None,
    what: str = "output",
    kind: Literal["file", "dir"] = "file",
) -> Path:
    """Refuse, before any work, an output that would destroy an input or cannot be written.

    Parameters
    ----------
    output : str or PathLike
        The file (or, with ``kind="dir"``, folder) to be written.
    inputs : iterable of path or None
        Every file or folder the command reads (None entries are skipped).
        An output that is one of them (the same file by device and inode,
        so also through symbolic and hard links) is refused.  A folder
        output must not hold any of them, existing or not: pass the
        command's other outputs here too (a video written inside
        ``--frames-dir`` would be lost when the folder is replaced).
    suffixes : sequence of str, optional
        Allowed suffixes (lower case, with the dot), e.g. ``(".fdm",)``.
    what : str
        What the output is, for the messages ("model", "track", ...).
    kind : {"file", "dir"}
        A file output may not be an existing folder; a folder output may
        replace only a folder :func:`atomic_dir` may replace.

    Returns
    -------
    Path
        ``output`` as a Path.

    Raises
    ------
    InputError
        One line naming the path: the output is an input, has the wrong
        suffix, is a folder (or for ``kind="dir"`` a file or a foreign
        folder), lies under a file, its folder cannot be written, or its
        name is too long.

    Example
    -------
    >>> import tempfile
    >>> clip = Path(tempfile.mkdtemp()) / "c.mp4"
    >>> _ = clip.write_bytes(b"")
    >>> check_output(clip, [clip], (".fdm",), "model")
    Traceback (most recent call last):
    ...
    facedetail.errors.InputError: ...c.mp4: the model must end in .fdm
    """
    out = Path(output)
    if not str(output):
        raise InputError(f"the {what} name is empty")
    if suffixes is not None and out.suffix.lower() not in tuple(s.lower() for s in suffixes):
        raise InputError(f"{out}: the {what} must end in {' or '.join(suffixes)}")
    ancestor = _nearest_existing(out)
    try:
        name_max = os.pathconf(ancestor if ancestor.is_dir() else ancestor.parent, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    for part in Path(os.path.abspath(out)).parts:
        size = len(os.fsencode(part))
        if size > name_max:
            raise InputError(
                f"{out}: the name {part[:24]}... is too long ({size} bytes; "
                f"this file system allows {name_max})"
            )
    if len(os.fsencode(os.path.abspath(out))) >= 4096:
        raise InputError(f"{out}: the path is too long")
    final = _final_location(out)
    ancestor = _nearest_existing(final.parent)  # where the temporary output will be made
    for inp in inputs:
        if inp is None or not str(inp):
            continue
        inp = Path(inp)
        if kind == "dir":  # also for inputs (or other outputs) that do not exist yet
            real_out, real_in = os.path.realpath(final), os.path.realpath(inp)
            if real_in == real_out or real_in.startswith(real_out.rstrip(os.sep) + os.sep):
                raise InputError(
                    f"{out}: holds {inp}; replacing the folder would destroy it: "
                    f"choose another {what} folder"
                )
        if not inp.exists():
            continue
        if final.exists() and os.path.samefile(final, inp):
            raise InputError(
                f"{out}: is the input {inp} (the same file); writing it would destroy the "
                f"input: choose another {what} name"
            )
    if kind == "file":
        if final.is_dir():
            raise InputError(f"{out}: is a folder; the {what} must be a file name")
    else:
        err = _replaceable_folder_error(final, out)
        if err is not None:
            raise err
    if not ancestor.is_dir():
        raise InputError(f"{out}: cannot be created: {ancestor} is a file, not a folder")
    probe = ancestor / f".facedetail-probe.{secrets.token_hex(4)}"
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
    except OSError as exc:
        reason = _WRITE_ERRNOS.get(exc.errno, os.strerror(exc.errno or 0).lower())
        raise InputError(f"{out}: cannot write in the folder {ancestor} ({reason})") from None
    with contextlib.suppress(OSError):
        probe.unlink()
    return out


# --------------------------------------------------------------------------- frames

T = TypeVar("T")
U = TypeVar("U")

#: Items :func:`read_ahead` keeps ready for its consumer by default: enough to smooth out one
#: slow item, few enough that frames do not pile up in memory (a 480² frame is 0.7 MB).
AHEAD = 2
_POLL = 0.05  # s between the producer's looks at the stop flag while its queue is full


def _produce(items: Iterable, out: queue.Queue, stop: threading.Event) -> None:
    """The producer thread of :class:`ReadAhead` (a function, so that the reader can be freed)."""

    def put(entry) -> bool:
        while not stop.is_set():
            try:
                out.put(entry, timeout=_POLL)
                return True
            except queue.Full:
                continue
        return False

    it = None
    try:
        it = iter(items)
        while not stop.is_set():
            try:
                item = next(it)
            except StopIteration:
                put(("done", None))
                return
            if not put(("item", item)):
                return
    except BaseException as exc:  # handed to the consumer, raised there
        put(("error", exc))
    finally:
        close = getattr(it, "close", None)
        if close is not None:  # a generator left midway runs its cleanup here, in its thread
            with contextlib.suppress(Exception):
                close()


class ReadAhead(Generic[T]):
    """Iterate ``items`` in a worker thread, up to ``depth`` items ahead of the consumer.

    Decoding, tracking, synthesis and encoding release the GIL for most of
    their time (OpenCV, numpy, numba, FFmpeg), so a producer in a thread runs
    alongside its consumer.  Items come in their order and unchanged.  The
    producer starts at the first ``next()`` (inside the consumer's ``with``
    block, so a signal while entering it leaves no producer running).  An
    exception of the producer is raised by the consumer's next ``next()``;
    :meth:`close` (or leaving the ``with`` block, also by an exception, an
    interrupt or :class:`Terminated`) stops the producer after its current
    item, closes a generator it was iterating (running its ``finally``
    blocks) and waits for it, so nothing is produced after the consumer has
    cleaned up.  The producer is never interrupted by a signal: Python runs
    signal handlers in the main thread, the consumer's.

    Parameters
    ----------
    items : iterable
        Iterated in the worker thread only.
    depth : int
        Items kept ready (at least 1).

    Example
    -------
    >>> with ReadAhead(x * x for x in range(4)) as squares:
    ...     list(squares)
    [0, 1, 4, 9]
    """

    def __init__(self, items: Iterable[T], depth: int = AHEAD) -> None:
        if isinstance(depth, bool) or not isinstance(depth, int) or depth < 1:
            raise ValueError(f"depth must be a positive integer, got {depth!r}")
        self._items: Iterable[T] | None = items
        self._queue: queue.Queue = queue.Queue(depth)
        self._stop = threading.Event()
        self._finished = False
        self._thread = threading.Thread(
            target=_produce, args=(items, self._queue, self._stop), name="read-ahead", daemon=True
        )

    def __iter__(self) -> ReadAhead[T]:
        return self

    def __next__(self) -> T:
        if self._finished:
            raise StopIteration
        if self._items is not None:  # the first next(): start the producer
            self._items = None
            self._thread.start()
        kind, value = self._queue.get()
        if kind == "item":
            return value
        self._finished = True
        self._thread.join()
        if kind == "error":
            raise value
        raise StopIteration

    def close(self) -> None:
        """Stop the producer after its current item and wait for it (idempotent)."""
        self._finished = True
        self._stop.set()
        if self._items is not None:  # never started: the items are closed here
            items, self._items = self._items, None
            close = getattr(items, "close", None)
            if close is not None:
                close()
        try:
            while self._thread.is_alive():
                self._thread.join(_POLL)
        except BaseException:  # a signal while waiting: still wait (one item), then raise it
            while self._thread.is_alive():
                self._thread.join(_POLL)
            raise
        with contextlib.suppress(queue.Empty):  # drop the frames it had ready
            while True:
                self._queue.get_nowait()

    def __enter__(self) -> ReadAhead[T]:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # abandoned unclosed: let the producer end
        stop = getattr(self, "_stop", None)
        if stop is not None:
            stop.set()


class _InThread(Generic[T]):
    """:func:`read_ahead` with depth 0: the items iterated by the consumer itself."""

    def __init__(self, items: Iterable[T]) -> None:
        self._it = iter(items)

    def __iter__(self) -> Iterator[T]:
        return self._it

    def close(self) -> None:
        close = getattr(self._it, "close", None)
        if close is not None:
            close()

    def __enter__(self) -> _InThread[T]:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_ahead(items: Iterable[T], depth: int = AHEAD) -> ReadAhead[T] | _InThread[T]:
    """``items`` produced in a worker thread ``depth`` ahead (:class:`ReadAhead`); 0: in this one.

    Use it as a context manager, so that the producer is stopped however the
    consumer ends.

    Example
    -------
    >>> with read_ahead(iter("abc"), 0) as letters:
    ...     "".join(letters)
    'abc'
    """
    if depth == 0:
        return _InThread(items)
    return ReadAhead(items, depth)


def frame_threads(wanted: int | None = None) -> int:
    """Threads that may synthesize frames side by side in this process.

    ``wanted`` (default: 2, or 1 on a 1-core machine) if numba's threading
    layer allows it, else 1.

    Two frames rendered at once keep both of a 2-core machine's cores busy
    where one frame's serial parts (Fourier transforms, small compiled loops)
    leave one idle: measured 27 → 18 ms a frame on man-mouth, identical
    frames.  The synthesis kernels launch numba parallel loops, which two
    threads may only do at once under a thread-safe numba layer (OpenMP or
    TBB, not numba's own ``workqueue``, which aborts the process), so the
    answer is 1 unless such a layer is running.  numba picks its layer at the
    first parallel loop of the process; if none has run yet, a tiny one is run
    here so that the layer is known.

    Example
    -------
    >>> frame_threads(2) in (1, 2)
    True
    """
    import numba

    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel loop has run yet in this process: run one
        from .synthesis._kernels import _first_parallel_loop

        _first_parallel_loop(np.zeros(2))
        layer = numba.threading_layer()
    if layer not in ("omp", "tbb"):
        return 1
    return wanted or _threads.pair()


def share_cores(threads: int) -> None:
    """Give this thread's numba parallel loops its share of the cores (numba counts per thread).

    The initializer of ``threads`` frame threads (:func:`map_ordered`, with
    :func:`functools.partial`): each frame's loops run on ``NUMBA_NUM_THREADS //
    threads`` threads (at least one), so that frames side by side do not make
    more threads than cores take turns.  On two cores with two frame threads
    that is one each: rendering 300 frames of a drive on man-mouth went from 78
    to 86 fps, the same frames.

    Example
    -------
    >>> import functools
    >>> frames = map_ordered(abs, [-1, -2], 2, initializer=functools.partial(share_cores, 2))
    >>> list(frames)
    [1, 2]
    """
    import numba

    numba.set_num_threads(max(1, numba.config.NUMBA_NUM_THREADS // max(1, threads)))


def map_frames(
    function: Callable[[T], U], items: Iterable[T], wanted: int | None = None
) -> Iterator[U]:
    """:func:`map_ordered` over :func:`frame_threads` ``(wanted)`` threads that
    :func:`share_cores`: how an animation's frames are made, whoever makes them.

    Example
    -------
    >>> list(map_frames(abs, [-1, -2]))
    [1, 2]
    """
    n = frame_threads(wanted)
    return map_ordered(function, items, n, initializer=functools.partial(share_cores, n))


def map_ordered(
    function: Callable[[T], U],
    items: Iterable[T],
    threads: int,
    ahead: int | None = None,
    initializer: Callable[[], None] | None = None,
) -> Iterator[U]:
    """``map(function, items)`` computed by ``threads`` threads, results in their order.

    At most ``ahead`` (default ``2 * threads``) items are in work or waiting to
    be taken, so memory stays bounded however far the consumer lags.  An
    exception of ``function`` is raised where its result would have been
    yielded.  Closing the generator (the consumer stops, fails or is
    interrupted) cancels what has not started and waits for what has, so no
    thread is left running.  ``threads`` 1 is plain ``map`` in this thread
    (and ``initializer``, run once in every worker thread, is not run).

    Example
    -------
    >>> list(map_ordered(lambda x: x * x, range(5), threads=2))
    [0, 1, 4, 9, 16]
    """
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads must be a positive integer, got {threads!r}")
    if threads == 1:
        yield from map(function, items)
        return
    from concurrent.futures import ThreadPoolExecutor

    depth = 2 * threads if ahead is None else ahead
    pool = ThreadPoolExecutor(threads, thread_name_prefix="frame", initializer=initializer)
    pending: collections.deque = collections.deque()
    try:
        for item in items:
            pending.append(pool.submit(function, item))
            if len(pending) >= depth:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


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
        ``(height, width)`` of every frame, upright (as a player shows it).
    turns : int
        Quarter turns counter-clockwise that bring a video's stored frames upright
        (its display matrix, :func:`display_turns`); :meth:`iter_frames` gives
        them turned.
    """

    path: Path
    kind: str
    names: list[str]
    fps: float
    size: tuple[int, int]
    files: list[Path] = field(default_factory=list)
    turns: int = 0

    def __len__(self) -> int:
        return len(self.names)

    def iter_frames(self) -> Iterator[np.ndarray]:
        """Every frame in order, RGB uint8 (H, W, 3), C-contiguous, upright.

        A frame whose size differs from :attr:`size` (the file changed since
        it was opened) is an :class:`InputError` naming it.
        """
        if self.kind == "images":
            for f in self.files:
                img = _read_image(f)
                if img.shape[:2] != tuple(self.size):
                    raise InputError(
                        f"{f}: is {img.shape[1]}x{img.shape[0]}, the other images "
                        f"{self.size[1]}x{self.size[0]}"
                    )
                yield img
            return
        import av

        count = 0
        try:
            container = av.open(str(self.path))
        except (av.FFmpegError, OSError) as exc:
            raise InputError(f"{self.path}: cannot be opened again ({exc})") from None
        with container:
            frames = container.decode(video=0)
            while count < len(self.names):
                try:
                    frame = next(frames)
                except StopIteration:
                    return
                except av.FFmpegError as exc:
                    raise InputError(
                        f"{self.path}: frame {count} cannot be decoded ({exc.__class__.__name__})"
                    ) from None
                turns = display_turns(frame, self.path)
                if _upright((frame.height, frame.width), turns) != tuple(self.size):
                    raise InputError(
                        f"{self.path}: frame {count} is {frame.width}x{frame.height}, the "
                        f"earlier frames {self.size[1]}x{self.size[0]}"
                    )
                image = frame.to_ndarray(format="rgb24")
                yield np.ascontiguousarray(np.rot90(image, turns) if turns else image)
                count += 1

    def read(self, indices: Sequence[int]) -> list[np.ndarray]:
        """The frames at ``indices`` (in the order given)."""
        wanted = {int(i) for i in indices}
        bad = [i for i in wanted if not 0 <= i < len(self)]
        if bad:
            raise InputError(f"{self.path}: no frame {min(bad)}: it has {len(self)} frames")
        got: dict[int, np.ndarray] = {}
        if self.kind == "images":
            got = {i: _read_image(self.files[i]) for i in wanted}
        else:
            for i, frame in enumerate(self.iter_frames()):
                if i in wanted:
                    got[i] = frame
                if len(got) == len(wanted):
                    break
        missing = sorted(wanted - set(got))
        if missing:
            raise InputError(f"{self.path}: frame {missing[0]} could not be read")
        return [got[int(i)] for i in indices]


def _open_image(path: Path):
    """``PIL.Image.open`` with every failure as one line naming the file."""
    from PIL import Image, UnidentifiedImageError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            return Image.open(path)
    except UnidentifiedImageError:
        raise InputError(f"{path}: not a readable image (not an image file)") from None
    except (Image.DecompressionBombWarning, Image.DecompressionBombError):
        raise InputError(
            f"{path}: not a readable image (more than {Image.MAX_IMAGE_PIXELS} pixels)"
        ) from None
    except OSError as exc:
        raise InputError(f"{path}: not a readable image ({exc})") from None


def _exif_orientation(img) -> int:
    """An image's EXIF orientation tag (1-8; 1, as stored, when it has none or a damaged one)."""
    try:
        orientation = int(img.getexif().get(0x0112, 1))
    except Exception:  # a damaged EXIF block: read as stored, as viewers do
        return 1
    return orientation if 1 <= orientation <= 8 else 1


def _exif_turns(img) -> int:
    """1 where an image's EXIF orientation swaps its sides (tags 5-8), else 0."""
    return 1 if _exif_orientation(img) in (5, 6, 7, 8) else 0


def _read_image(path: Path) -> np.ndarray:
    """An image as RGB uint8 (H, W, 3), whatever its mode, upright.

    Read through Pillow and converted by it: CMYK (JPEGs from print
    workflows) and palette images become true RGB (taking the first three
    channels of CMYK gave a colour negative); 16-bit images are scaled to 8
    bits; floating-point images are taken as 0..1; alpha is dropped.  An EXIF
    orientation (a phone's photo held portrait) is applied, as viewers and
    OpenCV's ``imread`` do: otherwise dlib finds no face in it.
    """
    from PIL import ImageOps

    img = _open_image(path)
    try:
        with img:
            img.load()
            if _exif_orientation(img) != 1:
                img = ImageOps.exif_transpose(img)
            mode = img.mode
            if mode in ("I;16", "I;16B", "I;16L", "I;16N", "I"):
                raw = np.asarray(img, dtype=np.float64) * (255.0 / 65535.0)
                gray = np.clip(np.rint(raw), 0, 255).astype(np.uint8)
                out = np.stack([gray] * 3, axis=-1)
            elif mode == "F":
                raw = np.nan_to_num(np.asarray(img, dtype=np.float64)) * 255.0
                gray = np.clip(np.rint(raw), 0, 255).astype(np.uint8)
                out = np.stack([gray] * 3, axis=-1)
            else:
                out = np.asarray(img.convert("RGB"))
    except InputError:
        raise
    except (OSError, ValueError, SyntaxError) as exc:
        raise InputError(f"{path}: not a readable image ({exc})") from None
    if out.ndim != 3 or out.shape[2] != 3 or out.dtype != np.uint8:
        raise InputError(f"{path}: unsupported image layout {out.shape} {out.dtype}")
    return np.ascontiguousarray(out)


def display_turns(frame, path: str | os.PathLike) -> int:
    """Quarter turns counter-clockwise (0-3) that show a decoded video frame upright.

    A phone films portrait video as landscape frames and a display matrix
    saying how to turn them (PyAV's ``VideoFrame.rotation``, degrees
    counter-clockwise); players apply it, decoders do not.  Without it dlib
    finds no face in a sideways clip.  ``np.rot90(image, turns)`` is the
    upright frame: OpenCV's own reading of the matrix gives the same pixels
    (a test holds it).

    Raises
    ------
    InputError
        For a rotation that is not a quarter turn.

    Example
    -------
    >>> class Frame:
    ...     rotation = -90  # a phone held upright: turn the stored frame clockwise
    >>> display_turns(Frame(), "clip.mp4")
    3
    """
    degrees = float(getattr(frame, "rotation", 0) or 0)
    turns = round(degrees / 90.0)
    if abs(degrees - 90.0 * turns) > 1.0:
        raise InputError(
            f"{path}: its display matrix turns the picture by {degrees:g} degrees; facedetail "
            "reads quarter turns only (re-encode it upright)"
        )
    return turns % 4


def _upright(shape: tuple[int, int], turns: int) -> tuple[int, int]:
    """``(height, width)`` of a stored frame once turned by ``turns`` quarter turns."""
    return (shape[1], shape[0]) if turns % 2 else shape


def _open_video(path: Path) -> FrameSource:
    """Scan the video once: frame count, one upright size for all frames (refused otherwise),
    fps, and the display matrix's quarter turns (:func:`display_turns`)."""
    import av

    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise InputError(f"{path}: has no video stream")
            stream = container.streams.video[0]
            fps = float(stream.average_rate or stream.guessed_rate or 30.0)
            count = 0
            size = None
            turns = 0
            for frame in container.decode(video=0):
                frame_turns = display_turns(frame, path)
                shape = _upright((frame.height, frame.width), frame_turns)
                if size is None:
                    size, turns = shape, frame_turns
                elif shape != size:
                    raise InputError(
                        f"{path}: frame {count} is {shape[1]}x{shape[0]}, the earlier frames "
                        f"{size[1]}x{size[0]}: the resolution changes midway (facedetail "
                        "needs one size)"
                    )
                count += 1
    except InputError:
        raise
    except Exception as exc:
        raise InputError(f"{path}: not a readable video ({exc.__class__.__name__})") from None
    if count == 0 or size is None:
        raise InputError(f"{path}: the video has no frames")
    if not (math.isfinite(fps) and 0 < fps <= MAX_FPS):
        fps = 30.0
    names = [f"frame {i}" for i in range(count)]
    return FrameSource(path, "video", names, fps, size, turns=turns)


def _open_folder(path: Path) -> FrameSource:
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise InputError(f"{path}: no images in the folder ({', '.join(IMAGE_SUFFIXES)})")
    size = None
    for f in files:
        with _open_image(f) as img:
            shape = _upright((img.height, img.width), _exif_turns(img))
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
        If the path does not exist or is neither a readable video of one
        resolution nor a folder of readable images of one size (a bad image
        is named by its file).

    Example
    -------
    >>> open_source("/no/such/clip.mp4")
    Traceback (most recent call last):
    ...
    facedetail.errors.InputError: /no/such/clip.mp4: no such file or folder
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


# --------------------------------------------------------------------------- tracks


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
    scheme : str or None
        The point layout's name (:data:`facedetail.landmarks.SCHEME_NAMES`) when the
        tracker or the file names it; None: chosen by the point count
        (:func:`facedetail.landmarks.scheme_for`).
    """

    points: np.ndarray
    found: np.ndarray
    fps: float = 30.0
    frame_size: tuple[int, int] | None = None
    source: str = ""
    stable: tuple[int, ...] | None = None
    frames: np.ndarray | None = None
    scheme: str | None = None

    def __post_init__(self) -> None:
        if self.frames is None:
            self.frames = np.arange(len(self.points))

    @property
    def n_points(self) -> int:
        return int(self.points.shape[1])


def _check_points(
    points: np.ndarray, path: Path, frames: np.ndarray, found: np.ndarray | None = None
) -> None:
    """NaN or absurd coordinates in a found row: an error naming frame and point."""
    rows = np.ones(len(points), bool) if found is None else np.asarray(found, bool)
    with np.errstate(invalid="ignore"):
        bad = np.argwhere(~np.isfinite(points).all(axis=-1) & rows[:, None])
    if len(bad):
        row, point = bad[0]
        raise InputError(
            f"{path}: point {point} of frame {frames[row]} is not a number "
            f"({len(bad)} such points in all)"
        )
    with np.errstate(invalid="ignore"):
        far = np.argwhere((np.abs(points) > MAX_COORDINATE).any(axis=-1) & rows[:, None])
    if len(far):
        row, point = far[0]
        x, y = points[row, point]
        raise InputError(
            f"{path}: point {point} of frame {frames[row]} is at ({x:g}, {y:g}), beyond "
            f"±{MAX_COORDINATE:g} pixels"
        )


def _check_frames(frames: np.ndarray, path: Path, where: list[str]) -> None:
    """Distinct frame numbers; ``where[i]`` names row i ("line 3", "frames[2]")."""
    first: dict[int, int] = {}
    for i, f in enumerate(frames.tolist()):
        if f in first:
            raise InputError(
                f"{path}: frame {f} appears twice, on {where[first[f]]} and {where[i]}"
            )
        first[f] = i


def _frame_number(value: float, path: Path, where: str) -> int:
    if not math.isfinite(value) or value != int(value):
        raise InputError(f"{path}: frame {value:g} on {where} is not a whole number")
    if value < 0:
        raise InputError(f"{path}: frame {int(value)} on {where} is negative")
    if value > MAX_FRAME:
        raise InputError(f"{path}: frame {int(value)} on {where} is beyond any clip")
    return int(value)


def _read_text(path: Path, what: str) -> str:
    data = path.read_bytes()
    if b"\0" in data:
        raise InputError(f"{path}: not a text file (it holds binary data); expected {what}")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise InputError(
            f"{path}: not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line}); "
            f"save the {what} as UTF-8"
        ) from None


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _read_csv(path: Path) -> Track:
    text = _read_text(path, "CSV")
    try:
        parsed = [(n, row) for n, row in enumerate(csv.reader(_stdio.StringIO(text)), 1) if row]
    except csv.Error as exc:
        raise InputError(f"{path}: not a readable CSV file ({exc})") from None
    parsed = [(n, row) for n, row in parsed if any(c.strip() for c in row)]
    if parsed and not any(_is_number(c) for c in parsed[0][1] if c.strip()):
        header_line, header = parsed.pop(0)
        if parsed and len(header) != len(parsed[0][1]):
            raise InputError(
                f"{path}: the header on line {header_line} has {len(header)} columns, "
                f"line {parsed[0][0]} {len(parsed[0][1])}"
            )
    if not parsed:
        raise InputError(f"{path}: no rows of points")
    first_line, first_row = parsed[0]
    width = len(first_row)
    if (width - 1) % 2 or width < 7:
        raise InputError(
            f"{path}: line {first_line} has {width} columns; a row must be "
            "frame,x0,y0,x1,y1,... (at least 3 points)"
        )
    rows: list[list[float]] = []
    frames: list[int] = []
    for n, row in parsed:
        if len(row) != width:
            raise InputError(
                f"{path}: line {n} has {(len(row) - 1) / 2:g} points, "
                f"line {first_line} has {(width - 1) // 2}"
            )
        values = []
        for col, cell in enumerate(row, 1):
            cell = cell.strip()
            if not cell:
                if col == 1:
                    raise InputError(f"{path}: line {n} has no frame number")
                values.append(np.nan)
                continue
            try:
                values.append(float(cell))
            except ValueError:
                raise InputError(
                    f"{path}: line {n}, column {col}: {cell[:20]!r} is not a number"
                ) from None
        frames.append(_frame_number(values[0], path, f"line {n}"))
        rows.append(values[1:])
    frame_arr = np.array(frames, dtype=np.int64)
    _check_frames(frame_arr, path, [f"line {n}" for n, _ in parsed])
    points = np.array(rows, dtype=np.float64).reshape(len(rows), -1, 2)
    _check_points(points, path, frame_arr)
    return Track(points, np.ones(len(points), bool), source=str(path), frames=frame_arr)


def _is_real(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _json_frames(doc: dict, rows: list, path: Path) -> np.ndarray:
    """The ``frames`` entry: distinct whole frame numbers >= 0, one per row (default 0..N-1)."""
    frames_doc = doc.get("frames")
    if frames_doc is None:
        return np.arange(len(rows))
    if not isinstance(frames_doc, list):
        raise InputError(f"{path}: 'frames' must be a list of frame numbers")
    if len(frames_doc) != len(rows):
        raise InputError(f"{path}: 'frames' has {len(frames_doc)} entries, 'points' {len(rows)}")
    values = []
    for i, f in enumerate(frames_doc):
        if not _is_real(f):
            raise InputError(f"{path}: frames[{i}] is {json.dumps(f)[:20]}, not a number")
        values.append(_frame_number(float(f), path, f"frames[{i}]"))
    frames = np.array(values, dtype=np.int64)
    _check_frames(frames, path, [f"frames[{i}]" for i in range(len(frames))])
    return frames


def _json_points(rows: list, frames: np.ndarray, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The ``points`` rows as (N, P, 2) floats, and which rows have a face (not ``null``)."""
    n_points = None
    found = np.ones(len(rows), bool)
    for r, row in enumerate(rows):
        if row is None:
            found[r] = False
            continue
        if not isinstance(row, list):
            raise InputError(f"{path}: frame {frames[r]} must be a list of [x, y] points")
        if n_points is None:
            n_points = len(row)
            if n_points < 3:
                raise InputError(f"{path}: a frame needs at least 3 points")
            first = r
        elif len(row) != n_points:
            raise InputError(
                f"{path}: frame {frames[r]} has {len(row)} points, frame {frames[first]} {n_points}"
            )
        for p, pt in enumerate(row):
            if not (isinstance(pt, list) and len(pt) == 2):
                raise InputError(f"{path}: point {p} of frame {frames[r]} must be [x, y]")
            if not all(_is_real(v) or v is None for v in pt):
                raise InputError(
                    f"{path}: point {p} of frame {frames[r]} must be [x, y] numbers, "
                    f"got {json.dumps(pt)[:30]}"
                )
    if n_points is None:
        raise InputError(f"{path}: every frame of 'points' is null")
    points = np.full((len(rows), n_points, 2), np.nan)
    for r, row in enumerate(rows):
        if row is not None:
            points[r] = [[np.nan if v is None else float(v) for v in pt] for pt in row]
    _check_points(points, path, frames, found)
    return points, found


def _json_extras(doc: dict, n_points: int, path: Path):
    """``fps``, ``stable`` and ``frame_size``, checked (defaults 30, None, None)."""
    fps = doc.get("fps", 30.0)
    if not _is_real(fps) or not (math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise InputError(
            f"{path}: 'fps' must be a number in (0, {MAX_FPS:g}], got {json.dumps(fps)[:20]}"
        )
    stable = doc.get("stable")
    if stable is not None:
        if not isinstance(stable, list) or not all(
            isinstance(i, int) and not isinstance(i, bool) for i in stable
        ):
            raise InputError(f"{path}: 'stable' must be a list of point indices")
        bad = [i for i in stable if not 0 <= i < n_points]
        if bad:
            raise InputError(
                f"{path}: 'stable' names point {bad[0]}, but frames have {n_points} points"
            )
        if len(set(stable)) != len(stable) or len(stable) < 2:
            raise InputError(f"{path}: 'stable' must name at least 2 distinct points")
        stable = tuple(stable)
    frame_size = doc.get("frame_size")
    if frame_size is not None:
        if not (
            isinstance(frame_size, list)
            and len(frame_size) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in frame_size)
        ):
            raise InputError(f"{path}: 'frame_size' must be [height, width], positive integers")
        frame_size = (frame_size[0], frame_size[1])
    return float(fps), stable, frame_size


def _scheme_entry(value, n_points: int, path: Path) -> str:
    """A stored scheme name, checked against the point count (InputError naming the file)."""
    from .landmarks import check_scheme_name

    if not isinstance(value, str):
        raise InputError(f"{path}: 'scheme' must be a point scheme's name, got {value!r:.40}")
    try:
        check_scheme_name(value, n_points)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from None
    return value


def _read_json(path: Path) -> Track:
    text = _read_text(path, "JSON")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise InputError(f"{path}: not valid JSON (nested too deeply)") from None
    if not isinstance(doc, dict) or "points" not in doc:
        raise InputError(f"{path}: expected an object with a 'points' list")
    rows = doc["points"]
    if not isinstance(rows, list) or not rows:
        raise InputError(f"{path}: 'points' must be a non-empty list of frames")
    frames = _json_frames(doc, rows, path)
    points, found = _json_points(rows, frames, path)
    fps, stable, frame_size = _json_extras(doc, points.shape[1], path)
    scheme = _scheme_entry(doc["scheme"], points.shape[1], path) if "scheme" in doc else None
    return Track(
        points, found, fps, frame_size, str(path), stable=stable, frames=frames, scheme=scheme
    )


def _read_npz(path: Path) -> Track:
    import zipfile

    with open(path, "rb") as fh:
        magic = fh.read(4)
    if magic != b"PK\x03\x04":
        raise InputError(f"{path}: not a facedetail track (not an .npz archive)")

    def fail(why: str) -> InputError:
        return InputError(f"{path}: not a facedetail track ({why})")

    try:
        with np.load(path, allow_pickle=False) as z:
            entries = {k: z[k] for k in z.files}
    except ValueError as exc:
        if "pickle" in str(exc):
            raise fail("it holds Python objects, which are not read for safety") from None
        raise fail(str(exc)) from None
    except (OSError, zipfile.BadZipFile, EOFError) as exc:
        raise fail(f"a damaged archive: {exc}") from None
    for key in ("points", "found", "fps"):
        if key not in entries:
            raise fail(f"no '{key}' entry")
    points, found, fps = entries["points"], entries["found"], entries["fps"]
    if points.ndim != 3 or points.shape[2] != 2 or points.dtype.kind not in "fiu":
        raise fail(f"'points' is {points.dtype} {points.shape}, expected float (N, P, 2)")
    if len(points) == 0 or points.shape[1] < 3:
        raise fail(f"'points' is {points.shape}: at least 1 frame of 3 points needed")
    if found.shape != (len(points),) or found.dtype != bool:
        raise fail(f"'found' is {found.dtype} {found.shape}, expected bool ({len(points)},)")
    if fps.shape != () or fps.dtype.kind not in "fiu" or not (0 < float(fps) <= MAX_FPS):
        raise fail(f"'fps' must be one number in (0, {MAX_FPS:g}]")
    frame_size = None
    if "frame_size" in entries:
        fs = entries["frame_size"]
        if fs.shape != (2,) or fs.dtype.kind not in "iu" or (fs < 0).any():
            raise fail("'frame_size' must be two integers (height, width)")
        if (fs > 0).all():
            frame_size = (int(fs[0]), int(fs[1]))
        elif (fs != 0).any():
            raise fail(f"'frame_size' is {fs.tolist()}")
    frames = np.arange(len(points))
    if "frames" in entries:
        frames = entries["frames"]
        if frames.shape != (len(points),) or frames.dtype.kind not in "iu" or (frames < 0).any():
            raise fail(f"'frames' must be {len(points)} integers >= 0")
        frames = frames.astype(np.int64)
        _check_frames(frames, path, [f"row {i}" for i in range(len(frames))])
    stable = None
    if "stable" in entries:
        st = entries["stable"]
        n = points.shape[1]
        if st.ndim != 1 or st.dtype.kind not in "iu" or ((st < 0) | (st >= n)).any():
            raise fail(f"'stable' must be point indices in [0, {n})")
        if len(np.unique(st)) != len(st) or len(st) < 2:
            raise fail("'stable' must name at least 2 distinct points")
        stable = tuple(int(i) for i in st)
    source = ""
    if "source" in entries:
        src = entries["source"]
        if src.shape != () or src.dtype.kind != "U":
            raise fail("'source' must be a string")
        source = str(src)
    scheme = None
    if "scheme" in entries:
        sc = entries["scheme"]
        if sc.shape != () or sc.dtype.kind != "U":
            raise fail("'scheme' must be a string")
        scheme = _scheme_entry(str(sc), points.shape[1], path)
    points = points.astype(np.float64)
    _check_points(points, path, frames, found)
    return Track(points, found, float(fps), frame_size, source, stable, frames, scheme)


def read_track(path: str | os.PathLike) -> Track:
    """Read control points from a track (``.npz``) or marker file (``.csv``/``.json``).

    Everything is validated before it is used (see the module docstring for
    the formats): a malformed file is one :class:`InputError` line naming
    the file and, where it applies, the line, frame and point.

    Example
    -------
    >>> read_track("/no/such/points.csv")
    Traceback (most recent call last):
    ...
    facedetail.errors.InputError: /no/such/points.csv: no such file
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: {not_a_file(path)}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".csv":
            return _read_csv(path)
        if suffix == ".json":
            return _read_json(path)
        if suffix == ".npz":
            return _read_npz(path)
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    raise InputError(f"{path}: unknown point file type (use .npz, .csv or .json)")


def match_frame_size(
    track: Track, source: FrameSource, points_path: str | os.PathLike | None = None
) -> None:
    """Refuse a track made for frames of another size than ``source``'s.

    A track or marker file that records its frame size (``.npz`` and the
    JSON :func:`write_points` writes) and disagrees with the video is
    another clip's track: using it would put every point in the wrong place
    without any error.

    Example
    -------
    >>> t = Track(np.zeros((1, 3, 2)), np.ones(1, bool), frame_size=(480, 640), source="t.npz")
    >>> s = FrameSource(Path("c.mp4"), "video", ["frame 0"], 30.0, (720, 1280))
    >>> try:
    ...     match_frame_size(t, s)
    ... except InputError as exc:
    ...     print(exc)
    t.npz: the points are for 640x480 frames, but c.mp4 is 1280x720 (a track of another clip?)
    """
    if track.frame_size is None:
        return
    have = tuple(int(v) for v in track.frame_size)
    want = tuple(int(v) for v in source.size)
    if have != want:
        name = points_path if points_path is not None else track.source
        raise InputError(
            f"{name}: the points are for {have[1]}x{have[0]} frames, but {source.path} is "
            f"{want[1]}x{want[0]} (a track of another clip?)"
        )


def write_image(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write an RGB uint8 image (PNG or JPEG, by the suffix) atomically.

    Example
    -------
    >>> import tempfile
    >>> out = Path(tempfile.mkdtemp()) / "face.png"
    >>> write_image(out, np.zeros((4, 4, 3), np.uint8))
    >>> out.is_file()
    True
    """
    import imageio.v3 as iio

    path = Path(path)
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, np.asarray(image, dtype=np.uint8), extension=path.suffix.lower())


def write_track(path: str | os.PathLike, track: Track) -> None:
    """Write a track as ``.npz`` (atomically).

    An unknown frame size is left out (not written as (0, 0)), and read
    back as None.

    Example
    -------
    >>> import tempfile
    >>> out = Path(tempfile.mkdtemp()) / "t.npz"
    >>> write_track(out, Track(np.zeros((2, 3, 2)), np.ones(2, bool)))
    >>> read_track(out).frame_size is None
    True
    """
    arrays = {
        "points": np.asarray(track.points, dtype=np.float64),
        "found": np.asarray(track.found, dtype=bool),
        "fps": np.float64(track.fps),
        "source": np.str_(track.source),
        "frames": np.asarray(track.frames, dtype=np.int64),
    }
    if track.frame_size is not None:
        arrays["frame_size"] = np.array(track.frame_size, dtype=np.int64)
    if track.stable is not None:
        arrays["stable"] = np.array(track.stable, dtype=np.int64)
    if track.scheme is not None:
        arrays["scheme"] = np.str_(track.scheme)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        save_npz(fh, arrays)


def check_points_suffix(path: str | os.PathLike, scheme: str | None, n_points: int) -> None:
    """Refuse a ``.csv`` output for points whose scheme their count would not choose.

    A CSV file cannot store the scheme's name, and 70 ``dlib68_iris`` points read
    back from one would be markers.  Called before any work (and by :func:`write_points`).

    Example
    -------
    >>> try:
    ...     check_points_suffix("t.csv", "dlib68_iris", 70)
    ... except InputError as exc:
    ...     print(str(exc)[:52])
    t.csv: a .csv file cannot record the point scheme dl
    """
    from .landmarks import scheme_for

    if scheme is None or Path(path).suffix.lower() != ".csv":
        return
    if scheme_for(n_points).name != scheme:
        raise InputError(
            f"{path}: a .csv file cannot record the point scheme {scheme} (it would read back "
            f"as {scheme_for(n_points).name}): write .npz or .json"
        )


def write_points(path: str | os.PathLike, track: Track) -> None:
    """Write a track as ``.npz``, ``.csv`` or ``.json``, by the suffix of ``path``.

    CSV and JSON hold the found frames only, coordinates to 3 decimals:
    CSV ``frame,x0,y0,...`` (frame ``%d``, coordinates ``%.3f``); JSON
    ``{"frames", "fps", "points"}`` plus ``frame_size`` when known and
    ``stable`` and ``scheme`` when set.  :func:`read_track` reads every one back.
    A CSV file has no place for a scheme name, so a track whose scheme its
    point count would not choose (:func:`check_points_suffix`) is refused.

    Example
    -------
    >>> import tempfile
    >>> out = Path(tempfile.mkdtemp()) / "p.json"
    >>> write_points(out, Track(np.ones((2, 3, 2)), np.array([True, False])))
    >>> read_track(out).frames.tolist()
    [0]
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        write_track(path, track)
        return
    if suffix not in TRACK_SUFFIXES:
        raise InputError(f"{path}: the track file must end in {', '.join(TRACK_SUFFIXES)}")
    check_points_suffix(path, track.scheme, track.n_points)
    rows = np.flatnonzero(track.found)
    frames = np.asarray(track.frames)[rows]
    with atomic_path(path) as tmp:
        if suffix == ".json":
            doc: dict = {
                "frames": frames.tolist(),
                "fps": float(track.fps),
                "points": np.round(track.points[rows], 3).tolist(),
            }
            if track.frame_size is not None:
                doc["frame_size"] = [int(v) for v in track.frame_size]
            if track.stable is not None:
                doc["stable"] = [int(i) for i in track.stable]
            if track.scheme is not None:
                doc["scheme"] = track.scheme
            tmp.write_text(json.dumps(doc))
        else:
            header = "frame," + ",".join(f"x{i},y{i}" for i in range(track.n_points))
            data = np.column_stack([frames, track.points[rows].reshape(len(rows), -1)])
            np.savetxt(
                tmp,
                data,
                delimiter=",",
                header=header,
                comments="",
                fmt=["%d"] + ["%.3f"] * (data.shape[1] - 1),
            )


# --------------------------------------------------------------------------- video and audio


@dataclass(frozen=True)
class AudioSource:
    """A span of a video's audio, to go into an output video (:func:`write_video`).

    Attributes
    ----------
    path : Path
        A video (or audio) file with at least one audio stream; the first is used.
    start_time : float
        Seconds from the file's first video frame (its presentation time) to
        the start of the span: the output's time 0.
    end_time : float, optional
        Seconds from the first video frame to the end of the span (None: to
        the end of the audio).

    Example
    -------
    >>> AudioSource(Path("drive.mp4"), 1.0, 2.5).start_time
    1.0
    """

    path: Path
    start_time: float = 0.0
    end_time: float | None = None


def _frame_times(container) -> tuple[list[float], float]:
    """Presentation times (s) of the first video stream's frames, relative to its first, and
    the time its last frame ends.  From the packets (no decoding)."""
    stream = container.streams.video[0]
    tb = stream.time_base
    stamps = []
    last_end = 0.0
    for packet in container.demux(stream):
        if packet.size and packet.pts is not None:
            stamps.append(packet.pts)
    if not stamps:
        return [], 0.0
    stamps.sort()
    first = stamps[0]
    times = [float((s - first) * tb) for s in stamps]
    step = times[-1] - times[-2] if len(times) > 1 else 1.0 / float(stream.average_rate or 30)
    last_end = times[-1] + step
    return times, last_end


def audio_source(
    path: str | os.PathLike, start: int = 0, end: int | None = None
) -> AudioSource | None:
    """The audio of video frames ``[start, end)`` of ``path``, or None if it has no audio.

    The span is timed by the video's own frame times (its packets'
    presentation times), so the audio stays in step with the frames even
    when the first video frame is not at time 0.  An image folder or a point
    file has no audio (None).

    Parameters
    ----------
    path : str or PathLike
        The driving video.
    start, end : int
        Frame indices, ``end`` exclusive (None: to the last frame).

    Returns
    -------
    AudioSource or None

    Raises
    ------
    InputError
        If ``path`` is a file that cannot be opened as a video, or the span is
        not within its frames.

    Example
    -------
    >>> audio_source("/no/such/folder") is None
    True
    """
    import av

    path = Path(path)
    if not path.is_file() or path.suffix.lower() in TRACK_SUFFIXES + IMAGE_SUFFIXES:
        return None
    try:
        with av.open(str(path)) as container:
            if not container.streams.audio:
                return None
            if not container.streams.video:  # an audio file: take times as they are
                times, last_end = [], None
            else:
                times, last_end = _frame_times(container)
    except av.FFmpegError as exc:
        raise InputError(f"{path}: its audio cannot be read ({exc.__class__.__name__})") from None
    if not times:
        if start or end is not None:
            raise InputError(f"{path}: has no video frames to time the span {start}..{end}")
        return AudioSource(path, 0.0, None)
    n = len(times)
    stop = n if end is None else end
    if not 0 <= start < stop:
        raise InputError(f"{path}: frames {start}..{stop} are not a span of its frames")
    step = last_end - times[-1]

    def at(k: int) -> float:  # a frame the packets do not time: one frame step on
        return times[k] if k < n else last_end + (k - n) * step

    return AudioSource(path, at(start), last_end if stop == n else at(stop))


_AUDIO_FORMATS = {".mp4": "mp4", ".mov": "mov", ".mkv": "matroska"}


class _Audio:
    """Muxes a span of a file's audio into an output container, in step with the video.

    The packets are copied unchanged when the output's container allows the
    codec (AAC from a phone or camera does, into every output suffix);
    otherwise the span is decoded and re-encoded as AAC at its own rate and
    channel layout.
    """

    def __init__(self, container, source: AudioSource) -> None:
        import av

        self.source = source
        try:
            self.input = av.open(str(source.path))
        except (av.FFmpegError, OSError) as exc:
            raise InputError(f"{source.path}: its audio cannot be read ({exc})") from None
        if not self.input.streams.audio:
            self.input.close()
            raise InputError(f"{source.path}: has no audio stream")
        self.stream = self.input.streams.audio[0]
        video = self.input.streams.video[0] if self.input.streams.video else None
        v0 = 0.0
        if video is not None and video.start_time is not None:
            v0 = float(video.start_time * video.time_base)
        self.lo = v0 + float(source.start_time)
        self.hi = math.inf if source.end_time is None else v0 + float(source.end_time)
        self.from_start = float(source.start_time) <= 0.0
        name = self.stream.codec_context.name
        self.pcm = name.startswith("pcm_")  # no overlap between packets: no priming needed
        self.copied = name in container.supported_codecs
        if self.copied:
            self.out = container.add_stream_from_template(self.stream)
            self.packets = self._copy()
        else:
            ctx = self.stream.codec_context
            self.out = container.add_stream("aac", rate=ctx.sample_rate)
            self.out.layout = ctx.layout.name
            self.packets = self._encode()
        self.pending = None

    def _copy(self):
        tb = self.stream.time_base
        shift = round(self.lo / tb)
        previous = None
        started = False
        for packet in self.input.demux(self.stream):
            if not packet.size or packet.pts is None:
                continue
            t0 = float(packet.pts * tb)
            t1 = float((packet.pts + (packet.duration or 0)) * tb)
            if not self.from_start and t1 <= self.lo:
                previous = packet
                continue
            if t0 >= self.hi:
                break
            if not started and previous is not None and not self.pcm:
                # One packet before the cut primes the decoder (AAC frames overlap);
                # at a negative time, the container's edit list keeps it silent.
                yield self._moved(previous, shift)
            started = True
            if t1 > self.hi and packet.duration:  # the last one: ends where the span does
                packet.duration = max(1, round(self.hi / tb) - packet.pts)
            yield self._moved(packet, shift)

    def _moved(self, packet, shift: int):
        packet.pts -= shift
        packet.dts = packet.pts if packet.dts is None else packet.dts - shift
        packet.stream = self.out
        return packet

    def _encode(self):
        import av

        ctx = self.stream.codec_context
        rate = ctx.sample_rate
        resampler = av.AudioResampler(format="fltp", layout=ctx.layout.name, rate=rate)
        fifo = av.AudioFifo()
        written = 0

        def drain(final: bool):
            nonlocal written
            size = self.out.codec_context.frame_size or 1024
            while fifo.samples >= size or (final and fifo.samples):
                frame = fifo.read(min(size, fifo.samples) if final else size)
                frame.pts = written
                frame.time_base = Fraction(1, rate)
                written += frame.samples
                yield from self.out.encode(frame)

        for frame in self.input.decode(self.stream):
            if frame.pts is None:
                continue
            t = float(frame.pts * frame.time_base)
            n = frame.samples
            a = max(0, round((self.lo - t) * rate))
            b = min(n, round((self.hi - t) * rate)) if math.isfinite(self.hi) else n
            if t >= self.hi:
                break
            if b <= a:
                continue
            if a > 0 or b < n:
                frame = _cut_frame(frame, a, b)
            for out in resampler.resample(frame):
                out.pts = None
                fifo.write(out)
            yield from drain(False)
        for out in resampler.resample(None):
            out.pts = None
            fifo.write(out)
        yield from drain(True)
        yield from self.out.encode(None)

    def push(self, container, until: float) -> None:
        """Mux every audio packet that starts before ``until`` seconds of the output."""
        while True:
            if self.pending is None:
                self.pending = next(self.packets, None)
                if self.pending is None:
                    return
            p = self.pending
            if p.pts is not None and float(p.pts * p.time_base) >= until:
                return
            container.mux(p)
            self.pending = None

    def close(self) -> None:
        self.input.close()


def _cut_frame(frame, a: int, b: int):
    """Samples ``[a, b)`` of an audio frame, as a new frame of the same format."""
    import av

    data = frame.to_ndarray()
    if frame.format.is_planar:
        data = data[:, a:b]
    else:
        ch = len(frame.layout.channels)
        data = data[:, a * ch : b * ch]
    out = av.AudioFrame.from_ndarray(
        np.ascontiguousarray(data), format=frame.format.name, layout=frame.layout.name
    )
    out.sample_rate = frame.sample_rate
    return out


def write_video(
    path: str | os.PathLike,
    frames: Iterator[np.ndarray] | Sequence[np.ndarray],
    fps: float,
    crf: int = 16,
    audio: AudioSource | None = None,
    ahead: int = AHEAD,
    preset: Preset = "veryfast",
    threads: int | None = None,
) -> int:
    """Encode RGB uint8 frames as H.264 (yuv420p) with PyAV, atomically, with their sound.

    The frames are taken from ``frames`` in a worker thread (:class:`ReadAhead`)
    while the previous ones are encoded, so a generator that synthesizes them
    runs alongside the encoder; the file is the same as when they are taken
    one by one (``ahead=0``).

    Parameters
    ----------
    path : str or PathLike
        Output file (``.mp4``, ``.mov`` or ``.mkv``).
    frames : iterable of ndarray, shape (H, W, 3), uint8
        Frames of one size; odd sizes are padded by one pixel (H.264 needs even).
    fps : float
    crf : int
        x264 quality (lower is better; 16 is visually lossless for faces).
    audio : AudioSource, optional
        A span of another file's audio to go with the frames (its time 0 at
        the first frame).  Its packets are copied unchanged when the output's
        container allows the codec (AAC does, in every suffix here);
        otherwise the span is re-encoded as AAC.  Audio and video packets
        are interleaved by time as the frames come.
    ahead : int
        Frames made ahead of the encoder in the worker thread (copied there, so a
        producer may reuse its buffer); 0 takes them in this thread.
    preset : str
        x264's speed preset (:data:`PRESETS`).  At the same ``crf`` the quality
        barely depends on it; the encoder's time does: on man-mouth (decided)
        and woman-frown (confirmed), 480², crf 16, ``veryfast`` took 5.1 and
        5.4 ms of CPU a frame against ``medium``'s 13.0 and 14.2, for 0.5 dB
        less PSNR (43.9 / 42.8 dB) and a 9 % smaller file, which leaves the
        cores to the synthesis (x264 on its own thread count; on one thread,
        man-mouth's 1008-frame animation and woman-frown's clip took 4.0-4.4
        and 8.2 ms a frame with ``veryfast``, 3.1 and 5.1-5.2 with
        ``superfast``, for 3.1 and 1.7 times the bytes).
    threads : int, optional
        x264's threads; 0 lets it choose (1.5 a core).  By default one on a
        machine of up to two cores, where the synthesis keeps both busy and
        x264's frame threads only add work, and x264's choice on a bigger one
        (one thread of ``medium``, 13 ms a frame, would limit a faster
        synthesis there).  Encoding 1008 frames of man-mouth's
        animation (decided) took 4.0 s of CPU on one thread against 4.3–4.8 on
        x264's choice, and woman-frown's clip (confirmed) 2.9 against 3.0–3.2,
        for files 2–4 % smaller; the 1008-frame ``facedetail animate`` took
        17.0 s against 17.2–17.6.  The encoded stream depends on the thread
        count, so batch's join of rendered chunks keeps the default, and writes
        the file ``animate`` writes.

    Returns
    -------
    int
        Number of frames written.

    Example
    -------
    >>> import tempfile
    >>> out = Path(tempfile.mkdtemp()) / "v.mp4"
    >>> write_video(out, [np.zeros((8, 8, 3), np.uint8)] * 2, 25.0)
    2
    """
    import av

    suffix = Path(path).suffix.lower()
    if suffix not in VIDEO_OUTPUT_SUFFIXES:
        raise InputError(f"{path}: the video must end in {', '.join(VIDEO_OUTPUT_SUFFIXES)}")
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {', '.join(PRESETS)}, got {preset!r}")
    if threads is None:
        threads = 1 if (os.cpu_count() or 1) <= 2 else 0
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise ValueError(f"threads must be a whole number >= 0, got {threads!r}")
    count = 0
    sound: _Audio | None = None
    try:
        with atomic_path(path) as tmp:
            with (
                av.open(str(tmp), mode="w", format=_AUDIO_FORMATS[suffix]) as container,
                read_ahead(_owned(frames) if ahead else frames, ahead) as items,
            ):
                stream = None
                for frame in items:
                    frame = np.asarray(frame, dtype=np.uint8)
                    if stream is None:
                        h, w = frame.shape[:2]
                        stream = container.add_stream(
                            "libx264", rate=Fraction(fps).limit_denominator(1001)
                        )
                        stream.width, stream.height = w + w % 2, h + h % 2
                        stream.pix_fmt = "yuv420p"
                        stream.options = {
                            "crf": str(crf),
                            "preset": preset,
                            "threads": str(threads),
                        }
                        if audio is not None:
                            sound = _Audio(container, audio)
                    if frame.shape[0] % 2 or frame.shape[1] % 2:
                        frame = np.pad(
                            frame,
                            ((0, frame.shape[0] % 2), (0, frame.shape[1] % 2), (0, 0)),
                            "edge",
                        )
                    video_frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), "rgb24")
                    container.mux(stream.encode(video_frame))
                    count += 1
                    if sound is not None:
                        sound.push(container, count / fps)
                if stream is None:
                    raise InputError(f"{path}: no frames to write")
                container.mux(stream.encode(None))
                if sound is not None:
                    sound.push(container, math.inf)
    finally:
        if sound is not None:
            sound.close()
    return count


def _owned(frames: Iterable[np.ndarray]) -> Iterator[np.ndarray]:
    """Each frame as a uint8 copy of its own: the producer may overwrite its buffer once the
    frame is handed over, while the encoder has not taken it yet."""
    for frame in frames:
        yield np.array(frame, dtype=np.uint8)
