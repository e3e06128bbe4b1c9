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
    out = []
    for f, shape in enumerate(pyr.band_shapes):
        lowest = f == pyr.n_bands - 1
        stack = synth.stacks[f]
        out.append(
            _regions(
                synth, selection, stack, shape, selection.group_of_band[0 if lowest else f], lowest
            )
        )
    if "matched" in selection.modes:
        out = synth.match_sigma(out, selection)
    return out


def _regions(synth, selection, stack, shape, q, blend_all):
    """``Σ_R M_R ⊙ X_R`` of one stack (n, h, w) at one resolution, by the definition."""
    grid = synth.grids[shape]
    w = selection.weights
    stack = stack.astype(np.float64)
    band = np.zeros(shape)
    for r in range(synth.n_regions):
        mask = grid.dense[r].astype(np.float64)
        if blend_all or selection.modes[r] in ("blend", "matched"):
            x = np.tensordot(w[r], stack, axes=1)
        else:
            rows, cols = grid.tile_row[:, None], grid.tile_col[None, :]
            a = selection.first[q, r][rows, cols]
            b = selection.second[q, r][rows, cols]
            t = selection.fade[q, r][rows, cols].astype(np.float64)
            xa = np.take_along_axis(stack, a[None], 0)[0]
            xb = np.take_along_axis(stack, b[None], 0)[0]
            x = np.where(t > 0, (1 - t) * xa + t * xb, xa)
        band += mask * x
    return band


def synthesize_colour_reference(synth: Synthesizer, selection: Selection) -> np.ndarray:
    """``colour="select"``'s Cr and Cb (2, H, W) by the definition: every region's blend of
    the chroma's L3 band, collapsed, plus every region's chosen colour detail."""
    pyr = synth.pyramid
    low, detail = synth._arrays.colour_split(synth.model)
    none = [None] * (pyr.n_bands - 1)
    canvas = synth.model.canvas_shape
    out = []
    for c in range(2):
        blended = _regions(synth, selection, low[c], pyr.band_shapes[-1], 0, True)
        chosen = _regions(synth, selection, detail[c], canvas, 0, False)
        out.append(pyr.collapse([*none, blended]) + chosen)
    return np.stack(out)
