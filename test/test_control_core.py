"""Closed-loop and unit tests of the control core on the plant (11) (DESIGN §4-§7)."""

import numpy as np
from plant11 import Delay, Plant11
import pytest
from uam_common.errors import ConfigError
from uam_common.geometry import E3, quat_to_rot, rot_zyx
from uam_common.thrust import thrust_vector_to_attitude, ThrustLimits
from uam_control.config import ControllerConfig, impedance_roots, MissionConfig
from uam_control.controller import (CONTACT, ControlInput, HOLD, HybridController, POSITIONING,
                                    RETREAT, SLIDING)
from uam_control.laws import (image_errors, impedance_accel, impedance_accel_printed,
                              ImpedanceFilter, positioning_accel, positioning_accel_printed,
                              thrust_vector)
from uam_control.observer import DisturbanceObserver, ObserverConfig
from uam_control.trajectory import Hold, RampSine, raster, rectangle

DT = 0.02
R_V_SIM = rot_zyx(-np.pi / 2, 0.0, np.pi)
R_V_EXP = rot_zyx(-np.pi / 2, 0.0, -np.pi / 2)


def _position_loop(law, r_v, steps=600, q0=(0.3, 0.0, 0.5), q_star=(0.0, 0.0, 0.5)):
    cfg = ControllerConfig(r_v=tuple(map(tuple, r_v)))
    plant = Plant11(r_v, cfg.mass_kg, np.array(q0, dtype=float))
    q_star = np.array(q_star)
    errs = []
    for _ in range(steps):
        err = image_errors(plant.q, plant.q_dot, q_star, np.zeros(3))
        a = law(err, np.zeros(3), cfg.k_c, cfg.gamma)
        f = thrust_vector(a, r_v, cfg.mass_kg, np.zeros(3), np.zeros(3))
        plant.advance(DT, f, np.zeros(3))
        errs.append(np.linalg.norm(plant.q - q_star))
    return np.array(errs)


@pytest.mark.parametrize('r_v', [R_V_SIM, R_V_EXP], ids=['blade', 'board'])
def test_corrected_positioning_converges_from_30cm(r_v):
    errs = _position_loop(positioning_accel, r_v)
    assert errs[-1] < 1e-4
    assert errs.max() < 0.31          # no overshoot beyond the start error


def test_printed_positioning_diverges():
    errs = _position_loop(positioning_accel_printed, R_V_SIM, steps=200)
    assert errs[-1] > 10 * errs[0]


def _contact_loop(impedance_law, h_star_z=5.0, steps=1500, q_star_z=0.35, delay=1,
                  d_w=np.zeros(3)):
    """Impedance on z_v, positioning on x_v, y_v, against a spring surface at 0.35 m."""
    cfg = ControllerConfig(h_star_n=(0.0, 0.0, h_star_z))
    lam, gam = cfg.Lambda, cfg.Gamma
    plant = Plant11(cfg.R_v, cfg.mass_kg, np.array([0.0, 0.0, 0.45]), z_surface_m=0.35)
    filt = ImpedanceFilter(gam, cfg.M)
    obs = DisturbanceObserver(ObserverConfig.from_controller(cfg))
    lag = Delay(delay)
    f = cfg.mass_kg * 9.81 * E3
    hist = []
    q_star = np.array([0.0, 0.0, q_star_z])
    for _ in range(steps):
        q, qd, fe = lag((plant.q.copy(), plant.q_dot.copy(), plant.contact_force_w()))
        d_hat = obs.update(DT, q, qd, f, fe)
        h = -cfg.R_v.T @ fe
        e_f = h - cfg.h_star
        err = image_errors(q, qd, q_star, np.zeros(3))
        sigma = filt.update(DT, e_f)
        a_imp = impedance_law(err, sigma, e_f, np.zeros(3), cfg.k_r, lam, gam, cfg.M)
        a_pos = positioning_accel(err, np.zeros(3), cfg.k_c, cfg.gamma)
        a = np.array([a_pos[0], a_pos[1], a_imp[2]])
        f = thrust_vector(a, cfg.R_v, cfg.mass_kg, fe, d_hat)
        plant.advance(DT, f, d_w)
        hist.append((plant.q.copy(), (-cfg.R_v.T @ plant.contact_force_w())[2]))
    return hist


def test_impedance_settles_force_to_h_star():
    hist = _contact_loop(impedance_accel, d_w=np.array([0.05, 0.05, 0.1]))
    forces = np.array([h for _, h in hist])
    assert np.all(np.abs(forces[-250:] - 5.0) < 0.1)     # last 5 s within 0.1 N
    assert forces.max() < 20.0                           # no violent impact


