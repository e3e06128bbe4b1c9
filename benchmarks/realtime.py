"""Issue 10's goal table: synthesis ms per mode, scaling, edits, animate fps, memory.

Usage::

    python benchmarks/realtime.py [--clip man-mouth] [--frames 60] [--work DIR] [--skip-cli]
                                  [--quick]

Builds (once, into ``--work``) a 480² model of the clip with 22 and with 44
prototypes and a 1024² one from the clip up-scaled, then measures on this
machine, one after the other in one process:

- every mode through the public API (:meth:`Synthesizer.synthesize`, weights
  included), median ms over ``--frames`` consecutive tracked frames after one
  warm-up frame, with the per-stage breakdown the synthesizer reports
  (``synthesize(..., times=dict)`` where it exists: for older versions only
  the coarse table, weights / select / canvas / render, of
  ``benchmarks/synthesis.py``);
- the same at 1024², with 44 prototypes, and with the exact warp
  (``warp_step=1``), each as a ratio to the 480² default of the same mode;
- one interactive edit: new target points to the JPEG bytes the studio sends (its
  face box; the whole frame too);
- ``Synthesizer`` construction (22 prototypes, 480², numba already compiled);
- in subprocesses: resident memory of a process that loads the model and
  synthesizes every mode (peak ``VmHWM`` and current ``VmRSS``; not
  ``ru_maxrss``, which a child started by fork inherits from this large
  process), the plan of a long drive (the track ten times over: the peak's
  growth while planning and the plan's bytes a frame), and ``facedetail
  animate`` end to end from a track and from the video (H.264 encoding
  included; tracking included for the video).

``--quick`` stops after the 480² per-stage table of the 22-prototype model
(no goals): enough to see what one change to the per-frame path buys.

Prints one JSON object: ``goals`` (each goal, its measured value and whether
it is met) and the raw tables.  On a shared machine read ratios within one
run, not milliseconds across runs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from synthesis import build, time_modes  # benchmarks/synthesis.py: same models, same stages

REPO = Path(__file__).resolve().parents[1]
MODES = ("enhance", "stats", "auto", "matched", "regional_blend", "blend")
FAST = ("enhance", "stats", "auto")


def _model(work: Path, name: str, make):
    from facedetail.model_file import load_model, save_model

    path = work / f"{name}.fdm"
    if not path.exists():
        save_model(make(), path)
    return load_model(path), path


def _time_mode(synth, points, idx, mode):
    """Median ms of :meth:`Synthesizer.synthesize` and of each stage it reports."""
    import inspect
    import warnings

    staged = "times" in inspect.signature(synth.synthesize).parameters
    totals, stages = [], {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k, i in enumerate([idx[0], *idx]):
            times: dict[str, float] = {}
            t0 = time.perf_counter()
            synth.synthesize(points[i], mode, **({"times": times} if staged else {}))
            dt = time.perf_counter() - t0
            if k == 0:
                continue
            totals.append(dt * 1e3)
            for name, v in times.items():
                stages.setdefault(name, []).append(v * 1e3)
    row = {"total": round(float(np.median(totals)), 2)}
    row["q25_q75"] = [round(float(np.percentile(totals, q)), 2) for q in (25, 75)]
    row.update({k: round(float(np.median(v)), 2) for k, v in stages.items()})
    return row


def _edit_ms(synth, points, idx):
    """New target points to the JPEG bytes the studio sends, median ms.

    What the studio's drag loop does for one edit (``StudioState.render`` with
    ``crop``, the page's request): :func:`facedetail.studio.app.synthesize_checked`
    (synthesis and the clamped regions), the model's face box cut out (outside
    it the page shows the neutral frame it keeps) and the studio's JPEG at its
    quality (``StudioLimits.jpeg_quality``).  ``edit_to_jpeg_ms``: the points of
    consecutive frames, each new to the synthesizer (its caches fill as they
    go, as in a drag); ``edit_revisit_ms``: the same points once more (every
    cache warm, the best case); ``edit_full_frame_jpeg_ms``: the revisit with
    the whole frame encoded.  A fresh synthesizer, so no earlier table warms it.
    """
    import warnings

    from facedetail.studio.app import StudioLimits, _encode, synthesize_checked
    from facedetail.synthesis import Synthesizer

    quality = StudioLimits().jpeg_quality
    x0, y0, bw, bh = (int(v) for v in synth.model.box)
    fresh = Synthesizer(synth.model, synth.settings)  # its own caches
    synthesize_checked(fresh, points[idx[0] - 1], "auto")  # numba and the buffers, not timed
    runs: dict[str, list[float]] = {"new": [], "revisit": [], "full": []}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for run in runs:
            for i in idx:
                t0 = time.perf_counter()
                frame, _, _ = synthesize_checked(fresh, points[i], "auto")
                image = frame if run == "full" else frame[y0 : y0 + bh, x0 : x0 + bw]
                _encode(image, "jpeg", quality)
                runs[run].append((time.perf_counter() - t0) * 1e3)
    med = {k: round(float(np.median(v)), 2) for k, v in runs.items()}
    return {
        "edit_to_jpeg_ms": med["new"],
        # A drag feels its slowest frames: the first time a face comes near a prototype
        # cost 130 ms here until the enhance sums were made by one collapse.
        "edit_to_jpeg_p90_ms": round(float(np.percentile(runs["new"], 90)), 2),
        "edit_to_jpeg_max_ms": round(float(np.max(runs["new"])), 2),
        "edit_revisit_ms": med["revisit"],
        "edit_full_frame_jpeg_ms": med["full"],
        "face_box": [x0, y0, bw, bh],
    }


_MEMORY = """
import sys, warnings
import numpy as np
from facedetail.model_file import load_model
from facedetail.synthesis import Synthesizer
model = load_model(sys.argv[1])
points = np.load(sys.argv[2])
synth = Synthesizer(model)
warnings.simplefilter("ignore")
for mode in {modes!r}:
    for p in points:
        synth.synthesize(p, mode)
