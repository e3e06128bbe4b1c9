"""Animation stage (thesis 4.4, 5.4): weights over time, steady texture, retargeting.

Weights of all frames are solved together per region (eq 13-15):

    min  Σ_t ||A y_t - b_t||² / m  +  λ Σ_t ||y_{t+1} - y_t||²
    s.t. Σ_i y_{t,i} = 1,  y_t >= 0   for every frame t,

``A`` the region's prototype control points, ``b_t`` the frame's, ``m`` the
number of coordinates (so λ means the same for small and large regions: one
unit of λ trades a weight jump of 1 against a mean squared miss of 1 px²).
It is one sparse banded QP per region, solved by piqp (clarabel if piqp stops
short); λ = 0 solves the frames independently.

Texture must not flicker (5.4): a choice of high-band prototype (per region
for ``enhance``, per region and tile for ``stats``) is held for at least
``hold`` frames, and a change is cross-faded over ``fade`` frames.

Retargeting drives the actor with another person: the driver's control-point
motion relative to the driver's own neutral frame (head pose removed by the
stable points, rotated and scaled by the similarity between the two neutral
faces) is added to the actor's neutral points.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

import numpy as np
import scipy.sparse as sp

from .alignment import apply_affine, fit_similarity
from .landmarks import PointScheme
from .synthesis import Selection, Synthesizer, simplex_least_squares

__all__ = ["animate", "hold_choices", "retarget", "solve_temporal", "temporal_weights"]


def solve_temporal(a: np.ndarray, b: np.ndarray, lam: float) -> np.ndarray:
    """The banded QP of eq 13-15 for one region, all frames at once.

    Parameters
    ----------
    a : ndarray, shape (m, n)
        Prototype control-point vectors (columns).
    b : ndarray, shape (T, m)
        Every frame's control-point vector.
    lam : float
        Smoothness weight λ >= 0.

    Returns
    -------
    ndarray, shape (T, n)
        Weights on the simplex for every frame.
    """
    from qpsolvers import solve_qp

    if lam < 0:
        raise ValueError(f"lambda must not be negative, got {lam}")
    t, n = b.shape[0], a.shape[1]
    m = a.shape[0]
    centre = a.mean(axis=1)  # see simplex_least_squares: a shift that the simplex ignores
    a = a - centre[:, None]
    b = b - centre
    ata = a.T @ a / m
    ridge = 1e-9 * max(np.trace(ata) / n, lam, 1e-12)  # strictly convex even without data
    data = sp.kron(sp.eye(t), sp.csc_matrix(ata + ridge * np.eye(n)))
    if t > 1 and lam > 0:
        diff = sp.diags([-np.ones(t - 1), np.ones(t - 1)], [0, 1], shape=(t - 1, t))
        smooth = sp.kron(diff.T @ diff, sp.eye(n)) * lam
        p = (data + smooth).tocsc()
    else:
        p = data.tocsc()
    q = -(b @ a).ravel() / m
    eq = sp.kron(sp.eye(t), sp.csc_matrix(np.ones((1, n)))).tocsc()
    y = None
    # The QP is always feasible and convex; an interior-point solver can still stop short on
    # badly scaled data, so a second solver and then looser tolerances are tried.
    for solver, eps in (("piqp", 1e-10), ("clarabel", 1e-10), ("piqp", 1e-7)):
        tol = (
            {"eps_abs": eps, "eps_rel": eps}
            if solver == "piqp"
            else {"tol_gap_abs": eps, "tol_gap_rel": eps, "tol_feas": eps}
        )
        y = solve_qp(p, q, A=eq, b=np.ones(t), lb=np.zeros(t * n), solver=solver, **tol)
        if y is not None:
            break
    if y is None:  # pragma: no cover - not seen with any data so far
        raise RuntimeError("the temporal weight QP found no solution")
    y = np.clip(y.reshape(t, n), 0.0, None)
    return y / y.sum(axis=1, keepdims=True)


def temporal_weights(
    synth: Synthesizer,
    targets: np.ndarray,
    lam: float = 1.0,
    whole_face: bool = False,
    progress: Callable[[Iterable, str], Iterable] | None = None,
) -> np.ndarray:
    """Weights of every region in every frame.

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
    """
    if lam < 0:
        raise ValueError(f"lambda must not be negative, got {lam}")
    protos = synth.model.canvas_points
    sets = [np.arange(synth.model.scheme.n_points)] if whole_face else synth.point_sets
    loop = range(len(sets)) if progress is None else progress(range(len(sets)), "weights")
    out = []
    for r in loop:
        idx = sets[r]
        a = protos[:, idx].reshape(len(protos), -1).T
        b = targets[:, idx].reshape(len(targets), -1)
        if lam == 0:
            out.append(np.stack([simplex_least_squares(a, bt) for bt in b]))
        else:
            out.append(solve_temporal(a, b, lam))
    w = np.stack(out, axis=1)
    return np.repeat(w, synth.n_regions, axis=1) if whole_face else w


def hold_choices(
    raw: np.ndarray, hold: int = 4, fade: int = 4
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
    """
    if hold < 1 or fade < 0:
        raise ValueError("hold must be at least 1 and fade not negative")
    fade = min(fade, hold)
    raw = np.asarray(raw)
    current = raw[0].copy()
    previous = raw[0].copy()
    since = np.full(raw.shape[1:], hold, dtype=np.int64)  # frames since the last change
    first = np.empty_like(raw)
    second = np.empty_like(raw)
    alpha = np.zeros(raw.shape, dtype=np.float32)
    for t in range(len(raw)):
        change = (raw[t] != current) & (since >= hold)
        previous = np.where(change, current, previous)
        current = np.where(change, raw[t], current)
        since = np.where(change, 0, since + 1)
        fading = since < fade
        first[t] = np.where(fading, previous, current)
        second[t] = current
        alpha[t] = np.where(fading, (since + 1) / (fade + 1), 0.0)
    return first, second, alpha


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
    """
    stable = list(scheme.stable)
    base = driver[driver_neutral]
    posed = np.stack([apply_affine(fit_similarity(d[stable], base[stable]), d) for d in driver])
    motion = posed - base
    to_actor = fit_similarity(base[stable], actor_neutral[stable])[:, :2]
    return actor_neutral + motion @ to_actor.T


def animate(
    synth: Synthesizer,
    points: np.ndarray,
    mode: str = "auto",
    lam: float = 1.0,
    hold: int = 4,
    fade: int = 4,
    progress: Callable[[Iterable, str], Iterable] | None = None,
) -> Iterator[np.ndarray]:
    """Synthesize an animation, frame by frame.

    Parameters
    ----------
    synth : Synthesizer
    points : ndarray, shape (T, n_points, 2)
        The actor's target control points per frame (frame coordinates, no NaN).
    mode : str
        A synthesis mode (:data:`facedetail.synthesis.MODES`).
    lam : float
        Temporal smoothness λ (0 = independent frames).
    hold, fade : int
        Frames a high-band choice is held at least, and over which changes fade.
    progress : callable, optional
        Wraps the weight solve and the frame loop.

    Yields
    ------
    ndarray, shape (frame H, frame W, 3), uint8
    """
    targets = np.stack([synth.canvas_points(p) for p in points])
    weights = temporal_weights(
        synth, targets, lam, whole_face=synth.whole_face(mode), progress=progress
    )
    selections = [
        synth.select(synth.mode_weights(w, mode), synth.selection_mode(mode)) for w in weights
    ]
    first, second, alpha = hold_choices(np.stack([s.first for s in selections]), hold, fade)
    loop = range(len(points)) if progress is None else progress(range(len(points)), "frames")
    for t in loop:
        s = selections[t]
        sel = Selection(s.weights, s.modes, s.group_of_band, first[t], second[t], alpha[t])
        yield synth.render(synth.canvas(sel), targets[t])
