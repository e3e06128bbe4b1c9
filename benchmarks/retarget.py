"""Retargeting: one actor's model driven by another person's clip, measured independently.

Usage::

    PYTHONPATH=src python benchmarks/retarget.py MODEL.fdm:DRIVE.mp4 [MODEL.fdm:DRIVE.mp4 ...]
        [--max-frames 150] [--warps bn3 bn+tps] [--save DIR]

For each (model, driving clip) pair: ``load_drive(clip, model, "auto")``, the
drive subsampled evenly to at most ``--max-frames`` frames, then the
animation of ``facedetail.animation.animate`` in mode ``auto`` (its
:func:`~facedetail.animation.plan` and per-frame render; ``bn3`` is exactly
``animate``; other warps of ``warp_accuracy.py`` swap only the final warp).
Driver frames and output frames are re-tracked with MediaPipe's face mesh and
compared:

- ``corr``: Pearson correlation over frames between driver and output of
  mouth opening, each eye's opening and each brow's height (each divided by
  the interocular distance); ``driver_range`` says how much the driver moves
  each (5th-95th percentile spread, interocular units), so a low correlation
  where the driver hardly moves means little;
- ``identity``: dlib face-descriptor distance of output frames to the actor's
  neutral frame and to the driver's first frame (same person < 0.6);
- ``blinks``: frames where a driver's eye opening is below ``BLINK`` of its
  median, and the output's opening of that eye there as a fraction of the
  output's median (``closed`` when below ``BLINK`` too).

Prints one JSON object; ``{"skipped": reason}`` when the MediaPipe venv is missing.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import independent
from warp_accuracy import WARPS, WarpSynth

BLINK = 0.35
"""An eye counts as closed below this fraction of its clip's median opening."""

FEATURES = ("mouth", "eye_right", "eye_left", "brow_right", "brow_left")


def _corr(a: np.ndarray, b: np.ndarray) -> float | None:
    ok = ~(np.isnan(a) | np.isnan(b))
    if ok.sum() < 3 or a[ok].std() == 0 or b[ok].std() == 0:
        return None
    return round(float(np.corrcoef(a[ok], b[ok])[0, 1]), 3)


def _features(marks: np.ndarray) -> dict[str, np.ndarray]:
    out = {f: np.full(len(marks), np.nan) for f in FEATURES}
    for i, lm in enumerate(marks):
        if not np.isnan(lm).any():
            for f, v in independent.features(lm).items():
                out[f][i] = v
    return out


