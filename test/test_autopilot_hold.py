"""The simulated autopilot's hold modes against the pure plant, on virtual time.

The autopilot flies its hold modes on its own noisy, drifting estimate (uam_sim.world.hold): a
hand-over holds where it was handed over, up to the estimate's drift; a landing descends at
its bounded rate; the PX4 offboard loss ends in a position hold.
"""

import math
import time

import numpy as np
import pytest
from uam_bridge.frames import quat_enu_flu_to_ned_frd
from uam_bridge.mav import ATTITUDE_THRUST_TYPE_MASK, open_connection, PacketReader
from uam_common.geometry import GRAVITY_MPS2, rot_to_quat, rot_y, rot_z
from uam_common.settings import spec_of
from uam_common.thrust_model import ThrustModel
from uam_sim.world.autopilot import AutopilotConfigError, SimAutopilot
from uam_sim.world.hold import (EstimateConfig, HoldConfig, HoldConfigError,
                                HoldEstimator, PositionHold)
from uam_sim.world.plant import Plant, PlantConfig, SurfaceConfig
from uam_sim.world.sim_node import PARAMETERS as SIM_PARAMETERS
import yaml

MODEL_MASS_KG = 1.5
PLANT_MASS_KG = 1.62            # +8 %: the z integral takes it up (DESIGN §11)
STEP_S = 0.01                   # the autopilot runs at 100 Hz
NO_DRIFT = EstimateConfig(drift_xy_m_per_sqrt_s=0.0, drift_z_m_per_sqrt_s=0.0)
LOITER = {'px4': 'AUTO.LOITER', 'ardupilot': 'LOITER'}
LAND = {'px4': 'AUTO.LAND', 'ardupilot': 'LAND'}


class Push:
    """A constant disturbance force in W, N."""

    def __init__(self, force_w):
        self.force_w = np.asarray(force_w, dtype=float)

    def at(self, t_s: float) -> np.ndarray:
        """Return the force at ``t_s``, N."""
        return self.force_w


class Flight:
    """A plant flown by a SimAutopilot (no MAVLink peer): poll, actuation, command, advance."""

    def __init__(self, port, flavour='px4', estimate=None, seed=0, push_n=(0.0, 0.0, 0.0),
                 z0_m=2.0, surface_z_m=-100.0, yaw_rad=0.3, ground=True):
        cfg = PlantConfig(mass_kg=PLANT_MASS_KG,
                          surface=SurfaceConfig(point_w=(0.0, 0.0, surface_z_m)))
        self.plant = Plant(cfg, [1.0, -2.0, z0_m], rot_z(yaw_rad), disturbance=Push(push_n))
        self.ap = SimAutopilot(f'udpout:127.0.0.1:{port}', flavour,
                               ThrustModel(mass_kg=MODEL_MASS_KG), estimate=estimate, seed=seed)
        self.ground = ground
        self.log = []

    def poll(self):
        s = self.plant.state
        self.ap.poll(s.t_s, s.R, s.omega_b, position_w=s.p_w, velocity_w=s.v_w,
                     on_ground=s.in_contact if self.ground else None)
        return s

    def step(self):
        s = self.poll()
        thrust_n, q = self.ap.actuation(s.R, s.p_w, s.v_w)
        self.plant.command(thrust_n, q)
        self.plant.advance(STEP_S)

    def fly(self, duration_s):
        """Fly ``duration_s``; log ``(t, p_true, hold set-point, drift)`` after each step."""
        for _ in range(int(round(duration_s / STEP_S))):
            self.step()
            s = self.plant.state
            sp = self.ap.hold_setpoint_w
            self.log.append((s.t_s, s.p_w, None if sp is None else sp,
                             self.ap.estimator.drift_w.copy()))

    def push_to(self, speed_mps, tilt_rad=0.1):
        """Act as the offboard controller: tilt along x until the vehicle moves at ``speed``."""
        q = rot_to_quat(rot_z(0.3) @ rot_y(tilt_rad))
        while self.plant.state.v_w[0] < speed_mps:
            self.poll()
            self.plant.command(PLANT_MASS_KG * GRAVITY_MPS2 / math.cos(tilt_rad), q)
            self.plant.advance(STEP_S)

    def hand_over(self, mode):
        self.ap.armed = True
        self.ap.set_mode(mode, self.plant.t_s)

    def errors(self, t_from_s=0.0):
        """Return the truth's offset from the set-point, m, (N, 3), for t >= ``t_from_s``."""
        return np.array([p - sp for t, p, sp, _ in self.log if t >= t_from_s])

    def close(self):
        self.ap.close()


