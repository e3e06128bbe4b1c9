"""The test oracle: synthesized bands by the definition, in plain numpy (private).

:meth:`~facedetail.synthesis.Synthesizer.canvas` computes the same bands with
precomputed sparse masks, compiled gathers and pre-collapsed regions; the
tests hold the two equal.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .synthesizer import Selection, Synthesizer

__all__: list[str] = []


def synthesize_bands_reference(synth: Synthesizer, selection: Selection) -> list[np.ndarray]:
    """The synthesized bands by the definition, region by region, in plain numpy.

    Every band f is ``Σ_R M_R^f ⊙ X_R^f`` with ``M_R^f`` the region's feathered
    mask at the band's resolution and ``X_R^f`` the region's band: the
    weighted average of the prototypes' bands (blend, and always for L3), or
    per tile the chosen prototype's band (cross-faded where ``fade > 0``).

    Returns
    -------
    list of ndarray
        Bands in the pyramid's order (collapse them for the image).
    """
    pyr = synth.pyramid
    w = selection.weights
    out = []
    for f, shape in enumerate(pyr.band_shapes):
        grid = synth.grids[shape]
        stack = synth.stacks[f].astype(np.float64)
        band = np.zeros(shape)
        for r in range(synth.n_regions):
            mask = grid.dense[r].astype(np.float64)
            if f == pyr.n_bands - 1 or selection.modes[r] in ("blend", "matched"):
                x = np.tensordot(w[r], stack, axes=1)
            else:
                rows, cols = grid.tile_row[:, None], grid.tile_col[None, :]
                q = selection.group_of_band[f]
                a = selection.first[q, r][rows, cols]
                b = selection.second[q, r][rows, cols]
                t = selection.fade[q, r][rows, cols].astype(np.float64)
                xa = np.take_along_axis(stack, a[None], 0)[0]
                xb = np.take_along_axis(stack, b[None], 0)[0]
                x = np.where(t > 0, (1 - t) * xa + t * xb, xa)
            band += mask * x
        out.append(band)
    if "matched" in selection.modes:
        out = synth.match_sigma(out, selection)
    return out
