from pathlib import Path

import cv2
import numpy as np
import pytest

from facedetail.tracking import (
    DlibTracker,
    interpolate_missing,
    landmark_flow,
    smooth_track,
    track_frames,
)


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
    tracker = DlibTracker()
    np.testing.assert_array_equal(tracker(frame), tracker(view))


@pytest.fixture(scope="module")
def consecutive():
    """The first 40 consecutive frames of man-mouth (the fixture's are 4 frames apart)."""
    from conftest import clip_path

    from facedetail.io import open_source

    return open_source(clip_path("man-mouth")).read(list(range(40)))


def _raw(frames, tracker):
    return np.stack(
        [p if (p := tracker(f)) is not None else np.full((68, 2), np.nan) for f in frames]
    )


def test_following_the_face_agrees_with_detecting_on_every_frame(consecutive):
    every, follow = DlibTracker(redetect_every=1), DlibTracker(redetect_every=10)
    reference, followed = _raw(consecutive, every), _raw(consecutive, follow)
    assert every.detections == 40 and every.checks == 0
    # Detected on frames 0, 10, 20, 30 only: the check on the crop never lost this face.
    assert follow.detections == 4 and follow.checks == 36
    assert not np.isnan(followed).any()
    gap = np.linalg.norm(followed - reference, axis=-1)
    # The tolerance is the reference's own: how far detecting on every frame moves when its
    # detection scale changes by 10 % (its box moves by a HOG cell now and then).
    itself = np.linalg.norm(
        _raw(consecutive, DlibTracker(352, redetect_every=1)) - reference, axis=-1
    )
    assert np.median(gap) <= max(np.median(itself), 1.0)
    assert np.percentile(gap, 95) <= np.percentile(itself, 95)
    assert 0 < gap.max() <= itself.max()  # following is not detecting under another name
    np.testing.assert_array_equal(followed, _raw(consecutive, DlibTracker(redetect_every=10)))


def test_a_followed_face_that_vanishes_is_noticed_on_that_frame(consecutive):
    f = list(consecutive[:12])
    grey = np.full_like(f[0], 128)
    box = DlibTracker(redetect_every=1)._detected_box(f[5])
    covered = f[5].copy()
    x0, y0, x1, y1 = (round(v) for v in box)
    covered[y0:y1, x0:x1] = covered[y0:y1, x0:x1].reshape(-1, 3).mean(axis=0).astype(np.uint8)
    moved = np.ascontiguousarray(np.roll(f[8], 90, axis=1))  # the whole face 90 px to the right
    frames = [f[0], f[1], f[2], grey, f[3], f[4], covered, f[6], f[7], moved, f[9], f[10]]
    reference = _raw(frames, DlibTracker(redetect_every=1))
    gone = np.isnan(reference).any(axis=(1, 2))
    assert gone.tolist() == [i in (3, 6) for i in range(12)]  # what must be seen
    tracker = DlibTracker(redetect_every=100)
    for i, frame in enumerate(frames):
        before = tracker.detections
        points = tracker(frame)
        if i in (3, 6):
            assert points is None, f"frame {i}: the face is gone, but points came back"
        else:
            assert points is not None
        if i in (3, 4, 6, 7, 9, 10):  # lost, back, moved there and back: detected at once
            assert tracker.detections > before, f"frame {i}"
            if points is not None:  # the reference's own detection
                np.testing.assert_array_equal(points, reference[i])
        elif i:
            assert tracker.detections == before, f"frame {i}"  # followed
    _, found = track_frames(frames, DlibTracker(redetect_every=100))
    assert found.tolist() == (~gone).tolist()


def test_redetect_every_must_be_a_positive_integer():
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="redetect_every must be a positive integer"):
            DlibTracker(redetect_every=bad)


def test_no_face_in_a_blank_frame():
    assert DlibTracker()(np.full((240, 320, 3), 128, np.uint8)) is None


