"""The ``facedetail`` command line: parse, call the library, print.

Every command reports bad input as one line on stderr and exits with status 2
(1 for an internal error; set ``FACEDETAIL_DEBUG=1`` for its traceback).
Outputs are written to a temporary name and renamed when complete; an output
that would replace one of the command's inputs is refused.  Defaults come from
the library's settings dataclasses, so the parser and the library agree.
"""

from __future__ import annotations

import json
import os
import sys
import time
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path

from .errors import InputError
from .options import (
    animation_settings,
    build_settings,
    check_points_options,
    evaluation_config,
    parser,
    synthesis_settings,
)

__all__ = ["main"]


def _median(values):
    import numpy as np

    return np.median(values)


def _progress(quiet: bool):
    from tqdm import tqdm

    def wrap(iterable: Iterable, desc: str, total: int | None = None) -> Iterable:
        if quiet:
            return iterable
        return tqdm(
            iterable, desc=f"{desc:>8}", total=total, unit="", file=sys.stderr, dynamic_ncols=True
        )

    return wrap


def _say(message: str) -> None:
    """A notice for the user (always shown; --quiet only hides progress bars)."""
    print(f"facedetail: {message}", file=sys.stderr)


def _missing(names: Sequence[str], found, path, what: str) -> None:
    """Name the frames without a (whole) face, or refuse a clip that has none."""
    from .tracking import frames_named, no_face_error

    if not found.any():
        raise no_face_error(path, len(found))
    if not found.all():
        _say(
            f"no whole face in {int((~found).sum())} of {len(found)} frames "
            f"({frames_named(names, ~found)}): {what}"
        )


def _outputs(out, inputs: Sequence, suffixes: Sequence[str] | None, what: str) -> Path:
    """Check an output before any work (suffix, writable, not one of the inputs).

    Without ``suffixes`` the output is a folder (written whole by ``atomic_dir``).
    """
    from .io import check_output

    kind = "file" if suffixes else "dir"
    return check_output(out, [i for i in inputs if i], suffixes, what, kind)


def _gaze(args) -> bool:
    """Whether --gaze asks for the irises (its default when not given)."""
    from .tracking import wants_gaze

    return wants_gaze(getattr(args, "gaze", None))


def _lids(args) -> bool:
    """Whether --lids asks for the lids from the image (its default when not given)."""
    from .tracking import wants_lids

    return wants_lids(getattr(args, "lids", None))


def _source_track(args, source):
    """Points of every frame of ``source``: from --points, or tracked."""
    from .io import read_track
    from .tracking import align_track, how_tracked, track_source

    check_points_options(args)
    if getattr(args, "points", None):
        track = align_track(read_track(args.points), source, args.points)
        note = f"{Path(args.points).name} (as given)"
    else:
        gaze, lids = _gaze(args), _lids(args)
        track = track_source(
            source, args.smooth, progress=_progress(args.quiet), gaze=gaze, lids=lids
        )
        note = how_tracked(args.smooth, source.kind, gaze, lids)
    return track, note


def cmd_track(args) -> int:
    from .io import open_source, write_points
    from .tracking import check_smooth

    out = _outputs(args.output, [args.input], (".npz", ".csv", ".json"), "track file")
    if _gaze(args):
        from .io import check_points_suffix
        from .tracking import IrisTracker

        check_points_suffix(out, IrisTracker.scheme_name, IrisTracker.n_points)
    t0 = time.perf_counter()
    source = open_source(args.input)
    smooth = check_smooth(args.smooth, source.kind)
    track, _ = _source_track(args, source)
    _missing(source.names, track.found, source.path, "their points are NaN in the track")
    write_points(out, track)
    dt = time.perf_counter() - t0
    print(
        f"{out}: {len(track.found)} frames, {int(track.found.sum())} with a face, "
        f"{track.n_points} points each ({track.scheme})"
        + (f", stabilized along optical flow (--smooth {smooth:g})" if smooth else "")
        + f"; tracked in {dt:.1f} s ({len(track.found) / dt:.0f} frames/s)"
    )
    return 0


