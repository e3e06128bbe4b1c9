import json

import cv2
import numpy as np
import pytest

from facedetail.errors import InputError
from facedetail.io import (
    Track,
    atomic_path,
    open_source,
    read_track,
    write_points,
    write_track,
)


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


def test_a_track_keeps_its_scheme_name_and_old_files_read_by_count(tmp_path):
    points = np.random.default_rng(0).random((3, 70, 2))
    found = np.ones(3, bool)
    for suffix in (".npz", ".json"):
        path = tmp_path / f"t{suffix}"
        write_points(path, Track(points, found, scheme="dlib68_iris"))
        assert read_track(path).scheme == "dlib68_iris"
    # written before names were stored: no name, the count chooses (build: scheme_for)
    write_track(tmp_path / "old.npz", Track(points[:, :68], found))
    assert read_track(tmp_path / "old.npz").scheme is None
    np.savez(tmp_path / "old70.npz", points=points, found=found, fps=np.float64(30))
    assert read_track(tmp_path / "old70.npz").scheme is None
    # a CSV file has no place for the name: refused rather than read back as markers
    with pytest.raises(InputError, match=r"t\.csv: a \.csv file cannot record the point scheme"):
        write_points(tmp_path / "t.csv", Track(points, found, scheme="dlib68_iris"))
    assert not (tmp_path / "t.csv").exists()
    write_points(tmp_path / "d.csv", Track(points[:, :68], found, scheme="dlib68"))  # by count


def test_a_scheme_name_that_contradicts_the_point_count_is_refused(tmp_path):
    points = np.random.default_rng(0).random((2, 68, 2))
    bad = tmp_path / "bad.npz"
    np.savez(bad, points=points, found=np.ones(2, bool), fps=np.float64(30), scheme="dlib68_iris")
    with pytest.raises(
        InputError,
        match=r"bad\.npz: scheme dlib68_iris has 70 points per frame, "
        r"but the points have 68",
    ):
        read_track(bad)
    np.savez(bad, points=points, found=np.ones(2, bool), fps=np.float64(30), scheme="dlib99")
    with pytest.raises(InputError, match=r"bad\.npz: unknown point scheme 'dlib99'"):
        read_track(bad)
    np.savez(bad, points=points, found=np.ones(2, bool), fps=np.float64(30), scheme=np.arange(2))
    with pytest.raises(InputError, match=r"bad\.npz: not a facedetail track \('scheme' must be"):
        read_track(bad)
    doc = {"points": points.tolist(), "scheme": "dlib68_iris"}
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"bad\.json: scheme dlib68_iris has 70 points"):
        read_track(tmp_path / "bad.json")
    (tmp_path / "bad.json").write_text(json.dumps({"points": points.tolist(), "scheme": 3}))
    with pytest.raises(InputError, match=r"bad\.json: 'scheme' must be a point scheme's name"):
        read_track(tmp_path / "bad.json")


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


# --------------------------------------------------------------------------- outputs

import errno  # noqa: E402
import os  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

from facedetail.io import (  # noqa: E402
    OUTPUT_MARKER,
    FrameSource,
    atomic_dir,
    check_output,
    match_frame_size,
)


@pytest.fixture
def umask022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def test_an_output_that_is_an_input_is_refused_by_inode(tmp_path, monkeypatch):
    clip = tmp_path / "c.mp4"
    clip.write_bytes(b"video")
    with pytest.raises(InputError, match=r"c.mp4: is the input .*c.mp4 \(the same file\)"):
        check_output(clip, [clip])
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError, match="is the input"):
        check_output("c.mp4", [clip])  # relative and absolute
    (tmp_path / "link.mp4").symlink_to(clip)
    with pytest.raises(InputError, match=r"link.mp4: is the input"):
        check_output(tmp_path / "link.mp4", [clip])
    os.link(clip, tmp_path / "hard.mp4")
    with pytest.raises(InputError, match=r"hard.mp4: is the input"):
        check_output(tmp_path / "hard.mp4", [None, clip])
    assert clip.read_bytes() == b"video"
    assert check_output(tmp_path / "m.fdm", [clip, None], (".fdm",)) == tmp_path / "m.fdm"


def test_an_output_with_a_wrong_suffix_or_place_is_refused(tmp_path):
    with pytest.raises(InputError, match=r"c.mp4: the model must end in .fdm$"):
        check_output(tmp_path / "c.mp4", [], (".fdm",), "model")
    with pytest.raises(InputError, match=r"out.fdm: is a folder; the model must be a file name"):
        (tmp_path / "out.fdm").mkdir()
        check_output(tmp_path / "out.fdm", [], (".fdm",), "model")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(InputError, match=r"m.fdm: cannot be created: .*notes.txt is a file"):
        check_output(tmp_path / "notes.txt" / "sub" / "m.fdm")
    with pytest.raises(InputError, match=r"is too long \(304 bytes; this file system allows 255\)"):
        check_output(tmp_path / ("a" * 300 + ".fdm"))
    # a missing folder is fine: it is created on writing
    assert check_output(tmp_path / "new" / "m.fdm", [], (".fdm",))


