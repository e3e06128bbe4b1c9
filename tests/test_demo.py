import json

import imageio.v3 as iio
import numpy as np

from facedetail.cli import main


def test_demo_runs_the_whole_job_without_data(tmp_path, capsys):
    from facedetail import load_model

    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out), "--frames", "80", "--size", "192", "-q"]) == 0
    text = capsys.readouterr().out
    assert "facedetail demo: done" in text
    model = load_model(out / "actor.fdm")
    assert model.n_prototypes == 12 and model.n_regions >= 2
    report = json.loads((out / "evaluation" / "report.json").read_text())
    assert report["prototypes"] == 12 and report["regions"] == model.n_regions
    assert set(report["modes"]) >= {"enhance", "stats", "auto", "blend", "warp_only"}
    for mode in report["modes"].values():
        assert all(np.isfinite(v["mean"]) for v in mode.values())
    assert "| enhance |" in (out / "evaluation" / "report.md").read_text()
    for picture in ("inspect/regions.png", "evaluation/side_by_side_median.png"):
        img = iio.imread(out / picture)
        assert img.ndim == 3 and img.std() > 10, picture
    frames = list(iio.imiter(out / "animation.mp4", plugin="pyav"))
    assert len(frames) == 40 and frames[0].shape == (192, 192, 3)
    assert np.abs(frames[0].astype(int) - frames[20]).mean() > 0.5  # the face moves


def test_demo_refuses_a_size_too_small(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path / "d"), "--size", "16"]) == 2
    assert "demo needs --size from 128 to 2048" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_demo_refuses_a_folder_of_someone_else(tmp_path, capsys):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "notes.txt").write_text("keep")
    assert main(["demo", "-o", str(folder), "-q"]) == 2
    assert "holds 1 entry facedetail did not write" in capsys.readouterr().err
    assert [p.name for p in folder.iterdir()] == ["notes.txt"]
