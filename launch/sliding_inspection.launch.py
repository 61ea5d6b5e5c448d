"""Launch the sliding-inspection graph on a full ROS 2 install (``ros2 launch``).

The same graph as ``uam-graph`` (the headless multi-process runner), built the same way:
``uam_sim.bringup.scenario_params`` merges the scenario into each node's ``config/<node>.yaml`` and
writes one params file per node, then every node runs as its own process, or with
``composed:=true`` the vehicle side runs as one ``onboard`` process (``uam_common``'s
component container: the same node names, params files, topics and services in one
executor) beside the sim, as ``uam-graph --composed``.

    ros2 launch uam_sim sliding_inspection.launch.py scenario:=paper_sim actuation:=mavlink
    ros2 launch uam_sim sliding_inspection.launch.py composed:=true

Arguments: ``scenario`` (name or YAML path), ``actuation`` (``mavlink``: controller ->
bridge -> MAVLink over UDP loopback -> the sim's autopilot, the default; ``force``: the sim
takes ``cmd/force``), ``seed`` (-1 = the scenario's), ``disturbance`` ('' = the
scenario's), ``camera_delay_frames``, ``method`` (as ``uam-graph --method``),
``composed`` (``false``: one process per node, the default; ``true``: the vehicle side as
one ``onboard`` process; the container is not given a ``name``, which would rename every
node in it).

``uam-graph`` also arms, switches to offboard and starts the controller; with ``ros2
launch`` do it by hand once the nodes are up (mavlink only for the first two)::

    ros2 service call /fcu/arm std_srvs/srv/SetBool "{data: true}"
    ros2 service call /fcu/offboard std_srvs/srv/SetBool "{data: true}"
    ros2 service call /controller/start std_srvs/srv/Trigger
"""

import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

# node name -> (package, executable), in start order (as uam_sim.bringup.graph).
NODES = {
    'sim': ('uam_sim', 'sim'),
    'tag_detector': ('uam_perception', 'tag_detector'),
    'image_moments': ('uam_perception', 'image_moments'),
    'disturbance_observer': ('uam_control', 'disturbance_observer'),
    'hybrid_controller': ('uam_control', 'hybrid_controller'),
    'mavlink_bridge': ('uam_bridge', 'mavlink_bridge'),
}


def _nodes(context):
    from uam_sim.bringup.graph import free_udp_port
    from uam_sim.bringup.scenario_params import (graph_nodes, GraphOptions, node_parameters,
                                                 write_params_files)
    from uam_sim.world.scenario import load_scenario

    def arg(name):
        return LaunchConfiguration(name).perform(context)

    seed = int(arg('seed'))
    options = GraphOptions(actuation=arg('actuation'), mavlink_port=free_udp_port(),
                           seed=None if seed < 0 else seed, disturbance=arg('disturbance'),
                           camera_delay_frames=int(arg('camera_delay_frames')),
                           method=arg('method'))
    params = node_parameters(load_scenario(arg('scenario')), options)
    paths = write_params_files(params)
    names = graph_nodes(options)
    if arg('composed').strip().lower() not in ('true', '1', 'yes'):
        return [Node(package=NODES[name][0], executable=NODES[name][1], name=name,
                     parameters=[paths['vehicle'], paths[name]], output='screen')
                for name in names]
    vehicle = [name for name in names if name != 'sim']
    params_dir = os.path.dirname(paths['vehicle'])
    return [Node(package='uam_sim', executable='sim', name='sim',
                 parameters=[paths['vehicle'], paths['sim']], output='screen'),
            Node(package='uam_common', executable='onboard', output='screen',
                 arguments=['--components', ','.join(vehicle), '--params-dir', params_dir])]


def generate_launch_description() -> LaunchDescription:
    """Return the launch description (see the module docstring)."""
    return LaunchDescription([
        DeclareLaunchArgument('scenario', default_value='paper_sim'),
        DeclareLaunchArgument('actuation', default_value='mavlink'),
        DeclareLaunchArgument('seed', default_value='-1'),
        DeclareLaunchArgument('disturbance', default_value=''),
        DeclareLaunchArgument('camera_delay_frames', default_value='0'),
        DeclareLaunchArgument('method', default_value='',
                              description="proposed | no_observer | ref23 | ref25 "
                                          "('' = proposed)"),
        DeclareLaunchArgument('composed', default_value='false',
                              description='true: the vehicle side as one onboard process'),
        OpaqueFunction(function=_nodes),
    ])
