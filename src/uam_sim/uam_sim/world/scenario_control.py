"""Scenario -> control-core settings (pure): one mapping shared by the runner and the graph.

The scenario's ``controller`` block uses the paper's names (``lambda_``, ``h_star``,
``f_min``, ``f_max``, ``max_tilt``, ``focal_px``, ``dt_s``); this module turns it, with the
scenario's ``R_v`` and ``mission`` block, into the core's ``ControllerConfig``,
``MissionConfig`` and ``MomentsConfig``; ``friction_config`` gives ``proposed_ff``'s model
its start (the surface's mu as the operator knows it) and the sensor kind flown.
"""

from typing import Any, Dict, Mapping, Optional

from uam_common.errors import ConfigError
from uam_common.thrust import ThrustLimits
from uam_control.config import ControllerConfig, MissionConfig
from uam_control.friction import FrictionConfig
from uam_perception.moments import MomentsConfig

from .scenario import Scenario


GAIN_KEYS = ('mass_kg', 'M', 'C', 'K', 'k_s', 'lambda_', 'k_d', 'k_c', 'gamma', 'k_r')
OTHER_KEYS = ('h_star', 'f_min', 'f_max', 'max_tilt', 'focal_px', 'dt_s', 'd_hat_limit_n')


def controller_mapping(scn: Scenario) -> Dict[str, Any]:
    """Return the flat ``ControllerConfig.from_mapping`` dict of a scenario.

    Raises:
        ConfigError: for a key of the ``controller`` block that the core does not know.
    """
    block: Mapping[str, Any] = scn.controller
    unknown = sorted(set(block) - set(GAIN_KEYS) - set(OTHER_KEYS))
    if unknown:
        raise ConfigError(f'{scn.source}: controller.{unknown[0]} is not a controller '
                          f'setting; allowed: {sorted(GAIN_KEYS + OTHER_KEYS)}')
    out: Dict[str, Any] = {k: float(block[k]) for k in GAIN_KEYS if k in block}
    out['r_v_zyx_rad'] = list(scn.R_v_zyx_rad)
    if 'h_star' in block:
        out['h_star_n'] = [float(x) for x in block['h_star']]
    for src, dst in (('f_min', 'f_min_n'), ('f_max', 'f_max_n'), ('max_tilt', 'max_tilt_rad'),
                     ('d_hat_limit_n', 'd_hat_limit_n')):
        if src in block:
            out[dst] = float(block[src])
    return out


def controller_config(scn: Scenario) -> ControllerConfig:
    """Return the validated ``ControllerConfig`` of a scenario (errors name the field)."""
    try:
        return ControllerConfig.from_mapping(controller_mapping(scn))
    except ConfigError as exc:
        raise ConfigError(f'{scn.source}: controller: {exc}') from None


def thrust_limits(scn: Scenario) -> ThrustLimits:
    """Return the thrust limits of a scenario's controller."""
    return controller_config(scn).thrust


def mission_config(scn: Scenario, **overrides: Any) -> MissionConfig:
    """Return the mode-machine settings of a scenario (approach at the trajectory's start).

    The force thresholds scale with the desired force ``h*_z``: contact is detected at
    ``min(1 N, h*_z / 2)`` (Table IV's 0.5 N would never exceed a fixed 1 N once the impact
    has died out), the approach force is ``min(2 N, h*_z)``; the abort threshold is the
    scenario's ``mission.f_abort_n``, by default the core's ``2 h*_z`` (the most the
    surface may see, docs/safety.md).
    """
    m = scn.mission
    q0 = m.trajectory.sample(0.0)[0]
    h_z = float(scn.controller.get('h_star', [0.0, 0.0, 5.0])[2])
    values: Dict[str, Any] = dict(
        contact_depth_m=m.contact_depth_m, standoff_m=max(m.standoff_m, 1e-3),
        approach_xy_m=(float(q0[0]), float(q0[1])),
        retreat_depth_m=m.contact_depth_m + max(m.retreat_m, 1e-3),
        f_detect_n=min(1.0, 0.5 * h_z), f_approach_n=min(2.0, h_z),
        touch_speed_mps=m.touch_speed_mps, slow_zone_m=m.slow_zone_m, f_abort_n=m.f_abort_n)
    values.update(overrides)
    return MissionConfig(**values)


def friction_config(scn: Scenario, sensor_axes: Optional[str] = None) -> FrictionConfig:
    """Return ``proposed_ff``'s friction settings: mu0 = the surface's, the sensor flown.

    ``sensor_axes`` (``xyz`` | ``normal``) replaces the scenario's force sensor when given
    (``uam-eval`` / ``uam-graph --force-sensor``).
    """
    return FrictionConfig(mu0=scn.plant.surface.friction_mu,
                          sensor_axes=sensor_axes or scn.realism.force_sensor_axes)


def moments_config(scn: Scenario) -> MomentsConfig:
    """Return the moment settings: virtual focal ``c``, tag side, ``z*`` = contact depth."""
    focal = float(scn.controller.get('focal_px', scn.camera.focal_px))
    return MomentsConfig(focal_px=focal, tag_size_m=scn.camera.tag_size_m,
                         z_star_m=scn.mission.contact_depth_m)
