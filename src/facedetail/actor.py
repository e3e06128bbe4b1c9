"""The actor model and the offline pipeline that builds it (thesis chapter 3, 4.2.1, 4.2.3)."""

from __future__ import annotations

import math
import numbers
import time
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Literal, get_args

import numpy as np

from ._types import Progress
from .alignment import (
    align_prototypes,
    face_mask,
    fit_similarity,
    normalize_tone,
    rgb_to_ycc,
    skin_mask,
)
from .errors import InputError
from .landmarks import PointScheme
from .prototypes import expression_distances, normalized_shapes
from .pyramid import SteerablePyramid
from .regions import face_tiles, segment_regions, tile_correlation, tile_means
from .statistics import tile_sigma

__all__ = [
    "MAX_PROTOTYPES",
    "MIN_PROTOTYPES",
    "ActorModel",
    "BuildConfig",
    "PrototypeChoice",
    "build_actor_model",
    "build_from_track",
    "choose_prototypes",
    "resolve_frame",
]


Reference = Literal["mean", "neutral"]
Tone = Literal["match", "equalize", "none"]
Correlation = Literal["stacked", "x", "y", "mean"]
Interpolation = Literal["bicubic", "lanczos", "bilinear"]
Texture = Literal["none", "flow"]
Align = Literal["piecewise_affine", "beier_neely"]


