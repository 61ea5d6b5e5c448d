"""Fault matrix: ``uam-graph --fault ...`` case after case, one Markdown table of the results.

Cases (each fault in POSITIONING, CONTACT and SLIDING, at ``PHASE+offset``):
- ``stop``: SIGSTOP of each node for 0.5 s and for 3 s;
- ``kill``: SIGKILL of each node, with ``--respawn``;
- ``respawn``: the vehicle nodes that carry the flight's state restarted together:
  hybrid_controller and mavlink_bridge killed at once, and the whole vehicle side
  (``--composed``, the ``onboard`` process) killed, each with ``--respawn``: they must rejoin
  (a respawned controller ends in HANDOVER, not IDLE; the autopilot's hold flies);
- ``link``: the MAVLink link between bridge and sim silent for 2 s (``--stack px4|mavros``:
  the stand-in's uXRCE-DDS agent / MAVROS serial link stalled for 2 s, ``--fault link:sim``);
- ``camera``: the camera at 10 Hz for 3 s;
- ``busy``: one and two competing busy loops for the whole flight (no fault);
- ``baseline``: one fault-free run with a ``mark`` at each phase: the mission's own motion in
  the 10 s after each instant (the flyaway allowance) and the fault-free peak force.

    python benchmarks/fault_matrix.py [--only stop,kill,respawn,link,camera,busy] [--nodes a,b]
        [--phases POSITIONING,CONTACT,SLIDING] [--stack mavlink|px4|mavros] [--quick] [--cap S]
        [--out FILE] [--list]

``--stack`` flies every case on that drone stack (``uam-graph --stack``); ``bridge`` in
``--nodes`` names the stack's bridge (``mavlink_bridge``, ``px4_bridge``, ``mavros_bridge``):
``--stack px4 --only stop,link --nodes bridge`` are the link-silent and bridge-stop rows.

Each case is one ``uam-graph --isolated`` run capped at ``--cap`` seconds of flight, run one
after the other. Columns: final controller mode (and the autopilot's mode at the end), peak
contact force ``|f|`` from the fault on (N; the whole flight for busy and baseline rows),
the largest distance from the ground-truth position at the fault over the next 10 s (m;
the baseline's figure for the same instant in brackets), whether ``fcu/state`` showed a
hold / land mode after OFFBOARD (a hand-over), the autopilot's own hold drift (when the sim
exposes its estimate), and the checks: no flyaway (distance <= 0.5 m beyond the baseline's
motion plus the hold drift), peak force <= 2 h* (10 N on paper_sim), no process left
behind (every pid the run printed is gone), and the end (DONE, or the autopilot holding: a
hand-over; a respawned controller must have rejoined: not IDLE; without DONE, where the
vehicle ended up counts like the window, ``end`` in the distance column). ``--quick`` flies
the short paper_sim of the graph test (stand-off 5 cm, start 4 cm from it, 4 s of sliding).
Progress goes to stderr; stdout gets the table, a legend and the total wall time. Always exits 0 (a
benchmark reports, tests assert).
"""

import argparse
import json
import os
import pathlib
import sys
import tempfile
import time
from typing import Dict, List, Optional, Sequence

NODES = ('sim', 'tag_detector', 'image_moments', 'disturbance_observer', 'hybrid_controller',
         'mavlink_bridge')
PHASES = ('POSITIONING', 'CONTACT', 'SLIDING')
KINDS = ('stop', 'kill', 'respawn', 'link', 'camera', 'busy')
STACKS = ('mavlink', 'px4', 'mavros')
BRIDGE = 'bridge'            # in --nodes: the stack's bridge
# Seconds after the phase's entry: inside it on the full and on the short scenario.
OFFSETS = {'POSITIONING': 1.5, 'CONTACT': 0.5, 'SLIDING': 1.5}
QUICK_OFFSETS = {'POSITIONING': 0.5, 'CONTACT': 0.3, 'SLIDING': 1.0}
STOP_S = (0.5, 3.0)
LINK_S = 2.0
CAMERA_S = 3.0
FLYAWAY_M = 0.5


