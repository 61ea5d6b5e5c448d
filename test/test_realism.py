"""The simulator's realism terms act (uam_sim.world.realism, DESIGN §11).

And the one regression flight of Table II's time-varying row (README, "Paper tables").
"""

import dataclasses
import math

import numpy as np
import pytest
from uam_common.geometry import GRAVITY_MPS2, quat_to_rot, rot_to_quat
from uam_common.thrust_model import ThrustModel
from uam_sim.eval.bag_eval import series_from_arrays
from uam_sim.eval.metrics import compute_metrics
from uam_sim.eval.runner import run_closed_loop, RunOptions
from uam_sim.world.disturbances import Disturbance
from uam_sim.world.plant import Plant, PlantConfig, SurfaceConfig
from uam_sim.world.realism import Airframe, RealismConfig, true_plant_config
from uam_sim.world.scenario import load_scenario

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def _free(**kw) -> PlantConfig:
    # a surface far below: free flight
    return PlantConfig(surface=SurfaceConfig(point_w=(0.0, 0.0, -100.0)), **kw)


def test_ideal_switches_every_term_off():
    assert RealismConfig.ideal().is_ideal and not RealismConfig().is_ideal
    model = PlantConfig()
    real = true_plant_config(model, RealismConfig.ideal(), seed=3)
    assert real.mass_kg == model.mass_kg and np.allclose(real.R_c, model.R_c)
    air = Airframe(RealismConfig.ideal(), ThrustModel(mass_kg=1.5), seed=3)
    for f in (2.0, 14.715, 25.0):
        assert air.thrust_from_model(f) == pytest.approx(f)
    np.testing.assert_allclose(air.attitude_target(LEVEL), LEVEL)


def test_model_error_mass_and_thrust_curve():
    r = RealismConfig()
    real = true_plant_config(PlantConfig(mass_kg=1.5), r, seed=0)
    assert real.mass_kg == pytest.approx(1.5 * 1.08)
    air = Airframe(r, ThrustModel(mass_kg=1.5, hover_thrust=0.5, model='linear'), seed=0)
    # at the configured hover command the vehicle makes 5 % less than the model's weight
    assert air.thrust_from_normalized(0.5) == pytest.approx(0.95 * 1.5 * GRAVITY_MPS2)
    # quadratic in the command: twice the command, four times the thrust
    assert air.thrust_from_normalized(1.0) == pytest.approx(4 * air.thrust_from_normalized(0.5))


def test_thrust_lag_and_rotor_drag_act():
    lagged = Plant(_free(thrust_lag_s=0.03), [0.0, 0.0, 0.0], np.eye(3))
    w = lagged.config.mass_kg * GRAVITY_MPS2
    lagged.command(2.0 * w, LEVEL)
    lagged.advance(0.03)                                # one time constant
    assert lagged.state.thrust_n == pytest.approx(w + w * (1 - math.exp(-1)), rel=0.02)
    drag = Plant(_free(rotor_drag_nspm=0.5), [0.0, 0.0, 0.0], np.eye(3))
    drag._v = np.array([1.0, 0.0, 0.0])                 # moving sideways, level
    drag.command(drag.config.mass_kg * GRAVITY_MPS2, LEVEL)
    drag.advance(1.0)
    v = drag.state.v_w
    assert v[0] == pytest.approx(math.exp(-0.5 / drag.config.mass_kg), rel=0.01)
    assert abs(v[2]) < 1e-9                             # along b3: no drag


def test_attitude_estimate_bias_noise_and_delay():
    r = RealismConfig(attitude_noise_deg=0.0)
    air = Airframe(r, ThrustModel(mass_kg=1.5), seed=4)
    plant = Plant(_free(), [0.0, 0.0, 0.0], np.eye(3))
    plant.command(plant.config.mass_kg * GRAVITY_MPS2, LEVEL)
    plant.advance(0.1)
    est = air.attitude_estimate(plant, plant.t_s)
    tilt = math.degrees(math.acos(min(1.0, est[2, 2])))
    assert tilt == pytest.approx(0.5, abs=1e-6)         # the bias, about a horizontal axis
    # the autopilot flies its estimate: a level setpoint leaves the true body tilted
    true_target = air.attitude_target(LEVEL)
    est_of_target = air.r_bias @ quat_to_rot(np.asarray(true_target))
    np.testing.assert_allclose(est_of_target, np.eye(3), atol=1e-12)
    # late: a yaw step shows up in the estimate attitude_delay_s after it happened
    noisy = Airframe(RealismConfig(attitude_bias_deg=0.0), ThrustModel(mass_kg=1.5), seed=1)
    errs = [noisy.attitude_estimate(plant, plant.t_s) for _ in range(400)]
    ang = [math.degrees(math.acos(min(1.0, (np.trace(e) - 1) / 2))) for e in errs]
    # 0.2 deg per axis: the rotation angle's RMS is 0.2 sqrt(3)
    assert np.sqrt(np.mean(np.square(ang))) == pytest.approx(0.2 * math.sqrt(3), rel=0.1)