@dataclass
class BuildConfig:
    """Parameters of the offline pipeline (all stored in the model file).

    Attributes
    ----------
    grid : int
        Tiles per side of the region and statistics grid (thesis: 64).
    levels : int
        Pyramid levels below H0 (thesis: 3).
    reference : {"mean", "neutral"}
        Reference geometry for alignment.
    tone : {"match", "equalize", "none"}
        Tone normalization (see :func:`facedetail.alignment.normalize_tone`).
    correlation : {"stacked", "x", "y", "mean"}
        How 2-D tile motion is correlated (see :mod:`facedetail.regions`).
    k1, k2 : float
        Eq 5 weights (thesis: 0.0005 and 0.5).
    max_regions : int
        Largest region count tried.
    warp : tuple of float
        Beier–Neely ``(a, b, p)`` (for ``align="beier_neely"``).
    interpolation : {"bicubic", "lanczos", "bilinear"}
        Resampling kernel for alignment.
    margin : float
        Canvas margin around the face, relative to the face's size.
    texture : {"none", "flow"}
        Texture alignment: ``"flow"`` registers every prototype's skin
        texture onto the neutral's by a small, smooth residual flow that
        leaves the eyes, brows, lips and moving skin alone, composed into
        the one resampling (see :func:`facedetail.alignment.residual_flow`).
        Off by default, decided on man-mouth and woman-eyes with ``facedetail
        evaluate --max-frames 8``: the texture of still skin lies closer to
        the neutral's (fine-texture correlation on the forehead 0.38 -> 0.48
        and 0.21 -> 0.32), blends keep more detail (+0.01-0.02), but SSIM
        fell in every mode (0.002-0.003 on man-mouth, 0.018-0.019 on
        woman-eyes, whose raised brows move the forehead less than the
        motion gate) and detail_corr by up to 0.04: the residual it removes
        is partly appearance the real frames share (head pitch, a forehead
        raised with the brows), which control points cannot bring back.
    align : {"piecewise_affine", "beier_neely"}
        How every prototype is warped onto the reference shape: affine on
        every triangle of the reference points' mesh, the same mesh the
        default synthesis warp uses (``SynthesisSettings(warp=
        "piecewise_affine")``), or Beier–Neely's field warp (``warp``).  With
        the same mesh both ways, a synthesis sends every reference pixel
        back to where the prototype had it; with two different warps the
        round trip does not cancel between the points.  Decided on man-mouth
        and woman-eyes (``facedetail evaluate --max-frames 12``, mode
        ``auto``: SSIM 0.955 -> 0.969 and 0.940 -> 0.963, detail_corr 0.735
        -> 0.819 and 0.630 -> 0.713, ΔE 1.22 -> 1.07 and 1.46 -> 1.26).
        Model files written before this field were aligned by Beier–Neely
        and load as such.

    Examples
    --------
    >>> BuildConfig(grid=32).validate()
    >>> try:
    ...     BuildConfig(levels=0).validate()
    ... except InputError as exc:
    ...     print(exc)
    --levels must be an integer in 1..6 (pyramid levels below H0), got 0
    """

    #: Bounds of the integer options, ``(low, high)`` inclusive (see :meth:`validate`).
    GRID_RANGE = (4, 128)
    LEVELS_RANGE = (1, 6)
    MAX_REGIONS_RANGE = (2, 64)
    #: Upper bounds of the Beier–Neely ``(a, b, p)`` (each must also be > 0).
    WARP_MAX = (100.0, 8.0, 4.0)

    grid: int = 64
    levels: int = 3
    reference: Reference = "mean"
    tone: Tone = "match"
    correlation: Correlation = "stacked"
    k1: float = 0.0005
    k2: float = 0.5
    max_regions: int = 24
    warp: tuple[float, float, float] = (2.0, 2.0, 0.5)
    interpolation: Interpolation = "bicubic"
    margin: float = 0.12
    texture: Texture = "none"
    align: Align = "piecewise_affine"

    def validate(self) -> None:
        """Refuse every field outside its sane bounds, before any work is done.

        * ``grid`` (``--grid``), an integer in 4..128: fewer than 4 tiles per
          side is no region map; the normalized cut's affinity has ``grid**4``
          entries, so memory grows as ``grid**4`` (``--grid 200`` needs 6 GB).
        * ``levels`` (``--levels``), an integer in 1..6: the pyramid needs one
          level, and every level halves the canvas (a 6-level pyramid needs a
          128-pixel canvas already; more levels add nothing but a tiny band).
        * ``reference``, ``tone``, ``correlation``, ``texture``, ``align`` (the
          flags of the same names) and ``interpolation``: one of their
          :class:`~typing.Literal` values (:data:`Reference`, :data:`Tone`,
          :data:`Correlation`, :data:`Texture`, :data:`Align`,
          :data:`Interpolation`).
        * ``k1``, ``k2`` (``--k1``, ``--k2``), finite and >= 0: eq 5 is a sum
          of costs; a negative or NaN weight makes it choose nonsense silently.
        * ``max_regions`` (``--max-regions``), an integer in 2..64: one region
          is no segmentation, and every count tried is a normalized cut
          (time grows quickly: 100 took 242 s, 1000 ran past 400 s).
        * ``warp``, three finite numbers ``(a, b, p)`` with ``0 < a <= 100``,
          ``0 < b <= 8``, ``0 < p <= 4``: the Beier–Neely weights
          ``(length**p / (a + dist))**b`` stay within floating point there
          (the paper uses a small ``a``, ``b`` in 0.5..2, ``p`` in 0..1).
        * ``margin``, finite in [0, 1]: a fraction of the face's size.

        NaN is refused everywhere (it compares false with every bound).

        Raises
        ------
        InputError
            Naming the command-line flag where one exists, with the value given.
        """
        self._check_int("grid", "--grid", self.GRID_RANGE, "tiles per side; memory grows as grid^4")
        self._check_int("levels", "--levels", self.LEVELS_RANGE, "pyramid levels below H0")
        self._check_int(
            "max_regions", "--max-regions", self.MAX_REGIONS_RANGE, "each count is a graph cut"
        )
        for name, flag, options in (
            ("reference", "--reference", Reference),
            ("tone", "--tone", Tone),
            ("correlation", "--correlation", Correlation),
            ("texture", "--texture", Texture),
            ("align", "--align", Align),
            ("interpolation", "interpolation", Interpolation),
        ):
            value = getattr(self, name)
            if not isinstance(value, str) or value not in get_args(options):
                raise InputError(
                    f"{flag} must be one of {', '.join(get_args(options))}, "
                    f"got {self._shown(value)}"
                )
        for name, flag in (("k1", "--k1"), ("k2", "--k2")):
            value = getattr(self, name)
            if not self._finite(value) or not value >= 0:
                raise InputError(
                    f"{flag} must be a finite number >= 0 (eq 5 weight), got {self._shown(value)}"
                )
        warp = self.warp
        if (
            not isinstance(warp, (tuple, list))
            or len(warp) != 3
            or not all(
                self._finite(v) and 0 < v <= hi for v, hi in zip(warp, self.WARP_MAX, strict=True)
            )
        ):
            raise InputError(
                "warp must be three finite numbers (a, b, p) with 0 < a <= 100, 0 < b <= 8, "
                f"0 < p <= 4, got {self._shown(warp)}"
            )
        if not self._finite(self.margin) or not 0 <= self.margin <= 1:
            raise InputError(
                f"margin must be a finite number in [0, 1] (of the face's size), "
                f"got {self._shown(self.margin)}"
            )

    def _check_int(self, name: str, flag: str, bounds: tuple[int, int], why: str) -> None:
        value = getattr(self, name)
        lo, hi = bounds
        ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
        if not ok or not lo <= value <= hi:
            raise InputError(
                f"{flag} must be an integer in {lo}..{hi} ({why}), got {self._shown(value)}"
            )

    @staticmethod
    def _shown(value: object) -> str:
        """The value as given, for a message: one line, at most 60 characters."""
        text = repr(value)
        return text if len(text) <= 60 else text[:57] + "..."

    @staticmethod
    def _finite(value: object) -> bool:
        """A finite real number (not a bool, not NaN, not infinite)."""
        return (
            isinstance(value, numbers.Real)
            and not isinstance(value, bool)
            and math.isfinite(float(value))
        )


