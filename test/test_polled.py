"""A subscription the executor never wakes for (``uam_common.ros.polled``, issue 20).

In this process: the executor never calls it (a witness subscription on the same topic has
everything while the polled one has had nothing), ``poll`` hands over the newest sample
once and counts the older ones (from the writer's sequence numbers through a keep-last 1
reader), ``every=True`` hands each one over in order, ``min_interval_s`` takes nothing when
asked again sooner, the graph lists the reader, the node's ``destroy_node``
frees it, ``UAM_POLLED_READERS=0`` gives an ordinary subscription, and the nodes' input
cache takes the newest contact force whenever it is read. ``same_body``: a camera info
is deserialized only when its bytes past the stamp change, every stamp still handed over
(also through an ordinary subscription). In a child process with local
delivery (the participant ignores its own endpoints, as in ``onboard``): a writer of the
same process reaches it through the bus.
"""

import json
import os
import subprocess
import sys
import time

from geometry_msgs.msg import Quaternion, WrenchStamped
import numpy as np
import pytest
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Imu
from std_msgs.msg import Int32
from uam_common.ros import fast_msgs, local_delivery, polled
from uam_common.ros.conversions import sec_to_stamp
from uam_common.ros.inputs import DropCounter, InputCache
from uam_common.ros.polled import PolledSubscription, stamp_ns_of
from uam_common.ros.qos import LATEST
from uam_common.stamps import StampGate

RELIABLE10 = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def spin_until(executor, done, timeout_s=60.0):
    end = time.monotonic() + timeout_s
    while not done():
        assert time.monotonic() < end, 'timed out'
        executor.spin_once(timeout_sec=0.05)


@pytest.fixture
def pair(rclpy_context):
    """Yield a talker and a listener node in one EventsExecutor; destroy them after."""
    talker = Node('talker', context=rclpy_context)
    listener = Node('listener', context=rclpy_context)
    executor = EventsExecutor(context=rclpy_context)
    for node in (talker, listener):
        executor.add_node(node)
    yield talker, listener, executor
    executor.shutdown()
    talker.destroy_node()
    listener.destroy_node()


