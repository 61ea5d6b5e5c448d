"""The bridge's MAVLink session against the simulated autopilot over UDP loopback."""

import math
import socket
import time

from link_rig import factory, VirtualClockRig
import numpy as np
import pytest

from uam_bridge.errors import BridgeConfigError
from uam_bridge.link import BridgeLink, LinkConfig, Watchdog, WatchdogState
from uam_bridge.mav import (custom_mode_of, mavlink, mode_from_set_mode, mode_name,
                            open_connection, set_mode_params, signing_key_bytes)
from uam_common.geometry import GRAVITY_MPS2, quat_to_rot, rot_z
from uam_common.thrust import thrust_vector_to_attitude, ThrustLimits
from uam_common.thrust_model import ThrustModel
from uam_sim.bringup.processes import free_udp_port
from uam_sim.world.autopilot import SimAutopilot

MASS_KG = 1.5
WEIGHT_N = MASS_KG * 9.81
KEY = 'correct horse battery staple'


class Pair(VirtualClockRig):
    """A BridgeLink (udpin) and a SimAutopilot (udpout) on a fresh loopback port.

    Both ends take the time as an argument; the pair drives them on a virtual clock
    (``now()``) that advances by ``step_s`` per iteration, so the rates and timeouts the
    tests assert are the link's own, not the scheduling of a loaded machine.
    """

    def __init__(self, flavour='px4', bridge_key='', sim_key=None, yaw_rad=0.0, **cfg):
        super().__init__()
        self.port = free_udp_port()
        self.model = ThrustModel(mass_kg=MASS_KG, hover_thrust=0.45, model='quadratic')
        self.link = BridgeLink(LinkConfig(fcu_url=f'udpin:127.0.0.1:{self.port}',
                                          signing_key=bridge_key, **cfg), self.model)
        self.ap = SimAutopilot(f'udpout:127.0.0.1:{self.port}', flavour, self.model,
                               signing_key=sim_key)
        self.r = rot_z(yaw_rad)
        self.force = None
        self.sent = 0

    def step(self, step_s=0.002, autopilot=True, link=True):
        """One iteration: the autopilot, the command (if any), the link; then advance."""
        now = self._t
        if autopilot:
            self.ap.poll(now, self.r, np.zeros(3))
        if link:
            if self.force is not None and self.link.submit_force(self.force, now):
                self.sent += 1
            self.link.spin(now)
        time.sleep(0.0001)              # let the loopback datagrams through
        self._t += step_s

    def connect(self):
        assert self.run(3.0, lambda: self.link.link_alive and self.link.attitude is not None)


@pytest.fixture
def pair_factory():
    yield from factory(Pair)


def test_heartbeat_detection_and_attitude_stream(pair_factory):
    p = pair_factory('px4', yaw_rad=0.7)
    p.connect()
    assert p.link.autopilot == 'px4' and p.link.target_system == 1
    assert p.link.mode == 'POSCTL' and not p.link.armed
    assert p.ap.attitude_interval_s == pytest.approx(0.01)   # >= 100 Hz requested
    q = p.link.attitude.q_enu_flu
    np.testing.assert_allclose(quat_to_rot(q), rot_z(0.7), atol=1e-6)
    n0 = p.ap.counters.attitudes_sent
    p.run(0.5)
    assert 49 <= p.ap.counters.attitudes_sent - n0 <= 51       # 100 Hz


def test_arm_and_offboard_px4_waits_for_stream(pair_factory):
    p = pair_factory('px4')
    p.connect()
    t = p.link.request_arm(True, p.now())
    assert p.run(2.0, lambda: t.done) and t.accepted and p.ap.armed
    # Requested right away the simulated PX4 refuses OFFBOARD, as the real one does.
    early = p.link.request_offboard(True, p.now())
    assert p.run(2.0, lambda: early.done)
    if p.link.stream_duration_s(p.now()) < 1.0:
        assert early.result_text == 'TEMPORARILY_REJECTED'
    assert p.run(3.0, lambda: p.link.offboard_ready(p.now()))
    t = p.link.request_offboard(True, p.now())
    assert p.run(2.0, lambda: t.done) and t.accepted, t.result_text
    assert p.ap.mode == 'OFFBOARD'
    assert p.run(2.0, lambda: p.link.in_offboard and p.link.armed)


def test_ardupilot_guided_nogps(pair_factory):
    p = pair_factory('ardupilot')
    p.connect()
    assert p.link.autopilot == 'ardupilot' and p.link.mode == 'LOITER'
    assert p.link.offboard_ready(p.now())
    t = p.link.request_offboard(True, p.now())
    assert p.run(2.0, lambda: t.done) and t.accepted
    assert p.ap.mode == 'GUIDED_NOGPS'
    assert p.run(2.0, lambda: p.link.mode == 'GUIDED_NOGPS')


