"""How many threads independent pieces of one job take, in one place.

facedetail is measured on two cores.  Two kinds of concurrency share them:

* **pairs**: two independent pieces of one job at a time (a clip's weight sets,
  the prototypes' decompositions, two frames of an animation), whose numeric
  parts release the GIL.  :func:`pair` is how many.
* **numba's parallel loops**, whose thread count is per calling thread
  (:func:`facedetail.io.share_cores` gives each frame thread its share).

Tried and not kept: a side thread making one frame's target-warp map and colour
while the frame's own thread made the rest.  On man-mouth it saved 0.1-0.4 ms
a frame in most modes on a quiet machine, slowed eq 12 by 0.2-0.7 ms (the two
threads take turns at the GIL) and, with the machine loaded, raised the
slowest studio edits from 18-20 to 39-43 ms.
"""

from __future__ import annotations

import os

__all__: list[str] = []


def pair() -> int:
    """Threads for independent pieces of one job: 2, or 1 on a 1-core machine.

    Example
    -------
    >>> pair() in (1, 2)
    True
    """
    return max(1, min(2, os.cpu_count() or 1))
