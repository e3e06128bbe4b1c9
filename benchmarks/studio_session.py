"""The studio's "done when": a person makes a smile, a frown and a wink and exports them.

Usage::

    nice -n 15 env PYTHONPATH=src python benchmarks/studio_session.py MODEL.fdm \\
        [--out DIR] [--shots docs] [--pace person|fast] [--timeout 600]

Debian's Chromium (through Playwright, ``executable_path``, as the tests launch it) opens the
studio served on 127.0.0.1 and acts as the person, with real mouse moves and button presses:

* **smile**: the mouth corners with their inner corners (ctrl-click 48 and 60, drag; 54 and
  64, drag) up and out;
* **frown**: the same two corner groups down, and each brow (the *Drag moves* group
  ``right_brow`` / ``left_brow``, dragged from anywhere) down and towards the nose;
* **wink**: single-point drags of the image-left eye's two upper-lid points (37, 38) down onto
  the lower lid.

After each expression it presses *Image (PNG)* and *Points (JSON)* and saves the downloads.
The wall time runs from the page being ready to the last download saved; with ``--pace person``
(default) every drag is preceded by 0.4 s of aiming and lasts 0.5 s (30 moves at 60 Hz), and
every expression ends with 0.8 s of looking, so the time is a person's hands, not their
thinking.  Then ``facedetail synthesize MODEL --points X.json`` runs on every exported JSON and
its image is compared with the exported PNG.  ``--shots`` saves a small crop of the face of
every expression (points hidden) as ``studio-<name>.png``, one with the region overlay
(``studio-regions.png``) and the strip ``studio-expressions.png`` (neutral, smile, frown, wink).

Prints JSON.  Everything is bounded: ``--timeout`` seconds in all (an alarm stops the run),
30 s per browser action, 300 s per CLI run.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from studio_helpers import launch, running  # noqa: E402

from facedetail.model_file import load_model  # noqa: E402
from facedetail.studio import create_app  # noqa: E402
from facedetail.studio.app import synthesize_checked  # noqa: E402
from facedetail.synthesis import Synthesizer  # noqa: E402

PACE = {"person": (0.4, 30, 1 / 60, 0.8), "fast": (0.0, 10, 0.0, 0.0)}


class Person:
    """Mouse and keyboard on the studio page, at a pace (aim, moves, move interval, look)."""

    def __init__(self, page, pace: str) -> None:
        self.page = page
        self.aim, self.moves, self.interval, self.look = PACE[pace]
        self.drags = 0

    def centre(self, index: int) -> tuple[float, float]:
        box = self.page.locator("#points circle").nth(index).bounding_box()
        return box["x"] + box["width"] / 2, box["y"] + box["height"] / 2

    def pick(self, *indices: int) -> None:
        """Ctrl-click points into the selection (Escape first clears the old one)."""
        self.page.keyboard.press("Escape")
        self.page.keyboard.down("Control")
        for i in indices:
            x, y = self.centre(i)
            self.page.mouse.click(x, y)
        self.page.keyboard.up("Control")

    def drag_from(self, x: float, y: float, dx: float, dy: float) -> None:
        page = self.page
        time.sleep(self.aim)
        page.mouse.move(x, y)
        page.mouse.down()
        for k in range(1, self.moves + 1):
            page.mouse.move(x + dx * k / self.moves, y + dy * k / self.moves)
            time.sleep(self.interval)
        page.mouse.up()
        self.drags += 1

    def drag(self, index: int, dx: float, dy: float) -> None:
        """Drag a point (and whatever is selected with it) by (dx, dy) frame pixels."""
        x, y = self.centre(index)
        s = self.page.evaluate("studio.scale")
        self.drag_from(x, y, dx * s, dy * s)

    def drag_group(self, group: str, near: tuple[float, float], dx: float, dy: float) -> None:
        """Pick a group in *Drag moves* and drag it from a frame position near it."""
        page = self.page
        page.select_option("#group", group)
        box = page.locator("#points").bounding_box()
        s = page.evaluate("studio.scale")
        self.drag_from(box["x"] + near[0] * s, box["y"] + near[1] * s, dx * s, dy * s)
        page.select_option("#group", "point")

    def settle(self) -> None:
        self.page.evaluate("studio.idle()")
        time.sleep(self.look)


def recipes(neutral: np.ndarray) -> dict:
    """Each expression as steps for :class:`Person`, in units of the face (jaw) width."""
    w = float(np.ptp(neutral[:17, 0]))
    lid = float(neutral[41, 1] - neutral[37, 1]), float(neutral[40, 1] - neutral[38, 1])
    rb, lb = neutral[17:22].mean(0), neutral[22:27].mean(0)
    return {
        "smile": [
            ("pick", 48, 60),
            ("drag", 48, -0.035 * w, -0.055 * w),
            ("pick", 54, 64),
            ("drag", 54, 0.035 * w, -0.055 * w),
        ],
        "frown": [
            ("pick", 48, 60),
            ("drag", 48, 0.005 * w, 0.045 * w),
            ("pick", 54, 64),
            ("drag", 54, -0.005 * w, 0.045 * w),
            ("group", "right_brow", (rb[0], rb[1] - 0.03 * w), 0.02 * w, 0.035 * w),
            ("group", "left_brow", (lb[0], lb[1] - 0.03 * w), -0.02 * w, 0.035 * w),
        ],
        "wink": [
            ("pick",),  # nothing selected: single-point drags
            ("drag", 37, 0, 0.9 * lid[0]),
            ("drag", 38, 0, 0.9 * lid[1]),
        ],
    }


def perform(person: Person, steps: list) -> None:
    for step in steps:
        kind, *args = step
        if kind == "pick":
            person.pick(*args)
        elif kind == "drag":
            person.drag(*args)
        else:
            person.drag_group(*args)
        person.page.evaluate("studio.idle()")
    person.page.keyboard.press("Escape")


def face_crop(page, model, path: Path, width: int = 200) -> np.ndarray:
    """A screenshot of the stage cropped to the face box, scaled to ``width``, saved small."""
    stage = page.locator("#stage").bounding_box()
    s = page.evaluate("studio.scale")
    x0, y0, bw, bh = model.box
    clip = {
        "x": stage["x"] + x0 * s,
        "y": stage["y"] + y0 * s,
        "width": bw * s,
        "height": bh * s,
    }
    raw = page.screenshot(clip=clip)
    img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
    h = round(img.shape[0] * width / img.shape[1])
    img = cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return img


def cli_synthesize(model_path: str, points: Path, out: Path) -> tuple[float, str]:
    env = {
        **os.environ,
        "PYTHONPATH": str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""),
    }
    cmd = [sys.executable, "-m", "facedetail.cli", "synthesize", model_path, "--points"]
    cmd += [str(points), "--mode", "auto", "-o", str(out)]
    t0 = time.perf_counter()
    run = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, check=True)
    return time.perf_counter() - t0, run.stdout.strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("model")
    ap.add_argument("--out", help="folder for the exports (default: a temporary one)")
    ap.add_argument("--shots", help="folder for the small screenshots (e.g. docs)")
    ap.add_argument("--pace", choices=tuple(PACE), default="person")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds for the whole run")
    args = ap.parse_args()

    def expired(*_):
        raise TimeoutError(f"studio_session: over --timeout {args.timeout:g} s")

    signal.signal(signal.SIGALRM, expired)
    signal.alarm(max(1, int(args.timeout)))

    out = Path(args.out or tempfile.mkdtemp(prefix="studio-session-"))
    out.mkdir(parents=True, exist_ok=True)
    shots = Path(args.shots) if args.shots else None
    if shots:
        shots.mkdir(parents=True, exist_ok=True)
    model = load_model(args.model)
    neutral = np.asarray(model.points[0], dtype=float)
    synth = Synthesizer(model)
    for mode in ("enhance", "stats", "auto"):  # compile the kernels, as serve() does
        synthesize_checked(synth, neutral, mode)
    app = create_app(model, synth)
    result: dict = {"model": str(args.model), "frame": list(model.frame_size), "pace": args.pace}
    from playwright.sync_api import sync_playwright

    steps = recipes(neutral)
    crops = {}
    with running(app) as url, sync_playwright() as p:
        browser = launch(p)
        page = browser.new_page(viewport={"width": 1300, "height": 960}, accept_downloads=True)
        page.set_default_timeout(30_000)
        page.goto(url + "/")
        page.wait_for_selector("body[data-ready='1']", timeout=120_000)
        person = Person(page, args.pace)
        seconds, shot_s = {}, 0.0
        t_all = time.perf_counter()
        for name, recipe in steps.items():
            t0 = time.perf_counter()
            page.click("#reset")
            page.evaluate("studio.idle()")
            perform(person, recipe)
            person.settle()
            for button, suffix in (("#export-png", "png"), ("#export-json", "json")):
                with page.expect_download() as dl:
                    page.click(button)
                dl.value.save_as(out / f"{name}.{suffix}")
            seconds[name] = round(time.perf_counter() - t0, 2)
            if shots:  # not the person's time
                t1 = time.perf_counter()
                page.uncheck("#show-points")
                crops[name] = face_crop(page, model, shots / f"studio-{name}.png")
                page.check("#show-points")
                shot_s += time.perf_counter() - t1
        wall = time.perf_counter() - t_all - shot_s
        result["session"] = {
            "seconds_each": seconds,
            "seconds_total": round(wall, 2),
            "drags": person.drags,
            "under_a_minute": wall < 60,
            "exports": str(out),
        }
        result["drawn"] = page.evaluate("studio.renders")
        result["page_errors"] = [e for e in page.evaluate("studio.errors") if "stale" not in e]
        if shots:
            page.click("#reset")
            page.uncheck("#show-points")
            page.evaluate("studio.idle()")
            crops = {"neutral": face_crop(page, model, out / "neutral-crop.png"), **crops}
            strip = np.concatenate([crops[k] for k in ("neutral", "smile", "frown", "wink")], 1)
            cv2.imwrite(
                str(shots / "studio-expressions.png"), strip, [cv2.IMWRITE_PNG_COMPRESSION, 9]
            )
            # The region overlay on the smile (points shown): it must follow the face.
            page.check("#show-points")
            perform(person, steps["smile"])
            page.check("#show-regions")
            page.evaluate("studio.idle()")
            face_crop(page, model, shots / "studio-regions.png", width=240)
            result["shots"] = sorted(str(f) for f in shots.glob("studio-*.png"))
        browser.close()

    import imageio.v3 as iio

    compare = {}
    for name in steps:
        doc = json.loads((out / f"{name}.json").read_text())
        pts = np.asarray(doc["points"][0], dtype=float)
        cli_png = out / f"{name}-cli.png"
        dt, line = cli_synthesize(args.model, out / f"{name}.json", cli_png)
        exported = iio.imread(out / f"{name}.png")[..., :3].astype(int)
        cli = iio.imread(cli_png)[..., :3].astype(int)
        diff = np.abs(exported - cli)
        moved = np.sqrt(((pts - neutral) ** 2).sum(1))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pose = float(np.abs(model.pose_similarity(pts) - [[1, 0, 0], [0, 1, 0]]).max())
        compare[name] = {
            "identical": bool(np.array_equal(exported, cli)),
            "mean_abs_diff": round(float(diff.mean()), 4),
            "max_abs_diff": int(diff.max()),
            "points_moved": int((moved > 0.5).sum()),
            "largest_move_px": round(float(moved.max()), 1),
            "pose_fit_deviation": pose,
            "cli_seconds": round(dt, 1),
            "cli_says": line,
        }
    result["cli_vs_export"] = compare
    signal.alarm(0)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
