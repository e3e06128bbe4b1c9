"""The actor model file (``.fdm``): one zip of numpy arrays plus JSON, no pickle.

Layout: an ``.npz`` archive whose ``meta`` entry holds UTF-8 JSON (format
version, configuration, scheme, names, timings) and whose other entries are
the model's arrays, all plain numeric or boolean.  The pyramid bands are not
stored: they are rebuilt from the aligned prototypes, exactly, when synthesis
needs them.  Writing goes to a temporary file that is renamed onto the target
only when complete.

Models are files people share, and synthesis runs compiled kernels without
bounds checks, so :func:`load_model` trusts nothing in the file: it checks
every meta field (JSON type, range) and every array (dtype kind, shape,
consistency with the other arrays and the meta, finiteness, value range)
before it returns, and refuses anything else with a one-line
:class:`~facedetail.errors.InputError` naming the file and the entry.  The
archive is read member by member with :mod:`zipfile` and
:mod:`numpy.lib.format`: every array's header (dtype and shape) is checked
against the rules, including a size bound (:data:`MAX_ARRAY_BYTES`,
:data:`MAX_TOTAL_BYTES`), before its data is read, so a crafted header or a
zip bomb cannot make it allocate gigabytes, and pickled (object) arrays are
never unpickled.
"""

from __future__ import annotations

import contextlib
import json
import lzma
import math
import os
import struct
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Literal

import numpy as np

from . import __version__
from .actor import ActorModel, BuildConfig
from .errors import InputError
from .io import atomic_path, save_npz
from .landmarks import SCHEME_NAMES, PointScheme, check_scheme_name, layout_points
from .pyramid import SteerablePyramid

__all__ = [
    "FORMAT_VERSION",
    "MAX_ARRAY_BYTES",
    "MAX_FRAME_SIDE",
    "MAX_META_BYTES",
    "MAX_POINTS",
    "MAX_TOTAL_BYTES",
    "load_model",
    "save_model",
]

#: Version of the model file layout this facedetail writes and reads.
FORMAT_VERSION = 1
#: Largest array a model may hold (2 GiB: 40 prototypes of a 1000x1000 canvas are 480 MB).
MAX_ARRAY_BYTES = 2 * 1024**3
#: Largest sum of all arrays (4 GiB).
MAX_TOTAL_BYTES = 4 * 1024**3
#: Largest meta JSON (4 MiB: names and paths of a few hundred prototypes are a few kB).
MAX_META_BYTES = 4 * 1024**2
#: Largest frame side (16K video).
MAX_FRAME_SIDE = 16384
#: Most control points per frame (the warp costs lines x pixels).
MAX_POINTS = 4096
#: Y, Cr, Cb of the aligned prototypes are 0..1; tone normalization may overshoot a little.
IMAGE_RANGE = (-0.5, 1.5)
#: Control points farther out than this many frame sizes are no face.
COORDINATE_RANGE = 10.0

_FORMAT = "facedetail-actor-model"
_SCHEMES = SCHEME_NAMES
_META_FIELDS = ("source", "prototype_names", "prototype_frames", "frame_size", "box", "timings")
#: Required meta keys and their JSON types (``int`` excludes ``bool``).
_META_TYPES: dict[str, type | tuple[type, ...]] = {
    "format": str,
    "format_version": int,
    "facedetail_version": str,
    "config": dict,
    "scheme": dict,
    "source": str,
    "prototype_names": list,
    "prototype_frames": list,
    "frame_size": list,
    "box": list,
    "timings": dict,
}
#: Errors that a damaged archive or header raises while it is read.
_READ_ERRORS = (
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    zlib.error,
    lzma.LZMAError,
    struct.error,
    EOFError,
    OSError,
    ValueError,
    KeyError,
    NotImplementedError,
    RuntimeError,
    OverflowError,
)


@dataclass(frozen=True)
class _Rule:
    """What one array entry must be: dtype kind, shape (symbols bound elsewhere), stored dtype."""

    kind: Literal["float", "bool", "int", "uint8"]
    shape: tuple[str | int, ...]
    dtype: str


