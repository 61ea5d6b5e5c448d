"""The MAVROS adapter's pure parts (``uam_mavros.session``) against the MAVROS stand-in.

No DDS: the session's wire calls the stand-in's front-end (``uam_sim.world.mavros_frontend``)
in the same process on a virtual clock; service answers come back as futures the session
advances in its spin, as the node's timer does.
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from uam_common.fcu.authority import FlightAuthority, Flying
from uam_common.fcu.exchange import arm_exchange, ExchangeRunner, offboard_exchange
from uam_common.geometry import rot_z
from uam_common.thrust_model import ThrustModel
from uam_mavros.session import (answer_result, attitude_target, MavrosConfig,
                                MavrosConfigError, MavrosSession, MAX_SAMPLES_PER_SPIN)
from uam_sim.world.autopilot import SimAutopilot
from uam_sim.world.mavros_frontend import MavrosFrontEnd

MASS_KG = 1.5
WEIGHT_N = MASS_KG * 9.81


class Future:
    """A service future answered later (``delay`` spins), like rclpy's."""

    def __init__(self, response, delay=2):
        self._response, self._delay = response, delay

    def done(self):
        self._delay -= 1
        return self._delay < 0

    def result(self):
        return self._response


class Loop:
    """The session's wire into the front-end (``enabled`` False: the services are gone)."""

    def __init__(self, fe):
        self.fe, self.enabled, self.setpoints = fe, True, []

    def attitude(self, sp):
        self.setpoints.append(sp)
        self.fe.on_attitude(sp.type_mask, sp.orientation, sp.thrust)

    def call_arming(self, value):
        if not self.enabled:
            return None
        ok, result = self.fe.on_arming(value)
        return Future(SimpleNamespace(success=ok, result=result))

    def call_set_mode(self, mode):
        if not self.enabled:
            return None
        return Future(SimpleNamespace(mode_sent=self.fe.on_set_mode(mode)))


class Rig:
    """MavrosSession + hold rule + exchange against the MAVROS stand-in, virtual time."""

    def __init__(self, **cfg):
        self.model = ThrustModel(mass_kg=MASS_KG, hover_thrust=0.45)
        self.ap = SimAutopilot(None, 'px4', self.model, offboard_loss_timeout_s=1.0)
        self.t = 50.0
        self.fe = MavrosFrontEnd(self.ap, self._state, self._imu,
                                 lambda stamp, u: self.s.on_target(u, self.t))
        self.wire = Loop(self.fe)
        self.s = MavrosSession(MavrosConfig(**cfg), self.model, self.wire)
        self.rule = FlightAuthority(self.s)
        self.outcomes = []
        self.ex = ExchangeRunner(self.s, self.rule, lambda: None,
                                 lambda ok, text: self.outcomes.append((ok, text)),
                                 self.rule.take_events)
        self.force = None
        self.samples = []

    def _state(self, st):
        self.s.on_state(st, self.t)

    def _imu(self, imu):
        self.s.on_imu(imu.orientation, imu.angular_velocity, imu.stamp_s, self.t, self.t)

    def step(self, dt=0.005):
        self.ap.poll(self.t, rot_z(0.2), np.zeros(3), position_w=np.zeros(3),
                     velocity_w=np.zeros(3))
        self.fe.poll(self.t, rot_z(0.2), np.zeros(3))
        if self.force is not None:
            self.s.submit_force(self.force, self.t)
        self.ex.advance(self.t)
        self.samples += self.s.spin(self.t)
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


def test_attitude_target_is_flu_in_enu_type_mask_7_thrust_clamped():
    """The orientation goes as it is (MAVROS converts), thrust within [0, 1]."""
    sp = attitude_target(np.array([1.0, 0.0, 0.0, 0.0]), 1.7)
    assert sp.type_mask == 7 and sp.orientation == (1.0, 0.0, 0.0, 0.0) and sp.thrust == 1.0
    assert attitude_target(np.array([1.0, 0, 0, 0]), -0.1).thrust == 0.0
    assert answer_result('arm', SimpleNamespace(success=False, result=4)) == 4
    assert answer_result('arm', SimpleNamespace(success=False, result=0)) == 2
    assert answer_result('mode', SimpleNamespace(mode_sent=True)) == 0
    assert answer_result('mode', None) == 2
    with pytest.raises(MavrosConfigError, match='mavros_prefix'):
        MavrosConfig(mavros_prefix='mavros/')
    assert MavrosConfig(mavros_prefix='/mavros/mavros').mavros_prefix == '/mavros/mavros'


