"""The ``facedetail`` command line.

Every command reports bad input as one line on stderr and exits with status 2
(1 for an internal error; set ``FACEDETAIL_DEBUG=1`` for its traceback).
Outputs are written to a temporary name and renamed when complete.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from . import __version__
from .errors import InputError

__all__ = ["main"]


def _progress(quiet: bool):
    from tqdm import tqdm

    def wrap(iterable: Iterable, desc: str, total: int | None = None) -> Iterable:
        if quiet:
            return iterable
        return tqdm(
            iterable,
            desc=f"{desc:>8}",
            total=total,
            unit="",
            leave=True,
            file=sys.stderr,
            dynamic_ncols=True,
        )

    return wrap


def _say(message: str) -> None:
    """A notice for the user (always shown; --quiet only hides progress bars)."""
    print(f"facedetail: {message}", file=sys.stderr)


def _frame_list(text: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise InputError("--frames needs a comma-separated list of frames")
    return items


def _resolve_frame(source, item: str) -> int:
    """A frame given by index or by file name."""
    if item.lstrip("-").isdigit():
        i = int(item)
        if not 0 <= i < len(source):
            raise InputError(f"frame {i} is out of range: the input has {len(source)} frames")
        return i
    if item in source.names:
        return source.names.index(item)
    raise InputError(f"no frame or image named {item!r} in {source.path}")


def _describe(names: Sequence[str], limit: int = 8) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f", ... ({len(names) - limit} more)" if len(names) > limit else "")


def _track_source(args: argparse.Namespace, source):
    """Control points for every frame of ``source``: from --points or tracked by dlib."""
    from .io import Track, read_track
    from .tracking import track_frames

    if getattr(args, "points", None):
        if getattr(args, "smooth", None) is not None:
            raise InputError("--smooth applies to dlib's tracking, not to the points of --points")
        track = read_track(args.points)
        points = np.full((len(source), track.n_points, 2), np.nan)
        found = np.zeros(len(source), bool)
        frames = np.asarray(track.frames)
        if frames.min() < 0 or frames.max() >= len(source):
            raise InputError(
                f"{args.points}: frame {int(frames.max())} is out of range: "
                f"{source.path} has {len(source)} frames"
            )
        points[frames] = np.where(track.found[:, None, None], track.points, np.nan)
        found[frames] = track.found
        return Track(points, found, source.fps, source.size, str(source.path), track.stable)
    smooth = _smooth_strength(args, source)
    wrap = _progress(args.quiet)
    points, found = track_frames(wrap(source.iter_frames(), "track", len(source)), smooth=smooth)
    return Track(points, found, source.fps, source.size, str(source.path))


def _smooth_strength(args: argparse.Namespace, source) -> float:
    """--smooth, checked; by default DEFAULT_SMOOTH for a video, 0 (off) for an image folder."""
    from .tracking import DEFAULT_SMOOTH

    strength = getattr(args, "smooth", None)
    if strength is None:
        return DEFAULT_SMOOTH if source.kind == "video" else 0.0
    if not (np.isfinite(strength) and strength >= 0):
        raise InputError(f"--smooth must be a number >= 0, got {strength}")
    return float(strength)


def _report_missing(source, found: np.ndarray, what: str) -> None:
    missing = [source.names[i] for i in np.flatnonzero(~found)]
    if len(missing) == len(found):
        raise InputError(f"{source.path}: no face found in any of its {len(found)} frames")
    if missing:
        _say(f"no face in {len(missing)} of {len(found)} frames ({_describe(missing)}): {what}")


def cmd_track(args: argparse.Namespace) -> int:
    from .io import open_source, write_track

    out = Path(args.output)
    if out.suffix.lower() not in (".npz", ".csv", ".json"):
        raise InputError(f"{out}: the track file must end in .npz, .csv or .json")
    t0 = time.perf_counter()
    source = open_source(args.input)
    track = _track_source(args, source)
    _report_missing(source, track.found, "their points are NaN in the track")
    if out.suffix.lower() == ".npz":
        write_track(out, track)
    else:
        _write_points_text(out, track)
    dt = time.perf_counter() - t0
    smooth = _smooth_strength(args, source)
    print(
        f"{out}: {len(track.found)} frames, {int(track.found.sum())} with a face, "
        f"{track.n_points} points each"
        + (f", stabilized along optical flow (--smooth {smooth:g})" if smooth else "")
        + f"; tracked in {dt:.1f} s ({len(track.found) / dt:.0f} frames/s)"
    )
    return 0


def _write_points_text(out: Path, track) -> None:
    from .io import atomic_path

    rows = np.flatnonzero(track.found)
    with atomic_path(out) as tmp:
        if out.suffix.lower() == ".json":
            doc = {
                "frames": rows.tolist(),
                "fps": track.fps,
                "points": np.round(track.points[rows], 3).tolist(),
            }
            tmp.write_text(json.dumps(doc))
        else:
            header = "frame," + ",".join(f"x{i},y{i}" for i in range(track.n_points))
            data = np.column_stack([rows, track.points[rows].reshape(len(rows), -1)])
            np.savetxt(
                tmp,
                data,
                delimiter=",",
                header=header,
                comments="",
                fmt=["%d"] + ["%.3f"] * (data.shape[1] - 1),
            )


def _build_config(args: argparse.Namespace):
    from .actor import BuildConfig

    return BuildConfig(
        grid=args.grid,
        levels=args.levels,
        reference=args.reference,
        tone=args.tone,
        correlation=args.correlation,
        k1=args.k1,
        k2=args.k2,
        max_regions=args.max_regions,
    )


def _model_from(args: argparse.Namespace, source, track, config):
    """Choose the prototypes (neutral first) and build the model: build's steps 2-7."""
    from .actor import build_actor_model
    from .landmarks import scheme_for
    from .prototypes import select_prototypes

    try:
        scheme = scheme_for(track.n_points, track.stable)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    found = track.found
    if getattr(args, "neutral", None) is not None:
        neutral = _resolve_frame(source, args.neutral)
        if not found[neutral]:
            raise InputError(f"the neutral frame {source.names[neutral]} has no face")
    else:
        neutral = int(np.flatnonzero(found)[0])
    if getattr(args, "frames", None):
        chosen = [_resolve_frame(source, f) for f in _frame_list(args.frames)]
        if args.neutral is not None:
            chosen = [neutral, *[c for c in chosen if c != neutral]]
        dupes = sorted({source.names[c] for c in chosen if chosen.count(c) > 1})
        if dupes:
            raise InputError(f"--frames lists {', '.join(dupes)} more than once")
        if len(chosen) < 3:
            raise InputError(f"need at least 3 prototypes, got {len(chosen)} in --frames")
        faceless = [source.names[c] for c in chosen if not found[c]]
        if faceless:
            raise InputError(f"no face in the listed prototype(s) {_describe(faceless)}")
    else:
        chosen = select_prototypes(track.points, scheme.stable, args.prototypes, neutral, found)
    if len(chosen) < 3:
        raise InputError(
            f"only {len(chosen)} distinct prototype(s) could be chosen from "
            f"{int(found.sum())} frames with a face: need at least 3"
        )
    frames = source.read(chosen)
    return build_actor_model(
        frames,
        track.points[chosen],
        scheme,
        config,
        names=[source.names[c] for c in chosen],
        frame_indices=chosen,
        source=str(source.path),
        progress=_progress(args.quiet),
    )


