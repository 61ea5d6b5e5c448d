"""Start-up without races: the nodes' readiness and the refused ``controller/start``.

- the pure readiness (``uam_common.diagnostics``: ``ReadinessSpec``, ``Readiness``, the
  ``ready`` key and level of ``NodeHealth``), with made-up clocks;
- the ``hybrid_controller`` node in-process: ``controller/start`` is refused, naming the
  missing ``image_moments``, while only imu and contact_wrench flow, and accepted once a
  fresh pair arrives; stale moments are refused with their age; its ``/diagnostics``
  status says what it waits for;
- ``image_moments`` in-process: not ready before its inputs, naming each;
- the public ``MissionClient`` against that controller: ``wait_until_ready`` times out
  naming the node and the missing piece, ``start`` reports the controller's refusal;
- ``uam-graph`` with a detector looking for another tag: it never calls controller/start
  and its error names what each node misses.
"""

import re
import threading

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from std_srvs.srv import Trigger
from test_control_nodes import diagnostics_of, make_controller
from uam_common.diagnostics import (HealthConfigError, NodeHealth, OK, READINESS, Readiness,
                                    ReadinessSpec, WARN)
from uam_common.nodes import NODE_REGISTRY
from uam_perception.image_moments_node import ImageMomentsNode
from uam_sim.bringup.client import GraphProcess
from uam_sim.bringup.mission import MissionClient, MissionError
from uam_sim.bringup.processes import free_udp_port

APPROACH_Q = (-0.1, 0.0, 0.5)


# ----- pure ---------------------------------------------------------------------------

def test_readiness_names_what_is_missing_in_order():
    r = Readiness(ReadinessSpec((('camera/image_raw', None), ('imu', 0.2)),
                                (('tag/corners', None), ('cmd/force', 0.1))), 0.5)
    assert r.missing(0.0) == ('waiting for camera/image_raw', 'waiting for imu',
                              'no tag/corners produced yet', 'no cmd/force produced yet')
    assert r.text(0.0).startswith('no: waiting for camera/image_raw; waiting for imu')
    r.seen('camera/image_raw', 1.0)
    r.seen('imu', 1.0)
    r.produced('tag/corners', 1.0)
    r.produced('cmd/force', 1.0)
    assert r.ready(1.05) and r.text(1.05) == 'yes'
    # imu has its own 0.2 s, the image the default 0.5 s; a first output stays produced
    assert r.missing(1.3) == ('imu 0.3 s old (> 0.2 s)',
                              'cmd/force last produced 0.3 s ago (> 0.1 s)')
    assert r.missing(1.6) == ('camera/image_raw 0.6 s old (> 0.5 s)', 'imu 0.6 s old (> 0.2 s)',
                              'cmd/force last produced 0.6 s ago (> 0.1 s)')
    r.seen('camera/image_raw', 1.6)
    r.seen('imu', 1.6)
    r.produced('cmd/force', 1.6)
    assert r.ready(1.65)


@pytest.mark.parametrize('age', [0.0, -1.0, float('nan'), float('inf')])
def test_readiness_spec_refuses_a_bad_age(age):
    with pytest.raises(HealthConfigError, match='imu: max_age_s'):
        ReadinessSpec((('imu', age),))


def test_node_health_reports_ready_and_warns_until_then():
    h = NodeHealth('camera/image_raw', 0.0, readiness=READINESS['tag_detector'])
    r = h.report(1.0, {})
    assert r.level == WARN
    assert r.message == ('not ready: waiting for camera/image_raw; waiting for '
                         'camera/camera_info; no tag/corners produced yet')
    assert r.value('ready') == ('no: waiting for camera/image_raw; waiting for '
                                'camera/camera_info; no tag/corners produced yet')
    for k in range(10):
        t = 1.0 + 0.1 * k
        h.input('camera/image_raw', 0.01, now_s=t)
        h.input('camera/camera_info', now_s=t)
    r = h.report(2.0, {})
    assert r.level == WARN and r.value('ready') == 'no: no tag/corners produced yet'
    h.input('camera/image_raw', 0.01, now_s=2.5)
    h.input('camera/camera_info', now_s=2.5)
    h.output('tag/corners', now_s=2.5)
    r = h.report(3.0, {})
    assert (r.level, r.message, r.value('ready')) == (OK, 'ok', 'yes')
    # the camera stops: not ready again, and the message says since when
    r = h.report(4.0, {})
    assert r.level == WARN and r.value('ready') == ('no: camera/image_raw 1.5 s old (> 0.5 s); '
                                                    'camera/camera_info 1.5 s old (> 0.5 s)')


