"""CPU of one executor wake-up: an empty timer callback, spun the way ``run_nodes`` spins.

Each configuration runs in a child process of its own (pinned to ``--cpu``), one node with
one timer whose callback does nothing, spun by ``spin_once(timeout_sec=0.1)`` in a loop
for ``--seconds``; printed: the callbacks run and the process CPU per callback (all of it
the executor's: waking, dispatch, the GIL, the cold caches after each sleep) and in % of a
core. It says what an event costs the vehicle process before any of its own work (issue
20): every DDS sample or timer that wakes the executor pays about this much.

    python benchmarks/bench_executor_wake.py [--seconds 5] [--rates 100,200,1000] [--cpu 0]
"""

import argparse
import os
import subprocess
import sys
import time


def child(kind: str, hz: float, seconds: float) -> None:
    """Spin one node with an empty timer; print ``events cpu_s``."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    rclpy.init()
    node = rclpy.create_node('bench_executor_wake')
    count = [0]

    def tick() -> None:
        count[0] += 1

    node.create_timer(1.0 / hz, tick)
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    end = time.monotonic() + 0.5             # warm-up
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
    n0, c0 = count[0], time.process_time()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
    print(count[0] - n0, time.process_time() - c0)
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown()


def main(argv=None) -> int:
    """Command-line entry."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=5.0)
    ap.add_argument('--rates', default='100,200,1000', help='timer rates, Hz')
    ap.add_argument('--cpu', type=int, default=0, help='CPU the child runs on')
    ap.add_argument('--child', nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(args.child[0], float(args.child[1]), float(args.child[2]))
        return 0
    print(f'bench_executor_wake: an empty timer, {args.seconds:g} s per run on CPU {args.cpu}, '
          f'load average {os.getloadavg()[0]:.1f}')
    for kind in ('events', 'single'):
        for hz in (float(r) for r in args.rates.split(',')):
            out = subprocess.run(['taskset', '-c', str(args.cpu), sys.executable, __file__,
                                  '--child', kind, str(hz), str(args.seconds)],
                                 capture_output=True, text=True, check=False)
            try:
                events, cpu_s = out.stdout.split()[-2:]
                events, cpu_s = int(events), float(cpu_s)
            except ValueError:
                print(f'  {kind:6s} {hz:6g} Hz: failed ({out.stderr.strip()[-200:]})')
                continue
            print(f'  {kind:6s} {hz:6g} Hz: {events:6d} callbacks, '
                  f'{1e6 * cpu_s / max(1, events):6.1f} us CPU per wake-up, '
                  f'{100 * cpu_s / args.seconds:5.2f} % of a core')
    return 0


if __name__ == '__main__':
    sys.exit(main())
