"""driving: head pose of a drive, frame ranges, side by side, and the drive's sound."""

from __future__ import annotations

import json
from pathlib import Path

import av
import cv2
import numpy as np
import pytest
from _synthetic_model import synthetic_model

from facedetail.alignment import apply_affine, fit_similarity
from facedetail.animation import plan, render
from facedetail.composite import posed
from facedetail.driving import (
    check_side_by_side,
    driver_pose,
    frame_range,
    load_drive,
    render_drive,
    target_from_file,
)
from facedetail.errors import InputError
from facedetail.io import AudioSource, audio_source, open_source, write_video
from facedetail.synthesis import Synthesizer

FPS = 30.0


def _similarity(angle_deg: float, scale: float, tx: float, ty: float, centre) -> np.ndarray:
    m = cv2.getRotationMatrix2D(tuple(float(c) for c in centre), angle_deg, scale)
    m[:, 2] += (tx, ty)
    return m


def _write_points(path: Path, points: np.ndarray) -> Path:
    path.write_text(json.dumps({"points": np.asarray(points).tolist(), "fps": FPS}))
    return path


@pytest.fixture(scope="module")
def synth():
    return Synthesizer(synthetic_model().model)


def _posed_points(points: np.ndarray, poses: list[np.ndarray]) -> np.ndarray:
    return np.stack([apply_affine(m, p) for m, p in zip(poses, points, strict=True)])


# ------------------------------------------------------------------ pose


def test_own_points_pose_is_the_similarity_applied_to_them():
    sm = synthetic_model()
    model = sm.model
    neutral = model.points[0]
    poses = [
        _similarity(a, s, tx, ty, neutral.mean(0))
        for a, s, tx, ty in [(0, 1, 0, 0), (4, 1.05, 3, -2), (-6, 0.95, -5, 4)]
    ]
    points = _posed_points(np.stack([neutral] * 3), poses)
    got = driver_pose(points, model)
    assert np.allclose(got, np.stack(poses), atol=1e-9)


def test_retargeted_pose_is_the_drivers_motion_carried_into_the_actor():
    model = synthetic_model().model
    actor = model.points[0]
    stable = list(model.scheme.stable)
    # A driver twice the actor's size, turned and elsewhere; it then moves its head.
    to_driver = _similarity(20, 2.0, 40, -30, actor.mean(0))
    base = apply_affine(to_driver, actor)
    motion = [
        _similarity(a, s, tx, ty, base.mean(0))
        for a, s, tx, ty in [(0, 1, 0, 0), (5, 1.04, 8, 2), (-3, 0.97, -6, 10)]
    ]
    driver = _posed_points(np.stack([base] * 3), motion)
    pose = driver_pose(driver, model, driver_neutral=0)
    to_actor = fit_similarity(base[stable], actor[stable])
    for t in range(3):
        # The actor's neutral face, posed, lands on the driver's face seen in the actor's frame.
        assert np.allclose(
            apply_affine(pose[t], actor), apply_affine(to_actor, driver[t]), atol=1e-6
        )
        # Same rotation and scale as the driver's motion.
        assert np.allclose(pose[t][:, :2], motion[t][:, :2], atol=1e-9)