@dataclass
class ActorModel:
    """Everything synthesis needs about one actor.

    Canvas arrays are in the reference geometry; ``G`` is the tile grid size,
    ``n`` the number of prototypes (the neutral is prototype 0), ``P`` the
    number of extended control points.

    Attributes
    ----------
    config : BuildConfig
    scheme : PointScheme
    source : str
        The clip or folder the model was built from.
    prototype_names : list of str
        Frame label of every prototype.
    prototype_frames : list of int
        Frame index of every prototype in the source.
    frame_size : tuple of int
        ``(height, width)`` of the source frames.
    box : tuple of int
        ``(x0, y0, width, height)`` of the canvas in the neutral frame.
    points : ndarray, shape (n, n_points, 2)
        The prototypes' control points as tracked, frame coordinates.
    similarities : ndarray, shape (n, 2, 3)
        Pose removal, frame coordinates to neutral-frame coordinates.
    canvas_points : ndarray, shape (n, P, 2)
        Extended points, pose removed, canvas coordinates.
    reference : ndarray, shape (P, 2)
        Reference shape, canvas coordinates.
    segments : ndarray of int, shape (L, 2)
        Line segments of the field warp.
    images : ndarray, shape (n, H, W, 3), float32
        Aligned, tone-normalized prototypes as Y, Cr, Cb (0..1).
    neutral_frame : ndarray, shape (frame H, frame W, 3), uint8
        The neutral frame as filmed (RGB): the background synthesis pastes into.
    face_mask, skin_mask : ndarray of bool, shape (H, W)
    tile_face : ndarray of bool, shape (G, G)
    tile_motion : ndarray, shape (n, G, G, 2)
        Mean displacement of every tile in every prototype.
    regions : ndarray of int, shape (G, G)
        Region of every face tile, -1 elsewhere.
    within : ndarray, shape (G, G)
        Mean correlation of a tile with its region (Figure 15).
    region_candidates, region_scores, region_cor, eigenvalues : ndarray
        Eq 5 for every region count tried, and the normalized cut's eigenvalues.
    sigma : ndarray, shape (n, n_high_bands, G, G), float32
        σ(P_i^f, k) of every high band f and tile k.
    timings : dict
        Seconds per build stage.
    """

    config: BuildConfig
    scheme: PointScheme
    source: str
    prototype_names: list[str]
    prototype_frames: list[int]
    frame_size: tuple[int, int]
    box: tuple[int, int, int, int]
    points: np.ndarray
    similarities: np.ndarray
    canvas_points: np.ndarray
    reference: np.ndarray
    segments: np.ndarray
    images: np.ndarray
    neutral_frame: np.ndarray
    face_mask: np.ndarray
    skin_mask: np.ndarray
    tile_face: np.ndarray
    tile_motion: np.ndarray
    regions: np.ndarray
    within: np.ndarray
    region_candidates: np.ndarray
    region_scores: np.ndarray
    region_cor: np.ndarray
    eigenvalues: np.ndarray
    sigma: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def n_prototypes(self) -> int:
        return int(self.images.shape[0])

    @property
    def n_regions(self) -> int:
        return int(self.regions.max()) + 1

    @property
    def canvas_shape(self) -> tuple[int, int]:
        return int(self.images.shape[1]), int(self.images.shape[2])

    def pose_similarity(self, points: np.ndarray) -> np.ndarray:
        """Similarity (2x3) taking a frame's points to the neutral's head position.

        Fitted on the stable points; their positions do not depend on the
        derived (forehead) points, so tracked and extended points give the same.
        Points ``(..., n, 2)`` give similarities ``(..., 2, 3)``, one per frame.
        """
        stable = list(self.scheme.stable)
        return fit_similarity(np.asarray(points)[..., stable, :], self.points[0][stable])

    def pyramid(self) -> SteerablePyramid:
        """The pyramid operator for this model's canvas."""
        return SteerablePyramid(self.canvas_shape, self.config.levels)

    def summary(self) -> dict:
        """A JSON-able description (what ``facedetail inspect`` prints)."""
        return {
            "source": self.source,
            "prototypes": self.n_prototypes,
            "prototype_frames": self.prototype_names,
            "regions": self.n_regions,
            "control_points": self.scheme.n_points,
            "scheme": self.scheme.name,
            "canvas": {
                "x": self.box[0],
                "y": self.box[1],
                "width": self.box[2],
                "height": self.box[3],
            },
            "config": asdict(self.config),
            "timings_s": {k: round(v, 3) for k, v in self.timings.items()},
        }