def test_setpoints_rate_quaternion_and_thrust(pair_factory):
    p = pair_factory('px4', yaw_rad=0.3, setpoint_rate_hz=50.0)
    p.connect()
    # No command: the hover stream runs at the configured rate, level at the current yaw,
    # with 2 ms spins and with the node's 5 ms ones (one setpoint at either end of the 2 s
    # window is 0.5 Hz). Before the stream re-sent at the spin nearest to its period, the
    # first spin past it stretched 50 Hz to 45.0 Hz here (2 ms spins).
    for step_s in (0.002, 0.005):
        n0, t0 = p.ap.counters.setpoints, p.now()
        p.run(2.0, step_s=step_s)
        rate = (p.ap.counters.setpoints - n0) / (p.now() - t0)
        assert 49.5 <= rate <= 50.5, (step_s, rate)
    thrust_n, q = p.ap._sp
    assert thrust_n == pytest.approx(WEIGHT_N, rel=1e-5)
    np.testing.assert_allclose(quat_to_rot(q), rot_z(0.3), atol=1e-5)
    # A tilted command arrives with the attitude thrust_vector_to_attitude gives (held yaw).
    f = np.array([2.0, -1.0, WEIGHT_N + 1.0])
    p.force = f
    p.run(0.3)
    expected = thrust_vector_to_attitude(f, 0.3, ThrustLimits(0.0, p.model.max_thrust_n, 0.6))
    thrust_n, q = p.ap._sp
    assert thrust_n == pytest.approx(np.linalg.norm(f), rel=1e-5)
    np.testing.assert_allclose(quat_to_rot(q), quat_to_rot(expected.q_wxyz), atol=1e-5)
    assert p.sent > 50


def test_hover_after_command_timeout_and_hold_after_failsafe(pair_factory):
    p = pair_factory('px4', command_timeout_s=0.2, failsafe_timeout_s=1.0)
    p.connect()
    p.force = np.array([1.5, 0.0, WEIGHT_N])
    assert p.run(3.0, lambda: p.link.offboard_ready(p.now()))
    t = p.link.request_offboard(True, p.now())
    assert p.run(2.0, lambda: t.done and p.link.in_offboard) and t.accepted
    assert p.ap._sp[0] == pytest.approx(np.linalg.norm(p.force), rel=1e-5)
    p.force = None
    t_stop = p.now()
    assert p.run(1.0, lambda: p.link.watchdog.state is WatchdogState.STALE)
    assert p.now() - t_stop == pytest.approx(0.2, abs=0.005)
    p.run(0.1)
    thrust_n, q = p.ap._sp
    assert thrust_n == pytest.approx(WEIGHT_N, rel=1e-5)
    np.testing.assert_allclose(quat_to_rot(q), np.eye(3), atol=1e-5)
    assert p.ap.mode == 'OFFBOARD' and p.link.failsafe_requests == 0
    assert p.run(1.5, lambda: p.ap.mode == 'AUTO.LOITER')
    assert p.now() - t_stop == pytest.approx(1.0, abs=0.01)
    assert p.link.failsafe_requests == 1 and p.ap.counters.offboard_losses == 0


def test_ardupilot_failsafe_land(pair_factory):
    p = pair_factory('ardupilot', command_timeout_s=0.1, failsafe_timeout_s=0.3,
                     failsafe_mode='land')
    p.connect()
    t = p.link.request_offboard(True, p.now())
    assert p.run(2.0, lambda: t.done and p.link.in_offboard)
    p.link.submit_force(np.array([0.0, 0.0, WEIGHT_N]), p.now())
    assert p.run(2.0, lambda: p.ap.mode == 'LAND')
    assert p.link.failsafe_requests == 1


def test_foreign_system_id_is_ignored(pair_factory):
    p = pair_factory('px4')
    p.connect()
    intruder = open_connection(f'udpout:127.0.0.1:{p.port}', 57600, 42, 1)
    try:
        for _ in range(5):
            intruder.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                        mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                                        custom_mode_of('px4', 'AUTO.LAND'), 0)
            intruder.mav.attitude_quaternion_send(0, 0.0, 1.0, 0.0, 0.0, 5.0, 5.0, 5.0)
        p.run(0.3)
    finally:
        intruder.close()
    assert p.link.rx.foreign >= 10
    assert p.link.target_system == 1 and not p.link.armed and p.link.mode == 'POSCTL'
    np.testing.assert_allclose(p.link.attitude.omega_flu, 0.0, atol=1e-9)