def test_drive_with_pose_driver_moves_the_output_by_the_known_similarity(tmp_path, synth):
    sm = synthetic_model()
    model = sm.model
    # Two expressions with the head in the neutral's position, then moved by (6, 4) px.
    own = [apply_affine(model.pose_similarity(sm.points[i]), sm.points[i]) for i in (5, 30)]
    shift = np.array([[1.0, 0.0, 6.0], [0.0, 1.0, 4.0]])
    path = _write_points(tmp_path / "moved.json", [apply_affine(shift, p) for p in own])
    assert np.allclose(load_drive(path, model).pose, np.eye(2, 3))  # pose neutral
    drive = load_drive(path, model, pose="driver")
    assert np.allclose(drive.pose, shift, atol=1e-9)
    p = plan(synth, drive.points)
    out = list(render_drive(synth, p, drive))
    for t in range(2):
        plain = render(synth, p, t)  # the neutral head position
        # The whole frame, face and background, moved by (6, 4): where the points are.
        assert np.array_equal(out[t][4 + 8 :, 6 + 8 :], plain[8:-4, 8:-6])
        # No hole: the uncovered strips are filled from the frame, not black.
        strip = np.concatenate([out[t][:4].reshape(-1, 3), out[t][:, :6].reshape(-1, 3)])
        assert (strip.sum(axis=1) > 0).all()
        # ... and look like what the unmoved frame has along those edges.
        edge = np.concatenate([plain[:4].reshape(-1, 3), plain[:, :6].reshape(-1, 3)])
        assert abs(strip.mean() - edge.mean()) < 15


def test_unknown_pose_is_refused(tmp_path):
    sm = synthetic_model()
    path = _write_points(tmp_path / "d.json", sm.points[:2])
    with pytest.raises(InputError, match="--pose must be one of neutral, driver"):
        load_drive(path, sm.model, pose="head")


def test_a_point_file_whose_eyes_are_no_eyes_is_refused_before_any_work(tmp_path):
    sm = synthetic_model()
    swapped = np.array(sm.points[:3], dtype=float)
    swapped[1, [42, 45]] = swapped[1, [45, 42]]  # the left eye's corners swapped in frame 1
    path = _write_points(tmp_path / "d.json", swapped)
    with pytest.raises(InputError, match=r"d.json: frame 1: the left eye's corners 42 and 45"):
        load_drive(path, sm.model)
    collapsed = np.array(sm.points[:2], dtype=float)
    collapsed[0, 36:42] = collapsed[0, 36]  # every right-eye point typed on one place
    with pytest.raises(InputError, match=r"frame 0: the right eye's corners 36 and 39 are 0.0 px"):
        target_from_file(_write_points(tmp_path / "t.json", collapsed[:1]))


# ------------------------------------------------------------------ frame range


def test_frame_range_is_checked_against_the_drive():
    assert frame_range(30, None, None) == range(30)
    assert frame_range(30, 5, 12) == range(5, 12)
    with pytest.raises(InputError, match=r"--start 30 is out of range: d.json has 30 frames"):
        frame_range(30, 30, None, "d.json")
    with pytest.raises(InputError, match=r"--end 31 is out of range: d.json has 30 frames"):
        frame_range(30, 0, 31, "d.json")
    with pytest.raises(InputError, match="--end 5 must be after --start 5"):
        frame_range(30, 5, 5)
    with pytest.raises(InputError, match="--start -1 is out of range"):
        frame_range(30, -1, None)
    with pytest.raises(InputError, match="--start must be a whole frame number"):
        frame_range(30, 1.5, None)


def test_a_range_renders_exactly_the_frames_of_the_full_animation(tmp_path, synth):
    sm = synthetic_model()
    path = _write_points(tmp_path / "drive.json", sm.points[:12])
    full = load_drive(path, sm.model, pose="driver")
    part = load_drive(path, sm.model, pose="driver", start=5, end=8)
    with pytest.raises(InputError, match="has 12 frames"):
        load_drive(path, sm.model, start=3, end=13)
    assert part.span == range(5, 8) and part.n_frames == 12
    some = list(render_drive(synth, plan(synth, part.points), part))
    assert len(some) == 3
    p = plan(synth, full.points)
    for k, t in enumerate(part.span):
        assert np.array_equal(some[k], posed(render(synth, p, t), full.pose[t]))


