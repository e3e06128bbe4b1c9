"""Benchmark of the weight solvers: eq 12 per frame, eq 13-15 per clip, and the held choices.

Usage::

    python benchmarks/weights.py --model MODEL.fdm --track TRACK.npz [--repeat 3]

On a built model and a track of a clip (``facedetail track``), with the
model's point sets (regions) and point weights:

``eq12``: ms a frame of eq 12 for every region (:class:`FrameWeights`, the
compiled active-set solver) against the daqp loop it replaced (one
``daqp.solve`` per region, the same Gram matrices), over every frame of the
track; the model's prototypes (22) and twice as many (the model's plus as many
of the track's frames, farthest-point sampled in canvas coordinates: the cost
of a 44-prototype model's solve).  The largest difference of a weight to
daqp as main called it (default tolerances: it stops short in rank-deficient
regions) and to daqp at a primal tolerance of 1e-12 (the tests' oracle);
where the latter differ by more than 1e-9, each one's KKT violation
(stationarity on the support, the least multiplier off it, relative to max |P|):
the one that meets the conditions is the optimum.

``temporal``: eq 13-15 (λ of :class:`AnimationSettings`) over the whole
track, per region: the compiled primal-dual active-set solver against piqp on
the same sparse QP (the path it replaced), ms per region and per frame of the
track, the largest weight difference, and how many regions fell back to piqp.

``hold_choices``: the plan's held choices (auto mode) of the whole track,
compiled against the numpy loop it replaced (equal results asserted), and as
:func:`~facedetail.animation.plan` calls it (choices and fade steps in bytes).

``plan``: :func:`facedetail.animation.plan` of the track (new code), ms a frame.

Every time is the best of ``--repeat`` runs (the machine is shared). Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _best(fn, repeat: int) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def _daqp_main(weights, p, q):
    """daqp as main (c82f158) called it: default tolerances (primal 1e-6)."""
    import daqp

    eq, upper, lower, sense = weights._simplex_constraints(len(q))
    x, _, flag, _ = daqp.solve(p, q, eq, upper, lower, sense)
    assert flag > 0
    return weights._onto_simplex(np.asarray(x))


def _daqp_frame(weights, protos, sets, point_weights, solve=None):
    """Eq 12 as main (c82f158) solved it: per region, one daqp call (same P and q)."""
    solve_qp = solve or (lambda p, q: _daqp_main(weights, p, q))
    parts = []
    for idx in sets:
        part = weights._Eq12Set.of(
            protos[:, idx].reshape(len(protos), -1).T, weights._rows(point_weights, idx)
        )
        parts.append((np.asarray(idx), part))

    def solve(target):
        out = np.empty((len(parts), len(protos)))
        for s, (idx, part) in enumerate(parts):
            b = target[idx].reshape(-1) - part.centre
            out[s] = solve_qp(part.p, -part.wa.T @ (b * part.root))
            weights.rms_miss(part.a, out[s], b)
        return out

    return solve


def _hold_reference(raw, hold, fade):
    """hold_choices as main (c82f158) made it: a numpy loop over frames."""
    fade = min(fade, hold)
    current, previous = raw[0].copy(), raw[0].copy()
    since = np.full(raw.shape[1:], hold, dtype=np.int64)
    first, second = np.empty_like(raw), np.empty_like(raw)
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


def _farthest(points: np.ndarray, start: np.ndarray, k: int) -> np.ndarray:
    """``k`` rows of ``points`` (T, P, 2), each the farthest from ``start`` and those chosen."""
    flat = points.reshape(len(points), -1)
    d = np.min([((flat - s.ravel()) ** 2).sum(1) for s in start], axis=0)
    chosen = []
    for _ in range(k):
        i = int(d.argmax())
        chosen.append(i)
        d = np.minimum(d, ((flat - flat[i]) ** 2).sum(1))
    return points[chosen]


def _kkt(p, q, w) -> tuple[float, float]:
    """Stationarity on the support and the least multiplier off it, relative to max |P|."""
    g = p @ w + q
    free = w > 0
    mu = g[free].mean()
    scale = np.abs(p).max()
    least = (g[~free] - mu).min() if (~free).any() else 0.0
    return float(np.abs(g[free] - mu).max() / scale), float(min(least, 0.0) / scale)


def _disagreements(weights, protos, sets, pw, targets, w_new, w_ref) -> dict:
    """Where the two differ by more than 1e-9: each one's worst KKT violation there."""
    mine, ref = [0.0, 0.0], [0.0, 0.0]
    count = 0
    for s, idx in enumerate(sets):
        part = weights._Eq12Set.of(
            protos[:, idx].reshape(len(protos), -1).T, weights._rows(pw, idx)
        )
        for t in np.flatnonzero(np.abs(w_new[:, s] - w_ref[:, s]).max(1) > 1e-9):
            count += 1
            q = -part.wa.T @ ((targets[t, idx].reshape(-1) - part.centre) * part.root)
            for worst, w in ((mine, w_new[t, s]), (ref, w_ref[t, s])):
                st, dual = _kkt(part.p, q, w)
                worst[0], worst[1] = max(worst[0], st), min(worst[1], dual)
    return {
        "solves_differing_by_more_than_1e-9": count,
        "there_new_kkt_stationarity_and_least_multiplier": mine,
        "there_daqp_kkt_stationarity_and_least_multiplier": ref,
    }


