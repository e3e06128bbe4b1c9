"""The actor model file (``.fdm``): one zip of numpy arrays plus JSON, no pickle.

Layout: an ``.npz`` archive whose ``meta`` entry holds UTF-8 JSON (format
version, configuration, scheme, names, timings) and whose other entries are
the model's arrays, all plain numeric or boolean.  Loading uses
``numpy.load(allow_pickle=False)``.  The pyramid bands are not stored: they
are rebuilt from the aligned prototypes, exactly, when synthesis needs them.
Writing goes to a temporary file that is renamed onto the target only when
complete.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np

from . import __version__
from .actor import ActorModel, BuildConfig
from .errors import InputError
from .io import atomic_path
from .landmarks import PointScheme

__all__ = ["FORMAT_VERSION", "load_model", "save_model"]

#: Version of the model file layout this facedetail writes and reads.
FORMAT_VERSION = 1

_META_FIELDS = ("source", "prototype_names", "prototype_frames", "frame_size", "box", "timings")


def save_model(model: ActorModel, path: str | os.PathLike) -> None:
    """Write ``model`` to ``path`` atomically.

    Parameters
    ----------
    model : ActorModel
    path : str or PathLike
    """
    meta = {
        "format": "facedetail-actor-model",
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
        np.savez_compressed(fh, meta=payload, **arrays)


def load_model(path: str | os.PathLike) -> ActorModel:
    """Read an actor model written by :func:`save_model`.

    Raises
    ------
    InputError
        If the file is missing, not a facedetail model, or of another format version.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such model file")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode("utf-8"))
            if meta.get("format") != "facedetail-actor-model":
                raise InputError(f"{path}: not a facedetail actor model")
            version = meta.get("format_version")
            if version != FORMAT_VERSION:
                raise InputError(
                    f"{path}: model format version {version}, this facedetail "
                    f"({__version__}) reads version {FORMAT_VERSION}; rebuild the model"
                )
            arrays = {k: z[k] for k in z.files if k != "meta"}
    except InputError:
        raise
    except (zipfile.BadZipFile, KeyError, ValueError, OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a readable facedetail model ({exc})") from None
    cfg = meta["config"]
    cfg["warp"] = tuple(cfg["warp"])
    scheme = PointScheme(
        meta["scheme"]["name"], int(meta["scheme"]["n_points"]), tuple(meta["scheme"]["stable"])
    )
    try:
        return ActorModel(
            config=BuildConfig(**cfg),
            scheme=scheme,
            source=meta["source"],
            prototype_names=list(meta["prototype_names"]),
            prototype_frames=[int(i) for i in meta["prototype_frames"]],
            frame_size=tuple(meta["frame_size"]),
            box=tuple(meta["box"]),
            timings=dict(meta["timings"]),
            **arrays,
        )
    except TypeError as exc:
        raise InputError(f"{path}: model file is incomplete ({exc})") from None