class Case:
    """One run: a name, the ``uam-graph`` fault arguments and the phase it targets."""

    def __init__(self, name: str, args: List[str], phase: Optional[str] = None) -> None:
        self.name = name
        self.args = args
        self.phase = phase


def bridge_of(stack: str) -> str:
    """Return the bridge node of ``stack``."""
    return f'{stack}_bridge'


def build_cases(kinds: Sequence[str], nodes: Sequence[str], phases: Sequence[str],
                offsets: Dict[str, float], stack: str = 'mavlink') -> List[Case]:
    """Return the selected cases in run order (``nodes`` may say ``bridge``)."""
    bridge = bridge_of(stack)
    nodes = [bridge if n in (BRIDGE, 'mavlink_bridge') else n for n in nodes]
    cases = []
    for phase in phases:
        at = f'{phase}+{offsets[phase]:g}'
        if 'stop' in kinds:
            for node in nodes:
                for for_s in STOP_S:
                    cases.append(Case(f'stop {node} {for_s:g} s @ {at}',
                                      ['--fault', f'stop:{node}:{at}:{for_s:g}'], phase))
        if 'kill' in kinds:
            for node in nodes:
                cases.append(Case(f'kill {node} + respawn @ {at}',
                                  ['--fault', f'kill:{node}:{at}', '--respawn'], phase))
        if 'respawn' in kinds:
            cases.append(Case(f'kill hybrid_controller + {bridge} + respawn @ {at}',
                              ['--fault', f'kill:hybrid_controller:{at}', '--fault',
                               f'kill:{bridge}:{at}', '--respawn'], phase))
            cases.append(Case(f'kill onboard (composed) + respawn @ {at}',
                              ['--composed', '--fault', f'kill:onboard:{at}', '--respawn'],
                              phase))
        if 'link' in kinds:
            cases.append(Case(f'link silent {LINK_S:g} s @ {at}',
                              ['--fault', f'link:{bridge}:{at}:{LINK_S:g}'], phase))
        if 'camera' in kinds:
            cases.append(Case(f'camera 10 Hz {CAMERA_S:g} s @ {at}',
                              ['--fault', f'camera:sim:{at}:{CAMERA_S:g}'], phase))
    if 'busy' in kinds:
        for n in (1, 2):
            cases.append(Case(f'{n} busy loop{"s" if n > 1 else ""}, whole flight',
                              ['--busy', str(n)]))
    return cases


def baseline_case(phases: Sequence[str], offsets: Dict[str, float]) -> Case:
    """Return the fault-free run with a mark at each phase."""
    args = []
    for phase in phases:
        args += ['--fault', f'mark:-:{phase}+{offsets[phase]:g}']
    return Case('baseline (no fault)', args)


def short_scenario(folder: str) -> str:
    """Write the graph test's short paper_sim into ``folder``; return its path."""
    from uam_sim.bringup.short_scenario import write_short_paper_sim

    return str(write_short_paper_sim(folder, duration_s=None))   # paper_sim's duration_s


def run_case(case: Case, scenario: str, cap_s: float, log_dir: str,
             stack: str = 'mavlink') -> Dict[str, object]:
    """Fly one case; return its summary with ``left`` (pids still alive) and ``code``."""
    from uam_sim.bringup.client import GraphProcess, pid_alive

    graph = GraphProcess(['--scenario', scenario, '--isolated', '--duration', f'{cap_s:g}',
                          '--log-dir', log_dir, '--stack', stack, *case.args])
    try:
        code = graph.wait(cap_s + 90.0)       # start-up and shutdown on top of the flight
    finally:
        graph.stop()
    summary = graph.summary()
    pids = graph.all_pids() + [graph.proc.pid]
    left = [p for p in pids if pid_alive(p)]
    out: Dict[str, object] = dict(summary or {'error': ' | '.join(graph.lines[-6:])})
    out.update({'code': code, 'left': left})
    return out


