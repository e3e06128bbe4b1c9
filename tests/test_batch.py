"""Batch rendering on Dask (facedetail.batch) on the synthetic actor, a LocalCluster of 2 workers.

One cluster serves the module (start-up is seconds on a loaded machine); the
tests hand its address to :func:`run_batch` as ``--scheduler`` would.  One
test lets ``run_batch`` start and close its own LocalCluster.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import signal
import threading
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

import imageio.v3 as iio  # noqa: E402

from facedetail import batch  # noqa: E402
from facedetail.batch import read_jobs, run_batch  # noqa: E402
from facedetail.errors import InputError  # noqa: E402
from facedetail.model_file import load_model  # noqa: E402
from facedetail.synthetic import write_demo_inputs  # noqa: E402

SRC = Path(__file__).resolve().parents[1] / "src"
FAST = "--points actor_points.json --prototypes 6 --max-regions 4 --grid 16"
HEADER = "kind,input,output,drive,mode,options\n"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """actor.mp4 (48 frames, 128 px), actor_points.json, drive_points.json (24 frames)."""
    folder = tmp_path_factory.mktemp("batch-inputs")
    write_demo_inputs(folder, 48, 128)
    return folder


@pytest.fixture(scope="module")
def cluster():
    env = {
        "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]),
        "NUMBA_NUM_THREADS": "1",
    }
    with (
        distributed.LocalCluster(
            n_workers=2,
            processes=True,
            threads_per_worker=1,
            dashboard_address=None,
            silence_logs=50,
            env=env,
        ) as c,
        distributed.Client(c) as client,
    ):
        client.wait_for_workers(2, timeout=60)
        yield c, client


def write_jobs(folder: Path, rows: list[str], name: str = "jobs.csv") -> Path:
    path = folder / name
    path.write_text(HEADER + "".join(r + "\n" for r in rows))
    return path


def results(outdir: Path) -> dict[str, dict]:
    with open(outdir / "results.csv", newline="") as fh:
        return {r["output"]: r for r in csv.DictReader(fh)}


def frames_of(path: Path) -> np.ndarray:
    return np.stack(list(iio.imiter(path, plugin="pyav")))


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def part_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if ".part" in p.name or ".chunks" in p.name)


@pytest.fixture(scope="module")
def built(inputs, cluster, tmp_path_factory):
    """A batch of builds, animations, a synthesis and an evaluation, run once.

    (jobs file, outdir, exit status, model cache of the workers before, after).
    """
    out = tmp_path_factory.mktemp("batch-out")
    jobs = write_jobs(
        inputs,
        [
            f"build,actor.mp4,actor.fdm,,,{FAST}",
            "animate,actor.fdm,anim.mp4,drive_points.json,,",
            "animate,actor.fdm,anim-enhance.mp4,drive_points.json,enhance,--lambda 2",
            "synthesize,actor.fdm,face.png,drive_points.json,,--frame 5",
            f"build,actor.mp4,second.fdm,,,{FAST} --prototypes 5",
            f'evaluate,actor.mp4,report,,,"{FAST} --max-frames 3 --no-flicker --modes blend"',
        ],
        "built.csv",
    )
    before = cluster[1].run(batch.cache_info)
    code = run_batch(jobs, out, scheduler=cluster[0].scheduler_address, progress=False)
    after = cluster[1].run(batch.cache_info)
    return jobs, out, code, before, after


def test_builds_and_animations_complete_with_valid_outputs(built, inputs):
    _, out, code, *_ = built
    assert code == 0
    res = results(out)
    assert [r["status"] for r in res.values()] == ["done"] * 6
    model = load_model(out / "actor.fdm")
    assert model.n_prototypes == 6
    assert load_model(out / "second.fdm").n_prototypes == 5
    n_drive = len(json.loads((inputs / "drive_points.json").read_text())["points"])
    for name in ("anim.mp4", "anim-enhance.mp4"):
        frames = frames_of(out / name)
        assert frames.shape[0] == n_drive == int(res[str(out / name)]["frames"])
        assert frames.std() > 5  # a face, not a blank
    face = iio.imread(out / "face.png")
    assert face.shape[2] == 3 and face.std() > 5
    report = json.loads((out / "report" / "report.json").read_text())
    assert report["frames_evaluated"] == 3 and list(report["modes"]) == ["blend"]
    manifest = json.loads((out / "manifest.json").read_text())["outputs"]
    assert manifest[str(out / "report")]["size"] == sum(
        p.stat().st_size for p in (out / "report").iterdir()
    )
    for name in ("actor.fdm", "anim.mp4", "face.png"):
        entry = manifest[str(out / name)]
        assert entry["size"] == (out / name).stat().st_size
        assert entry["sha256"] == sha256(out / name)
    assert part_files(out) == []


def test_a_drive_split_over_workers_equals_animate(built, inputs, cluster, tmp_path):
    """Frame ranges rendered on both workers, joined: the frames animate writes."""
    from facedetail.cli import main

    _, out, *_ = built
    model, drive = out / "actor.fdm", inputs / "drive_points.json"
    jobs = write_jobs(
        tmp_path,
        [
            f"animate,{model},split.mp4,{drive},,",
            f"animate,{model},split-enhance.mp4,{drive},enhance,--lambda 2",
        ],
    )
    with distributed.get_task_stream(cluster[1]) as stream:
        code = run_batch(jobs, tmp_path, scheduler=cluster[0].scheduler_address, progress=False)
    assert code == 0
    for row in (2, 3):
        keys = [
            t for t in stream.data if t["key"].startswith("render-") and f"-row{row}-" in t["key"]
        ]
        workers = {t["worker"] for t in keys}
        assert len(workers) == 2  # its frame ranges were rendered on both workers
    for name, extra in (
        ("split.mp4", []),
        ("split-enhance.mp4", ["--mode", "enhance", "--lambda", "2"]),
    ):
        ref = tmp_path / f"ref-{name}"
        argv = ["animate", str(model), "--drive", str(drive), "-o", str(ref), "-q", *extra]
        assert main(argv) == 0
        a, b = frames_of(ref), frames_of(tmp_path / name)
        assert a.shape == b.shape
        assert np.array_equal(a, b)
    # The batch's earlier renders of the same jobs are these frames too.
    assert np.array_equal(frames_of(out / "anim.mp4"), frames_of(tmp_path / "split.mp4"))


def test_models_are_loaded_once_per_worker(built):
    *_, before, after = built
    loads = sum(after[w]["loads"] - before[w]["loads"] for w in after)
    hits = sum(after[w]["hits"] - before[w]["hits"] for w in after)
    # Two animations (a plan and 4 frame ranges each) and a synthesis read actor.fdm:
    # 11 uses, at most one load per worker.
    assert 1 <= loads <= 2
    assert loads + hits == 11


def test_a_rerun_skips_complete_outputs(built, cluster):
    jobs, out, *_ = built
    stamps = {p.relative_to(out): p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    assert run_batch(jobs, out, scheduler=cluster[0].scheduler_address, progress=False) == 0
    assert {r["status"] for r in results(out).values()} == {"skipped (complete)"}
    for name in ("actor.fdm", "anim.mp4", "face.png", "report/report.json"):
        assert (out / name).stat().st_mtime_ns == stamps[Path(name)]


def test_an_interrupted_batch_reruns_only_what_was_left(inputs, cluster, tmp_path):
    """A batch with one failing job, then fixed: the rerun does that job (and a damaged output)."""
    address = cluster[0].scheduler_address
    rows = [
        f"build,actor.mp4,actor.fdm,,,{FAST}",
        "animate,actor.fdm,anim.mp4,drive_points.json,,--lambda 0.5",
        "synthesize,actor.fdm,face.png,drive_points.json,,--frame 999",
    ]
    jobs = write_jobs(tmp_path, [])
    for name in ("actor.mp4", "actor_points.json", "drive_points.json"):
        (tmp_path / name).symlink_to(inputs / name)
    out = tmp_path / "out"
    write_jobs(tmp_path, rows)
    assert run_batch(jobs, out, scheduler=address, progress=False) == 1
    res = results(out)
    assert res[str(out / "face.png")]["status"] == "failed"
    assert "no points for frame 999" in res[str(out / "face.png")]["error"]
    assert not (out / "face.png").exists()
    model_time = (out / "actor.fdm").stat().st_mtime_ns

    rows[2] = rows[2].replace("999", "3")  # fixed
    write_jobs(tmp_path, rows)
    assert run_batch(jobs, out, scheduler=address, progress=False) == 0
    res = results(out)
    assert [r["status"] for r in res.values()] == ["skipped (complete)"] * 2 + ["done"]
    assert (out / "actor.fdm").stat().st_mtime_ns == model_time

    # A damaged output is not complete: done again; what it reads is still complete.
    video = (out / "anim.mp4").read_bytes()
    (out / "anim.mp4").write_bytes(video[: len(video) // 2])
    assert run_batch(jobs, out, scheduler=address, progress=False) == 0
    res = results(out)
    assert [r["status"] for r in res.values()] == [
        "skipped (complete)",
        "done",
        "skipped (complete)",
    ]
    assert (out / "anim.mp4").read_bytes() == video

    # A changed option is another job: done again, and so is what waits for its output.
    rows[0] += " --levels 2"
    write_jobs(tmp_path, rows)
    assert run_batch(jobs, out, scheduler=address, progress=False) == 0
    assert [r["status"] for r in results(out).values()] == ["done"] * 3


def test_a_bad_row_fails_alone(inputs, tmp_path, capsys):
    """Bad option, missing input, a run-time refusal: those rows fail, with why; the rest run.

    run_batch starts and closes its own LocalCluster of 2 workers here.
    """
    jobs = write_jobs(
        inputs,
        [
            f"build,actor.mp4,good.fdm,,,{FAST}",
            "animate,good.fdm,good.mp4,drive_points.json,,--lambda -1",
            "build,nowhere.mp4,lost.fdm,,,",
            "animate,lost.fdm,lost.mp4,drive_points.json,,",
            "synthesize,good.fdm,late.png,drive_points.json,,--frame 12345",
            "synthesize,good.fdm,fine.png,drive_points.json,,--frame 2",
        ],
        "bad-row.csv",
    )
    out = tmp_path / "out"
    assert run_batch(jobs, out, workers=2, progress=True) == 1
    res = results(out)
    status = {Path(k).name: (r["status"], r["error"]) for k, r in res.items()}
    assert status["good.fdm"] == ("done", "")
    assert status["fine.png"] == ("done", "")
    assert status["good.mp4"][0] == "failed"
    assert "row 3, column options: --lambda must be a number" in status["good.mp4"][1]
    assert status["lost.fdm"][0] == "failed"
    assert "row 4, column input" in status["lost.fdm"][1]
    assert "nowhere.mp4 does not exist" in status["lost.fdm"][1]
    assert status["lost.mp4"] == ("skipped", "row 4 failed")
    assert status["late.png"][0] == "failed"
    assert "no points for frame 12345" in status["late.png"][1]
    assert not (out / "good.mp4").exists() and not (out / "lost.mp4").exists()
    assert part_files(out) == []
    printed = capsys.readouterr()
    summary = printed.out.strip().splitlines()[-1]
    assert summary.endswith(" s") and "6 jobs: 2 done, 3 failed, 1 skipped" in summary
    assert "bad-row.csv row 3, column options: --lambda" in printed.err  # said before it runs
    assert "row 6 failed: " in printed.err and "frames" in printed.err  # and the bars


def test_the_engine_options_are_checked(inputs, tmp_path):
    jobs = write_jobs(inputs, [f"build,actor.mp4,m.fdm,,,{FAST}"], "engine.csv")
    with pytest.raises(InputError, match="--scheduler or --workers, not both"):
        run_batch(jobs, tmp_path, scheduler="tcp://127.0.0.1:1", workers=2)
    with pytest.raises(InputError, match="--workers must be a whole number from 1"):
        run_batch(jobs, tmp_path, workers=0)
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="exists and is not a folder"):
        run_batch(jobs, tmp_path / "file")
    assert not (tmp_path / "results.csv").exists()


class KillOnce(distributed.WorkerPlugin):
    """Kill the worker process (SIGKILL) when it starts a task of a prefix, once per prefix."""

    name = "kill-once"

    def __init__(self, folder: str, prefixes: tuple[str, ...]) -> None:
        self.folder, self.prefixes = folder, prefixes

    def transition(self, key, start, finish, **kwargs) -> None:
        if finish != "executing":
            return
        for prefix in self.prefixes:
            if str(key).startswith(prefix):
                marker = Path(self.folder) / f"killed-{prefix}"
                try:
                    os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                except FileExistsError:
                    return
                marker.write_text(str(os.getpid()))
                os.kill(os.getpid(), signal.SIGKILL)


def test_a_worker_killed_mid_batch_loses_nothing(inputs, cluster, tmp_path):
    _, client = cluster
    folder = tmp_path / "markers"
    folder.mkdir()
    pids = set(client.run(os.getpid).values())
    client.register_plugin(KillOnce(str(folder), ("build-", "render-")))
    jobs = write_jobs(
        inputs,
        [
            f"build,actor.mp4,k.fdm,,,{FAST}",
            "animate,k.fdm,k.mp4,drive_points.json,,",
            "synthesize,k.fdm,k.png,drive_points.json,,--frame 1",
        ],
        "killed.csv",
    )
    out = tmp_path / "out"
    try:
        done = {}
        runner = threading.Thread(
            target=lambda: done.setdefault(
                "code",
                run_batch(jobs, out, scheduler=cluster[0].scheduler_address, progress=False),
            )
        )
        runner.start()
        runner.join(timeout=240)
        assert not runner.is_alive()
    finally:
        client.unregister_worker_plugin(KillOnce.name)
    killed = {int(p.read_text()) for p in folder.iterdir()}
    assert len(killed) == 2  # two worker processes died: in a build, in a frame range
    assert killed & pids
    assert done["code"] == 0
    assert [r["status"] for r in results(out).values()] == ["done"] * 3
    assert load_model(out / "k.fdm").n_prototypes == 6
    n_drive = len(json.loads((inputs / "drive_points.json").read_text())["points"])
    assert frames_of(out / "k.mp4").shape[0] == n_drive
    assert iio.imread(out / "k.png").ndim == 3
    assert part_files(out) == []
    client.wait_for_workers(2, timeout=60)


# --------------------------------------------------------------------------- the jobs file


@pytest.mark.parametrize(
    "text, pattern",
    [
        ("", r"jobs.csv: empty"),
        ("kind,input\nbuild,a.mp4\n", r"row 1: no column 'output'"),
        ("kind,input,output,colour\n", r"row 1, column 4: unknown column 'colour'"),
        ("kind,input,output\n", r"no jobs below the header"),
        ("kind,input,output\nbiuld,a.mp4,a.fdm\n", r"row 2, column kind: 'biuld' is not one"),
        ("kind,input,output\nbuild,a.mp4\n", r"row 2: 2 cells, the header has 3"),
        ("kind,input,output\n\nbuild,,a.fdm\n", r"row 3, column input: empty"),
        ("kind,input,output,drive\nanimate,a.fdm,a.mp4,\n", r"row 2, column drive: empty"),
        ("kind,input,output,drive\nbuild,a.mp4,a.fdm,d.json\n", r"row 2, column drive: a build"),
        (
            "kind,input,output\nbuild,a.mp4,a.fdm\nbuild,b.mp4,./a.fdm\n",
            r"row 3, column output: .*a.fdm is also the output of row 2",
        ),
        ("kind,input,output\nevaluate,a.mp4,results.csv\n", r"row 2, column output: results.csv"),
        (
            "kind,input,output,drive\nanimate,b.fdm,a.fdm,d.json\nanimate,a.fdm,b.fdm,d.json\n",
            r"row 2, column input: the rows wait for each other \(2 -> 3 -> 2\)",
        ),
    ],
)
def test_a_bad_jobs_file_names_row_and_column(tmp_path, text, pattern):
    path = tmp_path / "jobs.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=pattern):
        read_jobs(path, tmp_path / "out")


def test_a_jobs_file_that_is_not_there_or_not_text(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        read_jobs(tmp_path / "none.csv", tmp_path)
    (tmp_path / "bin.csv").write_bytes(b"kind,input,output\n\xff\xfe")
    with pytest.raises(InputError, match="not UTF-8"):
        read_jobs(tmp_path / "bin.csv", tmp_path)


@pytest.mark.parametrize(
    "row, pattern",
    [
        ("animate,m.fdm,v.mp4,drive_points.json,,--lambda -1", r"column options: --lambda must"),
        ("animate,m.fdm,v.mp4,drive_points.json,,--nope", r"column options: unrecognized .*--nope"),
        ("animate,m.fdm,v.mp4,drive_points.json,sharp,", r"column mode: argument --mode"),
        ("animate,m.fdm,v.mp4,drive_points.json,,--drive x.json", r"--drive is given by the drive"),
        ("animate,m.fdm,v.mp4,drive_points.json,,-o w.mp4", r"-o is given by the output column"),
        ("animate,m.fdm,v.mp4,drive_points.json,,--frames-dir f", r"--frames-dir is not available"),
        ("animate,m.fdm,v.avi,drive_points.json,,", r"column output: .*must end in .mp4"),
        ("animate,m.fdm,v.mp4,drive_points.json,,'--hold", r"cannot split the options"),
        ("synthesize,m.fdm,s.png,drive_points.json,,--from actor.mp4", r"--from is not available"),
        ("build,actor.mp4,n.fdm,,,--grid 2", r"column options: .*grid"),
        ("build,actor.mp4,n.fdm,,,--points nowhere.json", r"--points .*nowhere.json does not"),
        ("build,actor.mp4,n.fdm,,,--points actor_points.json --smooth 1", r"--smooth applies"),
        ("build,actor.mp4,n.fdm,,,--points actor_points.json --gaze on", r"--gaze applies"),
        ('evaluate,actor.mp4,rep,,,"--modes blend,sharp"', r"column options: .*sharp"),
        ("build,actor.mp4,actor.mp4,,,", r"must end in .fdm"),
    ],
)
def test_a_bad_row_is_refused_before_anything_runs(inputs, tmp_path, row, pattern):
    jobs = write_jobs(inputs, [f"build,actor.mp4,m.fdm,,,{FAST}", row], "one-bad.csv")
    first, second = read_jobs(jobs, tmp_path)
    assert first.error is None and first.args.prototypes == 6
    assert second.error is not None and second.error.startswith("one-bad.csv row 3")
    assert __import__("re").search(pattern, second.error), second.error


def test_paths_and_dependencies(inputs, tmp_path):
    jobs = write_jobs(
        inputs,
        [
            f"build,actor.mp4,models/m.fdm,,,{FAST}",
            "animate,models/m.fdm,v.mp4,drive_points.json,,",
            f"animate,{tmp_path / 'out' / 'models' / 'm.fdm'},w.mp4,drive_points.json,,",
            "synthesize,v.mp4,s.png,drive_points.json,,--frame 1",
        ],
        "paths.csv",
    )
    build, anim, absolute, synth = read_jobs(jobs, tmp_path / "out")
    assert build.input == inputs / "actor.mp4"
    assert Path(build.args.points) == inputs / "actor_points.json"
    assert build.output == tmp_path / "out" / "models" / "m.fdm"
    assert anim.input == build.output and anim.depends == (2,)
    assert anim.drive == inputs / "drive_points.json"
    assert absolute.depends == (2,)  # the same file, written another way
    assert synth.depends == (3,)
    assert all(j.error is None for j in (build, anim, absolute, synth))
