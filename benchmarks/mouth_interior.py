"""A mouth opened wider than every prototype's: the painted cavity against the stretched gap.

Usage::

    PYTHONPATH=src python benchmarks/mouth_interior.py MODEL.fdm:DRIVE.mp4 [...] [--save DIR]

For each (model, driving clip) pair the drive is what ``facedetail animate MODEL --drive
DRIVE`` renders (:func:`facedetail.driving.load_drive`, one
:func:`facedetail.animation.plan` over the whole drive, mode ``auto``).  Every planned
frame's fill amount is :meth:`facedetail.synthesis._mouth.MouthFill.amount` of its target;
the frames where it is above 0 are rendered with ``mouth_interior="fill"`` and
``"stretch"`` (the same plan), and inside the target's opening (its inner-lip polygon
shrunk to 70 % about its centre, where the lips' own edge is not) measured on the
luminance (Rec. 601, 0..255):

- ``streaks``: the mean |horizontal difference| between neighbouring pixels, grey levels:
  a lip line stretched over the opening is columns of one colour each, which shows as
  large differences across; a cavity shaded from top to bottom has next to none;
- ``luminance``: the mean (an opening's interior is dark; the lip colour is not).

``--save DIR`` writes ``MODEL-by-DRIVE.png``: for the three frames with the largest
amount, the driver's frame | stretch | fill, cropped to the output's mouth (2x).
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np

SHRINK = 0.7


def _opening(target: np.ndarray, offset: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The pixels inside the target's inner-lip polygon shrunk about its centre (frame)."""
    ring = target[60:68] + offset
    centre = ring.mean(axis=0)
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, [np.round(centre + SHRINK * (ring - centre)).astype(np.int32)], 1)
    return mask.astype(bool)


def _luma(frame: np.ndarray) -> np.ndarray:
    return frame.astype(np.float64) @ np.array([0.299, 0.587, 0.114])


def measure_pair(model_path: str, drive_path: str, save: Path | None) -> dict:
    from facedetail.animation import plan
    from facedetail.driving import load_drive
    from facedetail.io import open_source
    from facedetail.model_file import load_model
    from facedetail.synthesis import Synthesizer

    model = load_model(model_path)
    drive = load_drive(drive_path, model)
    fill = Synthesizer(model)
    if fill._arrays.mouth is None:
        return {"model": Path(model_path).stem, "skipped": "the model's points have no lips"}
    stretch = fill.replace(mouth_interior="stretch")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the clamp warning animate prints
        p = plan(fill, drive.points)
    amounts = np.array([fill._arrays.mouth.amount(t) for t in p.targets])
    frames = np.flatnonzero(amounts > 0)
    offset = np.asarray(model.box[:2], float)
    rows: dict[str, list[float]] = {"fill": [], "stretch": [], "fill_lum": [], "stretch_lum": []}
    shown = frames[np.argsort(-amounts[frames], kind="stable")[:3]] if len(frames) else []
    pictures = []
    driver = list(open_source(drive_path).iter_frames()) if save is not None else None
    for t in frames:
        where = _opening(p.targets[t], offset, model.frame_size)
        crops = []
        for name, synth in (("stretch", stretch), ("fill", fill)):
            out = synth.render(synth.canvas(p.selection(t)), p.targets[t])
            lum = _luma(out)
            across = np.abs(np.diff(lum, axis=1))
            rows[name].append(float(across[where[:, 1:] & where[:, :-1]].mean()))
            rows[f"{name}_lum"].append(float(lum[where].mean()))
            if t in shown:
                crops.append(_crop(out, p.targets[t] + offset))
        if t in shown and driver is not None:
            d = driver[drive.span[t]]
            h = crops[0].shape[0]
            d = cv2.resize(d, (round(d.shape[1] * h / d.shape[0]), h), interpolation=cv2.INTER_AREA)
            pictures.append(np.concatenate([d, *crops], axis=1))
    result = {
        "model": Path(model_path).stem,
        "drive": Path(drive_path).stem,
        "frames": len(p.targets),
        "filled_frames": len(frames),
        "whole_frames": int((amounts >= 1).sum()),
        "widest_prototype_gap_px": round(fill._arrays.mouth.widest, 2),
    }
    for key, values in rows.items():
        if values:
            result[f"{key if key.endswith('lum') else key + '_streaks'}_mean"] = round(
                float(np.mean(values)), 2
            )
    if save is not None and pictures:
        width = min(im.shape[1] for im in pictures)  # the crops differ by a few pixels
        rows_ = np.concatenate([im[:, :width] for im in pictures], axis=0)
        path = save / f"{result['model']}-by-{result['drive']}.png"
        cv2.imwrite(str(path), cv2.cvtColor(rows_, cv2.COLOR_RGB2BGR))
        result["picture"] = str(path)
    return result


def _crop(frame: np.ndarray, points: np.ndarray, scale: int = 2) -> np.ndarray:
    """The mouth (points 48-67) with a margin, enlarged."""
    mouth = points[48:68]
    lo, hi = mouth.min(axis=0), mouth.max(axis=0)
    size = max(hi - lo) * 0.8 + 10
    centre = (lo + hi) / 2
    x0, y0 = np.maximum(np.round(centre - size).astype(int), 0)
    x1, y1 = np.round(centre + size).astype(int)
    part = frame[y0:y1, x0:x1]
    return cv2.resize(part, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pairs", nargs="+", help="MODEL.fdm:DRIVE.mp4")
    ap.add_argument("--save", type=Path, help="folder for the pictures")
    args = ap.parse_args(argv)
    if args.save is not None:
        args.save.mkdir(parents=True, exist_ok=True)
    out = []
    for pair in args.pairs:
        model_path, _, drive_path = pair.rpartition(":")
        out.append(measure_pair(model_path, drive_path, args.save))
        print(json.dumps(out[-1]), file=sys.stderr)
    print(json.dumps({"pairs": out}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
