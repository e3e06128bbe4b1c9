"""Pictures for judging a warp by eye: real | Beier–Neely | piecewise affine, mouth and eyes.

Usage::

    PYTHONPATH=src python benchmarks/warp_pictures.py MODEL.fdm --out DIR
        [--frames 24] [--mode auto] [--scale 2]

On the held-out frames ``warp_accuracy.py`` measures (at least 5 frames from every
prototype, ``--frames`` of them), takes the most open mouth and the most closed one
(dlib's signed inner-lip gap, points 61-63 against 67-65: the most closed is the one whose
upper lip crosses furthest below the lower one), synthesizes each from its own points with
``Synthesizer(model, warp="beier_neely")`` and ``warp="piecewise_affine"``, and writes
``NAME-FRAME-{mouth,eyes}.png``: the real frame moved into the neutral's head position
(``evaluation.pose_normalized``, where the synthesized face is), then the two warps, side by
side, cropped and enlarged ``--scale`` times with nearest-neighbour pixels (no smoothing that
would hide a crease along a triangle edge).  Prints the files written as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np

MOUTH = list(range(48, 68))
EYES = list(range(17, 27)) + list(range(36, 48))  # brows and eyes
WARPS = {"beier_neely": "beier-neely", "piecewise_affine": "piecewise-affine"}


def inner_gap(points: np.ndarray) -> float:
    """dlib's signed inner-lip gap (px): mean height of points 67-65 below 61-63.

    Negative where the upper inner lip crosses below the lower one (closed lips pressed
    together), which turns the reference's mouth-interior triangles over.
    """
    return float((points[[67, 66, 65], 1] - points[[61, 62, 63], 1]).mean())


def crop_box(points: np.ndarray, shape: tuple[int, int], pad: float = 0.35) -> tuple[int, ...]:
    """A box around points, widened by ``pad`` of its size on every side, inside the frame."""
    lo, hi = points.min(0), points.max(0)
    size = hi - lo
    lo, hi = lo - pad * size - 6, hi + pad * size + 6
    h, w = shape
    x0, y0 = max(0, int(lo[0])), max(0, int(lo[1]))
    x1, y1 = min(w, int(np.ceil(hi[0]))), min(h, int(np.ceil(hi[1])))
    return x0, y0, x1, y1


def labelled(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    cv2.putText(out, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def main(argv: list[str] | None = None) -> int:
    from facedetail.alignment import apply_affine
    from facedetail.evaluation import held_out_frames, pose_normalized
    from facedetail.io import open_source
    from facedetail.model_file import load_model
    from facedetail.synthesis import Synthesizer
    from facedetail.tracking import track_source

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--mode", default="auto")
    ap.add_argument("--scale", type=int, default=2)
    args = ap.parse_args(argv)

    model = load_model(args.model)
    source = open_source(model.source)
    track = track_source(source)
    idx = held_out_frames(len(track.points), model.prototype_frames, track.found, 5, args.frames)
    posed = [apply_affine(model.pose_similarity(track.points[t]), track.points[t]) for t in idx]
    gaps = np.array([inner_gap(p) for p in posed])
    chosen = {"open": idx[int(np.argmax(gaps))], "closed": idx[int(np.argmin(gaps))]}
    synths = {w: Synthesizer(model, warp=w) for w in WARPS}
    args.out.mkdir(parents=True, exist_ok=True)
    name = Path(args.model).stem
    written = []
    for kind, t in chosen.items():
        pts = track.points[t]
        real = pose_normalized(model, source.read([t])[0], pts)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            frames = {w: s.synthesize(pts, args.mode)[0] for w, s in synths.items()}
        neutral_pose = apply_affine(model.pose_similarity(pts), pts)
        for part, which in (("mouth", MOUTH), ("eyes", EYES)):
            x0, y0, x1, y1 = crop_box(neutral_pose[which], real.shape[:2])
            tiles = [("real", real)] + [(WARPS[w], f) for w, f in frames.items()]
            row = []
            for label, img in tiles:
                c = img[y0:y1, x0:x1]
                c = np.repeat(np.repeat(c, args.scale, axis=0), args.scale, axis=1)  # nearest
                row.append(labelled(c, label))
                row.append(np.full((c.shape[0], 4, 3), 255, np.uint8))
            path = args.out / f"{name}-{t}-{kind}-{part}.png"
            cv2.imwrite(str(path), np.concatenate(row[:-1], axis=1)[..., ::-1])
            written.append(str(path))
    out = {
        "model": args.model,
        "mode": args.mode,
        "frames": {k: int(v) for k, v in chosen.items()},
        "dlib_inner_gap_px": {k: round(float(gaps[idx.index(v)]), 2) for k, v in chosen.items()},
        "written": written,
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
