import numpy as np
import pytest

from facedetail.synthetic import SyntheticActor, synthetic_clip


def test_renders_are_deterministic_and_sized():
    a = SyntheticActor(160, seed=3)
    f1, p1 = a.render({"smile": 0.5})
    f2, p2 = SyntheticActor(160, seed=3).render({"smile": 0.5})
    np.testing.assert_array_equal(f1, f2)
    np.testing.assert_array_equal(p1, p2)
    assert f1.shape == (160, 160, 3) and p1.shape == (68, 2)
    with pytest.raises(ValueError, match="at least 96 pixels"):
        SyntheticActor(64)


def test_control_points_are_exact():
    """The texture's features sit exactly under the control points of every expression."""
    actor = SyntheticActor(256)
    for params in ({}, {"jaw": 1.0}, {"smile": 1.0, "brow": -1.0}):
        _frame, pts = actor.render(params)
        for k in (37, 44):  # upper eyelid points: the mesh carries the canonical lid there
            canon = actor.canonical[k]
            assert (
                np.linalg.norm(
                    actor._mesh_map(actor.scheme.extend(pts))[round(pts[k, 1]), round(pts[k, 0])]
                    - canon
                )
                < 1.0
            )
    open_frame, open_pts = actor.render({"jaw": 1.0})
    inner = open_pts[60:68].mean(axis=0).round().astype(int)
    assert open_frame[inner[1], inner[0]].mean() < 120  # the open mouth is dark inside


def test_wrinkles_come_with_the_expression():
    actor = SyntheticActor(256)
    from facedetail.pyramid import SteerablePyramid

    pyr = SteerablePyramid((256, 256))

    top, bottom = actor.to_pixels(np.array([[0.3, 0.14], [0.7, 0.28]])).round().astype(int)
    rows, cols = slice(top[1], bottom[1]), slice(top[0], bottom[0])  # the forehead

    def forehead_detail(params):
        y = actor.render(params)[0].astype(float).mean(axis=2) / 255
        bands = pyr.decompose(y)
        return sum(float((b[rows, cols] ** 2).mean()) for b in bands[:8])

    assert forehead_detail({"brow": 1.0}) > 2 * forehead_detail({})


def test_clip_starts_neutral_and_moves():
    frames, points, params = synthetic_clip(20, 128, seed=1)
    assert frames.shape == (20, 128, 128, 3) and points.shape == (20, 68, 2)
    np.testing.assert_array_equal(params[0], 0)
    assert np.abs(np.diff(params, axis=0)).max() > 0.01
