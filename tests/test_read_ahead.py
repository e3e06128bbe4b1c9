"""io.read_ahead and the pipelined write_video: same output as one by one, clean ends."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest
from _faults import part_files

from facedetail.errors import InputError
from facedetail.io import (
    ReadAhead,
    Terminated,
    frame_threads,
    map_ordered,
    read_ahead,
    share_cores,
    terminate_on_signals,
    write_video,
)


def _frames(n, size=(37, 50), seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (*size, 3), dtype=np.uint8) for _ in range(n)]


def test_items_come_in_order_unchanged_from_another_thread():
    seen = set()

    def made():
        for i in range(50):
            seen.add(threading.current_thread().name)
            yield i

    with ReadAhead(made(), 3) as items:
        assert list(items) == list(range(50))
    assert seen == {"read-ahead"}
    with read_ahead(made(), 0) as items:  # depth 0: in this thread
        assert list(items) == list(range(50))
    assert threading.current_thread().name in seen
    with pytest.raises(ValueError, match="depth must be a positive integer"):
        ReadAhead([], 0)


def test_an_error_of_the_producer_is_raised_by_the_consumer_after_the_items_before_it():
    def made():
        yield 1
        yield 2
        raise InputError("clip.mp4: frame 2 cannot be decoded")

    got = []
    with pytest.raises(InputError, match="frame 2 cannot be decoded"), read_ahead(made()) as items:
        got.extend(items)
    assert got == [1, 2]


def test_closing_stops_the_producer_and_runs_its_cleanup():
    made, cleaned = [], threading.Event()

    def endless():
        try:
            for i in range(10**6):
                made.append(i)
                yield i
        finally:
            cleaned.set()

    reader = ReadAhead(endless(), 2)
    assert [next(reader) for _ in range(5)] == list(range(5))
    reader.close()
    assert cleaned.is_set() and not reader._thread.is_alive()
    assert len(made) <= 5 + 2 + 1  # what was taken, the queue, the one in the producer's hand
    with pytest.raises(StopIteration):
        next(reader)


def test_a_reader_closed_before_its_first_item_never_starts_its_producer():
    started, cleaned = threading.Event(), threading.Event()

    def made():
        started.set()
        try:
            yield 1
        finally:
            cleaned.set()

    gen = made()
    next(gen)  # started, so that closing it runs its finally
    started.clear()
    with ReadAhead(gen) as reader:
        pass  # as when a signal comes while the ``with`` is entered
    assert not reader._thread.is_alive() and reader._thread.ident is None
    assert cleaned.is_set() and not started.is_set()


def test_pipelined_video_is_byte_identical_to_the_serial_one(tmp_path):
    frames = _frames(12)  # odd height: padded the same way in both
    serial, piped = tmp_path / "serial.mp4", tmp_path / "piped.mp4"
    assert write_video(serial, iter(frames), 25.0, ahead=0) == 12
    assert write_video(piped, iter(frames), 25.0) == 12
    assert serial.read_bytes() == piped.read_bytes()


def test_a_producer_that_reuses_its_buffer_still_gives_every_frame(tmp_path):
    frames = _frames(10, (32, 32))

    def reused():
        buffer = np.empty_like(frames[0])
        for f in frames:
            buffer[:] = f  # the next frame overwrites the one handed over
            yield buffer

    serial, piped = tmp_path / "serial.mp4", tmp_path / "piped.mp4"
    write_video(serial, iter(frames), 25.0, ahead=0)
    write_video(piped, reused(), 25.0, ahead=3)
    assert serial.read_bytes() == piped.read_bytes()


def test_an_error_while_frames_are_made_ahead_leaves_no_output(tmp_path):
    target = tmp_path / "out.mp4"
    target.write_bytes(b"the previous output")

    def failing():
        yield from _frames(4)
        raise InputError("drive.json: frame 4 has no points")

    with pytest.raises(InputError, match="frame 4 has no points"):
        write_video(target, failing(), 25.0)
    assert target.read_bytes() == b"the previous output" and part_files(tmp_path) == []


def test_a_signal_while_frames_are_made_ahead_stops_the_producer_and_leaves_no_output(tmp_path):
    target = tmp_path / "out.mp4"
    stopped, after = threading.Event(), []

    def frames():
        try:
            for i, f in enumerate(_frames(200, (32, 32))):
                if i == 6:  # from the producer thread: Python runs the handler in the main one
                    os.kill(os.getpid(), signal.SIGTERM)
                if i > 6:
                    after.append(i)
                    time.sleep(0.01)  # bounded: 2 s at most if the signal were lost
                yield f
        finally:
            stopped.set()

    before = threading.active_count()
    with pytest.raises(Terminated), terminate_on_signals():
        write_video(target, frames(), 25.0)
    assert stopped.is_set() and threading.active_count() == before
    assert len(after) < 20  # stopped within a few frames of the signal, not at the end
    assert not target.exists() and part_files(tmp_path) == []


# ------------------------------------------------------------------ map_ordered


def test_map_ordered_keeps_the_order_of_uneven_work():
    def slow_first(i):
        time.sleep(0.02 if i % 3 == 0 else 0.0)  # later items finish before earlier ones
        return i * i, threading.current_thread().name

    got = list(map_ordered(slow_first, range(12), threads=2))
    assert [v for v, _ in got] == [i * i for i in range(12)]
    assert {name.split("_")[0] for _, name in got} == {"frame"}
    assert [v for v, _ in map_ordered(slow_first, range(4), threads=1)] == [0, 1, 4, 9]
    with pytest.raises(ValueError, match="threads must be a positive integer"):
        list(map_ordered(abs, [1], threads=0))


def test_map_ordered_bounds_the_work_ahead_and_stops_when_closed():
    started = []

    def work(i):
        started.append(i)
        time.sleep(0.01)
        return i

    out = map_ordered(work, range(1000), threads=2, ahead=3)
    assert next(out) == 0
    assert len(started) <= 4  # three in flight when the first was taken, one more at most
    out.close()  # cancels what had not started, waits for what had
    count = len(started)
    time.sleep(0.05)
    assert len(started) == count <= 5
    assert not [t for t in threading.enumerate() if t.name.startswith("frame")]


def test_map_ordered_raises_a_failure_where_its_result_was_due():
    def fail_at_3(i):
        if i == 3:
            raise RuntimeError("item 3 failed")
        return i

    out = map_ordered(fail_at_3, range(10), threads=2)
    assert [next(out) for _ in range(3)] == [0, 1, 2]
    with pytest.raises(RuntimeError, match="item 3 failed"):
        next(out)
    assert not [t for t in threading.enumerate() if t.name.startswith("frame")]


def test_map_ordered_runs_its_initializer_in_every_worker_and_not_in_the_caller():
    seen = []
    lock = threading.Lock()

    def note():
        with lock:
            seen.append(threading.current_thread().name)

    got = list(map_ordered(lambda i: (i, threading.current_thread().name), range(8), 2, None, note))
    assert [i for i, _ in got] == list(range(8))
    assert len(seen) == len(set(seen)) <= 2 and set(seen) >= {name for _, name in got}
    seen.clear()
    assert list(map_ordered(abs, [-1, -2], 1, initializer=note)) == [1, 2] and seen == []


def test_share_cores_sets_the_numba_threads_of_its_own_thread_only():
    import functools

    import numba

    caller = numba.get_num_threads()
    share = max(1, numba.config.NUMBA_NUM_THREADS // 2)
    init = functools.partial(share_cores, 2)
    got = list(map_ordered(lambda _: numba.get_num_threads(), range(4), 2, None, init))
    assert got == [share] * 4
    assert numba.get_num_threads() == caller


def test_frame_threads_is_one_or_two_and_knows_the_layer_in_a_fresh_process():
    # In a process where no parallel loop has run yet (a fresh `facedetail animate` after
    # an auto plan: its kernels are serial), numba cannot say its layer; frame_threads runs
    # one so that the answer is the machine's, not 1 by default.
    import subprocess
    import sys

    code = (
        "import numba, os\n"
        "from facedetail.io import frame_threads\n"
        "n = frame_threads()\n"
        "layer = numba.threading_layer()\n"
        "safe = layer in ('omp', 'tbb') and (os.cpu_count() or 1) >= 2\n"
        "print(n, layer, n == (2 if safe else 1))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split()[-1] == "True", out.stdout + out.stderr
    assert frame_threads() in (1, 2) and frame_threads(1) == 1


def test_the_warm_up_sets_numba_up_in_a_thread_of_its_own():
    # A fresh process: numba knows no threading layer until a parallel loop has run; the
    # warm-up runs one in its thread while the caller goes on, and then the layer is known.
    import subprocess
    import sys

    code = (
        "import numba, threading\n"
        "from facedetail.synthesis import start_warm_up\n"
        "thread = start_warm_up()\n"
        "print(thread is not threading.current_thread(), thread.name)\n"
        "thread.join()\n"
        "print(numba.threading_layer() in ('omp', 'tbb', 'workqueue'))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "numba", "warm-up", "True"], out.stdout + out.stderr


def test_the_warm_up_does_nothing_under_a_layer_that_aborts_on_two_launches():
    # numba's workqueue layer aborts the process when two threads launch parallel loops at
    # once; the warm-up must then not launch one beside the caller's (frame_threads runs one).
    import subprocess
    import sys

    code = (
        "from facedetail.synthesis import start_warm_up\n"
        "from facedetail.io import frame_threads\n"
        "t = start_warm_up()\n"
        "n = frame_threads()\n"
        "t.join()\n"
        "print('alive', n)\n"
    )
    env = {**os.environ, "NUMBA_THREADING_LAYER": "workqueue"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0 and out.stdout.split() == ["alive", "1"], out.stdout + out.stderr
