"""Ablation of issue 12: texture alignment and selected colour, paired, on every clip.

For every clip the track is made once (dlib, stabilized, as ``build`` does)
and two models are built from it with the same 22 prototypes (the choice
depends on the track alone): ``BuildConfig()`` (texture ``none``) and
``BuildConfig(texture="flow")``.  Each model is evaluated twice, with
``SynthesisSettings()`` (colour ``blend``) and ``SynthesisSettings(colour=
"select")``, by :func:`facedetail.evaluation.run_evaluation` on the same
held-out frames (``--max-frames``, an even sample of the frames at least
``min_gap`` from every prototype).  The four configurations:

* ``before``: texture none, colour blend (the defaults);
* ``texture``: texture flow, colour blend;
* ``colour``: texture none, colour select;
* ``both``: texture flow, colour select.

Flicker is measured as :func:`run_evaluation` measures it (the clip animated
by its own track, high-band frame-to-frame change over the real clip's), over
the whole clip by default, or, for a clip longer than ``--flicker-frames``,
over that many consecutive frames from the clip's middle (the real clip's
change taken over the same span).

The goal check (issue 12) on each clip and configuration, for every mode:
detail >= 0.9, detail_corr >= blend's, SSIM >= regional_blend's - 0.005,
ΔE <= regional_blend's (the baselines of the same configuration), lip chroma
ratio in [0.9, 1.1], flicker in [0.8, 1.1]; a failed criterion is given with
its shortfall.  The default is picked from ``--decide`` clips alone: the
configuration and mode with the fewest failures there, ties broken by the
smallest summed shortfall relative to each threshold; it is then checked on
the other clips.

Tracks, models and the evaluation reports (with their pictures) are cached
under ``--cache``: a rerun never tracks, builds or evaluates again
(``--reuse`` takes the cached reports whatever flicker span they were made
with; the span of each clip is in the output).

Usage::

    nice -n 15 env PYTHONPATH=src python benchmarks/ablation.py \\
        [--clips DIR] [--cache /tmp/ablation-cache] [--max-frames 12] \\
        [--flicker-frames N] [--only man-mouth,woman-eyes] > ablation.json

Prints one JSON object on stdout (progress on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

#: The configurations: (name, build texture, synthesis colour).
CONFIGS = (
    ("before", "none", "blend"),
    ("texture", "flow", "blend"),
    ("colour", "none", "select"),
    ("both", "flow", "select"),
)
MODES = ("enhance", "stats", "auto", "matched", "blend", "regional_blend")
COLUMNS = ("detail", "detail_corr", "ssim", "delta_e", "lip_chroma", "flicker")
#: Goal of issue 12 (not fitted to any clip).
DETAIL_MIN = 0.9
SSIM_SLACK = 0.005
LIP_RANGE = (0.9, 1.1)
FLICKER_RANGE = (0.8, 1.1)
DECIDE = ("man-mouth", "woman-eyes")


def track_cached(clip: Path, cache: Path):
    """The clip's source and its track, tracked once and kept in ``cache``."""
    from facedetail.io import open_source, read_track, write_track
    from facedetail.tracking import track_source

    path = cache / f"{clip.stem}.track.npz"
    source = open_source(clip)
    if path.exists():
        return source, read_track(path), 0.0
    t0 = time.perf_counter()
    track = track_source(source)
    write_track(path, track)
    return source, track, time.perf_counter() - t0


def model_cached(source, track, texture: str, path: Path):
    """The model of ``texture``, built once and kept at ``path``; and the build's seconds."""
    from facedetail.actor import BuildConfig, build_from_track
    from facedetail.model_file import load_model, save_model

    if path.exists():
        return load_model(path), 0.0
    t0 = time.perf_counter()
    model = build_from_track(source, track, BuildConfig(texture=texture))
    dt = time.perf_counter() - t0
    save_model(model, path)
    return model, dt


