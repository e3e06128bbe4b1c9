"""A synthetic actor: a procedural face with exact control points, for tests and the demo.

The face is drawn once in a canonical pose: skin with pores (band-limited
noise fixed to the skin), a few moles, eyes, lips and an open mouth with
teeth.  Wrinkle layers are drawn in the same canonical coordinates and fade in
with the expression: forehead lines with raised brows, frown lines between
lowered brows, crow's feet with smiles and squints, nasolabial folds with
smiles, lip lines with puckers.  An expression moves the 68 control points
(dlib's layout) of the canonical face, and a piecewise-affine warp on a
Delaunay mesh of the points carries the textured face onto them, so the
control points of every frame are exact.  Nothing here is ever reported as a
measurement of real faces.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage
from scipy.spatial import Delaunay

from .landmarks import scheme_for

__all__ = [
    "EXPRESSIONS",
    "MAX_FRAMES",
    "MAX_SIZE",
    "MIN_FRAMES",
    "MIN_SIZE",
    "SyntheticActor",
    "synthetic_clip",
    "write_demo_inputs",
]

#: Expression parameters (0 = neutral): jaw opening 0..1, smile (+) / pucker (-) -1..1,
#: brow raise (+) / frown (-) -1..1, eye closing 0..1.
EXPRESSIONS = ("jaw", "smile", "brow", "blink_right", "blink_left")

# Canonical 68 points in a unit face box (x right, y down), mouth a little open.
_T = np.linspace(np.pi, 0, 17)
_JAW = np.stack([0.5 + 0.41 * np.cos(_T), 0.42 + 0.53 * np.sin(_T)], axis=1)
_BROW_R = np.array([[0.19, 0.33], [0.25, 0.295], [0.31, 0.285], [0.37, 0.29], [0.43, 0.31]])
_BROW_L = np.array([[1 - x, y] for x, y in _BROW_R[::-1]])
_NOSE = np.array([[0.5, 0.38], [0.5, 0.45], [0.5, 0.52], [0.5, 0.59]])
_NOSTRILS = np.array([[0.43, 0.625], [0.465, 0.64], [0.5, 0.645], [0.535, 0.64], [0.57, 0.625]])
_EYE_R = np.array(
    [[0.245, 0.42], [0.285, 0.397], [0.345, 0.397], [0.39, 0.42], [0.345, 0.443], [0.285, 0.443]]
)
_EYE_L = np.array([[1 - x, y] for x, y in _EYE_R[[3, 2, 1, 0, 5, 4]]])
_LIPS_OUT = np.array(
    [
        [0.37, 0.765],
        [0.415, 0.735],
        [0.46, 0.722],
        [0.5, 0.728],
        [0.54, 0.722],
        [0.585, 0.735],
        [0.63, 0.765],
        [0.585, 0.81],
        [0.54, 0.827],
        [0.5, 0.83],
        [0.46, 0.827],
        [0.415, 0.81],
    ]
)
_LIPS_IN = np.array(
    [
        [0.395, 0.765],
        [0.45, 0.752],
        [0.5, 0.75],
        [0.55, 0.752],
        [0.605, 0.765],
        [0.55, 0.785],
        [0.5, 0.79],
        [0.45, 0.785],
    ]
)
CANONICAL = np.concatenate(
    [_JAW, _BROW_R, _BROW_L, _NOSE, _NOSTRILS, _EYE_R, _EYE_L, _LIPS_OUT, _LIPS_IN]
)


def _displacement(params: dict[str, float]) -> np.ndarray:
    """Motion of the 68 canonical points (unit face box) for expression parameters."""
    d = np.zeros((68, 2))
    opening = max(params.get("jaw", 0.0), 0.0)  # 0: closed (the neutral), 1: wide open
    lower = [7, 8, 9, 55, 56, 57, 58, 59, 65, 66, 67]
    d[lower, 1] += -0.04 + 0.14 * opening
    d[[5, 6, 10, 11], 1] += (-0.04 + 0.14 * opening) * 0.6
    d[[3, 4, 12, 13], 1] += (-0.04 + 0.14 * opening) * 0.25
    d[[61, 62, 63], 1] += 0.005 - 0.01 * opening
    smile = params.get("smile", 0.0)  # +1 smile, -1 pucker
    corners = {48: -1, 60: -1, 54: 1, 64: 1}
    for i, side in corners.items():
        if smile >= 0:
            d[i] += [side * 0.045 * smile, -0.035 * smile]
        else:
            d[i] += [side * 0.05 * smile, 0.0]  # corners move in
    if smile < 0:  # pucker: lips push forward, top and bottom towards the centre
        d[[49, 50, 51, 52, 53, 61, 62, 63], 1] += 0.012 * smile
        d[[55, 56, 57, 58, 59, 65, 66, 67], 1] -= 0.012 * smile
        d[[49, 59], 0] -= 0.025 * smile
        d[[53, 55], 0] += 0.025 * smile
    d[[40, 41, 46, 47], 1] -= 0.012 * max(smile, 0.0)  # cheeks push the lower lids up
    brow = params.get("brow", 0.0)  # +1 raise, -1 frown
    d[17:27, 1] -= 0.05 * brow
    if brow < 0:
        d[[20, 21], 0] -= 0.02 * brow
        d[[22, 23], 0] += 0.02 * brow
    for key, upper, lower_lid in (
        ("blink_right", (37, 38), (40, 41)),
        ("blink_left", (43, 44), (46, 47)),
    ):
        close = max(params.get(key, 0.0), 0.0)
        d[list(upper), 1] += 0.0415 * close
        d[list(lower_lid), 1] -= 0.004 * close
    return d


@dataclass
class SyntheticActor:
    """Renderer of the procedural face.

    Parameters
    ----------
    size : int
        Frame size in pixels (square frames; any size from 96 up).
    seed : int
        Seed of the skin texture (the face's identity).
    """

    size: int = 256
    seed: int = 0

    def __post_init__(self) -> None:
        if self.size < 96:
            raise ValueError(f"the synthetic actor needs at least 96 pixels, got {self.size}")
        s = self.size
        self.scale = 0.62 * s
        self.offset = np.array([0.19 * s, 0.12 * s])
        self.scheme = scheme_for(68)
        self.canonical = self.to_pixels(CANONICAL)
        self._texture, self._wrinkles = self._draw()

    def to_pixels(self, unit: np.ndarray) -> np.ndarray:
        """Unit face-box coordinates to frame pixels."""
        return np.asarray(unit) * self.scale + self.offset

    # ------------------------------------------------------------------ drawing
    def _draw(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        s = self.size
        rng = np.random.default_rng(self.seed)
        yy, xx = np.mgrid[0:s, 0:s].astype(np.float64)
        u = (xx - self.offset[0]) / self.scale
        v = (yy - self.offset[1]) / self.scale
        img = np.empty((s, s, 3))
        img[:] = np.array([0.80, 0.82, 0.84]) - 0.08 * (yy / s)[..., None]  # backdrop
        head = ((u - 0.5) / 0.45) ** 2 + ((v - 0.47) / 0.6) ** 2 < 1.0
        hair = head & (v < 0.16 + 0.06 * np.abs(u - 0.5) ** 0.5) | (
            ((u - 0.5) / 0.5) ** 2 + ((v - 0.35) / 0.55) ** 2 < 1.0
        ) & ~head & (v < 0.55)
        img[hair] = [0.23, 0.16, 0.11]
        skin = head & ~hair
        shade = 1.0 - 0.25 * (((u - 0.5) / 0.45) ** 2 + ((v - 0.5) / 0.62) ** 2)
        shade += 0.05 * np.exp(-(((u - 0.5) / 0.03) ** 2 + ((v - 0.55) / 0.1) ** 2))  # nose
        base = np.array([0.86, 0.66, 0.56])
        img[skin] = base * shade[skin, None]
        # Pores: fine band-limited noise, with a little coarser mottling.
        fine = ndimage.gaussian_filter(rng.normal(size=(s, s)), 0.6 * s / 256)
        coarse = ndimage.gaussian_filter(rng.normal(size=(s, s)), 3.0 * s / 256)
        pores = 0.9 * fine / fine.std() * 0.035 + coarse / coarse.std() * 0.02
        img[skin] *= (1.0 + pores[skin])[:, None]
        for _ in range(6):  # moles
            mu, mv = rng.uniform(0.2, 0.8), rng.uniform(0.5, 0.9)
            if abs(mu - 0.5) < 0.14 and 0.7 < mv < 0.86:
                continue
            r = (0.004 + 0.004 * rng.random()) * self.scale
            dot = np.exp(
                -(
                    (
                        (xx - (mu * self.scale + self.offset[0])) ** 2
                        + (yy - (mv * self.scale + self.offset[1])) ** 2
                    )
                    / r**2
                )
            )
            img *= 1.0 - 0.45 * dot[..., None] * skin[..., None]
        p = self.canonical
        self._poly(img, p[48:60], [0.72, 0.36, 0.38])  # lips
        self._poly(img, p[60:68], [0.18, 0.05, 0.06])  # mouth interior
        teeth = p[60:68].copy()
        teeth[[5, 6, 7], 1] = teeth[[5, 6, 7], 1] * 0.35 + teeth[[1, 2, 3], 1] * 0.65
        teeth[[0, 4], 0] = teeth[[0, 4], 0] * 0.6 + teeth[[1, 3], 0] * 0.4
        self._poly(img, teeth, [0.93, 0.91, 0.86])
        for eye in (p[36:42], p[42:48]):
            self._poly(img, eye, [0.95, 0.94, 0.92])
            centre = eye.mean(axis=0)
            r = 0.022 * self.scale
            iris = (xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 < r**2
            inside = np.zeros((s, s), np.uint8)
            cv2.fillPoly(inside, [np.round(eye * 16).astype(np.int32)], 1, shift=4)
            img[iris & (inside > 0)] = [0.30, 0.22, 0.14]
            img[((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 < (0.4 * r) ** 2) & (inside > 0)] = [
                0.05,
                0.04,
                0.04,
            ]
        for brow in (p[17:22], p[22:27]):
            cv2.polylines(
                img,
                [np.round(brow * 16).astype(np.int32)],
                False,
                (0.25, 0.17, 0.12),
                thickness=max(2, round(0.018 * self.scale)),
                lineType=cv2.LINE_AA,
                shift=4,
            )
        wrinkles = self._draw_wrinkles(u, v, skin)
        return np.clip(img, 0, 1).astype(np.float32), wrinkles

    def _poly(self, img: np.ndarray, pts: np.ndarray, colour) -> None:
        mask = np.zeros(img.shape[:2], np.uint8)
        cv2.fillPoly(mask, [np.round(pts * 16).astype(np.int32)], 1, lineType=cv2.LINE_AA, shift=4)
        soft = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), 0.6)[..., None]
        img[:] = img * (1 - soft) + np.array(colour) * soft

    def _draw_wrinkles(self, u, v, skin) -> dict[str, np.ndarray]:
        """Wrinkle layers (multiplicative darkening, 0..1) in canonical coordinates."""
        width = 1.2 / self.scale  # creases about 1.5 px wide at any frame size

        def line(du):  # a thin crease with a soft lit edge
            return np.exp(-((du / width) ** 2)) - 0.35 * np.exp(
                -(((du - 1.6 * width) / width) ** 2)
            )

        layers = {}
        f = np.zeros_like(u)
        for k, v0 in enumerate((0.17, 0.205, 0.24, 0.27)):
            wave = v0 + 0.006 * np.sin(u * 18 + k)
            f += (
                line(v - wave)
                * ((u > 0.27) & (u < 0.73))
                * np.clip(1 - np.abs(u - 0.5) / 0.24, 0, 1) ** 0.5
            )
        layers["forehead"] = f
        f = np.zeros_like(u)
        for x0 in (0.475, 0.525):
            f += line(u - x0 - 0.02 * (v - 0.33)) * ((v > 0.30) & (v < 0.385))
        layers["frown"] = f
        f = np.zeros_like(u)
        for cx, sign in ((0.235, -1), (0.765, 1)):
            for ang in (-0.45, 0.0, 0.45):
                du = (u - cx) * np.cos(ang) + (v - 0.42) * np.sin(ang)
                dv = -(u - cx) * np.sin(ang) + (v - 0.42) * np.cos(ang)
                f += line(dv) * (du * sign > 0.0) * (du * sign < 0.06)
        layers["crows_feet"] = f
        f = np.zeros_like(u)
        for sign in (-1, 1):
            t = np.clip((v - 0.63) / 0.17, 0, 1)
            curve = 0.5 + sign * (0.075 + 0.06 * t)
            f += line(u - curve) * ((v > 0.63) & (v < 0.81))
        layers["nasolabial"] = f
        f = np.zeros_like(u)
        for x0 in (0.44, 0.48, 0.52, 0.56):
            f += line(u - x0) * (((v > 0.69) & (v < 0.72)) | ((v > 0.835) & (v < 0.865)))
        layers["pucker"] = f
        return {k: (l * skin).astype(np.float32) for k, l in layers.items()}

    def _mesh_map(self, dst: np.ndarray) -> np.ndarray:
        """Piecewise-affine map from frame pixels to the canonical texture.

        The mesh is a Delaunay triangulation of the canonical points and the
        frame border; each triangle maps affinely, so the control points land
        exactly where they are said to be (eyelids close, lips meet).
        """
        s = self.size
        edge = np.linspace(0, s - 1, 5)
        frame_border = np.array(
            [(x, y) for x in edge for y in edge if x in (0, s - 1) or y in (0, s - 1)]
        )
        src_pts = np.concatenate([self.scheme.extend(self.canonical), frame_border])
        dst_pts = np.concatenate([dst, frame_border])
        if not hasattr(self, "_triangles"):
            self._triangles = Delaunay(src_pts).simplices
        owner = np.full((s, s), -1, np.int32)
        for k, tri in enumerate(self._triangles):
            cv2.fillConvexPoly(
                owner,
                np.round(dst_pts[tri] * 16).astype(np.int32),
                int(k),
                lineType=cv2.LINE_8,
                shift=4,
            )
        yy, xx = np.mgrid[0:s, 0:s].astype(np.float64)
        out = np.stack([xx, yy], axis=-1)
        for k, tri in enumerate(self._triangles):
            sel = owner == k
            if not sel.any():
                continue
            a = np.c_[dst_pts[tri], np.ones(3)]
            try:
                m = np.linalg.solve(a, src_pts[tri])  # (3, 2): [x, y, 1] @ m = source
            except np.linalg.LinAlgError:
                continue
            out[sel] = np.c_[xx[sel], yy[sel], np.ones(sel.sum())] @ m
        return out.astype(np.float32)

    # --------------------------------------------------------------- rendering
    def points(
        self, params: dict[str, float], pose: tuple[float, float, float] = (0, 0, 0)
    ) -> np.ndarray:
        """The 68 control points (frame pixels) of an expression and a head pose.

        Parameters
        ----------
        params : dict
            Expression parameters (:data:`EXPRESSIONS`), each in [-1, 1].
        pose : tuple of float
            Head ``(dx, dy, angle)``: translation in pixels, rotation in radians.
        """
        unit = CANONICAL + _displacement(params)
        pts = self.to_pixels(unit)
        dx, dy, angle = pose
        c, s = np.cos(angle), np.sin(angle)
        centre = self.to_pixels(np.array([0.5, 0.5]))
        return (pts - centre) @ np.array([[c, -s], [s, c]]).T + centre + [dx, dy]

    def render(
        self, params: dict[str, float], pose: tuple[float, float, float] = (0, 0, 0)
    ) -> tuple[np.ndarray, np.ndarray]:
        """One frame and its exact control points.

        Returns
        -------
        frame : ndarray, shape (size, size, 3), uint8
        points : ndarray, shape (68, 2)
        """
        smile = params.get("smile", 0.0)
        brow = params.get("brow", 0.0)
        squint = max(params.get("blink_right", 0.0), params.get("blink_left", 0.0))
        strength = {
            "forehead": max(brow, 0.0),
            "frown": max(-brow, 0.0),
            "crows_feet": min(1.0, max(smile, 0.0) + 0.6 * squint),
            "nasolabial": 0.25 + 0.75 * max(smile, 0.0),
            "pucker": max(-smile, 0.0),
        }
        tex = self._texture.copy()
        dark = sum(0.45 * strength[k] * layer for k, layer in self._wrinkles.items())
        tex *= (1.0 - dark)[..., None]
        pts = self.points(params, pose)
        src = self._mesh_map(self.scheme.extend(pts))
        frame = cv2.remap(
            tex, src[..., 0], src[..., 1], cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE
        )
        return np.clip(frame * 255 + 0.5, 0, 255).astype(np.uint8), pts


def synthetic_clip(
    n_frames: int = 120, size: int = 256, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A clip of the synthetic actor making expressions, neutral first.

    Parameters are smooth random curves, so that mouth, brows and eyes move
    independently; the head sways by a few pixels and degrees.

    Returns
    -------
    frames : ndarray, shape (n_frames, size, size, 3), uint8
    points : ndarray, shape (n_frames, 68, 2)
        Exact control points.
    params : ndarray, shape (n_frames, len(EXPRESSIONS))
    """
    actor = SyntheticActor(size, seed)
    rng = np.random.default_rng(seed + 1)
    t = np.linspace(0, 1, n_frames)
    params = np.zeros((n_frames, len(EXPRESSIONS)))
    for k in range(len(EXPRESSIONS)):
        freqs = rng.uniform(0.8, 3.0, 3)
        phases = rng.uniform(0, 2 * np.pi, 3)
        curve = sum(np.sin(2 * np.pi * f * t + p) for f, p in zip(freqs, phases, strict=True))
        curve = curve - curve[0]
        params[:, k] = np.clip(curve / 1.5, -1, 1)
    params[:, [0, 3, 4]] = np.clip(params[:, [0, 3, 4]], 0, 1)  # jaw only opens, eyes only close
    pose = np.stack(
        [
            2.0 * np.sin(2 * np.pi * 0.7 * t),
            1.5 * np.sin(2 * np.pi * 0.45 * t + 1),
            0.03 * np.sin(2 * np.pi * 0.5 * t + 2),
        ],
        axis=1,
    ) * (size / 256)
    pose[0] = 0
    frames, points = [], []
    for p, q in zip(params, pose, strict=True):
        frame, pts = actor.render(dict(zip(EXPRESSIONS, p, strict=True)), tuple(q))
        frames.append(frame)
        points.append(pts)
    return np.stack(frames), np.stack(points), params


#: Smallest demo frame: the face canvas must hold the 64-tile grid and the pyramid.
MIN_SIZE = 128
#: Largest demo frame and clip: the clip is made in memory (120 frames at 2048² are 1.5 GB).
MAX_SIZE = 2048
#: Fewest and most demo frames: the demo chooses 12 prototypes and evaluates frames at least
#: 5 frames from all of them (24 frames leave none; 80 are tested).
MIN_FRAMES, MAX_FRAMES = 80, 1000


def write_demo_inputs(out, n_frames: int = 120, size: int = 256) -> tuple[Path, Path, Path]:
    """Write the demo's inputs into ``out``: the actor's clip, its points and a drive.

    Returns
    -------
    clip, points, drive : Path
        ``actor.mp4``, ``actor_points.json`` (the exact points of every frame) and
        ``drive_points.json`` (a second performance of half the length).
    """
    from .io import Track, write_points, write_video

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    frames, points, _ = synthetic_clip(n_frames, size, seed=0)
    clip = out / "actor.mp4"
    write_video(clip, frames, 30.0)
    track = out / "actor_points.json"
    write_points(track, Track(points, np.ones(len(points), bool), 30.0, (size, size)))
    _, drive_points, _ = synthetic_clip(n_frames // 2, size, seed=7)
    drive = out / "drive_points.json"
    write_points(drive, Track(drive_points, np.ones(len(drive_points), bool), 30.0, (size, size)))
    return clip, track, drive
