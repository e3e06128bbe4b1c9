"""Alignment stage (thesis 3.1): pose removal, field warping, masks, tone.

Every prototype frame is brought onto one shared *reference geometry* in a
*canvas*, a box around the face in the neutral frame.  A similarity fitted on
the stable points removes the head pose; Beier–Neely field warping on the
contour line pairs then moves each prototype's control points onto the
reference shape.  The two are composed into one map, so every pixel is
resampled once (bicubic).  The per-pixel displacement (source position minus
destination position, pose removed) is kept: it is the motion the region
analysis correlates.

The default reference shape is the mean of the prototypes' pose-normalized
shapes, not the neutral's: a closed-mouth neutral leaves no room for an open
mouth's interior, which the warp then squashes into streaks.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ._beier_neely import field_map
from .landmarks import PointScheme

__all__ = [
    "TONE_METHODS",
    "Alignment",
    "align_prototypes",
    "apply_affine",
    "face_mask",
    "fit_similarity",
    "normalize_tone",
    "rgb_to_ycc",
    "skin_mask",
    "warp_to_reference",
    "ycc_to_rgb",
]

TONE_METHODS = ("match", "equalize", "none")
_INTERPOLATION = {
    "bicubic": cv2.INTER_CUBIC,
    "lanczos": cv2.INTER_LANCZOS4,
    "bilinear": cv2.INTER_LINEAR,
}


def fit_similarity(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares similarity (rotation, uniform scale, translation) taking src to dst.

    Parameters
    ----------
    src, dst : ndarray, shape (N, 2)
        Corresponding points, N >= 2.

    Returns
    -------
    ndarray, shape (2, 3)
        Affine matrix ``M`` with ``dst ≈ src @ M[:, :2].T + M[:, 2]``.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    zs = src[:, 0] + 1j * src[:, 1]
    zd = dst[:, 0] + 1j * dst[:, 1]
    ms, md = zs.mean(), zd.mean()
    cs, cd = zs - ms, zd - md
    denom = np.vdot(cs, cs).real
    a = np.vdot(cs, cd) / denom if denom > 0 else 1.0 + 0j
    b = md - a * ms
    return np.array([[a.real, -a.imag, b.real], [a.imag, a.real, b.imag]])


def apply_affine(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 2x3 affine matrix to points of shape (..., 2)."""
    points = np.asarray(points, dtype=np.float64)
    return points @ matrix[:, :2].T + matrix[:, 2]


def invert_affine(matrix: np.ndarray) -> np.ndarray:
    """Inverse of a 2x3 affine matrix."""
    return cv2.invertAffineTransform(np.asarray(matrix, dtype=np.float64))


# BT.601 luma and scaled colour differences (the JPEG / OpenCV YCrCb layout), exact inverse.
_RGB_TO_YCC = np.array(
    [[0.299, 0.587, 0.114], [0.5, -0.418688, -0.081312], [-0.168736, -0.331264, 0.5]]
)
_YCC_TO_RGB = np.linalg.inv(_RGB_TO_YCC)
_CHROMA_OFFSET = np.array([0.0, 0.5, 0.5])


def rgb_to_ycc(rgb: np.ndarray) -> np.ndarray:
    """RGB (float, 0..1) to Y, Cr, Cb (BT.601, chroma centred on 0.5), float32."""
    rgb = np.asarray(rgb, dtype=np.float32)
    return (rgb @ _RGB_TO_YCC.T.astype(np.float32) + _CHROMA_OFFSET.astype(np.float32)).astype(
        np.float32
    )


