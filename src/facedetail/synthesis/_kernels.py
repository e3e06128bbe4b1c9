"""The compiled loops of synthesis (numba, parallel over rows or entries).

Each does one per-pixel (or per-entry) loop that numpy would do with large
temporaries: the gather of selected high bands, a masked blend, eq 10-11's
choice per (region, tile), the colour composition and the paste.  The plain
numpy definition of the gather and blend is in :mod:`._reference`; the tests
hold them equal.

The short passes (compose, paste, the blends of the low band and the colour,
eq 10-11's choice: a few milliseconds at most) run on one thread: a parallel
launch waits for every worker at its barrier, which on a loaded machine costs
4-20 ms a launch (measured), more than the pass.  The long passes (the
high-band gather and the blend of the full-resolution high bands) stay
parallel.
"""

from __future__ import annotations

import threading
import types

import numba
import numpy as np

__all__: list[str] = []


@numba.njit(parallel=True, cache=True, nogil=True)
def _gather_bands_kernel(
    stacks, groups, index, weight, tile_row, tile_col, first, second, fade, skip, out
):  # pragma: no cover - compiled
    """Selected high bands of one resolution: Σ_j mask_j · band[first], cross-faded.

    For every pixel, the regions covering it (``index``, ``weight``) each give
    the value of the prototype their selection names for the pixel's tile.
    With the choice looked up once per region and pixel (one group, the
    default), the 8 full-resolution bands of man-mouth's ``stats`` took 1.9 ms
    on two threads and 4.7 ms on one at load 1.5 (the version before: 4.3 ms on
    two); at load 6 it was the other way round, 12.8 ms on two and 5.5 on one.
    """
    n_bands = stacks.shape[0]
    k_max, h, w = index.shape
    one_group = True
    for b in range(n_bands):
        one_group = one_group and groups[b] == groups[0]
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
                if one_group:  # one choice for every band (the default): looked up once
                    q = groups[0]
                    p = first[q, r, ty, tx]
                    a = fade[q, r, ty, tx]
                    if a > 0.0:
                        p2 = second[q, r, ty, tx]
                        wa = wgt * (1.0 - a)
                        wb = wgt * a
                        for b in range(n_bands):
                            out[b, y, x] += wa * stacks[b, p, y, x] + wb * stacks[b, p2, y, x]
                    else:
                        for b in range(n_bands):
                            out[b, y, x] += wgt * stacks[b, p, y, x]
                    continue
                for b in range(n_bands):
                    q = groups[b]
                    v = stacks[b, first[q, r, ty, tx], y, x]
                    a = fade[q, r, ty, tx]
                    if a > 0.0:
                        v = (1.0 - a) * v + a * stacks[b, second[q, r, ty, tx], y, x]
                    out[b, y, x] += wgt * v


@numba.njit(parallel=True, cache=True, nogil=True)
def _gather_six_kernel(
    stacks, group, index, weight, tile_row, tile_col, first, second, fade, skip, out
):  # pragma: no cover - compiled
    """:func:`_gather_bands_kernel` of six planes that share choice group ``group``, from a
    stack laid out (n, h, w, 6): the full-resolution head of the steered sums.

    A pixel's six values of one prototype are one 24-byte run instead of six
    reads a plane apart, and they add up in six scalars instead of in
    ``out``: 6.1 → 4.4 ms a frame of man-mouth on one thread (the generic
    kernel on this layout, summing in a small array, took 6.7).  The same
    float32 and float64 steps as the generic kernel, so the same bits.
    """
    k_max, h, w = index.shape
    for y in numba.prange(h):
        ty = tile_row[y]
        for x in range(w):
            tx = tile_col[x]
            a0 = a1 = a2 = a3 = a4 = a5 = np.float32(0.0)
            for j in range(k_max):
                wgt = weight[j, y, x]
                if wgt == 0.0:
                    break
                r = index[j, y, x]
                if skip[r]:
                    continue
                p = first[group, r, ty, tx]
                a = fade[group, r, ty, tx]
                v = stacks[p, y, x]
                if a > 0.0:
                    u = stacks[second[group, r, ty, tx], y, x]
                    wa = wgt * (1.0 - a)
                    wb = wgt * a
                    a0 = np.float32(a0 + (wa * v[0] + wb * u[0]))
                    a1 = np.float32(a1 + (wa * v[1] + wb * u[1]))
                    a2 = np.float32(a2 + (wa * v[2] + wb * u[2]))
                    a3 = np.float32(a3 + (wa * v[3] + wb * u[3]))
                    a4 = np.float32(a4 + (wa * v[4] + wb * u[4]))
                    a5 = np.float32(a5 + (wa * v[5] + wb * u[5]))
                else:
                    a0 = np.float32(a0 + wgt * v[0])
                    a1 = np.float32(a1 + wgt * v[1])
                    a2 = np.float32(a2 + wgt * v[2])
                    a3 = np.float32(a3 + wgt * v[3])
                    a4 = np.float32(a4 + wgt * v[4])
                    a5 = np.float32(a5 + wgt * v[5])
            out[0, y, x] = a0
            out[1, y, x] = a1
            out[2, y, x] = a2
            out[3, y, x] = a3
            out[4, y, x] = a4
            out[5, y, x] = a5


