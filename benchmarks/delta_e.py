"""Where the detail modes' CIEDE2000 gap to ``regional_blend`` comes from (issue 12).

Usage::

    PYTHONPATH=src python benchmarks/delta_e.py MODEL.fdm:TRACK.npz:CLIP.mp4 [...]
        [--max-frames 12] [--modes matched regional_blend blend enhance auto]

On the held-out frames :func:`facedetail.evaluation.run_evaluation` scores
(:func:`facedetail.evaluation.held_out_frames`, ``min_gap`` 5), every mode is
synthesized from the frame's own points and compared with the real frame in
the neutral's head position, inside the face mask, as the evaluation does:

- ``delta_e``: the evaluation's mean CIEDE2000;
- ``lightness_only``: the same with the synthesized a*, b* replaced by the
  real ones (what the lightness error alone costs);
- ``chroma_only``: with the synthesized L* replaced by the real one;
- ``blurred``: both images' CIELAB blurred by a Gaussian of σ 2 px first (the
  gap left when the finest texture is not compared);
- ``detail``, ``detail_corr``: the evaluation's high-band energy ratio and
  correlation, and ``band_error``: ``detail + 1 - 2 detail_corr √detail``, the
  high bands' squared error over the real energy that those two imply;
- ``corr_needed_at_0.9``: the correlation a mode keeping 0.9 of the detail
  would need for the ``band_error`` of ``regional_blend``.

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np

MODES = ("matched", "regional_blend", "blend", "enhance", "auto")


def measure(model_path: str, track_path: str, clip: str, max_frames: int, modes) -> dict:
    from skimage.color import deltaE_ciede2000

    from facedetail.evaluation import Evaluator, held_out_frames
    from facedetail.io import open_source, read_track
    from facedetail.model_file import load_model
    from facedetail.synthesis import Synthesizer

    model = load_model(model_path)
    track = read_track(track_path)
    source = open_source(clip)
    synth = Synthesizer(model)
    ev = Evaluator(model, synth)
    idx = held_out_frames(len(source), model.prototype_frames, track.found, 5, max_frames)

    def blur(lab: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(lab.astype(np.float32), (0, 0), 2.0)

    rows: dict[str, list[list[float]]] = {m: [] for m in modes}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for frame, points in zip(source.read(idx), track.points[idx], strict=True):
            truth = ev.truth(ev.pose_normalized(frame, points), points)
            mask = truth.mask
            for mode in modes:
                out = synth.synthesize(points, mode)[0]
                lab = ev._lab(out)
                light, chroma = lab.copy(), lab.copy()
                light[..., 1:] = truth.lab[..., 1:]
                chroma[..., 0] = truth.lab[..., 0]
                scores = ev.compare(out, truth)
                rows[mode].append(
                    [
                        float(deltaE_ciede2000(truth.lab, lab)[mask].mean()),
                        float(deltaE_ciede2000(truth.lab, light)[mask].mean()),
                        float(deltaE_ciede2000(truth.lab, chroma)[mask].mean()),
                        float(deltaE_ciede2000(blur(truth.lab), blur(lab))[mask].mean()),
                        scores["detail"],
                        scores["detail_corr"],
                    ]
                )
    out: dict = {"model": Path(model_path).stem, "frames": [int(i) for i in idx], "modes": {}}
    names = ("delta_e", "lightness_only", "chroma_only", "blurred", "detail", "detail_corr")
    for mode in modes:
        mean = np.mean(rows[mode], axis=0)
        r = {n: round(float(v), 4) for n, v in zip(names, mean, strict=True)}
        d, rho = r["detail"], r["detail_corr"]
        r["band_error"] = round(d + 1 - 2 * rho * np.sqrt(d), 4)
        out["modes"][mode] = r
    if "regional_blend" in out["modes"]:
        target = out["modes"]["regional_blend"]["band_error"]
        out["corr_needed_at_0.9"] = round((1.9 - target) / (2 * np.sqrt(0.9)), 4)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="MODEL.fdm:TRACK.npz:CLIP.mp4")
    ap.add_argument("--max-frames", type=int, default=12)
    ap.add_argument("--modes", nargs="+", default=list(MODES))
    args = ap.parse_args(argv)
    result = []
    for run in args.runs:
        model, track, clip = run.split(":")
        result.append(measure(model, track, clip, args.max_frames, args.modes))
        print(json.dumps(result[-1]), file=sys.stderr, flush=True)
    print(json.dumps({"runs": result}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