def test_pushing_harder_than_h_star_backs_off():
    """A smaller h* than the force being applied makes q_z grow (the UAM backs off)."""
    hist = _contact_loop(impedance_accel, steps=800)
    q_before = hist[-1][0][2]
    # continue from a settled 5 N contact with h* = 2 N: e_f > 0
    cfg = ControllerConfig(h_star_n=(0.0, 0.0, 2.0))
    lam, gam = cfg.Lambda, cfg.Gamma
    plant = Plant11(cfg.R_v, cfg.mass_kg, hist[-1][0].copy(), z_surface_m=0.35)
    filt = ImpedanceFilter(gam, cfg.M)
    q_star = np.array([0.0, 0.0, 0.35])
    zs = []
    for _ in range(500):
        fe = plant.contact_force_w()
        e_f = -cfg.R_v.T @ fe - cfg.h_star
        err = image_errors(plant.q, plant.q_dot, q_star, np.zeros(3))
        a = impedance_accel(err, filt.update(DT, e_f), e_f, np.zeros(3), cfg.k_r, lam, gam,
                            cfg.M)
        a[:2] = positioning_accel(err, np.zeros(3), cfg.k_c, cfg.gamma)[:2]
        plant.advance(DT, thrust_vector(a, cfg.R_v, cfg.mass_kg, fe, np.zeros(3)), np.zeros(3))
        zs.append((plant.q[2], (-cfg.R_v.T @ plant.contact_force_w())[2]))
    assert zs[-1][0] > q_before                  # q_z grew
    assert abs(zs[-1][1] - 2.0) < 0.1            # and the force followed the new h*


def test_printed_impedance_diverges():
    hist = _contact_loop(impedance_accel_printed, steps=1500)
    forces = np.array([h for _, h in hist])
    qz = np.array([q[2] for q, _ in hist])
    # The printed signs turn the force error into positive feedback: the UAM bounces off
    # the surface with metre-scale excursions and impacts far above h*, and never settles.
    assert np.mean(np.abs(forces[-250:] - 5.0)) > 2.0
    assert np.abs(qz - 0.35).max() > 1.0
    assert forces.max() > 4 * 5.0


def _observer_run(d_of_t, steps=1500):
    cfg = ControllerConfig()
    obs = DisturbanceObserver(ObserverConfig.from_controller(cfg))
    plant = Plant11(cfg.R_v, cfg.mass_kg, np.array([0.1, 0.0, 0.5]))
    out = []
    for k in range(steps):
        t = k * DT
        err = image_errors(plant.q, plant.q_dot, np.array([0.0, 0.0, 0.5]), np.zeros(3))
        a = positioning_accel(err, np.zeros(3), cfg.k_c, cfg.gamma)
        f = thrust_vector(a, cfg.R_v, cfg.mass_kg, np.zeros(3), obs.d_hat)
        d = d_of_t(t)
        plant.advance(DT, f, d)
        d_hat = obs.update(DT, plant.q, plant.q_dot, f, np.zeros(3))
        out.append((t, d, d_hat))
    return out


def test_observer_recovers_constant_disturbance():
    d = np.array([0.05, 0.05, 0.1])
    out = _observer_run(lambda t: d)
    np.testing.assert_allclose(out[-1][2], d, atol=1e-3)


def test_observer_tracks_sine_with_bounded_error():
    out = _observer_run(lambda t: np.array([0.05 * np.sin(t), 0.05 * np.cos(t), 0.0]))
    errs = np.array([np.abs(dh - d) for t, d, dh in out if t > 10.0])
    assert errs.max() < 0.03          # bounded lag: well below the 0.05 N amplitude
    assert errs.mean() > 1e-5         # it is a lagging estimate, not a copy of the truth


def test_full_mission_mode_sequence_and_bounds():
    cfg = ControllerConfig()
    ctl = HybridController(cfg, MissionConfig(), RampSine(duration_s=12.0))
    obs = DisturbanceObserver(ObserverConfig.from_controller(cfg))
    plant = Plant11(cfg.R_v, cfg.mass_kg, np.array([0.2, -0.2, 0.7]), z_surface_m=0.35)
    lag = Delay(1)
    f = cfg.mass_kg * 9.81 * E3
    ctl.start()
    slide = []
    for k in range(int(30 / DT)):
        t = k * DT
        q, qd, fe = lag((plant.q.copy(), plant.q_dot.copy(), plant.contact_force_w()))
        d_hat = obs.update(DT, q, qd, f, fe)
        out = ctl.step(ControlInput(t, q, qd, fe, d_hat))
        f = out.f_w if out.f_w is not None else f
        plant.advance(DT, f, np.array([0.05 * np.sin(t), 0.05 * np.cos(t), 0.0]))
        if out.mode == SLIDING:
            slide.append((out.e, out.e_f))
    modes = [m for _, m, _ in ctl.log.entries]
    assert modes[:5] == [POSITIONING, CONTACT, SLIDING, RETREAT, 'DONE']
    e = np.array([x[0] for x in slide[100:]])
    ef = np.array([x[1][2] for x in slide[100:]])
    assert np.sqrt(np.mean(e[:, :2] ** 2, axis=0)).max() < 0.012   # qx, qy RMSE < 1.2 cm
    assert np.sqrt(np.mean(ef ** 2)) < 0.2


