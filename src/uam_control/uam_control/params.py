"""Flat ROS parameters <-> control-core settings (pure: no rclpy, no messages).

Used by the ``disturbance_observer`` and ``hybrid_controller`` node shells and by
``uam-graph`` (which writes the parameter files). The tables below are plain data:
``name: (default, description with units, (lo, hi) or None, read_only)``; the node shells
turn them into ParameterDescriptors. The gain and mission tables are generated from the
settings fields of ``ControllerConfig`` and ``MissionConfig`` (``uam_common.settings``).

- :data:`GAIN_PARAMETERS`: the ``ControllerConfig`` (mass, ``R_v``, observer and control
  gains, ``h*``, thrust limits); the gains in :data:`TUNABLE_GAINS` may change at run time.
- :data:`MISSION_PARAMETERS`: the ``MissionConfig`` of the mode machine (DESIGN §8).
- :data:`TRAJECTORY_PARAMETERS`: ``trajectory.type`` and its fields, generated from
  :class:`TrajectorySettings`, the one trajectory vocabulary that the scenario files
  (``config/scenarios``, ``uam_sim.world.scenario``) also use: ``ramp_sine`` (``x0_m,
  x_rate_mps, y_amp_m, y_omega_radps, duration_s``), ``rectangle`` (``center_m, width_m,
  height_m, speed_mps, laps``), ``raster`` (``origin_m, width_m, height_m, lines,
  segment_s``), ``hold`` (``x0_m, y0_m, duration_s``) or ``file`` (``trajectory.file``: a
  taught trajectory). The depth ``q*_z`` of every parametric trajectory is the mission's
  ``contact_depth_m``.
"""

from dataclasses import dataclass
from typing import Any, Dict, Iterable, Mapping, Tuple

from uam_common.errors import ConfigError
from uam_common.settings import (default_of, param_table, params_of, ParamSpec, setting,
                                 tunable_names, validate)
from uam_common.vehicle import vehicle_params

from .config import ControllerConfig, MissionConfig
from .trajectory import Trajectory, trajectory_from_mapping


# Generated from the settings' one declaration (uam_control.config): defaults, units,
# ranges and read-only (not tunable) come from the dataclass fields. The vehicle-wide mass and
# R_v are uam_common.vehicle's (VEHICLE_GAIN_PARAMETERS), not ControllerConfig's.
VEHICLE_GAIN_PARAMETERS: Dict[str, ParamSpec] = vehicle_params('mass_kg', 'r_v_zyx_rad')
GAIN_PARAMETERS: Dict[str, ParamSpec] = param_table(ControllerConfig)
TUNABLE_GAINS = tunable_names(ControllerConfig)
MISSION_PARAMETERS: Dict[str, ParamSpec] = param_table(MissionConfig)

# The trajectory vocabulary: which fields of TrajectorySettings each type reads.
TRAJECTORY_FIELDS: Dict[str, Tuple[str, ...]] = {
    'ramp_sine': ('duration_s', 'x0_m', 'x_rate_mps', 'y_amp_m', 'y_omega_radps'),
    'rectangle': ('center_m', 'width_m', 'height_m', 'speed_mps', 'laps'),
    'raster': ('origin_m', 'width_m', 'height_m', 'lines', 'segment_s'),
    'hold': ('duration_s', 'x0_m', 'y0_m'),
    'file': ('file',),
}
TRAJECTORY_TYPES = tuple(TRAJECTORY_FIELDS)


def _traj(default: Any, doc: str, name: str, **kw: Any) -> Any:
    return setting(default, doc=doc, param=f'trajectory.{name}', **kw)


@dataclass(frozen=True)
class TrajectorySettings:
    """The sliding reference's settings: ``trajectory.<field>`` parameters, scenario keys.

    One declaration for the ``hybrid_controller`` node and the scenario schema
    (``uam_sim.world.scenario`` builds its trajectory fields from these); which fields a
    type reads is :data:`TRAJECTORY_FIELDS`.
    """

    type: str = _traj('ramp_sine', 'sliding reference: ramp_sine | rectangle | raster | hold | '
                      'file', 'type', choices=TRAJECTORY_TYPES)
    file: str = _traj('', 'taught trajectory file (YAML/CSV) for type file', 'file')
    duration_s: float = _traj(10.0, 'ramp_sine / hold: sliding duration', 'duration_s',
                              lo=1e-3, hi=1e5, unit='s')
    x0_m: float = _traj(-0.1, 'ramp_sine: q*_x at t = 0; hold: q*_x', 'x0_m',
                        lo=-10.0, hi=10.0, unit='m')
    x_rate_mps: float = _traj(0.05, 'ramp_sine: q*_x rate', 'x_rate_mps', lo=-1.0, hi=1.0,
                              unit='m/s')
    y_amp_m: float = _traj(0.1, 'ramp_sine: q*_y amplitude', 'y_amp_m', lo=0.0, hi=10.0,
                           unit='m')
    y_omega_radps: float = _traj(1.0, 'ramp_sine: q*_y angular frequency', 'y_omega_radps',
                                 lo=0.0, hi=100.0, unit='rad/s')
    y0_m: float = _traj(0.0, 'hold: q*_y', 'y0_m', lo=-10.0, hi=10.0, unit='m')
    center_m: Tuple[float, float] = _traj((0.0, 0.0), 'rectangle: centre (q*_x, q*_y)',
                                          'center_m', lo=-10.0, hi=10.0, unit='m')
    origin_m: Tuple[float, float] = _traj((-0.1, -0.05), 'raster: first corner (q*_x, q*_y)',
                                          'origin_m', unit='m')
    width_m: float = _traj(0.12, 'rectangle / raster: extent along q_x', 'width_m',
                           lo=1e-3, hi=10.0, unit='m')
    height_m: float = _traj(0.08, 'rectangle / raster: extent along q_y', 'height_m',
                            lo=1e-3, hi=10.0, unit='m')
    speed_mps: float = _traj(0.02, 'rectangle: mean path speed', 'speed_mps', lo=1e-3, hi=2.0,
                             unit='m/s')
    laps: int = _traj(1, 'rectangle: number of laps', 'laps', lo=1, hi=100)
    lines: int = _traj(4, 'raster: number of passes', 'lines', lo=2, hi=1000)
    segment_s: float = _traj(3.0, 'raster: duration of each segment', 'segment_s',
                             lo=1e-3, hi=1e5, unit='s')

    def __post_init__(self) -> None:
        validate(self)


