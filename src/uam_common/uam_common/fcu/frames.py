"""ENU/FLU (ROS, REP-103) <-> NED/FRD (MAVLink) conversions for vectors and quaternions.

World frames: ENU (x east, y north, z up) and NED (x north, y east, z down); the change of
basis is ``T = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]`` (swap x and y, negate z), its own
inverse. Body frames: FLU (forward, left, up) and FRD (forward, right, down), related by
``D = diag(1, -1, -1)``, also its own inverse. For the attitude of the body in the world
(rotation matrices map body vectors into the world):

    R_ned_frd = T R_enu_flu D

which in quaternions ``(w, x, y, z)`` is (DESIGN §10)

    q_ned_frd = (w + z, x + y, x - y, w - z) / sqrt(2)

and back ``q_enu_flu = (a + d, b + c, b - c, a - d) / sqrt(2)`` for
``q_ned_frd = (a, b, c, d)``. Results are normalised with a non-negative scalar part.
Pure numpy; every function takes and returns float arrays, but for
``quat_ned_frd_to_enu_flu_floats`` (plain floats, the bridge's per-sample path).
"""

import math
from typing import Tuple

import numpy as np
from numpy.typing import NDArray

Vec3 = NDArray[np.float64]
Quat = NDArray[np.float64]

_INV_SQRT2 = 1.0 / math.sqrt(2.0)

# Change of basis ENU <-> NED (own inverse) and FLU <-> FRD (own inverse).
T_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
D_FLU_FRD = np.diag([1.0, -1.0, -1.0])


class FrameError(ValueError):
    """A vector or quaternion given to a frame conversion has the wrong shape or is not finite."""


def _vec3(v: np.ndarray, name: str) -> Vec3:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise FrameError(f'{name} must be 3 finite numbers, got {v!r}')
    return a


def _unit_quat(q: np.ndarray, name: str) -> Quat:
    a = np.asarray(q, dtype=float).reshape(-1)
    if a.shape != (4,) or not np.all(np.isfinite(a)):
        raise FrameError(f'{name} must be 4 finite numbers (w, x, y, z), got {q!r}')
    n = float(np.linalg.norm(a))
    if n < 1e-9:
        raise FrameError(f'{name} = {q!r} has zero norm')
    a = a / n
    return -a if a[0] < 0.0 else a


def enu_to_ned(v_enu: np.ndarray) -> Vec3:
    """Return a world vector given in ENU expressed in NED: ``(y, x, -z)``.

    Raises:
        FrameError: for anything but 3 finite numbers.
    """
    v = _vec3(v_enu, 'v_enu')
    return np.array([v[1], v[0], -v[2]])


def ned_to_enu(v_ned: np.ndarray) -> Vec3:
    """Return a world vector given in NED expressed in ENU: ``(y, x, -z)``.

    Raises:
        FrameError: for anything but 3 finite numbers.
    """
    v = _vec3(v_ned, 'v_ned')
    return np.array([v[1], v[0], -v[2]])


def flu_to_frd(v_flu: np.ndarray) -> Vec3:
    """Return a body vector (e.g. angular velocity, rad/s) given in FLU expressed in FRD.

    Raises:
        FrameError: for anything but 3 finite numbers.
    """
    v = _vec3(v_flu, 'v_flu')
    return np.array([v[0], -v[1], -v[2]])


def frd_to_flu(v_frd: np.ndarray) -> Vec3:
    """Return a body vector given in FRD expressed in FLU: ``(x, -y, -z)``.

    Raises:
        FrameError: for anything but 3 finite numbers.
    """
    v = _vec3(v_frd, 'v_frd')
    return np.array([v[0], -v[1], -v[2]])


def quat_enu_flu_to_ned_frd(q_enu_flu: np.ndarray) -> Quat:
    """Return the attitude ``q_ned_frd`` of the FRD body in NED for ``q_enu_flu`` (w, x, y, z).

    DESIGN §10: ``(w, x, y, z) -> (w + z, x + y, x - y, w - z) / sqrt(2)``; the input is
    normalised first.

    Raises:
        FrameError: for a non-finite, wrongly shaped or zero quaternion.
    """
    w, x, y, z = _unit_quat(q_enu_flu, 'q_enu_flu')
    out = np.array([w + z, x + y, x - y, w - z]) * _INV_SQRT2
    return -out if out[0] < 0.0 else out


def quat_ned_frd_to_enu_flu(q_ned_frd: np.ndarray) -> Quat:
    """Return the attitude ``q_enu_flu`` of the FLU body in ENU for ``q_ned_frd`` (w, x, y, z).

    Inverse of ``quat_enu_flu_to_ned_frd``: ``(a, b, c, d) -> (a + d, b + c, b - c, a - d) /
    sqrt(2)``; the input is normalised first.

    Raises:
        FrameError: for a non-finite, wrongly shaped or zero quaternion.
    """
    a, b, c, d = _unit_quat(q_ned_frd, 'q_ned_frd')
    out = np.array([a + d, b + c, b - c, a - d]) * _INV_SQRT2
    return -out if out[0] < 0.0 else out


def quat_norm4(a: float, b: float, c: float, d: float) -> float:
    """Return the norm of the quaternion ``(a, b, c, d)`` in plain floats.

    Summed in order, as numpy's ``dot`` does (a fused multiply-add chain); for float32
    components (MAVLink's) every square is exact in a double, so this equals
    ``np.linalg.norm`` bit for bit (within 1 ulp for other doubles).
    """
    return math.sqrt(((a * a + b * b) + c * c) + d * d)


def quat_ned_frd_to_enu_flu_floats(a: float, b: float, c: float,
                                   d: float) -> Tuple[float, float, float, float]:
    """Return ``quat_ned_frd_to_enu_flu((a, b, c, d))`` in plain floats, without numpy.

    The bridge's path for every ATTITUDE_QUATERNION (issue 20): the same operations in the
    same order, so for float32 components (MAVLink's) the result is bit-identical to the
    numpy function (test_bridge_frames proves it over random samples).

    Raises:
        FrameError: for a non-finite or zero quaternion.
    """
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c) and math.isfinite(d)):
        raise FrameError(f'q_ned_frd must be 4 finite numbers (w, x, y, z), got '
                         f'{(a, b, c, d)!r}')
    n = quat_norm4(a, b, c, d)
    if n < 1e-9:
        raise FrameError(f'q_ned_frd = {(a, b, c, d)!r} has zero norm')
    a, b, c, d = a / n, b / n, c / n, d / n
    if a < 0.0:
        a, b, c, d = -a, -b, -c, -d
    w, x, y, z = ((a + d) * _INV_SQRT2, (b + c) * _INV_SQRT2, (b - c) * _INV_SQRT2,
                  (a - d) * _INV_SQRT2)
    if w < 0.0:
        return -w, -x, -y, -z
    return w, x, y, z
