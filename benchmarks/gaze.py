"""Does the synthesized face look where the real one looks?  Gaze on against off (prints JSON).

For each clip, every frame is tracked the way ``facedetail track --gaze on``
tracks it (:func:`facedetail.tracking.track_source` with ``gaze=True``:
dlib's 68 points and the two irises, ``dlib68_iris``), and MediaPipe's face
mesh (``refine_landmarks=True``, a tracker facedetail does not use; see
``independent.py``) tracks the same frames.  The frame whose irises
MediaPipe puts furthest to one side (both eyes open) is the *aside* frame.

Two models are built from the same track with the frames within
:data:`HOLD` of the aside frame kept out of the prototypes (so that it is
held out, and no prototype looks exactly that way): ``off`` from the 68
dlib points, ``on`` from all 70.  Then every held-out frame (at least
:data:`MIN_GAP` frames from every prototype of either model, an even sample
of at most ``--frames``, and the aside frame) is synthesized from its own
points by ``off`` and by ``on`` with each iris weight of ``--weights`` (the
weight of each iris centre in eq 12 against 1 for every other point,
:attr:`facedetail.landmarks.PointScheme.point_weights`), in the model's
neutral pose, and MediaPipe re-tracks the synthesized frames and the real
frames moved into that pose (:func:`facedetail.evaluation.pose_normalized`).

Per variant it reports, over the eyes that MediaPipe sees open in the real
frame (its lid gap over its iris diameter from ``OPEN_FROM``, as in
``iris_accuracy.py``):

- ``iris_px``: distance between the synthesized and the real iris centre;
- ``gaze_px``: the error of the iris's offset from the eye's corner midpoint
  along the eye (what gaze moves), in pixels;

and over the eyes MediaPipe sees shut in the real frame, the synthesized
eye's opening (a shut eye must stay shut: no iris).  For the aside frame it
gives each eye's gaze (offset along the eye per eye width) real, off and on.
Last, a gaze sweep: the neutral frame's iris points moved along the eyes by
:data:`SWEEP` eye widths, synthesized, and the slope of MediaPipe's gaze in
the output against the commanded change (1: the iris goes where it is told).

It writes ``--figures`` (default ``gaze-figures/``): per clip, the aside
frame's eyes, real | off | on (the first weight), enlarged, and the same for
the frame with the most shut eye.

Usage::

    PYTHONPATH=src python benchmarks/gaze.py [--clips DIR] [--cache DIR] [--only NAME,...]
        [--weights 1,4,16] [--frames 40] [--figures DIR]

``--cache DIR`` keeps the tracks, MediaPipe's points and the models between runs.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import independent
from iris_accuracy import (
    CLIPS,
    CLOSED_BELOW,
    EYES,
    IRIS,
    MP_SHIFT,
    NAMES,
    OPEN_FROM,
    mp_gaze,
    mp_opening,
)

from facedetail.actor import build_from_track
from facedetail.evaluation import held_out_frames, pose_normalized
from facedetail.io import Track, open_source, read_track, write_track
from facedetail.model_file import load_model, save_model
from facedetail.synthesis import Synthesizer
from facedetail.synthesis.weights import FrameWeights
from facedetail.tracking import track_source
from facedetail.tracking._iris import eye_coordinates, from_eye_coordinates

#: Frames on each side of the aside frame kept out of the prototypes.
HOLD = 10
#: Gaze sweep: the neutral frame's irises moved by these fractions of the eye width.
SWEEP = (-0.15, -0.08, 0.0, 0.08, 0.15)
#: Held-out frames are at least this far from every prototype.
MIN_GAP = 3
MODE = "auto"


def cached_track(clip: Path, cache: Path) -> Track:
    path = cache / f"{clip.stem}-iris.npz"
    if not path.is_file():
        write_track(path, track_source(open_source(clip), gaze=True))
    return read_track(path)


def cached_mp(name: str, images: list[np.ndarray], cache: Path) -> np.ndarray:
    path = cache / f"{name}-mp.npy"
    if path.is_file():
        return np.load(path)
    mp = independent.track(images) - MP_SHIFT
    np.save(path, mp)
    return mp


def aside_frame(mp: np.ndarray) -> int:
    """The frame whose irises lie furthest to one side, both eyes open (MediaPipe)."""
    gaze, opening = mp_gaze(mp), mp_opening(mp)
    both = (opening >= OPEN_FROM).all(axis=1) & np.isfinite(gaze).all(axis=1)
    side = np.where(both, np.abs(gaze.mean(axis=1)), -np.inf)
    return int(np.argmax(side))


def held_out_track(track: Track, aside: int, n_points: int) -> Track:
    """The track with the frames near ``aside`` hidden (no face there) and ``n_points`` kept."""
    found = track.found.copy()
    found[max(0, aside - HOLD) : aside + HOLD + 1] = False
    points = np.where(found[:, None, None], track.points[:, :n_points], np.nan)
    scheme = "dlib68_iris" if n_points == 70 else "dlib68"
    return Track(
        points, found, track.fps, track.frame_size, track.source, None, track.frames, scheme
    )


def cached_model(source, track: Track, aside: int, n_points: int, path: Path):
    if not path.is_file():
        t0 = time.perf_counter()
        model = build_from_track(source, held_out_track(track, aside, n_points))
        save_model(model, path)
        print(f"built {path.name} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return load_model(path)


def with_iris_weight(synth: Synthesizer, weight: float) -> Synthesizer:
    """The synthesizer with eq 12 weighting each iris centre ``weight`` times (others 1).

    What the synthesizer does once it passes ``model.scheme.point_weights`` to
    :class:`~facedetail.synthesis.weights.FrameWeights`.
    """
    s = synth.replace()
    pw = np.ones(s.model.scheme.n_extended)
    pw[list(s.model.scheme.irises)] = weight
    s._eq12 = {
        whole: FrameWeights(s.model.canvas_points, s.weight_sets(whole), pw)
        for whole in (False, True)
    }
    return s


def eye_box(lm: np.ndarray, shape, margin: float = 0.35) -> tuple[slice, slice]:
    """Rows and columns of both eyes (MediaPipe's eye points), with a margin of the eye span."""
    idx = [i for eye in EYES for part in eye.values() for i in part]
    p = lm[idx]
    lo, hi = p.min(0), p.max(0)
    pad = margin * (hi - lo)[0]
    x0, y0 = np.floor(lo - pad).astype(int)
    x1, y1 = np.ceil(hi + pad).astype(int)
    h, w = shape[:2]
    return slice(max(0, y0), min(h, y1)), slice(max(0, x0), min(w, x1))


def crops(images: list[np.ndarray], real_mp: np.ndarray, path: Path, scale: int = 4) -> None:
    """The eyes of each image side by side, enlarged, MediaPipe's real irises as small ticks."""
    rows, cols = eye_box(real_mp, images[0].shape)
    panels = []
    for img in images:
        crop = np.ascontiguousarray(img[rows, cols])
        big = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
        for iris in IRIS:  # ticks above and below the real iris centre, clear of the eye
            x, y = (real_mp[iris] - [cols.start, rows.start] + 0.5) * scale - 0.5
            x, y = round(x), round(y)
            cv2.line(big, (x, y - 9 * scale), (x, y - 6 * scale), (255, 0, 0), 1)
            cv2.line(big, (x, y + 6 * scale), (x, y + 9 * scale), (255, 0, 0), 1)
        panels.append(big)
        panels.append(np.full((big.shape[0], 6, 3), 255, np.uint8))
    out = np.concatenate(panels[:-1], axis=1)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(out, cv2.COLOR_RGB2BGR))


