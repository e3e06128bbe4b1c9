"""A target that reaches the canvas's edge: the warp extended into the frame around it.

The canvas is the box around every prototype's face (and a margin), and the
piecewise-affine mesh pins its border with a ring of points.  A target outside
what the prototypes did, such as a shout driving an actor filmed with closed
lips, can bring the chin down to that border or past it; the warped face is then
cut off at the box's edge and pasted over the neutral frame's own neck, which
shows as a horizontal seam across it.  Here, when the target comes closer to a
side than half the reference's own distance to it, that side of the output
reaches further into the frame by the shortfall: the ring points on that side
move out with it (the same triangles), and the source there is the neutral frame
itself, which is what the canvas shows at its border (the ring holds it in place
when the prototypes are aligned).  The reach grows from zero in whole pixels, so
a target that stays clear of the border is rendered exactly as before, and one
that comes near it is not switched abruptly to another warp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._piecewise_affine import Mesh

#: A side reaches out once the target is closer to it than this fraction of the
#: reference's own distance to it (the background between them squeezed to half).
CLEARANCE = 0.5


def clearances(reference: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Per side (left, top, right, bottom), the distance below which it reaches out, px.

    Example
    -------
    >>> clearances(np.array([[10.0, 20.0], [30.0, 40.0]]), (50, 60)).tolist()
    [5.0, 10.0, 14.5, 4.5]
    """
    h, w = shape
    lo, hi = reference.min(axis=0), reference.max(axis=0)
    return CLEARANCE * np.array([lo[0], lo[1], w - 1 - hi[0], h - 1 - hi[1]], dtype=np.float64)


def reach(
    target: np.ndarray,
    clearance: np.ndarray,
    shape: tuple[int, int],
    box: tuple[int, int, int, int],
    frame_size: tuple[int, int],
) -> tuple[int, int, int, int]:
    """How far (px: left, top, right, bottom) the output reaches past the canvas for ``target``.

    Parameters
    ----------
    target : ndarray, shape (P, 2)
        The target points (without the ring), canvas coordinates.
    clearance : ndarray, shape (4,)
        :func:`clearances` of the model.
    shape : tuple of int
        The canvas's ``(height, width)``.
    box : tuple of int
        The canvas's place in the frame, ``(x0, y0, width, height)``.
    frame_size : tuple of int
        The frame's ``(height, width)``: no side reaches past it.

    Example
    -------
    >>> c = np.array([5.0, 5.0, 5.0, 5.0])
    >>> reach(np.array([[10.0, 10.0], [20.0, 48.0]]), c, (50, 30), (100, 100, 30, 50), (400, 400))
    (0, 0, 0, 4)
    """
    # Plain floats (every frame asks): 5 against 28 us with numpy's small-array calls.
    h, w = shape
    x0, y0, bw, bh = box
    fh, fw = frame_size
    (lx, ly), (hx, hy) = target.min(axis=0).tolist(), target.max(axis=0).tolist()
    gaps = (lx, ly, w - 1 - hx, h - 1 - hy)
    room = (x0, y0, fw - (x0 + bw), fh - (y0 + bh))
    left, top, right, bottom = (
        int(min(max(math.ceil(c - g), 0), r))
        for c, g, r in zip(clearance.tolist(), gaps, room, strict=True)
    )
    return left, top, right, bottom


def grown_box(
    box: tuple[int, int, int, int], sides: tuple[int, int, int, int]
) -> tuple[int, int, int, int]:
    """``box`` ``(x0, y0, width, height)`` grown by ``sides`` (left, top, right, bottom).

    Example
    -------
    >>> grown_box((10, 20, 30, 40), (1, 2, 3, 4))
    (9, 18, 34, 46)
    """
    x0, y0, bw, bh = box
    left, top, right, bottom = sides
    return (x0 - left, y0 - top, bw + left + right, bh + top + bottom)