@pytest.fixture
def flight(free_udp_port):
    made = []

    def make(**kw):
        made.append(Flight(free_udp_port(), **kw))
        return made[-1]

    yield make
    for f in made:
        f.close()


@pytest.mark.parametrize('flavour', ['px4', 'ardupilot'])
def test_loiter_holds_a_moving_hand_over_against_a_push(flight, flavour):
    f = flight(flavour=flavour, estimate=NO_DRIFT, push_n=(0.0, 0.3, 0.0))
    f.push_to(0.5)
    f.hand_over(LOITER[flavour])
    f.fly(40.0)
    assert f.ap.mode == LOITER[flavour] and f.ap.hold_kind == 'position'
    err = f.errors()
    assert np.max(np.linalg.norm(err, axis=1)) < 0.5          # the brake and the push
    assert np.max(np.linalg.norm(err[:, :2], axis=1)) > 0.1   # it did have to brake
    settled = f.errors(t_from_s=f.plant.t_s - 10.0)
    assert np.max(np.linalg.norm(settled, axis=1)) < 0.1      # integrals took up push, mass
    assert np.linalg.norm(f.plant.state.v_w) < 0.1


def test_loiter_wanders_with_the_drift_not_away(flight):
    f = flight(push_n=(0.3, 0.0, 0.0), seed=3)
    f.hand_over('AUTO.LOITER')
    f.fly(60.0)
    err = f.errors()
    drift = np.array([d for t, _, _, d in f.log])
    final_drift = float(np.linalg.norm(drift[-1, :2]))
    assert final_drift > 0.03                                 # the drift is on...
    # ... and the truth follows it: p_est = p + drift holds the set-point, p = sp - drift.
    after = np.array([t >= 15.0 for t, _, _, _ in f.log])
    np.testing.assert_allclose(err[after], -drift[after], atol=0.1)
    # A random walk of 1.5 cm/sqrt(s): ~0.12 m per axis after 60 s, not a flyaway.
    assert np.max(np.linalg.norm(err, axis=1)) < 0.1 + np.max(np.linalg.norm(drift, axis=1))
    assert np.max(np.linalg.norm(err, axis=1)) < 0.5


def test_alt_hold_holds_altitude_only(flight):
    f = flight(flavour='ardupilot', estimate=NO_DRIFT, push_n=(0.3, 0.0, 0.0))
    f.hand_over('ALT_HOLD')
    f.fly(10.0)
    err = f.errors()
    assert f.ap.hold_kind == 'altitude' and np.all(np.isnan(f.ap.hold_setpoint_w[:2]))
    assert np.max(np.abs(err[:, 2])) < 0.25              # the 8 % mass error, then...
    assert np.max(np.abs(err[-100:, 2])) < 0.05          # ... taken up by the integral
    # Level, no horizontal loop: the push (0.2 m/s^2) carries it away, ~10 m in 10 s.
    assert f.plant.state.p_w[0] - 1.0 > 5.0
    assert abs(f.plant.state.R[2, 2] - 1.0) < 1e-3


@pytest.mark.parametrize('flavour', ['px4', 'ardupilot'])
def test_land_descends_at_the_bounded_rate_then_disarms(flight, flavour):
    f = flight(flavour=flavour, estimate=NO_DRIFT, z0_m=6.0, surface_z_m=0.0,
               push_n=(0.0, 0.3, 0.0))
    f.hand_over(LAND[flavour])
    f.fly(8.0)
    t = np.array([t for t, _, _, _ in f.log])
    z = np.array([p[2] for _, p, _, _ in f.log])
    vz = np.diff(z) / STEP_S
    # Bounded: the set-point is 0.5 m/s; the 8 % mass error adds a transient at entry.
    assert np.min(vz) > -0.8
    late = t >= 3.0
    rate = (z[-1] - z[late][0]) / (t[-1] - t[late][0])
    assert rate == pytest.approx(-0.5, abs=0.03)
    xy = np.array([p[:2] for _, p, _, _ in f.log])
    assert np.max(np.linalg.norm(xy - [1.0, -2.0], axis=1)) < 0.2   # horizontal hold
    assert f.ap.armed and f.ap.hold_kind == 'land'
    # The tool (0.35 m below) touches the ground at z = 0 after ~11.5 s; 1 s later: disarmed.
    f.fly(6.0)
    touch = next(t for t, p, _, _ in f.log if p[2] < 0.35)
    assert 9.5 < touch < 12.0
    assert not f.ap.armed and f.ap.counters.landings == 1 and f.ap.hold_kind is None
    assert f.plant.state.in_contact
    assert f.ap.actuation(f.plant.state.R)[0] == 0.0