def test_interpolation_fills_missing_frames():
    points = np.zeros((5, 2, 2))
    points[:, :, 0] = np.arange(5)[:, None] * 2.0
    found = np.array([True, False, False, True, True])
    points[1:3] = np.nan
    filled = interpolate_missing(points, found)
    np.testing.assert_allclose(filled[:, 0, 0], [0, 2, 4, 6, 8])
    with pytest.raises(ValueError, match="no frame has control points"):
        interpolate_missing(points, np.zeros(5, bool))


def _blink_path(n=40):
    """One point's true path: still, a fast 6-pixel drop over two frames, still again."""
    y = np.zeros(n)
    y[20], y[21:] = 3.0, 6.0
    return np.stack([np.linspace(0, 4, n), y], axis=-1)[:, None, :]  # (n, 1, 2)


def test_smoothing_removes_jitter_and_keeps_fast_motion():
    rng = np.random.default_rng(1)
    truth = _blink_path()
    found = np.ones(len(truth), bool)
    detected = truth + rng.normal(0, 0.7, truth.shape)
    motion = np.zeros_like(truth)
    motion[1:] = np.diff(truth, axis=0) + rng.normal(0, 0.05, (len(truth) - 1, 1, 2))
    ok = np.ones(truth.shape[:2], bool)
    error = smooth_track(detected, found, motion, ok, 4.0) - truth
    assert np.abs(error).std() < 0.5 * np.abs(detected - truth).std()
    assert np.abs(error[19:23]).max() < 1.0  # the drop stays a drop
    # Without a reliable motion (or with strength 0) the detections are kept.
    np.testing.assert_array_equal(smooth_track(detected, found, motion, ~ok, 4.0), detected)
    np.testing.assert_array_equal(smooth_track(detected, found, motion, ok, 0.0), detected)


def test_smoothing_stops_at_frames_without_a_face():
    rng = np.random.default_rng(2)
    points = rng.normal(size=(12, 3, 2))
    found = np.ones(12, bool)
    found[6] = False
    points[6] = np.nan
    motion, ok = np.zeros_like(points), np.ones((12, 3), bool)
    out = smooth_track(points, found, motion, ok)
    assert np.isnan(out[6]).all() and not np.isnan(out[found]).any()
    other = points.copy()
    other[7:] += 100.0  # the other run changes nothing in this one
    np.testing.assert_array_equal(smooth_track(other, found, motion, ok)[:6], out[:6])
    # Zero motion: each run is pulled toward its own mean, and keeps it.
    np.testing.assert_allclose(out[:6].mean(axis=0), points[:6].mean(axis=0))
    assert out[:6].std(axis=0).max() < points[:6].std(axis=0).max()


def test_bad_smoothing_parameters():
    points, found = np.zeros((9, 2, 2)), np.ones(9, bool)
    motion, ok = np.zeros((9, 2, 2)), np.ones((9, 2), bool)
    with pytest.raises(ValueError, match="strength must be finite and >= 0"):
        smooth_track(points, found, motion, ok, -1.0)
    with pytest.raises(ValueError, match="do not match points"):
        smooth_track(points, found, motion[:, :1], ok, 1.0)


def test_flow_measures_a_known_sub_pixel_motion(man_mouth_frames, short_track):
    grey = cv2.cvtColor(np.ascontiguousarray(man_mouth_frames[0]), cv2.COLOR_RGB2GRAY)
    shift = np.float32([[1, 0, 1.5], [0, 1, -0.75]])
    moved = cv2.warpAffine(grey, shift, grey.shape[::-1], flags=cv2.INTER_CUBIC)
    points = short_track[0][0]
    motion, ok = landmark_flow(grey, moved, points)
    assert ok.mean() > 0.9
    np.testing.assert_allclose(np.median(motion[ok], axis=0), [1.5, -0.75], atol=0.05)
    assert np.abs(motion[ok] - [1.5, -0.75]).max() < 0.3
    # On a flat image there is nothing to follow: no motion is kept.
    flat = np.full_like(grey, 128)
    _, ok = landmark_flow(flat, flat, points)
    assert not ok.any()


