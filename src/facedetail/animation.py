"""Animation stage (thesis 4.4, 5.4): weights over time, steady texture, retargeting.

An animation is made in two steps.  :func:`plan` does what must see the whole
clip in order: the targets, the weights of all frames solved together per
region (eq 13-15, :func:`facedetail.synthesis.weights.solve_temporal`), the
high-band choices, their holds and fades, and the span check of every frame.
It returns a :class:`Plan`, a small picklable value.  :func:`render` makes
frame t from the plan alone, in any order and in any process that has a
:class:`~facedetail.synthesis.Synthesizer` of the same model and settings.
:func:`animate` is both, frame after frame.

Texture must not flicker (5.4): a choice of high-band prototype (per region
for ``enhance``, per region and tile for ``stats``) is held for at least
``hold`` frames, and a change is cross-faded over ``fade`` frames.

Retargeting drives the actor with another person: the driver's control-point
motion relative to the driver's own neutral frame (head pose removed by the
stable points, rotated and scaled by the similarity between the two neutral
faces) is added to the actor's neutral points.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

import numba
import numpy as np

from .alignment import apply_affine, fit_similarity
from .errors import ClampWarning, InputError
from .landmarks import PointScheme
from .synthesis import Mode, Selection, SpanCheck, SynthesisSettings, Synthesizer, check_span
from .synthesis.weights import clip_weights

__all__ = [
    "MAX_FRAMES_HELD",
    "MAX_LAMBDA",
    "AnimationSettings",
    "Plan",
    "animate",
    "hold_choices",
    "plan",
    "render",
    "retarget",
    "temporal_weights",
]

MAX_LAMBDA = 1e6
"""Largest λ: at 1e6 a weight jump of 1 costs as much as a miss of 1000 px on every
point, so the weights are already constant over the clip; larger values only worsen
the QP's conditioning."""

MAX_FRAMES_HELD = 1000
"""Largest ``hold`` and ``fade`` (frames): beyond half a minute a choice is simply never
changed, which ``hold`` = the clip's length already says."""

Progress = Callable[[Iterable, str], Iterable]


def _whole(value: object) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


@dataclass(frozen=True)
class AnimationSettings:
    """How an animation smooths its weights and holds its texture choices.

    Attributes
    ----------
    lam : float
        λ of eq 13: temporal smoothness of the weights (0 = every frame on
        its own), in [0, :data:`MAX_LAMBDA`].
    hold : int
        Minimum number of frames a high-band choice is kept (1 = no hold).
    fade : int
        Frames over which a change of choice is cross-faded (0 = cut; at most ``hold``
        is used).

    Example
    -------
    >>> AnimationSettings(lam=0.5).validate().hold
    4
    """

    lam: float = 1.0
    hold: int = 4
    fade: int = 4

    def validate(self) -> AnimationSettings:
        """Raise :class:`~facedetail.errors.InputError` naming the first bad value.

        Returns
        -------
        AnimationSettings
            ``self``, for chaining.
        """
        lam = self.lam
        if not (
            isinstance(lam, int | float | np.floating | np.integer)
            and not isinstance(lam, bool)
            and math.isfinite(lam)
            and 0 <= lam <= MAX_LAMBDA
        ):
            raise InputError(f"--lambda must be a number from 0 to {MAX_LAMBDA:g}, got {lam!r}")
        if not (_whole(self.hold) and 1 <= self.hold <= MAX_FRAMES_HELD):
            raise InputError(
                f"--hold must be a whole number of frames from 1 to {MAX_FRAMES_HELD}, "
                f"got {self.hold!r}"
            )
        if not (_whole(self.fade) and 0 <= self.fade <= MAX_FRAMES_HELD):
            raise InputError(
                f"--fade must be a whole number of frames from 0 to {MAX_FRAMES_HELD}, "
                f"got {self.fade!r}"
            )
        return self


