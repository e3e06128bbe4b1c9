"""--lids on the command line: lids from the image where dlib tracks, and what it refuses."""

import numpy as np
import pytest
from test_cli import assert_one_line_error, run

from facedetail.io import read_track


def test_lids_from_the_image_only_ever_narrow_the_tracked_eyes(short_clip, tmp_path, capsys):
    plain, image = tmp_path / "dlib.npz", tmp_path / "image.npz"
    code, _, err = run(capsys, "track", short_clip, "--lids", "dlib", "-o", plain, "-q")
    assert code == 0, err
    code, _, err = run(capsys, "track", short_clip, "--lids", "image", "-o", image, "-q")
    assert code == 0, err
    a, b = read_track(plain).points, read_track(image).points
    assert a.shape == b.shape == (len(a), 68, 2)
    eyes = list(range(36, 48))
    others = [i for i in range(68) if i not in eyes]
    # Only the lids may move; the rest of the face is dlib's, point for point.
    np.testing.assert_allclose(a[:, others], b[:, others], atol=1e-9)

    def gap(p):  # lid gap of the subject's right eye (37/41, 38/40), in pixels
        return (p[:, [40, 41], 1] - p[:, [38, 37], 1]).mean(axis=1)

    change = gap(b) - gap(a)
    # Never opened (up to the stabilization's mixing of neighbouring frames: measured 0.05 px)
    # and a blink dlib leaves half open closed further (measured 5.4 px of an 11 px eye).
    assert change.max() < 0.25 and change.min() < -3.0


@pytest.mark.parametrize(
    "argv,pattern",
    [
        (["build", "{clip}", "--points", "{tmp}/p.csv", "--lids", "image", "-o", "{tmp}/m.fdm"],
         r"--lids applies to dlib's tracking, not to the points of --points"),
        (["track", "{clip}", "--lids", "closed", "-o", "{tmp}/t.npz"], None),
    ],
)  # fmt: skip
def test_lids_options_that_are_refused_before_any_work(short_clip, tmp_path, capsys, argv, pattern):
    (tmp_path / "p.csv").write_text("frame,x0,y0,x1,y1,x2,y2\n0,1,1,5,1,3,4\n")
    argv = [a.format(clip=short_clip, tmp=tmp_path) for a in argv]
    if pattern is None:  # argparse's own refusal of a choice
        with pytest.raises(SystemExit) as exc:
            run(capsys, *argv)
        assert exc.value.code == 2 and "invalid choice: 'closed'" in capsys.readouterr().err
        return
    code, _, err = run(capsys, *argv)
    assert_one_line_error(code, err, pattern)
    assert not (tmp_path / "t.npz").exists() and not (tmp_path / "m.fdm").exists()