def test_node_health_without_readiness_has_no_ready_key():
    h = NodeHealth('tag/corners', 0.0)
    h.input('tag/corners', 0.01, now_s=0.5)
    r = h.report(1.0, {})
    assert (r.level, r.message, r.value('ready')) == (OK, 'ok', None)


def test_every_node_of_the_graph_has_a_readiness():
    assert set(READINESS) == {e.name for e in NODE_REGISTRY}    # every stack's bridge too
    # the controller and the observer need the moments, the moments need the attitude
    for node in ('hybrid_controller', 'disturbance_observer'):
        assert 'image_moments' in dict(READINESS[node].inputs)
    assert 'imu' in dict(READINESS['image_moments'].inputs)


# ----- nodes in-process ---------------------------------------------------------------

@pytest.fixture
def controller(rclpy_context):
    h = make_controller(rclpy_context)          # imu and contact_wrench flow at 50 Hz
    yield h
    h.close()


def _start(h):
    return h.call(Trigger, 'controller/start', Trigger.Request())


def test_start_is_refused_until_image_moments_flow_and_names_them(controller):
    h = controller
    h.d_hat_with_pairs = None                    # no observer yet
    res = _start(h)
    assert not res.success
    assert res.message == ('not ready: waiting for image_moments with image_moments/rate; '
                           'waiting for disturbance')
    assert h.node.controller.mode == 'IDLE'
    report = h.node.diagnostics.publish()
    assert report.level == WARN and report.value('ready') == (
        'no: waiting for image_moments; waiting for disturbance')
    # moments without their rate do not make a pair: still refused
    h.publish_vec('image_moments', APPROACH_Q, h.now_s() - 0.005)
    h.spin_for(0.2)
    assert _start(h).message.startswith(
        'not ready: waiting for image_moments with image_moments/rate')
    # a fresh pair without the observer's estimate: refused, naming it (a first command
    # without it would be m g alone, short of the hover the autopilot flew)
    h.publish_pair(APPROACH_Q, (0.0, 0.0, 0.0), h.now_s() - 0.005)
    h.spin_for(0.2)
    assert _start(h).message == 'not ready: waiting for disturbance'
    assert h.node.controller.mode == 'IDLE'
    # with the estimate: accepted, and the status says ready
    h.d_hat_with_pairs = (0.0, 0.0, -1.8)
    h.publish_pair(APPROACH_Q, (0.0, 0.0, 0.0), h.now_s() - 0.004)
    assert h.spin_until(lambda: h.node.diagnostics.ready() == 'yes')
    res = _start(h)
    assert res.success and 'POSITIONING' in res.message
    h.collect('/diagnostics', DiagnosticArray)
    assert h.spin_until(lambda: any(v.get('ready', '').startswith('no: image_moments')
                                    for _, v in diagnostics_of(h, 'hybrid_controller')), 3.5)


