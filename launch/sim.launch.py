r"""Launch the simulator alone (``ros2 launch uam_sim sim.launch.py``).

The ``sim`` node stands in for the camera, the force sensor and the flight controller of one
vehicle: it renders ``camera/image_raw``, publishes ``contact_wrench`` and the ground truth,
and with ``actuation:=mavlink`` runs the simulated autopilot that the bridge reaches over
MAVLink (UDP loopback, ``mavlink_port``). ``vehicle.launch.py`` brings up the vehicle side
against it; ``sliding_inspection.launch.py`` is the two together.

    ros2 launch uam_sim sim.launch.py namespace:=uav2 mavlink_port:=14541 \
        params_out:=/tmp/uav2_params
    ros2 launch uam_common vehicle.launch.py namespace:=uav2 composed:=true \
        params_dir:=/tmp/uav2_params

The scenario sets the vehicle nodes' gains, geometry and mission too
(``uam_sim.bringup.scenario_params``): this file writes every node's parameters for it into
``params_out`` (a new temporary folder when '', logged), whose files ``vehicle.launch.py
params_dir:=...`` reads; ``fcu_url`` there already points at this simulator's port.

Arguments: ``namespace`` (''), ``scenario`` (name or YAML path, ``paper_sim``), ``seed`` (-1 =
the scenario's), ``disturbance`` ('' = the scenario's), ``camera_delay_frames`` (0),
``method`` (the vehicle nodes' method, written into their parameters; '' = proposed),
``actuation`` (``mavlink``: the simulated autopilot behind MAVLink, the default; ``force``:
the sim takes ``cmd/force`` and no bridge runs), ``mavlink_port`` (14540), ``params_out``.
"""

import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, LogInfo, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = (
    ('namespace', '', 'namespace of the simulated vehicle'),
    ('scenario', 'paper_sim', 'scenario name or YAML path'),
    ('seed', '-1', "-1 = the scenario's"),
    ('disturbance', '', "'' = the scenario's"),
    ('camera_delay_frames', '0', 'frames of camera latency'),
    ('method', '', "the vehicle nodes' method: proposed | proposed_ff | no_observer | ref23 "
                   "| ref25 ('' = proposed), as uam-graph --method"),
    ('actuation', 'mavlink', 'mavlink (simulated autopilot) | force (cmd/force)'),
    ('mavlink_port', '14540', 'UDP port the bridge listens on'),
    ('params_out', '', "folder for the scenario's node parameters ('' = a temporary one)"),
)


def sim_params(context, overrides=None):
    """Write the scenario's parameters of every node; return ``(paths, names, options)``."""
    from uam_sim.bringup.scenario_params import (graph_nodes, GraphOptions, node_parameters,
                                                 write_params_files)
    from uam_sim.world.scenario import load_scenario

    def arg(name: str) -> str:
        if overrides and name in overrides:
            return str(overrides[name])
        return LaunchConfiguration(name).perform(context)

    seed = int(arg('seed'))
    options = GraphOptions(actuation=arg('actuation'), mavlink_port=int(arg('mavlink_port')),
                           seed=None if seed < 0 else seed, disturbance=arg('disturbance'),
                           camera_delay_frames=int(arg('camera_delay_frames')),
                           method=arg('method'))
    params = node_parameters(load_scenario(arg('scenario')), options)
    out = arg('params_out').strip()
    paths = write_params_files(params, os.path.expanduser(out) if out else None)
    return paths, graph_nodes(options), options


def sim_actions(context, overrides=None):
    """Return the sim node (and a log line naming the params folder) for the arguments."""
    paths, _names, _options = sim_params(context, overrides)
    namespace = (overrides or {}).get('namespace',
                                      LaunchConfiguration('namespace').perform(context))
    folder = os.path.dirname(paths['vehicle'])
    return [LogInfo(msg=f'sim: the vehicle parameters of this scenario are in {folder} '
                        f'(vehicle.launch.py params_dir:={folder})'),
            Node(package='uam_sim', executable='sim', name='sim', namespace=namespace.strip(),
                 parameters=[paths['vehicle'], paths['sim']], output='screen')]


def launch_arguments():
    """Return the ``DeclareLaunchArgument`` actions of this file."""
    return [DeclareLaunchArgument(name, default_value=default, description=text)
            for name, default, text in ARGUMENTS]


def generate_launch_description() -> LaunchDescription:
    """Return the launch description (see the module docstring)."""
    return LaunchDescription(launch_arguments() + [OpaqueFunction(function=sim_actions)])
