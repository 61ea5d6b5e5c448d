"""The mode machine's references ``q*(t)`` (docs/design.md §8; pure numpy, no rclpy).

The controller (``uam_control.controller``) picks one per mode: the stand-off pose of
POSITIONING (:func:`approach_pose`), the speed-limited approach of CONTACT
(:func:`contact_reference`) and its desired force (:func:`contact_force_reference`), the sliding
trajectory entered at rest (:func:`sliding_reference`), the straight ramps of HOLD and
RETREAT (:class:`Ramp`) and the blind back-off's acceleration (:func:`backoff_accel`).
Names follow the rule of ``uam_control.controller``: ``q_star``, ``q_star_dot``,
``q_star_ddot`` for q*, its rate and its acceleration (V), m, m/s, m/s^2.
"""

import math
from typing import Optional, Tuple

import numpy as np
from numpy.typing import NDArray

from .config import MissionConfig
from .trajectory import Trajectory

APPROACH_LEAD_S = 0.3     # the approach reference leads the vehicle by at most this much of
APPROACH_LEAD_MIN_M = 0.003   # its speed (at least 3 mm: the image noise on q_z)


class Ramp:
    """A reference moving in a straight line from ``start`` to ``target`` at ``speed``."""

    def __init__(self, t0_s: float, start: NDArray, target: NDArray, speed: float) -> None:
        self.t0_s = t0_s
        self.start = np.asarray(start, dtype=float).copy()
        self.target = np.asarray(target, dtype=float).copy()
        delta = self.target - self.start
        dist = float(np.linalg.norm(delta))
        self.duration_s = dist / speed
        self.velocity = delta * (speed / dist) if dist > 0.0 else np.zeros(3)

    def sample(self, t_s: float) -> Tuple[NDArray, NDArray]:
        """Return ``(q*, q*_dot)`` at ``t_s``."""
        tau = t_s - self.t0_s
        if tau >= self.duration_s:
            return self.target.copy(), np.zeros(3)
        return self.start + self.velocity * max(0.0, tau), self.velocity.copy()

    def done(self, t_s: float) -> bool:
        """Return True once the reference has reached its target."""
        return t_s - self.t0_s >= self.duration_s


def approach_pose(m: MissionConfig) -> NDArray:
    """Return POSITIONING's ``q*`` (3,): ``approach_xy_m`` at the contact depth + stand-off."""
    return np.array([m.approach_xy_m[0], m.approach_xy_m[1],
                     m.contact_depth_m + m.standoff_m])


def approach_depth(t_s: float, z0_m: float, contact_depth_m: float, m: MissionConfig
                   ) -> Tuple[float, float]:
    """Return ``(q*_z, q*_z_dot)`` of the CONTACT approach ``t_s`` after it started at ``z0_m``.

    The reference moves toward the surface at ``approach_speed_mps`` down to
    ``contact_depth + slow_zone_m``, then at ``touch_speed_mps`` down to
    ``contact_depth - approach_overshoot_m``, where it stops.
    """
    z_slow = contact_depth_m + m.slow_zone_m
    z_end = contact_depth_m - m.approach_overshoot_m
    fast = max(0.0, z0_m - max(z_slow, z_end))
    t_fast = fast / m.approach_speed_mps
    if t_s < t_fast:
        return z0_m - m.approach_speed_mps * t_s, -m.approach_speed_mps
    z1 = z0_m - fast
    z = z1 - m.touch_speed_mps * (t_s - t_fast)
    if z <= z_end:
        return min(z1, z_end), 0.0
    return z, -m.touch_speed_mps


