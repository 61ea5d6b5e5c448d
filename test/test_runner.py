"""The headless closed loop and uam-eval (simulator issue): modes, metrics, methods, bad input."""

import copy
import json

import numpy as np
import pytest
from uam_sim.eval.eval_cli import main as eval_main
from uam_sim.eval.metrics import COLUMNS, compute_metrics, MetricsError, sliding_window
from uam_sim.eval.runner import run_closed_loop, RunError, RunOptions
from uam_sim.world.scenario import load_scenario, resolve_scenario_path, scenario_from_dict
import yaml


@pytest.fixture(scope='module')
def paper_sim():
    return load_scenario('paper_sim')


@pytest.fixture(scope='module')
def ideal_log(paper_sim):
    return run_closed_loop(paper_sim, RunOptions(ideal_features=True, seed=3))


def test_ideal_run_flies_the_whole_mission(ideal_log):
    modes = [m for _, m, _ in ideal_log.transitions]
    assert modes == ['POSITIONING', 'CONTACT', 'SLIDING', 'RETREAT', 'DONE']
    a = ideal_log.arrays()
    sl = a['mode'] == 'SLIDING'
    assert sl.sum() * 0.02 >= 10.0 - 0.05                 # slides the whole 10 s reference
    assert np.all(np.isfinite(a['q_meas'][sl]))           # the tag stays in view
    assert np.abs(a['h_true'][sl, 2] - 5.0).max() < 2.5   # force held while sliding


def test_metrics_match_a_direct_computation(ideal_log, paper_sim):
    from uam_sim.eval.bag_eval import series_from_arrays
    a = ideal_log.arrays()
    m = compute_metrics(series_from_arrays(a, paper_sim))
    t0, t1 = m['window_s']
    w = (a['t_s'] >= t0) & (a['t_s'] <= t1)
    eq = (a['q_meas'][w, 0] - a['q_star'][w, 0]) * 100
    assert m['qx_cm']['rmse'] == pytest.approx(np.sqrt(np.mean(eq ** 2)))
    ef = a['h_true'][w, 2] - 5.0
    assert m['fez_n']['std'] == pytest.approx(np.std(ef))
    # 10 s of sliding, plus half the smooth start (slide_ramp_s 1 s), minus the first 2 s
    assert t1 - t0 == pytest.approx(8.5, abs=0.05)
    for c in COLUMNS:
        assert 0.0 < m[c]['rmse'] < 3.0


def test_runs_are_deterministic_per_seed(paper_sim):
    opts = RunOptions(ideal_features=True, seed=5, duration_s=6.0)
    a = run_closed_loop(paper_sim, opts).arrays()
    b = run_closed_loop(paper_sim, opts).arrays()
    c = run_closed_loop(paper_sim, RunOptions(ideal_features=True, seed=6,
                                              duration_s=6.0)).arrays()
    np.testing.assert_array_equal(a['p_cam_w'], b['p_cam_w'])
    assert np.abs(a['p_cam_w'] - c['p_cam_w']).max() > 1e-6


@pytest.mark.parametrize('method', ['no_observer', 'ref23', 'ref25', 'proposed_ff'])
def test_comparison_methods_run(paper_sim, method):
    # on the ideal plant: with the model error, the methods without an observer sink onto
    # the blade in POSITIONING (test_realism.py)
    log = run_closed_loop(paper_sim, RunOptions(method=method, ideal_features=True,
                                                duration_s=8.0, ideal_plant=True))
    assert [m for _, m, _ in log.transitions][:2] == ['POSITIONING', 'CONTACT']


@pytest.mark.parametrize('method', ['no_observer', 'ref23'])
def test_methods_without_an_observer_fly_the_realistic_vehicle_on_the_hover(paper_sim,
                                                                            method):
    # realism on: 13 % of the weight missing from the model and a 0.5 deg attitude bias;
    # without the hover feed-forward these sank onto the blade in POSITIONING
    log = run_closed_loop(paper_sim, RunOptions(method=method, ideal_features=True,
                                                duration_s=10.0))
    assert [m for _, m, _ in log.transitions][:2] == ['POSITIONING', 'CONTACT']
    d = log.arrays()['d_hat_w']
    assert np.all(d == d[0])                              # a feed-forward, not an estimate
    assert d[0, 2] < -1.0 and np.hypot(d[0, 0], d[0, 1]) > 0.05     # thrust and the trim


def test_pixel_pipeline_detects_the_tag(paper_sim):
    log = run_closed_loop(paper_sim, RunOptions(duration_s=3.0))
    assert log.frames >= 150 and log.detections == log.frames
    a = log.arrays()
    err = np.abs(a['q_meas'][10:] - a['q_true'][10:])
    assert np.nanmax(err[:, :2]) < 0.01 and np.nanmax(err[:, 2]) < 0.03


def test_tag_out_of_view_is_a_lost_frame_then_hold(paper_sim):
    data = yaml.safe_load(open(resolve_scenario_path('paper_sim')))
    data = copy.deepcopy(data)
    data['start']['p0_w'] = [1.5, 0.0, 0.9]       # the tag is far out of the image
    scn = scenario_from_dict(data)
    log = run_closed_loop(scn, RunOptions(duration_s=2.0))
    assert log.detections == 0 and log.lost_frames > 50
    modes = [m for _, m, _ in log.transitions]
    assert 'HOLD' in modes
    assert np.all(np.isfinite(np.asarray(log.f_cmd_w)))


def test_sliding_window_and_bad_options():
    t = np.arange(0, 10, 0.1)
    mode = np.array(['CONTACT'] * 20 + ['SLIDING'] * 50 + ['RETREAT'] * 30)
    t0, t1 = sliding_window(t, mode)
    assert t0 == pytest.approx(4.0) and t1 == pytest.approx(6.9)
    with pytest.raises(MetricsError, match='never reached SLIDING'):
        sliding_window(t, np.array(['CONTACT'] * 100))
    with pytest.raises(RunError, match='allowed'):
        RunOptions(method='magic')


def test_uam_eval_cli_json_and_errors(tmp_path, capsys):
    out = tmp_path / 'm.json'
    rc = eval_main(['--scenario', 'paper_sim', '--ideal', '--seed', '2', '--json', str(out)])
    assert rc == 0
    doc = json.loads(out.read_text())
    for c in COLUMNS:
        assert set(doc[c]) == {'rmse', 'std'}
    assert len(doc['window_s']) == 2 and doc['seeds'] == 1
    assert [m[1] for m in doc['modes']][:3] == ['POSITIONING', 'CONTACT', 'SLIDING']
    text = capsys.readouterr().out
    assert 'paper Table II' in text and 'window' in text
    assert eval_main(['--scenario', 'no_such_scenario']) == 2
    assert 'no_such_scenario' in capsys.readouterr().err
    assert eval_main(['--bag', str(tmp_path / 'missing')]) == 2
