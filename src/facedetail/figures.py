"""Pictures of every analysis step (thesis Figures 15, 18, 20, 21), for ``facedetail inspect``.

Each function takes a model (and arrays) and returns a matplotlib figure;
:func:`write_inspection` saves them as PNGs.  Figures are made with
matplotlib's object API (:class:`~matplotlib.figure.Figure`), never pyplot, so
importing facedetail selects no backend and leaves a user's matplotlib alone.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from .actor import ActorModel
from .alignment import ycc_to_rgb
from .io import atomic_path
from .regions import tile_edges

__all__ = [
    "correlation_figure",
    "motion_figure",
    "prototypes_figure",
    "pyramid_figure",
    "reference_figure",
    "reference_picture",
    "regions_figure",
    "selection_figure",
    "write_inspection",
]


def _subplots(*grid: int, **kwargs):
    """``pyplot.subplots`` without pyplot: a new Figure and its axes."""
    figsize = kwargs.pop("figsize", None)
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*grid, **kwargs)


def _rgb(model: ActorModel, i: int) -> np.ndarray:
    return np.clip(ycc_to_rgb(model.images[i]), 0, 1)


def _tile_image(model: ActorModel, values: np.ndarray) -> np.ndarray:
    """Expand a (G, G) tile array to canvas pixels."""
    rows, cols = tile_edges(model.canvas_shape, model.config.grid)
    r = np.repeat(np.arange(len(rows) - 1), np.diff(rows))
    c = np.repeat(np.arange(len(cols) - 1), np.diff(cols))
    return values[r][:, c]


def region_colours(n: int) -> np.ndarray:
    """``n`` distinguishable RGB colours."""
    cmap = matplotlib.colormaps["tab20" if n > 10 else "tab10"]
    return np.array([cmap(i % cmap.N)[:3] for i in range(n)])


def _most_expressive(model: ActorModel) -> int:
    motion = np.linalg.norm(model.tile_motion - model.tile_motion[0], axis=-1)
    return int(np.argmax((motion * model.tile_face).sum(axis=(1, 2))))


def prototypes_figure(model: ActorModel) -> Figure:
    """All aligned, tone-normalized prototypes (Figure 20)."""
    n = model.n_prototypes
    cols = min(n, 6)
    rows = int(np.ceil(n / cols))
    h, w = model.canvas_shape
    fig, axes = _subplots(rows, cols, figsize=(2.2 * cols, 2.2 * rows * h / w + 0.4), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for i in range(n):
        ax = axes.ravel()[i]
        ax.imshow(_rgb(model, i))
        ax.set_title(("neutral: " if i == 0 else "") + model.prototype_names[i], fontsize=8)
    fig.suptitle(
        f"{n} prototypes aligned to the {model.config.reference} shape (tone: {model.config.tone})",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def regions_figure(model: ActorModel) -> Figure:
    """The region map over the neutral face (Figure 21)."""
    labels = _tile_image(model, model.regions)
    colours = region_colours(model.n_regions)
    base = _rgb(model, 0)
    overlay = base.copy()
    inside = labels >= 0
    overlay[inside] = 0.45 * base[inside] + 0.55 * colours[labels[inside]]
    edges = np.zeros(labels.shape, bool)
    edges[:-1] |= labels[:-1] != labels[1:]
    edges[:, :-1] |= labels[:, :-1] != labels[:, 1:]
    overlay[edges] = 0.0
    fig, axes = _subplots(1, 2, figsize=(10, 5.6))
    axes[0].imshow(base)
    axes[0].set_title("neutral face (reference geometry)")
    axes[1].imshow(overlay)
    for r in range(model.n_regions):
        ys, xs = np.nonzero(labels == r)
        axes[1].text(
            xs.mean(),
            ys.mean(),
            str(r),
            ha="center",
            va="center",
            fontsize=9,
            color="white",
            weight="bold",
            bbox={"facecolor": "black", "alpha": 0.5, "pad": 1, "lw": 0},
        )
    axes[1].set_title(
        f"{model.n_regions} regions by normalized cuts "
        f"({model.config.grid}x{model.config.grid} tiles)"
    )
    for ax in axes:
        ax.axis("off")
    fig.tight_layout()
    return fig


def correlation_figure(model: ActorModel) -> Figure:
    """Mean within-region correlation of every tile (Figure 15)."""
    within = _tile_image(model, np.where(model.tile_face, model.within, np.nan))
    fig, ax = _subplots(figsize=(6, 6))
    ax.imshow(model.images[0, ..., 0], cmap="gray", vmin=0, vmax=1)
    im = ax.imshow(
        within, cmap="magma", vmin=np.nanpercentile(model.within, 2), vmax=1.0, alpha=0.85
    )
    fig.colorbar(im, ax=ax, fraction=0.046, label="mean correlation with own region")
    ax.set_title(f"within-region correlation (mean {np.nanmean(model.within):.3f})")
    ax.axis("off")
    fig.tight_layout()
    return fig


def pyramid_figure(model: ActorModel, index: int | None = None) -> Figure:
    """The 17 pyramid bands of one prototype (Figure 18)."""
    index = _most_expressive(model) if index is None else index
    pyr = model.pyramid()
    bands = pyr.decompose(model.images[index, ..., 0].astype(np.float64))
    n_rows = 1 + pyr.levels
    fig, axes = _subplots(n_rows + 1, 4, figsize=(10, 2.6 * (n_rows + 1)), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for k, (name, band) in enumerate(zip(pyr.band_names[:-1], bands[:-1], strict=True)):
        ax = axes[k // 4, k % 4]
        lim = 3 * band.std() + 1e-9
        ax.imshow(band, cmap="gray", vmin=-lim, vmax=lim)
        ax.set_title(f"{name}°  ({band.shape[1]}x{band.shape[0]})", fontsize=8)
    axes[n_rows, 0].imshow(bands[-1], cmap="gray")
    axes[n_rows, 0].set_title(
        f"{pyr.band_names[-1]} ({bands[-1].shape[1]}x{bands[-1].shape[0]})", fontsize=8
    )
    axes[n_rows, 1].imshow(model.images[index, ..., 0], cmap="gray", vmin=0, vmax=1)
    axes[n_rows, 1].set_title("luminance", fontsize=8)
    err = np.abs(pyr.collapse(bands) - model.images[index, ..., 0]).max()
    axes[n_rows, 2].text(0, 0.5, f"collapse error\n{err:.1e}", fontsize=10)
    fig.suptitle(f"steerable pyramid of {model.prototype_names[index]} (±3σ per band)", fontsize=10)
    fig.tight_layout()
    return fig


def motion_figure(model: ActorModel, index: int | None = None) -> Figure:
    """Tile motion of one prototype relative to the neutral, over the neutral."""
    index = _most_expressive(model) if index is None else index
    rows, cols = tile_edges(model.canvas_shape, model.config.grid)
    yc = (rows[:-1] + rows[1:]) / 2
    xc = (cols[:-1] + cols[1:]) / 2
    xx, yy = np.meshgrid(xc, yc)
    d = model.tile_motion[index] - model.tile_motion[0]
    step = max(1, model.config.grid // 21)
    face = np.zeros_like(model.tile_face)
    face[::step, ::step] = model.tile_face[::step, ::step]
    fig, axes = _subplots(1, 2, figsize=(10, 5.6))
    axes[0].imshow(_rgb(model, index))
    axes[0].set_title(model.prototype_names[index])
    axes[1].imshow(_rgb(model, 0))
    axes[1].quiver(
        xx[face],
        yy[face],
        d[face][:, 0],
        d[face][:, 1],
        color="yellow",
        angles="xy",
        scale_units="xy",
        scale=1,
        width=0.002,
    )
    axes[1].set_title("where each tile's pixels come from, vs the neutral (px)")
    for ax in axes:
        ax.axis("off")
    fig.tight_layout()
    return fig


def selection_figure(model: ActorModel) -> Figure:
    """Eq 5 against the region count, and the normalized cut's eigenvalues."""
    fig, axes = _subplots(1, 2, figsize=(10, 3.8))
    n = model.region_candidates
    axes[0].plot(n, model.region_scores, "o-", label="eq 5 score")
    best = int(np.argmin(model.region_scores))
    axes[0].plot(n[best], model.region_scores[best], "r*", ms=14, label=f"chosen: {n[best]}")
    axes[0].set_xlabel("regions")
    axes[0].set_ylabel(f"k1·n + k2·(1 − cor), k1={model.config.k1:g}, k2={model.config.k2:g}")
    ax2 = axes[0].twinx()
    ax2.plot(n, model.region_cor, "s--", color="gray", ms=3)
    ax2.set_ylabel("cor (mean within-region correlation)", color="gray")
    axes[0].legend(loc="upper center")
    axes[1].plot(np.arange(1, len(model.eigenvalues) + 1), 1 - model.eigenvalues, "o-")
    axes[1].set_xlabel("eigenvector")
    axes[1].set_ylabel("λ of (D − W) y = λ D y")
    axes[1].set_title("normalized-cut spectrum")
    fig.tight_layout()
    return fig


