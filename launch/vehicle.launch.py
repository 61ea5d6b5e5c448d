r"""Launch the vehicle side on a vehicle (``ros2 launch uam_common vehicle.launch.py``).

The five vehicle-side nodes (``tag_detector``, ``image_moments``, ``disturbance_observer``,
``hybrid_controller`` and the bridge of the drone stack), as separate processes or, with
``composed:=true``, as the one ``onboard`` process. A camera driver and the flight controller
(or ``sim.launch.py``, which stands in for both) provide the rest. Nothing of ``uam_sim`` is
imported: the processes come from ``uam_common.launch_plan`` (the node registry, the
installed ``config/`` files and the user's own), this file only turns them into launch
actions.

    ros2 launch uam_common vehicle.launch.py fcu_url:=/dev/ttyACM0 camera:=/cam0
    ros2 launch uam_common vehicle.launch.py namespace:=uav2 composed:=true \
        fcu_url:=udpin:0.0.0.0:14541 params_dir:=~/uav2_params

Arguments:
- ``namespace`` ('' = none): every node, topic and service under it (``/uav2/fcu/arm``);
- ``stack`` (``mavlink``): the drone stack the bridge speaks, one of the registry's stacks;
- ``fcu_url`` ('' = ``config/mavlink_bridge.yaml``'s): the MAVLink connection (``udpin:``,
  ``udpout:``, a serial device such as ``/dev/ttyACM0`` at the params file's ``baud``);
- ``camera`` (``camera``): the driver's topic prefix: ``<camera>/image_raw`` and
  ``<camera>/camera_info`` are remapped onto the graph's ``camera/image_raw`` and
  ``camera/camera_info`` (relative names stay under the namespace; ``/cam0`` is absolute);
- ``params_dir`` (''): a folder of the user's own YAML files, ``vehicle.yaml`` and
  ``<node>.yaml`` (``node_name: ros__parameters: ...``), read after the installed ones so
  their keys override; a key a node does not declare refuses that node's start, naming the
  file and the key;
- ``composed`` (``false``): ``true`` runs the vehicle side as one ``onboard`` process;
- ``respawn`` (``false``), ``respawn_delay`` (s, ``2.0``): restart a vehicle process that
  dies; it rejoins the flight (docs/safety.md);
- ``rt_priority`` (``0`` = off): SCHED_FIFO priority 1-99 for the vehicle processes
  (refused without CAP_SYS_NICE / an rtprio limit: they say so and run on);
- ``cpus`` ('' = any): pin the vehicle processes to a CPU list (``0``, ``0-1``) with taskset.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch_ros.actions import Node
from uam_common.launch_plan import vehicle_processes, VehicleLaunchArgs
from uam_common.nodes import DEFAULT_STACK, stacks

ARGUMENTS = (
    ('namespace', '', 'namespace of every vehicle node, topic and service'),
    ('stack', DEFAULT_STACK, f'drone stack of the bridge: {" | ".join(stacks())}'),
    ('fcu_url', '', "MAVLink connection ('' = config/mavlink_bridge.yaml)"),
    ('fmu_namespace', '', "stack px4: uXRCE-DDS namespace ('' = config/px4_bridge.yaml)"),
    ('mavros_prefix', '', "stack mavros: MAVROS namespace ('' = config/mavros_bridge.yaml)"),
    ('camera', 'camera', 'topic prefix of the camera driver (image_raw, camera_info)'),
    ('params_dir', '', "folder of the user's vehicle.yaml / <node>.yaml (override)"),
    ('composed', 'false', 'true: the vehicle side as one onboard process'),
    ('respawn', 'false', 'true: restart a vehicle process that dies'),
    ('respawn_delay', '2.0', 's before a respawn'),
    ('rt_priority', '0', 'SCHED_FIFO priority 1-99 of the vehicle processes, 0 = off'),
    ('cpus', '', "CPU list for taskset ('' = any)"),
)


def node_action(spec) -> Node:
    """Return the launch_ros ``Node`` of one ``uam_common.launch_plan.ProcessSpec``."""
    extra = {'name': spec.name} if spec.name else {}
    parameters = list(spec.params_files) + ([dict(spec.parameters)] if spec.parameters else [])
    return Node(package=spec.package, executable=spec.executable, namespace=spec.namespace,
                parameters=parameters, arguments=list(spec.arguments),
                remappings=list(spec.remappings), additional_env=dict(spec.env) or None,
                prefix=spec.prefix, respawn=spec.respawn,
                respawn_delay=spec.respawn_delay_s, output='screen', **extra)


def vehicle_actions(context, overrides=None):
    """Return the vehicle-side processes for the launch arguments (module docstring).

    ``overrides`` (argument name -> value) lets ``sliding_inspection.launch.py`` pass values
    it computed (and ``with_bridge: false`` when the sim takes ``cmd/force``).
    """
    given = context.launch_configurations    # an including file may declare only some
    values = {name: given[name] for name, _, _ in ARGUMENTS if name in given}
    values.update({k: str(v) for k, v in (overrides or {}).items()})
    return [node_action(spec) for spec in vehicle_processes(VehicleLaunchArgs.from_strings(
        values))]


def launch_arguments():
    """Return the ``DeclareLaunchArgument`` actions of this file."""
    return [DeclareLaunchArgument(name, default_value=default, description=text)
            for name, default, text in ARGUMENTS]


def generate_launch_description() -> LaunchDescription:
    """Return the launch description (see the module docstring)."""
    return LaunchDescription(launch_arguments() + [OpaqueFunction(function=vehicle_actions)])
