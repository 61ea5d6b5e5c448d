"""Benchmark: what seeing the flight costs, and the inspection report rendered by a browser.

1. The per-message work the viz adds to the nodes (a private rclpy context, publishers with
   one subscriber each), median and p99 in microseconds per call:
   - image_moments, per image: ``/tf`` with ``camera_optical -> virtual_camera`` and
     ``virtual_camera -> tag_seen``;
   - sim, per state sample (100 Hz): ``/tf`` ``world -> base_link`` and the path recorder;
   - hybrid_controller, 10 Hz: ``controller/markers`` (3 markers);
   - sim, 2 Hz: ``sim/markers`` with a 600-point path (one minute at 10 Hz), rebuilt
     from its specs and as the sim sends it (``GrowingMarkers``: points converted once);
   - sim, 10 Hz: one path sample appended.
2. ``uam-eval --bag B --report DIR`` (its wall time, the page's size) and a screenshot of
   ``DIR/index.html`` by headless Chromium (Debian's ``chromium``; absent: said, skipped),
   written to ``DIR/screenshot.png`` for a person to look at.

    python benchmarks/bench_viz.py [--bag demo_out/bag] [--scenario paper_sim]
                                   [--out bench_viz_out] [--calls 2000]

Without a bag at ``--bag`` it flies ``uam-graph --scenario paper_sim --isolated --bag``
first. Prints each figure with its unit; always exits 0.
"""

import argparse
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

CHROMIUM_FLAGS = ('--headless', '--no-sandbox', '--disable-gpu', '--disable-quic',
                  '--no-first-run', '--disable-background-networking',
                  '--disable-component-update', '--disable-sync')


def _timed(fn, calls: int) -> str:
    fn()
    dt = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        dt.append(time.perf_counter() - t0)
    us = np.asarray(dt) * 1e6
    return f'median {np.median(us):.1f} us, p99 {np.percentile(us, 99):.1f} us'


