"""Calibrate Task B's fan on the paper's no-observer row only (Table VI), and print it.

    .venv/bin/python benchmarks/calibrate_fan.py [--seeds 3] [--jobs 2] [--probe 0.05]
                                                 [--tau 1.0]

The fan of ``config/scenarios/paper_experiment_b.yaml`` is a zero-mean band-limited force
per world axis (``disturbance.gust.turbulence_std_xyz_n``). Each axis drives one column of
``no_observer`` (the paper's "proposed without observer"): ``Y_W`` (``-x_v``, along the
board) qx, ``Z_W`` (``-y_v``) qy, ``X_W`` (the board normal) the STD of fez. The loop is
linear about the contact, so each column's variance is a floor (image and force-sensor
noise, the vehicle's errors: the fan off) plus the fan's share, which grows with its
variance: ``col^2 = floor^2 + (g sigma)^2``. Two flights per seed, the fan off and at
``--probe`` N on every axis, give ``floor`` and ``g`` per column; the calibrated amplitude
is ``sigma = sqrt(paper^2 - floor^2) / g`` with the paper's RMSE of qx and qy and STD of
fez (fez's RMSE carries the paper's 0.52 N offset, a sensor bias the simulation does not
invent). A third flight at the calibrated amplitudes checks the result. Nothing but
``no_observer`` is flown: the other rows of Table VI stay predictions.
"""

import argparse
from concurrent.futures import ProcessPoolExecutor
import dataclasses
import math
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from uam_sim.eval.bag_eval import series_from_arrays
from uam_sim.eval.metrics import compute_metrics, MetricsError
from uam_sim.eval.runner import run_closed_loop, RunOptions
from uam_sim.world.scenario import load_scenario

SCENARIO = 'paper_experiment_b'
# Table VI, proposed without observer: qx RMSE, qy RMSE (cm), fez STD (N)
PAPER_NO_OBSERVER = {'qx_cm': 0.7951, 'qy_cm': 0.4542, 'fez_n': 0.2558}
# the world axis of the fan that drives each column (R_v: x_v = -Y_W, y_v = -Z_W, z_v = X_W)
AXIS_OF = {'qx_cm': 1, 'qy_cm': 2, 'fez_n': 0}
STAT_OF = {'qx_cm': 'rmse', 'qy_cm': 'rmse', 'fez_n': 'std'}


def fly(std_xyz: Sequence[float], seed: int, tau_s: Optional[float] = None
        ) -> Optional[Dict[str, float]]:
    """Return no_observer's columns on Task B with the fan at ``std_xyz`` N (None: no slide)."""
    scn = load_scenario(SCENARIO)
    gust = dataclasses.replace(scn.gust, turbulence_std_xyz_n=tuple(float(x) for x in std_xyz),
                               turbulence_tau_s=scn.gust.turbulence_tau_s if tau_s is None
                               else float(tau_s))
    scn = dataclasses.replace(scn, gust=gust)
    log = run_closed_loop(scn, RunOptions(method='no_observer', seed=seed))
    try:
        m = compute_metrics(series_from_arrays(log.arrays(), scn))
    except MetricsError:
        return None
    return {c: float(m[c][STAT_OF[c]]) for c in PAPER_NO_OBSERVER}


def _fly(args: Tuple[Tuple[float, float, float], int, Optional[float]]):
    return fly(*args)


def _mean(runs: List[Optional[Dict[str, float]]]) -> Dict[str, float]:
    good = [r for r in runs if r is not None]
    if not good:
        raise SystemExit('calibrate_fan: no run slid')
    return {c: float(np.sqrt(np.mean([r[c] ** 2 for r in good]))) for c in PAPER_NO_OBSERVER}


def calibrate(floor: Dict[str, float], probe: Dict[str, float], probe_n: float
              ) -> Tuple[float, float, float]:
    """Return the per-axis amplitudes (X_W, Y_W, Z_W), N, from the fan-off and probe flights."""
    std = [0.0, 0.0, 0.0]
    for c, paper in PAPER_NO_OBSERVER.items():
        gain = math.sqrt(max(probe[c] ** 2 - floor[c] ** 2, 1e-12)) / probe_n
        std[AXIS_OF[c]] = math.sqrt(max(paper ** 2 - floor[c] ** 2, 0.0)) / gain
    return tuple(std)


def main(argv: Optional[List[str]] = None) -> int:
    """Run the calibration (module doc); print each step and the amplitudes."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seeds', type=int, default=3)
    ap.add_argument('--jobs', type=int, default=2)
    ap.add_argument('--probe', type=float, default=0.05, help='probe amplitude, N per axis')
    ap.add_argument('--tau', type=float, default=None, help='correlation time, s (default: '
                    "the scenario's)")
    args = ap.parse_args(argv)
    seeds = range(args.seeds)
    t0 = time.time()

    def batch(std: Sequence[float]) -> Dict[str, float]:
        jobs = [(tuple(std), s, args.tau) for s in seeds]
        if args.jobs > 1:
            with ProcessPoolExecutor(max_workers=args.jobs) as pool:
                return _mean(list(pool.map(_fly, jobs)))
        return _mean([_fly(j) for j in jobs])

    def show(label: str, m: Dict[str, float]) -> None:
        print(f'{label:<34} qx {m["qx_cm"]:.4f} cm  qy {m["qy_cm"]:.4f} cm  '
              f'fez STD {m["fez_n"]:.4f} N', flush=True)

    print(f'Task B, no_observer, seeds 0..{args.seeds - 1} (RMS over seeds), steady window')
    floor = batch((0.0, 0.0, 0.0))
    show('fan off (the floor)', floor)
    probe = batch((args.probe,) * 3)
    show(f'fan {args.probe:g} N per axis (probe)', probe)
    std = calibrate(floor, probe, args.probe)
    print(f'calibrated turbulence_std_xyz_n: [{std[0]:.4f}, {std[1]:.4f}, {std[2]:.4f}] N')
    check = batch(std)
    show('calibrated fan (check)', check)
    show('paper, without observer', PAPER_NO_OBSERVER)
    print(f'({time.time() - t0:.0f} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