def cmd_build(args) -> int:
    from .actor import build_from_track
    from .io import open_source
    from .model_file import save_model

    out = _outputs(args.output, [args.input, args.points], (".fdm",), "model file")
    config, choice = build_settings(args)
    t0 = time.perf_counter()
    source = open_source(args.input)
    track, _ = _source_track(args, source)
    t_track = time.perf_counter() - t0
    _missing(source.names, track.found, source.path, "skipped")
    model = build_from_track(source, track, config, choice, progress=_progress(args.quiet))
    model.timings = {"track": t_track, **model.timings}
    t1 = time.perf_counter()
    save_model(model, out)
    model.timings["save"] = time.perf_counter() - t1
    stages = ", ".join(f"{k} {v:.1f}" for k, v in model.timings.items())
    print(
        f"{out}: {model.n_prototypes} prototypes, {model.n_regions} regions, "
        f"{model.scheme.n_points} control points, canvas {model.box[2]}x{model.box[3]}; "
        f"built in {time.perf_counter() - t0:.1f} s ({stages})"
    )
    return 0


def cmd_inspect(args) -> int:
    from .figures import reference_picture, texture_figures, write_inspection
    from .io import atomic_dir
    from .model_file import load_model

    out = _outputs(args.output, [args.model], None, "inspection")
    model = load_model(args.model)
    extra = {}
    figure = reference_picture(model)
    if figure is not None:
        extra["reference.png"] = figure
    else:
        _say(f"source {model.source} not readable or changed: reference.png skipped")
    texture = texture_figures(model)
    if texture is not None:
        extra.update(texture)
    else:
        _say(f"source {model.source} not readable or changed: texture_*.png/.gif skipped")
    with atomic_dir(out) as tmp:
        paths = write_inspection(model, tmp, extra)
        (tmp / "summary.json").write_text(json.dumps(model.summary(), indent=2))
    summary = model.summary()["config"] | {
        "prototypes": model.n_prototypes,
        "regions": model.n_regions,
    }
    print(json.dumps(summary))
    for p in [*paths, Path("summary.json")]:
        print(out / Path(p).name)
    return 0


def cmd_synthesize(args) -> int:
    from .driving import check_point_count, target_from_file
    from .evaluation import pose_normalized
    from .io import open_source, write_image
    from .model_file import load_model
    from .synthesis import Synthesizer
    from .tracking import track_around

    out = _outputs(
        args.output,
        [args.model, args.points, args.source],
        (".png", ".jpg", ".jpeg"),
        "output image",
    )
    settings = synthesis_settings(args)
    if bool(args.points) == bool(args.source):
        raise InputError("give the target points with --points FILE or --from VIDEO")
    if args.compare and not args.source:
        raise InputError("--compare needs --from VIDEO: with --points there is no real frame")
    if args.points and args.smooth is not None:
        raise InputError("--smooth applies to dlib's tracking of --from, not to --points")
    if args.points and args.lids is not None:
        raise InputError("--lids applies to dlib's tracking of --from, not to --points")
    model = load_model(args.model)
    real = None
    if args.points:
        points = target_from_file(args.points, args.frame, model)
    else:
        source = open_source(args.source)
        gaze = bool(model.scheme.irises)  # the model's scheme says which points to track
        points, real = track_around(
            source, args.frame or 0, args.smooth, gaze=gaze, lids=_lids(args)
        )
        check_point_count(points, model, str(args.source))
    t0 = time.perf_counter()
    image, sel = Synthesizer(model, settings).synthesize(points, args.mode)
    dt = time.perf_counter() - t0
    compare = args.compare and real is not None
    if compare:
        import numpy as np

        image = np.concatenate([pose_normalized(model, real, points), image], axis=1)
    write_image(out, image)
    modes = {m: sel.modes.count(m) for m in dict.fromkeys(sel.modes)}
    print(
        f"{out}: mode {args.mode} ({', '.join(f'{v} {k}' for k, v in modes.items())} "
        f"regions), largest weight per region {float(_median(sel.weights.max(1))):.2f} "
        f"(median), points missed by {sel.residual.mean():.2f} px RMS; {dt * 1e3:.0f} ms"
        + ("; left: the real frame, right: synthesized" if compare else "")
    )
    return 0