def cmd_build(args: argparse.Namespace) -> int:
    from .io import open_source
    from .model_file import save_model

    out = Path(args.output)
    config = _build_config(args)
    config.validate()
    if not args.frames and args.prototypes < 3:
        raise InputError(f"need at least 3 prototypes, got --prototypes {args.prototypes}")
    t0 = time.perf_counter()
    source = open_source(args.input)
    track = _track_source(args, source)
    t_track = time.perf_counter() - t0
    _report_missing(source, track.found, "skipped")
    model = _model_from(args, source, track, config)
    model.timings = {"track": t_track, **model.timings}
    t1 = time.perf_counter()
    save_model(model, out)
    model.timings["save"] = time.perf_counter() - t1
    total = time.perf_counter() - t0
    stages = ", ".join(f"{k} {v:.1f}" for k, v in model.timings.items())
    print(
        f"{out}: {model.n_prototypes} prototypes, {model.n_regions} regions, "
        f"{model.scheme.n_points} control points, canvas {model.box[2]}x{model.box[3]}; "
        f"built in {total:.1f} s ({stages})"
    )
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    from .figures import write_inspection
    from .model_file import load_model

    model = load_model(args.model)
    extra = {}
    ref_fig = _reference_picture(model)
    if ref_fig is not None:
        extra["reference.png"] = ref_fig
    else:
        _say(f"source {model.source} not readable: reference.png skipped")
    paths = write_inspection(model, args.output, extra)
    summary = Path(args.output) / "summary.json"
    from .io import atomic_path

    with atomic_path(summary) as tmp:
        tmp.write_text(json.dumps(model.summary(), indent=2))
    print(
        json.dumps(
            model.summary()["config"]
            | {"prototypes": model.n_prototypes, "regions": model.n_regions}
        )
    )
    for p in [*paths, summary]:
        print(p)
    return 0