def test_random_bytes_do_not_stop_the_link(pair_factory):
    p = pair_factory('px4')
    p.connect()
    rng = np.random.default_rng(0)
    junk = rng.integers(0, 256, 10_240, dtype=np.uint8).tobytes()
    # Sprinkle MAVLink start markers so the parser also sees broken frames, not only noise.
    junk = bytearray(junk)
    for i in rng.integers(0, len(junk), 200):
        junk[i] = 0xFD
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for i in range(0, len(junk), 256):
            s.sendto(bytes(junk[i:i + 256]), ('127.0.0.1', p.port))
            p.run(0.002)
    assert p.link.rx.corrupt > 0
    n0 = p.ap.counters.setpoints
    t = p.link.request_arm(True, p.now())
    assert p.run(2.0, lambda: t.done) and t.accepted
    p.run(0.3)
    assert p.link.link_alive and p.ap.counters.setpoints - n0 > 10


def test_signing_accepted_and_unsigned_refused(pair_factory):
    p = pair_factory('px4', bridge_key=KEY, sim_key=KEY)
    p.connect()
    t = p.link.request_arm(True, p.now())
    assert p.run(2.0, lambda: t.done) and t.accepted and p.ap.armed
    assert p.run(2.0, lambda: p.link.armed)
    assert p.link.rx.bad_signature == 0 and p.ap.rx.bad_signature == 0
    unsigned = open_connection(f'udpout:127.0.0.1:{p.port}', 57600, 1, 1)
    try:
        for _ in range(3):
            unsigned.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                        0, custom_mode_of('px4', 'AUTO.LAND'), 0)
        p.run(0.2)
    finally:
        unsigned.close()
    assert p.link.rx.bad_signature >= 3
    assert p.link.armed and p.link.mode == 'POSCTL'


def test_unsigned_bridge_refused_by_signed_autopilot(pair_factory):
    p = pair_factory('px4', bridge_key='', sim_key=KEY)
    # An unsigned receiver reads signed packets; the signed autopilot refuses ours.
    assert p.run(2.0, lambda: p.link.link_alive)
    t = p.link.request_arm(True, p.now())
    assert p.run(2.5, lambda: t.done)
    assert t.result_text == 'TIMEOUT' and t.attempts == 3 and not p.ap.armed
    assert p.ap.rx.bad_signature > 3 and p.ap.counters.commands == 0


def test_link_loss_stops_setpoints(pair_factory):
    p = pair_factory('px4', link_timeout_s=0.3)
    p.connect()
    p.ap.close()
    t_close = p.now()
    while p.now() < t_close + 1.0 and p.link.link_alive:
        p.step(autopilot=False)
    # Dead at most link_timeout_s after the last heartbeat, which came before the close.
    assert not p.link.link_alive and p.now() - t_close <= 0.3 + 0.005
    assert not p.link.status().link_alive
    n0 = p.link.tx.setpoints
    for _ in range(50):
        assert not p.link.submit_force(np.array([0, 0, WEIGHT_N]), p.now())
        p.step(autopilot=False)
    assert p.link.tx.setpoints == n0


def test_watchdog_state_machine_with_given_times():
    w = Watchdog(0.2, 1.0)
    assert w.update(5.0) == (WatchdogState.NO_COMMAND, False)
    w.command(10.0)
    assert w.update(10.1) == (WatchdogState.ACTIVE, False)
    assert w.update(10.25) == (WatchdogState.STALE, False)
    assert w.update(11.0) == (WatchdogState.FAILSAFE, True)
    assert w.update(12.0) == (WatchdogState.FAILSAFE, False)
    w.command(12.5)
    assert w.update(12.6) == (WatchdogState.ACTIVE, False)
    assert w.update(14.0) == (WatchdogState.FAILSAFE, True)


@pytest.mark.parametrize('autopilot,mode,expected', [
    ('px4', 'OFFBOARD', 6 << 16), ('px4', 'POSCTL', 3 << 16),
    ('px4', 'AUTO.LOITER', (4 << 16) | (3 << 24)), ('ardupilot', 'GUIDED_NOGPS', 20),
    ('ardupilot', 'ALT_HOLD', 2), ('ardupilot', 'LAND', 9)])
def test_mode_tables(autopilot, mode, expected):
    assert custom_mode_of(autopilot, mode) == expected
    assert mode_name(autopilot, expected) == mode
    _, p2, p3 = set_mode_params(autopilot, mode)
    assert mode_from_set_mode(autopilot, p2, p3) == mode


def test_signing_key_forms():
    raw = bytes(range(32))
    assert signing_key_bytes(raw.hex()) == raw
    assert len(signing_key_bytes('a passphrase')) == 32
    with pytest.raises(ValueError):
        signing_key_bytes('  ')


