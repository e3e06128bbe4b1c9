"""Retargeting: one actor's model driven by another person's clip, measured independently.

Usage::

    PYTHONPATH=src python benchmarks/retarget.py MODEL.fdm:DRIVE.mp4 [MODEL.fdm:DRIVE.mp4 ...]
        [--max-frames N] [--warps animate pwa bn3 bn1] [--transfer features|similarity]
        [--cache DIR] [--save DIR]

For each (model, driving clip) pair the drive is what ``facedetail animate
MODEL --drive DRIVE`` renders: :func:`facedetail.driving.load_drive` (retarget
``auto``, dlib's tracking with the default smoothing), one
:func:`facedetail.animation.plan` over the whole drive (mode ``auto``,
``AnimationSettings()``), and :func:`facedetail.driving.render_drive`'s frames
(pose ``neutral``).  ``--transfer similarity`` retargets with the plain
similarity transfer of :func:`facedetail.animation.retarget` instead of
:func:`facedetail.driving.retarget_features` (``load_drive``'s default), to
measure what the feature transfer changes.  The row ``animate`` is exactly that, with the library's
default :class:`~facedetail.synthesis.SynthesisSettings` (today the
piecewise-affine warp); the rows ``bn3``, ``bn1``, ``pwa`` of
``warp_accuracy.py``'s :data:`WARPS` plan and render the same drive with that
warp instead.  ``--max-frames`` renders an even subsample of the planned
drive (default: every frame, so that no blink is skipped).

Driver frames and output frames are re-tracked with MediaPipe's face mesh
(``independent.py``; facedetail tracks with dlib) and compared:

- ``corr``: Pearson correlation over frames between driver and output of
  mouth opening, each eye's opening and each brow's height (each divided by
  the interocular distance);
- ``driver_range``: how much the driver moves each (5th-95th percentile
  spread, interocular units); ``noise``: MediaPipe's own jitter of each
  feature (standard deviation of its change when the driver's frame is moved
  by (2, 1) px); ``driver_moves``: the features whose range is at least
  :data:`MOVES` times that jitter, where issue 13's goal (``corr`` ≥ 0.8)
  applies (``goal_corr`` says which of them meet it);
- ``identity``: dlib face-descriptor distance (``face-recognition-models``)
  of output frames to the actor's neutral frame and to the driver's first
  frame (same person below 0.6; the goal is at most 0.4 to the actor);
  ``identity_actor_own_frames``: the same distance for the actor's own filmed
  frames (an even sample of the clip ``--clips/MODEL-NAME.mp4``, when it
  exists) to the same neutral: how far the real person's expressions move the
  descriptor, the yardstick for the outputs' maximum;
- ``blinks``: frames where a driver's eye opening is below :data:`BLINK` of
  its median (a full blink), the output's opening of that eye there as a
  fraction of the actor's neutral opening, and how many of them are below
  :data:`BLINK` too (closed); ``deepest``: the same at the driver's most
  closed frame;
- ``driver_trackers_corr``: MediaPipe's features of the driver's frames
  against dlib's (the track the drive is made from).  A drive carries what
  dlib saw, so where the two trackers disagree on the driver, ``corr`` cannot
  be expected much above this, whatever the transfer and the warp do;
- ``corr_open_eyes``: ``corr`` over the measured frames away from the
  driver's blinks (:func:`open_eyes`; ``open_eye_frames`` of them).

And, to tell a wrong target from a warp that misses it, the same features in
facedetail's own point scheme (dlib's 68 points), ``dlib``:

- ``driver``: the driver's dlib track (what the drive was made from);
- ``target``: the actor's target points (``Drive.points``, retargeted);
- ``output``: the output frames tracked again with dlib;

each with its median and range, its values at the driver's blink frames as
fractions of the driver's or the actor's neutral (``blinks``; gaps are signed,
so crossed lids read below zero), and the correlations ``target_vs_driver``
(the transfer) and ``output_vs_target`` (the synthesis and warp; also with
MediaPipe's output, ``output_mediapipe_vs_target``).  Per-frame features go to
``--cache``/features.

Tracks (dlib and MediaPipe, of every driving clip) are cached under
``--cache`` (default ``/tmp/retarget-cache``); ``--save`` writes PNGs
(driver | output) at the widest mouth, the deepest blink of each eye and the
closed mouth, and the output video.

Measured on the shared clips (every frame, models of 22 prototypes), before
(``--transfer similarity``) and after (``features``) the feature transfer:
correlation of mouth / right eye / left eye / right brow / left brow, and the
driver's full-blink frames where the output's eye is closed too.

=========================  ==============================  ==============================
actor by driver            similarity                      features
=========================  ==============================  ==============================
man-mouth by woman-eyes    .43 .92 .88 .95 .95, 55+37/118  .42 .90 .90 .96 .96, 45+46/118
man-mouth by woman-frown   .94 .79 .63 .90 .85, 32/179     .95 .78 .66 .80 .85, 20/179
man-pucker by woman-eyes   .45 .95 .90 .89 .93, 109/118    .48 .96 .92 .94 .95, 112/118
man-pucker by woman-frown  .96 .88 .83 .92 .93, 40/179     .96 .86 .86 .90 .91, 43/179
woman-eyes by man-mouth    .99 .72 .62 .55 .43, 0/12       .99 .77 .65 .51 .37, 1/12
woman-eyes by man-pucker   .95 .77 .74 .83 .82, 0/11       .95 .81 .74 .86 .83, 0/11
woman-frown by man-mouth   .98 .90 .52 .47 .16, 0/12       .98 .87 .69 .31 .29, 0/12
woman-frown by man-pucker  .97 .89 .69 .80 .86, 0/11       .98 .88 .78 .80 .82, 0/11
=========================  ==============================  ==============================

(woman-eyes hardly moves her mouth: range 0.002, below MediaPipe's jitter; man-mouth's
brows move 0.02-0.03.)  With the similarity transfer the women's blinks crossed the
men's target lids (dlib gap -0.2 to -0.6 of the actor's neutral) and woman-eyes' parted
neutral lips crossed man-mouth's all clip long; the feature transfer closes them to
the driver's own fraction instead.  What is left is upstream of the transfer: dlib
reads a closed eye as half open (the men's full blinks, MediaPipe 0.26 of the median,
are 0.55 of the neutral in dlib's points, smoothed or not), so targets never close a
woman's eye, and it tracks the men's small eye and brow motions loosely (driver dlib
against driver MediaPipe: eyes 0.65-0.87, brows 0.45-0.85) while the outputs follow
their targets (0.84-0.98).  Where an output misses its target (man-mouth by
woman-frown's eyes, 0.66-0.85), the weights give the eye regions man-mouth's blink
prototypes, whose closed eyes dlib's points call half open.

Issue 13's brows (every frame, today's default models; ``*``: a feature the driver moves):
the three misses are bounded by what MediaPipe and dlib agree the driver's brows did.

=========================  ============================  =========  ===========
actor by driver            corr: mouth, eyes, brows      trackers,  away from
                                                         brows      blinks
=========================  ============================  =========  ===========
man-mouth by woman-eyes    .67 .98* .94* .97* .95*       .89 .93    .98 .99
man-mouth by woman-frown   .96* .93* .88* .87* .87*      .88 .89    .85 .83
man-pucker by woman-eyes   .37 .98* .96* .96* .97*       .89 .93    .99 .99
man-pucker by woman-frown  .98* .91* .92* .91* .91*      .88 .89    .90 .92
woman-eyes by man-mouth    .99* .90* .84* .33 .44*       .54 .45    .10 .35
woman-eyes by man-pucker   .94* .87* .84* .90* .86*      .82 .85    .95 .87
woman-frown by man-mouth   .98* .90* .83* .23 .29*       .54 .45    .08 .21
woman-frown by man-pucker  .97* .93* .85* .79* .83*      .82 .85    .91 .85
=========================  ============================  =========  ===========

The transfer is not where they are lost: the target's brows follow the driver's dlib
brows exactly (``target_vs_driver`` 0.999-1.0, the same ranges, each on its own side),
and the outputs put them where the targets say (dlib again, ``output_vs_target``
0.93-0.99; Lucas–Kanade flow of the output frames, ``brow_flow.py``, 0.85-0.99 away from
blinks, but 0.52 for woman-frown's left brow by man-mouth, where it moves 3 px).  It is
dlib's reading of the men's brows.  man-mouth's move 2-3 px (0.02-0.03 interocular, 4.6
and 5.8 times MediaPipe's jitter, so only the left one counts as moved): by the image's
own flow they rise about 3 px above the eye corners while the mouth opens wide (frames
110-155), and MediaPipe sees that (flow against MediaPipe 0.54 / 0.81 away from blinks)
where dlib reads them going down (0.29 / 0.44); and on every blink dlib slides the outer
eye corners 6-10 px inwards along the closing lid (MediaPipe's stay), which lifts its
brow height 0.06-0.09, three times MediaPipe's.  man-pucker's right brow dlib reads
rising twice as far as the flow does (0.063 against 0.029), with the same blink lift;
woman-frown by man-pucker's right brow reaches 0.91 away from those blinks.  A fix
belongs to the tracking (the brows and the eye corners of a closing eye taken from the
image, as the lids are), not to the transfer; with the brows alone moved by the flow
(the corners still dlib's), man-mouth's target brows would correlate with MediaPipe's
0.65 instead of 0.54 / 0.44.

Prints one JSON object; ``{"skipped": reason}`` when the MediaPipe venv is missing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import warnings
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import independent
from warp_accuracy import WARPS

BLINK = 0.35
"""An eye counts as closed below this fraction of its clip's median opening."""
OPEN = 0.6
"""For ``corr_open_eyes``: an eye counts as closing below this fraction of its median opening."""
OPEN_MARGIN = 3
"""For ``corr_open_eyes``: measured frames on each side of a closing eye left out too."""
MOVES = 5.0
"""A driver moves a feature when its 5-95 % spread is at least this many times the jitter."""
GOAL_CORR = 0.8
ROWS = ("animate", *WARPS)
"""``animate``: the library's default settings; the others: :data:`warp_accuracy.WARPS`."""

