"""facedetail: detail-preserving facial expression synthesis.

A re-implementation of J.-R. Lin, "Analysis and Synthesis of Multi-layered
Facial Details" (NCTU, 2008): build an actor model from prototype frames
(alignment, regions by normalized cuts, a modified steerable pyramid), then
synthesize new expressions that keep wrinkles and pores sharp.

The public API, stage by stage:

- errors: :class:`InputError`, :class:`ClampWarning`
- points: :class:`PointScheme`, :func:`scheme_for`, :func:`read_track`,
  :func:`write_points`, :class:`Track`, :func:`open_source`
- tracking: :class:`Tracker`, :class:`DlibTracker`, :func:`track_source`,
  :func:`track_frames`
- building: :class:`BuildConfig`, :class:`PrototypeChoice`,
  :func:`build_from_track`, :func:`build_actor_model`, :func:`save_model`,
  :func:`load_model`
- synthesis: :class:`Synthesizer`, :class:`SynthesisSettings`, :data:`MODES`
- animation: :class:`AnimationSettings`, :func:`plan`, :func:`render`,
  :func:`animate`, :func:`retarget`, :func:`load_drive`
- evaluation: :class:`EvaluationConfig`, :func:`run_evaluation`
"""

__version__ = "0.2.0"

from .actor import ActorModel, BuildConfig, PrototypeChoice, build_actor_model, build_from_track
from .animation import AnimationSettings, Plan, animate, plan, render, retarget
from .driving import Drive, load_drive
from .errors import ClampWarning, InputError
from .evaluation import EvaluationConfig, EvaluationResult, run_evaluation
from .io import FrameSource, Track, open_source, read_track, write_points
from .landmarks import PointScheme, scheme_for
from .model_file import load_model, save_model
from .pyramid import SteerablePyramid
from .synthesis import MODES, Mode, SynthesisSettings, Synthesizer
from .tracking import DlibTracker, Tracker, track_frames, track_source

__all__ = [
    "MODES",
    "ActorModel",
    "AnimationSettings",
    "BuildConfig",
    "ClampWarning",
    "DlibTracker",
    "Drive",
    "EvaluationConfig",
    "EvaluationResult",
    "FrameSource",
    "InputError",
    "Mode",
    "Plan",
    "PointScheme",
    "PrototypeChoice",
    "SteerablePyramid",
    "SynthesisSettings",
    "Synthesizer",
    "Track",
    "Tracker",
    "__version__",
    "animate",
    "build_actor_model",
    "build_from_track",
    "load_drive",
    "load_model",
    "open_source",
    "plan",
    "read_track",
    "render",
    "retarget",
    "run_evaluation",
    "save_model",
    "scheme_for",
    "track_frames",
    "track_source",
    "write_points",
]
