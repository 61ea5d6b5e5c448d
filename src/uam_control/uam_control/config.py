"""Validated settings of the control core (DESIGN §4-§8, Table I / Table IV).

Every setting is declared once, as a ``uam_common.settings.setting`` field (default, unit,
range, description, tunable); ``__post_init__`` checks them with ``validate`` (a bad value
raises ``ConfigError`` naming the field, the value and the allowed range) and then the
relations between fields. The node parameter tables (``uam_control.params``) are generated
from these fields; ``mass_kg`` and ``r_v`` are the vehicle-wide values of
``uam_common.vehicle.VehicleSettings`` (declared there, parameters ``mass_kg`` and
``r_v_zyx_rad``).
"""

from dataclasses import dataclass, fields
from typing import Any, Mapping, Tuple

import numpy as np
from uam_common.errors import ConfigError, require_finite, require_positive
from uam_common.geometry import GRAVITY_MPS2, is_rotation, rot_zyx
from uam_common.settings import default_of, same_as, setting, settings_group, validate
from uam_common.thrust import ThrustLimits
from uam_common.vehicle import VehicleSettings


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

    mass_kg: float = same_as(VehicleSettings, 'mass_kg', ros=False)
    r_v: Tuple[Vec3T, Vec3T, Vec3T] = setting(
        tuple(map(tuple, rot_zyx(*default_of(VehicleSettings, 'r_v_zyx_rad')))), kind='other',
        doc='virtual camera attitude R_v in W, rows (the vehicle-wide r_v_zyx_rad)',
        ros=False)
    k_s: float = setting(2.0, lo=1e-06, hi=10000.0, unit='1/s',
                         doc='observer gain k_s of (14)', tunable=True)
    lambda_: float = setting(2.0, lo=1e-06, hi=10000.0, unit='1/s',
                             doc='observer gain lambda of s = q_dot + lambda q (12)', tunable=True)
    k_d: float = setting(3.0, lo=1e-06, hi=10000.0, doc='observer gain k_d of (15)', tunable=True)
    k_c: float = setting(1.5, lo=1e-06, hi=10000.0, unit='1/s',
                         doc='positioning gain k_c of (26)', tunable=True)
    gamma: float = setting(1.5, lo=1e-06, hi=10000.0, unit='1/s',
                           doc='positioning gain gamma of (26)', tunable=True)
    M: float = setting(10.0, lo=1e-06, hi=1000000.0,
                       doc='target impedance inertia M of (30)', tunable=True)
    C: float = setting(30.0, lo=1e-06, hi=1000000.0,
                       doc='target impedance damping C of (30) (needs C^2 >= 4 M K)', tunable=True)
    K: float = setting(3.0, lo=1e-06, hi=1000000.0,
                       doc='target impedance stiffness K of (30)', tunable=True)
    k_r: float = setting(2.0, lo=1e-06, hi=10000.0, unit='1/s',
                         doc='impedance gain k_r of (38)', tunable=True)
    h_star_n: Vec3T = setting((0.0, 0.0, 5.0), unit='N',
                              doc='desired tool force h* in V', tunable=True)
    thrust: ThrustLimits = settings_group(ThrustLimits)
    d_hat_limit_n: float = setting(10.0, lo=0.001, hi=10000.0, unit='N',
                                   doc='bound on |d_hat| per axis')
    force_filter_tau_s: float = setting(0.04, lo=0.0, hi=1.0, unit='s',
                                        doc='low-pass time constant on the measured contact '
                                            'force (0 = raw)')

    def __post_init__(self) -> None:
        validate(self)
        impedance_roots(self.M, self.C, self.K)
        try:
            r = np.asarray(self.r_v, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f'r_v = {self.r_v!r} must be a 3x3 rotation matrix') from None
        if not is_rotation(r, tol=1e-6):
            raise ConfigError(f'r_v = {np.round(r, 6).tolist()} is not orthonormal with det +1')
        object.__setattr__(self, 'r_v', tuple(map(tuple, r.tolist())))
        if not isinstance(self.thrust, ThrustLimits):
            raise ConfigError(f'thrust = {self.thrust!r} must be a ThrustLimits')
        if self.thrust.f_max_n <= self.mass_kg * GRAVITY_MPS2:
            raise ConfigError(f'thrust.f_max_n = {self.thrust.f_max_n} cannot hold the weight '
                              f'm g = {self.mass_kg * GRAVITY_MPS2:.3f} N')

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
        blind_brake_1ps: without images the command brakes the image rate the vehicle last
            had: ``a = k q_dot_last exp(-k t_blind)``, so q_dot decays as ``exp(-k t)`` and
            the vehicle stops within ``|q_dot_last| / k`` (1/s, >= 0; 0 = none). Without it
            a vehicle blinded while descending kept its speed until the hand-over.
        approach_speed_mps: largest approach speed in CONTACT before the touch, m/s (> 0).
        touch_speed_mps: approach speed within ``slow_zone_m`` of the contact depth, m/s
            (> 0, <= approach_speed_mps): the damper force at the touch is about
            ``c_env * touch_speed``, which keeps the onset under 1.5 h*.
        slow_zone_m: the slow part of the approach, m (> 0).
        slide_ramp_s: the sliding reference starts at rest and reaches its own speed over
            this time, s (>= 0; 0 = the paper's jump of q*_dot at SLIDING entry): the
            reference runs on a warped time whose rate rises as ``3 x^2 - 2 x^3``
            (``x = t / slide_ramp_s``), so q*, q*_dot are continuous and q*_ddot bounded.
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

    contact_depth_m: float = setting(0.35, lo=0.001, hi=100.0, unit='m',
                                     doc='q*_z in contact and sliding')
    standoff_m: float = setting(0.15, lo=0.0001, hi=100.0, unit='m',
                                doc='extra depth while positioning and in HOLD')
    approach_xy_m: Tuple[float, float] = setting((-0.1, 0.0), unit='m',
                                                 doc='q*_x, q*_y while positioning')
    tol_m: float = setting(0.02, lo=1e-05, hi=10.0, unit='m', doc='positioning tolerance on |e|')
    t_settle_s: float = setting(1.0, lo=0.0, hi=10000.0, unit='s',
                                doc='time within tolerance before CONTACT')
    f_detect_n: float = setting(1.0, lo=0.0001, hi=10000.0, unit='N',
                                doc='contact detected when h_z exceeds this')
    t_detect_s: float = setting(0.1, lo=0.0, hi=10000.0, unit='s',
                                doc='contact detected after h_z > f_detect_n for this long')
    force_tol_n: float = setting(0.5, lo=0.0001, hi=10000.0, unit='N',
                                 doc='contact settled when |e_f,z| stays below this')
    force_filter_s: float = setting(0.5, lo=0.001, hi=1000.0, unit='s',
                                    doc='low-pass of e_f used by the settle test')
    t_force_settle_s: float = setting(1.0, lo=0.0, hi=10000.0, unit='s',
                                      doc='time the force stays settled before SLIDING')
    f_approach_n: float = setting(2.0, lo=0.001, hi=10000.0, unit='N',
                                  doc='desired force while approaching, before contact (<= h*_z)')
    t_force_ramp_s: float = setting(1.0, lo=0.0, hi=1000.0, unit='s',
                                    doc='h*_z ramps from f_approach_n to h*_z after contact onset')
    t_contact_timeout_s: float = setting(15.0, lo=0.001, hi=10000.0, unit='s',
                                         doc='no contact within this -> RETREAT')
    t_lost_s: float = setting(0.5, lo=0.001, hi=10000.0, unit='s',
                              doc='tag lost longer than this -> HOLD')
    f_abort_n: float = setting(0.0, lo=0.0, hi=10000.0, unit='N',
                               doc='contact force above this -> RETREAT (0 = 2 h*_z)')
    t_abort_s: float = setting(0.05, lo=0.001, hi=10.0, unit='s',
                               doc='low-pass of the force for the f_abort test')
    t_stale_s: float = setting(0.3, lo=0.001, hi=10000.0, unit='s',
                               doc='attitude or force data older than this -> HOLD')
    retreat_depth_m: float = setting(0.6, lo=0.001, hi=100.0, unit='m',
                                     doc='q*_z of the retreat (> contact_depth_m)')
    retreat_time_s: float = setting(4.0, lo=0.001, hi=10000.0, unit='s',
                                    doc='RETREAT lasts this long before DONE')
    t_lost_contact_s: float = setting(0.3, lo=0.001, hi=10000.0, unit='s',
                                      doc='in or near contact, tag lost longer than this -> HOLD '
                                          'with a back-off (<= t_lost_s)')
    t_hold_max_s: float = setting(1.0, lo=0.001, hi=10000.0, unit='s',
                                  doc='longest commanding without image feedback, then HANDOVER '
                                      'to the autopilot hold (> t_lost_s)')
    t_hold_resume_s: float = setting(10.0, lo=0.001, hi=10000.0, unit='s',
                                     doc='a HOLD that has not resumed within this hands over')
    backoff_speed_mps: float = setting(0.1, lo=0.0001, hi=10.0, unit='m/s',
                                       doc='largest speed of the HOLD / RETREAT references and '
                                           'of the blind back-off')
    backoff_accel_mps2: float = setting(1.0, lo=0.001, hi=20.0, unit='m/s^2',
                                        doc='acceleration of the blind back-off')
    backoff_distance_m: float = setting(0.06, lo=0.001, hi=5.0, unit='m',
                                        doc='length of the blind back-off along the surface '
                                            'normal')
    blind_brake_1ps: float = setting(2.0, lo=0.0, hi=50.0, unit='1/s',
                                     doc='blind: the last image rate decays at this rate '
                                         '(0 = no braking)')
    approach_speed_mps: float = setting(0.1, lo=0.0001, hi=10.0, unit='m/s',
                                        doc='largest approach speed in CONTACT before the touch')
    touch_speed_mps: float = setting(0.03, lo=0.0001, hi=10.0, unit='m/s',
                                     doc='approach speed within slow_zone_m of the contact depth')
    slow_zone_m: float = setting(0.05, lo=0.0001, hi=10.0, unit='m',
                                 doc='the slow part of the approach')
    slide_ramp_s: float = setting(1.0, lo=0.0, hi=60.0, unit='s',
                                  doc='the sliding reference reaches its speed over this '
                                      'time (0: a jump)')
    approach_overshoot_m: float = setting(0.05, lo=0.0, hi=10.0, unit='m',
                                          doc='the approach reference goes this far past the '
                                              'contact depth')
    env_tilt_rad: float = setting(0.55, lo=0.001, hi=1.5708, unit='rad',
                                  doc='safety envelope: largest commanded tilt')
    env_thrust_frac: float = setting(0.95, lo=0.1, hi=1.0,
                                     doc='safety envelope: largest commanded thrust / f_max_n')
    env_accel_mps2: float = setting(4.0, lo=0.001, hi=1000.0, unit='m/s^2',
                                    doc='safety envelope: largest commanded image acceleration')
    env_jerk_mps3: float = setting(30.0, lo=0.001, hi=100000.0, unit='m/s^3',
                                   doc='safety envelope: largest rate of the low-passed '
                                       'commanded acceleration')
    env_speed_mps: float = setting(0.6, lo=0.001, hi=100.0, unit='m/s',
                                   doc='safety envelope: largest image error rate |e_dot|')
    env_filter_s: float = setting(0.1, lo=0.001, hi=10.0, unit='s',
                                  doc='safety envelope: low-pass of the acceleration for its rate')
    env_time_s: float = setting(0.1, lo=0.001, hi=10.0, unit='s',
                                doc='safety envelope: time outside it before the reaction')
    env_distance_m: float = setting(0.25, lo=0.001, hi=100.0, unit='m',
                                    doc='safety envelope: largest growth of |e| beyond its value '
                                        "at the mode's entry")
    auto_resume: bool = setting(False,
                                doc='HANDOVER -> POSITIONING by itself once the tag is tracked '
                                    'and still (otherwise only controller/start)')
    t_resume_s: float = setting(2.0, lo=0.001, hi=10000.0, unit='s',
                                doc='auto_resume: the tag tracked and still this long')
    resume_rate_mps: float = setting(0.05, lo=0.0001, hi=10.0, unit='m/s',
                                     doc='auto_resume: |q_dot| below this counts as still')

    def __post_init__(self) -> None:
        validate(self)
        if self.f_abort_n != 0.0 and self.f_abort_n <= self.f_detect_n:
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
        if self.retreat_depth_m <= self.contact_depth_m:
            raise ConfigError(f'retreat_depth_m = {self.retreat_depth_m} must be > '
                              f'contact_depth_m = {self.contact_depth_m}')
