"""Region stage (thesis 3.2-3.3, 5.2): face regions that move together.

The canvas is cut into a ``grid`` x ``grid`` array of tiles (64 x 64 in the
thesis).  A tile's motion in prototype t is the mean displacement of its
pixels.  Eq 1 (Pearson correlation across the prototypes) is computed between
every pair of face tiles.  Displacements are 2-D while the thesis speaks of a
scalar motion; the default, ``"stacked"``, correlates the series
``(dx_1..dx_n, dy_1..dy_n)`` with each component centred on its own mean, so
two tiles correlate when they move the same way in both directions.
``"x"``, ``"y"`` use one component and ``"mean"`` averages the two
components' correlations.  A tile that does not move (zero variance) has
correlation 0 with every other tile and 1 with itself, never NaN.

Eq 3 turns correlations into weights ``w_ij = exp(-|1 - corr_ij|)``.  The
normalized cut (eq 4, Shi & Malik) is relaxed to the leading eigenvectors of
``D^-1/2 W D^-1/2`` (``scipy.sparse.linalg.eigsh``; the generalized problem's
eigenvectors are ``y = D^-1/2 v``).  The K-way partition is k-means on the
rows of the first K eigenvectors, normalized to unit length (Ng, Jordan &
Weiss).  For every candidate K, spatially isolated pieces of a region are
merged into the neighbouring region they share most border with (5.2), and
eq 5, ``k1 K + k2 (1 - cor)``, scores the result, ``cor`` being the mean over
face tiles of a tile's mean correlation with the other tiles of its region
(the quantity of Figure 15).  The K with the lowest score wins.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse.linalg import eigsh

__all__ = [
    "CORRELATION_MODES",
    "RegionResult",
    "face_tiles",
    "merge_isolated",
    "ncut_embedding",
    "segment_regions",
    "tile_correlation",
    "tile_edges",
    "tile_means",
    "within_correlation",
]

CORRELATION_MODES = ("stacked", "x", "y", "mean")


def tile_edges(shape: tuple[int, int], grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column edges of a ``grid`` x ``grid`` tiling of an image.

    Returns
    -------
    rows, cols : ndarray of int, shape (grid + 1,)
    """
    h, w = shape
    if min(h, w) < grid:
        raise ValueError(f"a {w}x{h} canvas is too small for a {grid}x{grid} tile grid")
    return (
        np.linspace(0, h, grid + 1).round().astype(int),
        np.linspace(0, w, grid + 1).round().astype(int),
    )


def tile_means(field: np.ndarray, grid: int) -> np.ndarray:
    """Mean of ``field`` over every tile.

    Parameters
    ----------
    field : ndarray, shape (..., H, W, C)
    grid : int

    Returns
    -------
    ndarray, shape (..., grid, grid, C)
    """
    rows, cols = tile_edges(field.shape[-3:-1], grid)
    sums = np.add.reduceat(
        np.add.reduceat(field.astype(np.float64), rows[:-1], axis=-3), cols[:-1], axis=-2
    )
    area = np.diff(rows)[:, None] * np.diff(cols)[None, :]
    return sums / area[..., None]


def face_tiles(mask: np.ndarray, grid: int, min_fraction: float = 0.5) -> np.ndarray:
    """Tiles with at least ``min_fraction`` of their pixels inside ``mask``."""
    return tile_means(mask[..., None].astype(np.float64), grid)[..., 0] >= min_fraction


def _pearson(series: np.ndarray) -> np.ndarray:
    """Correlation of the rows of centred ``series`` (T, D); static rows give 0."""
    norms = np.linalg.norm(series, axis=1)
    moving = norms > 1e-9 * max(norms.max(), 1e-30)
    unit = np.zeros_like(series)
    unit[moving] = series[moving] / norms[moving, None]
    corr = np.clip(unit @ unit.T, -1.0, 1.0)
    np.fill_diagonal(corr, 1.0)
    return corr


