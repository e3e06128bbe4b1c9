"""The studio's web app: one static page and a small JSON/JPEG API over one Synthesizer.

Why the API looks the way it does
---------------------------------
Dragging a point must show the face follow *while* dragging, on a 2-core machine where one
synthesis takes 60-300 ms.  So the page keeps at most one drag request in flight and sends
only the newest points when it returns, and the server computes only the newest pending
request of every client (an older one still waiting for the synthesizer answers 409).  One
round trip per drag: ``POST /api/render`` answers the JPEG in the body and the metadata
(weights per region, clamped regions) as JSON in the ``X-Studio`` header.

The head stays where the neutral's is
-------------------------------------
The library removes head pose by a similarity fitted on the stable points (nose, eye
corners), which is right for tracked frames, where the head moves.  In the studio the head
does not move: the person edits an expression in the neutral's framing, and when they drag the
nose tip they mean the nose tip, not a head motion that the refit would read into it (on
man-mouth, dragging the nose group 10 px down moved it 2.3 px and the other points up to
14.5 px the other way).  So the studio synthesizes with the pose fixed at the neutral's
(:class:`NeutralPoseSynthesizer`): the points the page holds are where the face shows them.
Every edit that leaves the stable points alone (smiles, frowns, lids, brows, jaw; prototypes,
which the page gets in the neutral's head position) has the identity as its pose fit, so
``facedetail synthesize --points`` on the exported points gives the same image; the render
metadata reports ``pose_shift``, how far that refit would move the face, so the page can say so
when the stable points were moved.

Every request is validated (pydantic): body size, point count equal to the model's, finite
numbers within a box one frame size around the frame, mode from :data:`MODES`, keyframe
count and durations.  A bad request gets a 4xx with a one-line JSON ``{"error": ...}``;
nothing answers a traceback.

Routes
------
``GET /``                 the page; ``/static/*`` its script and style
``GET /api/model``        what the page needs: points, prototypes, groups, regions, modes
``GET /api/thumb/{i}``    a prototype's thumbnail (JPEG)
``GET /api/background``   the neutral frame (PNG): every image outside the box a render reports
``POST /api/render``      points + mode (+ compare mode) -> JPEG or PNG (the frame, or with
                          ``crop`` only the face box), metadata header
``POST /api/regions``     points -> the region map in the face's displayed geometry (PNG)
``POST /api/video``       keyframes -> a render job (one at a time); ``GET /api/video/{id}``
                          its progress, ``GET /api/video/{id}/mp4`` the file
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import logging
import shutil
import socket
import sys
import tempfile
import threading
import time
import uuid
import warnings
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator
from starlette.exceptions import HTTPException as StarletteHTTPException

# The library names the studio builds on, each imported in this one place.
from ..alignment import apply_affine, ycc_to_rgb
from ..animation import animate
from ..errors import ClampWarning, InputError
from ..io import write_video
from ..model_file import load_model
from ..regions import tile_edges
from ..synthesis import MODES, Synthesizer

__all__ = ["DRAG_GROUPS", "NeutralPoseSynthesizer", "StudioLimits", "create_app", "serve"]

STATIC = Path(__file__).with_name("static")

#: The scheme's groups the page offers to drag together: the coarse ones first (shift-drag
#: moves a point's first group), then the brows' and eyes' halves (one brow, one eye).  A
#: gaze model's two iris centres are a group of their own (shift-drag one: both eyes look
#: that way), drawn as rings.
DRAG_GROUPS = (
    "jaw",
    "brows",
    "nose",
    "eyes",
    "irises",
    "mouth",
    "right_brow",
    "left_brow",
    "right_eye",
    "left_eye",
)

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
_log = logging.getLogger("facedetail.studio")
FPS = 30


@dataclass(frozen=True)
class StudioLimits:
    """Bounds every request is held to (why: a page on a shared machine must not be able
    to make the server allocate or compute without limit).

    Attributes
    ----------
    max_body : int
        Largest request body, bytes (68 points as JSON take about 2 kB; 64 keyframes 130 kB).
    max_keyframes : int
    max_duration, max_total : float
        Seconds per keyframe and for the whole animation.
    margin : float
        Points may lie this many frame sizes outside the frame (dragging past the edge is
        fine; 1e9 is not).
    jpeg_quality : int
    max_clients : int
        Clients whose newest request number the server remembers.
    """

    max_body: int = 256 * 1024
    max_keyframes: int = 64
    max_duration: float = 10.0
    max_total: float = 60.0
    margin: float = 1.0
    jpeg_quality: int = 90
    max_clients: int = 256


Point = tuple[float, float]


class NeutralPoseSynthesizer(Synthesizer):
    """A :class:`~facedetail.synthesis.Synthesizer` whose head pose is fixed at the neutral's.

    Why: the studio's points are edits made in the neutral's framing (see the module's
    notes), so the pose fit on the stable points must not turn a dragged nose or eye corner
    into a head motion.  Only :meth:`canvas_points` differs; :meth:`synthesize` and the
    animation path go through it.

    Example
    -------
    >>> synth = NeutralPoseSynthesizer.sharing(Synthesizer(model))  # doctest: +SKIP
    >>> frame, sel = synth.synthesize(points, "auto")  # doctest: +SKIP
    """

    @classmethod
    def sharing(cls, synth: Synthesizer) -> NeutralPoseSynthesizer:
        """One over the same model arrays, masks and cache as ``synth`` (nothing recomputed).

        Every slot and instance attribute is shared, so the two are one synthesizer as far as
        thread safety goes: use them under the same lock.
        """
        if isinstance(synth, cls):
            return synth
        new = object.__new__(cls)
        for klass in type(synth).__mro__:
            for slot in getattr(klass, "__slots__", ()):
                if hasattr(synth, slot):
                    object.__setattr__(new, slot, getattr(synth, slot))
        new.__dict__.update(getattr(synth, "__dict__", {}))
        return new

    def canvas_points(self, points: np.ndarray) -> np.ndarray:
        """Frame control points to extended canvas points, the head left where it is.

        Raises
        ------
        InputError
            For the wrong number of points, or a point that is not a number.
        """
        m = self.model
        points = self._checked_points(points)
        return m.scheme.extend(points) - np.array(m.box[:2], dtype=np.float64)


def pose_shift(model, points: np.ndarray) -> float:
    """How far (px, the largest over the points) the library's pose fit on the stable points
    would move these points: 0 when the stable points are the neutral's.

    Example
    -------
    >>> pose_shift(model, model.points[0])  # doctest: +SKIP
    0.0
    """
    points = np.asarray(points, dtype=np.float64)
    moved = apply_affine(model.pose_similarity(points), points)
    return float(np.sqrt(((moved - points) ** 2).sum(1)).max())


def _check_mode(v: str | None) -> str | None:
    if v is not None and v not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {v!r}")
    return v


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class RenderRequest(_Strict):
    """One drag: the points (frame coordinates), the mode, and who sent it in what order."""

    points: list[Point] = Field(max_length=10_000)
    mode: str = "auto"
    compare: str | None = None
    client: str = Field(default="anonymous", max_length=64)
    seq: int = Field(default=0, ge=0, le=2**53)
    format: Literal["jpeg", "png"] = "jpeg"
    drop_stale: bool = True
    crop: bool = False

    _mode = field_validator("mode", "compare")(_check_mode)


class RegionsRequest(_Strict):
    """The points whose face the region overlay must line up with."""

    points: list[Point] = Field(max_length=10_000)


class Keyframe(_Strict):
    points: list[Point] = Field(max_length=10_000)
    duration: float = Field(gt=0)


class VideoRequest(_Strict):
    """Keyframes to render (count and durations bounded by :class:`StudioLimits`)."""

    keyframes: list[Keyframe] = Field(min_length=1, max_length=1024)
    mode: str = "auto"

    _mode = field_validator("mode")(_check_mode)


def point_groups(model) -> dict[str, list[int]]:
    """The scheme's named drag groups; a scheme without names has one group of all points."""
    groups = model.scheme.groups
    chosen = {g: list(groups[g]) for g in DRAG_GROUPS if g in groups}
    return chosen or {"all": list(range(model.scheme.n_points))}


