"""mavlink_bridge wakes when the autopilot speaks (issue 20): input on arrival, time by timer.

In-process (private Context) against a SimAutopilot over UDP, as test_bridge_node.py.
"""

import socket
import subprocess
import sys
import threading
import time

from geometry_msgs.msg import Vector3Stamped
from node_harness import spin_for, spin_until
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from test_bridge_node import MASS_KG, SimThread

from uam_bridge.bridge_node import BridgeNode
from uam_common.fcu.session import WatchdogState
from uam_common.ros.node import make_executor, node_now_s
from uam_sim.bringup.processes import free_udp_port


@pytest.fixture
def ctx():
    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


def _bridge(context, url, **params):
    params.setdefault('wake_on_input', True)       # the path under test (off by default)
    return BridgeNode(context=context, parameter_overrides=[
        Parameter('fcu_url', value=url), Parameter('mass_kg', value=MASS_KG),
        Parameter('hover_thrust', value=0.5)] + [Parameter(k, value=v)
                                                 for k, v in params.items()])


def _publish_delays(node, ex, n):
    """Return, for ``n`` imu messages, node clock at publish minus the sample's stamp, s.

    The stamp is the autopilot's sample time on the ROS clock (``BootClock``: the offset of
    the least delayed packet), so this is how long a sample waited to be published.
    """
    delays = []
    publish = node._imu_pub.publish

    def timed(msg):
        delays.append(node_now_s(node) - (msg.header.stamp.sec
                                          + msg.header.stamp.nanosec * 1e-9))
        publish(msg)
    node._imu_pub.publish = timed
    assert spin_until(ex, lambda: len(delays) >= 100, 10.0)   # the boot clock settles
    del delays[:]
    assert spin_until(ex, lambda: len(delays) >= n, 10.0)
    node._imu_pub.publish = publish
    return np.array(delays[:n])


def _no_input_thread():
    return not [t for t in threading.enumerate() if t.name.endswith('_input')]


@pytest.mark.parametrize('executor', ['events', 'single'])
def test_samples_are_published_on_arrival_not_at_the_timer(ctx, executor):
    port = free_udp_port()
    sim = SimThread(port, yaw_rad=0.5)
    node = _bridge(ctx, f'udpin:127.0.0.1:{port}', due_rate_hz=5.0)   # a 200 ms timer
    fired = []
    tick = node._timer.callback
    node._timer.callback = lambda: fired.append(time.monotonic()) or tick()
    ex = make_executor(executor, context=ctx)
    ex.add_node(node)
    try:
        assert node.input_wake is not None and node.input_wake.alive
        t0 = time.monotonic()
        delays = _publish_delays(node, ex, 200)
        # every tick of input restarts the timer's period: while the autopilot streams at
        # 100 Hz it does not fire (without the restart: 5 times a second, >= 15 here)
        assert len([t for t in fired if t > t0 + 1.0]) <= 2, fired
        # a 5 Hz timer alone would hold a sample 100 ms on average; and no stalls: a
        # timer tick that drained the socket first must not make the thread back off
        assert np.median(delays) < 0.008, np.percentile(delays, [50, 95, 99])
        assert np.percentile(delays, 95) < 0.03, np.percentile(delays, [50, 95, 99])
        assert node.input_wake.wakes >= 150
    finally:
        ex.shutdown()
        node.destroy_node()
        sim.stop()
    assert not node.input_wake.alive and _no_input_thread()


def test_without_the_wakeup_a_sample_waits_for_the_timer(ctx):
    """The control of the test above: the same measure tells the two paths apart."""
    port = free_udp_port()
    sim = SimThread(port, yaw_rad=0.5)
    node = _bridge(ctx, f'udpin:127.0.0.1:{port}', wake_on_input=False, spin_rate_hz=20.0)
    ex = make_executor('events', context=ctx)
    ex.add_node(node)
    try:
        assert node.input_wake is None
        delays = _publish_delays(node, ex, 100)
        assert np.median(delays) >= 0.012, np.percentile(delays, [50, 90, 99])  # ~25 ms
    finally:
        ex.shutdown()
        node.destroy_node()
        sim.stop()


