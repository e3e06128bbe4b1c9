import warnings

import numpy as np
import pytest

from facedetail.pyramid import ORIENTATIONS, SteerablePyramid

SIZES = [(64, 64), (65, 80), (127, 131), (96, 33), (200, 201), (481, 480)]


@pytest.mark.parametrize("shape", SIZES)
def test_collapse_is_exact_for_any_size(shape):
    image = np.random.default_rng(sum(shape)).normal(size=shape)
    pyr = SteerablePyramid(shape)
    rec = pyr.collapse(pyr.decompose(image))
    assert np.abs(rec - image).max() / np.abs(image).max() <= 1e-10


@pytest.mark.parametrize("shape", [(64, 64), (65, 80), (64, 81), (33, 47)])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_steered_collapse_is_the_band_by_band_definition(shape, dtype):
    """Arbitrary bands (not a decomposition: the Nyquist lines and every orientation
    carry their own content), some missing, give the definition's image."""
    rng = np.random.default_rng(sum(shape))
    pyr = SteerablePyramid(shape)
    bands = [rng.normal(size=s).astype(dtype) for s in pyr.band_shapes]
    tol = 1e-12 if dtype == np.float64 else 1e-5
    for missing in ((), (1, 6, 13), (0, 1, 2, 3), (16,)):
        given = [None if f in missing else b for f, b in enumerate(bands)]
        fast, definition = pyr.collapse(given), pyr._collapse_by_band(given)
        assert fast.dtype == definition.dtype == dtype
        assert np.abs(fast - definition).max() <= tol * np.abs(definition).max()


@pytest.mark.parametrize("shape", [(64, 64), (33, 47)])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_collapse_from_steered_sums_is_the_definition(shape, dtype):
    """Arbitrary bands, some missing; the sums of a level with bands missing are the sums
    of the bands given (zeros for the others), a level of None adds nothing."""
    rng = np.random.default_rng(sum(shape))
    pyr = SteerablePyramid(shape)
    bands = [rng.normal(size=s).astype(dtype) for s in pyr.band_shapes]
    tol = 1e-12 if dtype == np.float64 else 1e-5
    sums = pyr.steered_sums(bands)
    assert [x.shape for x in sums] == [(2, *pyr.band_shapes[4 + 4 * j]) for j in range(3)]
    assert all(x.dtype == dtype for x in sums)
    for no_h0, no_level, no_low in ((False, None, False), (True, 1, False), (False, 0, True)):
        given = [None if no_h0 and f < 4 else b for f, b in enumerate(bands)]
        level_sums: list = list(sums)
        if no_level is not None:
            level_sums[no_level] = None
            for f in range(4 + 4 * no_level, 8 + 4 * no_level):
                given[f] = None
        if no_low:
            given[-1] = None
        fast = pyr.collapse_steered(given[:4], level_sums, given[-1])
        definition = pyr._collapse_by_band(given)
        assert fast.dtype == definition.dtype == dtype
        assert np.abs(fast - definition).max() <= tol * np.abs(definition).max()


def test_collapse_from_steered_sums_refuses_wrong_shapes():
    pyr = SteerablePyramid((64, 64))
    bands = pyr.decompose(np.zeros((64, 64)))
    sums = pyr.steered_sums(bands)
    with pytest.raises(ValueError, match="expected 17 bands"):
        pyr.steered_sums(bands[:-1])
    with pytest.raises(ValueError, match="expected 4 H0 bands and 3 levels"):
        pyr.collapse_steered(bands[:4], sums[:2], bands[-1])
    with pytest.raises(ValueError, match=r"sums of H2 have shape \(2, 64, 64\)"):
        pyr.collapse_steered(bands[:4], [sums[0], sums[0], sums[2]], bands[-1])
    with pytest.raises(ValueError, match="band H0/90 has shape"):
        pyr.collapse_steered([bands[0], bands[8], bands[2], bands[3]], sums, bands[-1])