def cmd_animate(args) -> int:
    from .animation import plan
    from .driving import check_side_by_side, load_drive, render_drive
    from .io import atomic_dir, write_video
    from .model_file import load_model
    from .synthesis import Synthesizer

    out = _outputs(args.output, [args.model, args.drive], (".mp4", ".mov", ".mkv"), "output video")
    # The frames folder must not hold or be the video either (checked now, not after the work).
    frames_dir = (
        _outputs(args.frames_dir, [args.model, args.drive, out], None, "frames")
        if args.frames_dir
        else None
    )
    settings, anim = synthesis_settings(args), animation_settings(args)
    if args.side_by_side:
        check_side_by_side(args.drive)
    model = load_model(args.model)
    drive = load_drive(
        args.drive,
        model,
        args.retarget,
        args.driver_neutral,
        args.smooth,
        progress=_progress(args.quiet),
        pose=args.pose,
        start=args.start,
        end=args.end,
        lids=None if args.lids is None else _lids(args),
        gaze=bool(model.scheme.irises),  # a driving video: with the irises the model has
    )
    _missing(drive.names, drive.found, args.drive, "interpolated")
    synth = Synthesizer(model, settings)
    t0 = time.perf_counter()
    made = plan(synth, drive.points, args.mode, anim, _progress(args.quiet), drive.span)
    frames = render_drive(synth, made, drive, args.side_by_side, progress=_progress(args.quiet))
    if frames_dir is None:
        count = write_video(out, frames, drive.fps, audio=drive.audio, preset=args.preset)
    else:
        with atomic_dir(frames_dir) as tmp:
            frames = _also_png(frames, tmp)
            count = write_video(out, frames, drive.fps, audio=drive.audio, preset=args.preset)
    dt = time.perf_counter() - t0
    print(
        f"{out}: {count} frames at {drive.fps:g} fps, mode {args.mode}, lambda {anim.lam:g}, "
        f"retargeted: {'yes' if drive.retargeted else 'no'}, pose {args.pose}"
        + (", with the drive's sound" if drive.audio else "")
        + f"; {dt:.1f} s ({1e3 * dt / count:.0f} ms per frame, weights and encoding included)"
    )
    return 0


def _also_png(frames, folder: Path):
    """Pass frames through, writing each as a PNG into ``folder`` too."""
    from .io import write_image

    for i, frame in enumerate(frames):
        write_image(folder / f"frame_{i:05d}.png", frame)
        yield frame


def cmd_evaluate(args) -> int:
    from .actor import build_from_track
    from .evaluation import METRICS, run_evaluation
    from .io import atomic_dir, open_source
    from .report import write_report
    from .synthesis import Synthesizer

    out = _outputs(args.output, [args.input, args.points], None, "report")
    config = evaluation_config(args)
    build, choice = build_settings(args)
    settings, anim = synthesis_settings(args), animation_settings(args)
    source = open_source(args.input)
    track, note = _source_track(args, source)
    _missing(source.names, track.found, source.path, "not evaluated")
    model = build_from_track(source, track, build, choice, progress=_progress(args.quiet))
    result = run_evaluation(
        source,
        track,
        Synthesizer(model, settings),
        config,
        anim,
        note,
        progress=_progress(args.quiet),
    )
    with atomic_dir(out) as tmp:
        written = [
            out / p.name
            for p in write_report(tmp, result.report, result.per_frame, result.pictures)
        ]
    report, summary = result.report, result.report["modes"]
    print(
        f"{report['frames_evaluated']} held-out frames of {report['clip']}, "
        f"{model.n_prototypes} prototypes, {model.n_regions} regions, {report['seconds']} s; means:"
    )
    print(f"{'mode':<15}" + "".join(f"{c:>12}" for c in METRICS))
    for mode in config.modes:
        row = summary[mode]
        print(
            f"{mode:<15}"
            + "".join(f"{row[c]['mean']:>12.3f}" if c in row else f"{'':>12}" for c in METRICS)
        )
    for path in written:
        print(path)
    return 0