TRAJECTORY_PARAMETERS: Dict[str, ParamSpec] = param_table(TrajectorySettings)


def controller_config_from_params(p: Mapping[str, Any]) -> ControllerConfig:
    """Return the validated ``ControllerConfig`` of the flat parameters ``p``.

    Only the keys of :data:`VEHICLE_GAIN_PARAMETERS` and :data:`GAIN_PARAMETERS` are read
    (missing ones take the defaults).

    Raises:
        ConfigError: naming the parameter, its value and the allowed range.
    """
    vals = {k: p.get(k, spec[0])
            for k, spec in {**VEHICLE_GAIN_PARAMETERS, **GAIN_PARAMETERS}.items()}
    vals['h_star_n'] = list(vals['h_star_n'])
    vals['r_v_zyx_rad'] = list(vals['r_v_zyx_rad'])
    return ControllerConfig.from_mapping(vals)


def with_tuned_gains(values: Mapping[str, Any], changes: Iterable[Tuple[str, Any]]
                     ) -> Dict[str, Any]:
    """Return ``values`` with the ``(name, value)`` changes of the tunable gains applied.

    Changes to other parameters are left out (the node shells refuse them through their
    read-only descriptors); ``h_star_n`` becomes a list.
    """
    new = dict(values)
    for name, value in changes:
        if name in TUNABLE_GAINS:
            new[name] = list(value) if name == 'h_star_n' else value
    return new


def params_from_controller_config(cfg: ControllerConfig) -> Dict[str, Any]:
    """Return the flat parameters of ``cfg`` except ``r_v_zyx_rad`` (a matrix in ``cfg``)."""
    return {'mass_kg': cfg.mass_kg, **params_of(cfg)}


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
    return params_of(m)


def trajectory_spec_from_params(p: Mapping[str, Any], z_m: float) -> Dict[str, Any]:
    """Return the ``trajectory_from_mapping`` spec of the ``trajectory.*`` parameters.

    Args:
        p: flat parameters (missing ``trajectory.*`` keys take the defaults).
        z_m: ``q*_z`` of the parametric trajectories (the contact depth), m.

    Raises:
        ConfigError: for an unknown type, a missing file or bad fields.
    """
    kind = p.get('trajectory.type', default_of(TrajectorySettings, 'type'))
    if kind not in TRAJECTORY_FIELDS:
        raise ConfigError(f'trajectory.type = {kind!r}; allowed: {list(TRAJECTORY_TYPES)}')
    # only the fields the type reads (a rectangle's computed duration is not checked)
    given = {k: p[f'trajectory.{k}'] for k in TRAJECTORY_FIELDS[kind] if f'trajectory.{k}' in p}
    try:
        t = TrajectorySettings(type=kind, **given)
    except ConfigError as exc:
        raise ConfigError(f'trajectory.{exc}') from None
    if kind == 'ramp_sine':
        return {'type': 'ramp_sine', 'x0_m': float(t.x0_m),
                'vx_mps': float(t.x_rate_mps), 'amp_y_m': float(t.y_amp_m),
                'omega_radps': float(t.y_omega_radps), 'z_m': float(z_m),
                'duration_s': float(t.duration_s)}
    if kind == 'hold':
        return {'type': 'hold', 'q': (float(t.x0_m), float(t.y0_m), float(z_m)),
                'duration_s': float(t.duration_s)}
    if kind == 'rectangle':
        width, height = float(t.width_m), float(t.height_m)
        laps = int(t.laps)
        speed = float(t.speed_mps)
        return {'type': 'rectangle', 'center_xy_m': t.center_m,
                'width_m': width, 'height_m': height, 'z_m': float(z_m),
                'side_s': 2.0 * (width + height) / (4.0 * speed), 'laps': laps}
    if kind == 'raster':
        return {'type': 'raster', 'origin_xy_m': t.origin_m,
                'width_m': float(t.width_m), 'height_m': float(t.height_m),
                'lines': int(t.lines), 'z_m': float(z_m),
                'segment_s': float(t.segment_s)}
    if kind == 'file':
        path = str(t.file)
        if not path:
            raise ConfigError('trajectory.type = file needs trajectory.file (a path)')
        return {'type': 'file', 'path': path}
    raise AssertionError(kind)  # pragma: no cover - every type of TRAJECTORY_FIELDS is handled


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