def contact_reference(tau_s: float, z0_m: float, touch_z_m: Optional[float],
                      q_z_m: Optional[float], m: MissionConfig) -> Tuple[NDArray, NDArray]:
    """Return CONTACT's ``(q*, q*_dot)`` ``tau_s`` after the mode began at depth ``z0_m``.

    The approach of :func:`approach_depth` at the stand-off's ``(q*_x, q*_y)``, stopped at
    ``touch_z_m`` once the tool touched (None before). It never leads the vehicle's depth
    ``q_z_m`` (None: no image yet) by more than ``APPROACH_LEAD_S`` of its speed (at least
    ``APPROACH_LEAD_MIN_M``): a vehicle held back (wind, a lagging observer) then closes in
    at the ramp's speed, not at whatever speed its accumulated lag would command.
    """
    q_star = approach_pose(m)
    if touch_z_m is not None:
        q_star[2] = touch_z_m
        return q_star, np.zeros(3)
    z, z_dot = approach_depth(tau_s, z0_m, m.contact_depth_m, m)
    if q_z_m is not None and z_dot < 0.0:
        lead = max(APPROACH_LEAD_MIN_M, -z_dot * APPROACH_LEAD_S)
        z = max(z, q_z_m - lead)
    q_star[2] = z
    return q_star, np.array([0.0, 0.0, z_dot])


def contact_force_reference(h_star: NDArray, since_onset_s: Optional[float],
                            m: MissionConfig) -> NDArray:
    """Return CONTACT's desired force h* (3,), N, from the final ``h_star`` (V).

    Before the contact onset (``since_onset_s`` None) ``h*_z`` is ``f_approach_n`` (at most
    the final ``h*_z``); after it, it ramps linearly to the final value over
    ``t_force_ramp_s``.
    """
    h = np.array(h_star, dtype=float)
    f_app = min(m.f_approach_n, h[2])
    if since_onset_s is None:
        h[2] = f_app
    elif m.t_force_ramp_s > 0.0:
        x = min(1.0, since_onset_s / m.t_force_ramp_s)
        h[2] = f_app + x * (h[2] - f_app)
    return h


def backoff_accel(tau_s: float, m: MissionConfig) -> float:
    """Return the blind back-off's acceleration away from the surface at ``tau_s``, m/s^2.

    A trapezoidal speed profile: ``backoff_accel_mps2`` up to ``backoff_speed_mps``, a
    coast, the same deceleration to rest after ``backoff_distance_m`` (a triangle when the
    distance is too short for the full speed).
    """
    a, v, d = m.backoff_accel_mps2, m.backoff_speed_mps, m.backoff_distance_m
    t_acc = v / a
    if a * t_acc * t_acc > d:                 # triangle: never reaches v
        t_acc = math.sqrt(d / a)
        t_coast = 0.0
    else:
        t_coast = (d - a * t_acc * t_acc) / v
    if tau_s < 0.0:
        return 0.0
    if tau_s < t_acc:
        return a
    if tau_s < t_acc + t_coast:
        return 0.0
    if tau_s < 2.0 * t_acc + t_coast:
        return -a
    return 0.0


def sliding_reference(trajectory: Trajectory, t_s: float, ramp_s: float
                      ) -> Tuple[NDArray, NDArray, NDArray]:
    """Return ``(q*, q*_dot, q*_ddot)`` ``t_s`` after SLIDING entry, with a smooth start.

    With ``ramp_s > 0`` the trajectory runs on a warped time ``tau(t)`` whose rate
    ``r = 3 x^2 - 2 x^3`` (``x = t / ramp_s``) rises from 0 to 1 over ``ramp_s``:
    ``q* = traj(tau)``, ``q*_dot = traj'(tau) r``,
    ``q*_ddot = traj''(tau) r^2 + traj'(tau) r_dot``.
    The reference leaves the contact point at rest; from ``ramp_s`` on it is the trajectory
    ``ramp_s / 2`` late.
    """
    if ramp_s <= 0.0 or t_s >= ramp_s:
        q, qd, qdd = trajectory.sample(t_s - 0.5 * ramp_s if ramp_s > 0.0 else t_s)
        return np.asarray(q, dtype=float), np.asarray(qd, dtype=float), \
            np.asarray(qdd, dtype=float)
    x = max(0.0, t_s) / ramp_s
    tau = ramp_s * (x ** 3 - 0.5 * x ** 4)
    r = 3.0 * x * x - 2.0 * x ** 3
    r_dot = (6.0 * x - 6.0 * x * x) / ramp_s
    q, qd, qdd = trajectory.sample(tau)
    qd = np.asarray(qd, dtype=float)
    return (np.asarray(q, dtype=float), qd * r, np.asarray(qdd, dtype=float) * r * r
            + qd * r_dot)
