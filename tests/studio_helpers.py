"""Helpers for the studio tests and benchmark: a server in a thread, the browser, image boxes."""

from __future__ import annotations

import base64
import contextlib
import os
import shutil
import socket
import threading
import time
from collections.abc import Iterator

import cv2
import numpy as np

CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def running(app, port: int | None = None) -> Iterator[str]:
    """Serve ``app`` with uvicorn in a thread on 127.0.0.1; yield its URL; stop it after."""
    import uvicorn

    port = port or free_port()
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on")
    )
    thread = threading.Thread(target=server.run, name="studio-test-server", daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the studio server did not start")
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=30)


def chromium_path() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def launch(playwright):
    return playwright.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)


def canvas_image(page, selector: str = "#face") -> np.ndarray:
    """The RGB pixels a page canvas shows (PNG through toDataURL: exact)."""
    url = page.evaluate(f"document.querySelector({selector!r}).toDataURL('image/png')")
    data = base64.b64decode(url.split(",", 1)[1])
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    return bgr[..., ::-1].copy()


def decode(body: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)[..., ::-1].copy()


def part_boxes(neutral: np.ndarray) -> dict[str, tuple[int, int, int, int]]:
    """Image boxes (x0, y0, x1, y1) of the mouth and the forehead, from dlib68 neutral points.

    The mouth box is the lips' bounding box grown by half the mouth height and reaching the
    chin; the forehead box spans the inner brows' ends and lies above the brows, at a
    distance of 0.3 to 0.8 eye-to-brow gaps (so it holds skin, not brows or hair).
    """
    p = np.asarray(neutral, dtype=float)
    lips = p[48:68]
    mh = float(np.ptp(lips[:, 1]))
    mouth = (lips[:, 0].min() - 0.3 * mh, lips[:, 1].min() - 0.5 * mh)
    mouth = (*mouth, lips[:, 0].max() + 0.3 * mh, max(p[8, 1], lips[:, 1].max() + 0.5 * mh))
    brow_top = p[17:27, 1].min()
    gap = p[36:48, 1].mean() - p[17:27, 1].mean()
    forehead = (p[19, 0], brow_top - 0.8 * gap, p[24, 0], brow_top - 0.3 * gap)
    out = {}
    for name, (x0, y0, x1, y1) in {"mouth": mouth, "forehead": forehead}.items():
        out[name] = (round(x0), round(max(0, y0)), round(x1), round(y1))
    return out


def box_change(a: np.ndarray, b: np.ndarray, box) -> float:
    """Mean absolute difference (grey levels, all channels) of two images inside a box."""
    x0, y0, x1, y1 = box
    return float(np.abs(a[y0:y1, x0:x1].astype(float) - b[y0:y1, x0:x1].astype(float)).mean())


def resident_mb(pid: int | None = None) -> float:
    """Resident set size of a process (this one by default), MB, from /proc."""
    with open(f"/proc/{pid or os.getpid()}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")  # pragma: no cover - Linux has VmRSS


def drag(page, index: int, dy: float, dx: float = 0.0, steps: int = 30, pause: float = 0.0):
    """Drag control point ``index`` by (dx, dy) page pixels with the mouse, in ``steps`` moves."""
    box = page.locator("#points circle").nth(index).bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    for k in range(1, steps + 1):
        page.mouse.move(x + dx * k / steps, y + dy * k / steps)
        if pause:
            time.sleep(pause)
    page.mouse.up()
    page.evaluate("studio.idle()")