def test_land_without_ground_contact_keeps_descending(flight):
    f = flight(estimate=NO_DRIFT, z0_m=10.0, ground=False)
    f.hand_over('AUTO.LAND')
    f.fly(12.0)
    assert f.ap.armed and f.ap.hold_kind == 'land'
    assert f.plant.state.v_w[2] == pytest.approx(-0.5, abs=0.05)
    assert f.plant.state.p_w[2] == pytest.approx(10.0 - 0.5 * 12.0, abs=0.5)


def _setpoint_sender(port):
    """Return a MAVLink peer on ``udpin:port`` (the role of the bridge), and its reader."""
    conn = open_connection(f'udpin:127.0.0.1:{port}', 115200, 255, 190)
    return conn, PacketReader(conn)


def test_px4_offboard_loss_ends_in_loiter_holding_position(free_udp_port):
    port = free_udp_port()
    peer, reader = _setpoint_sender(port)
    f = Flight(port, 'px4', estimate=NO_DRIFT, push_n=(0.3, 0.0, 0.0))
    model = f.ap.thrust_model
    hover_u = model.to_normalized(PLANT_MASS_KG * GRAVITY_MPS2)[0]
    q_ned = quat_enu_flu_to_ned_frd(rot_to_quat(rot_z(0.3)))
    try:
        heard = False
        f.ap.armed = True
        for i in range(300):                # 3 s of level hover setpoints at 100 Hz
            heard = heard or any(m.get_type() == 'HEARTBEAT' for m in reader.read(bool))
            if heard:
                peer.mav.set_attitude_target_send(i, 1, 1, ATTITUDE_THRUST_TYPE_MASK,
                                                  [float(c) for c in q_ned], 0.0, 0.0, 0.0,
                                                  hover_u)
            time.sleep(0.0002)              # let the datagram through the loopback
            f.step()
            if i == 150:
                assert f.ap.stream_duration_s(f.plant.t_s) > 1.0
                f.ap.set_mode('OFFBOARD', f.plant.t_s)
        assert f.ap.offboard and f.ap.setpoint() is not None and f.ap.hold_kind is None
        assert f.ap.counters.setpoints > 100
        # The stream stops: level hover for the loss timeout, then AUTO.LOITER holds.
        f.fly(0.5 + 2 * STEP_S)
        assert f.ap.mode == 'AUTO.LOITER' and f.ap.counters.offboard_losses == 1
        assert f.ap.hold_kind == 'position'
        f.log.clear()
        f.fly(30.0)
        err = f.errors()
        assert np.max(np.linalg.norm(err, axis=1)) < 0.5
        assert np.max(np.linalg.norm(f.errors(t_from_s=f.plant.t_s - 5.0), axis=1)) < 0.1
    finally:
        f.close()
        peer.close()


def test_arming_in_posctl_captures_the_estimate(flight):
    f = flight()
    f.fly(0.5)
    assert f.ap.hold_kind is None                 # disarmed: nothing is held
    assert f.ap.actuation(f.plant.state.R)[0] == 0.0
    f.ap.armed = True
    f.fly(0.01)
    est = f.ap.estimate_position_w
    np.testing.assert_allclose(f.ap.hold_setpoint_w, est, atol=0.01)
    assert f.ap.hold_kind == 'position' and f.ap.counters.holds_engaged == 1
    np.testing.assert_allclose(est, f.plant.state.p_w, atol=0.2)


def test_without_the_truth_the_hold_modes_level_at_hover(free_udp_port):
    ap = SimAutopilot(f'udpout:127.0.0.1:{free_udp_port()}', 'px4',
                      ThrustModel(mass_kg=MODEL_MASS_KG))
    try:
        ap.armed = True
        ap.set_mode('AUTO.LOITER', 0.0)
        ap.poll(0.0, np.eye(3), np.zeros(3))
        thrust_n, q = ap.actuation(np.eye(3))
        assert thrust_n == pytest.approx(MODEL_MASS_KG * GRAVITY_MPS2)
        np.testing.assert_allclose(q, [1.0, 0.0, 0.0, 0.0])
        assert ap.hold_kind is None and ap.estimate_position_w is None
    finally:
        ap.close()


