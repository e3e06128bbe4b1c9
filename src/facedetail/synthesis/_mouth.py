"""A mouth opened wider than any prototype's: the opening painted as a shaded cavity.

The warp draws a target's mouth opening from the reference's (the prototypes'
interiors, aligned into the mean shape's lip gap).  When the target opens the
mouth wider than every prototype did, that gap holds no interior to show: an
actor filmed with closed lips has a reference gap of a pixel or two, and the
warp stretches the closed lip line over the whole opening, which shows as
vertical streaks of lip colour (woman-eyes driven by man-mouth's shout).
There, the opening is painted instead: the actor's own lip colour darkened, as
a mouth's interior is in the shadow of the lips, darkest under the upper lip and
in the corners, lighter towards the lower lip where a tongue catches the light.
It fades in with how far the target's gap exceeds the widest prototype's, both in
pixels and as a multiple of it, so a mouth within what the prototypes show is left
exactly as the warp draws it: a prototype's teeth drawn twice their height are
still teeth (man-pucker driven by man-mouth's shout, at most 2.2 times his widest;
woman-frown by the same shout, 1.6 times), a closed lip line of 3.3 px drawn
10-19 times its height is streaks (woman-eyes).  The cavity only darkens: where
the warp drew an interior darker than the cavity, that stays.

The fill needs the lips of a named layout (``dlib68``, ``dlib68_iris``); a
marker set has no lips to find and is left as the warp draws it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.interpolate import PchipInterpolator

from ..actor import ActorModel

#: The fill starts where the target's lip gap exceeds every prototype's by this fraction
#: of the reference's mouth width (inner corner to inner corner), and is whole at
#: :data:`FULL`: a gap a few pixels wider than the widest prototype's is still drawn well
#: by stretching it, one wider by a sixth of the mouth is not.
START = 0.05
FULL = 0.15
#: ... and where the target's gap is this many times the widest prototype's, whole at
#: :data:`MAGNIFIED_FULL`: the real interior drawn three times its height and more.
MAGNIFIED = 3.0
MAGNIFIED_FULL = 6.0
#: The cavity's brightness as fractions of the lip colour: under the upper lip, at the lower.
SHADE_TOP = 0.15
SHADE_BOTTOM = 0.45
#: How much darker the cavity is in the mouth corners than in its middle.
CORNER_DARKEN = 0.35
#: Samples of the inner contour from one lip point to the next (the point itself the first).
CONTOUR_SAMPLES = 4
#: The mask's edge blur, in mouth widths (at least a pixel): the lips' inner edge stays soft.
EDGE_BLUR = 0.02


def inner_contour(poly: np.ndarray) -> np.ndarray:
    """The inner lips' outline through their 8 points, as a closed polyline.

    Each lip (corner, three points, corner) is a monotone cubic (PCHIP) in the chord
    length between its points, so the outline is curved along the lips, keeps the mouth
    corners' cusps and, between two points, stays inside the box they span: a natural
    spline bulged 5 px past the corners of a narrow, tall "oh".  The 8 points' own
    polygon shows their straight segments.

    Example
    -------
    >>> square = np.array([[0, 0], [1, -1], [2, -1.2], [3, -1], [4, 0],
    ...                    [3, 1], [2, 1.2], [1, 1]], float)
    >>> outline = inner_contour(square)
    >>> outline.shape, bool(np.allclose(outline[::4], square))
    ((32, 2), True)
    """
    out = []
    for lip in (poly[0:5], np.concatenate([poly[4:], poly[:1]])):
        steps = np.linalg.norm(np.diff(lip, axis=0), axis=1)
        if np.any(steps < 1e-6):  # points on top of each other: no curve through them
            out.append(lip[:-1])
            continue
        u = np.concatenate([[0.0], np.cumsum(steps)])
        spline = PchipInterpolator(u, lip, axis=0)
        at = np.linspace(u[:-1], u[1:], CONTOUR_SAMPLES, endpoint=False, axis=1)
        out.append(spline(at.ravel()))
    return np.concatenate(out)


@dataclass(frozen=True)
class MouthFill:
    """What painting a model's too-wide mouth openings needs (made once per model).

    Attributes
    ----------
    inner : ndarray of int, shape (8,)
        The inner-lip polygon's point indices, the left corner first and the right
        corner fifth (dlib's 60-67).
    gap : tuple of int
        The upper and lower inner-lip midpoints (the mouth opening is their distance).
    colour : ndarray, shape (3,), float32
        The actor's lip colour (RGB, 0..1): the median over the neutral's lips.
    widest : float
        The widest prototype's lip gap, px (its shape with the head pose removed),
        at least half a pixel.
    width : float
        The reference's mouth width, canvas px.
    """

    inner: np.ndarray
    gap: tuple[int, int]
    colour: np.ndarray
    widest: float
    width: float

    @classmethod
    def of(cls, model: ActorModel, neutral_rgb: np.ndarray) -> MouthFill | None:
        """The fill for ``model`` (its aligned neutral ``neutral_rgb``); None without lips.

        Example
        -------
        >>> fill = MouthFill.of(model, neutral_rgb)  # doctest: +SKIP
        """
        scheme = model.scheme
        groups = scheme.groups
        if "inner_lips" not in groups or "outer_lips" not in groups or scheme.lip_gap is None:
            return None
        inner = np.asarray(groups["inner_lips"])
        ref = model.reference
        lips = np.zeros(model.canvas_shape, np.uint8)
        cv2.fillPoly(lips, [np.round(ref[list(groups["outer_lips"])]).astype(np.int32)], 1)
        cv2.fillPoly(lips, [np.round(ref[inner]).astype(np.int32)], 0)
        if not lips.any():  # a degenerate reference: no lip pixels to take a colour from
            return None
        colour = np.median(neutral_rgb[lips.astype(bool)], axis=0).astype(np.float32)
        widest = float(scheme.mouth_opening(model.canvas_points).max())
        width = float(np.linalg.norm(ref[inner[4]] - ref[inner[0]]))
        return cls(inner, scheme.lip_gap, colour, max(widest, 0.5), max(width, 1.0))

    def amount(self, target: np.ndarray) -> float:
        """How much of the cavity the target's opening shows, 0 (none) to 1.

        Example
        -------
        >>> fill.amount(target)  # doctest: +SKIP
        0.0
        """
        # Plain floats: every frame asks, and numpy's scalar calls cost more than the sums.
        (x0, y0), (x1, y1) = target[self.gap[0]].tolist(), target[self.gap[1]].tolist()
        gap = math.hypot(x1 - x0, y1 - y0)
        if not math.isfinite(gap):  # the front ends refuse such points; nothing to paint
            return 0.0
        beyond = ((gap - self.widest) / self.width - START) / (FULL - START)
        stretched = (gap / self.widest - MAGNIFIED) / (MAGNIFIED_FULL - MAGNIFIED)
        return min(max(beyond, 0.0), 1.0) * min(max(stretched, 0.0), 1.0)

    def paint(self, image: np.ndarray, target: np.ndarray) -> float:
        """Paint the cavity into ``image`` (target geometry, RGB 0..1, in place).

        Parameters
        ----------
        image : ndarray, shape (H, W, 3), float32
            The warped canvas.
        target : ndarray, shape (n_extended, 2)
            The target points, canvas coordinates.

        Returns
        -------
        float
            :meth:`amount`: 0 when the image was left as it was.
        """
        alpha = self.amount(target)
        if alpha == 0.0:
            return alpha
        poly = target[self.inner]
        corner0, corner1 = poly[0], poly[4]
        width = max(float(np.linalg.norm(corner1 - corner0)), 1.0)
        blur = max(1.0, EDGE_BLUR * width)
        pad = int(np.ceil(3 * blur)) + 2
        h, w = image.shape[:2]
        x0, y0 = np.maximum(np.floor(poly.min(axis=0)).astype(int) - pad, 0)
        x1, y1 = np.minimum(np.ceil(poly.max(axis=0)).astype(int) + pad + 1, (w, h))
        if x1 <= x0 or y1 <= y0:
            return 0.0
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        # 4 fractional bits (shift=4): the outline to a sixteenth of a pixel
        fixed = np.round((inner_contour(poly) - (x0, y0)) * 16).astype(np.int32)
        cv2.fillPoly(mask, [fixed], 255, cv2.LINE_AA, shift=4)
        cover = cv2.GaussianBlur(mask.astype(np.float32) * (alpha / 255), (0, 0), blur)
        along = (corner1 - corner0) / width
        upper, lower = target[self.gap[0]], target[self.gap[1]]
        down = np.array([-along[1], along[0]])
        if (lower - upper) @ down < 0:  # a mirrored mouth: its corners the other way round
            down = -down
        ys, xs = np.mgrid[y0:y1, x0:x1]
        depth = max(float((lower - upper) @ down), 1.0)
        t = np.clip(((xs - upper[0]) * down[0] + (ys - upper[1]) * down[1]) / depth, 0, 1)
        middle = (corner0 + corner1) / 2
        s = ((xs - middle[0]) * along[0] + (ys - middle[1]) * along[1]) / (width / 2)
        shade = (SHADE_TOP + (SHADE_BOTTOM - SHADE_TOP) * t) * (
            1 - CORNER_DARKEN * np.clip(s * s, 0, 1)
        )
        cavity = shade[..., None].astype(np.float32) * self.colour
        box = image[y0:y1, x0:x1]
        box += cover[..., None] * (np.minimum(cavity, box) - box)
        return alpha
