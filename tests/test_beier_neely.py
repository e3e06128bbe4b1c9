import numpy as np
import pytest

from facedetail._beier_neely import field_map, field_map_reference


def _lines(rng, n, size):
    return rng.random((n, 2, 2)) * size


def test_kernel_equals_the_paper_transcription():
    rng = np.random.default_rng(0)
    dst = _lines(rng, 25, 60)
    src = dst + rng.normal(0, 4, dst.shape)
    for a, b, p in [(2.0, 2.0, 0.5), (0.5, 1.3, 0.0), (5.0, 1.0, 1.0)]:
        fast = field_map(dst, src, (50, 70), a, b, p)
        slow = field_map_reference(dst, src, (50, 70), a, b, p)
        np.testing.assert_allclose(fast, slow, atol=1e-3)


def test_identical_lines_give_the_identity():
    dst = _lines(np.random.default_rng(1), 10, 40)
    m = field_map(dst, dst, (40, 30))
    yy, xx = np.mgrid[:40, :30]
    np.testing.assert_allclose(m[..., 0], xx, atol=1e-4)
    np.testing.assert_allclose(m[..., 1], yy, atol=1e-4)


def test_translated_lines_translate_everything():
    dst = _lines(np.random.default_rng(2), 6, 40)
    m = field_map(dst, dst + np.array([3.5, -2.0]), (40, 40))
    yy, xx = np.mgrid[:40, :40]
    np.testing.assert_allclose(m[..., 0] - xx, 3.5, atol=1e-4)
    np.testing.assert_allclose(m[..., 1] - yy, -2.0, atol=1e-4)


def test_one_rotated_line_rotates_the_plane():
    dst = np.array([[[10.0, 20.0], [30.0, 20.0]]])
    c, s = np.cos(0.3), np.sin(0.3)
    rot = np.array([[c, -s], [s, c]])
    centre = np.array([20.0, 20.0])
    src = (dst - centre) @ rot.T + centre
    m = field_map(dst, src, (40, 40))
    yy, xx = np.mgrid[:40, :40]
    expected = (np.stack([xx, yy], -1) - centre) @ rot.T + centre
    np.testing.assert_allclose(m, expected, atol=1e-3)


def test_mismatched_lines_are_refused():
    with pytest.raises(ValueError, match="differ in size"):
        field_map(np.zeros((3, 2, 2)), np.zeros((2, 2, 2)), (10, 10))
    with pytest.raises(ValueError, match="at least one line"):
        field_map(np.zeros((0, 2, 2)), np.zeros((0, 2, 2)), (10, 10))
