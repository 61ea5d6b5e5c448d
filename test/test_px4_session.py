"""The PX4 uXRCE-DDS adapter's pure parts (``uam_px4.session``) and the PX4 stand-in's front-end.

No DDS: ``Px4Session`` publishes into a list, and the closed-loop tests wire it to the
simulated autopilot's PX4 front-end (``uam_sim.world.px4_frontend``) in the same process on
a virtual clock, with the shared hold rule and exchange on top, as the node does.
"""

import math
import pathlib
import re
from types import SimpleNamespace

import numpy as np
import pytest

from uam_common.fcu.authority import FlightAuthority, Flying
from uam_common.fcu.exchange import arm_exchange, ExchangeRunner, offboard_exchange
from uam_common.fcu.frames import quat_enu_flu_to_ned_frd
from uam_common.geometry import rot_z
from uam_common.thrust_model import ThrustModel
from uam_px4.session import (attitude_setpoint, Command, fmu_topic, MAX_SAMPLES_PER_SPIN,
                             Px4Config, Px4ConfigError, Px4Session)
from uam_sim.world.autopilot import SimAutopilot
from uam_sim.world.px4_frontend import Px4FrontEnd

REPO = pathlib.Path(__file__).resolve().parent.parent
MASS_KG = 1.5
WEIGHT_N = MASS_KG * 9.81


class Wire:
    """Records what the session publishes on /fmu/in."""

    def __init__(self):
        self.modes = 0
        self.setpoints = []
        self.commands = []

    def offboard_mode(self):
        self.modes += 1

    def attitude_setpoint(self, sp):
        self.setpoints.append(sp)

    def command(self, cmd):
        self.commands.append(cmd)


def status(system_id=1, nav_state=2, armed=False):
    return SimpleNamespace(system_id=system_id, nav_state=nav_state,
                           arming_state=2 if armed else 1)


def attitude(ts_us, q=(1.0, 0.0, 0.0, 0.0)):
    return SimpleNamespace(timestamp_sample=ts_us, q=list(q))


def session(**cfg):
    wire = Wire()
    return Px4Session(Px4Config(**cfg), ThrustModel(mass_kg=MASS_KG, hover_thrust=0.45),
                      wire), wire


def message_version(name):
    text = (REPO / 'interfaces' / 'px4_msgs' / 'msg' / f'{name}.msg').read_text()
    m = re.search(r'^uint32 MESSAGE_VERSION = (\d+)', text, re.M)
    return int(m.group(1)) if m else 0


# ------------------------------------------------------------------- pure parts
def test_topic_names_are_versioned_and_namespaced():
    """vehicle_status_v1 from MESSAGE_VERSION 1 (v1.16); unversioned names stay plain."""
    assert message_version('VehicleStatus') == 1
    assert fmu_topic('', 'out', 'vehicle_status', message_version('VehicleStatus')) == \
        '/fmu/out/vehicle_status_v1'
    assert fmu_topic('/px4_1', 'in', 'vehicle_command', message_version('VehicleCommand')) \
        == '/px4_1/fmu/in/vehicle_command'
    assert fmu_topic('', 'out', 'vehicle_attitude_setpoint', 1).endswith('setpoint_v1')
    with pytest.raises(ValueError):
        fmu_topic('', 'sideways', 'x')
    for bad in ('px4_1', '/px4_1/', '/a b'):
        with pytest.raises(Px4ConfigError, match='fmu_namespace'):
            Px4Config(fmu_namespace=bad)


def test_attitude_setpoint_is_frd_in_ned_with_negative_thrust():
    """A level ENU attitude at yaw 0 is q_d = (1, 0, 0, 1)/sqrt 2; thrust_body[2] = -u."""
    sp = attitude_setpoint(quat_enu_flu_to_ned_frd(np.array([1.0, 0, 0, 0])), 0.45)
    assert np.allclose(sp.q_d, np.array([1, 0, 0, 1]) / math.sqrt(2))
    assert sp.thrust_body == (0.0, 0.0, -0.45)


