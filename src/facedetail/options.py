"""The options of every command, shared by the command line and the batch runner.

One table per command: flag, help, argparse keywords.  Defaults are read from
the library's settings dataclasses (defaults live once, there) and shown in
``--help`` with the bounds the settings' ``validate`` enforces.  The batch
runner parses a jobs file's ``options`` column with this same parser, so a job
is checked by the same rules as the command.
"""

from __future__ import annotations

import argparse
from dataclasses import fields

from . import __version__

__all__ = [
    "COMMANDS",
    "animation_settings",
    "build_settings",
    "check_points_options",
    "evaluation_config",
    "parser",
    "synthesis_settings",
]


def _defaults(cls) -> dict:
    """Field defaults of a settings dataclass: defaults live once, in the library."""
    return {f.name: f.default for f in fields(cls)}


def _table(p: argparse.ArgumentParser, rows) -> None:
    """Add options from rows ``(flag, help, argparse keywords)``; help ends with the default."""
    for flag, text, kw in rows:
        default = kw.get("default")
        if default is not None and kw.get("action") is None:
            text += f" (default {default:g})" if isinstance(default, float) else f" ({default})"
        p.add_argument(*flag.split(), help=text, **kw)


def _smooth_rows():
    from .tracking import DEFAULT_SMOOTH, MAX_SMOOTH

    text = (
        f"stabilize dlib's landmarks along their optical flow with strength S, 0 to "
        f"{MAX_SMOOTH:g} (0 = off; default {DEFAULT_SMOOTH:g} for a video, off for images)"
    )
    return [("--smooth", text, {"type": float, "metavar": "S"})]


def _lids_rows():
    from .tracking import LIDS_DEFAULT

    text = (
        "where the eyelids are: dlib (its shape predictor's lids) or image (narrowed to the "
        "opening the eye's image shows: a blink dlib leaves half open closes; an eye that "
        "shows a reflection of the lights or a slit of sclera keeps dlib's lids, a lowered "
        "eye in shadow can still come out narrower) "
        f"(default {'image' if LIDS_DEFAULT else 'dlib'})"
    )
    return [("--lids", text, {"choices": ("dlib", "image")})]


def _gaze_rows():
    from .tracking import GAZE_DEFAULT

    text = (
        "also find each eye's iris and carry it as two more control points (the dlib68_iris "
        f"layout), so that the synthesized eyes look where the tracked ones do (default "
        f"{'on' if GAZE_DEFAULT else 'off'})"
    )
    return [("--gaze", text, {"choices": ("on", "off")})]


def _synthesis_rows():
    from typing import get_args

    from .synthesis import MODES, Colour, MouthInterior, SynthesisSettings, Warp

    d = _defaults(SynthesisSettings)
    return [
        ("--mode", "how the high bands are made", {"choices": MODES, "default": "auto"}),
        (
            "--auto-threshold",
            "auto: enhance where the largest weight is at least this, 0 to 1",
            {"type": float, "default": d["auto_threshold"]},
        ),
        (
            "--min-points",
            "moving control points each region's weights are fitted on at least "
            "(default: half the prototypes, at least 4)",
            {"type": int, "metavar": "N"},
        ),
        (
            "--warp",
            "how the face is warped onto the target points: piecewise_affine (exact at "
            "the points) or beier_neely (the thesis's field warp)",
            # not "warp": build's settings take every option named like a BuildConfig field
            {"choices": get_args(Warp), "default": d["warp"], "dest": "target_warp"},
        ),
        (
            "--colour",
            "how Cr, Cb are made: blend (per region, half resolution) or select (their "
            "detail chosen like the luminance's high bands, full resolution)",
            {"choices": get_args(Colour), "default": d["colour"]},
        ),
        (
            "--mouth-interior",
            "a mouth opened wider than any prototype's: fill (paint the opening as a "
            "cavity shaded from the actor's lip colour) or stretch (the widest prototypes' "
            "interior stretched, streaked)",
            {"choices": get_args(MouthInterior), "default": d["mouth_interior"]},
        ),
        (
            "--warp-step",
            "beier_neely: evaluate the field every N pixels, 1 to 16 (1 = exact)",
            {"type": int, "default": d["warp_step"]},
        ),
    ]


