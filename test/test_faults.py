"""Fault injection of ``uam-graph`` (``uam_sim.bringup.faults``): specs, the relay, the report.

Plus the mechanism of the camera fault: the ``sim`` node's ``camera_rate_hz`` set at run
time through its parameter service.
"""

import math
import socket
import time

from node_harness import spin_until
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo

from uam_common.ros.qos import RELIABLE
from uam_sim.bringup.faults import (FaultError, FaultReport, FaultSpec, judge, LowPass,
                                    parse_fault, UdpRelay, WINDOW_S)

NODES = ('sim', 'tag_detector', 'image_moments', 'disturbance_observer', 'hybrid_controller',
         'mavlink_bridge')
MODES = ('IDLE', 'POSITIONING', 'CONTACT', 'SLIDING', 'RETREAT', 'DONE', 'HOLD')


@pytest.mark.parametrize('text, kind, node, mode, offset, for_s', [
    ('stop:tag_detector:SLIDING+1:2', 'stop', 'tag_detector', 'SLIDING', 1.0, 2.0),
    ('stop:sim:POSITIONING+2:0.5', 'stop', 'sim', 'POSITIONING', 2.0, 0.5),
    ('kill:hybrid_controller:CONTACT+0.3', 'kill', 'hybrid_controller', 'CONTACT', 0.3, 0.0),
    ('link:mavlink_bridge:SLIDING:2', 'link', 'mavlink_bridge', 'SLIDING', 0.0, 2.0),
    ('camera:sim:12.5:3', 'camera', 'sim', None, 12.5, 3.0),
    ('mark:-:SLIDING+1.5', 'mark', '-', 'SLIDING', 1.5, 0.0),
])
def test_fault_specs_parse(text, kind, node, mode, offset, for_s):
    spec = parse_fault(text, NODES, MODES)
    assert (spec.kind, spec.node, spec.mode, spec.offset_s, spec.for_s) == (
        kind, node, mode, offset, for_s)
    assert parse_fault(spec.text, NODES, MODES) == spec


@pytest.mark.parametrize('text, match', [
    ('stop:tag_detector:SLIDING+1', 'KIND:NODE:AT:FOR'),
    ('freeze:sim:1:1', 'KIND'),
    ('stop:nobody:1:1', 'not a node of this graph'),
    ('stop:sim:SLIDNG+1:1', "mode 'SLIDNG'"),
    ('stop:sim:SLIDING+x:1', 'offset'),
    ('stop:sim:1:0', 'must be > 0'),
    ('stop:sim:1:-2', r'FOR = -2.0 s must be in \[0, 600\]'),
    ('link:tag_detector:1:2', 'either end'),
    ('camera:tag_detector:1:2', 'must be sim'),
    ('kill:sim:-1', r'offset = -1.0 s must be in \[0, 3600\]'),
    ('kill:sim:SLIDING+-1', r'offset = -1.0 s must be in \[0, 3600\]'),
])
def test_bad_fault_specs_name_what_is_wrong(text, match):
    with pytest.raises(FaultError, match=match):
        parse_fault(text, NODES, MODES)


def test_fault_start_counts_from_the_mode_entry_or_controller_start():
    by_mode = FaultSpec('stop', 'sim', 'SLIDING', 1.5, 2.0)
    assert by_mode.start_s(3.0, {'POSITIONING': 4.0}) is None
    assert by_mode.start_s(3.0, {'SLIDING': 10.0}) == pytest.approx(11.5)
    timed = FaultSpec('camera', 'sim', None, 4.0, 3.0)
    assert timed.start_s(None, {}) is None
    assert timed.start_s(3.0, {'SLIDING': 10.0}) == pytest.approx(7.0)


def _udp(port=0):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', port))
    sock.settimeout(2.0)
    return sock


def _free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(('127.0.0.1', 0))
        return sock.getsockname()[1]


def test_relay_forwards_both_ways_and_drops_while_silent():
    server = _udp()                       # the bridge (udpin): answers the last sender
    client = _udp()                       # the sim's autopilot (udpout)
    listen = _free_port()
    relay = UdpRelay(listen, server.getsockname()[1])
    try:
        client.sendto(b'heartbeat', ('127.0.0.1', listen))
        data, relay_addr = server.recvfrom(100)
        assert data == b'heartbeat'
        server.sendto(b'setpoint', relay_addr)
        assert client.recvfrom(100)[0] == b'setpoint'
        relay.silence(0.3)
        assert relay.silent
        client.sendto(b'lost up', ('127.0.0.1', listen))
        server.sendto(b'lost down', relay_addr)
        server.settimeout(0.15)
        client.settimeout(0.15)
        with pytest.raises(socket.timeout):
            server.recvfrom(100)
        with pytest.raises(socket.timeout):
            client.recvfrom(100)
        deadline = time.monotonic() + 2.0
        while relay.silent and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not relay.silent
        server.settimeout(2.0)
        client.sendto(b'back', ('127.0.0.1', listen))
        assert server.recvfrom(100)[0] == b'back'
        deadline = time.monotonic() + 2.0      # the count follows the send
        while relay.counts['to_server'] < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert relay.counts['dropped'] == 2
        assert relay.counts['to_server'] == 2 and relay.counts['to_client'] == 1
    finally:
        relay.close()
        relay.close()
        server.close()
        client.close()


