"""The compiled loops of synthesis (numba, parallel over rows or entries).

Each does one per-pixel (or per-entry) loop that numpy would do with large
temporaries: the gather of selected high bands, a masked blend, eq 10-11's
choice per (region, tile), the colour composition and the paste.  The plain
numpy definition of the gather and blend is in :mod:`._reference`; the tests
hold them equal.

The short per-pixel passes (compose, paste, the blends of the low band and the
colour: well under a millisecond each) run on one thread: a parallel launch
waits for every worker at its barrier, which on a loaded machine costs
~20 ms a launch (measured), far more than the pass.  The long passes (the
high-band gather and blend) stay parallel.
"""

from __future__ import annotations

import numba
import numpy as np

__all__: list[str] = []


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


_blend_kernel_serial = numba.njit(cache=True)(_blend_kernel.py_func)
"""The same blend on one thread (for the small low band and colour)."""


@numba.njit(cache=True)
def _weighted_sum_kernel(stack, used, coef, out):  # pragma: no cover - compiled
    """out = Σ_k coef[k] * stack[used[k]] over the images of a stack (n, h, w), one pass."""
    h, w = out.shape
    for y in range(h):
        for x in range(w):
            acc = 0.0
            for k in range(used.shape[0]):
                acc += coef[k] * stack[used[k], y, x]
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


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def _paste_kernel(box, alpha, frame):  # pragma: no cover - compiled
    """frame = alpha * box + (1 - alpha) * frame, in place, uint8."""
    h, w, _ = box.shape
    for y in numba.prange(h):
        for x in range(w):
            a = alpha[y, x]
            for c in range(3):
                v = a * box[y, x, c] * 255.0 + (1.0 - a) * frame[y, x, c] + 0.5
                frame[y, x, c] = np.uint8(min(max(v, 0.0), 255.0))
