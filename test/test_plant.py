"""Tests of the simulator plant (uam_sim.world.plant) and its disturbances (world.disturbances)."""

import math

import numpy as np
import pytest
from uam_common.geometry import GRAVITY_MPS2, rot_to_quat, rot_x, rot_y, rot_z
from uam_sim.world.disturbances import Disturbance, DisturbanceError, GustConfig
from uam_sim.world.plant import Plant, PlantConfig, PlantConfigError, SurfaceConfig

LEVEL_Q = np.array([1.0, 0.0, 0.0, 0.0])


def _free_space_config(**kw) -> PlantConfig:
    """Return a plant config whose surface is far below, so no contact happens."""
    surface = SurfaceConfig(point_w=(0.0, 0.0, -100.0))
    return PlantConfig(surface=surface, **kw)


def test_hover_equilibrium_stays_put():
    cfg = _free_space_config()
    plant = Plant(cfg, [0.3, -0.2, 2.0], np.eye(3))
    plant.command(cfg.mass_kg * GRAVITY_MPS2, LEVEL_Q)
    for _ in range(250):
        plant.advance(0.02)
    s = plant.state
    assert s.t_s == pytest.approx(5.0)
    np.testing.assert_allclose(s.p_w, [0.3, -0.2, 2.0], atol=1e-9)
    np.testing.assert_allclose(s.v_w, 0.0, atol=1e-9)
    assert not s.in_contact


def test_free_fall_conserves_energy():
    cfg = _free_space_config()
    plant = Plant(cfg, [0.0, 0.0, 10.0], np.eye(3))
    plant.command(0.0, LEVEL_Q)
    e0 = cfg.mass_kg * GRAVITY_MPS2 * 10.0
    plant.advance(1.0)
    s = plant.state
    e1 = cfg.mass_kg * GRAVITY_MPS2 * s.p_w[2] + 0.5 * cfg.mass_kg * float(s.v_w @ s.v_w)
    # Semi-implicit Euler: the energy error is O(dt); 1 s at 500 Hz -> < 0.1 %.
    assert abs(e1 - e0) / e0 < 1e-3
    assert s.v_w[2] == pytest.approx(-GRAVITY_MPS2, rel=1e-9)
    assert s.p_w[2] == pytest.approx(10.0 - 0.5 * GRAVITY_MPS2, abs=0.02)


def test_thrust_clamp_honoured():
    cfg = _free_space_config(max_thrust_n=20.0)
    plant = Plant(cfg, [0.0, 0.0, 0.0], np.eye(3))
    plant.command(1000.0, LEVEL_Q)
    assert plant.thrust_clamped
    plant.advance(0.5)
    assert plant.state.thrust_n == 20.0
    assert plant.state.v_w[2] == pytest.approx(0.5 * (20.0 / cfg.mass_kg - GRAVITY_MPS2))
    plant.command(-5.0, LEVEL_Q)
    assert plant.thrust_clamped and plant.state.thrust_n == 0.0


