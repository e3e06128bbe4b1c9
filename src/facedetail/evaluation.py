"""Evaluation stage: synthesized faces against real held-out frames.

Every held-out frame is synthesized from its own control points and compared
with the real frame.  Both are in the neutral's head position (the real frame
is moved there by the similarity fitted on its stable points) and compared on
the luminance inside the face mask of the frame's own geometry.

Metrics per frame:

``ssim``, ``psnr``
    fidelity (SSIM averaged over the mask; PSNR of the masked pixels, peak 1).
``detail``
    energy of the synthesized high pyramid bands over the real frame's
    (1.0 = as much fine detail as reality).
``detail_corr``
    correlation of the synthesized and real high bands: energy alone
    rewards any texture, even the wrong one.
``sharpness``
    mean gradient magnitude, synthesized over real.
``sigma_error``
    Σ_k,f |σ_syn - σ_real| / Σ_k,f σ_real over the face tiles and high bands.
``delta_e``
    mean CIEDE2000 colour difference to the real frame inside the face mask
    (CIELAB, D65): the luminance metrics above do not see colour.
``lip_chroma``
    CIELAB chroma (√(a*² + b*²)) inside the lips' outline, synthesized over
    real (1.0 = as saturated as reality; blended colour pales red lips).
``flicker``
    (whole clip animated by its own track) mean absolute frame-to-frame
    change of the high bands, synthesized over real (1.0 = as steady as reality).

Modes: ``enhance``, ``stats``, ``auto`` and the baselines ``blend`` (one
weight vector for the whole face), ``regional_blend`` (per-region weights,
every band blended), ``nearest`` (the largest-weight prototype, warped) and
``warp_only`` (the real frame itself sent through the same two warps: the
ceiling that resampling allows).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ._types import Progress
from .actor import ActorModel
from .alignment import face_mask, rgb_to_ycc, warp_to_reference
from .animation import animate
from .pyramid import SteerablePyramid
from .regions import face_tiles
from .statistics import tile_sigma
from .synthesis import Synthesizer

__all__ = [
    "ERROR_METRICS",
    "EVAL_MODES",
    "METRICS",
    "RATIO_METRICS",
    "EvaluationConfig",
    "EvaluationResult",
    "Evaluator",
    "Truth",
    "auto_sweep",
    "held_out_frames",
    "pose_normalized",
    "run_evaluation",
    "summarize",
    "worst_index",
    "zooms",
]

EVAL_MODES = (
    "enhance",
    "stats",
    "auto",
    "matched",
    "blend",
    "regional_blend",
    "nearest",
    "warp_only",
)
METRICS = (
    "ssim",
    "psnr",
    "detail",
    "detail_corr",
    "sharpness",
    "sigma_error",
    "delta_e",
    "lip_chroma",
    "flicker",
)
#: Ratios to reality (best at 1.0) and errors (best at 0); the other metrics are best highest.
RATIO_METRICS = ("detail", "sharpness", "lip_chroma", "flicker")
ERROR_METRICS = ("sigma_error", "delta_e")


def held_out_frames(
    n_frames: int,
    prototypes: Sequence[int],
    valid: np.ndarray,
    min_gap: int = 5,
    max_frames: int | None = None,
) -> list[int]:
    """Frames at least ``min_gap`` frames from every prototype (an even sample if capped)."""
    protos = np.asarray(prototypes)
    frames = [t for t in range(n_frames) if valid[t] and np.abs(protos - t).min() >= min_gap]
    if max_frames is not None and len(frames) > max_frames:
        pick = np.linspace(0, len(frames) - 1, max_frames).round().astype(int)
        frames = [frames[i] for i in pick]
    return frames


def pose_normalized(model: ActorModel, frame: np.ndarray, points: np.ndarray) -> np.ndarray:
    """A frame moved into the neutral's head position (one bicubic resampling).

    Parameters
    ----------
    model : ActorModel
    frame : ndarray, shape (H, W, 3)
    points : ndarray, shape (n_points, 2)
        The frame's control points.
    """
    h, w = model.frame_size  # the actor's frame: a driving video may be another size
    return cv2.warpAffine(
        frame,
        model.pose_similarity(points),
        (w, h),
        flags=cv2.INTER_CUBIC,
        borderMode=cv2.BORDER_REPLICATE,
    )


def _band_masks(mask: np.ndarray, shapes: Sequence[tuple[int, int]]) -> list[np.ndarray]:
    out = []
    for shape in shapes:
        small = cv2.resize(
            mask.astype(np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_AREA
        )
        out.append(small > 0.999)
    return out


def _gradient(y: np.ndarray) -> np.ndarray:
    return np.hypot(cv2.Sobel(y, cv2.CV_64F, 1, 0), cv2.Sobel(y, cv2.CV_64F, 0, 1))


def _chroma(lab: np.ndarray, mask: np.ndarray) -> float:
    """Mean CIELAB chroma inside ``mask`` (NaN for an empty mask)."""
    if not mask.any():
        return float("nan")
    return float(np.hypot(lab[..., 1], lab[..., 2])[mask].mean())


def _colour(lab: np.ndarray, truth: Truth) -> dict[str, float]:
    """``delta_e`` and (where the scheme has lips) ``lip_chroma`` of a synthesized frame."""
    from skimage.color import deltaE_ciede2000

    out = {"delta_e": float(deltaE_ciede2000(truth.lab, lab)[truth.mask].mean())}
    if truth.lips.any():
        out["lip_chroma"] = _chroma(lab, truth.lips) / max(truth.lip_chroma, 1e-12)
    return out


@dataclass
class Truth:
    """A real frame's side of the metrics (:meth:`Evaluator.truth`).

    Attributes
    ----------
    luma : ndarray, shape (H, W)
        Luminance of the canvas crop.
    mask : ndarray of bool, shape (H, W)
        The face mask of the frame's own geometry.
    bands, band_masks : list of ndarray
        High pyramid bands and the mask at each band's resolution.
    energy : float
        Energy of the high bands inside the masks.
    gradient : float
        Mean gradient magnitude inside the mask.
    tiles : ndarray of int
        Face tiles of the mask.
    sigma : ndarray, shape (F, n_tiles)
        Per-tile σ of every high band on those tiles.
    lab : ndarray, shape (H, W, 3)
        CIELAB of the canvas crop.
    lips : ndarray of bool, shape (H, W)
        Inside the outer lips' outline (empty for a scheme without lips).
    lip_chroma : float
        Mean CIELAB chroma inside ``lips``.
    """

    luma: np.ndarray
    mask: np.ndarray
    bands: list[np.ndarray]
    band_masks: list[np.ndarray]
    energy: float
    gradient: float
    tiles: np.ndarray
    sigma: np.ndarray
    lab: np.ndarray
    lips: np.ndarray
    lip_chroma: float


@dataclass
class Evaluator:
    """Compares synthesized frames with real ones for one actor model."""

    model: ActorModel
    synth: Synthesizer

    def __post_init__(self) -> None:
        self.pyramid: SteerablePyramid = self.synth.pyramid
        x0, y0, w, h = self.model.box
        self.crop = (slice(y0, y0 + h), slice(x0, x0 + w))
        # The real frame's own interior goes back as it is: no cavity painted over a mouth
        # opened wider than the prototypes' (synthesis._mouth).
        self._as_filmed = self.synth.replace(mouth_interior="stretch")

    # ---------------------------------------------------------------- geometry
    def pose_normalized(self, frame: np.ndarray, points: np.ndarray) -> np.ndarray:
        """The real frame in the neutral's head position (one bicubic resampling)."""
        return pose_normalized(self.model, frame, points)

    def warp_only(self, frame: np.ndarray, points: np.ndarray) -> np.ndarray:
        """The real frame sent to the reference geometry and back, like a synthesis."""
        m = self.model
        target = self.synth.canvas_points(points)
        aligned, _ = warp_to_reference(
            frame,
            target,
            m.reference,
            m.segments,
            m.pose_similarity(points),
            m.box,
            m.config.warp,
            m.config.interpolation,
            align=m.config.align,
        )
        return self._as_filmed.render(rgb_to_ycc(aligned), target)

    def synthesize(self, mode: str, frame: np.ndarray, points: np.ndarray) -> np.ndarray:
        if mode == "warp_only":
            return self.warp_only(frame, points)
        return self.synth.synthesize(points, mode)[0]

    # ----------------------------------------------------------------- metrics
    def _lab(self, frame: np.ndarray) -> np.ndarray:
        from skimage.color import rgb2lab

        return rgb2lab(frame[self.crop])

    def _lips(self, target: np.ndarray) -> np.ndarray:
        """Inside the outer lips' polygon of a target (canvas points); empty without lips."""
        groups = self.model.scheme.groups
        mask = np.zeros(self.model.canvas_shape, np.uint8)
        if "outer_lips" in groups:
            poly = np.round(target[list(groups["outer_lips"])] * 16).astype(np.int32)
            cv2.fillPoly(mask, [poly], 1, lineType=cv2.LINE_8, shift=4)
        return mask.astype(bool)

    def _luma(self, frame: np.ndarray) -> np.ndarray:
        return rgb_to_ycc(frame[self.crop].astype(np.float32) / 255.0)[..., 0].astype(np.float64)

    def truth(self, real_posed: np.ndarray, points: np.ndarray) -> Truth:
        """The real frame's side of every metric, computed once for all modes.

        Parameters
        ----------
        real_posed : ndarray, shape (H, W, 3), uint8
            The real frame in the neutral's head position (:meth:`pose_normalized`).
        points : ndarray, shape (n_points, 2)
            Its control points (frame coordinates).
        """
        target = self.synth.canvas_points(points)
        mask = face_mask(self.model.canvas_shape, self.model.scheme, target)
        luma = self._luma(real_posed)
        bands = self.pyramid.decompose(luma)[:-1]
        masks = _band_masks(mask, self.pyramid.band_shapes[:-1])
        grid = self.model.config.grid
        tiles = face_tiles(mask, grid, 1.0)
        lab = self._lab(real_posed)
        lips = self._lips(target)
        return Truth(
            luma=luma,
            mask=mask,
            bands=bands,
            band_masks=masks,
            energy=sum(float((b[m] ** 2).sum()) for b, m in zip(bands, masks, strict=True)),
            gradient=float(_gradient(luma)[mask].mean()),
            tiles=tiles,
            sigma=tile_sigma(bands, luma.shape, grid)[:, tiles],
            lab=lab,
            lips=lips,
            lip_chroma=_chroma(lab, lips),
        )

    def compare(self, synthesized: np.ndarray, truth: Truth) -> dict[str, float]:
        """Metrics of one synthesized frame against the real frame (:meth:`truth`)."""
        from skimage.metrics import structural_similarity

        t = truth
        ys = self._luma(synthesized)
        _, ssim_map = structural_similarity(t.luma, ys, data_range=1.0, full=True)
        mse = float(((ys - t.luma)[t.mask] ** 2).mean())
        bs = self.pyramid.decompose(ys)[:-1]
        es = sum(float((b[m] ** 2).sum()) for b, m in zip(bs, t.band_masks, strict=True))
        cross = sum(
            float((s[m] * r[m]).sum()) for s, r, m in zip(bs, t.bands, t.band_masks, strict=True)
        )
        ss = tile_sigma(bs, ys.shape, self.model.config.grid)[:, t.tiles]
        lab = self._lab(synthesized)
        return {
            "ssim": float(ssim_map[t.mask].mean()),
            "psnr": float(10 * np.log10(1.0 / max(mse, 1e-12))),
            "detail": es / max(t.energy, 1e-12),
            "detail_corr": cross / max(np.sqrt(es * t.energy), 1e-12),
            "sharpness": float(_gradient(ys)[t.mask].mean() / max(t.gradient, 1e-12)),
            "sigma_error": float(np.abs(ss - t.sigma).sum() / max(t.sigma.sum(), 1e-12)),
            **_colour(lab, t),
        }

    def high_pass(self, frame: np.ndarray) -> np.ndarray:
        """The high bands of a frame's canvas, collapsed (the image less its L3 part)."""
        y = self._luma(frame).astype(np.float32)
        bands = self.pyramid.decompose(y)
        low = self.pyramid.collapse([None] * (self.pyramid.n_bands - 1) + [bands[-1]])
        return y - low

    def high_band_change(self, frames: Iterable[np.ndarray]) -> float:
        """Mean absolute frame-to-frame change of the high bands inside the face mask."""
        mask = self.model.face_mask
        previous, total, count = None, 0.0, 0
        for frame in frames:
            hp = self.high_pass(frame)
            if previous is not None:
                total += float(np.abs(hp - previous)[mask].mean())
                count += 1
            previous = hp
        return total / max(count, 1)

    def flicker(self, frames: Iterable[np.ndarray], real_change: float) -> float:
        """``frames``' high-band change over the real clip's (:meth:`high_band_change`)."""
        return self.high_band_change(frames) / max(real_change, 1e-12)

    def animation(
        self,
        mode: str,
        frames: Sequence[np.ndarray],
        points: np.ndarray,
        lam: float,
        hold: int,
        fade: int,
    ) -> Iterable[np.ndarray]:
        """The clip animated by its own track (or, for ``warp_only``, warped through)."""
        if mode == "warp_only":
            return (self.warp_only(f, p) for f, p in zip(frames, points, strict=True))
        return animate(self.synth, points, mode, lam=lam, hold=hold, fade=fade)


