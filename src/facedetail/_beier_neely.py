"""Beier–Neely field morphing (Beier & Neely, SIGGRAPH '92; thesis ref [18]).

For every destination pixel X and line pair (P'Q' in the destination, PQ in
the source), the pixel's coordinates relative to P'Q' are

    u = (X - P')·(Q' - P') / |Q' - P'|²
    v = (X - P')·perp(Q' - P') / |Q' - P'|

and its source position for that line is X_i = P + u (Q - P) + v perp(Q - P) / |Q - P|.
The source position is the weighted mean of the X_i with weights
``(length**p / (a + dist))**b``, ``dist`` the distance from X to the segment
P'Q'.  No maintained library implements it; :func:`field_map` is the numba
kernel used everywhere, :func:`field_map_reference` a direct numpy
transcription of the paper that the tests compare it with.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

__all__ = ["field_map", "field_map_reference"]


@numba.njit(parallel=True, cache=True, nogil=True)
def _field_kernel(dst, src, xs, ys, a, b, p, out):  # pragma: no cover - compiled
    n_lines = dst.shape[0]
    # Per-line constants, hoisted out of the pixel loops.
    geo = np.zeros((n_lines, 9))
    for k in range(n_lines):
        dx = dst[k, 2] - dst[k, 0]
        dy = dst[k, 3] - dst[k, 1]
        sdx = src[k, 2] - src[k, 0]
        sdy = src[k, 3] - src[k, 1]
        length = np.sqrt(dx * dx + dy * dy)
        slen = np.sqrt(sdx * sdx + sdy * sdy)
        if length < 1e-6 or slen < 1e-6:
            geo[k, 8] = -1.0  # degenerate line: skipped
            continue
        geo[k, 0] = dx / (length * length)
        geo[k, 1] = dy / (length * length)
        geo[k, 2] = -dy / length
        geo[k, 3] = dx / length
        geo[k, 4] = sdx
        geo[k, 5] = sdy
        geo[k, 6] = -sdy / slen
        geo[k, 7] = sdx / slen
        geo[k, 8] = length**p
    square = b == 2.0
    h = ys.shape[0]
    w = xs.shape[0]
    for i in numba.prange(h):
        y = ys[i]
        for j in range(w):
            x = xs[j]
            sx = 0.0
            sy = 0.0
            wsum = 0.0
            for k in range(n_lines):
                if geo[k, 8] < 0.0:
                    continue
                rx = x - dst[k, 0]
                ry = y - dst[k, 1]
                u = rx * geo[k, 0] + ry * geo[k, 1]
                v = rx * geo[k, 2] + ry * geo[k, 3]
                tx = src[k, 0] + u * geo[k, 4] + v * geo[k, 6]
                ty = src[k, 1] + u * geo[k, 5] + v * geo[k, 7]
                if u < 0.0:
                    dist = np.sqrt(rx * rx + ry * ry)
                elif u > 1.0:
                    qx = x - dst[k, 2]
                    qy = y - dst[k, 3]
                    dist = np.sqrt(qx * qx + qy * qy)
                else:
                    dist = abs(v)
                wk = geo[k, 8] / (a + dist)
                if square:
                    wk = wk * wk
                else:
                    wk = wk**b
                sx += wk * (tx - x)
                sy += wk * (ty - y)
                wsum += wk
            if wsum > 0.0:
                out[i, j, 0] = x + sx / wsum
                out[i, j, 1] = y + sy / wsum
            else:
                out[i, j, 0] = x
                out[i, j, 1] = y


def _check_lines(dst_lines: np.ndarray, src_lines: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dst = np.ascontiguousarray(dst_lines, dtype=np.float64).reshape(-1, 4)
    src = np.ascontiguousarray(src_lines, dtype=np.float64).reshape(-1, 4)
    if dst.shape != src.shape:
        raise ValueError(f"line sets differ in size: {dst.shape[0]} vs {src.shape[0]}")
    if dst.shape[0] == 0:
        raise ValueError("Beier-Neely warping needs at least one line pair")
    return dst, src


def field_map(
    dst_lines: np.ndarray,
    src_lines: np.ndarray,
    shape: tuple[int, int],
    a: float = 2.0,
    b: float = 2.0,
    p: float = 0.5,
    step: int = 1,
) -> np.ndarray:
    """Source position of every destination pixel under Beier–Neely field morphing.

    Parameters
    ----------
    dst_lines, src_lines : ndarray, shape (L, 2, 2)
        Line segments ``[[x0, y0], [x1, y1]]`` in destination and source
        coordinates, pair by pair.
    shape : tuple of int
        ``(height, width)`` of the destination image.
    a, b, p : float
        The paper's weight parameters: ``a`` (pixels) keeps the weight finite
        on a line, ``b`` sets how fast influence falls with distance, ``p`` how
        much longer lines count.
    step : int
        Evaluate the field on every ``step``-th pixel only (including the last
        row and column) and interpolate bilinearly in between: the field is
        smooth, and this costs ``1 / step**2`` of the full evaluation.

    Returns
    -------
    ndarray, shape (H, W, 2), float32
        ``map[y, x] = (x_src, y_src)``, ready for :func:`cv2.remap`.
    """
    dst, src = _check_lines(dst_lines, src_lines)
    if step < 1:
        raise ValueError(f"step must be a positive integer, got {step}")
    # Samples every `step` pixels, reaching past the last row and column when needed.
    ys = np.arange(0, shape[0] - 1 + step, step, dtype=np.float64)
    xs = np.arange(0, shape[1] - 1 + step, step, dtype=np.float64)
    out = np.empty((ys.size, xs.size, 2), dtype=np.float64)
    _field_kernel(dst, src, xs, ys, float(a), float(b), float(p), out)
    out = out.astype(np.float32)
    if step == 1:
        return out
    # Bilinear interpolation between the samples (pixel x, y reads sample x / step, y / step).
    scale = np.array([[1.0 / step, 0.0, 0.0], [0.0, 1.0 / step, 0.0]])
    return cv2.warpAffine(
        out,
        scale,
        (shape[1], shape[0]),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )


def field_map_reference(
    dst_lines: np.ndarray,
    src_lines: np.ndarray,
    shape: tuple[int, int],
    a: float = 2.0,
    b: float = 2.0,
    p: float = 0.5,
) -> np.ndarray:
    """Plain numpy Beier–Neely, transcribed from the paper (slow; for tests)."""
    dst, src = _check_lines(dst_lines, src_lines)
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    X = np.stack([xx, yy], axis=-1)
    dsum = np.zeros_like(X)
    wsum = np.zeros(shape)
    for (p0, q0), (p1, q1) in zip(dst.reshape(-1, 2, 2), src.reshape(-1, 2, 2), strict=True):
        d = q0 - p0
        length = np.linalg.norm(d)
        sd = q1 - p1
        slen = np.linalg.norm(sd)
        if length < 1e-6 or slen < 1e-6:
            continue
        perp = np.array([-d[1], d[0]])
        sperp = np.array([-sd[1], sd[0]])
        u = ((X - p0) @ d) / length**2
        v = ((X - p0) @ perp) / length
        Xs = p1 + u[..., None] * sd + v[..., None] * sperp / slen
        dist = np.where(
            u < 0,
            np.linalg.norm(X - p0, axis=-1),
            np.where(u > 1, np.linalg.norm(X - q0, axis=-1), np.abs(v)),
        )
        weight = (length**p / (a + dist)) ** b
        dsum += weight[..., None] * (Xs - X)
        wsum += weight
    return (X + dsum / wsum[..., None]).astype(np.float32)
