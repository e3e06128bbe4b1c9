"""The synthesis operator of one actor model, with settings frozen at construction.

Everything that does not depend on the target (the prototypes' pyramids,
the region masks at every band resolution, the point sets of eq 12, the
alphas of the paste) is computed once by :class:`Synthesizer`; a frame then
costs eq 12, the high-band selection, one gather per band resolution, one
collapse and one warp.  The settings (:class:`SynthesisSettings`) cannot
change afterwards: :meth:`Synthesizer.replace` makes a new operator that
shares the heavy arrays.  One operator can serve several threads (the cache
of pre-collapsed ``enhance`` regions is locked; everything else is read only).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
import warnings
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from numbers import Integral, Real
from typing import Literal, get_args

import cv2
import numpy as np
from scipy import ndimage

from .. import _threads
from .._beier_neely import field_map
from .._piecewise_affine import Mesh, mesh, piecewise_affine_map
from ..actor import ActorModel
from ..alignment import _YCC_TO_RGB, apply_affine, border_lines, warp_lines, ycc_to_rgb
from ..errors import ClampWarning, InputError
from ..regions import tile_edges
from ..statistics import band_tile_windows
from . import _kernels, _reach
from ._masks import _band_grid, _BandGrid, region_tile_masks
from ._mouth import MouthFill
from .modes import Mode, spec
from .weights import FrameWeights

__all__ = [
    "SPAN_TOLERANCE",
    "Colour",
    "Interpolation",
    "MouthInterior",
    "Selection",
    "SpanCheck",
    "StatsGroup",
    "SynthesisSettings",
    "Synthesizer",
    "Warp",
]

Interpolation = Literal["bicubic", "lanczos", "bilinear"]
StatsGroup = Literal["tile", "level", "band"]
Warp = Literal["piecewise_affine", "beier_neely"]
Colour = Literal["blend", "select"]
MouthInterior = Literal["fill", "stretch"]
_YCC_TO_RGB32 = _YCC_TO_RGB.astype(np.float32)  # the compose kernel's steps in float32
_CV2_INTERPOLATION = {
    "bicubic": cv2.INTER_CUBIC,
    "lanczos": cv2.INTER_LANCZOS4,
    "bilinear": cv2.INTER_LINEAR,
}

MAX_WARP_STEP = 16
"""Largest ``warp_step`` (px): past it the interpolated warp field spans whole features
(an eye is 20-30 px wide on a canvas of a few hundred), so it would no longer follow
the target points."""

SPAN_TOLERANCE = 0.05
"""A region's blend may miss its target points by this fraction of the face's size (the
targets' RMS distance from their centroid) before the target counts as outside the
prototypes' span: 5% is a few pixels on a face, more than tracking noise, less than the
smallest expression the prototypes tell apart."""

INFORMATIVE_SPREAD_PX = 0.05
"""A control point that moves less than this (px, std over the prototypes) tells the
prototypes apart no better than noise: eq 12 does not use it."""

_MIN_POINTS_FLOOR = 4  # a region's fewest points for eq 12, however few the prototypes
_FACE_FEATHER = 0.012  # blur of the face mask's edge, as a fraction of the canvas's larger side
_PASTE_RAMP = 0.02  # width of the pasted box's fade-in, as a fraction of its smaller side
_REACHED_KEPT = 16  # grown meshes kept per model (synthesis._reach)
_SUMS_MB = 2.0  # the cached sums of enhanced regions: 4 canvases of 432x300 float32
_SIGMA_FLOOR = 1e-9  # a tile's blended σ below this is taken as this (no division by 0)


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise InputError(message)


def _finite(value: object) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)


def _integer(value: object) -> bool:
    return isinstance(value, Integral) and not isinstance(value, bool)


@dataclass(frozen=True)
class SynthesisSettings:
    """How a :class:`Synthesizer` synthesizes (fixed for its lifetime).

    Attributes
    ----------
    feather : float
        Width, in tiles, of the tent that feathers region masks (>= 0).
    auto_threshold : float
        ``auto`` mode uses ``enhance`` in a region whose largest weight is at
        least this, ``stats`` elsewhere (in [0, 1]).
    min_points : int, optional
        A region with fewer moving control points (inside it or on its
        boundary) borrows the nearest ones up to this count.  By default
        ``ceil((n - 1) / 2)`` for n prototypes (at least 4): eq 12 then has at
        least as many equations (two per point) as free weights, so a
        region's weights are determined by its points rather than left to
        the solver among many that fit equally well.
    warp : {"piecewise_affine", "beier_neely"}
        How the synthesized face (in the reference geometry) is warped onto
        the target points.  ``piecewise_affine`` (default) maps every triangle
        of a fixed mesh of the reference points affinely onto the target's: it
        reaches every control point exactly and costs one pass over the
        pixels, and it is the mesh the prototypes are aligned by
        (``BuildConfig.align``), so the round trip cancels.  ``beier_neely`` is
        the thesis's field warp, for models built with ``align="beier_neely"``;
        it is smoother between points but misses them (see the README's
        measurements) and costs ~10x more.
    warp_step : int
        ``beier_neely`` only: its field is evaluated every ``warp_step`` pixels
        and interpolated (1 = exact; the default 3 keeps it within about 0.6 px
        on the face and costs a seventh of the exact field).  At most
        :data:`MAX_WARP_STEP`: coarser, the interpolated field spans whole
        features and no longer follows the target points.
    interpolation : {"bicubic", "lanczos", "bilinear"}
        Kernel of the final resampling.
    stats_group : {"tile", "level", "band"}
        Which bands of a tile ``stats`` chooses together, matching the sum of
        their |Σ - σ| (eq 10-11): all high bands (default), the four
        orientations of a pyramid level, or each band alone (the thesis read
        literally).  Bands of one tile taken from different prototypes are
        not the bands of any one image; the overcomplete pyramid then cancels
        their disagreement on collapse, which loses detail much as blending
        does.
    colour : {"blend", "select"}
        How Cr and Cb are made.  ``blend``: blended per region at half
        resolution, in every mode (as 4:2:0 video stores colour).  ``select``:
        like the luminance, at full resolution: each prototype's chroma is
        split by the pyramid's low-pass into the part its L3 band holds (blended
        per region, as L3 is) and the rest, its colour detail, which is chosen
        with the luminance's high-band choice (``enhance``'s prototype, ``stats``'
        tile choices, blended where the luminance blends).  Lips keep the
        saturation and the edges of the prototype whose detail the region shows.
    cache_mb : float
        Memory for pre-collapsed ``enhance`` regions (exact full-canvas images
        of one prototype's high bands under one region's masks), > 0.
    max_gain : float
        Largest amplification ``matched`` applies to a tile's blended band (>= 1).
    mouth_interior : {"fill", "stretch"}
        A target mouth opened wider than every prototype's, by more than 5 % of the
        mouth's width and to more than 3 times the widest prototype's gap, has no
        interior in the model to show.  ``fill`` (default) paints its opening as a
        cavity shaded from the actor's lip colour (only ever darker than what the warp
        drew), fading in up to 15 % and 6 times; ``stretch`` leaves what the warp
        draws, the widest interior stretched, which shows as vertical streaks (an
        actor filmed with closed lips: her lip line).  Openings the prototypes cover
        are the same either way.

    Example
    -------
    >>> SynthesisSettings(warp_step=1).validate().warp_step
    1
    """

    feather: float = 1.5
    auto_threshold: float = 0.6
    min_points: int | None = None
    warp: Warp = "piecewise_affine"
    warp_step: int = 3
    interpolation: Interpolation = "bicubic"
    stats_group: StatsGroup = "tile"
    colour: Colour = "blend"
    cache_mb: float = 128.0
    max_gain: float = 4.0
    mouth_interior: MouthInterior = "fill"

    def validate(self) -> SynthesisSettings:
        """Raise :class:`~facedetail.errors.InputError` naming the first bad field (its CLI flag).

        Returns
        -------
        SynthesisSettings
            ``self``, for chaining.
        """
        f, t = self.feather, self.auto_threshold
        _check(_finite(f) and f >= 0, f"feather must be a finite number >= 0, got {f!r}")
        _check(_finite(t) and 0 <= t <= 1, f"--auto-threshold must be in [0, 1], got {t!r}")
        p = self.min_points
        _check(
            p is None or (_integer(p) and p >= 1),
            f"--min-points must be an integer of at least 1, got {p!r}",
        )
        s = self.warp_step
        _check(
            _integer(s) and 1 <= s <= MAX_WARP_STEP,
            f"--warp-step must be an integer from 1 to {MAX_WARP_STEP}, got {s!r}",
        )
        for name, options in (
            ("warp", Warp),
            ("interpolation", Interpolation),
            ("stats_group", StatsGroup),
            ("colour", Colour),
            ("mouth_interior", MouthInterior),
        ):
            value = getattr(self, name)
            _check(
                value in get_args(options),
                f"{name} must be one of {', '.join(get_args(options))}, got {value!r}",
            )
        c, g = self.cache_mb, self.max_gain
        _check(_finite(c) and c > 0, f"cache_mb must be a finite number > 0, got {c!r}")
        _check(_finite(g) and g >= 1, f"max_gain must be a finite number >= 1, got {g!r}")
        return self


@dataclass
class Selection:
    """Per-region choice of the high bands.

    Attributes
    ----------
    weights : ndarray, shape (R, n)
        Blending weights of every region.
    modes : list of str
        Per region: ``"blend"``, ``"enhance"``, ``"stats"`` or ``"matched"``
        (:data:`~facedetail.synthesis.modes.RegionKind`).
    group_of_band : ndarray of int, shape (F,)
        The group of every high band: bands of one group share their choice.
    first, second : ndarray of int, shape (Q, R, G, G)
        The prototype that the bands of group q take in region R and tile k,
        and the one they fade into (animation's cross-fades).
    fade : ndarray, shape (Q, R, G, G)
        Weight of ``second`` (0 = only ``first``).
    residual : ndarray, shape (R,)
        RMS miss (px) of the weights' blend of the control points.
    """

    weights: np.ndarray
    modes: list[str]
    group_of_band: np.ndarray
    first: np.ndarray
    second: np.ndarray
    fade: np.ndarray
    residual: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class SpanCheck:
    """How far the blends miss their targets, and where that means clamped weights.

    Attributes
    ----------
    miss : ndarray, shape (R,) or (T, R)
        RMS miss (px) of every region's blend (per frame for a clip).
    scale : ndarray, shape () or (T,)
        The face's size (px): RMS distance of the target points from their centroid.
    clamped : ndarray of bool, shape like ``miss``
        Misses above :data:`SPAN_TOLERANCE` of the face's size.
    """

    miss: np.ndarray
    scale: np.ndarray
    clamped: np.ndarray

    def part(self, frames: range) -> SpanCheck:
        """The check of a clip's ``frames`` alone (what a warning about a part counts)."""
        return SpanCheck(self.miss[frames], self.scale[frames], self.clamped[frames])

    @property
    def regions(self) -> list[int]:
        """The regions clamped (in any frame)."""
        return np.flatnonzero(self.clamped.reshape(-1, self.clamped.shape[-1]).any(0)).tolist()

    def message(self) -> str:
        """One line for a :class:`~facedetail.errors.ClampWarning` ("" if nothing was clamped)."""
        if not self.clamped.any():
            return ""
        ratio = self.miss / np.maximum(self.scale, _SIGMA_FLOOR)[..., None]
        worst = np.unravel_index(int(np.argmax(np.where(self.clamped, ratio, -1))), ratio.shape)
        frames = ""
        if self.clamped.ndim == 2:
            hit = int(self.clamped.any(axis=1).sum())
            frames = f"{hit} of {len(self.clamped)} frames: "
        return (
            f"{frames}target points lie outside what the prototypes span: the weights were "
            f"clamped to the simplex in regions {', '.join(map(str, self.regions))} (the blend "
            f"misses them by up to {float(self.miss[worst]):.1f} px RMS, "
            f"{100 * float(ratio[worst]):.0f}% of the face size)"
        )


def check_span(miss: np.ndarray, target: np.ndarray) -> SpanCheck:
    """Which regions' blends miss the target points by more than :data:`SPAN_TOLERANCE`.

    Parameters
    ----------
    miss : ndarray, shape (R,) or (T, R)
        RMS misses (px) of eq 12's blends (:meth:`Synthesizer.weights`).
    target : ndarray, shape (P, 2) or (T, P, 2)
        The target points (canvas coordinates).

    Returns
    -------
    SpanCheck

    Example
    -------
    >>> import numpy as np
    >>> square = np.array([[0.0, 0.0], [0.0, 10.0], [10.0, 0.0], [10.0, 10.0]])
    >>> check_span(np.array([0.1, 2.0]), square).regions
    [1]
    """
    centred = target - target.mean(axis=-2, keepdims=True)
    scale = np.sqrt((centred**2).sum(-1).mean(-1))
    return SpanCheck(miss, scale, miss > SPAN_TOLERANCE * scale[..., None])


class _Clock:
    """Adds the seconds since the last tick to ``times[name]`` (nothing if ``times`` is None)."""

    def __init__(self, times: dict[str, float] | None) -> None:
        self.times = times
        self.last = time.perf_counter() if times is not None else 0.0

    def tick(self, name: str) -> None:
        if self.times is not None:
            now = time.perf_counter()
            self.times[name] = self.times.get(name, 0.0) + now - self.last
            self.last = now


class _EnhanceCache:
    """Least-recently-used images of (region, prototype), shared by threads under a lock."""

    def __init__(self, limit_mb: float, sums: bool = True) -> None:
        self.limit_bytes = limit_mb * 1e6
        self._lock = threading.Lock()
        self._items: OrderedDict[tuple, np.ndarray] = OrderedDict()
        # Sums of this cache's images (:meth:`Synthesizer._enhanced_sum`): a few canvases.
        self.sums = _EnhanceCache(_SUMS_MB, sums=False) if sums else None

    def get(self, key: tuple, make: Callable[[], np.ndarray]) -> np.ndarray:
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
        img = make()  # outside the lock: two threads may make one key, with equal results
        with self._lock:
            self._items[key] = img
            self._items.move_to_end(key)
            while len(self._items) * img.nbytes > self.limit_bytes and len(self._items) > 1:
                self._items.popitem(last=False)
        return img


class _ModelArrays:
    """Everything weight- and settings-independent about one model (computed once)."""

    def __init__(self, model: ActorModel) -> None:
        self.pyramid = model.pyramid()
        canvas = model.canvas_shape
        n = model.n_prototypes
        # The prototypes' transforms release the GIL: two at a time on two cores.
        with ThreadPoolExecutor(_threads.pair()) as pool:
            bands = list(pool.map(lambda i: self.pyramid.decompose(model.images[i, ..., 0]),
                                  range(n)))  # fmt: skip
        stacks = [
            np.ascontiguousarray(np.stack([b[f] for b in bands]), dtype=np.float32)
            for f in range(self.pyramid.n_bands)
        ]
        del bands
        half = (canvas[1] + 1) // 2, (canvas[0] + 1) // 2
        self.chroma = np.stack(
            [
                np.stack(
                    [
                        cv2.resize(model.images[i, ..., c], half, interpolation=cv2.INTER_AREA)
                        for i in range(n)
                    ]
                )
                for c in (1, 2)
            ]
        ).astype(np.float32)
        # High bands grouped by resolution, for one gather pass per resolution.
        by_shape: dict[tuple[int, int], list[int]] = {}
        for f, shape in enumerate(self.pyramid.band_shapes[:-1]):
            by_shape.setdefault(shape, []).append(f)
        self.bands_by_shape = {k: np.array(v) for k, v in by_shape.items()}
        # Per resolution one array: the steered sums of its band-pass levels (two planes
        # a level, SteerablePyramid.steered_sums), then its bands.  ``stacks_by_shape`` is
        # the bands (the tail), ``steered_by_shape`` the sums and H0's bands (the head).
        self.stacks_by_shape = {}
        self.steered_by_shape: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        where: dict[int, tuple[np.ndarray, int]] = {}  # level -> (planes, its first plane)
        for shape, members in self.bands_by_shape.items():
            levels = [j for j in range(self.pyramid.levels) if 4 + 4 * j in members]
            planes = np.empty((2 * len(levels) + len(members), n, *shape), np.float32)
            for k, f in enumerate(members):
                planes[2 * len(levels) + k] = stacks[f]
            for k, j in enumerate(levels):
                where[j] = (planes, 2 * k)
            self.stacks_by_shape[shape] = planes[2 * len(levels) :]
            h0 = [f for f in members if f < 4]
            # Which band each plane of the head stands for (a sum: its level's first band).
            plane_band = [4 + 4 * j for j in levels for _ in range(2)] + h0
            self.steered_by_shape[shape] = (planes[: len(plane_band)], np.array(plane_band))
        for i in range(n):  # one prototype's sums at a time: no (2, n, h, w) temporaries
            for j, pair in enumerate(self.pyramid.steered_sums([b[i] for b in stacks])):
                planes, k = where[j]
                planes[k : k + 2, i] = pair
        for shape, members in self.bands_by_shape.items():  # views: no second copy
            for k, f in enumerate(members):
                stacks[f] = self.stacks_by_shape[shape][k]
        # The full-resolution head once more, a pixel's six planes side by side, for the
        # gather (``_kernels._gather_six_kernel``; 68 MB on man-mouth, 2 ms a frame less).
        self.head_six = {
            shape: np.ascontiguousarray(head.transpose(1, 2, 3, 0))
            for shape, (head, _) in self.steered_by_shape.items()
            if head.shape[0] == 6
        }
        self.stacks = stacks
        self.n_high = self.pyramid.n_bands - 1
        # (tiles, prototypes, bands): one tile contiguous.  float32 as the model stores it
        # (the stats kernel sums in float64): half the bytes that eq 10-11 reads every
        # frame, 2.2 -> 1.7 ms for all of man-mouth's entries, the same choices.
        self.sigma = np.ascontiguousarray(
            model.sigma.reshape(n, self.n_high, -1).transpose(2, 0, 1), dtype=np.float32
        )
        self.luma = np.ascontiguousarray(model.images[..., 0], dtype=np.float32)
        self._lock = threading.Lock()
        self._colour: tuple[np.ndarray, np.ndarray] | None = None
        self._alphas(model)
        self.neutral_rgb = np.ascontiguousarray(np.clip(ycc_to_rgb(model.images[0]), 0, 1))
        self.border = border_lines(canvas)
        self.reference_lines = warp_lines(model.segments, model.reference, self.border)
        self.mesh = mesh(model.reference, canvas)
        self.mouth = MouthFill.of(model, self.neutral_rgb)

    def colour_split(self, model: ActorModel) -> tuple[np.ndarray, np.ndarray]:
        """Per prototype, Cr and Cb split by the pyramid's low-pass (made on first use).

        Returns ``low`` (2, n, h3, w3), the chroma's L3 band, and ``detail``
        (2, n, H, W), the chroma minus the L3 band's collapse: what the high
        bands hold.
        """
        with self._lock:
            if self._colour is None:
                pyr = self.pyramid
                none: list[np.ndarray | None] = [None] * (pyr.n_bands - 1)
                n = model.n_prototypes
                low = np.empty((2, n, *pyr.band_shapes[-1]), np.float32)
                detail = np.empty((2, n, *model.canvas_shape), np.float32)
                for c in range(2):
                    for i in range(n):
                        image = model.images[i, ..., c + 1].astype(np.float64)
                        low[c, i] = pyr.decompose(image)[-1]
                        detail[c, i] = image - pyr.collapse([*none, low[c, i].astype(np.float64)])
                self._colour = (low, detail)
            return self._colour

    def _alphas(self, model: ActorModel) -> None:
        canvas = model.canvas_shape
        # 1 on the face mask, fading to 0 just outside it.
        blur = max(1.0, _FACE_FEATHER * max(canvas))
        alpha = cv2.GaussianBlur(model.face_mask.astype(np.float32), (0, 0), blur)
        self.face_alpha = np.clip(2.0 * alpha, 0.0, 1.0).astype(np.float32)
        # 0 at the canvas border, 1 a few pixels in: the pasted box has no seam.
        self.paste_ramp = max(2, round(_PASTE_RAMP * min(canvas)))
        self.paste_alpha = _reach.paste_ramp(canvas, self.paste_ramp)
        self.clearance = _reach.clearances(model.reference, canvas)
        self._reached: OrderedDict[tuple[int, ...], tuple[Mesh, np.ndarray, np.ndarray]] = (
            OrderedDict()
        )

    def reached(self, sides: tuple[int, int, int, int]) -> tuple[Mesh, np.ndarray, np.ndarray]:
        """The grown mesh, its paste ramp and the canvas's ramp into the neutral frame
        around it (:func:`._reach.side_ramp`) for ``sides``; a few are kept: a drive's chin
        moves by a pixel at a time, and each costs a grid of the grown box."""
        with self._lock:
            if sides in self._reached:
                self._reached.move_to_end(sides)
                return self._reached[sides]
        grown = _reach.reached_mesh(self.mesh, sides)
        canvas = self.paste_alpha.shape
        made = (
            grown,
            _reach.paste_ramp(grown.shape, self.paste_ramp),
            _reach.side_ramp(canvas, self.paste_ramp, sides),
        )
        with self._lock:
            self._reached[sides] = made
            while len(self._reached) > _REACHED_KEPT:
                self._reached.popitem(last=False)
        return made


class _MaskArrays:
    """The region masks of one ``feather``: tile grid, every band resolution, tile support."""

    def __init__(self, model: ActorModel, arrays: _ModelArrays, feather: float) -> None:
        self.tile_masks = region_tile_masks(model.regions, feather)
        # (R, G*G) float32, as matched's eq 10 kernel reads them every frame.
        self.tile_masks_flat = self.tile_masks.reshape(len(self.tile_masks), -1).astype(np.float32)
        shapes = {*arrays.pyramid.band_shapes, arrays.chroma.shape[2:]}
        self.grids: dict[tuple[int, int], _BandGrid] = {
            s: _band_grid(self.tile_masks, model.canvas_shape, s, model.config.grid) for s in shapes
        }
        # Every tile's pixel window at every band resolution, for tile statistics.
        self.windows = {
            s: band_tile_windows(model.canvas_shape, s, model.config.grid) for s in shapes
        }
        # Tiles where a region's mask reaches (bilinear interpolation reaches one tile on).
        self.support = [
            np.flatnonzero(ndimage.binary_dilation(t > 0).ravel()) for t in self.tile_masks
        ]


def _place(planes: np.ndarray, plane_band: np.ndarray, h0: list, sums: list) -> None:
    """Put the planes of a steered head (``_ModelArrays.steered_by_shape``) where they go:
    an H0 band into ``h0``, a level's two sums (consecutive planes) into ``sums``."""
    k = 0
    while k < len(plane_band):
        f = int(plane_band[k])
        if f < 4:
            h0[f] = planes[k]
            k += 1
        else:
            sums[(f - 4) // 4] = planes[k : k + 2]
            k += 2


def _whole_face_blend(selection: Selection) -> bool:
    """Every region blends every band with one and the same weight vector."""
    w = selection.weights
    return all(m == "blend" for m in selection.modes) and bool((w == w[:1]).all())


def _region_points(model: ActorModel, min_points: int) -> list[np.ndarray]:
    """Control points of every region: inside it or on its boundary (eq 8, 12).

    Only points that move across the prototypes (by :data:`INFORMATIVE_SPREAD_PX`
    or more) tell prototypes apart; a region with fewer than ``min_points`` of
    them borrows the nearest ones.
    """
    m = model
    n = m.scheme.n_points
    ref = m.reference[:n]
    spread = m.canvas_points[:, :n].std(axis=0).max(axis=1)
    informative = spread >= INFORMATIVE_SPREAD_PX
    if informative.sum() < min_points:
        informative[:] = True
    rows, cols = tile_edges(m.canvas_shape, m.config.grid)
    r = np.clip(np.searchsorted(rows, ref[:, 1], side="right") - 1, 0, m.config.grid - 1)
    c = np.clip(np.searchsorted(cols, ref[:, 0], side="right") - 1, 0, m.config.grid - 1)
    sets = []
    for region in range(m.n_regions):
        grown = ndimage.binary_dilation(m.regions == region)  # inside or on the boundary
        inside = np.flatnonzero(grown[r, c] & informative)
        if inside.size < min_points:
            ys, xs = np.nonzero(m.regions == region)
            centre = np.array(
                [(cols[xs] + cols[xs + 1]).mean() / 2, (rows[ys] + rows[ys + 1]).mean() / 2]
            )
            dist = np.linalg.norm(ref - centre, axis=1)
            dist[~informative] = np.inf
            nearest = np.argsort(dist)[:min_points]
            inside = np.unique(np.concatenate([inside, nearest]))
        sets.append(inside)
    return sets


def _blend_rows(
    stacks: np.ndarray,
    grid: _BandGrid,
    blend: np.ndarray,
    weights: np.ndarray,
    parallel: bool = True,
) -> np.ndarray:
    """``Σ_r mask_r · Σ_i w_ri band_i`` of every band of ``stacks`` (B, n, h, w), over the
    regions that ``blend`` (:func:`_kernels._blend_rows_kernel`, or its one-thread twin)."""
    nonzero = weights != 0
    coef_ptr = np.zeros(len(weights) + 1, np.int64)
    np.cumsum(nonzero.sum(axis=1), out=coef_ptr[1:])
    out = np.empty((stacks.shape[0], *stacks.shape[2:]), np.float32)
    kernel = _kernels._blend_rows_kernel if parallel else _kernels._blend_rows_kernel_serial
    kernel(
        stacks,
        grid.dense,
        grid.row_lo,
        grid.row_hi,
        grid.col_lo,
        grid.col_hi,
        grid.tile_ptr,
        grid.tile_regions,
        blend,
        coef_ptr,
        np.nonzero(nonzero)[1].astype(np.int64),
        weights[nonzero].astype(np.float32),
        out,
    )
    return out


def _view(holder: str, name: str, doc: str) -> property:
    """A read-only attribute of one of the synthesizer's precomputed parts."""
    return property(lambda self: getattr(getattr(self, holder), name), doc=doc)


def _setting(name: str) -> property:
    return property(lambda self: getattr(self._settings, name), doc=f"``settings.{name}``.")


class Synthesizer:
    """Synthesis operator for one actor model (all weight-independent work done once).

    Parameters
    ----------
    model : ActorModel
    settings : SynthesisSettings, optional
        By default ``SynthesisSettings()``.
    **changes
        Fields of :class:`SynthesisSettings` that override ``settings``
        (``Synthesizer(model, warp_step=1)``).

    Raises
    ------
    InputError
        For a bad setting (:meth:`SynthesisSettings.validate`), before any work.

    Example
    -------
    >>> from facedetail.synthetic import synthetic_clip
    >>> from facedetail.actor import build_actor_model
    >>> from facedetail.landmarks import scheme_for
    >>> frames, points, _ = synthetic_clip(8, 128)
    >>> model = build_actor_model(list(frames[::2]), points[::2], scheme_for(68))
    >>> synth = Synthesizer(model, warp_step=1)
    >>> frame, selection = synth.synthesize(points[1], "enhance")
    >>> frame.shape == model.neutral_frame.shape
    True
    """

    __slots__ = (
        "_arrays",
        "_cache",
        "_eq12",
        "_masks",
        "_model",
        "_point_sets",
        "_settings",
    )

    def __init__(
        self, model: ActorModel, settings: SynthesisSettings | None = None, **changes
    ) -> None:
        settings = dataclasses.replace(settings or SynthesisSettings(), **changes).validate()
        self._assemble(model, settings, _ModelArrays(model), None, None)

    def _assemble(
        self,
        model: ActorModel,
        settings: SynthesisSettings,
        arrays: _ModelArrays,
        masks: _MaskArrays | None,
        cache: _EnhanceCache | None,
    ) -> None:
        self._model = model
        self._settings = settings
        self._arrays = arrays
        self._masks = masks or _MaskArrays(model, arrays, settings.feather)
        self._cache = cache or _EnhanceCache(settings.cache_mb)
        self._point_sets = _region_points(model, self.min_points)
        # Eq 12's target-independent half (centred matrices, Gram matrices), once per model.
        self._eq12 = {
            whole: FrameWeights(model.canvas_points, self.weight_sets(whole), self.point_weights)
            for whole in (False, True)
        }

    def replace(self, **changes) -> Synthesizer:
        """A synthesizer with some settings changed, sharing this one's precomputed arrays.

        The region masks (and the cache of pre-collapsed regions) are shared
        too unless ``feather`` (or ``cache_mb``) changes, so changing
        ``auto_threshold``, ``warp_step`` or the like costs next to nothing.

        Example
        -------
        >>> strict = synth.replace(auto_threshold=0.8)  # doctest: +SKIP
        """
        settings = dataclasses.replace(self._settings, **changes).validate()
        same_masks = settings.feather == self._settings.feather
        same_cache = same_masks and settings.cache_mb == self._settings.cache_mb
        new = object.__new__(type(self))
        new._assemble(
            self._model,
            settings,
            self._arrays,
            self._masks if same_masks else None,
            self._cache if same_cache else None,
        )
        return new

    model = property(lambda self: self._model, doc="The actor model.")
    settings = property(lambda self: self._settings, doc="The :class:`SynthesisSettings`.")
    feather = _setting("feather")
    auto_threshold = _setting("auto_threshold")
    warp = _setting("warp")
    colour = _setting("colour")
    warp_step = _setting("warp_step")
    interpolation = _setting("interpolation")
    stats_group = _setting("stats_group")
    cache_mb = _setting("cache_mb")
    max_gain = _setting("max_gain")
    mouth_interior = _setting("mouth_interior")
    pyramid = _view("_arrays", "pyramid", "The canvas's steerable pyramid.")
    stacks = _view("_arrays", "stacks", "Per band, the prototypes' band (n, h, w), float32.")
    stacks_by_shape = _view("_arrays", "stacks_by_shape", "High-band stacks per resolution.")
    bands_by_shape = _view("_arrays", "bands_by_shape", "High bands of every resolution.")
    chroma = _view("_arrays", "chroma", "Cr, Cb of the prototypes at half resolution.")
    n_high = _view("_arrays", "n_high", "The number of high bands.")
    face_alpha = _view("_arrays", "face_alpha", "Where the face covers the neutral (canvas).")
    paste_alpha = _view("_arrays", "paste_alpha", "Where the canvas covers the frame.")
    neutral_rgb = _view("_arrays", "neutral_rgb", "The aligned neutral prototype, RGB.")
    border = _view("_arrays", "border", "Segments pinning the canvas border.")
    tile_masks = _view("_masks", "tile_masks", "Feathered region masks (R, G, G).")
    grids = _view("_masks", "grids", "Region masks at every band resolution.")
    support = _view("_masks", "support", "Per region, the tiles its mask reaches.")
    point_sets = property(lambda self: self._point_sets, doc="Eq 12's points of every region.")

    @property
    def point_weights(self) -> np.ndarray | None:
        """Every canvas point's weight in eq 12-15 (the scheme's; None when all are 1).

        The iris centres of ``dlib68_iris`` weigh more than one point each: gaze
        moves them a few pixels where a smile moves the lips tens.
        """
        w = self._model.scheme.point_weights
        return None if bool((w == 1).all()) else w

    @property
    def min_points(self) -> int:
        """Eq 12's fewest points per region (``settings.min_points`` or its default)."""
        if self._settings.min_points is not None:
            return self._settings.min_points
        return max(_MIN_POINTS_FLOOR, -(-(self._model.n_prototypes - 1) // 2))

    @property
    def n_regions(self) -> int:
        """The model's number of regions."""
        return self._model.n_regions

    @property
    def group_of_band(self) -> np.ndarray:
        """The ``stats`` choice group of every high band (``settings.stats_group``)."""
        bands = np.arange(self.n_high)
        groups = {"band": bands, "level": bands // 4, "tile": np.zeros_like(bands)}
        return groups[self._settings.stats_group].astype(np.int64)

    # ----------------------------------------------------------------- geometry
    def canvas_points(self, points: np.ndarray) -> np.ndarray:
        """Frame control points to extended canvas points in the neutral's head position.

        Parameters
        ----------
        points : ndarray, shape (n_points, 2) or (T, n_points, 2)
            One frame's points, or a drive's (one call: 1008 frames of
            man-mouth in 3 ms instead of 0.14 s frame by frame, the same bits).

        Returns
        -------
        ndarray, shape (n_extended, 2) or (T, n_extended, 2)

        Raises
        ------
        InputError
            For the wrong number of points, or a point that is not a number
            (named with its frame).

        Example
        -------
        >>> synth.canvas_points(points).shape  # doctest: +SKIP
        (77, 2)
        """
        m = self._model
        points = self._checked_points(points)
        ext = m.scheme.extend(points)
        return apply_affine(m.pose_similarity(points), ext) - np.array(m.box[:2], dtype=np.float64)

    def _checked_points(self, points: np.ndarray) -> np.ndarray:
        """Frame control points as float64 ``(..., n_points, 2)``, or InputError naming the
        first bad one (and its frame)."""
        n = self._model.scheme.n_points
        points = np.asarray(points, dtype=np.float64)
        if points.ndim not in (2, 3) or points.shape[-1] != 2:
            raise InputError(f"target points have shape {points.shape}, not (n, 2) or (T, n, 2)")
        if points.shape[-2] != n:
            raise InputError(f"target has {points.shape[-2]} control points, the model {n}")
        if not np.isfinite(points).all():
            where = np.argwhere(~np.isfinite(points).all(axis=-1))[0]
            frame = f" of frame {where[0]}" if points.ndim == 3 else ""
            raise InputError(f"target control point {where[-1]}{frame} is not a number")
        return points

    # ------------------------------------------------------------------ weights
    def weight_sets(self, whole_face: bool) -> list[np.ndarray]:
        """The point sets eq 12 is solved on: one per region, or all control points."""
        return [np.arange(self._model.scheme.n_points)] if whole_face else self._point_sets

    def weights(
        self, target: np.ndarray, whole_face: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Eq 12 per region.

        Parameters
        ----------
        target : ndarray, shape (n_extended, 2)
            Target points in canvas coordinates (:meth:`canvas_points`).
        whole_face : bool
            One weight vector from all control points, for every region.

        Returns
        -------
        weights : ndarray, shape (R, n)
        residual : ndarray, shape (R,)
            RMS distance (px) between the target points and their blend.
        """
        w, miss = self._eq12[bool(whole_face)](np.asarray(target, dtype=np.float64))
        if whole_face:
            return np.repeat(w, self.n_regions, 0), np.repeat(miss, self.n_regions)
        return w, miss

    @staticmethod
    def check_span(residual: np.ndarray, target: np.ndarray) -> SpanCheck:
        """Which regions miss the target by more than :data:`SPAN_TOLERANCE` (see
        :func:`check_span`): the caller decides whether and how to warn."""
        return check_span(residual, target)

    # ------------------------------------------------------------------- modes
    @staticmethod
    def whole_face(mode: Mode) -> bool:
        """Whether a mode uses one weight vector for the whole face (``blend``, ``nearest``)."""
        return spec(mode).whole_face

    @staticmethod
    def mode_weights(weights: np.ndarray, mode: Mode) -> np.ndarray:
        """The weights a mode uses from the solved ones (``nearest``: one-hot)."""
        return spec(mode).weights(weights)

    @staticmethod
    def selection_mode(mode: Mode) -> Mode:
        """The mode itself: :meth:`select` reads every mode's high-band rule from the table."""
        return spec(mode).name

    # ---------------------------------------------------------------- selection
    def select(self, weights: np.ndarray, mode: Mode) -> Selection:
        """Choose, per region, band and tile, the prototype of the high bands.

        Parameters
        ----------
        weights : ndarray, shape (R, n)
        mode : str
            One of :data:`~facedetail.synthesis.MODES`; its high-band rule is
            read from :data:`~facedetail.synthesis.modes.MODE_TABLE`.

        Returns
        -------
        Selection
        """
        modes, first = self.choices(weights, mode)
        fade = np.zeros(first.shape, dtype=np.float32)
        return Selection(weights, modes, self.group_of_band, first, first.copy(), fade)

    def choices(self, weights: np.ndarray, mode: Mode) -> tuple[list[str], np.ndarray]:
        """:meth:`select`'s region kinds and first choices alone (one frame).

        An animation's plan keeps only these of every frame (its own cross-fades
        replace ``second`` and ``fade``), so it need not make three (Q, R, G, G)
        arrays a frame: 1.2 MB a frame on man-mouth's 64 × 64 tiles, 1.2 GB for a
        1008-frame drive.  The ``stats`` kernel releases the GIL, so frames can be
        chosen in threads.

        Returns
        -------
        modes : list of str
            :attr:`Selection.modes`.
        first : ndarray of int32, shape (Q, R, G, G)
            :attr:`Selection.first`.

        Example
        -------
        >>> modes, first = synth.choices(weights, "auto")  # doctest: +SKIP
        >>> (first == synth.select(weights, "auto").first).all()  # doctest: +SKIP
        True
        """
        modes = spec(mode).regions(weights, self._settings.auto_threshold)
        n_r, g = self.n_regions, self._model.config.grid
        top = weights.argmax(axis=1)
        groups = self.group_of_band
        n_groups = int(groups.max()) + 1
        first = np.empty((n_groups, n_r, g * g), dtype=np.int32)
        first[:] = top[None, :, None]
        stats = [r for r in range(n_r) if modes[r] == "stats"]
        if stats:
            support = self._masks.support
            regions = np.concatenate([np.full(support[r].size, r) for r in stats])
            tiles = np.concatenate([support[r] for r in stats])
            _kernels._stats_kernel(
                weights.astype(np.float64),
                self._arrays.sigma,
                regions.astype(np.int64),
                tiles.astype(np.int64),
                groups,
                first,
            )
        return modes, first.reshape(n_groups, n_r, g, g)

    # ---------------------------------------------------------------- synthesis
    def _enhanced(self, region: int, proto: int) -> np.ndarray:
        """High bands of one prototype under one region's masks, collapsed.

        Kept in a least-recently-used cache of at most ``cache_mb`` megabytes
        (shared by threads, under a lock): consecutive frames of an animation
        mostly reuse their choices.
        """
        return self._cache.get((region, proto), lambda: self._prototype_detail(proto, region))

    def _prototype_detail(self, proto: int, region: int | None = None) -> np.ndarray:
        """One prototype's high bands collapsed, under one region's masks (or none).

        With no region it is ``Σ_r`` :meth:`_enhanced` ``(r, proto)`` over every
        region (the masks sum to one at every resolution), to float rounding.
        """
        pyr, grids = self._arrays.pyramid, self._masks.grids
        h0: list[np.ndarray | None] = [None] * 4
        sums: list[np.ndarray | None] = [None] * pyr.levels
        for shape, (planes, plane_band) in self._arrays.steered_by_shape.items():
            mine = planes[:, proto]
            _place(mine if region is None else mine * grids[shape].dense[region],
                   plane_band, h0, sums)  # fmt: skip
        return pyr.collapse_steered(h0, sums, None)

    def _enhanced_sum(self, regions: np.ndarray, protos: np.ndarray) -> np.ndarray:
        """``Σ_r`` :meth:`_enhanced` ``(r, p_r)``, summed in region order, itself cached.

        Consecutive frames of an animation mostly keep every region's prototype,
        and then the sum of 24 full-canvas images (1.1 ms on man-mouth) is one
        look-up.  When every region takes one prototype (a face near that
        prototype) the sum is :meth:`_prototype_detail`: the region masks sum
        to one, so it is one collapse, where making the 24 images a new
        prototype lacks took 130 ms on man-mouth, one studio edit in seven.
        How a sum is made depends on its key alone, so a cached sum equals a
        new one bit for bit, whichever thread made it.
        """
        key = (tuple(regions.tolist()), tuple(protos.tolist()))

        def make() -> np.ndarray:
            if len(regions) == self.n_regions and (protos == protos[0]).all():
                return self._prototype_detail(int(protos[0]))
            total = self._enhanced(int(regions[0]), int(protos[0])).copy()
            for r, p in zip(regions[1:], protos[1:], strict=True):
                total += self._enhanced(int(r), int(p))
            return total

        return self._cache.sums.get(key, make)  # the cache's own few sums of its images

    def _steered_bands(self, selection: Selection, skip: np.ndarray) -> tuple[list, list]:
        """H0's selected bands and every level's selected steered sums, regions not in ``skip``.

        What :meth:`_high_bands` gives, for :meth:`SteerablePyramid.collapse_steered`:
        a level's four bands share their choice (``stats_group`` "tile" or
        "level") and masks, so selecting the prototypes' steered sums is summing
        the selected bands.  The full-resolution gather reads 6 planes a pixel
        instead of 8, the others 2 instead of 4.
        """
        h0: list[np.ndarray | None] = [None] * 4
        sums: list[np.ndarray | None] = [None] * self._arrays.pyramid.levels
        for shape, (planes, plane_band) in self._arrays.steered_by_shape.items():
            out = self._selected(
                planes, selection.group_of_band[plane_band], self._masks.grids[shape], selection,
                skip, self._arrays.head_six.get(shape),
            )  # fmt: skip
            _place(out, plane_band, h0, sums)
        return h0, sums

    def _high_bands(self, selection: Selection, skip: np.ndarray, bands: list) -> None:
        """Fill ``bands`` with the selected high bands of every region not in ``skip``."""
        for shape, members in self._arrays.bands_by_shape.items():
            out = self._selected(
                self._arrays.stacks_by_shape[shape],
                selection.group_of_band[members],
                self._masks.grids[shape],
                selection,
                skip,
            )
            for k, f in enumerate(members):
                bands[f] = out[k]

    def _selected(
        self,
        stacks: np.ndarray,
        groups: np.ndarray,
        grid: _BandGrid,
        selection: Selection,
        skip: np.ndarray,
        six: np.ndarray | None = None,
    ) -> np.ndarray:
        """Every band of ``stacks`` (B, n, h, w) as the selection makes it, regions joined.

        A region takes its tile's chosen prototype (``groups``: each band's choice
        group), cross-faded, or its weights' blend where its kind blends
        (``blend``, ``matched``); regions in ``skip`` add nothing.  ``six``: the
        same six planes laid out (n, h, w, 6) (``_ModelArrays.head_six``), which
        the gather reads when they share one choice group.
        """
        blend = np.array([m in ("blend", "matched") for m in selection.modes])
        weights = selection.weights.astype(np.float64)
        if (skip | blend).all():  # nothing to gather: no pass of zeros to add the blend to
            if blend.any():
                return _blend_rows(stacks, grid, blend, weights)
            return np.zeros((stacks.shape[0], *stacks.shape[2:]), np.float32)
        out = np.empty((stacks.shape[0], *stacks.shape[2:]), np.float32)
        if six is not None and bool((groups == groups[0]).all()):
            gather, source, group = _kernels._gather_six_kernel, six, int(groups[0])
        else:
            gather, source, group = _kernels._gather_bands_kernel, stacks, groups
        gather(
            source,
            group,
            grid.index,
            grid.weight,
            grid.tile_row,
            grid.tile_col,
            selection.first,
            selection.second,
            selection.fade,
            skip | blend,
            out,
        )
        if blend.any():
            out += _blend_rows(stacks, grid, blend, weights)
        return out

    def _blend(self, stack: np.ndarray, grid: _BandGrid, weights: np.ndarray) -> np.ndarray:
        """Every region's blend of ``stack`` (n, h, w) under its mask (eq 9): small bands, one
        thread, pixel by pixel (:func:`_blend_rows` is for the full-resolution stacks)."""
        out = np.empty(stack.shape[1:], np.float32)
        skip = np.zeros(self.n_regions, np.bool_)
        _kernels._blend_kernel_serial(stack, grid.index, grid.weight, weights, skip, out)
        return out

    def canvas(
        self,
        selection: Selection,
        precollapse: bool = True,
        times: dict[str, float] | None = None,
    ) -> np.ndarray:
        """The synthesized face (Y, Cr, Cb) in the reference geometry: the fast path.

        Parameters
        ----------
        selection : Selection
        precollapse : bool
            Use the shortcuts that linearity allows: the whole-face blend as a
            blend of the prototypes' images (the masks sum to one and the
            pyramid is linear, so it equals blending their bands), the
            cache of pre-collapsed ``enhance`` regions when every region is an
            ``enhance`` one (with another kind in the frame the gather and the
            collapse run anyway: an ``enhance`` region in them costs its pixels'
            gather, 0.4 ms for ``auto``'s on man-mouth, where a prototype the
            cache does not hold costs a collapse of its own, 4 ms; one studio
            edit went from 19.5 to 15.7 ms), and (unless a region is
            ``matched`` or a level's bands choose apart, ``stats_group="band"``)
            the prototypes' steered sums gathered instead of their bands
            (:meth:`_steered_bands`).  False computes every band and collapses
            them (the definition; the tests compare).
        times : dict, optional
            If given, the seconds of every stage are added to it.

        Returns
        -------
        ndarray, shape (H, W, 3), float32
        """
        clock = _Clock(times)
        w = selection.weights.astype(np.float64)
        if precollapse and _whole_face_blend(selection) and self._settings.colour == "blend":
            out = self._image_blend(w[0])
            clock.tick("image blend")
            return out
        pyr = self._arrays.pyramid
        enhance = np.array([m == "enhance" for m in selection.modes])
        first = selection.first
        uniform = (first == first[:1, :, :1, :1]).all(axis=(0, 2, 3))
        static = enhance & uniform & (selection.fade.max(axis=(0, 2, 3)) == 0)
        skip = static if precollapse and enhance.all() else np.zeros_like(static)
        bands: list[np.ndarray | None] = [None] * pyr.n_bands
        lowest = pyr.band_shapes[-1]
        bands[-1] = self._blend(self._arrays.stacks[-1], self._masks.grids[lowest], w)
        clock.tick("low band")
        groups = selection.group_of_band.reshape(-1, 4)[1:]  # the band-pass levels' bands
        if precollapse and "matched" not in selection.modes and (groups == groups[:, :1]).all():
            h0: list[np.ndarray | None] = [None] * 4
            sums: list[np.ndarray | None] = [None] * pyr.levels
            if not skip.all():
                h0, sums = self._steered_bands(selection, skip)
                clock.tick("high bands")
            y = pyr.collapse_steered(h0, sums, bands[-1])
        else:
            if not skip.all():
                self._high_bands(selection, skip, bands)
                clock.tick("high bands")
            if "matched" in selection.modes:
                bands = self.match_sigma(bands, selection)
                clock.tick("matched gain")
            y = pyr.collapse(bands)
        clock.tick("collapse")
        static_regions = np.flatnonzero(skip)
        if static_regions.size:
            y += self._enhanced_sum(static_regions, selection.first[0, static_regions, 0, 0])
        clock.tick("enhanced regions")
        h, w_ = self._model.canvas_shape
        out = np.empty((h, w_, 3), np.float32)
        out[..., 0] = y
        if self._settings.colour == "blend":
            halves = self._chroma(w)
            for k in range(2):  # one plane at a time: 0.3 ms (from (h, w, 2): 0.85 ms)
                out[..., k + 1] = cv2.resize(halves[k], (w_, h), interpolation=cv2.INTER_LINEAR)
        else:
            chroma = self._chosen_colour(selection)
            out[..., 1] = chroma[0]
            out[..., 2] = chroma[1]
        clock.tick("colour")
        return out

    def _image_blend(self, weights: np.ndarray) -> np.ndarray:
        """One weight vector's blend of the prototypes' Y (full) and Cr, Cb (half resolution)."""
        a = self._arrays
        used = np.flatnonzero(weights).astype(np.int64)
        c = weights[used].astype(np.float32)
        h, w = self._model.canvas_shape
        out = np.empty((h, w, 3), np.float32)
        y = np.empty((h, w), np.float32)
        _kernels._weighted_sum_kernel(a.luma, used, c, y)
        out[..., 0] = y
        half = np.empty(a.chroma.shape[2:], np.float32)
        for k in range(2):
            _kernels._weighted_sum_kernel(a.chroma[k], used, c, half)
            out[..., k + 1] = cv2.resize(half, (w, h), interpolation=cv2.INTER_LINEAR)
        return out

    def match_sigma(self, bands: list, selection: Selection) -> list:
        """``matched``: scale blended high bands so every tile reaches eq 10's Σ.

        Per high band f and tile k, the target is eq 10's
        ``Σ = Σ_i w_i σ(P_i^f, k)`` (with the tile's feathered region weights);
        the blended band is multiplied by ``Σ / σ(blend^f, k)``, clipped to
        [1, ``max_gain``] and interpolated bilinearly between tile centres.
        Blending keeps what the prototypes share and averages away what is
        particular to each (their noise, small misalignments); the gain gives
        back the detail energy that averaging took.
        """
        m = self._model
        grid = m.config.grid
        weights = np.ascontiguousarray(selection.weights, dtype=np.float32)  # (R, n)
        n, n_high = m.sigma.shape[:2]
        target = np.empty((n_high, grid * grid), np.float32)
        sigma = np.ascontiguousarray(m.sigma, dtype=np.float32).reshape(n, n_high, -1)
        _kernels._eq10_sigma_kernel(weights, self._masks.tile_masks_flat, sigma, target)
        target = target.reshape(n_high, grid, grid)
        current = np.empty((len(bands) - 1, grid, grid), np.float32)
        for f, band in enumerate(bands[:-1]):
            rows, cols = self._masks.windows[band.shape]
            _kernels._tile_sigma_kernel(band, rows, cols, current[f])
        gain = np.clip(target / np.maximum(current, _SIGMA_FLOOR), 1.0, self.max_gain)
        gain = gain.astype(np.float32)
        out = []
        for f, band in enumerate(bands[:-1]):
            g = cv2.resize(gain[f], (band.shape[1], band.shape[0]), interpolation=cv2.INTER_LINEAR)
            out.append((band * g).astype(band.dtype))
        return [*out, bands[-1]]

    def _chroma(self, weights: np.ndarray) -> np.ndarray:
        """Cr, Cb (2, h, w): every region's blend at half resolution.

        Both channels in one pass by tile rows (:func:`_blend_rows`: the
        per-pixel weight of every prototype is made once for the two), on one
        thread (a short pass: see :mod:`._kernels`); :meth:`canvas` up-samples
        them.
        """
        chroma = self._arrays.chroma
        grid = self._masks.grids[chroma.shape[2:]]
        every = np.ones(self.n_regions, np.bool_)
        return _blend_rows(chroma, grid, every, weights, parallel=False)

    def _chosen_colour(self, selection: Selection) -> list[np.ndarray]:
        """``colour="select"``: blended chroma low-pass plus the chosen colour detail."""
        pyr = self._arrays.pyramid
        low, detail = self._arrays.colour_split(self._model)
        w = selection.weights.astype(np.float64)
        grid_low = self._masks.grids[pyr.band_shapes[-1]]
        chosen = self._selected(
            detail,
            np.zeros(2, np.int64),  # the choice of the high bands' first group
            self._masks.grids[self._model.canvas_shape],
            selection,
            np.zeros(self.n_regions, np.bool_),
        )
        none: list[np.ndarray | None] = [None] * (pyr.n_bands - 1)
        return [
            pyr.collapse([*none, self._blend(low[c], grid_low, w)]) + chosen[c] for c in range(2)
        ]

    def warp_map(self, target: np.ndarray) -> np.ndarray:
        """Where every canvas pixel of the target geometry comes from in the reference's.

        Parameters
        ----------
        target : ndarray, shape (n_extended, 2)
            Target points, canvas coordinates.

        Returns
        -------
        ndarray, shape (H, W, 2), float32
            ``map[y, x] = (x, y)`` in the reference geometry (``settings.warp``),
            for :func:`cv2.remap`.

        Example
        -------
        >>> src = synth.warp_map(synth.canvas_points(points))  # doctest: +SKIP
        """
        m, arrays = self._model, self._arrays
        if self._settings.warp == "piecewise_affine":
            return piecewise_affine_map(arrays.mesh, target, m.reference)
        return field_map(
            warp_lines(m.segments, target, arrays.border),
            arrays.reference_lines,
            m.canvas_shape,
            *m.config.warp,
            step=self.warp_step,
        )

    def render(
        self, canvas: np.ndarray, target: np.ndarray, times: dict[str, float] | None = None
    ) -> np.ndarray:
        """Warp a synthesized canvas onto the target geometry and paste it into the frame.

        A target that comes near the canvas's edge (a chin dropped further than any
        prototype's) is warped into the frame beyond it (:mod:`._reach`), and a mouth
        opened far wider than any prototype's gets a painted interior
        (``settings.mouth_interior``, :mod:`._mouth`).

        Parameters
        ----------
        canvas : ndarray, shape (H, W, 3)
            Y, Cr, Cb in the reference geometry (:meth:`canvas`).
        target : ndarray, shape (n_extended, 2)
            Target points, canvas coordinates.
        times : dict, optional
            If given, the seconds of every stage are added to it (``compose``,
            ``warp map``, ``remap``, ``mouth interior``, ``paste``).

        Returns
        -------
        ndarray, shape (frame H, frame W, 3), uint8
            The neutral frame with the synthesized face, RGB.
        """
        m, arrays = self._model, self._arrays
        clock = _Clock(times)
        rgb = np.empty(canvas.shape, np.float32)
        _kernels._compose_kernel(
            np.ascontiguousarray(canvas, dtype=np.float32),
            _YCC_TO_RGB32,
            arrays.face_alpha,
            arrays.neutral_rgb,
            rgb,
        )
        clock.tick("compose")
        place = self.placement(target)
        if place.grown:  # the target nears the canvas's edge: the warp reaches into the frame
            x0, y0, bw, bh = place.box
            left, top = place.sides[:2]
            around = m.neutral_frame[y0 : y0 + bh, x0 : x0 + bw].astype(np.float32) / 255
            inside = around[top : top + rgb.shape[0], left : left + rgb.shape[1]]
            inside += arrays.reached(place.sides)[2][..., None] * (rgb - inside)
            rgb, target = around, target + np.array([left, top], dtype=np.float64)
        clock.tick("warp map")
        # The (H, W, 2) map as one argument: its x and y planes as two would be strided
        # views, which OpenCV copies first (1.07 ms against 0.56 on man-mouth, same pixels).
        warped = cv2.remap(
            rgb,
            place.map,
            None,
            _CV2_INTERPOLATION[self.interpolation],
            borderMode=cv2.BORDER_REPLICATE,
        )
        clock.tick("remap")
        if self._settings.mouth_interior == "fill" and arrays.mouth is not None:
            arrays.mouth.paint(warped, target)
        clock.tick("mouth interior")
        frame = m.neutral_frame.copy()
        x0, y0, bw, bh = place.box
        _kernels._paste_kernel(warped, place.alpha, frame[y0 : y0 + bh, x0 : x0 + bw])
        clock.tick("paste")
        return frame

    def placement(self, target: np.ndarray) -> _reach.Placement:
        """Where the face for ``target`` goes: the warp map, the frame box, its paste ramp.

        The box is the model's, grown into the frame on the sides the target comes near
        (:mod:`._reach`); the map is then over the grown box, from the reference
        geometry shifted by the growth on the top and left.

        Raises
        ------
        InputError
            For a target point that is not a number.

        Example
        -------
        >>> place = synth.placement(synth.canvas_points(points))  # doctest: +SKIP
        >>> x0, y0, width, height = place.box  # doctest: +SKIP
        """
        m, arrays = self._model, self._arrays
        sides = self._sides(target)
        if not any(sides):
            return _reach.Placement(self.warp_map(target), m.box, sides, arrays.paste_alpha)
        grown, alpha, _ = arrays.reached(sides)
        shift = np.array(sides[:2], dtype=np.float64)
        src = piecewise_affine_map(grown, target + shift, m.reference + shift)
        return _reach.Placement(src, _reach.grown_box(m.box, sides), sides, alpha)

    def paste_box(self, target: np.ndarray) -> tuple[int, int, int, int]:
        """The frame box ``(x0, y0, width, height)`` the face for ``target`` is pasted into.

        Outside it the rendered frame is the neutral frame.  The model's box, or more
        where the target comes near its edge (:meth:`placement`, without the map).

        Example
        -------
        >>> x0, y0, width, height = synth.paste_box(synth.canvas_points(points))  # doctest: +SKIP
        """
        return _reach.grown_box(self._model.box, self._sides(target))

    def _sides(self, target: np.ndarray) -> tuple[int, int, int, int]:
        m = self._model
        if not np.isfinite(target).all():
            bad = int(np.flatnonzero(~np.isfinite(target).all(axis=-1))[0])
            raise InputError(f"target point {bad} is not a number: {target[bad]}")
        if self._settings.warp != "piecewise_affine":
            return (0, 0, 0, 0)
        return _reach.reach(target, self._arrays.clearance, m.canvas_shape, m.box, m.frame_size)

    def synthesize(
        self, points: np.ndarray, mode: Mode = "auto", times: dict[str, float] | None = None
    ) -> tuple[np.ndarray, Selection]:
        """Synthesize the face for frame control points.

        Warns :class:`~facedetail.errors.ClampWarning`, naming the regions,
        when the points lie outside what the prototypes span.

        Parameters
        ----------
        points : ndarray, shape (n_points, 2)
            Target control points, frame coordinates (any head pose).
        mode : str
            One of :data:`~facedetail.synthesis.MODES`.
        times : dict, optional
            If given, the seconds of every stage are added to it (``weights``,
            ``selection``, the canvas's and the render's stages): where a frame's
            time goes.

        Returns
        -------
        frame : ndarray, shape (frame H, frame W, 3), uint8
        selection : Selection
            The weights and choices used.

        Example
        -------
        >>> frame, selection = synth.synthesize(points, "auto")  # doctest: +SKIP
        """
        whole_face = self.whole_face(mode)  # an unknown mode fails here, before any work
        clock = _Clock(times)
        if np.ndim(points) != 2:  # canvas_points takes a drive's too; this is one frame's
            raise InputError(f"target points have shape {np.shape(points)}: one frame's is (n, 2)")
        target = self.canvas_points(points)
        weights, residual = self.weights(target, whole_face=whole_face)
        clock.tick("weights")
        span = check_span(residual, target)
        if span.clamped.any():
            warnings.warn(span.message(), ClampWarning, stacklevel=2)
        sel = self.select(self.mode_weights(weights, mode), mode)
        sel.residual = residual
        clock.tick("selection")
        canvas = self.canvas(sel, times=times)
        return self.render(canvas, target, times), sel