def test_watchdog_heartbeat_and_link_timeout_run_with_no_packets_at_all(ctx):
    port = free_udp_port()
    sim = SimThread(port, yaw_rad=0.0)
    node = _bridge(ctx, f'udpin:127.0.0.1:{port}', link_timeout_s=1.5)
    ex = make_executor('events', context=ctx)
    ex.add_node(node)
    link = node.link
    try:
        assert spin_until(ex, lambda: link.link_alive and link.attitude is not None, 4.0)
        force = Vector3Stamped()
        force.vector.z = MASS_KG * 9.81
        node._on_force(force)
        assert link.watchdog.state is WatchdogState.ACTIVE
        sim.stop()                                 # the autopilot falls silent
        spin_for(ex, 0.05)                         # what was in flight
        wakes, hovers, beats = (node.input_wake.wakes, link.tx.hover_setpoints,
                                link.tx.heartbeats)
        assert spin_until(ex, lambda: link.watchdog.state is WatchdogState.STALE, 0.5)
        spin_for(ex, 0.4)
        # the level hover setpoint is topped up at setpoint_rate_hz (50 Hz) by the timer
        assert link.tx.hover_setpoints - hovers >= 10
        assert spin_until(ex, lambda: link.watchdog.state is WatchdogState.FAILSAFE, 1.0)
        assert spin_until(ex, lambda: not link.link_alive, 2.0)
        assert link.tx.heartbeats > beats
        assert node.input_wake.wakes == wakes      # all of it without a wake-up
        sent = link.tx.setpoints
        spin_for(ex, 0.2)
        assert link.tx.setpoints == sent           # link lost: setpoints stopped
    finally:
        ex.shutdown()
        node.destroy_node()
    assert not node.input_wake.alive and _no_input_thread()


def test_a_peer_gone_costs_a_few_wakeups_not_a_core(ctx):
    """TCP peer closed: the socket reads EOF for ever; the thread backs off per wake-up."""
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(('127.0.0.1', 0))
    server.listen(1)
    port = server.getsockname()[1]
    node = _bridge(ctx, f'tcp:127.0.0.1:{port}')       # due_rate_hz 50: 20 ms backoff
    peer, _ = server.accept()
    peer.close()
    server.close()
    ex = make_executor('events', context=ctx)
    ex.add_node(node)
    try:
        assert node.input_wake is not None
        spin_for(ex, 1.0)
        wake = node.input_wake
        assert 1 <= wake.idle_wakes <= 80, (wake.wakes, wake.idle_wakes)
        assert wake.idle_wakes == wake.wakes
    finally:
        ex.shutdown()
        node.destroy_node()
    assert _no_input_thread()


_EXIT = """
import socket, sys, time
import rclpy
from rclpy.parameter import Parameter
from uam_bridge.bridge_node import BridgeNode
from uam_common.ros.node import make_executor
ctx = rclpy.Context()
rclpy.init(context=ctx)
node = BridgeNode(context=ctx, parameter_overrides=[
    Parameter('fcu_url', value='udpin:127.0.0.1:%d'), Parameter('wake_on_input', value=True)])
ex = make_executor('events', context=ctx)
ex.add_node(node)
junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
end = time.monotonic() + 0.5
while time.monotonic() < end:
    junk.sendto(b'not mavlink', ('127.0.0.1', %d))
    ex.spin_once(timeout_sec=0.01)
assert node.input_wake.wakes > 0 and node.link.rx.corrupt > 0
if sys.argv[1] == 'destroy':
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    assert not node.input_wake.alive
print('done')
"""


@pytest.mark.parametrize('how', ['destroy', 'exit'])
def test_the_process_ends_cleanly_with_or_without_destroy(how):
    port = free_udp_port()
    proc = subprocess.run([sys.executable, '-c', _EXIT % (port, port), how],
                          capture_output=True, text=True, timeout=30.0)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().endswith('done')
    for bad in ('Traceback', 'Exception', 'Fatal'):
        assert bad not in proc.stderr, proc.stderr
