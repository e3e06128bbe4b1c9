"""How much of the machine a piece of work takes: the thread counts, in one place.

facedetail is measured on two cores.  Three kinds of concurrency share them:

* **pairs**: two independent pieces of one job at a time (a clip's weight sets,
  the prototypes' decompositions, two frames of an animation); their numeric
  parts release the GIL.  :func:`pair` is how many.
* **numba's parallel loops**, whose thread count is per calling thread
  (:func:`facedetail.io.share_cores` gives each frame thread its share).
* **the side thread**: while one frame is synthesized on a thread that has the
  cores to itself (a studio edit, ``synthesize``), work that does not depend
  on the rest (the target warp's map, the colour) runs beside it
  (:func:`side`, :func:`owns_cores`).  Frame threads, which already keep every
  core busy, do it in line.
"""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor

__all__: list[str] = []


def pair() -> int:
    """Threads for independent pieces of one job: 2, or 1 on a 1-core machine.

    Example
    -------
    >>> pair() in (1, 2)
    True
    """
    return max(1, min(2, os.cpu_count() or 1))


@functools.cache
def side() -> ThreadPoolExecutor:
    """The process's one side thread (made on first use, shared by every synthesizer).

    Example
    -------
    >>> side().submit(abs, -3).result()
    3
    """
    return ThreadPoolExecutor(1, thread_name_prefix="facedetail-side")


def owns_cores() -> bool:
    """Whether this thread's numba loops run on more than one thread.

    True in a program's own thread on a machine of two cores or more; False in
    frame threads that share the cores (:func:`facedetail.io.share_cores`), and
    on one core, where a side thread would only take turns.

    Example
    -------
    >>> isinstance(owns_cores(), bool)
    True
    """
    import numba

    return numba.get_num_threads() > 1 and pair() > 1