FEATURES = ("mouth", "eye_right", "eye_left", "brow_right", "brow_left")

# dlib's 68 points (subject's right = image left), as independent.py measures MediaPipe's.
_D_EYES = {"eye_right": ((37, 41), (38, 40)), "eye_left": ((43, 47), (44, 46))}
_D_CORNERS = {"eye_right": (36, 39), "eye_left": (42, 45)}
_D_BROWS = {"brow_right": tuple(range(17, 22)), "brow_left": tuple(range(22, 27))}
_D_LIPS = ((61, 67), (62, 66), (63, 65))


def dlib_features(p: np.ndarray) -> dict[str, float]:
    """:func:`independent.features` measured on dlib's 68 points (interocular units).

    Gaps are signed (upper minus lower point along the face's up direction), so
    that target points whose lips or lids cross read below zero, not as an opening.
    """
    r = p[list(_D_CORNERS["eye_right"])].mean(0)
    left = p[list(_D_CORNERS["eye_left"])].mean(0)
    io = float(np.linalg.norm(left - r))
    across = (left - r) / io
    up = np.array([across[1], -across[0]])
    if np.dot(up, p[27] - p[33]) < 0:  # 27: nose bridge, above 33: nose tip
        up = -up

    def gap(pairs) -> float:  # signed: negative where the upper point went below the lower
        return float(np.mean([np.dot(p[a] - p[b], up) for a, b in pairs]))

    out = {"mouth": gap(_D_LIPS) / io}
    for eye, pairs in _D_EYES.items():
        out[eye] = gap(pairs) / io
    for (brow, idx), centre in zip(_D_BROWS.items(), (r, left), strict=True):
        out[brow] = float(np.dot(p[list(idx)].mean(0) - centre, up)) / io
    return out