def test_commands_target_the_status_system_from_external():
    """Arm 400 and DO_SET_MODE 176 go to VehicleStatus.system_id, from_external true."""
    s, wire = session(source_system=7, source_component=191)
    assert s.on_status(status(system_id=3), 1.0) and s.target_system == 3
    s.request_arm(True, 1.0)
    s.request_mode('OFFBOARD', 1.0)
    s.request_mode('AUTO.LOITER', 1.0)
    arm, off, loiter = wire.commands
    assert (arm.command, arm.params[0]) == (400, 1.0)
    assert (off.command, off.params[:3]) == (176, (1.0, 6.0, 0.0))
    assert loiter.params[:3] == (1.0, 4.0, 3.0)
    for c in wire.commands:
        assert isinstance(c, Command) and c.from_external
        assert (c.target_system, c.target_component, c.source_system,
                c.source_component) == (3, 1, 7, 191)


def test_foreign_status_and_ack_are_counted_and_ignored():
    """A status of another system id and an ack for somebody else change nothing."""
    s, _ = session(target_system=2)
    assert not s.on_status(status(system_id=5, armed=True), 1.0)
    assert s.counters.rx_foreign == 1 and not s.armed and s.mode == ''
    assert s.on_status(status(system_id=2, nav_state=4, armed=True), 1.0)
    assert s.armed and s.mode == 'AUTO.LOITER'
    t = s.request_arm(False, 1.0)
    assert not s.on_ack(SimpleNamespace(command=400, result=0, target_system=9,
                                        target_component=191), 1.1)
    assert not t.done and s.counters.rx_foreign == 2
    assert s.on_ack(SimpleNamespace(command=400, result=0, target_system=1,
                                    target_component=191), 1.1)
    assert t.accepted


def test_an_accepted_mode_is_taken_at_once_and_a_late_status_does_not_undo_it():
    """After the ack, a status still showing the old nav_state (< 0.5 s) is not taken."""
    s, _ = session()
    s.on_status(status(nav_state=4, armed=True), 1.0)
    t = s.request_mode('OFFBOARD', 1.0)
    s.on_ack(SimpleNamespace(command=176, result=0, target_system=1, target_component=191),
             1.05)
    assert t.accepted and s.in_offboard and s.mode == 'OFFBOARD'
    s.on_status(status(nav_state=4, armed=True), 1.1)
    assert s.in_offboard
    s.on_status(status(nav_state=4, armed=True), 1.7)
    assert s.mode == 'AUTO.LOITER'


def test_bad_attitudes_are_counted_and_never_become_samples():
    """Bad attitudes: NaN / zero quaternions, zero and non-increasing sample times and a flood."""
    s, _ = session()
    s.on_status(status(), 1.0)
    assert not s.on_attitude(attitude(10, (math.nan, 0, 0, 1)), 1.0)
    assert not s.on_attitude(attitude(10, (0, 0, 0, 0)), 1.0)
    assert not s.on_attitude(attitude(0), 1.0)
    assert s.counters.rx_corrupt == 2 and s.counters.rx_stale == 1
    assert s.on_attitude(attitude(1000), 1.0)
    assert not s.on_attitude(attitude(1000), 1.0) and not s.on_attitude(attitude(999), 1.0)
    assert s.counters.rx_stale == 3
    for k in range(2 * MAX_SAMPLES_PER_SPIN):
        s.on_attitude(attitude(2000 + k), 1.0)
    assert s.counters.rx_flood == MAX_SAMPLES_PER_SPIN + 1
    samples = s.spin(1.0)
    assert len(samples) == MAX_SAMPLES_PER_SPIN      # the newest of the flood
    assert samples[-1].time_boot_ms == pytest.approx((2000 + 2 * MAX_SAMPLES_PER_SPIN - 1) * 1e-3)
    assert samples[0].time_boot_ms == pytest.approx((2000 + MAX_SAMPLES_PER_SPIN) * 1e-3)
    assert all(np.all(np.isfinite(x.q_enu_flu)) and x.time_boot_ms > 0 for x in samples)
    assert not s.on_attitude(SimpleNamespace(q=[1, 0, 0, 0]), 1.0)   # no timestamp_sample


