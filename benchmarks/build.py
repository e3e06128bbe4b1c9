"""Benchmark of the offline half: track + build every real clip, print JSON.

Usage::

    python benchmarks/build.py [--clips man-mouth,woman-eyes] [--data ../shared/data]

Each clip is built by the real command (``facedetail build``) in a child
process, so its peak memory is measured alone.  Prints one JSON object:
per clip, the frames tracked, tracking frames per second, the time of every
stage, the total wall time, the region count and the child's peak RSS.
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

REPO = Path(__file__).resolve().parents[1]
CLIPS = ("man-mouth", "man-pucker", "woman-eyes", "woman-frown")
# The child runs the real command and reports its own peak RSS (kB) on its last stderr line.
_CHILD = (
    "import resource, sys\n"
    "from facedetail.cli import main\n"
    "code = main(sys.argv[1:])\n"
    "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)\n"
    "sys.exit(code)\n"
)


def bench_clip(clip: Path, out_dir: Path) -> dict:
    from facedetail import load_model
    from facedetail.io import open_source

    model_path = out_dir / f"{clip.stem}.fdm"
    t0 = time.perf_counter()
    run = subprocess.run(
        [sys.executable, "-c", _CHILD, "build", str(clip), "-o", str(model_path), "-q"],
        check=True,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    peak_kb = int(run.stderr.strip().splitlines()[-1])
    model = load_model(model_path)
    frames = len(open_source(clip))
    return {
        "frames": frames,
        "size": list(model.frame_size),
        "prototypes": model.n_prototypes,
        "regions": model.n_regions,
        "wall_s": round(wall, 2),
        "stages_s": {k: round(v, 2) for k, v in model.timings.items()},
        "tracking_fps": round(frames / model.timings["track"], 1),
        "peak_rss_mb": round(peak_kb / 1024, 1),
        "model_mb": round(model_path.stat().st_size / 1e6, 1),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--clips", default=",".join(CLIPS))
    p.add_argument(
        "--data", default=os.environ.get("FACEDETAIL_DATA", str(REPO.parent / "shared" / "data"))
    )
    args = p.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.clips.split(","):
            results[name] = bench_clip(Path(args.data) / "clips" / f"{name}.mp4", Path(tmp))
            print(f"{name}: {results[name]['wall_s']} s", file=sys.stderr)
    print(json.dumps({"benchmark": "build", "cpus": os.cpu_count(), "clips": results}, indent=2))


if __name__ == "__main__":
    main()
