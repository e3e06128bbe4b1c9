"""Online synthesis (thesis 4.2.2-4.3): a face from new control points.

Given target control points, each region R gets blending weights by eq 12
(least squares on the region's control points, on the simplex:
:mod:`.weights`).  The image is then built in the pyramid domain, in the
reference geometry:

* the lowest band L3 and the colour (Cr, Cb, kept at half resolution like
  the 4:2:0 video they come from) are blended per region with the weights
  (eq 9);
* each high band is, per region, made according to the mode; the modes and
  their rules are one table, :data:`.modes.MODE_TABLE`:

  ``blend``/``regional_blend``
      blended like L3 (classic blend shape; ``blend`` uses one weight vector
      for the whole face, ``regional_blend`` the per-region weights);
  ``enhance``
      taken from the region's largest-weight prototype (4.2.4);
  ``stats``
      per tile k, taken from the prototype whose σ(P_i^f, k) is closest to
      Σ_i w_i σ(P_i^f, k) (eq 10-11);
  ``auto``
      ``enhance`` in regions where one prototype dominates (largest weight
      at least ``auto_threshold``), ``stats`` where the weights are spread
      (the thesis's rule of thumb, 4.2.4);
  ``matched`` (ours)
      blended like ``regional_blend``, then every tile of every high band
      scaled to eq 10's target Σ (see :meth:`Synthesizer.match_sigma`);
  ``nearest``
      every band of the whole face from the largest-weight prototype of the
      whole-face weights (a baseline).

Regions are joined by feathered masks applied band by band at each band's
resolution (:mod:`._masks`).  Within a region a ``stats`` band switches
prototype at tile borders (nearest tile).  The bands are collapsed, the face
(feathered by the face mask) laid over the aligned neutral, and the canvas
warped once (bicubic) from the reference geometry to the target geometry and
pasted into the neutral frame: the result shows the expression in the
neutral's head position.

Two implementations compute the same image: the plain numpy oracle
(``_reference.synthesize_bands_reference``, region by region) and
:meth:`Synthesizer.canvas` (precomputed sparse masks, the compiled loops of
:mod:`._kernels`, high bands of ``enhance`` regions pre-collapsed per region
and prototype); the tests hold them equal.

Example
-------
>>> from facedetail.synthesis import MODES, Synthesizer
>>> "auto" in MODES
True
"""

from __future__ import annotations

from ..errors import ClampWarning
from ._kernels import start_warm_up
from .modes import MODES, Mode
from .synthesizer import (
    Colour,
    MouthInterior,
    Selection,
    SpanCheck,
    SynthesisSettings,
    Synthesizer,
    Warp,
    check_span,
)
from .weights import simplex_least_squares

__all__ = [
    "MODES",
    "ClampWarning",
    "Colour",
    "Mode",
    "MouthInterior",
    "Selection",
    "SpanCheck",
    "SynthesisSettings",
    "Synthesizer",
    "Warp",
    "check_span",
    "simplex_least_squares",
    "start_warm_up",
]
