"""The paper's Tables II, III, V and VI from headless closed-loop runs, as Markdown.

    .venv/bin/python benchmarks/paper_tables.py [--seeds 5] [--jobs 2] [--out FILE]
                                                [--features pixels|ideal] [--ideal-plant]
                                                [--tables II,III,V,VI] [--sensors xyz,normal]
                                                [--scheduler local|ADDRESS]

Every run flies a shipped scenario with its realism on (``--ideal-plant`` switches it off)
through ``uam_sim.eval.runner.run_closed_loop`` - the cores the nodes run - on rendered
pixels (``--features ideal``: true corners + 0.3 px noise, faster). For both force sensors
(``xyz``, ``normal``) it runs seeds 0..N-1 of:

- Table II: paper_sim, disturbances time_varying / constant / random, methods proposed,
  proposed_ff and no_observer;
- Table III: paper_sim, time_varying, the methods of [23] and [25] (beside Table II's rows);
- Table V: paper_experiment_a, Task A: the rectangle taught by hand, then repeated in
  contact (``uam_sim.eval.teach_run.task_a``), proposed and proposed_ff;
- Table VI: paper_experiment_b, Task B: proposed, proposed_ff, [23], no_observer.

Each run is evaluated over two windows, ``steady`` (the sliding phase after its first 2 s,
the paper's) and ``sliding`` (the whole slide). A cell is the mean RMSE / STD over the
seeds that slid; a run that never slid is counted with its reason. The paper's numbers are
printed under each table, and the issue's targets are checked at the end (steady window).
"""

import argparse
import os
import sys
import time
from typing import Dict, List, Optional, Tuple

import numpy as np

from uam_sim.eval.bag_eval import series_from_arrays
from uam_sim.eval.campaign import CampaignError, map_runs
from uam_sim.eval.metrics import (COLUMNS, compute_metrics, MetricsError, PAPER_TABLE_II,
                                  PAPER_TABLE_III, WINDOW_TEXT, WINDOWS)
from uam_sim.eval.runner import run_closed_loop, RunOptions
from uam_sim.world.scenario import load_scenario

SENSORS = ('xyz', 'normal')
HEAD = ('x cm', 'y cm', 'z cm', 'qx cm', 'qy cm', 'fez N')
# Table V (Task A) and Table VI (Task B) of the paper, RMSE / STD (paper/paper.txt)
PAPER_TABLE_V = {'x_cm': (2.2014, 1.5927), 'y_cm': (2.4203, 1.7896), 'z_cm': (0.9730, 0.8154),
                 'qx_cm': (2.1039, 1.6795), 'qy_cm': (0.8490, 0.7228),
                 'fez_n': (0.1134, 0.1127)}
PAPER_TABLE_VI = {
    'proposed': {'x_cm': (0.2594, 0.2340), 'y_cm': (0.6242, 0.6242), 'z_cm': (0.3025, 0.3022),
                 'qx_cm': (0.2836, 0.2760), 'qy_cm': (0.2011, 0.1994),
                 'fez_n': (0.6959, 0.1873)},
    'ref23': {'x_cm': (0.4472, 0.4221), 'y_cm': (2.2671, 1.9654), 'z_cm': (2.1219, 1.3325),
              'qx_cm': (1.1691, 1.1687), 'qy_cm': (0.6919, 0.5662), 'fez_n': (0.8908, 0.2782)},
    'no_observer': {'x_cm': (0.3174, 0.2775), 'y_cm': (0.9952, 0.9410),
                    'z_cm': (0.3220, 0.3217), 'qx_cm': (0.7951, 0.7755),
                    'qy_cm': (0.4542, 0.4512), 'fez_n': (0.7726, 0.2558)},
}
TABLE_II_METHODS = ('proposed', 'proposed_ff', 'no_observer')
TABLE_III_METHODS = ('ref23', 'ref25')
TABLE_V_METHODS = ('proposed', 'proposed_ff')
TABLE_VI_METHODS = ('proposed', 'proposed_ff', 'ref23', 'no_observer')

Job = Tuple[str, str, str, str, str, int, bool, bool]   # table, scenario, dist, method, ...


TABLES = ('II', 'III', 'V', 'VI')


def _jobs(seeds: int, ideal_features: bool, ideal_plant: bool,
          tables: Tuple[str, ...] = TABLES, sensors: Tuple[str, ...] = SENSORS) -> List[Job]:
    out: List[Job] = [job for job in _all_jobs(seeds, ideal_features, ideal_plant)
                      if job[0] in tables and job[4] in sensors]
    return out