def _corr(a: np.ndarray, b: np.ndarray) -> float | None:
    ok = ~(np.isnan(a) | np.isnan(b))
    if ok.sum() < 3 or a[ok].std() == 0 or b[ok].std() == 0:
        return None
    return round(float(np.corrcoef(a[ok], b[ok])[0, 1]), 3)


def _features(marks: np.ndarray, measure=independent.features) -> dict[str, np.ndarray]:
    out = {f: np.full(len(marks), np.nan) for f in FEATURES}
    for i, lm in enumerate(marks):
        if not np.isnan(lm).any():
            for f, v in measure(lm).items():
                out[f][i] = v
    return out


def open_eyes(drv: dict[str, np.ndarray], margin: int = OPEN_MARGIN) -> np.ndarray:
    """Measured frames away from the driver's blinks (MediaPipe's eye openings).

    Frames where either eye is below :data:`OPEN` of its median opening, and
    ``margin`` frames on each side, are left out: there dlib slides the eye
    corners along the closing lid (6-10 px on the men's blinks, where
    MediaPipe's stay), which moves every brow height measured from them.
    """
    closing = np.zeros(len(drv["eye_right"]), bool)
    for eye in ("eye_right", "eye_left"):
        closing |= drv[eye] < OPEN * np.nanmedian(drv[eye])
    near = closing.copy()
    for s in range(1, margin + 1):
        near[s:] |= closing[:-s]
        near[:-s] |= closing[s:]
    return ~near


