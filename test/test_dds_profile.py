"""The project's Fast DDS profile: a participant that joins does not stall the others.

Fast DDS 2.14 opens the shared-memory port of a newly discovered participant with a health
check that sleeps a third of the port's ``healthy_check_timeout_ms`` (1000 ms by default)
while the opening process's writers wait (``uam_common.ros.dds_profile``). The tests: the
two profile files carry the same transports; ``prepare`` leaves a user's profile alone and
hands ``onboard`` its own; a ``publish()`` of a process running with Fast DDS's defaults
blocks about 1/3 s when three default-configured readers join and does not when they join
with the project's profile; and a flight the same three processes join in CONTACT goes on
without a HOLD and without a gap in its frames.
"""

import os
import pathlib
import re
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET

import pytest
from uam_common.ros import dds_profile, local_delivery
from uam_sim.bringup.client import GraphProcess
from uam_sim.bringup.short_scenario import write_short_paper_sim

NS = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
PROFILE_ENV = dds_profile.PROFILE_ENVS[0]

# A writer with Fast DDS's defaults (no profile file): publish() on a reliable,
# transient-local topic every 5 ms; ``matched N`` each time one more reader matched; with
# JOINERS matched, one more second; then the longest publish() call, in seconds.
JOINERS = 10
WRITER = r"""
import sys, time, rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64
rclpy.init()
node = rclpy.create_node('stall_writer')
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
pub = node.create_publisher(Float64, '/dds_profile_probe', qos)
print('ready', flush=True)
joiners, worst, matched, done_at = int(sys.argv[1]), 0.0, 0, None
give_up = time.monotonic() + 120.0
while time.monotonic() < (done_at or give_up):
    time.sleep(0.005)
    t0 = time.perf_counter()
    pub.publish(Float64(data=1.0))
    worst = max(worst, time.perf_counter() - t0)
    count = pub.get_subscription_count()
    if count > matched:
        matched = count
        print(f'matched {matched}', flush=True)
        if matched >= joiners and done_at is None:
            done_at = time.monotonic() + 1.0
print(f'worst {worst}', flush=True)
"""

READER = r"""
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64
rclpy.init()
node = rclpy.create_node('stall_reader')
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
node.create_subscription(Float64, '/dds_profile_probe', lambda m: None, qos)
while rclpy.ok():
    rclpy.spin_once(node, timeout_sec=0.1)
"""