def test_tracking_with_smoothing_is_deterministic_and_stays_near_dlib(man_mouth_frames):
    frames = man_mouth_frames[:10]
    raw, found = track_frames(frames)
    smoothed, found2 = track_frames(frames, smooth=4.0)
    np.testing.assert_array_equal(found, found2)
    change = np.linalg.norm(smoothed - raw, axis=-1)
    assert 0.05 < np.median(change) < 2.0
    np.testing.assert_array_equal(track_frames(frames, smooth=4.0)[0], smoothed)


class _Drifting:
    """Points moving 0.5 px a frame to the right; none on frame 4."""

    n_points, scheme_name = 9, "markers"

    def __init__(self):
        self.t = 0
        self.base = np.stack(np.meshgrid([20.0, 32.0, 44.0], [20.0, 30.0, 40.0]), -1).reshape(9, 2)

    def __call__(self, frame):
        self.t += 1
        return None if self.t == 5 else self.base + np.array([0.5 * (self.t - 1), 0.0])

    def reset(self):
        self.t = 0


def test_the_flow_worked_out_beside_the_tracker_is_the_flow_frame_after_frame():
    rng = np.random.default_rng(4)
    texture = cv2.GaussianBlur(rng.integers(0, 256, (64, 80, 3), dtype=np.uint8), (5, 5), 1.0)
    shift = [np.float32([[1, 0, 0.5 * t], [0, 1, 0]]) for t in range(9)]
    frames = [cv2.warpAffine(texture, m, (80, 64), flags=cv2.INTER_CUBIC) for m in shift]
    points, found = track_frames(frames, _Drifting(), smooth=4.0)
    # The same, one step after the other.
    raw, _ = track_frames(frames, _Drifting())
    grey = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in frames]
    motion, ok = np.zeros_like(raw), np.zeros(raw.shape[:2], bool)
    for t in range(1, 9):
        if found[t] and found[t - 1]:
            motion[t], ok[t] = landmark_flow(grey[t - 1], grey[t], raw[t - 1])
    assert found.tolist() == [True] * 4 + [False] + [True] * 4 and ok[1:4].any()
    np.testing.assert_array_equal(points, smooth_track(raw, found, motion, ok, 4.0))


class _Source:
    """What align_track reads of a FrameSource."""

    def __init__(self, n, size=(100, 120)):
        self.n, self.size, self.fps, self.path = n, size, 25.0, Path("clip.mp4")

    def __len__(self):
        return self.n


def _track(frames, n_points=5, frame_size=None):
    from facedetail.io import Track

    rng = np.random.default_rng(3)
    base = rng.uniform(30, 70, (n_points, 2))
    pts = np.stack([base + 0.2 * t for t in range(len(frames))])
    return Track(pts, np.ones(len(frames), bool), frame_size=frame_size, frames=np.array(frames))


def test_align_track_lays_rows_over_the_frames():
    from facedetail.tracking import align_track

    track = align_track(_track([2, 3, 5]), _Source(8), "p.csv")
    assert track.points.shape == (8, 5, 2) and track.found.tolist() == [
        False, False, True, True, False, True, False, False
    ]  # fmt: skip
    assert track.fps == 25.0 and track.frame_size == (100, 120)


@pytest.mark.parametrize(
    "frames,size,pattern",
    [
        ([-1, 3, 50], None, "p.csv: frame -1 is out of range"),  # the first bad one, not the max
        ([0, 1, 2], (480, 480), r"points are for 480x480 frames, but clip.mp4 is 120x100"),
    ],
)
def test_align_track_refuses_a_file_for_another_clip(frames, size, pattern):
    from facedetail.errors import InputError
    from facedetail.tracking import align_track

    with pytest.raises(InputError, match=pattern):
        align_track(_track(frames, frame_size=size), _Source(8), "p.csv")