def test_an_output_in_a_folder_that_cannot_be_written_is_refused(tmp_path):
    if os.access("/sys", os.W_OK) and not os.path.ismount("/sys"):
        pytest.skip("/sys is writable here")
    with pytest.raises(InputError, match=r"/sys/m.fdm: cannot write in the folder /sys \("):
        check_output("/sys/m.fdm")


def test_a_read_only_folder_is_refused_for_an_ordinary_user(tmp_path):
    """As root every folder is writable: then check as 'nobody' in a child process."""
    import shutil
    import tempfile

    top = Path(tempfile.mkdtemp(dir="/tmp"))
    ro = top / "ro"
    try:
        top.chmod(0o755)
        ro.mkdir()
        ro.chmod(0o555)
        want = f"{ro / 'm.fdm'}: cannot write in the folder {ro} (permission denied)"
        if os.geteuid() != 0:
            with pytest.raises(InputError, match=re.escape(want)):
                check_output(ro / "m.fdm")
            return
        code = (
            "import sys; sys.path.insert(0, sys.argv[1]); from facedetail.io import check_output\n"
            "from facedetail.errors import InputError\n"
            "try:\n    check_output(sys.argv[2])\nexcept InputError as e:\n    print(e)\n"
        )
        src = str(Path(__file__).resolve().parents[1] / "src")
        try:
            run = subprocess.run(
                [sys.executable, "-c", code, src, str(ro / "m.fdm")],
                user=65534,
                capture_output=True,
                text=True,
                timeout=60,
            )
        except PermissionError:
            pytest.skip("nobody cannot run this interpreter here")
        if run.returncode:
            pytest.skip(f"nobody cannot import facedetail here: {run.stderr[-200:]}")
        assert run.stdout.strip() == want
    finally:
        ro.chmod(0o755)
        shutil.rmtree(top)


def test_a_folder_output_must_not_hold_an_input_or_foreign_files(tmp_path):
    out = tmp_path / "frames"
    out.mkdir()
    (out / "drive.mp4").write_bytes(b"v")
    with pytest.raises(InputError, match=r"frames: holds .*drive.mp4; replacing the folder"):
        check_output(out, [out / "drive.mp4"], kind="dir")
    with pytest.raises(InputError, match=r"frames: holds .*frames/new.mp4"):
        check_output(out, [out / "new.mp4"], kind="dir")  # another output, not yet written
    with pytest.raises(InputError, match=r"frames: holds .*frames"):
        check_output(out, [out], kind="dir")
    with pytest.raises(InputError, match=r"frames: the folder exists and holds 1 entry"):
        check_output(out, [], kind="dir")
    (out / OUTPUT_MARKER).write_text("")
    assert check_output(out, [tmp_path / "other.mp4"], kind="dir") == out
    (tmp_path / "f").write_text("x")
    with pytest.raises(InputError, match=r"f: exists and is not a folder"):
        check_output(tmp_path / "f", kind="dir")


def test_outputs_get_the_umask_permissions_also_when_replacing(tmp_path, umask022):
    target = tmp_path / "out.bin"
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"1")
    assert target.stat().st_mode & 0o777 == 0o644
    os.umask(0o027)
    target.chmod(0o600)
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"2")
    assert target.read_bytes() == b"2"  # replaced
    assert target.stat().st_mode & 0o777 == 0o640


def test_a_symlink_output_is_kept_and_its_file_replaced(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    with atomic_path(link) as tmp:
        tmp.write_text("new")
    assert link.is_symlink() and real.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.txt", "real.txt"]


def test_a_long_name_that_fits_is_written(tmp_path):
    target = tmp_path / ("n" * 250 + ".fdm")  # the temporary name must not be longer
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"x")
    assert target.read_bytes() == b"x"


