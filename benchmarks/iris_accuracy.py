"""How well facedetail's iris centres agree with MediaPipe's, on the shared clips (prints JSON).

Every frame of each clip is tracked by dlib the way facedetail tracks a video
(:func:`facedetail.tracking.track_source`, default stabilization), its irises
found by :func:`facedetail.tracking._iris.iris_centres`, and the same decoded
frames tracked by MediaPipe's face mesh with ``refine_landmarks=True`` (iris
centres 468 and 473), a tracker facedetail does not use.

MediaPipe's coordinates put pixel edges at integers (x·width); dlib's and
facedetail's put pixel centres there, so 0.5 px is subtracted from MediaPipe's
(measured: MediaPipe's points of a frame and of its mirror image sum to
480.4 px on a 480 px frame, not 479).

Per clip and eye it reports, over the frames where MediaPipe's eye is open
and the iris is found: the median / 90th percentile / largest distance (px)
between the two centres, the mean offset (dx, dy), and the same distances
once that offset is removed (what matters for gaze as a control point, which
moves with the iris, not with a constant).  The visibility flag is compared
with MediaPipe's eye opening (mean gap of three lid pairs over its iris
diameter, 469-471): below 0.25 the eye is closed, from 0.40 open; between is a
squint counted apart (the two modes of that ratio on the clips lie at
0.1-0.2 and 0.5-0.9, chosen before the detector was tuned).

The detector's constants were chosen on ``man-pucker`` and ``woman-eyes``;
``man-mouth`` and ``woman-frown`` confirm them (``"role"`` in the output).

It also writes ``--figure`` (default ``iris-aside.png``): the ``woman-eyes``
frame where MediaPipe's irises lie furthest to one side of the eye, cropped to
the eyes, enlarged, with facedetail's centres (blue crosses) and MediaPipe's
(red circles).

Usage::

    PYTHONPATH=src python benchmarks/iris_accuracy.py [--clips DIR] [--cache DIR]
        [--figure PNG]

``--cache DIR`` keeps the dlib and MediaPipe tracks (``NAME.npz``) between
runs.  Needs the MediaPipe venv (see ``benchmarks/independent.py``).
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

from facedetail.io import open_source
from facedetail.tracking import track_source
from facedetail.tracking._iris import iris_centres

CLIPS = {
    "man-pucker": "tuning",
    "woman-eyes": "tuning",
    "man-mouth": "confirmation",
    "woman-frown": "confirmation",
}
#: MediaPipe's pixel-edge convention against dlib's pixel centres (see the docstring).
MP_SHIFT = 0.5
#: MediaPipe eye opening (lid gap / iris diameter) below which an eye is closed, and from
#: which it is open.
CLOSED_BELOW, OPEN_FROM = 0.25, 0.40
IRIS = (independent.RIGHT_IRIS, independent.LEFT_IRIS)
EYES = (independent.RIGHT_EYE, independent.LEFT_EYE)
NAMES = ("right", "left")  # the subject's: image left, then image right


def tracks(path: Path, frames: list[np.ndarray], cache: Path | None):
    """dlib points (N, 68, 2), found (N,), MediaPipe points (N, 478, 2), cached by name."""
    store = cache / f"{path.stem}.npz" if cache else None
    if store and store.is_file():
        data = np.load(store)
        return data["dlib"], data["found"], data["mp"]
    track = track_source(open_source(path))
    mp = independent.track(frames)
    if store:
        cache.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(store, dlib=track.points, found=track.found, mp=mp)
    return track.points, track.found, mp


def mp_opening(mp: np.ndarray) -> np.ndarray:
    """(N, 2) each eye's lid gap over its iris diameter, by MediaPipe."""
    out = np.full((len(mp), 2), np.nan)
    for k, lm in enumerate(mp):
        if not np.isfinite(lm).all():
            continue
        gaps = independent.eye_openings(lm)
        for e, iris in enumerate(IRIS):
            out[k, e] = gaps[e] / np.linalg.norm(lm[iris + 1] - lm[iris + 3])
    return out


def mp_gaze(mp: np.ndarray) -> np.ndarray:
    """(N, 2) MediaPipe's iris offset from the eye's corner midpoint, along the eye, per width."""
    out = np.full((len(mp), 2), np.nan)
    for e, (eye, iris) in enumerate(zip(EYES, IRIS, strict=True)):
        a, b = mp[:, eye["corners"][0]], mp[:, eye["corners"][1]]
        axis = b - a
        width = np.linalg.norm(axis, axis=1)
        out[:, e] = ((mp[:, iris] - (a + b) / 2) * axis).sum(1) / width**2
    return out


def stats(x: np.ndarray) -> dict[str, float | None]:
    if not len(x):
        return {"median": None, "p90": None, "max": None}
    return {
        "median": round(float(np.median(x)), 2),
        "p90": round(float(np.percentile(x, 90)), 2),
        "max": round(float(np.max(x)), 2),
    }