def test_the_executor_never_calls_it_and_poll_hands_over_the_newest(pair):
    talker, listener, executor = pair
    pub = talker.create_publisher(Int32, 'x', RELIABLE10)
    witness = []
    listener.create_subscription(Int32, 'x', lambda m: witness.append(m.data), RELIABLE10)
    got, newest = [], []
    polled = PolledSubscription(listener, Int32, 'x', RELIABLE10, lambda m: got.append(m.data))
    keep1 = PolledSubscription(listener, Int32, 'x', QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE), lambda m: newest.append(m.data))
    assert polled.topic_name == '/x'
    assert len(list(listener.subscriptions)) == 1        # the executor does not know it
    spin_until(executor, lambda: pub.get_subscription_count() == 3
               and polled.get_publisher_count() == 1)
    assert polled.poll() is False and got == []
    for i in range(5):
        pub.publish(Int32(data=i))
    spin_until(executor, lambda: len(witness) == 5)
    assert got == [] and newest == []   # the executor never called them
    assert polled.poll() is True
    assert got == [4]                   # the newest, once
    assert (polled.taken, polled.arrived, polled.used, polled.skipped) == (5, 5, 1, 4)
    assert polled.stands_for == 5
    assert polled.poll() is False and got == [4]
    # keep-last 1: DDS kept only the newest; the writer's sequence numbers count the rest
    assert keep1.poll() is True and newest == [4]
    assert keep1.taken == 1 and keep1.used == 1
    assert keep1.arrived == 1           # the first sample taken: nothing to count from
    for i in range(5, 8):
        pub.publish(Int32(data=i))
    spin_until(executor, lambda: len(witness) == 8)
    assert keep1.poll() is True and newest == [4, 7]
    assert (keep1.taken, keep1.arrived, keep1.skipped, keep1.stands_for) == (2, 4, 2, 3)
    pub.publish(Int32(data=9))
    spin_until(executor, lambda: len(witness) == 9)
    assert polled.poll() is True and got == [4, 9] and polled.skipped == 4 + 3
    # every: each sample waiting, oldest first, still without a wake-up
    each = []
    every = PolledSubscription(listener, Int32, 'x', RELIABLE10, lambda m: each.append(m.data),
                               every=True)
    spin_until(executor, lambda: pub.get_subscription_count() == 4)
    for i in range(20, 24):
        pub.publish(Int32(data=i))
    spin_until(executor, lambda: len(witness) == 13)
    assert each == []
    assert every.poll() is True and each == [20, 21, 22, 23]
    assert (every.used, every.skipped, every.stands_for) == (4, 0, 4)
    assert every.poll() is False
    every.destroy()
    spin_until(executor, lambda: pub.get_subscription_count() == 3)
    # min_interval_s: asked again sooner takes nothing, what waits is taken later
    gated = []
    slow = PolledSubscription(listener, Int32, 'x', RELIABLE10, lambda m: gated.append(m.data),
                              min_interval_s=3600.0)
    spin_until(executor, lambda: pub.get_subscription_count() == 4)
    pub.publish(Int32(data=30))
    spin_until(executor, lambda: len(witness) == 14)
    assert slow.poll() is True and gated == [30]
    pub.publish(Int32(data=31))
    spin_until(executor, lambda: len(witness) == 15)
    assert slow.poll() is False and gated == [30]
    slow.min_interval_s = 0.0
    assert slow.poll() is True and gated == [30, 31]
    slow.destroy()
    spin_until(executor, lambda: pub.get_subscription_count() == 3)
    # its node's destroy_node frees the reader: the writer sees one fewer
    other = Node('other', context=listener.context)
    polled2 = PolledSubscription(other, Int32, 'x', RELIABLE10, lambda m: None)
    spin_until(executor, lambda: pub.get_subscription_count() == 4)
    other.destroy_node()
    spin_until(executor, lambda: pub.get_subscription_count() == 3)
    assert polled2.topic_name == '' and polled2.poll() is False
    keep1.destroy()
    polled.destroy()
    spin_until(executor, lambda: pub.get_subscription_count() == 1)
    assert polled.poll() is False         # destroyed: nothing, no error


def _info(stamp_s, fx=500.0, frame='camera_optical'):
    msg = CameraInfo()
    msg.header.stamp = sec_to_stamp(stamp_s)
    msg.header.frame_id = frame
    msg.width, msg.height = 640, 480
    msg.k = [fx, 0.0, 320.0, 0.0, fx, 240.0, 0.0, 0.0, 1.0]
    msg.d = [0.0] * 5
    return msg


