import numpy as np

from facedetail.prototypes import normalized_shapes, select_prototypes


def test_farthest_point_sampling_starts_at_the_neutral_and_spreads():
    rng = np.random.default_rng(0)
    base = rng.random((10, 2)) * 100
    frames = np.stack([base + rng.normal(0, 0.1, base.shape) for _ in range(30)])
    frames[7, 5] += 20  # two distinct expressions
    frames[19, 2] -= 30
    chosen = select_prototypes(frames, range(10), count=3, neutral=4)
    assert chosen[0] == 4
    assert set(chosen[1:]) == {7, 19}
    assert len(set(select_prototypes(frames, range(10), count=30))) == 30


def test_invalid_frames_are_never_chosen():
    rng = np.random.default_rng(1)
    frames = rng.random((12, 8, 2)) * 50
    valid = np.ones(12, bool)
    valid[[3, 5]] = False
    frames[3] = np.nan
    chosen = select_prototypes(frames, range(8), count=12, valid=valid)
    assert 3 not in chosen and 5 not in chosen and len(chosen) == 10


def test_normalized_shapes_remove_pose():
    rng = np.random.default_rng(2)
    base = rng.random((9, 2)) * 80
    c, s = np.cos(0.4) * 1.5, np.sin(0.4) * 1.5
    moved = base @ np.array([[c, -s], [s, c]]).T + 10
    shapes = normalized_shapes(np.stack([base, moved]), range(9), 0)
    np.testing.assert_allclose(shapes[0], shapes[1], atol=1e-9)