def worst_index(values: Sequence[float], metric: str) -> int:
    """Index of the worst value: lowest fidelity or correlation, the ratio farthest
    from 1 (detail, sharpness, flicker) or the largest error."""
    v = np.asarray(values, dtype=np.float64)
    if metric in RATIO_METRICS:
        return int(np.argmax(np.abs(np.log(np.maximum(v, 1e-12)))))
    if metric in ERROR_METRICS:
        return int(np.argmax(v))
    return int(np.argmin(v))


def summarize(values: Sequence[float], metric: str) -> dict[str, float]:
    """Mean, median and worst of a metric over frames."""
    v = np.asarray(values, dtype=np.float64)
    return {
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "worst": float(v[worst_index(v, metric)]),
    }


# ---------------------------------------------------------------------------- the protocol
#: Thresholds of the ``auto`` sweep in the report (the share of enhance regions at each).
SWEEP_THRESHOLDS = (0.4, 0.6, 0.8)
#: Metrics the sweep reports.
SWEEP_METRICS = ("ssim", "detail", "detail_corr")
#: Modes drawn in the side-by-side pictures, in this order, when evaluated.
SHOWN_MODES = ("blend", "regional_blend", "enhance", "stats")
#: Point groups of the close-ups under each side-by-side column (groups the scheme lacks
#: are left out; a scheme with none of them gets one close-up of all its points).
ZOOM_GROUPS = (("mouth",), ("brows", "nose", "eyes"))
#: Bounds of the options that scale an evaluation's work.
MAX_MIN_GAP = 1000
MAX_EVAL_FRAMES = 10_000


