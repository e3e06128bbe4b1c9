"""The exception the command line reports as a one-line message."""

from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Input that facedetail cannot use: the message says what and where."""
