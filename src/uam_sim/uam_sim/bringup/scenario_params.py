"""Scenario -> what each process of the graph needs (pure: no rclpy, no messages).

One scenario file (``config/scenarios/<name>.yaml``, read by ``uam_sim.world.scenario``) drives
both the headless runner and the multi-process graph. This module turns it into
per-node ROS parameter dicts (:func:`node_parameters`), each merged over the node's
  ``config/<node>.yaml`` and written to a temporary params file
  (:func:`write_params_files`) that ``<exe> --ros-args --params-file F`` reads.

Frames: W is ENU, B is FLU, the camera an optical frame; rotations map child into parent.
"""

from dataclasses import dataclass, field, fields
import math
import os
import pathlib
import tempfile
from typing import Any, Dict, Mapping, Optional, Tuple

import numpy as np
from uam_common.nodes import (config_packages, DEFAULT_STACK, graph_entries, node_names,
                              NODE_REGISTRY, stacks)
from uam_common.settings import find_node_parameters, node_section
from uam_common.share import data_dirs
from uam_common.thrust_model import ThrustModel
from uam_common.vehicle import VEHICLE_KEYS
from uam_sim.world.disturbances import DISTURBANCE_KINDS
from uam_sim.world.sim_world import ACTUATIONS
import yaml


Vec3 = Tuple[float, float, float]

NODES = node_names()
# the packages that install the nodes' config/<node>.yaml
NODE_PACKAGES = config_packages()
# config/vehicle.yaml: the values the whole vehicle shares, under the ROS 2 wildcard node
# name, read by every node (``--params-file vehicle.yaml --params-file <node>.yaml``).
# The keys are declared once, in uam_common.vehicle.VehicleSettings.
VEHICLE = 'vehicle'
WILDCARD = '/**'


class ScenarioParamsError(ValueError):
    """A scenario cannot be turned into node parameters; the message names the field."""


def zyx_from_rot(r: np.ndarray) -> Tuple[float, float, float]:
    """Return ``(a, b, c)`` rad with ``Rz(a) Ry(b) Rx(c) = r`` (b in [-pi/2, pi/2])."""
    r = np.asarray(r, dtype=float)
    b = -math.asin(max(-1.0, min(1.0, float(r[2, 0]))))
    if abs(math.cos(b)) < 1e-9:  # gimbal lock: put everything into a
        return (math.atan2(-float(r[0, 1]), float(r[1, 1])), b, 0.0)
    return (math.atan2(float(r[1, 0]), float(r[0, 0])), b,
            math.atan2(float(r[2, 1]), float(r[2, 2])))


def config_dirs() -> Tuple[pathlib.Path, ...]:
    """Return where node parameter files live, first found first.

    ``uam_common.share``: the source checkout's config/, then each node package's installed
    ``share/<pkg>/config`` (colcon: through the ament index; pip: under ``sys.prefix``).
    """
    return data_dirs('config', NODE_PACKAGES)


def config_file(name: str) -> Optional[pathlib.Path]:
    """Return the first ``config/<name>.yaml`` found, or None."""
    for d in config_dirs():
        path = d / f'{name}.yaml'
        if path.is_file():
            return path
    return None


def _read(path: pathlib.Path, key: str) -> Dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except yaml.YAMLError as exc:
        raise ScenarioParamsError(f'{path}: not YAML ({exc})') from None
    if key == WILDCARD:     # config/vehicle.yaml: every node
        body = data.get(key) if isinstance(data, dict) else None
        params = body.get('ros__parameters') if isinstance(body, dict) else None
    else:
        params = find_node_parameters(data, key)
    if not isinstance(params, dict):
        section = key if key == WILDCARD else node_section(key)
        raise ScenarioParamsError(f'{path}: not a "{section}: ros__parameters:" file')
    return flatten(params)


def base_parameters(node: str) -> Optional[Dict[str, Any]]:
    """Return the flat ``ros__parameters`` of ``config/<node>.yaml``, or None if missing.

    Raises:
        ScenarioParamsError: when the file is not a ``<node>: ros__parameters:`` mapping.
    """
    path = config_file(node)
    return None if path is None else _read(path, node)


def vehicle_parameters() -> Dict[str, Any]:
    """Return the vehicle-wide values of ``config/vehicle.yaml`` (``/**: ros__parameters:``).

    Raises:
        ScenarioParamsError: for a missing file or a key that is not a vehicle-wide one.
    """
    path = config_file(VEHICLE)
    if path is None:
        raise ScenarioParamsError(f'config/{VEHICLE}.yaml not found in '
                                  f'{[str(d) for d in config_dirs()]}')
    values = _read(path, WILDCARD)
    unknown = sorted(set(values) - set(VEHICLE_KEYS))
    if unknown:
        raise ScenarioParamsError(f'{path}: parameter {unknown[0]!r} is not a vehicle-wide '
                                  f'value; allowed: {list(VEHICLE_KEYS)}')
    return values


