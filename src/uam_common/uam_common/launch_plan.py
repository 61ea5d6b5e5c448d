"""What ``vehicle.launch.py`` starts, as plain data (pure: no launch, no rclpy).

The launch file is a thin shell: it reads its arguments, asks :func:`vehicle_processes` for
the processes and turns each :class:`ProcessSpec` into a ``launch_ros.actions.Node``. Keeping
the plan here lets the suite check it where the ``launch`` packages are not installed (the
PyPI wheels have none) and keeps the vehicle's launch free of the simulator.

Arguments (:class:`VehicleLaunchArgs`, from the launch file's strings with
:meth:`VehicleLaunchArgs.from_strings`): ``namespace``, ``stack`` (a stack of the node
registry), ``fcu_url`` (mavlink: the bridge's connection), ``fmu_namespace`` (px4: the
uXRCE-DDS topics' namespace) and ``mavros_prefix`` (mavros: MAVROS' namespace), each given
to the stack's bridge only and '' = its params file's, ``camera`` (the
driver's topic prefix, remapped onto ``camera/image_raw`` and ``camera/camera_info``),
``params_dir`` (the user's ``vehicle.yaml`` / ``<node>.yaml``, read after the installed
files), ``composed`` (one ``onboard`` process), ``respawn`` / ``respawn_delay``,
``rt_priority`` (SCHED_FIFO 1-99, 0 off) and ``cpus`` (a taskset CPU list).
"""

from dataclasses import dataclass, field
import os
import re
from typing import Dict, List, Mapping, Optional, Tuple

from uam_common.errors import ConfigError
from uam_common.nodes import (DEFAULT_STACK, installed_params_files, node_entry, stacks,
                              user_params_files, vehicle_node_names)

# the bridge parameter that names the autopilot connection, per stack
BRIDGE_URL_PARAMETER = {'mavlink': 'fcu_url', 'px4': 'fmu_namespace', 'mavros': 'mavros_prefix'}
RT_PRIORITY_ENV = 'UAM_RT_PRIORITY'   # SCHED_FIFO priority (1-99) of the node processes
ONBOARD = ('uam_common', 'onboard')
_CPU_LIST = re.compile(r'^\d+(-\d+)?(,\d+(-\d+)?)*$')
_TRUE, _FALSE = ('true', '1', 'yes'), ('false', '0', 'no')


class LaunchArgumentError(ConfigError):
    """A launch argument has a bad value; the message names the argument and the value."""


@dataclass(frozen=True)
class ProcessSpec:
    """One process to start: ``ros2 run <package> <executable>`` with its ROS arguments."""

    package: str
    executable: str
    name: Optional[str] = None           # node name (None: the container's own nodes)
    namespace: str = ''
    params_files: Tuple[str, ...] = ()
    parameters: Mapping[str, object] = field(default_factory=dict)   # after the files
    arguments: Tuple[str, ...] = ()
    remappings: Tuple[Tuple[str, str], ...] = ()
    env: Mapping[str, str] = field(default_factory=dict)
    prefix: Optional[str] = None
    respawn: bool = False
    respawn_delay_s: float = 0.0


def _flag(name: str, text: str) -> bool:
    value = str(text).strip().lower()
    if value in _TRUE:
        return True
    if value in _FALSE:
        return False
    raise LaunchArgumentError(f'{name}:={text!r}: expected true or false')


