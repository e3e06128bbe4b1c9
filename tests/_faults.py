"""Fault injection for tests: kill a process mid-write, compare folders before and after.

Reusable by any test of a command that writes files::

    before = snapshot(folder)
    run = signal_when(
        [sys.executable, "-m", "facedetail.cli", "build", clip, "-o", str(folder / "m.fdm")],
        signal.SIGTERM,
        when=lambda: part_files(folder),
    )
    assert run.signalled and run.returncode == 128 + signal.SIGTERM
    assert snapshot(folder) == before

``when`` is either a callable polled until it is true (e.g. "a temporary
``.part`` file exists", which is the middle of a save) or a string the
process prints at the start of a line of stdout.  Every wait is bounded.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


@dataclass
class SignalledRun:
    """What :func:`signal_when` saw."""

    returncode: int
    stdout: str
    stderr: str
    signalled: bool  # the condition was met and the signal sent before the process ended


def python_env(**extra: str) -> dict[str, str]:
    """The environment for a child Python that imports this tree's facedetail first."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(extra)
    return env


def signal_when(
    argv: Sequence[str],
    signum: int,
    when: Callable[[], bool] | str,
    *,
    cwd: str | os.PathLike | None = None,
    env: dict[str, str] | None = None,
    timeout: float = 120.0,
    poll: float = 0.005,
) -> SignalledRun:
    """Start ``argv``, send ``signum`` once ``when`` holds, wait for the process to end.

    The process is killed (SIGKILL) if it outlives ``timeout`` seconds, so
    a test never hangs; ``signalled`` is False if the process ended before
    the condition was met (the test should then fail: nothing was tested).
    """
    proc = subprocess.Popen(
        list(argv),
        cwd=cwd,
        env=python_env() if env is None else env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    out_lines: list[str] = []
    ready = threading.Event()

    def pump() -> None:
        for line in proc.stdout:
            out_lines.append(line)
            if isinstance(when, str) and line.startswith(when):
                ready.set()

    err_chunks: list[str] = []
    reader = threading.Thread(target=pump, daemon=True)
    err_reader = threading.Thread(target=lambda: err_chunks.append(proc.stderr.read()), daemon=True)
    reader.start()
    err_reader.start()
    deadline = time.monotonic() + timeout
    signalled = False
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            hit = ready.is_set() if isinstance(when, str) else when()
            if hit:
                proc.send_signal(signum)
                signalled = True
                break
            time.sleep(poll)
        try:
            proc.wait(max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(5)
    err_reader.join(5)
    return SignalledRun(proc.returncode, "".join(out_lines), "".join(err_chunks), signalled)


def part_files(folder: str | os.PathLike) -> list[Path]:
    """Temporary files and folders the atomic writers leave if they are not cleaned up."""
    return sorted(p for p in Path(folder).rglob(".*") if ".part" in p.name)


def snapshot(folder: str | os.PathLike) -> dict[str, tuple]:
    """Every entry under ``folder`` (hidden ones too): kind, size, mode, mtime, link target."""
    root = Path(folder)
    state: dict[str, tuple] = {}
    for p in sorted(root.rglob("*")):
        st = p.lstat()
        link = os.readlink(p) if p.is_symlink() else None
        size = st.st_size if p.is_file() and not p.is_symlink() else None
        state[str(p.relative_to(root))] = (st.st_mode, size, st.st_mtime_ns, link)
    return state


def python_script(code: str) -> list[str]:
    """argv running ``code`` in a fresh interpreter."""
    return [sys.executable, "-c", code]
