"""Brow heights of a clip by dense optical flow, a third opinion beside dlib and MediaPipe.

Usage::

    PYTHONPATH=src python benchmarks/brow_flow.py CLIP.mp4 [CLIP.mp4 ...] [--cache DIR]

``retarget.py`` compares the driver's brows (MediaPipe) with the output's
(MediaPipe).  Where a driver's brows move a pixel or two, dlib (which made the
drive) and MediaPipe (which measures it) can each see motion the other does not,
and neither says which is the face's.  This measures each brow's height above
its eye's corners (the same feature as ``independent.brow_heights``, in
interocular units, relative to frame 0) from the image alone: pyramidal
Lucas–Kanade flow from frame 0 to frame t of a grid of pixels in discs on the
brow and on the two eye corners of frame 0 (the discs placed with dlib's
points of frame 0 only; pixels whose forward and backward flows disagree by
more than :data:`FB_ERROR` dropped), the median motion of the brow's minus the
corners' along the face's up direction.  (Farneback's dense flow, tried first,
reads a brow region moved up by a known 1-3 px 10 % short; Lucas–Kanade
within 0.01 px: ``tests/test_brow_flow.py``.)

A closed eye's lids sweep through the corner discs, so frames within
:data:`BLINK_MARGIN` of a blink (dlib's lid gap below :data:`BLINK_OPEN` of
frame 0's) are left out of every number; so is any frame in which a tracker
found no face.

For each brow it prints (JSON): the flow's 5-95 % spread; dlib's (the drive's
track, ``retarget.driver_track``) and MediaPipe's (``retarget.driver_marks``,
cached under ``--cache``, default ``/tmp/retarget-cache``), and how each
correlates with the flow and with the other, and MediaPipe's and dlib's
correlation with MediaPipe's mouth opening.

Measured on the shared clips (open-eye frames; interocular distance about 100 px):
man-mouth's brows move 0.008 / 0.010 (right / left) by the flow, a pixel, where
MediaPipe reads 0.020 / 0.031 and dlib 0.026 / 0.027; the flow follows dlib's
(0.66 / 0.82), not MediaPipe's (0.11 / 0.25), whose reading follows the mouth
opening (0.47).  See ``retarget.py``'s notes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import independent

BLINK_OPEN = 0.6
"""An eye counts as closing below this fraction of its frame-0 lid gap (dlib's)."""
BLINK_MARGIN = 3
"""Frames on each side of a closing eye left out too."""
BROW_RADIUS = 0.07
"""Disc radius (interocular distances) around each of dlib's five brow points."""
CORNER_RADIUS = 0.05
"""Disc radius (interocular distances) around each eye corner."""
FB_ERROR = 0.3
"""Largest forward-backward disagreement (px) of a kept pixel's flow."""
GRID = 3
"""Spacing (px) of the pixels tracked in each disc."""
_LUCAS_KANADE = {
    "winSize": (15, 15),
    "maxLevel": 3,
    "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 0.001),
}
_BROWS = {
    "brow_right": (tuple(range(17, 22)), (36, 39)),
    "brow_left": (tuple(range(22, 27)), (42, 45)),
}


def _disc(centres: np.ndarray, radius: float) -> np.ndarray:
    """Grid pixels (x, y), :data:`GRID` apart, within ``radius`` of any centre."""
    lo, hi = np.floor(centres.min(0) - radius), np.ceil(centres.max(0) + radius)
    xx, yy = np.meshgrid(np.arange(lo[0], hi[0] + 1, GRID), np.arange(lo[1], hi[1] + 1, GRID))
    grid = np.column_stack([xx.ravel(), yy.ravel()])
    near = (np.linalg.norm(grid[:, None] - centres[None], axis=2) <= radius).any(1)
    return grid[near].astype(np.float32)


def _median_motion(g0: np.ndarray, g: np.ndarray, pts: np.ndarray) -> np.ndarray:
    p0 = pts.reshape(-1, 1, 2)
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(g0, g, p0, None, **_LUCAS_KANADE)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(g, g0, p1, None, **_LUCAS_KANADE)
    err = np.linalg.norm((back - p0).reshape(-1, 2), axis=1)
    ok = (st1.ravel() == 1) & (st2.ravel() == 1) & (err <= FB_ERROR)
    if not ok.any():
        return np.full(2, np.nan)
    return np.median((p1 - p0).reshape(-1, 2)[ok], axis=0)


def brow_heights_by_flow(frames: list[np.ndarray], points0: np.ndarray) -> dict[str, np.ndarray]:
    """Each brow's height above its eye corners, relative to frame 0, by optical flow.

    Parameters
    ----------
    frames : list of ndarray, shape (H, W, 3), uint8 RGB
        Frame 0 is the reference.
    points0 : ndarray, shape (68, 2)
        dlib's points of frame 0: where the brow and corner discs lie, and the
        interocular distance and up direction.

    Returns
    -------
    dict
        ``brow_right``, ``brow_left``: ndarray, shape (len(frames),), interocular
        units, positive up (0 at frame 0).

    Example
    -------
    >>> h = brow_heights_by_flow(frames, track.points[0])  # doctest: +SKIP
    """
    p0 = np.asarray(points0, dtype=np.float64)
    right, left = p0[[36, 39]].mean(0), p0[[42, 45]].mean(0)
    io = float(np.linalg.norm(left - right))
    across = (left - right) / io
    up = np.array([across[1], -across[0]])
    if np.dot(up, p0[27] - p0[33]) < 0:  # 27: nose bridge, above 33: nose tip
        up = -up
    g0 = cv2.cvtColor(np.ascontiguousarray(frames[0]), cv2.COLOR_RGB2GRAY)
    discs = {
        name: (_disc(p0[list(b)], BROW_RADIUS * io), _disc(p0[list(c)], CORNER_RADIUS * io))
        for name, (b, c) in _BROWS.items()
    }
    out = {name: np.zeros(len(frames)) for name in _BROWS}
    for t, frame in enumerate(frames):
        g = cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY)
        for name, (brow, corners) in discs.items():
            d = _median_motion(g0, g, brow) - _median_motion(g0, g, corners)
            out[name][t] = float(np.dot(d, up)) / io
    return out


