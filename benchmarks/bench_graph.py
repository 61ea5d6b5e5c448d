"""Benchmark: the multi-process graph (``uam-graph --isolated``) over DDS on this machine.

Two runs of ``paper_sim`` through the bridge (the default actuation), each flown from
``controller/start`` for ``--seconds``:
1. camera at the scenario's 50 Hz: latency from the image stamp (its capture time, the sim
   publishes at once) to the receipt of the ``cmd/force`` computed from it (the controller
   stamps ``cmd/force`` with the image stamp): p50 / p99 / max (target p99 <= 10 ms);
2. camera at 100 Hz: frames published (``camera/camera_info``, one per frame, same stamp)
   against ``image_moments`` received, matched by stamp (target: none dropped), and the
   same latency figures (for information: the latency target is the 50 Hz one).

    python benchmarks/bench_graph.py [--seconds S] [--actuation mavlink|force]

Prints each figure with its unit; MISSED beside a figure over its target; always exits 0.
The listener runs in this process on the graph's domain; it does not subscribe to images.
"""

import argparse
import os
import sys
import tempfile
import threading
import time

import numpy as np

TARGET_P99_MS = 10.0


class Listener:
    """Receipt times of cmd/force and stamps of camera_info / image_moments (bench_onboard too).

    ``forces`` keeps ``(image stamp, fx, fy, fz)`` of every cmd/force while measuring.
    """

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.experimental import EventsExecutor
        from rclpy.signals import SignalHandlerOptions
        from geometry_msgs.msg import PolygonStamped, Vector3Stamped
        from sensor_msgs.msg import CameraInfo
        from std_msgs.msg import String
        from uam_common.ros import dds_profile
        from uam_common.ros.conversions import stamp_to_sec
        from uam_common.ros.qos import LATCHED, RELIABLE

        dds_profile.prepare()      # joining the graph as its own processes do (no stall)
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('bench_graph_listener', context=self.context)
        self.clock = self.node.get_clock()
        self.latency_s = []
        self.forces = []
        self.info_stamps = []
        self.moment_stamps = []
        self.mode = ''
        self.measuring = False
        self.stage_s = {'tag/corners': [], 'image_moments': []}

        def now_s() -> float:
            return self.clock.now().nanoseconds * 1e-9

        def on_force(msg) -> None:
            if self.measuring:
                stamp = stamp_to_sec(msg.header.stamp)
                self.latency_s.append(now_s() - stamp)
                self.forces.append((stamp, msg.vector.x, msg.vector.y, msg.vector.z))

        def on_info(msg) -> None:
            if self.measuring:
                self.info_stamps.append(stamp_to_sec(msg.header.stamp))

        def on_moments(msg) -> None:
            # Every receipt counts: a frame of the window's last instant is matched by a
            # moment that arrives after it (the frames themselves are the window's only).
            self.moment_stamps.append(stamp_to_sec(msg.header.stamp))
            if self.measuring:
                self.stage_s['image_moments'].append(now_s() - stamp_to_sec(msg.header.stamp))

        def on_corners(msg) -> None:
            if self.measuring:
                self.stage_s['tag/corners'].append(now_s() - stamp_to_sec(msg.header.stamp))

        def on_mode(msg) -> None:
            self.mode = msg.data.split(':', 1)[0]

        self.node.create_subscription(Vector3Stamped, 'cmd/force', on_force, RELIABLE)
        self.node.create_subscription(CameraInfo, 'camera/camera_info', on_info, RELIABLE)
        self.node.create_subscription(Vector3Stamped, 'image_moments', on_moments, RELIABLE)
        self.node.create_subscription(String, 'controller/mode', on_mode, LATCHED)
        self.node.create_subscription(PolygonStamped, 'tag/corners', on_corners, RELIABLE)
        self.executor = EventsExecutor(context=self.context)   # the nodes' executor
        self.executor.add_node(self.node)
        self._run = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self._run:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        """Stop spinning, destroy the node, shut the private context down."""
        self._run = False
        self._thread.join(5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def _run_graph(camera_hz: float, seconds: float, log_dir: str, actuation: str) -> dict:
    from uam_sim.bringup.client import GraphProcess

    args = ['--isolated', '--duration', str(seconds + 5.0), '--log-dir', log_dir,
            '--actuation', actuation]
    if camera_hz:
        args += ['--camera-rate-hz', str(camera_hz)]
    graph = GraphProcess(args)
    listener = None
    try:
        listener = Listener(graph.domain_id())
        started = graph.wait_line('controller/start', 60.0)
        if started is None:
            return {'error': 'the graph did not start: ' + ' | '.join(graph.lines[-8:])}
        time.sleep(1.0)  # skip the first second (discovery, first frames)
        listener.measuring = True
        time.sleep(seconds)
        listener.measuring = False
        time.sleep(0.5)  # late messages of the window
    finally:
        if listener is not None:
            listener.close()
        graph.stop()
        graph.wait(30.0)
    info = set(np.round(listener.info_stamps, 6))
    moments = set(np.round(listener.moment_stamps, 6))
    return {'latency_ms': np.asarray(listener.latency_s) * 1e3, 'frames': len(info),
            'moments': len(info & moments), 'mode': listener.mode,
            'stages_ms': {k: np.asarray(v) * 1e3 for k, v in listener.stage_s.items()}}


def _print_latency(title: str, lat_ms: np.ndarray, target: bool) -> None:
    if not len(lat_ms):
        print(f'  {title}: no cmd/force received   MISSED')
        return
    p99 = float(np.percentile(lat_ms, 99))
    if target:
        missed = '' if p99 <= TARGET_P99_MS else '   MISSED'
        goal = f' (target p99 <= {TARGET_P99_MS} ms){missed}'
    else:
        goal = ' (no latency target at this rate)'
    print(f'  {title}: {len(lat_ms)} commands, p50 {np.percentile(lat_ms, 50):.2f} ms, '
          f'p99 {p99:.2f} ms, max {lat_ms.max():.2f} ms{goal}')


def main(argv=None) -> int:
    """Command-line entry; always returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--actuation', choices=('mavlink', 'force'), default='mavlink',
                    help='mavlink: through the bridge (default); force: sim takes cmd/force')
    args = ap.parse_args(argv)
    how = 'through the bridge' if args.actuation == 'mavlink' else 'with cmd/force to the sim'
    print(f'bench_graph: uam-graph --isolated, paper_sim {how}, {args.seconds:g} s measured '
          f'per run; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs')
    with tempfile.TemporaryDirectory(prefix='bench_graph_') as tmp:
        for hz in (50.0, 100.0):
            res = _run_graph(0.0 if hz == 50.0 else hz, args.seconds, f'{tmp}/{int(hz)}',
                             args.actuation)
            if 'error' in res:
                print(f'  camera {hz:g} Hz: {res["error"]}   MISSED')
                continue
            _print_latency(f'camera {hz:g} Hz, image stamp -> cmd/force received',
                           res['latency_ms'], target=hz == 50.0)
            for stage, lat in res['stages_ms'].items():
                if len(lat):
                    print(f'    stage: image stamp -> {stage} received: p50 '
                          f'{np.percentile(lat, 50):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms')
            dropped = res['frames'] - res['moments']
            flag = '' if dropped == 0 and res['frames'] else '   MISSED'
            print(f'  camera {hz:g} Hz: {res["frames"]} frames published '
                  f'({res["frames"] / args.seconds:.1f} Hz), {res["moments"]} image_moments '
                  f'received, {dropped} dropped (target 0){flag}; last mode {res["mode"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
