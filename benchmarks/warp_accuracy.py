"""Does the synthesized face reach its control points?  Measured by an independent tracker.

Usage::

    PYTHONPATH=src python benchmarks/warp_accuracy.py MODEL.fdm [MODEL.fdm ...]
        [--frames 30] [--modes auto blend] [--warps bn3 pwa ...] [--save DIR]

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
  the model's neutral frame against each real frame (doing nothing);
- ``part_px`` (per result), ``self_part_px``, ``neutral_part_px``: the same mean
  distance over each face part's points (``_face_parts.py``: MediaPipe's
  ``FACEMESH_*`` lips, eyes with irises, brows, nose, face oval as ``contour``,
  and the skin between them split into ``forehead``, ``mouth_surround`` and
  ``cheeks``; ``part_points`` their sizes), after the one similarity fitted on all
  478 points, so the point-weighted mean of the parts is ``landmark_px``;
- two floors, per warp, with their ``landmark_px``, ``part_px`` and
  ``mouth_err_pct_wide``: ``perfect_texture``, the real frame itself aligned to the
  reference geometry as the build aligns a prototype (the model's own ``align``)
  and rendered back onto its points as a synthesized canvas is, so what is left is
  the warp's round trip (folds, resampling), the face alpha and the paste, not the
  synthesis; ``round_trip``, that aligned frame warped back by the warp's map and put
  in its canvas box of the real frame moved to the neutral's head position (the warp's
  round trip alone: no face alpha, no neutral frame around the face);
  ``neutral_warped``, the neutral prototype's canvas rendered onto the frame's points
  (the warp with no expression texture).  So ``round_trip - self`` is what the warp
  loses, ``perfect_texture - round_trip`` what the face alpha and the paste into the
  neutral frame lose, ``landmark_px - perfect_texture`` what the synthesized texture
  loses.

Warps (each maps every output pixel to the reference geometry, as
``Synthesizer.warp_map`` does; the frames are ``Synthesizer.render``'s):

- ``bn3``, ``bn1``: facedetail's Beier–Neely warp, ``SynthesisSettings(warp="beier_neely")``
  with ``warp_step`` 3 and 1;
- ``pwa``: facedetail's piecewise-affine warp, ``SynthesisSettings(warp="piecewise_affine")``
  (the reference points' fixed Delaunay mesh plus a ring on the canvas border), exact at the
  points; ``folded_triangles_per_frame`` counts the mesh triangles a target turns over;

Earlier versions also measured a thin-plate spline through the points (``tps``) and
Beier–Neely plus a spline of its miss (``bn+tps``).  On all four shared clips (24 held-out
frames each) piecewise affine had lower landmark error than both (man-mouth 0.98 against
1.33 and 1.08 px, woman-eyes 0.71 / 0.89 / 0.77, man-pucker 0.76 / 1.40 / 1.05,
woman-frown 2.02 / 2.18 / 2.23, mode ``auto``), and the splines opened woman-eyes' closed lips
by 3.5 px (an S-shaped fold, ``docs/measurements.md``) where neither library warp did; their
one better number (woman-frown's wide-open mouths, ``bn+tps`` 10.6 %) Beier–Neely matches.
So they were dropped.

Two refinements of the mesh were measured too (commit 9863a96, models rebuilt with each,
24 frames, mode ``auto``; landmark px plain / thin-plate-spline gap vertices / Catmull-Rom
lip-contour midpoints): man-mouth 0.825 / 0.878 / 0.821, man-pucker 0.576 / 0.598 / 0.582,
woman-eyes 0.601 / 0.593 / 0.601, woman-frown 1.935 / 1.872 / 1.884 (on 48 frames man-mouth
0.837 / 0.882 and man-pucker 0.584 / 0.607 for the spline).  The spline's vertices brought
``neutral_warped`` down (man-mouth 1.96 to 1.89) but the synthesis up; the lip midpoints
changed nothing but doubled the folded triangles.  Neither was kept.

``--warps`` picks some of them (default all); ``--dump DIR`` writes every tracked face
(``NAME.marks.npz``: real, shifted, neutral, then one per ``keys`` entry) for looking into
without tracking again.  ``ratio_to_self`` is
``landmark_px / self_px``; issue 13's goal is at most 1.5.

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
from scipy.ndimage import map_coordinates

from facedetail.alignment import rgb_to_ycc, warp_to_reference
from facedetail.synthesis import Synthesizer

sys.path.insert(0, str(Path(__file__).resolve().parent))
import independent
from _face_parts import PART_NAMES, face_parts, part_errors

# ------------------------------------------------------------------- warps
WARPS = {"bn3": ("beier_neely", 3), "bn1": ("beier_neely", 1), "pwa": ("piecewise_affine", 3)}
"""The rows: facedetail's own warps, ``SynthesisSettings(warp=..., warp_step=...)``."""


