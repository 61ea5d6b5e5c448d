"""Campaigns (uam_sim.eval.campaign): dask gives the serial run's results; Monte-Carlo draws."""

import math

import numpy as np
import pytest
from uam_sim.eval.campaign import (apply_terms, CAMPAIGN_RANGES, CampaignError, draw_terms,
                                   map_runs, summarise)
from uam_sim.eval.eval_cli import _one, main
from uam_sim.eval.metrics import COLUMNS
from uam_sim.eval.runner import RunOptions
from uam_sim.world.scenario import load_scenario


def _jobs():
    return [('paper_sim', RunOptions(seed=s, ideal_features=True, duration_s=1.0,
                                     disturbance='random'), 'steady') for s in (0, 1)]


def test_dask_local_cluster_gives_the_serial_arrays_bit_for_bit():
    pytest.importorskip('dask.distributed')
    serial = map_runs(_one, _jobs())
    on_dask = map_runs(_one, _jobs(), scheduler='local', jobs=2)
    assert len(on_dask) == len(serial) == 2
    for a, b in zip(serial, on_dask):
        assert a[0] == b[0] and a[1] == b[1]               # metrics (or reason), modes
        assert set(a[2]) == set(b[2])
        for name in a[2]:
            np.testing.assert_array_equal(a[2][name], b[2][name], err_msg=name)
    # the two seeds differ, so the comparison could fail
    assert not np.array_equal(serial[0][2]['d_true_w'], serial[1][2]['d_true_w'])


def test_an_unreachable_scheduler_is_an_error_naming_it():
    pytest.importorskip('dask.distributed')
    with pytest.raises(CampaignError, match='tcp://127.0.0.1:9'):
        map_runs(_one, _jobs()[:1], scheduler='tcp://127.0.0.1:9')


def test_draws_are_seeded_within_their_ranges_and_reach_the_scenario():
    draws = [draw_terms(0, i) for i in range(50)]
    assert draws[3] == draw_terms(0, 3) and draws[3] != draw_terms(1, 3)
    for name, (lo, hi) in CAMPAIGN_RANGES.items():
        vals = [d[name] for d in draws]
        assert lo <= min(vals) and max(vals) <= hi and max(vals) - min(vals) > 0.5 * (hi - lo)
    scn = apply_terms(load_scenario('paper_experiment_b'), draws[0])
    assert scn.realism.mass_error == draws[0]['mass_error']
    assert scn.realism.attitude_bias_deg == draws[0]['attitude_bias_deg']
    assert scn.plant.sensor_noise_n == draws[0]['sensor_noise_n']


def test_summary_medians_percentiles_and_shares():
    def metrics(v):
        return {c: {'rmse': v, 'std': v} for c in COLUMNS}
    runs = [(metrics(float(v)), False) for v in range(1, 20)] + [(None, False), (None, True)]
    s = summarise(runs)
    assert s['runs'] == 21 and s['slid'] == 19
    assert s['never_slid'] == pytest.approx(2 / 21) and s['handed_over'] == pytest.approx(1 / 21)
    assert s['qx_cm']['median'] == 10.0
    assert s['fez_n']['p95'] == pytest.approx(np.percentile(np.arange(1, 20), 95))
    assert math.isnan(summarise([(None, True)])['x_cm']['median'])


def test_campaign_refuses_the_ideal_plant(capsys):
    assert main(['--campaign', '2', '--ideal-plant']) == 2
    assert 'campaign' in capsys.readouterr().err