def _check_prototypes(
    frames: Sequence[np.ndarray], points: np.ndarray, scheme: PointScheme
) -> None:
    if len(frames) != len(points):
        raise InputError(f"{len(frames)} frames but {len(points)} sets of control points")
    if len(frames) < 3:
        raise InputError(f"need at least 3 prototypes, got {len(frames)}")
    if points.shape[1:] != (scheme.n_points, 2):
        raise InputError(
            f"control points have shape {points.shape[1:]}, expected ({scheme.n_points}, 2)"
        )
    if not np.isfinite(points).all():
        raise InputError("control points contain NaN or infinite values")
    shapes = set()
    for f in frames[1:]:
        if f.shape != frames[0].shape:
            raise InputError(
                f"prototype frames differ in size: {frames[0].shape[1]}x{frames[0].shape[0]} "
                f"and {f.shape[1]}x{f.shape[0]}"
            )
    for p, f in zip(points, frames, strict=True):
        shapes.add((np.round(p, 3).tobytes(), hash(f.tobytes())))
    if len(shapes) < 3:
        raise InputError(
            f"the {len(frames)} prototypes are {len(shapes)} distinct image(s): "
            "need at least 3 different expressions"
        )
    spread = expression_distances(normalized_shapes(points, scheme.stable, 0), 0)
    if spread.max() < 1e-4:
        raise InputError(
            "the prototypes all have the same expression (identical control "
            "points): there is no motion to analyse"
        )


def _aligned(frames, points, scheme: PointScheme, config: BuildConfig, progress):
    """The prototypes aligned onto the reference shape as ``config`` says (the neutral first)."""
    return align_prototypes(
        frames,
        points,
        scheme,
        neutral=0,
        reference=config.reference,
        margin=config.margin,
        warp_params=config.warp,
        interpolation=config.interpolation,
        progress=progress,
        texture=config.texture,
        align=config.align,
    )


