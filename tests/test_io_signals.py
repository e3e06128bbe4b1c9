"""Signals during a save: the folder is exactly as before, the exit status says which signal."""

import os
import signal
import textwrap
import threading

import numpy as np
import pytest
from _faults import part_files, python_script, signal_when, snapshot

from facedetail.io import Terminated, _deferred_signals, terminate_on_signals

# Each script writes slowly (bounded: at most a few seconds if no signal comes),
# prints WRITING once the temporary output exists and holds data, and exits
# with the status terminate_on_signals gives.
_PRELUDE = """
import sys, time
import numpy as np
from pathlib import Path
from facedetail.io import atomic_dir, atomic_path, terminate_on_signals, write_video
target = Path(sys.argv[1])
def main():
"""
_EPILOGUE = """
with terminate_on_signals():
    try:
        main()
    except KeyboardInterrupt as exc:
        sys.exit(getattr(exc, "exit_code", 130))
"""

WRITERS = {
    "atomic_path": """
    with atomic_path(target) as tmp, open(tmp, "wb") as fh:
        for i in range(400):
            fh.write(b"x" * 65536)
            fh.flush()
            if i == 3:
                print("WRITING", flush=True)
            time.sleep(0.01)
""",
    "atomic_dir": """
    with atomic_dir(target) as tmp:
        for i in range(400):
            (tmp / f"frame_{i:05d}.bin").write_bytes(b"x" * 4096)
            if i == 3:
                print("WRITING", flush=True)
            time.sleep(0.01)
""",
    "write_video": """
    def frames():
        rng = np.random.default_rng(0)
        for i in range(400):
            if i == 5:
                print("WRITING", flush=True)
            time.sleep(0.01)
            yield rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
    write_video(target, frames(), 10.0)
""",
}
TARGETS = {"atomic_path": "out.bin", "atomic_dir": "frames", "write_video": "out.mp4"}


def _script(writer: str) -> str:
    return _PRELUDE + textwrap.indent(textwrap.dedent(WRITERS[writer]), "    ") + _EPILOGUE


def _prepare(folder, writer):
    (folder / "keep.txt").write_text("an earlier file")
    target = folder / TARGETS[writer]
    if writer == "atomic_dir":  # an earlier output of ours, which must survive the kill
        target.mkdir()
        (target / ".facedetail-output").write_text("")
        (target / "frame_00000.bin").write_bytes(b"old")
    else:
        target.write_bytes(b"the previous output")
    return target


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=["TERM", "HUP"])
@pytest.mark.parametrize("writer", sorted(WRITERS))
def test_a_signal_mid_write_leaves_the_folder_as_it_was(tmp_path, writer, signum):
    target = _prepare(tmp_path, writer)
    before = snapshot(tmp_path)
    run = signal_when([*python_script(_script(writer)), str(target)], signum, "WRITING")
    assert run.signalled, f"the write ended before the signal: {run.stderr}"
    assert run.returncode == 128 + signum, run.stderr
    assert part_files(tmp_path) == []
    assert snapshot(tmp_path) == before


def test_without_the_handlers_a_kill_leaves_the_part_file(tmp_path):
    """The defect the handlers fix (this is Python's default, kept as a witness)."""
    code = _script("atomic_path").replace("with terminate_on_signals():", "if True:")
    run = signal_when([*python_script(code), str(tmp_path / "out.bin")], signal.SIGTERM, "WRITING")
    assert run.signalled and run.returncode == -signal.SIGTERM
    assert len(part_files(tmp_path)) == 1


def test_the_signal_becomes_terminated_with_the_shell_status():
    with pytest.raises(Terminated) as info, terminate_on_signals():
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(1000):  # the handler runs between bytecodes
            pass
    assert info.value.signum == signal.SIGTERM and info.value.exit_code == 143
    assert isinstance(info.value, KeyboardInterrupt)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # restored


def test_a_second_signal_does_not_cut_the_cleanup_short():
    cleaned = False
    with pytest.raises(Terminated), terminate_on_signals():
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):
                pass
        finally:
            os.kill(os.getpid(), signal.SIGHUP)  # ignored: the first is being handled
            for _ in range(1000):
                pass
            cleaned = True
    assert cleaned


def test_signals_are_held_back_while_renames_must_all_happen():
    steps = []
    with pytest.raises(Terminated), terminate_on_signals():
        with _deferred_signals():
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):
                pass
            steps.append("after the kill, still inside")
    assert steps == ["after the kill, still inside"]


@pytest.mark.parametrize("step", ["open", "close"])
def test_a_signal_inside_the_zip_bookkeeping_ends_as_terminated(tmp_path, monkeypatch, step):
    # Cut short inside zipfile's open or close of a member, the archive refused to close
    # and its ValueError replaced the termination (build's save: "internal error").
    import io
    import zipfile

    from facedetail.io import save_npz

    owner = zipfile.ZipFile if step == "open" else zipfile._ZipWriteFile
    real = getattr(owner, step)

    def killed(self, *args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(owner, step, killed)
    with pytest.raises(Terminated), terminate_on_signals():
        save_npz(io.BytesIO(), {"a": np.arange(5), "b": np.ones(3)})


def test_an_ignored_hangup_stays_ignored():
    old = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with terminate_on_signals():
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    finally:
        signal.signal(signal.SIGHUP, old)


def test_outside_the_main_thread_it_is_a_no_op():
    seen = []

    def work():
        with terminate_on_signals():
            seen.append(signal.getsignal(signal.SIGTERM))

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert seen == [signal.SIG_DFL]
