"""Benchmark of ``facedetail batch``: frames per second on 1 and 2 workers, one long drive split.

Usage::

    python benchmarks/batch.py [--clips man-mouth,man-pucker,woman-eyes,woman-frown]
                               [--data ../shared/data] [--out DIR] [--workers 1,2]
                               [--many-clips man-pucker,woman-eyes] [--skip-long | --skip-many]

On the shared clips: every clip is tracked once (``facedetail track``), a
model built from each by one batch (its own track as ``--points``), then one
batch animates every model by every other clip's track (all four models,
each driven by the other three) on a LocalCluster of 1 worker and again of 2
(fresh output folders: nothing is skipped as complete).  Then the longest
clip alone drives one model, on 1 worker and on 2: the speed-up of one long
drive split into frame ranges.  Wall times include starting and closing the
cluster, as the command does.  ``--many-clips`` limits the many-drives batch to
some of the models (each driven by the other chosen clips) when the machine is
too slow for all twelve drives.  A LocalCluster of N workers gives each worker
cores/N threads for the library's numba kernels, so 1 worker already uses
every core in those kernels.  Prints one JSON object.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CLIPS = ("man-mouth", "man-pucker", "woman-eyes", "woman-frown")


def _results(outdir: Path) -> list[dict]:
    with open(outdir / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _batch(rows: list[str], folder: Path, name: str, workers: int) -> dict:
    from facedetail.batch import run_batch

    jobs = folder / f"{name}.csv"
    jobs.write_text("kind,input,output,drive,mode,options\n" + "\n".join(rows) + "\n")
    out = folder / name
    t0 = time.perf_counter()
    code = run_batch(jobs, out, workers=workers, progress=False)
    wall = time.perf_counter() - t0
    res = _results(out)
    frames = sum(int(r["frames"]) for r in res)
    return {
        "exit": code,
        "jobs": len(res),
        "statuses": sorted({r["status"] for r in res}),
        "frames": frames,
        "wall_s": round(wall, 2),
        "frames_per_s": round(frames / wall, 2) if frames else None,
        "job_seconds_sum": round(sum(float(r["seconds"]) for r in res), 2),
    }


def _on_workers(report: dict, key: str, rows: list[str], folder, workers) -> None:
    """Run one batch on every worker count into ``report[key]`` (and the speed-up of the
    first two), printing the report so far after each."""
    for n in workers:
        report[key][f"{n}_workers"] = _batch(rows, folder, f"{key}-{n}", n)
        print(json.dumps(report), file=sys.stderr, flush=True)
    if len(workers) > 1:
        one, two = (report[key][f"{n}_workers"]["wall_s"] for n in workers[:2])
        report[key]["speedup"] = round(one / two, 2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clips", default=",".join(CLIPS))
    ap.add_argument(
        "--data", default=os.environ.get("FACEDETAIL_DATA", str(REPO.parent / "shared" / "data"))
    )
    ap.add_argument("--out", help="working folder (default: a temporary one)")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--skip-many", action="store_true", help="only the long drive")
    ap.add_argument("--skip-long", action="store_true", help="only the many drives")
    ap.add_argument(
        "--many-clips",
        help="the models (and drives) of the many-drives batch (default: all of --clips)",
    )
    a = ap.parse_args()
    from facedetail.cli import main as cli
    from facedetail.io import open_source

    clips = [Path(a.data) / "clips" / f"{c}.mp4" for c in a.clips.split(",")]
    folder = Path(a.out or tempfile.mkdtemp(prefix="facedetail-batch-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    workers = [int(w) for w in a.workers.split(",")]
    report: dict = {"cpu_count": os.cpu_count(), "clips": {}, "folder": str(folder)}

    for clip in clips:  # tracked once: the drives and the builds' points
        track = folder / f"{clip.stem}.npz"
        t0 = time.perf_counter()
        if not track.exists():
            assert cli(["track", str(clip), "-o", str(track), "-q"]) == 0
        report["clips"][clip.stem] = {
            "frames": len(open_source(clip)),
            "track_s": round(time.perf_counter() - t0, 2),
        }
    # Models already in the folder are kept (the batch skips nothing else: a model made
    # by another run has no manifest entry here, so it is not listed at all).
    builds = [
        f"build,{c},../models/{c.stem}.fdm,,,--points {c.stem}.npz"
        for c in clips
        if not (folder / "models" / f"{c.stem}.fdm").exists()
    ]
    if builds:
        report["build"] = _batch(builds, folder, "build", max(workers))
    print(json.dumps(report), file=sys.stderr, flush=True)

    if not a.skip_long:
        longest = max(clips, key=lambda c: report["clips"][c.stem]["frames"])
        model = next(c for c in clips if c != longest)
        row = [f"animate,models/{model.stem}.fdm,long.mp4,{longest.stem}.npz,,"]
        report["long"] = {"model": model.stem, "drive": longest.stem}
        _on_workers(report, "long", row, folder, workers)
    many = [c for c in clips if not a.many_clips or c.stem in a.many_clips.split(",")]
    drives = [
        f"animate,models/{m.stem}.fdm,{m.stem}-by-{d.stem}.mp4,{d.stem}.npz,,"
        for m in many
        for d in many
        if d != m
    ]
    # the batches below resolve models/... relative to the jobs file: the same folder
    if not a.skip_many:
        report["many"] = {"models": [c.stem for c in many], "drives": len(drives)}
        _on_workers(report, "many", drives, folder, workers)

    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