def test_start_is_refused_with_stale_moments_naming_their_age(controller):
    h = controller
    t_lost = h.node.controller.mission.t_lost_s
    h.publish_pair(APPROACH_Q, (0.0, 0.0, 0.0), h.now_s() - t_lost - 0.3)
    assert h.spin_until(lambda: 'image_moments' in h.node.diagnostics.health.received)
    res = _start(h)
    assert not res.success
    found = re.fullmatch(r'not ready: image_moments (\d+\.\d\d) s old \(t_lost (\S+) s\); '
                         r'disturbance (\d+\.\d\d) s old \(t_lost (\S+) s\)', res.message)
    assert found, res.message
    assert float(found.group(1)) >= t_lost + 0.3 and float(found.group(2)) == t_lost
    assert float(found.group(3)) >= t_lost + 0.3 and float(found.group(4)) == t_lost
    h.feed_sensors = False                       # imu and wrench stop too: all three named
    h.spin_for(0.5)
    res = _start(h)
    assert 'image_moments' in res.message and 'imu' in res.message
    assert 'contact_wrench' in res.message and 't_stale' in res.message


def test_image_moments_is_not_ready_before_its_inputs(rclpy_context):
    node = ImageMomentsNode(context=rclpy_context)
    try:
        report = node.diagnostics.publish()
        assert report.level == WARN
        assert report.value('ready') == ('no: waiting for tag/corners; waiting for '
                                         'camera/camera_info; waiting for imu; no '
                                         'image_moments produced yet')
    finally:
        node.destroy_node()


# ----- the public client ----------------------------------------------------------------

def test_mission_client_waits_on_readiness_and_names_the_missing_piece(
        controller, ros_domain_id):
    h = controller
    run = [True]

    def spin():
        while run[0]:
            h.executor.spin_once(timeout_sec=0.01)
    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    client = MissionClient(ros_domain_id)
    try:
        client.wait_until_ready(mavlink=False, nodes=(), timeout_s=60.0)   # discovery
        with pytest.raises(MissionError, match='waiting for every node to be ready: '
                           'hybrid_controller: waiting for image_moments'):
            client.wait_until_ready(mavlink=False, nodes=('hybrid_controller',),
                                    timeout_s=5.0)
        with pytest.raises(MissionError, match='controller/start refused for 2 s: not ready: '
                           'waiting for image_moments with image_moments/rate'):
            client.start(timeout_s=2.0)
        assert client.mode == 'IDLE'
    finally:
        client.close()
        run[0] = False
        thread.join(5.0)


# ----- the graph ------------------------------------------------------------------------

def test_graph_does_not_start_without_the_tag_and_says_what_is_missing(tmp_path):
    """The detector looks for another tag id: no corners, so nothing downstream is ready."""
    graph = GraphProcess(['--isolated', '--actuation', 'force', '--startup-timeout', '25',
                          '--set', 'tag_detector.tag_id=5', '--log-dir', str(tmp_path)])
    try:
        code = graph.wait(120.0)
    finally:
        graph.stop()
    out = '\n'.join(graph.lines)
    assert code == 1, out
    failure = [ln for ln in graph.lines if ln.startswith('uam-graph: ')]
    assert failure and failure[0].startswith(
        'uam-graph: timed out after 25 s waiting for every node to be ready: '), out
    assert 'tag_detector: no tag/corners produced yet' in failure[0], out
    assert 'image_moments: waiting for tag/corners' in failure[0], out
    assert 'hybrid_controller: waiting for image_moments' in failure[0], out
    assert 'controller/start' not in out          # never asked: the controller stayed IDLE
    assert (graph.summary() or {}).get('final_mode') == 'IDLE', out


def test_free_udp_port_is_outside_the_ephemeral_range_and_the_dds_ports():
    """The sim's MAVLink port: nothing binding port 0, and no DDS participant, may take it."""
    with open('/proc/sys/net/ipv4/ip_local_port_range', encoding='ascii') as f:
        low = int(f.read().split()[0])
    ports = [free_udp_port() for _ in range(200)]
    assert all(7400 < p < low for p in ports), ports
    # Fast DDS: participant i of domain d binds 7400 + 250 d + 10 + 2 i and the next port
    assert all((p - 7400) % 250 >= 200 for p in ports), ports
    assert len(set(ports)) > 150                      # random, so two graphs rarely meet
