"""Validated settings of the control core (DESIGN §4-§8, Table I / Table IV).

Every setting is a frozen dataclass checked in ``__post_init__``; a bad value raises
``ConfigError`` naming the field, the value and the allowed range.
"""

from dataclasses import dataclass, field, fields
from typing import Any, Mapping, Tuple

import numpy as np
from uam_common.errors import ConfigError, require_finite, require_positive, require_range
from uam_common.geometry import is_rotation, rot_zyx
from uam_common.thrust import ThrustLimits


Vec3T = Tuple[float, float, float]


def impedance_roots(m: float, c: float, k: float) -> Tuple[float, float]:
    """Return ``(Lambda, Gamma)``: roots of ``x^2 - (C/M) x + K/M`` (33)-(34), Lambda the larger.

    Raises:
        ConfigError: unless both roots are real and positive.
    """
    require_positive('M', m)
    require_positive('C', c)
    require_positive('K', k)
    disc = (c / m) ** 2 - 4.0 * k / m
    if disc < 0.0:
        raise ConfigError(
            f'M, C, K = {m}, {c}, {k} give complex Lambda, Gamma: need C^2 >= 4 M K '
            f'(C^2 = {c * c:g}, 4 M K = {4 * m * k:g})')
    root = np.sqrt(disc)
    lam, gam = 0.5 * (c / m + root), 0.5 * (c / m - root)
    if gam <= 0.0:
        raise ConfigError(f'M, C, K = {m}, {c}, {k} give Gamma = {gam:g}, which must be > 0')
    return float(lam), float(gam)


def _vec3(name: str, value: Any) -> Vec3T:
    try:
        arr = np.asarray(value, dtype=float).reshape(3)
    except (TypeError, ValueError):
        raise ConfigError(f'{name} = {value!r} must be 3 numbers') from None
    for i, v in enumerate(arr):
        require_finite(f'{name}[{i}]', v)
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@dataclass(frozen=True)
class ControllerConfig:
    """Gains and model of the observer and the hybrid law.

    Attributes:
        mass_kg: UAM mass m, kg (> 0).
        r_v: virtual camera attitude ``R_v`` in W, rows of a 3x3 rotation.
        k_s, lambda_, k_d: observer gains (14)-(16) (> 0).
        k_c, gamma: positioning gains (26) (> 0).
        M, C, K: target impedance (30) (> 0, real positive Lambda, Gamma).
        k_r: impedance gain (38) (> 0).
        h_star_n: desired force in V, N.
        thrust: thrust and tilt limits.
        d_hat_limit_n: bound on |d_hat| used by the laws (saturation), N (> 0).
        force_filter_tau_s: time constant of the low-pass on the measured contact force
            used by the laws and the observer, s ([0, 1]; 0 = raw).
    """

    mass_kg: float = 1.5
    r_v: Tuple[Vec3T, Vec3T, Vec3T] = tuple(map(tuple, rot_zyx(-np.pi / 2, 0.0, np.pi)))
    k_s: float = 2.0
    lambda_: float = 2.0
    k_d: float = 3.0
    k_c: float = 1.5
    gamma: float = 1.5
    M: float = 10.0
    C: float = 30.0
    K: float = 3.0
    k_r: float = 2.0
    h_star_n: Vec3T = (0.0, 0.0, 5.0)
    thrust: ThrustLimits = field(default_factory=ThrustLimits)
    d_hat_limit_n: float = 10.0
    force_filter_tau_s: float = 0.04

    def __post_init__(self) -> None:
        require_positive('mass_kg', self.mass_kg)
        require_range('force_filter_tau_s', self.force_filter_tau_s, 0.0, 1.0)
        for name in ('k_s', 'lambda_', 'k_d', 'k_c', 'gamma', 'k_r', 'd_hat_limit_n'):
            require_positive(name, getattr(self, name))
        impedance_roots(self.M, self.C, self.K)
        try:
            r = np.asarray(self.r_v, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f'r_v = {self.r_v!r} must be a 3x3 rotation matrix') from None
        if not is_rotation(r, tol=1e-6):
            raise ConfigError(f'r_v = {np.round(r, 6).tolist()} is not orthonormal with det +1')
        object.__setattr__(self, 'r_v', tuple(map(tuple, r.tolist())))
        object.__setattr__(self, 'h_star_n', _vec3('h_star_n', self.h_star_n))
        if not isinstance(self.thrust, ThrustLimits):
            raise ConfigError(f'thrust = {self.thrust!r} must be a ThrustLimits')
        if self.thrust.f_max_n <= self.mass_kg * 9.81:
            raise ConfigError(f'thrust.f_max_n = {self.thrust.f_max_n} cannot hold the weight '
                              f'm g = {self.mass_kg * 9.81:.3f} N')

    @property
    def R_v(self) -> np.ndarray:  # noqa: N802 - the paper's symbol
        """Return ``R_v`` as a (3, 3) array."""
        return np.asarray(self.r_v, dtype=float)

    @property
    def Lambda(self) -> float:  # noqa: N802
        """Return the larger root of (33)-(34), Lambda."""
        return impedance_roots(self.M, self.C, self.K)[0]

    @property
    def Gamma(self) -> float:  # noqa: N802
        """Return the smaller root of (33)-(34), Gamma."""
        return impedance_roots(self.M, self.C, self.K)[1]

    @property
    def h_star(self) -> np.ndarray:
        """Return ``h*`` (3,), N."""
        return np.asarray(self.h_star_n, dtype=float)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> 'ControllerConfig':
        """Build a config from a flat mapping (scenario or ROS parameters).

        Keys are the field names; ``r_v_zyx_rad`` (three angles of ``Rotzyx``) may replace
        ``r_v``; ``f_min_n``, ``f_max_n``, ``max_tilt_rad`` fill ``thrust``; ``lambda`` is
        accepted for ``lambda_``. Unknown keys raise ``ConfigError`` naming them.
        """
        vals = dict(values)
        if 'lambda' in vals:
            vals['lambda_'] = vals.pop('lambda')
        if 'r_v_zyx_rad' in vals:
            vals['r_v'] = rot_zyx(*_vec3('r_v_zyx_rad', vals.pop('r_v_zyx_rad')))
        thrust_keys = {f.name for f in fields(ThrustLimits)}
        thrust_vals = {k: vals.pop(k) for k in list(vals) if k in thrust_keys}
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(vals) - known)
        if unknown:
            raise ConfigError(f'unknown controller setting(s) {unknown}; allowed: {sorted(known)}')
        if thrust_vals:
            vals['thrust'] = ThrustLimits(**{k: float(v) for k, v in thrust_vals.items()})
        for k, v in list(vals.items()):
            if k not in ('r_v', 'h_star_n', 'thrust'):
                vals[k] = require_finite(k, v)
        return cls(**vals)


