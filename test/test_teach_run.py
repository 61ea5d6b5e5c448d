"""Task A in the sim (uam_sim.eval.teach_run): teach a rectangle by hand from pixels, repeat it."""

import copy
import json

import numpy as np
import pytest
from uam_control.controller import sliding_reference, TEACH
from uam_control.teach import load_trajectory
from uam_sim.eval.eval_cli import main as eval_main
from uam_sim.eval.metrics import COLUMNS
from uam_sim.eval.runner import RunOptions
from uam_sim.eval.teach_run import (hand_path_for, HandConfig, repeat, task_a, teach,
                                    TeachRunError, with_trajectory)
from uam_sim.world.scenario import load_scenario, resolve_scenario_path
from uam_sim.world.scenario_control import mission_config
import yaml

H_STAR_N = 0.5


@pytest.fixture(scope='module')
def small_a(tmp_path_factory):
    """paper_experiment_a with a 6 x 4 cm rectangle (about 14 s of teaching) to keep CPU low."""
    data = yaml.safe_load(open(resolve_scenario_path('paper_experiment_a'), encoding='utf-8'))
    data = copy.deepcopy(data)
    data['mission']['trajectory'].update(width_m=0.06, height_m=0.04)
    path = tmp_path_factory.mktemp('scn') / 'small_a.yaml'
    path.write_text(yaml.safe_dump(data), encoding='utf-8')
    return path


@pytest.fixture(scope='module')
def taught(small_a, tmp_path_factory):
    out = tmp_path_factory.mktemp('teach') / 'taught.yaml'
    return teach(load_scenario(str(small_a)), out, seed=1)


def test_hand_path_is_a_seeded_human_rectangle(small_a):
    scn = load_scenario(str(small_a))
    path, hand = hand_path_for(scn, HandConfig(), seed=4)
    again, _ = hand_path_for(scn, HandConfig(), seed=4)
    other, _ = hand_path_for(scn, HandConfig(), seed=5)
    assert hand.speed_mps == pytest.approx(0.02)          # the scenario's speed
    t = np.linspace(0.0, path.duration_s, 400)
    q = np.array([path.at(x)[0] for x in t])
    np.testing.assert_array_equal(q, np.array([again.at(x)[0] for x in t]))
    assert np.abs(q - np.array([other.at(x)[0] for x in t])).max() > 1e-4
    nominal = np.array([path.nominal(x)[0] for x in t])
    dev = np.abs(q - nominal)[:, :2].max()
    assert 1e-4 < dev < 3e-3                               # wander + tremor, a few mm at most
    np.testing.assert_allclose(nominal[:, 2], 0.6)        # at the contact depth
    assert nominal[:, 0].min() == pytest.approx(-0.03) and nominal[:, 0].max() == pytest.approx(
        0.03)
    assert nominal[:, 1].min() == pytest.approx(-0.02) and nominal[:, 1].max() == pytest.approx(
        0.02)
    # minimum-jerk strokes: the speed is zero at the corners and peaks mid-stroke
    k = path.starts[1]
    tau = path.stroke_s[1]
    assert np.linalg.norm(path.nominal(k + 1e-6)[1]) < 1e-6
    peak = np.linalg.norm(path.nominal(k + tau / 2)[1])
    assert peak == pytest.approx(1.875 * 0.04 / tau, rel=1e-6)


@pytest.mark.parametrize('field, value', [('tremor_mm', -1.0), ('speed_mps', 0.0),
                                          ('stiffness_n_per_m', float('nan')),
                                          ('corner_pause_s', 'slow')])
def test_bad_hand_settings_name_the_field(field, value):
    with pytest.raises(TeachRunError, match=field):
        HandConfig(**{field: value})


def test_bad_output_extension_fails_before_flying(small_a, tmp_path):
    with pytest.raises(TeachRunError, match=r'\.yaml'):
        teach(load_scenario(str(small_a)), tmp_path / 'taught.txt')


def test_teaching_commands_nothing_and_presses_lightly(taught):
    assert set(taught.modes) == {TEACH}
    assert taught.detections == taught.frames >= 600
    assert taught.rejected == 0
    hz = taught.h[:, 2]
    assert np.all(hz > 0.0)                                # the tip stays on the board
    assert abs(np.mean(hz) - H_STAR_N) < 0.05 and np.abs(hz - H_STAR_N).max() < 0.2


def test_taught_rectangle_from_pixels_matches_the_true_camera_path(taught):
    err = taught.path_error_mm()
    # against the equally smoothed truth: what perception adds (0.35 px corners, 775 px)
    assert err['xy_rmse_smoothed'] < 0.2 and err['xy_max_smoothed'] < 0.6
    # against the raw truth: plus the 8-12 Hz tremor (0.3 mm) the smoothing removes
    assert err['xy_rmse'] < 0.8 and err['xy_max'] < 1.6
    assert err['z_rmse'] < 1.5 and err['z_max'] < 4.0
    raw = np.linalg.norm((taught.q_meas - taught.q_true)[:, :2], axis=1) * 1e3
    assert np.sqrt(np.mean(raw ** 2)) > err['xy_rmse_smoothed']   # smoothing helps
    tr = taught.trajectory
    assert tr.rate_hz == 50.0 and np.allclose(np.diff(tr.t_s), 0.02)
    # it is the rectangle: 6 x 4 cm within the hand's wander
    assert tr.q[:, 0].max() - tr.q[:, 0].min() == pytest.approx(0.06, abs=4e-3)
    assert tr.q[:, 1].max() - tr.q[:, 1].min() == pytest.approx(0.04, abs=4e-3)
    np.testing.assert_allclose(tr.q[:, 2], 0.6, atol=4e-3)
    np.testing.assert_allclose(tr.q[0, :2], tr.q[-1, :2], atol=4e-3)   # closed