def test_a_pipelined_animation_is_the_serial_one_byte_for_byte(tmp_path, synth):
    # What `facedetail animate` does: frames rendered two at a time in write_video's worker
    # thread while the previous ones are encoded, against one after the other in this thread.
    sm = synthetic_model()
    drive = load_drive(_write_points(tmp_path / "drive.json", sm.points[:10]), sm.model)
    p = plan(synth, drive.points)
    serial, piped = tmp_path / "serial.mp4", tmp_path / "piped.mp4"
    assert write_video(serial, render_drive(synth, p, drive, threads=1), drive.fps, ahead=0) == 10
    assert write_video(piped, render_drive(synth, p, drive, threads=2), drive.fps) == 10
    assert serial.read_bytes() == piped.read_bytes()
    with pytest.raises(ValueError, match="threads must be a positive integer or None"):
        render_drive(synth, p, drive, threads=0)
    expected = [posed(render(synth, p, t), drive.pose[t]) for t in range(10)]
    decoded = list(open_source(piped).iter_frames())
    assert len(decoded) == 10
    for want, got in zip(expected, decoded, strict=True):  # H.264 at crf 16: near, not equal
        assert np.abs(want.astype(int) - got).mean() < 3


# ------------------------------------------------------------------ a video drive with sound


def _sine(n_samples: int, rate: int) -> np.ndarray:
    t = np.arange(n_samples) / rate
    return (0.3 * np.sin(2 * np.pi * 440 * t)).astype(np.float32)


def _write_clip(path: Path, frames: np.ndarray, codec: str = "aac", rate: int = 16000) -> None:
    """A clip with a video stream and a mono sine-wave audio stream of the same length."""
    with av.open(str(path), "w") as c:
        v = c.add_stream("libx264", rate=int(FPS))
        v.height, v.width = frames.shape[1:3]
        v.pix_fmt = "yuv420p"
        a = c.add_stream(codec, rate=rate)
        a.layout = "mono"
        for f in frames:
            c.mux(v.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f), "rgb24")))
        signal = _sine(round(len(frames) / FPS * rate), rate)
        fmt = "fltp" if codec == "aac" else "s16"
        step = 1024
        for pos in range(0, len(signal), step):
            chunk = signal[pos : pos + step][None]
            if fmt == "s16":
                chunk = (chunk * 32767).astype(np.int16)
            frame = av.AudioFrame.from_ndarray(
                np.ascontiguousarray(chunk), format=fmt, layout="mono"
            )
            frame.sample_rate, frame.pts = rate, pos
            c.mux(a.encode(frame))
        c.mux(v.encode(None))
        c.mux(a.encode(None))


class _KnownPoints:
    """A tracker that returns the synthetic clip's exact points, frame after frame."""

    n_points = 68
    scheme_name = "dlib68"

    def __init__(self, points: np.ndarray) -> None:
        self.points, self.i = points, 0

    def __call__(self, frame):
        p = self.points[self.i]
        self.i += 1
        return p

    def reset(self):
        self.i = 0


def _audio(path: Path):
    """Bytes of every audio packet, the decoded audio's duration (s), the codec."""
    with av.open(str(path)) as c:
        packets = [bytes(p) for p in c.demux(c.streams.audio[0]) if p.size]
    with av.open(str(path)) as c:
        a = c.streams.audio[0]
        seconds = sum(f.samples for f in c.decode(a)) / a.codec_context.sample_rate
        return packets, seconds, a.codec_context.name


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    sm = synthetic_model()
    path = tmp_path_factory.mktemp("drive") / "performance.mp4"
    _write_clip(path, sm.frames[:20])
    return path


class _ByFrame(_KnownPoints):
    """The known points moved by the frame's mean value: the track depends on the pixels."""

    def __call__(self, frame):
        return super().__call__(frame) + frame.mean() / 255.0


def test_tracking_a_video_decoded_ahead_gives_the_same_drive(clip):
    sm = synthetic_model()
    serial, ahead = (
        load_drive(clip, sm.model, "no", smooth=0.0, tracker=_ByFrame(sm.points[:20]), ahead=k)
        for k in (0, None)
    )
    assert serial.found.all() and np.array_equal(serial.points, ahead.points)
    shift = serial.points - sm.points[:20]
    assert np.ptp(shift[:, 0, 0]) > 0  # the frames differ, and came in their order


