"""Latency of the MAVLink bridge: ``cmd/force`` received -> SET_ATTITUDE_TARGET on the wire.

One process: the ``mavlink_bridge`` node (``udpout`` to loopback) and a publisher node on a
private rclpy Context spun by one executor, the nodes' (``UAM_EXECUTOR``, default the
EventsExecutor); a thread plays the autopilot with a UDP socket (heartbeats out, packets
in). Commands go out at 100 Hz, each with a unique thrust so the packet carrying it can be
told apart from the stream's top-up repeats.
Timestamps are ``time.perf_counter()``:

- ``callback -> wire``: entry of the bridge's ``cmd/force`` callback -> datagram received;
- ``publish -> wire``: just before ``publish()`` -> datagram received (adds DDS delivery).

The GIL switch interval is lowered to 0.1 ms so that the receiving thread can take its
timestamp when the datagram arrives rather than when the executor thread yields.

Usage: ``python benchmarks/bench_bridge.py [--duration 10] [--rate 100]``.
"""

import argparse
import select
import socket
import sys
import threading
import time

from geometry_msgs.msg import Vector3Stamped
import numpy as np
import rclpy
from rclpy.parameter import Parameter

from uam_bridge.bridge_node import BridgeNode
from uam_bridge.mav import mavlink, open_connection
from uam_common.ros.node import make_executor
from uam_common.ros.qos import RELIABLE

MASS_KG = 1.5
HOVER = 0.5
STEP_N = 1e-3


class FakeAutopilot(threading.Thread):
    """Heartbeats out; timestamps every SET_ATTITUDE_TARGET that carries a new thrust."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.conn = open_connection(f'udpin:127.0.0.1:{port}', 57600, 1, 1)
        self.arrivals = {}
        self.stop_event = threading.Event()

    def run(self) -> None:
        """Serve until ``stop_event``: heartbeats at 2 Hz, timestamp arrivals."""
        next_hb = 0.0
        sock = self.conn.port
        while not self.stop_event.is_set():
            now = time.perf_counter()
            if now >= next_hb and self.conn.clients:
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR,
                                             mavlink.MAV_AUTOPILOT_PX4,
                                             mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                             6 << 16, mavlink.MAV_STATE_ACTIVE)
                next_hb = now + 0.5
            ready, _, _ = select.select([sock], [], [], 0.05)
            if not ready:
                continue
            data, addr = sock.recvfrom(65535)
            t_rx = time.perf_counter()
            self.conn.clients.add(addr)
            for msg in self.conn.mav.parse_buffer(data) or []:
                if msg.get_type() != 'SET_ATTITUDE_TARGET':
                    continue
                thrust_n = MASS_KG * 9.81 * msg.thrust / HOVER
                index = int(round((thrust_n - MASS_KG * 9.81) / STEP_N))
                self.arrivals.setdefault(index, t_rx)


def main() -> None:
    """Run the benchmark and print p50 / p99 / max latencies in milliseconds."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=10.0, help='seconds of commands')
    parser.add_argument('--rate', type=float, default=100.0, help='command rate, Hz')
    args = parser.parse_args()
    # The receiving thread needs the GIL to take its timestamp; with CPython's default 5 ms
    # switch interval the measurement itself would add up to 5 ms. 0.1 ms keeps it honest.
    sys.setswitchinterval(1e-4)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    ap = FakeAutopilot(port)
    ap.start()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = BridgeNode(context=ctx, parameter_overrides=[
        Parameter('fcu_url', value=f'udpout:127.0.0.1:{port}'),
        Parameter('mass_kg', value=MASS_KG), Parameter('hover_thrust', value=HOVER),
        Parameter('autopilot', value='px4'), Parameter('target_system', value=1)])
    entry = {}
    original = node.link.submit_force

    def timed_submit(f, now_s):
        index = int(round((float(f[2]) - MASS_KG * 9.81) / STEP_N))
        entry.setdefault(index, time.perf_counter())
        return original(f, now_s)
    node.link.submit_force = timed_submit
    client = rclpy.create_node('bench_bridge_publisher', context=ctx)
    pub = client.create_publisher(Vector3Stamped, 'cmd/force', RELIABLE)
    published = {}
    counter = {'i': 0}

    def publish() -> None:
        counter['i'] += 1
        i = counter['i']
        msg = Vector3Stamped()
        msg.vector.z = MASS_KG * 9.81 + i * STEP_N
        published[i] = time.perf_counter()
        pub.publish(msg)
    ex = make_executor(context=ctx)
    ex.add_node(node)
    ex.add_node(client)
    end = time.perf_counter() + 3.0
    while time.perf_counter() < end and not node.link.link_alive:
        ex.spin_once(timeout_sec=0.01)
    if not node.link.link_alive:
        raise SystemExit('bridge never saw the fake autopilot heartbeat')
    timer = client.create_timer(1.0 / args.rate, publish)
    end = time.perf_counter() + args.duration
    while time.perf_counter() < end:
        ex.spin_once(timeout_sec=0.01)
    client.destroy_timer(timer)
    end = time.perf_counter() + 0.5
    while time.perf_counter() < end:
        ex.spin_once(timeout_sec=0.01)
    ap.stop_event.set()
    ap.join(1.0)
    ex.shutdown()
    node.destroy_node()
    client.destroy_node()
    rclpy.try_shutdown(context=ctx)

    def report(name, starts):
        lat = np.array([ap.arrivals[i] - t for i, t in starts.items() if i in ap.arrivals])
        lat_ms = 1e3 * lat
        print(f'{name:18s} n={lat.size:5d}  p50={np.percentile(lat_ms, 50):.3f} ms  '
              f'p99={np.percentile(lat_ms, 99):.3f} ms  max={lat_ms.max():.3f} ms')
    print(f'bridge latency at {args.rate:.0f} Hz for {args.duration:.0f} s '
          f'({len(published)} commands, {len(ap.arrivals)} distinct setpoints on the wire)')
    report('callback -> wire', entry)
    report('publish -> wire', published)


if __name__ == '__main__':
    main()
