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
    "skin_patches",
    "texture_figures",
    "texture_flip_figure",
    "texture_flip_gif",
    "texture_flow_figure",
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


def _save_bytes(data: bytes, path: str | os.PathLike) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path


def write_inspection(
    model: ActorModel,
    out_dir: str | os.PathLike,
    extra: dict[str, Figure | bytes] | None = None,
) -> list[Path]:
    """Write every inspection picture into ``out_dir``; returns the paths written.

    ``extra`` adds figures (saved as PNG) or finished files (bytes, such as
    an animated GIF) under the names given.
    """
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
    return [
        _save_bytes(fig, out_dir / name)
        if isinstance(fig, bytes)
        else save_figure(fig, out_dir / name)
        for name, fig in figures.items()
    ]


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
        align=model.config.align,
    )
    return reference_figure(model, image, index)


# ------------------------------------------------------------------ texture alignment
def skin_patches(
    scheme, reference: np.ndarray, size: float
) -> dict[str, list[tuple[int, int, int]]]:
    """Square patches ``(x centre, y centre, side)`` on the forehead and the cheeks.

    Placed from the reference shape: for ``dlib68`` the forehead patches lie
    halfway between the brows and the forehead arc (above the inner brows
    and between them), a cheek patch at the centroid of the lower outer eye
    corner, the nostril and the jaw; for other schemes at fixed fractions of
    the face outline's box.  Their side is 12 % of the face's size
    (:func:`facedetail.alignment.face_size`).  These are skin that mouth and
    eye expressions leave almost still: where residual texture misalignment
    is measured and shown.

    Examples
    --------
    >>> from facedetail.landmarks import scheme_for
    >>> pts = np.array([[0, 0], [100, 0], [100, 120], [0, 120.0]])
    >>> sorted(skin_patches(scheme_for(4), pts, 100.0))
    ['cheek', 'forehead']
    """
    side = max(4, round(0.12 * size) // 2 * 2)
    ref = np.asarray(reference, dtype=np.float64)
    if scheme.name == "dlib68":
        brow = ref[17:27]
        arc = ref[scheme.n_points :]
        y = 0.5 * (brow[:, 1].mean() + arc[len(arc) // 2 - 1 : len(arc) // 2 + 2, 1].mean())
        forehead = [(int(x), int(y), side) for x in np.linspace(ref[19, 0], ref[24, 0], 3)]
        cheeks = []
        for eye, nose, jaw in ((41, 31, 3), (46, 35, 13)):
            c = (ref[eye] + ref[nose] + ref[jaw]) / 3
            cheeks.append((int(c[0]), int(c[1]), side))
        return {"forehead": forehead, "cheek": cheeks}
    outline = scheme.outline(ref)
    (x0, y0), (x1, y1) = outline.min(axis=0), outline.max(axis=0)
    w, h = x1 - x0, y1 - y0
    return {
        "forehead": [(int(x0 + f * w), int(y0 + 0.2 * h), side) for f in (0.35, 0.5, 0.65)],
        "cheek": [(int(x0 + f * w), int(y0 + 0.6 * h), side) for f in (0.25, 0.75)],
    }


def _patch(img: np.ndarray, patch: tuple[int, int, int]) -> np.ndarray:
    x, y, s = patch
    h, w = img.shape[:2]
    x0, y0 = min(max(x - s // 2, 0), max(w - s, 0)), min(max(y - s // 2, 0), max(h - s, 0))
    return img[y0 : y0 + s, x0 : x0 + s]


def flow_colours(flow: np.ndarray, limit: float) -> np.ndarray:
    """RGB of a flow field: hue is the direction, brightness the magnitude (``limit`` is white).

    Examples
    --------
    >>> rgb = flow_colours(np.zeros((2, 2, 2)), 1.0)
    >>> rgb.shape, float(rgb.max())
    ((2, 2, 3), 0.0)
    """
    from matplotlib.colors import hsv_to_rgb

    flow = np.asarray(flow, dtype=np.float64)
    mag = np.linalg.norm(flow, axis=-1)
    hue = (np.arctan2(flow[..., 1], flow[..., 0]) / (2 * np.pi)) % 1.0
    value = np.clip(mag / max(limit, 1e-9), 0, 1)
    return hsv_to_rgb(np.stack([hue, np.ones_like(hue), value], axis=-1))


def texture_flow_figure(
    flows: np.ndarray,
    face: np.ndarray,
    neutral: np.ndarray,
    names: list[str],
    applied: bool,
    limit: float | None = None,
) -> Figure:
    """The residual texture flow of every prototype, colour-coded, over the face.

    Parameters
    ----------
    flows : ndarray, shape (n, H, W, 2)
        The texture flow of every prototype (the neutral's is zero).
    face : ndarray of bool, shape (H, W)
    neutral : ndarray, shape (H, W)
        The neutral's luminance, shown faintly underneath.
    names : list of str
        Prototype names, for the titles.
    applied : bool
        Whether the model uses the flow (said in the title).
    limit : float, optional
        Magnitude (px) shown white (default: the largest).

    Hue is the direction the texture is fetched from, brightness the
    magnitude; arrows on a sparse grid; each title gives the median
    magnitude inside the face and the maximum.
    """
    n = len(flows)
    mag = np.linalg.norm(flows, axis=-1)
    limit = float(mag.max()) if limit is None else limit
    limit = max(limit, 1e-3)
    cols = min(n, 6)
    rows = int(np.ceil(n / cols)) + 1
    h, w = face.shape
    fig, axes = _subplots(rows, cols, figsize=(2.2 * cols, 2.2 * rows * h / w + 0.5), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    grey = neutral
    for i in range(n):
        ax = axes.ravel()[i]
        rgb = flow_colours(flows[i], limit)
        shown = 0.35 * np.clip(grey, 0, 1)[..., None] + 0.65 * rgb * face[..., None]
        ax.imshow(np.clip(shown, 0, 1))
        step = max(4, min(h, w) // 24)
        ys, xs = np.mgrid[step // 2 : h : step, step // 2 : w : step]
        keep = face[ys, xs] & (mag[i][ys, xs] > 0.05 * limit)
        if keep.any():
            f = flows[i][ys, xs][keep]
            ax.quiver(
                xs[keep],
                ys[keep],
                f[:, 0],
                f[:, 1],
                color="white",
                angles="xy",
                scale_units="xy",
                scale=limit / step,
                width=0.004,
            )
        med = float(np.median(mag[i][face]))
        ax.set_title(
            f"{'neutral: ' if i == 0 else ''}{names[i]}\n"
            f"median {med:.2f}, max {float(mag[i].max()):.2f} px",
            fontsize=7,
        )
    # The colour wheel: what direction each hue means.
    ax = axes[-1, 0]
    yy, xx = np.mgrid[-1:1:101j, -1:1:101j]
    wheel = flow_colours(np.stack([xx, yy], axis=-1) * limit, limit)
    wheel[np.hypot(xx, yy) > 1] = 1.0
    ax.imshow(wheel, extent=(-limit, limit, limit, -limit))
    ax.axis("on")
    ax.set_title(f"colour key (white = {limit:.2f} px)", fontsize=7)
    ax.tick_params(labelsize=6)
    state = "applied in this model" if applied else "NOT applied: the model was built without it"
    fig.suptitle(
        "residual texture flow onto the neutral (arrows: where each pixel's texture is fetched "
        f"from, x{step / limit:.0f}); {state}",
        fontsize=9,
    )
    fig.tight_layout()
    return fig


def _anaglyph(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a`` in red, ``b`` in green and blue: where they agree it is grey."""
    return np.stack([a, b, b], axis=-1)


def _display(patch: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return np.clip((patch - lo) / max(hi - lo, 1e-6), 0, 1)


def _standardized(patch: np.ndarray, spread: float = 2.5) -> np.ndarray:
    """A patch's fine texture (less a σ = 6 px blur), ±``spread`` σ over 0..1.

    Each patch on its own scale: an exposure or shading difference between
    prototype and neutral does not hide where their texture lies.
    """
    from scipy import ndimage

    patch = np.asarray(patch, dtype=np.float64)
    fine = patch - ndimage.gaussian_filter(patch, 6.0, mode="reflect")
    return np.clip(0.5 + fine / (2 * spread * (fine.std() + 1e-9)), 0, 1)


def _display_patch(patch: tuple[int, int, int], scale: int) -> tuple[int, int, int]:
    x, y, side = patch
    return x, y, side * scale


def texture_flip_figure(
    neutral: np.ndarray,
    before: np.ndarray,
    after: np.ndarray,
    patches: dict[str, list[tuple[int, int, int]]],
    name: str,
    scale: int = 3,
) -> Figure:
    """Forehead and cheek patches of a prototype against the neutral, before and after.

    Columns: the neutral, the prototype before texture alignment, after it
    (their fine texture, each patch standardized on its own: see
    :func:`_standardized`), and the neutral (red) over the prototype (cyan)
    before and after, in which misaligned texture shows as coloured fringes
    and aligned texture as grey.  The patches are ``scale`` times the side of
    the measurement patches, around the same centres.  Each title gives the
    correlation of the prototype's fine texture with the neutral's.
    """
    rows = [(g, p[0 if g == "cheek" else len(p) // 2]) for g, p in patches.items()]
    fig, axes = _subplots(len(rows), 5, figsize=(13, 3.1 * len(rows)), squeeze=False)
    for r, (group, patch) in enumerate(rows):
        shown_patch = _display_patch(patch, scale)
        n, b, a = (_standardized(_patch(img, shown_patch)) for img in (neutral, before, after))
        corr = [float(np.corrcoef(n.ravel(), x.ravel())[0, 1]) for x in (b, a)]
        shown = [
            (n, "neutral"),
            (b, f"{name} before\ncorr with neutral {corr[0]:.3f}"),
            (a, f"{name} after\ncorr with neutral {corr[1]:.3f}"),
            (_anaglyph(n, b), "neutral red / before cyan"),
            (_anaglyph(n, a), "neutral red / after cyan"),
        ]
        for c, (img, title) in enumerate(shown):
            ax = axes[r, c]
            ax.imshow(img, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
            ax.set_title(f"{group}: {title}", fontsize=8)
            ax.axis("off")
    fig.suptitle(
        "texture alignment: a prototype against the neutral, fine texture of the same "
        "reference-geometry patch",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def texture_flip_gif(
    neutral: np.ndarray,
    before: np.ndarray,
    after: np.ndarray,
    patch: tuple[int, int, int],
    zoom: int = 3,
    scale: int = 3,
) -> bytes:
    """An animated GIF flipping neutral and prototype: left before, right after alignment.

    Two frames, 0.6 s each, looping: frame 1 shows the neutral on both
    sides, frame 2 the prototype (before texture alignment on the left,
    after it on the right).  Texture that stands still in the flip is aligned.
    The patch is ``scale`` times the measurement patch, shown ``zoom`` times,
    its luminance stretched over the neutral's 1st to 99th percentile.
    """
    import cv2
    import imageio.v3 as iio

    shown = _display_patch(patch, scale)
    n, b, a = (_patch(img, shown) for img in (neutral, before, after))
    lo, hi = np.percentile(n, [1, 99])
    n, b, a = (
        cv2.resize(
            (_display(x, lo, hi) * 255).astype(np.uint8),
            None,
            fx=zoom,
            fy=zoom,
            interpolation=cv2.INTER_NEAREST,
        )
        for x in (n, b, a)
    )
    gap = np.full((n.shape[0], 6), 255, np.uint8)

    def label(img: np.ndarray, text: str) -> np.ndarray:
        img = img.copy()
        cv2.putText(img, text, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, 0, 3, cv2.LINE_AA)
        cv2.putText(img, text, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, 255, 1, cv2.LINE_AA)
        return img

    frames = [
        np.concatenate([label(n, "neutral"), gap, label(n, "neutral")], axis=1),
        np.concatenate([label(b, "before"), gap, label(a, "after")], axis=1),
    ]
    return iio.imwrite("<bytes>", np.stack(frames), extension=".gif", duration=600, loop=0)


def _source_frames(model: ActorModel) -> list[np.ndarray] | None:
    """The prototypes' frames read again from the model's source, or None if it changed."""
    from .errors import InputError
    from .io import open_source

    try:
        source = open_source(model.source)
    except InputError:
        return None
    if source.size != tuple(model.frame_size):
        return None
    if max(model.prototype_frames) >= len(source):
        return None
    frames = source.read(list(model.prototype_frames))
    if not np.array_equal(frames[0], model.neutral_frame):
        return None
    return frames


def texture_figures(model: ActorModel) -> dict[str, Figure | bytes] | None:
    """``texture_flow.png``, ``texture_flip.png`` and the flip GIFs, or None without the source.

    The prototypes are aligned again from the source clip, with the
    texture flow (whatever the model was built with): the flow of each
    prototype, and the prototype whose flow is largest on the forehead and
    cheek patches flipped against the neutral before and after.
    """
    from .alignment import (
        align_prototypes,
        face_size,
        normalize_tone,
        rgb_to_ycc,
        warp_to_reference,
    )

    frames = _source_frames(model)
    if frames is None:
        return None
    cfg = model.config
    al = align_prototypes(
        frames,
        model.points,
        model.scheme,
        reference=cfg.reference,
        margin=cfg.margin,
        warp_params=cfg.warp,
        interpolation=cfg.interpolation,
        texture="flow",
    )
    if al.box != tuple(model.box):
        return None
    flows = al.texture_flow
    patches = skin_patches(model.scheme, model.reference, face_size(model.face_mask))
    mag = np.linalg.norm(flows, axis=-1)
    on_patches = [
        np.mean([_patch(m, p).mean() for ps in patches.values() for p in ps]) for m in mag
    ]
    index = int(np.argmax(on_patches))
    before, _ = warp_to_reference(
        frames[index],
        al.points[index],
        al.reference,
        al.segments,
        al.similarities[index],
        al.box,
        cfg.warp,
        cfg.interpolation,
    )
    luma = np.stack([rgb_to_ycc(x)[..., 0] for x in (al.images[0], before, al.images[index])])
    luma = normalize_tone(luma, model.skin_mask, "match")  # the flip shows texture, not exposure
    name = model.prototype_names[index]
    out: dict[str, Figure | bytes] = {
        "texture_flow.png": texture_flow_figure(
            flows,
            model.face_mask,
            model.images[0, ..., 0],
            model.prototype_names,
            cfg.texture == "flow",
        ),
        "texture_flip.png": texture_flip_figure(*luma, patches, name),
    }
    for group, ps in patches.items():
        out[f"texture_flip_{group}.gif"] = texture_flip_gif(
            *luma, ps[0 if group == "cheek" else len(ps) // 2]
        )
    return out