def test_write_errors_become_one_line_and_leave_nothing(tmp_path):
    target = tmp_path / "out.bin"
    for code, words in [
        (errno.ENOSPC, "no space left on device"),
        (errno.EROFS, "read-only file system"),
        (errno.EACCES, "permission denied"),
    ]:
        with (
            pytest.raises(InputError, match=f"^{words} writing {target}$"),
            atomic_path(target) as tmp,
        ):
            tmp.write_bytes(b"half")
            raise OSError(code, os.strerror(code))
        assert list(tmp_path.iterdir()) == []
    # an error about another file (an input read inside the block) is not disguised
    with pytest.raises(PermissionError), atomic_path(target):
        raise PermissionError(errno.EACCES, "Permission denied", "/elsewhere/input.mp4")
    (tmp_path / "f.txt").write_text("x")
    with pytest.raises(InputError, match=r"^a parent exists and is not a folder writing .*f.txt"):
        with atomic_path(tmp_path / "f.txt" / "out.bin"):
            pass
    with pytest.raises(InputError, match=r"^a parent is not a folder writing .*f.txt/a/out.bin"):
        with atomic_dir(tmp_path / "f.txt" / "a" / "out.bin"):
            pass
    with pytest.raises(InputError, match=r"out.bin: is a folder"):
        (tmp_path / "out.bin").mkdir()
        with atomic_path(target):
            pass


