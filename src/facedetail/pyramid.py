"""The thesis's modified steerable pyramid (section 4.2.1, Figures 16-18).

The image is split into a high band H0 and a low band L0.  Unlike the classic
steerable pyramid, H0 is itself decomposed into four orientations (the
"high-band enhancement"); L0 is decomposed into ``levels`` levels of four
orientations, each level a factor two smaller than the one before, and the
lowest band L3 (for three levels).  The orientation filters are first
derivatives of a circular Gaussian steered to 0°, 90°, 30° and 120°, built in
the frequency domain as ``-i cos(θ - θ_k) / √2`` angular masks on
raised-cosine (log-frequency) radial masks, as in Simoncelli's steerable
pyramid.  Because the four angles form two orthogonal pairs,
``Σ_k cos²(θ - θ_k) / 2 = 1`` and the transform is a tight frame: collapsing
with the conjugate masks reconstructs the image exactly.

Two details make the reconstruction exact to float precision for every image
size:

* An odd (derivative) filter is imaginary in the Fourier domain, so it cannot
  carry the self-conjugate Nyquist row and column of an even-sized image
  (their real part is lost).  Those frequencies lie entirely in H0; they are
  routed, with a real unit mask, into the 0° band (Nyquist column) and the 90°
  band (Nyquist row).
* Down-sampling crops the spectrum to ``ceil(n / 2)`` samples per axis, which
  holds every frequency the low-pass mask lets through for odd and even sizes
  alike, and rescales it so that bands keep the image's amplitude.

Angles are measured from the column (x) axis towards the row (y) axis, i.e.
clockwise on screen, the convention of pyrtools' ``SteerablePyramidFreq``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from scipy import fft as sfft

__all__ = ["ORIENTATIONS", "SteerablePyramid"]

#: The thesis's orientations in degrees, in the thesis's order.
ORIENTATIONS: tuple[float, ...] = (0.0, 90.0, 30.0, 120.0)


def _freq_grid(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Radius and angle of the rfft2 frequency grid, Nyquist at radius 1."""
    h, w = shape
    fy = sfft.fftfreq(h) * 2.0
    fx = sfft.rfftfreq(w) * 2.0
    fy, fx = np.meshgrid(fy, fx, indexing="ij")
    return np.hypot(fx, fy), np.arctan2(fy, fx)


def _raised_cosine(radius: np.ndarray, upper: float) -> np.ndarray:
    """High-pass raised cosine in log2 frequency: 0 below ``upper - 1``, 1 above ``upper``."""
    with np.errstate(divide="ignore"):
        logr = np.log2(radius)
    x = np.clip(logr - upper, -1.0, 0.0)
    return np.cos(np.pi / 2.0 * x)


def _complement(mask: np.ndarray) -> np.ndarray:
    return np.sqrt(np.clip(1.0 - mask * mask, 0.0, 1.0))


def _angle_masks(angle: np.ndarray) -> list[np.ndarray]:
    return [(-1j) * np.cos(angle - np.deg2rad(theta)) / np.sqrt(2.0) for theta in ORIENTATIONS]


def _crop_shape(shape: tuple[int, int]) -> tuple[int, int]:
    return (shape[0] + 1) // 2, (shape[1] + 1) // 2