def sample_map(src: np.ndarray, points: np.ndarray) -> np.ndarray:
    """A source map's value at (sub-pixel) points, bilinear."""
    coords = [points[:, 1], points[:, 0]]
    return np.stack(
        [map_coordinates(src[..., c], coords, order=1, mode="nearest") for c in (0, 1)], 1
    )


class Warps:
    """One synthesizer per warp of :data:`WARPS`, sharing the model's precomputed arrays."""

    def __init__(self, model) -> None:
        self.synth = Synthesizer(model)
        self.lib = {w: self.synth.replace(warp=k, warp_step=s) for w, (k, s) in WARPS.items()}

    def canvas(self, points: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray]:
        """The mode's synthesized canvas (reference geometry) and the canvas target points."""
        s = self.synth
        target = s.canvas_points(points)
        w, _ = s.weights(target, whole_face=s.whole_face(mode))
        sel = s.select(s.mode_weights(w, mode), mode)
        return s.canvas(sel), target


def point_miss(ws: Warps, src: np.ndarray, target: np.ndarray) -> np.ndarray:
    """How far (px) a source map sends each target point from its reference point.

    Sampled bilinearly, so where the map jumps (piecewise affine where closed lips bring the
    upper and lower inner-lip points within a pixel of each other, but not their reference
    points) the sample mixes both sides: the median says more than the mean there.
    """
    return np.linalg.norm(sample_map(src, target) - ws.synth.model.reference, axis=1)


def folded_triangles(ws: Warps, target: np.ndarray) -> int:
    """Triangles of the library's fixed mesh that the target turns over (area sign flips).

    On the fixed mesh a turned-over triangle is where piecewise affine folds
    the image (lips crossing, say); it is 0 when the target keeps the
    reference's triangle orientations.
    """
    mesh = ws.synth._arrays.mesh
    ref, tgt = mesh.vertices(ws.synth.model.reference), mesh.vertices(target)

    def signed(v: np.ndarray) -> np.ndarray:
        a, b, c = v[mesh.triangles[:, 0]], v[mesh.triangles[:, 1]], v[mesh.triangles[:, 2]]
        return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])

    return int((np.sign(signed(ref)) != np.sign(signed(tgt))).sum())