def flicker_span(ev, source, track, modes, animation, span: int | None) -> tuple[dict, list[int]]:
    """Flicker of every mode as :func:`run_evaluation` measures it, over ``span`` frames.

    ``span=None``: the whole clip (exactly what ``evaluate`` reports); otherwise
    ``span`` consecutive frames with a face from the clip's middle, the real
    clip's high-band change taken over the same frames.
    """
    from facedetail.evaluation import _flicker

    found = [i for i in range(len(source)) if track.found[i]]
    if span is not None and span < len(found):
        start = (len(found) - span) // 2
        found = found[start : start + span]
    out = _flicker(ev, source, track, modes, animation, lambda it, _desc: it, frames=found)
    return out, [found[0], found[-1]]


def evaluate_cached(
    source, track, model, colour: str, out: Path, max_frames, span, reuse: bool = False
) -> dict:
    """One configuration's report (``report.json`` plus pictures in ``out``), made once.

    A cached report is used when it was made with the same ``max_frames`` and
    flicker ``span`` (with ``reuse``: whatever its flicker span).
    """
    from facedetail.animation import AnimationSettings
    from facedetail.errors import ClampWarning
    from facedetail.evaluation import EvaluationConfig, Evaluator, run_evaluation
    from facedetail.report import write_report
    from facedetail.synthesis import SynthesisSettings, Synthesizer

    path = out / "report.json"
    if path.exists():
        report = json.loads(path.read_text())
        done = report.get("ablation", {})
        same_span = reuse or done.get("flicker_span") == span
        if same_span and done.get("max_frames") == max_frames:
            return report
    synth = Synthesizer(model, SynthesisSettings(colour=colour))
    config = EvaluationConfig(modes=MODES, max_frames=max_frames, flicker=False)
    anim = AnimationSettings()
    t0 = time.perf_counter()
    result = run_evaluation(source, track, synth, config, anim, "dlib, stabilized (default)")
    t1 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ClampWarning)
        flicker, frames = flicker_span(Evaluator(model, synth), source, track, MODES, anim, span)
    t2 = time.perf_counter()
    report = result.report
    for mode, value in flicker.items():
        report["modes"][mode]["flicker"] = {"mean": value, "median": value, "worst": value}
    report["ablation"] = {
        "max_frames": max_frames,
        "flicker_span": span,
        "flicker_frames": frames,
        "seconds_frames": round(t1 - t0, 1),
        "seconds_flicker": round(t2 - t1, 1),
    }
    write_report(out, report, result.per_frame, result.pictures)
    return report


def table(report: dict) -> dict[str, dict[str, float]]:
    """Means of :data:`COLUMNS` per mode."""
    return {m: {c: round(float(report["modes"][m][c]["mean"]), 4) for c in COLUMNS} for m in MODES}


def goal_check(rows: dict[str, dict[str, float]]) -> dict[str, dict]:
    """Per mode: every criterion of the goal with its threshold, value, pass and shortfall.

    The shortfall is how far the value is from passing (0 when it passes), in the
    metric's own units; ``relative`` divides it by the threshold's magnitude.
    """
    blend, regional = rows["blend"], rows["regional_blend"]
    out = {}
    for mode, r in rows.items():
        crit = {
            "detail": (r["detail"], DETAIL_MIN, None),
            "detail_corr": (r["detail_corr"], blend["detail_corr"], None),
            "ssim": (r["ssim"], regional["ssim"] - SSIM_SLACK, None),
            "delta_e": (r["delta_e"], None, regional["delta_e"]),
            "lip_chroma": (r["lip_chroma"], *LIP_RANGE),
            "flicker": (r["flicker"], *FLICKER_RANGE),
        }
        checks = {}
        for name, (v, lo, hi) in crit.items():
            below = lo - v if lo is not None else 0.0
            above = v - hi if hi is not None else 0.0
            short = max(0.0, below, above)
            bound = lo if lo is not None and v < lo else hi if hi is not None else lo
            checks[name] = {
                "value": v,
                "min": None if lo is None else round(lo, 4),
                "max": None if hi is None else round(hi, 4),
                "pass": short == 0.0,
                "short": round(short, 4),
                "relative": round(short / max(abs(bound), 1e-9), 4),
            }
        out[mode] = {
            "passes": all(c["pass"] for c in checks.values()),
            "failed": [n for n, c in checks.items() if not c["pass"]],
            "criteria": checks,
        }
    return out