def _video_drive(clip, **kw):
    sm = synthetic_model()
    return load_drive(clip, sm.model, "no", smooth=0.0, tracker=_KnownPoints(sm.points[:20]), **kw)


def test_side_by_side_shows_the_driving_frame_beside_the_result(clip, synth):
    drive = _video_drive(clip, start=3, end=5)
    p = plan(synth, drive.points)
    frames = list(render_drive(synth, p, drive, side_by_side=True))
    shown = open_source(clip).read([3, 4])
    assert len(frames) == 2
    for k, t in enumerate(range(3, 5)):
        assert frames[k].shape == (160, 320, 3)
        assert np.array_equal(frames[k][:, :160], shown[k])  # same height: the frame itself
        assert np.array_equal(frames[k][:, 160:], render(synth, p, t))


def test_side_by_side_refuses_a_point_file(tmp_path, synth):
    sm = synthetic_model()
    path = _write_points(tmp_path / "drive.json", sm.points[:3])
    with pytest.raises(InputError, match=r"--side-by-side needs a driving video; drive\.json is"):
        check_side_by_side(path)
    drive = load_drive(path, sm.model)
    with pytest.raises(InputError, match="--side-by-side needs a driving video"):
        render_drive(synth, plan(synth, drive.points), drive, side_by_side=True)


def test_the_drives_sound_is_copied_into_the_output(clip, tmp_path):
    drive = _video_drive(clip)
    assert drive.audio == AudioSource(clip, 0.0, pytest.approx(20 / FPS))
    out = tmp_path / "out.mp4"
    count = write_video(out, synthetic_model().frames[:20], drive.fps, audio=drive.audio)
    assert count == 20
    packets_in, seconds_in, _ = _audio(clip)
    packets_out, seconds_out, codec = _audio(out)
    assert codec == "aac" and packets_out == packets_in  # copied, not re-encoded
    assert seconds_out == pytest.approx(seconds_in)
    # The source's own last AAC packet is padded to 1024 samples (64 ms at 16 kHz).
    assert 0 <= seconds_out - count / FPS <= 1024 / 16000
    with av.open(str(out)) as c:
        assert len(c.streams.video) == 1 and c.streams.video[0].frames == 20


def test_a_range_gets_the_sound_of_its_span(clip, tmp_path):
    drive = _video_drive(clip, start=6, end=16)
    assert drive.audio.start_time == pytest.approx(6 / FPS)
    assert drive.audio.end_time == pytest.approx(16 / FPS)
    out = tmp_path / "part.mkv"
    frames = synthetic_model().frames[drive.span.start : drive.span.stop]
    count = write_video(out, frames, drive.fps, audio=drive.audio)
    assert count == 10
    packets_in, _, _ = _audio(clip)
    packets_out, seconds_out, _ = _audio(out)
    first = packets_in.index(packets_out[0])
    assert packets_out == packets_in[first : first + len(packets_out)]  # a run, unchanged
    assert 0 < first < len(packets_in) - len(packets_out)
    # One packet of 1024 samples (64 ms at 16 kHz) primes the decoder before the cut,
    # and the last reaches past it.
    assert abs(seconds_out - count / FPS) <= 2 * 1024 / 16000 + 1 / FPS


