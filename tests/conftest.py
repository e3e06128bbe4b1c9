"""Shared fixtures: the real clips (through FACEDETAIL_DATA) and small models built from them."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from facedetail.io import open_source, write_video

REPO = Path(__file__).resolve().parents[1]


def data_dir() -> Path:
    """Folder of the real data: $FACEDETAIL_DATA, by default ../shared/data beside the repo."""
    return Path(os.environ.get("FACEDETAIL_DATA", REPO.parent / "shared" / "data"))


def clip_path(name: str) -> Path:
    path = data_dir() / "clips" / f"{name}.mp4"
    if not path.is_file():
        if os.environ.get("CI"):
            pytest.fail(f"real clip {path} missing (set FACEDETAIL_DATA)")
        pytest.skip(f"real clip {path} not found (set FACEDETAIL_DATA)")
    return path


@pytest.fixture(scope="session")
def man_mouth_frames() -> np.ndarray:
    """Every 4th frame of the real clip man-mouth.mp4 (54 frames, 480x480)."""
    source = open_source(clip_path("man-mouth"))
    return np.stack([f for i, f in enumerate(source.iter_frames()) if i % 4 == 0])


@pytest.fixture(scope="session")
def short_clip(tmp_path_factory, man_mouth_frames) -> Path:
    """A short mp4 made of real frames (written to a temporary folder, never committed)."""
    path = tmp_path_factory.mktemp("clips") / "man-mouth-short.mp4"
    write_video(path, man_mouth_frames, fps=7.5)
    return path


@pytest.fixture(scope="session")
def short_track(short_clip):
    from facedetail.tracking import track_frames

    points, found = track_frames(open_source(short_clip).iter_frames())
    return points, found


@pytest.fixture(scope="session")
def small_model(short_clip, short_track):
    """An actor model of 8 prototypes from the short real clip."""
    from facedetail.actor import build_actor_model
    from facedetail.landmarks import scheme_for
    from facedetail.prototypes import select_prototypes

    points, found = short_track
    scheme = scheme_for(68)
    idx = select_prototypes(points, scheme.stable, 8, 0, found)
    frames = open_source(short_clip).read(idx)
    return build_actor_model(frames, points[idx], scheme, frame_indices=idx, source=str(short_clip))
