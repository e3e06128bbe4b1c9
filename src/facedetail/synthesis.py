"""Online synthesis (thesis 4.2.2-4.3): a face from new control points.

Given target control points, each region R gets blending weights by eq 12
(least squares on the region's control points, on the simplex).  The image
is then built in the pyramid domain, in the reference geometry:

* the lowest band L3 and the colour (Cr, Cb, kept at half resolution like
  the 4:2:0 video they come from) are blended per region with the weights
  (eq 9);
* each high band is, per region, according to the mode:

  ``blend``/``regional_blend``
      blended like L3 (classic blend shape; ``blend`` uses one weight vector
      for the whole face, ``regional_blend`` the per-region weights);
  ``enhance``
      taken from the region's largest-weight prototype (4.2.4);
  ``stats``
      per tile k, taken from the prototype whose σ(P_i^f, k) is closest to
      Σ_i w_i σ(P_i^f, k) (eq 10-11);
  ``auto``
      ``enhance`` in regions where one prototype dominates (largest weight
      at least ``auto_threshold``), ``stats`` where the weights are spread
      (the thesis's rule of thumb, 4.2.4);
  ``matched`` (ours)
      blended like ``regional_blend``, then every tile of every high band
      scaled to eq 10's target Σ (see :meth:`Synthesizer.match_sigma`);
  ``nearest``
      every band of the whole face from the largest-weight prototype of the
      whole-face weights (a baseline).

Regions are joined by feathered masks applied band by band at each band's
resolution: the region map is one-hot on the tile grid, smoothed by a tent
filter ``feather`` tiles wide and interpolated bilinearly to every band's
pixels (a partition of unity at every resolution).  Within a region a
``stats`` band switches prototype at tile borders (nearest tile).  The bands
are collapsed, the face (feathered by the face mask) laid over the aligned
neutral, and the canvas warped once (bicubic) from the reference geometry to
the target geometry and pasted into the neutral frame: the result shows the
expression in the neutral's head position.

Two implementations compute the same image: :func:`synthesize_bands_reference`
(plain numpy, region by region) and :meth:`Synthesizer.canvas` (precomputed
sparse masks, a compiled gather, high bands of ``enhance`` regions
pre-collapsed per region and prototype); the tests hold them equal.
"""

from __future__ import annotations

import warnings
from collections import OrderedDict
from dataclasses import dataclass, field

import cv2
import numba
import numpy as np
from scipy import ndimage

from ._beier_neely import field_map
from .actor import ActorModel
from .alignment import (
    _YCC_TO_RGB,
    apply_affine,
    border_lines,
    warp_lines,
    ycc_to_rgb,
)
from .errors import ClampWarning
from .regions import tile_edges
from .statistics import tile_sigma

__all__ = [
    "MODES",
    "ClampWarning",
    "Selection",
    "Synthesizer",
    "simplex_least_squares",
    "synthesize_bands_reference",
]

MODES = ("enhance", "stats", "auto", "matched", "regional_blend", "blend", "nearest")


