"""Flat ROS parameters <-> control-core settings (pure: no rclpy, no messages).

Used by the ``disturbance_observer`` and ``hybrid_controller`` node shells and by
``uam-graph`` (which writes the parameter files). The tables below are plain data:
``name: (default, description with units, (lo, hi) or None, read_only)``; the node shells
turn them into ParameterDescriptors.

- :data:`GAIN_PARAMETERS`: the ``ControllerConfig`` (mass, ``R_v``, observer and control
  gains, ``h*``, thrust limits); the gains in :data:`TUNABLE_GAINS` may change at run time.
- :data:`MISSION_PARAMETERS`: the ``MissionConfig`` of the mode machine (DESIGN §8).
- :data:`TRAJECTORY_PARAMETERS`: ``trajectory.type`` and its fields, named as in the
  scenario files (``config/scenarios``): ``ramp_sine`` (``x0_m, x_rate_mps, y_amp_m,
  y_omega_radps, duration_s``), ``rectangle`` (``center_m, width_m, height_m, speed_mps,
  laps``), ``raster`` (``origin_m, width_m, height_m, lines, segment_s``), ``hold``
  (``x0_m, y0_m, duration_s``) or ``file`` (``trajectory.file``: a taught trajectory).
  The depth ``q*_z`` of every parametric trajectory is the mission's ``contact_depth_m``.
"""

import math
from typing import Any, Dict, Mapping, Optional, Tuple

from uam_common.errors import ConfigError

from .config import ControllerConfig, MissionConfig
from .trajectory import Trajectory, trajectory_from_mapping

_PI = math.pi
ParamSpec = Tuple[Any, str, Optional[Tuple[float, float]], bool]

TUNABLE_GAINS = ('k_s', 'lambda_', 'k_d', 'k_c', 'gamma', 'M', 'C', 'K', 'k_r', 'h_star_n')

GAIN_PARAMETERS: Dict[str, ParamSpec] = {
    'mass_kg': (1.5, 'UAM mass m, kg', (1e-3, 1000.0), True),
    'r_v_zyx_rad': ([-_PI / 2, 0.0, _PI], 'virtual camera attitude R_v = Rz(a) Ry(b) Rx(c) in '
                    'W, rad', None, True),
    'k_s': (2.0, 'observer gain k_s of (14), 1/s', (1e-6, 1e4), False),
    'lambda_': (2.0, 'observer gain lambda of s = q_dot + lambda q (12), 1/s', (1e-6, 1e4),
                False),
    'k_d': (3.0, 'observer gain k_d of (15)', (1e-6, 1e4), False),
    'k_c': (1.5, 'positioning gain k_c of (26), 1/s', (1e-6, 1e4), False),
    'gamma': (1.5, 'positioning gain gamma of (26), 1/s', (1e-6, 1e4), False),
    'M': (10.0, 'target impedance inertia M of (30)', (1e-6, 1e6), False),
    'C': (30.0, 'target impedance damping C of (30) (needs C^2 >= 4 M K)', (1e-6, 1e6),
          False),
    'K': (3.0, 'target impedance stiffness K of (30)', (1e-6, 1e6), False),
    'k_r': (2.0, 'impedance gain k_r of (38), 1/s', (1e-6, 1e4), False),
    'h_star_n': ([0.0, 0.0, 5.0], 'desired tool force h* in V, N', None, False),
    'f_min_n': (0.5, 'smallest commanded thrust, N', (0.0, 1e4), True),
    'f_max_n': (30.0, 'largest commanded thrust, N (> m g)', (1e-3, 1e4), True),
    'max_tilt_rad': (0.6, 'tilt limit of the thrust direction, rad', (1e-3, 1.57), True),
    'd_hat_limit_n': (10.0, 'bound on |d_hat| per axis, N', (1e-3, 1e4), True),
    'force_filter_tau_s': (0.04, 'low-pass time constant on the measured contact force, s '
                           '(0 = raw)', (0.0, 1.0), True),
}

