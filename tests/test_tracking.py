import numpy as np
import pytest

from facedetail.tracking import LandmarkTracker, interpolate_missing, track_frames


def test_dlib_finds_68_points_on_real_frames_deterministically(man_mouth_frames):
    frames = man_mouth_frames[:6]
    points, found = track_frames(frames)
    assert found.all() and points.shape == (6, 68, 2)
    h, w = frames.shape[1:3]
    assert np.all((points >= 0).all(axis=-1) & (points[..., 0] < w) & (points[..., 1] < h))
    # Face geometry is sane: eyes above the nose above the mouth.
    assert points[0, 36:48, 1].mean() < points[0, 30, 1] < points[0, 48:68, 1].mean()
    again, _ = track_frames(frames)
    np.testing.assert_array_equal(points, again)


def test_non_contiguous_frames_give_the_same_points(man_mouth_frames):
    frame = np.ascontiguousarray(man_mouth_frames[3])
    wide = np.zeros((frame.shape[0], frame.shape[1] * 2, 3), np.uint8)
    wide[:, ::2] = frame
    view = wide[:, ::2]  # the same pixels, not C-contiguous (like decoded video frames)
    assert not view.flags["C_CONTIGUOUS"]
    tracker = LandmarkTracker()
    np.testing.assert_array_equal(tracker(frame), tracker(view))


def test_no_face_in_a_blank_frame():
    assert LandmarkTracker()(np.full((240, 320, 3), 128, np.uint8)) is None


def test_interpolation_fills_missing_frames():
    points = np.zeros((5, 2, 2))
    points[:, :, 0] = np.arange(5)[:, None] * 2.0
    found = np.array([True, False, False, True, True])
    points[1:3] = np.nan
    filled = interpolate_missing(points, found)
    np.testing.assert_allclose(filled[:, 0, 0], [0, 2, 4, 6, 8])
    with pytest.raises(ValueError, match="no frame has control points"):
        interpolate_missing(points, np.zeros(5, bool))
