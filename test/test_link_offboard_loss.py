"""The bridge reads the autopilot's offboard-loss time before it flies (docs/safety.md rule 16).

A ``BridgeLink`` with its hold rule and ``fcu/arm`` / ``fcu/offboard`` exchange (the node's
core, no rclpy) against a fake autopilot over UDP loopback, on a virtual clock (as
test_bridge_link.py): the fake sends heartbeats, ACKs every command and answers
PARAM_REQUEST_READ with whatever the test sets (a time, NaN, or nothing), so the link's own
retries and verdicts are what the tests assert.
"""

import math
import struct
import time

from link_rig import factory, VirtualClockRig
import numpy as np
import pytest

from uam_bridge.link import BridgeLink, LinkConfig
from uam_bridge.mav import (custom_mode_of, mavlink, mode_from_set_mode,
                            NAME_TO_MAV_AUTOPILOT, open_connection, PacketReader, param_value_of)
from uam_common.errors import ConfigError
from uam_common.fcu.authority import FlightAuthority, Flying
from uam_common.fcu.exchange import ExchangeRunner, offboard_exchange
from uam_common.fcu.offboard_loss import (OffboardLossGate, OffboardLossSettings, READ_PERIOD_S,
                                          READ_TRIES, ReadState)
from uam_common.thrust_model import ThrustModel
from uam_sim.bringup.processes import free_udp_port

PARAM = {'px4': 'COM_OF_LOSS_T', 'ardupilot': 'GUID_TIMEOUT'}
NO_ANSWER = object()


class FakeAutopilot:
    """Heartbeats, COMMAND_ACK ACCEPTED for everything, PARAM_VALUE with ``answer``.

    ``answer``: the value of the flavour's offboard-loss parameter (NO_ANSWER: none is sent);
    ``requests``: the PARAM_REQUEST_READs received as ``(target_system, target_component,
    param_id, param_index, time)``; ``mode_requests``: the DO_SET_MODE modes asked for.
    """

    def __init__(self, port, flavour, answer, mode=None, armed=False):
        self.flavour = flavour
        self.answer = answer
        self.mode = mode or ('POSCTL' if flavour == 'px4' else 'LOITER')
        self.armed = armed
        self.conn = open_connection(f'udpout:127.0.0.1:{port}', 115200, 1, 1)
        self.reader = PacketReader(self.conn)
        self.requests = []
        self.mode_requests = []
        self.setpoints = 0
        self._next_heartbeat_s = -math.inf

    def poll(self, now_s):
        for msg in self.reader.read(lambda m: True):
            kind = msg.get_type()
            if kind == 'PARAM_REQUEST_READ':
                self.requests.append((msg.target_system, msg.target_component, msg.param_id,
                                      msg.param_index, now_s))
                if msg.param_id == PARAM[self.flavour] and self.answer is not NO_ANSWER:
                    self.send_value(self.answer)
            elif kind == 'COMMAND_LONG':
                if msg.command == mavlink.MAV_CMD_DO_SET_MODE:
                    mode = mode_from_set_mode(self.flavour, msg.param2, msg.param3)
                    self.mode_requests.append(mode)
                    self.mode = mode
                self.conn.mav.command_ack_send(msg.command, mavlink.MAV_RESULT_ACCEPTED, 0, 0,
                                               msg.get_srcSystem(), msg.get_srcComponent())
            elif kind == 'SET_ATTITUDE_TARGET':
                self.setpoints += 1
        if now_s >= self._next_heartbeat_s:
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if self.armed:
                base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR,
                                         NAME_TO_MAV_AUTOPILOT[self.flavour], base,
                                         custom_mode_of(self.flavour, self.mode),
                                         mavlink.MAV_STATE_STANDBY)
            self._next_heartbeat_s = now_s + 0.5

    def send_value(self, value):
        """Send PARAM_VALUE of the parameter (as an autopilot does when it is set, too)."""
        self.conn.mav.param_value_send(PARAM[self.flavour].encode('ascii'), float(value),
                                       mavlink.MAV_PARAM_TYPE_REAL32, 1, 0)

    def close(self):
        self.conn.close()


