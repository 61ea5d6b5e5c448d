"""CPU of the bridge's timer tick: ``FcuBridgeNode._tick`` of ``mavlink_bridge`` in-process.

The node (its own timer destroyed) is ticked by this loop, which sleeps ``1 / --rate``
between ticks as the executor's timer would, against a ``SimAutopilot`` in a child process
over UDP (its 100 Hz ATTITUDE_QUATERNION stream and heartbeats); ``cmd/force`` is handed to
the node's callback every 20 ms (a 50 Hz controller), outside the measured tick. Each
tick's CPU is this thread's ``time.thread_time``: what the executor thread pays per tick,
the cold caches after every sleep included (on a loaded machine that is most of it).

Prints the CPU per tick (mean, p50, p99), the ticks that carried an attitude sample, the
CPU per 20 ms camera frame, and with ``--profile N`` the N most costly functions
(``cProfile`` on thread CPU time). This mode measures the polled path (``wake_on_input``
false): main's bridge before issue 20's wake-up.

``--ab ROUNDS`` compares the two paths as the node really runs, in rounds that alternate
them under the same load: ``timer`` (``wake_on_input`` false: the link polled by the 200 Hz
timer, main's) and ``wake`` (the default: a thread waits on the socket and wakes the
executor; the timer at ``due_rate_hz`` 50 for what is due by time). Each round builds a
fresh node and autopilot, spins the EventsExecutor (``make_executor``) for 3 s to bring the
link up, then for ``--seconds``; ``cmd/force`` goes to the node's callback every 20 ms
from the spin loop, its own CPU subtracted. Per 20 ms frame it prints the CPU of the
executor thread (``time.thread_time``: the bridge's callbacks and the executor's own
dispatch), of the input thread (its ``pthread_getcpuclockid`` clock) and of the process
(``time.process_time``: DDS threads too), the wake-ups per second, and how long an
attitude sample waited to be published (node clock minus its stamp, the autopilot's sample
time: ``BootClock``), p50 and p99.

Usage: ``python benchmarks/bench_bridge_tick.py [--seconds 10] [--rate 200] [--profile 25]``
or ``python benchmarks/bench_bridge_tick.py --ab 3 [--seconds 10] [--paths timer,wake]``
(``--paths timer`` runs with a bridge of before the wake-up too: main's, for an A/B).
"""

import argparse
import cProfile
import multiprocessing
import pstats
import time

from geometry_msgs.msg import Vector3Stamped
import numpy as np
import rclpy
from rclpy.parameter import Parameter

from uam_bridge.bridge_node import BridgeNode
from uam_common.geometry import rot_z
from uam_common.ros.node import make_executor, node_now_s
from uam_common.thrust_model import ThrustModel
from uam_sim.bringup.processes import free_udp_port
from uam_sim.world.autopilot import SimAutopilot

MASS_KG = 2.0
FRAME_S = 0.02


def autopilot(port: int, stop) -> None:
    """Serve a PX4 SimAutopilot on ``port`` until ``stop`` is set (child process)."""
    ap = SimAutopilot(f'udpout:127.0.0.1:{port}', 'px4',
                      ThrustModel(mass_kg=MASS_KG, hover_thrust=0.5))
    r, omega = rot_z(0.3), np.array([0.1, 0.2, 0.3])
    while not stop.is_set():
        ap.poll(time.monotonic(), r, omega)
        time.sleep(0.002)
    ap.close()


def tick_for(node: BridgeNode, seconds: float, period_s: float, force: Vector3Stamped,
             profile=None):
    """Tick ``node`` every ``period_s`` for ``seconds``.

    Returns:
        the CPU of each tick, s, and whether it published an ``imu`` sample (arrays).
    """
    cpu, with_sample, samples = [], [], 0
    published = node.diagnostics.output

    def count(topic, now_s=None):
        nonlocal samples
        samples += topic == 'imu'
        if now_s is None:
            published(topic)        # the shell before issue 20's w20b (no now_s)
        else:
            published(topic, now_s)
    node.diagnostics.output = count
    next_force = time.monotonic()
    end = next_force + seconds
    while time.monotonic() < end:
        before = samples
        t0 = time.thread_time()
        if profile is not None:
            profile.enable()
        node._tick()
        if profile is not None:
            profile.disable()
        cpu.append(time.thread_time() - t0)
        with_sample.append(samples > before)
        if node.link.link_alive and time.monotonic() >= next_force:
            node._on_force(force)
            next_force += FRAME_S
        time.sleep(period_s)
    node.diagnostics.output = published
    return np.array(cpu), np.array(with_sample, dtype=bool)


