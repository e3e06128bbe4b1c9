"""Does the synthesized face reach its control points?  Measured by an independent tracker.

Usage::

    PYTHONPATH=src python benchmarks/warp_accuracy.py MODEL.fdm [MODEL.fdm ...]
        [--frames 30] [--modes auto blend] [--save DIR]

For each model, on held-out frames of its own clip (at least 5 frames from
every prototype, :func:`facedetail.evaluation.held_out_frames`), every frame is
synthesized from its own dlib-tracked points in each mode and rendered with
each warp below; real and synthesized frames are re-tracked with MediaPipe's
face mesh (``independent.py``) and compared:

- ``landmark_px``: mean distance over the 478 points after removing the
  similarity that best fits all of them (``landmark_px_stable``: fitted on
  points expressions barely move);
- ``mouth_err_pct``: mean |opening - real| / real of the inner-lip gap on the
  open-mouth frames (real opening above the median of the measured frames),
  ``mouth_signed_pct`` its signed mean (positive: too open), ``mouth_err_px``
  the same in pixels, ``mouth_err_pct_wide`` on the wide-open frames only (at
  least half the largest real opening), where a relative error is not a
  ratio of two near-zero gaps;
- ``self_px``: MediaPipe's own disagreement: the real frame moved by (2, 1) px
  and tracked again, error after undoing the move (the floor); ``neutral_px``:
  the model's neutral frame against each real frame (doing nothing).

Warps (each maps every output pixel to the reference geometry, as
``Synthesizer.render``'s field does):

- ``bn3``, ``bn1``: facedetail's Beier–Neely field, ``warp_step`` 3 and 1;
- ``pwa``: piecewise affine on a Delaunay mesh of the control points (and a
  ring of fixed points around the canvas), exact at the points;
- ``tps``: thin-plate spline through the points (scipy ``RBFInterpolator``),
  exact at the points;
- ``bn+tps``: Beier–Neely plus a thin-plate spline of its miss at the
  points: Beier–Neely's field between points, exact at them.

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
from scipy.interpolate import RBFInterpolator
from scipy.ndimage import map_coordinates
from scipy.spatial import Delaunay

sys.path.insert(0, str(Path(__file__).resolve().parent))
import independent

WARPS = ("bn3", "bn1", "pwa", "tps", "bn+tps")


# ------------------------------------------------------------------- warps
def _ring(shape: tuple[int, int], points: np.ndarray, n: int = 6) -> np.ndarray:
    """Fixed points on a box around the canvas and the points: the warp is the identity there."""
    h, w = shape
    lo = np.minimum(points.min(0), 0) - 8
    hi = np.maximum(points.max(0), [w - 1, h - 1]) + 8
    t = np.linspace(0, 1, n, endpoint=False)
    x0, y0, x1, y1 = lo[0], lo[1], hi[0], hi[1]
    top = np.stack([x0 + t * (x1 - x0), np.full(n, y0)], 1)
    right = np.stack([np.full(n, x1), y0 + t * (y1 - y0)], 1)
    bottom = np.stack([x1 - t * (x1 - x0), np.full(n, y1)], 1)
    left = np.stack([np.full(n, x0), y1 - t * (y1 - y0)], 1)
    return np.concatenate([top, right, bottom, left])


def _grid(shape: tuple[int, int]) -> np.ndarray:
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
    return np.stack([xx.ravel(), yy.ravel()], 1).astype(np.float64)


def _unique(target: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop repeated target points (interpolation through them would be singular)."""
    _, keep = np.unique(np.round(target, 6), axis=0, return_index=True)
    keep = np.sort(keep)
    return target[keep], reference[keep]