@dataclass(frozen=True)
class EvaluationConfig:
    """What ``facedetail evaluate`` measures.

    Attributes
    ----------
    modes : tuple of str
        Modes to evaluate, from :data:`EVAL_MODES`.
    min_gap : int
        Held-out frames are at least this many frames from every prototype.
    max_frames : int, optional
        An even sample of at most this many held-out frames (default: all).
    flicker : bool
        Animate the whole clip by its own track for the flicker metric.
    """

    modes: tuple[str, ...] = EVAL_MODES
    min_gap: int = 5
    max_frames: int | None = None
    flicker: bool = True

    def validate(self) -> None:
        """Refuse unknown or repeated modes and out-of-range counts (InputError)."""
        from .errors import InputError

        unknown = [m for m in self.modes if m not in EVAL_MODES]
        if unknown or not self.modes:
            raise InputError(
                f"unknown mode(s) {', '.join(unknown) or '(none)'}: "
                f"choose from {', '.join(EVAL_MODES)}"
            )
        repeated = sorted({m for m in self.modes if self.modes.count(m) > 1})
        if repeated:
            raise InputError(f"--modes lists {', '.join(repeated)} more than once")
        if not 0 <= self.min_gap <= MAX_MIN_GAP:
            raise InputError(f"--min-gap must be from 0 to {MAX_MIN_GAP}, got {self.min_gap}")
        if self.max_frames is not None and not 1 <= self.max_frames <= MAX_EVAL_FRAMES:
            raise InputError(
                f"--max-frames must be from 1 to {MAX_EVAL_FRAMES}, got {self.max_frames}"
            )


