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
def _regions_kernel(
    stacks,
    groups,
    dense,
    row_lo,
    row_hi,
    col_lo,
    col_hi,
    tile_ptr,
    tile_regions,
    kind,
    coef_ptr,
    coef_proto,
    coef_value,
    first,
    second,
    fade,
    out,
):  # pragma: no cover - compiled
    """``out[b] = Σ_r mask_r · X_r[b]`` of one resolution, by tile rows (parallel over them).

    Every tile lists the regions whose mask reaches into it (``tile_ptr``,
    ``tile_regions``).  A region adds nothing (``kind`` 0); its selected
    prototype's band for the tile, cross-faded with the second where ``fade >
    0`` (1); or its weights' blend of the prototypes (2: the weights' nonzero
    entries ``coef_*``, CSR by region).  The blend is done in two steps: the
    per-pixel weight of every prototype, ``W_i = Σ_r w_ri mask_r`` over the
    blending regions, is summed tile by tile once for all bands; then every
    band adds ``W_i · band_i`` along whole pixel rows, which read each
    prototype's band contiguously (a prototype that changes every few pixels
    costs a cache miss each time: measured 16x slower than a contiguous pass).
    """
    n_bands, n = stacks.shape[0], stacks.shape[1]
    g_y, g_x = row_lo.shape[0], col_lo.shape[0]
    width = out.shape[2]
    for ty in numba.prange(g_y):
        y0, y1 = row_lo[ty], row_hi[ty]
        if y1 == y0:
            continue
        for b in range(n_bands):
            for y in range(y0, y1):
                for x in range(width):
                    out[b, y, x] = 0.0
        blends = False
        for e in range(tile_ptr[ty * g_x], tile_ptr[(ty + 1) * g_x]):
            if kind[tile_regions[e]] == 2:
                blends = True
                break
        coef = np.zeros((n if blends else 0, y1 - y0, width), np.float32)
        used = np.zeros(n, np.bool_)
        for tx in range(g_x):
            x0, x1 = col_lo[tx], col_hi[tx]
            if x1 == x0:
                continue
            t = ty * g_x + tx
            for e in range(tile_ptr[t], tile_ptr[t + 1]):
                r = tile_regions[e]
                k = kind[r]
                if k == 2:
                    for c in range(coef_ptr[r], coef_ptr[r + 1]):
                        i = coef_proto[c]
                        v = coef_value[c]
                        used[i] = True
                        for y in range(y0, y1):
                            for x in range(x0, x1):
                                coef[i, y - y0, x] += v * dense[r, y, x]
                elif k == 1:
                    for b in range(n_bands):
                        q = groups[b]
                        p = first[q, r, ty, tx]
                        a = fade[q, r, ty, tx]
                        p2 = second[q, r, ty, tx]
                        if a > 0.0:
                            for y in range(y0, y1):
                                for x in range(x0, x1):
                                    out[b, y, x] += dense[r, y, x] * (
                                        (1.0 - a) * stacks[b, p, y, x] + a * stacks[b, p2, y, x]
                                    )
                        else:
                            for y in range(y0, y1):
                                for x in range(x0, x1):
                                    out[b, y, x] += dense[r, y, x] * stacks[b, p, y, x]
        for i in range(n):
            if not used[i]:
                continue
            for b in range(n_bands):
                for y in range(y0, y1):
                    for x in range(width):
                        out[b, y, x] += coef[i, y - y0, x] * stacks[b, i, y, x]


_regions_kernel_serial = numba.njit(cache=True)(_regions_kernel.py_func)
"""The same on one thread (for the small bands: the low band, the half-resolution colour)."""


@numba.njit(cache=True)
def _weighted_sum_kernel(stack, used, coef, out):  # pragma: no cover - compiled
    """out = Σ_k coef[k] * stack[used[k]] over the images of a stack (n, h, w), row by row.

    Every image's row is read contiguously: going through the prototypes pixel by pixel
    jumps a whole image between reads, which at 1024² was 13x the 480² time for 4.6x the
    pixels (measured).
    """
    h, w = out.shape
    for y in range(h):
        for x in range(w):
            out[y, x] = 0.0
        for k in range(used.shape[0]):
            c = coef[k]
            i = used[k]
            for x in range(w):
                out[y, x] += c * stack[i, y, x]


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


@numba.njit(cache=True)
def _tile_sigma_kernel(band, rows, cols, out):  # pragma: no cover - compiled
    """Standard deviation of ``band`` in every tile window (``rows``, ``cols``: [start, stop)).

    The compiled twin of :func:`facedetail.statistics.tile_sigma` for one band
    (one pass over each window, sums in double precision); the tests hold the
    two equal.
    """
    for ty in range(rows.shape[0]):
        r0, r1 = rows[ty, 0], rows[ty, 1]
        for tx in range(cols.shape[0]):
            c0, c1 = cols[tx, 0], cols[tx, 1]
            s = 0.0
            s2 = 0.0
            for y in range(r0, r1):
                for x in range(c0, c1):
                    v = np.float64(band[y, x])
                    s += v
                    s2 += v * v
            area = (r1 - r0) * (c1 - c0)
            mean = s / area
            out[ty, tx] = np.sqrt(max(s2 / area - mean * mean, 0.0))
