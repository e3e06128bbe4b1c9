"""A target that reaches the canvas's edge: the warp extended into the frame around it."""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest

from facedetail.errors import InputError
from facedetail.synthesis import Synthesizer
from facedetail.synthesis._reach import clearances, paste_ramp, reach, reached_mesh

SHAPE = (50, 30)  # canvas (height, width)
CLEAR = np.array([5.0, 5.0, 5.0, 5.0])


def test_clearance_is_half_the_references_distance_to_each_side():
    ref = np.array([[4.0, 10.0], [25.0, 39.0]])
    assert clearances(ref, SHAPE).tolist() == [2.0, 5.0, 2.0, 5.0]


def test_a_target_clear_of_every_side_reaches_nowhere():
    target = np.array([[5.0, 5.0], [24.0, 44.0]])  # exactly the clearance from every side
    assert reach(target, CLEAR, SHAPE, (100, 100, 30, 50), (400, 400)) == (0, 0, 0, 0)


def test_a_side_reaches_by_the_shortfall_rounded_up_and_never_past_the_frame():
    target = np.array([[-3.0, 4.5], [27.2, 52.0]])  # past the left and bottom sides
    assert reach(target, CLEAR, SHAPE, (100, 100, 30, 50), (400, 400)) == (8, 1, 4, 8)
    # 6 px left of the box and 3 below it are all the frame has.
    assert reach(target, CLEAR, SHAPE, (6, 100, 30, 50), (153, 400)) == (6, 1, 4, 3)


def test_the_grown_mesh_keeps_the_triangles_and_moves_the_ring_out():
    from facedetail._piecewise_affine import mesh

    base = mesh(np.array([[10.0, 10.0], [20.0, 12.0], [15.0, 40.0]]), SHAPE)
    same = reached_mesh(base, (0, 0, 0, 0))
    assert same.shape == base.shape and np.array_equal(same.ring, base.ring)
    grown = reached_mesh(base, (2, 0, 0, 7))
    assert grown.shape == (57, 32) and grown.triangles is base.triangles
    assert len(grown.ring) == len(base.ring)
    assert grown.ring[:, 0].max() == 31 and grown.ring[:, 1].max() == 56


def test_the_paste_ramp_is_the_synthesizers(small_model):
    synth = Synthesizer(small_model)
    ramp = max(2, round(0.02 * min(small_model.canvas_shape)))
    np.testing.assert_array_equal(synth.paste_alpha, paste_ramp(small_model.canvas_shape, ramp))


def _jaw_to_the_right(model, shift):
    points = model.points[0].copy()
    points[:17] += (shift, 0.0)  # the jaw line, towards the canvas's right side
    return points


@pytest.fixture(scope="module")
def sweep(small_model):
    """Frames with the jaw moved right in 2 px steps, across the right side's clearance."""
    synth = Synthesizer(small_model)
    m = small_model
    x0, _, bw, _ = m.box
    assert m.frame_size[1] - (x0 + bw) > 40  # room to reach into
    right = synth.canvas_points(m.points[0])[:, 0].max()
    gap = m.canvas_shape[1] - 1 - right
    shifts = np.arange(gap - 10 - 0.5 * gap, gap + 20, 2.0)
    frames, sides = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the jaw that far out is clamped
        for s in shifts:
            points = _jaw_to_the_right(m, s)
            target = synth.canvas_points(points)
            clear = synth._arrays.clearance
            sides.append(reach(target, clear, m.canvas_shape, m.box, m.frame_size))
            frames.append(synth.synthesize(points, "blend")[0].astype(np.float64))
    return m, frames, sides


def test_the_reach_grows_from_zero_without_a_jump(sweep):
    _, frames, sides = sweep
    right = np.array([s[2] for s in sides])
    assert right[0] == 0 and right[-1] > 10  # the sweep crosses the clearance
    steps = [np.abs(b - a).mean() for a, b in itertools.pairwise(frames)]
    first = int(np.argmax(right > 0)) - 1  # the step from no reach to some
    assert steps[first] < 2 * np.median(steps)


def test_a_jaw_past_the_canvas_is_drawn_past_it_with_no_seam(sweep):
    m, frames, _ = sweep
    out = frames[-1]  # the jaw 20 px past the canvas's right side
    x0, y0, bw, bh = m.box
    edge = x0 + bw  # the first frame column right of the canvas
    rows = slice(y0 + bh // 3, y0 + bh - 10)
    neutral = m.neutral_frame.astype(np.float64)
    # The face reached into the frame right of the canvas ...
    assert np.abs(out[rows, edge : edge + 10] - neutral[rows, edge : edge + 10]).mean() > 5
    # ... and across the canvas's old edge the picture steps no more than beside it.
    across = np.abs(out[rows, edge] - out[rows, edge - 1]).mean()
    beside = np.abs(out[rows, edge + 4] - out[rows, edge + 3]).mean()
    assert across < 2 * beside + 2


def test_a_point_that_is_not_a_number_is_refused(small_model):
    synth = Synthesizer(small_model)
    target = synth.canvas_points(small_model.points[0])
    target[30] = np.nan
    with pytest.raises(InputError, match="target point 30 is not a number"):
        synth.placement(target)


def test_a_side_that_reaches_leaves_the_far_side_of_the_face_as_it_was(small_model, monkeypatch):
    # The jaw past the right side: the ring points of the other sides stay, so the frame's
    # left part (left of the nose) is the same bits as without the reach.
    from facedetail.synthesis import _reach

    synth = Synthesizer(small_model)
    points = _jaw_to_the_right(small_model, small_model.canvas_shape[1] * 0.3)
    target = synth.canvas_points(points)
    assert synth.placement(target).sides[2] > 0 and not any(synth.placement(target).sides[:2])
    n, regions = small_model.n_prototypes, small_model.n_regions
    canvas = synth.canvas(synth.select(np.full((regions, n), 1 / n), "blend"))
    reached = synth.render(canvas, target)
    monkeypatch.setattr(_reach, "reach", lambda *a: (0, 0, 0, 0))
    plain = synth.render(canvas, target)
    nose = int(points[27:31, 0].min())
    np.testing.assert_array_equal(reached[:, :nose], plain[:, :nose])
    assert np.abs(reached.astype(int) - plain).max() > 20  # ... and the right side differs


@pytest.mark.parametrize("sides", [(0, 0, 0, 5), (3, 0, 0, 0), (1, 2, 3, 4)])
def test_the_canvas_fades_into_the_frame_only_at_the_sides_that_grow(sides):
    from facedetail.synthesis._reach import side_ramp

    ramp = side_ramp((20, 30), 4.0, sides)
    assert ramp.shape == (20, 30) and ramp.dtype == np.float32
    left, top, right, bottom = (s > 0 for s in sides)
    assert (ramp[:, 0] == 0).all() == left and (ramp[0, 4:-4] == 1).all() == (not top)
    assert (ramp[:, -1] == 0).all() == right and (ramp[-1, 4:-4] == 1).all() == (not bottom)
    assert (ramp[4:-4, 4:-4] == 1).all()