MISSION_PARAMETERS: Dict[str, ParamSpec] = {
    'contact_depth_m': (0.35, 'q*_z in contact and sliding, m', (1e-3, 100.0), True),
    'standoff_m': (0.15, 'extra depth while positioning and in HOLD, m', (1e-4, 100.0), True),
    'approach_xy_m': ([-0.1, 0.0], 'q*_x, q*_y while positioning, m', None, True),
    'tol_m': (0.02, 'positioning tolerance on |e|, m', (1e-5, 10.0), True),
    't_settle_s': (1.0, 'time within tolerance before CONTACT, s', (0.0, 1e4), True),
    'f_detect_n': (1.0, 'contact detected when h_z exceeds this, N', (1e-4, 1e4), True),
    't_detect_s': (0.1, 'contact detected after h_z > f_detect_n for this long, s',
                   (0.0, 1e4), True),
    'force_tol_n': (0.5, 'contact settled when |e_f,z| stays below this, N', (1e-4, 1e4),
                    True),
    't_force_settle_s': (1.0, 'time the force stays settled before SLIDING, s', (0.0, 1e4),
                         True),
    'force_filter_s': (0.5, 'low-pass of e_f used by the settle test, s', (1e-3, 1e3), True),
    'f_approach_n': (2.0, 'desired force while approaching, before contact, N (<= h*_z)',
                     (1e-3, 1e4), True),
    't_force_ramp_s': (1.0, 'h*_z ramps from f_approach_n to h*_z after contact onset, s',
                       (0.0, 1e3), True),
    't_abort_s': (0.05, 'low-pass of the force for the f_abort test, s', (1e-3, 10.0), True),
    't_contact_timeout_s': (15.0, 'no contact within this -> RETREAT, s', (1e-3, 1e4), True),
    't_lost_s': (0.5, 'tag lost longer than this -> HOLD, s', (1e-3, 1e4), True),
    'f_abort_n': (0.0, 'contact force above this -> RETREAT, N (0 = 2 h*_z)', (0.0, 1e4),
                  True),
    't_stale_s': (0.3, 'attitude or force data older than this -> HOLD, s', (1e-3, 1e4),
                  True),
    'retreat_depth_m': (0.6, 'q*_z of the retreat, m (> contact_depth_m)', (1e-3, 100.0),
                        True),
    'retreat_time_s': (4.0, 'RETREAT lasts this long before DONE, s', (1e-3, 1e4), True),
    't_lost_contact_s': (0.3, 'in or near contact, tag lost longer than this -> HOLD with a '
                         'back-off, s (<= t_lost_s)', (1e-3, 1e4), True),
    't_hold_max_s': (1.0, 'longest commanding without image feedback, then HANDOVER to the '
                     'autopilot hold, s (> t_lost_s)', (1e-3, 1e4), True),
    't_hold_resume_s': (10.0, 'a HOLD that has not resumed within this hands over, s',
                        (1e-3, 1e4), True),
    'backoff_speed_mps': (0.1, 'largest speed of the HOLD / RETREAT references and of the '
                          'blind back-off, m/s', (1e-4, 10.0), True),
    'backoff_accel_mps2': (1.0, 'acceleration of the blind back-off, m/s^2', (1e-3, 20.0),
                           True),
    'backoff_distance_m': (0.06, 'length of the blind back-off along the surface normal, m',
                           (1e-3, 5.0), True),
    'approach_speed_mps': (0.1, 'largest approach speed in CONTACT before the touch, m/s',
                           (1e-4, 10.0), True),
    'touch_speed_mps': (0.03, 'approach speed within slow_zone_m of the contact depth, m/s',
                        (1e-4, 10.0), True),
    'slow_zone_m': (0.05, 'the slow part of the approach, m', (1e-4, 10.0), True),
    'approach_overshoot_m': (0.05, 'the approach reference goes this far past the contact '
                             'depth, m', (0.0, 10.0), True),
    'env_tilt_rad': (0.55, 'safety envelope: largest commanded tilt, rad', (1e-3, 1.5708),
                     True),
    'env_thrust_frac': (0.95, 'safety envelope: largest commanded thrust / f_max_n',
                        (0.1, 1.0), True),
    'env_accel_mps2': (4.0, 'safety envelope: largest commanded image acceleration, m/s^2',
                       (1e-3, 1e3), True),
    'env_jerk_mps3': (30.0, 'safety envelope: largest rate of the low-passed commanded '
                      'acceleration, m/s^3', (1e-3, 1e5), True),
    'env_speed_mps': (0.6, 'safety envelope: largest image error rate |e_dot|, m/s',
                      (1e-3, 100.0), True),
    'env_filter_s': (0.1, 'safety envelope: low-pass of the acceleration for its rate, s',
                     (1e-3, 10.0), True),
    'env_time_s': (0.1, 'safety envelope: time outside it before the reaction, s',
                   (1e-3, 10.0), True),
    'env_distance_m': (0.25, 'safety envelope: largest growth of |e| beyond its value at the '
                       "mode's entry, m", (1e-3, 100.0), True),
    'auto_resume': (False, 'HANDOVER -> POSITIONING by itself once the tag is tracked and '
                    'still (otherwise only controller/start)', None, True),
    't_resume_s': (2.0, 'auto_resume: the tag tracked and still this long, s', (1e-3, 1e4),
                   True),
    'resume_rate_mps': (0.05, 'auto_resume: |q_dot| below this counts as still, m/s',
                        (1e-4, 10.0), True),
}

