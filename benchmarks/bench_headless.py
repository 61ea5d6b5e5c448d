"""Benchmark: the headless closed loop (``uam_sim.eval.runner``) against real time, on one core.

Two runs of a scenario (``paper_sim`` by default, 34 s simulated, 50 Hz control, 500 Hz
physics), in this one process with one thread for OpenMP, OpenBLAS and OpenCV:
1. with rendering and detection (the tag rendered into 640x480 frames, the detector on
   them): target at least 5x faster than real time;
2. with ideal features (true corners + 0.3 px noise, no rendering): target at least 50x.

For each run it prints the simulated time, the wall time, the CPU time of this process
(``time.process_time``, which the other jobs of a shared machine do not inflate) and the
real-time ratios ``simulated / wall`` and ``simulated / CPU``; the verdict (OK / MISSED
against the target) is taken on the CPU ratio. Then, from a second, instrumented run of
each, the CPU time per control period (ms) of each component:
- physics: ``Plant.advance`` (the 500 Hz substeps, contact, disturbance);
- render: ``TagCamera.render``; with ideal features the true-corner projection and
  visibility test (``project_corners`` / ``tag_visible``) instead;
- detect: ``TagDetector.detect``;
- perception: undistort + rotate into V + moments (``_Perception.moments``) and the
  q_dot Kalman filter (``RateEstimator.update`` / ``predict``);
- observer+controller: ``DisturbanceObserver.update``, ``HybridController.step``,
  ``thrust_vector_to_attitude`` and ``Plant.command``;
- other: the rest of the runner loop (state copies, logging).

    python benchmarks/bench_headless.py [--scenario NAME] [--duration S] [--repeat N]

``--repeat`` keeps the fastest of N timed runs of each kind (less noise on a busy machine).
Always exits 0.
"""

import argparse
import os
import sys
import time

os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('MKL_NUM_THREADS', '1')

import cv2  # noqa: E402
import numpy as np  # noqa: E402,F401  (imported after the thread settings on purpose)

TARGETS = {'rendered': 5.0, 'ideal': 50.0}
COMPONENTS = ('physics', 'render', 'detect', 'perception', 'observer+controller')


def _timed_run(scenario: str, ideal: bool, duration_s) -> tuple:
    """Run the loop once; return ``(simulated_s, wall_s, cpu_s)``."""
    from uam_sim.eval.runner import run_closed_loop, RunOptions
    from uam_sim.world.scenario import load_scenario

    scn = load_scenario(scenario)
    opts = RunOptions(ideal_features=ideal, duration_s=duration_s)
    w0, c0 = time.perf_counter(), time.process_time()
    log = run_closed_loop(scn, opts)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    return float(log.t_s[-1]), wall, cpu


class _Timers:
    """CPU-time accumulators around methods, installed and removed by the benchmark."""

    def __init__(self) -> None:
        self.total_s = {}
        self._undo = []

    def wrap(self, owner, name: str, component: str) -> None:
        """Replace ``owner.name`` by a timed wrapper that adds to ``component``."""
        original = getattr(owner, name)
        total = self.total_s
        total.setdefault(component, 0.0)
        clock = time.process_time

        def timed(*args, **kwargs):
            t0 = clock()
            try:
                return original(*args, **kwargs)
            finally:
                total[component] += clock() - t0

        setattr(owner, name, timed)
        self._undo.append((owner, name, original))

    def remove(self) -> None:
        """Put the original methods back."""
        for owner, name, original in reversed(self._undo):
            setattr(owner, name, original)
        self._undo.clear()