@dataclass(frozen=True)
class VehicleLaunchArgs:
    """The arguments of ``vehicle.launch.py`` (module docstring), validated."""

    namespace: str = ''
    stack: str = DEFAULT_STACK
    fcu_url: str = ''
    fmu_namespace: str = ''
    mavros_prefix: str = ''
    camera: str = 'camera'
    params_dir: str = ''
    composed: bool = False
    respawn: bool = False
    respawn_delay_s: float = 2.0
    rt_priority: int = 0
    cpus: str = ''
    with_bridge: bool = True             # False: the simulator takes cmd/force itself

    def __post_init__(self) -> None:
        if self.stack not in stacks():
            raise LaunchArgumentError(f'stack:={self.stack!r}: expected one of '
                                      f'{list(stacks())}')
        if not 0 <= self.rt_priority <= 99:
            raise LaunchArgumentError(f'rt_priority:={self.rt_priority}: expected 0-99')
        if not 0.0 <= self.respawn_delay_s <= 600.0:
            raise LaunchArgumentError(f'respawn_delay:={self.respawn_delay_s}: expected '
                                      '0-600 s')
        if self.cpus and not _CPU_LIST.match(self.cpus):
            raise LaunchArgumentError(f'cpus:={self.cpus!r}: expected a CPU list such as '
                                      '0, 0,1 or 0-1')
        if self.params_dir and not os.path.isdir(os.path.expanduser(self.params_dir)):
            raise LaunchArgumentError(f'params_dir:={self.params_dir!r}: no such folder')
        if self.namespace and not re.match(r'^/?[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$',
                                           self.namespace):
            raise LaunchArgumentError(f'namespace:={self.namespace!r}: expected a ROS name '
                                      'such as uav2 or /fleet/uav2')

    @classmethod
    def from_strings(cls, values: Mapping[str, str]) -> 'VehicleLaunchArgs':
        """Build from launch-argument strings; unknown names are refused."""
        known = {'namespace', 'stack', 'fcu_url', 'fmu_namespace', 'mavros_prefix', 'camera',
                 'params_dir', 'composed',
                 'respawn', 'respawn_delay', 'rt_priority', 'cpus', 'with_bridge'}
        unknown = sorted(set(values) - known)
        if unknown:
            raise LaunchArgumentError(f'unknown vehicle launch argument(s) {unknown}')
        get = {k: str(v).strip() for k, v in values.items()}
        try:
            delay = float(get.get('respawn_delay', '2.0'))
            priority = int(get.get('rt_priority', '0') or 0)
        except ValueError as err:
            raise LaunchArgumentError(f'respawn_delay / rt_priority: {err}') from err
        return cls(namespace=get.get('namespace', ''), stack=get.get('stack', DEFAULT_STACK),
                   fcu_url=get.get('fcu_url', ''), fmu_namespace=get.get('fmu_namespace', ''),
                   mavros_prefix=get.get('mavros_prefix', ''),
                   camera=get.get('camera', 'camera'),
                   params_dir=get.get('params_dir', ''),
                   composed=_flag('composed', get.get('composed', 'false')),
                   respawn=_flag('respawn', get.get('respawn', 'false')),
                   respawn_delay_s=delay, rt_priority=priority, cpus=get.get('cpus', ''),
                   with_bridge=_flag('with_bridge', get.get('with_bridge', 'true')))


def camera_remappings(prefix: str) -> Tuple[Tuple[str, str], ...]:
    """Return the remaps of the graph's camera topics onto a driver's ``prefix``."""
    prefix = prefix.strip().rstrip('/') or 'camera'
    return (('camera/image_raw', f'{prefix}/image_raw'),
            ('camera/camera_info', f'{prefix}/camera_info'))


def vehicle_processes(args: VehicleLaunchArgs) -> List[ProcessSpec]:
    """Return the processes of the vehicle side for ``args``, in start order.

    Separate layout: one process per vehicle node of the stack, each reading its installed
    ``vehicle.yaml`` and ``<node>.yaml``, then the user's files of ``params_dir``; the
    bridge also gets ``fcu_url``. Composed: one ``onboard`` process with the same files
    (``--user-params-dir``) and the bridge's URL as its node argument.

    Raises:
        LaunchArgumentError: for a missing params folder.
        uam_common.nodes.NodeRegistryError: when a node's installed params file is missing.
    """
    names = vehicle_node_names(args.stack)
    bridge = next(n for n in names if node_entry(n).stack == args.stack)
    if not args.with_bridge:
        names = tuple(n for n in names if n != bridge)
    user_dir = os.path.abspath(os.path.expanduser(args.params_dir)) if args.params_dir else ''
    url_key = BRIDGE_URL_PARAMETER[args.stack]
    url = getattr(args, url_key)      # the launch argument is named as the parameter
    common = dict(namespace=args.namespace, remappings=camera_remappings(args.camera),
                  prefix=f'taskset -c {args.cpus}' if args.cpus else None,
                  respawn=args.respawn, respawn_delay_s=args.respawn_delay_s)
    if args.composed:
        arguments = ['--components', ','.join(names), '--rt-priority', str(args.rt_priority)]
        if user_dir:
            arguments += ['--user-params-dir', user_dir]
        if url and bridge in names:
            arguments += ['--node-args', f'{bridge}=-p {url_key}:={url}']
        return [ProcessSpec(*ONBOARD, arguments=tuple(arguments), **common)]
    env: Dict[str, str] = {RT_PRIORITY_ENV: str(args.rt_priority)} if args.rt_priority else {}
    out = []
    for name in names:
        entry = node_entry(name)
        files = installed_params_files(name) + (user_params_files(name, user_dir)
                                                if user_dir else ())
        parameters = {url_key: url} if url and name == bridge else {}
        out.append(ProcessSpec(entry.package, entry.executable, name=name, params_files=files,
                               parameters=parameters, env=env, **common))
    return out