def simplex_least_squares(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``argmin ||a w - b||²`` subject to ``sum(w) = 1, w >= 0`` (eq 12).

    Parameters
    ----------
    a : ndarray, shape (m, n)
        Columns are the prototypes' control-point vectors.
    b : ndarray, shape (m,)
        The target's control-point vector.

    Returns
    -------
    ndarray, shape (n,)
        The weights (a tiny ridge, 1e-9 of the mean diagonal, makes the
        problem strictly convex so that the solution is unique).
    """
    from qpsolvers import solve_qp

    n = a.shape[1]
    # On the simplex, a constant shift of every column and of b changes nothing: centring
    # on the mean column keeps the problem well scaled (pixel differences, not positions).
    centre = a.mean(axis=1)
    a = a - centre[:, None]
    b = b - centre
    p = a.T @ a
    p += np.eye(n) * (1e-9 * max(np.trace(p) / n, 1e-12))
    q = -a.T @ b
    w = solve_qp(p, q, G=-np.eye(n), h=np.zeros(n), A=np.ones((1, n)), b=np.ones(1), solver="daqp")
    if w is None:  # pragma: no cover - daqp solves every feasible QP of this form
        raise RuntimeError("the weight QP has no solution")
    w = np.clip(w, 0.0, None)
    return w / w.sum()


@dataclass
class Selection:
    """Per-region choice of the high bands.

    Attributes
    ----------
    weights : ndarray, shape (R, n)
        Blending weights of every region.
    modes : list of str
        Per region: ``"blend"``, ``"enhance"``, ``"stats"`` or ``"matched"``.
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


def _tent(radius: float) -> np.ndarray:
    r = int(np.ceil(radius))
    x = np.arange(-r, r + 1, dtype=np.float64)
    k = np.clip(1.0 - np.abs(x) / (radius + 1e-9), 0.0, None)
    return k / k.sum()


def _bilinear_matrix(n_out: int, centres: np.ndarray, scale: float) -> np.ndarray:
    """Rows interpolate values at ``centres`` (canvas px) to band pixel centres."""
    pos = (np.arange(n_out) + 0.5) * scale - 0.5
    idx = np.clip(np.searchsorted(centres, pos, side="right") - 1, 0, centres.size - 2)
    t = np.clip((pos - centres[idx]) / (centres[idx + 1] - centres[idx]), 0.0, 1.0)
    m = np.zeros((n_out, centres.size))
    rows = np.arange(n_out)
    m[rows, idx] = 1.0 - t
    m[rows, idx + 1] += t
    return m


def region_tile_masks(labels: np.ndarray, feather: float) -> np.ndarray:
    """Feathered one-hot region masks on the tile grid, a partition of unity.

    Tiles outside the face take the region of the nearest face tile.
    """
    face = labels >= 0
    _, (iy, ix) = ndimage.distance_transform_edt(~face, return_indices=True)
    full = labels[iy, ix]
    n = int(labels.max()) + 1
    onehot = np.stack([(full == r).astype(np.float64) for r in range(n)])
    if feather > 0:
        k = _tent(feather)
        onehot = ndimage.convolve1d(onehot, k, axis=1, mode="nearest")
        onehot = ndimage.convolve1d(onehot, k, axis=2, mode="nearest")
    return onehot / onehot.sum(axis=0, keepdims=True)


@dataclass
class _BandGrid:
    """Region masks and tile lookup at one band resolution."""

    dense: np.ndarray  # (R, h, w) float32 region masks
    index: np.ndarray  # (K, h, w) int32 regions covering each pixel
    weight: np.ndarray  # (K, h, w) float32 their masks (0 past the last)
    tile_row: np.ndarray  # (h,) int32
    tile_col: np.ndarray  # (w,) int32


def _band_grid(
    tile_masks: np.ndarray, canvas: tuple[int, int], shape: tuple[int, int], grid: int
) -> _BandGrid:
    rows, cols = tile_edges(canvas, grid)
    cy = (rows[:-1] + rows[1:]) / 2.0 - 0.5
    cx = (cols[:-1] + cols[1:]) / 2.0 - 0.5
    sy, sx = canvas[0] / shape[0], canvas[1] / shape[1]
    my = _bilinear_matrix(shape[0], cy, sy)
    mx = _bilinear_matrix(shape[1], cx, sx)
    dense = np.matmul(np.matmul(my, tile_masks), mx.T)  # (R, h, w)
    dense[dense < 1e-7] = 0.0
    dense /= dense.sum(axis=0, keepdims=True)
    dense = dense.astype(np.float32)
    count = (dense > 0).sum(axis=0)
    k = int(count.max())
    order = np.argsort(-dense, axis=0, kind="stable")[:k]
    weight = np.take_along_axis(dense, order, axis=0)
    pos_y = (np.arange(shape[0]) + 0.5) * sy - 0.5
    pos_x = (np.arange(shape[1]) + 0.5) * sx - 0.5
    tile_row = np.clip(np.searchsorted(rows, pos_y + 0.5, side="right") - 1, 0, grid - 1)
    tile_col = np.clip(np.searchsorted(cols, pos_x + 0.5, side="right") - 1, 0, grid - 1)
    return _BandGrid(
        dense,
        order.astype(np.int32),
        weight.astype(np.float32),
        tile_row.astype(np.int32),
        tile_col.astype(np.int32),
    )


@numba.njit(parallel=True, cache=True)
def _gather_bands_kernel(
    stacks, groups, index, weight, tile_row, tile_col, first, second, fade, skip, out
):  # pragma: no cover - compiled
    """Selected high bands of one resolution: Σ_j mask_j · band[first], cross-faded.

    For every pixel, the regions covering it (``index``, ``weight``) each give
    the value of the prototype their selection names for the pixel's tile.
    """
    n_bands = stacks.shape[0]
    k_max, h, w = index.shape
    for y in numba.prange(h):
        ty = tile_row[y]
        for x in range(w):
            tx = tile_col[x]
            for b in range(n_bands):
                out[b, y, x] = 0.0
            for j in range(k_max):
                wgt = weight[j, y, x]
                if wgt == 0.0:
                    break
                r = index[j, y, x]
                if skip[r]:
                    continue
                for b in range(n_bands):
                    q = groups[b]
                    v = stacks[b, first[q, r, ty, tx], y, x]
                    a = fade[q, r, ty, tx]
                    if a > 0.0:
                        v = (1.0 - a) * v + a * stacks[b, second[q, r, ty, tx], y, x]
                    out[b, y, x] += wgt * v


@numba.njit(parallel=True, cache=True)
def _blend_kernel(stack, index, weight, region_weights, skip, out):  # pragma: no cover
    k_max, h, w = index.shape
    n = stack.shape[0]
    for y in numba.prange(h):
        for x in range(w):
            acc = 0.0
            for j in range(k_max):
                wgt = weight[j, y, x]
                if wgt == 0.0:
                    break
                r = index[j, y, x]
                if skip[r]:
                    continue
                for i in range(n):
                    c = region_weights[r, i]
                    if c != 0.0:
                        acc += wgt * c * stack[i, y, x]
            out[y, x] = acc


@numba.njit(parallel=True, cache=True)
def _stats_kernel(weights, sigma, regions, tiles, group_of_band, out):  # pragma: no cover
    """Eq 10-11 for every (region, tile) entry; one choice per group of bands."""
    _, n, n_bands = sigma.shape
    n_groups = out.shape[0]
    for e in numba.prange(regions.shape[0]):
        target = np.empty(n_bands)
        cost = np.empty((n_groups, n))
        r = regions[e]
        t = tiles[e]
        for f in range(n_bands):
            acc = 0.0
            for i in range(n):
                acc += weights[r, i] * sigma[t, i, f]
            target[f] = acc
        cost[:, :] = 0.0
        for i in range(n):
            for f in range(n_bands):
                cost[group_of_band[f], i] += abs(target[f] - sigma[t, i, f])
        for q in range(n_groups):
            out[q, r, t] = np.argmin(cost[q])


@numba.njit(parallel=True, cache=True)
def _compose_kernel(ycc, matrix, alpha, neutral, out):  # pragma: no cover - compiled
    """out = alpha * rgb(ycc) + (1 - alpha) * neutral, clipped to 0..1."""
    h, w, _ = ycc.shape
    for y in numba.prange(h):
        for x in range(w):
            a = alpha[y, x]
            l0 = ycc[y, x, 0]
            l1 = ycc[y, x, 1] - 0.5
            l2 = ycc[y, x, 2] - 0.5
            for c in range(3):
                v = matrix[c, 0] * l0 + matrix[c, 1] * l1 + matrix[c, 2] * l2
                v = min(max(v, 0.0), 1.0)
                out[y, x, c] = a * v + (1.0 - a) * neutral[y, x, c]


@numba.njit(parallel=True, cache=True)
def _paste_kernel(box, alpha, frame):  # pragma: no cover - compiled
    """frame = alpha * box + (1 - alpha) * frame, in place, uint8."""
    h, w, _ = box.shape
    for y in numba.prange(h):
        for x in range(w):
            a = alpha[y, x]
            for c in range(3):
                v = a * box[y, x, c] * 255.0 + (1.0 - a) * frame[y, x, c] + 0.5
                frame[y, x, c] = np.uint8(min(max(v, 0.0), 255.0))


class Synthesizer:
    """Synthesis operator for one actor model (all weight-independent work done once).

    Parameters
    ----------
    model : ActorModel
    feather : float
        Width, in tiles, of the tent that feathers region masks.
    auto_threshold : float
        ``auto`` mode uses ``enhance`` in a region whose largest weight is at
        least this, ``stats`` elsewhere.
    min_points : int, optional
        A region with fewer moving control points (inside it or on its
        boundary) borrows the nearest ones up to this count.  By default
        ``ceil((n - 1) / 2)`` for n prototypes (at least 4): eq 12 then has at
        least as many equations (two per point) as free weights, so a
        region's weights are determined by its points rather than left to
        the solver among many that fit equally well.
    warp_step : int
        The target warp's field is evaluated every ``warp_step`` pixels and
        interpolated (1 = exact; the default 3 keeps it within about 0.6 px on the
        face and costs a seventh of the exact field).
    interpolation : {"bicubic", "lanczos", "bilinear"}
        Kernel of the final resampling.
    stats_group : {"tile", "level", "band"}
        Which bands of a tile ``stats`` chooses together, matching the sum of
        their |Σ - σ| (eq 10-11): all high bands (default), the four
        orientations of a pyramid level, or each band alone (the thesis read
        literally).  Bands of one tile taken from different prototypes are not the
        bands of any one image; the overcomplete pyramid then cancels their
        disagreement on collapse, which loses detail much as blending does.
    cache_mb : float
        Memory for pre-collapsed ``enhance`` regions (exact full-canvas
        images of one prototype's high bands under one region's masks).
    max_gain : float
        Largest amplification ``matched`` applies to a tile's blended band.
    """

    def __init__(
        self,
        model: ActorModel,
        feather: float = 1.5,
        auto_threshold: float = 0.6,
        min_points: int | None = None,
        warp_step: int = 3,
        interpolation: str = "bicubic",
        stats_group: str = "tile",
        cache_mb: float = 128.0,
        max_gain: float = 4.0,
    ) -> None:
        if stats_group not in ("level", "band", "tile"):
            raise ValueError(f"stats_group must be 'level', 'band' or 'tile', got {stats_group!r}")
        self.model = model
        self.stats_group = stats_group
        self.feather = feather
        self.auto_threshold = auto_threshold
        self.warp_step = warp_step
        self.interpolation = {
            "bicubic": cv2.INTER_CUBIC,
            "lanczos": cv2.INTER_LANCZOS4,
            "bilinear": cv2.INTER_LINEAR,
        }[interpolation]
        self.pyramid = model.pyramid()
        canvas = model.canvas_shape
        n = model.n_prototypes
        bands = [self.pyramid.decompose(model.images[i, ..., 0]) for i in range(n)]
        self.stacks = [
            np.ascontiguousarray(np.stack([b[f] for b in bands]), dtype=np.float32)
            for f in range(self.pyramid.n_bands)
        ]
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
        self.bands_by_shape: dict[tuple[int, int], np.ndarray] = {}
        for f, shape in enumerate(self.pyramid.band_shapes[:-1]):
            self.bands_by_shape.setdefault(shape, [])
            self.bands_by_shape[shape].append(f)
        self.bands_by_shape = {k: np.array(v) for k, v in self.bands_by_shape.items()}
        self.stacks_by_shape = {
            k: np.ascontiguousarray(np.stack([self.stacks[f] for f in v]))
            for k, v in self.bands_by_shape.items()
        }
        for shape, members in self.bands_by_shape.items():  # views: no second copy
            for k, f in enumerate(members):
                self.stacks[f] = self.stacks_by_shape[shape][k]
        self.tile_masks = region_tile_masks(model.regions, feather)
        grid = model.config.grid
        shapes = {*self.pyramid.band_shapes, self.chroma.shape[2:]}
        self.grids = {s: _band_grid(self.tile_masks, canvas, s, grid) for s in shapes}
        if min_points is None:
            min_points = max(4, -(-(n - 1) // 2))
        self.min_points = min_points
        self.point_sets = self._region_points(min_points)
        # Tiles where a region's mask reaches (bilinear interpolation reaches one tile on).
        self.support = [
            np.flatnonzero(ndimage.binary_dilation(t > 0).ravel()) for t in self.tile_masks
        ]
        self.n_regions = model.n_regions
        self.n_high = self.pyramid.n_bands - 1
        bands = np.arange(self.n_high)
        self.group_of_band = {"band": bands, "level": bands // 4, "tile": np.zeros_like(bands)}[
            stats_group
        ].astype(np.int64)
        self._sigma = np.ascontiguousarray(  # (tiles, prototypes, bands): one tile contiguous
            model.sigma.reshape(model.n_prototypes, self.n_high, -1).transpose(2, 0, 1),
            dtype=np.float64,
        )
        # 1 on the face mask, fading to 0 just outside it.
        blur = max(1.0, 0.012 * max(canvas))
        alpha = cv2.GaussianBlur(model.face_mask.astype(np.float32), (0, 0), blur)
        self.face_alpha = np.clip(2.0 * alpha, 0.0, 1.0).astype(np.float32)
        # 0 at the canvas border, 1 a few pixels in: the pasted box has no seam.
        ramp = max(2, round(0.02 * min(canvas)))
        ey = np.minimum(np.arange(canvas[0]), np.arange(canvas[0])[::-1])
        ex = np.minimum(np.arange(canvas[1]), np.arange(canvas[1])[::-1])
        edge = np.minimum.outer(ey, ex).astype(np.float32)
        self.paste_alpha = np.clip(edge / ramp, 0.0, 1.0)
        self.neutral_rgb = np.ascontiguousarray(np.clip(ycc_to_rgb(model.images[0]), 0, 1))
        self.border = border_lines(canvas)
        self._reference_lines = warp_lines(model.segments, model.reference, self.border)
        self.cache_mb = cache_mb
        self.max_gain = max_gain
        self._enhance_cache: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()

    # ----------------------------------------------------------------- geometry
    def canvas_points(self, points: np.ndarray) -> np.ndarray:
        """Frame control points to extended canvas points in the neutral's head position.

        Parameters
        ----------
        points : ndarray, shape (n_points, 2)

        Returns
        -------
        ndarray, shape (n_extended, 2)
        """
        m = self.model
        points = np.asarray(points, dtype=np.float64)
        if points.shape != (m.scheme.n_points, 2):
            raise ValueError(
                f"target has {points.shape[0] if points.ndim == 2 else '?'} "
                f"control points, the model {m.scheme.n_points}"
            )
        if not np.isfinite(points).all():
            bad = int(np.flatnonzero(~np.isfinite(points).all(axis=1))[0])
            raise ValueError(f"target control point {bad} is not a number")
        ext = m.scheme.extend(points)
        return apply_affine(m.pose_similarity(points), ext) - np.array(m.box[:2], dtype=np.float64)

    def _region_points(self, min_points: int) -> list[np.ndarray]:
        """Control points of every region: inside it or on its boundary (eq 8, 12).

        Only points that move across the prototypes (by 0.05 px or more) tell
        prototypes apart; a region with fewer than ``min_points`` of them
        borrows the nearest ones.
        """
        m = self.model
        n = m.scheme.n_points
        ref = m.reference[:n]
        spread = m.canvas_points[:, :n].std(axis=0).max(axis=1)
        informative = spread >= 0.05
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

    # ------------------------------------------------------------------ weights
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
        protos = self.model.canvas_points
        sets = [np.arange(self.model.scheme.n_points)] if whole_face else self.point_sets
        out, res = [], []
        for idx in sets:
            a = protos[:, idx].reshape(len(protos), -1).T
            b = target[idx].ravel()
            w = simplex_least_squares(a, b)
            out.append(w)
            res.append(float(np.sqrt(((a @ w - b) ** 2).reshape(-1, 2).sum(1).mean())))
        if whole_face:
            return np.repeat(np.array(out), self.model.n_regions, 0), np.repeat(
                res, self.model.n_regions
            )
        return np.array(out), np.array(res)

    def check_span(self, residual: np.ndarray, target: np.ndarray) -> None:
        """Warn (:class:`ClampWarning`) when the blend misses the target by much."""
        scale = np.sqrt(((target - target.mean(0)) ** 2).sum(1).mean())
        worst = float(residual.max())
        if worst > 0.05 * scale:
            warnings.warn(
                f"target points lie outside what the prototypes span: the weights were "
                f"clamped to the simplex (blend misses them by {worst:.1f} px RMS in the "
                f"worst region, {100 * worst / scale:.0f}% of the face size)",
                ClampWarning,
                stacklevel=3,
            )

    # ---------------------------------------------------------------- selection
    def select(self, weights: np.ndarray, mode: str) -> Selection:
        """Choose, per region, band and tile, the prototype of the high bands.

        Parameters
        ----------
        weights : ndarray, shape (R, n)
        mode : str
            One of :data:`MODES`.

        Returns
        -------
        Selection
        """
        if mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
        n_r, g = self.n_regions, self.model.config.grid
        top = weights.argmax(axis=1)
        if mode in ("regional_blend", "blend"):
            modes = ["blend"] * n_r
        elif mode == "matched":
            modes = ["matched"] * n_r
        elif mode == "auto":
            modes = [
                "enhance" if weights[r, top[r]] >= self.auto_threshold else "stats"
                for r in range(n_r)
            ]
        elif mode == "stats":
            modes = ["stats"] * n_r
        else:
            modes = ["enhance"] * n_r
        groups = self.group_of_band
        n_groups = int(groups.max()) + 1
        first = np.empty((n_groups, n_r, g * g), dtype=np.int32)
        first[:] = top[None, :, None]
        stats = [r for r in range(n_r) if modes[r] == "stats"]
        if stats:
            regions = np.concatenate([np.full(self.support[r].size, r) for r in stats])
            tiles = np.concatenate([self.support[r] for r in stats])
            _stats_kernel(
                weights.astype(np.float64),
                self._sigma,
                regions.astype(np.int64),
                tiles.astype(np.int64),
                groups,
                first,
            )
        first = first.reshape(n_groups, n_r, g, g)
        fade = np.zeros(first.shape, dtype=np.float32)
        return Selection(weights, modes, groups, first, first.copy(), fade)

    # ---------------------------------------------------------------- synthesis
    def _enhanced(self, region: int, proto: int) -> np.ndarray:
        """High bands of one prototype under one region's masks, collapsed.

        Kept in a least-recently-used cache of at most ``cache_mb`` megabytes:
        consecutive frames of an animation mostly reuse their choices.
        """
        key = (region, proto)
        cache = self._enhance_cache
        if key in cache:
            cache.move_to_end(key)
            return cache[key]
        bands: list[np.ndarray | None] = [
            self.stacks[f][proto] * self.grids[s].dense[region]
            for f, s in enumerate(self.pyramid.band_shapes[:-1])
        ]
        bands.append(None)
        img = self.pyramid.collapse(bands)
        cache[key] = img
        while len(cache) * img.nbytes > self.cache_mb * 1e6 and len(cache) > 1:
            cache.popitem(last=False)
        return img

    def canvas(self, selection: Selection, precollapse: bool = True) -> np.ndarray:
        """The synthesized face (Y, Cr, Cb) in the reference geometry: the fast path.

        Parameters
        ----------
        selection : Selection
        precollapse : bool
            Use (and fill) the cache of pre-collapsed ``enhance`` regions.

        Returns
        -------
        ndarray, shape (H, W, 3), float32
        """
        pyr = self.pyramid
        w = selection.weights.astype(np.float64)
        enhance = np.array([m == "enhance" for m in selection.modes])
        first = selection.first
        uniform = (first == first[:1, :, :1, :1]).all(axis=(0, 2, 3))
        static = enhance & uniform & (selection.fade.max(axis=(0, 2, 3)) == 0)
        skip = static if precollapse else np.zeros_like(static)
        blend = np.array([m in ("blend", "matched") for m in selection.modes])
        bands: list[np.ndarray | None] = [None] * pyr.n_bands
        lowest = pyr.band_shapes[-1]
        low = np.empty(lowest, np.float32)
        _blend_kernel(
            self.stacks[-1],
            self.grids[lowest].index,
            self.grids[lowest].weight,
            w,
            np.zeros(self.n_regions, np.bool_),
            low,
        )
        bands[-1] = low
        if not skip.all():
            for shape, members in self.bands_by_shape.items():
                grid = self.grids[shape]
                out = np.empty((len(members), *shape), np.float32)
                _gather_bands_kernel(
                    self.stacks_by_shape[shape],
                    selection.group_of_band[members],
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
                    extra = np.empty(shape, np.float32)
                    for k, f in enumerate(members):
                        _blend_kernel(self.stacks[f], grid.index, grid.weight, w, ~blend, extra)
                        out[k] += extra
                for k, f in enumerate(members):
                    bands[f] = out[k]
        if "matched" in selection.modes:
            bands = self.match_sigma(bands, selection)
        y = pyr.collapse(bands)
        for r in np.flatnonzero(skip):
            y += self._enhanced(int(r), int(selection.first[0, r, 0, 0]))
        chroma = self._chroma(w)
        return np.dstack([y, chroma[0], chroma[1]]).astype(np.float32)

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
        grid = self.model.config.grid
        canvas = self.model.canvas_shape
        regional = np.einsum("rgk,rn->ngk", self.tile_masks, selection.weights)
        target = np.einsum("ngk,nfgk->fgk", regional, self.model.sigma)
        current = tile_sigma([b for b in bands[:-1]], canvas, grid)
        gain = np.clip(target / np.maximum(current, 1e-9), 1.0, self.max_gain).astype(np.float32)
        out = []
        for f, band in enumerate(bands[:-1]):
            g = cv2.resize(gain[f], (band.shape[1], band.shape[0]), interpolation=cv2.INTER_LINEAR)
            out.append((band * g).astype(band.dtype))
        return [*out, bands[-1]]

    def _chroma(self, weights: np.ndarray) -> np.ndarray:
        h, w = self.model.canvas_shape
        grid = self.grids[self.chroma.shape[2:]]
        out = []
        for c in range(2):
            half = np.empty(self.chroma.shape[2:], np.float32)
            _blend_kernel(
                self.chroma[c],
                grid.index,
                grid.weight,
                weights,
                np.zeros(self.n_regions, np.bool_),
                half,
            )
            out.append(cv2.resize(half, (w, h), interpolation=cv2.INTER_LINEAR))
        return out

    def render(self, canvas: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Warp a synthesized canvas onto the target geometry and paste it into the frame.

        Parameters
        ----------
        canvas : ndarray, shape (H, W, 3)
            Y, Cr, Cb in the reference geometry (:meth:`canvas`).
        target : ndarray, shape (n_extended, 2)
            Target points, canvas coordinates.

        Returns
        -------
        ndarray, shape (frame H, frame W, 3), uint8
            The neutral frame with the synthesized face, RGB.
        """
        m = self.model
        rgb = np.empty(canvas.shape, np.float32)
        _compose_kernel(
            np.ascontiguousarray(canvas, dtype=np.float32),
            _YCC_TO_RGB,
            self.face_alpha,
            self.neutral_rgb,
            rgb,
        )
        src = field_map(
            warp_lines(m.segments, target, self.border),
            self._reference_lines,
            m.canvas_shape,
            *m.config.warp,
            step=self.warp_step,
        )
        warped = cv2.remap(
            rgb, src[..., 0], src[..., 1], self.interpolation, borderMode=cv2.BORDER_REPLICATE
        )
        frame = m.neutral_frame.copy()
        x0, y0, bw, bh = m.box
        _paste_kernel(warped, self.paste_alpha, frame[y0 : y0 + bh, x0 : x0 + bw])
        return frame

    def synthesize(self, points: np.ndarray, mode: str = "auto") -> tuple[np.ndarray, Selection]:
        """Synthesize the face for frame control points.

        Parameters
        ----------
        points : ndarray, shape (n_points, 2)
            Target control points, frame coordinates (any head pose).
        mode : str
            One of :data:`MODES`.

        Returns
        -------
        frame : ndarray, shape (frame H, frame W, 3), uint8
        selection : Selection
            The weights and choices used.
        """
        target = self.canvas_points(points)
        weights, residual = self.weights(target, whole_face=self.whole_face(mode))
        self.check_span(residual, target)
        sel = self.select(self.mode_weights(weights, mode), self.selection_mode(mode))
        sel.residual = residual
        return self.render(self.canvas(sel), target), sel

    @staticmethod
    def whole_face(mode: str) -> bool:
        """Whether a mode uses one weight vector for the whole face (``blend``, ``nearest``)."""
        return mode in ("blend", "nearest")

    @staticmethod
    def mode_weights(weights: np.ndarray, mode: str) -> np.ndarray:
        """``nearest`` uses its largest-weight prototype whole (weight 1); others as solved."""
        if mode != "nearest":
            return weights
        onehot = np.zeros_like(weights)
        onehot[np.arange(len(weights)), weights.argmax(axis=1)] = 1.0
        return onehot

    @staticmethod
    def selection_mode(mode: str) -> str:
        """The high-band rule of a mode (``nearest`` is ``enhance`` of one-hot weights)."""
        return "enhance" if mode == "nearest" else mode


def synthesize_bands_reference(synth: Synthesizer, selection: Selection) -> list[np.ndarray]:
    """The synthesized bands by the definition, region by region, in plain numpy.

    Every band f is ``Σ_R M_R^f ⊙ X_R^f`` with ``M_R^f`` the region's feathered
    mask at the band's resolution and ``X_R^f`` the region's band: the
    weighted average of the prototypes' bands (blend, and always for L3), or
    per tile the chosen prototype's band (cross-faded where ``fade > 0``).

    Returns
    -------
    list of ndarray
        Bands in the pyramid's order (collapse them for the image).
    """
    pyr = synth.pyramid
    w = selection.weights
    out = []
    for f, shape in enumerate(pyr.band_shapes):
        grid = synth.grids[shape]
        stack = synth.stacks[f].astype(np.float64)
        band = np.zeros(shape)
        for r in range(synth.n_regions):
            mask = grid.dense[r].astype(np.float64)
            if f == pyr.n_bands - 1 or selection.modes[r] in ("blend", "matched"):
                x = np.tensordot(w[r], stack, axes=1)
            else:
                rows, cols = grid.tile_row[:, None], grid.tile_col[None, :]
                q = selection.group_of_band[f]
                a = selection.first[q, r][rows, cols]
                b = selection.second[q, r][rows, cols]
                t = selection.fade[q, r][rows, cols].astype(np.float64)
                xa = np.take_along_axis(stack, a[None], 0)[0]
                xb = np.take_along_axis(stack, b[None], 0)[0]
                x = np.where(t > 0, (1 - t) * xa + t * xb, xa)
            band += mask * x
        out.append(band)
    if "matched" in selection.modes:
        out = synth.match_sigma(out, selection)
    return out