def pwa_map(target: np.ndarray, reference: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Piecewise-affine source map: Delaunay triangles of the target points, barycentric map.

    Triangles are rasterized into a label image (cv2.fillConvexPoly, 1/16 px
    vertices); the few pixels no triangle covered take scipy's ``find_simplex``.
    """
    ring = _ring(shape, target)
    t, r = _unique(np.concatenate([target, ring]), np.concatenate([reference, ring]))
    tri = Delaunay(t)
    label = np.full(shape, -1, np.int32)
    for k, simplex in enumerate(tri.simplices):
        poly = np.round(t[simplex] * 16).astype(np.int32)
        cv2.fillConvexPoly(label, poly, int(k), lineType=cv2.LINE_8, shift=4)
    xy = _grid(shape)
    s = label.ravel().copy()
    loose = s < 0
    if loose.any():
        s[loose] = tri.find_simplex(xy[loose])
    # The affine map of every triangle: [x y 1] @ coef = reference position.
    tp = np.concatenate([t[tri.simplices], np.ones((len(tri.simplices), 3, 1))], 2)
    coef = np.linalg.solve(tp, r[tri.simplices])  # (triangles, 3, 2)
    inside = s >= 0
    out = xy.copy()
    c = coef[s[inside]]
    p = xy[inside]
    out[inside] = p[:, :1] * c[:, 0] + p[:, 1:] * c[:, 1] + c[:, 2]
    return out.reshape(*shape, 2).astype(np.float32)


def tps_map(
    target: np.ndarray, values: np.ndarray, shape: tuple[int, int], base: np.ndarray | None = None
) -> np.ndarray:
    """Thin-plate spline through (target -> values) displacement, added to ``base`` or identity.

    The spline is evaluated every 2 px and interpolated bilinearly in between
    (it is smooth; at the points this misses by a few hundredths of a pixel,
    see ``warp_point_miss_px``).
    """
    ring = _ring(shape, target)
    t = np.concatenate([target, ring])
    v = np.concatenate([values, np.zeros_like(ring)])
    t, v = _unique(t, v)
    rbf = RBFInterpolator(t, v, kernel="thin_plate_spline")
    h, w = shape
    ys, xs = np.arange(0, h + 1, 2), np.arange(0, w + 1, 2)
    yy, xx = np.meshgrid(ys, xs, indexing="ij")
    coarse = rbf(np.stack([xx.ravel(), yy.ravel()], 1).astype(np.float64))
    coarse = coarse.reshape(len(ys), len(xs), 2).astype(np.float32)
    fy, fx = np.mgrid[0:h, 0:w].astype(np.float32)
    disp = cv2.remap(coarse, fx / 2, fy / 2, cv2.INTER_LINEAR)
    start = np.stack([fx, fy], -1) if base is None else base
    return (start + disp).astype(np.float32)


def sample_map(src: np.ndarray, points: np.ndarray) -> np.ndarray:
    """A source map's value at (sub-pixel) points, bilinear."""
    coords = [points[:, 1], points[:, 0]]
    return np.stack(
        [map_coordinates(src[..., c], coords, order=1, mode="nearest") for c in (0, 1)], 1
    )


class WarpSynth:
    """facedetail's render with the warp field swapped (Synthesizer.render, other ``src``)."""

    def __init__(self, synth) -> None:
        self.synth = synth
        self.step1 = synth.replace(warp_step=1)

    def bn_map(self, target: np.ndarray, step: int) -> np.ndarray:
        from facedetail._beier_neely import field_map
        from facedetail.alignment import warp_lines

        s = self.synth
        m, arrays = s._model, s._arrays
        return field_map(
            warp_lines(m.segments, target, arrays.border),
            arrays.reference_lines,
            m.canvas_shape,
            *m.config.warp,
            step=step,
        )

    def src_map(self, warp: str, target: np.ndarray) -> np.ndarray:
        m = self.synth._model
        shape = m.canvas_shape
        if warp == "bn3":
            return self.bn_map(target, 3)
        if warp == "bn1":
            return self.bn_map(target, 1)
        if warp == "pwa":
            return pwa_map(target, m.reference, shape)
        if warp == "tps":
            return tps_map(target, m.reference - target, shape)
        if warp == "bn+tps":
            base = self.bn_map(target, 3)
            miss = m.reference - sample_map(base, target)
            return tps_map(target, miss, shape, base=base)
        raise ValueError(warp)

    def render(self, canvas: np.ndarray, target: np.ndarray, warp: str | np.ndarray) -> np.ndarray:
        """Synthesizer.render with another warp (a name or its source map), the rest unchanged."""
        from facedetail.alignment import _YCC_TO_RGB
        from facedetail.synthesis import _kernels
        from facedetail.synthesis.synthesizer import _CV2_INTERPOLATION

        s = self.synth
        m, arrays = s._model, s._arrays
        rgb = np.empty(canvas.shape, np.float32)
        _kernels._compose_kernel(
            np.ascontiguousarray(canvas, dtype=np.float32),
            _YCC_TO_RGB,
            arrays.face_alpha,
            arrays.neutral_rgb,
            rgb,
        )
        src = self.src_map(warp, target) if isinstance(warp, str) else warp
        warped = cv2.remap(
            rgb,
            src[..., 0],
            src[..., 1],
            _CV2_INTERPOLATION[s.interpolation],
            borderMode=cv2.BORDER_REPLICATE,
        )
        frame = m.neutral_frame.copy()
        x0, y0, bw, bh = m.box
        _kernels._paste_kernel(warped, arrays.paste_alpha, frame[y0 : y0 + bh, x0 : x0 + bw])
        return frame

    def canvas(self, points: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray]:
        s = self.synth
        target = s.canvas_points(points)
        w, _ = s.weights(target, whole_face=s.whole_face(mode))
        sel = s.select(s.mode_weights(w, mode), mode)
        return s.canvas(sel), target


def point_miss(ws: WarpSynth, src: np.ndarray, target: np.ndarray) -> float:
    """How far (px) a source map sends the target points from their reference points."""
    return float(np.linalg.norm(sample_map(src, target) - ws.synth._model.reference, axis=1).mean())


# ------------------------------------------------------------------ measure
def measure_model(path: str, n_frames: int, modes: list[str], save: Path | None) -> dict:
    from facedetail.evaluation import held_out_frames
    from facedetail.io import open_source
    from facedetail.model_file import load_model
    from facedetail.synthesis import Synthesizer
    from facedetail.tracking import track_source

    t0 = time.perf_counter()
    model = load_model(path)
    source = open_source(model.source)
    track = track_source(source)
    frames_idx = held_out_frames(
        len(track.points), model.prototype_frames, track.found, 5, n_frames
    )
    real = source.read(frames_idx)
    synth = Synthesizer(model)
    ws = WarpSynth(synth)

    # One check that the wrapper is facedetail's render: bn3 must give render's frame.
    c, tg = ws.canvas(track.points[frames_idx[0]], modes[0])
    same = np.abs(ws.render(c, tg, "bn3").astype(int) - synth.render(c, tg).astype(int)).max()
    assert same == 0, f"wrapper differs from Synthesizer.render by {same}"

    images = list(real)
    shift = np.float32([[1, 0, 2], [0, 1, 1]])
    images += [
        cv2.warpAffine(f, shift, f.shape[1::-1], borderMode=cv2.BORDER_REPLICATE) for f in real
    ]
    images.append(model.neutral_frame)
    keys, misses, seconds = [], {w: [] for w in WARPS}, {w: [] for w in WARPS}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k, t in enumerate(frames_idx):
            pts = track.points[t]
            target = synth.canvas_points(pts)
            maps = {}
            for warp in WARPS:  # the warp depends on the points only, not on the mode
                t1 = time.perf_counter()
                maps[warp] = ws.src_map(warp, target)
                seconds[warp].append(time.perf_counter() - t1)
                misses[warp].append(point_miss(ws, maps[warp], target))
            for mode in modes:
                canvas, _ = ws.canvas(pts, mode)
                for warp in WARPS:
                    images.append(ws.render(canvas, target, maps[warp]))
                    keys.append((k, mode, warp))
    t_synth = time.perf_counter() - t0
    marks = independent.track(images)
    n = len(frames_idx)
    mr, ms, mn, msyn = marks[:n], marks[n : 2 * n], marks[2 * n], marks[2 * n + 1 :]
    ms = ms - np.array([2.0, 1.0])

    ok = ~np.isnan(mr).any(axis=(1, 2))
    self_all = [independent.landmark_error(ms[i], mr[i]) for i in range(n) if ok[i]]
    self_raw = [float(np.linalg.norm(ms[i] - mr[i], axis=1).mean()) for i in range(n) if ok[i]]
    neutral = [independent.landmark_error(mn, mr[i]) for i in range(n) if ok[i]]
    real_open = np.array([independent.mouth_opening(mr[i]) if ok[i] else np.nan for i in range(n)])
    open_frames = real_open > np.nanmedian(real_open)
    wide = real_open >= 0.5 * np.nanmax(real_open)
    shifted_open = np.array(
        [independent.mouth_opening(independent.align(ms[i], mr[i])) for i in range(n)]
    )
    self_mouth = np.abs(shifted_open - real_open)[open_frames] / real_open[open_frames]

    per: dict[tuple[str, str], dict[str, list]] = {}
    lost = 0
    for (k, mode, warp), lm in zip(keys, msyn, strict=True):
        rec = per.setdefault(
            (mode, warp), {"all": [], "stable": [], "mouth": [], "px": [], "wide": []}
        )
        if not ok[k] or np.isnan(lm).any():
            lost += 1
            continue
        rec["all"].append(independent.landmark_error(lm, mr[k]))
        rec["stable"].append(independent.landmark_error(lm, mr[k], "stable"))
        if open_frames[k]:
            op = independent.mouth_opening(independent.align(lm, mr[k]))
            rec["mouth"].append((op - real_open[k]) / real_open[k])
            rec["px"].append(op - real_open[k])
            if wide[k]:
                rec["wide"].append((op - real_open[k]) / real_open[k])

    results = {}
    for (mode, warp), rec in per.items():
        mouth = np.array(rec["mouth"])
        results.setdefault(mode, {})[warp] = {
            "landmark_px": round(float(np.mean(rec["all"])), 3),
            "landmark_px_stable": round(float(np.mean(rec["stable"])), 3),
            "mouth_err_pct": round(100 * float(np.mean(np.abs(mouth))), 1),
            "mouth_signed_pct": round(100 * float(np.mean(mouth)), 1),
            "mouth_err_px": round(float(np.mean(np.abs(rec["px"]))), 2),
            "mouth_signed_px": round(float(np.mean(rec["px"])), 2),
            "mouth_err_pct_wide": round(100 * float(np.mean(np.abs(rec["wide"]))), 1),
            "mouth_signed_pct_wide": round(100 * float(np.mean(rec["wide"])), 1),
            "mouth_signed_px_per_open_frame": [round(float(v), 2) for v in rec["px"]],
        }
    self_px = float(np.mean(self_all))
    if save is not None:
        _save(save, Path(path).stem, frames_idx, real, images[2 * n + 1 :], keys, real_open)
    return {
        "model": str(path),
        "clip": model.source,
        "frames": frames_idx,
        "n_open_frames": int(open_frames.sum()),
        "n_wide_frames": int(wide.sum()),
        "real_opening_px": [round(float(v), 2) for v in real_open],
        "self_px": round(self_px, 3),
        "self_px_raw_shift": round(float(np.mean(self_raw)), 3),
        "self_mouth_err_pct": round(100 * float(np.mean(self_mouth)), 1),
        "goal_px": round(1.5 * self_px, 3),
        "neutral_px": round(float(np.mean(neutral)), 3),
        "results": results,
        "warp_point_miss_px": {w: round(float(np.mean(v)), 3) for w, v in misses.items()},
        "warp_seconds": {w: round(float(np.median(v)), 3) for w, v in seconds.items()},
        "lost_faces": lost,
        "seconds_synthesis": round(t_synth, 1),
    }


def _save(folder: Path, name: str, frames_idx, real, synth_images, keys, real_open) -> None:
    """The most open mouth: real and every (mode, warp), for looking at."""
    folder.mkdir(parents=True, exist_ok=True)
    k = int(np.nanargmax(real_open))
    cv2.imwrite(str(folder / f"{name}-{frames_idx[k]}-real.png"), real[k][..., ::-1])
    for (kk, mode, warp), img in zip(keys, synth_images, strict=True):
        if kk == k:
            tag = warp.replace("+", "_")
            cv2.imwrite(str(folder / f"{name}-{frames_idx[k]}-{mode}-{tag}.png"), img[..., ::-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="+")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--modes", nargs="+", default=["auto", "blend"])
    ap.add_argument("--save", type=Path, default=None)
    args = ap.parse_args(argv)
    reason = independent.skip_reason()
    if reason:
        print(json.dumps({"skipped": reason}))
        return 0
    out = {"warps": list(WARPS), "models": []}
    for path in args.models:
        out["models"].append(measure_model(path, args.frames, args.modes, args.save))
        print(json.dumps(out["models"][-1]), file=sys.stderr, flush=True)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
