import numpy as np
import pytest

from facedetail.alignment import (
    apply_affine,
    fit_similarity,
    normalize_tone,
    rgb_to_ycc,
    warp_to_reference,
    ycc_to_rgb,
)
from facedetail.landmarks import scheme_for


def test_similarity_is_recovered():
    rng = np.random.default_rng(0)
    src = rng.random((11, 2)) * 100
    angle, scale, shift = 0.2, 1.3, np.array([5.0, -7.0])
    c, s = np.cos(angle) * scale, np.sin(angle) * scale
    matrix = np.array([[c, -s, shift[0]], [s, c, shift[1]]])
    dst = apply_affine(matrix, src)
    np.testing.assert_allclose(fit_similarity(src, dst), matrix, atol=1e-10)


def test_colour_round_trip():
    rgb = np.random.default_rng(1).random((8, 9, 3)).astype(np.float32)
    np.testing.assert_allclose(ycc_to_rgb(rgb_to_ycc(rgb)), rgb, atol=1e-6)
    grey = np.full((2, 2, 3), 0.4, np.float32)
    np.testing.assert_allclose(rgb_to_ycc(grey)[..., 1:], 0.5, atol=1e-7)


def _textured_frame(shape=(120, 100), seed=0):
    rng = np.random.default_rng(seed)
    from scipy import ndimage

    img = ndimage.gaussian_filter(rng.random((*shape, 3)), (2, 2, 0))
    img = (img - img.min()) / (img.max() - img.min())
    return (img * 255).astype(np.uint8)


def test_a_translated_frame_is_aligned_back_with_one_resampling():
    """Pose removal + field warp of a shifted copy reproduce the original."""
    frame = _textured_frame()
    scheme = scheme_for(12)
    rng = np.random.default_rng(2)
    pts = rng.uniform(30, 70, (12, 2))
    shift = np.array([4.0, -3.0])
    moved = np.roll(frame, (-3, 4), axis=(0, 1))  # content moves by +4 in x, -3 in y
    sim = fit_similarity(pts + shift, pts)
    box = (0, 0, frame.shape[1], frame.shape[0])
    image, disp = warp_to_reference(moved, pts, pts, scheme.segments(pts), sim, box)
    inner = (slice(10, -10), slice(10, -10))
    np.testing.assert_allclose(image[inner], frame[inner] / 255.0, atol=2e-3)
    np.testing.assert_allclose(disp[inner], 0.0, atol=1e-3)


def test_tone_match_undoes_an_exposure_change():
    rng = np.random.default_rng(3)
    neutral = rng.uniform(0.3, 0.8, (40, 40))
    skin = np.zeros((40, 40), bool)
    skin[5:35, 5:35] = True
    luma = np.stack([neutral, neutral * 0.8, neutral * 1.1])
    out = normalize_tone(luma, skin, "match")
    np.testing.assert_allclose(out, np.stack([neutral] * 3), rtol=1e-5)
    eq = normalize_tone(luma, skin, "equalize")
    assert eq.min() >= 0 and eq.max() <= 1
    # Equalization is monotonic and maps the skin to a near-uniform histogram.
    order = np.argsort(luma[1][skin])
    assert np.all(np.diff(eq[1][skin][order]) >= -1e-6)
    assert abs(np.median(eq[1][skin]) - 0.5) < 0.02
    np.testing.assert_allclose(normalize_tone(luma, skin, "none"), luma, rtol=1e-6)
    with pytest.raises(ValueError, match="tone method must be one of"):
        normalize_tone(luma, skin, "histogram")