def test_relay_refuses_a_taken_port():
    taken = _udp()
    try:
        with pytest.raises(OSError):
            UdpRelay(taken.getsockname()[1], _free_port())
    finally:
        taken.close()


def test_low_pass_is_first_order_on_the_stamps():
    lp = LowPass(0.04)
    assert lp.update(0.0, 0.0) == 0.0
    assert lp.update(0.04, 10.0) == pytest.approx(10.0 * (1 - math.exp(-1)))
    assert lp.update(0.04, 10.0) == pytest.approx(10.0 * (1 - math.exp(-1)))  # no time: held


def test_report_windows_forces_and_handover():
    rep = FaultReport()
    rep.on_fcu_mode('POSCTL')          # before OFFBOARD: the launch mode, not a hand-over
    rep.on_position(0.0, (0.0, 0.0, 1.0))
    rep.fault_started(0, 1.0)
    assert not rep.windows_done(1.0 + WINDOW_S - 0.1)
    rep.on_position(2.0, (0.3, 0.4, 1.0))
    rep.on_force(2.0, 102.0, 12.0, 3.0)
    rep.on_position(1.0 + WINDOW_S, (0.0, 0.1, 1.0))
    rep.on_position(1.0 + WINDOW_S + 1.0, (5.0, 0.0, 1.0))     # after the window
    rep.on_force(1.0 + WINDOW_S + 1.0, 102.01, 20.0, 20.0)   # stamps: 10 ms apart
    w = rep.window_summary(0)
    assert w['p_w'] == [0.0, 0.0, 1.0]
    assert w['max_dist_m'] == pytest.approx(0.5)
    assert w['peak_force_n'] == 12.0 and w['peak_after_n'] == 20.0
    assert w['window_s'] == pytest.approx(WINDOW_S)
    assert rep.windows_done(1.0 + WINDOW_S) and rep.window_summary(1) is None
    assert rep.peak_force_n == 20.0 and 0.0 < rep.peak_normal_n < 20.0
    assert not rep.handover
    rep.on_fcu_mode('OFFBOARD')
    rep.on_fcu_mode('POSCTL', armed=False)    # a fresh (respawned) autopilot: not a hold
    assert not rep.handover
    for mode in ('OFFBOARD', 'OFFBOARD', 'AUTO.LOITER'):
        rep.on_fcu_mode(mode)
    assert rep.handover and rep.fcu_modes == ['POSCTL', 'OFFBOARD', 'POSCTL', 'OFFBOARD',
                                              'AUTO.LOITER']
    # where it ended up: the last position, also after the window
    assert w['end_dist_m'] == pytest.approx(math.dist((0, 0, 1), (5, 0, 1)))


def test_the_hold_after_done_is_the_end_not_a_handover():
    rep = FaultReport()
    for mode in ('POSCTL', 'AUTO.LOITER', 'OFFBOARD'):
        rep.on_fcu_mode(mode)
    rep.on_controller_mode('DONE')
    rep.on_fcu_mode('AUTO.LOITER')        # the bridge's hold rule at DONE
    assert not rep.handover
    rep.on_controller_mode('POSITIONING')
    rep.on_fcu_mode('OFFBOARD')
    rep.on_controller_mode('HANDOVER')
    rep.on_fcu_mode('AUTO.LOITER')
    assert rep.handover


def test_report_tells_the_hold_drift_from_the_autopilot_estimate():
    rep = FaultReport()
    assert rep.hold_drift_m() is None
    rep.on_position(0.0, (0.0, 0.0, 1.0))
    rep.on_estimate(0.0, (0.01, 0.0, 1.0))
    rep.fault_started(0, 1.0)
    rep.on_estimate(1.1, (0.01, 0.0, 1.0))        # the error at the start: 1 cm in x
    rep.on_position(5.0, (0.1, 0.0, 1.0))         # the vehicle follows a drifting estimate
    rep.on_estimate(5.0, (0.01, 0.0, 1.0))        # estimate unchanged, truth moved 0.1 m
    rep.on_position(1.0 + WINDOW_S + 1.0, (3.0, 0.0, 1.0))
    rep.on_estimate(1.0 + WINDOW_S + 1.0, (0.0, 0.0, 1.0))   # after the window: ignored
    assert rep.window_summary(0)['hold_drift_m'] == pytest.approx(0.1)
    assert rep.hold_drift_m() == pytest.approx(0.1)


