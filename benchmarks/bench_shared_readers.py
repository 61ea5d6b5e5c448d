"""Benchmark: one DDS reader for several subscriptions of a process, against one each (issue 20).

A publisher process sends ``geometry_msgs/WrenchStamped`` on ``contact_wrench`` at
``--rate`` Hz (reliable, keep last 10, as the sim). A subscriber process runs
``--subscribers`` nodes, each subscribing it with ``LATEST`` (best effort, keep last 1, as
``image_moments``, the observer and the controller do), through ``run_nodes(...,
local_delivery=True)``, the loop of ``onboard``, with ``onboard``'s DDS profile. Per run
it measures the subscriber process's CPU (``time.process_time``: every thread, DDS's
included) over ``--seconds`` once every node has had its first samples, and the samples
its first node got. Runs alternate ``UAM_SHARED_READERS=1`` (one reader, the others fed
from it) and ``=0`` (one reader each), ``--pairs`` times, so a change of load on the
shared machine hits both alike; each row ends with the load average.

    python benchmarks/bench_shared_readers.py [--rate 100] [--subscribers 3] [--seconds 10]
                                              [--pairs 2] [--cpu 0]

Prints, per run, CPU % of one core, us of CPU per published sample (the process's CPU over
the samples the first node got) and the samples each node got; then the median of each
mode and their difference.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys

from uam_common.ros import local_delivery
from uam_sim.bringup.processes import pick_free_domain

PUBLISHER = r"""
import sys, time
import rclpy
from geometry_msgs.msg import WrenchStamped
from uam_common.ros.qos import RELIABLE
rclpy.init()
node = rclpy.create_node('wrench_source')
pub = node.create_publisher(WrenchStamped, 'contact_wrench', RELIABLE)
period = 1.0 / float(sys.argv[1])
next_t = time.monotonic()
try:
    while rclpy.ok():
        msg = WrenchStamped()
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.wrench.force.x = 1.0
        pub.publish(msg)
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
except KeyboardInterrupt:
    pass
"""

SUBSCRIBER = r"""
import json, sys, time
import rclpy
from rclpy.node import Node
from geometry_msgs.msg import WrenchStamped
from uam_common.ros.node import run_nodes
from uam_common.ros.qos import LATEST

N, SECONDS, WARM = int(sys.argv[1]), float(sys.argv[2]), 20
got = [0] * N
res = {}


class Listener(Node):
    def __init__(self, i):
        super().__init__(f'listener_{i}')
        self.i = i
        self.create_subscription(WrenchStamped, 'contact_wrench', self.on_wrench, LATEST)
        if i == 0:
            self.create_timer(0.1, self.meter)

    def on_wrench(self, msg):
        got[self.i] += 1

    def meter(self):
        if 'cpu0' not in res:
            if min(got) >= WARM:
                res.update(cpu0=time.process_time(), t0=time.monotonic(), got0=list(got))
            return
        if time.monotonic() - res['t0'] >= SECONDS:
            res.update(cpu_s=time.process_time() - res.pop('cpu0'),
                       wall_s=time.monotonic() - res.pop('t0'),
                       got=[g - g0 for g, g0 in zip(got, res.pop('got0'))])
            rclpy.shutdown()


code = run_nodes([(f'listener_{i}', lambda i=i: Listener(i)) for i in range(N)], 'bench',
                 [], local_delivery=True)
sys.stdout.write(json.dumps(dict(res, code=code)) + '\n')
"""


def _run(shared: bool, args: argparse.Namespace, env: dict) -> dict:
    env = dict(env, UAM_SHARED_READERS='1' if shared else '0')
    argv = [sys.executable, '-c', SUBSCRIBER, str(args.subscribers), str(args.seconds)]
    if args.cpu is not None:
        argv = ['taskset', '-c', str(args.cpu)] + argv
    done = subprocess.run(argv, env=env, capture_output=True, text=True,
                          timeout=args.seconds + 120)
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith('{')]
    if done.returncode != 0 or not lines:
        raise RuntimeError(f'subscriber failed ({done.returncode}): {done.stderr[-2000:]}')
    res = json.loads(lines[-1])
    if 'cpu_s' not in res:
        raise RuntimeError(f'no measurement (no samples?): {done.stderr[-2000:]}')
    if shared and 'one DDS reader for 1 topics' not in done.stderr:
        raise RuntimeError(f'the subscriptions did not share a reader: {done.stderr[-2000:]}')
    res['samples'] = res['got'][0]
    res['pct'] = 100.0 * res['cpu_s'] / res['wall_s']
    res['us_per_sample'] = 1e6 * res['cpu_s'] / max(1, res['samples'])
    return res


def main() -> int:
    """Run the pairs (module docstring); return the exit code."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rate', type=float, default=100.0, help='samples a second (Hz)')
    ap.add_argument('--subscribers', type=int, default=3, help='nodes subscribing the topic')
    ap.add_argument('--seconds', type=float, default=10.0, help='measured seconds per run')
    ap.add_argument('--pairs', type=int, default=2, help='shared / own-reader pairs')
    ap.add_argument('--cpu', type=int, default=None,
                    help='pin the subscriber process to this CPU (taskset)')
    args = ap.parse_args()
    domain = pick_free_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1',
               FASTRTPS_DEFAULT_PROFILES_FILE=str(local_delivery.PROFILE),
               UAM_LOCAL_DELIVERY='1')
    env.pop('FASTDDS_DEFAULT_PROFILES_FILE', None)
    pub_env = dict(env)
    pub_env.pop('FASTRTPS_DEFAULT_PROFILES_FILE')
    source = subprocess.Popen([sys.executable, '-c', PUBLISHER, str(args.rate)], env=pub_env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    print(f'bench_shared_readers: contact_wrench at {args.rate:g} Hz to {args.subscribers} '
          f'LATEST subscriptions of one process (run_nodes, local delivery), '
          f'{args.seconds:g} s per run, domain {domain}', flush=True)
    rows = {True: [], False: []}
    try:
        for i in range(args.pairs):
            for shared in ((True, False) if i % 2 == 0 else (False, True)):
                res = _run(shared, args, env)
                rows[shared].append(res)
                label = 'one reader (shared)' if shared else 'one reader each   '
                print(f'  {label}  CPU {res["pct"]:5.1f} % of a core, '
                      f'{res["us_per_sample"]:6.1f} us per sample; samples per node '
                      f'{res["got"]}; load average {os.getloadavg()[0]:.1f}', flush=True)
    finally:
        source.terminate()
        source.wait(10.0)
    med = {k: statistics.median(r['us_per_sample'] for r in v) for k, v in rows.items()}
    pct = {k: statistics.median(r['pct'] for r in v) for k, v in rows.items()}
    print(f'  median: shared {med[True]:.1f} us per sample ({pct[True]:.1f} %), own readers '
          f'{med[False]:.1f} us per sample ({pct[False]:.1f} %): '
          f'{med[False] - med[True]:+.1f} us per sample saved', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