def test_attitude_estimate_is_late():
    air = Airframe(RealismConfig(attitude_bias_deg=0.0, attitude_noise_deg=0.0),
                   ThrustModel(mass_kg=1.5), seed=0)
    plant = Plant(_free(attitude_tau_s=0.05), [0.0, 0.0, 0.0], np.eye(3))
    tilt_q = rot_to_quat(np.array([[1, 0, 0], [0, math.cos(0.3), -math.sin(0.3)],
                                   [0, math.sin(0.3), math.cos(0.3)]]))
    plant.command(plant.config.mass_kg * GRAVITY_MPS2, tilt_q)
    plant.advance(0.05)
    late = air.attitude_estimate(plant, plant.t_s)
    np.testing.assert_allclose(late, plant.attitude_at(plant.t_s - 0.005), atol=1e-12)
    assert not np.allclose(late, plant.attitude_matrix(), atol=1e-4)
    assert air.camera_stamp(1.0) == pytest.approx(1.003)


def test_normal_sensor_reports_no_tangential_force():
    # sliding along x on the surface z = 0 with friction: the tool pushes down and drags
    for axes, tangential in (('xyz', True), ('normal', False)):
        cfg = PlantConfig(sensor_axes=axes, sensor_noise_n=0.05, sensor_bias_n=(0.0, 0.0, 0.0),
                          surface=SurfaceConfig(friction_mu=0.3))
        plant = Plant(cfg, [0.0, 0.0, 0.349], np.eye(3), seed=1)
        plant._v = np.array([0.1, 0.0, 0.0])
        plant.command(plant.config.mass_kg * GRAVITY_MPS2 - 3.0, LEVEL)
        plant.advance(0.02)
        assert plant.state.in_contact
        h = plant.force_sensor()
        assert h[2] < -1.0                               # the normal: along the tool (-z_b)
        if tangential:
            assert abs(h[0]) > 0.05                      # friction measured
        else:
            assert h[0] == 0.0 and h[1] == 0.0           # a single axis along the tool


def test_force_bias_drift_and_saturation():
    cfg = PlantConfig(sensor_bias_drift_n_per_sqrt_s=0.05, sensor_saturation_n=0.5,
                      sensor_bias_n=(0.0, 0.0, 0.0), surface=SurfaceConfig(
                          point_w=(0.0, 0.0, -100.0)))
    plant = Plant(cfg, [0.0, 0.0, 0.0], np.eye(3), seed=2)
    for _ in range(100):
        plant.advance(0.1)
    # 10 s of a 0.05 N/sqrt(s) walk per axis: about 0.16 N
    assert 0.02 < np.linalg.norm(plant._bias) < 0.6
    plant._bias = np.array([3.0, -3.0, 0.0])
    np.testing.assert_array_less(np.abs(plant.force_sensor()), 0.5 + 1e-12)


def test_random_disturbance_is_band_limited_white_is_not():
    rate = 50.0
    t = np.arange(0.0, 2000.0, 1.0 / rate)
    for kind, corr_1s in (('random', math.exp(-1.0)), ('white', 0.0)):
        d = np.array(Disturbance(kind, seed=3, sample_rate_hz=rate).at_xyz_many(t))
        np.testing.assert_allclose(d.std(axis=0), [0.05, 0.05, 0.1], rtol=0.1)
        lag = int(rate)                                  # 1 s: the correlation time
        x = d[:, 2] - d[:, 2].mean()
        rho = float(np.mean(x[:-lag] * x[lag:]) / np.var(x))
        assert rho == pytest.approx(corr_1s, abs=0.08)


def test_task_a_has_table_iv_disturbance():
    scn = load_scenario('paper_experiment_a')
    assert scn.disturbance_kind == 'random' and scn.disturbance_std_n == (0.1, 0.1, 0.1)


def _positioning(realism: RealismConfig, method: str, disturbance: str = 'none'):
    scn = dataclasses.replace(load_scenario('paper_sim'), realism=realism)
    log = run_closed_loop(scn, RunOptions(method=method, ideal_features=True,
                                          disturbance=disturbance, duration_s=12.0))
    a = log.arrays()
    late = a['t_s'] > 8.0
    return a, late, scn


