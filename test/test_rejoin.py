"""A controller restarted in flight joins it in HANDOVER (``uam_control.rejoin``, DESIGN §8).

The pure decision on the first ``fcu/state``, the core's ``rejoin`` transition, and the
node in-process: a latched ``fcu/state`` that shows the vehicle armed turns the start-up
IDLE into HANDOVER with the reason, and nothing is commanded; an unarmed one leaves IDLE.
"""

import json

import numpy as np
import pytest
from std_msgs.msg import String
from std_srvs.srv import Trigger
from test_control_nodes import feed, make_controller, modes

from uam_common.ros.qos import LATCHED
from uam_control.config import MissionConfig
from uam_control.controller import (ControlInput, HANDOVER, HybridController, IDLE,
                                    POSITIONING)
from uam_control.params import controller_config_from_params, trajectory_from_params
from uam_control.rejoin import knows_the_vehicle, start_mode


@pytest.mark.parametrize('state,expected', [
    ({'armed': True, 'mode': 'AUTO.LOITER', 'flying': 'hold'}, 'HANDOVER'),
    ({'armed': True, 'mode': 'GUIDED_NOGPS', 'flying': 'offboard'}, 'HANDOVER'),
    ({'armed': True}, 'HANDOVER'),
    ({'armed': False, 'mode': 'POSCTL', 'flying': 'none'}, None),
    ({'armed': 'true', 'mode': 'POSCTL'}, None),       # not the JSON true of the bridge
    ({'mode': 'AUTO.LOITER'}, None),
    ({}, None),
    ([], None),
])
def test_start_mode_is_handover_only_on_an_armed_vehicle(state, expected):
    out = start_mode(state)
    assert (out[0] if out else None) == expected
    if out:
        assert out[1].startswith('restarted in flight: the vehicle is armed and in ')


@pytest.mark.parametrize('state,knows', [
    ({'link_alive': True, 'armed': False}, True),
    ({'link_alive': False, 'armed': False}, False),   # a bridge before its first heartbeat
    ({'armed': True}, False), ('x', False), (None, False)])
def test_only_a_state_with_the_autopilot_link_decides(state, knows):
    assert knows_the_vehicle(state) is knows


def test_the_reason_names_the_mode_and_who_flies():
    _, reason = start_mode({'armed': True, 'mode': 'AUTO.LOITER', 'flying': 'hold'})
    assert reason == ('restarted in flight: the vehicle is armed and in AUTO.LOITER; '
                      "the autopilot's hold flies it")
    _, reason = start_mode({'armed': True, 'mode': 'OFFBOARD', 'flying': 'offboard'})
    assert 'in OFFBOARD' in reason and 'hands it to the autopilot hold' in reason


def _core():
    from uam_control.controller_node import PARAMETERS
    p = {k: v[0] for k, v in PARAMETERS.items()}
    mission = MissionConfig()
    return HybridController(controller_config_from_params(p), mission,
                            trajectory_from_params(p, mission.contact_depth_m))


def test_core_rejoins_from_idle_only_and_commands_nothing():
    c = _core()
    ok, text = c.rejoin('restarted in flight: test')
    assert ok and text == 'IDLE -> HANDOVER'
    out = c.step(ControlInput(t_s=0.0, q=None, q_dot=None, f_e_w=np.zeros(3),
                              d_hat_w=np.zeros(3), q_age_s=0.0, force_age_s=0.0,
                              attitude_age_s=0.0))
    assert c.mode == HANDOVER and out.f_w is None
    assert c.log.entries[-1][2] == 'IDLE -> HANDOVER: restarted in flight: test'
    assert c.rejoin('again')[0] is False               # only from IDLE
    assert c.start('start service')[0]                 # then resumed as any hand-over
    c.step(ControlInput(t_s=0.02, q=None, q_dot=None, f_e_w=np.zeros(3),
                        d_hat_w=np.zeros(3), q_age_s=0.0, force_age_s=0.0,
                        attitude_age_s=0.0))
    assert c.log.entries[1][1] == POSITIONING


def test_core_does_not_rejoin_over_a_pending_start():
    c = _core()
    assert c.start('start service')[0]
    assert c.rejoin('restarted in flight: test')[0] is False
    assert c.mode == IDLE


@pytest.mark.parametrize('armed', [True, False])
def test_node_starts_in_handover_on_an_armed_vehicle(rclpy_context, armed):
    h = make_controller(rclpy_context)
    try:
        pub = h.tester.create_publisher(String, 'fcu/state', LATCHED)
        # a bridge that just started says nothing yet: link down, not armed
        pub.publish(String(data=json.dumps({'link_alive': False, 'armed': False})))
        h.spin_for(0.5)
        assert h.node._fcu_sub is not None and h.node.controller.mode == IDLE
        state = {'link_alive': True, 'autopilot': 'px4', 'armed': armed,
                 'mode': 'AUTO.LOITER' if armed else 'POSCTL',
                 'flying': 'hold' if armed else 'none'}
        pub.publish(String(data=json.dumps(state)))
        if armed:
            assert h.spin_until(lambda: modes(h) and modes(h)[-1].startswith('HANDOVER'))
            assert modes(h)[-1] == ('HANDOVER: IDLE -> HANDOVER: restarted in flight: the '
                                    "vehicle is armed and in AUTO.LOITER; the autopilot's "
                                    'hold flies it')
        else:
            h.spin_for(1.0)
            assert h.node._fcu_sub is None              # the first one was read
            assert [m.split(':')[0] for m in modes(h)] == ['IDLE']
        # later states change nothing (only the first decides)
        pub.publish(String(data=json.dumps(dict(state, armed=not armed))))
        feed(h, [0.0, 0.0, 0.5], 20)
        expected = HANDOVER if armed else IDLE
        assert h.node.controller.mode == expected
        assert not h.got['cmd/force']                   # it commands nothing
        if armed:                                       # controller/start resumes
            res = h.call(Trigger, 'controller/start', Trigger.Request())
            assert res.success, res.message
    finally:
        h.close()


def test_node_drops_a_bad_fcu_state(rclpy_context):
    h = make_controller(rclpy_context)
    try:
        pub = h.tester.create_publisher(String, 'fcu/state', LATCHED)
        pub.publish(String(data='{not json'))
        assert h.spin_until(lambda: h.node.drops.get('bad_fcu_state', 0) == 1)
        pub.publish(String(data=json.dumps({'link_alive': True, 'armed': True,
                                            'mode': 'AUTO.LOITER'})))
        assert h.spin_until(lambda: h.node.controller.mode == HANDOVER)
        assert not h.got['cmd/force']
    finally:
        h.close()
