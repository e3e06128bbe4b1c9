"""Putting a synthesized frame into the picture: head pose and side by side.

Pure functions of one frame each, so that any process can finish frame t of
an animation from the rendered frame and the drive's values for t alone
(:attr:`facedetail.driving.Drive.pose`).

Head pose
---------
Synthesis renders the face in the actor's neutral head position, on the
neutral frame's background.  :func:`posed` moves the whole rendered frame by
the driver's in-plane head motion (a similarity: rotation, uniform scale,
translation) about the actor's neutral framing.  Moving a frame uncovers its
border; the uncovered strip is filled from the frame's edge, extended outwards
and blurred (or mirrored, ``fill="reflect"``): a constant colour reads as a
seam, and a zoom would crop the actor's framing in every frame.
:func:`hole_fraction` says how much of the frame the fill covers.
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np

__all__ = ["FILLS", "IDENTITY", "Fill", "hole_fraction", "posed", "side_by_side"]

Fill = Literal["blur", "reflect"]
FILLS = ("blur", "reflect")
#: Gaussian σ (px) of the blurred border fill: wide enough that a mirrored ear or
#: shoulder is not recognisable, narrow enough to keep the background's colours.
BLUR_SIGMA = 12.0
#: Width (px) over which the blurred fill is blended into the moved frame.
FEATHER = 6.0

#: The similarity that does not move the frame (``pose="neutral"``).
IDENTITY = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _check_similarity(similarity: np.ndarray) -> np.ndarray:
    m = np.asarray(similarity, dtype=np.float64)
    if m.shape != (2, 3):
        raise ValueError(f"a similarity is a 2x3 matrix, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise ValueError("the similarity has a value that is not a number")
    return m


def posed(frame: np.ndarray, similarity: np.ndarray, fill: Fill = "blur") -> np.ndarray:
    """The frame moved by ``similarity``, its uncovered border filled from the frame.

    Parameters
    ----------
    frame : ndarray, shape (H, W, 3), uint8
        A rendered frame, the head in the actor's neutral position.
    similarity : ndarray, shape (2, 3)
        Maps neutral-frame coordinates to output coordinates (``out = M @ [x, y, 1]``),
        as :attr:`facedetail.driving.Drive.pose` holds it.
    fill : {"blur", "reflect"}
        How the uncovered border is filled: ``reflect`` mirrors the frame at
        its edge; ``blur`` (default) extends the edge outwards (each border
        pixel repeated) and blurs it, blended in over a few pixels, so a wide
        strip shows the colours at the frame's edge and nothing from inside it
        (a mirror shows the hair of a head moved down, or an ear).

    Returns
    -------
    ndarray, shape (H, W, 3), uint8
        Same size as ``frame``; the very frame (a copy) when ``similarity`` is the
        identity, so ``pose="neutral"`` changes no pixel.

    Example
    -------
    >>> img = np.zeros((4, 6, 3), np.uint8); img[:, 0] = 255
    >>> shift = np.array([[1.0, 0, 1], [0, 1.0, 0]])  # one pixel to the right
    >>> posed(img, shift, "reflect")[0, :, 0].tolist()  # column 0 mirrors column 1
    [0, 255, 0, 0, 0, 0]
    """
    m = _check_similarity(similarity)
    frame = np.asarray(frame)
    if np.array_equal(m, IDENTITY):
        return frame.copy()
    if fill not in FILLS:
        raise ValueError(f"fill must be one of {FILLS}, got {fill!r}")
    h, w = frame.shape[:2]
    # The edge extended outwards (each border pixel repeated) for "blur", not mirrored: a
    # mirror brings into a strip as wide as the head moved whatever lies that far inside
    # the edge, and the hair above a head moved down by 50 px came out as a dark blur
    # floating over it.  Inside the frame the two borders give the same pixels.
    border = cv2.BORDER_REFLECT_101 if fill == "reflect" else cv2.BORDER_REPLICATE
    out = cv2.warpAffine(frame, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=border)
    if fill == "reflect":
        return out
    covered = cv2.warpAffine(
        np.ones((h, w), np.float32), m, (w, h), flags=cv2.INTER_LINEAR, borderValue=0.0
    )
    hole = covered < 1.0 - 1e-3
    if not hole.any():
        return out
    # The blend reaches FEATHER px into the covered frame, so the edge of the moved
    # frame is not a hard line; outside it only the blurred edge shows.
    alpha = cv2.GaussianBlur(hole.astype(np.float32), (0, 0), FEATHER / 2)
    alpha = np.maximum(alpha, hole)[..., None]
    # Blurred at a quarter of the size (then enlarged): the same look at 1/16 of the cost.
    small = cv2.resize(out, (max(1, w // 4), max(1, h // 4)), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), BLUR_SIGMA / 4, borderType=cv2.BORDER_REPLICATE)
    blurred = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR).astype(np.float32)
    mixed = out + (blurred - out) * alpha
    return np.clip(np.rint(mixed), 0, 255).astype(np.uint8)


def hole_fraction(similarity: np.ndarray, size: tuple[int, int]) -> float:
    """Fraction of the output that moving a frame by ``similarity`` uncovers.

    What a constant fill would show, and :func:`posed` fills from the frame's edge:
    the pixels whose source (through the inverse similarity) lies outside
    the frame.

    Parameters
    ----------
    similarity : ndarray, shape (2, 3)
    size : tuple of int
        ``(height, width)`` of the frame.

    Returns
    -------
    float
        In [0, 1].

    Example
    -------
    >>> hole_fraction(np.array([[1.0, 0, 2], [0, 1.0, 0]]), (10, 10))
    0.2
    """
    m = _check_similarity(similarity)
    h, w = size
    inv = cv2.invertAffineTransform(m)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    sx = inv[0, 0] * xs + inv[0, 1] * ys + inv[0, 2]
    sy = inv[1, 0] * xs + inv[1, 1] * ys + inv[1, 2]
    eps = 1e-9
    outside = (sx < -eps) | (sx > w - 1 + eps) | (sy < -eps) | (sy > h - 1 + eps)
    return float(outside.mean())


def side_by_side(driver_frame: np.ndarray, result_frame: np.ndarray) -> np.ndarray:
    """Driver | result in one frame: the driver scaled to the result's height, on the left.

    The driver keeps its aspect ratio (its width is scaled with its height,
    rounded to whole pixels); shrinking averages pixels (``INTER_AREA``), enlarging
    interpolates (``INTER_LINEAR``).

    Parameters
    ----------
    driver_frame : ndarray, shape (h, w, 3), uint8
        The driving video's frame.
    result_frame : ndarray, shape (H, W, 3), uint8
        The synthesized frame.

    Returns
    -------
    ndarray, shape (H, round(w * H / h) + W, 3), uint8

    Example
    -------
    >>> side_by_side(np.zeros((8, 4, 3), np.uint8), np.ones((4, 4, 3), np.uint8)).shape
    (4, 6, 3)
    """
    driver_frame = np.asarray(driver_frame, dtype=np.uint8)
    result_frame = np.asarray(result_frame, dtype=np.uint8)
    h, w = driver_frame.shape[:2]
    height = result_frame.shape[0]
    if h != height:
        width = max(1, round(w * height / h))
        method = cv2.INTER_AREA if height < h else cv2.INTER_LINEAR
        driver_frame = cv2.resize(driver_frame, (width, height), interpolation=method)
    return np.ascontiguousarray(np.hstack([driver_frame, result_frame]))