def cmd_demo(args) -> int:
    """The whole job on the synthetic actor: no data needed."""
    from .synthetic import MAX_FRAMES, MAX_SIZE, MIN_FRAMES, MIN_SIZE, write_demo_inputs

    if not (MIN_SIZE <= args.size <= MAX_SIZE and MIN_FRAMES <= args.frames <= MAX_FRAMES):
        raise InputError(
            f"demo needs --size from {MIN_SIZE} to {MAX_SIZE} and --frames from {MIN_FRAMES} "
            f"to {MAX_FRAMES}"
        )
    from .io import OUTPUT_MARKER

    out = Path(args.output)
    _outputs(out, [], None, "demo")  # a writable folder, empty or facedetail's own
    _outputs(out / "actor.fdm", [], (".fdm",), "demo model")
    out.mkdir(parents=True, exist_ok=True)
    (out / OUTPUT_MARKER).write_text("written by facedetail demo: may be replaced by it\n")
    t0 = time.perf_counter()
    print(
        f"facedetail demo: a synthetic actor ({args.frames} frames, {args.size} px), "
        "then build, inspect, evaluate and animate with the real commands",
        flush=True,
    )
    clip, track, drive = write_demo_inputs(out, args.frames, args.size)
    quiet = ["-q"] if args.quiet else []
    model = out / "actor.fdm"
    steps = [
        ["build", clip, "-o", model, "--points", track, "--prototypes", "12", *quiet],
        ["inspect", model, "-o", out / "inspect", *quiet],
        [
            "evaluate",
            clip,
            "--points",
            track,
            "--prototypes",
            "12",
            "--max-frames",
            "16",
            "-o",
            out / "evaluation",
            *quiet,
        ],
        ["animate", model, "--drive", drive, "-o", out / "animation.mp4", *quiet],
    ]
    for step in steps:
        print(f"\n$ facedetail {' '.join(str(a) for a in step)}", flush=True)
        code = main([str(a) for a in step])
        if code:
            return code
    print(
        f"\nfacedetail demo: done in {time.perf_counter() - t0:.0f} s. Look at:\n"
        f"  {out / 'inspect'}/regions.png, prototypes.png, pyramid.png  (the actor model)\n"
        f"  {out / 'evaluation'}/report.md, side_by_side_median.png  (against the truth)\n"
        f"  {out / 'animation.mp4'}  (driven by a second synthetic performance)\n"
        "The synthetic actor checks the machinery; the real clips are the measure."
    )
    return 0


def cmd_batch(args) -> int:
    from .batch import run_batch

    return run_batch(args.jobs, args.output, args.scheduler, args.workers, progress=not args.quiet)


def cmd_studio(args) -> int:
    from .studio import serve

    serve(args.model, host=args.host, port=args.port, open_browser=args.open)
    return 0


_RUN = {
    "track": cmd_track,
    "build": cmd_build,
    "inspect": cmd_inspect,
    "synthesize": cmd_synthesize,
    "animate": cmd_animate,
    "evaluate": cmd_evaluate,
    "batch": cmd_batch,
    "demo": cmd_demo,
    "studio": cmd_studio,
}


# The commands that read a model and then synthesize from it.
_READS_A_MODEL = frozenset({"synthesize", "animate", "evaluate", "studio"})


def _notice(message, category, filename, lineno, file=None, line=None) -> None:
    _say(f"warning: {message}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``facedetail`` command."""
    try:
        # Inside the try: building the parser imports numba and OpenCV, which takes seconds,
        # and a Ctrl-C then is one line too.
        from .io import terminate_on_signals

        args = parser().parse_args(argv)
        if args.command in _READS_A_MODEL:  # numba's set-up while the model is read
            from .synthesis import start_warm_up

            start_warm_up()
        with warnings.catch_warnings(), terminate_on_signals():
            warnings.showwarning = _notice  # restored by catch_warnings on the way out
            if not os.environ.get("FACEDETAIL_DEBUG"):
                warnings.simplefilter("ignore", RuntimeWarning)  # raw numpy noise
            return int(_RUN[args.command](args) or 0)
    except InputError as exc:
        print(f"facedetail: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # stdout closed early (`| head`): the outputs are complete
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM/SIGHUP as io.Terminated
        reason = str(exc) or "interrupted"
        print(f"facedetail: {reason}; nothing half-written left", file=sys.stderr)
        return getattr(exc, "exit_code", 130)
    except Exception as exc:
        if os.environ.get("FACEDETAIL_DEBUG"):
            raise
        print(
            f"facedetail: internal error: {exc.__class__.__name__}: {exc} "
            "(FACEDETAIL_DEBUG=1 shows the traceback)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