@dataclass
class EvaluationResult:
    """What :func:`run_evaluation` measured: what :func:`facedetail.report.write_report` writes.

    Attributes
    ----------
    report : dict
        The summary (``report.json`` without its per-frame part).
    per_frame : dict
        ``per_frame[mode][metric]``: the value of every held-out frame.
    pictures : dict of str to ndarray
        The side-by-side PNGs by file name.
    """

    report: dict
    per_frame: dict[str, dict[str, list[float]]]
    pictures: dict[str, np.ndarray]


def zooms(model: ActorModel, points: np.ndarray) -> list[tuple[slice, slice]]:
    """Crops (canvas coordinates) around :data:`ZOOM_GROUPS` of a frame's points, for close-ups."""
    from .alignment import apply_affine

    pts = apply_affine(model.pose_similarity(points), points) - np.array(model.box[:2])
    h, w = model.canvas_shape
    groups = model.scheme.groups
    sets = [[i for g in names if g in groups for i in groups[g]] for names in ZOOM_GROUPS]
    sets = [s for s in sets if s] or [list(range(len(pts)))]
    out = []
    for idx in sets:
        g = pts[idx]
        lo, hi = g.min(axis=0), g.max(axis=0)
        pad = (hi - lo) * 0.25 + 4
        x0, y0 = np.maximum(np.floor(lo - pad), 0).astype(int)
        x1, y1 = np.minimum(np.ceil(hi + pad), [w, h]).astype(int)
        out.append((slice(y0, y1), slice(x0, x1)))
    return out