def test_tag_loss_goes_to_hold_and_recovers():
    cfg = ControllerConfig()
    mis = MissionConfig(t_lost_s=0.3)
    ctl = HybridController(cfg, mis, Hold((0.0, 0.0, 0.35), 5.0))
    ctl.start()
    q = np.array([-0.1, 0.0, 0.5])
    for k in range(10):
        ctl.step(ControlInput(k * DT, q, np.zeros(3), np.zeros(3), np.zeros(3)))
    assert ctl.mode == POSITIONING
    for k in range(10, 40):
        out = ctl.step(ControlInput(k * DT, None, None, np.zeros(3), np.zeros(3)))
        assert out.f_w is not None and np.all(np.isfinite(out.f_w))
    assert ctl.mode == HOLD
    for k in range(40, 200):
        ctl.step(ControlInput(k * DT, q, np.zeros(3), np.zeros(3), np.zeros(3)))
    assert ctl.mode in (POSITIONING, CONTACT)
    reasons = [r for _, _, r in ctl.log.entries]
    assert any('tag lost' in r for r in reasons) and any('resuming' in r for r in reasons)


def test_force_abort_and_stale_inputs():
    cfg = ControllerConfig()
    ctl = HybridController(cfg, MissionConfig(f_abort_n=20.0), Hold((0.0, 0.0, 0.35)))
    ctl.start()
    push = -cfg.R_v @ np.array([0.0, 0.0, 25.0])
    spike = ControlInput(0.0, np.zeros(3), np.zeros(3), push, np.zeros(3))
    ctl.step(spike)                       # a single-sample impact spike is not an overload
    assert ctl.mode == POSITIONING
    # a sustained 25 N is (within 0.1 s; a push the thrust cannot hold then also leaves the
    # safety envelope, a later reaction that test_failsafe.py covers)
    for k in range(1, 8):
        ctl.step(ControlInput(k * DT, np.zeros(3), np.zeros(3), push, np.zeros(3)))
    assert ctl.mode == RETREAT
    assert 'f_abort' in ctl.log.entries[-1][2]
    ctl2 = HybridController(cfg, MissionConfig(), Hold((0.0, 0.0, 0.35)))
    ctl2.start()
    ctl2.step(ControlInput(0.0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3),
                           attitude_age_s=1.0))
    assert ctl2.mode == HOLD


def test_impedance_roots_match_tables():
    np.testing.assert_allclose(impedance_roots(10, 30, 3), (2.896, 0.104), atol=1e-3)
    np.testing.assert_allclose(impedance_roots(5, 6, 1), (1.0, 0.2), atol=1e-9)


@pytest.mark.parametrize('kwargs, field', [
    ({'mass_kg': 0.0}, 'mass_kg'),
    ({'mass_kg': -1.0}, 'mass_kg'),
    ({'M': 1.0, 'C': 1.0, 'K': 1.0}, 'complex Lambda'),
    ({'K': -1.0}, 'K'),
    ({'k_c': float('nan')}, 'k_c'),
    ({'gamma': float('inf')}, 'gamma'),
    ({'r_v': ((1.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 1.0))}, 'r_v'),
    ({'r_v': ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0))}, 'r_v'),
    ({'h_star_n': (0.0, float('nan'), 5.0)}, r'h_star_n\[1\]'),
])
def test_invalid_settings_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        ControllerConfig(**kwargs)


def test_from_mapping_refuses_unknown_keys_and_reads_angles():
    angles = [-np.pi / 2, 0.0, -np.pi / 2]
    cfg = ControllerConfig.from_mapping({'mass_kg': 3.0, 'r_v_zyx_rad': angles,
                                         'lambda': 2.0, 'f_max_n': 60.0})
    np.testing.assert_allclose(cfg.R_v @ E3, [1.0, 0.0, 0.0], atol=1e-12)
    with pytest.raises(ConfigError, match='k_typo'):
        ControllerConfig.from_mapping({'k_typo': 1.0})
    with pytest.raises(ConfigError, match='k_s'):
        ObserverConfig(mass_kg=1.0, r_v=R_V_SIM, k_s=-1.0)


def test_mission_and_thrust_validation():
    with pytest.raises(ConfigError, match='f_abort_n'):
        MissionConfig(f_abort_n=0.5, f_detect_n=1.0)
    with pytest.raises(ConfigError, match='max_tilt_rad'):
        ThrustLimits(max_tilt_rad=2.0)
    with pytest.raises(ConfigError, match='f_max_n'):
        ControllerConfig(thrust=ThrustLimits(f_max_n=5.0))


