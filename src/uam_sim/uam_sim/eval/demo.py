"""``uam-demo``: the main job of ``make demo``.

1. ``uam-graph --scenario paper_sim --isolated --bag OUT/bag``: every node as its own
   process over DDS on a private domain, flying through the MAVLink bridge and the
   simulated autopilot, recorded into a rosbag2 (MCAP) bag;
2. ``uam-eval --bag OUT/bag --plots OUT/plots --report OUT/report``: the paper's table of
   that bag, its figures (with ``scene_3d.png``, the flight in 3D) and the inspection report
   (``OUT/report/index.html``, one self-contained page).

``--headless`` runs the single-process evaluation (``uam-eval``) instead of the graph.
"""

import argparse
import os
import subprocess
import sys
from typing import Optional, Sequence


def _exe(name: str) -> str:
    here = os.path.dirname(os.path.abspath(sys.executable))
    path = os.path.join(here, name)
    return path if os.path.exists(path) else name


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the demo; return the exit code of the first step that failed, or 0."""
    p = argparse.ArgumentParser(prog='uam-demo', description=__doc__.split('\n')[0])
    p.add_argument('--out', default='demo_out', help='output folder (bag, plots, JSON)')
    p.add_argument('--scenario', default='paper_sim')
    p.add_argument('--duration', type=float, default=None, help='graph run time, s')
    p.add_argument('--actuation', choices=('mavlink', 'force'), default='mavlink')
    p.add_argument('--headless', action='store_true', help='single-process evaluation only')
    ns = p.parse_args(argv)
    os.makedirs(ns.out, exist_ok=True)
    plots = os.path.join(ns.out, 'plots')
    if ns.headless:
        cmd = [_exe('uam-eval'), '--scenario', ns.scenario, '--json',
               os.path.join(ns.out, 'headless.json'), '--plots', plots]
        print('$ ' + ' '.join(cmd), flush=True)
        return subprocess.call(cmd)
    bag = os.path.join(ns.out, 'bag')
    if os.path.exists(bag):
        import shutil
        shutil.rmtree(bag)
    cmd = [_exe('uam-graph'), '--scenario', ns.scenario, '--isolated', '--bag', bag,
           '--actuation', ns.actuation]
    if ns.duration is not None:
        cmd += ['--duration', str(ns.duration)]
    print('$ ' + ' '.join(cmd), flush=True)
    rc = subprocess.call(cmd)
    if rc != 0:
        print(f'uam-demo: uam-graph exited with {rc}', file=sys.stderr)
        return rc
    cmd = [_exe('uam-eval'), '--bag', bag, '--scenario', ns.scenario, '--plots', plots,
           '--json', os.path.join(ns.out, 'bag_metrics.json'),
           '--report', os.path.join(ns.out, 'report')]
    print('$ ' + ' '.join(cmd), flush=True)
    return subprocess.call(cmd)


if __name__ == '__main__':
    sys.exit(main())