def _stop(procs) -> None:
    """SIGINT (rclpy shuts down, Fast DDS removes its shared-memory files), then SIGKILL."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(10.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _transports(path: pathlib.Path):
    root = ET.parse(path).getroot()
    descriptors = [{child.tag.split('}')[1]: child.text for child in d}
                   for d in root.findall('p:transport_descriptors/p:transport_descriptor', NS)]
    rtps = root.find('p:participant/p:rtps', NS)
    used = [t.text for t in rtps.findall('p:userTransports/p:transport_id', NS)]
    return descriptors, used, rtps.find('p:useBuiltinTransports', NS).text


def test_both_profiles_carry_the_same_transports_with_a_quick_port_check():
    project, onboard = _transports(dds_profile.PROJECT), _transports(dds_profile.ONBOARD)
    assert project == onboard
    descriptors, used, builtin = project
    assert builtin == 'false'
    assert used == ['uam_shm', 'uam_udpv4']                 # the built-in ones, in their order
    shm = [d for d in descriptors if d['type'] == 'SHM']
    assert len(shm) == 1 and int(shm[0]['healthy_check_timeout_ms']) <= 150
    assert [d['type'] for d in descriptors] == ['SHM', 'UDPv4']
    assert local_delivery.PROFILE == dds_profile.ONBOARD
    assert 'ignore_local_endpoints' in dds_profile.ONBOARD.read_text()
    # LOCALHOST's twin: the property, no transports (rmw brings its own there)
    twin = ET.parse(dds_profile.ONBOARD_LOCALHOST).getroot()
    assert twin.find('p:transport_descriptors', NS) is None
    assert twin.find('p:participant/p:rtps/p:userTransports', NS) is None
    assert 'ignore_local_endpoints' in dds_profile.ONBOARD_LOCALHOST.read_text()
    assert 'ignore_local_endpoints' not in dds_profile.PROJECT.read_text().split('-->')[-1]


@pytest.fixture
def clean_env(monkeypatch):
    for name in (*dds_profile.PROFILE_ENVS, dds_profile.ENABLE_ENV, local_delivery.ENABLE_ENV,
                 dds_profile.RANGE_ENV, 'ROS_LOCALHOST_ONLY'):
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


def test_prepare_sets_ours_keeps_the_users_and_hands_onboard_its_own(clean_env):
    assert not dds_profile.active()
    note = dds_profile.prepare()
    assert os.environ[PROFILE_ENV] == str(dds_profile.PROJECT), note
    assert dds_profile.active()
    # inherited by a process that is onboard: replaced by the onboard file (same transports)
    local_delivery.prepare_participant()
    assert os.environ[PROFILE_ENV] == str(dds_profile.ONBOARD)
    # an inherited file of ours is kept by the others (the onboard's included)
    dds_profile.prepare()
    assert os.environ[PROFILE_ENV] == str(dds_profile.ONBOARD)
    # the user's own file, under either name, is never replaced
    for name in dds_profile.PROFILE_ENVS:
        clean_env.delenv(PROFILE_ENV, raising=False)
        clean_env.setenv(name, '/their/profile.xml')
        assert 'is the user' in dds_profile.prepare(dds_profile.ONBOARD, replace_ours=True)
        assert 'ignore_local_endpoints' in local_delivery.prepare_participant()
        assert os.environ[name] == '/their/profile.xml'
        assert not dds_profile.active()
        clean_env.delenv(name)
    # off: Fast DDS's defaults
    clean_env.setenv(dds_profile.ENABLE_ENV, '0')
    assert 'default' in dds_profile.prepare()
    assert 'carries every message' in local_delivery.prepare_participant()
    assert PROFILE_ENV not in os.environ


@pytest.mark.parametrize('env', [{'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'},
                                 {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'off'},
                                 {'ROS_LOCALHOST_ONLY': '1'}])
def test_under_localhost_rmw_keeps_its_transports_and_onboard_its_property(clean_env, env):
    # rmw_fastrtps adds its own transports there: a profile's would be doubled (every
    # image twice on the ground-link flight). An inherited profile of ours is dropped.
    for k, v in env.items():
        clean_env.setenv(k, v)
    clean_env.setenv(PROFILE_ENV, str(dds_profile.PROJECT))
    assert 'own transports' in dds_profile.prepare()
    assert PROFILE_ENV not in os.environ and not dds_profile.active()
    local_delivery.prepare_participant()
    assert os.environ[PROFILE_ENV] == str(dds_profile.ONBOARD_LOCALHOST)
    assert not dds_profile.active()
    dds_profile.prepare()          # a child of onboard's environment: nothing of ours
    assert PROFILE_ENV not in os.environ
    clean_env.delenv('ROS_LOCALHOST_ONLY', raising=False)
    clean_env.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    dds_profile.prepare()
    assert os.environ[PROFILE_ENV] == str(dds_profile.PROJECT) and dds_profile.active()


def test_a_missing_profile_file_is_said_and_changes_nothing(clean_env, tmp_path):
    note = dds_profile.prepare(tmp_path / 'gone.xml')
    assert 'missing' in note and PROFILE_ENV not in os.environ


def test_readers_joining_with_the_profile_do_not_stall_a_writer(ros_domain_id):
    # One reader after the other (each once the writer has matched the one before), each
    # with the project's profile. With Fast DDS's defaults in the readers, a join stalled the
    # writer's publish() 330 ms in about half the joins (docs/deploy.md); with the profile
    # the longest was 1-5 ms.
    writer_env = {k: v for k, v in os.environ.items() if k not in dds_profile.PROFILE_ENVS}
    writer_env['ROS_DOMAIN_ID'] = str(ros_domain_id)
    reader_env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    reader_env[PROFILE_ENV] = str(dds_profile.PROJECT)
    writer = subprocess.Popen([sys.executable, '-c', WRITER, str(JOINERS)], env=writer_env,
                              stdout=subprocess.PIPE, text=True)
    readers = []
    try:
        assert writer.stdout.readline().strip() == 'ready'
        for n in range(1, JOINERS + 1):
            readers.append(subprocess.Popen([sys.executable, '-c', READER], env=reader_env))
            line = writer.stdout.readline().strip()     # the readiness signal: matched
            assert line.startswith('matched ') and int(line.split()[1]) >= n, line
        out, _ = writer.communicate(timeout=60)
    finally:
        _stop(readers + [writer])
    worst = float(out.split()[-1])
    assert out.split()[-2] == 'worst' and worst < 0.15, out


def _corner_gaps(bag: pathlib.Path):
    from rosbags.highlevel import AnyReader
    stamps = []
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == '/tag/corners']
        for conn, _, raw in reader.messages(connections=conns):
            st = reader.deserialize(raw, conn.msgtype).header.stamp
            stamps.append(st.sec + st.nanosec * 1e-9)
    return [b - a for a, b in zip(stamps, stamps[1:])]


@pytest.fixture
def short_scenario(tmp_path) -> pathlib.Path:
    """paper_sim with a 5 cm stand-off, the start 4 cm from it and a 4 s slide."""
    return write_short_paper_sim(tmp_path)


def _wait_mode(graph: GraphProcess, mode: str, timeout_s: float) -> bool:
    """Wait for uam-graph's ``mode <t> <MODE>: ...`` line (a log line: the readiness signal)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and graph.proc.poll() is None:
        if any(line.startswith('mode ') and f' {mode}:' in line for line in list(graph.lines)):
            return True
        time.sleep(0.05)
    return False