# ------------------------------------------------------------------------------- estimate
def _errors(seed, times_s, config=None):
    est = HoldEstimator(config, seed)
    return np.array([est.update(t, np.zeros(3), np.zeros(3))[0] for t in times_s])


def test_estimate_is_reproducible_per_seed_and_independent_of_the_call_rate():
    fast = np.arange(0.0, 20.0, 0.01)
    a, b, c = _errors(5, fast), _errors(5, fast), _errors(6, fast)
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 0.01
    slow = fast[::7]                              # asked less often: the same error process
    np.testing.assert_array_equal(_errors(5, slow), a[::7])


def test_estimate_statistics_match_the_configuration():
    cfg = EstimateConfig(position_noise_m=0.04, velocity_noise_mps=0.02,
                         drift_xy_m_per_sqrt_s=0.02, drift_z_m_per_sqrt_s=0.0)
    noise = _errors(1, np.arange(0.0, 200.0, 0.1), EstimateConfig(
        position_noise_m=0.04, drift_xy_m_per_sqrt_s=0.0, drift_z_m_per_sqrt_s=0.0))
    np.testing.assert_allclose(noise.std(axis=0), 0.04, rtol=0.1)
    drifts = []
    for seed in range(200):
        est = HoldEstimator(cfg, seed)
        est.update(0.0, np.zeros(3), np.zeros(3))
        _, v = est.update(60.0, np.zeros(3), np.ones(3))
        drifts.append(est.drift_w)
        assert np.all(np.abs(v - 1.0) < 0.02 * 6)
    drifts = np.array(drifts)
    np.testing.assert_allclose(drifts[:, :2].std(axis=0), 0.02 * math.sqrt(60.0), rtol=0.15)
    np.testing.assert_array_equal(drifts[:, 2], 0.0)


def test_flights_are_reproducible_per_seed(flight):
    logs = []
    for seed in (2, 2, 4):
        f = flight(seed=seed, push_n=(0.3, 0.0, 0.0))
        f.hand_over('AUTO.LOITER')
        f.fly(5.0)
        logs.append(np.array([p for _, p, _, _ in f.log]))
    np.testing.assert_array_equal(logs[0], logs[1])
    assert np.max(np.abs(logs[0] - logs[2])) > 1e-3


# ---------------------------------------------------------------------------- validation
@pytest.mark.parametrize('cls,kwargs,field', [
    (EstimateConfig, dict(position_noise_m=-0.1), 'position_noise_m'),
    (EstimateConfig, dict(drift_xy_m_per_sqrt_s=1.0), 'drift_xy_m_per_sqrt_s'),
    (EstimateConfig, dict(update_rate_hz=float('nan')), 'update_rate_hz'),
    (HoldConfig, dict(omega_xy_rad_s=0.0), 'omega_xy_rad_s'),
    (HoldConfig, dict(max_tilt_rad=1.2), 'max_tilt_rad'),
    (HoldConfig, dict(land_speed_mps='fast'), 'land_speed_mps'),
])
def test_settings_are_validated(cls, kwargs, field):
    with pytest.raises(HoldConfigError, match=field):
        cls(**kwargs)


def test_hold_arguments_are_validated(free_udp_port):
    with pytest.raises(HoldConfigError, match='max_thrust_n'):
        PositionHold(HoldConfig(), mass_kg=2.0, max_thrust_n=10.0)
    with pytest.raises(HoldConfigError, match='kind'):
        PositionHold().engage('orbit', np.zeros(3), 0.0)
    with pytest.raises(RuntimeError, match='not engaged'):
        PositionHold().command(0.01, np.zeros(3), np.zeros(3))
    with pytest.raises(AutopilotConfigError, match='seed'):
        SimAutopilot(f'udpout:127.0.0.1:{free_udp_port()}', seed=-1)


def test_sim_node_parameters_come_from_the_estimate_settings(repo_root):
    doc = yaml.safe_load((repo_root / 'config/sim.yaml').read_text())
    values = doc['/**/sim']['ros__parameters']
    for name in ('position_noise_m', 'velocity_noise_mps', 'drift_xy_m_per_sqrt_s',
                 'drift_z_m_per_sqrt_s'):
        default, _, bounds, _ = SIM_PARAMETERS[f'hold_{name}']
        assert default == getattr(EstimateConfig(), name) == values[f'hold_{name}']
        assert bounds == spec_of(EstimateConfig, name).bounds
    assert SIM_PARAMETERS['hold_seed'][0] == values['hold_seed'] == -1
