"""Track faces with MediaPipe's face mesh: the script that runs INSIDE the mediapipe venv.

facedetail never imports MediaPipe: it pins numpy 1.26, which the project's
Python does not have.  This script is the whole interface: it reads images
(PNG files, or every frame of a video) and writes one JSON object of 478
landmarks (``refine_landmarks=True``: the iris centres are 468 and 473) per
image, in pixels, or ``null`` where no face was found.  It only needs
``mediapipe==0.10.21`` and ``opencv-contrib-python==4.11.0.86``::

    python -m venv /tmp/mp-venv
    /tmp/mp-venv/bin/pip install mediapipe==0.10.21 opencv-contrib-python==4.11.0.86

Usage::

    /tmp/mp-venv/bin/python benchmarks/_mediapipe_tracker.py OUT.json IMAGE.png [IMAGE.png ...]
    /tmp/mp-venv/bin/python benchmarks/_mediapipe_tracker.py OUT.json --list FILE_OF_PATHS
    /tmp/mp-venv/bin/python benchmarks/_mediapipe_tracker.py OUT.json CLIP.mp4

Every image is tracked on its own (``static_image_mode=True``): a video's
frames do not borrow from their neighbours, so synthesized and real frames
are measured alike.  The output is ``{"landmarks": [...], "names": [...]}``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import mediapipe as mp
import numpy as np


def _images(args: list[str]):
    if args[0] == "--list":
        paths = [p for p in Path(args[1]).read_text().splitlines() if p.strip()]
    else:
        paths = args
    if len(paths) == 1 and Path(paths[0]).suffix.lower() in (".mp4", ".mov", ".avi", ".mkv"):
        cap = cv2.VideoCapture(paths[0])
        k = 0
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            yield f"{paths[0]}#{k}", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            k += 1
        return
    for p in paths:
        bgr = cv2.imread(p, cv2.IMREAD_COLOR)
        if bgr is None:
            raise SystemExit(f"cannot read {p}")
        yield p, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    out, names, marks = Path(argv[0]), [], []
    with mp.solutions.face_mesh.FaceMesh(
        static_image_mode=True, max_num_faces=1, refine_landmarks=True
    ) as mesh:
        for name, rgb in _images(argv[1:]):
            h, w = rgb.shape[:2]
            res = mesh.process(np.ascontiguousarray(rgb))
            names.append(name)
            if not res.multi_face_landmarks:
                marks.append(None)
                continue
            lm = res.multi_face_landmarks[0].landmark
            marks.append([[p.x * w, p.y * h] for p in lm])
    out.write_text(json.dumps({"names": names, "landmarks": marks}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
