"""Small types shared by the stages."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import TypeVar

__all__ = ["Progress", "no_progress"]

T = TypeVar("T")

#: ``progress(iterable, description, total=None)`` wraps a long loop (a front end passes a
#: progress bar; the library never prints).
Progress = Callable[..., Iterable]


def no_progress(
    iterable: Iterable[T], description: str = "", total: int | None = None
) -> Iterable[T]:
    """The default :data:`Progress`: the iterable itself."""
    return iterable