def _frame_metrics(
    ev: Evaluator, modes: Sequence[str], real, points, truths, progress: Progress
) -> dict[str, dict[str, list[float]]]:
    per_frame: dict[str, dict[str, list[float]]] = {m: {} for m in modes}
    for k in progress(range(len(real)), "evaluate"):
        for mode in modes:
            values = ev.compare(ev.synthesize(mode, real[k], points[k]), truths[k])
            for metric, v in values.items():
                per_frame[mode].setdefault(metric, []).append(v)
    return per_frame


def auto_sweep(ev: Evaluator, points, truths, measured: dict[str, list[float]]) -> dict:
    """``auto`` at :data:`SWEEP_THRESHOLDS`: the share of enhance regions and the main metrics.

    The share follows from the weights alone; at the threshold the main pass
    used, its metrics (``measured``, per frame) are reused rather than redone.
    """
    synth = ev.synth
    largest = np.stack([synth.weights(synth.canvas_points(p))[0].max(axis=1) for p in points])
    sweep = {}
    for threshold in SWEEP_THRESHOLDS:
        if threshold == synth.settings.auto_threshold:
            means = {m: float(np.mean(measured[m])) for m in SWEEP_METRICS}
        else:
            other = synth.replace(auto_threshold=threshold)
            acc = [
                ev.compare(other.synthesize(p, "auto")[0], t)
                for p, t in zip(points, truths, strict=True)
            ]
            means = {m: float(np.mean([a[m] for a in acc])) for m in SWEEP_METRICS}
        sweep[f"{threshold:g}"] = {
            "enhance_fraction": float((largest >= threshold).mean()),
            **means,
        }
    return sweep


def _flicker(
    ev: Evaluator,
    source,
    track,
    modes,
    animation,
    progress: Progress,
    frames: Sequence[int] | None = None,
) -> dict:
    """Every mode's flicker: its animation by the clip's own track against the real clip's
    high-band change, over ``frames`` (default: every frame with a face)."""
    all_idx = [i for i in range(len(source)) if track.found[i]] if frames is None else frames
    clip = source.read(all_idx)
    clip_points = track.points[all_idx]
    real_change = ev.high_band_change(
        ev.pose_normalized(f, p) for f, p in zip(clip, clip_points, strict=True)
    )
    out = {}
    for mode in progress(modes, "flicker"):
        frames = ev.animation(
            mode, clip, clip_points, animation.lam, animation.hold, animation.fade
        )
        out[mode] = ev.flicker(frames, real_change)
    return out