def test_offboard_stream_only_while_wanted():
    """Nothing streams until commanded or asked; the pre-stream runs > 2 Hz for 1.2 s."""
    s, wire = session()
    s.on_status(status(armed=True), 0.0)
    t = 0.0
    while t < 1.0:
        s.spin(t)
        t += 0.005
    assert wire.modes == 0 and not wire.setpoints
    assert not s.offboard_ready(t)             # asking starts the pre-stream
    start = t
    while not s.offboard_ready(t):
        s.on_status(status(armed=True), t)
        s.spin(t)
        t += 0.005
    assert 1.2 <= t - start < 1.3
    assert wire.modes == len(wire.setpoints) and wire.modes / (t - start) > 40.0
    # a force command is sent at once, heartbeat with it
    n = wire.modes
    assert s.submit_force(np.array([0.0, 0.0, WEIGHT_N]), t)
    assert wire.modes == n + 1 and wire.setpoints[-1].thrust_body[2] == pytest.approx(-0.45)


def test_hover_thrust_is_learnt_from_the_thrust_setpoint_outside_offboard():
    """-xyz[2] of vehicle_thrust_setpoint while PX4 flies its hold; not in offboard."""
    s, _ = session()
    s.on_status(status(nav_state=4, armed=True), 0.0)
    for k in range(200):
        s.on_thrust(SimpleNamespace(xyz=[0.0, 0.0, -0.52]), 0.01 * k)
    assert s.hover_thrust_seen == pytest.approx(0.52, abs=1e-3)
    s.on_status(status(nav_state=14, armed=True), 3.0)
    s.on_thrust(SimpleNamespace(xyz=[0.0, 0.0, -0.9]), 3.0)
    assert s.hover_thrust_seen == pytest.approx(0.52, abs=1e-3)
    s.on_thrust(SimpleNamespace(xyz=[0.0]), 3.0)
    assert s.counters.rx_corrupt == 1


# ----------------------------------------------------------- closed loop, no DDS
class Rig:
    """Px4Session + hold rule + exchange against SimAutopilot's PX4 front-end, virtual time."""

    def __init__(self, system_id=1, **cfg):
        self.model = ThrustModel(mass_kg=MASS_KG, hover_thrust=0.45)
        self.ap = SimAutopilot(None, 'px4', self.model, system_id=system_id,
                               offboard_loss_timeout_s=1.0)
        self.fe = Px4FrontEnd(self.ap, self._status, self._attitude, self._ack, self._thrust)
        self.wire = _Loop(self.fe)
        self.s = Px4Session(Px4Config(**cfg), self.model, self.wire)
        self.rule = FlightAuthority(self.s)
        self.outcomes = []
        self.ex = ExchangeRunner(self.s, self.rule, lambda: None,
                                 lambda ok, text: self.outcomes.append((ok, text)),
                                 self.rule.take_events)
        self.t = 100.0
        self.force = None
        self.stream = True

    def _status(self, st):
        self.s.on_status(SimpleNamespace(system_id=st.system_id, nav_state=st.nav_state,
                                         arming_state=st.arming_state), self.t)

    def _attitude(self, att):
        self.s.on_attitude(SimpleNamespace(timestamp_sample=att.timestamp_sample_us,
                                           q=att.q), self.t)

    def _ack(self, ack):
        self.s.on_ack(SimpleNamespace(command=ack.command, result=ack.result,
                                      target_system=ack.target_system,
                                      target_component=ack.target_component), self.t)

    def _thrust(self, stamp_us, u):
        self.s.on_thrust(SimpleNamespace(xyz=[0.0, 0.0, -u]), self.t)

    def step(self, dt=0.005):
        self.ap.poll(self.t, rot_z(0.2), np.zeros(3), position_w=np.zeros(3),
                     velocity_w=np.zeros(3))
        self.fe.poll(self.t, rot_z(0.2), np.zeros(3))
        self.wire.enabled = self.stream
        if self.force is not None and self.stream:
            self.s.submit_force(self.force, self.t)
        self.ex.advance(self.t)
        self.s.intent = self.rule.intent
        self.s.spin(self.t)
        self.rule.step(self.t)
        self.t += dt

    def run(self, seconds, until=None):
        end = self.t + seconds
        while self.t < end:
            self.step()
            if until is not None and until():
                return True
        return until is None

    def exchange(self, ex):
        ok, _ = self.ex.start(ex, self.t)
        assert ok
        assert self.run(5.0, lambda: self.ex.pending is None)
        return self.outcomes[-1]


