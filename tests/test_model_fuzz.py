"""Fuzzing the model file: every mutant either loads and synthesizes, or is an InputError.

A seeded generator makes :data:`N_CASES` mutants of a tiny synthetic model
(truncated or flipped bytes, wrong shapes and dtypes, out-of-range labels and
indices, NaN and infinities, deleted entries, meta edits, swapped arrays,
rescaled values, ``.npy`` headers that declare other shapes, up to
terabytes).  Worker subprocesses load each one and, if it loads, synthesize a
frame from the model's own prototype points in two modes: a segfault or
abort in a compiled kernel then fails this test naming the mutant, instead
of killing pytest.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import facedetail
from facedetail.actor import BuildConfig, build_actor_model
from facedetail.landmarks import scheme_for
from facedetail.model_file import save_model
from facedetail.synthetic import synthetic_clip

N_CASES = 300
SEED = 20261213
WORKERS = 2
TIMEOUT_S = 300
MODES = ("auto", "blend")

_WORKER = r"""
import json, sys, traceback, warnings
import numpy as np
from facedetail.errors import InputError
from facedetail.model_file import load_model
from facedetail.synthesis import Synthesizer

modes = sys.argv[1].split(",")
for path in sys.argv[2:]:
    print(json.dumps({"start": path}), flush=True)
    result = {"path": path}
    try:
        model = load_model(path)
    except InputError as exc:
        result.update(outcome="refused", message=str(exc))
    except BaseException as exc:
        result.update(outcome="escaped", message="load: " + traceback.format_exc(limit=3))
    else:
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                synth = Synthesizer(model)
                k = 1 % model.n_prototypes
                bad = []
                for mode in modes:
                    frame, _ = synth.synthesize(model.points[k], mode)
                    shape = (*model.frame_size, 3)
                    if frame.dtype != np.uint8 or frame.shape != shape:
                        bad.append(f"{mode}: {frame.dtype} {frame.shape}, expected uint8 {shape}")
            result.update(
                outcome="bad" if bad else "synthesized",
                message="; ".join(bad),
                warnings=sorted({f"{w.category.__name__}: {w.message}"[:120] for w in caught}),
            )
        except BaseException as exc:
            result.update(outcome="escaped", message="synthesize: " + traceback.format_exc(limit=3))
    print(json.dumps(result), flush=True)