def clip_report(frames, points, found, mp):
    """Errors and visibility agreement of one clip (see the module docstring)."""
    n = len(frames)
    mine = np.full((n, 2, 2), np.nan)
    visible = np.zeros((n, 2), bool)
    t0 = time.perf_counter()
    for k in range(n):
        if found[k]:
            mine[k], visible[k] = iris_centres(frames[k], points[k])
    ms = (time.perf_counter() - t0) / max(n, 1) * 1000
    opening = mp_opening(mp)
    ref = mp[:, list(IRIS)] - MP_SHIFT
    out = {"frames": n, "ms_per_frame": round(ms, 2), "eyes": {}}
    for e, name in enumerate(NAMES):
        is_open = opening[:, e] >= OPEN_FROM
        closed = opening[:, e] < CLOSED_BELOW
        squint = ~is_open & ~closed & np.isfinite(opening[:, e])
        both = is_open & visible[:, e]
        d = mine[both, e] - ref[both, e]
        bias = d.mean(0) if len(d) else np.full(2, np.nan)
        agree = both.sum() + (closed & ~visible[:, e]).sum()
        out["eyes"][name] = {
            "error_px": stats(np.linalg.norm(d, axis=1)),
            "mean_offset_px": [round(float(v), 2) for v in bias],
            "error_without_offset_px": stats(np.linalg.norm(d - bias, axis=1)),
            "visibility": {
                "open": int(is_open.sum()),
                "open_found": int(both.sum()),
                "closed": int(closed.sum()),
                "closed_found": int((closed & visible[:, e]).sum()),
                "squint": int(squint.sum()),
                "squint_found": int((squint & visible[:, e]).sum()),
                "agreement": round(float(agree / max((is_open | closed).sum(), 1)), 3),
            },
        }
    return out, mine, visible


def aside_figure(frames, points, mp, mine, path: Path) -> dict:
    """Write the frame where MediaPipe's irises lie furthest aside, with both centres."""
    opening = mp_opening(mp)
    gaze = mp_gaze(mp).mean(1)
    gaze[~(opening >= OPEN_FROM).all(1)] = np.nan
    k = int(np.nanargmax(np.abs(gaze)))
    ref = mp[k, list(IRIS)] - MP_SHIFT
    eyes = points[k, 36:48]
    lo, hi = eyes.min(0), eyes.max(0)
    pad = np.array([0.12, 0.3]) * (hi[0] - lo[0])
    x0, y0 = np.floor(lo - pad).astype(int)
    x1, y1 = np.ceil(hi + pad).astype(int)
    zoom = 6
    crop = cv2.cvtColor(np.ascontiguousarray(frames[k][y0:y1, x0:x1]), cv2.COLOR_RGB2BGR)
    crop = cv2.resize(crop, None, fx=zoom, fy=zoom, interpolation=cv2.INTER_CUBIC)

    def at(p):  # frame px (pixel centres at integers) -> crop px, fixed point (shift 4)
        return tuple(round(float(v)) for v in ((p - [x0, y0]) * zoom + (zoom - 1) / 2) * 16)

    for p in ref:
        cv2.circle(crop, at(p), int(1.5 * zoom * 16), (0, 0, 255), 2, cv2.LINE_AA, shift=4)
    for p in mine[k]:
        if np.isfinite(p).all():
            c = np.array(at(p))
            for dx, dy in ((1, 0), (0, 1)):
                arm = np.array([dx, dy]) * int(2.5 * zoom * 16)
                cv2.line(crop, tuple(c - arm), tuple(c + arm), (255, 160, 0), 2, cv2.LINE_AA, 4)
    cv2.imwrite(str(path), crop)
    return {
        "frame": k,
        "mediapipe_gaze": round(float(gaze[k]), 3),
        "error_px": [round(float(np.linalg.norm(mine[k, e] - ref[e])), 2) for e in range(2)],
        "figure": str(path),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(os.environ.get("FACEDETAIL_DATA", "/work/shared/data")) / "clips"
    parser.add_argument("--clips", type=Path, default=default)
    parser.add_argument("--cache", type=Path, default=None)
    parser.add_argument("--figure", type=Path, default=Path("iris-aside.png"))
    args = parser.parse_args(argv)
    reason = independent.skip_reason()
    if reason:
        print(json.dumps({"skipped": reason}))
        return 0
    report = {"mediapipe_shift_px": MP_SHIFT, "open_from": OPEN_FROM,
              "closed_below": CLOSED_BELOW, "clips": {}}  # fmt: skip
    for name, role in CLIPS.items():
        path = args.clips / f"{name}.mp4"
        frames = list(open_source(path).iter_frames())
        points, found, mp = tracks(path, frames, args.cache)
        result, mine, _ = clip_report(frames, points, found, mp)
        result["role"] = role
        if name == "woman-eyes":
            result["aside"] = aside_figure(frames, points, mp, mine, args.figure)
        report["clips"][name] = result
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
