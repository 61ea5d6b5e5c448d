"""CPU of the bridge's timer tick: ``FcuBridgeNode._tick`` of ``mavlink_bridge`` in-process.

The node (its own timer destroyed) is ticked by this loop, which sleeps ``1 / --rate``
between ticks as the executor's timer would, against a ``SimAutopilot`` in a child process
over UDP (its 100 Hz ATTITUDE_QUATERNION stream and heartbeats); ``cmd/force`` is handed to
the node's callback every 20 ms (a 50 Hz controller), outside the measured tick. Each
tick's CPU is this thread's ``time.thread_time``: what the executor thread pays per tick,
the cold caches after every sleep included (on a loaded machine that is most of it).

Prints the CPU per tick (mean, p50, p99), the ticks that carried an attitude sample, the
CPU per 20 ms camera frame, and with ``--profile N`` the N most costly functions
(``cProfile`` on thread CPU time).

Usage: ``python benchmarks/bench_bridge_tick.py [--seconds 10] [--rate 200] [--profile 25]``.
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


def main() -> None:
    """Measure and print (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='measured s')
    parser.add_argument('--rate', type=float, default=200.0, help='tick rate, Hz')
    parser.add_argument('--profile', type=int, default=0,
                        help='then profile 5 s more and print the N most costly functions')
    args = parser.parse_args()
    port = free_udp_port()
    stop = multiprocessing.Event()
    child = multiprocessing.Process(target=autopilot, args=(port, stop), daemon=True)
    child.start()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = BridgeNode(context=ctx, parameter_overrides=[
        Parameter('fcu_url', value=f'udpin:127.0.0.1:{port}'),
        Parameter('mass_kg', value=MASS_KG), Parameter('hover_thrust', value=0.5)])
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
