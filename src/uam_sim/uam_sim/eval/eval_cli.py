"""``uam-eval``: the paper's tables from headless closed-loop runs or from a recorded bag.

    uam-eval --scenario paper_sim --disturbance time_varying --method proposed --seed 0 \
             [--seeds K] [--ideal] [--ideal-plant] [--force-sensor xyz|normal] \
             [--window steady|sliding] [--json FILE] [--plots DIR] [--jobs N]
             [--scheduler local|ADDRESS] [--campaign N]
    uam-eval --bag DIR [--scenario paper_sim] [--json FILE] [--plots DIR] [--vs DIR2]
             [--report DIR]
    uam-eval --scenario paper_experiment_a --teach [TRAJ.yaml] [--seed S] [--json FILE]

Prints the table (x, y, z, qx, qy in cm, fez in N; RMSE / STD over the window, stated:
``steady`` = the sliding phase after its first 2 s, the paper's; ``sliding`` = the whole
slide) beside the paper's Table II row. The scenario's realism is on (``--ideal-plant``
switches it off); ``--force-sensor`` replaces its force sensor; ``--json`` writes the
issue's document (means over seeds when K > 1); ``--plots`` writes PNGs like the paper's
Figs 4-9 (17-19 with ``--vs``). ``--bag`` first prints the latency of each pipeline stage
(image stamp to the arrival in the bag of camera/image_raw, tag/corners, image_moments,
disturbance and cmd/force: p50 / p99 / max in ms) and the images without corners.
``--plots`` with ``--bag`` adds ``scene_3d.png`` (the 3D scene: surface, tag, paths, force
arrows); ``--report DIR`` writes the inspection report (``uam_sim.eval.report``: one
self-contained ``index.html`` and its PNGs).
``--teach`` flies the paper's Task A (``uam_sim.eval.teach_run``): teach the scenario's
path by hand, save it (to TRAJ.yaml if given), repeat it in contact, print the table.
``--scheduler local`` runs the seeds on a dask LocalCluster of ``--jobs`` workers, an
address (``tcp://host:8786``) on a lab's dask cluster; the metrics are those of the serial
run (``uam_sim.eval.campaign``). ``--campaign N``: a Monte-Carlo of N runs, run i on seed
``--seed + i`` with the realism terms drawn from ``campaign.CAMPAIGN_RANGES`` (mass, hover
thrust, attitude bias, camera mounting, force-sensor noise); it prints each column's median
and 95th percentile and the share of runs that never slid or handed over.
Ordinary mistakes (unknown scenario, bad bag) print one line and exit 2.
"""

import argparse
import os
import sys
from typing import Optional, Sequence

from uam_bag.errors import BagError
from uam_common.errors import ConfigError
from uam_common.modes import Mode
from uam_control.baselines import METHODS
from uam_sim.world.disturbances import DISTURBANCE_KINDS
from uam_sim.world.plant import SENSOR_AXES
from uam_sim.world.scenario import load_scenario, ScenarioError

from .bag_eval import bag_arrays, format_latency, series_from_arrays, stage_latencies
from .campaign import (apply_terms, CAMPAIGN_RANGES, CampaignError, draw_terms,
                       format_summary, map_runs, summarise)
from .metrics import (compute_metrics, format_table, mean_metrics, MetricsError, PAPER_TABLE_II,
                      to_json, WINDOW_TEXT, WINDOWS)
from .runner import run_closed_loop, RunError, RunOptions


# controller/mode has no stamp: a bag's window ends this much before the last SLIDING sample
BAG_END_TRIM_S = 0.2


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='uam-eval', description=__doc__.split('\n')[0])
    p.add_argument('--scenario', default='paper_sim', help='scenario name or YAML path')
    p.add_argument('--disturbance', choices=DISTURBANCE_KINDS, default=None,
                   help='override the scenario disturbance')
    p.add_argument('--method', choices=METHODS, default='proposed')
    p.add_argument('--seed', type=int, default=0, help='first seed')
    p.add_argument('--seeds', type=int, default=1, help='number of seeds (means reported)')
    p.add_argument('--ideal', action='store_true',
                   help='ideal features: skip rendering/detection (corners + 0.3 px noise)')
    p.add_argument('--ideal-plant', action='store_true',
                   help="switch the scenario's realism terms off (the vehicle is its model)")
    p.add_argument('--force-sensor', choices=SENSOR_AXES, default=None,
                   help="xyz | normal (one axis along the tool); default: the scenario's")
    p.add_argument('--window', choices=tuple(WINDOWS), default='steady',
                   help='steady: the slide after its first 2 s (the paper); sliding: all of it')
    p.add_argument('--duration', type=float, default=None, help='override duration, s')
    p.add_argument('--jobs', type=int, default=1, help='parallel runs (processes, or dask '
                   'workers with --scheduler local)')
    p.add_argument('--scheduler', default='', metavar='local|ADDRESS',
                   help='run on dask: a LocalCluster (local) or a scheduler address')
    p.add_argument('--campaign', type=int, default=0, metavar='N',
                   help='Monte-Carlo: N runs with the realism terms drawn per run')
    p.add_argument('--json', metavar='FILE', help='write the metrics as JSON')
    p.add_argument('--plots', metavar='DIR', help='write PNG figures into DIR')
    p.add_argument('--bag', metavar='DIR', help='evaluate a recorded run instead')
    p.add_argument('--vs', metavar='DIR2', help='with --bag: a second bag to compare')
    p.add_argument('--report', metavar='DIR',
                   help='with --bag: write the inspection report (index.html + PNGs) into DIR')
    p.add_argument('--teach', nargs='?', const='', default=None, metavar='TRAJ',
                   help='Task A: teach by hand, then repeat in contact (taught file to TRAJ)')
    return p


