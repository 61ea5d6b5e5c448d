"""The mavlink_bridge node in-process (private Context) against a SimAutopilot over UDP."""

import contextlib
import json
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from node_harness import spin_until
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu
from std_msgs.msg import String
from std_srvs.srv import SetBool

from uam_bridge.bridge_node import BridgeNode
from uam_bridge.errors import BridgeConfigError
from uam_common.geometry import quat_to_rot, rot_z
from uam_common.ros.qos import DIAGNOSTICS_TOPIC, LATCHED, RELIABLE, TOPIC_QOS
from uam_common.thrust_model import ThrustModel
from uam_sim.bringup.mission import MissionClient
from uam_sim.bringup.processes import free_udp_port
from uam_sim.world.autopilot import SimAutopilot

MASS_KG = 2.0


class SimThread:
    """Poll a SimAutopilot every 2 ms in a background thread."""

    def __init__(self, port, yaw_rad, **kwargs):
        self.ap = SimAutopilot(f'udpout:127.0.0.1:{port}', 'px4',
                               ThrustModel(mass_kg=MASS_KG, hover_thrust=0.5), **kwargs)
        self.r = rot_z(yaw_rad)
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self):
        while not self._stop.is_set():
            with self.lock:
                self.ap.poll(time.monotonic(), self.r, np.array([0.1, 0.2, 0.3]))
            time.sleep(0.002)

    def stop(self):
        self._stop.set()
        self._thread.join(2.0)
        self.ap.close()


@contextlib.contextmanager
def bridge_and_sim(client_name, **sim_kwargs):
    """Yield ``(executor, bridge node, client node, SimThread)`` on a private context."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    port = free_udp_port()
    sim = SimThread(port, **sim_kwargs)
    node = BridgeNode(context=ctx, parameter_overrides=[
        Parameter('fcu_url', value=f'udpin:127.0.0.1:{port}'),
        Parameter('mass_kg', value=MASS_KG), Parameter('hover_thrust', value=0.5)])
    client = rclpy.create_node(client_name, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(client)
    try:
        yield ex, node, client, sim
    finally:
        ex.shutdown()
        node.destroy_node()
        client.destroy_node()
        sim.stop()
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def graph():
    with bridge_and_sim('bridge_test_client', yaw_rad=0.5) as parts:
        yield parts


def call(ex, client, name, value, timeout_s=5.0):
    cli = client.create_client(SetBool, name)
    assert cli.wait_for_service(timeout_sec=2.0)
    fut = cli.call_async(SetBool.Request(data=value))
    assert spin_until(ex, fut.done, timeout_s)
    return fut.result()


def exchange(ex, client, states, name, value, timeout_s=5.0):
    """Call ``name``; it answers at once, the ACK's outcome arrives on fcu/state."""
    t0 = time.monotonic()
    res = call(ex, client, name, value)
    assert time.monotonic() - t0 < 1.0, 'the service callback blocked'
    assert res.success and res.message.startswith('requested'), res.message
    label = res.message[len('requested '):]

    def finished():
        cmd = states[-1].get('command') if states else None
        return cmd is not None and cmd['label'] == label and cmd['state'] != 'pending'
    assert spin_until(ex, finished, timeout_s)
    return states[-1]['command']