def _animation_rows(what: str = ""):
    from .animation import AnimationSettings

    d = _defaults(AnimationSettings)
    return [
        (
            "--lambda",
            f"temporal smoothness of the weights{what}, eq 13 (0 = none)",
            {"dest": "lam", "type": float, "default": d["lam"]},
        ),
        (
            "--hold",
            f"frames a high-band choice is held at least{what}",
            {"type": int, "default": d["hold"]},
        ),
        (
            "--fade",
            f"frames over which a changed choice is cross-faded{what}",
            {"type": int, "default": d["fade"]},
        ),
    ]


def _build_rows():
    """Options shared by build and evaluate: where the points come from, how the model is built."""
    from .actor import MAX_PROTOTYPES, BuildConfig, PrototypeChoice

    d = _defaults(BuildConfig)
    return [
        (
            "--points",
            "control points per frame (.npz track, .csv or .json markers) instead of "
            "tracking with dlib",
            {"metavar": "FILE"},
        ),
        *_smooth_rows(),
        *_lids_rows(),
        *_gaze_rows(),
        (
            "--prototypes",
            f"prototypes to choose automatically, 3 to {MAX_PROTOTYPES}",
            {"type": int, "metavar": "N", "default": _defaults(PrototypeChoice)["count"]},
        ),
        (
            "--frames",
            "explicit prototypes: comma-separated frame indices or file names, the neutral first",
            {"metavar": "LIST"},
        ),
        (
            "--neutral",
            "the neutral frame, index or file name (default: the first)",
            {"metavar": "FRAME"},
        ),
        (
            "--reference",
            "reference geometry: the prototypes' mean shape or the neutral's",
            {"choices": ("mean", "neutral"), "default": d["reference"]},
        ),
        (
            "--tone",
            "tone normalization of the luminance",
            {"choices": ("match", "equalize", "none"), "default": d["tone"]},
        ),
        (
            "--texture",
            "texture alignment: register each prototype's skin texture onto the neutral's by "
            "a small smooth flow (flow) or not (none)",
            {"choices": ("none", "flow"), "default": d["texture"]},
        ),
        (
            "--align",
            "how the prototypes are warped onto the reference shape: piecewise_affine (the mesh "
            "the default synthesis warp uses) or beier_neely (the thesis's field warp)",
            {"choices": ("piecewise_affine", "beier_neely"), "default": d["align"]},
        ),
        (
            "--correlation",
            "how 2-D tile motion is correlated",
            {"choices": ("stacked", "x", "y", "mean"), "default": d["correlation"]},
        ),
        (
            "--grid",
            "tiles per side, 4 to 128 (memory grows with its 4th power)",
            {"type": int, "default": d["grid"]},
        ),
        ("--levels", "pyramid levels below H0, 1 to 6", {"type": int, "default": d["levels"]}),
        ("--k1", "eq 5 region-count weight", {"type": float, "default": d["k1"]}),
        ("--k2", "eq 5 correlation weight", {"type": float, "default": d["k2"]}),
        (
            "--max-regions",
            "largest region count eq 5 may choose, 2 to 64 (time grows with it)",
            {"type": int, "default": d["max_regions"]},
        ),
    ]


def _evaluate_rows():
    from .evaluation import EVAL_MODES, MAX_EVAL_FRAMES, MAX_MIN_GAP, EvaluationConfig

    return [
        (
            "--min-gap",
            f"held-out frames are at least this far from every prototype, 0 to {MAX_MIN_GAP}",
            {"type": int, "default": _defaults(EvaluationConfig)["min_gap"]},
        ),
        (
            "--max-frames",
            f"evaluate an even sample of N held-out frames, 1 to {MAX_EVAL_FRAMES} (default: all)",
            {"type": int, "metavar": "N"},
        ),
        ("--modes", "comma-separated modes", {"default": ",".join(EVAL_MODES)}),
        (
            "--no-flicker",
            "skip animating the whole clip for the flicker metric",
            {"action": "store_true"},
        ),
        *_animation_rows(" for the flicker animation"),
    ]