def decide(goals: dict, decide_on, confirm_on) -> dict:
    """The configuration and mode with the fewest failures on ``decide_on``, then confirmed."""
    scores = []
    for name, *_ in CONFIGS:
        for mode in MODES:
            if mode in ("blend", "regional_blend"):
                continue  # the baselines keep no detail by design; the goal asks for one that does
            fails = sum(len(goals[c][name][mode]["failed"]) for c in decide_on)
            rel = sum(
                k["relative"] for c in decide_on for k in goals[c][name][mode]["criteria"].values()
            )
            scores.append((fails, rel, name, mode))
    scores.sort()
    fails, rel, name, mode = scores[0]
    confirm = {
        c: {
            "passes": goals[c][name][mode]["passes"],
            "failed": {
                k: goals[c][name][mode]["criteria"][k]["short"]
                for k in goals[c][name][mode]["failed"]
            },
        }
        for c in confirm_on
    }
    return {
        "decided_on": list(decide_on),
        "config": name,
        "mode": mode,
        "failures_on_decide": fails,
        "relative_shortfall_on_decide": round(rel, 4),
        "ranking": [
            {"config": n, "mode": m, "failures": f, "relative_shortfall": round(r, 4)}
            for f, r, n, m in scores[:8]
        ],
        "confirmed_on": confirm,
        "confirmed": bool(confirm) and all(v["passes"] for v in confirm.values()),
    }


NAMES = {
    "detail": "detail",
    "detail_corr": "detail_corr",
    "ssim": "SSIM",
    "delta_e": "ΔE",
    "lip_chroma": "lip chroma",
    "flicker": "flicker",
}


def _fmt(v: float, col: str) -> str:
    return f"{v:.4f}" if col == "ssim" else f"{v:.3f}"


