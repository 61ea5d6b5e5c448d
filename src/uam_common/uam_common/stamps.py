"""Bookkeeping of the messages a node takes in (pure: no rclpy).

- ``DropTally``: per-reason drop counters with a per-reason 2 s warning throttle (the node
  shell's ``uam_common.ros.inputs.DropCounter`` sends the warnings to its logger);
- ``StampGate``: refuses stamps in the future of the node clock or out of order; its
  setting ``max_future_s`` is declared once, in ``StampSettings`` (every node has it);
- ``MomentPairs``: matches ``image_moments`` and ``image_moments/rate`` samples by stamp
  (the observer and the controller both pair them).
"""

from dataclasses import dataclass
import math
import time
from typing import Callable, Dict, Optional, Tuple

from numpy.typing import NDArray
from uam_common.settings import setting, validate

WARN_THROTTLE_S = 2.0


class DropTally:
    """Per-reason drop counters with a per-reason throttled warning (pure: no rclpy).

    ``counts`` is the dict a node exposes as ``node.drops``; ``warn`` receives the text of
    a throttled warning (a node passes its logger's ``warning``). The throttle uses the
    monotonic wall clock (logging only, never the math).
    """

    def __init__(self, warn: Callable[[str], None], throttle_s: float = WARN_THROTTLE_S) -> None:
        self._warn = warn
        self._throttle_s = throttle_s
        self.counts: Dict[str, int] = {}
        self._last_warn: Dict[str, float] = {}

    def drop(self, reason: str, detail: str) -> None:
        """Count one dropped message for ``reason`` and warn (at most every 2 s per reason)."""
        self.counts[reason] = self.counts.get(reason, 0) + 1
        now = time.monotonic()
        if now - self._last_warn.get(reason, -math.inf) >= self._throttle_s:
            self._last_warn[reason] = now
            self._warn(f'dropped ({reason}, {self.counts[reason]} so far): {detail}')


@dataclass(frozen=True)
class StampSettings:
    """The setting of every node's ``StampGate``."""

    max_future_s: float = setting(0.5, lo=0.0, hi=60.0, unit='s',
                                  doc='messages stamped further ahead of the node clock are '
                                      'dropped')

    def __post_init__(self) -> None:
        validate(self)


class StampGate:
    """Refuse stamps in the future of the node clock or older than the last accepted one."""

    def __init__(self, drops: DropTally, max_future_s: float) -> None:
        self._drops = drops
        self._max_future_s = max_future_s
        self._last: Dict[str, float] = {}

    def accept(self, topic: str, t_s: float, now_s: float, strict: bool = False) -> bool:
        """Return True if ``t_s`` may be used; count and warn otherwise.

        Args:
            topic: the key of the per-topic order check.
            t_s: the message stamp, s.
            now_s: the node clock, s.
            strict: also refuse a stamp equal to the last accepted one (a duplicate).
        """
        if not math.isfinite(t_s):
            self._drops.drop('bad_stamp', f'{topic}: stamp {t_s}')
            return False
        if t_s > now_s + self._max_future_s:
            self._drops.drop('future_stamp', f'{topic}: stamp {t_s:.3f} s is '
                             f'{t_s - now_s:.3f} s ahead of the clock')
            return False
        last = self._last.get(topic)
        if last is not None and (t_s < last or (strict and t_s == last)):
            self._drops.drop('out_of_order', f'{topic}: stamp {t_s:.6f} s is not after the '
                             f'last accepted {last:.6f} s')
            return False
        self._last[topic] = t_s
        return True


class MomentPairs:
    """Match ``image_moments`` and ``image_moments/rate`` samples by stamp."""

    def __init__(self, keep: int = 20) -> None:
        self._keep = keep
        self._q: Dict[float, NDArray] = {}
        self._rate: Dict[float, NDArray] = {}

    def add(self, kind: str, t_s: float, v: NDArray) -> Optional[Tuple[NDArray, NDArray]]:
        """Store ``v`` (kind ``'q'`` or ``'rate'``); return ``(q, q_dot)`` once both exist."""
        mine, other = (self._q, self._rate) if kind == 'q' else (self._rate, self._q)
        if t_s in other:
            w = other.pop(t_s)
            for old in [t for t in other if t < t_s]:
                del other[old]
            for old in [t for t in mine if t <= t_s]:
                del mine[old]
            return (v, w) if kind == 'q' else (w, v)
        mine[t_s] = v
        while len(mine) > self._keep:
            del mine[min(mine)]
        return None