def _spread(v: np.ndarray) -> float:
    return round(float(np.nanpercentile(v, 95) - np.nanpercentile(v, 5)), 4)


def _lid_gaps(marks: np.ndarray) -> dict[str, np.ndarray]:
    """Each eye's signed lid gap (:func:`independent.lid_gaps`, interocular units) per frame."""
    out = {eye: np.full(len(marks), np.nan) for eye in ("eye_right", "eye_left")}
    for i, lm in enumerate(marks):
        if not np.isnan(lm).any():
            io = independent.interocular(lm)
            for eye, v in zip(out, independent.lid_gaps(lm), strict=True):
                out[eye][i] = v / io
    return out


def _blinks(
    drv: dict,
    out: dict,
    actor: dict | None,
    out_signed: dict | None = None,
    actor_signed: dict | None = None,
) -> dict:
    """At the driver's closed-eye frames: the driver's and the output's eye openings.

    The driver's as a fraction of its median opening, the output's as a
    fraction of the actor's neutral opening (its median would say nothing
    where a drive keeps the eyes narrowed most of the time).  With
    ``out_signed`` and ``actor_signed`` (:func:`_lid_gaps`) the same for the
    signed lid gap (``output_closed_signed``): the distances of ``out`` read a
    shut eye as open by what the mesh leaves between its points on the lid
    line, a third of a man's small eye.
    """
    res = {}
    for eye in ("eye_right", "eye_left"):
        closed = drv[eye] < BLINK * np.nanmedian(drv[eye])
        ratio = out[eye][closed] / (actor[eye] if actor else np.nanmedian(out[eye]))
        deepest = int(np.nanargmin(drv[eye]))
        res[eye] = {
            "driver_closed_frames": int(closed.sum()),
            "driver_ratio_there": [
                round(float(r), 2) for r in drv[eye][closed] / np.nanmedian(drv[eye])
            ],
            "output_ratio_there": [round(float(r), 2) for r in ratio],
            "output_closed": int((ratio < BLINK).sum()),
            "deepest": {
                "frame": deepest,
                "driver_ratio": round(float(drv[eye][deepest] / np.nanmedian(drv[eye])), 3),
                "output_ratio": round(
                    float(out[eye][deepest] / (actor[eye] if actor else np.nanmedian(out[eye]))),
                    3,
                ),
            },
        }
        if out_signed is not None and actor_signed is not None:
            signed = out_signed[eye][closed] / actor_signed[eye]
            res[eye]["output_ratio_signed_there"] = [round(float(r), 2) for r in signed]
            res[eye]["output_closed_signed"] = int((signed < BLINK).sum())
            res[eye]["deepest"]["output_ratio_signed"] = round(
                float(out_signed[eye][deepest] / actor_signed[eye]), 3
            )
    return res


# ------------------------------------------------------------------- cache
def driver_track(clip: Path, cache: Path) -> Path:
    """The clip's dlib track as ``load_drive`` makes it (default smoothing), cached as .npz."""
    from facedetail.io import open_source, write_track
    from facedetail.tracking import track_source

    out = cache / "tracks" / f"{clip.stem}.npz"
    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        write_track(out, track_source(open_source(clip)))
    return out


