"""SIGTERM during ``build``'s and ``animate``'s save: the folder is exactly as before."""

import shutil
import signal
import sys

import pytest
from _faults import part_files, signal_when, snapshot

from facedetail.synthetic import write_demo_inputs


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    folder = tmp_path_factory.mktemp("signals")
    clip, points, drive = write_demo_inputs(folder / "inputs", 96, 160)
    model = folder / "inputs" / "actor.fdm"
    build = [
        sys.executable, "-m", "facedetail.cli", "build", str(clip), "--points", str(points),
        "--prototypes", "6", "--max-regions", "4", "-q", "-o", str(model),
    ]  # fmt: skip
    import subprocess

    from _faults import python_env

    subprocess.run(build, env=python_env(), check=True, capture_output=True)
    return clip, points, drive, model


def _cli(*argv):
    return [sys.executable, "-m", "facedetail.cli", *map(str, argv)]


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_build_killed_during_its_save_leaves_nothing(demo, tmp_path, signum):
    clip, points, _, _ = demo
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(clip, work / "clip.mp4")
    shutil.copy(points, work / "points.json")
    before = snapshot(work)
    run = signal_when(
        _cli("build", work / "clip.mp4", "--points", work / "points.json", "--prototypes", "6",
             "--max-regions", "4", "-q", "-o", work / "actor.fdm"),
        signum,
        when=lambda: bool(part_files(work)),
        poll=0.001,
    )  # fmt: skip
    assert run.signalled, run.stderr
    assert run.returncode == 128 + signum, run.stderr
    assert "Traceback" not in run.stderr
    assert snapshot(work) == before, part_files(work)


def test_animate_killed_during_its_encoding_leaves_nothing(demo, tmp_path):
    _, _, drive, model = demo
    work = tmp_path / "work"
    work.mkdir()
    before = snapshot(work)
    run = signal_when(
        _cli("animate", model, "--drive", drive, "-q", "-o", work / "a.mp4",
             "--frames-dir", work / "frames"),
        signal.SIGTERM,
        when=lambda: len(part_files(work)) >= 2,  # the video's and the frames' temporaries
        poll=0.001,
    )  # fmt: skip
    assert run.signalled, run.stderr
    assert run.returncode == 128 + signal.SIGTERM, run.stderr
    assert snapshot(work) == before, part_files(work)