def _all_jobs(seeds: int, ideal_features: bool, ideal_plant: bool) -> List[Job]:
    out: List[Job] = []
    for sensor in SENSORS:
        for seed in range(seeds):
            for dist in ('time_varying', 'constant', 'random'):
                for m in TABLE_II_METHODS:
                    out.append(('II', 'paper_sim', dist, m, sensor, seed, ideal_features,
                                ideal_plant))
            for m in TABLE_III_METHODS:
                out.append(('III', 'paper_sim', 'time_varying', m, sensor, seed,
                            ideal_features, ideal_plant))
            for m in TABLE_V_METHODS:
                out.append(('V', 'paper_experiment_a', '', m, sensor, seed, ideal_features,
                            ideal_plant))
            for m in TABLE_VI_METHODS:
                out.append(('VI', 'paper_experiment_b', '', m, sensor, seed, ideal_features,
                            ideal_plant))
    return out


def _run(job: Job) -> Tuple[Job, Dict[str, object]]:
    """Fly one job; return ``{window: metrics}`` or ``{'error': reason}``."""
    table, name, dist, method, sensor, seed, ideal_features, ideal_plant = job
    scn = load_scenario(name)
    opts = RunOptions(method=method, disturbance=dist or None, seed=seed,
                      ideal_features=ideal_features, ideal_plant=ideal_plant,
                      force_sensor=sensor)
    try:
        if table == 'V':
            from uam_sim.eval.teach_run import task_a
            res = task_a(scn, None, opts)
            arrays, flown = res.log.arrays(), res.scenario
            transitions = res.log.transitions
        else:
            log = run_closed_loop(scn, opts)
            arrays, flown, transitions = log.arrays(), scn, log.transitions
        series = series_from_arrays(arrays, flown)
        return job, {w: compute_metrics(series, skip) for w, skip in WINDOWS.items()}
    except (MetricsError, ValueError) as exc:
        reason = str(exc)
        if table != 'V':
            last = [f'{t:.1f} s {r}' for t, _, r in transitions[1:3]]
            reason += ' (' + '; '.join(last) + ')' if last else ''
        return job, {'error': reason}


def _cell(runs: List[Dict[str, object]], window: str, col: str) -> str:
    good = [r[window][col] for r in runs if 'error' not in r]
    if not good:
        return '-'
    return (f'{np.mean([g["rmse"] for g in good]):.4f} / '
            f'{np.mean([g["std"] for g in good]):.4f}')


def _row(label: str, runs: List[Dict[str, object]], window: str) -> str:
    failed = sum('error' in r for r in runs)
    tag = f' ({failed}/{len(runs)} never slid)' if failed else ''
    return f'| {label}{tag} | ' + ' | '.join(_cell(runs, window, c) for c in COLUMNS) + ' |'


def _paper_row(label: str, paper: Dict[str, Tuple[float, float]]) -> str:
    return f'| *{label}* | ' + ' | '.join(
        f'*{paper[c][0]:.4f} / {paper[c][1]:.4f}*' if isinstance(paper[c], tuple)
        else f'*{paper[c]:.4f}*' for c in COLUMNS) + ' |'


def _means(runs: List[Dict[str, object]], window: str = 'steady') -> Optional[Dict[str, float]]:
    good = [r for r in runs if 'error' not in r]
    if not good:
        return None
    return {c: float(np.mean([r[window][c]['rmse'] for r in good])) for c in COLUMNS}


def _targets(res: Dict[Tuple, List[Dict[str, object]]]) -> List[str]:
    """Check the issue's targets (steady window, RMSE); one line each, with the gap."""
    lines = []

    def check(what: str, ours: Optional[Dict[str, float]], bound: Dict[str, float],
              strict: bool = False) -> None:
        if ours is None:
            lines.append(f'- MISSED {what}: no run slid')
            return
        over = [f'{c} {ours[c]:.4f} vs {bound[c]:.4f}' for c in COLUMNS
                if (ours[c] >= bound[c] if strict else ours[c] > bound[c])]
        lines.append(f'- {"met" if not over else "MISSED"} {what}'
                     + ('' if not over else ': ' + ', '.join(over)))

    task_b = ('VI', '', 'proposed', 'xyz') in res       # the targets are on the xyz sensor
    if not any(key[0] == 'II' for key in res):
        return _task_b_targets(res) if task_b else lines
    for dist in ('time_varying', 'constant', 'random'):
        paper = {c: PAPER_TABLE_II[dist][c][0] for c in COLUMNS}
        prop = _means(res.get(('II', dist, 'proposed', 'xyz'), []))
        check(f'xyz, {dist}: proposed <= paper Table II', prop, paper)
        noobs = _means(res.get(('II', dist, 'no_observer', 'xyz'), []))
        if noobs is None:
            lines.append(f'- met xyz, {dist}: proposed better than no_observer (no_observer '
                         'never slid)' if prop is not None else
                         f'- MISSED xyz, {dist}: neither slid')
        else:
            check(f'xyz, {dist}: proposed < no_observer', prop, noobs, strict=True)
    paper = {c: PAPER_TABLE_II['time_varying'][c][0] for c in COLUMNS}
    if ('II', 'time_varying', 'proposed_ff', 'normal') in res:
        check('normal, time_varying: proposed_ff <= paper Table II',
              _means(res[('II', 'time_varying', 'proposed_ff', 'normal')]), paper)
    if task_b:
        lines += _task_b_targets(res)
    return lines