def aligned_real(model, frame: np.ndarray, points: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The real frame in the reference geometry (RGB 0..1), aligned as the build aligns a
    prototype.

    As a canvas, rendered onto the frame's own points, it is what a perfect texture would
    give: what is left is the warp's round trip (folds, resampling), the face alpha and the
    paste, not the synthesis.
    """
    rgb, _ = warp_to_reference(
        frame,
        target,
        model.reference,
        model.segments,
        model.pose_similarity(points),
        model.box,
        model.config.warp,
        model.config.interpolation,
        align=model.config.align,
    )
    return rgb


FLOORS = ("perfect_texture", "round_trip", "neutral_warped")
"""The rows that are not synthesized frames (``measure_model``'s ``keys``)."""

_CV2 = {"bicubic": cv2.INTER_CUBIC, "lanczos": cv2.INTER_LANCZOS4, "bilinear": cv2.INTER_LINEAR}


def round_trip(synth, frame: np.ndarray, points: np.ndarray, target, rgb) -> np.ndarray:
    """The real frame in the neutral's head position with its canvas box replaced by
    :func:`aligned_real` warped back by ``synth.warp_map``: the warp's round trip alone,
    no face alpha, no neutral frame around the face."""
    m = synth.model
    posed = cv2.warpAffine(
        frame,
        m.pose_similarity(points),
        frame.shape[1::-1],
        flags=cv2.INTER_CUBIC,
        borderMode=cv2.BORDER_REPLICATE,
    )
    src = synth.warp_map(target)
    face = cv2.remap(
        rgb, src[..., 0], src[..., 1], _CV2[synth.interpolation], borderMode=cv2.BORDER_REPLICATE
    )
    x0, y0, bw, bh = m.box
    posed[y0 : y0 + bh, x0 : x0 + bw] = np.round(np.clip(face, 0.0, 1.0) * 255.0).astype(np.uint8)
    return posed


def part_px(lm: np.ndarray, real: np.ndarray, parts: dict[str, np.ndarray]) -> np.ndarray:
    """Per-part mean distance (px) after the similarity fitted on all 478 points (as
    ``landmark_px``, so the parts' point-weighted mean is ``landmark_px``)."""
    return part_errors(independent.align(lm, real), real, parts)


def part_table(rows: list[np.ndarray]) -> dict[str, float]:
    mean = np.mean(rows, axis=0)
    return {k: round(float(v), 3) for k, v in zip(PART_NAMES, mean, strict=True)}


# ------------------------------------------------------------------ measure
def measure_model(
    path: str,
    n_frames: int,
    modes: list[str],
    warps: list[str],
    save: Path | None,
    dump: Path | None = None,
) -> dict:
    from facedetail.evaluation import held_out_frames
    from facedetail.io import open_source
    from facedetail.model_file import load_model
    from facedetail.tracking import track_source

    t0 = time.perf_counter()
    model = load_model(path)
    source = open_source(model.source)
    track = track_source(source)
    frames_idx = held_out_frames(
        len(track.points), model.prototype_frames, track.found, 5, n_frames
    )
    real = source.read(frames_idx)
    ws = Warps(model)
    synth = ws.synth

    images = list(real)
    shift = np.float32([[1, 0, 2], [0, 1, 1]])
    images += [
        cv2.warpAffine(f, shift, f.shape[1::-1], borderMode=cv2.BORDER_REPLICATE) for f in real
    ]
    images.append(model.neutral_frame)
    keys, seconds = [], {w: [] for w in warps}
    misses: dict[str, list[np.ndarray]] = {w: [] for w in warps}
    folds = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k, t in enumerate(frames_idx):
            pts = track.points[t]
            target = synth.canvas_points(pts)
            folds.append(folded_triangles(ws, target))
            for warp in warps:  # the warp depends on the points only, not on the mode
                t1 = time.perf_counter()
                src = ws.lib[warp].warp_map(target)
                seconds[warp].append(time.perf_counter() - t1)
                misses[warp].append(point_miss(ws, src, target))
            for mode in modes:
                canvas, _ = ws.canvas(pts, mode)
                for warp in warps:  # Synthesizer.render as it is (it makes its map again)
                    images.append(ws.lib[warp].render(canvas, target))
                    keys.append((k, mode, warp))
            rgb = aligned_real(model, real[k], pts, target)
            perfect = rgb_to_ycc(rgb)
            for warp in warps:
                images.append(ws.lib[warp].render(perfect, target))
                keys.append((k, "perfect_texture", warp))
                images.append(round_trip(ws.lib[warp], real[k], pts, target, rgb))
                keys.append((k, "round_trip", warp))
                images.append(ws.lib[warp].render(model.images[0], target))
                keys.append((k, "neutral_warped", warp))
    t_synth = time.perf_counter() - t0
    marks = independent.track(images)
    if dump is not None:  # every tracked face, for looking into without tracking again
        dump.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            dump / f"{Path(path).stem}.marks.npz",
            marks=marks,
            frames=np.asarray(frames_idx),
            keys=np.array([f"{k}|{mode}|{warp}" for k, mode, warp in keys]),
            points=np.asarray([track.points[t] for t in frames_idx]),
        )
    n = len(frames_idx)
    mr, ms, mn, msyn = marks[:n], marks[n : 2 * n], marks[2 * n], marks[2 * n + 1 :]
    ms = ms - np.array([2.0, 1.0])

    ok = ~np.isnan(mr).any(axis=(1, 2))
    self_all = [independent.landmark_error(ms[i], mr[i]) for i in range(n) if ok[i]]
    parts = face_parts(mn if not np.isnan(mn).any() else mr[np.flatnonzero(ok)[0]])
    self_parts = [part_px(ms[i], mr[i], parts) for i in range(n) if ok[i]]
    neutral_parts = [part_px(mn, mr[i], parts) for i in range(n) if ok[i]]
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
            (mode, warp), {"all": [], "stable": [], "mouth": [], "px": [], "wide": [], "parts": []}
        )
        if not ok[k] or np.isnan(lm).any():
            lost += 1
            continue
        rec["all"].append(independent.landmark_error(lm, mr[k]))
        rec["parts"].append(part_px(lm, mr[k], parts))
        rec["stable"].append(independent.landmark_error(lm, mr[k], "stable"))
        if open_frames[k]:
            op = independent.mouth_opening(independent.align(lm, mr[k]))
            rec["mouth"].append((op - real_open[k]) / real_open[k])
            rec["px"].append(op - real_open[k])
            if wide[k]:
                rec["wide"].append((op - real_open[k]) / real_open[k])

    self_px = float(np.mean(self_all))
    results = {}
    for (mode, warp), rec in per.items():
        mouth = np.array(rec["mouth"])
        results.setdefault(mode, {})[warp] = {
            "landmark_px": round(float(np.mean(rec["all"])), 3),
            "landmark_px_stable": round(float(np.mean(rec["stable"])), 3),
            "ratio_to_self": round(float(np.mean(rec["all"])) / self_px, 2),
            "mouth_err_pct": round(100 * float(np.mean(np.abs(mouth))), 1),
            "mouth_signed_pct": round(100 * float(np.mean(mouth)), 1),
            "mouth_err_px": round(float(np.mean(np.abs(rec["px"]))), 2),
            "mouth_signed_px": round(float(np.mean(rec["px"])), 2),
            "mouth_err_pct_wide": round(100 * float(np.mean(np.abs(rec["wide"]))), 1),
            "mouth_signed_pct_wide": round(100 * float(np.mean(rec["wide"])), 1),
            "mouth_signed_px_per_open_frame": [round(float(v), 2) for v in rec["px"]],
            "part_px": part_table(rec["parts"]),
        }
    if save is not None:
        _save(save, Path(path).stem, frames_idx, real, images[2 * n + 1 :], keys, real_open)
    floors = {name: results.pop(name) for name in FLOORS}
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
        "part_points": {k: len(parts[k]) for k in PART_NAMES},
        "self_part_px": part_table(self_parts),
        "neutral_part_px": part_table(neutral_parts),
        "results": results,
        **{
            floor: {
                w: {
                    k: floors[floor][w][k] for k in ("landmark_px", "part_px", "mouth_err_pct_wide")
                }
                for w in warps
            }
            for floor in FLOORS
        },
        "warp_point_miss_px": {w: round(float(np.mean(v)), 3) for w, v in misses.items()},
        "warp_point_miss_px_median": {w: round(float(np.median(v)), 3) for w, v in misses.items()},
        "warp_seconds": {w: round(float(np.median(v)), 3) for w, v in seconds.items()},
        "mesh_triangles": len(ws.synth._arrays.mesh.triangles),
        "folded_triangles_per_frame": folds,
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
    ap.add_argument("--warps", nargs="+", default=list(WARPS), choices=list(WARPS))
    ap.add_argument("--save", type=Path, default=None)
    ap.add_argument("--dump", type=Path, default=None, help="folder for the tracked landmarks")
    args = ap.parse_args(argv)
    reason = independent.skip_reason()
    if reason:
        print(json.dumps({"skipped": reason}))
        return 0
    out = {"warps": args.warps, "models": []}
    for path in args.models:
        out["models"].append(
            measure_model(path, args.frames, args.modes, args.warps, args.save, args.dump)
        )
        print(json.dumps(out["models"][-1]), file=sys.stderr, flush=True)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
