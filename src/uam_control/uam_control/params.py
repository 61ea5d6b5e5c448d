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
  ``uam_control.trajectory.TrajectorySettings``, the one trajectory vocabulary that the
  scenario files (``config/scenarios``, ``uam_sim.world.scenario``) also use:
  ``ramp_sine`` (``x0_m, x_rate_mps, y_amp_m, y_omega_radps, duration_s``), ``rectangle``
  (``center_m, width_m, height_m, speed_mps, laps``), ``raster`` (``origin_m, width_m,
  height_m, lines, segment_s``), ``hold`` (``x0_m, y0_m, duration_s``) or ``file``
  (``trajectory.file``: a taught trajectory). The depth ``q*_z`` of every parametric
  trajectory is the mission's ``contact_depth_m``. The settings build the trajectory
  objects, whose fields have the same names (``TrajectorySettings.build``).
"""

from typing import Any, Dict, Iterable, Mapping, Tuple

from uam_common.errors import ConfigError
from uam_common.settings import default_of, param_table, params_of, ParamSpec, tunable_names
from uam_common.vehicle import vehicle_params

from .config import ControllerConfig, MissionConfig
from .trajectory import Trajectory, TRAJECTORY_FIELDS, TRAJECTORY_TYPES, TrajectorySettings


# Generated from the settings' one declaration (uam_control.config): defaults, units,
# ranges and read-only (not tunable) come from the dataclass fields. The vehicle-wide mass and
# R_v are uam_common.vehicle's (VEHICLE_GAIN_PARAMETERS), not ControllerConfig's.
VEHICLE_GAIN_PARAMETERS: Dict[str, ParamSpec] = vehicle_params('mass_kg', 'r_v_zyx_rad')
GAIN_PARAMETERS: Dict[str, ParamSpec] = param_table(ControllerConfig)
TUNABLE_GAINS = tunable_names(ControllerConfig)
MISSION_PARAMETERS: Dict[str, ParamSpec] = param_table(MissionConfig)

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


def trajectory_settings_from_params(p: Mapping[str, Any]) -> TrajectorySettings:
    """Return the ``TrajectorySettings`` of the ``trajectory.*`` parameters ``p``.

    Only the fields the type reads are taken (missing ones keep their defaults; a
    rectangle's computed duration is not checked).

    Raises:
        ConfigError: for an unknown type, a missing file or bad fields (naming
            ``trajectory.<field>``).
    """
    kind = p.get('trajectory.type', default_of(TrajectorySettings, 'type'))
    if kind not in TRAJECTORY_FIELDS:
        raise ConfigError(f'trajectory.type = {kind!r}; allowed: {list(TRAJECTORY_TYPES)}')
    given = {k: p[f'trajectory.{k}'] for k in TRAJECTORY_FIELDS[kind] if f'trajectory.{k}' in p}
    try:
        t = TrajectorySettings(type=kind, **given)
    except ConfigError as exc:
        raise ConfigError(f'trajectory.{exc}') from None
    return t


def trajectory_from_params(p: Mapping[str, Any], z_m: float) -> Trajectory:
    """Return the sliding trajectory of the ``trajectory.*`` parameters, ``q*_z = z_m``.

    Raises:
        ConfigError: for bad settings; ``OSError`` / ``ValueError`` from loading a file.
    """
    return trajectory_settings_from_params(p).build(z_m)