def test_a_real_write_limit_is_a_one_line_error(tmp_path):
    """RLIMIT_FSIZE makes write(2) fail with EFBIG, as a full disk fails with ENOSPC."""
    code = (
        "import resource, signal, sys\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (10000, resource.RLIM_INFINITY))\n"
        "from facedetail.io import atomic_path\nfrom facedetail.errors import InputError\n"
        "try:\n    with atomic_path(sys.argv[1]) as tmp, open(tmp, 'wb') as fh:\n"
        "        fh.write(b'x' * 100000)\nexcept InputError as e:\n    print(e)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    run = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "big.bin")],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert run.stdout.strip() == f"file too large writing {tmp_path / 'big.bin'}", run.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_read_only_file_system_is_a_one_line_error():
    if os.access("/sys", os.W_OK) and not os.path.ismount("/sys"):
        pytest.skip("/sys is writable here")
    with pytest.raises(InputError, match=r"writing /sys/out.bin$"), atomic_path("/sys/out.bin"):
        pass


def test_atomic_dir_appears_whole_or_not_at_all(tmp_path):
    out = tmp_path / "report"
    with atomic_dir(out) as tmp:
        (tmp / "a.json").write_text("1")
        (tmp / "b.md").write_text("2")
        assert not out.exists()
    assert sorted(p.name for p in out.iterdir()) == [OUTPUT_MARKER, "a.json", "b.md"]
    with pytest.raises(RuntimeError), atomic_dir(out) as tmp:
        (tmp / "a.json").write_text("half")
        raise RuntimeError("full disk")
    assert (out / "a.json").read_text() == "1"  # the earlier output is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]
    with atomic_dir(out) as tmp:  # an output of ours is replaced
        (tmp / "c.png").write_text("3")
    assert sorted(p.name for p in out.iterdir()) == [OUTPUT_MARKER, "c.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_atomic_dir_refuses_a_foreign_folder_before_any_work(tmp_path):
    mine = tmp_path / "photos"
    mine.mkdir()
    (mine / "holiday.jpg").write_bytes(b"j")
    ran = []
    with pytest.raises(InputError, match=r"photos: the folder exists and holds 1 entry"):
        with atomic_dir(mine):
            ran.append(True)
    assert ran == [] and [p.name for p in mine.iterdir()] == ["holiday.jpg"]
    empty = tmp_path / "empty"
    empty.mkdir()
    with atomic_dir(empty) as tmp:
        (tmp / "x").write_text("x")
    assert (empty / "x").exists()


def test_atomic_dir_through_a_symlink_keeps_the_link(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "link"
    link.symlink_to(real)
    with atomic_dir(link) as tmp:
        (tmp / "f.txt").write_text("f")
    assert link.is_symlink() and (real / "f.txt").read_text() == "f"


def test_atomic_dir_umask(tmp_path, umask022):
    with atomic_dir(tmp_path / "d") as tmp:
        (tmp / "f").write_text("f")
    assert (tmp_path / "d").stat().st_mode & 0o777 == 0o755


# --------------------------------------------------------------------------- images, video


def test_a_cmyk_jpeg_is_read_in_its_true_colours(tmp_path):
    from PIL import Image

    rgb = np.zeros((32, 48, 3), np.uint8)
    rgb[:, :16] = (200, 40, 30)
    rgb[:, 16:32] = (30, 160, 60)
    rgb[:, 32:] = (240, 220, 200)
    Image.fromarray(rgb).convert("CMYK").save(tmp_path / "cmyk.jpg", quality=95)
    assert Image.open(tmp_path / "cmyk.jpg").mode == "CMYK"
    got = open_source(tmp_path / "cmyk.jpg").read([0])[0]
    assert got.shape == (32, 48, 3)
    assert np.abs(got.astype(int) - rgb).mean() < 6  # JPEG error, not a negative


def test_palette_16_bit_and_gray_images(tmp_path):
    from PIL import Image

    rgb = np.zeros((8, 8, 3), np.uint8)
    rgb[:4] = (255, 0, 0)
    rgb[4:] = (0, 0, 255)
    Image.fromarray(rgb).convert("P").save(tmp_path / "p.png")
    assert Image.open(tmp_path / "p.png").mode == "P"
    np.testing.assert_array_equal(open_source(tmp_path / "p.png").read([0])[0], rgb)
    deep = np.full((8, 8), 32896, np.uint16)  # 128 * 257
    deep[0, 0] = 65535
    Image.fromarray(deep).save(tmp_path / "d.png")
    got = open_source(tmp_path / "d.png").read([0])[0]
    assert got.shape == (8, 8, 3) and got[0, 0, 0] == 255 and got[1, 1, 1] == 128
    Image.fromarray(np.full((8, 8), 77, np.uint8)).save(tmp_path / "g.png")
    assert (open_source(tmp_path / "g.png").read([0])[0] == 77).all()


def test_a_text_file_named_png_is_not_an_image(tmp_path):
    fake = tmp_path / "x.png"
    fake.write_text("hello, not a picture")
    with pytest.raises(InputError, match=r"x.png: not a readable image \(not an image file\)$"):
        open_source(fake)
    with pytest.raises(InputError, match=r"/x.png: not a readable image \(not an image file\)$"):
        open_source(tmp_path)  # the folder: its one bad image is named


def test_a_damaged_image_in_a_folder_is_named_when_read(tmp_path):
    import imageio.v3 as iio

    noise = np.random.default_rng(0).integers(0, 255, (200, 200, 3), dtype=np.uint8)
    iio.imwrite(tmp_path / "a.jpg", noise)
    data = (tmp_path / "a.jpg").read_bytes()
    (tmp_path / "b.jpg").write_bytes(data[: len(data) // 2])  # the header is intact
    src = open_source(tmp_path)
    with pytest.raises(InputError, match=r"/b.jpg: not a readable image \("):
        list(src.iter_frames())


def _segment(path, h, w, n):
    import av

    with av.open(str(path), "w", format="mpegts") as c:
        s = c.add_stream("libx264", rate=10)
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        for i in range(n):
            c.mux(s.encode(av.VideoFrame.from_ndarray(np.full((h, w, 3), 20 * i, np.uint8))))
        c.mux(s.encode(None))


def test_a_video_whose_resolution_changes_is_refused(tmp_path):
    _segment(tmp_path / "a.ts", 32, 32, 5)
    _segment(tmp_path / "b.ts", 48, 64, 3)
    both = tmp_path / "ab.ts"
    both.write_bytes((tmp_path / "a.ts").read_bytes() + (tmp_path / "b.ts").read_bytes())
    with pytest.raises(InputError, match=r"ab.ts: frame 5 is 64x48, the earlier frames 32x32"):
        open_source(both)
    assert len(open_source(tmp_path / "a.ts")) == 5


def test_reading_a_frame_past_the_end_is_an_input_error(tmp_path):
    _segment(tmp_path / "a.ts", 32, 32, 3)
    src = open_source(tmp_path / "a.ts")
    with pytest.raises(InputError, match="no frame 7: it has 3 frames"):
        src.read([7])


# --------------------------------------------------------------------------- CSV


def _csv(tmp_path, text, name="m.csv", encoding="utf-8"):
    path = tmp_path / name
    path.write_bytes(text.encode(encoding) if isinstance(text, str) else text)
    return path


ROW = "1,2,3,4,5,6"


def test_csv_with_a_byte_order_mark_keeps_its_first_row(tmp_path):
    path = _csv(tmp_path, f"\ufeff0,{ROW}\n1,{ROW}\n2,{ROW}\n")
    np.testing.assert_array_equal(read_track(path).frames, [0, 1, 2])
    path = _csv(tmp_path, f"\ufeffframe,x0,y0,x1,y1,x2,y2\n0,{ROW}\n")
    np.testing.assert_array_equal(read_track(path).frames, [0])


def test_csv_text_in_a_data_row_is_an_error_not_a_header(tmp_path):
    path = _csv(tmp_path, f"0,1,abc,3,4,5,6\n1,{ROW}\n2,{ROW}\n")
    with pytest.raises(InputError, match=r"m.csv: line 1, column 3: 'abc' is not a number$"):
        read_track(path)
    path = _csv(tmp_path, f"frame,x0,y0,x1,y1,x2,y2\n0,{ROW}\n\n2,1,2,3,x,5,6\n")
    with pytest.raises(InputError, match=r"line 4, column 5: 'x' is not a number"):
        read_track(path)
    path = _csv(tmp_path, f"frame,x0,y0,x1,y1\n0,{ROW}\n")
    with pytest.raises(InputError, match=r"the header on line 1 has 5 columns, line 2 7"):
        read_track(path)
    path = _csv(tmp_path, "frame,x0,y0,x1,y1,x2,y2\n")
    with pytest.raises(InputError, match="no rows of points"):
        read_track(path)


def test_csv_that_is_not_utf8_text(tmp_path):
    path = _csv(tmp_path, f"främe,x0,y0,x1,y1,x2,y2\n0,{ROW}\n", encoding="latin-1")
    with pytest.raises(InputError, match=r"m.csv: not UTF-8 text \(byte 0xe4 on line 1\)"):
        read_track(path)
    path = _csv(tmp_path, bytes(range(256)) * 4)
    with pytest.raises(InputError, match=r"m.csv: not a text file \(it holds binary data\)"):
        read_track(path)


def test_csv_frame_numbers(tmp_path):
    cases = [
        (f"0,{ROW}\n3.7,{ROW}\n", r"m.csv: frame 3.7 on line 2 is not a whole number$"),
        (f"0,{ROW}\n-1,{ROW}\n", r"m.csv: frame -1 on line 2 is negative$"),
        (f"0,{ROW}\n1,{ROW}\n0,{ROW}\n", r"m.csv: frame 0 appears twice, on line 1 and line 3$"),
        (f"inf,{ROW}\n", r"frame inf on line 1 is not a whole number"),
        (f",{ROW}\n", r"line 1 has no frame number"),
        (f"0,{ROW}\n5e12,{ROW}\n", r"frame 5000000000000 on line 2 is beyond any clip"),
    ]
    for text, message in cases:
        with pytest.raises(InputError, match=message):
            read_track(_csv(tmp_path, text))


def test_a_point_far_outside_any_frame_is_refused(tmp_path):
    path = _csv(tmp_path, f"0,{ROW}\n7,1,2,1e300,4,5,6\n")
    with pytest.raises(InputError, match=r"point 1 of frame 7 is at \(1e\+300, 4\), beyond"):
        read_track(path)
    js = tmp_path / "m.json"
    js.write_text(json.dumps({"points": [[[1, 2], [3, 4], [5, -2e6]]]}))
    with pytest.raises(InputError, match=r"point 2 of frame 0 is at \(5, -2e\+06\)"):
        read_track(js)


# --------------------------------------------------------------------------- JSON


def _json(tmp_path, doc):
    path = tmp_path / "m.json"
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return path


P3 = [[1, 2], [3, 4], [5, 6]]


def test_json_fields_of_the_wrong_type(tmp_path):
    cases = [
        ({"points": [P3], "frames": "0"}, r"'frames' must be a list of frame numbers"),
        ({"points": [P3, P3], "frames": [0, 1.5]}, r"frame 1.5 on frames\[1\] is not a whole"),
        ({"points": [P3, P3], "frames": [0, -1]}, r"frame -1 on frames\[1\] is negative"),
        ({"points": [P3, P3], "frames": [4, 4]}, r"frame 4 appears twice, on frames\[0\] and"),
        ({"points": [P3], "frames": [True]}, r"frames\[0\] is true, not a number"),
        ({"points": [P3], "frames": ["3"]}, r"frames\[0\] is \"3\", not a number"),
        ({"points": [P3], "frames": [0, 1]}, r"'frames' has 2 entries, 'points' 1"),
        ({"points": [P3], "fps": "30"}, r"'fps' must be a number in \(0, 1000\], got \"30\""),
        ({"points": [P3], "fps": 0}, r"'fps' must be a number"),
        ({"points": [P3], "fps": 1e9}, r"'fps' must be a number"),
        ('{"points": [[[1,2],[3,4],[5,6]]], "fps": NaN}', r"'fps' must be a number .* got NaN"),
        ({"points": [P3], "fps": True}, r"'fps' must be a number"),
        ({"points": [P3], "stable": "0,1"}, r"'stable' must be a list of point indices"),
        ({"points": [P3], "stable": [0, 9]}, r"'stable' names point 9, but frames have 3"),
        ({"points": [P3], "stable": [0, 0]}, r"'stable' must name at least 2 distinct"),
        ({"points": [P3], "stable": [True, False]}, r"'stable' must be a list of point"),
        ({"points": [[[1, "2"], [3, 4], [5, 6]]]}, r"point 0 of frame 0 must be \[x, y\] num"),
        ({"points": [[[1, 2, 3], [3, 4], [5, 6]]]}, r"point 0 of frame 0 must be \[x, y\]$"),
        ({"points": [P3, "x"]}, r"frame 1 must be a list of \[x, y\] points"),
        ({"points": [None, None]}, r"every frame of 'points' is null"),
        ({"points": [P3], "frame_size": [0, 4]}, r"'frame_size' must be \[height, width\]"),
        ({"points": [P3, [[1, 2], [3, None], [5, 6]]], "frames": [3, 9]}, "point 1 of frame 9"),
        ([P3], r"expected an object with a 'points' list"),
        ("[" * 100000, r"not valid JSON"),
    ]
    for doc, message in cases:
        with pytest.raises(InputError, match=message):
            read_track(_json(tmp_path, doc))


def test_json_null_frames_are_frames_without_a_face(tmp_path):
    track = read_track(_json(tmp_path, {"points": [P3, None, P3], "frames": [0, 5, 9]}))
    np.testing.assert_array_equal(track.found, [True, False, True])
    assert np.isnan(track.points[1]).all() and track.points.shape == (3, 3, 2)


def test_json_with_a_byte_order_mark_or_latin1(tmp_path):
    path = tmp_path / "m.json"
    path.write_bytes(b"\xef\xbb\xbf" + json.dumps({"points": [P3]}).encode())
    assert read_track(path).n_points == 3
    path.write_bytes('{"points": [], "note": "é"}'.encode("latin-1"))
    with pytest.raises(InputError, match=r"not UTF-8 text \(byte 0xe9 on line 1\)"):
        read_track(path)


# --------------------------------------------------------------------------- npz


def _npz(tmp_path, **arrays):
    base = {
        "points": np.ones((2, 3, 2)),
        "found": np.ones(2, bool),
        "fps": np.float64(30),
        "frame_size": np.array([48, 64]),
        "source": np.str_("c.mp4"),
    }
    base.update(arrays)
    base = {k: v for k, v in base.items() if v is not None}
    path = tmp_path / "t.npz"
    np.savez(path, **base)
    return path


def test_npz_tracks_are_validated(tmp_path):
    nan = np.ones((2, 3, 2))
    nan[1, 2, 0] = np.nan
    cases = [
        ({"points": np.ones((2, 3))}, r"'points' is float64 \(2, 3\), expected float \(N, P, 2\)"),
        ({"points": np.ones((2, 2, 2))}, r"at least 1 frame of 3 points"),
        ({"points": np.array([[["a", "b"]] * 3] * 2)}, r"'points' is <U1"),
        ({"found": np.ones(3, bool)}, r"'found' is bool \(3,\), expected bool \(2,\)"),
        ({"found": np.ones(2)}, r"'found' is float64 \(2,\)"),
        ({"fps": np.float64(np.nan)}, r"'fps' must be one number in \(0, 1000\]"),
        ({"fps": np.array([30.0, 25.0])}, r"'fps' must be one number"),
        ({"frame_size": np.array([48, 64, 3])}, r"'frame_size' must be two integers"),
        ({"frame_size": np.array([48.0, 64.0])}, r"'frame_size' must be two integers"),
        ({"frame_size": np.array([0, 64])}, r"'frame_size' is \[0, 64\]"),
        ({"points": nan}, r"t.npz: point 2 of frame 1 is not a number"),
        ({"points": np.full((2, 3, 2), 1e7)}, r"point 0 of frame 0 is at \(1e\+07, 1e\+07\)"),
        ({"fps": None}, r"no 'fps' entry"),
        ({"frames": np.array([0, 0])}, r"frame 0 appears twice, on row 0 and row 1"),
        ({"frames": np.array([0, -3])}, r"'frames' must be 2 integers >= 0"),
        ({"stable": np.array([0, 5])}, r"'stable' must be point indices in \[0, 3\)"),
        ({"source": np.array([1, 2])}, r"'source' must be a string"),
    ]
    for arrays, message in cases:
        with pytest.raises(InputError, match=message):
            read_track(_npz(tmp_path, **arrays))
    # NaN where no face was found is what a track holds: accepted
    nan_row = np.ones((2, 3, 2))
    nan_row[1] = np.nan
    track = read_track(_npz(tmp_path, points=nan_row, found=np.array([True, False])))
    assert track.found.tolist() == [True, False]


def test_npz_that_is_not_an_archive_or_holds_objects(tmp_path):
    path = tmp_path / "t.npz"
    path.write_text("just text")
    with pytest.raises(InputError, match=r"t.npz: not a facedetail track \(not an .npz archive\)$"):
        read_track(path)
    np.savez(path, points=np.array([object()], dtype=object), found=np.ones(1, bool), fps=30.0)
    with pytest.raises(InputError, match=r"holds Python objects, which are not read for safety"):
        read_track(path)
    good = _npz(tmp_path)
    path.write_bytes(good.read_bytes()[:100])
    with pytest.raises(InputError, match=r"not a facedetail track \("):
        read_track(path)


# --------------------------------------------------------------------------- writers


def _track(frame_size=(48, 64), stable=None):
    rng = np.random.default_rng(3)
    points = rng.random((4, 5, 2)) * 60
    found = np.array([True, False, True, True])
    points[1] = np.nan
    return Track(points, found, 25.0, frame_size, "clip.mp4", stable, np.array([0, 2, 4, 6]))


def test_write_track_keeps_an_unknown_frame_size_unknown(tmp_path):
    write_track(tmp_path / "t.npz", _track(frame_size=None))
    assert read_track(tmp_path / "t.npz").frame_size is None
    with np.load(tmp_path / "t.npz") as z:
        assert "frame_size" not in z.files


def test_write_points_round_trips_in_all_three_formats(tmp_path):
    track = _track(stable=(0, 2, 4))
    found = track.found
    for suffix in (".npz", ".csv", ".json"):
        write_points(tmp_path / f"p{suffix}", track)
        back = read_track(tmp_path / f"p{suffix}")
        if suffix == ".npz":
            np.testing.assert_array_equal(back.found, found)
            np.testing.assert_array_equal(back.points[found], track.points[found])
            np.testing.assert_array_equal(back.frames, track.frames)
            assert back.source == "clip.mp4"
        else:
            assert back.found.all()
            np.testing.assert_array_equal(back.frames, track.frames[found])
            np.testing.assert_allclose(back.points, track.points[found], atol=5e-4)
        if suffix != ".csv":  # CSV holds points only
            assert back.fps == 25.0 and back.frame_size == (48, 64) and back.stable == (0, 2, 4)
    lines = (tmp_path / "p.csv").read_text().splitlines()
    assert lines[0] == "frame," + ",".join(f"x{i},y{i}" for i in range(5))
    assert lines[1] == "0," + ",".join(f"{v:.3f}" for v in track.points[0].ravel())
    doc = json.loads((tmp_path / "p.json").read_text())
    assert sorted(doc) == ["fps", "frame_size", "frames", "points", "stable"]
    assert doc["points"][0][0] == [round(v, 3) for v in track.points[0, 0]]
    with pytest.raises(InputError, match=r"p.txt: the track file must end in .npz, .csv, .json"):
        write_points(tmp_path / "p.txt", track)


def test_another_clips_track_is_refused(tmp_path):
    source = FrameSource(tmp_path / "c.mp4", "video", ["frame 0"], 30.0, (480, 640))
    track = _track(frame_size=(720, 1280))
    with pytest.raises(
        InputError,
        match=r"t.npz: the points are for 1280x720 frames, but .*c.mp4 is 640x480 "
        r"\(a track of another clip\?\)",
    ):
        match_frame_size(track, source, "t.npz")
    match_frame_size(_track(frame_size=(480, 640)), source)
    match_frame_size(_track(frame_size=None), source)


def test_an_existing_output_may_be_replaced(tmp_path):
    from facedetail.io import check_output

    for kind, make in (("file", lambda p: p.write_text("old")), ("dir", lambda p: p.mkdir())):
        out = tmp_path / f"existing-{kind}"
        make(out)
        assert check_output(out, [], None, "output", kind) == out


def test_write_video_preset_trades_encoder_time_not_frames(tmp_path):
    from facedetail.io import PRESETS, write_video

    rng = np.random.default_rng(3)
    base = cv2.GaussianBlur(rng.integers(0, 256, (64, 80, 3), dtype=np.uint8), (0, 0), 2)
    frames = [np.roll(base, k, axis=1) for k in range(6)]
    fast, slow = tmp_path / "fast.mp4", tmp_path / "slow.mp4"
    assert write_video(fast, frames, 25.0) == 6  # veryfast, the default
    assert write_video(slow, frames, 25.0, preset="medium") == 6
    assert fast.read_bytes() != slow.read_bytes()  # the preset reached the encoder
    for path in (fast, slow):
        decoded = list(open_source(path).iter_frames())
        assert len(decoded) == 6
        for want, got in zip(frames, decoded, strict=True):
            assert np.abs(want.astype(int) - got).mean() < 3
    assert PRESETS[0] == "ultrafast" and "veryfast" in PRESETS
    with pytest.raises(ValueError, match="preset must be one of ultrafast, superfast"):
        write_video(tmp_path / "x.mp4", frames, 25.0, preset="quick")
    assert not (tmp_path / "x.mp4").exists()


def test_write_video_threads_reach_x264(tmp_path):
    from facedetail.io import write_video

    frames = [np.full((128, 128, 3), 10 * k, np.uint8) for k in range(3)]  # 8 macroblock rows
    for threads in (1, 2):  # x264 writes its settings into the stream: "threads=1 ..."
        out = tmp_path / f"t{threads}.mp4"
        assert write_video(out, frames, 25.0, threads=threads) == 3
        assert f" threads={threads} ".encode() in out.read_bytes()
    assert write_video(tmp_path / "auto.mp4", frames, 25.0, threads=0) == 3
    if (os.cpu_count() or 1) <= 2:  # the default: one thread where synthesis takes the cores
        assert write_video(tmp_path / "d.mp4", frames, 25.0) == 3
        assert b" threads=1 " in (tmp_path / "d.mp4").read_bytes()
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="threads must be a whole number >= 0"):
            write_video(tmp_path / "x.mp4", frames, 25.0, threads=bad)
    assert not (tmp_path / "x.mp4").exists()


# ------------------------------------------------------------------ upright frames
def _stored_turned(path, frames, degrees):
    """An mp4 whose stored frames are ``frames`` and whose display matrix turns them."""
    import av

    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=10)
        s.height, s.width = frames[0].shape[:2]
        s.pix_fmt = "yuv420p"
        s.options = {"crf": "12"}
        s.set_display_rotation(degrees)
        for f in frames:
            c.mux(s.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f), "rgb24")))
        c.mux(s.encode(None))


