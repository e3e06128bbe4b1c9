"""Tile statistics of the high bands (thesis 4.2.3): σ(P_i^f, k)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .regions import tile_edges

__all__ = ["band_tile_windows", "tile_sigma"]


def band_tile_windows(
    canvas: tuple[int, int], band_shape: tuple[int, int], grid: int, min_size: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel windows of every tile in a band of a coarser resolution.

    A tile covers the band pixels whose centres fall inside it; where that is
    fewer than ``min_size`` pixels across (coarse bands of small canvases),
    the window is widened about the tile's centre to ``min_size``.

    Returns
    -------
    rows, cols : ndarray of int, shape (grid, 2)
        ``[start, stop)`` of every tile row / column in band pixels.
    """
    out = []
    for edges, size, n in zip(tile_edges(canvas, grid), canvas, band_shape, strict=True):
        scale = size / n
        lo = np.round(edges[:-1] / scale).astype(int)
        hi = np.round(edges[1:] / scale).astype(int)
        narrow = hi - lo < min_size
        centre = (edges[:-1] + edges[1:]) / 2.0 / scale
        lo = np.where(narrow, np.round(centre - min_size / 2.0).astype(int), lo)
        lo = np.clip(lo, 0, n - min_size)
        hi = np.where(narrow, lo + min_size, hi)
        out.append(np.stack([lo, hi], axis=1))
    return out[0], out[1]


def _window_sums(image: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    integral = np.zeros((image.shape[0] + 1, image.shape[1] + 1))
    integral[1:, 1:] = np.cumsum(np.cumsum(image, axis=0), axis=1)
    r0, r1 = rows[:, 0][:, None], rows[:, 1][:, None]
    c0, c1 = cols[:, 0][None, :], cols[:, 1][None, :]
    return integral[r1, c1] - integral[r0, c1] - integral[r1, c0] + integral[r0, c0]


def tile_sigma(bands: Sequence[np.ndarray], canvas: tuple[int, int], grid: int) -> np.ndarray:
    """Standard deviation of every band within every tile.

    Parameters
    ----------
    bands : sequence of ndarray
        Bands of one image (any resolutions, e.g. the high bands of a pyramid).
    canvas : tuple of int
        ``(height, width)`` of the image the bands came from.
    grid : int
        Tiles per side.

    Returns
    -------
    ndarray, shape (len(bands), grid, grid), float32
    """
    out = np.empty((len(bands), grid, grid), dtype=np.float32)
    for f, band in enumerate(bands):
        rows, cols = band_tile_windows(canvas, band.shape, grid)
        band = np.asarray(band, dtype=np.float64)
        area = (rows[:, 1] - rows[:, 0])[:, None] * (cols[:, 1] - cols[:, 0])[None, :]
        mean = _window_sums(band, rows, cols) / area
        sq = _window_sums(band * band, rows, cols) / area
        out[f] = np.sqrt(np.maximum(sq - mean * mean, 0.0))
    return out