def test_imu_state_services_and_force(graph):
    ex, node, client, sim = graph
    imus = []
    client.create_subscription(Imu, 'imu', imus.append, RELIABLE)
    assert spin_until(ex, lambda: len(imus) >= 10, 4.0)
    msg = imus[-1]
    assert msg.header.frame_id == 'base_link'
    q = np.array([msg.orientation.w, msg.orientation.x, msg.orientation.y, msg.orientation.z])
    np.testing.assert_allclose(quat_to_rot(q), rot_z(0.5), atol=1e-5)
    np.testing.assert_allclose([msg.angular_velocity.x, msg.angular_velocity.y,
                                msg.angular_velocity.z], [0.1, 0.2, 0.3], atol=1e-6)

    # fcu/state is latched: a subscriber created now still receives the last state.
    states = []
    client.create_subscription(String, 'fcu/state', lambda m: states.append(json.loads(m.data)),
                               LATCHED)
    assert spin_until(ex, lambda: states and states[-1]['link_alive'], 3.0)
    assert states[-1]['autopilot'] == 'px4' and states[-1]['mode'] == 'POSCTL'

    cmd = exchange(ex, client, states, 'fcu/arm', True)
    assert cmd['state'] == 'accepted' and 'ACCEPTED' in cmd['result'], cmd
    with sim.lock:
        assert sim.ap.armed
    # fcu/offboard is the intent: the autopilot's hold flies until the controller commands
    cmd = exchange(ex, client, states, 'fcu/offboard', True)
    assert cmd['state'] == 'accepted' and 'ACCEPTED' in cmd['result'], cmd
    assert spin_until(ex, lambda: states[-1]['flying'] == 'hold', 2.0)
    assert states[-1]['offboard_intent'] and states[-1]['wants'] == 'hold'
    with sim.lock:
        assert sim.ap.mode == 'AUTO.LOITER'
    for key in ('link_alive', 'autopilot', 'armed', 'mode', 'offboard', 'watchdog',
                'command', 'counters'):
        assert key in states[-1], key

    # commands (no controller/mode heard: a bare bridge) are flown in offboard at once
    pub = client.create_publisher(Vector3Stamped, 'cmd/force', RELIABLE)
    f = np.array([0.0, 0.0, MASS_KG * 9.81 * 1.2])

    def force_arrived():
        msg = Vector3Stamped()
        msg.vector.x, msg.vector.y, msg.vector.z = (float(v) for v in f)
        pub.publish(msg)
        with sim.lock:
            sp = sim.ap.setpoint()
        return sp is not None and math.isclose(sp[0], f[2], rel_tol=1e-4)
    assert spin_until(ex, force_arrived, 3.0)
    with sim.lock:
        assert sim.ap.mode == 'OFFBOARD'
    assert spin_until(ex, lambda: states[-1]['flying'] == 'offboard', 2.0)

    bad = Vector3Stamped()
    bad.vector.x = float('nan')
    pub.publish(bad)
    assert spin_until(ex, lambda: node.bad_commands == 1, 2.0)

    # Last words over MAVLink: the hold request reaches the autopilot without ROS.
    node.close_link()

    def in_hold():
        with sim.lock:
            return sim.ap.mode == 'AUTO.LOITER'
    end = time.monotonic() + 2.0
    while time.monotonic() < end and not in_hold():
        time.sleep(0.01)
    assert in_hold()


def _imu_values(msg):
    return (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.orientation.w,
            msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.angular_velocity.x,
            msg.angular_velocity.y, msg.angular_velocity.z)


def test_every_imu_sample_is_a_message_of_its_own(graph):
    """A published imu message is never changed after: in onboard its object is shared.

    (uam_common.ros.local_delivery hands the published object itself to the subscribers of
    the same process; a refilled message would change under them.)
    """
    ex, node, _, _ = graph
    published = []
    publish = node._imu_pub.publish

    def keep(msg):
        published.append((msg, _imu_values(msg)))
        publish(msg)
    node._imu_pub.publish = keep
    assert spin_until(ex, lambda: len(published) >= 20, 10.0)
    assert len({id(msg) for msg, _ in published}) == len(published)
    assert all(_imu_values(msg) == values for msg, values in published)
    assert len({values for _, values in published}) == len(published)   # new stamps