@pytest.mark.parametrize('kwargs,field', [
    (dict(autopilot='inav'), 'autopilot'),
    (dict(setpoint_rate_hz=1.0), 'setpoint_rate_hz'),
    (dict(command_timeout_s=0.5, failsafe_timeout_s=0.4), 'failsafe_timeout_s'),
    (dict(attitude_rate_hz=50.0), 'attitude_rate_hz'),
    (dict(failsafe_mode='rtl'), 'failsafe_mode'),
    (dict(fcu_url=''), 'fcu_url'),
])
def test_link_config_validation(kwargs, field):
    with pytest.raises(BridgeConfigError, match=field):
        LinkConfig(**kwargs)


def test_unopenable_url_is_a_config_error():
    with pytest.raises(BridgeConfigError, match='fcu_url'):
        BridgeLink(LinkConfig(fcu_url='udpin:256.1.1.1:1'), ThrustModel(mass_kg=1.0))


def test_yaw_is_held_from_the_attitude(pair_factory):
    p = pair_factory('px4', yaw_rad=-2.0)
    p.connect()
    p.force = np.array([0.0, 0.0, WEIGHT_N])
    p.run(0.2)
    p.r = rot_z(1.0)     # the vehicle turns; the held yaw reference does not follow
    p.run(0.3)
    np.testing.assert_allclose(quat_to_rot(p.ap._sp[1]), rot_z(-2.0), atol=1e-5)
    assert math.isclose(p.link.status().counters['clamped_commands'], 0)


def test_sim_autopilot_fallback_and_validation(pair_factory):
    p = pair_factory('px4', yaw_rad=1.2)
    thrust_n, q = p.ap.actuation(p.r)
    assert thrust_n == 0.0
    np.testing.assert_allclose(quat_to_rot(q), rot_z(1.2), atol=1e-9)
    p.connect()
    t = p.link.request_arm(True, p.now())
    assert p.run(2.0, lambda: t.done) and t.accepted
    assert p.ap.setpoint() is None       # armed, but not in OFFBOARD
    assert p.ap.actuation(p.r)[0] == pytest.approx(WEIGHT_N)
    with pytest.raises(ValueError, match='mode'):
        p.ap.set_mode('ACRO', 0.0)
    with pytest.raises(ValueError, match='flavour'):
        SimAutopilot('udpout:127.0.0.1:9', 'betaflight')


def test_offboard_loss_leaves_offboard_like_px4(pair_factory):
    p = pair_factory('px4')
    p.connect()
    assert p.run(3.0, lambda: p.link.offboard_ready(p.now()))
    t = p.link.request_offboard(True, p.now())
    assert p.run(2.0, lambda: t.done) and t.accepted
    p.link.close()                       # the stream stops without a goodbye
    end = p.now() + 1.0
    while p.now() < end and p.ap.mode == 'OFFBOARD':
        p.step(link=False)
    assert p.ap.mode == 'AUTO.LOITER' and p.ap.counters.offboard_losses == 1


def test_level_hover_takes_the_autopilots_own_hover_thrust(pair_factory):
    # the vehicle is 8 % heavier and makes 5 % less thrust than the bridge's model says: the
    # autopilot's own hold flies it with the real hover thrust and reports it in
    # ATTITUDE_TARGET; the bridge's level hover setpoint takes that over, not its model's
    p = pair_factory('px4')
    real_mass = 1.08 * MASS_KG
    p.ap.close()
    p.ap = SimAutopilot(f'udpout:127.0.0.1:{p.port}', 'px4', p.model,
                        thrust_curve=lambda u: 0.95 * p.model.to_newton(u),
                        thrust_to_normalized=lambda f: p.model.to_normalized(f / 0.95)[0],
                        mass_kg=real_mass)
    p.connect()
    t = p.link.request_arm(True, p.now())
    assert p.run(2.0, lambda: t.done) and t.accepted
    assert p.link.hover_thrust_seen is None
    for _ in range(500):                      # 1 s of the autopilot's position hold
        p.ap.actuation(np.eye(3), np.zeros(3), np.zeros(3))
        p.step()
    u_real = p.model.to_normalized(real_mass * GRAVITY_MPS2 / 0.95)[0]
    assert p.link.hover_thrust_seen == pytest.approx(u_real, rel=0.01)
    assert p.link.hover_thrust_seen > p.model.hover_thrust * 1.05
    _, u = p.link._hover_setpoint()
    assert u == pytest.approx(p.link.hover_thrust_seen)
    # in offboard it learns nothing from the echo of its own setpoints
    p.force = np.array([0.0, 0.0, WEIGHT_N])
    assert p.run(3.0, lambda: p.link.offboard_ready(p.now()))
    t = p.link.request_offboard(True, p.now())
    assert p.run(2.0, lambda: t.done and p.link.in_offboard) and t.accepted
    seen = p.link.hover_thrust_seen
    p.run(0.5)
    assert p.link.hover_thrust_seen == seen