def _reference_picture(model):
    """The most open-mouth prototype warped onto the neutral's shape, if the source is there."""
    from .alignment import warp_to_reference
    from .figures import reference_figure
    from .io import open_source

    try:
        source = open_source(model.source)
    except InputError:
        return None
    pts = model.canvas_points
    if model.scheme.name == "dlib68":
        opening = np.linalg.norm(pts[:, 66] - pts[:, 62], axis=-1)
    else:
        opening = np.linalg.norm(pts - pts[0], axis=-1).mean(axis=-1)
    index = int(np.argmax(opening))
    if index == 0 or model.prototype_frames[index] >= len(source):
        return None
    frame = source.read([model.prototype_frames[index]])[0]
    image, _ = warp_to_reference(
        frame,
        pts[index],
        pts[0],
        model.segments,
        model.similarities[index],
        model.box,
        model.config.warp,
        model.config.interpolation,
    )
    return reference_figure(model, image, index)


def _target_points(args: argparse.Namespace, model):
    """Target control points (and the real frame, if any) for ``synthesize``."""
    from .io import open_source, read_track
    from .tracking import LandmarkTracker, track_frames

    if bool(args.points) == bool(args.source):
        raise InputError("give the target points with --points FILE or --from VIDEO")
    if args.points:
        if args.smooth is not None:
            raise InputError("--smooth applies to dlib's tracking of --from, not to --points")
        track = read_track(args.points)
        rows = np.flatnonzero(track.found)
        if args.frame is None:
            if len(rows) != 1:
                raise InputError(
                    f"{args.points} holds {len(rows)} frames: choose one with --frame N"
                )
            row = rows[0]
        else:
            hits = np.flatnonzero((np.asarray(track.frames) == args.frame) & track.found)
            if not hits.size:
                raise InputError(f"{args.points}: no points for frame {args.frame}")
            row = hits[0]
        return track.points[row], None
    source = open_source(args.source)
    index = 0 if args.frame is None else args.frame
    if not 0 <= index < len(source):
        raise InputError(f"frame {index} is out of range: {source.path} has {len(source)} frames")
    smooth = _smooth_strength(args, source)
    # Stabilizing needs the neighbours: track the frames within 7 of the chosen one.
    lo, hi = (max(0, index - 7), min(len(source), index + 8)) if smooth else (index, index + 1)
    frames = source.read(list(range(lo, hi)))
    points, found = track_frames(frames, LandmarkTracker(), smooth=smooth)
    if not found[index - lo]:
        raise InputError(f"{source.path}: no face in frame {index}")
    return points[index - lo], frames[index - lo]


def _check_against_model(points: np.ndarray, model, what: str) -> None:
    if points.shape[-2] != model.scheme.n_points:
        raise InputError(
            f"{what} has {points.shape[-2]} control points per frame, the model "
            f"{model.scheme.n_points}"
        )


def _synthesizer(args: argparse.Namespace, model):
    from .synthesis import Synthesizer

    if not 0.0 <= args.auto_threshold <= 1.0:
        raise InputError(f"--auto-threshold must be in [0, 1], got {args.auto_threshold}")
    if args.min_points is not None and args.min_points < 1:
        raise InputError(f"--min-points must be at least 1, got {args.min_points}")
    return Synthesizer(
        model,
        auto_threshold=args.auto_threshold,
        warp_step=args.warp_step,
        min_points=args.min_points,
    )


