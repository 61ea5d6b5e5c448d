"""Thrust vector -> (thrust magnitude, attitude quaternion) for the attitude/thrust interface.

DESIGN §7: ``f_t = |f|`` clamped to ``[f_min, f_max]``, desired body z axis ``f / |f|``
with its tilt from the world vertical clamped to ``max_tilt``, yaw from the reference.
World W is ENU, body B is FLU; the quaternion is ``(w, x, y, z)`` of the body in W.
"""

from dataclasses import dataclass
import math
from typing import NamedTuple

import numpy as np
from uam_common.geometry import E3, rot_to_quat, rot_to_quat_floats, vec3_floats

from .errors import ConfigError
from .settings import setting, validate


@dataclass(frozen=True)
class ThrustLimits:
    """Limits applied when turning a thrust vector into an attitude setpoint.

    Attributes:
        f_min_n: smallest thrust magnitude commanded, N (>= 0).
        f_max_n: largest thrust magnitude commanded, N (> f_min_n).
        max_tilt_rad: largest angle between the body z axis and world up, rad, (0, pi/2).
    """

    f_min_n: float = setting(0.5, lo=0.0, hi=1e4, unit='N', doc='smallest commanded thrust')
    f_max_n: float = setting(30.0, lo=1e-3, hi=1e4, unit='N',
                             doc='largest commanded thrust (> m g)')
    max_tilt_rad: float = setting(0.6, lo=1e-3, hi=1.57, unit='rad',
                                  doc='tilt limit of the thrust direction')

    def __post_init__(self) -> None:
        validate(self)
        if self.f_max_n <= self.f_min_n:
            raise ConfigError(f'f_max_n = {self.f_max_n} must be > f_min_n = {self.f_min_n}')


class AttitudeSetpoint(NamedTuple):
    """An attitude + thrust setpoint and whether a limit was applied."""

    thrust_n: float
    q_wxyz: np.ndarray
    body_z_w: np.ndarray
    thrust_clamped: bool
    tilt_clamped: bool


def clamp_tilt(direction_w: np.ndarray, max_tilt_rad: float) -> tuple:
    """Return ``(unit, clamped)``: ``direction_w`` normalised, tilted at most ``max_tilt_rad``.

    A direction at or below the horizon (or zero) is replaced by the most tilted direction
    in the same azimuth (or by world up for a zero or vertical-down direction).
    """
    dx, dy, dz = vec3_floats(direction_w)
    unit, clamped = _clamp_tilt(dx, dy, dz, max_tilt_rad)
    return np.array(unit), clamped


def _clamp_tilt(dx: float, dy: float, dz: float, max_tilt_rad: float) -> tuple:
    """Return :func:`clamp_tilt` on floats: ``((x, y, z), clamped)``.

    Plain floats: numpy's call overhead dominates 3-vector arithmetic.
    """
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    if not math.isfinite(n) or n < 1e-9:
        return (0.0, 0.0, 1.0), True
    dx, dy, dz = dx / n, dy / n, dz / n
    if dz >= math.cos(max_tilt_rad):
        return (dx, dy, dz), False
    hn = math.sqrt(dx * dx + dy * dy)
    if hn < 1e-9:
        return (0.0, 0.0, 1.0), True
    s = math.sin(max_tilt_rad) / hn
    return (s * dx, s * dy, math.cos(max_tilt_rad)), True


def attitude_from_z_yaw(body_z_w: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Return the rotation with z axis ``body_z_w`` (unit, not horizontal) and heading ``yaw_rad``.

    The body x axis is the projection of the heading direction ``[cos yaw, sin yaw, 0]`` onto
    the plane normal to ``body_z_w`` (the usual geometric-control construction).
    """
    zx, zy, zz = vec3_floats(body_z_w)
    return np.array(_attitude_from_z_yaw(zx, zy, zz, yaw_rad)).reshape(3, 3)


def _attitude_from_z_yaw(zx: float, zy: float, zz: float, yaw_rad: float) -> tuple:
    """Return :func:`attitude_from_z_yaw` as 9 floats, row by row.

    Plain floats: numpy's call overhead dominates 3-vector cross products.
    """
    cx, cy = math.cos(yaw_rad), math.sin(yaw_rad)
    yx, yy, yz = -zz * cy, zz * cx, zx * cy - zy * cx             # y = z x x_c
    n = math.sqrt(yx * yx + yy * yy + yz * yz)
    yx, yy, yz = yx / n, yy / n, yz / n
    xx, xy, xz = yy * zz - yz * zy, yz * zx - yx * zz, yx * zy - yy * zx   # x = y x z
    return xx, yx, zx, xy, yy, zy, xz, yz, zz


def thrust_vector_to_attitude(f_w: np.ndarray, yaw_rad: float,
                              limits: ThrustLimits) -> AttitudeSetpoint:
    """Convert the thrust vector ``f_w`` (N, W, DESIGN §7) into a thrust + attitude setpoint.

    Args:
        f_w: desired thrust vector in W, shape (3,), N.
        yaw_rad: heading reference, rad.
        limits: thrust and tilt clamps.

    Returns:
        ``AttitudeSetpoint`` with ``thrust_n = clamp(|f_w|)`` and the quaternion of the body
        whose z axis is the tilt-clamped direction of ``f_w``. A non-finite ``f_w`` gives a
        level attitude at ``f_min_n`` with both clamp flags set (callers count it).
    """
    fx, fy, fz = vec3_floats(f_w)
    if not all(map(math.isfinite, (fx, fy, fz, yaw_rad))):
        r = attitude_from_z_yaw(E3, yaw_rad if math.isfinite(yaw_rad) else 0.0)
        return AttitudeSetpoint(limits.f_min_n, rot_to_quat(r), E3.copy(), True, True)
    mag = math.sqrt(fx * fx + fy * fy + fz * fz)
    thrust = min(max(mag, limits.f_min_n), limits.f_max_n)
    z, tilted = _clamp_tilt(fx, fy, fz, limits.max_tilt_rad)
    q = rot_to_quat_floats(*_attitude_from_z_yaw(*z, yaw_rad))
    return AttitudeSetpoint(thrust, np.array(q), np.array(z), thrust != mag, tilted)
