"""The studio: its API's validation, the newest-only request rule, the video path, and the page
in a real browser (Debian's Chromium driven by Playwright).

The model is the synthetic actor (68 dlib-layout points, exact), built small (16x16 tile grid,
at most 6 regions, 8 prototypes, 224x224 frames) so the module needs no clip and starts fast.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from studio_helpers import (
    box_change,
    canvas_image,
    chromium_path,
    decode,
    drag,
    free_port,
    launch,
    part_boxes,
    resident_mb,
    running,
)

from facedetail.actor import BuildConfig, build_actor_model
from facedetail.alignment import apply_affine
from facedetail.errors import InputError
from facedetail.io import open_source, read_track
from facedetail.landmarks import scheme_for
from facedetail.model_file import save_model
from facedetail.prototypes import select_prototypes
from facedetail.studio import create_app, serve
from facedetail.studio.app import NeutralPoseSynthesizer, is_local, keyframe_points, point_groups
from facedetail.synthesis import Synthesizer
from facedetail.synthetic import synthetic_clip


def _need(module: str):
    """Import a test dependency; in CI a missing one fails instead of skipping."""
    try:
        return __import__(module)
    except ImportError:
        if os.environ.get("CI"):
            pytest.fail(f"{module} is not installed (pip install -e '.[test]')", pytrace=False)
        pytest.skip(
            f"the studio tests need {module} (pip install -e '.[test]')", allow_module_level=True
        )


httpx = _need("httpx")

# JPEG (quality 90) against the exact image: mean and 99th-percentile absolute error, grey levels.
JPEG_MEAN, JPEG_P99 = 2.0, 16


@pytest.fixture(scope="module")
def model():
    frames, points, _ = synthetic_clip(40, 224, seed=0)
    scheme = scheme_for(68)
    idx = select_prototypes(points, scheme.stable, 8)
    return build_actor_model(
        [frames[i] for i in idx],
        points[idx],
        scheme,
        BuildConfig(grid=16, max_regions=6),
        frame_indices=idx,
        source="synthetic",
    )


@pytest.fixture(scope="module")
def synth(model):
    return Synthesizer(model)


@pytest.fixture(scope="module")
def server(model, synth, tmp_path_factory):
    app = create_app(model, synth, workdir=tmp_path_factory.mktemp("studio-work"))
    with running(app) as url:
        yield url, app.state.studio


@pytest.fixture(scope="module")
def client(server):
    with httpx.Client(base_url=server[0], timeout=60) as c:
        yield c


def body(model, points=None, **kw):
    pts = model.points[0] if points is None else points
    return {"points": np.asarray(pts, dtype=float).tolist(), **kw}


# ----------------------------------------------------------------------------- API


def test_render_answers_the_synthesized_jpeg_and_its_weights(model, synth, client):
    r = client.post("/api/render", json=body(model, mode="blend", client="t1", seq=1))
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    meta = json.loads(r.headers["x-studio"])
    assert meta["seq"] == 1 and meta["mode"] == "blend" and len(meta["top"]) == model.n_regions
    # The neutral's own points: prototype 0 takes (almost) all the weight everywhere.
    assert all(t[0][0] == 0 and t[0][1] > 0.95 for t in meta["top"])
    image = decode(r.content)
    exact, _ = synth.synthesize(model.points[0], "blend")
    err = np.abs(image.astype(float) - exact)
    assert err.mean() < JPEG_MEAN and np.percentile(err, 99) < JPEG_P99


def test_png_render_is_the_library_image_exactly(model, server, client):
    """Prototype 3's points as the page holds them (in the neutral's head position)."""
    p3 = np.asarray(model.points[3], dtype=float)
    pts = apply_affine(model.pose_similarity(p3), p3)
    r = client.post("/api/render", json=body(model, pts, mode="enhance", format="png"))
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # The studio's synthesizer: the plain one fits a pose of ~1e-14 here, which
        # moved one pixel by one grey level.
        exact, _ = server[1].synth.synthesize(pts, "enhance")
    assert np.array_equal(decode(r.content), exact)


@pytest.mark.parametrize("reach", [False, True])
def test_a_cropped_render_is_the_face_box_over_the_background(model, client, reach):
    """The page's drag loop asks for the face box only; with the neutral frame it has from
    /api/background it makes the full image, exactly the uncropped one.  A jaw dragged past
    the canvas's edge is drawn past the model's box (synthesis._reach): the box sent is the
    grown one."""
    pts = np.array(model.points[0], dtype=float)  # a copy: the model is the module's
    pts[57] += (0, 4)
    x0, y0, w, h = model.box
    room = {"left": x0, "right": model.frame_size[1] - (x0 + w)}
    side = max(room, key=room.get)
    assert room[side] > 8  # the synthetic frame has room beside the box
    if reach:  # the jaw line dragged out of the canvas, on the side with room
        pts[:17, 0] += (w if side == "right" else -w) * 0.4
    full = client.post("/api/render", json=body(model, pts, format="png"))
    crop = client.post("/api/render", json=body(model, pts, format="png", crop=True))
    x0, y0, w, h = json.loads(crop.headers["x-studio"])["box"]
    if reach:
        assert w > model.box[2] and h == model.box[3]
    else:
        assert [x0, y0, w, h] == [int(v) for v in model.box]
    made = decode(client.get("/api/background").content)
    assert np.array_equal(made, model.neutral_frame)
    made[y0 : y0 + h, x0 : x0 + w] = decode(crop.content)
    assert np.array_equal(made, decode(full.content))


@pytest.mark.parametrize(
    ("payload", "status", "message"),
    [
        ('{"points": [[NaN, 1]], "mode": "auto"}', 422, "finite"),
        ("not json", 422, "JSON"),
        ('{"points": [[1, 2], [3, 4]], "mode": "auto"}', 422, "2 control points, the model has 68"),
        (None, 422, "mode must be one of"),  # unknown mode, built below
        (None, 422, "point 5 at"),  # far outside the frame
        (None, 422, "finite"),  # Infinity
        (None, 422, "Extra inputs"),
        (None, 413, "limit"),  # huge body
    ],
)
def test_malformed_render_requests_get_one_line_4xx(model, client, payload, status, message):
    pts = np.asarray(model.points[0], dtype=float).tolist()
    if payload is None:
        if "mode must" in message:
            payload = json.dumps({"points": pts, "mode": "sharpest"})
        elif "point 5" in message:
            far = [list(p) for p in pts]
            far[5] = [1e7, 3.0]
            payload = json.dumps({"points": far})
        elif status == 413:
            payload = json.dumps({"points": pts, "pad": "x" * 400_000})
        elif "Extra" in message:
            payload = json.dumps({"points": pts, "shell": "rm -rf /"})
        else:
            bad = [list(p) for p in pts]
            bad[0][0] = float("inf")
            payload = json.dumps({"points": bad})  # json writes Infinity
    r = client.post("/api/render", content=payload, headers={"content-type": "application/json"})
    assert r.status_code == status, r.text
    doc = r.json()
    assert list(doc) == ["error"] and "\n" not in doc["error"] and message in doc["error"]


def test_a_streamed_body_over_the_limit_is_refused_and_the_server_keeps_serving(model, client):
    def chunks():
        for _ in range(100):
            yield b" " * 10_000  # 1 MB with no Content-Length (chunked)

    r = client.post("/api/render", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413 and "limit" in r.json()["error"]
    assert client.post("/api/render", json=body(model)).status_code == 200


def test_an_older_waiting_request_of_a_client_is_dropped(model, server, client):
    """Requests 1..4 of one client sent at once: the newest is computed, older ones that still
    wait for the synthesizer when a newer one has arrived answer 409."""
    url, state = server
    results = {}

    def go(seq):
        with httpx.Client(base_url=url, timeout=60) as c:
            pts = np.asarray(model.points[0], dtype=float) + seq * 0.5
            results[seq] = c.post("/api/render", json=body(model, pts, client="burst", seq=seq))

    with state.lock:  # hold the synthesizer so all four queue behind it
        threads = [threading.Thread(target=go, args=(s,)) for s in (1, 2, 3, 4)]
        for t in threads:
            t.start()
        deadline = time.monotonic() + 10
        while state.newest("burst") < 4 and time.monotonic() < deadline:
            time.sleep(0.01)
    for t in threads:
        t.join()
    assert results[4].status_code == 200
    assert {results[s].status_code for s in (1, 2, 3)} == {409}
    assert "superseded" in results[1].json()["error"]


def test_an_internal_error_is_one_line_json_and_the_server_keeps_serving(model, server, client):
    _, state = server

    class Broken:
        model = state.synth.model

        def synthesize(self, points, mode):
            raise RuntimeError("kernel exploded\nwith a second line")

    real, state.synth = state.synth, Broken()
    try:
        r = client.post("/api/render", json=body(model))
    finally:
        state.synth = real
    assert r.status_code == 500
    assert r.json() == {"error": "internal error: RuntimeError: kernel exploded"}
    assert client.post("/api/render", json=body(model)).status_code == 200


def test_the_studio_keeps_the_head_where_the_neutrals_is(model, synth, client):
    """Points the page sends are where the face shows them: the studio does not refit the
    head pose on the stable points.  Edits that leave the stable points alone give the
    library's image exactly (so the exported points reproduce it); dragging the nose group
    moves the nose, where the library's refit would move the eyes instead."""
    neutral = np.asarray(model.points[0], dtype=float)
    smile = neutral.copy()
    smile[48] += (-4, -4)
    smile[54] += (4, -4)
    r = client.post("/api/render", json=body(model, smile, format="png"))
    assert np.array_equal(decode(r.content), synth.synthesize(smile, "auto")[0])
    assert json.loads(r.headers["x-studio"])["pose_shift"] == 0

    nose = list(range(27, 36))
    moved = neutral.copy()
    moved[nose] += (0, 6)
    r = client.post("/api/render", json=body(model, moved, format="png"))
    shown = decode(r.content)
    meta = json.loads(r.headers["x-studio"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        refit, _ = synth.synthesize(moved, "auto")
        still, _ = synth.synthesize(neutral, "auto")
    # The library (pose refitted) would move the nose by a fraction and the other points
    # (eyes, mouth) the other way; pose_shift reports by how much.
    canonical = apply_affine(model.pose_similarity(moved), moved)
    others = [i for i in range(68) if i not in nose]
    assert meta["pose_shift"] == pytest.approx(
        np.sqrt(((canonical - moved) ** 2).sum(1)).max(), abs=0.01
    )
    assert np.abs(canonical[others] - neutral[others]).max() > 2
    # Here the eyes stay: their box changes far less than under the refit.
    p = neutral
    eyes = (
        round(p[36:48, 0].min()) - 3,
        round(p[17:27, 1].max()),
        round(p[36:48, 0].max()) + 3,
        round(p[36:48, 1].max()) + 3,
    )
    fixed_change = box_change(still, shown, eyes)
    refit_change = box_change(still, refit, eyes)
    print(f"\nnose group 6 px down: eyes box {fixed_change:.2f} (refit {refit_change:.2f}) grey")
    assert fixed_change < 0.3 * refit_change


def test_the_neutral_pose_synthesizer_shares_the_arrays_and_checks_its_points(model, synth):
    shared = NeutralPoseSynthesizer.sharing(synth)
    assert shared.model is synth.model and shared.settings == synth.settings
    assert NeutralPoseSynthesizer.sharing(shared) is shared
    neutral = np.asarray(model.points[0], dtype=float)
    assert np.allclose(shared.canvas_points(neutral), synth.canvas_points(neutral), atol=1e-9)
    moved = neutral.copy()
    moved[30] += (0, 5)  # the nose tip, a stable point: kept where it is put
    x0, y0 = model.box[:2]
    assert np.allclose(shared.canvas_points(moved)[30], moved[30] - (x0, y0))
    assert not np.allclose(synth.canvas_points(moved)[30], moved[30] - (x0, y0), atol=0.5)
    with pytest.raises(InputError, match="target has 3 control points, the model 68"):
        shared.canvas_points(neutral[:3])
    bad = neutral.copy()
    bad[7, 1] = np.nan
    with pytest.raises(InputError, match="target control point 7 is not a number"):
        shared.canvas_points(bad)


def test_the_region_overlay_lines_up_with_the_face_shown(model, synth, server, client):
    """The overlay's region at every pixel is the region the synthesized face shows there:
    a label image in the reference geometry, rendered by the synthesizer onto the same points
    (its warp), gives the overlay's labels inside every region.  The tiles drawn on the canvas
    box (the old overlay) do not, once the mouth is dragged.  The overlay is sampled nearest,
    the face bicubic: with the default piecewise-affine warp 61 of 10,924 checked pixels
    (0.56 %) disagree (with Beier-Neely, under 0.5 %); the box tiles disagree on 2.6 %."""
    import cv2

    _, state = server
    neutral = np.asarray(model.points[0], dtype=float)
    pts = neutral.copy()
    lower = [5, 6, 7, 8, 9, 10, 11, 56, 57, 58, 65, 66, 67]
    pts[lower] += (0, 0.1 * np.ptp(neutral[:17, 0]))
    r = client.post("/api/regions", json=body(model, pts))
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    overlay = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert overlay.shape == tuple(model.frame_size) and overlay.dtype == np.uint8
    assert np.array_equal(overlay, state.region_map(pts))
    assert set(np.unique(overlay)) <= set(range(model.n_regions + 1))

    canvas = np.zeros((*model.canvas_shape, 3), np.float32)
    canvas[..., 0] = state.canvas_labels * 8 / 255
    canvas[..., 1:] = 0.5
    shown = state.synth.render(canvas, state.synth.canvas_points(pts))[..., 0].astype(int)
    label = np.rint(shown / 8).astype(int)
    # Inside a region (label constant over 3x3, a multiple of 8: the face, not its blend
    # into the neutral frame), where the overlay has a region.
    exact = np.abs(shown - 8 * label) <= 1
    flat = (cv2.erode(label.astype(np.uint8), np.ones((3, 3))) == label) & (
        cv2.dilate(label.astype(np.uint8), np.ones((3, 3))) == label
    )
    inside = exact & flat & (label > 0) & (overlay > 0)
    agree = (overlay[inside] == label[inside]).mean()
    x0, y0, bw, bh = model.box
    rows = np.linspace(0, bh, model.config.grid + 1).round().astype(int)
    cols = np.linspace(0, bw, model.config.grid + 1).round().astype(int)
    tiles = np.repeat(np.repeat(np.asarray(model.regions) + 1, np.diff(rows), 0), np.diff(cols), 1)
    boxed = np.zeros_like(overlay)
    boxed[y0 : y0 + bh, x0 : x0 + bw] = tiles
    old = (boxed[inside] == label[inside]).mean()
    print(
        f"\noverlay agrees with the face on {agree:.2%} of {inside.sum()} px, "
        f"the box tiles on {old:.2%}"
    )
    assert inside.sum() > 2000 and agree > 0.99 and 1 - old > 4 * (1 - agree)


def test_model_info_lists_points_groups_regions_and_prototypes(model, client):
    info = client.get("/api/model").json()
    assert info["n_points"] == 68 and len(info["neutral"]) == 68
    assert info["groups"]["mouth"] == list(range(48, 68))
    assert len(info["prototypes"]) == model.n_prototypes
    assert np.array(info["regions"]).shape == (16, 16)
    assert len(info["region_names"]) == model.n_regions
    assert client.get("/api/thumb/0").headers["content-type"] == "image/jpeg"
    r = client.get(f"/api/thumb/{model.n_prototypes}")
    assert r.status_code == 404 and "no prototype" in r.json()["error"]


def test_groups_fall_back_to_all_points_for_a_marker_scheme(model):
    class Markers:
        scheme = scheme_for(12)

    assert point_groups(Markers()) == {"all": list(range(12))}
    assert point_groups(model)["jaw"] == list(range(17))
    assert "irises" not in point_groups(model)

    class Gaze:
        scheme = scheme_for(70, name="dlib68_iris")

    groups = point_groups(Gaze())
    assert groups["irises"] == [68, 69]  # shift-drag one iris: both eyes look that way
    # The first group holding an iris centre is the irises' (the page's shift-drag group).
    assert next(name for name, idx in groups.items() if 68 in idx) == "irises"


def test_keyframes_are_interpolated_linearly_and_the_last_is_held():
    a, b = np.zeros((68, 2)), np.ones((68, 2))
    pts = keyframe_points([a, b], [0.1, 0.2])
    assert len(pts) == 3 + 6
    assert np.allclose(pts[:3, 0, 0], [0, 1 / 3, 2 / 3]) and np.allclose(pts[3:], 1)


def test_video_bounds_are_checked(model, client):
    pts = np.asarray(model.points[0], dtype=float).tolist()
    kf = {"points": pts, "duration": 1.0}
    cases = [
        ({"keyframes": []}, "at least 1"),
        ({"keyframes": [kf] * 65}, "65 keyframes, the limit is 64"),
        ({"keyframes": [{"points": pts, "duration": 11}]}, "lasts 11 s, the limit is 10 s"),
        ({"keyframes": [{"points": pts, "duration": 10}] * 7}, "last 70 s, the limit is 60 s"),
        ({"keyframes": [{"points": pts, "duration": -1}]}, "greater than 0"),
        ({"keyframes": [{"points": pts[:5], "duration": 1}]}, "keyframe 0: 5 control points"),
        ({"keyframes": [kf], "mode": "nope"}, "mode must be one of"),
    ]
    for doc, message in cases:
        r = client.post("/api/video", json=doc)
        assert r.status_code == 422 and message in r.json()["error"], (message, r.text)


def test_keyframes_render_to_an_mp4(model, client, tmp_path):
    a = np.asarray(model.points[0], dtype=float)
    b = np.asarray(model.points[4], dtype=float)
    doc = {
        "mode": "auto",
        "keyframes": [
            {"points": a.tolist(), "duration": 0.2},
            {"points": b.tolist(), "duration": 0.1},
        ],
    }
    job = client.post("/api/video", json=doc).json()
    assert job["total"] == 9
    deadline = time.monotonic() + 120
    while (st := client.get(f"/api/video/{job['id']}").json())["state"] not in (
        "done",
        "failed",
    ):
        assert time.monotonic() < deadline
        time.sleep(0.1)
    assert st["state"] == "done" and st["done"] == 9, st
    r = client.get(f"/api/video/{job['id']}/mp4")
    assert r.status_code == 200 and r.headers["content-type"] == "video/mp4"
    (tmp_path / "v.mp4").write_bytes(r.content)
    assert len(open_source(tmp_path / "v.mp4")) == 9


def test_drags_are_served_during_a_render_and_closing_cancels_it(model, synth, tmp_path):
    """A render runs on its own synthesizer, outside the drags' lock: a drag is answered while
    the video is still rendering.  Closing the studio cancels it and removes every file."""
    work = tmp_path / "work"
    app = create_app(model, synth, workdir=work)
    state = app.state.studio
    many = np.repeat(np.asarray(model.points[:1], dtype=float), 600, axis=0)
    with running(app) as url:
        job = state.start_video(many, "auto")
        deadline = time.monotonic() + 60
        while job.done < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert job.done >= 2 and list(work.glob("*.part.mp4"))  # a partial file mid-render
        r = httpx.post(url + "/api/render", json=body(model), timeout=60)
        assert r.status_code == 200 and job.state == "rendering" and job.done < job.total
        state.close()
    assert job.state == "cancelled" and not work.exists()


def test_serve_warns_for_a_public_host_and_refuses_a_busy_port(model, tmp_path, capsys):
    assert is_local("127.0.0.1") and is_local("::1") and is_local("localhost")
    assert not is_local("0.0.0.0") and not is_local("192.168.1.4")
    path = tmp_path / "m.fdm"
    save_model(model, path)
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(InputError, match=f"cannot listen on 0.0.0.0:{port}"):
            serve(path, host="0.0.0.0", port=port)
    assert "anyone who can reach this machine" in capsys.readouterr().err
    with pytest.raises(InputError, match="no such model file"):
        serve(tmp_path / "missing.fdm")


def test_bounded_load_200_drags_from_4_clients(model, synth, server):
    """200 drag requests, 4 clients each keeping 2 in flight: every request is answered (200 or
    409 stale), the newest request of every client is rendered, and its image is the one for
    its points.  Resident memory before and after is printed (the 2,000-request version is
    benchmarks/studio_latency.py --load)."""
    url, _ = server
    rng = np.random.default_rng(0)
    neutral = np.asarray(model.points[0], dtype=float)
    per_client, statuses, last = 50, [], {}
    before = resident_mb()

    def client_loop(name):
        with httpx.Client(base_url=url, timeout=120) as c:
            pending = []
            for seq in range(1, per_client + 1):
                pts = neutral.copy()
                pts[48:68] += rng.normal(0, 1.0, (20, 2))
                pending.append((seq, pts, threading.Thread()))
            lock = threading.Lock()
            sem = threading.Semaphore(2)

            def one(seq, pts):
                try:
                    r = c.post("/api/render", json=body(model, pts, client=name, seq=seq))
                    with lock:
                        statuses.append(r.status_code)
                        if seq == per_client:
                            last[name] = (pts, r)
                finally:
                    sem.release()

            threads = []
            for seq, pts, _ in pending:
                sem.acquire()
                t = threading.Thread(target=one, args=(seq, pts))
                t.start()
                threads.append(t)
            for t in threads:
                t.join()

    clients = [threading.Thread(target=client_loop, args=(f"load{k}",)) for k in range(4)]
    for t in clients:
        t.start()
    for t in clients:
        t.join()
    after = resident_mb()
    print(
        f"\nload: {len(statuses)} requests, {statuses.count(200)} rendered, "
        f"{statuses.count(409)} stale; resident {before:.0f} MB before, {after:.0f} MB after"
    )
    assert len(statuses) == 200 and set(statuses) <= {200, 409}
    for name in (f"load{k}" for k in range(4)):
        pts, r = last[name]
        assert r.status_code == 200 and json.loads(r.headers["x-studio"])["seq"] == per_client
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            exact, _ = synth.synthesize(pts, "auto")
        assert np.abs(decode(r.content).astype(float) - exact).mean() < JPEG_MEAN


# ------------------------------------------------------------------------- browser


@pytest.fixture(scope="module")
def browser():
    if chromium_path() is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed (apt-get install -y chromium); CI needs it")
        pytest.skip("browser tests need Debian's chromium: apt-get install -y chromium")
    _need("playwright")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()


@pytest.fixture
def page(browser, server):
    ctx = browser.new_context(viewport={"width": 1280, "height": 900}, accept_downloads=True)
    pg = ctx.new_page()
    errors = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(server[0] + "/")
    pg.wait_for_selector("body[data-ready='1']", timeout=60_000)
    yield pg
    ctx.close()
    assert not errors, errors


def test_page_shows_the_neutral_face_and_the_points(model, synth, page):
    assert page.locator("#points circle").count() == 68
    shown = canvas_image(page)
    exact, _ = synth.synthesize(model.points[0], "auto")
    err = np.abs(shown.astype(float) - exact)
    assert err.mean() < JPEG_MEAN and np.percentile(err, 99) < JPEG_P99
    assert page.locator("#thumbs img").count() == model.n_prototypes


def test_dragging_the_lower_lip_changes_the_mouth_not_the_forehead(model, page):
    """The issue's 30 px on the 480x480 man-mouth clip (a face 221 px wide), scaled to the
    synthetic face.  The mouth box must change clearly (four times this test's own bound for
    "unchanged" after undo, 0.5 grey levels) and the forehead box barely: the default
    piecewise-affine warp moves only the triangles at the dragged point.  What still reaches
    the forehead is the mouth region's new low band, whose frequency-domain upsampling rings
    across the canvas: 0.13 grey levels in the library's image, which the page's JPEG turns
    into about 1 where blocks re-quantize (measured on the mesh-aligned model: mouth 4.9,
    forehead 1.0; Beier-Neely-aligned: 3.9-4.3 and 0.05, its regions kept the mouth in
    enhance)."""
    neutral = np.asarray(model.points[0], dtype=float)
    dy = round(30 * np.ptp(neutral[:17, 0]) / 221)
    before = canvas_image(page)
    drag(page, 57, dy=dy)
    after = canvas_image(page)
    boxes = part_boxes(neutral)
    mouth = box_change(before, after, boxes["mouth"])
    forehead = box_change(before, after, boxes["forehead"])
    print(f"\ndrag point 57 by {dy} px: mouth box {mouth:.2f}, forehead box {forehead:.2f} grey")
    assert mouth > 2.0 and forehead < 0.25 * mouth
    # The page sent the dragged point where the mouse left it.
    sent = page.evaluate("studio.base[57]")
    assert sent[1] == pytest.approx(neutral[57][1] + dy, abs=1.0)
    # Undo brings the neutral back, redo the drag.
    page.click("#undo")
    page.evaluate("studio.idle()")
    assert box_change(before, canvas_image(page), boxes["mouth"]) < 0.5
    page.click("#redo")
    page.evaluate("studio.idle()")
    assert box_change(after, canvas_image(page), boxes["mouth"]) < 0.5


def test_mode_switch_and_compare(model, page):
    drag(page, 57, dy=12)
    auto = canvas_image(page)
    page.select_option("#mode", "blend")
    page.evaluate("studio.idle()")
    blend = canvas_image(page)
    assert np.abs(auto.astype(float) - blend).mean() > 0.05
    page.select_option("#mode", "enhance")
    page.check("#compare")
    page.evaluate("studio.idle()")
    assert page.locator("#view-compare").is_visible()
    left, right = canvas_image(page), canvas_image(page, "#face-compare")
    assert np.abs(left.astype(float) - right).mean() > 0.05  # enhance vs blend differ
    assert page.locator("#zoom-mouth-b").is_visible()
    page.check("#flip")
    assert not page.locator("#view-compare").is_visible()
    page.uncheck("#compare")
    page.evaluate("studio.idle()")
    assert not page.locator("#zoom-mouth-b").is_visible()


def test_exported_points_synthesize_to_the_image_the_page_shows(model, page, tmp_path):
    drag(page, 48, dx=-8, dy=-6, steps=8)  # a mouth corner up and out
    drag(page, 54, dx=8, dy=-6, steps=8)
    shown = canvas_image(page)
    with page.expect_download() as dl:
        page.click("#export-json")
    points_file = tmp_path / "points.json"
    dl.value.save_as(points_file)
    track = read_track(points_file)
    assert track.points.shape == (1, 68, 2)
    model_file = tmp_path / "m.fdm"
    save_model(model, model_file)
    out = tmp_path / "out.png"
    src = str(Path(__import__("facedetail").__file__).parents[1])
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    cmd = [sys.executable, "-m", "facedetail.cli", "synthesize", str(model_file)]
    cmd += ["--points", str(points_file), "--mode", "auto", "-o", str(out), "-q"]
    subprocess.run(cmd, check=True, env=env, capture_output=True, timeout=300)
    import imageio.v3 as iio

    exact = iio.imread(out)[..., :3]
    err = np.abs(shown.astype(float) - exact)
    print(f"\npage vs CLI synthesize: mean {err.mean():.2f}, p99 {np.percentile(err, 99):.0f}")
    assert err.mean() < JPEG_MEAN and np.percentile(err, 99) < JPEG_P99
    with page.expect_download() as dl:
        page.click("#export-png")
    png = tmp_path / "page.png"
    dl.value.save_as(png)
    assert np.array_equal(iio.imread(png)[..., :3], exact)


def test_malformed_requests_then_the_page_still_works(model, page, server):
    url, _ = server
    with httpx.Client(base_url=url, timeout=30) as c:
        pts = np.asarray(model.points[0], dtype=float).tolist()
        bad = [
            '{"points": [[NaN, 0]]}',
            json.dumps({"points": pts[:67]}),
            json.dumps({"points": pts, "mode": "best"}),
            json.dumps({"points": pts, "x": "y" * 300_000}),
        ]
        codes = [
            c.post("/api/render", content=b, headers={"content-type": "application/json"})
            for b in bad
        ]
    assert [r.status_code for r in codes] == [422, 422, 422, 413]
    before = canvas_image(page)
    drag(page, 57, dy=20)
    boxes = part_boxes(model.points[0])
    assert box_change(before, canvas_image(page), boxes["mouth"]) > 2.0


def test_prototype_click_intensity_regions_clamp_and_keyframes(model, page, server):
    page.locator("#thumbs img").nth(3).click()
    page.evaluate("studio.idle()")
    p3 = np.asarray(model.points[3], dtype=float)
    expected = apply_affine(model.pose_similarity(p3), p3)  # in the neutral's head position
    assert np.allclose(page.evaluate("studio.base"), expected)
    proto_img = canvas_image(page)
    page.fill("#intensity", "0")  # 0 %: every displacement from the neutral scaled away
    page.evaluate("studio.idle()")
    zero = canvas_image(page)
    page.click("#reset")
    page.evaluate("studio.idle()")
    neutral = canvas_image(page)
    assert box_change(zero, neutral, (0, 0, 224, 224)) < 0.5
    assert box_change(proto_img, neutral, (0, 0, 224, 224)) > 0.5
    # Far outside the span: the notice names clamped regions.
    drag(page, 8, dy=60)
    notice = page.locator("#clamp")
    assert notice.is_visible() and "region" in notice.inner_text()
    # The overlay is the server's region map for the points shown (warped like the face);
    # hovering it shows a region's top prototypes.
    page.check("#show-regions")
    page.evaluate("studio.idle()")
    labels = np.array(page.evaluate("Array.from(studio.regions.labels)"), dtype=np.uint8)
    shown_pts = np.array(page.evaluate("studio.base"))
    assert np.array_equal(labels.reshape(model.frame_size), server[1].region_map(shown_pts))
    box = page.locator("#points").bounding_box()
    mouth = shown_pts[62]
    page.mouse.move(box["x"] + mouth[0], box["y"] + mouth[1])
    tip = page.locator("#tooltip")
    assert tip.is_visible() and "region" in tip.inner_text()
    r = labels.reshape(model.frame_size)[int(mouth[1]), int(mouth[0])] - 1
    assert tip.inner_text().startswith(page.evaluate(f"studio.info.region_names[{r}]"))
    # Two keyframes, render, download.
    page.fill("#kf-duration", "0.2")
    page.click("#kf-add")
    page.click("#reset")
    page.click("#kf-add")
    page.click("#kf-render")
    page.wait_for_selector("#kf-download:not([hidden])", timeout=120_000)
    assert "12/12" in page.locator("#kf-status").inner_text()


def test_screenshot(page, tmp_path):
    drag(page, 57, dy=15)
    page.check("#compare")
    page.evaluate("studio.idle()")
    path = tmp_path / "studio.png"
    page.screenshot(path=str(path))
    import imageio.v3 as iio

    shot = iio.imread(path)
    assert shot.shape[:2] == (900, 1280) and shot.std() > 10


def test_serve_runs_until_interrupted_and_leaves_no_video_behind(model, tmp_path):
    """``serve`` in a child process: it prints the URL and serves; SIGINT (Ctrl-C) while a long
    render is running stops it, and the studio's folder (finished and partial mp4) is gone."""
    import signal

    path = tmp_path / "m.fdm"
    save_model(model, path)
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    port = free_port()
    src = str(Path(__import__("facedetail").__file__).parents[1])
    env = {**os.environ, "PYTHONPATH": src, "TMPDIR": str(scratch)}
    code = f"from facedetail.studio import serve; serve({str(path)!r}, port={port})"
    proc = subprocess.Popen(
        [sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        line = proc.stdout.readline().decode()
        assert f"http://127.0.0.1:{port}/" in line, line + proc.stderr.read().decode()
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 30
        while True:
            try:
                assert httpx.get(url + "/api/model", timeout=5).status_code == 200
                break
            except httpx.TransportError:
                assert time.monotonic() < deadline
                time.sleep(0.1)
        pts = np.asarray(model.points[0], dtype=float).tolist()
        doc = {"keyframes": [{"points": pts, "duration": 10.0}] * 6}
        job = httpx.post(url + "/api/video", json=doc, timeout=30).json()
        while httpx.get(f"{url}/api/video/{job['id']}", timeout=30).json()["done"] < 3:
            assert time.monotonic() < deadline + 60
            time.sleep(0.1)
        assert list(scratch.glob("*/*.part.mp4"))  # a partial video is being written
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not list(scratch.iterdir())


def test_shift_drag_moves_the_group_and_the_mix_slider_blends_prototypes(model, page):
    neutral = np.asarray(model.points[0], dtype=float)
    box = page.locator("#points circle").nth(51).bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.keyboard.down("Shift")
    page.mouse.move(x, y)
    page.mouse.down()
    for k in range(1, 6):
        page.mouse.move(x, y + 2 * k)
    page.mouse.up()
    page.keyboard.up("Shift")
    page.evaluate("studio.idle()")
    base = np.array(page.evaluate("studio.base"))
    moved = base - neutral
    assert np.allclose(moved[48:68], [0, 10], atol=1.0)  # the whole mouth, 10 px down
    assert np.allclose(moved[:48], 0)  # nothing else
    # Ctrl-click picks a mouth corner and its inner corner (3.5 px apart here, their circles
    # overlap: the nearest centre is picked); dragging one moves both.
    page.click("#reset")
    page.evaluate("studio.idle()")
    page.keyboard.down("Control")
    for i in (48, 60):
        b = page.locator("#points circle").nth(i).bounding_box()
        page.mouse.click(b["x"] + b["width"] / 2, b["y"] + b["height"] / 2)
    page.keyboard.up("Control")
    assert page.locator("#points circle.selected").count() == 2
    drag(page, 48, dx=-3, dy=-4, steps=4)
    moved = np.array(page.evaluate("studio.base")) - neutral
    assert np.allclose(moved[[48, 60]], [-3, -4], atol=1.0)
    assert np.allclose(np.delete(moved, [48, 60], axis=0), 0)
    page.keyboard.press("Escape")
    assert page.locator("#points circle.selected").count() == 0
    page.click("#reset")
    page.select_option("#mix-a", "1")
    page.select_option("#mix-b", "2")
    page.fill("#mix", "25")
    page.evaluate("studio.idle()")
    protos = np.array(page.evaluate("studio.info.prototypes.map(p => p.points)"))
    assert np.allclose(page.evaluate("studio.base"), 0.75 * protos[1] + 0.25 * protos[2])


def test_dragging_the_nose_moves_the_nose_not_the_head(model, synth, page):
    """Drag the nose group down: the page's nose points move with the mouse, no other point
    moves, and the image's eyes stay (the studio keeps the neutral's head pose).  Exporting
    the points then says that the CLI, which fits a pose on them, would show a shifted face."""
    neutral = np.asarray(model.points[0], dtype=float)
    page.select_option("#group", "nose")
    box = page.locator("#points").bounding_box()
    x, y = box["x"] + neutral[33, 0], box["y"] + neutral[33, 1] + 20  # anywhere: below the nose
    page.mouse.move(x, y)
    page.mouse.down()
    for k in range(1, 7):
        page.mouse.move(x, y + k)
    page.mouse.up()
    page.evaluate("studio.idle()")
    moved = np.array(page.evaluate("studio.base")) - neutral
    assert np.allclose(moved[27:36], [0, 6], atol=0.5)
    assert np.allclose(np.delete(moved, range(27, 36), axis=0), 0)
    # The image is the synthesis with the head kept, not the library's refitted one.
    after = canvas_image(page).astype(float)
    pts = neutral + moved
    kept, _ = NeutralPoseSynthesizer.sharing(synth).synthesize(pts, "auto")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        refit, _ = synth.synthesize(pts, "auto")
    err, off = np.abs(after - kept), np.abs(after - refit).mean()
    print(f"\npage vs head kept: {err.mean():.2f}, vs refit: {off:.2f} grey")
    assert err.mean() < JPEG_MEAN and np.percentile(err, 99) < JPEG_P99 and off > 2 * JPEG_MEAN
    assert page.locator("#pose-note").is_hidden()
    with page.expect_download():
        page.click("#export-json")
    note = page.locator("#pose-note")
    assert note.is_visible() and "moved by up to" in note.inner_text()