def tile_correlation(motion: np.ndarray, mode: str = "stacked") -> np.ndarray:
    """Eq 1 between every pair of tiles.

    Parameters
    ----------
    motion : ndarray, shape (T, n, 2)
        Motion ``(dx, dy)`` of T tiles in n prototypes.
    mode : {"stacked", "x", "y", "mean"}
        How 2-D motion becomes a correlation (see the module docstring).

    Returns
    -------
    ndarray, shape (T, T)
        Correlations in [-1, 1], 1 on the diagonal, never NaN.
    """
    if mode not in CORRELATION_MODES:
        raise ValueError(
            f"correlation mode must be one of {', '.join(CORRELATION_MODES)}, got {mode!r}"
        )
    centred = motion - motion.mean(axis=1, keepdims=True)
    if mode == "stacked":
        return _pearson(centred.reshape(len(motion), -1))
    if mode == "x":
        return _pearson(centred[..., 0])
    if mode == "y":
        return _pearson(centred[..., 1])
    return (_pearson(centred[..., 0]) + _pearson(centred[..., 1])) / 2.0


def ncut_embedding(corr: np.ndarray, k: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Leading eigenpairs of the normalized affinity of eq 3 weights.

    Parameters
    ----------
    corr : ndarray, shape (T, T)
    k : int
        Number of eigenpairs.
    seed : int
        Seed of the Lanczos start vector (ARPACK's own default start is random,
        which would make the eigenvectors' signs, and so k-means, run-dependent).

    Returns
    -------
    eigenvalues : ndarray, shape (k,)
        Descending eigenvalues ``μ`` of ``D^-1/2 W D^-1/2``; the generalized
        eigenvalues of eq 4 are ``λ = 1 - μ``.
    vectors : ndarray, shape (T, k)
        The matching eigenvectors ``v`` (``y = D^-1/2 v`` solves eq 4).
    """
    weights = np.exp(-np.abs(1.0 - corr))
    d = weights.sum(axis=1)
    inv = 1.0 / np.sqrt(d)
    affinity = weights * inv[:, None] * inv[None, :]
    k = min(k, len(corr) - 1)
    v0 = np.random.default_rng(seed).random(len(corr))
    values, vectors = eigsh(affinity, k=k, which="LA", v0=v0)
    order = np.argsort(values)[::-1]
    return values[order], vectors[:, order]


def merge_isolated(labels: np.ndarray) -> np.ndarray:
    """Merge every piece of a region but its largest into the neighbour it borders most.

    Parameters
    ----------
    labels : ndarray of int, shape (G, G)
        Region of every tile, -1 outside the face.

    Returns
    -------
    ndarray of int, shape (G, G)
        Every region one 4-connected piece (where the face itself is connected).
    """
    labels = labels.copy()
    for _ in range(100):
        changed = False
        pieces = []
        for r in np.unique(labels[labels >= 0]):
            comp, n = ndimage.label(labels == r)
            if n > 1:
                sizes = np.bincount(comp.ravel())[1:]
                keep = int(np.argmax(sizes)) + 1
                pieces += [(sizes[c - 1], comp == c) for c in range(1, n + 1) if c != keep]
        for _, piece in sorted(pieces, key=lambda t: t[0]):
            ring = ndimage.binary_dilation(piece) & ~piece & (labels >= 0)
            own = labels[piece][0]
            neighbours = labels[ring]
            neighbours = neighbours[neighbours != own]
            if neighbours.size:
                labels[piece] = np.bincount(neighbours).argmax()
                changed = True
        if not changed:
            break
    # Renumber 0..K-1 in order of first appearance (row-major).
    out = np.full_like(labels, -1)
    for new, old in enumerate(dict.fromkeys(labels[labels >= 0].tolist())):
        out[labels == old] = new
    return out


def within_correlation(corr: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Mean correlation of every tile with the other tiles of its region.

    Parameters
    ----------
    corr : ndarray, shape (T, T)
    labels : ndarray of int, shape (T,)

    Returns
    -------
    ndarray, shape (T,)
        1.0 for a tile alone in its region.
    """
    out = np.ones(len(labels))
    for r in np.unique(labels):
        idx = np.flatnonzero(labels == r)
        if idx.size > 1:
            block = corr[np.ix_(idx, idx)]
            out[idx] = (block.sum(axis=1) - 1.0) / (idx.size - 1)
    return out


@dataclass
class RegionResult:
    """Outcome of the region analysis.

    Attributes
    ----------
    labels : ndarray of int, shape (G, G)
        Region of every tile, -1 outside the face.
    within : ndarray, shape (G, G)
        Each face tile's mean correlation with its region (Figure 15); NaN outside.
    candidates : ndarray of int
        The region counts tried.
    scores : ndarray
        Eq 5 for each candidate.
    mean_within : ndarray
        ``cor`` of eq 5 for each candidate.
    eigenvalues : ndarray
        Leading eigenvalues of the normalized affinity.
    """

    labels: np.ndarray
    within: np.ndarray
    candidates: np.ndarray
    scores: np.ndarray
    mean_within: np.ndarray
    eigenvalues: np.ndarray

    @property
    def n_regions(self) -> int:
        return int(self.labels.max()) + 1


def segment_regions(
    corr: np.ndarray,
    face: np.ndarray,
    k1: float = 0.0005,
    k2: float = 0.5,
    min_regions: int = 2,
    max_regions: int = 24,
    seed: int = 0,
    progress: Callable[[Iterable, str], Iterable] | None = None,
) -> RegionResult:
    """Normalized-cut segmentation of the face tiles, region count by eq 5.

    Parameters
    ----------
    corr : ndarray, shape (T, T)
        Correlation between the T face tiles (row-major order of ``face``).
    face : ndarray of bool, shape (G, G)
        Which tiles are on the face.
    k1, k2 : float
        Eq 5 weights of the region count and of ``1 - cor``.
    min_regions, max_regions : int
        The candidate region counts.
    seed : int
        Seed of the eigen-solver's start vector and of k-means (the result is
        deterministic for a given seed).
    progress : callable, optional
        ``progress(iterable, description)`` wrapping the loop over region counts.

    Returns
    -------
    RegionResult
    """
    n_tiles = int(face.sum())
    if corr.shape != (n_tiles, n_tiles):
        raise ValueError(f"corr is {corr.shape}, the face has {n_tiles} tiles")
    if n_tiles < 2:
        raise ValueError("the face covers fewer than 2 tiles")
    max_regions = max(min(max_regions, n_tiles - 1), 1)
    min_regions = min(max(min_regions, 1), max_regions)
    values, vectors = ncut_embedding(corr, max_regions + 1, seed)
    best = None
    candidates, scores, cors = [], [], []
    counts = range(min_regions, max_regions + 1)
    for k in counts if progress is None else progress(counts, "regions"):
        feats = vectors[:, :k]
        feats = feats / np.maximum(np.linalg.norm(feats, axis=1, keepdims=True), 1e-12)
        if k == 1:
            assign = np.zeros(n_tiles, dtype=int)
        else:
            from sklearn.cluster import KMeans  # here: importing scikit-learn costs 1 s

            assign = KMeans(k, n_init=10, random_state=seed).fit_predict(feats)
        grid = np.full(face.shape, -1)
        grid[face] = assign
        grid = merge_isolated(grid)
        within = within_correlation(corr, grid[face])
        cor = float(within.mean())
        n = int(grid.max()) + 1
        score = k1 * n + k2 * (1.0 - cor)
        candidates.append(n)
        scores.append(score)
        cors.append(cor)
        if best is None or score < best[0] - 1e-12:
            best = (score, grid, within)
    _, labels, within = best
    within_grid = np.full(face.shape, np.nan)
    within_grid[face] = within
    return RegionResult(
        labels, within_grid, np.array(candidates), np.array(scores), np.array(cors), values
    )