@numba.njit(parallel=True, cache=True, nogil=True)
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


def _one_thread(kernel, name: str):
    """``kernel`` compiled for one thread, under its own name.

    Numba's on-disk cache names a function's entries by its name and line, not by
    its options: ``njit(cache=True)(kernel.py_func)`` shares the parallel kernel's
    cache file, and whichever was compiled first is what both load.  The
    "serial" low-band blend loaded the parallel one and cost 8 ms a call on the
    loaded machine instead of 0.08 ms (measured).  A copy of the function named
    ``name`` gets its own cache file.
    """
    fn = kernel.py_func
    code = fn.__code__.replace(co_name=name, co_qualname=name)
    twin = types.FunctionType(code, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    twin.__qualname__ = name
    twin.__doc__ = fn.__doc__
    return numba.njit(cache=True, nogil=True)(twin)


_blend_kernel_serial = _one_thread(_blend_kernel, "_blend_kernel_serial")
"""The same blend on one thread (for the small low band and colour)."""


@numba.njit(parallel=True, cache=True, nogil=True)
def _blend_rows_kernel(
    stacks,
    dense,
    row_lo,
    row_hi,
    col_lo,
    col_hi,
    tile_ptr,
    tile_regions,
    blend,
    coef_ptr,
    coef_proto,
    coef_value,
    out,
):  # pragma: no cover - compiled
    """``out[b] = Σ_r mask_r · Σ_i w_ri band_i[b]`` over the regions that ``blend``, by tile rows.

    Two steps per tile row (parallel over them): the per-pixel weight of every
    prototype, ``W_i = Σ_r w_ri mask_r``, summed tile by tile from the regions
    whose mask reaches the tile (``tile_ptr``, ``tile_regions``; the weights'
    nonzero entries ``coef_*``, CSR by region), once for all bands; then every
    band adds ``W_i · band_i`` along whole pixel rows, which read each
    prototype's band contiguously.  The per-pixel loop over the prototypes
    (:func:`_blend_kernel`) jumps a whole band between reads: 4x slower on a
    full-resolution stack of 22 prototypes (measured); on small bands it wins.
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
        coef = np.zeros((n, y1 - y0, width), np.float32)
        used = np.zeros(n, np.bool_)
        for tx in range(g_x):
            x0, x1 = col_lo[tx], col_hi[tx]
            t = ty * g_x + tx
            for e in range(tile_ptr[t], tile_ptr[t + 1]):
                r = tile_regions[e]
                if not blend[r]:
                    continue
                for c in range(coef_ptr[r], coef_ptr[r + 1]):
                    i = coef_proto[c]
                    v = coef_value[c]
                    used[i] = True
                    for y in range(y0, y1):
                        for x in range(x0, x1):
                            coef[i, y - y0, x] += v * dense[r, y, x]
        for i in range(n):
            if not used[i]:
                continue
            for b in range(n_bands):
                for y in range(y0, y1):
                    for x in range(width):
                        out[b, y, x] += coef[i, y - y0, x] * stacks[b, i, y, x]


_blend_rows_kernel_serial = _one_thread(_blend_rows_kernel, "_blend_rows_kernel_serial")
"""The same blend by tile rows on one thread (for the half-resolution colour: 2.4 ms here
on one thread against 1.2 ms on two when the machine is quiet, and 18 ms when it is not)."""


@numba.njit(cache=True, nogil=True)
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


@numba.njit(cache=True, fastmath=True, nogil=True)
def _stats_kernel(weights, sigma, regions, tiles, group_of_band, out):  # pragma: no cover
    """Eq 10-11 for every (region, tile) entry; one choice per group of bands.

    Per entry, the target ``Σ_f = Σ_i w_ri σ_if`` (prototypes with weight 0
    skipped) and every prototype's cost ``Σ_{f in group} |Σ_f - σ_if|``, both
    read along a tile's contiguous (prototype, band) block, with the two small
    buffers allocated once, not per entry.  ``fastmath`` lets the sums over
    the bands vectorize (their order is free; the inputs are finite).  One
    thread: 6545 entries of man-mouth took 4.1 ms here against 16.6 ms in
    parallel on the loaded machine (the old per-entry version: 31 and 28 ms).
    """
    _, n, n_bands = sigma.shape
    n_groups = out.shape[0]
    target = np.empty(n_bands)
    cost = np.empty((n_groups, n))
    for e in range(regions.shape[0]):
        r = regions[e]
        t = tiles[e]
        target[:] = 0.0
        for i in range(n):
            c = weights[r, i]
            if c != 0.0:
                for f in range(n_bands):
                    target[f] += c * sigma[t, i, f]
        if n_groups == 1:  # the default (one choice per tile): a plain reduction
            for i in range(n):
                acc = 0.0
                for f in range(n_bands):
                    acc += abs(target[f] - sigma[t, i, f])
                cost[0, i] = acc
        else:
            cost[:, :] = 0.0
            for i in range(n):
                for f in range(n_bands):
                    cost[group_of_band[f], i] += abs(target[f] - sigma[t, i, f])
        for q in range(n_groups):
            best = 0
            for i in range(1, n):
                if cost[q, i] < cost[q, best]:
                    best = i
            out[q, r, t] = best


@numba.njit(cache=True, fastmath=True, nogil=True)
def _compose_kernel(ycc, matrix, alpha, neutral, out):  # pragma: no cover - compiled
    """out = alpha * rgb(ycc) + (1 - alpha) * neutral, clipped to 0..1.

    The matrix is read into locals once: read in the loop, every store to
    ``out`` (which might alias it, as far as the compiler knows) reloads it.
    With a float32 matrix every step is float32 (the constants too): 0.72 ->
    0.59 ms for man-mouth's canvas, within 1.2e-7 of the float64 steps.
    """
    h, w, _ = ycc.shape
    m00, m01, m02 = matrix[0, 0], matrix[0, 1], matrix[0, 2]
    m10, m11, m12 = matrix[1, 0], matrix[1, 1], matrix[1, 2]
    m20, m21, m22 = matrix[2, 0], matrix[2, 1], matrix[2, 2]
    zero, half, one = np.float32(0.0), np.float32(0.5), np.float32(1.0)
    for y in range(h):
        for x in range(w):
            a = alpha[y, x]
            b = one - a
            l0 = ycc[y, x, 0]
            l1 = ycc[y, x, 1] - half
            l2 = ycc[y, x, 2] - half
            r = min(max(m00 * l0 + m01 * l1 + m02 * l2, zero), one)
            g = min(max(m10 * l0 + m11 * l1 + m12 * l2, zero), one)
            u = min(max(m20 * l0 + m21 * l1 + m22 * l2, zero), one)
            out[y, x, 0] = a * r + b * neutral[y, x, 0]
            out[y, x, 1] = a * g + b * neutral[y, x, 1]
            out[y, x, 2] = a * u + b * neutral[y, x, 2]


@numba.njit(cache=True, fastmath=True, nogil=True)
def _paste_kernel(box, alpha, frame):  # pragma: no cover - compiled
    """frame = alpha * box + (1 - alpha) * frame, in place, uint8.

    In float32 throughout (0.58 -> 0.47 ms for man-mouth's canvas); a value
    lands one level apart from the float64 steps' about once in 80,000.
    """
    h, w, _ = box.shape
    zero, half, one, full = np.float32(0.0), np.float32(0.5), np.float32(1.0), np.float32(255.0)
    for y in range(h):
        for x in range(w):
            a = np.float32(alpha[y, x])
            s = a * full
            b = one - a
            for c in range(3):
                v = s * np.float32(box[y, x, c]) + b * np.float32(frame[y, x, c]) + half
                frame[y, x, c] = np.uint8(min(max(v, zero), full))


@numba.njit(cache=True, nogil=True)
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


@numba.njit(cache=True, fastmath=True, nogil=True)
def _eq10_sigma_kernel(weights, masks, sigma, out):  # pragma: no cover - compiled
    """Eq 10's Σ of every high band and tile: ``out[f, k] = Σ_n (Σ_r w[r, n] m[r, k]) σ[n, f, k]``.

    ``weights`` (R, n): eq 12's weights of every region; ``masks`` (R, K): the regions'
    feathered tile masks; ``sigma`` (n, F, K): the prototypes' tile σ.  Eq 12 gives
    each region a few prototypes, so a prototype no region uses is skipped whole, and
    the rest runs along the tiles, contiguous in memory.  (One loop, not a matrix
    product: numpy's would start the BLAS threads, whose spinning afterwards took the
    second core from the next frame's parallel loops.)
    """
    n_regions, n = weights.shape
    k_count = masks.shape[1]
    f_count = sigma.shape[1]
    out[:] = 0.0
    row = np.empty(k_count, np.float32)
    for i in range(n):
        used = False
        for r in range(n_regions):
            if weights[r, i] != 0.0:
                used = True
                break
        if not used:
            continue
        row[:] = 0.0
        for r in range(n_regions):
            w = weights[r, i]
            if w != 0.0:
                for k in range(k_count):
                    row[k] += w * masks[r, k]
        for f in range(f_count):
            for k in range(k_count):
                out[f, k] += row[k] * sigma[i, f, k]


@numba.njit(parallel=True, cache=True, nogil=True)
def _first_parallel_loop(out):  # pragma: no cover - compiled
    """A parallel loop of no use but its side effect: numba chooses its threading layer.

    :func:`facedetail.io.frame_threads` asks which layer runs, and numba knows only
    once a parallel loop has run in the process.
    """
    for i in numba.prange(out.shape[0]):
        out[i] = i


def start_warm_up() -> threading.Thread:
    """Set numba up in a thread of its own, now, and return the thread.

    A process's first compiled call spends 0.3-0.5 s in numba's Python (its
    type registries and threading layer), holding the GIL.  Started before a
    model is read, whose decompression releases the GIL, that time passes
    alongside the read instead of after it.  Measured on man-mouth's model,
    parser to constructed synthesizer, ten runs alternated: medians 2.14 s
    without and 1.88 s with.  The thread runs one tiny parallel loop
    (:func:`_first_parallel_loop`), and only under a threading layer that lets
    two threads launch parallel loops at once (OpenMP, TBB): numba's own
    ``workqueue`` aborts the process then, so there the thread does nothing.
    The layer is started here, in the caller (4 ms), so that it is known
    before anyone asks (:func:`facedetail.io.frame_threads`).

    Example
    -------
    >>> start_warm_up().join()
    """
    numba.get_num_threads()  # starts numba's threading layer here (4 ms): now it is known
    safe = numba.threading_layer() in ("omp", "tbb")  # workqueue aborts on two at once

    def warm() -> None:
        try:
            if safe:
                _first_parallel_loop(np.zeros(2))
        except Exception:  # the caller's own first call meets (and reports) the same failure
            pass

    thread = threading.Thread(target=warm, name="numba warm-up")
    thread.start()
    return thread
