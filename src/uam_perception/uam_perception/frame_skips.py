"""Frames the camera sent that the detector never processed (pure; issue 20).

When the CPU is short the detector degrades on purpose: its image subscription keeps only
the newest frame (``LATEST`` QoS: a newer frame replaces one still waiting) and a frame
older than ``max_input_age_s`` is skipped by its stamp, so it always works on the newest
frame and never through a backlog. The frames left out that way never reach the node, so
it cannot count them from the images alone; the camera's ``camera_info`` (reliable, one
per frame, the frame's stamp) says which frames existed.

:class:`FrameSkips` matches the two by stamp (integer nanoseconds, exact): a frame is
*skipped* once a newer frame has been processed and it was not (replaced in the queue,
stale, refused by the stamp gate, or offered after a newer one was processed). A frame
whose ``camera_info`` comes after its image is matched too (the processed stamps of the
last ``keep`` frames are kept). Without ``camera_info`` nothing is counted.
"""

import bisect
from collections import deque
from typing import Deque, List, Set

KEEP = 256


class FrameSkips:
    """Count frames offered (``camera_info``) but never processed (module docstring).

    Attributes:
        skipped: frames settled as never processed (cumulative).
        processed: frames processed (cumulative).
    """

    def __init__(self, keep: int = KEEP) -> None:
        self.keep = int(keep)
        self.skipped = 0
        self.processed = 0
        self._pending: List[int] = []          # offered, not processed, sorted
        self._done: Set[int] = set()           # the last ``keep`` processed stamps
        self._done_order: Deque[int] = deque()
        self._newest = -1

    def offered(self, stamp_ns: int) -> None:
        """Record that the camera sent the frame stamped ``stamp_ns``."""
        stamp_ns = int(stamp_ns)
        if stamp_ns in self._done:
            return                             # its image came first
        if stamp_ns < self._newest:
            self.skipped += 1                  # a newer frame was processed already
            return
        i = bisect.bisect_left(self._pending, stamp_ns)
        if i < len(self._pending) and self._pending[i] == stamp_ns:
            return                             # the same camera_info twice
        self._pending.insert(i, stamp_ns)
        if len(self._pending) > self.keep:     # no image for a long time: the oldest is lost
            self._pending.pop(0)
            self.skipped += 1

    def took(self, stamp_ns: int) -> None:
        """Record that the frame stamped ``stamp_ns`` is being processed."""
        stamp_ns = int(stamp_ns)
        self.processed += 1
        if stamp_ns > self._newest:
            self._newest = stamp_ns
        self._done.add(stamp_ns)
        self._done_order.append(stamp_ns)
        if len(self._done_order) > self.keep:
            self._done.discard(self._done_order.popleft())
        i = bisect.bisect_left(self._pending, stamp_ns)
        self.skipped += i                      # older ones still waiting: never processed
        if i < len(self._pending) and self._pending[i] == stamp_ns:
            i += 1
        del self._pending[:i]
