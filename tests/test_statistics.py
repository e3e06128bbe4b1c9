import numpy as np

from facedetail.pyramid import SteerablePyramid
from facedetail.statistics import band_tile_windows, tile_sigma


def test_sigma_equals_numpy_std_per_tile():
    band = np.random.default_rng(0).normal(size=(128, 96))
    sigma = tile_sigma([band], (128, 96), 8)[0]
    assert sigma.shape == (8, 8)
    np.testing.assert_allclose(sigma[3, 5], band[48:64, 60:72].std(), rtol=1e-5)


def test_coarse_bands_get_windows_of_at_least_two_pixels():
    rows, cols = band_tile_windows((100, 100), (13, 13), 64)
    assert np.all(rows[:, 1] - rows[:, 0] >= 2) and np.all(cols[:, 1] - cols[:, 0] >= 2)
    assert rows.min() >= 0 and rows.max() <= 13


def test_sigma_of_every_pyramid_band_is_finite_and_follows_texture():
    rng = np.random.default_rng(1)
    image = rng.normal(0, 0.01, (160, 160))
    image[:, 80:] += rng.normal(0, 0.2, (160, 80))  # rough right half
    pyr = SteerablePyramid(image.shape)
    bands = pyr.decompose(image)[:-1]
    sigma = tile_sigma(bands, image.shape, 16)
    assert sigma.shape == (16, 16, 16) and np.isfinite(sigma).all()
    assert np.all(sigma[:4, :, 10:].mean(axis=(1, 2)) > 5 * sigma[:4, :, :6].mean(axis=(1, 2)))
