"""Studio latency in the browser, the 2,000-request load test, and the README screenshot.

Usage::

    nice -n 15 env PYTHONPATH=src python benchmarks/studio_latency.py MODEL.fdm [--seconds 10]
        [--modes auto,blend] [--load 2000] [--screenshot docs/studio.png] [--json out.json]

Latency: Chromium (Debian's, through Playwright) drags the lower-lip point continuously (a
mouse move every 16 ms along a loop of +-25 px) for ``--seconds``; the page logs, for every
image drawn, the time from the first mouse move the image answers to the image drawn on the
canvas (``performance.now()``; it includes waiting for the request in flight), the round trip of
its request, and how many requests the image was behind when drawn.  Printed as JSON: median
and p90 per mode.

Load: ``--load`` drag requests from 4 concurrent clients (each keeps 2 in flight) against
127.0.0.1; every answer counted (200 rendered or 409 stale), resident memory of the server
process before and after, and whether the newest request of every client got the image of its
points (mean error against the library's image under the JPEG tolerance).

The machine's load average at the start and the end is printed with the numbers (it is
shared; rerun before and after a change at a similar load).  The smile, frown and wink session
(the issue's "done when") is ``benchmarks/studio_session.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from studio_helpers import decode, launch, resident_mb, running

from facedetail.model_file import load_model
from facedetail.studio import create_app
from facedetail.studio.app import synthesize_checked
from facedetail.synthesis import Synthesizer


def drag_continuously(page, index: int, seconds: float) -> dict:
    page.evaluate("studio.stats.length = 0")
    box = page.locator("#points circle").nth(index).bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    t0 = time.perf_counter()
    moves = 0
    while (t := time.perf_counter() - t0) < seconds:
        page.mouse.move(x + 8 * np.sin(2 * np.pi * t / 1.7), y + 25 * np.sin(2 * np.pi * t / 2.3))
        moves += 1
        time.sleep(max(0.0, 0.016 - (time.perf_counter() - t0 - t)))
    page.mouse.up()
    page.evaluate("studio.idle()")
    stats = page.evaluate("studio.stats")
    lat = np.array([s["latency"] for s in stats])
    rt = np.array([s["roundTrip"] for s in stats])
    srv = np.array([s["server"] for s in stats])
    return {
        "mouse_moves": moves,
        "images_drawn": len(stats),
        "move_to_drawn_ms": {"median": round(float(np.median(lat)), 1), "p90": _p(lat, 90)},
        "round_trip_ms": {"median": round(float(np.median(rt)), 1), "p90": _p(rt, 90)},
        "server_ms": {"median": round(float(np.median(srv)), 1), "p90": _p(srv, 90)},
        "max_requests_behind": int(max(s["behind"] for s in stats)),
        "images_by_requests_behind": {
            str(k): [s["behind"] for s in stats].count(k)
            for k in sorted({s["behind"] for s in stats})
        },
        "stale_answers": len([e for e in page.evaluate("studio.errors") if "stale" in e]),
    }


def drag_by(page, index: int, dx: float, dy: float, shift: bool = False) -> None:
    box = page.locator("#points circle").nth(index).bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    if shift:
        page.keyboard.down("Shift")
    page.mouse.move(x, y)
    page.mouse.down()
    for k in range(1, 11):
        page.mouse.move(x + dx * k / 10, y + dy * k / 10)
    page.mouse.up()
    if shift:
        page.keyboard.up("Shift")
    page.evaluate("studio.idle()")


def _p(a, q) -> float:
    return round(float(np.percentile(a, q)), 1)


def load_test(url: str, model, synth, total: int, rounds: int = 4) -> dict:
    """``total`` requests in ``rounds`` rounds (resident memory after each), 4 clients."""
    import httpx

    neutral = np.asarray(model.points[0], dtype=float)
    per_round = total // (4 * rounds)
    per_client = per_round * rounds
    statuses: list[int] = []
    last: dict[str, tuple] = {}
    guard = threading.Lock()
    rng = np.random.default_rng(0)
    jitter = rng.normal(0, 1.5, (4, per_client, 20, 2))

    def client_loop(k: int, first: int):
        name = f"load{k}"
        sem = threading.Semaphore(2)
        with httpx.Client(base_url=url, timeout=300) as c:

            def one(seq, pts):
                try:
                    r = c.post(
                        "/api/render",
                        json={"points": pts.tolist(), "client": name, "seq": seq},
                    )
                    with guard:
                        statuses.append(r.status_code)
                        if seq == per_client:
                            last[name] = (pts, r)
                finally:
                    sem.release()

            threads = []
            for seq in range(first, first + per_round):
                pts = neutral.copy()
                pts[48:68] += jitter[k, seq - 1]
                sem.acquire()
                t = threading.Thread(target=one, args=(seq, pts))
                t.start()
                threads.append(t)
            for t in threads:
                t.join()

    resident = [round(resident_mb(), 1)]
    t0 = time.perf_counter()
    for r in range(rounds):
        clients = [
            threading.Thread(target=client_loop, args=(k, 1 + r * per_round)) for k in range(4)
        ]
        for t in clients:
            t.start()
        for t in clients:
            t.join()
        resident.append(round(resident_mb(), 1))
    wall = time.perf_counter() - t0
    errors = []
    for _name, (pts, r) in sorted(last.items()):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            exact, _ = synth.synthesize(pts, "auto")
        ok = r.status_code == 200
        errors.append(
            round(float(np.abs(decode(r.content).astype(float) - exact).mean()), 2) if ok else None
        )
    return {
        "requests": len(statuses),
        "rendered_200": statuses.count(200),
        "stale_409": statuses.count(409),
        "other": len(statuses) - statuses.count(200) - statuses.count(409),
        "resident_mb_before_and_after_each_round": resident,
        "wall_s": round(wall, 1),
        "last_image_mean_error_per_client": errors,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("model")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--modes", default="auto,blend")
    ap.add_argument("--load", type=int, default=0, help="drag requests of the load test")
    ap.add_argument("--screenshot", help="save a screenshot of a smile (PNG)")
    ap.add_argument("--json", help="also write the result to this file")
    args = ap.parse_args()

    model = load_model(args.model)
    synth = Synthesizer(model)
    for mode in ("enhance", "stats"):  # compile the kernels, as serve() does
        synthesize_checked(synth, np.asarray(model.points[0], dtype=float), mode)
    app = create_app(model, synth)
    result: dict = {
        "model": str(args.model),
        "frame": list(model.frame_size),
        "load_average_at_start": [round(v, 2) for v in os.getloadavg()],
    }
    from playwright.sync_api import sync_playwright

    with running(app) as url, sync_playwright() as p:
        browser = launch(p)
        page = browser.new_page(viewport={"width": 1300, "height": 960}, accept_downloads=True)
        page.goto(url + "/")
        page.wait_for_selector("body[data-ready='1']", timeout=120_000)
        for mode in args.modes.split(","):
            page.select_option("#mode", mode)
            page.evaluate("studio.idle()")
            result[f"drag_{mode}"] = drag_continuously(page, 57, args.seconds)
        page.check("#compare")
        page.select_option("#mode", "auto")
        page.evaluate("studio.idle()")
        result["drag_auto_compare_blend"] = drag_continuously(page, 57, args.seconds)
        if args.screenshot:
            page.click("#reset")
            page.evaluate("studio.idle()")
            for index, dx, dy in ((48, -10, -14), (54, 10, -14)):  # a smile: corners up, out
                drag_by(page, index, dx, dy)
            page.mouse.move(5, 5)
            time.sleep(0.3)
            page.screenshot(path=args.screenshot)
            result["screenshot"] = args.screenshot
        browser.close()
        if args.load:
            result["load"] = load_test(url, model, synth, args.load)
    result["load_average_at_end"] = [round(v, 2) for v in os.getloadavg()]
    text = json.dumps(result, indent=1)
    if args.json:
        Path(args.json).write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