# Shape symbols: n prototypes, K points, P extended points, (H, W) canvas, G grid,
# B high bands, (FH, FW) frame; L, C, E are free (the first array that has them sets them).
_RULES: dict[str, _Rule] = {
    "points": _Rule("float", ("n", "K", 2), "float64"),
    "similarities": _Rule("float", ("n", 2, 3), "float64"),
    "canvas_points": _Rule("float", ("n", "P", 2), "float64"),
    "reference": _Rule("float", ("P", 2), "float64"),
    "segments": _Rule("int", ("L", 2), "int64"),
    "images": _Rule("float", ("n", "H", "W", 3), "float32"),
    "neutral_frame": _Rule("uint8", ("FH", "FW", 3), "uint8"),
    "face_mask": _Rule("bool", ("H", "W"), "bool"),
    "skin_mask": _Rule("bool", ("H", "W"), "bool"),
    "tile_face": _Rule("bool", ("G", "G"), "bool"),
    "tile_motion": _Rule("float", ("n", "G", "G", 2), "float32"),
    "regions": _Rule("int", ("G", "G"), "int64"),
    "within": _Rule("float", ("G", "G"), "float64"),
    "region_candidates": _Rule("int", ("C",), "int64"),
    "region_scores": _Rule("float", ("C",), "float64"),
    "region_cor": _Rule("float", ("C",), "float64"),
    "eigenvalues": _Rule("float", ("E",), "float32"),
    "sigma": _Rule("float", ("n", "B", "G", "G"), "float32"),
}
_WHY = {
    "n": "prototype_names",
    "K": "scheme n_points",
    "P": "scheme n_points + derived points",
    "H": "box height",
    "W": "box width",
    "G": "config grid",
    "B": "high bands of the pyramid for config levels",
    "FH": "frame_size",
    "FW": "frame_size",
    "L": "segments",
    "C": "region_candidates",
    "E": "eigenvalues",
}


def save_model(model: ActorModel, path: str | os.PathLike) -> None:
    """Write ``model`` to ``path`` atomically.

    Parameters
    ----------
    model : ActorModel
    path : str or PathLike

    Examples
    --------
    >>> save_model(model, "actor.fdm")  # doctest: +SKIP
    >>> load_model("actor.fdm").n_prototypes  # doctest: +SKIP
    22
    """
    meta = {
        "format": _FORMAT,
        "format_version": FORMAT_VERSION,
        "facedetail_version": __version__,
        "config": asdict(model.config),
        "scheme": {
            "name": model.scheme.name,
            "n_points": model.scheme.n_points,
            "stable": list(model.scheme.stable),
        },
    }
    for name in _META_FIELDS:
        value = getattr(model, name)
        meta[name] = list(value) if isinstance(value, tuple) else value
    arrays = {
        f.name: np.asarray(getattr(model, f.name))
        for f in fields(model)
        if f.name not in _META_FIELDS and f.name not in ("config", "scheme")
    }
    arrays["images"] = arrays["images"].astype(np.float32)
    payload = np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        save_npz(fh, {"meta": payload, **arrays})


