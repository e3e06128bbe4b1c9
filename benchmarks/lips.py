"""Crossed inner lips: how often dlib crosses them, the mesh triangles they turn, the warp error.

Usage::

    PYTHONPATH=src python benchmarks/lips.py MODEL.fdm [MODEL.fdm ...] [--frames 24]
        [--track CLIP_TRACK.npz ...] [--no-warp]

For each model (its clip is the one it was built from), the clip is tracked as
``facedetail track`` tracks it, with and without :func:`facedetail.tracking.uncross_lips`
(``lips=False`` / ``lips=True``; ``--track`` gives the ``lips=False`` track instead of
tracking again, and the ``lips=True`` one is that track passed through
``uncross_lips``, which is what ``track_frames`` does after the smoothing), and on the
model's fixed warp mesh (``Synthesizer``'s piecewise-affine mesh of the model's
reference shape) every frame's target is checked:

- ``crossed_pairs`` / ``crossed_frames``: inner-lip pairs (61-67, 62-66, 63-65) whose
  upper point lies below the lower along the face's up direction, and frames with any;
- ``turned_over`` / ``turned_over_frames``: mesh triangles whose signed area has the
  opposite sign of the reference's (the picture folds there), and frames with any;
- ``sign_changed``: ``warp_accuracy.py``'s ``folded_triangles`` count, which also counts
  triangles of zero area (closed lips whose points meet cover no pixel; they do not fold).

Unless ``--no-warp``, ``warp_accuracy.py`` is then run on the model (mode ``auto``, warp
``pwa``, ``--frames`` held-out frames) with tracking's :data:`~facedetail.tracking.LIPS_DEFAULT`
off and on, and its landmark and mouth errors (MediaPipe re-tracking) are reported.
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

_KEYS = (
    "landmark_px",
    "landmark_px_stable",
    "ratio_to_self",
    "mouth_err_pct",
    "mouth_signed_pct",
    "mouth_err_px",
    "mouth_err_pct_wide",
)


def _crossed(points: np.ndarray) -> np.ndarray:
    from facedetail.tracking._lips import INNER_PAIRS, _down

    down = _down(points)
    gaps = [((points[..., lo, :] - points[..., up, :]) * down).sum(-1) for up, lo in INNER_PAIRS]
    return np.stack(gaps, -1) < 0


def mesh_counts(model, points: np.ndarray) -> dict:
    """Crossed lip pairs and turned-over mesh triangles over a track's frames with a face."""
    from facedetail.synthesis import Synthesizer

    synth = Synthesizer(model)
    mesh = synth._arrays.mesh

    def signed(v: np.ndarray) -> np.ndarray:
        a, b, c = (v[mesh.triangles[:, k]] for k in range(3))
        return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])

    ref = signed(mesh.vertices(model.reference))
    ok = np.isfinite(points).all(axis=(1, 2))
    over, changed = [], []
    for p in points[ok]:
        s = signed(mesh.vertices(synth.canvas_points(p)))
        over.append(int((s * ref < 0).sum()))
        changed.append(int((np.sign(s) != np.sign(ref)).sum()))
    crossed = _crossed(points[ok])
    over, changed = np.array(over), np.array(changed)
    return {
        "frames": int(ok.sum()),
        "crossed_pairs": int(crossed.sum()),
        "crossed_frames": int(crossed.any(-1).sum()),
        "turned_over": int(over.sum()),
        "turned_over_frames": int((over > 0).sum()),
        "sign_changed": int(changed.sum()),
    }


def _warp_accuracy(model_path: str, frames: int, lips: bool) -> dict:
    import warp_accuracy

    import facedetail.tracking as tracking

    before = tracking.LIPS_DEFAULT
    tracking.LIPS_DEFAULT = lips
    try:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            warp_accuracy.main([model_path, "--frames", str(frames), "--modes", "auto"])
    finally:
        tracking.LIPS_DEFAULT = before
    result = json.loads(out.getvalue())
    if "skipped" in result:
        return result
    m = result["models"][0]
    row = m["results"]["auto"]["pwa"]
    return {
        **{k: row[k] for k in _KEYS if k in row},
        "self_px": m["self_px"],
        "folded_triangles_per_frame": m.get("folded_triangles_per_frame"),
    }


def main(argv: list[str] | None = None) -> int:
    from facedetail.io import open_source, read_track
    from facedetail.model_file import load_model
    from facedetail.tracking import track_source, uncross_lips

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("models", nargs="+")
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--track", nargs="*", default=None, help="lips=False tracks, one per model")
    ap.add_argument("--no-warp", action="store_true")
    args = ap.parse_args(argv)
    result = {}
    for k, path in enumerate(args.models):
        model = load_model(path)
        if args.track:
            points = read_track(args.track[k]).points
        else:
            points = track_source(open_source(model.source), lips=False).points
        row = {
            "dlib": mesh_counts(model, points),
            "uncrossed": mesh_counts(model, uncross_lips(points)),
        }
        if not args.no_warp:
            row["warp_accuracy"] = {
                "dlib": _warp_accuracy(path, args.frames, False),
                "uncrossed": _warp_accuracy(path, args.frames, True),
            }
        result[Path(path).stem] = row
        print(Path(path).stem, json.dumps(row), file=sys.stderr, flush=True)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