def test_controller_mode_decides_who_flies(graph):
    ex, node, client, sim = graph
    states = []
    client.create_subscription(String, 'fcu/state', lambda m: states.append(json.loads(m.data)),
                               LATCHED)
    assert spin_until(ex, lambda: states and states[-1]['link_alive'], 3.0)
    assert exchange(ex, client, states, 'fcu/arm', True)['state'] == 'accepted'
    assert exchange(ex, client, states, 'fcu/offboard', True)['state'] == 'accepted'
    pub = client.create_publisher(Vector3Stamped, 'cmd/force', RELIABLE)
    mode_pub = client.create_publisher(String, 'controller/mode', LATCHED)

    def ap_mode():
        with sim.lock:
            return sim.ap.mode

    def stream(cond):
        def step():
            msg = Vector3Stamped()
            msg.vector.z = MASS_KG * 9.81
            pub.publish(msg)
            return cond()
        return step
    mode_pub.publish(String(data='IDLE: start-up'))
    assert spin_until(ex, lambda: node.authority.controller_mode == 'IDLE', 3.0)
    assert ap_mode() == 'AUTO.LOITER'
    mode_pub.publish(String(data='POSITIONING: start service'))
    assert spin_until(ex, stream(lambda: ap_mode() == 'OFFBOARD'), 3.0)
    mode_pub.publish(String(data='HANDOVER: no image for 1.00 s (t_hold_max 1 s)'))
    # at once, not after the watchdog's failsafe_timeout: commands still stream meanwhile
    assert spin_until(ex, stream(lambda: ap_mode() == 'AUTO.LOITER'), 0.8)
    # the controller commands again (controller/start): offboard at once
    mode_pub.publish(String(data='POSITIONING: start service'))
    assert spin_until(ex, stream(lambda: ap_mode() == 'OFFBOARD'), 2.0)
    mode_pub.publish(String(data='DONE: retreated'))
    assert spin_until(ex, stream(lambda: ap_mode() == 'AUTO.LOITER'), 0.8)
    assert spin_until(ex, lambda: states[-1]['flying'] == 'hold'
                      and 'DONE' in states[-1]['rule'], 2.0)


@pytest.mark.parametrize('timeout_s,accepted', [(1.0, False), (0.5, True)])
def test_offboard_gated_by_the_autopilots_offboard_loss_time(timeout_s, accepted):
    """The real node against the sim's MAVLink endpoint set to COM_OF_LOSS_T ``timeout_s``.

    docs/safety.md rule 16: PX4's 1 s is refused (the default limit is 0.5 s), 0.5 s flies.
    """
    with bridge_and_sim('bridge_test_client3', yaw_rad=0.0,
                        offboard_loss_timeout_s=timeout_s) as (ex, node, client, sim):
        states, diags = [], []
        client.create_subscription(String, 'fcu/state',
                                   lambda m: states.append(json.loads(m.data)), LATCHED)
        client.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, diags.append,
                                   TOPIC_QOS[DIAGNOSTICS_TOPIC])

        def read():     # the bridge has read the autopilot's COM_OF_LOSS_T
            loss = states[-1].get('offboard_loss') if states else None
            return bool(loss) and loss['state'] == 'known'
        assert spin_until(ex, read, 5.0), states[-1:] or 'no fcu/state'
        assert states[-1]['offboard_loss']['value_s'] == pytest.approx(timeout_s)
        assert exchange(ex, client, states, 'fcu/arm', True)['state'] == 'accepted'
        if accepted:
            cmd = exchange(ex, client, states, 'fcu/offboard', True)
            assert cmd['state'] == 'accepted', cmd
            assert spin_until(ex, lambda: states[-1]['offboard_intent'], 2.0)
        else:
            res = call(ex, client, 'fcu/offboard', True)
            assert not res.success
            assert 'COM_OF_LOSS_T on the autopilot is 1.00 s' in res.message, res.message
            assert 'max_offboard_loss_s 0.50 s' in res.message, res.message
            assert not node.authority.intent and node.exchanges.pending is None
            with sim.lock:
                assert sim.ap.mode == 'POSCTL'        # nothing was switched
        verdict = 'ok: COM_OF_LOSS_T 0.50 s <= 0.50 s' if accepted else \
            'refuse: COM_OF_LOSS_T 1.00 s > 0.50 s'

        def diagnosed():
            for msg in diags:
                for status in msg.status:
                    values = {kv.key: kv.value for kv in status.values}
                    if status.name == 'mavlink_bridge' and values.get(
                            'offboard_loss_check') == verdict:
                        return values['offboard_loss_s'] == f'{timeout_s:.3f}'
            return False
        assert spin_until(ex, diagnosed, 3.0)