@pytest.mark.parametrize('yaw', [0.0, 1.0, -2.5])
def test_tilt_clamp_keeps_heading(yaw):
    cfg = _free_space_config(max_tilt_rad=0.3)
    plant = Plant(cfg, [0.0, 0.0, 0.0], rot_z(yaw))
    plant.command(cfg.mass_kg * GRAVITY_MPS2, rot_to_quat(rot_z(yaw) @ rot_y(1.0)))
    assert plant.tilt_clamped
    plant.advance(2.0)
    R = plant.state.R
    assert math.acos(R[2, 2]) == pytest.approx(0.3, abs=1e-6)
    heading = math.atan2(R[1, 0], R[0, 0])
    assert math.remainder(heading - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize('tau', [0.05, 0.08, 0.2])
def test_attitude_lag_is_first_order_with_tau(tau):
    cfg = _free_space_config(attitude_tau_s=tau)
    plant = Plant(cfg, [0.0, 0.0, 0.0], np.eye(3))
    step = 0.2
    plant.command(cfg.mass_kg * GRAVITY_MPS2, rot_to_quat(rot_x(step)))
    plant.advance(tau)
    roll = math.atan2(plant.state.R[2, 1], plant.state.R[2, 2])
    assert roll == pytest.approx(step * (1.0 - math.exp(-1.0)), rel=0.02)
    plant.advance(5 * tau)
    roll = math.atan2(plant.state.R[2, 1], plant.state.R[2, 2])
    assert roll == pytest.approx(step, rel=0.01)


def _contact_plant(extra_n: float, mu: float = 0.1, seed: int = 0) -> Plant:
    cfg = PlantConfig(surface=SurfaceConfig(friction_mu=mu))
    # Tip 0.35 m below the body: starts 1 cm above the blade at z = 0.
    plant = Plant(cfg, [0.0, 0.0, 0.36], np.eye(3), seed=seed)
    plant.command(cfg.mass_kg * GRAVITY_MPS2 - extra_n, LEVEL_Q)
    return plant


@pytest.mark.parametrize('push', [2.0, 5.0, 10.0])
def test_contact_settles_at_force_over_stiffness_and_sensor_reads_it(push):
    plant = _contact_plant(push)
    readings = []
    for i in range(250):
        plant.advance(0.02)
        if i >= 150:
            readings.append(plant.force_sensor())
    s = plant.state
    assert s.in_contact
    assert s.penetration_m == pytest.approx(push / 2000.0, rel=1e-3)
    np.testing.assert_allclose(s.f_e_w, [0.0, 0.0, push], atol=1e-6)
    np.testing.assert_allclose(plant.force_sensor(noisy=False), [0.0, 0.0, -push], atol=1e-6)
    r = np.array(readings)
    # The tool pushes the surface down: -z in the (FLU) sensor frame, plus bias, within noise.
    np.testing.assert_allclose(r.mean(axis=0), [0.02, 0.02, 0.02 - push], atol=0.02)
    assert 0.03 < r[:, 2].std() < 0.08
    noisy_w = plant.contact_force_w(noisy=True)
    np.testing.assert_allclose(noisy_w, [0.0, 0.0, push], atol=0.3)


def _compliant_plant(extra_n: float, k_t: float = 83.3, c_t: float = 2.0) -> Plant:
    cfg = PlantConfig(surface=SurfaceConfig(friction_mu=0.1), tool_stiffness_n_per_m=k_t,
                      tool_damping_ns_per_m=c_t)
    # the tip 1 mm above the blade: the arm catches the body before it bounces
    plant = Plant(cfg, [0.0, 0.0, 0.351], np.eye(3))
    plant.command(cfg.mass_kg * GRAVITY_MPS2 - extra_n, LEVEL_Q)
    return plant


@pytest.mark.parametrize('push', [0.5, 2.0])
@pytest.mark.parametrize('c_t', [15.0, 30.0])
def test_compliant_tool_is_in_series_with_the_surface(push, c_t):
    # (a damped arm: with the 1.5 kg body on 80 N/m, 15 N s/m is a damping ratio of 0.7)
    plant = _compliant_plant(push, c_t=c_t)
    for _ in range(500):               # 10 s: the body on the arm and board settles
        plant.advance(0.02)
    s = plant.state
    np.testing.assert_allclose(s.f_e_w, [0.0, 0.0, push], atol=1e-3)
    # the board takes push / k, the arm push / k_t: the body sits lower by push / k_eff
    assert s.penetration_m == pytest.approx(push / 2000.0, rel=1e-2)
    k_eff = 83.3 * 2000.0 / 2083.3
    assert s.p_w[2] == pytest.approx(0.35 - push / k_eff, abs=2e-5)


def test_compliant_tool_force_follows_the_body_at_its_stiffness():
    # a body oscillation of 2 mm at 0.5 Hz: the force swings by ~k_eff x 2 mm (80 N/m)
    plant = _compliant_plant(0.5, c_t=15.0)
    plant.advance(8.0)
    forces, heights = [], []
    for i in range(500):
        t = i * 0.02
        plant.command(1.5 * GRAVITY_MPS2 - 0.5 + 1.5 * 0.002 * (math.pi ** 2)
                      * math.sin(math.pi * t), LEVEL_Q)
        plant.advance(0.02)
        forces.append(plant.state.f_e_w[2])
        heights.append(plant.state.p_w[2])
    slope = np.polyfit(np.asarray(heights), np.asarray(forces), 1)[0]
    assert -slope == pytest.approx(83.3 * 2000.0 / 2083.3, rel=0.1)
    assert min(forces) > 0.0


def test_compliant_tool_leaves_the_surface_and_relaxes():
    plant = _compliant_plant(1.0, c_t=15.0)
    plant.advance(5.0)
    assert plant.state.in_contact
    plant.command(1.5 * GRAVITY_MPS2 + 15.0, LEVEL_Q)
    plant.advance(0.5)
    s = plant.state
    assert not s.in_contact
    np.testing.assert_allclose(s.f_e_w, 0.0)
    assert plant._delta < 1e-9                   # relaxed on its own spring and damper


@pytest.mark.parametrize('direction', [(1.0, 0.0), (0.0, -1.0), (-0.6, 0.8)])
def test_friction_opposes_sliding(direction):
    plant = _contact_plant(5.0, mu=0.3)
    plant.advance(1.0)
    # Tilt towards the sliding direction to push the tool along the surface.
    d = np.array([direction[0], direction[1], 0.0])
    tilt_axis = np.cross([0.0, 0.0, 1.0], d)
    angle = 0.3  # lateral thrust ~2.9 N > friction ~1.6 N: the tool slides
    q = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * tilt_axis])
    plant.command(1.5 * GRAVITY_MPS2 - 5.0, q)
    plant.advance(0.5)
    s = plant.state
    v_t = s.v_w[:2]
    assert float(v_t @ d[:2]) > 0.01
    f_t = s.f_e_w[:2]
    cos = float(f_t @ v_t) / (np.linalg.norm(f_t) * np.linalg.norm(v_t))
    assert cos < -0.999
    # Sliding: friction magnitude is mu times the normal force.
    assert np.linalg.norm(f_t) == pytest.approx(0.3 * s.f_e_w[2], rel=0.05)