def thread_cpu_s(thread) -> float:
    """Return the CPU time of another thread of this process, s (0 without one)."""
    if thread is None:
        return 0.0
    return time.clock_gettime(time.pthread_getcpuclockid(thread.ident))


def bridge_against_autopilot(wake: bool):
    """Start a SimAutopilot child and a BridgeNode on its port; return (child, stop, ctx, node)."""
    port = free_udp_port()
    stop = multiprocessing.Event()
    child = multiprocessing.Process(target=autopilot, args=(port, stop), daemon=True)
    child.start()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = BridgeNode(context=ctx, parameter_overrides=[
        Parameter('fcu_url', value=f'udpin:127.0.0.1:{port}'),
        Parameter('mass_kg', value=MASS_KG), Parameter('hover_thrust', value=0.5),
        Parameter('wake_on_input', value=wake)])
    return child, stop, ctx, node


def spin_round(wake: bool, seconds: float) -> dict:
    """Run one node on one path (``--ab``, module docstring); return its figures."""
    child, stop, ctx, node = bridge_against_autopilot(wake)
    ex = make_executor('events', context=ctx)
    ex.add_node(node)
    force = Vector3Stamped()
    force.vector.z = MASS_KG * 9.81
    delays = []
    publish = node._imu_pub.publish

    def timed(msg):
        delays.append(node_now_s(node) - (msg.header.stamp.sec
                                          + msg.header.stamp.nanosec * 1e-9))
        publish(msg)
    node._imu_pub.publish = timed
    waker = getattr(node, 'input_wake', None)      # a bridge before issue 20's wake-up: None
    thread = getattr(waker, '_thread', None)

    def run(duration_s: float) -> float:
        """Spin for ``duration_s``; return the CPU ``cmd/force`` took of this thread."""
        force_cpu = 0.0
        next_force = time.monotonic()
        end = next_force + duration_s
        while True:
            now = time.monotonic()
            if now >= end:
                return force_cpu
            if now >= next_force:
                if node.link.link_alive:
                    t0 = time.thread_time()
                    node._on_force(force)
                    force_cpu += time.thread_time() - t0
                next_force += FRAME_S
            ex.spin_once(timeout_sec=max(0.0, min(next_force, end) - time.monotonic()))
    try:
        run(3.0)
        if not node.link.link_alive:
            raise SystemExit('bench_bridge_tick: no heartbeat from the SimAutopilot')
        del delays[:]
        wakes0 = waker.wakes if waker else 0
        c0, p0, w0 = time.thread_time(), time.process_time(), thread_cpu_s(thread)
        force_cpu = run(seconds)
        c1, p1, w1 = time.thread_time(), time.process_time(), thread_cpu_s(thread)
        frames = seconds / FRAME_S
        d = np.array(delays)
        return {'executor_ms': (c1 - c0 - force_cpu) / frames * 1e3,
                'input_ms': (w1 - w0) / frames * 1e3,
                'process_ms': (p1 - p0 - force_cpu) / frames * 1e3,
                'wakes_hz': ((waker.wakes if waker else 0) - wakes0) / seconds,
                'samples_hz': len(d) / seconds,
                'wait_p50_ms': float(np.median(d)) * 1e3 if len(d) else float('nan'),
                'wait_p99_ms': float(np.percentile(d, 99)) * 1e3 if len(d) else float('nan')}
    finally:
        stop.set()
        child.join(2.0)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def ab(rounds: int, seconds: float, paths=('timer', 'wake')) -> None:
    """Alternate ``paths`` ``rounds`` times and print each round and the medians."""
    got = {path: [] for path in paths}
    keys = ('executor_ms', 'input_ms', 'process_ms', 'wakes_hz', 'samples_hz',
            'wait_p50_ms', 'wait_p99_ms')
    print(f'bridge A/B, {rounds} rounds of {seconds:.0f} s per path, EventsExecutor; per '
          '20 ms frame: executor thread, input thread, process CPU (ms); wake-ups/s; '
          'imu samples/s; sample wait p50/p99 (ms)')
    for i in range(rounds):
        for path in (paths if i % 2 == 0 else tuple(reversed(paths))):
            r = spin_round(path == 'wake', seconds)
            got[path].append(r)
            print(f'  round {i + 1} {path:5s}: ' + ', '.join(f'{k} {r[k]:.3f}' for k in keys),
                  flush=True)
    for path in paths:
        med = {k: float(np.median([r[k] for r in got[path]])) for k in keys}
        label = 'main (200 Hz timer polls the link)' if path == 'timer' else \
            'wake on input (+50 Hz timer)'
        print(f'{label}: executor {med["executor_ms"]:.3f} + input thread '
              f'{med["input_ms"]:.3f} = {med["executor_ms"] + med["input_ms"]:.3f} ms per '
              f'frame; process {med["process_ms"]:.3f} ms; {med["samples_hz"]:.0f} imu/s, '
              f'wait p50 {med["wait_p50_ms"]:.2f} p99 {med["wait_p99_ms"]:.2f} ms')