@dataclass(frozen=True, eq=False)  # arrays: compare the fields, not the plans
class Plan:
    """Everything :func:`render` needs to make any frame of an animation.

    A plain value (numpy arrays, strings, frozen settings; no model, no
    synthesizer): it pickles, and any process holding a
    :class:`~facedetail.synthesis.Synthesizer` of the same model and
    :attr:`synthesis` settings renders from it.

    Attributes
    ----------
    mode : str
        The synthesis mode.
    synthesis : SynthesisSettings
        The settings of the synthesizer the plan was made with.
    animation : AnimationSettings
    model_shape : tuple of int
        ``(prototypes, regions, canvas height, canvas width)`` of the model.
    targets : ndarray, shape (T, n_extended, 2)
        Target points of every frame, canvas coordinates.
    weights : ndarray, shape (T, R, n)
        The weights every frame uses (after the mode's weights rule).
    region_modes : ndarray of str, shape (T, R)
        How every region's high bands are made, per frame.
    group_of_band : ndarray of int, shape (F,)
    grid : int
        The tile grid's side G.
    support : ndarray of int, shape (U,)
        The units the plan keeps one by one: every region's tiles in its mask's
        support, as ``region * G * G + tile`` (:attr:`Synthesizer.support`).
    held : ndarray of int, shape (T, Q, R + U)
        The held choices (the smallest integer type that holds the prototype
        count): first every region's choice outside its support (the same on
        all those tiles, the region's top weight), then the ``support`` units'.
        :meth:`tiles` spreads a frame's units back onto the (Q, R, G, G) tiles;
        held apart, a tile outside the support would hold exactly what its
        region's column holds.  What a frame fades from, and how far, follows
        from the frames before (:meth:`units`), so it is not kept.  On
        man-mouth that is 6,569 bytes a frame (24 regions, 6,545 tiles of
        theirs) instead of 3 × 98,304.
    fade_frames : int
        Frames of a cross-fade (``min(fade, hold)``).
    residual : ndarray, shape (T, R)
        RMS miss (px) of every frame's blend of its control points.
    clamped : ndarray of bool, shape (T, R)
        Where the target lies outside what the prototypes span (the weights
        were clamped to the simplex).
    """

    mode: str
    synthesis: SynthesisSettings
    animation: AnimationSettings
    model_shape: tuple[int, int, int, int]
    targets: np.ndarray
    weights: np.ndarray
    region_modes: np.ndarray
    group_of_band: np.ndarray
    grid: int
    support: np.ndarray
    held: np.ndarray
    fade_frames: int
    residual: np.ndarray
    clamped: np.ndarray

    @property
    def n_frames(self) -> int:
        return len(self.targets)

    def tiles(self, units: np.ndarray, dtype: type | np.dtype | None = None) -> np.ndarray:
        """One frame's units (Q, R + U), as :attr:`held` keeps them, on every tile (Q, R, G, G).

        Example
        -------
        >>> second = p.tiles(p.held[0], np.int32)  # doctest: +SKIP
        """
        n_regions = self.model_shape[1]
        out = np.empty((len(units), n_regions, self.grid * self.grid), dtype or units.dtype)
        out[:] = units[:, :n_regions, None]
        out.reshape(len(units), -1)[:, self.support] = units[:, n_regions:]
        return out.reshape(len(units), n_regions, self.grid, self.grid)

    def units(self, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frame ``t``'s choice faded from, held choice and fade step at every unit (Q, R + U).

        A change of a held choice starts its cross-fade, and two changes of a
        unit are at least ``hold >= fade_frames`` frames apart: the last change
        in the ``fade_frames`` frames up to ``t`` names what the unit fades
        from and how far it is, as :func:`hold_choices` gives them (step ``k +
        1`` at ``k`` frames after the change, 0 = not fading).

        Example
        -------
        >>> first, second, step = p.units(12)  # doctest: +SKIP
        """
        second = self.held[t]
        first = second.copy()
        step = np.zeros(second.shape, np.min_scalar_type(self.fade_frames))
        open_ = np.ones(second.shape, np.bool_)
        for k in range(min(self.fade_frames, t)):
            changed = open_ & (self.held[t - k] != self.held[t - k - 1])
            first[changed] = self.held[t - k - 1][changed]
            step[changed] = k + 1
            open_ &= ~changed
        return first, second, step

    def selection(self, t: int) -> Selection:
        """Frame ``t``'s selection, as :meth:`Synthesizer.canvas` takes it."""
        first, second, step = self.units(t)
        alpha = np.where(step > 0, step / (self.fade_frames + 1), 0.0).astype(np.float32)
        return Selection(
            self.weights[t],
            self.region_modes[t].tolist(),
            self.group_of_band,
            self.tiles(first, np.int32),
            self.tiles(second, np.int32),
            self.tiles(alpha),  # float32, as hold_choices gives it
            self.residual[t],
        )


def _model_shape(synth: Synthesizer) -> tuple[int, int, int, int]:
    m = synth.model
    return (m.n_prototypes, m.n_regions, *m.canvas_shape)


def temporal_weights(
    synth: Synthesizer,
    targets: np.ndarray,
    lam: float = AnimationSettings.lam,
    whole_face: bool = False,
    progress: Progress | None = None,
) -> np.ndarray:
    """Weights of every region in every frame (eq 13-15).

    Parameters
    ----------
    synth : Synthesizer
    targets : ndarray, shape (T, n_extended, 2)
        Target points of every frame, canvas coordinates.
    lam : float
        λ of eq 13 (0 = every frame on its own).
    whole_face : bool
        One weight vector for the whole face (classic blend shape).
    progress : callable, optional

    Returns
    -------
    ndarray, shape (T, R, n)

    Example
    -------
    >>> w = temporal_weights(synth, targets, 1.0)  # doctest: +SKIP
    """
    return _temporal_weights(synth, targets, lam, whole_face, progress)[0]


def _temporal_weights(
    synth: Synthesizer,
    targets: np.ndarray,
    lam: float,
    whole_face: bool,
    progress: Progress | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Weights (T, R, n) and RMS misses (T, R) of every region in every frame."""
    sets = synth.weight_sets(whole_face)
    w, miss = clip_weights(
        synth.model.canvas_points, sets, targets, lam, progress, point_weights=synth.point_weights
    )
    if whole_face:
        return np.repeat(w, synth.n_regions, axis=1), np.repeat(miss, synth.n_regions, axis=1)
    return w, miss


def _span(
    synth: Synthesizer, targets: np.ndarray, miss: np.ndarray, lam: float, whole_face: bool
) -> SpanCheck:
    """Which frames' regions lie outside the prototypes' span.

    With λ > 0 a blend also misses its targets because it is smooth; the
    simplex clamps only what eq 12 frame by frame cannot reach.  A frame's
    own eq 12 miss is at most its smoothed one, so only the (frame, region)
    pairs that the smoothed miss flags are solved again on their own.
    """
    span = check_span(miss, targets)
    if lam == 0 or not span.clamped.any():
        return span
    own = miss.copy()
    for t in np.flatnonzero(span.clamped.any(axis=1)):
        own[t] = synth.weights(targets[t], whole_face)[1]
    return check_span(own, targets)


def plan(
    synth: Synthesizer,
    points: np.ndarray,
    mode: Mode = "auto",
    settings: AnimationSettings | None = None,
    progress: Progress | None = None,
    rendered: range | None = None,
) -> Plan:
    """The sequential part of an animation: weights over time, held choices, fades.

    Warns one :class:`~facedetail.errors.ClampWarning` saying how many frames
    and which regions lie outside what the prototypes span (of ``rendered``).

    Parameters
    ----------
    synth : Synthesizer
    points : ndarray, shape (T, n_points, 2)
        The actor's target control points per frame (frame coordinates, no NaN).
    mode : str
        A synthesis mode (:data:`facedetail.synthesis.MODES`).
    settings : AnimationSettings, optional
        By default ``AnimationSettings()``.
    progress : callable, optional
        Wraps the weight solve.
    rendered : range, optional
        The frames that will be rendered (default: all), which the warning
        counts.  The plan covers every frame all the same, so that a part
        renders as it does in the whole.

    Returns
    -------
    Plan

    Example
    -------
    >>> p = plan(synth, points, "auto", AnimationSettings(lam=1.0))  # doctest: +SKIP
    >>> frame = render(synth, p, 0)  # doctest: +SKIP
    """
    settings = (settings or AnimationSettings()).validate()
    whole_face = synth.whole_face(mode)
    if len(points) == 0:
        raise InputError("no frames to animate")
    if rendered is not None and not (0 <= rendered.start and rendered.stop <= len(points)):
        raise ValueError(f"rendered frames {rendered} are not within the {len(points)} frames")
    targets = synth.canvas_points(points)
    weights, miss = _temporal_weights(synth, targets, settings.lam, whole_face, progress)
    span = _span(synth, targets, miss, settings.lam, whole_face)
    told = span if rendered is None else span.part(rendered)
    if told.clamped.any():
        warnings.warn(told.message(), ClampWarning, stacklevel=2)
    used = np.stack([synth.mode_weights(w, mode) for w in weights])
    index = np.min_scalar_type(synth.model.n_prototypes - 1)
    support = _support(synth)
    raw, region_modes = _choices(synth, used, mode, index, support)
    _hold_in_place(raw, settings.hold)  # only the held choices are kept (Plan.units)
    return Plan(
        mode=mode,
        synthesis=synth.settings,
        animation=settings,
        model_shape=_model_shape(synth),
        targets=targets,
        weights=used,
        region_modes=region_modes,
        group_of_band=synth.group_of_band,
        grid=synth.model.config.grid,
        support=support,
        held=raw,
        fade_frames=min(settings.fade, settings.hold),
        residual=miss,
        clamped=span.clamped,
    )


def _support(synth: Synthesizer) -> np.ndarray:
    """:attr:`Plan.support`: every region's tiles in its support, as ``region * G * G + tile``."""
    cells = synth.model.config.grid**2
    tiles = [r * cells + np.asarray(t, np.int64) for r, t in enumerate(synth.support)]
    return np.concatenate(tiles)


def _choices(
    synth: Synthesizer, weights: np.ndarray, mode: Mode, index: np.dtype, support: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Every frame's region kinds (T, R) and first choices (T, Q, R + U) as ``index``.

    :meth:`~facedetail.synthesis.Synthesizer.choices` of each frame, in frame
    threads (the frames are independent; their order is kept), written straight
    into the plan's one-byte array at its units (:attr:`Plan.held`): a region's
    tiles outside its support all take the region's top weight, so one of them
    stands for all.  1008 frames of man-mouth took 2.4 s and 1.2 GB as a list
    of selections, 0.8 s and 0.1 GB as every tile, and 7 MB so.
    """
    from .io import map_frames

    n_regions, cells = synth.n_regions, synth.model.config.grid**2
    n_groups = int(synth.group_of_band.max()) + 1
    inside = np.zeros(n_regions * cells, np.bool_)
    inside[support] = True
    # A tile outside each region's support (any tile where the support is all of them:
    # every tile is then a support unit, and the region's column is never spread).
    outside = np.array([int(np.argmin(row)) for row in inside.reshape(n_regions, cells)])
    columns = np.concatenate([np.arange(n_regions) * cells + outside, support])
    raw = np.empty((len(weights), n_groups, len(columns)), index)
    kinds = []
    made = map_frames(lambda w: synth.choices(w, mode), weights)
    try:
        for t, (modes, first) in enumerate(made):
            raw[t] = first.reshape(n_groups, -1)[:, columns]
            kinds.append(modes)
    finally:  # a failed frame: the other threads stop here
        made.close()
    return raw, np.array(kinds)


def render(synth: Synthesizer, plan: Plan, t: int) -> np.ndarray:
    """Frame ``t`` of a planned animation, from the plan alone (any order, any process).

    Parameters
    ----------
    synth : Synthesizer
        Of the model and with the settings the plan was made with.
    plan : Plan
    t : int
        Frame index, ``0 <= t < plan.n_frames``.

    Returns
    -------
    ndarray, shape (frame H, frame W, 3), uint8

    Raises
    ------
    ValueError
        When ``synth``'s settings or model differ from the plan's.

    Example
    -------
    >>> frames = [render(synth, p, t) for t in range(p.n_frames)]  # doctest: +SKIP
    """
    if synth.settings != plan.synthesis:
        raise ValueError(
            f"the plan was made with {plan.synthesis}, the synthesizer has {synth.settings}"
        )
    if _model_shape(synth) != plan.model_shape:
        raise ValueError(
            f"the plan was made for a model of shape {plan.model_shape} "
            f"(prototypes, regions, canvas), the synthesizer's is {_model_shape(synth)}"
        )
    if not 0 <= t < plan.n_frames:
        raise IndexError(f"frame {t} is outside the plan's {plan.n_frames} frames")
    return synth.render(synth.canvas(plan.selection(t)), plan.targets[t])


def hold_choices(
    raw: np.ndarray, hold: int = AnimationSettings.hold, fade: int = AnimationSettings.fade
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hold every choice for at least ``hold`` frames and cross-fade changes.

    Parameters
    ----------
    raw : ndarray of int, shape (T, ...)
        The choice every unit (region, or region and tile) would make in every frame.
    hold : int
        Minimum number of frames between two changes of a unit's choice.
    fade : int
        Frames over which a change is cross-faded (at most ``hold``).

    Returns
    -------
    first, second : ndarray of int, shape (T, ...)
        Per frame, the choice faded from and the one faded to (equal outside a fade).
    alpha : ndarray, shape (T, ...)
        Weight of ``second``.

    Example
    -------
    >>> import numpy as np
    >>> first, second, alpha = hold_choices(np.array([0, 1, 0, 0, 2]), hold=2, fade=1)
    >>> second.tolist(), alpha.tolist()
    ([0, 1, 1, 1, 2], [0.0, 0.5, 0.0, 0.0, 0.5])
    """
    if hold < 1 or fade < 0:
        raise ValueError("hold must be at least 1 and fade not negative")
    fade = min(fade, hold)
    return _held(np.asarray(raw), hold, fade)


def _held(raw: np.ndarray, hold: int, fade: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`hold_choices` (``fade`` at most ``hold``); ``first`` and ``second`` have
    ``raw``'s type, ``alpha`` is float32."""
    first = np.empty(raw.shape, dtype=raw.dtype)  # C order: the kernel writes through views
    second = np.empty(raw.shape, dtype=raw.dtype)
    alpha = np.empty(raw.shape, dtype=np.float32)
    if len(raw):
        flat = np.ascontiguousarray(raw.reshape(len(raw), -1))
        shape = flat.shape
        _hold_kernel(flat, hold, fade, first.reshape(shape), second.reshape(shape),
                     alpha.reshape(shape), True)  # fmt: skip
    return first, second, alpha


def _hold_in_place(raw: np.ndarray, hold: int) -> None:
    """:func:`hold_choices`' ``second`` written over ``raw`` (C order), what :func:`plan`
    keeps: no other array a frame, however long the drive (:meth:`Plan.units`)."""
    if len(raw):
        flat = raw.reshape(len(raw), -1)  # a view: raw is C-contiguous
        none = np.empty((0, 0), np.float32)
        _hold_kernel(flat, hold, 0, none.astype(raw.dtype), flat, none, False)


@numba.njit(cache=True, nogil=True)
def _hold_kernel(raw, hold, fade, first, second, alpha, fades):  # pragma: no cover
    """:func:`_held` on (T, U) units: frames in order, units along the rows.

    ``second`` may be ``raw`` itself (a unit's value is read before it is
    written); with ``fades`` False, ``first`` and ``alpha`` are not written.
    """
    n_frames, n_units = raw.shape
    current = raw[0].copy()
    previous = raw[0].copy()
    since = np.full(n_units, hold, dtype=np.int64)  # frames since the last change
    for t in range(n_frames):
        for u in range(n_units):
            c = current[u]
            s = since[u]
            if raw[t, u] != c and s >= hold:
                previous[u] = c
                c = raw[t, u]
                current[u] = c
                s = 0
            else:
                s += 1
            since[u] = s
            second[t, u] = c
            if not fades:
                continue
            if s < fade:
                first[t, u] = previous[u]
                alpha[t, u] = (s + 1) / (fade + 1)  # float64, rounded once to float32
            else:
                first[t, u] = c
                alpha[t, u] = 0


def retarget(
    driver: np.ndarray, driver_neutral: int, actor_neutral: np.ndarray, scheme: PointScheme
) -> np.ndarray:
    """Apply the driver's motion relative to its own neutral to the actor's neutral.

    Parameters
    ----------
    driver : ndarray, shape (T, P, 2)
        The driver's control points.
    driver_neutral : int
        Index of the driver's neutral frame.
    actor_neutral : ndarray, shape (P, 2)
        The actor's neutral control points (frame coordinates).
    scheme : PointScheme

    Returns
    -------
    ndarray, shape (T, P, 2)
        Control points for the actor, in the actor's neutral head position.

    Example
    -------
    >>> out = retarget(driver_points, 0, model.points[0], model.scheme)  # doctest: +SKIP
    """
    stable = list(scheme.stable)
    driver = np.asarray(driver, dtype=np.float64)
    base = driver[driver_neutral]
    posed = apply_affine(fit_similarity(driver[:, stable], base[stable]), driver)
    motion = posed - base
    to_actor = fit_similarity(base[stable], actor_neutral[stable])[:, :2]
    return actor_neutral + motion @ to_actor.T


def animate(
    synth: Synthesizer,
    points: np.ndarray,
    mode: Mode = "auto",
    settings: AnimationSettings | None = None,
    progress: Progress | None = None,
    **changes,
) -> Iterator[np.ndarray]:
    """Synthesize an animation: :func:`plan` (at the call), then :func:`render` of each frame.

    Parameters
    ----------
    synth : Synthesizer
    points : ndarray, shape (T, n_points, 2)
        The actor's target control points per frame (frame coordinates, no NaN).
    mode : str
        A synthesis mode (:data:`facedetail.synthesis.MODES`).
    settings : AnimationSettings, optional
        By default ``AnimationSettings()``.
    progress : callable, optional
        Wraps the weight solve and the frame loop.
    **changes
        ``lam``, ``hold`` or ``fade`` overriding ``settings``.

    Yields
    ------
    ndarray, shape (frame H, frame W, 3), uint8

    Example
    -------
    >>> frames = list(animate(synth, points, "auto", lam=0.5))  # doctest: +SKIP
    """
    settings = dataclasses.replace(settings or AnimationSettings(), **changes)
    made = plan(synth, points, mode, settings, progress)  # now: bad input fails at the call
    return _render_all(synth, made, progress)


def _render_all(synth: Synthesizer, made: Plan, progress: Progress | None) -> Iterator[np.ndarray]:
    """Every frame in order, two at a time where the machine allows (as ``render_drive``)."""
    from .io import map_frames

    made_frames = map_frames(lambda t: render(synth, made, t), range(made.n_frames))
    try:
        if progress is None:
            yield from made_frames
        else:
            yield from progress(made_frames, "frames", total=made.n_frames)
    finally:  # left midway: the frame threads stop here, not at collection
        made_frames.close()
