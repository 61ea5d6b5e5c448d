"""Benchmark: start the graph N times in a row beside a busy process; count the starts to DONE.

Each run is one ``uam-graph --isolated --busy B`` of a short ``paper_sim`` (the stand-off
5 cm, the start 4 cm from it, a 4 s slide: the flight is short, the point is the start),
through the bridge (the default actuation), one process per node (``separate``) and with
``--composed`` (the vehicle side in one ``onboard`` process). A run counts as a start that
reached DONE when uam-graph exits 0 with ``final_mode`` DONE in its ``summary``. Every
other run prints its reason: ``did not start:`` and the ``uam-graph: ...`` line (a start-up
step that timed out or was refused, naming what was missing), a node that died, or
``started, then`` the mode it ended in and its mode sequence (a failsafe in flight, not a
start-up failure); the logs of a failed run are kept (``--keep-dir``).

    python benchmarks/bench_startup.py [--runs 20] [--layouts separate,composed]
                                       [--busy 1] [--timeout 240] [--keep-dir DIR]

Per run: ``start`` = seconds from the supervisor's first mode line to ``controller/start``
accepted (``summary.flight_start_s``), ``wall`` = the whole run. Target: every start reaches
DONE (20/20 per layout). Always exits 0 (benchmarks report, tests assert).
"""

import argparse
import os
import pathlib
import shutil
import sys
import tempfile
import time
from typing import Dict, List, Optional, Tuple

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]


def short_scenario(folder: pathlib.Path) -> pathlib.Path:
    """Write paper_sim with a 5 cm stand-off, the start 4 cm from it and a 4 s slide."""
    from uam_sim.bringup.short_scenario import write_short_paper_sim

    return write_short_paper_sim(folder, 'paper_sim_startup', duration_s=40.0)


def _reason(lines: List[str], summary: Optional[Dict[str, object]], code: int) -> str:
    """Return why a run did not reach DONE, from its stdout lines and summary."""
    for prefix in ('uam-graph: ', 'node ', 'stopping on signal'):
        hits = [ln for ln in lines if ln.startswith(prefix)]
        if hits:
            return 'did not start: ' + hits[0] if prefix == 'uam-graph: ' else hits[0]
    if summary is None:
        return f'no summary (exit code {code}); last lines: ' + ' | '.join(lines[-4:])
    tail = [ln for ln in lines if ln.startswith(('duration ', 'run settled'))]
    modes = ' > '.join(m for _, m in summary.get('modes', []))
    started = any(ln.startswith('controller/start: ') for ln in lines)
    return ('started, then ' if started else 'did not start: ') + (
        tail[0] if tail else f'exit code {code}') + f'; modes {modes or "none"}'


def run_once(scenario: pathlib.Path, layout: str, busy: int, log_dir: pathlib.Path,
             timeout_s: float) -> Tuple[bool, str, Optional[float], float]:
    """Fly one start; return ``(reached DONE, reason or '', start s, wall s)``."""
    from uam_sim.bringup.client import GraphProcess

    args = ['--isolated', '--scenario', str(scenario), '--busy', str(busy),
            '--log-dir', str(log_dir)]
    if layout == 'composed':
        args.append('--composed')
    t0 = time.monotonic()
    graph = GraphProcess(args)
    code = graph.wait(timeout_s)
    wall = time.monotonic() - t0
    summary = graph.summary()
    done = code == 0 and summary is not None and summary.get('final_mode') == 'DONE'
    start = summary.get('flight_start_s') if summary else None
    return done, '' if done else _reason(graph.lines, summary, code), start, wall


def main(argv=None) -> int:
    """Command-line entry; always returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--runs', type=int, default=20, help='starts per layout')
    ap.add_argument('--layouts', default='separate,composed',
                    help='comma-separated: separate, composed')
    ap.add_argument('--busy', type=int, default=1, help='competing busy loops per run')
    ap.add_argument('--timeout', type=float, default=240.0, help='s per run before SIGINT')
    ap.add_argument('--keep-dir', default=None,
                    help='keep the logs of failed runs here (default: a temporary folder '
                    'that is kept only when a run failed)')
    args = ap.parse_args(argv)
    layouts = [x.strip() for x in args.layouts.split(',') if x.strip()]
    bad = [x for x in layouts if x not in ('separate', 'composed')]
    if bad or args.runs < 1:
        print(f'bench_startup: bad --layouts {bad} or --runs {args.runs}')
        return 0
    work = pathlib.Path(tempfile.mkdtemp(prefix='bench_startup_'))
    keep = pathlib.Path(args.keep_dir) if args.keep_dir else work
    scenario = short_scenario(work)
    print(f'bench_startup: {args.runs} starts per layout of a short paper_sim (4 s slide) '
          f'through the bridge, beside {args.busy} busy loop(s); load average '
          f'{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs', flush=True)
    totals = {}
    failed_any = False
    for layout in layouts:
        ok, starts = 0, []
        for i in range(1, args.runs + 1):
            log_dir = work / f'{layout}_{i:02d}'
            done, reason, start, wall = run_once(scenario, layout, args.busy, log_dir,
                                                 args.timeout)
            start_text = '-' if start is None else f'{start:.1f} s'
            if done:
                ok += 1
                starts.append(float(start))
                shutil.rmtree(log_dir, ignore_errors=True)
                print(f'  {layout:8s} {i:2d}: DONE   start {start_text}, wall {wall:.1f} s',
                      flush=True)
                continue
            failed_any = True
            kept = keep / log_dir.name
            if kept != log_dir:
                kept.parent.mkdir(parents=True, exist_ok=True)
                shutil.move(str(log_dir), str(kept))
            print(f'  {layout:8s} {i:2d}: FAILED start {start_text}, wall {wall:.1f} s: '
                  f'{reason} (logs {kept})', flush=True)
        totals[layout] = (ok, starts)
    for layout, (ok, starts) in totals.items():
        timing = (f'; start p50 {np.percentile(starts, 50):.1f} s, max {max(starts):.1f} s'
                  if starts else '')
        flag = '' if ok == args.runs else '   MISSED'
        print(f'{layout}: {ok}/{args.runs} starts reached DONE{timing}{flag}', flush=True)
    if not failed_any and not args.keep_dir:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
