"""Batch rendering on Dask: many builds, animations, syntheses and evaluations from one jobs file.

``facedetail batch JOBS.csv -o OUTDIR`` runs every row of a jobs file on a
``dask.distributed`` cluster: by default a :class:`distributed.LocalCluster`
of worker processes (one per core) started and closed here, or an existing
cluster (``--scheduler tcp://HOST:8786``), so the same jobs file runs on a
laptop and on many machines.  The driver (this process) reads and checks
every row before anything runs, then hands Dask a graph of library calls:

- a row whose input or drive is another row's output waits for that row
  (the graph's edges); if that row fails, it is skipped, with the reason;
- an animation is one planning task (the temporal QP and the held choices
  need the whole clip, :func:`facedetail.animation.plan`), frame-range tasks
  that render from the plan on any worker and write raw frames to a
  temporary ``.npy`` chunk beside the output, and one task that joins the
  chunks in order into the video with :func:`facedetail.io.write_video`: the
  same frames, so the same file, as ``facedetail animate`` writes;
- every worker keeps the models it loaded (keyed by path, size and
  modification time), so many drives of one actor read the model once per
  worker.

Nothing is lost: every output is written atomically; after each finished
job ``OUTDIR/manifest.json`` records its output's size and SHA-256 (and a
fingerprint of the job and its inputs), so a rerun skips outputs that are
complete and does only what was left; a failing job records its one-line
error and the others go on; a task whose worker dies is run again on
another worker (Dask's own bookkeeping).  At the end ``OUTDIR/results.csv``
holds one line per job.

A jobs file that cannot be read as a whole (bad header, unknown kind, an
empty required cell, two rows writing one output, a cycle) is refused with
one line naming the row and column (:class:`~facedetail.errors.InputError`,
exit status 2).  A row that the command itself would refuse (a bad option,
a missing input, an output that would replace an input) fails alone: its
message goes to ``results.csv`` and the other rows run.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import hashlib
import io as _stdio
import json
import os
import re
import secrets
import shlex
import shutil
import sys
import time
import warnings
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .errors import InputError

__all__ = [
    "COLUMNS",
    "KINDS",
    "Job",
    "cache_info",
    "read_jobs",
    "run_batch",
]

Kind = Literal["build", "animate", "synthesize", "evaluate"]
#: The kinds of job a jobs file may hold.
KINDS: tuple[str, ...] = ("build", "animate", "synthesize", "evaluate")
#: The columns a jobs file may have (the first three are required).
COLUMNS: tuple[str, ...] = ("kind", "input", "output", "drive", "mode", "options")
REQUIRED = ("kind", "input", "output")
#: Output suffixes per kind, as the commands check them (None: a folder).
SUFFIXES: dict[str, tuple[str, ...] | None] = {
    "build": (".fdm",),
    "synthesize": (".png", ".jpg", ".jpeg"),
    "animate": (".mp4", ".mov", ".mkv"),
    "evaluate": None,
}
WHAT = {
    "build": "model file",
    "synthesize": "output image",
    "animate": "output video",
    "evaluate": "report folder",
}
#: Options of the commands that a job cannot take, and why.
REFUSED = {
    "animate": {"frames_dir": "--frames-dir is not available in a batch (write a video)"},
    "synthesize": {
        "source": "--from is not available in a batch: the drive column gives the points",
        "compare": "--compare needs --from, which is not available in a batch",
    },
}
MANIFEST = "manifest.json"
RESULTS = "results.csv"
RESULT_COLUMNS = ("job", "kind", "output", "status", "seconds", "error", "frames")
#: Models one worker keeps loaded (least recently used dropped first).
MODELS_PER_WORKER = 4
#: Frame-range tasks of one animation per worker of the cluster.
CHUNKS_PER_WORKER = 2
#: Times a task that raised something other than InputError is tried again.
RETRIES = 1


@dataclass
class Job:
    """One checked row of a jobs file.

    Attributes
    ----------
    row : int
        The row's line in the jobs file (the header is row 1), as messages and
        ``results.csv`` name it.
    kind : str
        One of :data:`KINDS`.
    input : Path
        The input, resolved (relative to the jobs file, or another row's output).
    output : Path
        The output, resolved (relative to OUTDIR).
    drive : Path or None
        The drive (animate, synthesize), resolved like ``input``.
    depends : tuple of int
        The rows whose outputs this job reads.
    args : argparse.Namespace or None
        The command's options, parsed by :func:`facedetail.options.parser`.
    settings : dict
        The validated settings objects the library calls take.
    error : str or None
        Why the row cannot run (a bad option, a missing input): it fails alone.
    cells : dict
        The row's cells as written.
    """

    row: int
    kind: str
    input: Path
    output: Path
    drive: Path | None = None
    depends: tuple[int, ...] = ()
    args: argparse.Namespace | None = None
    settings: dict = field(default_factory=dict)
    error: str | None = None
    cells: dict = field(default_factory=dict)

    @property
    def label(self) -> str:
        return f"row {self.row} ({self.kind} {self.output.name})"

    def inputs(self) -> list[Path]:
        """Every file or folder the job reads."""
        points = getattr(self.args, "points", None) if self.kind in ("build", "evaluate") else None
        return [p for p in (self.input, self.drive, Path(points) if points else None) if p]


# --------------------------------------------------------------------------- reading


def _read_text(path: Path) -> str:
    try:
        return path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{path}: the jobs file does not exist") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder, not a jobs file") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror})") from None


def _rows(path: Path) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """The header and the data rows (line number, cells) of a CSV jobs file."""
    reader = csv.reader(_stdio.StringIO(_read_text(path), newline=""))
    rows = []
    try:
        for cells in reader:
            rows.append((reader.line_num, [c.strip() for c in cells]))
    except csv.Error as exc:
        raise InputError(f"{path} row {reader.line_num}: not CSV ({exc})") from None
    rows = [(n, cells) for n, cells in rows if any(cells)]
    if not rows:
        raise InputError(f"{path}: empty; the header row needs {','.join(REQUIRED)}")
    (first, header), data = rows[0], rows[1:]
    header = [c.lower() for c in header]
    for i, name in enumerate(header):
        if name not in COLUMNS:
            raise InputError(
                f"{path} row {first}, column {i + 1}: unknown column {name!r} "
                f"(columns: {', '.join(COLUMNS)})"
            )
        if name in header[:i]:
            raise InputError(f"{path} row {first}, column {i + 1}: {name!r} appears twice")
    for name in REQUIRED:
        if name not in header:
            raise InputError(
                f"{path} row {first}: no column {name!r} (the header needs "
                f"{','.join(REQUIRED)}, and may have {','.join(COLUMNS[3:])})"
            )
    if not data:
        raise InputError(f"{path}: no jobs below the header")
    for n, cells in data:
        if len(cells) != len(header):
            raise InputError(
                f"{path} row {n}: {len(cells)} cells, the header has {len(header)} columns"
            )
    return header, data


def _check_cells(path: Path, n: int, row: dict[str, str]) -> None:
    """The structure of one row: a known kind, the cells it needs and no others."""
    kind = row["kind"]
    if kind not in KINDS:
        raise InputError(f"{path} row {n}, column kind: {kind!r} is not one of {', '.join(KINDS)}")
    for name in ("input", "output"):
        if not row[name]:
            raise InputError(f"{path} row {n}, column {name}: empty")
    drive = row.get("drive", "")
    if kind in ("animate", "synthesize") and not drive:
        what = "a driving video or track" if kind == "animate" else "a point file"
        raise InputError(f"{path} row {n}, column drive: empty; a {kind} job needs {what}")
    if kind in ("build", "evaluate") and drive:
        raise InputError(f"{path} row {n}, column drive: a {kind} job has no drive")
    if kind in ("build", "evaluate") and row.get("mode"):
        hint = " (give --modes in options)" if kind == "evaluate" else ""
        raise InputError(f"{path} row {n}, column mode: a {kind} job has no mode{hint}")


def _resolve(text: str, base: Path) -> Path:
    p = Path(os.path.expanduser(text))
    return Path(os.path.abspath(p if p.is_absolute() else base / p))


def _parse(argv: list[str]) -> argparse.Namespace:
    """Parse a job's command line with the CLI's parser; a refusal becomes one line."""
    from .options import parser

    out, err = _stdio.StringIO(), _stdio.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            return parser().parse_args(argv)
    except SystemExit:
        lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
        message = lines[-1] if lines else "--help and --version are not job options"
        raise InputError(re.sub(r"^facedetail( \w+)?: error: ", "", message)) from None


def _parses(argv: list[str]) -> bool:
    try:
        _parse(argv)
    except InputError:
        return False
    return True


def _check_output(job: Job) -> None:
    """:func:`facedetail.io.check_output`, as the command checks its output."""
    from .io import check_output

    kind = "file" if SUFFIXES[job.kind] else "dir"
    inputs = job.inputs()
    out = job.output
    check_output(out, inputs, SUFFIXES[job.kind], WHAT[job.kind], kind)


def _settings(job: Job) -> dict:
    """Validate the options the way the command does; the objects the library takes."""
    from .options import (
        animation_settings,
        build_settings,
        check_points_options,
        evaluation_config,
        synthesis_settings,
    )

    args, kind = job.args, job.kind
    for dest, why in REFUSED.get(kind, {}).items():
        if getattr(args, dest, None):
            raise InputError(why)
    if kind == "animate":
        # The split render writes the synthesized frames only (no pose, driver or sound yet).
        if args.pose != "neutral" or args.side_by_side:
            raise InputError("--pose driver and --side-by-side are not available in a batch")
        if args.start is not None or args.end is not None:
            raise InputError("--start and --end are not available in a batch: animate it all")
    if kind in ("build", "evaluate"):
        check_points_options(args)
        config, choice = build_settings(args)
        settings = {"config": config, "choice": choice}
        if kind == "evaluate":
            settings |= {
                "evaluation": evaluation_config(args),
                "synthesis": synthesis_settings(args),
                "animation": animation_settings(args),
            }
        return settings
    if kind == "synthesize":
        if args.smooth is not None:
            raise InputError("--smooth applies to dlib's tracking, not to a point file")
        return {"synthesis": synthesis_settings(args)}
    return {"synthesis": synthesis_settings(args), "animation": animation_settings(args)}


def _check_job(job: Job, ref, made: set[Path]) -> None:
    """Parse and validate one row's options (sets ``job.error`` on a refusal).

    ``made`` holds the outputs of other rows: inputs that need not exist yet.
    """
    cells = job.cells
    argv = [job.kind, str(job.input), "-o", str(job.output)]
    if job.kind == "animate":
        argv += ["--drive", str(job.drive)]
    elif job.kind == "synthesize":
        argv += ["--points", str(job.drive)]
    if cells.get("mode"):
        argv += ["--mode", cells["mode"]]
    column: str | None = "options"
    try:
        try:
            opts = shlex.split(cells.get("options", ""))
        except ValueError as exc:
            raise InputError(f"cannot split the options: {exc}") from None
        try:
            args = _parse(argv + opts)
        except InputError:
            if cells.get("mode") and not _parses(argv):
                column = "mode"  # the mode column's value is what argparse refused
            raise
        fixed = {"output": str(job.output)}
        if cells.get("mode"):
            fixed["mode"] = cells["mode"]
        if job.kind == "animate":
            fixed["drive"] = str(job.drive)
        if job.kind == "synthesize":
            fixed["points"] = str(job.drive)
        for dest, value in fixed.items():
            if getattr(args, dest) != value:
                flag = {"output": "-o", "points": "--points"}.get(dest, f"--{dest}")
                col = {"points": "drive"}.get(dest, dest)
                raise InputError(f"{flag} is given by the {col} column, not in the options")
        if job.kind in ("build", "evaluate") and args.points:
            path, dep = ref(args.points, job.row)
            args.points = str(path)
            if dep is not None:
                job.depends = (*job.depends, dep)
                made = made | {path}
        job.args = args
        job.settings = _settings(job)
        for name, path in (("input", job.input), ("drive", job.drive)):
            if path is not None and path not in made and not path.exists():
                column = name
                raise InputError(f"{path} does not exist")
        points = getattr(args, "points", None) if job.kind in ("build", "evaluate") else None
        if points and Path(points) not in made and not Path(points).exists():
            raise InputError(f"--points {points} does not exist")
        column = "output"
        _check_output(job)
    except InputError as exc:
        where = f"row {job.row}" + (f", column {column}" if column else "")
        job.error = f"{where}: {exc}"


def read_jobs(path: str | os.PathLike, outdir: str | os.PathLike = ".") -> list[Job]:
    """Read and check a jobs file: every row, before anything runs.

    Parameters
    ----------
    path : str or PathLike
        CSV with a header row: columns ``kind,input,output`` and optionally
        ``drive,mode,options`` (any order).  Relative inputs and drives are
        relative to the jobs file's folder; an input or drive written exactly
        as another row's output (or resolving to it) is that output, and its
        row waits for that row.
    outdir : str or PathLike
        The folder relative outputs are relative to.

    Returns
    -------
    list of Job
        In file order.  A row the command would refuse (bad option, missing
        input, output that would replace an input) has its one-line
        :attr:`Job.error` and fails alone.

    Raises
    ------
    InputError
        One line naming the row and column, for a file that cannot be read as
        a jobs file: no header, an unknown column or kind, an empty required
        cell, a drive where none belongs, two rows with one output, or rows
        that wait for each other.

    Example
    -------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> _ = (folder / "jobs.csv").write_text("kind,input,output\\nbiuld,a.mp4,a.fdm\\n")
    >>> read_jobs(folder / "jobs.csv", folder)
    Traceback (most recent call last):
    ...
    facedetail.errors.InputError: ...jobs.csv row 2, column kind: 'biuld' is not one of ...
    """
    path = Path(path)
    header, data = _rows(path)
    base = Path(os.path.abspath(path.parent))
    outdir = Path(os.path.abspath(outdir))
    jobs: list[Job] = []
    by_text: dict[str, int] = {}
    by_path: dict[Path, int] = {}
    for n, cells in data:
        row = dict.fromkeys(COLUMNS, "") | dict(zip(header, cells, strict=True))
        _check_cells(path, n, row)
        output = _resolve(row["output"], outdir)
        if output in (outdir / MANIFEST, outdir / RESULTS):
            raise InputError(
                f"{path} row {n}, column output: {output.name} in OUTDIR is the batch's own file"
            )
        if output in by_path:
            raise InputError(
                f"{path} row {n}, column output: {output} is also the output of row "
                f"{by_path[output]}"
            )
        by_path[output] = n
        by_text.setdefault(row["output"], n)
        jobs.append(Job(n, row["kind"], Path(), output, cells=row))
    outputs = {j.row: j.output for j in jobs}

    def ref(text: str, row: int) -> tuple[Path, int | None]:
        """An input's path, and the other row whose output it is."""
        if by_text.get(text, row) != row:
            return outputs[by_text[text]], by_text[text]
        p = _resolve(text, base)
        dep = by_path.get(p)
        return p, dep if dep != row else None

    for job in jobs:
        deps = []
        job.input, dep = ref(job.cells["input"], job.row)
        deps.append(dep)
        if job.cells.get("drive"):
            job.drive, dep = ref(job.cells["drive"], job.row)
            deps.append(dep)
        job.depends = tuple(d for d in deps if d is not None)
    for job in jobs:
        _check_job(job, ref, {outputs[d] for d in job.depends})
        job.depends = tuple(dict.fromkeys(job.depends))
        if job.error:
            job.error = f"{path.name} {job.error}"
    _check_cycles(path, jobs)
    return jobs


def _check_cycles(path: Path, jobs: list[Job]) -> None:
    by_row = {j.row: j for j in jobs}
    state: dict[int, int] = {}  # 1 visiting, 2 done

    def visit(row: int, trail: list[int]) -> None:
        if state.get(row) == 2:
            return
        if state.get(row) == 1:
            loop = [*trail[trail.index(row) :], row]
            raise InputError(
                f"{path} row {row}, column input: the rows wait for each other "
                f"({' -> '.join(map(str, loop))})"
            )
        state[row] = 1
        for d in by_row[row].depends:
            visit(d, [*trail, row])
        state[row] = 2

    for job in jobs:
        visit(job.row, [])


# --------------------------------------------------------------------------- worker side

_MODELS: OrderedDict[tuple, Any] = OrderedDict()
_SYNTHS: dict[tuple, Any] = {}
_CACHE = {"loads": 0, "hits": 0}


def cache_info() -> dict[str, int]:
    """This process's model cache: models loaded from disk and reuses (run it on workers).

    Example
    -------
    >>> sorted(cache_info())
    ['hits', 'loads', 'models']
    """
    return dict(_CACHE, models=len(_MODELS))


def _synthesizer(path: Path, settings):
    """A Synthesizer of the model at ``path``: loaded once per worker and reused."""
    from .model_file import load_model
    from .synthesis import Synthesizer

    st = os.stat(path)
    key = (str(path), st.st_mtime_ns, st.st_size)
    if key in _MODELS:
        _MODELS.move_to_end(key)
        _CACHE["hits"] += 1
    else:
        _MODELS[key] = load_model(path)
        _CACHE["loads"] += 1
        while len(_MODELS) > MODELS_PER_WORKER:
            old, _ = _MODELS.popitem(last=False)
            for k in [k for k in _SYNTHS if k[0] == old]:
                del _SYNTHS[k]
    skey = (key, settings)
    if skey not in _SYNTHS:
        _SYNTHS[skey] = Synthesizer(_MODELS[key], settings)
    return _MODELS[key], _SYNTHS[skey]


@dataclass
class _Result:
    """What a task hands on: success (with a value), failure, or skipped."""

    row: int
    ok: bool = True
    error: str | None = None
    skipped: bool = False
    value: Any = None
    frames: int = 0
    size: int = 0
    sha256: str = ""
    notes: tuple[str, ...] = ()
    started: float = 0.0
    stopped: float = 0.0


@dataclass(frozen=True)
class _Spec:
    """A job as a task sees it: plain values only."""

    row: int
    label: str
    kind: str
    input: str
    output: str
    drive: str | None
    args: argparse.Namespace
    settings: dict
    chunks: str = ""  # animate: folder of the frame chunks


def _blocked(spec: _Spec, deps: Sequence[Any]) -> _Result | None:
    """The result to hand on instead of running: the job's own failure, or a failed row's."""
    for d in deps:
        if isinstance(d, _Result) and not d.ok:
            if d.row == spec.row:
                return d  # an earlier task of this job failed: that is the job's error
            why = f"row {d.row} failed" if not d.skipped else f"row {d.row} was skipped"
            return _Result(spec.row, ok=False, skipped=True, error=why)
    return None


def _guarded(body, spec: _Spec, deps: Sequence[Any]) -> _Result:
    """Run a task body: InputError becomes a failed result, warnings become notes.

    Anything else is raised, so Dask runs the task again (``retries``).  The
    result's ``started`` is the earliest start of this job's tasks it follows.
    """
    blocked = _blocked(spec, deps)
    if blocked is not None:
        return blocked
    t0 = time.time()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warnings.simplefilter("ignore", RuntimeWarning)  # raw numpy noise, as the CLI
        try:
            result = body(spec, *deps)
        except InputError as exc:
            result = _Result(spec.row, ok=False, error=str(exc))
    earlier = [d.started for d in deps if isinstance(d, _Result) and d.row == spec.row]
    result.started, result.stopped = min([t0, *[e for e in earlier if e]]), time.time()
    result.notes = tuple(dict.fromkeys([*result.notes, *(str(w.message) for w in caught)]))
    return result


def _digest(path: Path) -> tuple[int, str]:
    """Size and SHA-256 of a file, or of a folder's files (names and bytes, in order)."""
    h = hashlib.sha256()
    size = 0
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        if f != path:
            h.update(f.relative_to(path).as_posix().encode() + b"\0")
        with open(f, "rb") as fh:
            while block := fh.read(1 << 20):
                h.update(block)
                size += len(block)
    return size, h.hexdigest()


def _finished(spec: _Spec, **values) -> _Result:
    size, sha = _digest(Path(spec.output))
    return _Result(spec.row, size=size, sha256=sha, **values)


def _source_track(spec: _Spec):
    from .io import open_source, read_track
    from .tracking import align_track, frames_named, track_source

    source = open_source(spec.input)
    if spec.args.points:
        track = align_track(read_track(spec.args.points), source, spec.args.points)
        note = f"{Path(spec.args.points).name} (as given)"
    else:
        from .tracking import how_tracked, wants_gaze, wants_lids

        gaze = wants_gaze(getattr(spec.args, "gaze", None))
        lids = wants_lids(getattr(spec.args, "lids", None))
        track = track_source(source, spec.args.smooth, gaze=gaze, lids=lids)
        note = how_tracked(spec.args.smooth, source.kind, gaze, lids)
    found = track.found
    if not found.any():
        from .tracking import no_face_error

        raise no_face_error(source.path, len(found))
    if not found.all():
        warnings.warn(
            f"no whole face in {int((~found).sum())} of {len(found)} frames "
            f"({frames_named(source.names, ~found)}): skipped",
            UserWarning,
            stacklevel=2,
        )
    return source, track, note


def _build_body(spec: _Spec, *deps) -> _Result:
    from .actor import build_from_track
    from .model_file import save_model

    source, track, _ = _source_track(spec)
    model = build_from_track(source, track, spec.settings["config"], spec.settings["choice"])
    save_model(model, spec.output)
    return _finished(spec)


def _evaluate_body(spec: _Spec, *deps) -> _Result:
    from .actor import build_from_track
    from .evaluation import run_evaluation
    from .io import atomic_dir
    from .report import write_report
    from .synthesis import Synthesizer

    s = spec.settings
    source, track, note = _source_track(spec)
    model = build_from_track(source, track, s["config"], s["choice"])
    result = run_evaluation(
        source, track, Synthesizer(model, s["synthesis"]), s["evaluation"], s["animation"], note
    )
    with atomic_dir(spec.output) as tmp:
        write_report(tmp, result.report, result.per_frame, result.pictures)
    return _finished(spec)


def _synthesize_body(spec: _Spec, *deps) -> _Result:
    from .driving import check_point_count, target_from_file
    from .io import write_image

    model, synth = _synthesizer(Path(spec.input), spec.settings["synthesis"])
    points = target_from_file(spec.drive, spec.args.frame)
    check_point_count(points, model, "the target")
    image, _ = synth.synthesize(points, spec.args.mode)
    write_image(spec.output, image)
    return _finished(spec, frames=1)


def _plan_body(spec: _Spec, *deps) -> _Result:
    from .animation import plan
    from .driving import load_drive
    from .tracking import frames_named

    a = spec.args
    model, synth = _synthesizer(Path(spec.input), spec.settings["synthesis"])
    from .tracking import wants_lids

    asked = getattr(a, "lids", None)
    drive = load_drive(
        spec.drive,
        model,
        a.retarget,
        a.driver_neutral,
        a.smooth,
        lids=None if asked is None else wants_lids(asked),
        gaze=bool(model.scheme.irises),  # the model's points: with the irises when it has them
    )
    if not drive.found.all():
        warnings.warn(
            f"no whole face in {int((~drive.found).sum())} of {len(drive.found)} frames "
            f"({frames_named(drive.names, ~drive.found)}): interpolated",
            UserWarning,
            stacklevel=2,
        )
    made = plan(synth, drive.points, a.mode, spec.settings["animation"])
    return _Result(spec.row, value=(made, drive.fps), frames=made.n_frames)


def _frame_range(n_frames: int, k: int, n_chunks: int) -> range:
    return range(k * n_frames // n_chunks, (k + 1) * n_frames // n_chunks)


def _chunk_body(spec: _Spec, planned: _Result, k: int, n_chunks: int) -> _Result:
    from .animation import render
    from .io import atomic_path

    made, _ = planned.value
    frames = _frame_range(made.n_frames, k, n_chunks)
    if not frames:
        return _Result(spec.row, value=None)
    _, synth = _synthesizer(Path(spec.input), spec.settings["synthesis"])
    folder = Path(spec.chunks)
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"{k:05d}.npy"
    first = render(synth, made, frames[0])
    with atomic_path(target) as tmp:
        # Frames go straight to the file (memory stays one frame, however long the range).
        out = np.lib.format.open_memmap(tmp, "w+", np.uint8, (len(frames), *first.shape))
        out[0] = first
        for i, t in enumerate(frames[1:], 1):
            out[i] = render(synth, made, t)
        out.flush()
        del out
    return _Result(spec.row, value=str(target), frames=len(frames))


def _summary_body(spec: _Spec, planned: _Result) -> _Result:
    """The plan's frame count and rate alone (the plan itself stays on the workers)."""
    made, fps = planned.value
    return _Result(spec.row, value=fps, frames=made.n_frames, notes=planned.notes)


def _chunk_frames(paths: Sequence[str]) -> Iterator[np.ndarray]:
    for p in paths:
        yield from np.load(p, mmap_mode="r")


def _join_body(spec: _Spec, summary: _Result, *chunks: _Result) -> _Result:
    from .io import write_video

    paths = [c.value for c in chunks if c.value is not None]
    count = write_video(spec.output, _chunk_frames(paths), summary.value, preset=spec.args.preset)
    if count != summary.frames:
        raise RuntimeError(f"joined {count} frames of {summary.frames}")
    shutil.rmtree(spec.chunks, ignore_errors=True)
    return _finished(spec, frames=count, notes=summary.notes)


# The tasks Dask runs: module functions, importable by every worker.


def build_task(spec: _Spec, *deps: _Result) -> _Result:
    """Build and save a model (``facedetail build``)."""
    return _guarded(_build_body, spec, deps)


def evaluate_task(spec: _Spec, *deps: _Result) -> _Result:
    """Build a model and write its evaluation report (``facedetail evaluate``)."""
    return _guarded(_evaluate_body, spec, deps)


def synthesize_task(spec: _Spec, *deps: _Result) -> _Result:
    """Synthesize one image (``facedetail synthesize``)."""
    return _guarded(_synthesize_body, spec, deps)


def plan_task(spec: _Spec, *deps: _Result) -> _Result:
    """Read the drive and plan the animation: the part that sees the whole clip."""
    return _guarded(_plan_body, spec, deps)


def summary_task(spec: _Spec, planned: _Result) -> _Result:
    """The plan's frame count and rate, for the join and the frames bar."""
    return _guarded(_summary_body, spec, (planned,))


def chunk_task(spec: _Spec, planned: _Result, k: int, n_chunks: int) -> _Result:
    """Render frame range ``k`` of ``n_chunks`` into a temporary ``.npy`` chunk."""
    return _guarded(lambda s, p: _chunk_body(s, p, k, n_chunks), spec, (planned,))


def join_task(spec: _Spec, summary: _Result, *chunks: _Result) -> _Result:
    """Join the chunks in order into the video, atomically."""
    return _guarded(_join_body, spec, (summary, *chunks))


# --------------------------------------------------------------------------- driver side


def _fingerprint(job: Job) -> str:
    """The job's command and its inputs' sizes and times: a changed input reruns the job."""
    h = hashlib.sha256()
    args = {k: v for k, v in sorted(vars(job.args).items()) if k != "quiet"}
    h.update(json.dumps([job.kind, args], default=str, sort_keys=True).encode())
    for p in job.inputs():
        entries = sorted(p.rglob("*")) if p.is_dir() else [p]
        for e in entries:
            with contextlib.suppress(OSError):
                st = e.stat()
                h.update(f"{e}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def _load_manifest(outdir: Path) -> dict:
    path = outdir / MANIFEST
    try:
        data = json.loads(path.read_text())
        if isinstance(data, dict) and isinstance(data.get("outputs"), dict):
            return data["outputs"]
    except (OSError, ValueError):
        pass
    return {}


def _save_manifest(outdir: Path, entries: dict) -> None:
    from .io import atomic_path

    data = {"format": "facedetail-batch-manifest", "version": 1, "outputs": entries}
    with atomic_path(outdir / MANIFEST) as tmp:
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True))


def _complete(job: Job, entry: dict | None) -> bool:
    if not entry or entry.get("fingerprint") != _fingerprint(job) or not job.output.exists():
        return False
    try:
        return _digest(job.output) == (entry.get("size"), entry.get("sha256"))
    except OSError:
        return False


def _clean_temporaries(job: Job) -> None:
    """Remove what a killed task left beside the output (its temporary names only)."""
    out = job.output
    folder = out.parent
    if not folder.is_dir():
        return
    stem = re.escape(out.stem[:100])
    suffix = re.escape(out.suffix)
    part = re.compile(rf"^\.{stem}\.[0-9a-f]{{8}}\.part{suffix}(\.old)?$")
    chunks = re.compile(rf"^\.{re.escape(out.name)}\.[0-9a-f]{{8}}\.chunks$")
    for entry in folder.iterdir():
        if part.match(entry.name) or chunks.match(entry.name):
            if entry.is_dir():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    entry.unlink()


class _Progress:
    """One bar for jobs, one for frames (tqdm on stderr), or nothing."""

    def __init__(self, show: bool, n_jobs: int) -> None:
        self.bars = None
        if show:
            from tqdm import tqdm

            kw = {"file": sys.stderr, "dynamic_ncols": True, "leave": True}
            self.bars = (
                tqdm(total=n_jobs, desc="    jobs", unit="job", position=0, **kw),
                tqdm(total=0, desc="  frames", unit="frame", position=1, **kw),
            )

    def job(self) -> None:
        if self.bars:
            self.bars[0].update(1)

    def more_frames(self, n: int) -> None:
        if self.bars:
            self.bars[1].total += n
            self.bars[1].refresh()

    def frames(self, n: int) -> None:
        if self.bars:
            self.bars[1].update(n)

    def say(self, text: str) -> None:
        if self.bars:
            from tqdm import tqdm

            tqdm.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr)

    def close(self) -> None:
        if self.bars:
            for b in self.bars:
                b.close()