def build_actor_model(
    frames: Sequence[np.ndarray],
    points: np.ndarray,
    scheme: PointScheme,
    config: BuildConfig | None = None,
    names: Sequence[str] | None = None,
    frame_indices: Sequence[int] | None = None,
    source: str = "",
    progress: Progress | None = None,
) -> ActorModel:
    """Build an actor model from prototype frames and their control points.

    Parameters
    ----------
    frames : sequence of ndarray, shape (H, W, 3), uint8
        Prototype frames (RGB), the neutral first.
    points : ndarray, shape (n, n_points, 2)
        Their control points, frame coordinates.
    scheme : PointScheme
        What the points mean.
    config : BuildConfig, optional
    names, frame_indices : sequence, optional
        Labels and source frame indices of the prototypes, for the record.
    source : str
        Where the frames came from, for the record.
    progress : callable, optional
        ``progress(iterable, description)``, wrapping each stage's loop.

    Returns
    -------
    ActorModel

    Raises
    ------
    InputError
        For fewer than 3 prototypes, identical prototypes, frames of
        different sizes or unusable control points.
    """
    config = config or BuildConfig()
    config.validate()
    points = np.asarray(points, dtype=np.float64)
    _check_prototypes(frames, points, scheme)
    n = len(frames)
    wrap = progress or (lambda it, _desc: it)
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    al = _aligned(frames, points, scheme, config, wrap)
    shape = al.images.shape[1:3]
    if min(shape) < max(config.grid, 2 ** (config.levels + 1)):
        raise InputError(
            f"the face is too small: a {shape[1]}x{shape[0]} canvas for a "
            f"{config.grid}x{config.grid} grid"
        )
    ycc = np.stack([rgb_to_ycc(img) for img in al.images])
    face = face_mask(shape, scheme, al.reference)
    skin = skin_mask(shape, scheme, al.reference)
    ycc[..., 0] = normalize_tone(ycc[..., 0], skin, config.tone, neutral=0)
    timings["align"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    motion = tile_means(al.displacement, config.grid).astype(np.float32)
    tiles = face_tiles(face, config.grid)
    corr = tile_correlation(motion[:, tiles].transpose(1, 0, 2), config.correlation)
    seg = segment_regions(
        corr, tiles, config.k1, config.k2, max_regions=config.max_regions, progress=wrap
    )
    timings["regions"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    pyr = SteerablePyramid(shape, config.levels)
    sigma = np.empty((n, pyr.n_bands - 1, config.grid, config.grid), dtype=np.float32)
    for i in wrap(range(n), "pyramid"):
        bands = pyr.decompose(ycc[i, ..., 0])
        sigma[i] = tile_sigma(bands[:-1], shape, config.grid)
    timings["pyramid"] = time.perf_counter() - t0

    return ActorModel(
        config=config,
        scheme=scheme,
        source=source,
        prototype_names=list(names) if names is not None else [f"prototype {i}" for i in range(n)],
        prototype_frames=[int(i) for i in frame_indices]
        if frame_indices is not None
        else list(range(n)),
        frame_size=tuple(frames[0].shape[:2]),
        box=al.box,
        points=points,
        similarities=al.similarities,
        canvas_points=al.points,
        reference=al.reference,
        segments=al.segments,
        images=ycc.astype(np.float32),
        neutral_frame=np.asarray(frames[0], dtype=np.uint8),
        face_mask=face,
        skin_mask=skin,
        tile_face=tiles,
        tile_motion=motion,
        regions=seg.labels,
        within=seg.within,
        region_candidates=seg.candidates,
        region_scores=seg.scores,
        region_cor=seg.mean_within,
        eigenvalues=seg.eigenvalues,
        sigma=sigma,
        timings=timings,
    )


#: Bounds of the prototype count: eq 12 needs at least 3 to blend between; above 64 the
#: model outgrows memory at 1024² (each prototype is a float32 canvas and 17 bands).
MIN_PROTOTYPES = 3
MAX_PROTOTYPES = 64


@dataclass(frozen=True)
class PrototypeChoice:
    """Which frames of a clip become prototypes.

    Attributes
    ----------
    count : int
        Prototypes to choose by farthest-point sampling (``--prototypes``), the neutral
        included; ignored when ``frames`` is given.
    frames : tuple of str, optional
        Explicit prototypes (``--frames``): frame indices or file names, the neutral first.
    neutral : str, optional
        The neutral frame (``--neutral``; default: the first frame with a face).
    """

    count: int = 22
    frames: tuple[str, ...] | None = None
    neutral: str | None = None

    def validate(self) -> None:
        """Check the count's bounds (:data:`MIN_PROTOTYPES` to :data:`MAX_PROTOTYPES`)."""
        if self.frames is None and not MIN_PROTOTYPES <= self.count <= MAX_PROTOTYPES:
            raise InputError(
                f"--prototypes must be from {MIN_PROTOTYPES} to {MAX_PROTOTYPES}, got {self.count}"
            )
        if self.frames is not None and not self.frames:
            raise InputError("--frames needs a comma-separated list of frames")
        if self.frames is not None and len(self.frames) > MAX_PROTOTYPES:
            raise InputError(f"--frames lists {len(self.frames)} frames: at most {MAX_PROTOTYPES}")


def resolve_frame(source, item: str | int) -> int:
    """A frame of ``source`` given by index or by file name.

    Raises
    ------
    InputError
        For an index out of range or an unknown name.
    """
    text = str(item).strip()
    if text.lstrip("-").isdigit():
        i = int(text)
        if not 0 <= i < len(source):
            raise InputError(f"frame {i} is out of range: {source.path} has {len(source)} frames")
        return i
    if text in source.names:
        return source.names.index(text)
    raise InputError(f"no frame or image named {text!r} in {source.path}")


def choose_prototypes(source, track, scheme: PointScheme, choice: PrototypeChoice) -> list[int]:
    """Frame indices of the prototypes, the neutral first (``build``'s step 2).

    Parameters
    ----------
    source : FrameSource
    track : Track
        Points of every frame of ``source`` (``found`` False where there is no face).
    scheme : PointScheme
    choice : PrototypeChoice

    Returns
    -------
    list of int

    Raises
    ------
    InputError
        For a faceless or repeated listed frame, or fewer than 3 distinct prototypes.
    """
    from .prototypes import select_prototypes

    choice.validate()
    found = track.found
    if choice.neutral is not None:
        neutral = resolve_frame(source, choice.neutral)
        if not found[neutral]:
            raise InputError(f"the neutral frame {source.names[neutral]} has no face")
    else:
        neutral = int(np.flatnonzero(found)[0])
    if choice.frames is None:
        chosen = select_prototypes(track.points, scheme.stable, choice.count, neutral, found)
        if len(chosen) < MIN_PROTOTYPES:
            from .tracking import turned_hint

            # Faces in few frames: perhaps dlib's misses of a clip stored turned.
            hint = turned_hint(source.path) if found.mean() < 0.5 else ""
            raise InputError(
                f"{source.path}: only {len(chosen)} distinct "
                f"prototype(s) could be chosen from {int(found.sum())} frames with a face: "
                f"need at least {MIN_PROTOTYPES}{hint}"
            )
        if len(chosen) < choice.count:
            warnings.warn(
                f"only {len(chosen)} distinct prototypes could be chosen from "
                f"{int(found.sum())} frames with a face (--prototypes asks for {choice.count})",
                UserWarning,
                stacklevel=2,
            )
        return chosen
    chosen = [resolve_frame(source, f) for f in choice.frames]
    if choice.neutral is not None:
        chosen = [neutral, *[c for c in chosen if c != neutral]]
    dupes = sorted({source.names[c] for c in chosen if chosen.count(c) > 1})
    if dupes:
        raise InputError(f"--frames lists {', '.join(dupes)} more than once")
    if len(chosen) < MIN_PROTOTYPES:
        raise InputError(
            f"need at least {MIN_PROTOTYPES} prototypes, got {len(chosen)} in --frames"
        )
    faceless = [source.names[c] for c in chosen if not found[c]]
    if faceless:
        raise InputError(f"no face in the listed prototype(s) {', '.join(faceless)}")
    return chosen


def build_from_track(
    source,
    track,
    config: BuildConfig | None = None,
    choice: PrototypeChoice | None = None,
    progress: Progress | None = None,
) -> ActorModel:
    """Choose the prototypes of a tracked clip and build the model (``build``'s steps 2-7).

    Parameters
    ----------
    source : FrameSource
        The clip (video or image folder), from :func:`facedetail.io.open_source`.
    track : Track
        Its points, one row per frame (:func:`facedetail.tracking.track_source`,
        or :func:`facedetail.tracking.align_track` for a point file).
    config : BuildConfig, optional
    choice : PrototypeChoice, optional
    progress : callable, optional

    Returns
    -------
    ActorModel
        With ``source`` the clip's absolute path.

    Raises
    ------
    InputError
        For points that fit no scheme, a clip without a face, or an unusable choice.

    Examples
    --------
    >>> from facedetail.io import open_source
    >>> from facedetail.tracking import track_source
    >>> source = open_source("clip.mp4")  # doctest: +SKIP
    >>> model = build_from_track(source, track_source(source))  # doctest: +SKIP
    """
    from .landmarks import scheme_for
    from .tracking import _resolved

    config = config or BuildConfig()
    choice = choice or PrototypeChoice()
    config.validate()
    choice.validate()
    if not track.found.any():
        from .tracking import no_face_error

        raise no_face_error(source.path, len(track.found))
    try:
        scheme = scheme_for(track.n_points, track.stable, getattr(track, "scheme", None))
    except ValueError as exc:
        raise InputError(f"{track.source or source.path}: {exc}") from None
    chosen = choose_prototypes(source, track, scheme, choice)
    return build_actor_model(
        source.read(chosen),
        track.points[chosen],
        scheme,
        config,
        names=[source.names[c] for c in chosen],
        frame_indices=chosen,
        source=_resolved(source.path),
        progress=progress,
    )