def markdown(result: dict) -> str:
    """The tables of ``result`` (one per clip, the goal check, the decision) as Markdown."""
    lines = []
    for clip, entry in result["clips"].items():
        lines += [
            f"### {clip}",
            "",
            f"Held-out frames {entry['held_out_frames']}; flicker: {entry['flicker']}.",
            "",
            "| config | mode | " + " | ".join(NAMES[c] for c in COLUMNS) + " |",
            "|---|---|" + "---|" * len(COLUMNS),
        ]
        for name, *_ in CONFIGS:
            goals = result["goal"][clip][name]
            for mode, row in entry["configs"][name]["table"].items():
                cells = []
                for c in COLUMNS:
                    text = _fmt(row[c], c)
                    cells.append(text if goals[mode]["criteria"][c]["pass"] else f"*{text}*")
                mark = " ✓" if goals[mode]["passes"] else ""
                lines.append(f"| {name} | {mode}{mark} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [
        "### Timings (s, wall clock, nice 15 on the shared 2-core machine)",
        "",
        "| clip | track | build none | build flow | "
        + " | ".join(f"{n} frames | {n} flicker" for n, *_ in CONFIGS)
        + " |",
        "|---|---|---|---|" + "---|---|" * len(CONFIGS),
    ]
    for clip, entry in result["clips"].items():
        cells = [entry["track_s"], entry["build_s"]["none"], entry["build_s"]["flow"]]
        for name, *_ in CONFIGS:
            c = entry["configs"][name]
            cells += [c["seconds_frames"], c["seconds_flicker"]]
        lines.append(f"| {clip} | " + " | ".join(f"{v:g}" for v in cells) + " |")
    lines += [
        "",
        "### Goal check",
        "",
        "Per clip and configuration, the failed criteria of every mode with their "
        "shortfall (— : every criterion met).",
        "",
        "| clip | config | " + " | ".join(MODES) + " |",
        "|---|---|" + "---|" * len(MODES),
    ]
    for clip, per_config in result["goal"].items():
        for name, goals in per_config.items():
            cells = []
            for mode in MODES:
                g = goals[mode]
                cells.append(
                    "—"
                    if g["passes"]
                    else ", ".join(
                        f"{NAMES[k]} −{g['criteria'][k]['short']:.3g}" for k in g["failed"]
                    )
                )
            lines.append(f"| {clip} | {name} | " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default="/work/shared/data/clips")
    ap.add_argument("--cache", default="/tmp/ablation-cache")
    ap.add_argument("--max-frames", type=int, default=12, help="held-out frames per clip")
    ap.add_argument(
        "--flicker-frames",
        type=int,
        default=None,
        help="animate at most this many frames (default: the whole clip)",
    )
    ap.add_argument("--only", default="", help="comma-separated clip names (no suffix)")
    ap.add_argument(
        "--reuse",
        action="store_true",
        help="use cached reports whatever their flicker span (each clip's span is reported)",
    )
    ap.add_argument("--markdown", help="also write the tables to this Markdown file")
    args = ap.parse_args(argv)
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    clips = sorted(Path(args.clips).glob("*.mp4"))
    if args.only:
        wanted = set(args.only.split(","))
        clips = [c for c in clips if c.stem in wanted]
    result = {
        "benchmark": "ablation",
        "max_frames": args.max_frames,
        "flicker_frames": "per clip, see clips.*.flicker",
        "configs": {n: {"texture": t, "colour": c} for n, t, c in CONFIGS},
        "clips": {},
        "goal": {},
    }
    for clip in clips:
        print(f"{clip.stem}: track", file=sys.stderr)
        source, track, t_track = track_cached(clip, cache)
        # the seconds of the tracking and the builds, kept beside them (a cached one costs 0)
        times_path = cache / f"{clip.stem}.seconds.json"
        times = json.loads(times_path.read_text()) if times_path.exists() else {}
        if t_track:
            times["track"] = round(t_track, 1)
        models = {}
        for texture in ("none", "flow"):
            print(f"{clip.stem}: model texture={texture}", file=sys.stderr)
            models[texture], dt = model_cached(
                source, track, texture, cache / f"{clip.stem}.{texture}.fdm"
            )
            if dt:
                times[f"build_{texture}"] = round(dt, 1)
        times_path.write_text(json.dumps(times))
        entry = {
            "track_s": times.get("track", float("nan")),
            "build_s": {t: times.get(f"build_{t}", float("nan")) for t in ("none", "flow")},
            "configs": {},
        }
        if models["none"].prototype_frames != models["flow"].prototype_frames:
            raise SystemExit(f"{clip.stem}: the two models chose different prototypes")
        entry["prototype_frames"] = list(models["none"].prototype_frames)
        # a span as long as the clip is the whole clip (and its cached reports stay valid)
        found = int(track.found.sum())
        span = args.flicker_frames if args.flicker_frames and args.flicker_frames < found else None
        frames = None
        for name, texture, colour in CONFIGS:
            print(f"{clip.stem}: evaluate {name}", file=sys.stderr)
            out = cache / clip.stem / name
            report = evaluate_cached(
                source, track, models[texture], colour, out, args.max_frames, span, args.reuse
            )
            if frames is not None and report["frames"] != frames:
                raise SystemExit(f"{clip.stem}: {name} was evaluated on other frames")
            frames = report["frames"]
            first, last = report["ablation"]["flicker_frames"]
            flicker = (
                "whole clip"
                if last - first + 1 >= found
                else f"frames {first}-{last} ({last - first + 1} of {found})"
            )
            if entry.setdefault("flicker", flicker) != flicker:
                raise SystemExit(f"{clip.stem}: {name}'s flicker is over other frames")
            entry["configs"][name] = {
                "table": table(report),
                "seconds": report["seconds"],
                **report["ablation"],
                "pictures": str(out),
            }
        entry["held_out_frames"] = frames
        result["clips"][clip.stem] = entry
        result["goal"][clip.stem] = {
            name: goal_check(entry["configs"][name]["table"]) for name, *_ in CONFIGS
        }
    decide_on = [c for c in DECIDE if c in result["goal"]]
    confirm_on = [c for c in result["goal"] if c not in DECIDE]
    if decide_on:
        result["decision"] = decide(result["goal"], decide_on, confirm_on)
    if args.markdown:
        Path(args.markdown).write_text(markdown(result), encoding="utf-8")
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