def _fmt(value: Optional[float], digits: int = 2) -> str:
    return '–' if value is None else f'{value:.{digits}f}'


def row(case: Case, res: Dict[str, object], nominal: Dict[str, float]) -> List[str]:
    """Return the table row of one case."""
    from uam_sim.bringup.faults import judge

    if 'error' in res:
        return [case.name, 'no summary', '–', '–', '–', '–', '–', '–',
                'yes' if not res['left'] else f'NO {res["left"]}', 'FAIL',
                f'FAIL: {res["error"][:80]}']
    limit = 2.0 * float(res.get('h_star_n') or 5.0)
    faults = [f for f in res.get('faults', []) if f.get('kind') != 'mark']
    fault = faults[0] if faults else None
    nom = nominal.get(case.phase, 0.0) if case.phase else 0.0
    if fault is not None:
        peak = fault.get('peak_after_n')
        dist = fault.get('max_dist_m')
        summary = dict(res, peak_force_n=peak)
    else:
        peak, dist, summary = res.get('peak_force_n'), None, dict(res, faults=[])
    checks = judge(summary, limit, FLYAWAY_M, nom)
    procs_ok = not res['left']
    fired = fault is None or fault.get('fired')
    ok = checks['ok'] and procs_ok and fired
    fcu = res.get('fcu_mode_final') or '–'
    drift = res.get('hold_drift_m')
    why = [name for name, good in (('flyaway', checks['flyaway']), ('force', checks['force']),
                                   ('processes', procs_ok), ('end', checks['ended']),
                                   ('rejoin', checks['rejoined']),
                                   ('fault never fired', fired)) if not good]
    dist_txt = '–' if dist is None else f'{dist:.2f} ({nom:.2f})'
    if dist is not None and checks.get('end_dist_m') is not None and \
            res.get('final_mode') != 'DONE':
        dist_txt += f', end {checks["end_dist_m"]:.2f}'
    marks = [f for f in res.get('faults', []) if f.get('kind') == 'mark']
    if marks:          # the baseline: the mission's own motion after each instant
        dist_txt = ' / '.join(f'{f["spec"].split(":")[2]} {_fmt(f.get("max_dist_m"))}'
                              for f in marks)
    return [case.name, f'{res.get("final_mode") or "–"} ({fcu})', _fmt(peak, 1), dist_txt,
            'yes' if res.get('handover') else 'no',
            _fmt(drift) if drift is not None else 'n/a',
            ('ok' if checks['flyaway'] else 'FAIL') if dist is not None else 'n/a',
            'ok' if checks['force'] else 'FAIL', 'ok' if procs_ok else f'FAIL {res["left"]}',
            'ok' if checks['ended'] and checks['rejoined'] else 'FAIL',
            'PASS' if ok else 'FAIL: ' + ', '.join(why)]


HEADER = ['case', 'final mode (autopilot)', 'peak force N', 'max dist 10 s m (baseline)',
          'hand-over', 'hold drift m', 'no flyaway', 'force <= 2h*', 'no process left',
          'end', 'verdict']


def table(rows: List[List[str]]) -> str:
    """Return the rows as one Markdown table."""
    lines = ['| ' + ' | '.join(HEADER) + ' |', '|' + '---|' * len(HEADER)]
    lines += ['| ' + ' | '.join(r) + ' |' for r in rows]
    return '\n'.join(lines)