TRAJECTORY_TYPES = ('ramp_sine', 'rectangle', 'raster', 'hold', 'file')

TRAJECTORY_PARAMETERS: Dict[str, ParamSpec] = {
    'trajectory.type': ('ramp_sine', 'sliding reference: ramp_sine | rectangle | raster | '
                        'hold | file', None, True),
    'trajectory.file': ('', 'taught trajectory file (YAML/CSV) for type file', None, True),
    'trajectory.duration_s': (10.0, 'ramp_sine / hold: sliding duration, s', (1e-3, 1e5),
                              True),
    'trajectory.x0_m': (-0.1, 'ramp_sine: q*_x at t = 0; hold: q*_x, m', (-100.0, 100.0),
                        True),
    'trajectory.x_rate_mps': (0.05, 'ramp_sine: q*_x rate, m/s', (-10.0, 10.0), True),
    'trajectory.y_amp_m': (0.1, 'ramp_sine: q*_y amplitude, m', (0.0, 100.0), True),
    'trajectory.y_omega_radps': (1.0, 'ramp_sine: q*_y angular frequency, rad/s',
                                 (0.0, 1000.0), True),
    'trajectory.y0_m': (0.0, 'hold: q*_y, m', (-100.0, 100.0), True),
    'trajectory.center_m': ([0.0, 0.0], 'rectangle: centre (q*_x, q*_y), m', None, True),
    'trajectory.origin_m': ([-0.1, -0.05], 'raster: first corner (q*_x, q*_y), m', None,
                            True),
    'trajectory.width_m': (0.12, 'rectangle / raster: extent along q_x, m', (1e-4, 100.0),
                           True),
    'trajectory.height_m': (0.08, 'rectangle / raster: extent along q_y, m', (1e-4, 100.0),
                            True),
    'trajectory.speed_mps': (0.02, 'rectangle: mean path speed, m/s', (1e-5, 100.0), True),
    'trajectory.laps': (1, 'rectangle: number of laps', (1, 1000), True),
    'trajectory.lines': (4, 'raster: number of passes', (2, 1000), True),
    'trajectory.segment_s': (3.0, 'raster: duration of each segment, s', (1e-3, 1e5), True),
}


def controller_config_from_params(p: Mapping[str, Any]) -> ControllerConfig:
    """Return the validated ``ControllerConfig`` of the flat parameters ``p``.

    Only the keys of :data:`GAIN_PARAMETERS` are read (missing ones take the defaults).

    Raises:
        ConfigError: naming the parameter, its value and the allowed range.
    """
    vals = {k: p.get(k, spec[0]) for k, spec in GAIN_PARAMETERS.items()}
    vals['h_star_n'] = list(vals['h_star_n'])
    vals['r_v_zyx_rad'] = list(vals['r_v_zyx_rad'])
    return ControllerConfig.from_mapping(vals)


def params_from_controller_config(cfg: ControllerConfig) -> Dict[str, Any]:
    """Return the flat parameters of ``cfg`` except ``r_v_zyx_rad`` (a matrix in ``cfg``)."""
    return {
        'mass_kg': cfg.mass_kg, 'k_s': cfg.k_s, 'lambda_': cfg.lambda_, 'k_d': cfg.k_d,
        'k_c': cfg.k_c, 'gamma': cfg.gamma, 'M': cfg.M, 'C': cfg.C, 'K': cfg.K, 'k_r': cfg.k_r,
        'h_star_n': list(cfg.h_star_n), 'f_min_n': cfg.thrust.f_min_n,
        'f_max_n': cfg.thrust.f_max_n, 'max_tilt_rad': cfg.thrust.max_tilt_rad,
        'd_hat_limit_n': cfg.d_hat_limit_n, 'force_filter_tau_s': cfg.force_filter_tau_s,
    }


