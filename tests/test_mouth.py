"""A mouth opened wider than every prototype's: the cavity painted into the opening."""

from __future__ import annotations

import numpy as np
import pytest
from _synthetic_model import synthetic_model
from matplotlib.path import Path as Polygon

from facedetail.actor import build_actor_model
from facedetail.errors import ClampWarning, InputError
from facedetail.landmarks import scheme_for
from facedetail.prototypes import select_prototypes
from facedetail.synthesis import SynthesisSettings, Synthesizer, _mouth
from facedetail.synthesis._mouth import MouthFill, inner_contour

# An inner-lip outline 40 px wide with a 20 px gap: corners, upper lip, corner, lower lip.
OPEN = np.array(
    [[30, 50], [40, 42], [50, 40], [60, 42], [70, 50], [60, 58], [50, 60], [40, 58]], float
)


def _fill(widest=2.0, width=40.0):
    colour = np.array([0.8, 0.4, 0.4], np.float32)
    return MouthFill(np.arange(8), (2, 6), colour, widest, width)


def test_the_outline_passes_through_every_point_and_keeps_the_corners():
    outline = inner_contour(OPEN)
    np.testing.assert_allclose(outline[:: _mouth.CONTOUR_SAMPLES], OPEN, atol=1e-9)
    assert len(outline) == 8 * _mouth.CONTOUR_SAMPLES
    # Between the points the curve bows out past their straight segments (a lip is round).
    between = outline[_mouth.CONTOUR_SAMPLES + _mouth.CONTOUR_SAMPLES // 2]  # points 1 and 2
    chord = (OPEN[1] + OPEN[2]) / 2
    assert between[1] < chord[1]
    # ... and stays inside the box of every two neighbouring points (no bulge at the corners).
    for k in range(8):
        a, b = OPEN[k], OPEN[(k + 1) % 8]
        part = outline[k * _mouth.CONTOUR_SAMPLES : (k + 1) * _mouth.CONTOUR_SAMPLES]
        assert (part >= np.minimum(a, b) - 1e-9).all() and (part <= np.maximum(a, b) + 1e-9).all()
    assert Polygon(outline).contains_points([[50, 50]])[0]


def test_coinciding_points_give_their_polygon():
    closed = OPEN.copy()
    closed[1] = closed[0]  # two points of the upper lip on top of each other
    outline = inner_contour(closed)
    n = _mouth.CONTOUR_SAMPLES
    assert len(outline) == 4 + 4 * n  # the upper lip's 4 points, the lower lip's curve
    np.testing.assert_array_equal(outline[:4], closed[:4])
    np.testing.assert_allclose(outline[4::n], closed[4:], atol=1e-9)


def test_the_amount_ramps_with_the_excess_and_the_multiple_of_the_widest():
    fill = _fill(widest=4.0, width=100.0)
    target = np.zeros((8, 2))

    def at(gap, of=fill):
        target[6] = (0, gap)
        return of.amount(target)

    assert at(0.0) == 0.0
    assert at(4.0 + 5.0) == 0.0  # 5 % of the width over the widest: where it starts
    assert at(18.0) == pytest.approx(0.9 * 0.5)  # 14 % over, 4.5 times the widest
    assert at(24.0) == pytest.approx(1.0)  # 20 % over, 6 times
    # A prototype's real interior drawn 2.5 times its height is left as the warp draws it,
    # however many pixels wider the target opens.
    assert at(100.0, _fill(widest=40.0, width=100.0)) == 0.0


def test_an_opening_the_prototypes_cover_is_left_bit_for_bit():
    image = np.random.default_rng(0).random((100, 100, 3)).astype(np.float32)
    before = image.copy()
    assert _fill(widest=19.0).paint(image, OPEN) == 0.0  # 20 px: 5 % of 40 over 19
    np.testing.assert_array_equal(image, before)


def test_a_wide_opening_is_the_shaded_cavity_inside_and_untouched_outside():
    image = np.full((100, 100, 3), 0.9, np.float32)
    fill = _fill()
    assert fill.paint(image, OPEN) == 1.0
    inside = image[50, 50]  # half way down, in the middle: t = 0.5, s = 0
    shade = _mouth.SHADE_TOP + 0.5 * (_mouth.SHADE_BOTTOM - _mouth.SHADE_TOP)
    np.testing.assert_allclose(inside, shade * fill.colour, atol=1e-6)
    # Darker under the upper lip than at the lower, and in the corners than the middle.
    assert image[44, 50, 0] < image[56, 50, 0]
    assert image[50, 36, 0] < image[50, 50, 0]
    assert (image[:35] == np.float32(0.9)).all() and (image[66:] == np.float32(0.9)).all()
    assert (image[:, :24] == np.float32(0.9)).all() and (image[:, 77:] == np.float32(0.9)).all()


def test_a_mirrored_mouth_is_shaded_the_same_way_up():
    mirrored = OPEN.copy()
    mirrored[:, 0] = 100 - mirrored[:, 0]  # point 60 on the right, 64 on the left
    upright = np.full((100, 100, 3), 0.9, np.float32)
    flipped = upright.copy()
    _fill().paint(upright, OPEN)
    _fill().paint(flipped, mirrored)
    np.testing.assert_allclose(flipped[:, 1:], upright[:, ::-1][:, :-1], atol=0.02)
    assert flipped[44, 50, 0] < flipped[56, 50, 0]


def test_the_cavity_only_darkens():
    dark = np.full((100, 100, 3), 0.02, np.float32)
    _fill().paint(dark, OPEN)
    assert (dark == np.float32(0.02)).all()


def test_a_marker_set_has_no_lips_to_fill():
    syn = synthetic_model()
    markers = scheme_for(68, name="markers")
    model = build_actor_model(
        [syn.frames[i] for i in syn.prototypes[:4]], syn.points[syn.prototypes[:4]], markers
    )
    synth = Synthesizer(model)
    assert MouthFill.of(model, synth._arrays.neutral_rgb) is None
    frame, _ = synth.synthesize(syn.points[38], "blend")  # renders all the same
    assert frame.shape == model.neutral_frame.shape


def test_the_setting_is_checked():
    with pytest.raises(InputError, match="mouth_interior must be one of fill, stretch"):
        SynthesisSettings(mouth_interior="paint").validate()


@pytest.fixture(scope="module")
def closed_lips():
    """A model of the synthetic actor's closed-mouth frames only, and its clip."""
    syn = synthetic_model()
    scheme = scheme_for(68)
    closed = np.flatnonzero(scheme.mouth_opening(syn.points) < 1.0)
    closed = closed[select_prototypes(syn.points[closed], scheme.stable, 6, 0)]
    model = build_actor_model(
        [syn.frames[i] for i in closed], syn.points[closed], scheme, frame_indices=closed
    )
    return syn, model


def test_a_closed_lipped_actor_opens_onto_a_cavity_not_her_stretched_lip_line(closed_lips):
    syn, model = closed_lips
    fill = Synthesizer(model)
    stretch = fill.replace(mouth_interior="stretch")
    widest = int(np.argmax(scheme_for(68).mouth_opening(syn.points)))  # 16.8 px against 0.5
    target = fill.canvas_points(syn.points[widest])
    assert fill._arrays.mouth.amount(target) == 1.0
    with pytest.warns(ClampWarning):  # no prototype opens the mouth
        filled, _ = fill.synthesize(syn.points[widest], "blend")
    with pytest.warns(ClampWarning):
        streaked, _ = stretch.synthesize(syn.points[widest], "blend")
    # Inside the opening, away from the lips: the fill is darker than the lip colour the
    # warp stretched there.  The face is drawn in the neutral's head position: the target's
    # canvas points, moved by the pasted box's corner.
    ring = target[60:68] + model.box[:2]
    centre = ring.mean(axis=0)
    inside = Polygon(centre + 0.5 * (ring - centre))
    ys, xs = np.mgrid[: filled.shape[0], : filled.shape[1]]
    where = inside.contains_points(np.c_[xs.ravel(), ys.ravel()]).reshape(xs.shape)
    assert where.sum() > 10
    assert filled[where].mean() < 0.6 * streaked[where].mean()
    # Outside the mouth nothing changes (past the edge blur's reach: 3 sigma of 1 px, and a
    # pixel of anti-aliasing and one of rounding).
    (left, top), (right, bottom) = ring.min(axis=0) - 5, ring.max(axis=0) + 5
    far = (xs < left) | (xs > right) | (ys < top) | (ys > bottom)
    np.testing.assert_array_equal(filled[far], streaked[far])


def test_the_actors_own_frames_are_the_same_with_and_without_the_fill():
    syn = synthetic_model()
    fill = Synthesizer(syn.model)
    stretch = fill.replace(mouth_interior="stretch")
    assert fill._arrays.mouth is not None  # the model has lips to fill
    for t in range(0, len(syn.points), 3):
        a, _ = fill.synthesize(syn.points[t], "auto")
        b, _ = stretch.synthesize(syn.points[t], "auto")
        np.testing.assert_array_equal(a, b)