def _task_b_targets(res: Dict[Tuple, List[Dict[str, object]]]) -> List[str]:
    """Check issue 19's Task B targets (xyz sensor, steady window, mean RMSE over seeds)."""
    lines = []
    prop = _means(res.get(('VI', '', 'proposed', 'xyz'), []))
    noobs = _means(res.get(('VI', '', 'no_observer', 'xyz'), []))
    paper_p, paper_n = PAPER_TABLE_VI['proposed'], PAPER_TABLE_VI['no_observer']
    if noobs is None or prop is None:
        lines.append('- MISSED Task B: ' + ('no_observer' if noobs is None else 'proposed')
                     + ' never slid')
        return lines
    for c in ('qx_cm', 'qy_cm'):
        ratio = noobs[c] / paper_n[c][0]
        lines.append(f'- {"met" if 0.6 <= ratio <= 1.6 else "MISSED"} Task B calibration: '
                     f'no_observer {c} {noobs[c]:.4f} = {ratio:.2f} x paper '
                     f'{paper_n[c][0]:.4f} (within [0.6, 1.6])')
    for c in ('qx_cm', 'qy_cm', 'fez_n'):
        ok = prop[c] <= paper_p[c][0]
        lines.append(f'- {"met" if ok else "MISSED"} Task B: proposed {c} {prop[c]:.4f} <= '
                     f'paper {paper_p[c][0]:.4f}'
                     + ('' if ok else f' (by {prop[c] / paper_p[c][0]:.2f} x)'))
    for c in ('qx_cm', 'qy_cm'):
        ours, paper = prop[c] / noobs[c], paper_p[c][0] / paper_n[c][0]
        lines.append(f'- {"met" if ours <= paper else "MISSED"} Task B: proposed / no_observer '
                     f'{c} {ours:.2f} <= paper {paper:.2f}')
    return lines


def _table_v(res: Dict[Tuple, List[Dict[str, object]]], head: str, sensor: str,
             window: str) -> List[str]:
    out = ['Table V, paper_experiment_a, Task A (taught rectangle, disturbance N(0, 0.1) '
           'band-limited):', '', head]
    for m in TABLE_V_METHODS:
        out.append(_row(m, res.get(('V', '', m, sensor), []), window))
    return out + [_paper_row('paper, proposed', PAPER_TABLE_V), '']


def _table_vi(res: Dict[Tuple, List[Dict[str, object]]], head: str, sensor: str,
              window: str) -> List[str]:
    out = ['Table VI, paper_experiment_b, Task B (the calibrated fan, docs/paper_tables.md):',
           '', head]
    for m in TABLE_VI_METHODS:
        out.append(_row(m, res.get(('VI', '', m, sensor), []), window))
    for m in ('proposed', 'ref23', 'no_observer'):
        out.append(_paper_row(f'paper, {m}', PAPER_TABLE_VI[m]))
    return out + ['']