@pytest.mark.parametrize("degrees", [-90, 90, 180, 0])
def test_a_videos_display_matrix_is_applied_as_opencv_applies_it(tmp_path, degrees):
    rng = np.random.default_rng(1)
    stored = [cv2.GaussianBlur(rng.integers(0, 256, (48, 64, 3), np.uint8), (0, 0), 3)] * 3
    path = tmp_path / f"turned{degrees}.mp4"
    _stored_turned(path, stored, degrees)
    src = open_source(path)
    frames = list(src.iter_frames())
    upright = (64, 48) if degrees % 180 else (48, 64)
    assert src.size == upright and all(f.shape[:2] == upright for f in frames) and len(frames) == 3
    cap = cv2.VideoCapture(str(path))  # OpenCV turns by the display matrix itself
    ok, bgr = cap.read()
    cap.release()
    assert ok and frames[0].flags.c_contiguous
    assert np.abs(frames[0].astype(int) - bgr[..., ::-1]).mean() < 0.5


def test_a_display_matrix_that_is_no_quarter_turn_is_refused(tmp_path):
    path = tmp_path / "tilted.mp4"
    _stored_turned(path, [np.zeros((32, 32, 3), np.uint8)] * 2, 45)
    pattern = r"tilted\.mp4: its display matrix turns the picture by 4[45] degrees; .* quarter"
    with pytest.raises(InputError, match=pattern):
        open_source(path)