def driver_marks(clip: Path, idx: np.ndarray, cache: Path) -> tuple[np.ndarray, np.ndarray]:
    """MediaPipe landmarks of the clip's frames ``idx``, and of them moved by (2, 1) px."""
    from facedetail.io import open_source

    out = cache / "mediapipe" / f"{clip.stem}-{len(idx)}.npz"
    if out.exists():
        z = np.load(out)
        if np.array_equal(z["idx"], idx):
            return z["marks"], z["shifted"]
    frames = open_source(clip).read(idx.tolist())
    shift = np.float32([[1, 0, 2], [0, 1, 1]])
    moved = [
        cv2.warpAffine(f, shift, f.shape[1::-1], borderMode=cv2.BORDER_REPLICATE) for f in frames
    ]
    marks = independent.track([*frames, *moved])
    n = len(idx)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, idx=idx, marks=marks[:n], shifted=marks[n:] - np.array([2.0, 1.0]))
    return marks[:n], marks[n:] - np.array([2.0, 1.0])


# ----------------------------------------------------------------- measure
def render_rows(model, drive, idx: np.ndarray, rows: list[str]) -> tuple[dict, list[str], dict]:
    """Each row's output frames ``idx`` of the drive, the clamp warnings, seconds per row."""
    from facedetail.animation import plan
    from facedetail.driving import render_drive
    from facedetail.errors import ClampWarning
    from facedetail.synthesis import Synthesizer

    base = Synthesizer(model)
    outputs, seconds, clamp = {}, {}, []
    for row in rows:
        t0 = time.perf_counter()
        if row == "animate":
            synth = base
        else:
            warp, step = WARPS[row]
            synth = base.replace(warp=warp, warp_step=step)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ClampWarning)
            made = plan(synth, drive.points)
        if row == rows[0]:
            clamp = [str(w.message) for w in caught if issubclass(w.category, ClampWarning)]
        # render_drive over one-frame spans: animate's frames, only those measured.
        outputs[row] = [
            next(render_drive(synth, made, dataclasses.replace(drive, span=range(t, t + 1))))
            for t in idx.tolist()
        ]
        seconds[row] = round(time.perf_counter() - t0, 1)
    return outputs, clamp, seconds