def synthesize_checked(synth: Synthesizer, points: np.ndarray, mode: str):
    """Synthesize and say which regions were clamped (points outside the prototypes' span).

    Returns
    -------
    frame : ndarray, (H, W, 3) uint8
    selection : Selection
    clamped : list of int
        Regions whose blend misses their points by more than the library's span threshold
        (5 % of the face size); when the library warns but reports no per-region residual,
        every region.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ClampWarning)
        frame, sel = synth.synthesize(points, mode)
    warned = any(issubclass(w.category, ClampWarning) for w in caught)
    clamped: list[int] = []
    residual = getattr(sel, "residual", None)
    if warned:
        if residual is not None and len(residual):
            target = synth.canvas_points(points)
            scale = float(np.sqrt(((target - target.mean(0)) ** 2).sum(1).mean()))
            clamped = [int(r) for r in np.flatnonzero(np.asarray(residual) > 0.05 * scale)]
            if not clamped:
                clamped = [int(np.argmax(residual))]
        else:
            clamped = list(range(synth.model.n_regions))
    return frame, sel, clamped


def animation_frames(synth: Synthesizer, points: np.ndarray, mode: str) -> Iterator[np.ndarray]:
    """The animation path (temporal QP, holds, fades) for per-frame points (T, n, 2)."""
    return animate(synth, points, mode, lam=1.0, hold=4, fade=4)


def keyframe_points(keyframes: list[np.ndarray], durations: list[float]) -> np.ndarray:
    """Per-frame points at :data:`FPS`: keyframe k moves linearly to k+1 over ``durations[k]``
    seconds; the last keyframe is held for its duration.

    Example
    -------
    >>> a, b = np.zeros((2, 2)), np.ones((2, 2))
    >>> keyframe_points([a, b], [0.1, 0.1])[:, 0, 0].round(2).tolist()
    [0.0, 0.33, 0.67, 1.0, 1.0, 1.0]
    """
    out = []
    for k, (p, d) in enumerate(zip(keyframes, durations, strict=True)):
        n = max(1, round(d * FPS))
        q = keyframes[k + 1] if k + 1 < len(keyframes) else p
        t = np.arange(n)[:, None, None] / n
        out.append(p[None] + t * (q - p)[None])
    return np.concatenate(out)


def _region_names(model, groups: dict[str, list[int]]) -> list[str]:
    """Each region named by the point group nearest its tiles' centre (neutral positions)."""
    g = model.config.grid
    _, _, bw, bh = model.box
    pts = np.asarray(model.points[0], dtype=np.float64) - np.array(model.box[:2], dtype=float)
    group_of = np.empty(len(pts), dtype=object)
    for name, idx in groups.items():
        group_of[idx] = name
    names = []
    for r in range(model.n_regions):
        ii, jj = np.nonzero(model.regions == r)
        if not ii.size:
            names.append(f"region {r}")
            continue
        c = np.array([(jj.mean() + 0.5) * bw / g, (ii.mean() + 0.5) * bh / g])
        near = int(np.argmin(((pts - c) ** 2).sum(1)))
        names.append(f"region {r} ({group_of[near]})")
    return names


