"""facedetail: detail-preserving facial expression synthesis.

A re-implementation of J.-R. Lin, "Analysis and Synthesis of Multi-layered
Facial Details" (NCTU, 2008): build an actor model from prototype frames
(alignment, regions by normalized cuts, a modified steerable pyramid), then
synthesize new expressions that keep wrinkles and pores sharp.
"""

__version__ = "0.1.0"

from .actor import ActorModel, BuildConfig, build_actor_model
from .animation import animate, retarget
from .model_file import load_model, save_model
from .pyramid import SteerablePyramid
from .synthesis import MODES, Synthesizer

__all__ = [
    "MODES",
    "ActorModel",
    "BuildConfig",
    "SteerablePyramid",
    "Synthesizer",
    "__version__",
    "animate",
    "build_actor_model",
    "load_model",
    "retarget",
    "save_model",
]
