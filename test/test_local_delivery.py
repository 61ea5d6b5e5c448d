"""Messages between the nodes of one process without DDS (``uam_common.ros.local_delivery``).

The QoS pairing is checked here; the rest in a child process whose participant ignores its
own endpoints (what ``onboard`` runs with: ``FASTRTPS_DEFAULT_PROFILES_FILE`` at
``onboard_fastdds.xml``; Fast DDS reads it once per process, so not in this one): the
probe, every message delivered once, in order, by ``drain`` and not before, a keep-last
reader's depth, a latched writer's history for a late reader in the process and for a
reader in another process, DDS written only while another process listens, the counts, a
destroyed subscription, a wrong type, and ``run_nodes`` (``local_delivery=True``) handing a
constructor's latched message to a node built after it; subscriptions of one topic, type
and QoS sharing one DDS reader (a sample of another process to each once, in order, their
depth, the graph seen from the other process, the carrier destroyed, another QoS apart).
"""

import json
import os
import subprocess
import sys

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from uam_common.ros import dds_profile, local_delivery
from uam_common.ros.local_delivery import qos_match

CHILD = r"""
import json, os, sys, threading, time
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int32, String
from uam_common.ros.local_delivery import dds_delivers_locally, LocalDelivery

out = {}
rclpy.init()
probe = rclpy.create_node('_probe')
out['dds_local'] = dds_delivers_locally(probe)
probe.destroy_node()
bus = LocalDelivery()
bus.install()
a = rclpy.create_node('a')
b = rclpy.create_node('b')
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
got = {'x': [], 'x1': [], 'best': [], 'late': [], 'raw': []}
pub = a.create_publisher(Int32, 'x', 10)
best = a.create_publisher(Int32, 'best', QoSProfile(
    depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
latched = a.create_publisher(String, 'latched', LATCHED)
latched.publish(String(data='first'))
latched.publish(String(data='second'))
sub = b.create_subscription(Int32, 'x', lambda m: got['x'].append(m.data), 10)
b.create_subscription(Int32, 'x', lambda m: got['x1'].append(m.data), 1)
b.create_subscription(Int32, '/x', lambda m: got['raw'].append(type(m).__name__), 10, raw=True)
b.create_subscription(Int32, 'best', lambda m: got['best'].append(m.data), QoSProfile(
    depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
got['best_reliable'] = []      # a RELIABLE reader of a BEST_EFFORT writer: not paired
b.create_subscription(Int32, 'best', lambda m: got['best_reliable'].append(m.data), 10)
out['counts'] = [pub.get_subscription_count(), sub.get_publisher_count()]
for i in range(3):
    pub.publish(Int32(data=i))
best.publish(Int32(data=7))
out['before_drain'] = list(got['x'])
out['pending'] = bus.pending
out['one'] = bus.drain_one()
out['after_one'] = list(got['x'])
out['budget_ran'] = bus.drain_for(0.0)    # a budget spent at once: still one callback
out['ran'] = bus.drain()
out['pending_after'] = bus.pending
out['none_left'] = bus.drain_one()
b.create_subscription(String, 'latched', lambda m: got['late'].append(m.data), LATCHED)
bus.drain()
# a refilled object: the earlier publication left out, a copy handed over, a warning
refill = Int32(data=50)
pub.publish(refill)
refill.data = 51
pub.publish(refill)
refill.data = 52           # after publishing: the copy handed over keeps 51
bus.drain()
out['reused'] = bus.counts['reused']
try:
    pub.publish(String(data='wrong'))
    out['type_error'] = False
except TypeError:
    out['type_error'] = True
b.destroy_subscription(sub)
pub.publish(Int32(data=3))
bus.drain()
out['dds_before'] = bus.counts['dds']
# another process: it must get the latched history and, once matched, the volatile topic
sys.stdout.write('READY\n'); sys.stdout.flush()
ex = EventsExecutor(); ex.add_node(a); ex.add_node(b)
deadline = time.monotonic() + 60.0
while pub.get_subscription_count() < 3 and time.monotonic() < deadline:
    ex.spin_once(timeout_sec=0.05)
    bus.drain()
out['external_counted'] = pub.get_subscription_count()
for i in range(100, 140):
    pub.publish(Int32(data=i))
    ex.spin_once(timeout_sec=0.01)
    bus.drain()
out['dds_after'] = bus.counts['dds']
out['got'] = got
out['counts_final'] = dict(bus.counts)
out['pairs'] = bus.pairs()
bus.uninstall()
out['uninstalled'] = rclpy.node.Node.create_publisher.__qualname__ == 'Node.create_publisher'
sys.stdout.write(json.dumps(out) + '\n')
rclpy.shutdown()
"""