def test_audio_the_container_cannot_hold_is_encoded_as_aac(tmp_path):
    sm = synthetic_model()
    source = tmp_path / "mulaw.mov"
    _write_clip(source, sm.frames[:15], codec="pcm_mulaw", rate=8000)
    out = tmp_path / "out.mp4"
    write_video(out, sm.frames[:15], FPS, audio=audio_source(source))
    _, seconds, codec = _audio(out)
    assert codec == "aac"
    assert abs(seconds - 15 / FPS) <= 1024 / 8000  # AAC pads its last frame
    part = tmp_path / "part.mp4"
    write_video(part, sm.frames[3:9], FPS, audio=audio_source(source, 3, 9))
    _, seconds, _ = _audio(part)
    assert abs(seconds - 6 / FPS) <= 1024 / 8000
    # The sine keeps its phase: the span's samples are the source's, from frame 3 on.
    with av.open(str(part)) as c:
        got = np.concatenate([f.to_ndarray()[0] for f in c.decode(c.streams.audio[0])])
    want = _sine(8000, 8000)[round(3 / FPS * 8000) :][:1200]
    corr = np.corrcoef(got[200:1200], want[200:1200])[0, 1]
    assert corr > 0.95


def test_no_audio_for_point_files_and_silent_videos(tmp_path):
    sm = synthetic_model()
    silent = tmp_path / "silent.mp4"
    write_video(silent, sm.frames[:3], FPS)
    assert audio_source(silent) is None
    assert audio_source(_write_points(tmp_path / "d.json", sm.points[:2])) is None
    with pytest.raises(InputError, match="has no audio stream"):
        write_video(tmp_path / "o.mp4", sm.frames[:3], FPS, audio=AudioSource(silent))
    assert not (tmp_path / "o.mp4").exists()


# ------------------------------------------------------------ feature transfer

LIDS = ((37, 41), (38, 40), (43, 47), (44, 46))
LIPS = ((61, 67), (62, 66), (63, 65))


def _gaps(points: np.ndarray, pairs) -> np.ndarray:
    """Upper minus lower point along image-up (the synthetic faces are upright)."""
    return np.array([points[..., b, 1] - points[..., a, 1] for a, b in pairs]).T


def _driver_with(actor: np.ndarray, lid_gap: float, lip_gap: float) -> np.ndarray:
    """The actor twice its size elsewhere, lid and inner-lip pairs set to the given gaps (px)."""
    d = actor * 2.0 + np.array([30.0, -12.0])
    for pairs, gap in ((LIDS, lid_gap), (LIPS, lip_gap)):
        for a, b in pairs:
            mid = (d[a, 1] + d[b, 1]) / 2
            d[a, 1], d[b, 1] = mid - gap / 2, mid + gap / 2
    return d


def test_a_drivers_full_blink_closes_the_actors_eye_instead_of_crossing_it():
    from facedetail.animation import retarget
    from facedetail.driving import retarget_features

    model = synthetic_model().model
    actor, scheme = model.points[0], model.scheme
    actor_gap = _gaps(actor, LIDS)  # 4.56 px
    # The driver's eyes are wider than the actor's (16 px at twice the size: 8 in the actor's
    # frame); frames: neutral, half closed, shut, opened wider.
    driver = np.stack([_driver_with(actor, g, 3.0) for g in (16.0, 8.0, 0.0, 24.0)])
    plain = retarget(driver, 0, actor, scheme)
    got = retarget_features(driver, 0, actor, scheme)
    # The plain similarity transfer closes by the driver's 8 px: the lids cross.
    assert (_gaps(plain[2], LIDS) < -3).all()
    # The feature transfer opens the actor's eye by the driver's fraction of it.
    for t, fraction in enumerate((1.0, 0.5, 0.0, 1.5)):
        assert np.allclose(_gaps(got[t], LIDS), fraction * actor_gap, atol=1e-9)
    # Only the lids' up-down motion changed (and the lips', from closed: the next test).
    lid_points = [i for pair in LIDS for i in pair]
    others = np.setdiff1d(np.arange(68), lid_points + [i for pair in LIPS for i in pair])
    assert np.allclose(got[:, others], plain[:, others], atol=1e-9)
    assert np.allclose(got[:, lid_points, 0], plain[:, lid_points, 0], atol=1e-9)