def reference_figure(model: ActorModel, neutral_aligned: np.ndarray, index: int) -> Figure:
    """One prototype aligned to the neutral's shape and to the mean shape, side by side."""
    fig, axes = _subplots(1, 2, figsize=(9, 5))
    axes[0].imshow(np.clip(neutral_aligned, 0, 1))
    axes[0].set_title(f"{model.prototype_names[index]} on the neutral's shape")
    axes[1].imshow(_rgb(model, index))
    axes[1].set_title(f"on the {model.config.reference} shape (used)")
    for ax in axes:
        ax.axis("off")
    fig.suptitle("reference geometry: an open mouth needs room for its interior", fontsize=10)
    fig.tight_layout()
    return fig


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 110) -> Path:
    """Save a figure as PNG atomically and close it."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    return path


def write_inspection(
    model: ActorModel, out_dir: str | os.PathLike, extra: dict[str, Figure] | None = None
) -> list[Path]:
    """Write every inspection picture into ``out_dir``; returns the paths written."""
    out_dir = Path(out_dir)
    figures = {
        "prototypes.png": prototypes_figure(model),
        "regions.png": regions_figure(model),
        "correlation.png": correlation_figure(model),
        "pyramid.png": pyramid_figure(model),
        "motion.png": motion_figure(model),
        "region_count.png": selection_figure(model),
        **(extra or {}),
    }
    return [save_figure(fig, out_dir / name) for name, fig in figures.items()]


def reference_picture(model: ActorModel) -> Figure | None:
    """The most open-mouth prototype on the neutral's shape beside the shape used, or None.

    The frame is read again from the model's source clip; None when the
    source is no longer readable, is no longer the clip the model was built
    from (its neutral frame differs from the model's), or when the most open
    mouth is the neutral.
    """
    from .alignment import warp_to_reference
    from .errors import InputError
    from .io import open_source

    try:
        source = open_source(model.source)
    except InputError:
        return None
    pts = model.canvas_points
    opening = model.scheme.mouth_opening(pts)
    if np.isnan(opening).all():
        opening = np.linalg.norm(pts - pts[0], axis=-1).mean(axis=-1)
    index = int(np.argmax(opening))
    if index == 0 or model.prototype_frames[index] >= len(source):
        return None
    if source.size != tuple(model.frame_size):
        return None
    neutral, frame = source.read([model.prototype_frames[0], model.prototype_frames[index]])
    if not np.array_equal(neutral, model.neutral_frame):
        return None
    image, _ = warp_to_reference(
        frame,
        pts[index],
        pts[0],
        model.segments,
        model.similarities[index],
        model.box,
        model.config.warp,
        model.config.interpolation,
    )
    return reference_figure(model, image, index)