class Rig(VirtualClockRig):
    """The bridge's core (link, hold rule, exchange) and a FakeAutopilot on a virtual clock."""

    def __init__(self, flavour='px4', answer=0.5, fake_mode=None, armed=False, **loss):
        super().__init__()
        port = free_udp_port()
        self.link = BridgeLink(LinkConfig(fcu_url=f'udpin:127.0.0.1:{port}'),
                               ThrustModel(mass_kg=1.5, hover_thrust=0.45),
                               offboard_loss=OffboardLossSettings(**loss))
        self.ap = FakeAutopilot(port, flavour, answer, fake_mode, armed)
        self.rule = FlightAuthority(self.link)
        self.finished = []
        self.exchanges = ExchangeRunner(self.link, self.rule, lambda: None,
                                        lambda ok, text: self.finished.append((ok, text)),
                                        lambda: None, 'no COMMAND_ACK',
                                        offboard_gate=self.link.offboard_refusal)
        self.force = None

    def step(self, step_s=0.002):
        now = self._t
        self.ap.poll(now)
        self.exchanges.advance(now)
        if self.force is not None:
            self.link.submit_force(self.force, now)
        self.link.spin(now)
        self.rule.step(now)
        time.sleep(0.0001)              # let the loopback datagrams through
        self._t += step_s

    def connect(self):
        assert self.run(3.0, lambda: self.link.link_alive)

    def offboard(self):
        """Ask ``fcu/offboard true``; return the service's answer ``(success, message)``."""
        return self.exchanges.start(offboard_exchange(True, self.now()), self.now())


@pytest.fixture
def rig_factory():
    yield from factory(Rig)


def known(r):
    return r.link.offboard_loss.state is ReadState.KNOWN


@pytest.mark.parametrize('flavour', ['px4', 'ardupilot'])
def test_read_once_found_and_offboard_allowed_at_the_limit(rig_factory, flavour):
    r = rig_factory(flavour, answer=0.5)
    r.connect()
    assert r.run(0.2, lambda: known(r))
    # PARAM_REQUEST_READ by name (param_index -1) to the autopilot's ids, once: it answered
    assert [q[:4] for q in r.ap.requests] == [(1, 1, PARAM[flavour], -1)]
    gate = r.link.offboard_loss
    assert gate.value_s == pytest.approx(0.5) and gate.verdict == 'ok'
    verdict = f'ok: {PARAM[flavour]} 0.50 s <= 0.50 s'
    assert dict(gate.diagnostics()) == {'offboard_loss_s': '0.500',
                                        'offboard_loss_check': verdict}
    assert r.link.status().offboard_loss['verdict'] == 'ok'
    assert r.offboard() == (True, 'requested offboard')
    assert r.run(3.0, lambda: r.finished)
    assert r.finished[-1][0] and r.rule.intent, r.finished
    assert r.ap.mode == {'px4': 'AUTO.LOITER', 'ardupilot': 'LOITER'}[flavour]  # the hold


@pytest.mark.parametrize('flavour,value', [('px4', 1.0), ('ardupilot', 3.0)])
def test_above_the_limit_refused_with_how_to_set_it(rig_factory, flavour, value):
    r = rig_factory(flavour, answer=value)
    r.connect()
    assert r.run(0.2, lambda: known(r))
    n_requests = len(r.ap.requests)
    ok, text = r.offboard()
    assert not ok
    name = PARAM[flavour]
    for part in (name, f'{value:.2f} s', 'max_offboard_loss_s 0.50 s',
                 f'param set {name} 0.5', 'offboard_loss_check:=warn'):
        assert part in text, (part, text)
    # the intent is not taken: no exchange, no mode request, nobody flies differently
    assert r.exchanges.pending is None and not r.rule.intent
    assert r.run(0.5) and r.ap.mode_requests == [] and not r.finished
    assert dict(r.link.offboard_loss.diagnostics())['offboard_loss_check'] == (
        f'refuse: {name} {value:.2f} s > 0.50 s')
    warnings = [t for w, t in r.link.offboard_loss.take_events() if w]
    assert len(warnings) == 1 and name in warnings[0]
    # the refusal read it again; the operator sets 0.5 s (the autopilot broadcasts it)
    assert len(r.ap.requests) == n_requests + 1
    r.ap.answer = 0.5
    r.ap.send_value(0.5)
    assert r.run(0.2, lambda: r.link.offboard_loss.verdict == 'ok')
    assert r.offboard() == (True, 'requested offboard')
    assert r.run(3.0, lambda: r.finished) and r.finished[-1][0] and r.rule.intent


