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

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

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
    "Evaluator",
    "Truth",
    "held_out_frames",
    "pose_normalized",
    "summarize",
    "worst_index",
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
METRICS = ("ssim", "psnr", "detail", "detail_corr", "sharpness", "sigma_error", "flicker")
#: Ratios to reality (best at 1.0) and errors (best at 0); the other metrics are best highest.
RATIO_METRICS = ("detail", "sharpness", "flicker")
ERROR_METRICS = ("sigma_error",)
Progress = Callable[[Iterable, str], Iterable]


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
    h, w = frame.shape[:2]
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
    """

    luma: np.ndarray
    mask: np.ndarray
    bands: list[np.ndarray]
    band_masks: list[np.ndarray]
    energy: float
    gradient: float
    tiles: np.ndarray
    sigma: np.ndarray


@dataclass
class Evaluator:
    """Compares synthesized frames with real ones for one actor model."""

    model: ActorModel
    synth: Synthesizer

    def __post_init__(self) -> None:
        self.pyramid: SteerablePyramid = self.synth.pyramid
        x0, y0, w, h = self.model.box
        self.crop = (slice(y0, y0 + h), slice(x0, x0 + w))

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
        )
        return self.synth.render(rgb_to_ycc(aligned), target)

    def synthesize(self, mode: str, frame: np.ndarray, points: np.ndarray) -> np.ndarray:
        if mode == "warp_only":
            return self.warp_only(frame, points)
        return self.synth.synthesize(points, mode)[0]

    # ----------------------------------------------------------------- metrics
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
        return Truth(
            luma=luma,
            mask=mask,
            bands=bands,
            band_masks=masks,
            energy=sum(float((b[m] ** 2).sum()) for b, m in zip(bands, masks, strict=True)),
            gradient=float(_gradient(luma)[mask].mean()),
            tiles=tiles,
            sigma=tile_sigma(bands, luma.shape, grid)[:, tiles],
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
        return {
            "ssim": float(ssim_map[t.mask].mean()),
            "psnr": float(10 * np.log10(1.0 / max(mse, 1e-12))),
            "detail": es / max(t.energy, 1e-12),
            "detail_corr": cross / max(np.sqrt(es * t.energy), 1e-12),
            "sharpness": float(_gradient(ys)[t.mask].mean() / max(t.gradient, 1e-12)),
            "sigma_error": float(np.abs(ss - t.sigma).sum() / max(t.sigma.sum(), 1e-12)),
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