"""


@pytest.fixture(scope="module")
def base_file(tmp_path_factory) -> Path:
    frames, points, _ = synthetic_clip(16, 128, seed=0)
    idx = list(range(0, 16, 2))
    config = BuildConfig(grid=16, levels=2, max_regions=4)
    model = build_actor_model(
        [frames[i] for i in idx], points[idx], scheme_for(68), config, frame_indices=idx
    )
    path = tmp_path_factory.mktemp("fuzz") / "base.fdm"
    save_model(model, path)
    return path


# ------------------------------------------------------------------ mutations
_DTYPES = (
    "float16",
    "float32",
    "float64",
    ">f8",
    "int8",
    "int32",
    "int64",
    ">i4",
    "uint8",
    "uint16",
    "uint64",
    "bool",
    "complex64",
)
_META_VALUES = (
    None,
    -1,
    0,
    1,
    2,
    3,
    68,
    1000,
    2**63,
    1e308,
    float("nan"),
    float("inf"),
    -0.5,
    "x",
    "dlib68",
    "markers",
    "",
    [],
    [0],
    [1, 2],
    [0, 0, 0, 0],
    [128, 128],
    [10, 10, 10, 10],
    {},
    {"a": 1},
    True,
    False,
)


def _shape_change(rng, a: np.ndarray) -> np.ndarray:
    out = _reshaped(rng, a)
    return out if out.shape != a.shape else a[None]


def _reshaped(rng, a: np.ndarray) -> np.ndarray:
    choice = rng.integers(6) if a.ndim else 4
    axis = int(rng.integers(a.ndim)) if a.ndim else 0
    if choice == 0 and a.shape[axis] > 1:  # cut
        return np.take(a, range(int(rng.integers(1, a.shape[axis]))), axis=axis)
    if choice == 1:  # grow
        return np.concatenate([a, np.take(a, [0], axis=axis)], axis=axis)
    if choice == 2 and a.ndim >= 2:
        return np.swapaxes(a, 0, a.ndim - 1)
    if choice == 3:
        return a.reshape(-1)
    if choice == 4:
        return a[None]
    return np.take(a, [], axis=axis)  # empty


def _array_mutation(rng, entries: dict, kind: str) -> str:
    names = sorted(k for k in entries if k != "meta")
    name = names[int(rng.integers(len(names)))]
    a = entries[name]
    if kind == "shape":
        entries[name] = _shape_change(rng, a)
    elif kind == "dtype":
        dtype = _DTYPES[int(rng.integers(len(_DTYPES)))]
        with np.errstate(all="ignore"):
            entries[name] = a.astype(dtype)
        name = f"{name}->{dtype}"
    elif kind == "labels":
        name = "regions" if rng.random() < 0.6 else "segments"
        a = entries[name].copy()
        flat = a.reshape(-1)
        pick = rng.integers(flat.size, size=int(rng.integers(1, 4)))
        flat[pick] = rng.integers(-3, 90, size=pick.size)
        entries[name] = a
    elif kind == "nonfinite":
        floats = [k for k in names if entries[k].dtype.kind == "f" and entries[k].size]
        name = floats[int(rng.integers(len(floats)))]
        a = entries[name].copy()
        a.reshape(-1)[rng.integers(a.size)] = rng.choice([np.nan, np.inf, -np.inf])
        entries[name] = a
    elif kind == "delete":
        del entries[name]
    elif kind == "swap":
        others = [k for k in names if k != name]
        other = others[int(rng.integers(len(others)))]
        entries[name], entries[other] = entries[other], entries[name]
        name = f"{name}<->{other}"
    elif kind == "values":  # plausible-looking edits, many of which must still load
        if a.dtype.kind == "f" and a.size:
            factor = rng.choice([-1.0, 0.0, 0.5, 1.01, 3.0, 1e6])
            entries[name] = (a * factor).astype(a.dtype)
        elif a.dtype.kind == "b":
            entries[name] = np.roll(a, int(rng.integers(1, 5)), axis=0)
        else:
            entries[name] = a[::-1].copy()
    return name


def _meta_mutation(rng, meta: dict) -> str:
    target = meta
    path = []
    if rng.random() < 0.5:
        sub = ("config", "scheme")[int(rng.integers(2))]
        target, path = meta[sub], [sub]
    keys = sorted(target)
    key = keys[int(rng.integers(len(keys)))]
    path.append(key)
    if rng.random() < 0.2:
        del target[key]
        return "del " + ".".join(path)
    target[key] = _META_VALUES[int(rng.integers(len(_META_VALUES)))]
    return f"{'.'.join(path)}={target[key]!r}"[:60]


_EPOCH = (1980, 1, 1, 0, 0, 0)  # fixed member dates: the same seed gives the same bytes


def _zip_bytes(members: dict[str, bytes]) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as zf:
        for member, payload in members.items():
            zf.writestr(zipfile.ZipInfo(member, date_time=_EPOCH), payload)
    return out.getvalue()


def _npz_bytes(entries: dict, meta: dict | None) -> bytes:
    """What ``np.savez`` writes (pickle allowed: object arrays must be refused on load)."""
    if meta is not None:
        entries["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    members = {}
    for key, array in entries.items():
        buf = io.BytesIO()
        np.lib.format.write_array(buf, np.asanyarray(array), allow_pickle=True)
        members[f"{key}.npy"] = buf.getvalue()
    return _zip_bytes(members)


def _lying_header(rng, data: bytes) -> tuple[bytes, str]:
    """One member's ``.npy`` header rewritten to declare another shape (up to terabytes)."""
    with zipfile.ZipFile(io.BytesIO(data)) as zin:
        members = {m: zin.read(m) for m in zin.namelist()}
    victim = sorted(members)[int(rng.integers(len(members)))]
    fh = io.BytesIO(members[victim])
    np.lib.format.read_magic(fh)
    shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
    body = members[victim][fh.tell() :]
    shape = list(shape) or [1]
    axis = int(rng.integers(len(shape)))
    shape[axis] = int(shape[axis] * rng.choice([0, 2, 1000, 10**6, 10**9]))
    head = io.BytesIO()
    header = {"descr": np.lib.format.dtype_to_descr(dtype), "shape": tuple(shape)}
    np.lib.format.write_array_header_1_0(head, {**header, "fortran_order": fortran})
    members[victim] = head.getvalue() + body
    return _zip_bytes(members), f"{victim} declares {tuple(shape)}"