vm = [line.split() for line in open("/proc/self/status") if line.startswith("Vm")]
kb = dict((row[0].rstrip(":"), int(row[1])) for row in vm)
print(kb["VmHWM"] / 1024, kb["VmRSS"] / 1024)
"""


def _memory(model_path: Path, points: np.ndarray, work: Path) -> dict:
    np.save(work / "memory_points.npy", points)
    out = subprocess.run(
        [sys.executable, "-c", _MEMORY.format(modes=MODES), str(model_path),
         str(work / "memory_points.npy")],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    peak, now = map(float, out.stdout.split())
    return {"peak_mb": round(peak, 1), "resident_after_mb": round(now, 1)}


_PLAN_MEMORY = """
import pickle, sys, warnings
import numpy as np
from facedetail.animation import plan
from facedetail.model_file import load_model
from facedetail.synthesis import Synthesizer
def status(key):
    rows = [line.split() for line in open("/proc/self/status") if line.startswith(key)]
    return int(rows[0][1]) / 1024
synth = Synthesizer(load_model(sys.argv[1]))
points = np.concatenate([np.load(sys.argv[2])] * int(sys.argv[3]))
warnings.simplefilter("ignore")
plan(synth, points[:50], "auto")  # numba, the threads
before = status("VmRSS")
made = plan(synth, points, "auto")
print(len(points), before, status("VmHWM"), len(pickle.dumps(made)))
"""


def _plan_memory(model_path: Path, work: Path, repeats: int = 10) -> dict:
    """The plan of a long drive (the track ``repeats`` times over): the process's peak
    while planning over its resident size before, and the plan's own size per frame (a
    plan grows with the drive; what it keeps a frame is what bounds a long one)."""
    out = subprocess.run(
        [sys.executable, "-c", _PLAN_MEMORY, str(model_path), str(work / "track.npy"),
         str(repeats)],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    n, before, after, size = out.stdout.split()
    n = int(n)
    return {
        "frames": n,
        "peak_growth_mb": round(float(after) - float(before), 1),
        "plan_kb_per_frame": round(int(size) / n / 1e3, 2),
        "twenty_minutes_at_30fps_mb": round(int(size) / n * 36_000 / 1e6),
    }


def _animate(model_path: Path, drive: Path, work: Path, n_frames: int) -> float:
    out = work / "animate.mp4"
    cmd = [sys.executable, "-m", "facedetail.cli", "animate", str(model_path), "--drive",
           str(drive), "-o", str(out), "-q", "--end", str(n_frames)]  # fmt: skip
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    return round(n_frames / (time.perf_counter() - t0), 1)


def _goal(measured: float, goal: float, lower: bool = True) -> dict:
    met = measured <= goal if lower else measured >= goal
    return {"measured": measured, "goal": goal, "met": bool(met)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--clip", default="man-mouth")
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--animate-frames", type=int, default=600)
    p.add_argument("--work", default=None, help="folder for the models (kept; reused)")
    p.add_argument("--skip-cli", action="store_true", help="no subprocess rows")
    p.add_argument(
        "--quick",
        action="store_true",
        help="only the 480² tables of the 22-prototype model (per-stage ms; no goals)",
    )
    p.add_argument(
        "--data", default=os.environ.get("FACEDETAIL_DATA", str(REPO.parent / "shared" / "data"))
    )
    args = p.parse_args()
    import facedetail
    from facedetail.io import Track, open_source, write_points
    from facedetail.synthesis import Synthesizer
    from facedetail.tracking import DEFAULT_SMOOTH, track_frames

    work = Path(args.work or tempfile.mkdtemp(prefix="realtime-"))
    work.mkdir(parents=True, exist_ok=True)
    clip = Path(args.data) / "clips" / f"{args.clip}.mp4"
    frames = np.stack(list(open_source(clip).iter_frames()))
    track = work / "track.npy"
    if not track.exists():
        points, found = track_frames(frames, smooth=DEFAULT_SMOOTH)
        if not found.all():
            sys.exit("benchmark needs a face in every frame")
        np.save(track, points)
    points = np.load(track)
    start = len(frames) // 3
    idx = list(range(start, min(start + args.frames, len(frames))))

    model, model_path = _model(work, "m22", lambda: build(frames, points)[0])
    Synthesizer(model)  # numba compiles (or loads its cache) once
    t0 = time.perf_counter()
    synth = Synthesizer(model)
    construction = time.perf_counter() - t0
    res: dict = {
        "benchmark": "realtime",
        "version": facedetail.__version__,
        "clip": args.clip,
        "cpus": os.cpu_count(),
        "frames_timed": len(idx),
        "unit": "ms (median)",
        "canvas": list(model.canvas_shape),
        "construction_s": round(construction, 3),
    }
    res["480"] = {m: _time_mode(synth, points, idx, m) for m in MODES}
    if args.quick:  # a change's effect on the per-frame stages, in a minute
        print(json.dumps(res, indent=1))
        return
    res["480_coarse"] = time_modes(synth, points, idx)
    exact = synth.replace(warp_step=1)
    res["480_exact_warp"] = {m: _time_mode(exact, points, idx, m) for m in ("enhance", "blend")}
    m44, _ = _model(work, "m44", lambda: build(frames, points, count=44)[0])
    s44 = Synthesizer(m44)
    res["480_44_prototypes"] = {m: _time_mode(s44, points, idx, m) for m in MODES}
    del s44, m44
    big, _ = _model(work, "m1024", lambda: build(frames, points, size=1024)[0])
    big_points = points * (1024 / frames.shape[1])
    sbig = Synthesizer(big)
    res["1024"] = {m: _time_mode(sbig, big_points, idx[:15], m) for m in MODES}
    del sbig, big
    res.update(_edit_ms(synth, points, idx))
    if not args.skip_cli:
        res["memory"] = _memory(model_path, points[idx], work)
        res["plan_memory"] = _plan_memory(model_path, work)
        npz = work / "track.npz"
        if not npz.exists():
            fps = float(getattr(open_source(clip), "fps", 30.0))
            found = np.ones(len(points), bool)
            write_points(npz, Track(points, found, fps, frames.shape[1:3], str(clip)))
        n = min(args.animate_frames, len(frames))
        res["animate_fps_from_track"] = _animate(model_path, npz, work, n)
        res["animate_fps_from_video"] = _animate(model_path, clip, work, n)

    t480 = {m: res["480"][m]["total"] for m in MODES}
    goals = {f"{m} 480 ms": _goal(t480[m], 5.0 if m in FAST else 8.0) for m in MODES}
    for m in MODES:
        goals[f"{m} 1024/480"] = _goal(round(res["1024"][m]["total"] / t480[m], 2), 4.0)
        goals[f"{m} 44/22 prototypes"] = _goal(
            round(res["480_44_prototypes"][m]["total"] / t480[m], 2), 1.3
        )
    for m in ("enhance", "blend"):
        goals[f"{m} exact warp / default"] = _goal(
            round(res["480_exact_warp"][m]["total"] / t480[m], 2), 2.0
        )
    goals["edit to JPEG ms"] = _goal(res["edit_to_jpeg_ms"], 15.0)
    goals["construction s"] = _goal(res["construction_s"], 1.0)
    if not args.skip_cli:
        goals["animate from track fps"] = _goal(res["animate_fps_from_track"], 60, lower=False)
        goals["animate from video fps"] = _goal(res["animate_fps_from_video"], 30, lower=False)
        goals["memory MB (peak)"] = _goal(res["memory"]["peak_mb"], 1024)
    res["goals"] = goals
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
