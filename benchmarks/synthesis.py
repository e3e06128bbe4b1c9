"""Benchmark of the online half: synthesis ms per frame per mode, animation fps, peak memory.

Usage::

    python benchmarks/synthesis.py [--clip man-mouth] [--frames 40] [--data ../shared/data]

Builds a model from the clip (and one from the clip up-scaled to 1024x1024),
then times every stage of synthesizing a run of consecutive tracked frames
of the clip (as when driving it live), per mode: eq 12 weights, high-band
selection, the canvas (bands and collapse), and rendering (warp to the
target and paste). ``animate_fps`` is the whole ``animate`` generator
(temporal QP and rendering, no encoding) over the whole clip. Times are
medians over the frames, after one warm-up call.
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]


def build(frames, points, size=None, count=22):
    """A model of ``count`` prototypes of the tracked clip (up-scaled to ``size`` px)."""
    from facedetail.actor import build_actor_model
    from facedetail.landmarks import scheme_for
    from facedetail.prototypes import select_prototypes

    scheme = scheme_for(68)
    if size is not None:
        scale = size / frames.shape[1]
        frames = np.stack(
            [cv2.resize(f, (size, size), interpolation=cv2.INTER_CUBIC) for f in frames]
        )
        points = points * scale
    idx = select_prototypes(points, scheme.stable, count)
    return build_actor_model([frames[i] for i in idx], points[idx], scheme), points


def time_modes(synth, points, frames_idx):
    from facedetail.synthesis import MODES

    out = {}
    for mode in (m for m in MODES if m != "nearest"):  # nearest: enhance of one-hot weights
        stages = {"weights": [], "select": [], "canvas": [], "render": [], "total": []}
        whole = synth.whole_face(mode)
        for k, i in enumerate([frames_idx[0], *frames_idx]):
            t0 = time.perf_counter()
            target = synth.canvas_points(points[i])
            w, _ = synth.weights(target, whole_face=whole)
            t1 = time.perf_counter()
            sel = synth.select(synth.mode_weights(w, mode), mode)
            t2 = time.perf_counter()
            canvas = synth.canvas(sel)
            t3 = time.perf_counter()
            synth.render(canvas, target)
            t4 = time.perf_counter()
            if k == 0:
                continue  # warm-up (compilation, caches)
            for name, dt in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0), strict=True):
                stages[name].append(dt * 1e3)
        out[mode] = {name: round(float(np.median(v)), 2) for name, v in stages.items()}
    return out


def animate_fps(synth, points):
    """Frames per second of the whole animation: :func:`plan`, then :func:`render` of each."""
    from facedetail.animation import AnimationSettings, plan, render

    t0 = time.perf_counter()
    made = plan(synth, points, "auto", AnimationSettings())
    count = sum(1 for t in range(made.n_frames) if render(synth, made, t) is not None)
    return round(count / (time.perf_counter() - t0), 1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--clip", default="man-mouth")
    p.add_argument("--frames", type=int, default=40)
    p.add_argument(
        "--data", default=os.environ.get("FACEDETAIL_DATA", str(REPO.parent / "shared" / "data"))
    )
    args = p.parse_args()
    from facedetail.io import open_source
    from facedetail.tracking import DEFAULT_SMOOTH, track_frames

    source = open_source(Path(args.data) / "clips" / f"{args.clip}.mp4")
    frames = np.stack(list(source.iter_frames()))
    points, found = track_frames(frames, smooth=DEFAULT_SMOOTH)
    if not found.all():
        sys.exit("benchmark needs a face in every frame")
    start = len(frames) // 3
    idx = list(range(start, min(start + args.frames, len(frames))))
    result = {
        "benchmark": "synthesis",
        "clip": args.clip,
        "cpus": os.cpu_count(),
        "frames_timed": len(idx),
        "unit": "ms per frame (median)",
    }
    from facedetail.synthesis import SynthesisSettings, Synthesizer

    model, _ = build(frames, points)
    synth = Synthesizer(model, SynthesisSettings(warp_step=3))
    result["clip_size"] = {
        "frame": list(model.frame_size),
        "canvas": list(model.canvas_shape),
        "warp_step_3": time_modes(synth, points, idx),
        # A fresh operator (its own, cold cache), as the 3-px one had: comparable timings.
        "warp_step_1": time_modes(Synthesizer(model, warp_step=1), points, idx),
        "animate_fps_auto": animate_fps(synth, points),
    }
    big, big_points = build(frames, points, size=1024)
    result["1024"] = {
        "frame": list(big.frame_size),
        "canvas": list(big.canvas_shape),
        "warp_step_3": time_modes(Synthesizer(big, warp_step=3), big_points, idx[:10]),
    }
    result["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
