"""Texture alignment (issue 12 part 1): residual misalignment before and after, per clip.

For every clip: track it (dlib, stabilized, as ``build`` does), choose the 22
prototypes as ``build`` does, align them with ``texture="none"`` and with
``texture="flow"``, and measure on forehead and cheek tiles of the reference
geometry (placed from the reference shape's landmarks):

* ``dis``: |DIS optical flow| from the aligned neutral to each aligned
  prototype (a fresh DIS at full resolution with stride 2, on the plain
  luminance rather than its fine part: not quite the estimator the alignment
  uses), pooled over the tiles' pixels, median and p90;
* ``phase``: the shift of each tile found by phase correlation
  (:func:`cv2.phaseCorrelate`, Hann window, on the luminance's fine part): an
  estimator independent of DIS, median and p90 over tiles and prototypes;
* ``detail_rms``: RMS difference of the fine part (luminance minus a σ = 4 px
  blur, 0..255) between prototype and neutral inside the tiles, and
  ``detail_corr`` their correlation (higher: the texture lies more alike);
* expression kept: the texture flow's magnitude at the control points (all,
  and the eyes, brows and lips), inside the lips and the eyes, and the change
  of the aligned prototypes' luminance there (0..255), before vs after.

Tiles whose expression motion (control-point warp displacement against the
neutral) exceeds ``STILL_PX`` are reported apart as moving.

Usage::

    nice -n 15 env PYTHONPATH=src python benchmarks/texture_alignment.py \\
        [--clips DIR] [--cache DIR] [--only man-mouth,woman-eyes] [--pictures DIR] > texture.json

Prints one JSON object on stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from facedetail.actor import PrototypeChoice, choose_prototypes
from facedetail.alignment import (
    TextureFlow,
    align_prototypes,
    face_mask,
    face_size,
    normalize_tone,
    rgb_to_ycc,
    skin_mask,
    texture_weight,
)
from facedetail.figures import (
    _patch,
    save_figure,
    skin_patches,
    texture_flip_figure,
    texture_flip_gif,
    texture_flow_figure,
)
from facedetail.io import open_source, read_track, write_track
from facedetail.landmarks import scheme_for
from facedetail.tracking import track_source

#: A tile whose mean expression motion is below this (px) is skin that does not move.
STILL_PX = 1.5


def _crop(img: np.ndarray, tile: tuple[int, int, int]) -> np.ndarray:
    x, y, s = tile
    return img[y - s // 2 : y + s // 2, x - s // 2 : x + s // 2]


def _fine(y: np.ndarray) -> np.ndarray:
    y = y.astype(np.float32)
    return y - cv2.GaussianBlur(y, (0, 0), 4.0)


def _stats(values) -> dict[str, float]:
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        return {"median": float("nan"), "p90": float("nan"), "n": 0}
    return {
        "median": round(float(np.median(v)), 3),
        "p90": round(float(np.percentile(v, 90)), 3),
        "n": int(v.size),
    }


def misalignment(luma: np.ndarray, tile_sets: dict, still: dict) -> dict:
    """Residual misalignment of every prototype against the neutral (index 0) on the tiles."""
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    dis.setFinestScale(0)  # full resolution, denser patches than the alignment's estimator
    dis.setPatchStride(2)
    u8 = np.clip(luma * 255, 0, 255).astype(np.uint8)
    fine = [_fine(y * 255) for y in luma]
    out = {}
    for group, tl in tile_sets.items():
        for kind in ("still", "moving"):
            flow_px, phase, rms, corr = [], [], [], []
            for i in range(1, len(luma)):
                flow = dis.calc(u8[0], u8[i], None)
                mag = np.linalg.norm(flow, axis=-1)
                for k, t in enumerate(tl):
                    if still[group][i][k] != (kind == "still"):
                        continue
                    flow_px.append(_crop(mag, t).ravel())
                    a = _crop(fine[0], t).astype(np.float64)
                    b = _crop(fine[i], t).astype(np.float64)
                    win = cv2.createHanningWindow(a.shape[::-1], cv2.CV_64F)
                    (dx, dy), _ = cv2.phaseCorrelate(a, b, win)
                    phase.append(np.hypot(dx, dy))
                    rms.append(np.sqrt(np.mean((a - b) ** 2)))
                    corr.append(np.corrcoef(a.ravel(), b.ravel())[0, 1])
            out[f"{group}_{kind}"] = {
                "dis_px": _stats(np.concatenate(flow_px) if flow_px else []),
                "phase_px": _stats(phase),
                "detail_rms": _stats(rms),
                "detail_corr": _stats(corr),
            }
    return out


def expression_kept(before, after, flow, scheme, reference, shape) -> dict:
    """How much texture alignment moved the expression: flow at points and features, px."""
    ref = np.round(reference).astype(int)
    ref[:, 0] = np.clip(ref[:, 0], 0, shape[1] - 1)
    ref[:, 1] = np.clip(ref[:, 1], 0, shape[0] - 1)
    mag = np.linalg.norm(flow, axis=-1)  # (n, H, W)
    groups = scheme.groups
    res = {"points_all_max_px": round(float(mag[:, ref[:, 1], ref[:, 0]].max()), 4)}
    for name in ("eyes", "brows", "mouth", "jaw", "nose"):
        idx = list(groups[name])
        res[f"points_{name}_max_px"] = round(float(mag[:, ref[idx, 1], ref[idx, 0]].max()), 4)
    for name in ("outer_lips", "right_eye", "left_eye"):
        m = np.zeros(shape, np.uint8)
        cv2.fillPoly(m, [np.round(reference[list(groups[name])]).astype(np.int32)], 1)
        m = m.astype(bool)
        change = np.abs(after[:, m] - before[:, m]) * 255
        res[f"{name}_flow_max_px"] = round(float(mag[:, m].max()), 4)
        res[f"{name}_luma_change_max"] = round(float(change.max()), 4)
        res[f"{name}_luma_change_mean"] = round(float(change.mean()), 5)
    return res


def track_cached(clip: Path, cache: Path):
    path = cache / f"{clip.stem}.track.npz"
    source = open_source(clip)
    if path.exists():
        return source, read_track(path)
    track = track_source(source)
    write_track(path, track)
    return source, track


def write_pictures(out: Path, clip: str, y0, y1, flow, face, skin, patches, names) -> int:
    """The pictures ``inspect`` writes, for one clip; returns the prototype flipped."""
    out.mkdir(parents=True, exist_ok=True)
    save_figure(texture_flow_figure(flow, face, y0[0], names, True), out / f"{clip}_flow.png")
    mag = np.linalg.norm(flow, axis=-1)
    on = [np.mean([_patch(m, p).mean() for ps in patches.values() for p in ps]) for m in mag]
    i = int(np.argmax(on))
    lum = normalize_tone(np.stack([y0[0], y0[i], y1[i]]), skin, "match")
    save_figure(texture_flip_figure(*lum, patches, names[i]), out / f"{clip}_flip.png")
    for group, ps in patches.items():
        gif = texture_flip_gif(*lum, ps[0 if group == "cheek" else len(ps) // 2])
        (out / f"{clip}_flip_{group}.gif").write_bytes(gif)
    return i


def measure_clip(
    clip: Path, cache: Path, settings: TextureFlow, pictures: Path | None = None
) -> dict:
    source, track = track_cached(clip, cache)
    scheme = scheme_for(track.n_points, track.stable)
    chosen = choose_prototypes(source, track, scheme, PrototypeChoice())
    frames = source.read(chosen)
    points = track.points[chosen]
    t0 = time.perf_counter()
    plain = align_prototypes(frames, points, scheme)
    t1 = time.perf_counter()
    flowed = align_prototypes(frames, points, scheme, texture="flow", texture_settings=settings)
    t2 = time.perf_counter()
    shape = plain.images.shape[1:3]
    ref = plain.reference
    size = face_size(face_mask(shape, scheme, ref))
    tile_sets = skin_patches(scheme, ref, size)
    motion = np.linalg.norm(plain.displacement - plain.displacement[0], axis=-1)
    still = {
        g: [[float(_crop(motion[i], t).mean()) < STILL_PX for t in tl] for i in range(len(frames))]
        for g, tl in tile_sets.items()
    }
    y0 = np.stack([rgb_to_ycc(im)[..., 0] for im in plain.images])
    y1 = np.stack([rgb_to_ycc(im)[..., 0] for im in flowed.images])
    flow = flowed.texture_flow
    fmag = np.linalg.norm(flow[1:], axis=-1)
    weights = [texture_weight(shape, scheme, ref, motion[i], settings) for i in range(len(frames))]
    face = face_mask(shape, scheme, ref)
    flipped = None
    if pictures is not None:
        names = [f"frame {c}" for c in chosen]
        skin = skin_mask(shape, scheme, ref)
        i = write_pictures(pictures, clip.stem, y0, y1, flow, face, skin, tile_sets, names)
        flipped = names[i]
    return {
        "flipped": flipped,
        "clip": clip.name,
        "prototypes": [int(c) for c in chosen],
        "canvas": [int(shape[1]), int(shape[0])],
        "face_size_px": round(size, 1),
        "tile_side_px": tile_sets["forehead"][0][2],
        "align_s": {"none": round(t1 - t0, 2), "flow": round(t2 - t1, 2)},
        "texture_flow_px": {
            "face_median": round(float(np.median(fmag[:, face])), 3),
            "face_p90": round(float(np.percentile(fmag[:, face], 90)), 3),
            "max": round(float(fmag.max()), 3),
            "weight_mean_in_face": round(float(np.mean([w[face].mean() for w in weights[1:]])), 3),
        },
        "before": misalignment(y0, tile_sets, still),
        "after": misalignment(y1, tile_sets, still),
        "expression": expression_kept(y0, y1, flow, scheme, ref, shape),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default="/work/shared/data/clips")
    ap.add_argument("--cache", default="/tmp/facedetail-texture-bench")
    ap.add_argument("--only", default="", help="comma-separated clip names (no suffix)")
    for f in ("smooth", "max_shift", "margin", "motion", "consistency", "detail"):
        ap.add_argument(f"--{f.replace('_', '-')}", type=float, default=getattr(TextureFlow, f))
    ap.add_argument("--degree", type=int, default=TextureFlow.degree)
    ap.add_argument("--pictures", help="also write the inspect pictures of every clip here")
    args = ap.parse_args(argv)
    settings = TextureFlow(
        **{
            f: getattr(args, f)
            for f in ("smooth", "max_shift", "margin", "motion", "consistency", "detail", "degree")
        }
    )
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    clips = sorted(Path(args.clips).glob("*.mp4"))
    if args.only:
        wanted = set(args.only.split(","))
        clips = [c for c in clips if c.stem in wanted]
    result = {"settings": settings.__dict__, "still_px": STILL_PX, "clips": {}}
    for clip in clips:
        print(f"measuring {clip.name}", file=sys.stderr)
        pictures = Path(args.pictures) if args.pictures else None
        result["clips"][clip.stem] = measure_clip(clip, cache, settings, pictures)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
