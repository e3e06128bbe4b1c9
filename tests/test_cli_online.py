"""synthesize and animate, end to end on real frames, and their bad inputs."""

import json

import imageio.v3 as iio
import numpy as np
import pytest
from test_cli import assert_one_line_error, run

from facedetail import save_model
from facedetail.io import write_video


@pytest.fixture(scope="module")
def model_file(small_model, tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "actor.fdm"
    save_model(small_model, path)
    return path


def _points_file(path, points):
    path.write_text(json.dumps({"points": np.round(points, 3).tolist()}))
    return path


def test_synthesize_from_a_video_frame_with_comparison(model_file, short_clip, tmp_path, capsys):
    out = tmp_path / "s.png"
    code, text, _ = run(
        capsys,
        "synthesize",
        model_file,
        "--from",
        short_clip,
        "--frame",
        9,
        "--compare",
        "-o",
        out,
        "--mode",
        "stats",
    )
    assert code == 0 and "left: the real frame, right: synthesized" in text
    img = iio.imread(out)
    assert img.shape == (480, 960, 3)
    # The first frame has no predecessor; with --smooth 0 only that frame is tracked.
    for frame, smooth in ((0, "10"), (53, "0")):
        code, text, _ = run(
            capsys,
            "synthesize",
            model_file,
            "--from",
            short_clip,
            "--frame",
            frame,
            "--smooth",
            smooth,
            "-o",
            tmp_path / f"{frame}.png",
        )
        assert code == 0, text
    pts = _points_file(tmp_path / "p.json", np.zeros((1, 68, 2)))
    code, _, err = run(
        capsys, "synthesize", model_file, "--points", pts, "--smooth", "2", "-o", out
    )
    assert_one_line_error(code, err, "--smooth applies to dlib's tracking of --from")


@pytest.mark.parametrize("mode", ["enhance", "auto", "blend", "regional_blend", "nearest"])
def test_synthesize_from_points(model_file, short_track, tmp_path, capsys, mode):
    points, _ = short_track
    pts = _points_file(tmp_path / "p.json", points[20:21])
    code, text, _ = run(
        capsys, "synthesize", model_file, "--points", pts, "-o", tmp_path / "s.png", "--mode", mode
    )
    assert code == 0, text
    assert iio.imread(tmp_path / "s.png").shape == (480, 480, 3)


def test_synthesize_bad_points(model_file, short_track, tmp_path, capsys):
    points, _ = short_track
    short = _points_file(tmp_path / "short.json", points[:1, :41])
    code, _, err = run(
        capsys, "synthesize", model_file, "--points", short, "-o", tmp_path / "s.png"
    )
    assert_one_line_error(code, err, "has 41 control points per frame, the model 68")
    bad = points[:1].copy()
    bad[0, 3, 0] = np.nan
    nan = tmp_path / "nan.json"
    nan.write_text(
        json.dumps({"points": [[[None if np.isnan(v) else v for v in p] for p in bad[0]]]})
    )
    code, _, err = run(capsys, "synthesize", model_file, "--points", nan, "-o", tmp_path / "s.png")
    assert_one_line_error(code, err, "point 3 of frame 0 is not a number")
    many = _points_file(tmp_path / "many.json", points[:3])
    code, _, err = run(capsys, "synthesize", model_file, "--points", many, "-o", tmp_path / "s.png")
    assert_one_line_error(code, err, "holds 3 frames: choose one with --frame")
    assert not (tmp_path / "s.png").exists()


@pytest.mark.parametrize(
    "argv,pattern",
    [
        (["--auto-threshold", "1.5"], "--auto-threshold must be in \\[0, 1\\]"),
        (["--min-points", "0"], "--min-points must be an integer of at least 1"),
        (["--warp-step", "0"], "--warp-step must be an integer from 1 to 16"),
    ],
)
def test_bad_synthesis_options(model_file, short_track, tmp_path, capsys, argv, pattern):
    pts = _points_file(tmp_path / "p.json", short_track[0][:1])
    code, _, err = run(
        capsys, "synthesize", model_file, "--points", pts, "-o", tmp_path / "s.png", *argv
    )
    assert_one_line_error(code, err, pattern)
    assert not (tmp_path / "s.png").exists()


def test_far_points_clamp_with_a_warning(model_file, short_track, tmp_path, capsys):
    points, _ = short_track
    far = points[10:11].copy()
    far[0, 48:68, 1] += 90
    pts = _points_file(tmp_path / "far.json", far)
    code, _, err = run(
        capsys, "synthesize", model_file, "--points", pts, "-o", tmp_path / "far.png"
    )
    assert code == 0
    assert "warning: target points lie outside what the prototypes span" in err
    assert (tmp_path / "far.png").is_file()


def test_model_file_errors(model_file, short_track, tmp_path, capsys):
    points, _ = short_track
    pts = _points_file(tmp_path / "p.json", points[:1])
    junk = tmp_path / "junk.fdm"
    junk.write_bytes(b"nope")
    code, _, err = run(capsys, "synthesize", junk, "--points", pts, "-o", tmp_path / "s.png")
    assert_one_line_error(code, err, "not a readable facedetail model")
    code, _, err = run(capsys, "animate", junk, "--drive", pts, "-o", tmp_path / "a.mp4")
    assert_one_line_error(code, err, "not a readable facedetail model")


def test_animate_self_and_retargeted(model_file, short_clip, man_mouth_frames, tmp_path, capsys):
    out = tmp_path / "a.mp4"
    frames_dir = tmp_path / "frames"
    code, text, _ = run(
        capsys,
        "animate",
        model_file,
        "--drive",
        short_clip,
        "-o",
        out,
        "--frames-dir",
        frames_dir,
        "-q",
    )
    assert code == 0 and "54 frames" in text and "retargeted: no" in text
    video = list(iio.imiter(out, plugin="pyav"))
    assert len(video) == 54 and video[0].shape == (480, 480, 3)
    assert len(list(frames_dir.glob("*.png"))) == 54
    # A driver with frames where no face is found: interpolated, and said so.
    gaps = man_mouth_frames[:16].copy()
    gaps[[5, 6, 7]] = 128
    clip = tmp_path / "gaps.mp4"
    write_video(clip, gaps, 10)
    code, text, err = run(
        capsys,
        "animate",
        model_file,
        "--drive",
        clip,
        "-o",
        tmp_path / "g.mp4",
        "--retarget",
        "yes",
        "--mode",
        "enhance",
        "--preset",
        "ultrafast",
        "-q",
    )
    assert code == 0
    assert "no whole face in 3 of 16 frames (frame 5, frame 6, frame 7): interpolated" in err
    assert "retargeted: yes" in text
    assert len(list(iio.imiter(tmp_path / "g.mp4", plugin="pyav"))) == 16
    # The preset reached x264 (its settings, written into the stream: ultrafast has no CABAC).
    assert b"cabac=0" in (tmp_path / "g.mp4").read_bytes()
    assert b"cabac=1" in out.read_bytes()  # the default, veryfast


def test_animate_bad_parameters(model_file, short_track, tmp_path, capsys):
    points, _ = short_track
    pts = _points_file(tmp_path / "p.json", points[:5])
    code, _, err = run(
        capsys, "animate", model_file, "--drive", pts, "-o", tmp_path / "a.mp4", "--lambda", "-1"
    )
    assert_one_line_error(code, err, "--lambda must be a number from 0 to")
    code, _, err = run(capsys, "animate", model_file, "--drive", pts, "-o", tmp_path / "a.gif")
    assert_one_line_error(code, err, "must end in .mp4")
    code, _, err = run(
        capsys, "animate", model_file, "--drive", pts, "-o", tmp_path / "a.mp4", "--smooth", "4"
    )
    assert_one_line_error(code, err, "--smooth applies to dlib's tracking of a driving video")
    with pytest.raises(SystemExit) as exc:  # argparse's own refusal of a choice
        run(capsys, "animate", model_file, "--drive", pts, "-o", tmp_path / "a.mp4", "--preset", "")
    assert exc.value.code == 2 and "invalid choice: ''" in capsys.readouterr().err
    assert not (tmp_path / "a.mp4").exists()


@pytest.mark.parametrize(
    "argv,pattern",
    [
        (["--hold", "0"], "--hold must be a whole number of frames from 1 to"),
        (["--fade", "-1"], "--fade must be a whole number of frames from 0 to"),
        (["--lambda", "-1"], "--lambda must be a number from 0 to"),
    ],
)
def test_evaluate_checks_the_flicker_animation_options_first(
    short_clip, tmp_path, capsys, argv, pattern
):
    code, _, err = run(capsys, "evaluate", short_clip, "-o", tmp_path / "ev", *argv)
    assert_one_line_error(code, err, pattern)
    assert not (tmp_path / "ev").exists()


def test_animate_bad_smoothing_fails_before_tracking(model_file, short_clip, tmp_path, capsys):
    code, _, err = run(
        capsys,
        "animate",
        model_file,
        "--drive",
        short_clip,
        "-o",
        tmp_path / "a.mp4",
        "--smooth",
        "-1",
    )
    assert_one_line_error(
        code, err, "--smooth must be a number from 0 to 1000"
    )  # no progress bar either
    assert not (tmp_path / "a.mp4").exists()
