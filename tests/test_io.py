import json

import numpy as np
import pytest

from facedetail.errors import InputError
from facedetail.io import Track, atomic_path, open_source, read_track, write_track


def test_csv_markers_with_and_without_header(tmp_path):
    pts = np.arange(3 * 41 * 2, dtype=float).reshape(3, 41, 2)
    rows = [[i, *p.ravel()] for i, p in enumerate(pts)]
    plain = tmp_path / "m.csv"
    np.savetxt(plain, rows, delimiter=",")
    headed = tmp_path / "h.csv"
    header = "frame," + ",".join(f"x{i},y{i}" for i in range(41))
    np.savetxt(headed, rows, delimiter=",", header=header, comments="")
    for path in (plain, headed):
        track = read_track(path)
        np.testing.assert_allclose(track.points, pts)
        assert track.n_points == 41 and track.found.all()
        np.testing.assert_array_equal(track.frames, [0, 1, 2])


def test_json_markers(tmp_path):
    doc = {
        "points": [[[1, 2], [3, 4], [5, 6]]] * 4,
        "frames": [0, 2, 4, 6],
        "stable": [0, 1],
        "fps": 25,
    }
    path = tmp_path / "m.json"
    path.write_text(json.dumps(doc))
    track = read_track(path)
    assert track.points.shape == (4, 3, 2)
    assert track.stable == (0, 1) and track.fps == 25
    np.testing.assert_array_equal(track.frames, [0, 2, 4, 6])


def test_nan_in_a_marker_file_is_an_error(tmp_path):
    path = tmp_path / "nan.csv"
    path.write_text("frame,x0,y0,x1,y1,x2,y2\n0,1,2,3,4,5,6\n1,1,2,nan,4,5,6\n")
    with pytest.raises(InputError, match=r"point 1 of frame 1 is not a number"):
        read_track(path)
    js = tmp_path / "nan.json"
    js.write_text(json.dumps({"points": [[[1, 2], [3, None], [5, 6]]]}))
    with pytest.raises(InputError, match="point 1 of frame 0 is not a number"):
        read_track(js)


def test_a_wrong_point_count_is_an_error(tmp_path):
    path = tmp_path / "short.csv"
    path.write_text("0,1,2,3,4,5,6\n1,1,2,3,4\n")
    with pytest.raises(InputError, match="line 2 has 2 points, line 1 has 3"):
        read_track(path)
    js = tmp_path / "short.json"
    js.write_text(json.dumps({"points": [[[1, 2], [3, 4], [5, 6]], [[1, 2], [3, 4]]]}))
    with pytest.raises(InputError, match="frame 1 has 2 points, frame 0 3"):
        read_track(js)


def test_track_round_trip(tmp_path):
    points = np.random.default_rng(0).random((5, 68, 2))
    found = np.array([True, True, False, True, True])
    points[2] = np.nan
    write_track(tmp_path / "t.npz", Track(points, found, 29.97, (480, 640), "clip.mp4"))
    back = read_track(tmp_path / "t.npz")
    np.testing.assert_array_equal(back.found, found)
    np.testing.assert_allclose(back.points[found], points[found])
    assert back.fps == 29.97 and back.frame_size == (480, 640)


def test_unknown_and_broken_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_track(tmp_path / "missing.csv")
    bad = tmp_path / "x.txt"
    bad.write_text("hello")
    with pytest.raises(InputError, match="unknown point file type"):
        read_track(bad)
    broken = tmp_path / "b.json"
    broken.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        read_track(broken)


def test_a_file_that_is_neither_video_nor_image(tmp_path):
    fake = tmp_path / "notes.mp4"
    fake.write_text("this is not a video")
    with pytest.raises(InputError, match="not a readable video"):
        open_source(fake)
    with pytest.raises(InputError, match="no such file or folder"):
        open_source(tmp_path / "nothing.mp4")


def test_images_of_different_sizes_in_a_folder(tmp_path):
    import imageio.v3 as iio

    iio.imwrite(tmp_path / "a.png", np.zeros((20, 30, 3), np.uint8))
    iio.imwrite(tmp_path / "b.png", np.zeros((20, 31, 3), np.uint8))
    with pytest.raises(InputError, match=r"images differ in size: a.png is 30x20, b.png is 31x20"):
        open_source(tmp_path)


def test_folder_source_reads_frames(tmp_path):
    import imageio.v3 as iio

    for i in range(3):
        iio.imwrite(tmp_path / f"{i}.png", np.full((8, 10, 3), i * 40, np.uint8))
    src = open_source(tmp_path)
    assert len(src) == 3 and src.size == (8, 10) and src.names == ["0.png", "1.png", "2.png"]
    frames = src.read([2, 0])
    assert frames[0][0, 0, 0] == 80 and frames[1][0, 0, 0] == 0


def test_atomic_path_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.bin"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_bytes(b"partial")
        raise RuntimeError("interrupted")
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"whole")
    assert target.read_bytes() == b"whole"