def _csv(text: str, allowed: Sequence[str], what: str) -> List[str]:
    items = [t.strip() for t in text.split(',') if t.strip()]
    bad = [t for t in items if t not in allowed]
    if bad:
        raise SystemExit(f'fault_matrix: unknown {what} {bad}; choose from {list(allowed)}')
    return items


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the selected cases one after the other; print the table; return 0."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--only', default=','.join(KINDS), help=f'kinds, from {",".join(KINDS)}')
    ap.add_argument('--nodes', default=','.join(NODES),
                    help=f'nodes for stop and kill ({BRIDGE}: the bridge of --stack)')
    ap.add_argument('--stack', default='mavlink', choices=STACKS,
                    help='the drone stack of every case (uam-graph --stack)')
    ap.add_argument('--phases', default=','.join(PHASES), help='phases the faults hit')
    ap.add_argument('--quick', action='store_true',
                    help="the graph test's short paper_sim (about half the time per case)")
    ap.add_argument('--scenario', default='paper_sim', help='scenario (without --quick)')
    ap.add_argument('--cap', type=float, default=60.0, help='flight seconds per case (cap)')
    ap.add_argument('--no-baseline', action='store_true',
                    help='skip the fault-free run (no allowance for the mission motion)')
    ap.add_argument('--out', default=None, help='also write the table to this file')
    ap.add_argument('--keep-logs', default=None, metavar='DIR',
                    help='keep each case node logs and summary under DIR')
    ap.add_argument('--list', action='store_true', help='list the cases and exit')
    args = ap.parse_args(argv)
    kinds = _csv(args.only, KINDS, 'kind')
    nodes = _csv(args.nodes, NODES + (BRIDGE,), 'node')
    phases = _csv(args.phases, PHASES, 'phase')
    offsets = QUICK_OFFSETS if args.quick else OFFSETS
    cases = build_cases(kinds, nodes, phases, offsets, args.stack)
    if not args.no_baseline:
        cases.insert(0, baseline_case(phases, offsets))
    if args.list:
        for case in cases:
            print(f'{case.name}: uam-graph {" ".join(case.args)}')
        return 0
    t0 = time.monotonic()
    rows: List[List[str]] = []
    nominal: Dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix='fault_matrix_') as tmp:
        scenario = short_scenario(tmp) if args.quick else args.scenario
        logs_root = pathlib.Path(args.keep_logs or tmp)
        for i, case in enumerate(cases):
            print(f'[{i + 1}/{len(cases)}] {case.name}: uam-graph {" ".join(case.args)} '
                  f'(load {os.getloadavg()[0]:.1f})', file=sys.stderr, flush=True)
            t_case = time.monotonic()
            log_dir = logs_root / f'case_{i:02d}'
            res = run_case(case, scenario, args.cap, str(log_dir), args.stack)
            if args.keep_logs:
                (log_dir / 'summary.json').write_text(json.dumps(res, indent=1, sort_keys=True))
            if case.name.startswith('baseline') and 'error' not in res:
                for f, phase in zip(res.get('faults', []), phases):
                    if f.get('max_dist_m') is not None:
                        nominal[phase] = float(f['max_dist_m'])
            rows.append(row(case, res, nominal))
            print(f'    -> {rows[-1][1]}, peak {rows[-1][2]} N, dist {rows[-1][3]}, '
                  f'{rows[-1][-1]} ({time.monotonic() - t_case:.0f} s)',
                  file=sys.stderr, flush=True)
    text = table(rows)
    scen = 'paper_sim short (--quick)' if args.quick else args.scenario
    legend = (f'Scenario {scen}, stack {args.stack}, each case capped at {args.cap:g} s of '
              'flight; '
              'peak force: |contact_wrench| from the fault on (whole flight for busy and '
              'baseline); max dist: from the ground-truth position at the fault, over the next '
              '10 s (in brackets: the fault-free run at the same instant, the allowance); hold '
              'drift: how far the autopilot estimate moved against the truth over that window '
              '(ground_truth/autopilot_estimate; added to the allowance; n/a without a fault '
              'window). A respawned sim is a new world (plant back at the start pose, a fresh '
              'disarmed autopilot), so its distance is that jump.')
    print(text)
    print()
    print(legend)
    wall = time.monotonic() - t0
    print(f'total wall time {wall:.0f} s for {len(cases)} cases')
    if args.out:
        pathlib.Path(args.out).write_text(text + '\n\n' + legend + '\n\n'
                                          f'total wall time {wall:.0f} s for {len(cases)} '
                                          'cases\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