def test_align_track_refuses_points_outside_the_frame_and_wild_points():
    from facedetail.errors import InputError
    from facedetail.tracking import align_track

    track = _track(range(6))
    track.points[4, 2] = (500.0, 20.0)
    with pytest.raises(InputError, match=r"point 2 of frame 4 at \(500.0, 20.0\) lies outside"):
        align_track(track, _Source(8), "p.csv")
    track = _track(range(6))
    track.points[3, 1] += (25.0, -20.0)  # one frame, far from its path, then back
    with pytest.raises(InputError, match=r"point 1 of frame 3 .* a wild point"):
        align_track(track, _Source(8), "p.csv")
    track = _track(range(6))
    track.points[3:, 1] += (25.0, -20.0)  # a fast move that stays is motion, not a spike
    align_track(track, _Source(8), "p.csv")


@pytest.mark.parametrize("value", [-1.0, float("nan"), float("inf"), 1e308])
def test_smoothing_strength_bounds(value):
    from facedetail.errors import InputError
    from facedetail.tracking import check_smooth

    with pytest.raises(InputError, match="--smooth must be a number from 0 to 1000"):
        check_smooth(value, "video")
    assert check_smooth(None, "video") == 10.0 and check_smooth(None, "images") == 0.0


def test_a_face_partly_outside_the_frame_counts_as_not_found():
    class Half:
        n_points, scheme_name = 3, "markers"

        def __call__(self, frame):
            return np.array([[5.0, 5.0], [10.0, 5.0], [frame.shape[1] + 3.0, 8.0]])

        def reset(self):
            pass

    points, found = track_frames([np.zeros((20, 20, 3), np.uint8)] * 2, Half())
    assert not found.any() and np.isnan(points).all()


def test_a_chin_just_below_the_frame_is_tolerated():
    from facedetail.tracking import OUTSIDE_TOLERANCE, inside_frame

    face = np.stack(np.meshgrid(np.linspace(20, 120, 9), np.linspace(10, 110, 9)), -1)
    face = face.reshape(-1, 2)
    assert inside_frame(face, (108, 140))  # the bottom row 2.5 px past the 108-px frame
    assert not inside_frame(face, (112 - 100 * OUTSIDE_TOLERANCE - 2, 140))
    assert not inside_frame(face + np.array([0.0, 60.0]), (112, 140))  # half the face out


def test_gaze_adds_two_points_and_leaves_dlibs_68_as_they_were(short_clip):
    """The irises ride along: the 68 points (smoothed point by point) do not change."""
    from facedetail.io import open_source
    from facedetail.tracking import IrisTracker, gaze_tracker, track_source
    from facedetail.tracking._iris import GAZE_V_RANGE, eye_coordinates

    source = open_source(short_clip)
    plain = track_source(source, ahead=0)
    gaze = track_source(source, ahead=0, gaze=True)
    assert (plain.scheme, gaze.scheme) == ("dlib68", "dlib68_iris")
    assert gaze.points.shape == (len(source), 70, 2)
    np.testing.assert_array_equal(gaze.found, plain.found)
    np.testing.assert_array_equal(gaze.points[:, :68], plain.points)
    # after the smoothing every iris lies inside its eye's opening
    ok = gaze.found
    local = eye_coordinates(gaze.points[ok, :68], gaze.points[ok, 68:])
    assert (local[..., 1] >= GAZE_V_RANGE[0] - 1e-9).all()
    assert (local[..., 1] <= GAZE_V_RANGE[1] + 1e-9).all()
    iris = IrisTracker()
    assert gaze_tracker(iris, gaze=True) is iris and gaze_tracker(iris) is iris
    assert isinstance(gaze_tracker(DlibTracker(), gaze=True), IrisTracker)