def render(results: List[Tuple[Job, Dict[str, object]]], seeds: int, ideal_features: bool,
           ideal_plant: bool, elapsed_s: float) -> str:
    """Return the Markdown document of all tables."""
    res: Dict[Tuple, List[Dict[str, object]]] = {}
    for job, r in results:
        table, _, dist, method, sensor = job[:5]
        res.setdefault((table, dist, method, sensor), []).append(r)
    feats = 'ideal features (true corners + 0.3 px)' if ideal_features else 'rendered pixels'
    plant = 'ideal plant (realism off)' if ideal_plant else 'realism on (scenario defaults)'
    out = [f'Seeds 0..{seeds - 1} per row, {feats}, {plant}; headless runner '
           f'(`benchmarks/paper_tables.py`, {elapsed_s:.0f} s). Cells: mean RMSE / mean STD '
           'over the seeds that slid; x, y, z, qx, qy in cm, fez in N. Paper rows in italics.',
           '']
    head = '| method | ' + ' | '.join(HEAD) + ' |\n|---|' + '---|' * len(HEAD)

    def flown(table: str, sensor: str) -> bool:
        return any(key[0] == table and key[3] == sensor for key in res)

    for window in WINDOWS:
        wtext = WINDOW_TEXT[window]
        for sensor in SENSORS:
            if not any(key[3] == sensor for key in res):
                continue
            out.append(f'### Window {window} ({wtext}), force sensor {sensor}')
            out.append('')
            for dist in ('time_varying', 'constant', 'random') if flown('II', sensor) else ():
                out.append(f'Table II, paper_sim, {dist}:')
                out.append('')
                out.append(head)
                for m in TABLE_II_METHODS:
                    out.append(_row(m, res.get(('II', dist, m, sensor), []), window))
                out.append(_paper_row('paper, proposed', PAPER_TABLE_II[dist]))
                out.append('')
            if flown('III', sensor):
                out.append('Table III, paper_sim, time_varying (proposed, proposed_ff, '
                           'no_observer: Table II above):')
                out.append('')
                out.append(head)
                for m in TABLE_III_METHODS:
                    out.append(_row(m, res.get(('III', 'time_varying', m, sensor), []),
                                    window))
                for m in TABLE_III_METHODS:
                    out.append(_paper_row(f'paper, {m} (RMSE)', PAPER_TABLE_III[m]))
                out.append('')
            if flown('V', sensor):
                out += _table_v(res, head, sensor, window)
            if flown('VI', sensor):
                out += _table_vi(res, head, sensor, window)
    out.append('### Targets (issues 10 and 19; steady window, mean RMSE)')
    out.append('')
    out += _targets(res)
    failures = [(job, r['error']) for job, r in results if 'error' in r]
    if failures:
        out.append('')
        out.append('### Runs that never slid')
        out.append('')
        seen = set()
        for job, err in failures:
            key = (job[0], job[2], job[3], job[4])
            if key in seen:
                continue
            seen.add(key)
            n = sum(1 for j, _ in failures if (j[0], j[2], j[3], j[4]) == key)
            out.append(f'- Table {job[0]} {job[2] or job[1]} {job[3]} {job[4]}: {n} seed(s); '
                       f'seed {job[5]}: {err}')
    return '\n'.join(out) + '\n'


def main(argv: Optional[List[str]] = None) -> int:
    """Run the tables (module doc); return 0, or 2 for bad options."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seeds', type=int, default=5, help='seeds per row (>= 1; 5 by default)')
    ap.add_argument('--jobs', type=int, default=os.cpu_count() or 1, help='parallel runs')
    ap.add_argument('--out', help='write the Markdown here too')
    ap.add_argument('--features', choices=('pixels', 'ideal'), default='pixels')
    ap.add_argument('--ideal-plant', action='store_true', help='switch realism off')
    ap.add_argument('--tables', default=','.join(TABLES),
                    help='comma-separated tables to fly (default: II,III,V,VI)')
    ap.add_argument('--sensors', default=','.join(SENSORS),
                    help='comma-separated force sensors (default: xyz,normal)')
    ap.add_argument('--scheduler', default='', metavar='local|ADDRESS',
                    help='run on dask: a LocalCluster of --jobs workers, or a scheduler '
                         'address (default: a local process pool)')
    args = ap.parse_args(argv)
    tables = tuple(t.strip() for t in args.tables.split(',') if t.strip())
    sensors = tuple(t.strip() for t in args.sensors.split(',') if t.strip())
    if args.seeds < 1 or args.jobs < 1 or not tables or set(tables) - set(TABLES) or \
            not sensors or set(sensors) - set(SENSORS):
        print('paper_tables: --seeds and --jobs must be >= 1, --tables among '
              f'{",".join(TABLES)}, --sensors among {",".join(SENSORS)}', file=sys.stderr)
        return 2
    ideal = args.features == 'ideal'
    jobs = _jobs(args.seeds, ideal, args.ideal_plant, tables, sensors)
    t0 = time.time()
    try:
        results = map_runs(_run, jobs, args.scheduler, args.jobs)
    except CampaignError as exc:
        print(f'paper_tables: {exc}', file=sys.stderr)
        return 2
    doc = render(results, args.seeds, ideal, args.ideal_plant, time.time() - t0)
    print(doc)
    if args.out:
        with open(args.out, 'w', encoding='utf-8') as f:
            f.write(doc)
    return 0


if __name__ == '__main__':
    sys.exit(main())