def _breakdown(scenario: str, ideal: bool, duration_s) -> tuple:
    """Run the loop with component timers; return ``(periods, cpu_s, {component: cpu_s})``."""
    from uam_control.controller import HybridController
    from uam_control.observer import DisturbanceObserver
    from uam_perception.detector import TagDetector
    from uam_perception.rate_estimator import RateEstimator
    from uam_sim.eval import runner
    from uam_sim.world.camera import TagCamera
    from uam_sim.world.plant import Plant
    from uam_sim.world.scenario import load_scenario

    timers = _Timers()
    timers.wrap(Plant, 'advance', 'physics')
    timers.wrap(Plant, 'command', 'observer+controller')
    if ideal:
        # _Perception.corners calls tag_visible (which projects) then project_corners.
        timers.wrap(TagCamera, 'tag_visible', 'render')
        timers.wrap(TagCamera, 'project_corners', 'render')
    else:
        timers.wrap(TagCamera, 'render', 'render')
    timers.wrap(TagDetector, 'detect', 'detect')
    timers.wrap(runner._Perception, 'moments', 'perception')
    timers.wrap(RateEstimator, 'update', 'perception')
    timers.wrap(RateEstimator, 'predict', 'perception')
    timers.wrap(DisturbanceObserver, 'update', 'observer+controller')
    timers.wrap(HybridController, 'step', 'observer+controller')
    timers.wrap(runner, 'thrust_vector_to_attitude', 'observer+controller')
    try:
        scn = load_scenario(scenario)
        opts = runner.RunOptions(ideal_features=ideal, duration_s=duration_s)
        c0 = time.process_time()
        log = runner.run_closed_loop(scn, opts)
        cpu = time.process_time() - c0
    finally:
        timers.remove()
    return len(log.t_s), cpu, dict(timers.total_s)


def run(scenario: str, duration_s, repeat: int) -> int:
    """Run the benchmark and print its figures; return 0."""
    cv2.setNumThreads(1)
    print(f'headless closed loop, scenario {scenario}, one core '
          f'(OMP/OPENBLAS threads {os.environ["OMP_NUM_THREADS"]}/'
          f'{os.environ["OPENBLAS_NUM_THREADS"]}, cv2 threads {cv2.getNumThreads()})')
    for kind, ideal in (('rendered', False), ('ideal', True)):
        best = None
        for _ in range(max(1, repeat)):
            sim, wall, cpu = _timed_run(scenario, ideal, duration_s)
            if best is None or cpu < best[2]:
                best = (sim, wall, cpu)
        sim, wall, cpu = best
        target = TARGETS[kind]
        ratio_cpu, ratio_wall = sim / cpu, sim / wall
        verdict = 'OK' if ratio_cpu >= target else 'MISSED'
        label = 'with rendering and detection' if not ideal else 'with ideal features'
        print(f'\n{kind} ({label}):')
        print(f'  simulated {sim:.2f} s, wall {wall:.3f} s, CPU {cpu:.3f} s')
        print(f'  real-time ratio: {ratio_cpu:.1f}x on CPU time, {ratio_wall:.1f}x on wall '
              f'time (target >= {target:.0f}x on CPU): {verdict}')
        periods, cpu_i, parts = _breakdown(scenario, ideal, duration_s)
        print(f'  per control period (instrumented run, {periods} periods, '
              f'{1e3 * cpu_i / periods:.3f} ms CPU each):')
        other = cpu_i
        for name in COMPONENTS:
            value = parts.get(name, 0.0)
            other -= value
            print(f'    {name:<20s} {1e3 * value / periods:7.3f} ms')
        print(f'    {"other (loop, log)":<20s} {1e3 * max(0.0, other) / periods:7.3f} ms')
    return 0


def main(argv=None) -> int:
    """Parse the arguments and run."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n', 1)[0])
    parser.add_argument('--scenario', default='paper_sim')
    parser.add_argument('--duration', type=float, default=None,
                        help='simulated seconds (default: the scenario duration)')
    parser.add_argument('--repeat', type=int, default=1, help='timed runs of each kind')
    args = parser.parse_args(argv)
    return run(args.scenario, args.duration, args.repeat)


if __name__ == '__main__':
    sys.exit(main())