def test_no_pulling_force_when_leaving_the_surface():
    plant = _contact_plant(5.0)
    plant.advance(1.0)
    assert plant.state.in_contact
    plant.command(1.5 * GRAVITY_MPS2 + 15.0, LEVEL_Q)
    forces = []
    for _ in range(100):
        plant.advance(0.002)
        forces.append(plant.state.f_e_w[2])
    # The damper would pull while the tip leaves: the force must stay pushing (>= 0).
    assert min(forces) >= 0.0
    assert not plant.state.in_contact
    assert forces[-1] == 0.0


def test_stiff_contact_impact_is_stable():
    cfg = PlantConfig(surface=SurfaceConfig(stiffness_n_per_m=20000.0, damping_ns_per_m=300.0))
    plant = Plant(cfg, [0.0, 0.0, 0.5], np.eye(3))
    plant.command(cfg.mass_kg * GRAVITY_MPS2 - 5.0, LEVEL_Q)
    for _ in range(200):
        plant.advance(0.02)
    s = plant.state
    assert np.all(np.isfinite(s.p_w))
    assert s.penetration_m == pytest.approx(5.0 / 20000.0, rel=1e-2)


def _trajectory(seed: int, kind: str = 'random'):
    cfg = PlantConfig()
    plant = Plant(cfg, [0.0, 0.0, 0.4], np.eye(3), seed=seed,
                  disturbance=Disturbance(kind, seed=seed))
    plant.command(cfg.mass_kg * GRAVITY_MPS2 - 3.0, LEVEL_Q)
    out = []
    for _ in range(100):
        plant.advance(0.02)
        out.append(np.concatenate([plant.state.p_w, plant.force_sensor()]))
    return np.array(out)


def test_same_seed_same_run_different_seed_different_noise():
    a, b, c = _trajectory(3), _trajectory(3), _trajectory(4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a[:, 3:], c[:, 3:])
    assert not np.allclose(a[:, :3], c[:, :3])


def test_sensor_noise_is_one_seeded_draw_per_advance():
    """The noise drawn in blocks is the sequence of one ``standard_normal(3)`` per advance."""
    cfg = _free_space_config(sensor_noise_n=0.2, sensor_bias_n=(0.0, 0.0, 0.0))
    plant = Plant(cfg, [0.0, 0.0, 1.0], np.eye(3), seed=4)
    rng = np.random.default_rng(np.random.SeedSequence(4))
    for _ in range(600):                       # across block boundaries
        expected = rng.standard_normal(3) * cfg.sensor_noise_n
        np.testing.assert_array_equal(plant.force_sensor(), expected)   # no contact, no bias
        plant.advance(1.0 / cfg.physics_rate_hz)


