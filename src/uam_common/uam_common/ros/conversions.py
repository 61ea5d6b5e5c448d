"""Conversions between ROS messages and numpy arrays, shared by every node.

Only node shells import this module; the cores never see a message type.
Quaternions are ``(w, x, y, z)`` arrays on the numpy side, as in ``geometry``.
"""

import math
from typing import Optional, Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion, Vector3
import numpy as np

from uam_common.ros import fast_msgs


def stamp_to_sec(stamp: Time) -> float:
    """Return a header stamp as float seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def sec_to_stamp(t_s: float) -> Time:
    """Return float seconds (>= 0) as a ``builtin_interfaces/Time`` (``fast_msgs.time_msg``)."""
    return fast_msgs.time_msg(t_s)


def vector3_to_array(v: Vector3) -> np.ndarray:
    """Return a ``Vector3`` (or ``Point``) as a float array of shape (3,)."""
    return np.array([v.x, v.y, v.z], dtype=float)


def array_to_vector3(a: Sequence[float]) -> Vector3:
    """Return a length-3 sequence as a ``Vector3``."""
    return fast_msgs.vector3(a[0], a[1], a[2])


def quaternion_to_array(q: Quaternion) -> np.ndarray:
    """Return a ``Quaternion`` message as ``(w, x, y, z)``."""
    return np.array([q.w, q.x, q.y, q.z], dtype=float)


def array_to_quaternion(q: Sequence[float]) -> Quaternion:
    """Return ``(w, x, y, z)`` as a ``Quaternion`` message."""
    return fast_msgs.quaternion(q[0], q[1], q[2], q[3])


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