def _one(args) -> tuple:
    scenario, opts, window = args[:3]
    terms = args[3] if len(args) > 3 else None
    scn = apply_terms(load_scenario(scenario), terms)
    log = run_closed_loop(scn, opts)
    from .bag_eval import series_from_arrays as to_series
    arrays = log.arrays()
    try:
        m = compute_metrics(to_series(arrays, scn), WINDOWS[window])
    except MetricsError as exc:
        m = {'error': str(exc)}
    return m, log.transitions, arrays, log.detections, log.frames


def _headless(ns) -> int:
    scn = load_scenario(ns.scenario)
    dist = ns.disturbance or scn.disturbance_kind
    jobs = [(ns.scenario, RunOptions(method=ns.method, disturbance=dist, seed=ns.seed + i,
                                     ideal_features=ns.ideal, duration_s=ns.duration,
                                     ideal_plant=ns.ideal_plant, force_sensor=ns.force_sensor),
             ns.window) for i in range(max(1, ns.seeds))]
    results = map_runs(_one, jobs, ns.scheduler, ns.jobs)
    failed = [(i, r[0]['error']) for i, r in enumerate(results) if 'error' in r[0]]
    for i, err in failed:
        print(f'seed {ns.seed + i}: {err}', file=sys.stderr)
    good = [r for r in results if 'error' not in r[0]]
    if not good:
        print('uam-eval: no run reached a steady sliding window', file=sys.stderr)
        return 1
    if len(good) > 1:
        metrics = mean_metrics([r[0] for r in good])
    else:
        metrics = dict(good[0][0], seeds=1)
    det = sum(r[3] for r in results)
    frames = sum(r[4] for r in results)
    feats = 'ideal features' if ns.ideal else f'pixels: {det}/{frames} frames detected'
    title = (f'scenario {scn.name}, disturbance {dist}, method {ns.method}, '
             f'seeds {ns.seed}..{ns.seed + len(jobs) - 1} ({len(good)} used), {feats}\n'
             f'window {ns.window}: {WINDOW_TEXT[ns.window]}, t = '
             f'{metrics["window_s"][0]:.2f}..{metrics["window_s"][1]:.2f} s (seed {ns.seed}); '
             f'surface k = {scn.plant.surface.stiffness_n_per_m:g} N/m, mu = '
             f'{scn.plant.surface.friction_mu:g}, sensor noise '
             f'{scn.plant.sensor_noise_n:g} N, attitude tau {scn.plant.attitude_tau_s:g} s\n'
             f'plant: {"ideal (realism off)" if ns.ideal_plant else "realism on"}, force '
             f'sensor {ns.force_sensor or scn.realism.force_sensor_axes}')
    label = f'{ns.method} (mean of {len(good)})' if len(good) > 1 else ns.method
    print(format_table([(label, metrics)], PAPER_TABLE_II.get(dist), title))
    transitions = good[0][1]
    print('modes (first seed):')
    for t, m, r in transitions:
        print(f'  {t:7.2f} s  {m:<12} {r}')
    if ns.json:
        with open(ns.json, 'w', encoding='utf-8') as f:
            f.write(to_json(metrics, transitions, len(good)) + '\n')
    if ns.plots:
        from .plots import write_plots
        paths = write_plots(good[0][2], ns.plots, float(scn.controller['h_star'][2]))
        print(f'plots: {", ".join(paths)}')
    return 0


