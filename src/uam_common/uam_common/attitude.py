"""IMU attitude history: slerp and an attitude buffer looked up at a stamp (pure: no rclpy)."""

import bisect
import math
from typing import List, Optional, Tuple

import numpy as np
from numpy.typing import NDArray
from uam_common.geometry import quat_normalize


def slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> NDArray:
    """Return the spherical interpolation of unit quaternions (w, x, y, z) at ``u`` in [0, 1]."""
    a, b = quat_normalize(q0), quat_normalize(q1)
    dot = float(np.dot(a, b))
    if dot < 0.0:
        b, dot = -b, -dot
    if dot > 0.9995:
        return quat_normalize(a + u * (b - a))
    theta = math.acos(min(1.0, dot))
    s = math.sin(theta)
    return quat_normalize((math.sin((1.0 - u) * theta) * a + math.sin(u * theta) * b) / s)


class AttitudeBuffer:
    """The last ``horizon_s`` of IMU attitudes; ``at(t_s)`` interpolates between them.

    ``at`` bisects the stamps (O(log n): a second at 250 Hz is 250 samples) and slerps
    between the two samples around the stamp when they are at most ``max_gap_s`` apart,
    so a late image still gets the attitude of its own instant. Outside such a pair it
    takes a sample within ``tolerance_s`` of the stamp (before the oldest sample, past the
    newest one, or beside a longer gap), else nothing.

    Args:
        horizon_s: history kept behind the newest sample, s (at least two samples stay).
        tolerance_s: the farthest a sample may be from the stamp when not interpolating
            (so also the longest extrapolation past the newest sample), s.
        max_gap_s: the longest gap between two samples that is interpolated across, s
            (None: ``2 * tolerance_s``).
    """

    def __init__(self, horizon_s: float, tolerance_s: float,
                 max_gap_s: Optional[float] = None) -> None:
        self.horizon_s = horizon_s
        self.tolerance_s = tolerance_s
        self.max_gap_s = 2.0 * tolerance_s if max_gap_s is None else max_gap_s
        self._t: List[float] = []
        self._q: List[NDArray] = []
        self._head = 0      # samples before it are older than the horizon

    def __len__(self) -> int:
        return len(self._t) - self._head

    def add(self, t_s: float, q_wxyz: np.ndarray) -> None:
        """Append a sample (stamps must not decrease; the caller checks the order)."""
        self._t.append(float(t_s))
        self._q.append(quat_normalize(q_wxyz))
        old = bisect.bisect_left(self._t, t_s - self.horizon_s, self._head)
        self._head = max(self._head, min(old, len(self._t) - 2))
        if self._head > 64 and 2 * self._head > len(self._t):     # amortised O(1)
            del self._t[:self._head]
            del self._q[:self._head]
            self._head = 0

    @property
    def latest(self) -> Optional[Tuple[float, NDArray]]:
        """Return the newest ``(t_s, q_wxyz)`` or None."""
        return (self._t[-1], self._q[-1]) if len(self) else None

    @property
    def oldest_s(self) -> Optional[float]:
        """Return the stamp of the oldest sample kept, or None."""
        return self._t[self._head] if len(self) else None

    def at(self, t_s: float) -> Optional[NDArray]:
        """Return the attitude quaternion (w, x, y, z) at ``t_s``, or None (see the class)."""
        if not len(self):
            return None
        i = bisect.bisect_left(self._t, t_s, self._head)
        if i < len(self._t) and self._t[i] == t_s:
            return self._q[i]
        if self._head < i < len(self._t):
            t0, t1 = self._t[i - 1], self._t[i]
            if t1 - t0 <= self.max_gap_s + 1e-9:
                return slerp(self._q[i - 1], self._q[i], (t_s - t0) / (t1 - t0))
        near = [k for k in (i - 1, i) if self._head <= k < len(self._t)]
        k = min(near, key=lambda j: abs(self._t[j] - t_s))
        return self._q[k] if abs(self._t[k] - t_s) <= self.tolerance_s + 1e-9 else None


def wrench_force_in_w(r_wb: np.ndarray, r_bs: np.ndarray, f_s: np.ndarray) -> NDArray:
    """Return ``f_e_w = R_wb R_bs f_s``: the sensor-frame force on the UAM in W, N."""
    return np.asarray(r_wb) @ np.asarray(r_bs) @ np.asarray(f_s, dtype=float)
