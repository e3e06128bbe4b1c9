"""--gaze on the command line: tracks and models with the irises, and what it refuses."""

import pytest
from test_cli import assert_one_line_error, run

from facedetail.io import read_track
from facedetail.model_file import load_model


def test_a_gaze_track_and_model_carry_the_irises_through_every_command(
    short_clip, tmp_path, capsys
):
    track = tmp_path / "gaze.npz"
    code, out, _ = run(capsys, "track", short_clip, "--gaze", "on", "-o", track, "-q")
    assert code == 0 and "70 points each (dlib68_iris)" in out
    t = read_track(track)
    assert t.scheme == "dlib68_iris" and t.points.shape[1:] == (70, 2)
    model = tmp_path / "gaze.fdm"
    code, out, _ = run(
        capsys, "build", short_clip, "--points", track, "--prototypes", "6", "-o", model, "-q"
    )
    assert code == 0 and "70 control points" in out, out
    assert load_model(model).scheme.name == "dlib68_iris"
    # a video target is tracked with the irises the model has
    png = tmp_path / "s.png"
    code, out, err = run(capsys, "synthesize", model, "--from", short_clip, "--frame", "5",
                         "-o", png, "-q")  # fmt: skip
    assert code == 0, err
    video = tmp_path / "a.mp4"
    code, out, err = run(capsys, "animate", model, "--drive", short_clip, "--start", "2",
                         "--end", "4", "-o", video, "-q")  # fmt: skip
    assert code == 0 and "2 frames" in out, err


@pytest.mark.parametrize(
    "argv,pattern",
    [
        (["track", "{clip}", "--gaze", "on", "-o", "{tmp}/t.csv"],
         r"t\.csv: a \.csv file cannot record the point scheme dlib68_iris"),
        (["build", "{clip}", "--points", "{tmp}/p.csv", "--gaze", "off", "-o", "{tmp}/m.fdm"],
         r"--gaze applies to dlib's tracking, not to the points of --points"),
        (["track", "{clip}", "--gaze", "maybe", "-o", "{tmp}/t.npz"], None),
    ],
)  # fmt: skip
def test_gaze_options_that_are_refused_before_any_work(short_clip, tmp_path, capsys, argv, pattern):
    (tmp_path / "p.csv").write_text("frame,x0,y0,x1,y1,x2,y2\n0,1,1,5,1,3,4\n")
    argv = [a.format(clip=short_clip, tmp=tmp_path) for a in argv]
    if pattern is None:  # argparse's own refusal of a choice
        with pytest.raises(SystemExit) as exc:
            run(capsys, *argv)
        assert exc.value.code == 2 and "invalid choice: 'maybe'" in capsys.readouterr().err
        return
    code, _, err = run(capsys, *argv)
    assert_one_line_error(code, err, pattern)
    assert not (tmp_path / "t.csv").exists() and not (tmp_path / "m.fdm").exists()