def _crop(spec: np.ndarray, shape: tuple[int, int], new: tuple[int, int]) -> np.ndarray:
    """Keep the low frequencies of an rfft2 spectrum for an image of size ``new``."""
    h2, w2 = new
    top = (h2 + 1) // 2
    bottom = h2 // 2
    rows = np.concatenate([spec[:top], spec[spec.shape[0] - bottom :]]) if bottom else spec[:top]
    out = rows[:, : w2 // 2 + 1]
    return out * (h2 * w2 / (shape[0] * shape[1]))


def _pad(spec: np.ndarray, small: tuple[int, int], shape: tuple[int, int]) -> np.ndarray:
    """Adjoint of :func:`_crop` up to the amplitude factor: zero-pad to ``shape``."""
    h2, w2 = small
    h, w = shape
    out = np.zeros((h, w // 2 + 1), dtype=spec.dtype)
    top = (h2 + 1) // 2
    bottom = h2 // 2
    out[:top, : spec.shape[1]] = spec[:top]
    if bottom:
        out[h - bottom :, : spec.shape[1]] = spec[top:]
    return out * (h * w / (h2 * w2))


_STEER = np.array([[np.cos(np.deg2rad(t)), np.sin(np.deg2rad(t))] for t in ORIENTATIONS])
"""Per orientation, (cos θ_k, sin θ_k): the weights of the steered sums of :meth:`collapse`."""


@numba.njit(cache=True, nogil=True)
def _steer_kernel(b0, b1, b2, b3, weights, cos_sum, sin_sum):  # pragma: no cover - compiled
    """Both steered sums of four bands in one pass (numpy makes a temporary per term)."""
    c0, c1, c2, c3 = weights[0, 0], weights[1, 0], weights[2, 0], weights[3, 0]
    s0, s1, s2, s3 = weights[0, 1], weights[1, 1], weights[2, 1], weights[3, 1]
    h, w = b0.shape
    for y in range(h):
        for x in range(w):
            v0, v1, v2, v3 = b0[y, x], b1[y, x], b2[y, x], b3[y, x]
            cos_sum[y, x] = c0 * v0 + c1 * v1 + c2 * v2 + c3 * v3
            sin_sum[y, x] = s0 * v0 + s1 * v1 + s2 * v2 + s3 * v3


def _add_sums(spec: np.ndarray, sums: np.ndarray, masks: tuple) -> None:
    """``spec += F(cos sum) mask_cos + F(sin sum) mask_sin`` of one level's steered sums."""
    for t in range(2):
        f = sfft.rfft2(sums[t])
        f *= masks[t]
        spec += f


def _add_steered(spec: np.ndarray, bands: list, masks: tuple, ftype: type) -> None:
    """``spec += Σ_k F(B_k) conj(mask_k)`` of one level's four bands, by two steered sums."""
    given = [(k, b) for k, b in enumerate(bands) if b is not None]
    if not given:
        return
    if len(given) == 4:
        arrays = [np.ascontiguousarray(b, dtype=ftype) for b in bands]
        sums = np.empty((2, *arrays[0].shape), ftype)
        _steer_kernel(*arrays, _STEER.astype(ftype), sums[0], sums[1])
        _add_sums(spec, sums, masks)
        return
    for t in range(2):
        steered = None
        for k, band in given:
            c = _STEER[k, t]
            if abs(c) < 1e-12:
                continue
            term = np.asarray(band, dtype=ftype) * ftype(c)
            if steered is None:
                steered = term
            else:
                steered += term
        if steered is not None:
            f = sfft.rfft2(steered)
            f *= masks[t]
            spec += f


def _add_nyquist(spec: np.ndarray, bands: list, nyquist: tuple, shape, ftype: type) -> None:
    """H0's Nyquist column and row (even sizes), whose masks are real: 1-D transforms."""
    column, row = nyquist
    h, w = shape
    if column is not None:
        sign = np.where(np.arange(w) % 2 == 0, 1.0, -1.0).astype(ftype)
        for band, m in zip(bands, column, strict=True):
            if band is not None and m.any():
                spec[:, -1] += sfft.fft(np.asarray(band, dtype=ftype) @ sign) * m
    if row is not None:
        sign = np.where(np.arange(h) % 2 == 0, 1.0, -1.0).astype(ftype)
        stop = -1 if w % 2 == 0 else None
        for band, m in zip(bands, row, strict=True):
            if band is not None and m.any():
                spec[h // 2, :stop] += sfft.rfft(sign @ np.asarray(band, dtype=ftype))[:stop] * m


@dataclass(frozen=True)
class _Level:
    shape: tuple[int, int]
    band_masks: tuple[np.ndarray, ...]  # complex, himask * angle mask
    low_mask: np.ndarray  # real


class SteerablePyramid:
    """Analysis/synthesis operator of the modified steerable pyramid for one image size.

    The masks depend only on the image size, so one instance serves every
    image of that size; build it once and reuse it.

    Parameters
    ----------
    shape : tuple of int
        ``(height, width)`` of the images to decompose; any size of at least
        ``2 ** (levels + 1)`` pixels per side, odd sizes included.
    levels : int, optional
        Number of band-pass levels below H0 (the thesis uses 3).

    Attributes
    ----------
    band_names : list of str
        ``"H0/0"``, ``"H0/90"``, ..., ``"H3/120"``, ``"L3"``: the thesis's
        naming (Figure 18), high bands first, the lowest band last.
    band_shapes : list of tuple of int
        The array shape of every band.
    band_scales : list of int
        The down-sampling factor of every band relative to the image.

    Examples
    --------
    >>> import numpy as np
    >>> image = np.random.default_rng(0).random((65, 80))
    >>> pyr = SteerablePyramid(image.shape)
    >>> bands = pyr.decompose(image)
    >>> len(bands), pyr.band_names[0], pyr.band_names[-1]
    (17, 'H0/0', 'L3')
    >>> bool(np.allclose(pyr.collapse(bands), image))
    True
    """

    def __init__(self, shape: tuple[int, int], levels: int = 3) -> None:
        shape = (int(shape[0]), int(shape[1]))
        if levels < 1:
            raise ValueError(f"levels must be at least 1, got {levels}")
        if min(shape) < 2 ** (levels + 1):
            raise ValueError(
                f"image of size {shape[0]}x{shape[1]} is too small for a {levels}-level "
                f"pyramid (needs at least {2 ** (levels + 1)} pixels per side)"
            )
        self.shape = shape
        self.levels = levels

        radius, angle = _freq_grid(shape)
        hi0 = _raised_cosine(radius, 0.0)
        self._lo0 = _complement(hi0)
        masks = _angle_masks(angle)
        h, w = shape
        # Nyquist row / column: self-conjugate, so real masks are needed there.
        if w % 2 == 0:
            for k, m in enumerate(masks):
                m[:, -1] = 1.0 if k == 0 else 0.0
        if h % 2 == 0:
            for k, m in enumerate(masks):
                m[h // 2, : (-1 if w % 2 == 0 else None)] = 1.0 if k == 1 else 0.0
        self._h0_angles = tuple(masks)
        self._h0_masks = tuple(hi0 * m for m in masks)

        self._levels: list[_Level] = []
        level_shape = shape
        for _ in range(levels):
            radius, angle = _freq_grid(level_shape)
            himask = _raised_cosine(radius, -1.0)
            self._levels.append(
                _Level(
                    shape=level_shape,
                    band_masks=tuple(himask * m for m in _angle_masks(angle)),
                    low_mask=_complement(himask),
                )
            )

            level_shape = _crop_shape(level_shape)
        self._lowest_shape = level_shape

        names, shapes, scales = [], [], []
        for theta in ORIENTATIONS:
            names.append(f"H0/{theta:g}")
            shapes.append(shape)
            scales.append(1)
        for j, level in enumerate(self._levels):
            for theta in ORIENTATIONS:
                names.append(f"H{j + 1}/{theta:g}")
                shapes.append(level.shape)
                scales.append(2**j)
        names.append(f"L{levels}")
        shapes.append(level_shape)
        scales.append(2**levels)
        self.band_names: list[str] = names
        self.band_shapes: list[tuple[int, int]] = shapes
        self.band_scales: list[int] = scales

    @property
    def n_bands(self) -> int:
        """Number of bands, the lowest included."""
        return len(self.band_names)

    def decompose(self, image: np.ndarray) -> list[np.ndarray]:
        """Split an image into its bands ("make-pyramid").

        Parameters
        ----------
        image : ndarray, shape (H, W)
            A real single-channel image of the pyramid's size.

        Returns
        -------
        list of ndarray
            The bands in the order of :attr:`band_names`, in the image's
            float precision (float32 stays float32, everything else float64).
        """
        image = np.asarray(image)
        if image.shape != self.shape:
            raise ValueError(
                f"image has shape {image.shape}, the pyramid was built for {self.shape}"
            )
        dtype = np.float32 if image.dtype == np.float32 else np.float64
        spec = sfft.rfft2(image.astype(np.float64, copy=False))
        bands = [
            sfft.irfft2(spec * m, s=self.shape).astype(dtype, copy=False) for m in self._h0_masks
        ]
        low = spec * self._lo0
        for j, level in enumerate(self._levels):
            bands.extend(
                sfft.irfft2(low * m, s=level.shape).astype(dtype, copy=False)
                for m in level.band_masks
            )
            nxt = self._levels[j + 1].shape if j + 1 < self.levels else self._lowest_shape
            low = _crop(low * level.low_mask, level.shape, nxt)
        bands.append(sfft.irfft2(low, s=self._lowest_shape).astype(dtype, copy=False))
        return bands

    def collapse(self, bands: list[np.ndarray | None]) -> np.ndarray:
        """Rebuild the image from its bands ("collapse-pyramid").

        The four orientation masks of a level are ``i h(r) cos(θ - θ_k) / √2``
        (conjugated), and ``cos(θ - θ_k) = cos θ cos θ_k + sin θ sin θ_k``: the
        sum of the four bands' spectra under their masks is the spectrum of
        ``Σ_k cos θ_k B_k`` under ``i h cos θ / √2`` plus that of ``Σ_k sin θ_k
        B_k`` under ``i h sin θ / √2``.  So a level costs two forward transforms
        of two steered sums instead of four, 10 transforms in all instead of 17
        (5 instead of 9 at full resolution, where the time goes).  The Nyquist
        row and column of H0, which carry real unit masks instead, are one 1-D
        transform each.  :meth:`_collapse_by_band` is the band-by-band
        definition; the tests hold the two equal.

        Parameters
        ----------
        bands : list of ndarray or None
            Bands in the order and shapes of :attr:`band_names` /
            :attr:`band_shapes`, e.g. from :meth:`decompose`, possibly edited;
            None stands for a band of zeros (and costs nothing).

        Returns
        -------
        ndarray, shape (H, W)
            The image, float64; float32 (computed in single precision) if every
            band given is float32.
        """
        ftype = self._check_bands(bands)
        return self._collapse(bands[:4], [bands[4 + 4 * j : 8 + 4 * j] for j in range(self.levels)],
                              bands[-1], ftype)  # fmt: skip

    def steered_sums(self, bands: list[np.ndarray]) -> list[np.ndarray]:
        """Every band-pass level's two steered sums ``Σ_k cos θ_k B_k`` and ``Σ_k sin θ_k B_k``.

        What :meth:`collapse` makes of a level's four bands before its Fourier
        transforms (see there).  The sums are linear in the bands and need the
        same weights at every pixel, so a masked blend or selection of the sums
        is the sums of the blended or selected bands: a synthesizer can keep the
        prototypes' sums and gather two planes a level instead of four.  H0 is
        left out: its Nyquist row and column take single bands.

        Parameters
        ----------
        bands : list of ndarray
            All bands, as :meth:`decompose` gives them.

        Returns
        -------
        list of ndarray, one per level H1, H2, ..., shape (2, h_j, w_j)
            The cos and sin sums, in the bands' float type.

        Example
        -------
        >>> import numpy as np
        >>> pyr = SteerablePyramid((32, 32), levels=2)
        >>> bands = pyr.decompose(np.random.default_rng(0).random((32, 32)))
        >>> image = pyr.collapse_steered(bands[:4], pyr.steered_sums(bands), bands[-1])
        >>> bool(np.allclose(image, pyr.collapse(bands)))
        True
        """
        if len(bands) != self.n_bands:
            raise ValueError(f"expected {self.n_bands} bands, got {len(bands)}")
        out = []
        for j in range(self.levels):
            four = bands[4 + 4 * j : 8 + 4 * j]
            ftype = np.float32 if all(b.dtype == np.float32 for b in four) else np.float64
            arrays = [np.ascontiguousarray(b, dtype=ftype) for b in four]
            sums = np.empty((2, *arrays[0].shape), ftype)
            _steer_kernel(*arrays, _STEER.astype(ftype), sums[0], sums[1])
            out.append(sums)
        return out

    def collapse_steered(
        self,
        h0: list[np.ndarray | None],
        sums: list[np.ndarray | None],
        low: np.ndarray | None,
    ) -> np.ndarray:
        """:meth:`collapse` from H0's four bands, every level's :meth:`steered_sums` and L.

        The same image as :meth:`collapse` of the bands whose sums these are
        (within float rounding: the sums are formed before the blend instead of
        after).  The transforms are the same; what a caller saves is making the
        sums, and gathering or blending two planes a level instead of four.

        Parameters
        ----------
        h0 : list of 4 ndarray or None
            The H0 bands (None: zeros).
        sums : list of ndarray (2, h_j, w_j) or None, one per level
        low : ndarray or None
            The lowest band.

        Returns
        -------
        ndarray, shape (H, W)
            float32 if every array given is float32, else float64.

        Example
        -------
        >>> import numpy as np
        >>> pyr = SteerablePyramid((32, 32), levels=2)
        >>> bands = pyr.decompose(np.random.default_rng(1).random((32, 32)))
        >>> detail = pyr.collapse_steered(bands[:4], pyr.steered_sums(bands), None)
        >>> bool(np.allclose(detail, pyr.collapse([*bands[:-1], None])))
        True
        """
        if len(h0) != 4 or len(sums) != self.levels:
            raise ValueError(f"expected 4 H0 bands and {self.levels} levels of sums")
        for j, pair in enumerate(sums):
            if pair is not None and pair.shape != (2, *self._levels[j].shape):
                raise ValueError(f"sums of H{j + 1} have shape {pair.shape}")
        given = [a for a in (*h0, *sums, low) if a is not None]
        ftype = np.float32 if given and all(a.dtype == np.float32 for a in given) else np.float64
        self._check_bands([*h0, *([None] * (4 * self.levels)), low])
        return self._collapse(h0, sums, low, ftype)

    def _collapse(self, h0: list, levels_in: list, low_band, ftype: type) -> np.ndarray:
        """:meth:`collapse`; a level is four bands (a list) or its steered sums (an array)."""
        single = ftype == np.float32
        steered, lo0, nyquist, levels = self._steered(single)
        lowest = self._lowest_shape
        low = (
            sfft.rfft2(np.asarray(low_band, dtype=ftype))
            if low_band is not None
            else np.zeros((lowest[0], lowest[1] // 2 + 1), np.complex64 if single else complex)
        )
        for j in range(self.levels - 1, -1, -1):
            shape = self._levels[j].shape
            masks, low_mask = levels[j]
            small = self._levels[j + 1].shape if j + 1 < self.levels else lowest
            acc = _pad(low, small, shape)
            acc *= low_mask
            level = levels_in[j]
            if isinstance(level, np.ndarray):
                _add_sums(acc, np.asarray(level, dtype=ftype), masks)
            elif level is not None:
                _add_steered(acc, level, masks, ftype)
            low = acc
        spec = low * lo0
        _add_steered(spec, h0, steered, ftype)
        _add_nyquist(spec, h0, nyquist, self.shape, ftype)
        return sfft.irfft2(spec, s=self.shape).astype(ftype, copy=False)

    def _check_bands(self, bands: list[np.ndarray | None]) -> type:
        """The float type of a collapse of ``bands`` (ValueError for a wrong count or shape)."""
        if len(bands) != self.n_bands:
            raise ValueError(f"expected {self.n_bands} bands, got {len(bands)}")
        for name, band, shape in zip(self.band_names, bands, self.band_shapes, strict=True):
            if band is not None and band.shape != shape:
                raise ValueError(f"band {name} has shape {band.shape}, expected {shape}")
        given = [b for b in bands if b is not None]
        single = bool(given) and all(b.dtype == np.float32 for b in given)
        return np.float32 if single else np.float64

    def _collapse_by_band(self, bands: list[np.ndarray | None]) -> np.ndarray:
        """:meth:`collapse` by the definition: every band's spectrum under its own conjugate
        mask (17 transforms; for the tests)."""
        ftype = self._check_bands(bands)
        single = ftype == np.float32
        h0_conj, lo0, levels = self._conj(single)

        def spectrum(band: np.ndarray) -> np.ndarray:
            return sfft.rfft2(np.asarray(band, dtype=ftype))

        lowest = self._lowest_shape
        low = (
            spectrum(bands[-1])
            if bands[-1] is not None
            else np.zeros((lowest[0], lowest[1] // 2 + 1), np.complex64 if single else complex)
        )
        offset = 4 + 4 * self.levels
        for j in range(self.levels - 1, -1, -1):
            shape = self._levels[j].shape
            conj_masks, low_mask = levels[j]
            small = self._levels[j + 1].shape if j + 1 < self.levels else lowest
            acc = _pad(low, small, shape) * low_mask
            offset -= 4
            for m, band in zip(conj_masks, bands[offset : offset + 4], strict=True):
                if band is not None:
                    acc += spectrum(band) * m
            low = acc
        spec = low * lo0
        for m, band in zip(h0_conj, bands[:4], strict=True):
            if band is not None:
                spec += spectrum(band) * m
        return sfft.irfft2(spec, s=self.shape).astype(ftype, copy=False)

    def _steered(self, single: bool):
        """The steered synthesis masks (cos, sin) of H0 and every level, H0's Nyquist lines'
        masks, and the low masks, double or single precision (cached)."""
        key = "_steered32" if single else "_steered64"
        if not hasattr(self, key):
            ctype = np.complex64 if single else np.complex128
            rtype = np.float32 if single else np.float64

            def pair(shape, radial, nyquist):
                _, angle = _freq_grid(shape)
                out = []
                for trig in (np.cos, np.sin):
                    m = 1j * radial * trig(angle) / np.sqrt(2.0)
                    if nyquist:
                        m[:, -1] = 0.0 if shape[1] % 2 == 0 else m[:, -1]
                        if shape[0] % 2 == 0:
                            m[shape[0] // 2] = 0.0
                    out.append(m.astype(ctype))
                return tuple(out)

            radius, _ = _freq_grid(self.shape)
            hi0 = _raised_cosine(radius, 0.0)
            h, w = self.shape
            conj = [np.conj(m) for m in self._h0_masks]
            # The Nyquist column (w even) and row (h even, the column's corner excluded).
            column = [c[:, -1].real.astype(rtype) for c in conj] if w % 2 == 0 else None
            stop = -1 if w % 2 == 0 else None
            row = [c[h // 2, :stop].real.astype(rtype) for c in conj] if h % 2 == 0 else None
            value = (
                pair(self.shape, hi0, True),
                self._lo0.astype(rtype),
                (column, row),
                [
                    (pair(lv.shape, _raised_cosine(_freq_grid(lv.shape)[0], -1.0), False),
                     lv.low_mask.astype(rtype))
                    for lv in self._levels
                ],
            )  # fmt: skip
            setattr(self, key, value)
        return getattr(self, key)

    def _conj(self, single: bool):
        """Conjugate synthesis masks, double or single precision (cached)."""
        key = "_conj32" if single else "_conj64"
        if not hasattr(self, key):
            cast = (lambda m: m.astype(np.complex64)) if single else (lambda m: m)
            real = (lambda m: m.astype(np.float32)) if single else (lambda m: m)
            value = (
                tuple(cast(np.conj(m)) for m in self._h0_masks),
                real(self._lo0),
                [
                    (tuple(cast(np.conj(m)) for m in lv.band_masks), real(lv.low_mask))
                    for lv in self._levels
                ],
            )
            setattr(self, key, value)
        return getattr(self, key)