def _pictures(ev: Evaluator, modes, frames_idx, real, posed, points, per_frame) -> dict:
    """Side-by-sides of the median and the worst frame by SSIM (of auto, or the first mode)."""
    from .report import side_by_side

    model = ev.model
    rank = np.array(per_frame["auto" if "auto" in modes else modes[0]]["ssim"])
    picks = {"median": int(np.argsort(rank)[len(rank) // 2]), "worst": worst_index(rank, "ssim")}
    shown = [m for m in SHOWN_MODES if m in modes]
    x0, y0, bw, bh = model.box
    pictures = {}
    for label, k in picks.items():
        imgs = {f"real, frame {frames_idx[k]}": posed[k][y0 : y0 + bh, x0 : x0 + bw]}
        for mode in shown:
            imgs[mode] = ev.synthesize(mode, real[k], points[k])[y0 : y0 + bh, x0 : x0 + bw]
        pictures[f"side_by_side_{label}.png"] = side_by_side(imgs, zooms(model, points[k]))
    return pictures


def run_evaluation(
    source,
    track,
    synth: Synthesizer,
    config: EvaluationConfig | None = None,
    animation=None,
    points_note: str = "",
    progress: Progress | None = None,
) -> EvaluationResult:
    """The whole evaluation protocol on a clip whose model is built (``facedetail evaluate``).

    Held-out frames (at least ``min_gap`` from every prototype) are synthesized
    in every mode from their own points and compared with the real frames;
    ``auto`` is swept over :data:`SWEEP_THRESHOLDS`; the whole clip is animated
    by its own track for the flicker metric; the median and worst frames are
    drawn side by side.  ClampWarnings are silenced inside: held-out frames are
    the actor's own.

    Parameters
    ----------
    source : FrameSource
    track : Track
        Points of every frame of ``source``.
    synth : Synthesizer
        For the model built from ``source`` (:func:`facedetail.actor.build_from_track`).
    config : EvaluationConfig, optional
    animation : AnimationSettings, optional
        λ, hold and fade of the flicker animation.
    points_note : str
        Where the points came from, for the report.
    progress : callable, optional

    Returns
    -------
    EvaluationResult

    Raises
    ------
    InputError
        If no frame is far enough from every prototype.

    Examples
    --------
    >>> result = run_evaluation(source, track, Synthesizer(model))  # doctest: +SKIP
    >>> result.report["modes"]["enhance"]["detail"]["mean"]  # doctest: +SKIP
    0.96
    """
    import time
    import warnings

    from .animation import AnimationSettings
    from .errors import ClampWarning, InputError

    t0 = time.perf_counter()
    config = config or EvaluationConfig()
    animation = animation or AnimationSettings()
    config.validate()
    wrap = progress or (lambda it, _d="", total=None: it)
    model, modes = synth.model, list(config.modes)
    frames_idx = held_out_frames(
        len(source), model.prototype_frames, track.found, config.min_gap, config.max_frames
    )
    if not frames_idx:
        raise InputError(
            f"no frame is {config.min_gap} frames away from every prototype: "
            "use fewer --prototypes or a smaller --min-gap"
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ClampWarning)
        ev = Evaluator(model, synth)
        real = source.read(frames_idx)
        points = track.points[frames_idx]
        posed = [ev.pose_normalized(f, p) for f, p in zip(real, points, strict=True)]
        truths = [ev.truth(q, p) for q, p in zip(posed, points, strict=True)]
        per_frame = _frame_metrics(ev, modes, real, points, truths, wrap)
        summary = {
            m: {metric: summarize(v, metric) for metric, v in per_frame[m].items()} for m in modes
        }
        sweep = auto_sweep(ev, points, truths, per_frame["auto"]) if "auto" in modes else {}
        if config.flicker:
            for mode, value in _flicker(ev, source, track, modes, animation, wrap).items():
                summary[mode]["flicker"] = {"mean": value, "median": value, "worst": value}
        pictures = _pictures(ev, modes, frames_idx, real, posed, points, per_frame)
    s = synth.settings
    report = {
        "clip": source.path.name if source.kind == "video" else str(source.path),
        "frames_evaluated": len(frames_idx),
        "frames": frames_idx,
        "sampled": config.max_frames is not None and len(frames_idx) == config.max_frames,
        "min_gap": config.min_gap,
        "prototypes": model.n_prototypes,
        "prototype_frames": model.prototype_frames,
        "regions": model.n_regions,
        "geometry": "both in the neutral frame's head position; luminance inside the face "
        "mask of the frame's own geometry",
        "settings": {
            "points": points_note,
            "auto_threshold": s.auto_threshold,
            "warp": s.warp,
            "colour": s.colour,
            "mouth_interior": s.mouth_interior,
            "warp_step": s.warp_step,
            "min_points": synth.min_points,
            "lambda": animation.lam,
            "hold": animation.hold,
            "fade": animation.fade,
            "stats_group": s.stats_group,
        },
        "modes": summary,
        "auto_threshold_sweep": sweep,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    return EvaluationResult(report, per_frame, pictures)
