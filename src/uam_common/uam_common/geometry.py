"""Rotations and quaternions shared by every package (pure numpy).

Conventions (DESIGN §2): right-handed frames, rotation matrices map vectors from
the child frame into the parent frame (``v_w = R v_b``), quaternions are
``(w, x, y, z)`` with ``w >= 0`` after normalisation, and
``Rotzyx(a, b, c) = Rz(a) Ry(b) Rx(c)``.
"""

import math
from typing import Tuple

import numpy as np
from numpy.typing import NDArray

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]
Quat = NDArray[np.float64]

E3 = np.array([0.0, 0.0, 1.0])
GRAVITY_MPS2 = 9.81


def vec3_floats(v: np.ndarray) -> list:
    """Return a 3-vector (any array-like of 3 numbers) as a list of three floats.

    For the 3-vector arithmetic done on plain floats: numpy's per-call overhead dominates it.
    """
    a = np.asarray(v, dtype=float)
    return (a if a.shape == (3,) else a.reshape(3)).tolist()   # reshape only when needed


def rot_x(angle_rad: float) -> Mat3:
    """Return the rotation about x by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> Mat3:
    """Return the rotation about y by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> Mat3:
    """Return the rotation about z by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_zyx(a_rad: float, b_rad: float, c_rad: float) -> Mat3:
    """Return ``Rotzyx(a, b, c) = Rz(a) Ry(b) Rx(c)`` (DESIGN §2)."""
    return rot_z(a_rad) @ rot_y(b_rad) @ rot_x(c_rad)


def is_rotation(matrix: np.ndarray, tol: float = 1e-6) -> bool:
    """Return True when ``matrix`` is a finite 3x3 proper rotation within ``tol``."""
    m = np.asarray(matrix, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        return False
    return bool(np.allclose(m.T @ m, np.eye(3), atol=tol) and abs(np.linalg.det(m) - 1.0) < tol)


def quat_normalize(q: np.ndarray) -> Quat:
    """Return the unit quaternion ``q / |q|`` with a non-negative scalar part.

    Raises:
        ValueError: for a zero or non-finite quaternion.
    """
    return np.array(quat_normalize_floats(*np.asarray(q, dtype=float).reshape(4).tolist()))


def quat_normalize_floats(w: float, x: float, y: float,
                          z: float) -> Tuple[float, float, float, float]:
    """Return :func:`quat_normalize` of ``(w, x, y, z)`` as four floats (cheap for hot loops).

    Raises:
        ValueError: for a zero or non-finite quaternion.
    """
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError(f'quaternion {[w, x, y, z]} cannot be normalised')
    if w < 0.0:
        n = -n
    return w / n, x / n, y / n, z / n


def quat_to_rot(q: np.ndarray) -> Mat3:
    """Return the rotation matrix of the quaternion ``(w, x, y, z)`` (normalised first).

    In plain floats (numpy scalars cost about twice as much here, with the same IEEE
    operations: bit-identical, checked on 200 000 random quaternions).
    """
    w, x, y, z = quat_normalize_floats(*np.asarray(q, dtype=float).reshape(4).tolist())
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rot_to_quat(r: np.ndarray) -> Quat:
    """Return the unit quaternion ``(w, x, y, z)``, ``w >= 0``, of a rotation matrix."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = np.asarray(r, dtype=float).tolist()
    return np.array(rot_to_quat_floats(m00, m01, m02, m10, m11, m12, m20, m21, m22))


def rot_to_quat_floats(m00: float, m01: float, m02: float, m10: float, m11: float,
                       m12: float, m20: float, m21: float,
                       m22: float) -> Tuple[float, float, float, float]:
    """Return :func:`rot_to_quat` of the matrix given row by row, as four floats."""
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    return quat_normalize_floats(*q)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> Quat:
    """Return the Hamilton product ``a * b`` of two ``(w, x, y, z)`` quaternions."""
    aw, ax, ay, az = np.asarray(a, dtype=float)
    bw, bx, by, bz = np.asarray(b, dtype=float)
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def yaw_of(r: np.ndarray) -> float:
    """Return the ZYX yaw (rad) of a rotation matrix."""
    m = np.asarray(r, dtype=float)
    return float(np.arctan2(m[1, 0], m[0, 0]))


def roll_pitch_yaw(r: np.ndarray) -> Tuple[float, float, float]:
    """Return the ZYX Euler angles ``(roll, pitch, yaw)`` in rad of a rotation matrix."""
    m = np.asarray(r, dtype=float)
    pitch = float(np.arcsin(np.clip(-m[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(m[2, 1], m[2, 2]))
    return roll, pitch, float(np.arctan2(m[1, 0], m[0, 0]))


def skew(v: np.ndarray) -> Mat3:
    """Return the skew-symmetric matrix ``[v]x`` of ``v``, so ``[v]x u = v x u``."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