def _summary(**kw):
    base = {'final_mode': 'DONE', 'fcu_mode_final': 'OFFBOARD', 'peak_force_n': 6.0,
            'hold_drift_m': None, 'died': [], 'faults': [{'max_dist_m': 0.3}]}
    base.update(kw)
    return base


@pytest.mark.parametrize('kw, nominal, failed', [
    ({}, 0.0, set()),
    ({'peak_force_n': 32.0}, 0.0, {'force'}),
    ({'faults': [{'max_dist_m': 0.9}]}, 0.0, {'flyaway'}),
    ({'faults': [{'max_dist_m': 0.9}]}, 0.45, set()),          # the mission's own motion
    ({'faults': [{'max_dist_m': 0.9}], 'hold_drift_m': 0.5}, 0.0, set()),
    ({'final_mode': 'HOLD'}, 0.0, {'ended'}),
    ({'final_mode': 'HOLD', 'fcu_mode_final': 'AUTO.LOITER'}, 0.0, set()),  # hand-over
    ({'final_mode': 'DONE', 'fcu_mode_final': 'AUTO.LOITER'}, 0.0, set()),
    ({'final_mode': 'HOLD', 'fcu_mode_final': 'POSCTL', 'fcu_armed_final': False}, 0.0,
     {'ended'}),
    ({'died': [['sim', -9]]}, 0.0, {'ended'}),
    # a respawned controller must rejoin (HANDOVER), not come back IDLE
    ({'final_mode': 'IDLE', 'fcu_mode_final': 'AUTO.LOITER',
      'respawns': {'hybrid_controller': 1}}, 0.0, {'rejoined'}),
    ({'final_mode': 'HANDOVER', 'fcu_mode_final': 'AUTO.LOITER',
      'respawns': {'onboard': 1}}, 0.0, set()),
    ({'final_mode': 'IDLE', 'fcu_mode_final': 'AUTO.LOITER',
      'respawns': {'tag_detector': 1}}, 0.0, set()),
    # where the vehicle ended up counts unless the mission went on to DONE
    ({'final_mode': 'HANDOVER', 'fcu_mode_final': 'AUTO.LOITER',
      'faults': [{'max_dist_m': 0.2, 'end_dist_m': 1.2}]}, 0.0, {'flyaway'}),
    ({'faults': [{'max_dist_m': 0.2, 'end_dist_m': 1.2}]}, 0.0, set()),
])
def test_judge_checks_force_flyaway_and_the_end(kw, nominal, failed):
    checks = judge(_summary(**kw), force_limit_n=10.0, nominal_m=nominal)
    assert {k for k in ('force', 'flyaway', 'ended', 'rejoined') if not checks[k]} == failed
    assert checks['ok'] == (not failed)


# ------------------------------------------------ the camera fault's mechanism, in-process
def test_sim_camera_rate_is_settable_at_run_time(rclpy_context):
    from uam_sim.world.sim_node import SimNode

    sim = SimNode(context=rclpy_context,
                  parameter_overrides=[Parameter('camera_rate_hz', value=50.0)])
    tester = Node('fault_tester', context=rclpy_context)
    stamps = []
    tester.create_subscription(CameraInfo, 'camera/camera_info',
                               lambda m: stamps.append(time.monotonic()), RELIABLE)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(sim)
    executor.add_node(tester)
    try:
        assert spin_until(executor, lambda: len(stamps) >= 10, 5.0)
        bad = sim.set_parameters([Parameter('camera_rate_hz', value=0.5)])[0]
        assert not bad.successful and 'camera_rate_hz' in bad.reason
        assert not sim.set_parameters([Parameter('seed', value=3)])[0].successful
        assert sim.set_parameters([Parameter('camera_rate_hz', value=10.0)])[0].successful
        assert sim.camera_rate_hz == 10.0
        n0 = len(stamps)          # the next frame is the one already scheduled at 50 Hz
        assert spin_until(executor, lambda: len(stamps) >= n0 + 6, 3.0)
        rate = 4 / (stamps[n0 + 5] - stamps[n0 + 1])
        assert 7.0 < rate < 13.0, rate
        # Back to 0: the scenario's rate (the built-in world's 50 Hz), not 10 Hz more.
        assert sim.set_parameters([Parameter('camera_rate_hz', value=0.0)])[0].successful
        assert sim.camera_rate_hz == 50.0
        n1 = len(stamps)
        assert spin_until(executor, lambda: len(stamps) >= n1 + 10, 1.5)
    finally:
        executor.shutdown()
        sim.close()
        sim.destroy_node()
        tester.destroy_node()
