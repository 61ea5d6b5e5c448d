"""The bridge core every stack shares (``uam_common.fcu``): one contract, three sessions.

The ``fcu/state`` JSON has the same keys and mode names whatever the session; the exchange
refuses a second exchange and a dead link at once; the hover learner ignores offboard and
the holdoff after an offboard request.
"""

from types import SimpleNamespace

import numpy as np
import pytest

from uam_bridge.link import BridgeLink, LinkConfig
from uam_common.fcu.authority import FlightAuthority
from uam_common.fcu.exchange import arm_exchange, ExchangeRunner, offboard_exchange
from uam_common.fcu.session import HoverLearner, result_name, SetpointStream
from uam_common.fcu.state import session_key, state_body
from uam_common.thrust_model import ThrustModel
from uam_mavros.session import MavrosConfig, MavrosSession
from uam_px4.session import Px4Config, Px4Session
from uam_sim.bringup.processes import free_udp_port

KEYS = {'link_alive', 'autopilot', 'target_system', 'armed', 'mode', 'offboard', 'watchdog',
        'command', 'flying', 'offboard_intent', 'wants', 'rule', 'counters', 'offboard_loss'}


class _Sink:
    def __getattr__(self, name):
        return lambda *a: None


@pytest.fixture
def sessions():
    model = ThrustModel(mass_kg=1.5)
    link = BridgeLink(LinkConfig(fcu_url=f'udpin:127.0.0.1:{free_udp_port()}',
                                 autopilot='px4'), model)
    yield {'mavlink': link, 'px4': Px4Session(Px4Config(), model, _Sink()),
           'mavros': MavrosSession(MavrosConfig(), model, _Sink())}
    link.close()


def test_fcu_state_has_the_same_keys_and_mode_names_on_every_stack(sessions):
    for name, s in sessions.items():
        body = state_body(s.status(), None, FlightAuthority(s), 0)
        assert set(body) == KEYS, name
        assert {'bad_commands', 'offboard_requests', 'hold_requests'} <= set(body['counters'])
        assert (s.offboard_mode, s.hold_mode_name, s.failsafe_mode_name) == \
            ('OFFBOARD', 'AUTO.LOITER', 'AUTO.LOITER'), name
        assert body['link_alive'] is False and body['flying'] == 'none'


def test_the_fcu_state_key_follows_the_status_and_the_command_not_the_counters(sessions):
    for name, s in sessions.items():
        auth = FlightAuthority(s)
        key = session_key(s, None, auth)
        assert session_key(s, None, auth) == key, name
        pending = {'label': 'arm', 'state': 'pending', 'result': 'requested'}
        assert session_key(s, pending, auth) != key, name
        assert session_key(s, dict(pending), auth) == session_key(s, pending, auth), name
    s = sessions['px4']
    auth = FlightAuthority(s)
    s.on_status(SimpleNamespace(system_id=1, nav_state=2, arming_state=1), 0.0)
    s.spin(0.0)
    key = session_key(s, None, auth)
    before = s.status()
    counters = before.counters
    s.on_status(SimpleNamespace(system_id=1, nav_state=2, arming_state=1), 0.01)
    s.spin(0.01)
    assert s.status().counters != counters       # only the counters moved: the same key
    assert session_key(s, None, auth) == key
    s.on_status(SimpleNamespace(system_id=1, nav_state=4, arming_state=1), 0.02)
    s.spin(0.02)
    after = s.status()
    assert after.mode != before.mode and after.armed == before.armed
    assert session_key(s, None, auth) != key     # the mode alone: a new key, published
    key = session_key(s, None, auth)
    s.on_status(SimpleNamespace(system_id=1, nav_state=4, arming_state=2), 0.03)
    s.spin(0.03)
    assert s.status().armed and not after.armed
    assert session_key(s, None, auth) != key     # armed alone: a new key


def test_exchange_refuses_a_dead_link_and_a_second_exchange(sessions):
    s = sessions['px4']
    ex = ExchangeRunner(s, FlightAuthority(s), lambda: None, lambda ok, t: None, lambda: None)
    assert ex.start(arm_exchange(True), 0.0) == (False, 'autopilot link down')
    s.on_status(SimpleNamespace(system_id=1, nav_state=2, arming_state=1), 0.0)
    assert ex.start(arm_exchange(True), 0.0) == (True, 'requested arm')
    ok, text = ex.start(offboard_exchange(True, 0.0), 0.0)
    assert not ok and text == 'busy: arm is still pending'
    assert ex.command == {'label': 'arm', 'state': 'pending', 'result': 'requested'}


def test_hover_learner_and_stream_tracker():
    h = HoverLearner()
    h.observe(0.5, False, 0.0)
    h.observe(0.9, True, 0.1)            # in offboard: our own setpoint echoed
    h.observe(1.5, False, 0.2)           # out of range
    assert h.value == 0.5
    h.offboard_requested(1.0)
    h.observe(0.7, False, 2.5)           # within the holdoff
    assert h.value == 0.5
    h.observe(0.7, False, 3.5)
    assert h.value == pytest.approx(0.5 + 0.05 * 0.2)
    st = SetpointStream()
    for t in np.arange(0.0, 1.0, 0.02):
        st.sent(float(t))
    assert st.duration_s(1.0) == pytest.approx(1.0) and st.duration_s(1.6) == 0.0
    st.sent(2.0)
    assert st.duration_s(2.0) == 0.0
    assert result_name(0) == 'ACCEPTED' and result_name(42) == 'RESULT_42'
