"""The command line, end to end on real frames, and every bad input of the offline issue."""

import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest

from facedetail.cli import main
from facedetail.io import write_video


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, pattern):
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("facedetail: error: ")
    assert "Traceback" not in err
    import re

    assert re.search(pattern, lines[0]), lines[0]


def test_console_script_is_installed():
    out = subprocess.run(
        [sys.executable, "-m", "facedetail.cli", "--version"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.startswith("facedetail ")


def test_track_build_inspect(short_clip, tmp_path, capsys):
    track = tmp_path / "track.npz"
    code, out, _ = run(capsys, "track", short_clip, "-o", track, "-q")
    assert code == 0 and "54 frames, 54 with a face, 68 points" in out
    csv = tmp_path / "track.csv"
    assert run(capsys, "track", short_clip, "-o", csv, "-q")[0] == 0
    model = tmp_path / "actor.fdm"
    code, out, _ = run(
        capsys, "build", short_clip, "-o", model, "--points", csv, "--prototypes", "8", "-q"
    )
    assert code == 0, out
    assert "8 prototypes" in out and "regions" in out and "built in" in out
    pictures = tmp_path / "inspect"
    code, out, _ = run(capsys, "inspect", model, "-o", pictures, "-q")
    assert code == 0
    for name in (
        "prototypes",
        "regions",
        "correlation",
        "pyramid",
        "motion",
        "region_count",
        "reference",
    ):
        img = iio.imread(pictures / f"{name}.png")
        assert img.ndim == 3 and img.shape[0] > 200 and img.std() > 10, name
    assert (pictures / "summary.json").is_file()


def test_track_smoothing_option(short_clip, short_track, tmp_path, capsys):
    from facedetail.io import read_track

    raw, _ = short_track
    code, out, _ = run(capsys, "track", short_clip, "-o", tmp_path / "a.npz", "--smooth", "0", "-q")
    assert code == 0, out
    np.testing.assert_array_equal(read_track(tmp_path / "a.npz").points, raw)
    assert run(capsys, "track", short_clip, "-o", tmp_path / "b.npz", "-q")[0] == 0
    change = np.abs(read_track(tmp_path / "b.npz").points - raw)  # a video: smoothed by default
    assert change.max() > 0.1 and np.median(change) < 2.0
    code, _, err = run(capsys, "track", short_clip, "-o", tmp_path / "c.npz", "--smooth", "-1")
    assert_one_line_error(code, err, "--smooth must be a number from 0 to 1000")
    assert not (tmp_path / "c.npz").exists()
    code, _, err = run(
        capsys,
        "build",
        short_clip,
        "-o",
        tmp_path / "m.fdm",
        "--points",
        tmp_path / "a.npz",
        "--smooth",
        "2",
    )
    assert_one_line_error(code, err, "--smooth applies to dlib's tracking")


def test_explicit_prototype_frames(short_clip, tmp_path, capsys):
    model = tmp_path / "actor.fdm"
    code, out, _ = run(
        capsys,
        "build",
        short_clip,
        "-o",
        model,
        "--frames",
        "0,10,20,30,40",
        "--neutral",
        "20",
        "-q",
    )
    assert code == 0 and "5 prototypes" in out
    from facedetail import load_model

    assert load_model(model).prototype_frames == [20, 0, 10, 30, 40]


def test_not_a_video(tmp_path, capsys):
    fake = tmp_path / "holiday.mp4"
    fake.write_text("not a video at all")
    code, _, err = run(capsys, "build", fake, "-o", tmp_path / "a.fdm")
    assert_one_line_error(code, err, "holiday.mp4: not a readable video")
    assert not (tmp_path / "a.fdm").exists()
    code, _, err = run(capsys, "track", fake, "-o", tmp_path / "t.npz")
    assert_one_line_error(code, err, "not a readable video")


def test_frames_without_a_face_are_named_and_skipped(man_mouth_frames, tmp_path, capsys):
    frames = man_mouth_frames[:20].copy()
    frames[[3, 4]] = 128
    clip = tmp_path / "gaps.mp4"
    write_video(clip, frames, 10)
    code, _out, err = run(
        capsys, "build", clip, "-o", tmp_path / "a.fdm", "--prototypes", "6", "-q"
    )
    assert code == 0
    assert "no whole face in 2 of 20 frames (frame 3, frame 4): skipped" in err
    from facedetail import load_model

    assert not {3, 4} & set(load_model(tmp_path / "a.fdm").prototype_frames)
    blank = tmp_path / "blank.mp4"
    write_video(blank, np.full((5, 96, 96, 3), 128, np.uint8), 10)
    code, _, err = run(capsys, "build", blank, "-o", tmp_path / "b.fdm", "-q")
    assert_one_line_error(code, err, "no face found in any of its 5 frames")
    assert not (tmp_path / "b.fdm").exists()


def test_images_of_different_sizes(man_mouth_frames, tmp_path, capsys):
    iio.imwrite(tmp_path / "a.png", man_mouth_frames[0])
    iio.imwrite(tmp_path / "b.png", man_mouth_frames[1][:-2])
    code, _, err = run(capsys, "build", tmp_path, "-o", tmp_path / "a.fdm")
    assert_one_line_error(code, err, "images differ in size")


def test_landmark_file_with_nan_or_wrong_count(short_clip, short_track, tmp_path, capsys):
    points, _ = short_track
    rows = [[i, *p.ravel()] for i, p in enumerate(points)]
    nan_file = tmp_path / "nan.csv"
    rows[7][11] = np.nan
    np.savetxt(nan_file, rows, delimiter=",")
    code, _, err = run(capsys, "build", short_clip, "-o", tmp_path / "a.fdm", "--points", nan_file)
    assert_one_line_error(code, err, "point 5 of frame 7 is not a number")
    short = tmp_path / "short.csv"
    text = [
        ",".join(f"{v:.2f}" for v in r) for r in [[i, *p.ravel()] for i, p in enumerate(points)]
    ]
    text[9] = text[9].rsplit(",", 2)[0]
    short.write_text("\n".join(text))
    code, _, err = run(capsys, "build", short_clip, "-o", tmp_path / "a.fdm", "--points", short)
    assert_one_line_error(code, err, "line 10 has 67 points, line 1 has 68")
    assert not (tmp_path / "a.fdm").exists()


def test_landmark_file_with_an_eye_turned_round(short_clip, short_track, tmp_path, capsys):
    points = np.array(short_track[0], dtype=float)
    points[4, [36, 39]] = points[4, [39, 36]]  # frame 4: the right eye's corners swapped
    bad = tmp_path / "turned.csv"
    np.savetxt(bad, [[i, *p.ravel()] for i, p in enumerate(points)], delimiter=",")
    code, _, err = run(capsys, "build", short_clip, "-o", tmp_path / "a.fdm", "--points", bad)
    assert_one_line_error(code, err, "turned.csv: frame 4: the right eye's corners 36 and 39")
    assert not (tmp_path / "a.fdm").exists()


def test_fewer_than_three_prototypes(short_clip, tmp_path, capsys):
    code, _, err = run(capsys, "build", short_clip, "-o", tmp_path / "a.fdm", "--prototypes", "2")
    assert_one_line_error(code, err, "--prototypes must be from 3 to 64")
    code, _, err = run(
        capsys, "build", short_clip, "-o", tmp_path / "a.fdm", "--frames", "0,9", "-q"
    )
    assert_one_line_error(code, err, "need at least 3 prototypes, got 2")


def test_prototypes_that_are_all_the_same(man_mouth_frames, tmp_path, capsys):
    folder = tmp_path / "same"
    folder.mkdir()
    for i in range(4):
        iio.imwrite(folder / f"{i}.png", man_mouth_frames[0])
    code, _, err = run(capsys, "build", folder, "-o", tmp_path / "a.fdm", "-q")
    assert_one_line_error(code, err, f"{folder}: only 1 distinct prototype")
    code, _, err = run(
        capsys, "build", folder, "-o", tmp_path / "a.fdm", "--frames", "0.png,1.png,2.png", "-q"
    )
    assert_one_line_error(code, err, "prototypes are 1 distinct image")
    code, _, err = run(
        capsys, "build", folder, "-o", tmp_path / "a.fdm", "--frames", "0.png,1.png,0.png", "-q"
    )
    assert_one_line_error(code, err, "lists 0.png more than once")


@pytest.mark.parametrize(
    "argv,pattern",
    [
        (["--grid", "2"], "--grid must be an integer in 4..128"),
        (["--k1", "-1"], "--k1 must be a finite number >= 0"),
        (["--max-regions", "1"], "--max-regions must be an integer in 2..64"),
    ],
)
def test_bad_parameters(short_clip, tmp_path, capsys, argv, pattern):
    code, _, err = run(capsys, "build", short_clip, "-o", tmp_path / "a.fdm", *argv)
    assert_one_line_error(code, err, pattern)
