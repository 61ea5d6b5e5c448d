"""Tests of scenario loading and validation (uam_sim.world.scenario) and the shipped scenarios."""

import copy

import numpy as np
import pytest
from uam_common.geometry import GRAVITY_MPS2, rot_zyx
from uam_perception.detector import TagDetector
from uam_sim.world.plant import Plant
from uam_sim.world.scenario import (describe_schema, load_scenario, resolve_scenario_path,
                                    scenario_from_dict, ScenarioError)
import yaml

NAMES = ('paper_sim', 'paper_experiment_a', 'paper_experiment_b')


def _raw(name: str) -> dict:
    with open(resolve_scenario_path(name), 'r', encoding='utf-8') as f:
        return yaml.safe_load(f)


@pytest.mark.parametrize('name', NAMES)
def test_shipped_scenarios_load(name):
    s = load_scenario(name)
    assert s.name == name
    assert s.physics_hz >= 500.0 and s.control_hz == 50.0 and s.camera_hz == 50.0
    assert s.camera_delay_frames == 1
    assert s.plant.surface.friction_mu >= 0.1 and s.plant.sensor_noise_n >= 0.1
    assert s.plant.attitude_tau_s >= 0.05
    # A level body at the nominal yaw sees along the virtual camera with the configured
    # mounting R_c (the model); the real camera is off by the realism's mounting error.
    np.testing.assert_allclose(np.asarray(s.plant.R_c), s.R_v, atol=1e-12)
    plant = s.make_plant()
    _, R_cam = plant.camera_pose_w()
    angle = np.degrees(np.arccos(np.clip((np.trace(s.R_v.T @ R_cam) - 1) / 2, -1, 1)))
    assert angle == pytest.approx(s.realism.camera_mount_error_deg, abs=1e-6)


def test_table_one_values():
    s = load_scenario('paper_sim')
    g = s.controller
    assert (g['M'], g['C'], g['K'], g['k_s'], g['lambda_'], g['k_d']) == (10, 30, 3, 2, 2, 3)
    assert (g['k_c'], g['gamma'], g['k_r']) == (1.5, 1.5, 2.0)
    assert g['h_star'] == (0.0, 0.0, 5.0)
    assert s.plant.mass_kg == 1.5 and s.camera.focal_px == 220.0
    np.testing.assert_allclose(s.R_v, rot_zyx(-np.pi / 2, 0.0, np.pi), atol=1e-12)
    np.testing.assert_allclose(s.R_v[:, 2], [0.0, 0.0, -1.0], atol=1e-12)
    tr = s.mission.trajectory
    assert tr.duration_s >= 10.0
    for t in (0.0, 1.3, 7.7):
        q, qd, qdd = tr.sample(t)
        np.testing.assert_allclose(q, [0.05 * t - 0.1, 0.1 * np.sin(t), 0.35], atol=1e-12)
        np.testing.assert_allclose(qd, [0.05, 0.1 * np.cos(t), 0.0], atol=1e-12)
        np.testing.assert_allclose(qdd, [0.0, -0.1 * np.sin(t), 0.0], atol=1e-12)


@pytest.mark.parametrize('name', ('paper_experiment_a', 'paper_experiment_b'))
def test_table_four_values(name):
    s = load_scenario(name)
    g = s.controller
    assert (g['M'], g['C'], g['K'], g['k_s'], g['lambda_'], g['k_d']) == (5, 6, 1, 1.2, 2, 2)
    assert (g['k_c'], g['gamma'], g['k_r']) == (1.5, 1.5, 1.0)
    assert g['h_star'] == (0.0, 0.0, 0.5)
    assert s.plant.mass_kg == 3.0 and s.camera.focal_px == 775.0
    np.testing.assert_allclose(s.R_v[:, 2], [1.0, 0.0, 0.0], atol=1e-12)