def load_model(path: str | os.PathLike) -> ActorModel:
    """Read an actor model written by :func:`save_model`, checking all of it.

    Parameters
    ----------
    path : str or PathLike

    Returns
    -------
    ActorModel
        Every array of the dtype, shape and range synthesis relies on.

    Raises
    ------
    InputError
        If the file is missing, empty, not a zip, not a facedetail model, of
        another format version, or if any meta field or array is missing,
        of the wrong type, dtype or shape, inconsistent with the others,
        out of range, not finite, or too large; the one-line message names
        the file and the entry.

    Examples
    --------
    >>> model = load_model("actor.fdm")  # doctest: +SKIP
    >>> model.images.shape  # (prototypes, canvas height, canvas width, Y/Cr/Cb)  # doctest: +SKIP
    (22, 360, 288, 3)
    """
    path = Path(path)
    name = str(path)
    if not path.is_file():
        from .io import not_a_file

        reason = not_a_file(path)
        raise InputError(f"{name}: {'no such model file' if reason == 'no such file' else reason}")
    if path.stat().st_size == 0:
        raise InputError(f"{name}: not a facedetail model (the file is empty, 0 bytes)")
    with _reading(name):
        zf = zipfile.ZipFile(path)
    with zf:
        members = _members(name, zf)
        meta = _read_meta(name, zf, members.pop("meta"))
        parsed = _check_meta(name, meta)
        _check_entries(name, members)
        dims = _dims(name, parsed)
        headers = {k: _read_header(name, zf, members[k]) for k in _RULES}
        _check_headers(name, headers, dims)
        arrays = {k: _read_data(name, zf, members[k], *headers[k]) for k in _RULES}
    arrays = {k: _canonical(name, k, a) for k, a in arrays.items()}
    _check_values(name, arrays, parsed)
    return ActorModel(
        config=parsed.config,
        scheme=parsed.scheme,
        source=meta["source"],
        prototype_names=list(meta["prototype_names"]),
        prototype_frames=list(meta["prototype_frames"]),
        frame_size=parsed.frame_size,
        box=parsed.box,
        timings=dict(meta["timings"]),
        **arrays,
    )


# ----------------------------------------------------------------- the archive
@contextlib.contextmanager
def _reading(name: str) -> Iterator[None]:
    """Turn what a damaged archive raises while it is read into one clear InputError.

    Only the reading itself is wrapped: an error in the checks is a bug, not a bad file.
    """
    try:
        yield
    except InputError:
        raise
    except MemoryError:
        raise InputError(f"{name}: the model does not fit in memory") from None
    except _READ_ERRORS as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{name}: not a readable facedetail model ({reason})") from None


def _members(name: str, zf: zipfile.ZipFile) -> dict[str, zipfile.ZipInfo]:
    """The archive's ``*.npy`` members by entry name; refuses duplicates, encryption, bombs."""
    members: dict[str, zipfile.ZipInfo] = {}
    total = 0
    for info in zf.infolist():
        entry = info.filename.removesuffix(".npy")
        if entry == info.filename or entry in members:
            why = "twice" if entry in members else "(not a numpy array)"
            raise InputError(
                f"{name}: unexpected entry {_short(info.filename)} in the archive {why}"
            )
        if info.flag_bits & 0x1:
            raise InputError(f"{name}: entry {_short(entry)} is encrypted")
        members[entry] = info
        total += info.file_size
    if "meta" not in members:
        raise InputError(f"{name}: not a facedetail actor model (it has no meta entry)")
    if total > MAX_TOTAL_BYTES:
        raise InputError(
            f"{name}: the archive unpacks to {total / 1e9:.1f} GB, "
            f"more than a model may hold ({MAX_TOTAL_BYTES / 1e9:.1f} GB)"
        )
    return members


def _read_header(
    name: str, zf: zipfile.ZipFile, info: zipfile.ZipInfo
) -> tuple[tuple[int, ...], bool, np.dtype, int]:
    """``(shape, fortran_order, dtype, header_bytes)`` of one ``.npy`` member, data unread."""
    with _reading(name), zf.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            entry = info.filename.removesuffix(".npy")
            raise InputError(f"{name}: {entry} is in numpy format {version}, expected 1.0 or 2.0")
        return tuple(int(s) for s in shape), bool(fortran), dtype, fh.tell()


def _read_data(
    name: str,
    zf: zipfile.ZipFile,
    info: zipfile.ZipInfo,
    shape: tuple[int, ...],
    fortran: bool,
    dtype: np.dtype,
    offset: int,
) -> np.ndarray:
    """The data of one member whose header was checked: exactly the bytes it declares."""
    entry = info.filename.removesuffix(".npy")
    count = math.prod(shape)
    if info.file_size != offset + count * dtype.itemsize:
        raise InputError(
            f"{name}: {entry} holds {info.file_size - offset} data bytes, its header "
            f"declares {count * dtype.itemsize} ({shape} of {dtype})"
        )
    with _reading(name), zf.open(info) as fh:
        flat = np.empty(count, dtype=dtype)
        fh.read(offset)
        got = fh.readinto(flat.view(np.uint8)) if flat.nbytes else 0
        if got != flat.nbytes or fh.read(1):  # reading to the end also checks the CRC
            raise InputError(f"{name}: {entry} is truncated")
    if fortran:
        return flat.reshape(shape[::-1]).transpose()
    return flat.reshape(shape)


