"""Region masks at every band resolution (thesis 4.2.3's feathered regions).

The region map is one-hot on the tile grid, smoothed by a tent filter
``feather`` tiles wide (:func:`region_tile_masks`) and interpolated
bilinearly to every band's pixels (:func:`_band_grid`): a partition of unity
at every resolution.  :class:`_BandGrid` also keeps every tile's pixel window
at the band's resolution and the short list of regions whose mask reaches into
it (for the compiled blend by tile rows), and per pixel the short list of
regions that cover it (for the compiled gather).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..regions import tile_edges

__all__: list[str] = []

_TENT_EPS = 1e-9  # guards the division when the radius is near 0 (then only the centre tap)
MASK_FLOOR = 1e-7
"""Mask values below this are the bilinear interpolation's round-off: dropped (and the
rest renormalized), they keep the lists of covering regions short."""


def _tent(radius: float) -> np.ndarray:
    r = int(np.ceil(radius))
    x = np.arange(-r, r + 1, dtype=np.float64)
    k = np.clip(1.0 - np.abs(x) / (radius + _TENT_EPS), 0.0, None)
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
    tile_row: np.ndarray  # (h,) int32 the tile row of every pixel row
    tile_col: np.ndarray  # (w,) int32
    row_lo: np.ndarray  # (grid,) int64 every tile row's first pixel row (row_hi: past its last)
    row_hi: np.ndarray
    col_lo: np.ndarray  # (grid,) int64
    col_hi: np.ndarray
    tile_ptr: np.ndarray  # (grid * grid + 1,) int64 CSR of the regions reaching every tile
    tile_regions: np.ndarray  # int64


def _runs(owner: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``[lo, hi)`` of the pixels owned by each of ``n`` tiles (``owner`` is sorted)."""
    tiles = np.arange(n)
    lo = np.searchsorted(owner, tiles, side="left")
    hi = np.searchsorted(owner, tiles, side="right")
    return lo.astype(np.int64), hi.astype(np.int64)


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
    dense[dense < MASK_FLOOR] = 0.0
    dense /= dense.sum(axis=0, keepdims=True)
    dense = dense.astype(np.float32)
    k = int((dense > 0).sum(axis=0).max())
    order = np.argsort(-dense, axis=0, kind="stable")[:k]
    weight = np.take_along_axis(dense, order, axis=0)
    pos_y = (np.arange(shape[0]) + 0.5) * sy - 0.5
    pos_x = (np.arange(shape[1]) + 0.5) * sx - 0.5
    tile_row = np.clip(np.searchsorted(rows, pos_y + 0.5, side="right") - 1, 0, grid - 1)
    tile_col = np.clip(np.searchsorted(cols, pos_x + 0.5, side="right") - 1, 0, grid - 1)
    row_lo, row_hi = _runs(tile_row, grid)
    col_lo, col_hi = _runs(tile_col, grid)
    # Pixels of region r inside every tile, by an integral image of its support.
    inside = np.zeros((dense.shape[0], shape[0] + 1, shape[1] + 1), np.int32)
    inside[:, 1:, 1:] = (dense > 0).cumsum(axis=1).cumsum(axis=2)
    count = (
        inside[:, row_hi[:, None], col_hi[None, :]]
        - inside[:, row_lo[:, None], col_hi[None, :]]
        - inside[:, row_hi[:, None], col_lo[None, :]]
        + inside[:, row_lo[:, None], col_lo[None, :]]
    ).reshape(dense.shape[0], grid * grid)
    tile, region = np.nonzero(count.T > 0)  # sorted by tile
    tile_ptr = np.zeros(grid * grid + 1, np.int64)
    np.cumsum(np.bincount(tile, minlength=grid * grid), out=tile_ptr[1:])
    return _BandGrid(
        dense,
        order.astype(np.int32),
        weight.astype(np.float32),
        tile_row.astype(np.int32),
        tile_col.astype(np.int32),
        row_lo,
        row_hi,
        col_lo,
        col_hi,
        tile_ptr,
        region.astype(np.int64),
    )
