"""Benchmark of ``facedetail animate`` end to end, and of following the face between detections.

Usage::

    python benchmarks/animate.py [--data ../shared/data] [--frames 1008] [--work DIR]
                                 [--skip-tracking] [--skip-animate]

``tracking``: on every clip in ``DATA/clips``, dlib detecting the face on every
frame (``DlibTracker(redetect_every=1)``, the reference) against the default
tracker (detector every ``REDETECT_EVERY`` frames, the face followed and
checked on a crop in between): fps of the tracker alone and of
:func:`facedetail.tracking.track_frames` with the default stabilization,
decoded frames in memory; wall and CPU (process) time, so that a loaded
machine can be read; detector runs and crop checks; point differences to the
reference (median, p95, max px over all points of the frames both found),
raw and stabilized; the same differences for the reference against itself
with ``detect_size`` 10 % larger (how much the reference moves with its own
box), and a copy of the clip with a face-less frame every 20 frames (grey,
face covered, frame rolled by half its width, another clip's face) where the
followed tracker must say what the reference says at once.  man-mouth and
woman-eyes chose ``REDETECT_EVERY``; man-pucker and woman-frown confirm it.

``animate``: a model built by ``facedetail build`` from man-mouth (cached in
``--work``), driven by man-mouth played forward and back to ``--frames``
frames; the library calls ``facedetail animate`` makes
(:func:`facedetail.driving.load_drive`, :func:`facedetail.animation.plan`,
:func:`facedetail.driving.render_drive`, :func:`facedetail.io.write_video`,
H.264 included), from the clip's track (``.npz``) and from the video
(tracking included), serial (``ahead=0``: decode, track, synthesize and
encode one after the other) and pipelined (the defaults), with every-frame
detection and with the default tracker; ``identical`` says whether the
pipelined video's bytes equal the serial one's.

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
DECIDE = ("man-mouth", "woman-eyes")
CONFIRM = ("man-pucker", "woman-frown")


class _Timed:
    """A tracker that records its raw points and the time spent in it."""

    def __init__(self, tracker) -> None:
        self.tracker, self.raw, self.wall, self.cpu = tracker, [], 0.0, 0.0
        self.n_points, self.scheme_name = tracker.n_points, tracker.scheme_name

    def __call__(self, frame):
        t, c = time.perf_counter(), time.process_time()
        pts = self.tracker(frame)
        self.wall += time.perf_counter() - t
        self.cpu += time.process_time() - c
        self.raw.append(pts)
        return pts

    def reset(self) -> None:
        self.tracker.reset()


def _stack(raw, n=68):
    return np.stack([p if p is not None else np.full((n, 2), np.nan) for p in raw])


def _gaps(a: np.ndarray, b: np.ndarray) -> dict:
    both = ~np.isnan(a).any(axis=(1, 2)) & ~np.isnan(b).any(axis=(1, 2))
    d = np.linalg.norm(a[both] - b[both], axis=-1)
    return {
        "median": round(float(np.median(d)), 2),
        "p95": round(float(np.percentile(d, 95)), 2),
        "max": round(float(d.max()), 2),
    }


def _run(frames, tracker, smooth):
    from facedetail.tracking import track_frames

    timed = _Timed(tracker)
    t, c = time.perf_counter(), time.process_time()
    points, _ = track_frames(frames, timed, smooth=smooth)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    n = len(frames)
    return {
        "raw": _stack(timed.raw),
        "smoothed": points,
        "tracker_fps": round(n / timed.wall, 1),
        "tracker_fps_cpu": round(n / timed.cpu, 1),
        "track_frames_fps": round(n / wall, 1),
        "track_frames_fps_cpu": round(n / cpu, 1),
        "detections": getattr(tracker, "detections", None),
        "checks": getattr(tracker, "checks", None),
    }


def _with_events(frames, other, every=20):
    """A copy of ``frames`` with a face-less or changed frame every ``every`` frames."""
    from facedetail.tracking import DlibTracker

    finder = DlibTracker(redetect_every=1)
    out, kinds = list(frames), {}
    for j, k in enumerate(range(every // 2, len(frames), every)):
        kind = ("grey", "covered", "rolled", "other face")[j % 4]
        f = frames[k].copy()
        if kind == "grey":
            f[:] = 128
        elif kind == "covered":
            boxes = finder._detect(f)
            x0, y0, x1, y1 = (round(v) for v in max(boxes, key=lambda b: b[2] - b[0]))
            patch = f[max(y0, 0) : y1, max(x0, 0) : x1]
            patch[:] = patch.reshape(-1, 3).mean(axis=0)
        elif kind == "rolled":
            f = np.roll(f, f.shape[1] // 2, axis=1)
        else:
            f = cv2.resize(other, f.shape[1::-1], interpolation=cv2.INTER_AREA)
        out[k] = f
        kinds[k] = kind
    return out, kinds


def tracking(data: Path) -> dict:
    from facedetail.io import open_source
    from facedetail.tracking import DEFAULT_SMOOTH, DlibTracker
    from facedetail.tracking._dlib import DETECT_SIZE, REDETECT_EVERY

    clips = sorted((data / "clips").glob("*.mp4"))
    other = {c.stem: next(open_source(c).iter_frames()) for c in clips}
    result = {"redetect_every": REDETECT_EVERY, "smooth": DEFAULT_SMOOTH, "clips": {}}
    for clip in clips:
        name = clip.stem
        frames = list(open_source(clip).iter_frames())
        ref = _run(frames, DlibTracker(redetect_every=1), DEFAULT_SMOOTH)
        new = _run(frames, DlibTracker(), DEFAULT_SMOOTH)
        wider_box = DlibTracker(round(DETECT_SIZE * 1.1), redetect_every=1)
        wider = _run(frames, wider_box, DEFAULT_SMOOTH)
        stranger = next(v for k, v in other.items() if k != name)
        changed, kinds = _with_events(frames, stranger)
        ev_ref = _run(changed, DlibTracker(redetect_every=1), 0.0)["raw"]
        ev_new = _run(changed, DlibTracker(), 0.0)["raw"]
        found_ref = ~np.isnan(ev_ref).any(axis=(1, 2))
        found_new = ~np.isnan(ev_new).any(axis=(1, 2))
        both = found_ref & found_new
        off = np.zeros(len(changed))
        off[both] = np.linalg.norm(ev_new[both] - ev_ref[both], axis=-1).max(axis=1)
        disagree = [
            {"frame": int(k), "event": kinds.get(k, f"after {kinds.get(k - 1, '')}".strip())}
            for k in range(len(changed))
            if found_ref[k] != found_new[k] or (found_ref[k] and off[k] > 30.0)
        ]
        keys = ("tracker_fps", "tracker_fps_cpu", "track_frames_fps", "track_frames_fps_cpu")
        result["clips"][name] = {
            "role": "decide N" if name in DECIDE else "confirm N" if name in CONFIRM else "other",
            "frames": len(frames),
            "every_frame": {k: ref[k] for k in (*keys, "detections")},
            "followed": {k: new[k] for k in (*keys, "detections", "checks")},
            "speedup_tracker_cpu": round(new["tracker_fps_cpu"] / ref["tracker_fps_cpu"], 2),
            "px_vs_every_frame": {
                "raw": _gaps(new["raw"], ref["raw"]),
                "smoothed": _gaps(new["smoothed"], ref["smoothed"]),
            },
            "every_frame_vs_itself_detect_size_x1.1": {
                "raw": _gaps(wider["raw"], ref["raw"]),
                "smoothed": _gaps(wider["smoothed"], ref["smoothed"]),
            },
            "events": {
                "changed_frames": len(kinds),
                "every_frame_found_on_them": int(found_ref[list(kinds)].sum()),
                "followed_disagrees_on": disagree,  # found where the reference is not, or > 30 px
            },
        }
        print(f"tracked {name}", file=sys.stderr, flush=True)
    return result


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _model(data: Path, work: Path) -> Path:
    model = work / "man-mouth.fdm"
    if not model.is_file():
        clip = data / "clips" / "man-mouth.mp4"
        cmd = [sys.executable, "-m", "facedetail.cli", "build", str(clip), "-q", "-o", str(model)]
        env = dict(os.environ, PYTHONPATH=str(REPO / "src"))
        subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    return model


def _drive_video(data: Path, work: Path, n: int) -> Path:
    """man-mouth forward, backward, forward... to ``n`` frames (no jump for the tracker)."""
    from facedetail.io import open_source, write_video

    path = work / f"man-mouth-{n}.mp4"
    if not path.is_file():
        frames = list(open_source(data / "clips" / "man-mouth.mp4").iter_frames())
        loop = frames + frames[-2:0:-1]
        write_video(path, (loop[i % len(loop)] for i in range(n)), 30.0)
    return path


def _animate(model_path, drive_path, out: Path, ahead: int | None, tracker=None) -> dict:
    """What ``facedetail animate MODEL --drive DRIVE -o OUT`` does, timed by stage."""
    from facedetail.animation import plan
    from facedetail.driving import load_drive, render_drive
    from facedetail.io import AHEAD, write_video
    from facedetail.model_file import load_model
    from facedetail.synthesis import Synthesizer

    model = load_model(model_path)
    c0 = time.process_time()
    t0 = time.perf_counter()
    drive = load_drive(drive_path, model, tracker=tracker, ahead=ahead)
    t1 = time.perf_counter()
    synth = Synthesizer(model)
    t2 = time.perf_counter()
    made = plan(synth, drive.points)
    t3 = time.perf_counter()
    frames = render_drive(synth, made, drive)
    ahead = AHEAD if ahead is None else ahead
    count = write_video(out, frames, drive.fps, audio=drive.audio, ahead=ahead)
    t4 = time.perf_counter()
    cpu = time.process_time() - c0
    total = t4 - t0
    return {
        "frames": count,
        "fps": round(count / total, 2),
        "fps_without_synthesizer_setup": round(count / (total - (t2 - t1)), 2),
        "s": {
            "load_drive": round(t1 - t0, 2),
            "synthesizer": round(t2 - t1, 2),
            "plan": round(t3 - t2, 2),
            "render_and_encode": round(t4 - t3, 2),
        },
        "render_and_encode_fps": round(count / (t4 - t3), 2),
        "cpu_s": round(cpu, 2),  # process CPU time: the work, whatever the overlap
        "sha256": _sha(out),
    }


def animate(data: Path, work: Path, n: int) -> dict:
    from facedetail.io import open_source, write_track
    from facedetail.tracking import DlibTracker, track_source

    model = _model(data, work)
    video = _drive_video(data, work, n)
    track = work / f"man-mouth-{n}.npz"
    result: dict = {"frames": n, "drive": str(video)}
    tracked = {}
    for label, every in (("every_frame", 1), ("followed", None)):
        for mode, ahead in (("serial", 0), ("pipelined", None)):
            tracker = DlibTracker(redetect_every=every) if every else DlibTracker()
            t = time.perf_counter()
            got = track_source(open_source(video), tracker=tracker, ahead=ahead)
            tracked[label, mode] = got
            result.setdefault("tracking_fps", {}).setdefault(label, {})[mode] = round(
                n / (time.perf_counter() - t), 1
            )
        same = np.array_equal(tracked[label, "serial"].points, tracked[label, "pipelined"].points)
        result["tracking_fps"][label]["pipelined_points_identical"] = bool(same)
    write_track(track, tracked["followed", "pipelined"])
    runs = {}
    with tempfile.TemporaryDirectory(dir=work) as tmp:
        for mode, ahead in (("serial", 0), ("pipelined", None)):
            runs["from_track", mode] = _animate(model, track, Path(tmp) / f"t-{mode}.mp4", ahead)
            print(f"animated from the track, {mode}", file=sys.stderr, flush=True)
        for label, every in (("every_frame", 1), ("followed", None)):
            for mode, ahead in (("serial", 0), ("pipelined", None)):
                tracker = DlibTracker(redetect_every=every) if every else DlibTracker()
                out = Path(tmp) / f"v-{label}-{mode}.mp4"
                runs[f"from_video_{label}", mode] = _animate(model, video, out, ahead, tracker)
                print(f"animated from the video, {label}, {mode}", file=sys.stderr, flush=True)
    for (what, mode), r in runs.items():
        result.setdefault(what, {})[mode] = r
    for what in {w for w, _ in runs}:
        pair = result[what]
        pair["identical"] = pair["serial"].pop("sha256") == pair["pipelined"].pop("sha256")
        pair["speedup"] = round(pair["pipelined"]["fps"] / pair["serial"]["fps"], 2)
    return result


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    p.add_argument("--frames", type=int, default=1008, help="frames of the drive (animate)")
    p.add_argument("--work", type=Path, default=None, help="folder for the model and the drive")
    p.add_argument("--skip-tracking", action="store_true")
    p.add_argument("--skip-animate", action="store_true")
    args = p.parse_args()
    sys.path.insert(0, str(REPO / "src"))
    result: dict = {"cpus": os.cpu_count(), "load_before": os.getloadavg()}
    if not args.skip_tracking:
        result["tracking"] = tracking(args.data)
    if not args.skip_animate:
        work = args.work or Path(tempfile.mkdtemp(prefix="fd-animate-"))
        work.mkdir(parents=True, exist_ok=True)
        result["animate"] = animate(args.data, work, args.frames)
    result["load_after"] = os.getloadavg()
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