def test_processes_joining_in_contact_do_not_put_the_vehicle_on_hold(short_scenario,
                                                                     tmp_path):
    # Three processes join the vehicle's domain (each a participant with the project's
    # profile, inherited from the suite's environment) while it is in CONTACT: before the
    # profile this held on "attitude data stale" or "no control step" in half the flights.
    bag = tmp_path / 'bag'
    graph = GraphProcess(['--scenario', str(short_scenario), '--isolated', '--composed',
                          '--duration', '20', '--bag', str(bag),
                          '--bag-topics', 'tag/corners,controller/mode'])
    readers = []
    try:
        env = dict(os.environ, ROS_DOMAIN_ID=str(graph.domain_id()))
        assert _wait_mode(graph, 'CONTACT', 150.0), '\n'.join(graph.lines)
        readers = [subprocess.Popen([sys.executable, '-c', READER], env=env) for _ in range(3)]
        code = graph.wait(150.0)
    finally:
        _stop(readers)
        graph.stop()
    out = '\n'.join(graph.lines)
    assert code == 0, out
    modes = [m for _, m in graph.summary()['modes']]
    assert modes == ['IDLE', 'POSITIONING', 'CONTACT', 'SLIDING', 'RETREAT', 'DONE'], out
    # the recorder read controller/mode before the flight (uam-graph waited for it)
    order = [line.split()[0] for line in graph.lines
             if re.match(r'recording [0-9.]+: ', line) or line.startswith('fcu/arm')]
    assert order[:2] == ['recording', 'fcu/arm:'], out
    assert any(line.endswith('bag_recorder reads /controller/mode') for line in graph.lines)
    gaps = _corner_gaps(bag)
    assert len(gaps) > 100 and max(gaps) < 0.15, (max(gaps), out)