def _neutral_pose(model, points: np.ndarray) -> np.ndarray:
    """Points moved to the neutral's head position (where the synthesized face shows them)."""
    return apply_affine(model.pose_similarity(points), points)


def _encode(image: np.ndarray, fmt: str, quality: int) -> bytes:
    """JPEG or PNG bytes of an RGB (or single-channel) uint8 image."""
    bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
    if fmt == "png":
        ok, buf = cv2.imencode(".png", bgr)
    else:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # pragma: no cover - OpenCV encodes every uint8 RGB image
        raise RuntimeError("image encoding failed")
    return buf.tobytes()


class _BodyLimit:
    """ASGI middleware: refuse bodies over ``limit`` bytes (413), declared or streamed, and
    answer any unexpected error as a one-line JSON 500."""

    def __init__(self, app, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        for k, v in scope.get("headers", []):
            if k == b"content-length":
                try:
                    declared = int(v)
                except ValueError:
                    return await _json_error(send, 400, "bad Content-Length header")
                if declared > self.limit:
                    return await _json_error(
                        send, 413, f"request body of {declared} bytes, the limit is {self.limit}"
                    )
        seen = 0
        started = False

        async def counted_send(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        async def counted_receive():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise _TooLarge(413, f"request body over the limit of {self.limit} bytes")
            return message

        try:
            await self.app(scope, counted_receive, counted_send)
        except _TooLarge:
            if not started:
                await _json_error(send, 413, f"request body over the limit of {self.limit} bytes")
        except Exception as exc:
            # Answered here, not by Starlette's error middleware: that one re-raises, and the
            # server then drops the client's keep-alive connection.  The log keeps the trace.
            _log.error("studio: %s %s failed", scope.get("method"), scope.get("path"), exc_info=exc)
            if not started:
                line = f"internal error: {type(exc).__name__}: {exc}".splitlines()[0]
                await _json_error(send, 500, line)


class _TooLarge(StarletteHTTPException):
    """Raised from ``receive``: FastAPI passes HTTP exceptions on, so it answers 413."""


async def _json_error(send, status: int, message: str) -> None:
    body = json.dumps({"error": message}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", b"%d" % len(body)),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class _VideoJob:
    def __init__(self, job_id: str, total: int, path: Path) -> None:
        self.id, self.total, self.path = job_id, total, path
        self.done = 0
        self.state = "solving"  # solving -> rendering -> done | failed | cancelled
        self.error = ""
        self.cancel = threading.Event()
        self.thread: threading.Thread | None = None

    def status(self) -> dict:
        return {
            "id": self.id,
            "state": self.state,
            "done": self.done,
            "total": self.total,
            "error": self.error,
        }


class StudioState:
    """The server side of one studio: the model, the shared synthesizer and its guards."""

    def __init__(self, model, synth: Synthesizer | None, limits: StudioLimits, workdir: Path):
        self.model = model
        self.synth = NeutralPoseSynthesizer.sharing(synth or Synthesizer(model))
        self.limits = limits
        self.workdir = workdir
        # One synthesis at a time: the machine has 2 cores and the synthesizer's kernels use
        # them; queueing in front of one lock is what lets stale requests be dropped.
        self.lock = threading.Lock()
        self.latest: OrderedDict[str, int] = OrderedDict()
        self.latest_guard = threading.Lock()
        self.jobs: OrderedDict[str, _VideoJob] = OrderedDict()
        self._video_synth: Synthesizer | None = None
        self._video_guard = threading.Lock()
        self.counts = {"rendered": 0, "stale": 0, "rejected": 0}
        self.groups = point_groups(model)
        self.region_names = _region_names(model, self.groups)
        h, w = model.frame_size
        m = limits.margin
        self.bounds = (-m * w, -m * h, (1 + m) * w, (1 + m) * h)
        self.thumbs = [self._thumb(i) for i in range(model.n_prototypes)]
        self.prototype_points = [
            _neutral_pose(model, np.asarray(p, dtype=np.float64)) for p in model.points
        ]
        # The region map on the canvas (label + 1, 0 outside the face): the overlay is warped
        # like the face, from the reference geometry onto the shown points.
        bh, bw = model.canvas_shape
        rows, cols = tile_edges((bh, bw), model.config.grid)
        tiles = (np.asarray(model.regions) + 1).astype(np.uint8)
        self.canvas_labels = np.repeat(np.repeat(tiles, np.diff(rows), 0), np.diff(cols), 1)

    def _thumb(self, i: int) -> bytes:
        rgb = np.clip(ycc_to_rgb(self.model.images[i]), 0, 1)
        rgb = (rgb * 255 + 0.5).astype(np.uint8)
        h, w = rgb.shape[:2]
        size = (max(1, round(w * 96 / h)), 96)
        return _encode(cv2.resize(rgb, size, interpolation=cv2.INTER_AREA), "jpeg", 85)

    # ------------------------------------------------------------- validation
    def check_points(self, rows: list, what: str = "points") -> np.ndarray:
        n = self.model.scheme.n_points
        if len(rows) != n:
            raise InputError(f"{what}: {len(rows)} control points, the model has {n}")
        pts = np.asarray(rows, dtype=np.float64)
        x0, y0, x1, y1 = self.bounds
        bad = np.flatnonzero(
            ~np.isfinite(pts).all(1)
            | (pts[:, 0] < x0)
            | (pts[:, 0] > x1)
            | (pts[:, 1] < y0)
            | (pts[:, 1] > y1)
        )
        if bad.size:
            i = int(bad[0])
            raise InputError(
                f"{what}: point {i} at ({pts[i, 0]:g}, {pts[i, 1]:g}) is outside "
                f"[{x0:g}, {x1:g}] x [{y0:g}, {y1:g}]"
            )
        return pts

    def note_request(self, client: str, seq: int) -> None:
        with self.latest_guard:
            if seq > self.latest.get(client, -1):
                self.latest[client] = seq
            self.latest.move_to_end(client)
            while len(self.latest) > self.limits.max_clients:
                self.latest.popitem(last=False)

    def newest(self, client: str) -> int:
        with self.latest_guard:
            return self.latest.get(client, -1)

    # -------------------------------------------------------------- rendering
    def render(self, points, mode, compare, client, seq, fmt, drop_stale, crop=False):
        """Run in a worker thread.  Returns (body, meta) or None when a newer request waits.

        With ``crop``, the image is only the face box (``meta["box"]``): outside it every
        frame is the neutral frame (``GET /api/background``), so the page keeps that once
        and the drag loop encodes, sends and decodes 44 % fewer pixels on man-mouth.
        """
        with self.lock:
            if drop_stale and self.newest(client) > seq:
                self.counts["stale"] += 1
                return None
            t0 = time.perf_counter()
            frame, sel, clamped = synthesize_checked(self.synth, points, mode)
            images = [frame]
            if compare:
                images.append(synthesize_checked(self.synth, points, compare)[0])
            dt = time.perf_counter() - t0
            self.counts["rendered"] += 1
        # A target near the canvas's edge is drawn past the model's box: crop to what was
        # pasted (the same for the compare image: the same points).
        x0, y0, bw, bh = self.synth.paste_box(self.synth.canvas_points(points))
        if crop:
            images = [f[y0 : y0 + bh, x0 : x0 + bw] for f in images]
        image = np.concatenate(images, axis=1) if len(images) > 1 else images[0]
        body = _encode(image, fmt, self.limits.jpeg_quality)
        weights = np.asarray(sel.weights)
        top = np.argsort(-weights, axis=1)[:, :4]
        residual = np.asarray(getattr(sel, "residual", np.zeros(len(weights))), dtype=float)
        meta = {
            "seq": seq,
            "mode": mode,
            "compare": compare,
            "ms": round(dt * 1e3, 1),
            "top": [
                [[int(i), round(float(weights[r, i]), 3)] for i in top[r] if weights[r, i] > 0.005]
                for r in range(len(weights))
            ],
            "residual": [round(float(v), 2) for v in residual],
            "clamped": [{"region": r, "name": self.region_names[r]} for r in clamped],
            "region_modes": list(getattr(sel, "modes", [])),
            "pose_shift": round(pose_shift(self.model, points), 2),
        }
        if crop:
            meta["box"] = [x0, y0, bw, bh]
        return body, meta

    def region_map(self, points: np.ndarray) -> np.ndarray:
        """The region of every frame pixel where the face for ``points`` shows it.

        The region map lives on the tile grid of the reference geometry; the face shown is
        that geometry warped onto the points, so the map is warped by the synthesizer's own
        warp (:meth:`~facedetail.synthesis.Synthesizer.placement`, grown where the face is).

        Returns
        -------
        ndarray, (H, W) uint8
            Region + 1; 0 where no region is (outside the face and the canvas).
        """
        m = self.model
        place = self.synth.placement(self.synth.canvas_points(points))
        left, top, right, bottom = place.sides
        labels = np.pad(self.canvas_labels, ((top, bottom), (left, right)))
        warped = cv2.remap(
            labels,
            place.map,
            None,
            cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        h, w = m.frame_size
        x0, y0, bw, bh = place.box
        out = np.zeros((h, w), np.uint8)
        out[y0 : y0 + bh, x0 : x0 + bw] = warped
        return out

    # ------------------------------------------------------------------ video
    def start_video(self, points: np.ndarray, mode: str) -> _VideoJob:
        for job in self.jobs.values():
            if job.state in ("solving", "rendering"):
                raise _Busy(f"video {job.id} is still rendering ({job.done}/{job.total} frames)")
        while len(self.jobs) >= 4:  # keep the last few results, delete older files
            _, old = self.jobs.popitem(last=False)
            old.path.unlink(missing_ok=True)
        job_id = uuid.uuid4().hex[:12]
        job = _VideoJob(job_id, len(points), self.workdir / f"studio-{job_id}.mp4")
        self.jobs[job_id] = job

        def frames(synth):
            # Not under the drag lock: the temporal weight solve before the first frame takes
            # seconds (23 s for 300 frames of man-mouth), and drags must not wait for it.
            for frame in animation_frames(synth, points, mode):
                if job.cancel.is_set():
                    raise _Cancelled
                job.state = "rendering"
                job.done += 1
                yield frame

        def run():
            try:
                write_video(job.path, frames(self.video_synth()), FPS)
                job.state = "done"
            except _Cancelled:
                job.state = "cancelled"
            except Exception as exc:  # reported to the page as one line, never raised
                job.state = "failed"
                job.error = f"{type(exc).__name__}: {exc}".splitlines()[0]

        job.thread = threading.Thread(target=run, name=f"studio-video-{job_id}", daemon=True)
        job.thread.start()
        return job

    def video_synth(self) -> Synthesizer:
        """A second synthesizer for video renders, built on first use (it shares the model's
        arrays; its own caches make it independent of the drags' synthesizer and lock)."""
        with self._video_guard:
            if self._video_synth is None:
                self._video_synth = NeutralPoseSynthesizer(self.model, self.synth.settings)
            return self._video_synth

    def close(self) -> None:
        """Cancel renders and remove every file the studio wrote (partial or not)."""
        for job in self.jobs.values():
            job.cancel.set()
        for job in self.jobs.values():
            if job.thread is not None:
                job.thread.join(timeout=30)
        shutil.rmtree(self.workdir, ignore_errors=True)


class _Busy(Exception):
    pass


class _Cancelled(Exception):
    pass


def create_app(
    model,
    synth: Synthesizer | None = None,
    limits: StudioLimits | None = None,
    workdir: str | Path | None = None,
):
    """The studio's ASGI app for an actor model.

    Parameters
    ----------
    model : ActorModel
    synth : Synthesizer, optional
        Shared by every request; built from ``model`` by default.
    limits : StudioLimits, optional
    workdir : path, optional
        Folder for rendered videos; a fresh temporary folder by default.  It is removed
        when the app shuts down.

    Returns
    -------
    fastapi.FastAPI
        ``app.state.studio`` is the :class:`StudioState`.

    Example
    -------
    >>> app = create_app(load_model("actor.fdm"))  # doctest: +SKIP
    >>> uvicorn.run(app, host="127.0.0.1", port=8765)  # doctest: +SKIP
    """
    import anyio.to_thread
    from fastapi import FastAPI, HTTPException
    from fastapi.exceptions import RequestValidationError
    from fastapi.responses import FileResponse, JSONResponse, Response
    from fastapi.staticfiles import StaticFiles

    limits = limits or StudioLimits()
    workdir = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="facedetail-studio-"))
    workdir.mkdir(parents=True, exist_ok=True)
    state = StudioState(model, synth, limits, workdir)

    @contextlib.asynccontextmanager
    async def lifespan(_app):
        try:
            yield
        finally:
            await anyio.to_thread.run_sync(state.close)

    app = FastAPI(
        title="facedetail studio",
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,
        openapi_url=None,
    )
    app.state.studio = state

    def error(status: int, message: str) -> JSONResponse:
        if status < 500:
            state.counts["rejected"] += 1
        return JSONResponse({"error": " ".join(str(message).split())}, status_code=status)

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request, exc: RequestValidationError):
        errs = exc.errors()
        if not errs:
            return error(422, "invalid request")
        e = errs[0]
        where = ".".join(str(x) for x in e.get("loc", ()) if x != "body")
        msg = e.get("msg", "invalid")
        more = f" (and {len(errs) - 1} more)" if len(errs) > 1 else ""
        return error(422, f"{where}: {msg}{more}" if where else f"{msg}{more}")

    @app.exception_handler(StarletteHTTPException)
    async def _http(_request, exc: StarletteHTTPException):
        return error(exc.status_code, exc.detail)

    @app.exception_handler(Exception)
    async def _crash(_request, exc: Exception):  # fallback; _BodyLimit answers errors first
        return error(500, f"internal error: {type(exc).__name__}: {exc}".splitlines()[0])

    @app.get("/")
    async def index():
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/favicon.ico")
    async def favicon():
        return Response(status_code=204)

    @app.get("/api/model")
    async def model_info():
        m = state.model
        h, w = m.frame_size
        return {
            "scheme": m.scheme.name,
            "n_points": m.scheme.n_points,
            "frame": {"width": int(w), "height": int(h)},
            "box": [int(v) for v in m.box],
            "grid": int(m.config.grid),
            "regions": np.asarray(m.regions).astype(int).tolist(),
            "region_names": state.region_names,
            "groups": state.groups,
            "modes": list(MODES),
            "neutral": np.asarray(m.points[0], dtype=float).tolist(),
            "prototypes": [
                {"name": str(name), "points": p.tolist()}
                for name, p in zip(m.prototype_names, state.prototype_points, strict=True)
            ],
            "bounds": [round(v, 1) for v in state.bounds],
            "limits": {
                "max_keyframes": limits.max_keyframes,
                "max_duration": limits.max_duration,
                "max_total": limits.max_total,
                "fps": FPS,
            },
        }

    background: list[bytes] = []

    @app.get("/api/background")
    async def background_png():
        if not background:  # encoded on first use, then kept (the neutral frame never changes)
            frame = np.ascontiguousarray(state.model.neutral_frame)
            background.append(await anyio.to_thread.run_sync(_encode, frame, "png", 0))
        return Response(background[0], media_type="image/png")

    @app.get("/api/thumb/{index}")
    async def thumb(index: int):
        if not 0 <= index < len(state.thumbs):
            raise HTTPException(404, f"no prototype {index} (the model has {len(state.thumbs)})")
        return Response(state.thumbs[index], media_type="image/jpeg")

    @app.post("/api/render")
    async def render(req: RenderRequest):
        try:
            pts = state.check_points(req.points)
        except InputError as exc:
            return error(422, str(exc))
        state.note_request(req.client, req.seq)
        try:
            out = await anyio.to_thread.run_sync(
                state.render,
                pts,
                req.mode,
                req.compare,
                req.client,
                req.seq,
                req.format,
                req.drop_stale,
                req.crop,
            )
        except (InputError, ValueError) as exc:
            return error(422, str(exc))
        if out is None:
            return error(409, f"stale: request {req.seq} of {req.client!r} was superseded")
        body, meta = out
        media = "image/png" if req.format == "png" else "image/jpeg"
        return Response(
            body,
            media_type=media,
            headers={
                "X-Studio": json.dumps(meta, separators=(",", ":")),
                "Cache-Control": "no-store",
            },
        )

    @app.post("/api/regions")
    async def regions(req: RegionsRequest):
        try:
            pts = state.check_points(req.points)
        except InputError as exc:
            return error(422, str(exc))
        labels = await anyio.to_thread.run_sync(state.region_map, pts)
        png = _encode(labels, "png", 0)
        return Response(png, media_type="image/png", headers={"Cache-Control": "no-store"})

    @app.post("/api/video")
    async def video(req: VideoRequest):
        if len(req.keyframes) > limits.max_keyframes:
            return error(
                422, f"{len(req.keyframes)} keyframes, the limit is {limits.max_keyframes}"
            )
        for i, k in enumerate(req.keyframes):
            if k.duration > limits.max_duration:
                return error(
                    422,
                    f"keyframe {i} lasts {k.duration:g} s, the limit is {limits.max_duration:g} s",
                )
        total = sum(k.duration for k in req.keyframes)
        if total > limits.max_total + 1e-9:
            return error(422, f"keyframes last {total:g} s, the limit is {limits.max_total:g} s")
        try:
            pts = [
                state.check_points(k.points, f"keyframe {i}") for i, k in enumerate(req.keyframes)
            ]
        except InputError as exc:
            return error(422, str(exc))
        frames = keyframe_points(pts, [k.duration for k in req.keyframes])
        try:
            job = state.start_video(frames, req.mode)
        except _Busy as exc:
            return error(409, str(exc))
        return job.status()

    @app.get("/api/video/{job_id}")
    async def video_status(job_id: str):
        job = state.jobs.get(job_id)
        if job is None:
            raise HTTPException(404, f"no video job {job_id!r}")
        return job.status()

    @app.get("/api/video/{job_id}/mp4")
    async def video_file(job_id: str):
        job = state.jobs.get(job_id)
        if job is None or job.state != "done" or not job.path.is_file():
            raise HTTPException(404, f"no finished video {job_id!r}")
        return FileResponse(job.path, media_type="video/mp4", filename="facedetail-studio.mp4")

    app.add_middleware(_BodyLimit, limit=limits.max_body)
    return app


def is_local(host: str) -> bool:
    """Whether ``host`` is a loopback address (only this machine can reach the studio)."""
    if host in LOCAL_HOSTS:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _check_port(host: str, port: int) -> None:
    if not 0 < port < 65536:
        raise InputError(f"--port must be in 1..65535, got {port}")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            raise InputError(f"cannot listen on {host}:{port} ({exc.strerror or exc})") from None


def serve(
    model_path: str | Path,
    host: str = "127.0.0.1",
    port: int = 8765,
    open_browser: bool = False,
) -> None:
    """Everything ``facedetail studio MODEL`` does: load, check, print the URL, serve.

    Loads the model, warns on stderr when ``host`` is not a loopback address (anyone on
    that network could use the studio), warms the synthesizer up, prints the URL and runs
    uvicorn until Ctrl-C.  Renders in progress are cancelled on stop and every file the
    studio wrote (finished or partial videos) is removed; the page's exports are browser
    downloads and never partial on the server.

    Parameters
    ----------
    model_path : path
        An actor model (``.fdm``).
    host, port : str, int
        Where to listen; 127.0.0.1 by default.
    open_browser : bool
        Open the page in the default browser once the server listens.

    Raises
    ------
    InputError
        On an unreadable model or a port that cannot be bound.

    Example
    -------
    >>> serve("actor.fdm", port=8765)  # doctest: +SKIP
    """
    import uvicorn

    model = load_model(model_path)
    if not is_local(host):
        print(
            f"warning: listening on {host}: anyone who can reach this machine on that network "
            "can use the studio (there is no login)",
            file=sys.stderr,
        )
    _check_port(host, port)
    synth = Synthesizer(model)
    neutral = np.asarray(model.points[0], dtype=np.float64)
    for mode in ("enhance", "stats"):  # compile the kernels before the first drag
        synthesize_checked(synth, neutral, mode)
    app = create_app(model, synth)
    shown = f"[{host}]" if ":" in host else host
    url = f"http://{shown}:{port}/"
    print(f"facedetail studio: {url}  ({Path(model_path).name}; Ctrl-C stops)", flush=True)
    if open_browser:
        import webbrowser

        threading.Timer(0.8, webbrowser.open, args=(url,)).start()
    config = uvicorn.Config(app, host=host, port=port, log_level="warning", lifespan="on")
    server = uvicorn.Server(config)
    try:
        server.run()
    finally:
        app.state.studio.close()