def test_every_method_starts_from_the_hover_and_only_the_observer_finds_the_rest():
    # 3 % mass error alone: the autopilot's hover shows it (-0.03 m g along Z_w), and every
    # method starts from it: the observer keeps it, no_observer holds it as a feed-forward
    heavy = dataclasses.replace(RealismConfig.ideal(), mass_error=0.03)
    dm_g = 0.03 * 1.5 * GRAVITY_MPS2                               # 0.44 N
    for method in ('proposed', 'no_observer'):
        a, late, scn = _positioning(heavy, method)
        assert a['d_hat_w'][0, 2] == pytest.approx(-dm_g, rel=0.02), method
        assert a['d_hat_w'][late, 2].mean() == pytest.approx(-dm_g, rel=0.15), method
        assert set(a['mode'][late]) <= {'CONTACT', 'SLIDING'}, method   # settled, went on
    # a force the hover did not show (the constant disturbance, [0.05, 0.05, 0.1] N) is left
    # to the observer: without it a steady error of the PD part of (26), beyond the
    # stand-off's 2 cm tolerance (d_z / (m k_c gamma) = 3 cm on z alone; 4.1 cm measured)
    d_z = 0.1
    a, late, scn = _positioning(heavy, 'proposed', 'constant')
    assert set(a['mode'][late]) <= {'CONTACT', 'SLIDING'}
    assert a['d_hat_w'][late, 2].mean() == pytest.approx(d_z - dm_g, abs=0.05)
    a, late, scn = _positioning(heavy, 'no_observer', 'constant')
    assert set(a['mode'][late]) == {'POSITIONING'}                  # never settles
    e_z = (a['q_true'][late, 2] - a['q_star'][late, 2]).mean()
    assert abs(e_z) > 0.02


# Seed 0 of Table II's time-varying row, rendered pixels, realism on, xyz sensor, steady
# window: the README's regression figures (benchmarks/paper_tables.py gives the 5-seed means).
REGRESSION_SEED0 = {'x_cm': 0.6041, 'y_cm': 0.4059, 'z_cm': 0.2334, 'qx_cm': 0.3909,
                    'qy_cm': 0.7361, 'fez_n': 0.2220}
TOLERANCE = 0.15            # relative, plus 0.02 absolute, either way: a change that degrades
#                             (or suspiciously improves) the row must say so here and in README


def test_table_ii_time_varying_seed0_regression():
    scn = load_scenario('paper_sim')
    log = run_closed_loop(scn, RunOptions(seed=0, disturbance='time_varying'))
    m = compute_metrics(series_from_arrays(log.arrays(), scn))
    for col, ref in REGRESSION_SEED0.items():
        assert abs(m[col]['rmse'] - ref) <= ref * TOLERANCE + 0.02, (col, m[col]['rmse'], ref)


def test_proposed_ff_models_friction_for_a_normal_sensor_and_is_proposed_for_xyz():
    from uam_control.friction import FrictionConfig, FrictionFeedforward
    from uam_common.geometry import rot_zyx
    r_v = rot_zyx(-math.pi / 2, 0.0, math.pi)         # paper_sim: z_v = -Z_w (the blade below)
    ff = FrictionFeedforward(FrictionConfig(mu0=0.1, sensor_axes='normal'), r_v)
    q_dot = np.array([0.05, 0.0, 0.0])                 # sliding along x_v = -Y_w
    tilt = np.array([0.0, math.sin(0.02), math.cos(0.02)])   # the tool axis, tilted
    f = ff.contact_force_w(5.0 * math.cos(0.02) * tilt, q_dot, True)
    # q_dot_x > 0 is the UAM moving +Y_w (v = -R_v q_dot): friction on it along -Y_w, and
    # the normal force 5 N back along the surface normal +Z_w
    np.testing.assert_allclose(f, [0.0, -0.5, 5.0], atol=1e-6)
    assert np.allclose(ff.contact_force_w(np.array([0.0, 0.0, 5.0]), q_dot, False),
                       [0.0, 0.0, 5.0])                # not sliding: no friction term
    xyz = FrictionFeedforward(FrictionConfig(sensor_axes='xyz'), r_v)
    f_meas = np.array([0.1, 0.4, 5.0])
    np.testing.assert_array_equal(xyz.contact_force_w(f_meas, q_dot, True), f_meas)
    # the adaptation: a residual against the motion raises mu_hat, below h_adapt it waits
    d_hat = np.array([0.0, -0.2, 0.0])                 # more push against the motion (-Y_w)
    mu0 = ff.mu_hat
    ff.force_w(5.0, q_dot, True, d_hat, dt_s=1.0)
    assert ff.mu_hat == pytest.approx(mu0 + 0.2 * 0.2 / 5.0)
    mu1 = ff.mu_hat
    ff.force_w(0.5, q_dot, True, d_hat, dt_s=1.0)
    assert ff.mu_hat == mu1