def flatten(params: Mapping[str, Any], prefix: str = '') -> Dict[str, Any]:
    """Return nested parameter mappings as dotted names (``trajectory.type``)."""
    out: Dict[str, Any] = {}
    for key, value in params.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(flatten(value, name + '.'))
        else:
            out[name] = value
    return out


def unflatten(params: Mapping[str, Any]) -> Dict[str, Any]:
    """Return dotted names as nested mappings (the ROS params-file layout)."""
    out: Dict[str, Any] = {}
    for name, value in sorted(params.items()):
        node = out
        parts = name.split('.')
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return out


def _ros_value(value: Any) -> Any:
    """Return ``value`` as a plain YAML scalar or list a ROS params file accepts."""
    if isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_ros_value(v) for v in np.asarray(value).tolist()]
    raise ScenarioParamsError(f'{value!r} is not a ROS parameter value')


def _match_type(name: str, value: Any, base: Any) -> Any:
    """Return ``value`` coerced to the type of the base file's ``base`` (int -> float...)."""
    if isinstance(base, bool) or base is None:
        return value
    if isinstance(base, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(base, list) and base and isinstance(base[0], float) and isinstance(
            value, list):
        return [float(v) for v in value]
    return value


@dataclass(frozen=True)
class GraphOptions:
    """How ``uam-graph`` runs a scenario.

    Attributes:
        actuation: ``mavlink`` (through the bridge, the default) or ``force``.
        stack: the drone stack between the bridge and the sim autopilot: ``mavlink`` (the
            default), ``px4`` (PX4 uXRCE-DDS) or ``mavros`` (``uam_common.nodes``).
        mavlink_port: UDP port on 127.0.0.1 between the sim autopilot and the bridge.
        seed: seed of the run (None = the scenario's).
        disturbance: disturbance kind override ('' = the scenario's).
        camera_rate_hz: camera rate override (0 = the scenario's), Hz.
        camera_delay_frames: frames between capture and publication in the sim.
        ideal_plant: switch the scenario's realism terms off in the sim.
        force_sensor: ``xyz`` or ``normal`` overrides the sim's force sensor ('' = the
            scenario's).
        method: the method the observer and controller nodes fly (``METHODS``; '' = their
            files' ``proposed``).
        overrides: extra ``{node: {param: value}}`` applied last.
    """

    actuation: str = 'mavlink'
    stack: str = DEFAULT_STACK
    mavlink_port: int = 14540
    seed: Optional[int] = None
    disturbance: str = ''
    camera_rate_hz: float = 0.0
    camera_delay_frames: int = 0
    ideal_plant: bool = False
    force_sensor: str = ''
    method: str = ''
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.actuation not in ACTUATIONS:
            raise ScenarioParamsError(f'actuation = {self.actuation!r} must be one of '
                                      f'{ACTUATIONS}')
        if self.stack not in stacks():
            raise ScenarioParamsError(f'stack = {self.stack!r} must be one of {stacks()}')
        if not 1 <= int(self.mavlink_port) <= 65535:
            raise ScenarioParamsError(f'mavlink_port = {self.mavlink_port!r} must be in '
                                      '[1, 65535]')
        if self.disturbance and self.disturbance not in DISTURBANCE_KINDS:
            raise ScenarioParamsError(f'disturbance = {self.disturbance!r} must be one of '
                                      f'{DISTURBANCE_KINDS}')
        if not (math.isfinite(self.camera_rate_hz) and 0.0 <= self.camera_rate_hz <= 1000.0):
            raise ScenarioParamsError(f'camera_rate_hz = {self.camera_rate_hz!r} must be in '
                                      '[0, 1000]')
        if self.force_sensor not in ('', 'xyz', 'normal'):
            raise ScenarioParamsError(f'force_sensor = {self.force_sensor!r} must be xyz or '
                                      'normal')
        from uam_control.baselines import NODE_METHODS
        if self.method and self.method not in NODE_METHODS:
            raise ScenarioParamsError(
                f'method = {self.method!r}: the nodes fly {", ".join(NODE_METHODS)}')
        if not 0 <= int(self.camera_delay_frames) <= 50:
            raise ScenarioParamsError(f'camera_delay_frames = {self.camera_delay_frames!r} '
                                      'must be in [0, 50]')
        known = [e.name for e in graph_entries(self.stack)]
        unknown = sorted(set(self.overrides) - set(known))
        if unknown:
            raise ScenarioParamsError(f'overrides for unknown node(s) {unknown}; nodes: '
                                      f'{known}')


def bridge_thrust_model(mass_kg: float) -> ThrustModel:
    """Return the bridge's newton <-> normalised thrust model (the headless runner's bridge).

    ``mass_kg`` is the model's; the hover thrust and the curve come from
    ``config/mavlink_bridge.yaml``.
    """
    base = base_parameters('mavlink_bridge') or {}
    return ThrustModel(mass_kg=float(mass_kg), hover_thrust=float(base.get('hover_thrust', 0.5)),
                       model=str(base.get('thrust_model', 'quadratic')))


def bridge_name(stack: str = DEFAULT_STACK) -> str:
    """Return the name of the bridge node of ``stack``."""
    return next(e.name for e in NODE_REGISTRY if e.stack == stack)


def graph_nodes(options: GraphOptions) -> Tuple[str, ...]:
    """Return the nodes of the graph on ``options.stack``, in start order."""
    nodes = [e.name for e in graph_entries(options.stack)]
    if options.actuation != 'mavlink':
        nodes.remove(bridge_name(options.stack))
    return tuple(nodes)


def scenario_overrides(scn: 'Scenario', options: GraphOptions  # noqa: F821
                       ) -> Dict[str, Dict[str, Any]]:
    """Return what the scenario sets in each node, ``{node: {dotted_param: value}}``.

    The sim reads the scenario file itself (so plant, camera and tag stay one source);
    the other nodes get the scenario's gains, geometry and mission as parameters.
    """
    from uam_sim.world.scenario_control import (controller_mapping, friction_config,
                                                mission_config, moments_config)
    ctrl = controller_mapping(scn)
    r_v_zyx = [float(a) for a in scn.R_v_zyx_rad]
    r_c_zyx = list(zyx_from_rot(np.asarray(scn.plant.R_c)))
    sensor_zyx = list(zyx_from_rot(np.asarray(scn.plant.sensor_R_b)))
    moments = moments_config(scn)
    mission = mission_config(scn)
    # One vehicle mass (config/vehicle.yaml): the controller's model mass, else the plant's.
    mass_kg = float(ctrl.get('mass_kg', scn.plant.mass_kg))
    mavlink = options.actuation == 'mavlink'
    bridge_node = bridge_name(options.stack)
    bridge_base = base_parameters(bridge_node) or {}
    seed = scn.seed if options.seed is None else int(options.seed)
    sim = {
        'scenario': os.path.abspath(scn.source) if scn.source else scn.name,
        'seed': seed, 'disturbance': options.disturbance, 'actuation': options.actuation,
        'mavlink_url': f'udpout:127.0.0.1:{options.mavlink_port}',
        'autopilot_frontend': options.stack,
        'hover_thrust': bridge_base.get('hover_thrust', 0.5),
        'thrust_model': bridge_base.get('thrust_model', 'quadratic'),
        'camera_rate_hz': float(options.camera_rate_hz),
        'camera_delay_frames': int(options.camera_delay_frames),
        'ideal_plant': bool(options.ideal_plant), 'force_sensor_axes': options.force_sensor,
        'imu_topic': 'ground_truth/imu' if mavlink else 'imu',
    }
    for src, dst in (('f_min_n', 'f_min_n'), ('f_max_n', 'f_max_n'),
                     ('max_tilt_rad', 'max_tilt_rad')):
        if src in ctrl:
            sim[dst] = ctrl[src]
    detector = {'family': scn.camera.tag_family, 'tag_id': int(scn.camera.tag_id)}
    image_moments = {
        'focal_px': moments.focal_px, 'tag_size_m': moments.tag_size_m,
        'z_star_m': moments.z_star_m, 'r_v_zyx_rad': r_v_zyx, 'r_c_zyx_rad': r_c_zyx,
        'sensor_rotation_zyx_rad': sensor_zyx, 'mass_kg': mass_kg,
        'camera_offset_b_m': [float(x) for x in scn.plant.camera_offset_b],
        'tool_offset_b_m': [float(x) for x in scn.plant.tool_offset_b],
    }
    gains = {k: v for k, v in ctrl.items()}
    gains['sensor_rotation_zyx_rad'] = sensor_zyx
    if options.method:
        gains['method'] = options.method
    controller = dict(gains)
    # Every MissionConfig field, so new mode-machine settings reach the node unchanged.
    for f in fields(mission):
        value = getattr(mission, f.name)
        controller[f.name] = list(value) if isinstance(value, tuple) else value
    controller['control_rate_hz'] = float(scn.control_hz)
    # proposed_ff's friction model: the surface's mu and the sensor the sim flies (as headless)
    friction = friction_config(scn, options.force_sensor or None)
    controller['friction.mu0'] = float(friction.mu0)
    controller['friction.sensor_axes'] = friction.sensor_axes
    traj = scn.mission.trajectory
    controller['trajectory.type'] = traj.type
    controller['trajectory.duration_s'] = float(traj.duration_s)
    for key, value in traj.params.items():
        controller[f'trajectory.{key}'] = value
    bridge = {
        'mass_kg': mass_kg,
        'max_tilt_rad': float(ctrl.get('max_tilt_rad', scn.plant.max_tilt_rad)),
        'yaw_ref_rad': float(scn.yaw0_rad),
    }
    if options.stack == 'mavlink':
        bridge['fcu_url'] = f'udpin:127.0.0.1:{options.mavlink_port}'
    out = {'sim': sim, 'tag_detector': detector, 'image_moments': image_moments,
           'disturbance_observer': gains, 'hybrid_controller': controller,
           bridge_node: bridge}
    return {n: out[n] for n in graph_nodes(options)}


@dataclass
class NodeParams:
    """The parameters of one node.

    Attributes:
        node: node name.
        params: flat parameters (base file and ``config/vehicle.yaml`` merged with the
            scenario and the overrides).
        base_found: whether ``config/<node>.yaml`` was found.
    """

    node: str
    params: Dict[str, Any]
    base_found: bool = True


def node_parameters(scn: 'Scenario', options: GraphOptions  # noqa: F821
                    ) -> Dict[str, NodeParams]:
    """Return every node's parameters: ``config/<node>.yaml`` <- scenario <- overrides.

    The keys a node may take are those of its file and the vehicle-wide ones of
    ``config/vehicle.yaml`` (test/test_parameter_files.py checks that these are exactly the
    node's declared parameters). Without a base file, all keys are applied.

    Raises:
        ScenarioParamsError: for a scenario key or an override that the node's file does
            not declare, naming the file and the key (it would be silently ignored).
    """
    vehicle = vehicle_parameters()
    result: Dict[str, NodeParams] = {}
    for node, scen in scenario_overrides(scn, options).items():
        base = base_parameters(node)
        params = dict(base or {})
        params.update({k: v for k, v in vehicle.items() if k in scen})

        def check(name: str, what: str) -> None:
            if base is not None and name not in base and name not in VEHICLE_KEYS:
                raise ScenarioParamsError(
                    f'{config_file(node)}: {node} declares no parameter {name!r} ({what} '
                    f'sets it); declared: {sorted(base)} and {list(VEHICLE_KEYS)}')

        for name, value in scen.items():
            check(name, 'the scenario')
            params[name] = _match_type(name, _ros_value(value), params.get(name))
        for name, value in options.overrides.get(node, {}).items():
            check(name, 'an override')
            params[name] = _match_type(name, _ros_value(value), params.get(name))
        result[node] = NodeParams(node, params, base is not None)
    return result


def write_params_files(params: Mapping[str, NodeParams], out_dir: Optional[str] = None
                       ) -> Dict[str, str]:
    """Write ``<out_dir>/<node>.yaml`` and ``<out_dir>/vehicle.yaml``; return ``{name: path}``.

    The vehicle-wide keys go to ``vehicle.yaml`` (``/**``, every node reads it first, see
    :func:`params_file_args`), the rest to the node's file. ``out_dir`` None makes a fresh
    temporary folder (the caller removes it).

    Raises:
        ScenarioParamsError: when two nodes were given different vehicle-wide values.
    """
    folder = pathlib.Path(out_dir or tempfile.mkdtemp(prefix='uam_graph_'))
    folder.mkdir(parents=True, exist_ok=True)
    vehicle = vehicle_parameters()
    given: Dict[str, Tuple[str, Any]] = {}
    paths = {}
    for node, np_ in params.items():
        own = {k: v for k, v in np_.params.items() if k not in VEHICLE_KEYS}
        for key in set(np_.params) & set(VEHICLE_KEYS):
            value = np_.params[key]
            if key in given and given[key][1] != value:
                raise ScenarioParamsError(f'{key} is vehicle-wide but {given[key][0]} has '
                                          f'{given[key][1]!r} and {node} {value!r}')
            given[key] = (node, value)
            vehicle[key] = value
        path = folder / f'{node}.yaml'
        doc = {node_section(node): {'ros__parameters': unflatten(own)}}
        path.write_text(yaml.safe_dump(doc, sort_keys=True, default_flow_style=False),
                        encoding='utf-8')
        paths[node] = str(path)
    path = folder / f'{VEHICLE}.yaml'
    path.write_text(yaml.safe_dump({WILDCARD: {'ros__parameters': vehicle}}, sort_keys=True,
                                   default_flow_style=False), encoding='utf-8')
    paths[VEHICLE] = str(path)
    return paths


def params_file_args(paths: Mapping[str, str], node: str) -> Tuple[str, ...]:
    """Return the ``--params-file`` arguments of ``node``: vehicle.yaml, then its own file."""
    return ('--params-file', paths[VEHICLE], '--params-file', paths[node])