LISTENER = r"""
import json, sys, time
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int32, String
rclpy.init()
n = rclpy.create_node('listener')
got = {'x': [], 'latched': []}
n.create_subscription(Int32, 'x', lambda m: got['x'].append(m.data), 100)
n.create_subscription(String, 'latched', lambda m: got['latched'].append(m.data), QoSProfile(
    depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE))
deadline = time.monotonic() + 60.0
while time.monotonic() < deadline and (len(got['x']) < 5 or not got['latched']):
    rclpy.spin_once(n, timeout_sec=0.05)
end = time.monotonic() + 2.0
while time.monotonic() < end:
    rclpy.spin_once(n, timeout_sec=0.05)
sys.stdout.write(json.dumps(got) + '\n')
"""

REL = ReliabilityPolicy.RELIABLE
BEST = ReliabilityPolicy.BEST_EFFORT
VOL = DurabilityPolicy.VOLATILE
TL = DurabilityPolicy.TRANSIENT_LOCAL


def _qos(reliability, durability) -> QoSProfile:
    return QoSProfile(depth=1, reliability=reliability, durability=durability)


@pytest.mark.parametrize('writer, reader, paired', [
    ((REL, VOL), (REL, VOL), True),
    ((REL, TL), (REL, VOL), True),
    ((REL, TL), (REL, TL), True),
    ((REL, VOL), (REL, TL), False),        # a latched reader needs a latched writer
    ((BEST, VOL), (REL, VOL), False),      # a reliable reader needs a reliable writer
    ((REL, VOL), (BEST, VOL), True),
    ((BEST, VOL), (BEST, VOL), True),
    ((REL, VOL), (ReliabilityPolicy.BEST_AVAILABLE, DurabilityPolicy.BEST_AVAILABLE), True),
    ((ReliabilityPolicy.SYSTEM_DEFAULT, DurabilityPolicy.SYSTEM_DEFAULT), (REL, VOL), True),
])
def test_pairs_as_dds_matches_qos(writer, reader, paired):
    assert qos_match(_qos(*writer), _qos(*reader)) is paired


def test_a_profile_of_the_users_is_left_alone(monkeypatch):
    monkeypatch.setenv('FASTRTPS_DEFAULT_PROFILES_FILE', '/their/profile.xml')
    note = local_delivery.prepare_participant()
    assert os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == '/their/profile.xml'
    assert 'ignore_local_endpoints' in note
    monkeypatch.delenv('FASTRTPS_DEFAULT_PROFILES_FILE')
    monkeypatch.delenv('FASTDDS_DEFAULT_PROFILES_FILE', raising=False)
    monkeypatch.setenv('UAM_LOCAL_DELIVERY', '0')
    assert 'off' in local_delivery.prepare_participant()
    # off: the project's profile (its transports are not about local delivery, dds_profile)
    assert os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(dds_profile.PROJECT)
    monkeypatch.setenv('UAM_LOCAL_DELIVERY', '1')
    local_delivery.prepare_participant()     # ours, inherited: replaced by the onboard's
    assert os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(local_delivery.PROFILE)
    assert local_delivery.PROFILE.is_file()