def test_no_answer_retries_then_refuses_and_asks_again(rig_factory):
    r = rig_factory('px4', answer=NO_ANSWER)
    r.connect()
    ok, text = r.offboard()
    assert not ok and text.startswith('not ready: COM_OF_LOSS_T not read yet'), text
    assert r.run(READ_TRIES * READ_PERIOD_S + 0.5,
                 lambda: r.link.offboard_loss.state is ReadState.NO_ANSWER)
    times = [q[4] for q in r.ap.requests]
    assert len(times) == READ_TRIES
    np.testing.assert_allclose(np.diff(times), READ_PERIOD_S, atol=0.01)
    assert r.run(2.0) and len(r.ap.requests) == READ_TRIES      # the round has ended
    events = r.link.offboard_loss.take_events()
    assert any(w and 'did not answer' in t for w, t in events), events
    # fail closed: refused, with what to do; the refusal starts a new round
    ok, text = r.offboard()
    assert not ok and 'did not answer PARAM_REQUEST_READ COM_OF_LOSS_T' in text, text
    assert 'offboard_loss_check:=warn' in text and not r.rule.intent
    assert r.run(0.1, lambda: len(r.ap.requests) == READ_TRIES + 1)
    # it answers now: the next request goes ahead
    r.ap.answer = 0.4
    assert r.run(1.5, lambda: known(r))
    assert r.offboard() == (True, 'requested offboard')


def test_warn_goes_on_with_one_warning(rig_factory):
    r = rig_factory('px4', answer=1.0, offboard_loss_check='warn')
    r.connect()
    assert r.run(0.2, lambda: known(r))
    assert r.offboard() == (True, 'requested offboard')
    assert r.run(3.0, lambda: r.finished) and r.rule.intent
    warnings = [t for w, t in r.link.offboard_loss.take_events() if w]
    assert len(warnings) == 1 and 'is warn' in warnings[0] and '1.00 s' in warnings[0]
    assert dict(r.link.offboard_loss.diagnostics())['offboard_loss_check'] == (
        'warn: COM_OF_LOSS_T 1.00 s > 0.50 s')


def test_warn_without_an_answer_goes_on(rig_factory):
    r = rig_factory('ardupilot', answer=NO_ANSWER, offboard_loss_check='warn')
    r.connect()
    assert r.run(READ_TRIES * READ_PERIOD_S + 0.5,
                 lambda: r.link.offboard_loss.state is ReadState.NO_ANSWER)
    assert any(w and 'GUID_TIMEOUT' in t for w, t in r.link.offboard_loss.take_events())
    assert r.offboard() == (True, 'requested offboard')


@pytest.mark.parametrize('loss', [{'offboard_loss_check': 'off'}, {'max_offboard_loss_s': 0.0},
                                  {'max_offboard_loss_s': -1.0}])
def test_off_does_not_check_but_shows_the_value(rig_factory, loss):
    r = rig_factory('px4', answer=3.0, **loss)
    r.connect()
    assert r.run(0.2, lambda: known(r))
    assert r.offboard() == (True, 'requested offboard')
    verdict = 'off: not checked; COM_OF_LOSS_T 3.00 s'
    assert dict(r.link.offboard_loss.diagnostics()) == {'offboard_loss_s': '3.000',
                                                        'offboard_loss_check': verdict}
    assert not any(w for w, _ in r.link.offboard_loss.take_events())


