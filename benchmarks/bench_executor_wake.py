"""CPU of one executor wake-up: an empty timer callback, spun the way ``run_nodes`` spins.

Each configuration runs in a child process of its own (pinned to ``--cpu``), one node with
one timer whose callback does nothing, spun by ``spin_once(timeout_sec=0.1)`` in a loop
for ``--seconds``; printed: the callbacks run and the process CPU per callback (all of it
the executor's: waking, dispatch, the GIL, the cold caches after each sleep) and in % of a
core. It says what an event costs the vehicle process before any of its own work (issue
20): every DDS sample or timer that wakes the executor pays about this much.

Two references beside the executors (``--kinds``): ``sleep``, a bare Python loop that
sleeps to the next period and calls the empty function (the floor of this machine: the
kernel's wake-up and the interpreter's cold caches, no ROS at all), and ``deadline``, the
EventsExecutor spun with ``spin_once(timeout_sec=`` the time to the next period ``)`` and
the function called by the loop (a period kept by the spin loop itself, without the
executor's timer thread; session 11 tried it for the bridge's 200 Hz tick inside
``onboard``: no gain there, docs/onboard.md).

    python benchmarks/bench_executor_wake.py [--seconds 5] [--rates 100,200,1000] [--cpu 0]
        [--kinds sleep,deadline,events,single]
"""

import argparse
import os
import subprocess
import sys
import time

KINDS = {'sleep', 'deadline', 'events', 'single'}


def child(kind: str, hz: float, seconds: float) -> None:
    """Spin one node with an empty timer (``sleep``: no ROS at all); print ``events cpu_s``."""
    count = [0]

    def tick() -> None:
        count[0] += 1

    if kind == 'sleep':
        _sleep_loop(tick, hz, 0.5)
        c0 = time.process_time()
        print(_sleep_loop(tick, hz, seconds), time.process_time() - c0)
        return
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    rclpy.init()
    node = rclpy.create_node('bench_executor_wake')
    if kind != 'deadline':
        node.create_timer(1.0 / hz, tick)
    if kind in ('events', 'deadline'):
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    spin = _deadline_spin if kind == 'deadline' else _timer_spin
    spin(executor, tick, hz, 0.5)              # warm-up
    n0, c0 = count[0], time.process_time()
    spin(executor, tick, hz, seconds)
    print(count[0] - n0, time.process_time() - c0)
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown()


def _timer_spin(executor, _tick, _hz: float, seconds: float) -> None:
    """Spin as ``run_nodes`` does: the timer's callback is the executor's business."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)


def _deadline_spin(executor, tick, hz: float, seconds: float) -> None:
    """Spin until the next period and call ``tick`` from the loop (no executor timer)."""
    _periodic(tick, hz, seconds, lambda wait_s: executor.spin_once(timeout_sec=wait_s))


def _sleep_loop(tick, hz: float, seconds: float) -> int:
    """Sleep to each period and call ``tick``; return the calls (no ROS: the floor)."""
    return _periodic(tick, hz, seconds, time.sleep)


def _periodic(tick, hz: float, seconds: float, wait) -> int:
    """Call ``tick`` every ``1 / hz`` s for ``seconds``, ``wait(s)`` between; return the calls."""
    period = 1.0 / hz
    now = time.monotonic()
    end, due, calls = now + seconds, now + period, 0
    while now < end:
        if now >= due:
            tick()
            calls += 1
            due += period
            if due <= now:          # late by a whole period: skip it, as rcl's timers do
                due = now + period
        else:
            wait(due - now)
        now = time.monotonic()
    return calls


def main(argv=None) -> int:
    """Command-line entry."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=5.0)
    ap.add_argument('--rates', default='100,200,1000', help='timer rates, Hz')
    ap.add_argument('--cpu', type=int, default=0, help='CPU the child runs on')
    ap.add_argument('--kinds', default='sleep,deadline,events,single',
                    help='what wakes: sleep (no ROS), deadline, events, single')
    ap.add_argument('--child', nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(args.child[0], float(args.child[1]), float(args.child[2]))
        return 0
    print(f'bench_executor_wake: an empty timer, {args.seconds:g} s per run on CPU {args.cpu}, '
          f'load average {os.getloadavg()[0]:.1f}')
    kinds = [k for k in args.kinds.split(',') if k]
    unknown = sorted(set(kinds) - KINDS)
    if unknown:
        ap.error(f'--kinds: unknown {unknown} (choose from {sorted(KINDS)})')
    for kind in kinds:
        for hz in (float(r) for r in args.rates.split(',')):
            out = subprocess.run(['taskset', '-c', str(args.cpu), sys.executable, __file__,
                                  '--child', kind, str(hz), str(args.seconds)],
                                 capture_output=True, text=True, check=False)
            try:
                events, cpu_s = out.stdout.split()[-2:]
                events, cpu_s = int(events), float(cpu_s)
            except ValueError:
                print(f'  {kind:8s} {hz:6g} Hz: failed ({out.stderr.strip()[-200:]})')
                continue
            print(f'  {kind:8s} {hz:6g} Hz: {events:6d} callbacks, '
                  f'{1e6 * cpu_s / max(1, events):6.1f} us CPU per wake-up, '
                  f'{100 * cpu_s / args.seconds:5.2f} % of a core')
    return 0


if __name__ == '__main__':
    sys.exit(main())