def _animate_rows():
    from .io import PRESETS

    return [
        (
            "--drive",
            "driving video (tracked on the fly), track (.npz) or markers (.csv, .json)",
            {"required": True},
        ),
        *_smooth_rows(),
        *_lids_rows(),
        *_animation_rows(),
        (
            "--retarget",
            "apply the driver's motion to the actor's neutral (auto: unless the "
            "driver is the model's own clip or a marker file)",
            {"choices": ("auto", "yes", "no"), "default": "auto"},
        ),
        (
            "--driver-neutral",
            "the driver's neutral frame, for retargeting",
            {"type": int, "default": 0, "metavar": "N"},
        ),
        (
            "--frames-dir",
            "also write every frame as PNG into this folder (replaced whole)",
            {"metavar": "DIR"},
        ),
        (
            "--pose",
            "head position of the output: the actor's neutral framing, or following the "
            "driver's in-plane head motion",
            {"choices": ("neutral", "driver"), "default": "neutral"},
        ),
        (
            "--side-by-side",
            "write driver | result in one video (a driving video, not a point file)",
            {"action": "store_true"},
        ),
        ("--start", "first frame of the drive to render (default: 0)", {"type": int}),
        ("--end", "frame after the last to render (default: the end)", {"type": int}),
        (
            "--preset",
            "x264's speed preset: the same quality at crf 16, faster presets take less CPU "
            "and write larger files (superfast on man-mouth's animation, one x264 thread: "
            "3.1 against 4.0-4.4 ms a frame, 3.1 times the bytes)",
            {"choices": PRESETS, "default": "veryfast"},
        ),
    ]


def _synthesize_rows():
    return [
        ("--points", "target points (.csv, .json or .npz)", {"metavar": "FILE"}),
        (
            "--from",
            "take the target points from a tracked frame of this video",
            {"dest": "source", "metavar": "VIDEO"},
        ),
        ("--frame", "frame (of --from, or row frame of --points)", {"type": int}),
        *_smooth_rows(),
        *_lids_rows(),
        (
            "--compare",
            "with --from: put the real frame (pose removed) on the left",
            {"action": "store_true"},
        ),
    ]


#: name: (help, positional argument, output help, option rows).
COMMANDS = {
    "track": (
        "track facial landmarks in a video or image folder",
        "INPUT",
        "track file to write (.npz, .csv or .json)",
        lambda: _smooth_rows() + _lids_rows() + _gaze_rows(),
    ),
    "build": (
        "build an actor model from a video or image folder",
        "INPUT",
        "model file to write (.fdm)",
        _build_rows,
    ),
    "inspect": (
        "write pictures of every analysis step of a model",
        "MODEL",
        "folder for the PNGs (replaced whole)",
        list,
    ),
    "synthesize": (
        "synthesize the actor's face for control points",
        "MODEL",
        "image to write (.png or .jpg)",
        lambda: _synthesize_rows() + _synthesis_rows(),
    ),
    "animate": (
        "animate the actor from a driving performance",
        "MODEL",
        "video to write (.mp4, .mov or .mkv)",
        lambda: _animate_rows() + _synthesis_rows(),
    ),
    "evaluate": (
        "synthesize held-out frames of a clip and compare them with the real ones",
        "INPUT",
        "folder for report.json, report.md and pictures (replaced whole)",
        lambda: _build_rows() + _evaluate_rows() + _synthesis_rows(),
    ),
    "batch": (
        "run a jobs file (builds, animations, syntheses, evaluations) on a Dask cluster",
        "JOBS",
        "folder for relative outputs, manifest.json and results.csv",
        lambda: [
            (
                "--workers",
                "worker processes of the local cluster (default: the cores)",
                {"type": int, "metavar": "N"},
            ),
            (
                "--scheduler",
                "address of a running Dask scheduler to use instead, tcp://HOST:8786",
                {"metavar": "ADDRESS"},
            ),
        ],
    ),
    "demo": (
        "run the whole job on a synthetic actor (no data needed)",
        None,
        None,
        lambda: [
            (
                "-o --output",
                "folder for everything it writes",
                {"default": "facedetail-demo", "metavar": "DIR"},
            ),
            ("--frames", "frames of the synthetic clip", {"type": int, "default": 120}),
            ("--size", "frame size of the synthetic clip", {"type": int, "default": 256}),
        ],
    ),
    "studio": (
        "edit expressions in the browser by dragging the control points",
        "MODEL",
        None,
        lambda: [
            (
                "--host",
                "address to listen on (127.0.0.1: this machine only)",
                {"default": "127.0.0.1"},
            ),
            ("--port", "port", {"type": int, "default": 8765}),
            ("--open", "open the page in a browser", {"action": "store_true"}),
        ],
    ),
}


