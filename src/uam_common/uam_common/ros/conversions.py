"""Conversions between ROS messages and numpy arrays, shared by every node.

Only node shells import this module; the cores never see a message type.
Quaternions are ``(w, x, y, z)`` arrays on the numpy side, as in ``geometry``.
"""

import math
from typing import Optional, Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion, Vector3
import numpy as np


def stamp_to_sec(stamp: Time) -> float:
    """Return a header stamp as float seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def sec_to_stamp(t_s: float) -> Time:
    """Return float seconds (>= 0) as a ``builtin_interfaces/Time``."""
    t_s = max(0.0, float(t_s))
    sec = int(math.floor(t_s))
    nsec = int(round((t_s - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return Time(sec=sec, nanosec=nsec)


def vector3_to_array(v: Vector3) -> np.ndarray:
    """Return a ``Vector3`` (or ``Point``) as a float array of shape (3,)."""
    return np.array([v.x, v.y, v.z], dtype=float)


def array_to_vector3(a: Sequence[float]) -> Vector3:
    """Return a length-3 sequence as a ``Vector3``."""
    return Vector3(x=float(a[0]), y=float(a[1]), z=float(a[2]))


def quaternion_to_array(q: Quaternion) -> np.ndarray:
    """Return a ``Quaternion`` message as ``(w, x, y, z)``."""
    return np.array([q.w, q.x, q.y, q.z], dtype=float)


def array_to_quaternion(q: Sequence[float]) -> Quaternion:
    """Return ``(w, x, y, z)`` as a ``Quaternion`` message."""
    return Quaternion(w=float(q[0]), x=float(q[1]), y=float(q[2]), z=float(q[3]))


SMALL_ARRAY = 16     # at most this many elements: checked in Python floats (issue 20)


def all_finite(*arrays: Optional[np.ndarray]) -> bool:
    """Return True when every given array is finite (None entries are ignored).

    A small array (a vector, a quaternion, a 3x3 matrix) is checked element by element in
    Python (~2 us against ~10-30 us for ``np.isfinite`` on this machine, the same answer).
    """
    for a in arrays:
        if a is None:
            continue
        a = np.asarray(a, dtype=float)
        if a.size <= SMALL_ARRAY:
            if not all(map(math.isfinite, a.ravel().tolist())):
                return False
        elif not np.isfinite(a).all():
            return False
    return True