def publish_costs(calls: int) -> None:
    """Print the per-call cost of the viz messages the nodes publish."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from tf2_msgs.msg import TFMessage
    from uam_common.geometry import rot_zyx
    from uam_common.ros.qos import LATCHED, TF
    from uam_common.ros.viz import GrowingMarkers, marker_array, tf_message, tf_publisher
    from uam_common.scene import (tag_seen_transform, Transform, vehicle_markers,
                                  virtual_camera_transform)
    from uam_sim.world.scene import PathRecorder, world_markers
    from visualization_msgs.msg import MarkerArray

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ.get('ROS_DOMAIN_ID', '0')) or 231,
               signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('bench_viz', context=ctx)
    try:
        tf_pub = tf_publisher(node)
        markers_pub = node.create_publisher(MarkerArray, 'controller/markers', LATCHED)
        sim_markers_pub = node.create_publisher(MarkerArray, 'sim/markers', LATCHED)
        node.create_subscription(TFMessage, '/tf', lambda m: None, TF)
        node.create_subscription(MarkerArray, 'controller/markers', lambda m: None, LATCHED)
        node.create_subscription(MarkerArray, 'sim/markers', lambda m: None, LATCHED)
        stamp = node.get_clock().now().to_msg()
        r_vc = rot_zyx(0.01, -0.02, 0.03)
        q = np.array([0.01, -0.02, 0.35])
        print('per-call cost of the viz messages (build + publish):')
        print('  image_moments /tf (2 transforms), per image:  ' + _timed(
            lambda: tf_pub.publish(tf_message((virtual_camera_transform(r_vc),
                                               tag_seen_transform(q)), stamp)), calls))
        path = PathRecorder(period_s=0.0)
        tip = np.array([0.1, 0.2, 0.0])

        def sim_state():
            tf_pub.publish(tf_message((Transform('world', 'base_link', (0.1, 0.2, 0.6),
                                                 (1.0, 0.0, 0.0, 0.0)),), stamp))
            path.add(0.0, tip, 5.0)
        print('  sim /tf world -> base_link + path, per state: ' + _timed(sim_state, calls))
        print('  hybrid_controller controller/markers, 10 Hz:  ' + _timed(
            lambda: markers_pub.publish(marker_array(vehicle_markers([0.1, 0.2, 5.0],
                                                                     'SLIDING'), stamp)),
            calls))
        long_path = PathRecorder(period_s=0.1)
        for k in range(600):
            long_path.add(0.1 * k, (0.001 * k, 0.0, 0.0), 5.0)
        ref = np.zeros((200, 3))
        specs = world_markers(0.1, long_path, 5.0, ref)
        print('  sim/markers rebuilt (600-point path):         ' + _timed(
            lambda: sim_markers_pub.publish(marker_array(specs, stamp)), max(50, calls // 20)))
        scene = GrowingMarkers(specs)
        print('  sim/markers as the sim sends it, 2 Hz:        ' + _timed(
            lambda: sim_markers_pub.publish(scene.stamped(stamp)), max(50, calls // 20)))
        print('  sim path sample appended, 10 Hz:              ' + _timed(
            lambda: scene.extend('path_flown', (tip,), ((0.0, 1.0, 0.0, 1.0),)), calls))
    finally:
        node.destroy_node()
        ctx.try_shutdown()


def _exe(name: str) -> str:
    path = pathlib.Path(sys.executable).parent / name
    return str(path) if path.exists() else name


def report_and_screenshot(bag: str, scenario: str, out: str) -> None:
    """Render the report of ``bag`` and screenshot it with headless Chromium."""
    if not os.path.isdir(bag):
        bag = os.path.join(out, 'bag')
        shutil.rmtree(bag, ignore_errors=True)
        print(f'no bag given: flying uam-graph --scenario {scenario} --isolated --bag {bag}',
              flush=True)
        subprocess.run([_exe('uam-graph'), '--scenario', scenario, '--isolated', '--bag', bag],
                       stdout=subprocess.DEVNULL, check=True)
    report = os.path.join(out, 'report')
    t0 = time.monotonic()
    run = subprocess.run([_exe('uam-eval'), '--bag', bag, '--scenario', scenario,
                          '--report', report], capture_output=True, text=True)
    wall = time.monotonic() - t0
    line = next((x for x in run.stdout.splitlines() if x.startswith('report: ')), run.stderr)
    print(f'uam-eval --report: {wall:.1f} s wall (exit {run.returncode}); {line.strip()}')
    index = os.path.join(report, 'index.html')
    if not os.path.isfile(index):
        return
    print(f'  index.html {os.path.getsize(index) / 1024:.0f} KiB (self-contained), PNGs: '
          + ', '.join(sorted(p for p in os.listdir(report) if p.endswith('.png'))))
    browser = shutil.which('chromium') or shutil.which('chromium-browser')
    if browser is None:
        print('  screenshot: skipped (no chromium; as root: apt-get install -y chromium)')
        return
    shot = os.path.join(report, 'screenshot.png')
    with tempfile.TemporaryDirectory(prefix='uam-chromium-') as profile:
        t0 = time.monotonic()
        res = subprocess.run([browser, *CHROMIUM_FLAGS, f'--user-data-dir={profile}',
                              '--window-size=1200,2600', f'--screenshot={shot}',
                              'file://' + os.path.abspath(index)],
                             capture_output=True, text=True, timeout=180)
        wall = time.monotonic() - t0
    if res.returncode != 0 or not os.path.isfile(shot):
        print(f'  screenshot: chromium failed (exit {res.returncode}): {res.stderr[-300:]}')
        return
    print(f'  screenshot: {shot} ({os.path.getsize(shot) / 1024:.0f} KiB, 1200x2600 px, '
          f'chromium {wall:.1f} s)')


def main() -> int:
    """Run the benchmark; return 0."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--bag', default='demo_out/bag')
    ap.add_argument('--scenario', default='paper_sim')
    ap.add_argument('--out', default='bench_viz_out')
    ap.add_argument('--calls', type=int, default=2000)
    ns = ap.parse_args()
    os.makedirs(ns.out, exist_ok=True)
    publish_costs(ns.calls)
    report_and_screenshot(ns.bag, ns.scenario, ns.out)
    return 0


if __name__ == '__main__':
    sys.exit(main())