@pytest.mark.parametrize('bad', [math.nan, -1.0, math.inf])
def test_a_value_that_is_not_a_time_is_counted_and_unknown(rig_factory, bad):
    r = rig_factory('px4', answer=bad)
    r.connect()
    assert r.run(0.2, lambda: r.link.offboard_loss.state is ReadState.BAD)
    gate = r.link.offboard_loss
    assert gate.bad_values == 1 and gate.value_s is None and gate.verdict == 'unknown'
    assert r.link.status().counters['bad_param_values'] == 1
    assert dict(gate.diagnostics())['offboard_loss_s'] == 'unknown'
    ok, text = r.offboard()
    assert not ok and f'COM_OF_LOSS_T = {bad!r}, not a time' in text, text
    assert any(w and 'not a time' in t for w, t in gate.take_events())
    assert r.run(0.2, lambda: gate.bad_values == 2)     # asked again: the same answer
    assert not r.rule.intent


def test_found_in_offboard_keeps_flying_whatever_the_value(rig_factory):
    """A bridge restarted in flight: the check gates the operator's request and nothing else."""
    r = rig_factory('px4', answer=1.0, fake_mode='OFFBOARD', armed=True)
    r.force = np.array([0.0, 0.0, 1.5 * 9.81])
    r.connect()
    assert r.run(0.2, lambda: known(r)) and r.link.offboard_loss.verdict == 'over'
    assert r.run(0.1, lambda: r.rule.flying is Flying.OFFBOARD)
    n0 = r.ap.setpoints
    assert r.run(3.0) and r.ap.mode_requests == [] and r.ap.mode == 'OFFBOARD'
    assert r.rule.flying is Flying.OFFBOARD and r.ap.setpoints - n0 > 100


def test_the_gate_on_its_own_clock():
    g = OffboardLossGate()
    assert g.refusal(0.0).startswith('not ready: no autopilot heartbeat')
    g.begin('px4', 0.0)
    sent = [t for t in np.arange(0.0, 10.0, 0.01) if g.due(float(t))]
    np.testing.assert_allclose(sent, np.arange(READ_TRIES) * READ_PERIOD_S, atol=0.011)
    assert g.state is ReadState.NO_ANSWER and g.requests == READ_TRIES
    g.take(0.3, 10.0)
    assert g.verdict == 'ok' and g.refusal(10.0) is None
    g.take(0.7, 11.0)                    # set on the autopilot meanwhile (its broadcast)
    assert g.verdict == 'over' and 'is 0.70 s' in g.refusal(11.0)
    assert g.due(11.0)                   # the refusal asks again
    g.begin('px4', 12.0)                 # the link came back: asked again, the value kept
    assert g.verdict == 'over' and g.value_s == 0.7
    events = g.take_events()
    assert [w for w, _ in events] == [True, False, True]     # no answer, ok, over: once each
    with pytest.raises(ConfigError, match='offboard_loss_check'):
        OffboardLossSettings(offboard_loss_check='maybe')
    with pytest.raises(ConfigError, match='max_offboard_loss_s'):
        OffboardLossSettings(max_offboard_loss_s=math.nan)


def test_param_value_of_decodes_as_mavlink_does():
    assert param_value_of('px4', 0.5, mavlink.MAV_PARAM_TYPE_REAL32) == 0.5
    # PX4 puts an INT32's bytes into the float; ArduPilot converts the number
    as_float = struct.unpack('<f', struct.pack('<i', 3))[0]
    assert param_value_of('px4', as_float, mavlink.MAV_PARAM_TYPE_INT32) == 3.0
    assert param_value_of('ardupilot', 3.0, mavlink.MAV_PARAM_TYPE_INT32) == 3.0
    assert math.isnan(param_value_of('px4', 1.0, mavlink.MAV_PARAM_TYPE_REAL64))