def reached_mesh(base: Mesh, sides: tuple[int, int, int, int]) -> Mesh:
    """``base``'s triangles with its ring moved onto the border of the canvas grown by ``sides``.

    The vertices are in the grown canvas's coordinates (the points shifted by
    ``(left, top)``).  A ring point moves only across the sides it lies on, out to
    their new place: the points of a side that does not grow stay where they were on
    the canvas, so a chin reaching down changes nothing at the top of the face.

    Example
    -------
    >>> from facedetail._piecewise_affine import mesh
    >>> base = mesh(np.array([[10.0, 10.0], [20.0, 12.0], [15.0, 20.0]]), (32, 32))
    >>> grown = reached_mesh(base, (0, 0, 0, 8))
    >>> grown.shape, float(grown.ring[:, 1].max()), sorted(set(grown.ring[:, 0].tolist()))
    ((40, 32), 39.0, [0.0, 7.75, 15.5, 23.25, 31.0])
    """
    left, top, right, bottom = sides
    h, w = base.shape
    grown = (h + top + bottom, w + left + right)
    ring = base.ring + np.array([left, top], dtype=np.float64)
    for axis, low, high, end in ((0, 0, w - 1, grown[1] - 1), (1, 0, h - 1, grown[0] - 1)):
        ring[base.ring[:, axis] == low, axis] = 0
        ring[base.ring[:, axis] == high, axis] = end
    return Mesh(grown, ring, base.triangles)


@dataclass(frozen=True)
class Placement:
    """Where one target's face goes in the frame (:meth:`Synthesizer.placement`).

    Attributes
    ----------
    map : ndarray, shape (H, W, 2), float32
        For :func:`cv2.remap`: the source of every pixel of the box, in the reference
        geometry shifted by the growth on the left and top.
    box : tuple of int
        ``(x0, y0, width, height)`` in the frame: the model's box, grown by ``sides``.
    sides : tuple of int
        The growth (left, top, right, bottom), px; all 0 for the model's own box.
    alpha : ndarray, shape (H, W), float32
        The paste ramp over the box.
    """

    map: np.ndarray
    box: tuple[int, int, int, int]
    sides: tuple[int, int, int, int]
    alpha: np.ndarray

    @property
    def grown(self) -> bool:
        """Whether the box is larger than the model's."""
        return any(self.sides)


def side_ramp(shape: tuple[int, int], ramp: float, sides: tuple[int, int, int, int]) -> np.ndarray:
    """1 inside a ``shape`` box, fading to 0 over ``ramp`` px at the sides that grow (float32).

    How the canvas is laid over the neutral frame that surrounds it in a grown source:
    the aligned neutral differs from the filmed one a few pixels in from the canvas's
    border (up to 16 grey levels on woman-eyes), which the grown warp would otherwise
    draw as a faint edge; the sides that do not grow keep the canvas as it is.

    Example
    -------
    >>> side_ramp((3, 4), 2.0, (0, 0, 0, 5)).tolist()
    [[1.0, 1.0, 1.0, 1.0], [0.5, 0.5, 0.5, 0.5], [0.0, 0.0, 0.0, 0.0]]
    """
    left, top, right, bottom = (s > 0 for s in sides)

    def distance(n: int, low: bool, high: bool) -> np.ndarray:
        at = np.arange(n, dtype=np.float32)
        far = np.full(n, np.inf, np.float32)
        return np.minimum(at if low else far, at[::-1] if high else far)

    edge = np.minimum.outer(distance(shape[0], top, bottom), distance(shape[1], left, right))
    return np.clip(edge / np.float32(ramp), 0.0, 1.0).astype(np.float32)


def paste_ramp(shape: tuple[int, int], ramp: float) -> np.ndarray:
    """0 at the border of a ``shape`` box, 1 ``ramp`` px in (float32): a seamless paste.

    Example
    -------
    >>> paste_ramp((4, 6), 2.0)[0].tolist(), float(paste_ramp((4, 6), 2.0)[1, 1])
    ([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.5)
    """
    return side_ramp(shape, ramp, (1, 1, 1, 1))  # every side fades