def test_taught_file_round_trips(taught):
    loaded = load_trajectory(taught.path)
    np.testing.assert_allclose(loaded.q, taught.trajectory.q, atol=1e-12)
    np.testing.assert_allclose(loaded.t_s, taught.trajectory.t_s, atol=1e-12)
    assert loaded.z_star == pytest.approx(0.6)
    assert loaded.a_star == pytest.approx(2 * 775.0 ** 2 * 0.08 ** 2 / 0.6 ** 2)


@pytest.fixture(scope='module')
def repeated(small_a, taught):
    traj = load_trajectory(taught.path)
    # without Table IV's disturbance: these cases check the tracking of the taught path
    # (benchmarks/paper_tables.py flies Task A with it)
    flown, log = repeat(load_scenario(str(small_a)), traj, RunOptions(seed=2,
                                                                      disturbance='none'))
    return traj, flown, log


def test_repeat_slides_on_the_taught_trajectory(repeated):
    traj, flown, log = repeated
    assert flown.mission.trajectory is traj
    modes = [m for _, m, _ in log.transitions]
    assert modes == ['POSITIONING', 'CONTACT', 'SLIDING', 'RETREAT', 'DONE']
    a = log.arrays()
    sl = np.flatnonzero(a['mode'] == 'SLIDING')
    ramp = mission_config(flown).slide_ramp_s             # the smooth start
    assert len(sl) * 0.02 == pytest.approx(traj.duration_s + 0.5 * ramp, abs=0.05)
    t0 = a['t_s'][sl[0]]
    for i in sl[::50]:
        np.testing.assert_allclose(a['q_star'][i],
                                   sliding_reference(traj, a['t_s'][i] - t0, ramp)[0], atol=1e-12)


def test_repeat_tracks_the_taught_trajectory_in_contact(repeated):
    _, _, log = repeated
    a = log.arrays()
    sl = np.flatnonzero(a['mode'] == 'SLIDING')
    w = sl[100:]                                            # after the first 2 s
    hz = a['h_true'][w, 2]
    assert np.all(hz > 0.0)                                 # in contact the whole way
    assert np.abs(hz - H_STAR_N).max() < 0.4                # force within 0.4 N of h*
    assert np.sqrt(np.mean((hz - H_STAR_N) ** 2)) < 0.15
    e = np.linalg.norm((a['q_meas'][w] - a['q_star'][w])[:, :2], axis=1)
    # image error bounded: 3 mm RMS on the exact model; the model error adds about 1 mm
    assert np.sqrt(np.mean(e ** 2)) < 5e-3 and e.max() < 1.2e-2
    # the true path is off the measured one by what the vehicle does not know it has: the
    # camera mounting and attitude bias (0.5 deg each) at the 0.6 m depth, up to ~10 mm
    r = load_scenario('paper_experiment_a').realism
    offset = 0.6 * np.tan(np.radians(r.camera_mount_error_deg + r.attitude_bias_deg))
    e_true = np.linalg.norm((a['q_true'][w] - a['q_star'][w])[:, :2], axis=1)
    assert np.sqrt(np.mean(e_true ** 2)) < 3e-3 + offset


def test_with_trajectory_leaves_the_scenario_alone(small_a, taught):
    scn = load_scenario(str(small_a))
    copy_ = with_trajectory(scn, taught.trajectory)
    assert scn.mission.trajectory.type == 'rectangle'
    assert copy_.mission.trajectory is taught.trajectory
    assert copy_.mission.contact_depth_m == scn.mission.contact_depth_m


def test_task_a_metrics_have_the_table_columns(small_a, tmp_path):
    res = task_a(load_scenario(str(small_a)), None, RunOptions(ideal_features=True, seed=3,
                                                               disturbance='none'))
    for c in COLUMNS:
        assert 0.0 < res.metrics[c]['rmse'] < 1.0           # cm / N, all small
    assert res.taught.path is None
    assert res.tracking['contact_fraction'] == 1.0


def test_cli_teach_returns_0_and_writes_the_json(small_a, tmp_path, capsys):
    js = tmp_path / 'a.json'
    traj = tmp_path / 'taught.csv'
    code = eval_main(['--scenario', str(small_a), '--teach', str(traj), '--ideal',
                      '--seed', '4', '--json', str(js)])
    out = capsys.readouterr().out
    assert code == 0
    assert 'Task A' in out and 'qx cm' in out and 'SLIDING' in out
    doc = json.loads(js.read_text(encoding='utf-8'))
    for c in COLUMNS:
        assert np.isfinite(doc[c]['rmse']) and np.isfinite(doc[c]['std'])
    assert [m for _, m, _ in doc['modes']][:3] == ['POSITIONING', 'CONTACT', 'SLIDING']
    assert doc['teach']['trajectory_file'] == str(traj)
    assert load_trajectory(traj).duration_s == pytest.approx(doc['teach']['duration_s'])
    assert doc['contact_tracking']['contact_fraction'] == 1.0


def test_cli_teach_bad_output_is_exit_2(small_a, tmp_path, capsys):
    code = eval_main(['--scenario', str(small_a), '--teach', str(tmp_path / 'x.txt')])
    assert code == 2
    assert 'must end in .yaml' in capsys.readouterr().err