def mission_config_from_params(p: Mapping[str, Any]) -> MissionConfig:
    """Return the validated ``MissionConfig`` of the flat parameters ``p``.

    Raises:
        ConfigError: naming the parameter.
    """
    vals = {k: p.get(k, spec[0]) for k, spec in MISSION_PARAMETERS.items()}
    xy = list(vals['approach_xy_m'])
    if len(xy) != 2:
        raise ConfigError(f'approach_xy_m = {xy} must be 2 numbers')
    vals['approach_xy_m'] = (float(xy[0]), float(xy[1]))
    return MissionConfig(**vals)


def params_from_mission_config(m: MissionConfig) -> Dict[str, Any]:
    """Return the flat parameters of a ``MissionConfig``."""
    out = {k: getattr(m, k) for k in MISSION_PARAMETERS}
    out['approach_xy_m'] = list(m.approach_xy_m)
    return out


def _pair(name: str, value: Any) -> Tuple[float, float]:
    v = list(value)
    if len(v) != 2 or not all(math.isfinite(float(x)) for x in v):
        raise ConfigError(f'{name} = {v} must be 2 finite numbers')
    return float(v[0]), float(v[1])


def trajectory_spec_from_params(p: Mapping[str, Any], z_m: float) -> Dict[str, Any]:
    """Return the ``trajectory_from_mapping`` spec of the ``trajectory.*`` parameters.

    Args:
        p: flat parameters (missing ``trajectory.*`` keys take the defaults).
        z_m: ``q*_z`` of the parametric trajectories (the contact depth), m.

    Raises:
        ConfigError: for an unknown type, a missing file or bad fields.
    """
    def get(key: str) -> Any:
        full = f'trajectory.{key}'
        return p.get(full, TRAJECTORY_PARAMETERS[full][0])

    kind = get('type')
    if kind == 'ramp_sine':
        return {'type': 'ramp_sine', 'x0_m': float(get('x0_m')),
                'vx_mps': float(get('x_rate_mps')), 'amp_y_m': float(get('y_amp_m')),
                'omega_radps': float(get('y_omega_radps')), 'z_m': float(z_m),
                'duration_s': float(get('duration_s'))}
    if kind == 'hold':
        return {'type': 'hold', 'q': (float(get('x0_m')), float(get('y0_m')), float(z_m)),
                'duration_s': float(get('duration_s'))}
    if kind == 'rectangle':
        width, height = float(get('width_m')), float(get('height_m'))
        laps = int(get('laps'))
        if laps < 1:
            raise ConfigError(f'trajectory.laps = {laps} must be >= 1')
        speed = float(get('speed_mps'))
        if not speed > 0.0:
            raise ConfigError(f'trajectory.speed_mps = {speed} must be > 0')
        return {'type': 'rectangle', 'center_xy_m': _pair('trajectory.center_m',
                                                          get('center_m')),
                'width_m': width, 'height_m': height, 'z_m': float(z_m),
                'side_s': 2.0 * (width + height) / (4.0 * speed), 'laps': laps}
    if kind == 'raster':
        return {'type': 'raster', 'origin_xy_m': _pair('trajectory.origin_m',
                                                       get('origin_m')),
                'width_m': float(get('width_m')), 'height_m': float(get('height_m')),
                'lines': int(get('lines')), 'z_m': float(z_m),
                'segment_s': float(get('segment_s'))}
    if kind == 'file':
        path = str(get('file'))
        if not path:
            raise ConfigError('trajectory.type = file needs trajectory.file (a path)')
        return {'type': 'file', 'path': path}
    raise ConfigError(f'trajectory.type = {kind!r}; allowed: {list(TRAJECTORY_TYPES)}')


class _Laps:
    """A trajectory repeated ``laps`` times (the rectangle of Task A run several times)."""

    def __init__(self, base: Trajectory, laps: int) -> None:
        self.base = base
        self.laps = laps
        self.duration_s = base.duration_s * laps

    def sample(self, t_s: float):
        """Return the base trajectory's sample in the current lap."""
        d = self.base.duration_s
        if t_s >= self.duration_s:
            return self.base.sample(d)
        if t_s <= 0.0:
            return self.base.sample(0.0)
        return self.base.sample(t_s - d * min(self.laps - 1, int(t_s // d)))


def trajectory_from_params(p: Mapping[str, Any], z_m: float) -> Trajectory:
    """Return the sliding trajectory of the ``trajectory.*`` parameters (see the spec).

    Raises:
        ConfigError: for a bad spec; ``OSError`` / ``ValueError`` from loading a file.
    """
    spec = trajectory_spec_from_params(p, z_m)
    laps = spec.pop('laps', 1)
    traj = trajectory_from_mapping(spec)
    return traj if laps == 1 else _Laps(traj, laps)
