"""Benchmark: the vehicle side as one ``onboard`` process against one process per node.

Side by side in one run (issue 12), the vehicle side pinned to one core (``uam-graph
--cpus vehicle=V``) and the simulator, the supervisor and this listener to the other:

1. transport: a ping-pong between two rclpy nodes on the vehicle core, 640x480 mono8
   ``Image`` (the sensor QoS) and ``Vector3Stamped`` (reliable), with the two nodes in
   one context and one executor (what ``onboard`` does: one DDS participant, Fast DDS's
   intra-process delivery), in two contexts of one process, and in two processes (DDS
   between processes on one host); half the round trip, p50 / p99;
2. the graph (``paper_sim`` through the bridge) at 50 and 100 Hz, separate and composed:
   image stamp -> SET_ATTITUDE_TARGET on the wire (p50 / p99 / max), frames dropped
   (``camera/camera_info`` against ``image_moments``, by stamp, as ``bench_graph.py``) and
   the vehicle side's CPU share (``/proc/<pid>/stat`` utime + stime of its processes over
   the window, % of one core); with ``--rt-priority N`` (default 10, 0 = skip) also the
   composed one under SCHED_FIFO N at 100 Hz;
3. with one competing busy loop pinned to the vehicle core (``--busy 1 --cpus busy=V``):
   the whole ``paper_sim`` to DONE, separate, composed and composed under SCHED_FIFO, with
   the fez / qx / qy RMSE of its bag (``uam_sim.eval``, as ``test/test_graph.py``), the
   final mode and the same latency, drop and CPU figures over the flight.

The wire: uam-graph's sim and bridge are pointed at a UDP relay in this process
(``uam_sim.bringup.faults.UdpRelay`` with a tap: ``--set sim.mavlink_url``, ``--set
mavlink_bridge.fcu_url``), which timestamps every SET_ATTITUDE_TARGET the bridge sends
(``time.time()``, the clock of the image stamps). Each ``cmd/force`` the listener received
(stamped with its image) is matched to the first setpoint after its stamp whose thrust axis
is its direction (to 1e-5; the tilt-clamped ones do not match and are counted apart).

    python benchmarks/bench_onboard.py [--seconds 10] [--rt-priority 10] [--no-busy]
                                       [--vehicle-cpu 0] [--sim-cpu 1]

The 100 Hz runs set ``hybrid_controller.env_speed_mps`` to 2 m/s: with the default 0.6
the controller hands over at once at 100 Hz on current main (image error rate 0.71 m/s),
in both layouts, and stops commanding.

Targets for the composed process: p99 <= 8 ms at both rates, no frame dropped at 100 Hz,
<= 30 % of one core at 50 Hz, fez RMSE <= 0.4 N beside the busy loop; MISSED marks a
composed figure over its target. Always exits 0 (benchmarks report, tests assert).
"""

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from bench_graph import Listener  # noqa: I100 (benchmarks/, next to this script)

TARGET_P99_MS = 8.0
TARGET_CPU_PCT = 30.0
TARGET_FEZ_N = 0.4
AXIS_TOL = 1e-5
PINGS = 300
ENV_SPEED_100HZ_MPS = 2.0
PING_HZ = 100.0


