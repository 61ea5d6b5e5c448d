"""``onboard``: the vehicle-side nodes in one process, one context and one executor.

    onboard [--components NAME,...] [--params-dir DIR] [--user-params-dir DIR]
            [--node-args NAME=ARGS ...] [--rt-priority N] [--list] [--ros-args GLOBAL_ARGS ...]

Runs ``tag_detector``, ``image_moments``, ``disturbance_observer``, ``hybrid_controller``
and ``mavlink_bridge`` (or the ``--components`` given) as separate rclpy nodes, loaded by
name from the ``uam_common.components`` entry points (``uam_common.ros.components``).
Each node keeps its own name, parameters, topics and services, so ``ros2 node list``,
``ros2 param set /image_moments ...`` and remapping see what they see with one process
per node. Each node gets its own ``--ros-args``:

- ``--params-file vehicle.yaml --params-file <node>.yaml``: from ``--params-dir DIR``
  (what ``uam-graph --composed`` writes), else the installed ``config/`` files
  (``uam_common.share``), as ``ros2 run <pkg> <node> --ros-args --params-file ...``;
- then, with ``--user-params-dir DIR`` (a folder of the user's own YAML files, what
  ``vehicle.launch.py params_dir:=DIR`` passes), ``DIR/vehicle.yaml`` and
  ``DIR/<node>.yaml`` where present, read last so their keys override (a key the node
  does not declare refuses the start, naming the file and the key);
- then ``--node-args NAME=ARGS`` (shell-quoted, repeatable): e.g. ``--node-args
  'image_moments=-r image_moments:=moments -p focal_px:=600.0'``; ``-r __node:=x``
  renames the node.

Arguments after ``--ros-args`` go to ``rclpy.init`` and apply to every node, as a
container's (``-r __ns:=/uav1``, ``--log-level``); do not rename ``__node`` there.

``--rt-priority N`` (or ``UAM_RT_PRIORITY=N``) asks for SCHED_FIFO priority N (1-99) for
every thread once the nodes are built; where the system refuses (no CAP_SYS_NICE, no
``rtprio`` limit) a warning says why and the process runs on with the normal scheduler.
Pin the process to a core with ``taskset -c 0 onboard ...``.

Exit codes: 0 after SIGINT/SIGTERM; 1 for a bad configuration of any node, an unknown
component or a missing params file (logged, naming it); 2 for bad arguments.
"""

import argparse
import os
import pathlib
import shlex
import sys
from typing import Dict, List, Optional, Sequence, Tuple

import rclpy
from uam_common.errors import NodeConfigError
from uam_common.nodes import NodeRegistryError, user_params_files, vehicle_node_names
from uam_common.share import data_dirs

from .components import (component_package, ComponentError, ComponentSpec, ros_args,
                         run_components)
from .local_delivery import prepare_participant
from .node import RT_PRIORITY_ENV

ONBOARD_COMPONENTS = vehicle_node_names()
VEHICLE_FILE = 'vehicle.yaml'
EXIT_BAD_CONFIG, EXIT_USAGE = 1, 2


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog='onboard', description='Run the vehicle-side nodes in one process and one '
        'executor (see the module docstring of uam_common.ros.onboard).')
    ap.add_argument('--components', default=','.join(ONBOARD_COMPONENTS),
                    help='comma-separated components, in start order (default: %(default)s)')
    ap.add_argument('--params-dir', default=None,
                    help='take vehicle.yaml and <node>.yaml from DIR (default: the installed '
                    'config/ files)')
    ap.add_argument('--user-params-dir', default=None, metavar='DIR',
                    help="the user's own YAML files: DIR/vehicle.yaml and DIR/<node>.yaml, "
                    'where present, read after the others (their keys override)')
    ap.add_argument('--node-args', action='append', default=[], metavar='NAME=ARGS',
                    help='extra --ros-args of one node, shell-quoted, repeatable (e.g. '
                    '"image_moments=-r image_moments:=moments")')
    ap.add_argument('--rt-priority', type=int, default=None, metavar='N',
                    help='SCHED_FIFO priority 1-99 for every thread (0: normal scheduler); '
                    f'default: ${RT_PRIORITY_ENV}')
    ap.add_argument('--list', action='store_true',
                    help='print the nodes and their arguments, then exit')
    return ap


def split_argv(argv: Sequence[str]) -> Tuple[List[str], List[str]]:
    """Return ``(own arguments, process-wide --ros-args ...)`` of the command line."""
    argv = list(argv)
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        return argv[:i], argv[i:]
    return argv, []


