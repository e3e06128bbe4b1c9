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

# The public names, by the module that defines them.  They are imported on first use
# (PEP 562): ``import facedetail`` stays cheap, so a command line that is interrupted while
# numba and OpenCV load can still say so in one line.
_PUBLIC = {
    "actor": ("ActorModel", "BuildConfig", "PrototypeChoice", "build_actor_model",
              "build_from_track"),
    "animation": ("AnimationSettings", "Plan", "animate", "plan", "render", "retarget"),
    "driving": ("Drive", "load_drive"),
    "errors": ("ClampWarning", "InputError"),
    "evaluation": ("EvaluationConfig", "EvaluationResult", "run_evaluation"),
    "io": ("FrameSource", "Track", "open_source", "read_track", "write_points"),
    "landmarks": ("PointScheme", "scheme_for"),
    "model_file": ("load_model", "save_model"),
    "pyramid": ("SteerablePyramid",),
    "synthesis": ("MODES", "Mode", "SynthesisSettings", "Synthesizer"),
    "tracking": ("DlibTracker", "Tracker", "track_frames", "track_source"),
}  # fmt: skip
_WHERE = {name: module for module, names in _PUBLIC.items() for name in names}


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'facedetail' has no attribute {name!r}")
    from importlib import import_module

    value = getattr(import_module(f".{_WHERE[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_WHERE])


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