def test_a_sideways_phone_clip_is_tracked_upright(tmp_path, man_mouth_frames):
    """A portrait phone clip: landscape frames, a display matrix (dlib finds no face
    in them as stored)."""
    from facedetail.tracking import track_frames

    upright = man_mouth_frames[:6, :, 40:440]  # 480 x 400
    path = tmp_path / "phone.mp4"
    _stored_turned(path, [np.rot90(f, 1) for f in upright], -90)  # shown turned clockwise
    src = open_source(path)
    assert src.size == (480, 400) and src.turns == 3
    frames = np.stack(list(src.iter_frames()))
    assert np.abs(frames.astype(int) - upright).mean() < 3  # the frames as filmed
    _, found = track_frames(frames)
    assert found.all()


def test_an_exif_orientation_is_applied_as_opencv_applies_it(tmp_path):
    from PIL import Image

    rng = np.random.default_rng(2)
    stored = cv2.GaussianBlur(rng.integers(0, 256, (40, 60, 3), np.uint8), (0, 0), 2)
    folder = tmp_path / "photos"
    folder.mkdir()
    for tag in (1, 3, 6, 8):
        img = Image.fromarray(stored)
        exif = img.getexif()
        exif[0x0112] = tag
        img.save(folder / f"o{tag}.png" if tag == 1 else folder / f"o{tag}.jpg",
                 exif=exif.tobytes(), quality=95)  # fmt: skip
    for tag in (3, 6, 8):
        got = open_source(folder / f"o{tag}.jpg")
        image = next(got.iter_frames())
        want = cv2.imread(str(folder / f"o{tag}.jpg"))[..., ::-1]  # imread applies EXIF
        assert got.size == want.shape[:2] == ((60, 40) if tag in (6, 8) else (40, 60))
        np.testing.assert_array_equal(image, want)
    # One size for the folder, counted upright: a portrait photo beside landscape ones.
    pattern = r"images differ in size: o1\.png is 60x40, o6\.jpg is 40x60"
    with pytest.raises(InputError, match=pattern):
        open_source(folder)
    (folder / "o1.png").unlink()
    (folder / "o3.jpg").unlink()
    portraits = open_source(folder)  # o6 and o8: both 40 wide once upright
    assert portraits.size == (60, 40)
    for name, image in zip(portraits.names, portraits.iter_frames(), strict=True):
        np.testing.assert_array_equal(image, cv2.imread(str(folder / name))[..., ::-1])
