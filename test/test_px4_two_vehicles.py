"""Two PX4 vehicles in one domain: /px4_1 and /px4_2, each with its own px4_bridge.

Two PX4 uXRCE-DDS stand-ins (``uam_sim.world.ros.px4_standin``, MAV_SYS_ID 2 and 3 as SITL
instances 1 and 2) and two ``px4_bridge`` nodes in the namespaces ``uav1`` / ``uav2`` with
``fmu_namespace`` ``/px4_1`` / ``/px4_2``, in one process over DDS. Each vehicle is armed and
put in offboard through its own bridge's services and ``cmd/force``; no command reaches the
other vehicle.
"""

import json

from geometry_msgs.msg import Vector3Stamped
from node_harness import spin_until
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import SetBool

from uam_common.ros.qos import LATCHED, RELIABLE
from uam_common.thrust_model import ThrustModel
from uam_px4.px4_bridge_node import Px4BridgeNode
from uam_sim.world.autopilot import SimAutopilot
from uam_sim.world.ros.px4_standin import Px4StandIn

MASS_KG = 1.5


class Vehicle:
    """One simulated PX4 (no plant: a hovering attitude) behind its uXRCE-DDS stand-in."""

    def __init__(self, context, index: int) -> None:
        self.node = rclpy.create_node(f'px4_sim_{index}', context=context)
        self.ap = SimAutopilot(None, 'px4', ThrustModel(mass_kg=MASS_KG),
                               system_id=index + 1, offboard_loss_timeout_s=1.0)
        self.standin = Px4StandIn(self.node, self.ap, f'/px4_{index}')
        self.node.create_timer(0.005, self._tick)

    def _tick(self) -> None:
        now = self.node.get_clock().now().nanoseconds * 1e-9
        self.ap.poll(now, np.eye(3), np.zeros(3), position_w=np.zeros(3),
                     velocity_w=np.zeros(3))
        self.standin.poll(now, np.eye(3), np.zeros(3))


@pytest.fixture
def fleet():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    vehicles = [Vehicle(ctx, 1), Vehicle(ctx, 2)]
    bridges = [Px4BridgeNode(context=ctx, namespace=f'uav{i}', parameter_overrides=[
        Parameter('fmu_namespace', value=f'/px4_{i}'), Parameter('mass_kg', value=MASS_KG),
        Parameter('hover_thrust', value=0.5)]) for i in (1, 2)]
    client = rclpy.create_node('fleet_client', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    for n in [v.node for v in vehicles] + bridges + [client]:
        ex.add_node(n)
    states = {1: [], 2: []}
    for i in (1, 2):
        client.create_subscription(String, f'/uav{i}/fcu/state',
                                   lambda m, i=i: states[i].append(json.loads(m.data)), LATCHED)
    yield ex, vehicles, bridges, client, states
    ex.shutdown()
    for n in bridges + [v.node for v in vehicles] + [client]:
        n.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _exchange(ex, client, states, i, service, value):
    cli = client.create_client(SetBool, f'/uav{i}/fcu/{service}')
    assert spin_until(ex, cli.service_is_ready, 10.0)
    future = cli.call_async(SetBool.Request(data=value))
    assert spin_until(ex, future.done, 5.0) and future.result().success, future.result()
    label = future.result().message[len('requested '):]
    assert spin_until(ex, lambda: states[i] and states[i][-1]['command'] and
                      states[i][-1]['command']['label'] == label and
                      states[i][-1]['command']['state'] != 'pending', 8.0)
    return states[i][-1]['command']


def test_two_vehicles_arm_and_enter_offboard_independently(fleet):
    ex, (v1, v2), _, client, states = fleet
    assert spin_until(ex, lambda: all(s and s[-1]['link_alive'] for s in states.values()),
                      20.0), states
    assert states[1][-1]['target_system'] == 2 and states[2][-1]['target_system'] == 3
    # vehicle 1 only: armed, the intent, then its controller's commands fly in offboard
    assert _exchange(ex, client, states, 1, 'arm', True)['state'] == 'accepted'
    assert v1.ap.armed and not v2.ap.armed
    assert _exchange(ex, client, states, 1, 'offboard', True)['state'] == 'accepted'
    force = client.create_publisher(Vector3Stamped, '/uav1/cmd/force', RELIABLE)
    msg = Vector3Stamped()
    msg.vector.z = MASS_KG * 9.81

    def commanding():
        force.publish(msg)
        return v1.ap.mode == 'OFFBOARD' and states[1][-1]['flying'] == 'offboard'
    assert spin_until(ex, commanding, 10.0), (v1.ap.mode, states[1][-1])
    assert not v2.ap.armed and v2.ap.mode == 'POSCTL'
    assert v2.ap.counters.commands == 0 and v2.standin.frontend.counters.setpoints == 0
    # vehicle 2 on its own: armed and in its hold, vehicle 1 still in offboard
    assert _exchange(ex, client, states, 2, 'arm', True)['state'] == 'accepted'
    assert _exchange(ex, client, states, 2, 'offboard', True)['state'] == 'accepted'
    assert spin_until(ex, commanding, 2.0)
    assert v2.ap.armed and v2.ap.mode == 'AUTO.LOITER' and v1.ap.mode == 'OFFBOARD'
    for v in (v1, v2):
        assert v.standin.frontend.counters.commands_foreign == 0
    # every command a vehicle executed is one its own bridge sent: arm + its mode requests
    # (vehicle 1's watchdog held it while vehicle 2 was set up without cmd/force)
    for i, v in ((1, v1), (2, v2)):
        c = states[i][-1]['counters']
        sent = 1 + c['hold_requests'] + c['offboard_requests'] + c['failsafe_requests']
        assert v.ap.counters.commands == sent == c['tx_commands'], (i, c)
    assert v2.ap.counters.commands == 2          # arm and its hold