def test_messages_between_the_nodes_of_one_process(ros_domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id),
               FASTRTPS_DEFAULT_PROFILES_FILE=str(local_delivery.PROFILE))
    env.pop('FASTDDS_DEFAULT_PROFILES_FILE', None)
    child = subprocess.Popen([sys.executable, '-c', CHILD], env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == 'READY', child.stderr.read()
    listen_env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    listen_env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    heard = json.loads(subprocess.run([sys.executable, '-c', LISTENER], env=listen_env,
                                      capture_output=True, text=True, timeout=120).stdout)
    out, err = child.communicate(timeout=120)
    assert child.returncode == 0, err
    res = json.loads(out.strip().splitlines()[-1])
    assert res['dds_local'] is False          # the profile took: DDS ignores local endpoints
    got = res['got']
    assert res['before_drain'] == []          # nothing is delivered inside publish
    assert res['pending'] and res['one'] and res['after_one'] == [0]   # one at a time
    assert res['budget_ran'] == 1
    assert not res['pending_after'] and res['none_left'] is False
    assert got['x'][:3] == [0, 1, 2]          # each once, in order
    # refilled: the new contents once, in a copy of their own
    assert got['x'][3:4] == [51] and 50 not in got['x'] and res['reused'] == 1
    assert 'the same message object published again' in err
    assert got['x1'][0] == 2                  # keep-last 1: the newest of the three
    assert got['raw'][:3] == ['bytes'] * 3    # a raw subscription gets the serialised form
    assert got['best'] == [7] and got['best_reliable'] == []
    assert got['late'] == ['second']          # the latched writer's last (depth 1)
    assert res['type_error'] is True
    assert 3 not in got['x']                  # destroyed: nothing more handed to it
    assert res['counts'] == [3, 1]            # local endpoints counted as DDS did
    assert res['dds_before'] == 2             # only the latched writes before a listener
    assert res['external_counted'] == 3       # the listener + x1 + the raw one
    assert res['dds_after'] - res['dds_before'] == 40
    assert res['counts_final']['left_out'] >= 2
    assert ['/x', 1, 2] in res['pairs']
    assert res['uninstalled'] is True
    # the other process: the latched history and the volatile topic once it matched
    assert heard['latched'] == ['second']
    assert heard['x'] and set(heard['x']) <= set(range(100, 140))
    assert 3 not in heard['x'] and 0 not in heard['x']


RUN_NODES = r"""
import json, sys
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from uam_common.ros.node import run_nodes

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
heard = []


class Talker(Node):
    def __init__(self):
        super().__init__('talker')
        self.create_publisher(String, 'hello', LATCHED).publish(String(data='built'))


class Listener(Node):
    def __init__(self):
        super().__init__('listener')
        self.create_subscription(String, 'hello', self.on_hello, LATCHED)

    def on_hello(self, msg):
        heard.append(msg.data)
        rclpy.shutdown()


code = run_nodes([('talker', Talker), ('listener', Listener)], 'pair', [], local_delivery=True)
sys.stdout.write(json.dumps({'code': code, 'heard': heard}) + '\n')
"""


def test_run_nodes_hands_a_constructors_latched_message_to_a_later_node(ros_domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id),
               FASTRTPS_DEFAULT_PROFILES_FILE=str(local_delivery.PROFILE))
    done = subprocess.run([sys.executable, '-c', RUN_NODES], env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    res = json.loads(done.stdout.strip().splitlines()[-1])
    assert res == {'code': 0, 'heard': ['built']}, done.stderr
    assert 'local delivery: 1 topics' in done.stderr, done.stderr


SHARED = r"""
import json, sys, time
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int32
from uam_common.ros.local_delivery import LocalDelivery, SHARED_SUFFIX

REL10 = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
REL1 = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
BEST = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
out = {}
rclpy.init()
bus = LocalDelivery(share_readers=True)
bus.install()
nodes = {n: rclpy.create_node(n) for n in 'abcdefp'}
got = {k: [] for k in ('a', 'b', 'c', 'd', 'e', 'f')}


def sub(name, qos, topic='w'):
    return nodes[name].create_subscription(Int32, topic, lambda m: got[name].append(m.data), qos)


subs = {'a': sub('a', REL10), 'b': sub('b', REL10), 'c': sub('c', REL10),
        'd': sub('d', BEST),                      # another QoS: a reader of its own
        'e': sub('e', REL1), 'f': sub('f', REL1)}  # keep last 1: f shares e's reader
a = nodes['a']
out['hidden'] = sorted(t for t, _ in a.get_topic_names_and_types() if t.endswith(SHARED_SUFFIX))
out['readers_hidden'] = sorted(i.node_name for i in a.get_subscriptions_info_by_topic(
    '/w' + SHARED_SUFFIX))
out['readers_w'] = a.count_subscribers('/w')
out['topic_names'] = [subs[k].topic_name for k in 'abcdef']
out['b_listed'] = subs['b'] in nodes['b'].subscriptions
out['shared'] = bus.shared()
# a message published in the process: every subscriber once, none through a reader
pub = nodes['p'].create_publisher(Int32, 'w', REL10)
pub.publish(Int32(data=-1))
bus.drain()
out['local'] = {k: list(v) for k, v in got.items()}
ex = EventsExecutor()
for node in nodes.values():
    ex.add_node(node)
sys.stdout.write('READY\n'); sys.stdout.flush()


def spin(until, drain=True, timeout_s=60.0):
    end = time.monotonic() + timeout_s
    while not until() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.0 if bus.pending else 0.05)
        if drain:
            bus.drain_for(0.0005)
    while drain and bus.pending:
        bus.drain_for(0.0005)
    return until()


# 1. the other process's samples: taken by a's reader, handed to b and c
out['matched'] = spin(lambda: len(got['a']) >= 21 and len(got['d']) >= 5 and len(got['e']) >= 5)
out['pub_counts'] = [subs[k].get_publisher_count() for k in 'abc']
out['phase1'] = {k: list(v) for k, v in got.items()}
# 2. depth: samples taken but not handed over yet; f keeps its newest one
n_a, n_e, n_f = len(got['a']), len(got['e']), len(got['f'])
left = bus.counts['left_out']
out['depth_spun'] = spin(lambda: len(got['a']) >= n_a + 5 and len(got['e']) >= n_e + 5, False)
out['depth_f_before'] = len(got['f']) - n_f
spin(lambda: True)
out['depth_e'] = got['e'][n_e:]
out['depth_f'] = got['f'][n_f:]
out['depth_a'] = got['a'][n_a:]
out['depth_b'] = got['b'][n_a:]
out['left_out'] = bus.counts['left_out'] - left
# 3. the carrier destroyed: b and c still fed, by a reader on b's node
a.destroy_subscription(subs['a'])
n_a, n_b, n_c = len(got['a']), len(got['b']), len(got['c'])
out['handover'] = spin(lambda: len(got['b']) >= n_b + 10 and len(got['c']) >= n_c + 10)
out['after_a'] = got['a'][n_a:]
out['after_b'] = got['b'][n_b:]
out['after_c'] = got['c'][n_c:]
info = a.get_subscriptions_info_by_topic('/w')
out['readers_after'] = sorted(i.node_name for i in info)
out['b_pub_count'] = subs['b'].get_publisher_count()
# 4. every member gone: no reader left for them
nodes['b'].destroy_subscription(subs['b'])
nodes['c'].destroy_subscription(subs['c'])


def readers_end():
    return sorted(i.node_name for i in a.get_subscriptions_info_by_topic('/w'))


# (a handle the executor still holds goes once it lets go: a spin or two)
spin(lambda: readers_end() == ['d', 'e'], timeout_s=10.0)
out['readers_end'] = readers_end()
out['hidden_end'] = sorted(i.node_name for i in a.get_subscriptions_info_by_topic(
    '/w' + SHARED_SUFFIX))
out['counts'] = dict(bus.counts)
out['got'] = got
ex.shutdown()
for node in nodes.values():
    node.destroy_node()
bus.uninstall()
sys.stdout.write(json.dumps(out) + '\n')
rclpy.shutdown()
"""

PEER = r"""
import json, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int32
rclpy.init()
n = rclpy.create_node('peer')
pub = n.create_publisher(Int32, 'w', QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
seen = None
i = 0
end = time.monotonic() + 120.0
try:
    while time.monotonic() < end:
        pub.publish(Int32(data=i))
        i += 1
        rclpy.spin_once(n, timeout_sec=0.01)
        if seen is not None:
            continue
        hidden = n.count_subscribers('/w/_uam_shared')
        names = sorted(x.node_name for x in n.get_subscriptions_info_by_topic('/w'))
        if hidden == 3 and '_NODE_NAME_UNKNOWN_' not in names:
            # every subscription of the other process discovered, and its nodes: the readers
            seen = {'hidden': hidden, 'count': n.count_subscribers('/w'), 'nodes': names}
            sys.stdout.write(json.dumps(seen) + '\n'); sys.stdout.flush()
except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
    pass
"""


def test_subscriptions_of_one_topic_share_one_dds_reader(ros_domain_id):
    """One reader per topic, type and QoS in the process; every subscriber fed once, in order.

    Six subscriptions of /w in one process (a, b, c alike; d best effort; e, f keep last 1)
    and a publisher of another process: /w has three readers (a, d, e), seen from there and
    from the process; b, c and f are on the hidden /w/_uam_shared and get a's and e's samples.
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id),
               FASTRTPS_DEFAULT_PROFILES_FILE=str(local_delivery.PROFILE))
    env.pop('FASTDDS_DEFAULT_PROFILES_FILE', None)
    child = subprocess.Popen([sys.executable, '-c', SHARED], env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == 'READY', child.stderr.read()
    peer_env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    peer_env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    peer = subprocess.Popen([sys.executable, '-c', PEER], env=peer_env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        out, err = child.communicate(timeout=180)
    finally:
        peer.terminate()
        seen, peer_err = peer.communicate(timeout=30)
    assert child.returncode == 0, err
    res = json.loads(out.strip().splitlines()[-1])
    # the graph, in the process and from the other one: one reader for a, b, c
    assert res['hidden'] == ['/w/_uam_shared'] and res['readers_w'] == 3
    assert res['readers_hidden'] == ['b', 'c', 'f']
    assert json.loads(seen.strip().splitlines()[0]) == {
        'hidden': 3, 'count': 3, 'nodes': ['a', 'd', 'e']}, peer_err
    assert res['topic_names'] == ['/w'] * 6 and res['b_listed'] is True
    assert res['shared'] == [['/w', 2], ['/w', 3]]
    # published in the process: each subscriber once
    assert all(v == [-1] for v in res['local'].values()), res['local']
    # from the other process: the same samples, in order, once each, to a, b and c
    assert res['matched'] is True
    phase = res['phase1']
    assert phase['a'][0] == -1 and len(phase['a']) >= 21
    assert phase['b'] == phase['a'] and phase['c'] == phase['a']
    assert phase['a'][1:] == sorted(set(phase['a'][1:]))
    assert phase['d'] and set(phase['d']) <= set(phase['a'])
    assert res['pub_counts'] == [2, 2, 2]      # the other process's writer + p's
    # keep last 1: taken five times by e's reader, f gets the newest once handed over
    assert res['depth_spun'] is True and res['depth_f_before'] == 0
    assert len(res['depth_e']) >= 5 and res['depth_f'] == res['depth_e'][-1:]
    assert res['left_out'] >= len(res['depth_e']) - 1
    assert res['depth_b'] == res['depth_a'] and len(res['depth_a']) >= 5
    # the carrier destroyed: b and c still get every sample once, in order
    assert res['handover'] is True and res['after_a'] == []
    assert res['after_b'] == res['after_c'] == sorted(set(res['after_b']))
    assert res['after_b'][0] > phase['a'][-1]
    assert res['readers_after'] == ['b', 'd', 'e']   # the reader moved to b's node
    assert res['b_pub_count'] == 2
    assert res['readers_end'] == ['d', 'e']
    assert res['hidden_end'] == ['f']
    assert res['counts']['carried'] > 0


def test_shared_readers_can_be_turned_off(monkeypatch):
    monkeypatch.setenv('UAM_SHARED_READERS', '0')
    assert local_delivery.LocalDelivery().share_readers is False
    monkeypatch.setenv('UAM_SHARED_READERS', '1')
    assert local_delivery.LocalDelivery().share_readers is True
