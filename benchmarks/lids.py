"""dlib's eye opening against MediaPipe's, with and without the lid correction.

Usage::

    PYTHONPATH=src python benchmarks/lids.py [CLIP.mp4 ...] [--cache DIR] [--mediapipe DIR]

For each clip (default: the four shared clips), the clip is tracked as
``facedetail track`` tracks it (:func:`facedetail.tracking.track_source`, default
smoothing) with ``lids=False`` (dlib's points) and ``lids=True``
(:func:`facedetail.tracking.correct_lids` on every frame before the smoothing), and
each eye's opening (lid gap over eye width: the mean of the gaps 37-41 and 38-40, or
43-47 and 44-46, over the corner distance) is compared with MediaPipe's face mesh
(``independent.py``: the same gap, three lid pairs, over its corner distance), a
tracker facedetail does not use:

- ``corr``: Pearson correlation over frames, per eye;
- ``mad``: mean absolute difference of the openings (eye widths);
- ``shut``: the frames where MediaPipe's opening is below :data:`SHUT` of its median
  (a shut eye), and the median dlib opening there as a fraction of dlib's median
  (``shut_opening``; MediaPipe's own is ``mediapipe_shut_opening``) and the frame numbers;
- ``median``: the median opening over the clip (``mediapipe_median`` MediaPipe's); on a
  clip whose eyes are shut or lowered for half its frames (woman-frown) it falls in the
  gap between the open and the shut frames and moves a lot with a few frames, so also
- ``open_median``: the median opening over the frames MediaPipe has open (above
  :data:`OPEN` of its median; ``mediapipe_open_median``), and ``open_kept``: the 10th
  percentile over those frames of this opening over dlib's (1: open eyes never narrowed);
- ``ms_per_frame``: the time :func:`~facedetail.tracking.correct_lids` takes per frame
  (both eyes), median over the clip's frames.

Tracks are cached in ``--cache`` (``tracks/CLIP.npz``, ``tracks-lids/CLIP.npz``; delete
``tracks-lids`` after changing the correction);
MediaPipe's landmarks are read from ``--mediapipe`` (``CLIP-N.npz`` of
``retarget.py``'s cache, N the clip's frame count) or computed and stored there.
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

CLIPS = ("man-mouth", "woman-eyes", "man-pucker", "woman-frown")
#: MediaPipe counts an eye as shut below this fraction of its clip's median opening
#: (``retarget.py``'s BLINK).
SHUT = 0.35
#: MediaPipe counts an eye as open above this fraction of its clip's median opening.
OPEN = 0.7
_MP_EYES = (
    ((33, 133), (160, 159, 158), (144, 145, 153)),
    ((263, 362), (387, 386, 385), (373, 374, 380)),
)
_D_EYES = (((36, 39), (37, 38), (41, 40)), ((42, 45), (43, 44), (47, 46)))


def openings(points: np.ndarray, eyes) -> np.ndarray:
    """(N, 2) lid gap over corner distance of each eye in (N, P, 2) points."""
    out = []
    for (a, b), up, lo in eyes:
        w = np.linalg.norm(points[:, a] - points[:, b], axis=-1)
        g = np.linalg.norm(points[:, list(up)] - points[:, list(lo)], axis=-1).mean(-1)
        out.append(g / w)
    return np.stack(out, 1)


def compare(d: np.ndarray, m: np.ndarray, base: np.ndarray | None = None) -> dict:
    """Per eye: dlib openings ``d`` against MediaPipe's ``m``, (N, 2) each.

    ``base``: dlib's own openings, for ``open_kept`` (default ``d``).
    """
    base = d if base is None else base
    res = {}
    for e, name in enumerate(("eye_right", "eye_left")):
        ok = np.isfinite(d[:, e]) & np.isfinite(m[:, e])
        dd, mm, bb = d[ok, e], m[ok, e], base[ok, e]
        shut = mm < SHUT * np.median(mm)
        wide = mm > OPEN * np.median(mm)
        res[name] = {
            "corr": round(float(np.corrcoef(dd, mm)[0, 1]), 3),
            "mad": round(float(np.abs(dd - mm).mean()), 4),
            "median": round(float(np.median(dd)), 3),
            "mediapipe_median": round(float(np.median(mm)), 3),
            "open_median": round(float(np.median(dd[wide])), 3),
            "mediapipe_open_median": round(float(np.median(mm[wide])), 3),
            "open_kept": round(float(np.percentile(dd[wide] / bb[wide], 10)), 3),
            "shut_frames": np.flatnonzero(ok)[shut].tolist(),
            "shut_opening": (
                round(float(np.median(dd[shut]) / np.median(dd)), 3) if shut.any() else None
            ),
            "mediapipe_shut_opening": (
                round(float(np.median(mm[shut]) / np.median(mm)), 3) if shut.any() else None
            ),
        }
    return res


def _track(clip: Path, out: Path, lids: bool):
    from facedetail.io import open_source, read_track, write_track
    from facedetail.tracking import track_source

    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        write_track(out, track_source(open_source(clip), lids=lids))
    return read_track(out)


def _marks(clip: Path, n: int, folder: Path) -> np.ndarray:
    import independent

    from facedetail.io import open_source

    out = folder / f"{clip.stem}-{n}.npz"
    if out.exists():
        z = np.load(out)
        if np.array_equal(z["idx"], np.arange(n)):
            return z["marks"]
    marks = independent.track(list(open_source(clip).iter_frames()))
    folder.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, idx=np.arange(n), marks=marks, shifted=np.full_like(marks, np.nan))
    return marks


def _timing(clip: Path, points: np.ndarray, found: np.ndarray) -> float:
    from facedetail.io import open_source
    from facedetail.tracking import correct_lids

    times = []
    for k, frame in enumerate(open_source(clip).iter_frames()):
        if not found[k]:
            continue
        t0 = time.perf_counter()
        correct_lids(frame, points[k])
        times.append(time.perf_counter() - t0)
    return round(1000 * float(np.median(times)), 3)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("clips", nargs="*", type=Path)
    ap.add_argument("--cache", type=Path, default=Path("/tmp/blink-cache"))
    ap.add_argument("--mediapipe", type=Path, default=Path("/tmp/blink-cache/mediapipe"))
    args = ap.parse_args(argv)
    clips = args.clips or [Path("/work/shared/data/clips") / f"{c}.mp4" for c in CLIPS]
    result = {}
    for clip in clips:
        before = _track(clip, args.cache / "tracks" / f"{clip.stem}.npz", lids=False)
        after = _track(clip, args.cache / "tracks-lids" / f"{clip.stem}.npz", lids=True)
        marks = _marks(clip, len(before.points), args.mediapipe)
        m = openings(marks, _MP_EYES)
        d = openings(before.points, _D_EYES)
        result[clip.stem] = {
            "before": compare(d, m),
            "after": compare(openings(after.points, _D_EYES), m, base=d),
            "ms_per_frame": _timing(clip, before.points, before.found),
        }
        print(clip.stem, json.dumps(result[clip.stem]), file=sys.stderr)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