def test_thrust_vector_to_attitude():
    lim = ThrustLimits(f_min_n=1.0, f_max_n=30.0, max_tilt_rad=0.5)
    sp = thrust_vector_to_attitude(np.array([0.0, 0.0, 14.7]), np.pi / 2, lim)
    r = quat_to_rot(sp.q_wxyz)
    np.testing.assert_allclose(r[:, 2], E3, atol=1e-12)
    np.testing.assert_allclose(r[:, 0], [0.0, 1.0, 0.0], atol=1e-12)   # yaw 90 deg: x north
    assert sp.thrust_n == pytest.approx(14.7) and not sp.tilt_clamped
    sp = thrust_vector_to_attitude(np.array([10.0, 0.0, 10.0]), 0.0, lim)
    assert sp.tilt_clamped
    assert np.arccos(quat_to_rot(sp.q_wxyz)[2, 2]) == pytest.approx(0.5)
    sp = thrust_vector_to_attitude(np.array([0.0, 0.0, 100.0]), 0.0, lim)
    assert sp.thrust_n == 30.0 and sp.thrust_clamped
    sp = thrust_vector_to_attitude(np.array([np.nan, 0.0, 1.0]), 0.0, lim)
    assert sp.thrust_n == 1.0 and sp.thrust_clamped


def test_trajectories_derivatives_are_consistent():
    for traj in (RampSine(), rectangle((0.0, 0.0), 0.2, 0.1, 0.35, 3.0),
                 raster((0.0, 0.0), 0.2, 0.1, 3, 0.35, 2.0)):
        ts = np.arange(0.1, traj.duration_s - 0.1, 0.001)
        qs = np.array([traj.sample(t)[0] for t in ts])
        qds = np.array([traj.sample(t)[1] for t in ts])
        qdds = np.array([traj.sample(t)[2] for t in ts])
        np.testing.assert_allclose(np.gradient(qs, ts, axis=0)[5:-5], qds[5:-5], atol=2e-3)
        np.testing.assert_allclose(np.gradient(qds, ts, axis=0)[5:-5], qdds[5:-5], atol=2e-2)
    q, qd, qdd = RampSine().sample(100.0)
    np.testing.assert_allclose(q[0], 0.05 * 12.0 - 0.1)
    assert not qd.any() and not qdd.any()


def test_retune_keeps_the_state_and_refuses_structural_changes():
    import dataclasses
    ctl = HybridController(ControllerConfig(), MissionConfig(), Hold((0.0, 0.0, 0.35)))
    ctl.start()
    ctl.step(ControlInput(0.0, np.array([0.0, 0.0, 0.5]), np.zeros(3), np.zeros(3),
                          np.zeros(3)))
    ctl.filter.sigma = np.array([0.0, 0.0, 0.3])
    mode, since = ctl.mode, ctl._t.mode_since
    ctl.retune(dataclasses.replace(ControllerConfig(), k_c=2.5, M=5.0, C=6.0, K=1.0))
    assert ctl.config.k_c == 2.5 and (ctl.Lambda_, ctl.Gamma_) == pytest.approx((1.0, 0.2))
    assert ctl.filter.gamma_imp == pytest.approx(0.2) and ctl.filter.m_imp == 5.0
    np.testing.assert_allclose(ctl.filter.sigma, [0.0, 0.0, 0.3])        # bumpless
    assert (ctl.mode, ctl._t.mode_since) == (mode, since)
    with pytest.raises(ConfigError, match='structural'):
        ctl.retune(dataclasses.replace(ControllerConfig(), mass_kg=2.0))

    cfg = ObserverConfig(mass_kg=1.5, r_v=ControllerConfig().r_v)
    obs = DisturbanceObserver(cfg)
    f = np.array([0.2, 0.0, 1.5 * 9.81])
    for _ in range(50):
        obs.update(DT, np.zeros(3), np.zeros(3), f, np.zeros(3))
    s_hat, d_o = obs.s_hat.copy(), obs.d_o.copy()
    obs.retune(dataclasses.replace(cfg, k_s=4.0, k_d=1.0))
    np.testing.assert_allclose(obs.s_hat, s_hat)
    np.testing.assert_allclose(obs.d_o, d_o)
    fresh = DisturbanceObserver(dataclasses.replace(cfg, k_s=4.0, k_d=1.0))
    fresh.s_hat, fresh.d_o = s_hat.copy(), d_o.copy()
    np.testing.assert_allclose(obs.update(DT, np.zeros(3), np.zeros(3), f, np.zeros(3)),
                               fresh.update(DT, np.zeros(3), np.zeros(3), f, np.zeros(3)))
