"""How long one piecewise-affine source map takes (a micro-benchmark).

Usage::

    PYTHONPATH=src python benchmarks/warp_map_time.py MODEL.fdm [--targets 30] [--repeats 5]

The model's reference points and canvas make the mesh (``_piecewise_affine.mesh``);
the targets are the model's clip's tracked frames (every 7th found frame), in canvas
coordinates, as ``Synthesizer.warp_map`` gets them.  The map is what the synthesizer
computes per frame in real time.  Prints one JSON object: the mesh's vertices and
triangles and the median and minimum milliseconds of a map.

Refined meshes (commit 9863a96: ``refine="tps"``, a grid of extra vertices in the
gaps moved by the points' thin-plate spline; ``curves=``, Catmull-Rom midpoints of
the lip contours) were timed with this script on man-mouth's 432x300 canvas: plain
91 vertices / 164 triangles 0.437 ms, lips 111 / 204 0.476 ms, tps 140 / 262
0.504 ms, both 160 / 302 0.528 ms (medians; ``warp_accuracy.py`` found neither
lowering the landmark error, so neither was kept).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from facedetail._piecewise_affine import mesh, piecewise_affine_map


def main(argv: list[str] | None = None) -> int:
    from facedetail.io import open_source
    from facedetail.model_file import load_model
    from facedetail.synthesis import Synthesizer
    from facedetail.tracking import track_source

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model")
    ap.add_argument("--targets", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    model = load_model(args.model)
    synth = Synthesizer(model)
    track = track_source(open_source(model.source))
    found = [t for t in range(0, len(track.points), 7) if track.found[t]][: args.targets]
    targets = [synth.canvas_points(track.points[t]) for t in found]
    m = mesh(model.reference, model.canvas_shape)
    piecewise_affine_map(m, targets[0], model.reference)  # compiled before timing
    seconds = []
    for _ in range(args.repeats):
        for target in targets:
            t0 = time.perf_counter()
            piecewise_affine_map(m, target, model.reference)
            seconds.append(time.perf_counter() - t0)
    out = {
        "model": args.model,
        "canvas": list(model.canvas_shape),
        "targets": len(targets),
        "vertices": len(m.vertices(model.reference)),
        "triangles": len(m.triangles),
        "ms_median": round(1e3 * float(np.median(seconds)), 3),
        "ms_min": round(1e3 * float(np.min(seconds)), 3),
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