class _Loop:
    """The session's wire straight into the front-end (``enabled`` False: a silent bridge)."""

    def __init__(self, fe):
        self.fe = fe
        self.enabled = True

    def offboard_mode(self):
        if self.enabled:
            self.fe.on_offboard_mode(SimpleNamespace(
                attitude=True, position=False, velocity=False, acceleration=False,
                body_rate=False, thrust_and_torque=False, direct_actuator=False))

    def attitude_setpoint(self, sp):
        if self.enabled:
            self.fe.on_attitude_setpoint(SimpleNamespace(q_d=list(sp.q_d),
                                                         thrust_body=list(sp.thrust_body)))

    def command(self, cmd):
        if not self.enabled:
            return
        p = list(cmd.params) + [0.0] * 7
        self.fe.on_command(SimpleNamespace(
            command=cmd.command, param1=p[0], param2=p[1], param3=p[2],
            target_system=cmd.target_system, target_component=cmd.target_component,
            source_system=cmd.source_system, source_component=cmd.source_component,
            from_external=cmd.from_external))


def test_arm_intent_offboard_and_hold_closed_loop():
    """Arm, intent (the hold flies), commands -> OFFBOARD (nav 14), silence -> AUTO.LOITER."""
    r = Rig()
    assert r.run(1.0, lambda: r.s.link_alive)
    assert r.exchange(arm_exchange(True))[0] and r.ap.armed
    ok, text = r.exchange(offboard_exchange(True, r.t))
    assert ok and 'intent taken' in text
    assert r.ap.mode == 'AUTO.LOITER' and r.rule.flying is Flying.HOLD
    r.force = np.array([0.0, 0.0, WEIGHT_N])
    assert r.run(1.0, lambda: r.ap.mode == 'OFFBOARD' and r.fe.nav_state() == 14)
    assert r.run(0.5, lambda: r.rule.flying is Flying.OFFBOARD)
    sp = r.ap.setpoint()
    assert sp is not None and sp[0] == pytest.approx(WEIGHT_N, rel=1e-6)
    r.force = None       # commands stop: the watchdog's hold request
    assert r.run(2.0, lambda: r.ap.mode == 'AUTO.LOITER')
    assert r.ap.counters.offboard_losses == 0


def test_offboard_loss_after_com_of_loss_t_without_the_heartbeat():
    """The bridge falls silent in offboard: the stand-in flies AUTO.LOITER after 1 s."""
    r = Rig()
    r.run(1.0, lambda: r.s.link_alive)
    r.exchange(arm_exchange(True))
    r.exchange(offboard_exchange(True, r.t))
    r.force = np.array([0.0, 0.0, WEIGHT_N])
    assert r.run(1.0, lambda: r.ap.mode == 'OFFBOARD')
    r.stream = False
    t0 = r.t
    assert r.run(2.0, lambda: r.ap.mode == 'AUTO.LOITER')
    assert 1.0 <= r.t - t0 < 1.1 and r.ap.counters.offboard_losses == 1


def test_a_command_for_another_system_is_dropped_silently():
    """Configured for system 2 while the vehicle is 1: no ack, the arm times out."""
    r = Rig(system_id=1, target_system=2)
    assert r.run(1.0) and not r.s.link_alive          # its status is foreign
    assert r.s.counters.rx_foreign > 0
    r.s.on_status(SimpleNamespace(system_id=2, nav_state=2, arming_state=1), r.t)
    r.s.spin(r.t)
    ticket = r.s.request_arm(True, r.t)
    assert r.fe.counters.commands_foreign == 1 and r.fe.counters.acks == 0
    assert not r.ap.armed and not ticket.done