def test_experiment_b_has_a_zero_mean_fan_from_the_start_and_30_s_of_contact():
    s = load_scenario('paper_experiment_b')
    assert s.gust is not None and s.gust.mean_n == 0.0 and s.gust.start_s == 0.0
    assert s.mission.trajectory.type == 'hold' and s.mission.trajectory.duration_s == 30.0
    std = np.asarray(s.gust.turbulence_std_w)
    live = np.flatnonzero(std > 0.0)
    assert len(live) >= 2                     # calibrated per axis (docs/paper_tables.md)
    d = s.make_disturbance()
    f = np.array([d.at(k / 50.0) for k in range(50 * 2000)])     # 2000 s at 50 Hz
    assert np.linalg.norm(f[0]) > 0.0                            # on at t = 0
    np.testing.assert_allclose(f.std(axis=0), std, rtol=0.1)
    # zero mean: within 4 standard errors of a process with a 1 s correlation time
    assert np.all(np.abs(f.mean(axis=0)) <= 4.0 * std * np.sqrt(2.0 * 1.0 / 2000.0))
    # band-limited: the correlation one correlation time apart is exp(-1)
    lag = int(round(50 * s.gust.turbulence_tau_s))
    rho = [np.corrcoef(f[:-lag, i], f[lag:, i])[0, 1] for i in live]
    np.testing.assert_allclose(rho, np.exp(-1.0), atol=0.08)


def test_experiment_a_rectangle_is_closed():
    tr = load_scenario('paper_experiment_a').mission.trajectory
    q0, _, _ = tr.sample(0.0)
    q_end, qd_end, _ = tr.sample(tr.duration_s)
    np.testing.assert_allclose(q0, q_end, atol=1e-9)
    np.testing.assert_allclose(qd_end, 0.0)
    qs = np.array([tr.sample(t)[0] for t in np.linspace(0.0, tr.duration_s, 200)])
    np.testing.assert_allclose(qs[:, 0].min(), -0.06, atol=1e-3)
    np.testing.assert_allclose(qs[:, 1].max(), 0.04, atol=1e-3)


@pytest.mark.parametrize('name', NAMES)
def test_tag_stays_in_view_and_tip_touches_at_the_contact_depth(name):
    s = load_scenario(name)
    cam = s.make_camera()
    tr = s.mission.trajectory
    for t in np.linspace(0.0, tr.duration_s, 101):
        q, _, _ = tr.sample(t)
        p_cam = s.p_star_w(q)
        assert cam.tag_visible(p_cam, s.R_v, margin_px=20.0), (name, t)
    # At the reference pose (level body) the tip lies on the surface plane; a compliant
    # arm's undeflected tip lies past it by the arm's compression under h*.
    q, _, _ = tr.sample(0.0)
    tip = s.p_star_w(q) + np.asarray(s.plant.tool_offset_b) @ np.eye(3)
    n = np.asarray(s.plant.surface.normal_w)
    k_t = s.plant.tool_stiffness_n_per_m
    press = float(s.controller['h_star'][2]) / k_t if k_t > 0.0 else 0.0
    assert abs(float(n @ (tip - np.asarray(s.plant.surface.point_w))) + press) < 1e-4
    # And the tag is visible, and detected, from the start pose.
    plant = s.make_plant()
    p, R = plant.camera_pose_w()
    assert TagDetector().detect(cam.render(p, R)) is not None


def test_paper_sim_contact_force_reaches_the_sensor():
    s = load_scenario('paper_sim')
    # Put the body at the contact pose and push with 5 N more than the weight.
    q, _, _ = s.mission.trajectory.sample(0.0)
    plant = Plant(s.plant, s.p_star_w(q) + [0.0, 0.0, 0.005], np.eye(3))
    plant.command(s.plant.mass_kg * GRAVITY_MPS2 - 5.0, [1.0, 0.0, 0.0, 0.0])
    plant.advance(3.0)
    h_v = s.R_v.T @ plant.force_sensor(noisy=False)
    # h = -R_v^T f_e: the tool pushes along +z_v with 5 N.
    assert h_v[2] == pytest.approx(5.0, abs=1e-3)


def _set(d: dict, dotted: str, value) -> dict:
    d = copy.deepcopy(d)
    keys = dotted.split('.')
    node = d
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value
    return d