@contextlib.contextmanager
def _client(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """A Dask client: of a LocalCluster of processes started here, or of ``scheduler``."""
    import importlib.util
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=20)
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        with client:
            yield client
        return
    n = workers or os.cpu_count() or 1
    threads = max(1, (os.cpu_count() or 1) // n)  # numba's threads per worker: no oversubscription
    dashboard = "127.0.0.1:8787" if importlib.util.find_spec("bokeh") else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "port 8787 is in use, using another"
        cluster = LocalCluster(
            n_workers=n,
            processes=True,
            threads_per_worker=1,
            dashboard_address=dashboard,
            silence_logs=logging.ERROR,
            env={"NUMBA_NUM_THREADS": str(threads)},
        )
    with cluster, Client(cluster) as client:
        yield client


def _has_bokeh() -> bool:
    """Whether this process can serve Dask's dashboard (run on the scheduler)."""
    import importlib.util

    return importlib.util.find_spec("bokeh") is not None


def _dashboard(client, local: bool) -> str | None:
    """The dashboard's address, if there is one (a local one needs bokeh installed)."""
    import importlib.util

    if local and importlib.util.find_spec("bokeh") is None:
        return None  # the scheduler's HTTP server runs, but serves no dashboard
    if not local:
        with contextlib.suppress(Exception):  # a scheduler without facedetail cannot say
            if not client.run_on_scheduler(_has_bokeh):
                return None
    try:
        return client.dashboard_link or None
    except (KeyError, AttributeError, TypeError):
        return None


def _spec(job: Job, token: str) -> _Spec:
    out = job.output
    chunks = str(out.parent / f".{out.name}.{token}.chunks") if job.kind == "animate" else ""
    return _Spec(
        job.row,
        job.label,
        job.kind,
        str(job.input),
        str(job.output),
        str(job.drive) if job.drive else None,
        job.args,
        job.settings,
        chunks,
    )


def _submit(client, job: Job, workers: list[str], token: str) -> dict:
    """Submit one job's tasks; the futures by role.

    An animation's frame ranges are dealt out over ``workers`` in turn (a loose
    restriction: another worker takes one if its worker is gone or busy), so
    one long drive uses the whole cluster; left to itself the scheduler keeps
    every range on the worker that holds the plan.
    """
    n_chunks = CHUNKS_PER_WORKER * max(1, len(workers))
    spec = _spec(job, token)
    key = f"row{job.row}-{token}"
    opts = {"retries": RETRIES, "pure": False}
    if job.kind != "animate":
        fn = {"build": build_task, "synthesize": synthesize_task, "evaluate": evaluate_task}
        final = client.submit(fn[job.kind], spec, key=f"{job.kind}-{key}", **opts)
        return {"final": final, "chunks": [], "summary": None}
    planned = client.submit(plan_task, spec, key=f"plan-{key}", **opts)
    summary = client.submit(summary_task, spec, planned, key=f"summary-{key}", **opts)
    chunks = [
        client.submit(
            chunk_task,
            spec,
            planned,
            k,
            n_chunks,
            key=f"render-{k}-{key}",
            workers=[workers[(job.row + k) % len(workers)]] if workers else None,
            allow_other_workers=True,
            **opts,
        )
        for k in range(n_chunks)
    ]
    final = client.submit(join_task, spec, summary, *chunks, key=f"join-{key}", **opts)
    return {"final": final, "chunks": chunks, "summary": summary}


@dataclass
class _Outcome:
    status: str = "pending"
    error: str = ""
    seconds: float = 0.0
    frames: int = 0
    raised: bool = False  # failed by an exception, not a result: maybe a failed row's


def _error_text(exc: BaseException) -> str:
    from distributed import KilledWorker

    if isinstance(exc, KilledWorker):
        return "its worker died every time it was run (KilledWorker)"
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"internal error: {exc.__class__.__name__}: {text}".rstrip(": ")


def _write_results(outdir: Path, jobs: list[Job], outcomes: dict[int, _Outcome]) -> Path:
    from .io import atomic_path

    path = outdir / RESULTS
    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(RESULT_COLUMNS)
        for job in jobs:
            o = outcomes[job.row]
            w.writerow(
                [job.row, job.kind, job.output, o.status, f"{o.seconds:.2f}", o.error, o.frames]
            )
    return path


_ORDER = ("done", "skipped (complete)", "failed", "skipped", "interrupted")


def run_batch(
    jobs_csv: str | os.PathLike,
    outdir: str | os.PathLike,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> int:
    """Run every job of a jobs file on a Dask cluster; ``facedetail batch``.

    Parameters
    ----------
    jobs_csv : str or PathLike
        The jobs file (:func:`read_jobs`).
    outdir : str or PathLike
        Folder for relative outputs, ``manifest.json`` and ``results.csv``
        (created if needed).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://HOST:8786``); its workers
        must see the same paths (inputs, outputs and OUTDIR).  By default a
        LocalCluster of ``workers`` processes is started and closed here.
    workers : int, optional
        Worker processes of the LocalCluster (default: the cores).
    progress : bool
        Show a bar for jobs and one for frames.

    Returns
    -------
    int
        0 if every job succeeded (or was already complete), 1 if any failed
        or was skipped because a job it waits for failed.

    Raises
    ------
    InputError
        For a jobs file that cannot be read as one (the command exits 2), bad
        ``workers``, both ``scheduler`` and ``workers``, or an unreachable scheduler.

    Example
    -------
    >>> run_batch("jobs.csv", "out", workers=2)  # doctest: +SKIP
    0
    """
    if scheduler and workers:
        raise InputError("give --scheduler or --workers, not both")
    if workers is not None and not (isinstance(workers, int) and 1 <= workers <= 1024):
        raise InputError(f"--workers must be a whole number from 1 to 1024, got {workers!r}")
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise InputError(f"{outdir}: exists and is not a folder")
    jobs = read_jobs(jobs_csv, outdir)
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{outdir}: cannot be created ({exc.strerror})") from None
    t0 = time.perf_counter()
    by_row = {j.row: j for j in jobs}
    outcomes = {j.row: _Outcome() for j in jobs}
    manifest = _load_manifest(outdir)
    # What is complete already: a complete output whose rows it waits for are complete too.
    for job in jobs:  # file order; dependencies first is not guaranteed, so iterate to a fixpoint
        if job.error:
            outcomes[job.row] = _Outcome("failed", job.error)
    changed = True
    while changed:
        changed = False
        for job in jobs:
            o = outcomes[job.row]
            if o.status != "pending":
                continue
            if all(outcomes[d].status == "skipped (complete)" for d in job.depends) and _complete(
                job, manifest.get(str(job.output))
            ):
                outcomes[job.row] = _Outcome("skipped (complete)")
                changed = True
    _resolve_blocked(jobs, outcomes)  # rows waiting for a row that cannot run
    bar = _Progress(progress, len(jobs))
    for job in jobs:
        if outcomes[job.row].status != "pending":
            bar.job()
        if job.error:
            bar.say(f"facedetail batch: {job.error}")
    token = secrets.token_hex(4)
    try:
        pending = [j for j in jobs if outcomes[j.row].status == "pending"]
        if pending:
            with _client(scheduler, workers) as client:
                link = _dashboard(client, scheduler is None)
                if link:
                    bar.say(f"facedetail batch: Dask dashboard at {link}")
                _run_graph(client, pending, by_row, outcomes, manifest, outdir, bar, token)
    except KeyboardInterrupt:
        for o in outcomes.values():
            if o.status == "pending":
                o.status, o.error = "interrupted", "the batch was interrupted"
        raise
    finally:
        bar.close()
        _resolve_blocked(jobs, outcomes)
        for job in jobs:
            if outcomes[job.row].status not in ("skipped (complete)",):
                _clean_temporaries(job)
        results = _write_results(outdir, jobs, outcomes)
    counts: dict[str, int] = {}
    for o in outcomes.values():
        counts[o.status] = counts.get(o.status, 0) + 1
    frames = sum(o.frames for o in outcomes.values() if o.status == "done")
    dt = time.perf_counter() - t0
    names = {"skipped (complete)": "already complete"}
    parts = [
        f"{counts.get(s, 0)} {names.get(s, s)}" for s in _ORDER if counts.get(s) or s == "done"
    ]
    print(f"{results}: {len(jobs)} jobs: {', '.join(parts)}; {frames} frames in {dt:.1f} s")
    ok = all(o.status in ("done", "skipped (complete)") for o in outcomes.values())
    return 0 if ok else 1


def _resolve_blocked(jobs: list[Job], outcomes: dict[int, _Outcome]) -> None:
    """A job that erred or never ran because a job it waits for failed is skipped, saying so."""
    changed = True
    while changed:
        changed = False
        for job in jobs:
            o = outcomes[job.row]
            if not (o.status == "pending" or (o.status == "failed" and o.raised)):
                continue
            bad = [d for d in job.depends if outcomes[d].status in ("failed", "skipped")]
            if bad:
                word = "failed" if outcomes[bad[0]].status == "failed" else "was skipped"
                outcomes[job.row] = _Outcome("skipped", f"row {bad[0]} {word}")
                changed = True


def _run_graph(client, pending, by_row, outcomes, manifest, outdir, bar, token) -> None:
    """Submit every job once the rows it waits for are done; record each as it finishes.

    A job waits here, in the driver, rather than in the graph: a finished job's
    result then never has to be kept (or recomputed, when the worker holding it
    dies) for the jobs after it.  Inside a job the plan, the frame ranges and
    the join are one Dask graph.
    """
    from distributed import as_completed

    workers = sorted(client.scheduler_info(n_workers=-1).get("workers", {}))
    waiting = {j.row: j for j in _topological(pending, by_row)}
    role: dict[Any, tuple[int, str]] = {}
    running = as_completed()

    def submit_ready() -> None:
        for row, job in list(waiting.items()):
            states = [outcomes[d].status for d in job.depends]
            if all(s in ("done", "skipped (complete)") for s in states):
                del waiting[row]
                futures = _submit(client, job, workers, token)
                role[futures["final"]] = (row, "final")
                if futures["summary"] is not None:
                    role[futures["summary"]] = (row, "summary")
                for f in futures["chunks"]:
                    role[f] = (row, "chunk")
                for f in (futures["summary"], *futures["chunks"], futures["final"]):
                    if f is not None:
                        running.add(f)

    submit_ready()
    for future in running:
        row, what = role.pop(future)
        job, o = by_row[row], outcomes[row]
        r: _Result | None = future.result() if future.status == "finished" else None
        future.release()
        if what == "summary":
            if r is not None and r.ok:
                bar.more_frames(r.frames)
            continue
        if what == "chunk":
            if r is not None and r.ok:
                bar.frames(r.frames)
            continue
        bar.job()
        if r is None:
            o.status, o.error, o.raised = "failed", _error_text(future.exception()), True
        else:
            o.seconds = r.stopped - r.started
            for note in r.notes:
                bar.say(f"facedetail batch: row {row}: warning: {note}")
            if r.ok:
                o.status, o.frames = "done", r.frames
                manifest[str(job.output)] = {
                    "row": row,
                    "kind": job.kind,
                    "size": r.size,
                    "sha256": r.sha256,
                    "fingerprint": _fingerprint(job),
                }
                _save_manifest(outdir, manifest)
            else:
                o.status = "skipped" if r.skipped else "failed"
                o.error = r.error or ""
        if o.status == "failed":
            bar.say(f"facedetail batch: row {row} failed: {o.error}")
        submit_ready()


def _topological(jobs: list[Job], by_row: dict[int, Job]) -> list[Job]:
    rows = {j.row for j in jobs}
    done: set[int] = set()
    out: list[Job] = []

    def visit(job: Job) -> None:
        if job.row in done:
            return
        done.add(job.row)
        for d in job.depends:
            if d in rows:
                visit(by_row[d])
        out.append(job)

    for j in jobs:
        visit(j)
    return out