def test_lips_part_as_far_as_the_drivers_from_closed_and_close_when_they_close():
    from facedetail.animation import retarget
    from facedetail.driving import retarget_features

    model = synthetic_model().model
    actor, scheme = model.points[0], model.scheme
    actor_lips = _gaps(actor, LIPS)  # the synthetic actor's tracked inner lips overlap: closed
    assert (actor_lips < 0).all()
    # The driver (twice the actor's size) has parted lips in its neutral, 6 px (3 in the
    # actor's frame); it closes them, then opens wide (30 px: 15).
    driver = np.stack([_driver_with(actor, 16.0, g) for g in (6.0, 0.0, 30.0)])
    plain = retarget(driver, 0, actor, scheme)
    got = retarget_features(driver, 0, actor, scheme)
    assert (_gaps(plain[1], LIPS) < actor_lips - 2.5).all()  # folded past the actor's lips
    # From closed: the actor's closed lips plus the driver's gap, in the actor's frame.
    for t, driver_gap in enumerate((3.0, 0.0, 15.0)):
        assert np.allclose(_gaps(got[t], LIPS), actor_lips + driver_gap, atol=1e-9)
    # Each pair's centre is where the plain transfer put it; the other points are its.
    for a, b in LIPS:
        assert np.allclose(got[:, a] + got[:, b], plain[:, a] + plain[:, b], atol=1e-9)
    lip_points = [i for pair in LIPS for i in pair]
    others = np.setdiff1d(np.arange(68), lip_points)
    assert np.allclose(got[:, others], plain[:, others], atol=1e-9)


def test_an_actor_with_parted_neutral_lips_closes_them_with_the_driver():
    from facedetail.driving import retarget_features

    model = synthetic_model().model
    scheme = model.scheme
    actor = _driver_with(model.points[0], 4.56, 4.0)  # the actor's neutral lips 4 px apart
    driver = np.stack([_driver_with(actor, 9.12, g) for g in (0.0, 0.0, 10.0)])
    got = retarget_features(driver, 0, actor, scheme)
    assert np.allclose(_gaps(got, LIPS), [[0.0] * 3, [0.0] * 3, [5.0] * 3], atol=1e-9)


def test_the_drivers_brow_motion_reaches_the_actor_unscaled_on_its_own_side():
    """Issue 13's brows: each brow's motion, in the actor's frame, is the driver's, whatever
    the driver's size, tilt and head motion (no scale, clamp or smoothing, no side swapped)."""
    from facedetail.driving import retarget_features

    model = synthetic_model().model
    actor, scheme = model.points[0], model.scheme
    right, left = list(range(17, 22)), list(range(22, 27))
    # The driver: the actor twice its size, tilted by 10 degrees, elsewhere in the frame.
    to_driver = _similarity(10.0, 2.0, 40.0, -25.0, actor.mean(0))
    head = _similarity(-4.0, 1.1, 6.0, 3.0, actor.mean(0) * 2)  # a head motion of frame 3
    deltas = np.zeros((4, 68, 2))
    deltas[1, right] = (0.0, -3.0)  # in the actor's frame: the right brow 3 px up
    deltas[2, left] = (0.0, 2.0)  # the left one 2 px down
    deltas[3, right], deltas[3, left] = (0.5, -1.5), (0.0, -1.0)
    driver = np.stack([apply_affine(to_driver, actor + d) for d in deltas])
    driver[3] = apply_affine(head, driver[3])
    got = retarget_features(driver, 0, actor, scheme)
    assert np.allclose(got - actor, deltas, atol=1e-9)
    from facedetail.animation import retarget
    from facedetail.driving import retarget_features
    from facedetail.landmarks import scheme_for

    rng = np.random.default_rng(0)
    actor = rng.uniform(0, 100, (12, 2))
    scheme = scheme_for(12)
    driver = np.stack([actor * 1.5 + 3, actor * 1.5 + 3 + rng.normal(0, 1, (12, 2))])
    assert np.array_equal(
        retarget_features(driver, 0, actor, scheme), retarget(driver, 0, actor, scheme)
    )


