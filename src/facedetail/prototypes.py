"""Prototype selection: the neutral face first, the rest spread over expression space."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .alignment import apply_affine, fit_similarity

__all__ = ["expression_distances", "normalized_shapes", "select_prototypes"]


def normalized_shapes(points: np.ndarray, stable: Sequence[int], neutral: int) -> np.ndarray:
    """Control points with the head pose removed, in units of the neutral face's size.

    Every frame's points are mapped onto the neutral's by the similarity fitted
    on the stable points, then centred on the neutral's centroid and divided by
    the neutral's RMS radius, so distances are comparable across clips.

    Parameters
    ----------
    points : ndarray, shape (N, P, 2)
    stable : sequence of int
    neutral : int

    Returns
    -------
    ndarray, shape (N, P, 2)
    """
    stable = list(stable)
    points = np.asarray(points, dtype=np.float64)
    ref = points[neutral]
    normed = apply_affine(fit_similarity(points[:, stable], ref[stable]), points)
    centre = ref.mean(axis=0)
    scale = np.sqrt(((ref - centre) ** 2).sum(axis=1).mean())
    return (normed - centre) / scale


def expression_distances(shapes: np.ndarray, index: int) -> np.ndarray:
    """RMS point distance of every normalized shape to shape ``index``."""
    return np.sqrt(((shapes - shapes[index]) ** 2).sum(axis=-1).mean(axis=-1))


def select_prototypes(
    points: np.ndarray,
    stable: Sequence[int],
    count: int = 22,
    neutral: int = 0,
    valid: np.ndarray | None = None,
) -> list[int]:
    """Pick ``count`` frames by farthest-point sampling, the neutral first.

    Parameters
    ----------
    points : ndarray, shape (N, P, 2)
        Control points of every frame (rows of invalid frames are ignored).
    stable : sequence of int
        Stable point indices, for pose removal.
    count : int
        Number of prototypes, the neutral included.
    neutral : int
        Index of the neutral frame.
    valid : ndarray of bool, shape (N,), optional
        Frames that may be chosen (all by default).

    Returns
    -------
    list of int
        Frame indices, the neutral first, then in the order chosen.
    """
    n = len(points)
    valid = np.ones(n, bool) if valid is None else np.asarray(valid, bool)
    if not valid[neutral]:
        raise ValueError(f"the neutral frame {neutral} has no control points")
    idx = np.flatnonzero(valid)
    shapes = normalized_shapes(points[idx], stable, int(np.flatnonzero(idx == neutral)[0]))
    count = min(count, len(idx))
    chosen = [int(np.flatnonzero(idx == neutral)[0])]
    dist = expression_distances(shapes, chosen[0])
    for _ in range(count - 1):
        nxt = int(np.argmax(dist))
        if dist[nxt] <= 0:
            break
        chosen.append(nxt)
        dist = np.minimum(dist, expression_distances(shapes, nxt))
    return [int(idx[c]) for c in chosen]