def test_ardupilot_names_by_parameter():
    """With autopilot ardupilot the modes are GUIDED_NOGPS and LOITER."""
    s = MavrosSession(MavrosConfig(autopilot='ardupilot'), ThrustModel(mass_kg=MASS_KG),
                      Loop(None))
    assert (s.offboard_mode, s.hold_mode_name) == ('GUIDED_NOGPS', 'LOITER')
    s2 = MavrosSession(MavrosConfig(), ThrustModel(mass_kg=MASS_KG), Loop(None))
    assert (s2.offboard_mode, s2.hold_mode_name) == ('OFFBOARD', 'AUTO.LOITER')


def test_bad_imu_is_counted_and_never_becomes_a_sample():
    """Bad imu: NaN / zero quaternions, zero, future and non-increasing stamps, a flood."""
    s = MavrosSession(MavrosConfig(), ThrustModel(mass_kg=MASS_KG), Loop(None))
    q, w = (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    assert not s.on_imu((math.nan, 0, 0, 1), w, 10.0, 1.0, 10.0)
    assert not s.on_imu((0, 0, 0, 0), w, 10.0, 1.0, 10.0)
    assert not s.on_imu(q, (0, math.inf, 0), 10.0, 1.0, 10.0)
    assert s.counters.rx_corrupt == 3
    assert not s.on_imu(q, w, 0.0, 1.0, 10.0)        # zero stamp
    assert not s.on_imu(q, w, 11.0, 1.0, 10.0)       # from the future
    assert s.on_imu(q, w, 9.0, 1.0, 10.0)
    assert not s.on_imu(q, w, 9.0, 1.0, 10.0)        # not newer
    assert s.counters.rx_stale == 3
    for k in range(2 * MAX_SAMPLES_PER_SPIN):
        s.on_imu(q, w, 9.0 + 0.001 * (k + 1), 1.0, 10.0)
    assert s.counters.rx_flood == MAX_SAMPLES_PER_SPIN + 1
    kept = s.spin(1.0)
    assert len(kept) == MAX_SAMPLES_PER_SPIN          # the newest of the flood
    assert kept[-1].time_boot_ms == pytest.approx((9.0 + 0.001 * 2 * MAX_SAMPLES_PER_SPIN) * 1e3)


def test_arm_intent_offboard_and_hold_through_the_services():
    """Arming through the autopilot, set_mode refused before the stream, then flown."""
    r = Rig()
    assert r.run(1.0, lambda: r.s.link_alive)
    assert r.fe.on_set_mode('OFFBOARD') is False     # no setpoints have streamed yet ...
    assert r.run(1.5) and r.fe.on_set_mode('POSCTL')  # ... the bridge streams from the link
    ok, text = r.exchange(arm_exchange(True))
    assert ok and r.ap.armed and 'ACCEPTED' in text
    ok, text = r.exchange(offboard_exchange(True, r.t))
    assert ok and r.ap.mode == 'AUTO.LOITER' and r.rule.flying is Flying.HOLD
    r.force = np.array([0.0, 0.0, WEIGHT_N])
    assert r.run(1.0, lambda: r.ap.mode == 'OFFBOARD' and r.rule.flying is Flying.OFFBOARD)
    assert r.ap.setpoint()[0] == pytest.approx(WEIGHT_N, rel=1e-6)
    assert r.wire.setpoints[-1].type_mask == 7
    r.force = None
    assert r.run(2.0, lambda: r.ap.mode == 'AUTO.LOITER')
    assert r.samples and all(x.q_enu_flu[0] > 0 for x in r.samples)


def test_no_service_no_answer_the_exchange_fails():
    """The services are gone: the arm ticket times out after the retries, fcu/arm failed."""
    r = Rig(ack_timeout_s=0.1, command_retries=1)
    r.run(1.0, lambda: r.s.link_alive)
    r.wire.enabled = False
    ok, text = r.exchange(arm_exchange(True))
    assert not ok and 'TIMEOUT' in text and not r.ap.armed
    assert r.s.counters.tx_errors == 2
