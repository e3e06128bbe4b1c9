"""Crossed inner lips moved together (tracking's ``lips`` stage)."""

from __future__ import annotations

import numpy as np
import pytest

from facedetail.errors import InputError
from facedetail.tracking import track_frames, uncross_lips


def face(crossed: bool = True) -> np.ndarray:
    """A level face: eyes at y=0, nose bridge above the chin; inner lips 1 px crossed or open."""
    p = np.zeros((68, 2))
    p[36:42], p[42:48], p[27], p[8] = [0, 0], [10, 0], [5, 0], [5, 20]
    p[60], p[64] = [2, 11.5], [8, 11.5]
    upper, lower = (12.0, 11.0) if crossed else (11.0, 12.0)
    p[61:64] = [[4, upper], [5, upper], [6, upper]]
    p[65:68] = [[6, lower], [5, lower], [4.2, lower]]
    return p


def test_a_crossed_pair_meets_at_its_midpoint():
    out = uncross_lips(face())
    np.testing.assert_allclose(out[61], [4.1, 11.5])
    np.testing.assert_allclose(out[67], [4.1, 11.5])
    np.testing.assert_allclose(out[62], out[66])
    moved = np.flatnonzero((out != face()).any(axis=1))
    assert moved.tolist() == [61, 62, 63, 65, 66, 67]


def test_open_lips_are_left_alone():
    np.testing.assert_array_equal(uncross_lips(face(crossed=False)), face(crossed=False))


def test_only_the_crossed_pair_moves():
    p = face(crossed=False)
    p[63, 1], p[65, 1] = 12.5, 11.5  # only 63-65 crosses
    out = uncross_lips(p)
    assert np.flatnonzero((out != p).any(axis=1)).tolist() == [63, 65]


def test_the_face_may_be_upside_down_or_rolled():
    p = face()
    for turn in (np.pi, np.pi / 2, 0.3):
        r = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
        rolled = p @ r.T
        np.testing.assert_allclose(uncross_lips(rolled), uncross_lips(p) @ r.T, atol=1e-12)
    # Eyes listed the other way round (a mirrored face) changes nothing either.
    mirrored = p * [-1, 1]
    np.testing.assert_allclose(uncross_lips(mirrored), uncross_lips(p) * [-1, 1])


def test_a_track_with_missing_faces_and_extra_points():
    track = np.stack([face(), np.full((68, 2), np.nan), face(crossed=False)])
    track = np.concatenate([track, np.ones((3, 2, 2))], axis=1)  # two iris points
    out = uncross_lips(track)
    assert np.isnan(out[1, :68]).all()
    np.testing.assert_allclose(out[0, :68], uncross_lips(face()))
    np.testing.assert_array_equal(out[2], track[2])
    np.testing.assert_array_equal(out[:, 68:], track[:, 68:])


def test_bad_points_are_refused():
    with pytest.raises(InputError, match=r"68 points .* got shape \(40, 2\)"):
        uncross_lips(np.zeros((40, 2)))


class _Crossing:
    """A tracker that always returns the crossed face."""

    n_points, scheme_name = 68, "dlib68"

    def __call__(self, frame):
        return face()

    def reset(self):
        pass


def test_track_frames_uncrosses_when_asked():
    frames = [np.zeros((30, 30, 3), np.uint8)] * 2
    on, _ = track_frames(frames, _Crossing(), lips=True)
    off, _ = track_frames(frames, _Crossing(), lips=False)
    np.testing.assert_allclose(on[0], uncross_lips(face()))
    np.testing.assert_array_equal(off[1], face())


def test_other_schemes_are_not_touched():
    class Other(_Crossing):
        scheme_name = "custom68"

    frames = [np.zeros((30, 30, 3), np.uint8)]
    np.testing.assert_array_equal(track_frames(frames, Other(), lips=True)[0][0], face())
