"""Launch the whole sliding-inspection graph in simulation (``ros2 launch``).

``sim.launch.py`` (the simulator: camera, force sensor, simulated autopilot) and
``vehicle.launch.py`` (the vehicle side, separate nodes or ``composed:=true`` one onboard
process) together, wired as ``uam-graph`` wires them: the scenario's parameters of every
node are written to a temporary folder that the vehicle side reads, and the simulated
autopilot and the bridge meet on a free UDP port.

    ros2 launch uam_sim sliding_inspection.launch.py scenario:=paper_sim actuation:=mavlink
    ros2 launch uam_sim sliding_inspection.launch.py composed:=true namespace:=uav1

Arguments: those of ``sim.launch.py`` (``namespace``, ``scenario``, ``seed``,
``disturbance``, ``camera_delay_frames``, ``method``, ``actuation``: ``mavlink`` through the
bridge and the sim's autopilot, the default; ``force``: the sim takes ``cmd/force`` and no bridge
runs) and of ``vehicle.launch.py`` that make sense in simulation (``composed``,
``respawn``, ``respawn_delay``, ``rt_priority``, ``cpus``). With ``respawn:=true`` a vehicle
node, or the ``onboard`` container, that dies is started again after ``respawn_delay`` s
(launch_ros' ``respawn``); it rejoins the flight: the controller comes back in HANDOVER, the
bridge re-reads the autopilot's mode (docs/safety.md). The sim is never respawned: it is
the world.

    ros2 launch uam_sim sliding_inspection.launch.py respawn:=true respawn_delay:=1.0

``uam-graph`` also arms, switches to offboard and starts the controller; with ``ros2
launch`` do it by hand once the nodes are up (mavlink only for the first two); the
autopilot's hold flies the vehicle until the controller commands (docs/safety.md)::

    ros2 service call /fcu/arm std_srvs/srv/SetBool "{data: true}"
    ros2 service call /fcu/offboard std_srvs/srv/SetBool "{data: true}"
    ros2 service call /controller/start std_srvs/srv/Trigger

``fcu/offboard`` is the intent: the autopilot's own hold flies the vehicle until the
controller commands (wait as long as you like between the calls; ``fcu/state`` says
``"flying": "hold"``), then the bridge switches to offboard at once.
"""

import importlib.util
import os
import tempfile

from launch import LaunchDescription
from launch.actions import OpaqueFunction
from launch.substitutions import LaunchConfiguration

HERE = os.path.dirname(os.path.abspath(__file__))
SIM_ONLY = ('params_out', 'mavlink_port')           # set here, not by the user
VEHICLE_SIM_ARGS = ('composed', 'respawn', 'respawn_delay', 'rt_priority', 'cpus')


def _sibling(name: str):
    """Load a launch file installed beside this one as a module."""
    spec = importlib.util.spec_from_file_location(name.replace('.', '_'),
                                                  os.path.join(HERE, name))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


SIM = _sibling('sim.launch.py')
VEHICLE = _sibling('vehicle.launch.py')


def _graph(context):
    from uam_sim.bringup.processes import free_udp_port
    folder = tempfile.mkdtemp(prefix='uam_launch_')
    port = free_udp_port()
    actions = SIM.sim_actions(context, {'params_out': folder, 'mavlink_port': port})
    mavlink = LaunchConfiguration('actuation').perform(context) == 'mavlink'
    return actions + VEHICLE.vehicle_actions(context, {'params_dir': folder,
                                                       'with_bridge': str(mavlink).lower()})


def generate_launch_description() -> LaunchDescription:
    """Return the launch description (see the module docstring)."""
    sim_args = [a for a in SIM.launch_arguments() if a.name not in SIM_ONLY]
    vehicle_args = [a for a in VEHICLE.launch_arguments() if a.name in VEHICLE_SIM_ARGS]
    return LaunchDescription(sim_args + vehicle_args + [OpaqueFunction(function=_graph)])