@dataclass(frozen=True)
class MissionConfig:
    """Mode-machine settings (DESIGN §8).

    Attributes:
        contact_depth_m: ``q*_z`` used in contact and sliding, m (> 0).
        standoff_m: extra depth for positioning and hold, m (> 0).
        approach_xy_m: ``q*_x, q*_y`` for positioning, m (None: the trajectory's start).
        tol_m: positioning tolerance on |e|, m (> 0).
        t_settle_s: time within tolerance before CONTACT, s (>= 0).
        f_detect_n: contact detected when ``h_z`` exceeds this, N (> 0).
        t_detect_s: ... for this long, s (>= 0).
        force_tol_n: contact settled when the low-passed |e_f,z| stays below this, N (> 0).
        force_filter_s: time constant of that low-pass, s (> 0).
        t_force_settle_s: ... for this long, s (>= 0).
        f_approach_n: desired force while approaching, before contact is detected, N (> 0;
            capped at h*_z): a reduced approach force limits the impact speed to about
            ``f_approach / C`` (the impedance's terminal velocity).
        t_force_ramp_s: after contact onset h*_z ramps from ``f_approach`` to h*_z over
            this, s (>= 0).
        t_contact_timeout_s: no contact within this -> RETREAT, s (> 0).
        t_lost_s: tag lost longer than this -> HOLD, s (> 0).
        f_abort_n: contact force above this -> RETREAT, N (> f_detect_n; 0 = 2 h*_z).
        t_abort_s: time constant of the low-pass the abort test applies, s (> 0): an
            impact spike of a few ms is not an overload.
        t_stale_s: attitude or force data older than this -> HOLD, s (> 0).
        retreat_depth_m: ``q*_z`` of the retreat, m (> contact_depth_m).
        retreat_time_s: RETREAT lasts this long before DONE, s (> 0).

    Failsafes (docs/safety.md):
        t_lost_contact_s: in or near contact, the tag lost longer than this -> HOLD with a
            back-off, s (> 0; <= t_lost_s).
        t_hold_max_s: the longest the controller commands without image feedback, counted
            from the last image; then HANDOVER to the autopilot's own hold, s (> t_lost_s).
        t_hold_resume_s: a HOLD (with the tag in view) that has not resumed POSITIONING
            within this hands over too, s (> 0): HOLD is a failsafe, not a place to stay.
        backoff_speed_mps: the largest speed of every reference that moves away from the
            surface (HOLD, RETREAT) and of the blind back-off, m/s (> 0).
        backoff_accel_mps2: acceleration of the blind back-off profile, m/s^2 (> 0).
        backoff_distance_m: length of the blind back-off along the surface normal, m (> 0).
        approach_speed_mps: largest approach speed in CONTACT before the touch, m/s (> 0).
        touch_speed_mps: approach speed within ``slow_zone_m`` of the contact depth, m/s
            (> 0, <= approach_speed_mps): the damper force at the touch is about
            ``c_env * touch_speed``, which keeps the onset under 1.5 h*.
        slow_zone_m: the slow part of the approach, m (> 0).
        approach_overshoot_m: the approach reference goes this far past the contact depth
            (so that a surface further than expected is still reached), m (>= 0).
        env_tilt_rad, env_thrust_frac, env_accel_mps2, env_jerk_mps3, env_speed_mps,
        env_distance_m: the safety envelope, checked in every mode that commands with image
            feedback: the commanded tilt, the commanded thrust as a fraction of ``f_max``,
            the commanded image acceleration and its rate (low-passed over
            ``env_filter_s``), the image error rate |e_dot|, and how far |e| grew beyond
            its value at the mode's entry. Outside it for ``env_time_s``
            (a single-sample spike is not a failure): RETREAT from CONTACT or SLIDING,
            HANDOVER otherwise.
        auto_resume: in HANDOVER, go back to POSITIONING by itself once the tag has been
            tracked for ``t_resume_s`` with |q_dot| below ``resume_rate_mps``; otherwise
            only ``start()`` resumes.
    """

    contact_depth_m: float = 0.35
    standoff_m: float = 0.15
    approach_xy_m: Tuple[float, float] = (-0.1, 0.0)
    tol_m: float = 0.02
    t_settle_s: float = 1.0
    f_detect_n: float = 1.0
    t_detect_s: float = 0.1
    force_tol_n: float = 0.5
    force_filter_s: float = 0.5
    t_force_settle_s: float = 1.0
    f_approach_n: float = 2.0
    t_force_ramp_s: float = 1.0
    t_contact_timeout_s: float = 15.0
    t_lost_s: float = 0.5
    f_abort_n: float = 0.0
    t_abort_s: float = 0.05
    t_stale_s: float = 0.3
    retreat_depth_m: float = 0.6
    retreat_time_s: float = 4.0
    t_lost_contact_s: float = 0.3
    t_hold_max_s: float = 1.0
    t_hold_resume_s: float = 10.0
    backoff_speed_mps: float = 0.1
    backoff_accel_mps2: float = 1.0
    backoff_distance_m: float = 0.06
    approach_speed_mps: float = 0.1
    touch_speed_mps: float = 0.03
    slow_zone_m: float = 0.05
    approach_overshoot_m: float = 0.05
    env_tilt_rad: float = 0.55
    env_thrust_frac: float = 0.95
    env_accel_mps2: float = 4.0
    env_jerk_mps3: float = 30.0
    env_speed_mps: float = 0.6
    env_filter_s: float = 0.1
    env_time_s: float = 0.1
    env_distance_m: float = 0.25
    auto_resume: bool = False
    t_resume_s: float = 2.0
    resume_rate_mps: float = 0.05

    def __post_init__(self) -> None:
        for name in ('contact_depth_m', 'standoff_m', 'tol_m', 'f_detect_n', 'force_tol_n',
                     'force_filter_s', 'f_approach_n', 't_abort_s',
                     't_contact_timeout_s', 't_lost_s', 't_stale_s', 'retreat_time_s',
                     't_lost_contact_s', 't_hold_max_s', 't_hold_resume_s',
                     'backoff_speed_mps',
                     'backoff_accel_mps2', 'backoff_distance_m', 'approach_speed_mps',
                     'touch_speed_mps', 'slow_zone_m', 'env_accel_mps2', 'env_jerk_mps3',
                     'env_speed_mps', 'env_filter_s', 'env_time_s', 'env_distance_m',
                     't_resume_s', 'resume_rate_mps'):
            require_positive(name, getattr(self, name))
        for name in ('t_settle_s', 't_detect_s', 't_force_settle_s', 't_force_ramp_s',
                     'approach_overshoot_m'):
            require_range(name, getattr(self, name), 0.0, 1e4)
        require_range('env_tilt_rad', self.env_tilt_rad, 1e-3, np.pi / 2)
        require_range('env_thrust_frac', self.env_thrust_frac, 0.1, 1.0)
        xy = np.asarray(self.approach_xy_m, dtype=float).reshape(2)
        for i, v in enumerate(xy):
            require_finite(f'approach_xy_m[{i}]', v)
        object.__setattr__(self, 'approach_xy_m', (float(xy[0]), float(xy[1])))
        object.__setattr__(self, 'auto_resume', bool(self.auto_resume))
        if require_range('f_abort_n', self.f_abort_n, 0.0, 1e6) != 0.0 and \
                self.f_abort_n <= self.f_detect_n:
            raise ConfigError(f'f_abort_n = {self.f_abort_n} must be 0 (= 2 h*_z) or > '
                              f'f_detect_n = {self.f_detect_n}')
        if self.t_lost_contact_s > self.t_lost_s:
            raise ConfigError(f't_lost_contact_s = {self.t_lost_contact_s} must be <= '
                              f't_lost_s = {self.t_lost_s}')
        if self.t_hold_max_s <= self.t_lost_s:
            raise ConfigError(f't_hold_max_s = {self.t_hold_max_s} must be > t_lost_s = '
                              f'{self.t_lost_s} (HOLD needs time to act)')
        if self.touch_speed_mps > self.approach_speed_mps:
            raise ConfigError(f'touch_speed_mps = {self.touch_speed_mps} must be <= '
                              f'approach_speed_mps = {self.approach_speed_mps}')
        if require_positive('retreat_depth_m', self.retreat_depth_m) <= self.contact_depth_m:
            raise ConfigError(f'retreat_depth_m = {self.retreat_depth_m} must be > '
                              f'contact_depth_m = {self.contact_depth_m}')
