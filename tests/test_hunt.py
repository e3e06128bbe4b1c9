"""Bad inputs found by the hunt on the CLI paths, pinned where the fix lies outside tracking.

Each test is marked ``xfail(strict=True)`` until its fix (named in the reason) is
in: then it passes, strict xfail fails, and the mark is to be removed.
"""

from __future__ import annotations

import numpy as np
import pytest
from _synthetic_model import synthetic_model

from facedetail.evaluation import pose_normalized


@pytest.mark.xfail(
    strict=True,
    reason="evaluation.pose_normalized keeps the source frame's size: `synthesize --from "
    "VIDEO --compare` with a video of another size than the model's concatenates arrays of "
    "two heights (internal error); fix: h, w = model.frame_size",
)
def test_the_compared_real_frame_comes_in_the_models_frame_size():
    sm = synthetic_model()
    small = np.ascontiguousarray(sm.frames[0][::2, ::2])  # a video half the model's size
    out = pose_normalized(sm.model, small, sm.points[0] / 2)
    assert out.shape[:2] == tuple(sm.model.frame_size)