def measure_pair(
    model_path: str, drive_path: str, max_frames: int, warps: list[str], save: Path | None
) -> dict:
    from facedetail.animation import AnimationSettings, plan, render
    from facedetail.driving import load_drive
    from facedetail.errors import ClampWarning
    from facedetail.io import open_source
    from facedetail.model_file import load_model
    from facedetail.synthesis import Synthesizer

    t0 = time.perf_counter()
    model = load_model(model_path)
    drive = load_drive(drive_path, model, "auto")
    n = len(drive.points)
    idx = np.unique(np.linspace(0, n - 1, min(n, max_frames)).round().astype(int))
    points = drive.points[idx]
    synth = Synthesizer(model)
    ws = WarpSynth(synth)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ClampWarning)
        made = plan(synth, points, "auto", AnimationSettings())
    clamp = [str(w.message) for w in caught if issubclass(w.category, ClampWarning)]
    outputs = {}
    for warp in warps:
        if warp == "bn3":
            outputs[warp] = [render(synth, made, t) for t in range(made.n_frames)]
        else:
            outputs[warp] = [
                ws.render(synth.canvas(made.selection(t)), made.targets[t], warp)
                for t in range(made.n_frames)
            ]
    driver = open_source(drive_path).read(idx.tolist())
    t_synth = time.perf_counter() - t0

    images = [*driver, model.neutral_frame]
    for warp in warps:
        images += outputs[warp]
    marks = independent.track(images)
    m = len(idx)
    drv = _features(marks[:m])
    neutral = independent.features(marks[m]) if not np.isnan(marks[m]).any() else None

    ident = independent.Identity()
    d_actor = ident.descriptor(model.neutral_frame)
    d_driver = ident.descriptor(driver[0])
    sample = list(range(0, m, max(1, m // 30)))

    result = {
        "model": model_path,
        "drive": drive_path,
        "frames": int(m),
        "drive_frames": int(n),
        "clamp_warnings": clamp,
        "driver_range": {
            f: round(float(np.nanpercentile(v, 95) - np.nanpercentile(v, 5)), 3)
            for f, v in drv.items()
        },
        "actor_neutral": {f: round(v, 3) for f, v in (neutral or {}).items()},
        "identity_actor_vs_driver": (
            round(ident.distance(d_actor, d_driver), 3)
            if d_actor is not None and d_driver is not None
            else None
        ),
        "warps": {},
    }
    for j, warp in enumerate(warps):
        start = m + 1 + j * m
        out = _features(marks[start : start + m])
        corr = {f: _corr(drv[f], out[f]) for f in FEATURES}
        to_actor, to_driver, missing = [], [], 0
        for t in sample:
            d = ident.descriptor(outputs[warp][t])
            if d is None or d_actor is None or d_driver is None:
                missing += 1
                continue
            to_actor.append(ident.distance(d, d_actor))
            to_driver.append(ident.distance(d, d_driver))
        blinks = {}
        for eye in ("eye_right", "eye_left"):
            closed = drv[eye] < BLINK * np.nanmedian(drv[eye])
            ratio = out[eye][closed] / np.nanmedian(out[eye])
            blinks[eye] = {
                "driver_closed_frames": int(closed.sum()),
                "output_ratio_there": [round(float(r), 2) for r in ratio],
                "output_closed": int((ratio < BLINK).sum()),
            }
        result["warps"][warp] = {
            "corr": corr,
            "output_range": {
                f: round(float(np.nanpercentile(v, 95) - np.nanpercentile(v, 5)), 3)
                for f, v in out.items()
            },
            "identity_to_actor_mean": round(float(np.mean(to_actor)), 3) if to_actor else None,
            "identity_to_actor_max": round(float(np.max(to_actor)), 3) if to_actor else None,
            "identity_to_driver_mean": round(float(np.mean(to_driver)), 3) if to_driver else None,
            "identity_frames": len(to_actor),
            "identity_no_face": missing,
            "blinks": blinks,
            "lost_faces": int(np.isnan(marks[start : start + m]).any(axis=(1, 2)).sum()),
        }
        if save is not None:
            _save(save, model_path, drive_path, warp, driver, outputs[warp], drv)
    result["seconds_synthesis"] = round(t_synth, 1)
    return result


def _save(folder: Path, model_path, drive_path, warp, driver, output, drv) -> None:
    """Driver | output at the deepest blink of each eye and the widest mouth."""
    folder.mkdir(parents=True, exist_ok=True)
    name = f"{Path(model_path).stem}-by-{Path(drive_path).stem}-{warp.replace('+', '_')}"
    picks = {
        "mouth": int(np.nanargmax(drv["mouth"])),
        "eye_right": int(np.nanargmin(drv["eye_right"])),
        "eye_left": int(np.nanargmin(drv["eye_left"])),
        "mouth_closed": int(np.nanargmin(drv["mouth"])),
    }
    for what, t in picks.items():
        a, b = driver[t], output[t]
        h = min(a.shape[0], b.shape[0])
        a = cv2.resize(a, (round(a.shape[1] * h / a.shape[0]), h))
        b = cv2.resize(b, (round(b.shape[1] * h / b.shape[0]), h))
        cv2.imwrite(str(folder / f"{name}-{what}-{t}.png"), np.hstack([a, b])[..., ::-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pairs", nargs="+", help="MODEL.fdm:DRIVE.mp4")
    ap.add_argument("--max-frames", type=int, default=150)
    ap.add_argument("--warps", nargs="+", default=["bn3"], choices=WARPS)
    ap.add_argument("--save", type=Path, default=None)
    args = ap.parse_args(argv)
    reason = independent.skip_reason()
    if reason:
        print(json.dumps({"skipped": reason}))
        return 0
    out = {"blink_fraction": BLINK, "pairs": []}
    for pair in args.pairs:
        model_path, drive_path = pair.rsplit(":", 1)
        out["pairs"].append(
            measure_pair(model_path, drive_path, args.max_frames, args.warps, args.save)
        )
        print(json.dumps(out["pairs"][-1]), file=sys.stderr, flush=True)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