def along_px(mp: np.ndarray) -> np.ndarray:
    """(N, 2) each iris's offset from its eye's corner midpoint along the eye, px."""
    gaze = mp_gaze(mp)
    widths = np.stack(
        [np.linalg.norm(mp[:, e["corners"][1]] - mp[:, e["corners"][0]], axis=1) for e in EYES], 1
    )
    return gaze * widths


def stats(x) -> dict:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if not len(x):
        return {"n": 0}
    return {
        "n": len(x),
        "median": round(float(np.median(x)), 2),
        "mean": round(float(np.mean(x)), 2),
        "p90": round(float(np.percentile(x, 90)), 2),
    }


def gaze_sweep(synths: dict, model, points: np.ndarray, figures: Path, name: str) -> dict:
    """The neutral frame with its irises moved along the eyes: how far does the output's move?

    The irises of ``points`` are moved by :data:`SWEEP` eye widths (eye coordinates,
    both eyes alike) and the frame synthesized by every gaze-on synthesizer; the slope of
    MediaPipe's gaze in the output against the commanded change is 1 for an iris that
    goes where it is told, 0 for one that stays.
    """
    local = eye_coordinates(points[:68], points[68:70])
    targets = []
    for du in SWEEP:
        moved = local.copy()
        moved[:, 0] += du
        p = points.copy()
        p[68:70] = from_eye_coordinates(points[:68], moved)
        targets.append(p)
    out = {}
    for k, s in synths.items():
        if k == "off":
            continue
        images = [s.synthesize(t, MODE)[0] for t in targets]
        mp = independent.track(images) - MP_SHIFT
        g = mp_gaze(mp)
        slope = [float(np.polyfit(SWEEP, g[:, e], 1)[0]) for e in range(2)]
        out[k] = {"gaze": np.round(g, 3).tolist(), "slope": np.round(slope, 2).tolist()}
        if k == next(iter(x for x in synths if x != "off")):
            crops(images, mp[len(SWEEP) // 2], figures / f"{name}-sweep.png")
    return {"shifts": list(SWEEP), **out}


def measure_clip(
    clip: Path, cache: Path, weights: list[float], max_frames: int, figures: Path
) -> dict:
    t0 = time.perf_counter()
    source = open_source(clip)
    track = cached_track(clip, cache)
    frames = source.read(list(range(len(source))))
    mp_real_frames = cached_mp(clip.stem, frames, cache)
    aside = aside_frame(mp_real_frames)
    on = cached_model(source, track, aside, 70, cache / f"{clip.stem}-held-iris.fdm")
    off = cached_model(source, track, aside, 68, cache / f"{clip.stem}-held-68.fdm")
    protos = sorted({*on.prototype_frames, *off.prototype_frames})
    held = held_out_frames(len(source), protos, track.found, MIN_GAP, max_frames)
    # the most shut eye among the frames MediaPipe tracks (held out or not: a look at the lids)
    opening = mp_opening(mp_real_frames)
    shut = int(np.nanargmin(np.nanmin(opening, axis=1)))
    chosen = sorted({*held, aside, shut})
    synth_off = Synthesizer(off)
    base_on = Synthesizer(on)
    variants = {"off": None, **{f"on_w{w:g}": w for w in weights}}
    synths = {
        k: (synth_off if w is None else with_iris_weight(base_on, w)) for k, w in variants.items()
    }
    images: dict[str, list[np.ndarray]] = {"real": [], **{k: [] for k in variants}}
    t1 = time.perf_counter()
    for t in chosen:
        pts = track.points[t]
        images["real"].append(pose_normalized(on, frames[t], pts))
        for k, s in synths.items():
            images[k].append(s.synthesize(pts[:68] if k == "off" else pts, MODE)[0])
    t_synth = time.perf_counter() - t1
    flat = [img for k in images for img in images[k]]
    mp_all = independent.track(flat) - MP_SHIFT
    n = len(chosen)
    mp = {k: mp_all[i * n : (i + 1) * n] for i, k in enumerate(images)}
    real_open = mp_opening(mp["real"])
    real_along = along_px(mp["real"])
    is_held = np.isin(chosen, held)
    open_eye = (real_open >= OPEN_FROM) & is_held[:, None]
    shut_eye = (real_open < CLOSED_BELOW) & is_held[:, None]
    report = {
        "clip": clip.stem,
        "role": CLIPS.get(clip.stem, "other"),
        "aside_frame": aside,
        "held_out_frames": len(held),
        "frames_kept_from_prototypes": [max(0, aside - HOLD), min(len(source) - 1, aside + HOLD)],
        "prototypes_on": sorted(on.prototype_frames),
        "prototypes_off": sorted(off.prototype_frames),
        "regions_using_irises": sum(
            bool(np.isin(list(on.scheme.irises), s).any()) for s in base_on.point_sets
        ),
        "regions": on.n_regions,
        "iris_spread_px_over_prototypes": np.round(
            on.canvas_points[:, 68:70].std(axis=0).max(axis=1), 2
        ).tolist(),
        "variants": {},
        "aside": {},
    }
    a = chosen.index(aside)
    for k in variants:
        iris_err = np.linalg.norm(mp[k][:, IRIS] - mp["real"][:, IRIS], axis=-1)
        gaze_err = np.abs(along_px(mp[k]) - real_along)
        syn_open = mp_opening(mp[k])
        report["variants"][k] = {
            "iris_px": stats(iris_err[open_eye]),
            "gaze_px": stats(gaze_err[open_eye]),
            "shut_eye_opening": stats(syn_open[shut_eye]),
            "shut_eyes_seen_open": int((syn_open[shut_eye] >= OPEN_FROM).sum()),
        }
        report["aside"][k] = {
            "gaze": np.round(mp_gaze(mp[k][a : a + 1])[0], 3).tolist(),
            "iris_px": np.round(iris_err[a], 2).tolist(),
            "gaze_px": np.round(gaze_err[a], 2).tolist(),
        }
    report["aside"]["real"] = {"gaze": np.round(mp_gaze(mp["real"][a : a + 1])[0], 3).tolist()}
    report["real_shut_eyes"] = int(shut_eye.sum())
    report["real_open_eyes"] = int(open_eye.sum())
    first_on = f"on_w{weights[0]:g}"
    for label, t in (("aside", aside), ("shut", shut)):
        i = chosen.index(t)
        if np.isfinite(mp["real"][i]).all():
            crops(
                [images["real"][i], images["off"][i], images[first_on][i]],
                mp["real"][i],
                figures / f"{clip.stem}-{label}-{t}.png",
            )
    report["shut_frame"] = shut
    report["shut_frame_opening"] = {
        k: np.round(mp_opening(mp[k][chosen.index(shut) : chosen.index(shut) + 1])[0], 2).tolist()
        for k in images
    }
    neutral = int(on.prototype_frames[0])
    report["sweep_frame"] = neutral
    report["sweep"] = gaze_sweep(synths, on, track.points[neutral], figures, clip.stem)
    report["seconds"] = {"synthesis": round(t_synth, 1), "total": round(time.perf_counter() - t0)}
    return report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    default = Path(os.environ.get("FACEDETAIL_DATA", "/work/shared/data")) / "clips"
    p.add_argument("--clips", type=Path, default=default)
    p.add_argument("--cache", type=Path, default=Path("/tmp/gaze-cache"))
    p.add_argument("--only", help="comma-separated clip names (default: all four)")
    p.add_argument("--weights", default="1,4,16")
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--figures", type=Path, default=Path("gaze-figures"))
    args = p.parse_args(argv)
    reason = independent.skip_reason()
    if reason:
        print(json.dumps({"skipped": reason}))
        return 0
    args.cache.mkdir(parents=True, exist_ok=True)
    names = args.only.split(",") if args.only else list(CLIPS)
    weights = [float(w) for w in args.weights.split(",")]
    out = []
    for name in names:
        out.append(
            measure_clip(args.clips / f"{name}.mp4", args.cache, weights, args.frames, args.figures)
        )
        print(json.dumps(out[-1]), file=sys.stderr, flush=True)
    print(json.dumps({"clips": out, "names": NAMES}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