def _warnings_to_notices():
    """Show library warnings (clamped weights) as one-line notices."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        _say(f"warning: {message}")

    warnings.showwarning = show


def cmd_synthesize(args: argparse.Namespace) -> int:
    from .evaluation import pose_normalized
    from .io import atomic_path
    from .model_file import load_model

    out = Path(args.output)
    if out.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise InputError(f"{out}: the output image must end in .png or .jpg")
    model = load_model(args.model)
    points, real = _target_points(args, model)
    _check_against_model(points, model, "the target")
    _warnings_to_notices()
    synth = _synthesizer(args, model)
    t0 = time.perf_counter()
    try:
        image, sel = synth.synthesize(points, args.mode)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    dt = time.perf_counter() - t0
    if args.compare and real is not None:
        image = np.concatenate([pose_normalized(model, real, points), image], axis=1)
    import imageio.v3 as iio

    with atomic_path(out) as tmp:
        iio.imwrite(tmp, image, extension=out.suffix)
    modes = {m: sel.modes.count(m) for m in dict.fromkeys(sel.modes)}
    print(
        f"{out}: mode {args.mode} ({', '.join(f'{v} {k}' for k, v in modes.items())} "
        f"regions), largest weight per region {np.median(sel.weights.max(1)):.2f} "
        f"(median), points missed by {sel.residual.mean():.2f} px RMS; {dt * 1e3:.0f} ms"
        + (
            "; left: the real frame, right: synthesized"
            if args.compare and real is not None
            else ""
        )
    )
    return 0


def _drive_points(args: argparse.Namespace, model):
    """Control points of the driving performance, interpolated where no face was found."""
    from .io import open_source, read_track
    from .tracking import interpolate_missing, track_frames

    drive = Path(args.drive)
    if drive.suffix.lower() in (".npz", ".csv", ".json"):
        track = read_track(drive)
        points, found, fps = track.points, track.found, track.fps
        names = [f"row {i}" for i in range(len(points))]
        own = drive.suffix.lower() == ".npz" and _same_file(track.source, model.source)
        own = own or drive.suffix.lower() != ".npz"  # a marker file is the actor's own motion
        if args.smooth is not None:
            raise InputError(
                "--smooth applies to dlib's tracking of a driving video, not to "
                f"the points of {drive.name}"
            )
    else:
        source = open_source(drive)
        smooth = _smooth_strength(args, source)
        points, found = track_frames(
            _progress(args.quiet)(source.iter_frames(), "track", len(source)), smooth=smooth
        )
        fps, names = source.fps, source.names
        own = _same_file(str(source.path), model.source)
    _check_against_model(points, model, str(drive))
    missing = int((~found).sum())
    if missing == len(found):
        raise InputError(f"{drive}: no face found in any of its {len(found)} frames")
    if missing:
        bad = [names[i] for i in np.flatnonzero(~found)]
        _say(f"no face in {missing} of {len(found)} frames ({_describe(bad)}): interpolated")
        points = interpolate_missing(points, found)
    return points, fps, own


def _same_file(a: str, b: str) -> bool:
    try:
        return Path(a).resolve() == Path(b).resolve()
    except OSError:
        return False


def _check_animation_options(args: argparse.Namespace) -> None:
    """--lambda, --hold and --fade (animate's, and evaluate's for the flicker animation)."""
    if args.lam < 0:
        raise InputError(f"--lambda must not be negative, got {args.lam}")
    if args.hold < 1 or args.fade < 0:
        raise InputError("--hold must be at least 1 and --fade not negative")


def cmd_animate(args: argparse.Namespace) -> int:
    from .animation import animate, retarget
    from .io import atomic_path, write_video
    from .model_file import load_model

    out = Path(args.output)
    if out.suffix.lower() not in (".mp4", ".mov", ".mkv"):
        raise InputError(f"{out}: the output video must end in .mp4, .mov or .mkv")
    _check_animation_options(args)
    model = load_model(args.model)
    points, fps, own = _drive_points(args, model)
    do_retarget = {"yes": True, "no": False, "auto": not own}[args.retarget]
    if do_retarget:
        points = retarget(points, args.driver_neutral, model.points[0], model.scheme)
    _warnings_to_notices()
    synth = _synthesizer(args, model)
    frames_dir = Path(args.frames_dir) if args.frames_dir else None
    t0 = time.perf_counter()
    frames = animate(
        synth, points, args.mode, args.lam, args.hold, args.fade, progress=_progress(args.quiet)
    )

    def frames_out():
        import imageio.v3 as iio

        for i, frame in enumerate(frames):
            if frames_dir is not None:
                with atomic_path(frames_dir / f"frame_{i:05d}.png") as tmp:
                    iio.imwrite(tmp, frame, extension=".png")
            yield frame

    count = write_video(out, frames_out(), fps or 30.0)
    dt = time.perf_counter() - t0
    print(
        f"{out}: {count} frames at {fps:g} fps, mode {args.mode}, lambda {args.lam:g}, "
        f"retargeted: {'yes' if do_retarget else 'no'}; {dt:.1f} s "
        f"({1e3 * dt / count:.0f} ms per frame, weights and encoding included)"
    )
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    import warnings

    from .evaluation import (
        EVAL_MODES,
        METRICS,
        Evaluator,
        held_out_frames,
        summarize,
        worst_index,
    )
    from .io import open_source
    from .report import side_by_side, write_report
    from .synthesis import ClampWarning

    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    unknown = [m for m in modes if m not in EVAL_MODES]
    if unknown or not modes:
        raise InputError(
            f"unknown mode(s) {', '.join(unknown) or '(none)'}: choose from {', '.join(EVAL_MODES)}"
        )
    if args.prototypes < 3:
        raise InputError(f"need at least 3 prototypes, got --prototypes {args.prototypes}")
    _check_animation_options(args)
    config = _build_config(args)
    config.validate()
    t0 = time.perf_counter()
    source = open_source(args.input)
    track = _track_source(args, source)
    _report_missing(source, track.found, "not evaluated")
    model = _model_from(args, source, track, config)
    frames_idx = held_out_frames(
        len(source), model.prototype_frames, track.found, args.min_gap, args.max_frames
    )
    if not frames_idx:
        raise InputError(
            f"no frame is {args.min_gap} frames away from every prototype: "
            "use fewer --prototypes or a smaller --min-gap"
        )
    _warnings_to_notices()
    warnings.simplefilter("ignore", ClampWarning)  # held-out frames are the actor's own
    synth = _synthesizer(args, model)
    ev = Evaluator(model, synth)
    real = source.read(frames_idx)
    points = track.points[frames_idx]
    posed = [ev.pose_normalized(f, p) for f, p in zip(real, points, strict=True)]
    truths = [ev.truth(q, p) for q, p in zip(posed, points, strict=True)]
    per_frame: dict[str, dict[str, list[float]]] = {m: {} for m in modes}
    wrap = _progress(args.quiet)
    for k in wrap(range(len(frames_idx)), "evaluate"):
        for mode in modes:
            values = ev.compare(ev.synthesize(mode, real[k], points[k]), truths[k])
            for metric, v in values.items():
                per_frame[mode].setdefault(metric, []).append(v)
    summary = {
        m: {metric: summarize(v, metric) for metric, v in per_frame[m].items()} for m in modes
    }
    sweep = (
        _auto_sweep(synth, ev, points, truths, args, per_frame["auto"]) if "auto" in modes else {}
    )
    if not args.no_flicker:
        all_idx = [i for i in range(len(source)) if track.found[i]]
        clip = source.read(all_idx)
        clip_points = track.points[all_idx]
        real_change = ev.high_band_change(
            ev.pose_normalized(f, p) for f, p in zip(clip, clip_points, strict=True)
        )
        for mode in wrap(modes, "flicker"):
            frames = ev.animation(mode, clip, clip_points, args.lam, args.hold, args.fade)
            value = ev.flicker(frames, real_change)
            summary[mode]["flicker"] = {"mean": value, "median": value, "worst": value}
    # Side-by-sides of the median and the worst frame by SSIM (of auto, or the first mode).
    rank = np.array(per_frame["auto" if "auto" in modes else modes[0]]["ssim"])
    picks = {"median": int(np.argsort(rank)[len(rank) // 2]), "worst": worst_index(rank, "ssim")}
    shown = [m for m in ("blend", "regional_blend", "enhance", "stats") if m in modes]
    x0, y0, bw, bh = model.box
    pictures = {}
    for label, k in picks.items():
        imgs = {f"real, frame {frames_idx[k]}": posed[k][y0 : y0 + bh, x0 : x0 + bw]}
        for mode in shown:
            imgs[mode] = ev.synthesize(mode, real[k], points[k])[y0 : y0 + bh, x0 : x0 + bw]
        pictures[f"side_by_side_{label}.png"] = side_by_side(imgs, _zooms(model, points[k]))
    report = {
        "clip": source.path.name if source.kind == "video" else str(source.path),
        "frames_evaluated": len(frames_idx),
        "frames": frames_idx,
        "sampled": args.max_frames is not None and len(frames_idx) == args.max_frames,
        "min_gap": args.min_gap,
        "prototypes": model.n_prototypes,
        "prototype_frames": model.prototype_frames,
        "regions": model.n_regions,
        "geometry": "both in the neutral frame's head position; luminance inside the face "
        "mask of the frame's own geometry",
        "settings": {
            "points": (
                f"{Path(args.points).name} (as given)"
                if args.points
                else "dlib, stabilized along optical flow "
                f"(--smooth {_smooth_strength(args, source):g})"
            ),
            "auto_threshold": args.auto_threshold,
            "warp_step": args.warp_step,
            "min_points": synth.min_points,
            "lambda": args.lam,
            "hold": args.hold,
            "fade": args.fade,
            "stats_group": synth.stats_group,
        },
        "modes": summary,
        "auto_threshold_sweep": sweep,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    written = write_report(args.output, report, per_frame, pictures)
    print(
        f"{len(frames_idx)} held-out frames of {report['clip']}, {model.n_prototypes} "
        f"prototypes, {model.n_regions} regions, {report['seconds']} s; means:"
    )
    print(f"{'mode':<15}" + "".join(f"{c:>12}" for c in METRICS))
    for mode in modes:
        row = summary[mode]
        print(
            f"{mode:<15}"
            + "".join(f"{row[c]['mean']:>12.3f}" if c in row else f"{'':>12}" for c in METRICS)
        )
    for path in written:
        print(path)
    return 0


def _auto_sweep(synth, ev, points, truths, args, measured: dict) -> dict:
    """auto at three thresholds: the share of enhance regions and the main metrics.

    The share follows from the weights alone; at the threshold the main pass
    used, its metrics (``measured``, per frame) are reused rather than redone.
    """
    largest = np.stack([synth.weights(synth.canvas_points(p))[0].max(axis=1) for p in points])
    keys = ("ssim", "detail", "detail_corr")
    sweep = {}
    for threshold in (0.4, 0.6, 0.8):
        if threshold == args.auto_threshold:
            means = {m: float(np.mean(measured[m])) for m in keys}
        else:
            synth.auto_threshold = threshold
            acc = [
                ev.compare(synth.synthesize(p, "auto")[0], t)
                for p, t in zip(points, truths, strict=True)
            ]
            means = {m: float(np.mean([a[m] for a in acc])) for m in keys}
        sweep[f"{threshold:g}"] = {
            "enhance_fraction": float((largest >= threshold).mean()),
            **means,
        }
    synth.auto_threshold = args.auto_threshold
    return sweep


def _zooms(model, points: np.ndarray) -> list[tuple[slice, slice]]:
    """Crops (canvas coordinates) around the mouth and the brows and eyes, for close-ups."""
    from .alignment import apply_affine

    pts = apply_affine(model.pose_similarity(points), points) - np.array(model.box[:2])
    h, w = model.canvas_shape
    groups = [pts[48:68], pts[17:48]] if model.scheme.name == "dlib68" else [pts]
    out = []
    for g in groups:
        lo, hi = g.min(axis=0), g.max(axis=0)
        pad = (hi - lo) * 0.25 + 4
        x0, y0 = np.maximum(np.floor(lo - pad), 0).astype(int)
        x1, y1 = np.minimum(np.ceil(hi + pad), [w, h]).astype(int)
        out.append((slice(y0, y1), slice(x0, x1)))
    return out


def cmd_demo(args: argparse.Namespace) -> int:
    """The whole job on the synthetic actor: no data needed."""
    from .io import atomic_path, write_video
    from .synthetic import synthetic_clip

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    print(
        f"facedetail demo: a synthetic actor ({args.frames} frames, {args.size} px), "
        "then build, inspect, evaluate and animate with the real commands",
        flush=True,
    )
    frames, points, _ = synthetic_clip(args.frames, args.size, seed=0)
    clip = out / "actor.mp4"
    write_video(clip, frames, 30.0)
    track = out / "actor_points.json"
    with atomic_path(track) as tmp:
        tmp.write_text(json.dumps({"fps": 30, "points": np.round(points, 3).tolist()}))
    _, drive_points, _ = synthetic_clip(args.frames // 2, args.size, seed=7)
    drive = out / "drive_points.json"
    with atomic_path(drive) as tmp:
        tmp.write_text(json.dumps({"fps": 30, "points": np.round(drive_points, 3).tolist()}))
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


def _add_synthesis_options(p: argparse.ArgumentParser) -> None:
    from .synthesis import MODES

    p.add_argument(
        "--mode", choices=MODES, default="auto", help="how the high bands are made (default: auto)"
    )
    p.add_argument(
        "--auto-threshold",
        type=float,
        default=0.6,
        help="auto: enhance where the largest weight is at least this (default 0.6)",
    )
    p.add_argument(
        "--min-points",
        type=int,
        metavar="N",
        help="moving control points each region's weights are fitted on at least "
        "(default: half the prototypes, at least 4)",
    )
    p.add_argument(
        "--warp-step",
        type=int,
        default=3,
        help="evaluate the target warp every N pixels (1 = exact; default 3)",
    )


def _add_smooth_option(p: argparse.ArgumentParser) -> None:
    from .tracking import DEFAULT_SMOOTH

    p.add_argument(
        "--smooth",
        type=float,
        metavar="S",
        help="stabilize dlib's landmarks along their optical flow with strength S "
        f"(0 = off; default {DEFAULT_SMOOTH:g} for a video, off for an image folder)",
    )


def _add_build_options(b: argparse.ArgumentParser) -> None:
    """Options shared by build and evaluate: where the points come from, how the model is built."""
    b.add_argument(
        "--points",
        metavar="FILE",
        help="control points per frame (.npz track, .csv or .json markers) "
        "instead of tracking with dlib",
    )
    _add_smooth_option(b)
    b.add_argument(
        "--prototypes",
        type=int,
        default=22,
        metavar="N",
        help="number of prototypes to choose automatically (default 22)",
    )
    b.add_argument(
        "--frames",
        metavar="LIST",
        help="explicit prototypes: comma-separated frame indices or file names, the neutral first",
    )
    b.add_argument(
        "--neutral",
        metavar="FRAME",
        help="the neutral frame (index or file name; default: the first)",
    )
    b.add_argument(
        "--reference",
        choices=("mean", "neutral"),
        default="mean",
        help="reference geometry (default: the prototypes' mean shape)",
    )
    b.add_argument(
        "--tone",
        choices=("match", "equalize", "none"),
        default="match",
        help="tone normalization of the luminance (default: match)",
    )
    b.add_argument(
        "--correlation",
        choices=("stacked", "x", "y", "mean"),
        default="stacked",
        help="how 2-D tile motion is correlated (default: stacked)",
    )
    b.add_argument("--grid", type=int, default=64, help="tiles per side (default 64)")
    b.add_argument("--levels", type=int, default=3, help="pyramid levels below H0 (default 3)")
    b.add_argument("--k1", type=float, default=0.0005, help="eq 5 region-count weight")
    b.add_argument("--k2", type=float, default=0.5, help="eq 5 correlation weight")
    b.add_argument(
        "--max-regions",
        type=int,
        default=24,
        help="largest region count eq 5 may choose (default 24)",
    )


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="facedetail",
        description="Detail-preserving facial expression synthesis from prototype frames.",
    )
    p.add_argument("--version", action="version", version=f"facedetail {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    t = sub.add_parser("track", help="track facial landmarks in a video or image folder")
    t.add_argument("input", metavar="VIDEO_OR_DIR")
    t.add_argument("-o", "--output", required=True, help="track file (.npz, .csv or .json)")
    _add_smooth_option(t)
    t.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    t.set_defaults(func=cmd_track, points=None)

    b = sub.add_parser("build", help="build an actor model from a video or image folder")
    b.add_argument("input", metavar="VIDEO_OR_DIR")
    b.add_argument("-o", "--output", required=True, help="model file to write (.fdm)")
    _add_build_options(b)
    b.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    b.set_defaults(func=cmd_build)

    i = sub.add_parser("inspect", help="write pictures of every analysis step of a model")
    i.add_argument("model", metavar="MODEL")
    i.add_argument("-o", "--output", required=True, metavar="DIR", help="folder for the PNGs")
    i.add_argument("-q", "--quiet", action="store_true")
    i.set_defaults(func=cmd_inspect)

    s = sub.add_parser("synthesize", help="synthesize the actor's face for control points")
    s.add_argument("model", metavar="MODEL")
    s.add_argument("-o", "--output", required=True, help="image to write (.png)")
    s.add_argument("--points", metavar="FILE", help="target points (.csv, .json or .npz)")
    s.add_argument(
        "--from",
        dest="source",
        metavar="VIDEO",
        help="take the target points from a tracked frame of this video",
    )
    s.add_argument("--frame", type=int, help="frame (of --from, or row frame of --points)")
    _add_smooth_option(s)
    s.add_argument(
        "--compare",
        action="store_true",
        help="with --from: put the real frame (pose removed) on the left",
    )
    _add_synthesis_options(s)
    s.add_argument("-q", "--quiet", action="store_true")
    s.set_defaults(func=cmd_synthesize)

    a = sub.add_parser("animate", help="animate the actor from a driving performance")
    a.add_argument("model", metavar="MODEL")
    a.add_argument(
        "--drive", required=True, help="driving video (tracked on the fly), track (.npz) or markers"
    )
    a.add_argument("-o", "--output", required=True, help="video to write (.mp4)")
    _add_smooth_option(a)
    a.add_argument(
        "--lambda",
        dest="lam",
        type=float,
        default=1.0,
        help="temporal smoothness of the weights, eq 13 (0 = none; default 1)",
    )
    a.add_argument(
        "--hold", type=int, default=4, help="frames a high-band choice is held at least (default 4)"
    )
    a.add_argument(
        "--fade",
        type=int,
        default=4,
        help="frames over which a changed choice is cross-faded (default 4)",
    )
    a.add_argument(
        "--retarget",
        choices=("auto", "yes", "no"),
        default="auto",
        help="apply the driver's motion to the actor's neutral (auto: unless the "
        "driver is the model's own clip or a marker file)",
    )
    a.add_argument(
        "--driver-neutral",
        type=int,
        default=0,
        metavar="N",
        help="the driver's neutral frame, for retargeting (default 0)",
    )
    a.add_argument("--frames-dir", metavar="DIR", help="also write every frame as PNG")
    _add_synthesis_options(a)
    a.add_argument("-q", "--quiet", action="store_true")
    a.set_defaults(func=cmd_animate)

    e = sub.add_parser(
        "evaluate", help="synthesize held-out frames of a clip and compare them with the real ones"
    )
    e.add_argument("input", metavar="VIDEO")
    e.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="DIR",
        help="folder for report.json, report.md and pictures",
    )
    _add_build_options(e)
    e.add_argument(
        "--min-gap",
        type=int,
        default=5,
        help="held-out frames are at least this far from every prototype (default 5)",
    )
    e.add_argument(
        "--max-frames",
        type=int,
        metavar="N",
        help="evaluate an even sample of N held-out frames (default: all)",
    )
    from .evaluation import EVAL_MODES

    e.add_argument(
        "--modes",
        default=",".join(EVAL_MODES),
        help="comma-separated modes (default: all of " + ", ".join(EVAL_MODES) + ")",
    )
    e.add_argument(
        "--no-flicker",
        action="store_true",
        help="skip animating the whole clip for the flicker metric",
    )
    e.add_argument(
        "--lambda",
        dest="lam",
        type=float,
        default=1.0,
        help="temporal smoothness for the flicker animation (default 1)",
    )
    e.add_argument("--hold", type=int, default=4, help="hold for the flicker animation")
    e.add_argument("--fade", type=int, default=4, help="fade for the flicker animation")
    _add_synthesis_options(e)
    e.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    e.set_defaults(func=cmd_evaluate)

    d = sub.add_parser("demo", help="run the whole job on a synthetic actor (no data needed)")
    d.add_argument(
        "-o",
        "--output",
        default="facedetail-demo",
        metavar="DIR",
        help="folder for everything it writes (default: facedetail-demo)",
    )
    d.add_argument("--frames", type=int, default=120, help="frames of the synthetic clip")
    d.add_argument("--size", type=int, default=256, help="frame size of the synthetic clip")
    d.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    d.set_defaults(func=cmd_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``facedetail`` command."""
    args = _parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"facedetail: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("facedetail: interrupted", file=sys.stderr)
        return 130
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