def _campaign(ns) -> int:
    scn = load_scenario(ns.scenario)
    dist = ns.disturbance or scn.disturbance_kind
    jobs = [(ns.scenario, RunOptions(method=ns.method, disturbance=dist, seed=ns.seed + i,
                                     ideal_features=ns.ideal, duration_s=ns.duration,
                                     force_sensor=ns.force_sensor),
             ns.window, draw_terms(ns.seed, i)) for i in range(ns.campaign)]
    results = map_runs(_one, jobs, ns.scheduler, ns.jobs)
    runs = [(None if 'error' in r[0] else r[0], any(m == Mode.HANDOVER for _, m, _ in r[1]))
            for r in results]
    ranges = ', '.join(f'{k} [{lo:g}, {hi:g}]' for k, (lo, hi) in CAMPAIGN_RANGES.items())
    title = (f'campaign: scenario {scn.name}, disturbance {dist}, method {ns.method}, '
             f'{ns.campaign} runs (seeds {ns.seed}..{ns.seed + ns.campaign - 1}), window '
             f'{ns.window}; drawn uniformly per run: {ranges}')
    print(format_summary(summarise(runs), title))
    return 0


def _from_bag(ns) -> int:
    scn = load_scenario(ns.scenario)
    print(format_latency(stage_latencies(ns.bag)))     # also for a run too short to evaluate
    arrays, transitions = bag_arrays(ns.bag, scn)
    try:
        metrics = dict(compute_metrics(series_from_arrays(arrays, scn),
                                       end_trim_s=BAG_END_TRIM_S), seeds=1)
    except MetricsError:
        if not ns.report:
            raise
        metrics = None      # the report still shows the flight, without the table
    if ns.report:
        from .report import write_report
        rep = write_report(ns.report, ns.bag, scn, arrays, transitions, metrics,
                           PAPER_TABLE_II.get(scn.disturbance_kind))
        print(f'report: {rep["index"]} ({len(rep["stretches"])} stretches out of band or '
              f'without contact, force within the band for '
              f'{100 * rep["in_band_share"]:.1f} % of the {rep["slide_s"]:.1f} s slide)')
        if metrics is None:
            print(f'uam-eval: {ns.bag}: no steady sliding window to evaluate', file=sys.stderr)
            return 1
    title = (f'bag {ns.bag} (scenario {scn.name}), window: sliding after its first 2 s '
             f'to {BAG_END_TRIM_S} s before its end, '
             f't = {metrics["window_s"][0]:.2f}..{metrics["window_s"][1]:.2f} s from the '
             f'first image_moments stamp')
    rows = [('bag', metrics)]
    vs = None
    if ns.vs:
        vs, _ = bag_arrays(ns.vs, scn)
        try:
            rows.append(('vs', compute_metrics(series_from_arrays(vs, scn),
                                               end_trim_s=BAG_END_TRIM_S)))
        except MetricsError as exc:
            print(f'{ns.vs}: {exc}', file=sys.stderr)
    print(format_table(rows, PAPER_TABLE_II.get(scn.disturbance_kind), title))
    print('modes:')
    for t, m, r in transitions:
        print(f'  {t:7.2f} s  {m:<12} {r}')
    if ns.json:
        with open(ns.json, 'w', encoding='utf-8') as f:
            f.write(to_json(metrics, transitions, 1) + '\n')
    if ns.plots:
        from .plots import write_plots
        paths = write_plots(arrays, ns.plots, float(scn.controller['h_star'][2]), vs=vs,
                            labels=('bag', 'vs'))
        from .scene_plot import write_scene_3d
        paths.append(write_scene_3d(arrays, scn, os.path.join(ns.plots, 'scene_3d.png')))
        print(f'plots: {", ".join(paths)}')
    return 0


def _teach(ns) -> int:
    from .teach_run import format_report, report_json, task_a
    opts = RunOptions(method=ns.method, disturbance=ns.disturbance, seed=ns.seed,
                      ideal_features=ns.ideal, duration_s=ns.duration,
                      ideal_plant=ns.ideal_plant, force_sensor=ns.force_sensor)
    try:
        res = task_a(load_scenario(ns.scenario), ns.teach or None, opts)
    except MetricsError as exc:
        print(f'uam-eval: {exc}', file=sys.stderr)
        return 1
    print(format_report(res))
    if ns.json:
        with open(ns.json, 'w', encoding='utf-8') as f:
            f.write(report_json(res) + '\n')
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``uam-eval``; return the exit code (2 for an ordinary mistake)."""
    ns = _parser().parse_args(argv)
    try:
        if ns.seeds < 1 or ns.jobs < 1 or ns.campaign < 0:
            raise RunError('--seeds and --jobs must be >= 1, --campaign >= 0')
        if ns.teach is not None:
            return _teach(ns)
        if ns.campaign:
            if ns.ideal_plant:
                raise RunError('--campaign draws the realism terms: not with --ideal-plant')
            return _campaign(ns)
        return _from_bag(ns) if ns.bag else _headless(ns)
    except (ScenarioError, ConfigError, RunError, BagError, MetricsError, OSError,
            CampaignError) as exc:
        print(f'uam-eval: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
