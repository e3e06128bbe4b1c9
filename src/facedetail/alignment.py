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

*Texture alignment* (the thesis's future work, 6.2) is optional: the control
points pin the features, but between them the skin's fine texture (pores,
freckles) of two prototypes may still lie a pixel or two apart, and the
detail chosen from different prototypes then jumps.  A dense optical flow
(OpenCV's DIS) from the aligned neutral to each aligned prototype, kept only
where it is consistent forwards and backwards, reduced to a robustly fitted
quadratic field over the face (or a strongly smoothed one), limited in
magnitude and faded out over the parts of the face whose motion *is* the
expression (eyes, brows, lips, and any skin the expression moves), is
composed into the prototype's one resampling map.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import cv2
import numba
import numpy as np

from ._beier_neely import field_map
from ._piecewise_affine import mesh, piecewise_affine_map
from .landmarks import PointScheme

__all__ = [
    "ALIGN_METHODS",
    "TEXTURE_METHODS",
    "TONE_METHODS",
    "Alignment",
    "TextureFlow",
    "align_prototypes",
    "apply_affine",
    "face_mask",
    "fit_similarity",
    "normalize_tone",
    "residual_flow",
    "rgb_to_ycc",
    "skin_mask",
    "texture_weight",
    "warp_to_reference",
    "ycc_to_rgb",
]

TONE_METHODS = ("match", "equalize", "none")
TEXTURE_METHODS = ("none", "flow")
ALIGN_METHODS = ("piecewise_affine", "beier_neely")
"""Shape warps of the alignment (:func:`warp_to_reference`'s ``align``)."""
_INTERPOLATION = {
    "bicubic": cv2.INTER_CUBIC,
    "lanczos": cv2.INTER_LANCZOS4,
    "bilinear": cv2.INTER_LINEAR,
}


def fit_similarity(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares similarity (rotation, uniform scale, translation) taking src to dst.

    Leading axes broadcast: a whole track's similarities to one shape are one
    call (1008 frames of man-mouth: 65 ms as a Python loop, 0.2 ms so).

    Parameters
    ----------
    src, dst : ndarray, shape (..., N, 2)
        Corresponding points, N >= 2.

    Returns
    -------
    ndarray, shape (..., 2, 3)
        Affine matrices ``M`` with ``dst ≈ src @ M[..., :2].T + M[..., 2]`` (per frame).

    Example
    -------
    >>> square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    >>> fit_similarity(square, 2 * square + 1).round(6)
    array([[2., 0., 1.],
           [0., 2., 1.]])
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape[-2:] != dst.shape[-2:] or src.shape[-1] != 2:
        raise ValueError(f"point sets differ: {src.shape} and {dst.shape}")
    src, dst = np.broadcast_arrays(src, dst)
    out = np.empty((*src.shape[:-2], 2, 3))
    rows = (-1, *src.shape[-2:])
    _similarity_kernel(
        np.ascontiguousarray(src.reshape(rows)), np.ascontiguousarray(dst.reshape(rows)),
        out.reshape(-1, 2, 3),
    )  # fmt: skip
    return out


@numba.njit(cache=True, nogil=True)
def _similarity_kernel(src, dst, out):  # pragma: no cover - compiled
    """:func:`fit_similarity` of every row of ``src``, ``dst`` (T, N, 2) into ``out`` (T, 2, 3).

    Each sum runs left to right, so a frame alone and in a track give the same
    bits (numpy's reductions reorder their additions with the leading axes'
    sizes).  In real arithmetic, ``a = (p + i q) / denom`` the rotation and
    scale: points on their destination make ``p`` the very sum ``denom`` is
    and ``q`` zero, so the identity comes out exactly.  The tests hold it to
    numpy's least squares.
    """
    n = src.shape[1]
    for t in range(src.shape[0]):
        mxs = mys = mxd = myd = 0.0
        for k in range(n):
            mxs += src[t, k, 0]
            mys += src[t, k, 1]
            mxd += dst[t, k, 0]
            myd += dst[t, k, 1]
        mxs, mys, mxd, myd = mxs / n, mys / n, mxd / n, myd / n
        denom = p = q = 0.0
        for k in range(n):
            cxs, cys = src[t, k, 0] - mxs, src[t, k, 1] - mys
            cxd, cyd = dst[t, k, 0] - mxd, dst[t, k, 1] - myd
            denom += cxs * cxs + cys * cys
            p += cxs * cxd + cys * cyd
            q += cxs * cyd - cys * cxd
        c, s = (p / denom, q / denom) if denom > 0 else (1.0, 0.0)
        out[t, 0, 0], out[t, 0, 1], out[t, 0, 2] = c, -s, mxd - (c * mxs - s * mys)
        out[t, 1, 0], out[t, 1, 1], out[t, 1, 2] = s, c, myd - (s * mxs + c * mys)


def apply_affine(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply 2x3 affine matrices ``(..., 2, 3)`` to points ``(..., N, 2)`` (axes broadcast)."""
    points = np.asarray(points, dtype=np.float64)
    matrix = np.asarray(matrix, dtype=np.float64)
    shift = matrix[:, 2] if matrix.ndim == 2 else matrix[..., None, :, 2]  # one matrix: (..., 2)
    return points @ np.swapaxes(matrix[..., :2], -1, -2) + shift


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


@dataclass(frozen=True)
class TextureFlow:
    """Regularization of the residual texture flow (lengths relative to the face's size).

    The face's size is the square root of the reference face mask's area
    (about 250 px on a 480 px frame of a head and shoulders), so the same
    settings mean the same on any resolution.

    Attributes
    ----------
    smooth : float
        With ``degree=None`` only: Gaussian σ of the normalized convolution
        that smooths the flow into a free field.  It leaves the slowly
        varying part (a patch of skin misplaced by the sparse control points),
        cannot follow a wrinkle or a fold, but does follow a local change of
        the face the points miss (a cheek hollowed by a pucker).
    max_shift : float
        Largest flow magnitude: the flow corrects residual misalignment,
        it never moves skin far.
    margin : float
        Distance from the eyes, brows, lips and the face outline over which
        the flow fades in (zero on them): their motion is the expression.
    motion : float
        Expression motion (the control-point warp's displacement against the
        neutral's, per pixel) at and above which the flow is off, fading in
        below: skin that moves with the expression also deforms in ways the
        points do not pin (a cheek raised by a smile), and registering it
        onto the neutral would undo that.
    consistency : float
        Largest disagreement (px) between the forward flow and the backward
        flow at its end point for a pixel to count: elsewhere (wrinkles that
        one image lacks, shadows) brightness constancy fails.
    detail : float
        Gaussian σ (px) of the low part removed before the flow is measured:
        registration follows the fine texture, not shading or exposure.
    degree : int or None
        The flow is a polynomial field of this degree in x and y (default 2:
        12 numbers for the whole face), fitted robustly (iteratively
        reweighted least squares, Cauchy weights with a 1 px scale) to the
        consistent flow on the allowed skin.  It follows what moves the
        whole face's texture against its points (a head pitched or turned a
        little, the tracker's bias on one frame) and treats a local change
        as an outlier, so it cannot undo a pucker's hollow cheeks or draw a
        dimple.  None: the smoothed free field (``smooth``).  On man-mouth
        the free field cost 0.004-0.005 SSIM in every mode, degree 2 cost
        0.002-0.003 (``facedetail evaluate --max-frames 8``).

    Examples
    --------
    >>> TextureFlow().max_shift
    0.016
    """

    smooth: float = 0.04
    max_shift: float = 0.016
    margin: float = 0.06
    motion: float = 0.04
    consistency: float = 0.5
    detail: float = 4.0
    degree: int | None = 2


def face_size(mask: np.ndarray) -> float:
    """Square root of a mask's area (px): the length texture settings are relative to."""
    return float(np.sqrt(max(int(np.count_nonzero(mask)), 1)))


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def texture_weight(
    shape: tuple[int, int],
    scheme: PointScheme,
    reference: np.ndarray,
    motion: np.ndarray | None = None,
    settings: TextureFlow | None = None,
) -> np.ndarray:
    """Where the residual texture flow may act, 0..1 (1: skin the expression leaves alone).

    Parameters
    ----------
    shape : tuple of int
        ``(height, width)`` of the canvas.
    scheme : PointScheme
    reference : ndarray, shape (P, 2)
        The reference shape (extended points, canvas coordinates).
    motion : ndarray, shape (H, W), optional
        Magnitude (px) of the expression motion of every pixel: the
        prototype's warp displacement minus the neutral's.
    settings : TextureFlow, optional

    Returns
    -------
    ndarray, shape (H, W), float32
        0 on and around the eyes, brows and lips (their motion is the
        expression), at the face outline (background lies beyond it) and
        where ``motion`` reaches ``settings.motion``; rising smoothly to 1
        on still skin.

    Examples
    --------
    >>> from facedetail.landmarks import scheme_for
    >>> pts = np.array([[10, 10], [50, 10], [50, 50], [10, 50.0]])
    >>> w = texture_weight((60, 60), scheme_for(4), pts)
    >>> float(w[30, 30]) > 0.9, float(w[2, 2])
    (True, 0.0)
    """
    settings = settings or TextureFlow()
    face = face_mask(shape, scheme, reference)
    size = face_size(face)
    features = np.zeros(shape, np.uint8)
    groups = scheme.groups
    for poly in scheme.inner_features(reference):
        cv2.fillPoly(features, [np.round(poly * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
    for name in ("outer_lips", "right_eye", "left_eye"):
        if name in groups:
            poly = np.round(reference[list(groups[name])] * 16).astype(np.int32)
            cv2.fillPoly(features, [poly], 1, cv2.LINE_8, 4)
    for name in ("right_brow", "left_brow"):
        if name in groups:
            line = np.round(reference[list(groups[name])] * 16).astype(np.int32)
            cv2.polylines(features, [line], False, 1, 2, cv2.LINE_8, 4)
    features = cv2.dilate(features, np.ones((3, 3), np.uint8))  # every pixel a feature touches
    inside = cv2.distanceTransform(face.astype(np.uint8), cv2.DIST_L2, 5)
    away = cv2.distanceTransform((features == 0).astype(np.uint8), cv2.DIST_L2, 5)
    ramp = max(settings.margin * size, 1.0)
    weight = _smoothstep(np.minimum(inside, away) / ramp)
    if motion is not None:
        weight = weight * _smoothstep(1.0 - np.asarray(motion) / max(settings.motion * size, 1e-6))
    return weight.astype(np.float32)


def _detail_image(luma: np.ndarray, sigma: float, gain: float) -> np.ndarray:
    """The fine part of a luminance image as uint8 (128 is zero), for DIS."""
    luma = np.asarray(luma, dtype=np.float32)
    fine = luma - cv2.GaussianBlur(luma, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    return np.clip(128.0 + gain * fine, 0, 255).astype(np.uint8)


def _dis() -> cv2.DISOpticalFlow:
    return cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)


def _robust_polynomial(
    flow: np.ndarray, confidence: np.ndarray, degree: int, size: float, iterations: int = 6
) -> np.ndarray:
    """A polynomial field of ``degree`` fitted to ``flow`` by IRLS (Cauchy weights, 1 px)."""
    h, w = confidence.shape
    step = max(1, int(size) // 100)  # a few thousand samples are plenty for 12 numbers
    ys, xs = np.nonzero(confidence[::step, ::step] > 0)
    if ys.size < 6 * (degree + 1) ** 2:
        return np.zeros((h, w, 2), np.float32)
    ys, xs = ys * step, xs * step
    centre = np.array([w / 2.0, h / 2.0])
    powers = [(i, j) for i in range(degree + 1) for j in range(degree + 1 - i)]

    def basis(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        u, v = (x - centre[0]) / size, (y - centre[1]) / size
        return np.stack([u**i * v**j for i, j in powers], axis=-1)

    a = basis(xs.astype(np.float64), ys.astype(np.float64))
    f = flow[ys, xs].astype(np.float64)
    prior = confidence[ys, xs].astype(np.float64)
    weights = prior.copy()
    coef = np.zeros((len(powers), 2))
    for _ in range(iterations):
        sw = np.sqrt(weights)[:, None]
        coef = np.linalg.lstsq(a * sw, f * sw, rcond=None)[0]
        residual = np.linalg.norm(a @ coef - f, axis=-1)
        weights = prior / (1.0 + residual**2)  # Cauchy, scale 1 px
    gy, gx = np.mgrid[0:h, 0:w].astype(np.float64)
    return (basis(gx, gy) @ coef).astype(np.float32)


def residual_flow(
    moving: np.ndarray,
    fixed: np.ndarray,
    weight: np.ndarray,
    settings: TextureFlow | None = None,
    size: float | None = None,
) -> np.ndarray:
    """Small, smooth flow ``f`` with ``moving(x + f(x)) ≈ fixed(x)`` where ``weight`` allows.

    DIS optical flow (OpenCV) is measured both ways on the fine part of the
    luminance; pixels where the two disagree by more than
    ``settings.consistency`` px are dropped, the rest, weighted by
    ``weight``, reduced to a robust polynomial field (``settings.degree``)
    or smoothed by a normalized Gaussian convolution (σ =
    ``settings.smooth`` of the face's size), multiplied by ``weight`` and
    limited to ``settings.max_shift`` of the face's size.

    Parameters
    ----------
    moving, fixed : ndarray, shape (H, W)
        Luminance (0..1) of the aligned prototype and of the aligned neutral.
    weight : ndarray, shape (H, W)
        Where the flow may act (:func:`texture_weight`).
    settings : TextureFlow, optional
    size : float, optional
        The face's size in px (default: :func:`face_size` of ``weight > 0``).

    Returns
    -------
    ndarray, shape (H, W, 2), float32
        ``(dx, dy)`` per pixel; exactly 0 where ``weight`` is 0.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> fixed = cv2.GaussianBlur(rng.random((96, 96)).astype(np.float32), (0, 0), 1.5)
    >>> moving = np.roll(fixed, 1, axis=1)  # the texture lies 1 px to the right
    >>> flow = residual_flow(moving, fixed, np.ones((96, 96), np.float32))
    >>> round(float(np.median(flow[20:-20, 20:-20, 0])), 1)
    1.0
    """
    settings = settings or TextureFlow()
    weight = np.asarray(weight, dtype=np.float32)
    size = face_size(weight > 0) if size is None else size
    shape = weight.shape
    out = np.zeros((*shape, 2), np.float32)
    if not (weight > 0).any():
        return out
    fixed = np.asarray(fixed, dtype=np.float32)
    moving = np.asarray(moving, dtype=np.float32)
    fine = fixed - cv2.GaussianBlur(fixed, (0, 0), settings.detail)
    spread = float(np.std(fine[weight > 0])) or 1.0
    gain = 40.0 / spread  # about ±3 σ of the detail over the uint8 range
    a = _detail_image(fixed, settings.detail, gain)
    b = _detail_image(moving, settings.detail, gain)
    dis = _dis()
    forward = dis.calc(a, b, None)
    backward = dis.calc(b, a, None)
    grid = np.stack(np.meshgrid(np.arange(shape[1]), np.arange(shape[0])), axis=-1)
    ends = (grid + forward).astype(np.float32)
    back = cv2.remap(backward, ends[..., 0], ends[..., 1], cv2.INTER_LINEAR, cv2.BORDER_REPLICATE)
    consistent = np.linalg.norm(forward + back, axis=-1) <= settings.consistency
    confidence = weight * consistent
    if settings.degree is not None:
        smooth = _robust_polynomial(forward, confidence, settings.degree, size)
    else:
        sigma = max(settings.smooth * size, 0.5)
        den = cv2.GaussianBlur(confidence, (0, 0), sigma)
        num = cv2.GaussianBlur(forward * confidence[..., None], (0, 0), sigma)
        smooth = np.where(den[..., None] > 1e-4, num / np.maximum(den, 1e-4)[..., None], 0.0)
    flow = smooth * weight[..., None]
    limit = settings.max_shift * size
    norm = np.linalg.norm(flow, axis=-1, keepdims=True)
    flow = flow * np.minimum(1.0, limit / np.maximum(norm, 1e-12))
    out[:] = flow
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
        Source minus destination position (pose removed) of every canvas
        pixel under the control-point warp alone: the expression's motion,
        which the region analysis correlates (the texture flow is, by
        construction, not expression).
    texture_flow : ndarray, shape (n, H, W, 2), float32, or None
        The residual texture flow composed into each prototype's map (zero
        for the neutral); None without texture alignment.
    """

    box: tuple[int, int, int, int]
    similarities: np.ndarray
    points: np.ndarray
    reference: np.ndarray
    segments: np.ndarray
    images: np.ndarray
    displacement: np.ndarray
    texture_flow: np.ndarray | None = None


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
    flow: np.ndarray | None = None,
    align: str = "piecewise_affine",
) -> tuple[np.ndarray, np.ndarray]:
    """Warp one frame onto the reference shape, pose removal and shape warp in one resampling.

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
    flow : ndarray, shape (h, w, 2), optional
        A residual flow on the canvas (:func:`residual_flow`): the output at
        ``x`` is what the plain warp gives at ``x + flow(x)``.  It is
        composed into the map (the smooth map is interpolated, bilinearly),
        so the frame is still resampled once.
    align : {"piecewise_affine", "beier_neely"}
        The shape warp (:data:`ALIGN_METHODS`): affine on every triangle of
        the reference points' mesh (the one the synthesis warp uses, so that
        a synthesis sends every reference pixel back where it came from), or
        Beier–Neely's field warp with ``warp_params``.

    Returns
    -------
    image : ndarray, shape (h, w, 3), float32
        The warped frame, RGB 0..1.
    displacement : ndarray, shape (h, w, 2), float32
        Source minus destination position of every canvas pixel, pose
        removed, under the control-point warp (without ``flow``).

    Examples
    --------
    >>> from facedetail.landmarks import scheme_for
    >>> frame = np.zeros((40, 40, 3), np.uint8)
    >>> pts = np.array([[10, 10], [30, 10], [30, 30], [10, 30.0]])
    >>> sim = fit_similarity(pts, pts)
    >>> image, disp = warp_to_reference(frame, pts, pts, scheme_for(4).segments(pts), sim,
    ...                                 (0, 0, 40, 40))
    >>> image.shape, float(abs(disp).max()) < 1e-3
    ((40, 40, 3), True)
    """
    shape = (box[3], box[2])
    if align == "piecewise_affine":
        src_map = piecewise_affine_map(mesh(reference, shape), reference, canvas_points)
    elif align == "beier_neely":
        border = border_lines(shape)
        src_map = field_map(
            warp_lines(segments, reference, border),
            warp_lines(segments, canvas_points, border),
            shape,
            *warp_params,
        )
    else:
        raise ValueError(f"align must be one of {', '.join(ALIGN_METHODS)}, got {align!r}")
    grid = np.stack(np.meshgrid(np.arange(shape[1]), np.arange(shape[0])), axis=-1)
    displacement = (src_map - grid).astype(np.float32)
    if flow is not None:
        at = (grid + np.asarray(flow, dtype=np.float32)).astype(np.float32)
        src_map = cv2.remap(
            src_map, at[..., 0], at[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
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
    return np.clip(warped, 0.0, 1.0), displacement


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
    texture: str = "none",
    texture_settings: TextureFlow | None = None,
    align: str = "piecewise_affine",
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
    texture : {"none", "flow"}
        ``"flow"`` registers every prototype's skin texture onto the aligned
        neutral's by a residual flow (:func:`residual_flow`, limited by
        :func:`texture_weight`), composed into its one resampling map.
    texture_settings : TextureFlow, optional
        The flow's regularization.
    align : {"piecewise_affine", "beier_neely"}
        The shape warp onto the reference (:func:`warp_to_reference`).

    Returns
    -------
    Alignment

    Examples
    --------
    >>> from facedetail.landmarks import scheme_for
    >>> frame = (np.random.default_rng(0).random((64, 64, 3)) * 255).astype(np.uint8)
    >>> pts = np.array([[[16, 16], [48, 16], [48, 48], [16, 48.0]]] * 3)
    >>> al = align_prototypes([frame] * 3, pts, scheme_for(4), texture="flow")
    >>> al.texture_flow.shape == (*al.images.shape[:3], 2)
    True
    >>> float(np.abs(al.texture_flow).max()) < 0.05  # identical textures: nothing to correct
    True
    """
    if reference not in ("mean", "neutral"):
        raise ValueError(f"reference must be 'mean' or 'neutral', got {reference!r}")
    if interpolation not in _INTERPOLATION:
        raise ValueError(
            f"interpolation must be one of {', '.join(_INTERPOLATION)}, got {interpolation!r}"
        )
    if texture not in TEXTURE_METHODS:
        raise ValueError(f"texture must be one of {', '.join(TEXTURE_METHODS)}, got {texture!r}")
    if align not in ALIGN_METHODS:
        raise ValueError(f"align must be one of {', '.join(ALIGN_METHODS)}, got {align!r}")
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
    flows = np.zeros((n, *shape, 2), np.float32) if texture == "flow" else None

    def warp(i: int, flow: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        return warp_to_reference(
            frames[i],
            canvas_pts[i],
            ref,
            segments,
            sims[i],
            box,
            warp_params,
            interpolation,
            flow,
            align,
        )

    order = [neutral, *(i for i in range(n) if i != neutral)]  # the neutral first: the target
    loop = order if progress is None else progress(order, "align")
    fixed = None
    size = face_size(face_mask(shape, scheme, ref))
    for i in loop:
        images[i], displacement[i] = warp(i)
        if flows is None:
            continue
        if i == neutral:
            fixed = rgb_to_ycc(images[i])[..., 0]
            continue
        motion = np.linalg.norm(displacement[i] - displacement[neutral], axis=-1)
        weight = texture_weight(shape, scheme, ref, motion, texture_settings)
        moving = rgb_to_ycc(images[i])[..., 0]
        flows[i] = residual_flow(moving, fixed, weight, texture_settings, size)
        images[i], _ = warp(i, flows[i])  # the one resampling, from the frame itself
    return Alignment(
        box=box,
        similarities=sims,
        points=canvas_pts,
        reference=ref,
        segments=segments,
        images=images,
        displacement=displacement,
        texture_flow=flows,
    )