def _eq12(weights, protos, sets, pw, targets, repeat) -> dict:
    new = weights.FrameWeights(protos, sets, pw)
    old = _daqp_frame(weights, protos, sets, pw)
    new(targets[0])  # compile / load the cache
    t_old, w_old = _best(lambda: np.stack([old(t) for t in targets]), repeat)
    t_new, w_new = _best(lambda: np.stack([new(t)[0] for t in targets]), repeat)
    t_clip, w_clip = _best(lambda: new.clip(targets)[0], repeat)
    assert np.array_equal(w_clip, w_new)
    tight = _daqp_frame(weights, protos, sets, pw, weights._simplex_qp)
    w_tight = np.stack([tight(t) for t in targets])
    n = len(targets)
    return {
        "prototypes": len(protos),
        "regions": len(sets),
        "frames": n,
        "daqp_ms_per_frame": round(1e3 * t_old / n, 3),
        "new_ms_per_frame": round(1e3 * t_new / n, 4),
        "new_clip_call_ms_per_frame": round(1e3 * t_clip / n, 4),
        "speedup": round(t_old / t_new, 1),
        "max_weight_diff_to_daqp_default": float(np.abs(w_old - w_new).max()),
        "max_weight_diff_to_daqp_primal_tol_1e-12": float(np.abs(w_tight - w_new).max()),
        "vs_daqp_primal_tol_1e-12": _disagreements(
            weights, protos, sets, pw, targets, w_new, w_tight
        ),
    }


def _temporal(weights, protos, sets, pw, targets, lam, repeat) -> dict:
    from facedetail.synthesis._simplex import temporal_qp

    per_old, per_new, diffs, iters = [], [], [], []
    for idx in sets:
        a = protos[:, idx].reshape(len(protos), -1).T
        b = targets[:, idx].reshape(len(targets), -1)
        p, q = weights._temporal_problem(a, b, lam, weights._rows(pw, idx))
        t_old, w_old = _best(lambda p=p, q=q: weights._solve_temporal_qp(p, q, lam), repeat)
        w = np.empty_like(q)
        t_new, it = _best(lambda p=p, q=q, w=w: temporal_qp(p, q, lam, w, 100), repeat)
        w_new = weights.solve_temporal(a, b, lam, weights._rows(pw, idx))
        per_old.append(t_old)
        per_new.append(t_new)
        iters.append(int(it))
        diffs.append(float(np.abs(w_old - w_new).max()))
    n = len(targets)
    return {
        "lambda": lam,
        "frames": n,
        "regions": len(sets),
        "piqp_ms_per_region": [round(1e3 * t, 2) for t in per_old],
        "new_ms_per_region": [round(1e3 * t, 3) for t in per_new],
        "piqp_ms_per_frame": round(1e3 * sum(per_old) / n, 3),
        "new_ms_per_frame": round(1e3 * sum(per_new) / n, 4),
        "speedup": round(sum(per_old) / sum(per_new), 1),
        "active_set_iterations": iters,
        "fell_back_to_piqp": sum(i < 0 for i in iters),
        "max_weight_diff_to_piqp": max(diffs),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, required=True)
    p.add_argument("--track", type=Path, required=True)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    sys.path.insert(0, str(REPO / "src"))
    from facedetail import animation
    from facedetail.animation import AnimationSettings, hold_choices
    from facedetail.io import read_track
    from facedetail.model_file import load_model
    from facedetail.synthesis import Synthesizer, weights

    result: dict = {"cpus": os.cpu_count(), "load_before": os.getloadavg()}
    synth = Synthesizer(load_model(args.model))
    points = read_track(args.track).points
    targets = np.stack([synth.canvas_points(p) for p in points])
    sets, pw = synth.weight_sets(False), synth.point_weights
    protos = synth.model.canvas_points
    more = np.concatenate([protos, _farthest(targets, protos, len(protos))])
    result["eq12"] = [_eq12(weights, pr, sets, pw, targets, args.repeat) for pr in (protos, more)]
    lam = AnimationSettings.lam
    result["temporal"] = _temporal(weights, protos, sets, pw, targets, lam, args.repeat)

    settings = AnimationSettings()
    w = weights.clip_weights(protos, sets, targets, lam, point_weights=pw)[0]
    raw = np.stack([synth.select(synth.mode_weights(wt, "auto"), "auto").first for wt in w])
    hold_choices(raw[:2], settings.hold, settings.fade)  # compile / load the cache
    t_old, old = _best(lambda: _hold_reference(raw, settings.hold, settings.fade), args.repeat)
    t_new, new = _best(lambda: hold_choices(raw, settings.hold, settings.fade), args.repeat)
    for x, y in zip(old, new, strict=True):
        assert x.dtype == y.dtype and np.array_equal(x, y)
    index = np.min_scalar_type(len(protos) - 1)
    steps = np.min_scalar_type(settings.fade)
    t_plan_hold, _ = _best(
        lambda: animation._held(raw.astype(index), settings.hold, settings.fade, steps), args.repeat
    )
    n = len(targets)
    result["hold_choices"] = {
        "units": int(np.prod(raw.shape[1:])),
        "numpy_loop_ms_per_frame": round(1e3 * t_old / n, 3),
        "new_ms_per_frame": round(1e3 * t_new / n, 4),
        "speedup": round(t_old / t_new, 1),
        "as_the_plan_calls_it_ms_per_frame": round(1e3 * t_plan_hold / n, 4),
    }
    t_plan, _ = _best(lambda: animation.plan(synth, points), args.repeat)
    result["plan_ms_per_frame"] = round(1e3 * t_plan / n, 2)
    result["load_after"] = os.getloadavg()
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
