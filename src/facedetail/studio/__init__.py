"""The studio: make an expression in the browser by dragging the control points.

``serve(model_path)`` is everything ``facedetail studio MODEL`` does; ``create_app(model)``
builds the ASGI app (FastAPI) for tests and embedding.  The page is plain HTML, CSS and
JavaScript shipped in ``static/`` (nothing is fetched from the internet).
"""

from .app import DRAG_GROUPS, NeutralPoseSynthesizer, StudioLimits, create_app, serve

__all__ = ["DRAG_GROUPS", "NeutralPoseSynthesizer", "StudioLimits", "create_app", "serve"]
