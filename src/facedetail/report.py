"""Writing an evaluation: report.json, report.md, side-by-side PNGs and a metrics plot."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from matplotlib.figure import Figure

from .evaluation import ERROR_METRICS, METRICS, RATIO_METRICS
from .figures import save_figure
from .io import atomic_path

__all__ = ["side_by_side", "write_report"]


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
    if metric in RATIO_METRICS:
        return min(values, key=lambda m: abs(np.log(max(values[m], 1e-12))))
    if metric in ERROR_METRICS:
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

    metrics = [  # per frame: every metric but flicker, which is one number per clip
        m for m in METRICS if any(m in per_frame[mode] for mode in per_frame)
    ]
    cols = (len(metrics) + 1) // 2
    fig = Figure(figsize=(5 * cols, 7.5))
    axes = fig.subplots(2, cols, squeeze=False)
    frames = report["frames"]
    for ax, metric in zip(axes.ravel(), metrics, strict=False):
        for mode, values in per_frame.items():
            if metric in values:
                ax.plot(frames, values[metric], ".-", ms=3, lw=0.8, label=mode)
        ax.set_title(metric)
        ax.set_xlabel("frame")
        if metric in RATIO_METRICS:
            ax.axhline(1.0, color="k", lw=0.6, ls=":")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(
        f"{report['clip']}: {report['frames_evaluated']} held-out frames, "
        f"{report['prototypes']} prototypes",
        fontsize=10,
    )
    for ax in axes.ravel()[len(metrics) :]:
        ax.axis("off")
    fig.tight_layout()
    written.append(save_figure(fig, out / "metrics.png"))

    with atomic_path(out / "report.md") as tmp:
        tmp.write_text(report_markdown(report, list(pictures)))
    written.append(out / "report.md")
    return written


def goal_check(modes: dict) -> list[tuple[str, str, bool]]:
    """The project's goal, mode by mode: (mode, what, met)."""
    checks = []
    blend_corr = modes.get("blend", {}).get("detail_corr", {}).get("mean")
    regional_ssim = modes.get("regional_blend", {}).get("ssim", {}).get("mean")
    for mode in ("enhance", "stats", "auto", "matched"):
        if mode not in modes:
            continue
        m = modes[mode]
        checks.append(
            (mode, f"detail {m['detail']['mean']:.3f} >= 0.9", m["detail"]["mean"] >= 0.9)
        )
        if blend_corr is not None:
            checks.append(
                (
                    mode,
                    f"detail_corr {m['detail_corr']['mean']:.3f} >= blend's {blend_corr:.3f}",
                    m["detail_corr"]["mean"] >= blend_corr,
                )
            )
        if regional_ssim is not None:
            checks.append(
                (
                    mode,
                    f"ssim {m['ssim']['mean']:.3f} >= regional_blend's {regional_ssim:.3f} - 0.01",
                    m["ssim"]["mean"] >= regional_ssim - 0.01 - 1e-12,
                )
            )
    return checks


_WHY = (
    "Where `detail_corr` stays below `blend`'s: part of a real frame's fine detail belongs to "
    "that frame alone (compression noise, transient creases, the exact expression between two "
    "prototypes). Blending averages the prototypes' own parts away and interpolates between "
    "expressions; a prototype chosen whole (`enhance`, `stats`, `nearest`) brings the detail "
    "of an expression at least `min_gap` frames away at full strength, so choosing matches "
    "the real frame's detail only as well as the nearest prototype does. `matched` keeps the "
    "blend's structure and restores the energy by a per-tile gain."
)


def report_markdown(report: dict, pictures: Sequence[str]) -> str:
    """report.md from the summary in report.json."""
    modes = report["modes"]
    cols = [m for m in METRICS if any(m in modes[k] for k in modes)]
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
        "`flicker` animates the whole clip by its own track."
        + (
            f" Control points: {report['settings']['points']}."
            if "points" in report.get("settings", {})
            else ""
        ),
        "",
        "Means over frames (`detail`, `sharpness`, `lip_chroma`, `flicker`: 1.0 = as real; "
        "`sigma_error`, `delta_e` (CIEDE2000 in the face mask): lower is better):",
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
    checks = goal_check(modes)
    if checks:
        lines += [
            "Goal (detail ≥ 0.9, detail_corr at least blend's, SSIM within 0.01 of "
            "regional_blend's or above):",
            "",
            "| mode | check | met |",
            "|---|---|---|",
        ]
        lines += [f"| {m} | {what} | {'yes' if ok else '**no**'} |" for m, what, ok in checks]
        if not all(ok for _, _, ok in checks):
            lines += ["", _WHY]
        lines.append("")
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
    return "\n".join(lines)
