"""The synthesis modes, in one table.

A mode is three rules: whether it solves one weight vector for the whole
face (eq 12 on all control points) or one per region, what it does to the
solved weights before using them, and how each region's high bands are made
(:data:`RegionKind`).  :class:`~facedetail.synthesis.Synthesizer` reads every
one of them from :data:`MODE_TABLE`; adding a mode is one entry here (and its
rule, if no existing one fits).

Example
-------
>>> from facedetail.synthesis.modes import MODES, spec
>>> MODES[:3]
('enhance', 'stats', 'auto')
>>> spec("nearest").whole_face
True
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from ..errors import InputError

__all__ = ["MODES", "MODE_TABLE", "Mode", "ModeSpec", "RegionKind", "spec"]

Mode = Literal["enhance", "stats", "auto", "matched", "regional_blend", "blend", "nearest"]
"""A synthesis mode (the names of :data:`MODE_TABLE`, in its order)."""

RegionKind = Literal["blend", "enhance", "stats", "matched"]
"""How one region's high bands are made: blended like L3 (eq 9), taken from the
region's largest-weight prototype (4.2.4), chosen per tile by σ (eq 10-11), or
blended and then scaled to eq 10's σ."""

RegionRule = Callable[[np.ndarray, float], list[str]]
"""``rule(weights (R, n), auto_threshold) -> RegionKind of every region``."""


def _every(kind: RegionKind) -> RegionRule:
    """The rule that gives every region the same kind."""

    def rule(weights: np.ndarray, auto_threshold: float) -> list[str]:
        return [kind] * len(weights)

    rule.__name__ = kind
    return rule


def _auto(weights: np.ndarray, auto_threshold: float) -> list[str]:
    """``enhance`` where one prototype dominates (largest weight >= threshold), else ``stats``.

    The thesis's rule of thumb (4.2.4): a dominant prototype's own detail is
    right for the region; spread weights ask for detail of the blend's level.
    """
    top = weights.max(axis=1)
    return ["enhance" if top[r] >= auto_threshold else "stats" for r in range(len(weights))]


def _as_solved(weights: np.ndarray) -> np.ndarray:
    return weights


def _one_hot(weights: np.ndarray) -> np.ndarray:
    """Weight 1 on every row's largest-weight prototype."""
    onehot = np.zeros_like(weights)
    onehot[np.arange(len(weights)), weights.argmax(axis=1)] = 1.0
    return onehot


@dataclass(frozen=True)
class ModeSpec:
    """One synthesis mode.

    Attributes
    ----------
    name : str
    whole_face : bool
        One weight vector from all control points, for every region.
    weights : callable
        ``(R, n) -> (R, n)``: the weights the mode uses, from the solved ones.
    regions : callable
        ``(weights, auto_threshold) -> list of RegionKind``: how every
        region's high bands are made.
    description : str
    """

    name: str
    whole_face: bool
    weights: Callable[[np.ndarray], np.ndarray]
    regions: RegionRule
    description: str


MODE_TABLE: tuple[ModeSpec, ...] = (
    ModeSpec(
        "enhance",
        False,
        _as_solved,
        _every("enhance"),
        "high bands of each region from its largest-weight prototype (4.2.4)",
    ),
    ModeSpec(
        "stats",
        False,
        _as_solved,
        _every("stats"),
        "high bands per tile from the prototype whose sigma is closest to the blend's (eq 10-11)",
    ),
    ModeSpec(
        "auto",
        False,
        _as_solved,
        _auto,
        "enhance where one prototype dominates a region, stats where the weights are spread",
    ),
    ModeSpec(
        "matched",
        False,
        _as_solved,
        _every("matched"),
        "regional blend, every tile of every high band scaled to eq 10's sigma (ours)",
    ),
    ModeSpec(
        "regional_blend",
        False,
        _as_solved,
        _every("blend"),
        "every band blended with the per-region weights (eq 9)",
    ),
    ModeSpec(
        "blend",
        True,
        _as_solved,
        _every("blend"),
        "every band blended with one weight vector for the whole face (classic blend shape)",
    ),
    ModeSpec(
        "nearest",
        True,
        _one_hot,
        _every("enhance"),
        "the whole face's largest-weight prototype, every band (a baseline)",
    ),
)

MODES: tuple[str, ...] = tuple(m.name for m in MODE_TABLE)
"""Names of the synthesis modes, in :data:`MODE_TABLE`'s order."""

_BY_NAME = {m.name: m for m in MODE_TABLE}
if MODES != get_args(Mode):  # pragma: no cover - a table edit without the Literal's
    raise ImportError(f"Mode {get_args(Mode)} does not list the table's modes {MODES}")


def spec(mode: str) -> ModeSpec:
    """The table entry of a mode.

    Raises
    ------
    InputError
        For a name that is not in :data:`MODES`.

    Example
    -------
    >>> spec("auto").whole_face
    False
    """
    try:
        return _BY_NAME[mode]
    except (KeyError, TypeError):
        raise InputError(f"mode must be one of {', '.join(MODES)}, got {mode!r}") from None