def _delete(d: dict, dotted: str) -> dict:
    d = copy.deepcopy(d)
    keys = dotted.split('.')
    node = d
    for k in keys[:-1]:
        node = node[k]
    del node[keys[-1]]
    return d


@pytest.mark.parametrize('dotted, value, pattern', [
    ('plant.surface.friction_mu', 0.05, r'plant\.surface\.friction_mu.*\[0\.1, 2\.0\]'),
    ('plant.mass_kg', -1.0, r'plant\.mass_kg.*\[0\.05, 100\.0\]'),
    ('rates.physics_hz', 100.0, r'rates\.physics_hz.*\[500\.0'),
    ('camera.focal_px', 'wide', r'camera\.focal_px.*not a number'),
    ('camera_delay_frames', 1.5, r'camera_delay_frames.*integer'),
    ('plant.tool_offset_b', [0.0, 0.3], r'plant\.tool_offset_b.*3 numbers'),
    ('disturbance.kind', 'storm', r'disturbance\.kind.*time_varying'),
    ('mission.trajectory.type', 'spiral', r'mission\.trajectory\.type.*ramp_sine'),
    ('mission.trajectory.x_rate_mps', 5.0, r'mission\.trajectory\.x_rate_mps.*\[-1\.0, 1\.0\]'),
    ('controller.k_c', float('nan'), r'controller\.k_c'),
    ('controller.h_star', [0.0, 'x', 5.0], r'controller\.h_star\[1\]'),
    ('plant.sensor_noise_n', 0.01, r'plant\.sensor_noise_n.*\[0\.1, 10\.0\]'),
    ('plant.max_thrust_n', 10.0, r'plant.*max_thrust_n.*weight'),
    ('tag.center_w', [0.0, 0.0, 0.2], r'tag\.center_w.*surface'),
    ('rates.control_hz', 60.0, r'rates\.physics_hz.*multiple'),
])
def test_bad_values_are_refused_naming_the_key(dotted, value, pattern):
    raw = _set(_raw('paper_sim'), dotted, value)
    with pytest.raises(ScenarioError, match=pattern):
        scenario_from_dict(raw)


@pytest.mark.parametrize('dotted, pattern', [
    ('plant.surface.stiffness_n_per_m', r'plant\.surface\.stiffness_n_per_m.*missing.*\[1\.0'),
    ('mission', r'mission.*missing'),
    ('camera.tag_size_m', r'camera\.tag_size_m.*missing'),
    ('mission.trajectory.y_amp_m', r'mission\.trajectory\.y_amp_m.*missing'),
])
def test_missing_fields_are_refused_naming_the_key(dotted, pattern):
    with pytest.raises(ScenarioError, match=pattern):
        scenario_from_dict(_delete(_raw('paper_sim'), dotted))


@pytest.mark.parametrize('dotted', ['plant.surface.fricton_mu', 'extra', 'camera.fx',
                                    'disturbance.gust.speed'])
def test_unknown_keys_are_refused_naming_the_key(dotted):
    raw = _raw('paper_experiment_b')
    raw = _set(raw, dotted, 1.0)
    with pytest.raises(ScenarioError, match=dotted.replace('.', r'\.') + '.*unknown key'):
        scenario_from_dict(raw)


def test_optional_fields_take_their_defaults():
    raw = _delete(_delete(_raw('paper_sim'), 'camera.width'), 'seed')
    s = scenario_from_dict(raw)
    assert s.camera.width == 640 and s.seed == 0


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ScenarioError, match='not found.*paper_sim'):
        load_scenario('no_such_scenario')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: [unclosed\n')
    with pytest.raises(ScenarioError, match='not valid YAML'):
        load_scenario(str(bad))
    top = tmp_path / 'list.yaml'
    top.write_text('- 1\n- 2\n')
    with pytest.raises(ScenarioError, match='must be a mapping'):
        load_scenario(str(top))


def test_schema_description_lists_every_section():
    text = describe_schema()
    for key in ('friction_mu', 'physics_hz', 'tag_size_m', 'y_omega_radps', 'laps', 'mean_n'):
        assert key in text