def test_layout_follows_the_thesis():
    pyr = SteerablePyramid((96, 128))
    assert pyr.n_bands == 4 + 3 * 4 + 1
    assert pyr.band_names[:4] == [f"H0/{a:g}" for a in ORIENTATIONS]
    assert pyr.band_names[4:8] == ["H1/0", "H1/90", "H1/30", "H1/120"]
    assert pyr.band_names[-1] == "L3"
    assert pyr.band_shapes[0] == pyr.band_shapes[4] == (96, 128)
    assert pyr.band_shapes[8] == (48, 64)
    assert pyr.band_shapes[12] == (24, 32)
    assert pyr.band_shapes[-1] == (12, 16)
    assert pyr.band_scales == [1] * 8 + [2] * 4 + [4] * 4 + [8]


def test_float32_in_float32_out():
    image = np.random.default_rng(0).random((80, 72)).astype(np.float32)
    pyr = SteerablePyramid(image.shape)
    bands = pyr.decompose(image)
    assert all(b.dtype == np.float32 for b in bands)
    assert pyr.collapse(bands).dtype == np.float32
    assert np.abs(pyr.collapse(bands) - image).max() < 1e-5


def test_bands_are_linear_and_separate_frequencies():
    shape = (128, 128)
    _yy, xx = np.mgrid[: shape[0], : shape[1]]
    pyr = SteerablePyramid(shape)
    # A vertical grating at 3/8 of Nyquist frequency lives in H1 (0°, 30°, 120°), not in 90°.
    grating = np.cos(2 * np.pi * xx * 24 / 128)
    bands = pyr.decompose(grating)
    energy = {n: float((b**2).sum()) for n, b in zip(pyr.band_names, bands, strict=True)}
    assert energy["H1/0"] > 100 * energy["H1/90"]
    assert energy["H1/0"] > 100 * energy["L3"]
    # Linearity.
    a = np.random.default_rng(1).random(shape)
    combo = pyr.decompose(2 * a + grating)
    for ba, bg, bc in zip(pyr.decompose(a), bands, combo, strict=True):
        np.testing.assert_allclose(bc, 2 * ba + bg, atol=1e-12)


def test_against_pyrtools():
    """The bands pyrtools' SteerablePyramidFreq(order=1) also defines must agree."""
    pt = pytest.importorskip("pyrtools")
    from scipy import fft as sfft

    image = np.random.default_rng(3).random((256, 192))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = pt.pyramids.SteerablePyramidFreq(image, height=3, order=1)
    pyr = SteerablePyramid(image.shape)
    bands = dict(zip(pyr.band_names, pyr.decompose(image), strict=True))

    def close(mine, theirs):
        return np.abs(mine - theirs).max() / np.abs(theirs).max()

    # pyrtools keeps 2 orientations with masks cos(θ - θk) (ours carry 1/√2 for 4 of them)
    # and lets amplitudes grow by 4 per level (ours keep the image's amplitude).
    for level in range(3):
        for b, angle in enumerate((0, 90)):
            mine = bands[f"H{level + 1}/{angle}"] * np.sqrt(2) * 4**level
            assert close(mine, ref.pyr_coeffs[(level, b)]) < 1e-4
    assert close(bands["L3"] * 4**3, ref.pyr_coeffs["residual_lowpass"]) < 1e-4
    # pyrtools' H0 residual, split by our angular masks, gives our four H0 bands.
    spec = sfft.rfft2(ref.pyr_coeffs["residual_highpass"])
    for k, angle in enumerate(ORIENTATIONS):
        mine = bands[f"H0/{angle:g}"]
        theirs = sfft.irfft2(spec * pyr._h0_angles[k], s=image.shape)
        assert close(mine, theirs) < 1e-4


def test_wrong_sizes_are_refused():
    with pytest.raises(ValueError, match="too small"):
        SteerablePyramid((15, 100))
    pyr = SteerablePyramid((64, 64))
    with pytest.raises(ValueError, match="pyramid was built for"):
        pyr.decompose(np.zeros((64, 65)))
    bands = pyr.decompose(np.zeros((64, 64)))
    with pytest.raises(ValueError, match="expected 17 bands"):
        pyr.collapse(bands[:-1])
    bands[5] = np.zeros((10, 10))
    with pytest.raises(ValueError, match="band H1/90 has shape"):
        pyr.collapse(bands)