def test_same_body_deserializes_an_info_only_when_it_changes(pair):
    talker, listener, executor = pair
    pub = talker.create_publisher(CameraInfo, 'info', RELIABLE10)
    witness = []
    listener.create_subscription(CameraInfo, 'info', witness.append, RELIABLE10)
    got = []
    reader = PolledSubscription(listener, CameraInfo, 'info', RELIABLE10,
                                lambda *a: got.append(a), every=True, same_body=True)
    spin_until(executor, lambda: pub.get_subscription_count() == 2)
    sent = [_info(10.0), _info(10.02), _info(10.04), _info(10.06, fx=600.0),
            _info(10.08, fx=600.0), _info(10.10, frame='other'), _info(10.12, frame='other')]
    for msg in sent:
        pub.publish(msg)
    spin_until(executor, lambda: len(witness) == len(sent))
    assert reader.poll() is True and len(got) == len(sent)
    # every stamp, in order, from the bytes; a message only where the body changed
    assert [ns for _, ns, _ in got] == [stamp_ns_of(m) for m in sent]
    assert [r for _, _, r in got] == [False, True, True, False, True, False, True]
    assert reader.deserialized == 3
    for (msg, _, _), want in zip(got, sent):
        assert list(msg.k) == list(want.k) and msg.header.frame_id == want.header.frame_id
    assert got[1][0] is got[0][0] and got[4][0] is got[3][0]   # the same object again
    assert got[0][0] == witness[0] and got[3][0] == witness[3]  # what DDS gave, whole
    # the newest only (not every): one more changed sample after a repeat
    newest = []
    one = PolledSubscription(listener, CameraInfo, 'info', RELIABLE10,
                             lambda *a: newest.append(a), same_body=True)
    spin_until(executor, lambda: pub.get_subscription_count() == 3)
    for msg in (_info(11.0), _info(11.02), _info(11.04, fx=700.0)):
        pub.publish(msg)
    spin_until(executor, lambda: len(witness) == len(sent) + 3)
    assert one.poll() is True and len(newest) == 1
    msg, ns, repeat = newest[0]
    assert ns == stamp_ns_of(_info(11.04)) and not repeat and msg.k[0] == 700.0
    assert one.stands_for == 3
    with pytest.raises(ValueError, match='std_msgs/Header'):
        PolledSubscription(listener, Int32, 'info', RELIABLE10, lambda *a: None,
                           same_body=True)
    one.destroy()
    reader.destroy()


@pytest.mark.parametrize('decoder', [True, False])
def test_a_wrench_is_taken_as_bytes_and_decoded_as_deserialized(pair, monkeypatch, decoder):
    """``contact_wrench``'s type has a CDR decoder (fast_msgs): the same messages either way."""
    if not decoder:
        monkeypatch.setattr(fast_msgs, '_DECODERS', {})
    talker, listener, executor = pair
    pub = talker.create_publisher(WrenchStamped, 'wrench', RELIABLE10)
    witness, got = [], []
    listener.create_subscription(WrenchStamped, 'wrench', witness.append, RELIABLE10)
    reader = PolledSubscription(listener, WrenchStamped, 'wrench', RELIABLE10, got.append,
                                every=True)
    spin_until(executor, lambda: pub.get_subscription_count() == 2)
    sent = []
    for i, frame in enumerate(('ft_sensor', 'w', '', 'capteur_\u00e9')):
        msg = WrenchStamped()
        msg.header.stamp = sec_to_stamp(20.0 + 0.01 * i)
        msg.header.frame_id = frame
        msg.wrench.force.x, msg.wrench.force.z, msg.wrench.torque.y = -1.5 * i, 14.7, 1e-9
        sent.append(msg)
        pub.publish(msg)
    spin_until(executor, lambda: len(witness) == len(sent))
    assert reader.poll() is True
    assert got == witness == sent
    assert all(type(m) is WrenchStamped for m in got)
    assert reader.deserialized == (len(sent) if decoder else 0)
    reader.destroy()


def test_same_body_through_an_ordinary_subscription(pair, monkeypatch):
    """``UAM_POLLED_READERS=0``: the callback still gets ``(msg, stamp_ns, repeat)``."""
    monkeypatch.setenv('UAM_POLLED_READERS', '0')
    talker, listener, executor = pair
    got = []
    reader = polled.subscribe(listener, CameraInfo, 'info', RELIABLE10,
                              lambda *a: got.append(a), same_body=True)
    assert reader.poll() is False and len(list(listener.subscriptions)) == 1
    pub = talker.create_publisher(CameraInfo, 'info', RELIABLE10)
    spin_until(executor, lambda: pub.get_subscription_count() == 1)
    pub.publish(_info(12.5))
    pub.publish(_info(12.52))
    spin_until(executor, lambda: len(got) == 2)
    assert [(ns, r) for _, ns, r in got] == [(12_500_000_000, False),
                                             (12_520_000_000, False)]


