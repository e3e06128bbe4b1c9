"""Writing an evaluation: report.json, report.md, side-by-side PNGs and a metrics plot."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from .figures import save_figure
from .io import atomic_path

__all__ = ["side_by_side", "write_report"]

_LOWER_IS_BETTER = {"sigma_error"}
_NEAR_ONE = {"detail", "sharpness", "flicker"}


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    scale = max(0.4, img.shape[1] / 500)
    cv2.rectangle(out, (0, 0), (img.shape[1], int(24 * scale)), (0, 0, 0), -1)
    cv2.putText(
        out,
        text,
        (4, int(17 * scale)),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.55 * scale,
        (255, 255, 255),
        1,
        cv2.LINE_AA,
    )
    return out


def side_by_side(
    images: dict[str, np.ndarray], zooms: Sequence[tuple[slice, slice]], zoom: int = 2
) -> np.ndarray:
    """Columns of labelled images, each followed by enlarged crops (nearest neighbour)."""
    cols = []
    for name, img in images.items():
        parts = [_label(img, name)]
        for ys, xs in zooms:
            crop = img[ys, xs]
            big = cv2.resize(crop, None, fx=zoom, fy=zoom, interpolation=cv2.INTER_NEAREST)
            width = img.shape[1]
            if big.shape[1] != width:
                big = cv2.resize(
                    big,
                    (width, round(big.shape[0] * width / big.shape[1])),
                    interpolation=cv2.INTER_NEAREST,
                )
            parts.append(big)
        cols.append(np.concatenate(parts, axis=0))
    sep = np.full((cols[0].shape[0], 4, 3), 255, np.uint8)
    row = [cols[0]]
    for c in cols[1:]:
        row += [sep, c]
    return np.concatenate(row, axis=1)


def _fmt(metric: str, value: float) -> str:
    return f"{value:.2f}" if metric == "psnr" else f"{value:.3f}"


def _best(metric: str, values: dict[str, float]) -> str:
    if metric in _NEAR_ONE:
        return min(values, key=lambda m: abs(np.log(max(values[m], 1e-12))))
    if metric in _LOWER_IS_BETTER:
        return min(values, key=values.get)
    return max(values, key=values.get)


def write_report(
    out_dir: str | os.PathLike,
    report: dict,
    per_frame: dict[str, dict],
    pictures: dict[str, np.ndarray],
) -> list[Path]:
    """Write report.json, report.md, the side-by-sides and metrics.png into ``out_dir``."""
    import imageio.v3 as iio
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    with atomic_path(out / "report.json") as tmp:
        tmp.write_text(json.dumps(report | {"per_frame": per_frame}, indent=1))
    written.append(out / "report.json")
    for name, img in pictures.items():
        with atomic_path(out / name) as tmp:
            iio.imwrite(tmp, img, extension=".png")
        written.append(out / name)

    metrics = [
        m
        for m in ("ssim", "psnr", "detail", "detail_corr", "sharpness", "sigma_error")
        if any(m in per_frame[mode] for mode in per_frame)
    ]
    fig, axes = plt.subplots(2, 3, figsize=(15, 7.5))
    frames = report["frames"]
    for ax, metric in zip(axes.ravel(), metrics, strict=False):
        for mode, values in per_frame.items():
            if metric in values:
                ax.plot(frames, values[metric], ".-", ms=3, lw=0.8, label=mode)
        ax.set_title(metric)
        ax.set_xlabel("frame")
        if metric in _NEAR_ONE:
            ax.axhline(1.0, color="k", lw=0.6, ls=":")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(
        f"{report['clip']}: {report['frames_evaluated']} held-out frames, "
        f"{report['prototypes']} prototypes",
        fontsize=10,
    )
    fig.tight_layout()
    written.append(save_figure(fig, out / "metrics.png"))

    modes = report["modes"]
    cols = [
        m
        for m in ("ssim", "psnr", "detail", "detail_corr", "sharpness", "sigma_error", "flicker")
        if any(m in modes[k] for k in modes)
    ]
    lines = [
        f"# Evaluation of `{report['clip']}`",
        "",
        f"{report['frames_evaluated']} held-out frames (every frame at least "
        f"{report['min_gap']} frames from all {report['prototypes']} prototypes"
        + (", an even sample" if report.get("sampled") else "")
        + "), "
        f"{report['regions']} regions. Each frame is synthesized from its own tracked "
        "control points and compared with the real frame on the luminance inside the "
        "face mask of the frame's geometry; both are in the neutral frame's head position "
        "(the real frame moved there by the similarity fitted on its stable points). "
        "`flicker` animates the whole clip by its own track.",
        "",
        "Means over frames (`detail`, `sharpness`, `flicker`: 1.0 = as real; "
        "`sigma_error`: lower is better):",
        "",
        "| mode | " + " | ".join(cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for mode, values in modes.items():
        lines.append(
            f"| {mode} | "
            + " | ".join(_fmt(c, values[c]["mean"]) if c in values else "" for c in cols)
            + " |"
        )
    contenders = [m for m in modes if m != "warp_only"]
    lines.append(
        "| **best (not warp_only)** | "
        + " | ".join(
            _best(c, {m: modes[m][c]["mean"] for m in contenders if c in modes[m]}) for c in cols
        )
        + " |"
    )
    lines += [
        "",
        "Medians and worst frames are in `report.json`; `metrics.png` plots every "
        "frame. `warp_only` is the real frame sent through the same two warps: the "
        "ceiling that resampling allows.",
        "",
    ]
    sweep = report.get("auto_threshold_sweep")
    if sweep:
        lines += [
            "`auto` uses `enhance` in a region whose largest weight is at least the "
            "threshold and `stats` elsewhere:",
            "",
            "| threshold | enhance regions | ssim | detail | detail_corr |",
            "|---|---|---|---|---|",
        ]
        for th, v in sweep.items():
            lines.append(
                f"| {th} | {100 * v['enhance_fraction']:.0f}% | {v['ssim']:.3f} | "
                f"{v['detail']:.3f} | {v['detail_corr']:.3f} |"
            )
        lines.append("")
    for name in pictures:
        lines += [f"![{name}]({name})", ""]
    lines += ["![metrics](metrics.png)", ""]
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text("\n".join(lines))
    written.append(out / "report.md")
    return written
