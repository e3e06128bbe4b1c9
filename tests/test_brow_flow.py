"""benchmarks/brow_flow.py: a brow moved by a known amount on a textured face is read back."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
brow_flow = pytest.importorskip("brow_flow")


def _face() -> tuple[np.ndarray, np.ndarray]:
    """A 200x200 textured image and 68 points whose eyes are 100 px apart (brows 30 above)."""
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (200, 200)).astype(np.float32), (0, 0), 1.5)
    img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    p = np.zeros((68, 2))
    p[36], p[39], p[42], p[45] = (35, 110), (65, 110), (135, 110), (165, 110)
    p[17:22] = np.column_stack([np.linspace(30, 70, 5), np.full(5, 80.0)])
    p[22:27] = np.column_stack([np.linspace(130, 170, 5), np.full(5, 80.0)])
    p[27], p[33] = (100, 105), (100, 140)
    return np.dstack([img] * 3), p


def _moved(img: np.ndarray, p: np.ndarray, up: float) -> np.ndarray:
    """The left brow's surroundings (within 12 px of its points) moved up by ``up`` px."""
    yy, xx = np.mgrid[0:200, 0:200].astype(np.float32)
    d = np.min([np.hypot(xx - x, yy - y) for x, y in p[22:27]], axis=0)
    m = np.clip((20 - d) / 8, 0, 1)
    m = (m * m * (3 - 2 * m)).astype(np.float32)  # 1 near the brow, 0 from 20 px out
    return cv2.remap(img, xx, yy + up * m, cv2.INTER_CUBIC)


def test_a_brow_moved_up_by_known_subpixel_amounts_is_read_back():
    img, p = _face()
    ups = (0.0, 0.5, 1.0, 2.0, -1.5)
    got = brow_flow.brow_heights_by_flow([img] + [_moved(img, p, u) for u in ups], p)
    io = 100.0
    assert got["brow_left"][0] == 0.0
    assert np.allclose(got["brow_left"][1:] * io, ups, atol=0.05)
    assert np.allclose(got["brow_right"] * io, 0.0, atol=0.05)  # the other brow stayed


def test_open_eye_frames_leave_out_a_blink_and_its_neighbours():
    _, p = _face()
    p[[37, 38]], p[[40, 41]] = (50, 105), (50, 115)
    p[[43, 44]], p[[46, 47]] = (150, 105), (150, 115)
    points = np.repeat(p[None], 12, axis=0)
    points[6, [43, 44], 1] = 112.0  # frame 6: the left eye 3 px open of 10
    keep = brow_flow.open_eye_frames(points)
    margin = brow_flow.BLINK_MARGIN
    assert np.array_equal(np.flatnonzero(~keep), np.arange(6 - margin, 7 + margin))
