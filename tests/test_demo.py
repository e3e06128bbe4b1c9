import imageio.v3 as iio

from facedetail.cli import main


def test_demo_runs_the_whole_job_without_data(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out), "--frames", "80", "--size", "192", "-q"]) == 0
    text = capsys.readouterr().out
    assert "facedetail demo: done" in text
    for path in (
        "actor.fdm",
        "inspect/regions.png",
        "evaluation/report.md",
        "evaluation/report.json",
        "evaluation/side_by_side_median.png",
        "animation.mp4",
    ):
        assert (out / path).is_file(), path
    assert len(list(iio.imiter(out / "animation.mp4", plugin="pyav"))) == 40