def parser() -> argparse.ArgumentParser:
    """The ``facedetail`` argument parser: every command and its options."""
    p = argparse.ArgumentParser(
        prog="facedetail",
        description="Detail-preserving facial expression synthesis from prototype frames. "
        "Outputs are replaced if they exist; an output that is one of the inputs is refused.",
    )
    p.add_argument("--version", action="version", version=f"facedetail {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (text, positional, output, rows) in COMMANDS.items():
        c = sub.add_parser(name, help=text, description=text)
        if positional:
            c.add_argument(positional.lower(), metavar=positional)
        if output:
            c.add_argument("-o", "--output", required=True, help=output)
        _table(c, rows())
        c.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
        c.set_defaults(points=None, gaze=None, lids=None)
    return p


# ------------------------------------------------------------- parsed options -> settings
def check_points_options(args: argparse.Namespace) -> None:
    """Refuse dlib's tracking options (--smooth, --gaze, --lids) beside --points: no tracking
    runs, so they would change nothing without a word."""
    from .errors import InputError

    if not getattr(args, "points", None):
        return
    for option in ("smooth", "gaze", "lids"):
        if getattr(args, option, None) is not None:
            raise InputError(
                f"--{option} applies to dlib's tracking, not to the points of --points"
            )


def build_settings(args: argparse.Namespace):
    """``BuildConfig`` and ``PrototypeChoice`` from build's or evaluate's options, validated."""
    from .actor import BuildConfig, PrototypeChoice

    config = BuildConfig(
        **{f.name: getattr(args, f.name) for f in fields(BuildConfig) if hasattr(args, f.name)}
    )
    frames = tuple(t.strip() for t in args.frames.split(",") if t.strip()) if args.frames else None
    choice = PrototypeChoice(args.prototypes, frames, args.neutral)
    config.validate()
    choice.validate()
    return config, choice


def synthesis_settings(args: argparse.Namespace):
    """``SynthesisSettings`` from the synthesis options, validated."""
    from .synthesis import SynthesisSettings

    settings = SynthesisSettings(
        auto_threshold=args.auto_threshold,
        min_points=args.min_points,
        warp=args.target_warp,
        warp_step=args.warp_step,
        colour=args.colour,
        mouth_interior=args.mouth_interior,
    )
    return settings.validate()


def animation_settings(args: argparse.Namespace):
    """``AnimationSettings`` from --lambda, --hold and --fade, validated."""
    from .animation import AnimationSettings

    return AnimationSettings(lam=args.lam, hold=args.hold, fade=args.fade).validate()


def evaluation_config(args: argparse.Namespace):
    """``EvaluationConfig`` from evaluate's options, validated."""
    from .evaluation import EvaluationConfig

    modes = tuple(m.strip() for m in args.modes.split(",") if m.strip())
    config = EvaluationConfig(modes, args.min_gap, args.max_frames, not args.no_flicker)
    config.validate()
    return config
