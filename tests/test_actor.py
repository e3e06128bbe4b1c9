"""Choosing prototypes from a tracked clip, and the bounds of the choice."""

from dataclasses import dataclass

import numpy as np
import pytest

from facedetail.actor import (
    MAX_PROTOTYPES,
    PrototypeChoice,
    choose_prototypes,
    resolve_frame,
)
from facedetail.errors import InputError
from facedetail.io import Track
from facedetail.landmarks import scheme_for
from facedetail.synthetic import synthetic_clip


@dataclass
class FakeSource:
    """What prototype choice reads of a FrameSource: its length, names and path."""

    names: list
    path: str = "clip.mp4"

    def __len__(self):
        return len(self.names)


@pytest.fixture(scope="module")
def clip():
    _, points, _ = synthetic_clip(40, 128, seed=0)
    found = np.ones(len(points), bool)
    found[5] = False
    points[5] = np.nan
    return FakeSource([f"frame {i}" for i in range(len(points))]), Track(points, found)


def test_farthest_point_choice_starts_at_the_neutral(clip):
    source, track = clip
    chosen = choose_prototypes(source, track, scheme_for(68), PrototypeChoice(6, neutral="3"))
    assert chosen[0] == 3 and len(set(chosen)) == 6 and 5 not in chosen


def test_fewer_distinct_frames_than_asked_is_said(clip):
    source, track = clip
    few = Track(np.repeat(track.points[:1], 40, axis=0), np.ones(40, bool))
    few.points[1] += 3.0
    few.points[2, 60:] += 2.0
    with pytest.warns(UserWarning, match=r"only 3 distinct prototypes .*asks for 10"):
        assert len(choose_prototypes(source, few, scheme_for(68), PrototypeChoice(10))) == 3


@pytest.mark.parametrize(
    "choice,pattern",
    [
        (PrototypeChoice(2), "--prototypes must be from 3 to"),
        (PrototypeChoice(MAX_PROTOTYPES + 1), "--prototypes must be from 3 to"),
        (PrototypeChoice(frames=()), "--frames needs"),
        (PrototypeChoice(frames=("0", "7", "0")), "lists frame 0 more than once"),
        (PrototypeChoice(frames=("0", "9")), "need at least 3 prototypes, got 2"),
        (PrototypeChoice(frames=("0", "5", "9")), r"no face in the listed prototype\(s\) frame 5"),
        (PrototypeChoice(neutral="5"), "the neutral frame frame 5 has no face"),
        (PrototypeChoice(frames=("0", "1", "99")), "frame 99 is out of range"),
        (PrototypeChoice(frames=("0", "1", "smile.png")), "no frame or image named 'smile.png'"),
    ],
)
def test_bad_choices_are_refused(clip, choice, pattern):
    source, track = clip
    with pytest.raises(InputError, match=pattern):
        choose_prototypes(source, track, scheme_for(68), choice)


def test_frames_by_index_or_name():
    source = FakeSource(["a.png", "b.png", "c.png"])
    assert resolve_frame(source, "b.png") == 1 and resolve_frame(source, 2) == 2
    with pytest.raises(InputError, match="frame -1 is out of range"):
        resolve_frame(source, "-1")


def test_texture_option_is_validated():
    from facedetail.actor import BuildConfig

    BuildConfig(texture="flow").validate()
    with pytest.raises(InputError, match=r"--texture must be one of none, flow, got 'dense'"):
        BuildConfig(texture="dense").validate()


def test_texture_alignment_changes_the_texture_not_the_motion_analysis():
    """The flow moves skin texture only: regions come from the expression (the points).

    Without tone matching, whose gain follows the skin and so changes with it.
    """
    from facedetail.actor import BuildConfig, build_actor_model

    frames, points, _ = synthetic_clip(16, 128, seed=0)
    idx = list(range(0, 16, 2))
    models = {
        t: build_actor_model(
            [frames[i] for i in idx],
            points[idx],
            scheme_for(68),
            BuildConfig(grid=16, levels=2, max_regions=4, tone="none", texture=t),
        )
        for t in ("none", "flow")
    }
    plain, flowed = models["none"], models["flow"]
    assert flowed.config.texture == "flow"
    np.testing.assert_array_equal(flowed.tile_motion, plain.tile_motion)
    np.testing.assert_array_equal(flowed.regions, plain.regions)
    np.testing.assert_array_equal(flowed.images[0], plain.images[0])  # the neutral is the target
    changed = np.abs(flowed.images[1:] - plain.images[1:]).max(axis=(0, -1))
    assert changed.max() > 0  # some skin was registered
    lips = np.round(plain.reference[48:68]).astype(int)
    assert np.all(changed[lips[:, 1], lips[:, 0]] == 0)  # the lips were not touched