def make_mutants(base: Path, folder: Path, n: int, seed: int) -> dict[str, str]:
    """Write ``n`` mutants of ``base`` into ``folder``; returns path -> what was done."""
    rng = np.random.default_rng(seed)
    raw = base.read_bytes()
    with np.load(base, allow_pickle=False) as z:
        original = {k: z[k] for k in z.files}
    kinds = (
        "truncate",
        "flip",
        "shape",
        "dtype",
        "labels",
        "nonfinite",
        "delete",
        "meta",
        "swap",
        "values",
        "values",
        "header",
    )
    done = {}
    for i in range(n):
        kind = kinds[int(rng.integers(len(kinds)))]
        if kind == "truncate":
            cut = int(rng.integers(len(raw)))
            data, what = raw[:cut], f"truncated at {cut}"
        elif kind == "flip":
            buf = bytearray(raw)
            for pos in rng.integers(len(buf), size=int(rng.integers(1, 9))):
                buf[pos] ^= int(rng.integers(1, 256))
            data, what = bytes(buf), "flipped bytes"
        else:
            entries = {k: v.copy() for k, v in original.items()}
            meta = json.loads(entries["meta"].tobytes().decode())
            if kind == "meta":
                what = _meta_mutation(rng, meta)
            elif kind != "header":
                what = _array_mutation(rng, entries, kind)
            data = _npz_bytes(entries, meta)
            if kind == "header":
                data, what = _lying_header(rng, data)
        path = folder / f"m{i:03d}-{kind}.fdm"
        path.write_bytes(data)
        done[str(path)] = f"{kind}: {what}"
    return done


# ----------------------------------------------------------------------- test
def _run_workers(paths: list[str]) -> tuple[list[dict], list[str]]:
    """Results of all workers, and one failure line per worker that died or hung."""
    src = str(Path(facedetail.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    env["NUMBA_NUM_THREADS"] = "1"
    chunks = [paths[i::WORKERS] for i in range(WORKERS)]
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _WORKER, ",".join(MODES), *chunk],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for chunk in chunks
    ]
    results, failures = [], []
    for proc in procs:
        try:
            out, err = proc.communicate(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
            failures.append(f"a worker hung for {TIMEOUT_S} s")
        lines = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
        done = {r["path"] for r in lines if "outcome" in r}
        results += [r for r in lines if "outcome" in r]
        if proc.returncode != 0:
            started = [r["start"] for r in lines if "start" in r and r["start"] not in done]
            failures.append(
                f"worker died with status {proc.returncode} on {started[-1] if started else '?'}:"
                f" {err.strip().splitlines()[-1] if err.strip() else ''}"
            )
    return results, failures


def test_every_mutant_loads_and_synthesizes_or_is_refused(base_file, tmp_path):
    try:  # the mutants are stored uncompressed (fast): about 400 MB, removed at the end
        done = make_mutants(base_file, tmp_path, N_CASES, SEED)
        results, failures = _run_workers(sorted(done))
    finally:
        shutil.rmtree(tmp_path, ignore_errors=True)
    escaped = [f"{done[r['path']]}: {r['message']}" for r in results if r["outcome"] == "escaped"]
    bad = [f"{done[r['path']]}: {r['message']}" for r in results if r["outcome"] == "bad"]
    assert not failures, failures
    assert not escaped, "\n".join(escaped[:10])
    assert not bad, "\n".join(bad[:10])
    assert len(results) == N_CASES
    counts = {k: sum(r["outcome"] == k for r in results) for k in ("synthesized", "refused")}
    print(f"\nmodel fuzz: {N_CASES} mutants, {counts}")
    refused = [r["message"] for r in results if r["outcome"] == "refused"]
    assert all("\n" not in m and "pickle" not in m for m in refused)
    # Both outcomes must occur: a loader that refused everything would pass trivially.
    assert counts["synthesized"] >= 20 and counts["refused"] >= 150


def test_the_mutants_are_reproducible(base_file, tmp_path):
    runs = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        runs.append(
            [Path(p).read_bytes() for p in make_mutants(base_file, tmp_path / name, 12, SEED)]
        )
    assert runs[0] == runs[1]
    assert len(set(runs[0])) == 12


def test_a_crashing_worker_fails_the_fuzz_test_by_name(tmp_path, monkeypatch):
    # The harness itself: a worker that aborts must be reported, naming the mutant.
    monkeypatch.setattr(
        sys.modules[__name__],
        "_WORKER",
        "import json, os, sys\nprint(json.dumps({'start': sys.argv[2]}), flush=True)\nos.abort()\n",
    )
    results, failures = _run_workers([str(tmp_path / "x.fdm")] * WORKERS)
    assert results == [] and len(failures) == WORKERS
    assert all("x.fdm" in f and "status" in f for f in failures)


def test_the_archive_layout_is_plain_npz(base_file):
    # The byte-level mutations above assume an ordinary zip of .npy members.
    with zipfile.ZipFile(base_file) as zf:
        assert all(n.endswith(".npy") for n in zf.namelist()) and "meta.npy" in zf.namelist()