def test_service_refused_while_link_down():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = BridgeNode(context=ctx, parameter_overrides=[
            Parameter('fcu_url', value=f'udpin:127.0.0.1:{free_udp_port()}')])
        client = rclpy.create_node('bridge_test_client2', context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.add_node(client)
        res = call(ex, client, 'fcu/arm', True)
        assert not res.success and 'link down' in res.message
        ex.shutdown()
        node.destroy_node()
        client.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize('name,value', [('thrust_model', 'cubic'),
                                        ('failsafe_timeout_s', 0.1),
                                        ('autopilot', 'inav'),
                                        ('mass_kg', 0.0),           # outside its range
                                        ('baud', 'fast')])          # wrong type
def test_bad_parameters_refused_at_start(name, value):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        with pytest.raises(BridgeConfigError, match=name):
            BridgeNode(context=ctx, parameter_overrides=[
                Parameter('fcu_url', value=f'udpin:127.0.0.1:{free_udp_port()}'),
                Parameter(name, value=value)])
    finally:
        rclpy.try_shutdown(context=ctx)


def test_ctrl_c_last_words_go_over_mavlink():
    """SIGINT to a bridge process: the hold request still reaches the autopilot."""
    port = free_udp_port()
    sim = SimThread(port, yaw_rad=0.0, offboard_loss_timeout_s=60.0)
    with sim.lock:
        sim.ap.armed = True
        sim.ap.set_mode('OFFBOARD', time.monotonic())
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(100, 200)))
    # nobody commands this bridge: its hold rule would hand over after failsafe_timeout_s;
    # a long one leaves the hand-over to the last words
    proc = subprocess.Popen(
        [sys.executable, '-m', 'uam_bridge.bridge_node', '--ros-args', '-p',
         f'fcu_url:=udpin:127.0.0.1:{port}', '-p', f'mass_kg:={MASS_KG}', '-p',
         'failsafe_timeout_s:=30.0'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        def streaming():
            with sim.lock:
                return sim.ap.counters.setpoints > 20
        end = time.monotonic() + 10.0
        while time.monotonic() < end and not streaming() and proc.poll() is None:
            time.sleep(0.02)
        assert streaming(), proc.stdout.read().decode() if proc.poll() is not None else ''
        with sim.lock:
            commands_before = sim.ap.counters.commands
            assert sim.ap.mode == 'OFFBOARD'
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10.0) == 0
        time.sleep(0.1)
        with sim.lock:
            assert sim.ap.mode == 'AUTO.LOITER'
            assert sim.ap.counters.commands == commands_before + 1
            assert sim.ap.counters.offboard_losses == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5.0)
        proc.stdout.close()
        sim.stop()


def test_mission_client_waits_out_the_read_of_the_offboard_loss_time(ros_domain_id,
                                                                     rclpy_context):
    """``MissionClient.offboard`` asks again after ``not ready``, once the value is read.

    The autopilot loses the first two PARAM_REQUEST_READs, so the client's first call
    comes while the bridge is still reading.
    """
    port = free_udp_port()
    sim = SimThread(port, yaw_rad=0.0)
    answer = sim.ap._on_param
    lost = []

    def lossy(msg):
        if msg.get_type() == 'PARAM_REQUEST_READ' and len(lost) < 2:
            lost.append(msg)
            return
        answer(msg)
    sim.ap._on_param = lossy
    node = BridgeNode(context=rclpy_context, parameter_overrides=[
        Parameter('fcu_url', value=f'udpin:127.0.0.1:{port}'),
        Parameter('mass_kg', value=MASS_KG), Parameter('hover_thrust', value=0.5)])
    answers = []
    start = node.exchanges.start

    def recorded(exchange, now_s):
        answers.append(start(exchange, now_s))
        return answers[-1]
    node.exchanges.start = recorded
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    run = [True]

    def spin():
        while run[0]:
            ex.spin_once(timeout_sec=0.01)
    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    client = MissionClient(ros_domain_id)
    try:
        client.wait_for('the autopilot link', lambda: bool(client.fcu.get('link_alive')), 10.0)
        client.offboard(timeout_s=10.0)
        assert len(lost) == 2 and node.link.offboard_loss.requests == 3
        assert answers[0][1].startswith('not ready: COM_OF_LOSS_T not read yet'), answers
        assert answers[-1] == (True, 'requested offboard') and node.authority.intent
    finally:
        client.close()
        run[0] = False
        thread.join(5.0)
        ex.shutdown()
        node.destroy_node()
        sim.stop()