def test_the_input_cache_takes_the_newest_wrench_when_read(rclpy_context, monkeypatch):
    sensor = Node('sensor', context=rclpy_context)
    node = Node('consumer', context=rclpy_context)
    executor = EventsExecutor(context=rclpy_context)
    executor.add_node(sensor)
    executor.add_node(node)
    try:
        drops = DropCounter(node)
        inputs = InputCache(node, drops, StampGate(drops, 1.0), np.eye(3))
        reader = inputs.subscribe_wrench(LATEST)
        assert reader is inputs.wrench_reader
        assert not [s for s in node.subscriptions if s.topic_name == '/contact_wrench']
        pub = sensor.create_publisher(WrenchStamped, 'contact_wrench', 10)
        spin_until(executor, lambda: pub.get_subscription_count() == 1)
        now = node.get_clock().now()
        imu = Imu()
        imu.header.stamp = now.to_msg()
        imu.orientation = Quaternion(w=1.0)
        inputs.on_imu(imu)
        for fz in (1.0, 2.0, 3.0):
            msg = WrenchStamped()
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.wrench.force.z = fz
            pub.publish(msg)
        end = time.monotonic() + 30.0
        while inputs.wrench is None:        # each read takes what has arrived
            assert time.monotonic() < end
            executor.spin_once(timeout_sec=0.05)
        deadline = time.monotonic() + 30.0
        while inputs.f_e_w()[2] != 3.0:     # keep-last 1: the newest arrives last
            assert time.monotonic() < deadline
            executor.spin_once(timeout_sec=0.05)
        assert reader.used >= 1 and reader.taken <= 3
        # turned off: an ordinary subscription, the callback per sample
        monkeypatch.setenv('UAM_POLLED_READERS', '0')
        off = InputCache(node, drops, StampGate(drops, 1.0), np.eye(3))
        sub = off.subscribe_wrench(LATEST)
        assert sub is off.wrench_reader and sub.poll() is False
        assert sub.subscription in list(node.subscriptions)
    finally:
        executor.shutdown()
        sensor.destroy_node()
        node.destroy_node()


CHILD = r"""
import json
import rclpy
from std_msgs.msg import Int32
from uam_common.ros.local_delivery import dds_delivers_locally, LocalDelivery
from uam_common.ros.polled import PolledSubscription, stamp_ns_of

rclpy.init()
probe = rclpy.create_node('_probe')
out = {'dds_local': dds_delivers_locally(probe)}
probe.destroy_node()
bus = LocalDelivery()
bus.install()
a = rclpy.create_node('a')
b = rclpy.create_node('b')
pub = a.create_publisher(Int32, 'x', 10)
got = []
polled = PolledSubscription(b, Int32, 'x', rclpy.qos.QoSProfile(depth=10),
                            lambda m: got.append(m.data))
out['counts'] = [pub.get_subscription_count(), polled.get_publisher_count()]
for i in range(3):
    pub.publish(Int32(data=i))
out['before_drain'] = polled.poll()
bus.drain()
out['before_poll'] = list(got)
out['polled'] = polled.poll()
out['got'] = list(got)
out['skipped'] = polled.skipped
polled.destroy()
pub.publish(Int32(data=7))
bus.drain()
out['after_destroy'] = polled.poll()
bus.uninstall()
out['active_after'] = LocalDelivery.active is None
print(json.dumps(out))
"""


def test_a_writer_of_the_process_reaches_it_through_local_delivery(ros_domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id),
               FASTRTPS_DEFAULT_PROFILES_FILE=str(local_delivery.PROFILE))
    env.pop('FASTDDS_DEFAULT_PROFILES_FILE', None)
    run = subprocess.run([sys.executable, '-c', CHILD], env=env, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out['dds_local'] is False          # the profile took: only the bus can deliver
    assert out['counts'] == [1, 1]            # paired, counted as DDS would
    assert out['before_drain'] is False       # handed over by the bus's drain, as any other
    assert out['before_poll'] == []           # and used only when polled
    assert out['polled'] is True and out['got'] == [2] and out['skipped'] == 2
    assert out['after_destroy'] is False
    assert out['active_after'] is True