def _read_meta(name: str, zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> dict:
    shape, fortran, dtype, offset = _read_header(name, zf, info)
    if dtype != np.uint8 or len(shape) != 1:
        raise InputError(f"{name}: meta is {dtype} of shape {shape}, expected UTF-8 JSON bytes")
    if shape[0] > MAX_META_BYTES:
        raise InputError(f"{name}: meta is {shape[0]} bytes, more than {MAX_META_BYTES}")
    raw = _read_data(name, zf, info, shape, fortran, dtype, offset)
    try:
        meta = json.loads(raw.tobytes().decode("utf-8"))
    except (ValueError, RecursionError) as exc:  # bad UTF-8 or JSON, a 5000-digit number
        reason = str(exc) if not isinstance(exc, RecursionError) else "nested too deeply"
        raise InputError(f"{name}: meta is not UTF-8 JSON ({reason})") from None
    if not isinstance(meta, dict):
        raise InputError(
            f"{name}: not a facedetail actor model (meta is a JSON {type(meta).__name__}, "
            "expected an object)"
        )
    return meta


def _check_entries(name: str, members: dict[str, zipfile.ZipInfo]) -> None:
    missing = [k for k in _RULES if k not in members]
    if missing:
        raise InputError(f"{name}: model file is incomplete: no {', '.join(missing)} entry")
    unknown = sorted(set(members) - set(_RULES))
    if unknown:
        raise InputError(f"{name}: unexpected entry {_short(unknown[0])} in the model file")


# ------------------------------------------------------------------------ meta
@dataclass(frozen=True)
class _Meta:
    """The checked meta fields that other checks need."""

    config: BuildConfig
    scheme: PointScheme
    n: int
    frame_size: tuple[int, int]
    box: tuple[int, int, int, int]


def _short(value: object, limit: int = 60) -> str:
    """``repr`` for a message: one line (repr escapes newlines), at most ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_meta(name: str, meta: dict) -> _Meta:
    """Format and version first (the clearest message for foreign files), then every field."""
    if meta.get("format") != _FORMAT:
        raise InputError(
            f"{name}: not a facedetail actor model (meta format {_short(meta.get('format'))})"
        )
    version = meta.get("format_version")
    if version != FORMAT_VERSION or not _is_int(version):
        raise InputError(
            f"{name}: model format version {_short(version)}, this facedetail "
            f"({__version__}) reads version {FORMAT_VERSION}; rebuild the model"
        )
    missing = [k for k in _META_TYPES if k not in meta]
    if missing:
        plural = "s" if len(missing) > 1 else ""
        raise InputError(f"{name}: meta has no {', '.join(map(repr, missing))} field{plural}")
    for key, kind in _META_TYPES.items():
        value = meta[key]
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise InputError(
                f"{name}: meta {key} is a JSON {type(value).__name__}, expected {kind.__name__}"
            )
    unknown = sorted(set(meta) - set(_META_TYPES))
    if unknown:
        raise InputError(f"{name}: meta has an unexpected field {_short(unknown[0])}")
    config = _check_config(name, meta["config"])
    scheme = _check_scheme(name, meta["scheme"])
    n = _check_prototype_lists(name, meta["prototype_names"], meta["prototype_frames"])
    frame_size, box = _check_geometry(name, meta["frame_size"], meta["box"])
    for key, value in meta["timings"].items():
        if not _is_number(value):
            raise InputError(
                f"{name}: meta timings {_short(key)} is {_short(value)}, expected a finite number"
            )
    return _Meta(config, scheme, n, frame_size, box)


#: Config fields added after format version 1 was first written, with the value a file
#: written before them means (``texture``: no texture alignment was done; ``align``: the
#: prototypes were aligned by Beier–Neely, the only warp then).
_LATER_CONFIG = {"texture": "none", "align": "beier_neely"}


def _check_config(name: str, cfg: dict) -> BuildConfig:
    expected = [f.name for f in fields(BuildConfig)]
    cfg = {**{k: v for k, v in _LATER_CONFIG.items() if k not in cfg}, **cfg}
    missing = [k for k in expected if k not in cfg]
    unknown = sorted(set(cfg) - set(expected))
    if missing or unknown:
        what = f"has no {missing[0]!r}" if missing else f"has an unknown field {_short(unknown[0])}"
        raise InputError(f"{name}: meta config {what}")
    cfg = dict(cfg)
    if isinstance(cfg["warp"], list):
        cfg["warp"] = tuple(cfg["warp"])
    config = BuildConfig(**cfg)
    try:
        config.validate()
    except InputError as exc:
        raise InputError(f"{name}: meta config: {exc}") from None
    return config


def _check_scheme(name: str, scheme: dict) -> PointScheme:
    if set(scheme) != {"name", "n_points", "stable"}:
        raise InputError(
            f"{name}: meta scheme has fields {sorted(scheme)}, expected name, n_points, stable"
        )
    kind, n_points, stable = scheme["name"], scheme["n_points"], scheme["stable"]
    if kind not in _SCHEMES:
        raise InputError(
            f"{name}: meta scheme name {_short(kind)}, expected one of {', '.join(_SCHEMES)}"
        )
    if not _is_int(n_points) or not 3 <= n_points <= MAX_POINTS:
        raise InputError(
            f"{name}: meta scheme n_points is {_short(n_points)}, "
            f"expected an integer in 3..{MAX_POINTS}"
        )
    try:
        check_scheme_name(kind, n_points)
    except ValueError:
        raise InputError(
            f"{name}: meta scheme {kind} has {n_points} points, expected {layout_points(kind)}"
        ) from None
    if (
        not isinstance(stable, list)
        or len(stable) > MAX_POINTS
        or not all(_is_int(i) and 0 <= i < n_points for i in stable)
        or len(set(stable)) < 2  # a repeat is harmless (scheme_for keeps it), one point is not
    ):
        raise InputError(
            f"{name}: meta scheme stable must list at least 2 distinct point indices "
            f"in 0..{n_points - 1}, got {_short(stable)}"
        )
    return PointScheme(kind, n_points, tuple(stable))


def _check_prototype_lists(name: str, names: list, frames: list) -> int:
    n = len(names)
    if n < 3:
        raise InputError(f"{name}: meta prototype_names lists {n} prototypes, need at least 3")
    if not all(isinstance(s, str) for s in names):
        raise InputError(f"{name}: meta prototype_names must be strings")
    if len(frames) != n:
        raise InputError(
            f"{name}: meta prototype_frames has {len(frames)} entries, prototype_names {n}"
        )
    if not all(_is_int(i) and i >= 0 for i in frames):
        raise InputError(f"{name}: meta prototype_frames must be frame indices (integers >= 0)")
    return n


def _check_geometry(
    name: str, frame_size: list, box: list
) -> tuple[tuple[int, int], tuple[int, int, int, int]]:
    if len(frame_size) != 2 or not all(_is_int(s) and 1 <= s <= MAX_FRAME_SIDE for s in frame_size):
        raise InputError(
            f"{name}: meta frame_size is {_short(frame_size)}, expected [height, width] "
            f"in 1..{MAX_FRAME_SIDE}"
        )
    if len(box) != 4 or not all(_is_int(v) for v in box):
        raise InputError(f"{name}: meta box is {_short(box)}, expected [x, y, width, height]")
    (fh, fw), (x0, y0, w, h) = frame_size, box
    if x0 < 0 or y0 < 0 or w < 1 or h < 1 or x0 + w > fw or y0 + h > fh:
        raise InputError(
            f"{name}: meta box {box} (x, y, width, height) is not inside the "
            f"{fw}x{fh} frame (frame_size)"
        )
    return (fh, fw), (x0, y0, w, h)


# ---------------------------------------------------------------------- arrays
def _dims(name: str, meta: _Meta) -> dict[str, int]:
    """The size of every shape symbol that the meta fixes."""
    cfg, (h, w) = meta.config, meta.box[3:1:-1]
    need = max(cfg.grid, 2 ** (cfg.levels + 1))
    if min(h, w) < need:
        raise InputError(
            f"{name}: meta box is a {w}x{h} canvas, too small for a {cfg.grid}x{cfg.grid} "
            f"grid and a {cfg.levels}-level pyramid (needs {need} pixels per side)"
        )
    # The band count depends on the levels only; a tiny pyramid tells it without FFT work.
    side = 2 ** (cfg.levels + 1)
    bands = SteerablePyramid((side, side), cfg.levels).n_bands - 1
    return {
        "n": meta.n,
        "K": meta.scheme.n_points,
        "P": meta.scheme.n_extended,
        "H": h,
        "W": w,
        "G": cfg.grid,
        "B": bands,
        "FH": meta.frame_size[0],
        "FW": meta.frame_size[1],
    }


_KIND_OK = {
    "float": lambda dt: dt.kind == "f",
    "bool": lambda dt: dt.kind == "b",
    "int": lambda dt: dt.kind in "iu",
    "uint8": lambda dt: dt.kind == "u" and dt.itemsize == 1,
}
#: Largest size of a free shape symbol, given the bound ones.
_FREE_MAX = {"L": lambda d: 3 * d["P"], "C": lambda d: d["G"] ** 2, "E": lambda d: d["G"] ** 2}


def _check_headers(name: str, headers: dict, dims: dict[str, int]) -> None:
    """Dtype kind, shape and size of every array, from its header alone (free symbols bound)."""
    total = 0
    for entry, (shape, _fortran, dtype, _offset) in headers.items():
        rule = _RULES[entry]
        if dtype.hasobject or not _KIND_OK[rule.kind](dtype):
            raise InputError(f"{name}: {entry} is of dtype {dtype}, expected {rule.kind}")
        same_axes = len(shape) == len(rule.shape)
        for sym, size in zip(rule.shape, shape, strict=False):
            free = isinstance(sym, str) and sym not in dims
            if same_axes and free and 1 <= size <= _FREE_MAX[sym](dims):
                dims[sym] = size
        expected = tuple(_expected_size(s, dims) for s in rule.shape)
        if shape != expected:
            pairs = zip(rule.shape, shape, expected, strict=False)
            why = sorted({_WHY.get(s, "fixed by the format") for s, g, w in pairs if g != w})
            if not same_axes:
                why = ["number of axes"]
            raise InputError(
                f"{name}: {entry} has shape {shape}, expected {_shape_text(expected)} "
                f"({', '.join(why)})"
            )
        nbytes = math.prod(shape) * dtype.itemsize
        total += nbytes
        if nbytes > MAX_ARRAY_BYTES or total > MAX_TOTAL_BYTES:
            raise InputError(
                f"{name}: {entry} is {nbytes / 1e9:.1f} GB, more than a model may hold"
            )


def _expected_size(sym: str | int, dims: dict[str, int]) -> int | str:
    """A symbol's size, or the range of a free one still unbound (``"1..225"``)."""
    if not isinstance(sym, str):
        return sym
    return dims[sym] if sym in dims else f"1..{_FREE_MAX[sym](dims)}"


def _shape_text(shape: tuple) -> str:
    """``(8, 75, 2)``, or ``(1..225, 2)`` where a free size is out of its range."""
    text = ", ".join(str(s) for s in shape)
    return f"({text},)" if len(shape) == 1 else f"({text})"


def _canonical(name: str, entry: str, a: np.ndarray) -> np.ndarray:
    """The dtype the builder makes and synthesis expects, in native byte order.

    Compiled code takes exact dtypes (float64 control points, float32 images):
    a float16 or big-endian array of the right kind is converted, not passed on.
    """
    rule = _RULES[entry]
    if rule.kind == "int" and a.size:
        info = np.iinfo(np.int64)
        if a.max() > info.max or a.min() < info.min:
            raise InputError(f"{name}: {entry} holds integers beyond 64 bits")
    with np.errstate(over="ignore"):  # too large for float32 becomes inf: refused later
        return a.astype(rule.dtype, copy=False)


# ---------------------------------------------------------------------- values
def _check_values(name: str, a: dict[str, np.ndarray], meta: _Meta) -> None:
    """Finiteness and ranges of the data, and what the arrays say about each other."""
    for entry, rule in _RULES.items():
        if rule.kind != "float":
            continue
        finite = np.isfinite(a[entry])
        if entry == "within":  # a correlation, NaN off the face by design
            finite |= ~a["tile_face"]
        if not finite.all():
            first = tuple(int(i) for i in np.argwhere(~finite)[0])
            raise InputError(
                f"{name}: {entry} holds NaN or infinite values (the first at index {first})"
            )
    reach = COORDINATE_RANGE * max(meta.frame_size)
    for entry in ("points", "canvas_points", "reference"):
        if np.abs(a[entry]).max() > reach:
            raise InputError(
                f"{name}: {entry} has coordinates beyond {reach:g} pixels "
                f"({COORDINATE_RANGE:g} frame sizes): not a face"
            )
    lo, hi = IMAGE_RANGE
    images = a["images"]
    if images.min() < lo or images.max() > hi:
        raise InputError(
            f"{name}: images have values in [{images.min():.3g}, {images.max():.3g}], "
            f"expected Y, Cr, Cb in [{lo}, {hi}]"
        )
    if a["sigma"].min() < 0:
        raise InputError(f"{name}: sigma has negative values (it is a standard deviation)")
    if np.abs(a["within"][a["tile_face"]]).max(initial=0.0) > 1.0 + 1e-6:
        raise InputError(f"{name}: within has values outside [-1, 1] (it is a correlation)")
    if (a["skin_mask"] & ~a["face_mask"]).any():
        raise InputError(f"{name}: skin_mask reaches outside face_mask")
    segments = a["segments"]
    n_ext = meta.scheme.n_extended
    if segments.min() < 0 or segments.max() >= n_ext:
        raise InputError(
            f"{name}: segments has point indices in [{segments.min()}, {segments.max()}], "
            f"expected 0..{n_ext - 1} (scheme n_points + derived points)"
        )
    if (segments[:, 0] == segments[:, 1]).any():
        raise InputError(f"{name}: segments has a segment from a point to itself")
    _check_regions(name, a["regions"], a["tile_face"], meta.config.max_regions)
    candidates = a["region_candidates"]
    if candidates.min() < 1 or candidates.max() > meta.config.max_regions:
        raise InputError(
            f"{name}: region_candidates has region counts outside 1..{meta.config.max_regions} "
            "(config max_regions)"
        )


def _check_regions(name: str, regions: np.ndarray, tile_face: np.ndarray, max_regions: int) -> None:
    """Labels -1 exactly off the face, 0..R-1 on it, every region used (synthesis indexes them)."""
    if not tile_face.any():
        raise InputError(f"{name}: tile_face has no face tile")
    if ((regions >= 0) != tile_face).any():
        raise InputError(f"{name}: regions must be >= 0 exactly on the face tiles of tile_face")
    lo, hi = int(regions.min()), int(regions.max())
    if lo < -1 or hi >= max_regions:
        raise InputError(
            f"{name}: regions has labels in [{lo}, {hi}], expected -1 (no face) and "
            f"0..{max_regions - 1} (config max_regions)"
        )
    used = np.unique(regions[tile_face])
    if used.size != hi + 1:
        missing = sorted(set(range(hi + 1)) - set(used.tolist()))
        raise InputError(f"{name}: regions labels 0..{hi} but region {missing[0]} has no tile")