def open_eye_frames(points: np.ndarray) -> np.ndarray:
    """Frames away from a blink: both lid gaps (dlib) at least :data:`BLINK_OPEN` of frame 0's."""
    p = np.asarray(points, dtype=np.float64)
    gaps = []
    for eye in ((37, 41, 38, 40), (43, 47, 44, 46)):
        a, b, c, d = eye
        gaps.append(
            (np.linalg.norm(p[:, a] - p[:, b], axis=1) + np.linalg.norm(p[:, c] - p[:, d], axis=1))
            / 2
        )
    closing = np.zeros(len(p), bool)
    for g in gaps:
        closing |= g < BLINK_OPEN * g[0]
    near = closing.copy()
    for s in range(1, BLINK_MARGIN + 1):
        near[s:] |= closing[:-s]
        near[:-s] |= closing[s:]
    return ~near


def _corr(a: np.ndarray, b: np.ndarray) -> float | None:
    ok = ~(np.isnan(a) | np.isnan(b))
    if ok.sum() < 3 or a[ok].std() == 0 or b[ok].std() == 0:
        return None
    return round(float(np.corrcoef(a[ok], b[ok])[0, 1]), 3)


def _spread(v: np.ndarray) -> float:
    return round(float(np.nanpercentile(v, 95) - np.nanpercentile(v, 5)), 4)


def measure_clip(clip: Path, cache: Path) -> dict:
    from retarget import FEATURES, _features, dlib_features, driver_marks, driver_track

    from facedetail.io import open_source, read_track

    track = read_track(driver_track(clip, cache))
    frames = open_source(clip).read(list(range(len(track.points))))
    idx = np.arange(len(frames))
    mp = _features(driver_marks(clip, idx, cache)[0])
    dl = _features(track.points, dlib_features)
    flow = brow_heights_by_flow(frames, track.points[0])
    keep = open_eye_frames(track.points) & track.found & ~np.isnan(mp["mouth"])
    result = {"clip": clip.stem, "frames": len(frames), "open_eye_frames": int(keep.sum())}
    for name in FEATURES[3:]:
        f, m, d = flow[name][keep], mp[name][keep], dl[name][keep]
        result[name] = {
            "flow_range": _spread(f),
            "mediapipe_range": _spread(m),
            "dlib_range": _spread(d),
            "flow_vs_mediapipe": _corr(f, m),
            "flow_vs_dlib": _corr(f, d),
            "mediapipe_vs_dlib": _corr(m, d),
            "mediapipe_vs_mouth": _corr(m, mp["mouth"][keep]),
            "dlib_vs_mouth": _corr(d, mp["mouth"][keep]),
        }
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("clips", nargs="+", type=Path)
    ap.add_argument("--cache", type=Path, default=Path("/tmp/retarget-cache"))
    args = ap.parse_args(argv)
    reason = independent.skip_reason()
    if reason:
        print(json.dumps({"skipped": reason}))
        return 0
    print(json.dumps({"clips": [measure_clip(c, args.cache) for c in args.clips]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
