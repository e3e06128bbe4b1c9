"""A small actor model of the synthetic actor, for tests that need no real clip.

The synthetic actor (:mod:`facedetail.synthetic`) has exact control points,
so what a model of it synthesizes can be checked against known frames.
Built once per test session (about two seconds).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from facedetail.actor import ActorModel, build_actor_model
from facedetail.landmarks import scheme_for
from facedetail.prototypes import select_prototypes
from facedetail.synthetic import synthetic_clip

N_FRAMES = 60
SIZE = 160
N_PROTOTYPES = 8


@dataclass(frozen=True)
class SyntheticModel:
    frames: np.ndarray  # (N_FRAMES, SIZE, SIZE, 3) uint8, the whole clip
    points: np.ndarray  # (N_FRAMES, 68, 2) exact control points
    prototypes: np.ndarray  # indices of the model's prototype frames in the clip
    model: ActorModel


@cache
def synthetic_model() -> SyntheticModel:
    """The synthetic clip and a model of 8 of its frames (the neutral first)."""
    frames, points, _ = synthetic_clip(N_FRAMES, SIZE, seed=0)
    scheme = scheme_for(68)
    idx = np.asarray(select_prototypes(points, scheme.stable, N_PROTOTYPES, 0))
    model = build_actor_model([frames[i] for i in idx], points[idx], scheme, frame_indices=idx)
    return SyntheticModel(frames, points, idx, model)