# --------------------------------------------------------------------------- transport
def _ping_pong(mode: str, kind: str, domain: int) -> np.ndarray:
    """Return half round trips (ms) of ``PINGS`` pings in ``mode``: one | two | process."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    msg_type, qos, make = _message(kind)
    ctx_a = rclpy.Context()
    rclpy.init(context=ctx_a, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    ping = rclpy.create_node('bench_ping', context=ctx_a)
    got = []
    ping.create_subscription(msg_type, 'bench/pong', lambda m: got.append(time.perf_counter()),
                             qos)
    pub = ping.create_publisher(msg_type, 'bench/ping', qos)
    ex_a = EventsExecutor(context=ctx_a)
    ex_a.add_node(ping)
    ctx_b = ex_b = echo = proc = thread = None
    run = [True]
    if mode == 'one':
        echo = _echo_node(ctx_a, msg_type, qos)
        ex_a.add_node(echo)
    elif mode == 'two':
        ctx_b = rclpy.Context()
        rclpy.init(context=ctx_b, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        echo = _echo_node(ctx_b, msg_type, qos)
        ex_b = EventsExecutor(context=ctx_b)
        ex_b.add_node(echo)

        def spin() -> None:
            while run[0]:
                ex_b.spin_once(timeout_sec=0.05)
        thread = threading.Thread(target=spin, daemon=True)
        thread.start()
    else:
        proc = subprocess.Popen([sys.executable, __file__, '--echo', kind, '--domain',
                                 str(domain)], stdin=subprocess.DEVNULL)
    out = []
    try:
        deadline = time.monotonic() + 30.0      # discovery: the echo answers
        msg = make()
        while not got and time.monotonic() < deadline:
            pub.publish(msg)
            ex_a.spin_once(timeout_sec=0.1)
        if not got:
            return np.array([])
        period = 1.0 / PING_HZ
        for _ in range(PINGS):
            got.clear()
            t0 = time.perf_counter()
            pub.publish(msg)
            while not got and time.perf_counter() - t0 < 0.2:
                ex_a.spin_once(timeout_sec=0.01)
            if got:
                out.append((got[0] - t0) * 0.5e3)
            time.sleep(max(0.0, period - (time.perf_counter() - t0)))
    finally:
        run[0] = False
        if thread is not None:
            thread.join(2.0)
        if proc is not None:
            proc.terminate()
            proc.wait(10.0)
        for ex, ctx in ((ex_b, ctx_b), (ex_a, ctx_a)):
            if ex is not None:
                ex.shutdown()
                ctx.try_shutdown()
    return np.asarray(out)


def _message(kind: str):
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import Image
    from uam_common.ros.qos import RELIABLE, SENSOR

    if kind == 'image':
        def make():
            return Image(height=480, width=640, encoding='mono8', step=640,
                         data=bytes(640 * 480))
        return Image, SENSOR, make
    return Vector3Stamped, RELIABLE, Vector3Stamped


def _echo_node(context, msg_type, qos):
    import rclpy
    node = rclpy.create_node('bench_echo', context=context)
    pub = node.create_publisher(msg_type, 'bench/pong', qos)
    node.create_subscription(msg_type, 'bench/ping', pub.publish, qos)
    return node


def _echo_main(kind: str, domain: int) -> int:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    msg_type, qos, _ = _message(kind)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    ex = EventsExecutor(context=ctx)
    ex.add_node(_echo_node(ctx, msg_type, qos))
    stop = []
    import signal
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    while not stop:
        ex.spin_once(timeout_sec=0.1)
    ex.shutdown()
    ctx.try_shutdown()
    return 0


def _transport_main(domain: int) -> int:
    """Print the ping-pong figures (run pinned to the vehicle core by the parent)."""
    modes = (('one', 'one context, one executor (onboard)'),
             ('two', 'two contexts in one process'),
             ('process', 'two processes (separate nodes)'))
    for kind in ('image', 'vector'):
        for mode, text in modes:
            lat = _ping_pong(mode, kind, domain)
            what = '640x480 mono8 Image' if kind == 'image' else 'Vector3Stamped'
            if not len(lat):
                print(f'  {what:20s} {text:38s}: no answer   MISSED', flush=True)
                continue
            print(f'  {what:20s} {text:38s}: one way p50 {np.percentile(lat, 50):.3f} ms, '
                  f'p99 {np.percentile(lat, 99):.3f} ms ({len(lat)} of {PINGS})', flush=True)
    return 0


# ------------------------------------------------------------------------------- wire
class WireTap:
    """SET_ATTITUDE_TARGET datagrams from the bridge: ``(t_rx, q_ned_frd_wxyz, thrust)``."""

    def __init__(self) -> None:
        from uam_bridge.mav import mavlink
        self._parser = mavlink.MAVLink(None)
        self.events: List[Tuple[float, Tuple[float, ...], float]] = []
        self.measuring = False

    def on_datagram(self, direction: str, data: bytes, t_rx: float) -> None:
        """Relay tap: keep the setpoints the bridge sent (``to_client``) while measuring."""
        if direction != 'to_client' or not self.measuring:
            return
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:   # noqa: B902 (pymavlink raises its own types; not our packets)
            return
        for msg in msgs:
            if msg.get_type() == 'SET_ATTITUDE_TARGET':
                self.events.append((t_rx, tuple(msg.q), float(msg.thrust)))


def wire_latency_ms(forces: Sequence[Tuple[float, float, float, float]],
                    events: Sequence[Tuple[float, Tuple[float, ...], float]]
                    ) -> Tuple[np.ndarray, int]:
    """Return (image stamp -> setpoint on the wire, ms, per matched command; unmatched count)."""
    from uam_bridge.frames import quat_ned_frd_to_enu_flu
    from uam_common.geometry import quat_to_rot

    if not forces or not events:
        return np.array([]), len(forces)
    t_wire = np.array([e[0] for e in events])
    axes = np.array([quat_to_rot(quat_ned_frd_to_enu_flu(np.array(e[1])))[:, 2]
                     for e in events])
    out, unmatched = [], 0
    for stamp, fx, fy, fz in forces:
        f = np.array([fx, fy, fz])
        norm = float(np.linalg.norm(f))
        if norm <= 0.0:
            unmatched += 1
            continue
        ok = (t_wire >= stamp) & (t_wire <= stamp + 0.5) & (
            np.abs(axes - f / norm).max(axis=1) < AXIS_TOL)
        idx = np.flatnonzero(ok)
        if len(idx):
            out.append((t_wire[idx[0]] - stamp) * 1e3)
        else:
            unmatched += 1
    return np.asarray(out), unmatched


# ------------------------------------------------------------------------------ graph
def _cpu_s(pids: Sequence[int]) -> Optional[float]:
    """Return utime + stime of ``pids`` (every thread), s; None when one has gone."""
    tick = os.sysconf('SC_CLK_TCK')
    total = 0
    for pid in pids:
        try:
            with open(f'/proc/{pid}/stat', encoding='ascii') as f:
                fields = f.read().rsplit(')', 1)[1].split()
            total += int(fields[11]) + int(fields[12])
        except (OSError, IndexError, ValueError):
            return None
    return total / tick


def _share(before: Optional[float], after: Optional[float], window_s: float
           ) -> Optional[float]:
    if before is None or after is None:
        return None
    return 100.0 * (after - before) / window_s


def run_graph(layout: str, hz: float, seconds: float, tmp: str, cpus: Tuple[int, int],
              rt: int = 0, busy: bool = False) -> Dict[str, object]:
    """Fly one graph run and return its figures (see the module docstring)."""
    from uam_sim.bringup.faults import UdpRelay
    from uam_sim.bringup.client import GraphProcess
    from uam_sim.bringup.processes import free_udp_port

    tag = f'{layout}_{int(hz)}_{"rt" if rt else "n"}_{"busy" if busy else "q"}'
    sim_port, bridge_port = free_udp_port(), free_udp_port()
    tap = WireTap()
    relay = UdpRelay(sim_port, bridge_port, tap=tap.on_datagram)
    args = ['--isolated', '--scenario', 'paper_sim', '--log-dir', f'{tmp}/{tag}',
            '--cpus', f'vehicle={cpus[0]}', '--cpus', f'sim={cpus[1]}',
            '--set', f'sim.mavlink_url=udpout:127.0.0.1:{sim_port}',
            '--set', f'mavlink_bridge.fcu_url=udpin:127.0.0.1:{bridge_port}']
    if layout == 'composed':
        args.append('--composed')
    if hz != 50.0:
        # At 100 Hz the q-dot estimate is noisier: paper_sim hands over at once on the
        # safety envelope's image error rate (0.71 m/s > env_speed_mps 0.6), in both
        # layouts; a timing run needs the controller to keep commanding.
        args += ['--camera-rate-hz', f'{hz:g}', '--set',
                 f'hybrid_controller.env_speed_mps={ENV_SPEED_100HZ_MPS:g}']
    if rt:
        args += ['--rt-priority', str(rt)]
    bag = f'{tmp}/{tag}_bag'
    if busy:
        args += ['--busy', '1', '--cpus', f'busy={cpus[0]}', '--bag', bag]
    else:
        args += ['--duration', f'{seconds + 5.0:g}']
    graph = GraphProcess(args)
    listener = None
    res: Dict[str, object] = {}
    try:
        listener = Listener(graph.domain_id())
        if graph.wait_line('controller/start', 90.0) is None:
            return {'error': 'the graph did not start: ' + ' | '.join(graph.lines[-6:])}
        pids = [pid for name, pid in graph.pids().items() if name != 'sim']
        sim_pid = graph.pids().get('sim')
        time.sleep(1.0)            # skip the first second (discovery, first frames)
        cpu0, sim0, t0 = _cpu_s(pids), _cpu_s([sim_pid]), time.monotonic()
        listener.measuring = tap.measuring = True
        if busy:                   # the whole flight, to DONE (or the end of the run)
            while graph.proc.poll() is None and not any(
                    ln.startswith(('scenario done', 'duration ', 'node ')) for ln in graph.lines):
                graph.wait_line('scenario done', 0.5)
        else:
            time.sleep(seconds)
        cpu1, sim1, t1 = _cpu_s(pids), _cpu_s([sim_pid]), time.monotonic()
        listener.measuring = tap.measuring = False
        time.sleep(0.5)            # late messages of the window
        res.update(window_s=t1 - t0, cpu_pct=_share(cpu0, cpu1, t1 - t0),
                   sim_cpu_pct=_share(sim0, sim1, t1 - t0), mode=listener.mode)
    finally:
        if listener is not None:
            listener.close()
        if not busy:
            graph.stop()
        graph.wait(120.0)
        relay.close()
    summary = graph.summary() or {}
    info = set(np.round(listener.info_stamps, 6))
    moments = set(np.round(listener.moment_stamps, 6))
    wire, unmatched = wire_latency_ms(listener.forces, tap.events)
    stages = {k: np.asarray(v) * 1e3 for k, v in listener.stage_s.items()}
    stages['cmd/force'] = np.asarray(listener.latency_s) * 1e3
    res.update(wire_ms=wire, unmatched=unmatched, frames=len(info), stages_ms=stages,
               dropped=len(info - moments), summary=summary,
               rt_policy=(summary.get('rt_priority') or {}).get('policy', {}))
    if busy:
        res['modes'] = [m for _, m in summary.get('modes', [])]
        res['rmse'] = _bag_rmse(bag) if os.path.isdir(bag) else None
    return res


def _bag_rmse(bag: str) -> Optional[Dict[str, float]]:
    from uam_sim.eval.bag_eval import bag_arrays, series_from_arrays
    from uam_sim.eval.eval_cli import BAG_END_TRIM_S
    from uam_sim.eval.metrics import compute_metrics
    from uam_sim.world.scenario import load_scenario

    scn = load_scenario('paper_sim')
    try:
        arrays, _ = bag_arrays(bag, scn)
        m = compute_metrics(series_from_arrays(arrays, scn), end_trim_s=BAG_END_TRIM_S)
    except (ValueError, KeyError, OSError) as exc:
        print(f'    bag {bag}: {exc}')
        return None
    return {c: float(m[c]['rmse']) for c in ('fez_n', 'qx_cm', 'qy_cm')}


# ----------------------------------------------------------------------------- report
def _row(title: str, res: Dict[str, object], hz: float, composed: bool) -> None:
    if 'error' in res:
        print(f'  {title:28s} {res["error"]}   MISSED', flush=True)
        return
    wire = res['wire_ms']
    flags = []
    if len(wire):
        p50, p99, top = (float(np.percentile(wire, 50)), float(np.percentile(wire, 99)),
                         float(wire.max()))
        lat = f'p50 {p50:5.2f}  p99 {p99:5.2f}  max {top:6.2f} ms ({len(wire)}'
        lat += f', {res["unmatched"]} unmatched)'
        if composed and p99 > TARGET_P99_MS:
            flags.append('p99')
    else:
        lat = 'no setpoint matched'
        flags.append('latency')
    if composed and hz >= 100.0 and res['dropped']:
        flags.append('drops')
    cpu, sim = res['cpu_pct'], res['sim_cpu_pct']
    if composed and hz == 50.0 and (cpu is None or cpu > TARGET_CPU_PCT) and 'rmse' not in res:
        flags.append('cpu')
    cpu_text = 'n/a (a process ended in the window)' if cpu is None or sim is None else (
        f'{cpu:5.1f} % of a core (sim {sim:4.1f} %)')
    policy = ', '.join(f'{k} {v}' for k, v in res['rt_policy'].items())
    print(f'  {title:28s} {lat}; frames {res["frames"]}, dropped {res["dropped"]}; vehicle '
          f'CPU {cpu_text}; last mode {res["mode"] or "?"}{"; " + policy if policy else ""}'
          f'{"   MISSED " + ",".join(flags) if flags else ""}', flush=True)
    stages = ', '.join(f'{k} {np.percentile(v, 50):.1f}/{np.percentile(v, 99):.1f}'
                       for k, v in res['stages_ms'].items() if len(v))
    print(f'  {"":28s} received here, p50/p99 ms: {stages}', flush=True)
    if 'rmse' in res:
        rmse = res['rmse']
        done = res['modes'][-1:] == ['DONE']
        text = 'no bag' if rmse is None else (f'fez {rmse["fez_n"]:.3f} N, qx '
                                              f'{rmse["qx_cm"]:.2f} cm, qy {rmse["qy_cm"]:.2f} cm')
        bad = composed and (not done or rmse is None or rmse['fez_n'] > TARGET_FEZ_N)
        print(f'  {"":28s} modes {" > ".join(res["modes"])}; RMSE {text}'
              f'{"   MISSED" if bad else ""}', flush=True)


def main(argv=None) -> int:
    """Command-line entry; always returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=10.0, help='measured s per quiet run')
    ap.add_argument('--rt-priority', type=int, default=10, help='SCHED_FIFO runs (0: none)')
    ap.add_argument('--no-busy', action='store_true', help='skip the busy-core flights')
    ap.add_argument('--no-transport', action='store_true', help='skip the ping-pong')
    ap.add_argument('--vehicle-cpu', type=int, default=0)
    ap.add_argument('--sim-cpu', type=int, default=1)
    ap.add_argument('--echo', default=None, help=argparse.SUPPRESS)
    ap.add_argument('--transport-child', action='store_true', help=argparse.SUPPRESS)
    ap.add_argument('--domain', type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.echo:
        return _echo_main(args.echo, args.domain)
    if args.transport_child:
        return _transport_main(args.domain)
    cpus = (args.vehicle_cpu, args.sim_cpu)
    # This process (the listener, the wire relay) and uam-graph with its supervisor run
    # on the sim's core; every thread started from here on inherits it.
    os.sched_setaffinity(0, {args.sim_cpu})
    sys.setswitchinterval(1e-4)    # the relay thread timestamps promptly (bench_bridge.py)
    print(f'bench_onboard: vehicle side on CPU {cpus[0]}, sim + supervisor + listener on CPU '
          f'{cpus[1]}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs',
          flush=True)
    if not args.no_transport:
        from uam_sim.bringup.processes import pick_free_domain
        print('transport (ping-pong on the vehicle core, half the round trip):', flush=True)
        subprocess.call([sys.executable, __file__, '--transport-child', '--domain',
                         str(pick_free_domain())],
                        preexec_fn=lambda: os.sched_setaffinity(0, {cpus[0]}))
    with tempfile.TemporaryDirectory(prefix='bench_onboard_') as tmp:
        print(f'graph, paper_sim through the bridge, {args.seconds:g} s measured per run: '
              'image stamp -> SET_ATTITUDE_TARGET on the wire (100 Hz runs with '
              f'hybrid_controller.env_speed_mps={ENV_SPEED_100HZ_MPS:g})', flush=True)
        for hz in (50.0, 100.0):
            for layout in ('separate', 'composed'):
                res = run_graph(layout, hz, args.seconds, tmp, cpus)
                _row(f'{hz:g} Hz {layout}', res, hz, layout == 'composed')
        if args.rt_priority:
            res = run_graph('composed', 100.0, args.seconds, tmp, cpus, rt=args.rt_priority)
            _row(f'100 Hz composed FIFO {args.rt_priority}', res, 100.0, True)
            _rt_note(res, args.rt_priority)
        if not args.no_busy:
            print(f'beside a busy loop on CPU {cpus[0]}: the whole paper_sim (50 Hz) to DONE',
                  flush=True)
            runs = [('separate', 0), ('composed', 0)]
            if args.rt_priority:
                runs.append(('composed', args.rt_priority))
            for layout, rt in runs:
                res = run_graph(layout, 50.0, 0.0, tmp, cpus, rt=rt, busy=True)
                name = f'busy {layout}' + (f' FIFO {rt}' if rt else '')
                _row(name, res, 50.0, layout == 'composed')
    return 0


def _rt_note(res: Dict[str, object], priority: int) -> None:
    policy = res.get('rt_policy') or {}
    if policy and not all(v.startswith('SCHED_FIFO') for v in policy.values()):
        print(f'  SCHED_FIFO {priority} was refused here (see the onboard log: no '
              'CAP_SYS_NICE / rtprio limit); that row ran with the normal scheduler', flush=True)


if __name__ == '__main__':
    sys.exit(main())