def ycc_to_rgb(ycc: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rgb_to_ycc`."""
    ycc = np.asarray(ycc, dtype=np.float32) - _CHROMA_OFFSET.astype(np.float32)
    return (ycc @ _YCC_TO_RGB.T.astype(np.float32)).astype(np.float32)


def _fill(shape: tuple[int, int], polygons: Iterable[np.ndarray]) -> np.ndarray:
    mask = np.zeros(shape, dtype=np.uint8)
    for poly in polygons:
        pts = np.round(np.asarray(poly) * 16).astype(np.int32)
        cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def face_mask(shape: tuple[int, int], scheme: PointScheme, points: np.ndarray) -> np.ndarray:
    """Boolean mask of the face (jaw up to the forehead) for extended points."""
    return _fill(shape, [scheme.outline(points)])


def skin_mask(shape: tuple[int, int], scheme: PointScheme, points: np.ndarray) -> np.ndarray:
    """Face mask less the eyes and the mouth opening (dilated by a few pixels)."""
    features = _fill(shape, scheme.inner_features(points))
    if features.any():
        size = max(3, round(0.01 * max(shape)) * 2 + 1)
        features = cv2.dilate(features.astype(np.uint8), np.ones((size, size), np.uint8)) > 0
    return face_mask(shape, scheme, points) & ~features


def normalize_tone(
    luma: np.ndarray, skin: np.ndarray, method: str = "match", neutral: int = 0
) -> np.ndarray:
    """Tone normalization of aligned prototypes' luminance (thesis 3.1).

    Parameters
    ----------
    luma : ndarray, shape (n, H, W)
        Luminance of the aligned prototypes, 0..1.
    skin : ndarray of bool, shape (H, W)
        The pixels whose statistics are normalized (skin of the face).
    method : {"match", "equalize", "none"}
        ``"match"`` (default) scales every prototype's luminance so that the
        median of its skin equals the neutral's: the model of an exposure or
        light-level change.  The actor keeps the neutral's look, and the gain
        does not react to expression (wrinkles, shut eyes, an open mouth change
        the skin's spread, not its median);
        ``"equalize"`` is the thesis's histogram equalization, the histogram
        taken over the skin and applied to the whole canvas; ``"none"``.
    neutral : int
        Index of the neutral prototype.

    Returns
    -------
    ndarray, shape (n, H, W), float32
    """
    if method not in TONE_METHODS:
        raise ValueError(f"tone method must be one of {', '.join(TONE_METHODS)}, got {method!r}")
    luma = np.asarray(luma, dtype=np.float32)
    if method == "none" or not skin.any():
        return luma.copy()
    out = np.empty_like(luma)
    if method == "match":
        target = np.median(luma[neutral][skin])
        for i, y in enumerate(luma):
            median = np.median(y[skin])
            out[i] = y * (target / median) if median > 1e-6 else y
        return out
    bins = 1024
    for i, y in enumerate(luma):
        hist, edges = np.histogram(np.clip(y[skin], 0, 1), bins=bins, range=(0.0, 1.0))
        cdf = np.cumsum(hist).astype(np.float64)
        cdf = (cdf - cdf[0]) / max(cdf[-1] - cdf[0], 1.0)
        out[i] = np.interp(np.clip(y, 0, 1), edges[1:], cdf).astype(np.float32)
    return out


@dataclass
class Alignment:
    """Prototypes aligned onto the reference geometry.

    Attributes
    ----------
    box : tuple of int
        ``(x0, y0, width, height)`` of the canvas in the neutral frame.
    similarities : ndarray, shape (n, 2, 3)
        Pose removal: frame i coordinates to neutral-frame coordinates.
    points : ndarray, shape (n, P, 2)
        Extended control points, pose removed, in canvas coordinates.
    reference : ndarray, shape (P, 2)
        The reference shape in canvas coordinates.
    segments : ndarray of int, shape (L, 2)
        Index pairs of the warp's line segments.
    images : ndarray, shape (n, H, W, 3), float32
        Aligned prototypes (RGB, 0..1) before tone normalization.
    displacement : ndarray, shape (n, H, W, 2), float32
        Source minus destination position (pose removed) of every canvas pixel.
    """

    box: tuple[int, int, int, int]
    similarities: np.ndarray
    points: np.ndarray
    reference: np.ndarray
    segments: np.ndarray
    images: np.ndarray
    displacement: np.ndarray


def _fast_side(start: int, size: int, limit: int) -> tuple[int, int]:
    """Grow ``[start, start + size)`` to an FFT-friendly length inside ``[0, limit)``."""
    from scipy.fft import next_fast_len

    n = next_fast_len(size, real=True)
    while n > limit:  # the frame is too small: the largest fast length that fits
        n -= 1
        while next_fast_len(n, real=True) != n:
            n -= 1
    start = start - (n - size) // 2
    return int(min(max(start, 0), limit - n)), int(n)


def canvas_box(
    points: np.ndarray, frame_shape: tuple[int, int], margin: float = 0.12
) -> tuple[int, int, int, int]:
    """Box around all points, widened by ``margin`` of its size, inside the frame.

    Its sides are FFT-friendly lengths (products of small primes), which
    makes the pyramid about twice as fast as on arbitrary sizes.
    """
    lo = points.reshape(-1, 2).min(axis=0)
    hi = points.reshape(-1, 2).max(axis=0)
    pad = (hi - lo) * margin
    x0, y0 = np.floor(np.maximum(lo - pad, 0)).astype(int)
    x1 = int(np.ceil(min(hi[0] + pad[0], frame_shape[1])))
    y1 = int(np.ceil(min(hi[1] + pad[1], frame_shape[0])))
    x0, w = _fast_side(int(x0), x1 - int(x0), frame_shape[1])
    y0, h = _fast_side(int(y0), y1 - int(y0), frame_shape[0])
    return x0, y0, w, h


def border_lines(shape: tuple[int, int], per_side: int = 4) -> np.ndarray:
    """Segments along the canvas border; identical in source and destination they pin it."""
    h, w = shape
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1], [0, 0]], float)
    lines = []
    for c0, c1 in itertools.pairwise(corners):
        t = np.linspace(0, 1, per_side + 1)
        pts = c0 + t[:, None] * (c1 - c0)
        lines.extend(np.stack([pts[:-1], pts[1:]], axis=1))
    return np.array(lines)


def warp_lines(segments: np.ndarray, points: np.ndarray, border: np.ndarray) -> np.ndarray:
    """Line segments ``(L, 2, 2)`` of a shape, border segments appended."""
    return np.concatenate([points[segments], border])


def warp_to_reference(
    frame: np.ndarray,
    canvas_points: np.ndarray,
    reference: np.ndarray,
    segments: np.ndarray,
    similarity: np.ndarray,
    box: tuple[int, int, int, int],
    warp_params: tuple[float, float, float] = (2.0, 2.0, 0.5),
    interpolation: str = "bicubic",
) -> tuple[np.ndarray, np.ndarray]:
    """Warp one frame onto the reference shape, pose removal and field warp in one resampling.

    Parameters
    ----------
    frame : ndarray, shape (H, W, 3), uint8
    canvas_points : ndarray, shape (P, 2)
        The frame's extended points, pose removed, in canvas coordinates.
    reference : ndarray, shape (P, 2)
        The shape to warp onto, canvas coordinates.
    segments : ndarray of int, shape (L, 2)
    similarity : ndarray, shape (2, 3)
        The frame's pose removal (frame to neutral-frame coordinates).
    box : tuple of int
        The canvas in the neutral frame.
    warp_params, interpolation
        As in :func:`align_prototypes`.

    Returns
    -------
    image : ndarray, shape (h, w, 3), float32
        The warped frame, RGB 0..1.
    displacement : ndarray, shape (h, w, 2), float32
        Source minus destination position of every canvas pixel, pose removed.
    """
    shape = (box[3], box[2])
    border = border_lines(shape)
    src_map = field_map(
        warp_lines(segments, reference, border),
        warp_lines(segments, canvas_points, border),
        shape,
        *warp_params,
    )
    grid = np.stack(np.meshgrid(np.arange(shape[1]), np.arange(shape[0])), axis=-1)
    offset = np.array(box[:2], dtype=np.float64)
    frame_map = apply_affine(invert_affine(similarity), src_map + offset).astype(np.float32)
    source = np.asarray(frame, dtype=np.float32) / 255.0
    warped = cv2.remap(
        source,
        frame_map[..., 0],
        frame_map[..., 1],
        _INTERPOLATION[interpolation],
        borderMode=cv2.BORDER_REPLICATE,
    )
    return np.clip(warped, 0.0, 1.0), (src_map - grid).astype(np.float32)


def align_prototypes(
    frames: Sequence[np.ndarray],
    points: np.ndarray,
    scheme: PointScheme,
    neutral: int = 0,
    reference: str = "mean",
    margin: float = 0.12,
    warp_params: tuple[float, float, float] = (2.0, 2.0, 0.5),
    interpolation: str = "bicubic",
    progress: Callable[[Iterable, str], Iterable] | None = None,
) -> Alignment:
    """Align prototype frames onto one reference geometry.

    Parameters
    ----------
    frames : sequence of ndarray, shape (H, W, 3), uint8
        The prototype frames (RGB).
    points : ndarray, shape (n, n_points, 2)
        Their control points in frame coordinates.
    scheme : PointScheme
        What the points mean.
    neutral : int
        Index of the neutral prototype: pose is removed towards it.
    reference : {"mean", "neutral"}
        Reference geometry: the prototypes' mean shape (default) or the neutral's.
    margin : float
        Canvas margin around the face, as a fraction of the face's size.
    warp_params : tuple of float
        Beier–Neely ``(a, b, p)``.
    interpolation : {"bicubic", "lanczos", "bilinear"}
        Resampling kernel.
    progress : callable, optional
        ``progress(iterable, description)`` wrapping the per-prototype loop.

    Returns
    -------
    Alignment
    """
    if reference not in ("mean", "neutral"):
        raise ValueError(f"reference must be 'mean' or 'neutral', got {reference!r}")
    if interpolation not in _INTERPOLATION:
        raise ValueError(
            f"interpolation must be one of {', '.join(_INTERPOLATION)}, got {interpolation!r}"
        )
    n = len(frames)
    frame_shape = frames[0].shape[:2]
    ext = scheme.extend(points)
    stable = list(scheme.stable)
    sims = np.stack([fit_similarity(p[stable], ext[neutral][stable]) for p in ext])
    normed = np.stack([apply_affine(m, p) for m, p in zip(sims, ext, strict=True)])
    box = canvas_box(normed, frame_shape, margin)
    offset = np.array(box[:2], dtype=np.float64)
    canvas_pts = normed - offset
    ref = canvas_pts.mean(axis=0) if reference == "mean" else canvas_pts[neutral].copy()
    shape = (box[3], box[2])
    segments = scheme.segments(ref)
    images = np.empty((n, *shape, 3), dtype=np.float32)
    displacement = np.empty((n, *shape, 2), dtype=np.float32)
    loop = range(n) if progress is None else progress(range(n), "align")
    for i in loop:
        images[i], displacement[i] = warp_to_reference(
            frames[i], canvas_pts[i], ref, segments, sims[i], box, warp_params, interpolation
        )
    return Alignment(
        box=box,
        similarities=sims,
        points=canvas_pts,
        reference=ref,
        segments=segments,
        images=images,
        displacement=displacement,
    )