def main() -> None:
    """Measure and print (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='measured s')
    parser.add_argument('--rate', type=float, default=200.0, help='tick rate, Hz')
    parser.add_argument('--profile', type=int, default=0,
                        help='then profile 5 s more and print the N most costly functions')
    parser.add_argument('--ab', type=int, default=0, metavar='ROUNDS',
                        help='compare the polled and the wake-up path (module docstring)')
    parser.add_argument('--paths', default='timer,wake',
                        help='with --ab: the paths, comma-separated (timer, wake)')
    args = parser.parse_args()
    if args.ab:
        ab(args.ab, args.seconds, tuple(args.paths.split(',')))
        return
    child, stop, ctx, node = bridge_against_autopilot(False)   # this loop ticks it
    node.destroy_timer(node._timer)
    force = Vector3Stamped()
    force.vector.z = MASS_KG * 9.81
    try:
        tick_for(node, 3.0, 1.0 / args.rate, force)     # link up, attitude stream on
        if not node.link.link_alive:
            raise SystemExit('bench_bridge_tick: no heartbeat from the SimAutopilot')
        cpu, with_sample = tick_for(node, args.seconds, 1.0 / args.rate, force)
        rate = len(cpu) / args.seconds
        print(f'bridge tick, {args.rate:.0f} Hz asked ({rate:.0f} Hz run), '
              f'{args.seconds:.0f} s: {len(cpu)} ticks, {with_sample.sum()} with an imu '
              'sample')
        print(f'  CPU per tick mean {cpu.mean() * 1e3:.3f} ms, p50 '
              f'{np.median(cpu) * 1e3:.3f}, p99 {np.percentile(cpu, 99) * 1e3:.3f}; per 20 ms '
              f'frame {cpu.sum() / args.seconds * FRAME_S * 1e3:.3f} ms')
        for label, part in (('with an imu sample', cpu[with_sample]),
                            ('nothing arrived', cpu[~with_sample])):
            if len(part):
                print(f'  {label}: {len(part)} ticks, p50 {np.median(part) * 1e3:.3f} ms')
        if args.profile:
            profile = cProfile.Profile(time.thread_time)
            tick_for(node, 5.0, 1.0 / args.rate, force, profile)
            pstats.Stats(profile).sort_stats('cumulative').print_stats(args.profile)
    finally:
        stop.set()
        child.join(2.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


if __name__ == '__main__':
    main()