def params_files(component: str, params_dir: Optional[str]) -> Tuple[str, ...]:
    """Return the ``--params-file`` arguments of ``component``: vehicle.yaml, its own file.

    Raises:
        NodeConfigError: when the node's file is not found (vehicle.yaml is optional in
            ``--params-dir``: the node's file may hold everything).
    """
    if params_dir is not None:
        folder = pathlib.Path(params_dir)
        vehicle, own = folder / VEHICLE_FILE, folder / f'{component}.yaml'
        if not own.is_file():
            raise NodeConfigError(f'{own}: no params file for {component} in --params-dir')
        return (('--params-file', str(vehicle)) if vehicle.is_file() else ()) + (
            '--params-file', str(own))
    package = component_package(component)
    own_path = _first(f'{component}.yaml', (package,))
    if own_path is None:
        raise NodeConfigError(f'config/{component}.yaml of {package} not found in '
                              f'{[str(d) for d in data_dirs("config", (package,))]}')
    packages = tuple(dict.fromkeys([package] + [component_package(c) for c in
                                                ONBOARD_COMPONENTS]))
    vehicle_path = _first(VEHICLE_FILE, packages)
    out: Tuple[str, ...] = ()
    if vehicle_path is not None:
        out = ('--params-file', str(vehicle_path))
    return out + ('--params-file', str(own_path))


def _first(name: str, packages: Tuple[str, ...]) -> Optional[pathlib.Path]:
    for folder in data_dirs('config', packages):
        if (folder / name).is_file():
            return folder / name
    return None


def parse_node_args(items: Sequence[str], components: Sequence[str]) -> Dict[str, List[str]]:
    """Return ``--node-args NAME=ARGS`` as ``{name: [args]}`` (shell-split, joined per node).

    Raises:
        ValueError: for an item without ``NAME=`` or a name that is not one of ``components``.
    """
    out: Dict[str, List[str]] = {}
    for item in items:
        name, sep, text = item.partition('=')
        if not sep or not name:
            raise ValueError(f'--node-args {item!r}: expected NAME=ARGS')
        if name not in components:
            raise ValueError(f'--node-args {item!r}: {name!r} is not one of the components '
                             f'{list(components)}')
        out.setdefault(name, []).extend(shlex.split(text))
    return out


def build_specs(components: Sequence[str], params_dir: Optional[str],
                node_args: Dict[str, List[str]], user_params_dir: Optional[str] = None
                ) -> List[ComponentSpec]:
    """Return one :class:`ComponentSpec` per component: params files, then its own args.

    Raises:
        NodeConfigError: for a missing params file or folder, or an unknown component.
    """
    specs = []
    for c in components:
        files = params_files(c, params_dir)
        if user_params_dir is not None:
            try:
                user = user_params_files(c, user_params_dir)
            except NodeRegistryError as err:
                raise NodeConfigError(f'--user-params-dir: {err}') from err
            files += tuple(a for path in user for a in ('--params-file', path))
        specs.append(ComponentSpec(c, ros_args(files, node_args.get(c, ()))))
    return specs


def run(argv: Optional[Sequence[str]] = None) -> int:
    """Run the container (see the module docstring); return the exit code."""
    own, global_args = split_argv(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(own)
    components = [c.strip() for c in args.components.split(',') if c.strip()]
    try:
        if not components or len(set(components)) != len(components):
            raise ValueError(f'--components {args.components!r}: expected distinct names')
        if args.rt_priority is not None and not 0 <= args.rt_priority <= 99:
            raise ValueError(f'--rt-priority {args.rt_priority} must be in [0, 99]')
        node_args = parse_node_args(args.node_args, components)
    except ValueError as err:
        sys.stderr.write(f'onboard: {err}\n')
        return EXIT_USAGE
    if args.rt_priority is not None:
        os.environ[RT_PRIORITY_ENV] = str(args.rt_priority)
    try:
        specs = build_specs(components, args.params_dir, node_args, args.user_params_dir)
    except NodeConfigError as err:         # ComponentError included
        rclpy.logging.get_logger('onboard').error(f'bad configuration: {err}')
        return EXIT_BAD_CONFIG
    if args.list:
        for spec in specs:
            sys.stdout.write(f'{spec.name}: {shlex.join(spec.args)}\n')
        return 0
    try:
        return run_components(specs, 'onboard', ['onboard', *global_args],
                              (NodeConfigError, ValueError), EXIT_BAD_CONFIG)
    except ComponentError as err:
        rclpy.logging.get_logger('onboard').error(f'bad configuration: {err}')
        return EXIT_BAD_CONFIG


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Console entry point of ``onboard``: its participant ignores its own endpoints.

    ``prepare_participant`` (``uam_common.ros.local_delivery``) points Fast DDS at the
    profile that makes the process's readers ignore its own writers, unless the user set a
    profile file or ``UAM_LOCAL_DELIVERY=0``; the nodes then hand their messages to each
    other in Python. Only here, in a process of its own: Fast DDS reads the profile once
    per process, and a test process that calls :func:`run` must keep its own.
    """
    note = prepare_participant()
    if '--list' not in (sys.argv[1:] if argv is None else argv):
        rclpy.logging.get_logger('onboard').info(note)
    return run(argv)


if __name__ == '__main__':
    sys.exit(main())
