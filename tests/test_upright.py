"""The refusal of a face-less clip says how to turn a clip stored turned."""

import numpy as np
import pytest

from facedetail.errors import InputError
from facedetail.io import write_video
from facedetail.tracking import no_face_error


@pytest.mark.parametrize(
    ("stored", "hint"),
    [(1, "turned 90° clockwise .* transpose=1 OUT"), (3, "turned 90° counter-clockwise"),
     (2, "turned upside down")],
)  # fmt: skip
def test_a_clip_stored_turned_is_refused_with_the_turn_that_shows_its_face(
    tmp_path, man_mouth_frames, stored, hint
):
    clip = tmp_path / "turned.mp4"  # no display matrix: the pixels themselves are turned
    write_video(clip, [np.rot90(f, stored) for f in man_mouth_frames[:12]], 10.0)
    error = no_face_error(clip, 12)
    assert isinstance(error, InputError)
    assert str(error).startswith(f"{clip}: no face found in any of its 12 frames; ")
    with pytest.raises(InputError, match=hint):
        raise error


def test_a_faceless_clip_or_a_point_file_gets_the_plain_refusal(tmp_path):
    grey = tmp_path / "grey.mp4"
    write_video(grey, [np.full((64, 64, 3), 128, np.uint8)] * 3, 10.0)
    assert str(no_face_error(grey, 3)) == f"{grey}: no face found in any of its 3 frames"
    points = tmp_path / "points.csv"
    points.write_text("0,1,2\n")
    assert str(no_face_error(points, 1)) == f"{points}: no face found in any of its 1 frames"


def test_the_cli_names_the_turn_of_a_clip_stored_turned(tmp_path, man_mouth_frames, capsys):
    from facedetail.cli import main

    clip = tmp_path / "sideways.mp4"
    write_video(clip, [np.rot90(f, 1) for f in man_mouth_frames[:8]], 10.0)
    out = tmp_path / "actor.fdm"
    assert main(["build", str(clip), "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no face found in any of its 8 frames; turned 90° clockwise" in err[0]
    assert not out.exists()