def test_load_drive_retargets_with_the_feature_transfer_unless_asked(tmp_path):
    from facedetail.animation import retarget
    from facedetail.driving import retarget_features

    model = synthetic_model().model
    actor = model.points[0]
    driver = np.stack([_driver_with(actor, g, 3.0) for g in (16.0, 0.0)])
    path = _write_points(tmp_path / "other.json", driver)
    drive = load_drive(path, model, "yes")
    assert np.allclose(drive.points, retarget_features(driver, 0, actor, model.scheme))
    plain = load_drive(path, model, "yes", transfer="similarity")
    assert np.allclose(plain.points, retarget(driver, 0, actor, model.scheme))
    with pytest.raises(InputError, match="transfer must be one of features, similarity"):
        load_drive(path, model, "yes", transfer="affine")


@pytest.fixture(scope="module")
def iris_model():
    """The synthetic actor with the eye centres as its iris points (dlib68_iris)."""
    from facedetail.actor import build_actor_model
    from facedetail.landmarks import scheme_for

    s = synthetic_model()
    pts = s.points[s.prototypes]
    irises = np.stack([pts[:, 36:42].mean(axis=1), pts[:, 42:48].mean(axis=1)], axis=1)
    frames = [s.frames[i] for i in s.prototypes]
    scheme = scheme_for(70, name="dlib68_iris")
    return build_actor_model(
        frames, np.concatenate([pts, irises], axis=1), scheme, frame_indices=s.prototypes
    )


def test_an_unnamed_70_point_file_does_not_drive_a_gaze_model(tmp_path, iris_model):
    points = np.repeat(iris_model.points[:1], 3, axis=0)
    path = _write_points(tmp_path / "markers.json", points)  # no scheme: a marker set
    with pytest.raises(InputError, match=r"markers.json: its points are markers, the model's "
                       r"dlib68_iris"):  # fmt: skip
        load_drive(path, iris_model, "yes")


def test_a_retargeted_gaze_is_the_drivers_eye_fraction(tmp_path, iris_model):
    from facedetail.io import Track, write_track
    from facedetail.tracking._iris import transfer_gaze

    neutral = iris_model.points[0]
    driver = np.repeat(neutral[None] * 1.1 + 5.0, 4, axis=0)  # another face: bigger, moved
    eye = driver[0, 39] - driver[0, 36]
    driver[1:, 68:70] += 0.1 * eye  # the driver looks aside
    path = tmp_path / "driver.npz"
    write_track(path, Track(driver, np.ones(4, bool), scheme="dlib68_iris"))
    drive = load_drive(path, iris_model, "yes")
    expected = transfer_gaze(driver, 0, drive.points, neutral)
    np.testing.assert_allclose(drive.points[:, 68:70], expected)
    # the actor's irises moved along its eye by about the driver's fraction of it
    moved = drive.points[1, 68:70] - drive.points[0, 68:70]
    actor_eye = np.linalg.norm(neutral[39] - neutral[36])
    assert np.all(np.abs(moved[:, 0] / actor_eye - 0.1) < 0.03), moved


def test_a_drive_left_midway_stops_its_frame_threads(tmp_path, synth):
    import threading

    sm = synthetic_model()
    drive = load_drive(_write_points(tmp_path / "drive.json", sm.points[:12]), sm.model)
    frames = render_drive(synth, plan(synth, drive.points), drive, threads=2)
    next(frames), next(frames)
    frames.close()
    assert not [t for t in threading.enumerate() if t.name.startswith("frame")]


def test_lids_with_a_point_file_drive_is_refused(tmp_path):
    sm = synthetic_model()
    path = _write_points(tmp_path / "d.json", sm.points[:2])
    with pytest.raises(InputError, match="--lids applies to dlib's tracking of a driving video"):
        load_drive(path, sm.model, lids=True)