def _own_identity(ident, clip: Path, d_actor, n: int = 36) -> dict | None:
    """Descriptor distance of ``n`` evenly spread real frames of the actor to its neutral."""
    from facedetail.io import open_source

    if d_actor is None:
        return None
    source = open_source(clip)
    idx = list(range(0, len(source), max(1, len(source) // n)))
    found = [ident.descriptor(f) for f in source.read(idx)]
    d = np.array([ident.distance(x, d_actor) for x in found if x is not None])
    if not len(d):
        return None
    return {
        "frames": len(d),
        "mean": round(float(d.mean()), 3),
        "p90": round(float(np.percentile(d, 90)), 3),
        "max": round(float(d.max()), 3),
    }


def measure_pair(
    model_path: str,
    drive_path: str,
    max_frames: int | None,
    rows: list[str],
    cache: Path,
    save: Path | None,
    transfer: str = "features",
    clips: Path = Path("/nonexistent"),
) -> dict:
    from facedetail.driving import load_drive
    from facedetail.io import open_source, read_track
    from facedetail.model_file import load_model
    from facedetail.tracking import track_frames

    clip = Path(drive_path)
    model = load_model(model_path)
    track_path = driver_track(clip, cache)
    drive = load_drive(track_path, model, "auto", transfer=transfer)
    track = read_track(track_path)
    n = drive.n_frames
    m = n if max_frames is None else min(n, max_frames)
    idx = np.unique(np.linspace(0, n - 1, m).round().astype(int))
    m = len(idx)
    outputs, clamp, seconds = render_rows(model, drive, idx, rows)
    driver = open_source(clip).read(idx.tolist())

    mp_drv, mp_shift = driver_marks(clip, idx, cache)
    drv = _features(mp_drv)
    shifted = _features(mp_shift)
    noise = {f: round(float(np.nanstd(shifted[f] - drv[f])), 4) for f in FEATURES}
    rng = {f: _spread(drv[f]) for f in FEATURES}
    moves = [f for f in FEATURES if rng[f] >= MOVES * noise[f]]

    images = [model.neutral_frame]
    for row in rows:
        images += outputs[row]
    marks = independent.track(images)
    neutral = independent.features(marks[0]) if not np.isnan(marks[0]).any() else None
    neutral_signed = (
        {eye: v[0] for eye, v in _lid_gaps(marks[:1]).items()} if neutral is not None else None
    )

    ident = independent.Identity()
    d_actor = ident.descriptor(model.neutral_frame)
    d_driver = ident.descriptor(driver[0])
    sample = list(range(0, m, max(1, m // 30)))
    own_clip = clips / f"{Path(model_path).stem}.mp4"
    own = _own_identity(ident, own_clip, d_actor) if own_clip.is_file() else None

    d_drv = _features(track.points[idx], dlib_features)
    d_tgt = _features(drive.points[idx], dlib_features)
    d_drv_neutral = dlib_features(track.points[0])  # load_drive's driver neutral
    d_actor_neutral = dlib_features(model.points[0])

    result = {
        "model": Path(model_path).stem,
        "drive": clip.stem,
        "frames": int(m),
        "drive_frames": int(n),
        "transfer": transfer,
        "clamp_warnings": clamp,
        "driver_range": rng,
        "noise": noise,
        "driver_moves": moves,
        "actor_neutral": {f: round(v, 4) for f, v in (neutral or {}).items()},
        "dlib_neutrals": {
            "driver": {f: round(v, 4) for f, v in d_drv_neutral.items()},
            "actor": {f: round(v, 4) for f, v in d_actor_neutral.items()},
        },
        "driver_trackers_corr": {f: _corr(drv[f], d_drv[f]) for f in FEATURES},
        "identity_actor_own_frames": own,
        "identity_actor_vs_driver": (
            round(ident.distance(d_actor, d_driver), 3)
            if d_actor is not None and d_driver is not None
            else None
        ),
        "rows": {},
    }
    for j, row in enumerate(rows):
        out_marks = marks[1 + j * m : 1 + (j + 1) * m]
        out = _features(out_marks)
        corr = {f: _corr(drv[f], out[f]) for f in FEATURES}
        keep = open_eyes(drv)
        corr_open = {f: _corr(drv[f][keep], out[f][keep]) for f in FEATURES}
        to_actor, to_driver, missing = [], [], 0
        for t in sample:
            d = ident.descriptor(outputs[row][t])
            if d is None or d_actor is None or d_driver is None:
                missing += 1
                continue
            to_actor.append(ident.distance(d, d_actor))
            to_driver.append(ident.distance(d, d_driver))
        d_out_pts, _ = track_frames(outputs[row])
        d_out = _features(d_out_pts, dlib_features)
        dlib_part = {}
        for name, feats in (("driver", d_drv), ("target", d_tgt), ("output", d_out)):
            dlib_part[name] = {
                "median": {f: round(float(np.nanmedian(feats[f])), 4) for f in FEATURES},
                "range": {f: _spread(feats[f]) for f in FEATURES},
            }
        # At the driver's closed-eye frames (MediaPipe's): the driver's dlib opening as a
        # fraction of its neutral's, the target's and the output's of the actor's neutral.
        dlib_part["blinks"] = {
            eye: {
                name: [
                    round(float(r), 2)
                    for r in (feats[eye] / ref[eye])[drv[eye] < BLINK * np.nanmedian(drv[eye])]
                ]
                for name, feats, ref in (
                    ("driver", d_drv, d_drv_neutral),
                    ("target", d_tgt, d_actor_neutral),
                    ("output", d_out, d_actor_neutral),
                )
            }
            for eye in ("eye_right", "eye_left")
        }
        dlib_part["target_vs_driver"] = {f: _corr(d_drv[f], d_tgt[f]) for f in FEATURES}
        dlib_part["output_vs_target"] = {f: _corr(d_tgt[f], d_out[f]) for f in FEATURES}
        # dlib sees closed eyes poorly (it keeps them half open); MediaPipe's output
        # against the target says more there.
        dlib_part["output_mediapipe_vs_target"] = {f: _corr(d_tgt[f], out[f]) for f in FEATURES}
        per_frame = cache / "features" / f"{result['model']}-by-{clip.stem}-{row}-{transfer}.npz"
        per_frame.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            per_frame,
            idx=idx,
            **{f"mp_driver_{f}": drv[f] for f in FEATURES},
            **{f"mp_output_{f}": out[f] for f in FEATURES},
            **{f"dlib_driver_{f}": d_drv[f] for f in FEATURES},
            **{f"dlib_target_{f}": d_tgt[f] for f in FEATURES},
            **{f"dlib_output_{f}": d_out[f] for f in FEATURES},
        )
        dlib_part["target_min"] = {
            f: round(float(np.nanmin(d_tgt[f])), 4) for f in ("mouth", "eye_right", "eye_left")
        }
        dlib_part["output_min"] = {
            f: round(float(np.nanmin(d_out[f])), 4) for f in ("mouth", "eye_right", "eye_left")
        }
        blinks = _blinks(drv, out, neutral, _lid_gaps(out_marks), neutral_signed)
        result["rows"][row] = {
            "corr": corr,
            "goal_corr": {f: corr[f] is not None and corr[f] >= GOAL_CORR for f in moves},
            "corr_open_eyes": corr_open,
            "open_eye_frames": int(keep.sum()),
            "output_range": {f: _spread(v) for f, v in out.items()},
            "identity_to_actor_mean": round(float(np.mean(to_actor)), 3) if to_actor else None,
            "identity_to_actor_max": round(float(np.max(to_actor)), 3) if to_actor else None,
            "identity_to_driver_mean": round(float(np.mean(to_driver)), 3) if to_driver else None,
            "identity_frames": len(to_actor),
            "identity_no_face": missing,
            "blinks": blinks,
            "lost_faces": int(np.isnan(out_marks).any(axis=(1, 2)).sum()),
            "dlib": dlib_part,
            "seconds": seconds[row],
        }
        if save is not None:
            _save(save, model_path, clip, row, driver, outputs[row], drv, idx, drive.fps)
    return result


def _save(folder: Path, model_path, clip: Path, row, driver, output, drv, idx, fps) -> None:
    """Driver | output at the deepest blink of each eye and the widest mouth, and the video."""
    from facedetail.composite import side_by_side
    from facedetail.io import write_video

    folder.mkdir(parents=True, exist_ok=True)
    name = f"{Path(model_path).stem}-by-{clip.stem}-{row}"
    picks = {
        "mouth": int(np.nanargmax(drv["mouth"])),
        "eye_right": int(np.nanargmin(drv["eye_right"])),
        "eye_left": int(np.nanargmin(drv["eye_left"])),
        "mouth_closed": int(np.nanargmin(drv["mouth"])),
    }
    for what, t in picks.items():
        img = side_by_side(driver[t], output[t])
        cv2.imwrite(str(folder / f"{name}-{what}-{int(idx[t])}.png"), img[..., ::-1])
    write_video(
        folder / f"{name}.mp4",
        (side_by_side(a, b) for a, b in zip(driver, output, strict=True)),
        fps,
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pairs", nargs="+", help="MODEL.fdm:DRIVE.mp4")
    ap.add_argument("--max-frames", type=int, default=None)
    ap.add_argument("--warps", nargs="+", default=["animate"], choices=ROWS)
    ap.add_argument("--cache", type=Path, default=Path("/tmp/retarget-cache"))
    ap.add_argument("--save", type=Path, default=None)
    ap.add_argument("--transfer", default="features", choices=("features", "similarity"))
    ap.add_argument(
        "--clips",
        type=Path,
        default=Path(__file__).resolve().parents[2] / "shared" / "data" / "clips",
        help="where the actors' own clips are (MODEL-NAME.mp4), for identity_actor_own_frames",
    )
    args = ap.parse_args(argv)
    reason = independent.skip_reason()
    if reason:
        print(json.dumps({"skipped": reason}))
        return 0
    out = {"blink_fraction": BLINK, "moves_factor": MOVES, "pairs": []}
    for pair in args.pairs:
        model_path, drive_path = pair.rsplit(":", 1)
        out["pairs"].append(
            measure_pair(
                model_path,
                drive_path,
                args.max_frames,
                args.warps,
                args.cache,
                args.save,
                args.transfer,
                args.clips,
            )
        )
        print(json.dumps(out["pairs"][-1]), file=sys.stderr, flush=True)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