@pytest.mark.parametrize('kind, mean, std', [
    ('none', [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
    ('constant', [0.05, 0.05, 0.1], [0.0, 0.0, 0.0]),
    ('random', [0.0, 0.0, 0.0], [0.05, 0.05, 0.1]),
])
def test_disturbance_statistics(kind, mean, std):
    d = Disturbance(kind, seed=7)
    samples = np.array([d.at(k / 50.0) for k in range(20000)])
    np.testing.assert_allclose(samples.mean(axis=0), mean, atol=0.004)
    np.testing.assert_allclose(samples.std(axis=0), std, rtol=0.05, atol=1e-12)


def test_time_varying_disturbance():
    d = Disturbance('time_varying', seed=1)
    t = np.arange(20000) / 50.0
    s = np.array([d.at(x) for x in t])
    np.testing.assert_allclose(s[:, 0], 0.05 * np.sin(t), atol=1e-12)
    np.testing.assert_allclose(s[:, 1], 0.05 * np.cos(t), atol=1e-12)
    assert abs(s[:, 2].mean()) < 0.004
    assert s[:, 2].std() == pytest.approx(0.1, rel=0.05)


def test_random_draws_are_held_between_samples_and_order_independent():
    d1 = Disturbance('random', seed=5)
    d2 = Disturbance('random', seed=5)
    late = d2.at(3.71)
    # Held over the 20 ms sample: every physics substep sees the same value.
    held = [d1.at(0.04 + k * 0.002) for k in range(10)]
    assert all(np.array_equal(held[0], h) for h in held)
    assert not np.array_equal(d1.at(0.06), held[0])
    np.testing.assert_array_equal(d1.at(3.71), late)


def test_gust_mean_and_turbulence():
    gust = GustConfig(direction_w=(0.0, 2.0, 0.0), mean_n=0.4, variation=0.0,
                      turbulence_std_n=0.1, turbulence_tau_s=0.3, start_s=1.0, ramp_s=0.0)
    d = Disturbance('none', seed=2, gust=gust)
    np.testing.assert_array_equal(d.at(0.5), 0.0)
    s = np.array([d.at(1.0 + k / 50.0) for k in range(30000)])
    np.testing.assert_allclose(s.mean(axis=0), [0.0, 0.4, 0.0], atol=0.01)
    np.testing.assert_allclose(s.std(axis=0), 0.1, rtol=0.1)
    # Filtered: neighbouring samples are correlated as exp(-dt / tau).
    x = s[:, 0]
    rho = float(np.corrcoef(x[:-1], x[1:])[0, 1])
    assert rho == pytest.approx(math.exp(-0.02 / 0.3), abs=0.02)


@pytest.mark.parametrize('kwargs, field', [
    ({'mass_kg': 0.0}, 'mass_kg'),
    ({'attitude_tau_s': 0.01}, 'attitude_tau_s'),
    ({'physics_rate_hz': 100.0}, 'physics_rate_hz'),
    ({'sensor_noise_n': 0.01}, 'sensor_noise_n'),
    ({'max_thrust_n': 10.0}, 'max_thrust_n'),
    ({'tool_offset_b': (0.0, 0.0)}, 'tool_offset_b'),
    ({'R_c': np.diag([1.0, 1.0, -1.0])}, 'R_c'),
])
def test_plant_config_errors_name_the_field(kwargs, field):
    with pytest.raises(PlantConfigError, match=field):
        PlantConfig(**kwargs)


def test_surface_and_disturbance_errors_name_the_field():
    with pytest.raises(PlantConfigError, match='normal_w'):
        SurfaceConfig(normal_w=(0.0, 0.0, 0.0))
    with pytest.raises(PlantConfigError, match='friction_mu'):
        SurfaceConfig(friction_mu=-0.1)
    with pytest.raises(DisturbanceError, match='kind'):
        Disturbance('hurricane', seed=0)
    with pytest.raises(DisturbanceError, match='turbulence_tau_s'):
        GustConfig(turbulence_tau_s=0.0)


def test_bad_command_is_refused_and_previous_kept():
    cfg = _free_space_config()
    plant = Plant(cfg, [0.0, 0.0, 1.0], np.eye(3))
    plant.command(cfg.mass_kg * GRAVITY_MPS2, LEVEL_Q)
    with pytest.raises(ValueError, match='thrust_n'):
        plant.command(float('nan'), LEVEL_Q)
    with pytest.raises(ValueError):
        plant.command(10.0, [0.0, 0.0, 0.0, 0.0])
    plant.advance(1.0)
    np.testing.assert_allclose(plant.state.p_w, [0.0, 0.0, 1.0], atol=1e-9)


def test_closed_form_attitude_matches_the_substep_recursion():
    """Plant.advance's closed-form attitude loop equals the attitude_step recursion.

    The rotation-vector error keeps its axis and shrinks by 1 - frac per substep.
    """
    from uam_sim.world.attitude_loop import attitude_step
    cfg = PlantConfig(attitude_tau_s=0.08, max_tilt_rad=0.6)
    plant = Plant(cfg, np.array([0.0, 0.0, 5.0]), np.eye(3))
    q_cmd = rot_to_quat(rot_z(0.7) @ rot_y(-0.2) @ rot_x(0.3))
    plant.command(GRAVITY_MPS2 * cfg.mass_kg, q_cmd)
    q = tuple(rot_to_quat(np.eye(3)).tolist())
    frac = 1.0 - math.exp(-(1.0 / cfg.physics_rate_hz) / cfg.attitude_tau_s)
    for _ in range(7):
        step = attitude_step(q, tuple(np.asarray(q_cmd).tolist()), frac, cfg.attitude_tau_s)
        q, omega = step[0], np.array(step[2:])
    plant.advance(7 / cfg.physics_rate_hz)
    np.testing.assert_allclose(plant.attitude_q(), q, atol=1e-12)
    np.testing.assert_allclose(plant.state.omega_b, omega, atol=1e-9)
