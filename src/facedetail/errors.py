"""The error and warning types every front end reports.

:class:`InputError` is input that facedetail cannot use: the command line
prints its message as one line and exits with status 2; the studio answers
it with a 4xx.  :class:`ClampWarning` says that target points lay outside
what the prototypes span, so the weights were clamped to the simplex.
"""

from __future__ import annotations

__all__ = ["ClampWarning", "InputError"]


class InputError(ValueError):
    """Input that facedetail cannot use: the message says what and where."""


class ClampWarning(UserWarning):
    """Target points lie outside what the prototypes span: the weights were clamped."""
