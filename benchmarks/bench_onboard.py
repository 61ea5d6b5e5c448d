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
                                       [--vehicle-cpu 0] [--sim-cpu 1] [--rates 50,100]
                                       [--layouts separate,composed] [--profile S]
                                       [--cpu-quota F[@HZ] ...]

CPU, the figure that a shared machine disturbs least (issue 20): every graph row also
prints the vehicle side's CPU per frame (utime + stime of its processes over the window
divided by the frames of the window), the share of frames that became a ``cmd/force``
(by stamp), the CPU per process (separate) and, from ``UAM_CALLBACK_CPU_DIR``
(``uam_common.ros.callback_cpu``: ``time.thread_time`` around each callback), the CPU of
each node and the ms per call of the costliest callbacks (both layouts). The wall-clock
latencies depend on what else runs on the vehicle core: the CPU row ends with the load
average at the end of the run.

``--profile S`` records S s of the first composed quiet run with py-spy (``pip install -r
requirements-bench.txt``), as::

    py-spy record --nonblocking -r 200 -d S -f raw -o <tmp>/composed_50_n_q_pyspy.txt -p <pid>

and prints the share of the 200 Hz sampling slots in which each function was on the stack
(inclusive) and at its top (own). py-spy counts a thread waiting for the CPU as busy, so
on a loaded machine the busy share overstates the CPU; read the CPU rows for that.
Where py-spy may not attach (no ptrace permission) the row says why. For a flame graph
of a graph you run yourself: ``py-spy record -r 200 -o onboard.svg -p $(pgrep -n
onboard)`` (add ``--native`` to see inside cv2).

``--cpu-quota F[@HZ]`` (repeatable): the whole ``paper_sim`` composed, to DONE, with the
vehicle side capped at F of one core (``uam-graph --cpu-quota F``: a cgroup, v2 ``cpu.max``
or v1 ``cpu.cfs_quota_us``; where neither is writable the row prints uam-graph's reason),
the camera at HZ (default 50): frames -> command (target >= 95 % at 0.25), the latency,
frames dropped, the quota's throttling and the bag's fez / qx / qy RMSE (``uam-eval
--bag``'s metrics; targets at 0.25: fez <= 0.357 N, qx <= 1.24 cm, qy <= 1.16 cm, the
paper's Table II). The flights (busy and capped) record only the topics that evaluation
reads (``uam-graph --bag-topics eval``, session 9): each topic a recorder of another
process takes from the vehicle is one more DDS write per message for it, the cost of the
measurement charged to what is measured (capped at 0.25, today's machine: 70.2 / 70.8 % of
the frames -> command against 54-59 % recording everything); ``--bag-all`` records
everything, as before.

The 100 Hz runs set ``hybrid_controller.env_speed_mps`` to 2 m/s: with the default 0.6
the controller hands over at once at 100 Hz on current main (image error rate 0.71 m/s),
in both layouts, and stops commanding.

Targets for the composed process: p99 <= 8 ms at both rates, no frame dropped at 100 Hz,
<= 20 % of one core at 50 Hz (issue 20; issue 12 had 30 %), fez RMSE <= 0.4 N beside
the busy loop; MISSED marks a composed figure over its target. Always exits 0
(benchmarks report, tests assert).
"""

import argparse
import os
import shlex
import subprocess
import sys
import tempfile
import threading
import time
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from bench_graph import Listener  # noqa: I100 (benchmarks/, next to this script)

TARGET_P99_MS = 8.0
TARGET_CPU_PCT = 20.0
TARGET_CAPPED = {'fez_n': 0.357, 'qx_cm': 1.24, 'qy_cm': 1.16}
TARGET_FEZ_N = 0.4
AXIS_TOL = 1e-5
PINGS = 300
ENV_SPEED_100HZ_MPS = 2.0
PING_HZ = 100.0
PYSPY_RATE_HZ = 200
# py-spy on the composed process: --nonblocking does not pause it to sample (the figures
# then cost the vehicle nothing but the reads); raw = collapsed stacks with counts.
PYSPY_CMD = ('record', '--nonblocking', '-r', '{rate}', '-d', '{s}', '-f', 'raw', '-o',
             '{out}', '-p', '{pid}')
PROFILE_ROWS = 14
CALLBACK_ROWS = 8
TARGET_COMMANDED = 0.95
GRAPH_ARGS: List[str] = []      # --graph-args, for every graph run
# the flights' bag: what uam-eval reads (uam-graph --bag-topics eval), not every topic of the
# vehicle, whose each recorded topic is one more DDS write per message for it; --bag-all
BAG_TOPICS: List[str] = ['--bag-topics', 'eval']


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
              rt: int = 0, busy: bool = False, quota: float = 0.0,
              profile_s: float = 0.0) -> Dict[str, object]:
    """Fly one graph run and return its figures (see the module docstring).

    ``busy`` or ``quota`` (a fraction of one core for the vehicle side, ``uam-graph
    --cpu-quota``) fly the whole scenario to DONE with a bag; ``profile_s`` > 0 records
    that many seconds of the composed process with py-spy (:func:`_profile`).
    """
    from uam_sim.bringup.faults import UdpRelay
    from uam_sim.bringup.client import GraphProcess
    from uam_sim.bringup.processes import free_udp_port

    tag = f'{layout}_{int(hz)}_{"rt" if rt else "n"}_{"busy" if busy else "q"}' + (
        f'_cap{quota:g}' if quota else '')
    flight = busy or bool(quota)
    cb_dir = f'{tmp}/{tag}_callbacks'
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
        args += ['--busy', '1', '--cpus', f'busy={cpus[0]}']
    if quota:
        args += ['--cpu-quota', f'{quota:g}']
    if flight:
        args += ['--bag', bag, *BAG_TOPICS]
    else:
        args += ['--duration', f'{seconds + 5.0 + profile_s:g}']
    graph = GraphProcess(args + GRAPH_ARGS, env=dict(os.environ, UAM_CALLBACK_CPU_DIR=cb_dir))
    prof = None
    listener = None
    res: Dict[str, object] = {}
    try:
        listener = Listener(graph.domain_id())
        if graph.wait_line('controller/start', 90.0) is None:
            return {'error': 'the graph did not start: ' + ' | '.join(graph.lines[-6:])}
        named = {name: pid for name, pid in graph.pids().items() if name not in ('sim', 'bag')}
        pids = list(named.values())
        sim_pid = graph.pids().get('sim')
        time.sleep(1.0)            # skip the first second (discovery, first frames)
        cpu0, sim0, t0 = _cpu_s(pids), _cpu_s([sim_pid]), time.monotonic()
        per0 = {name: _cpu_s([pid]) for name, pid in named.items()}
        cb0 = _snapshots(cb_dir)
        listener.measuring = tap.measuring = True
        if profile_s and 'onboard' in named:
            prof = _profile(named['onboard'], profile_s, f'{tmp}/{tag}_pyspy.txt')
        if flight:                 # the whole flight, to DONE (or the end of the run)
            while graph.proc.poll() is None and not any(
                    ln.startswith(('scenario done', 'duration ', 'node ')) for ln in graph.lines):
                graph.wait_line('scenario done', 0.5)
        else:
            time.sleep(seconds)
        cpu1, sim1, t1 = _cpu_s(pids), _cpu_s([sim_pid]), time.monotonic()
        per1 = {name: _cpu_s([pid]) for name, pid in named.items()}
        listener.measuring = tap.measuring = False
        time.sleep(1.2)            # late messages of the window; a snapshot after it
        res.update(window_s=t1 - t0, load=os.getloadavg()[0], cpu_pct=_share(cpu0, cpu1, t1 - t0),
                   sim_cpu_pct=_share(sim0, sim1, t1 - t0), mode=listener.mode,
                   cpu_s=None if cpu0 is None or cpu1 is None else cpu1 - cpu0,
                   per_process={n: (None if per0[n] is None or per1[n] is None
                                    else per1[n] - per0[n]) for n in named},
                   callbacks=_callback_diff(cb0, _snapshots(cb_dir)))
        if prof is not None:
            res['profile'] = _profile_report(*prof)
    finally:
        if listener is not None:
            listener.close()
        if not flight:
            graph.stop()
        graph.wait(120.0)
        relay.close()
    summary = graph.summary() or {}
    info = set(np.round(listener.info_stamps, 6))
    moments = set(np.round(listener.moment_stamps, 6))
    wire, unmatched = wire_latency_ms(listener.forces, tap.events)
    stages = {k: np.asarray(v) * 1e3 for k, v in listener.stage_s.items()}
    stages['cmd/force'] = np.asarray(listener.latency_s) * 1e3
    commanded = set(np.round([f[0] for f in listener.forces], 6)) & info
    res.update(wire_ms=wire, unmatched=unmatched, frames=len(info), stages_ms=stages,
               dropped=len(info - moments), summary=summary, commanded=len(commanded),
               rt_policy=(summary.get('rt_priority') or {}).get('policy', {}),
               quota=summary.get('cpu_quota'))
    if flight:
        res['modes'] = [m for _, m in summary.get('modes', [])]
        res['rmse'] = _bag_rmse(bag) if os.path.isdir(bag) else None
    return res


# ------------------------------------------------------------------------ CPU by node
def _snapshots(folder: str) -> Dict[int, Dict[str, object]]:
    try:
        from uam_common.ros.callback_cpu import read_snapshots
    except ImportError:        # a checkout before issue 20: no per-callback figures
        return {}
    return {s['pid']: s for s in read_snapshots(folder)} if os.path.isdir(folder) else {}


def _callback_diff(before: Dict[int, Dict[str, object]], after: Dict[int, Dict[str, object]]
                   ) -> List[Dict[str, object]]:
    """Return the per-callback CPU of each vehicle process between two snapshot sets."""
    if not after:
        return []
    from uam_common.ros.callback_cpu import diff
    return [diff(before[pid], snap) for pid, snap in after.items()
            if pid in before and snap['process'] not in ('sim', 'bag')
            and snap['wall_s'] > before[pid]['wall_s']]


def _profile(pid: int, seconds: float, out: str) -> Tuple[subprocess.Popen, str, float]:
    """Start ``py-spy record`` on ``pid`` (``PYSPY_CMD``); return (process, output, seconds)."""
    exe = os.path.join(os.path.dirname(sys.executable), 'py-spy')
    cmd = [exe] + [a.format(rate=PYSPY_RATE_HZ, out=out, pid=pid, s=f'{seconds:g}')
                   for a in PYSPY_CMD]
    print(f'  profile: {" ".join(cmd)}', flush=True)
    try:
        return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True), out, seconds
    except OSError as err:
        print(f'  profile: py-spy not runnable ({err}); pip install -r requirements-bench.txt',
              flush=True)
        return None, out, seconds


def _profile_report(proc: Optional[subprocess.Popen], out: str, seconds: float
                    ) -> Dict[str, object]:
    """Return the share of sampling slots per function (inclusive), from py-spy's raw output.

    py-spy's raw format is one ``frame;frame;...;leaf count`` line per distinct stack; only
    threads running Python are sampled (idle ones are left out), so 100 % minus the
    main thread's samples is the share of time the executor waited.
    """
    if proc is None:
        return {'error': 'py-spy not runnable'}
    try:
        _, err = proc.communicate(timeout=seconds + 30.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        return {'error': 'py-spy did not finish'}
    if proc.returncode or not os.path.isfile(out):
        return {'error': f'py-spy exit {proc.returncode}: {err.strip()[-300:]}'}
    slots = PYSPY_RATE_HZ * seconds
    incl: Dict[str, float] = {}
    own: Dict[str, float] = {}
    busy = 0.0
    with open(out, encoding='utf-8', errors='replace') as f:
        for line in f:
            stack, _, count = line.rstrip('\n').rpartition(' ')
            if not count.isdigit():
                continue
            n = int(count)
            frames = [fr.split(' (', 1)[0] + ' ' + fr.rsplit('/', 1)[-1].split(':', 1)[0]
                      .rstrip(')') for fr in stack.split(';') if fr]
            busy += n
            for name in set(frames):
                incl[name] = incl.get(name, 0.0) + n
            if frames:
                own[frames[-1]] = own.get(frames[-1], 0.0) + n
    top = sorted(incl.items(), key=lambda kv: -kv[1])
    return {'file': out, 'busy_pct': 100.0 * busy / slots,
            'inclusive_pct': [(k, 100.0 * v / slots) for k, v in top[:PROFILE_ROWS]],
            'own_pct': [(k, 100.0 * v / slots) for k, v in
                        sorted(own.items(), key=lambda kv: -kv[1])[:PROFILE_ROWS]]}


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
    _cpu_rows(res)
    if res.get('quota'):
        q = res['quota']
        print(f'  {"":28s} cpu quota {q["fraction"]:.2f} of a core: {q["cpu_s"]:.2f} CPU s used, '
              f'{q["nr_throttled"]} periods throttled ({q["throttled_s"]:.2f} s)', flush=True)
    if 'rmse' in res:
        rmse = res['rmse']
        done = res['modes'][-1:] == ['DONE']
        text = 'no bag' if rmse is None else (f'fez {rmse["fez_n"]:.3f} N, qx '
                                              f'{rmse["qx_cm"]:.2f} cm, qy {rmse["qy_cm"]:.2f} cm')
        bad = composed and (not done or rmse is None or rmse['fez_n'] > TARGET_FEZ_N)
        if res.get('quota') and rmse is not None:      # issue 20: the paper's Table II
            bad = not done or any(rmse[k] > v for k, v in TARGET_CAPPED.items())
        print(f'  {"":28s} modes {" > ".join(res["modes"])}; RMSE {text}'
              f'{"   MISSED" if bad else ""}', flush=True)
    if 'profile' in res:
        _profile_rows(res['profile'])


def _cpu_rows(res: Dict[str, object]) -> None:
    """Print CPU per frame, frames -> command, per process and the top callbacks."""
    frames = res['frames']
    share = res['commanded'] / frames if frames else 0.0
    per_frame = res.get('cpu_s')
    text = 'n/a' if per_frame is None or not frames else f'{1e3 * per_frame / frames:.2f} ms'
    flag = '   MISSED commands' if res.get('quota') and share < TARGET_COMMANDED else ''
    print(f'  {"":28s} vehicle CPU per frame {text}; frames -> command {res["commanded"]} of '
          f'{frames} ({100.0 * share:.1f} %); load average {res.get("load", 0.0):.1f}{flag}',
          flush=True)
    window = res.get('window_s') or 0.0
    procs = res.get('per_process') or {}
    if len(procs) > 1 and window > 0.0:
        print(f'  {"":28s} per process, % of a core: ' + ', '.join(
            f'{n} {100.0 * c / window:.1f}' for n, c in procs.items() if c is not None),
            flush=True)
    for one in res.get('callbacks') or []:
        wall = one['wall_s']
        cbs = sorted(one['callbacks'].items(), key=lambda kv: -kv[1][0])
        total = sum(v[0] for _, v in cbs)
        nodes: Dict[str, float] = {}
        for key, (cpu, _) in cbs:
            nodes[key.split(' ', 1)[0]] = nodes.get(key.split(' ', 1)[0], 0.0) + cpu
        print(f'  {"":28s} {one["process"]}: {100.0 * one["process_cpu_s"] / wall:.1f} % of a '
              f'core over {wall:.1f} s, callbacks {100.0 * total / wall:.1f} % (by node: '
              + ', '.join(f'{n} {100.0 * c / wall:.1f}' for n, c in
                          sorted(nodes.items(), key=lambda kv: -kv[1])) + ')', flush=True)
        print(f'  {"":28s}   ms CPU per call: ' + ', '.join(
            f'{k.split(" ", 1)[0]} {k.rsplit(" ", 1)[-1]} {1e3 * c / max(n, 1):.2f} x{n}'
            for k, (c, n) in cbs[:CALLBACK_ROWS]), flush=True)


def _profile_rows(prof: Dict[str, object]) -> None:
    if 'error' in prof:
        print(f'  {"":28s} profile: {prof["error"]}', flush=True)
        return
    print(f'  {"":28s} profile {prof["file"]}: main thread busy {prof["busy_pct"]:.1f} % of '
          f'the samples; inclusive:', flush=True)
    for name, pct in prof['inclusive_pct']:
        print(f'  {"":30s} {pct:5.1f} %  {name}', flush=True)
    print(f'  {"":28s} own (leaf) time:', flush=True)
    for name, pct in prof['own_pct']:
        print(f'  {"":30s} {pct:5.1f} %  {name}', flush=True)


def main(argv=None) -> int:
    """Command-line entry; always returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=10.0, help='measured s per quiet run')
    ap.add_argument('--rt-priority', type=int, default=10, help='SCHED_FIFO runs (0: none)')
    ap.add_argument('--no-busy', action='store_true', help='skip the busy-core flights')
    ap.add_argument('--no-transport', action='store_true', help='skip the ping-pong')
    ap.add_argument('--rates', default='50,100', help='camera rates of the quiet runs, Hz '
                    '(comma-separated; empty: none)')
    ap.add_argument('--layouts', default='separate,composed', help='layouts of the quiet runs')
    ap.add_argument('--cpu-quota', action='append', default=[], metavar='F[@HZ]',
                    help='also fly paper_sim to DONE composed with the vehicle side capped at F '
                    'of one core (uam-graph --cpu-quota), camera at HZ (default 50); '
                    'repeatable')
    ap.add_argument('--graph-args', default='', metavar='ARGS',
                    help='more uam-graph arguments for every graph run, shell-quoted (e.g. '
                    '"--set mavlink_bridge.spin_rate_hz=100")')
    ap.add_argument('--profile', type=float, default=0.0, metavar='S',
                    help='py-spy the composed process for S s of the first composed quiet run')
    ap.add_argument('--bag-all', action='store_true',
                    help="the flights record every topic (uam-graph --bag) instead of uam-eval's "
                    '(--bag-topics eval): the recorder then costs the vehicle a DDS write per '
                    'message of every topic')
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
    GRAPH_ARGS.extend(shlex.split(args.graph_args))
    if args.bag_all:
        BAG_TOPICS.clear()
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
        profile_s = args.profile
        for hz in [float(x) for x in args.rates.split(',') if x.strip()]:
            for layout in [x.strip() for x in args.layouts.split(',') if x.strip()]:
                prof = profile_s if layout == 'composed' else 0.0
                res = run_graph(layout, hz, args.seconds, tmp, cpus, profile_s=prof)
                profile_s = 0.0 if prof else profile_s
                _row(f'{hz:g} Hz {layout}', res, hz, layout == 'composed')
        if args.rt_priority:
            res = run_graph('composed', 100.0, args.seconds, tmp, cpus, rt=args.rt_priority)
            _row(f'100 Hz composed FIFO {args.rt_priority}', res, 100.0, True)
            _rt_note(res, args.rt_priority)
        for item in args.cpu_quota:
            frac, _, hz_text = item.partition('@')
            hz = float(hz_text or 50.0)
            print(f'composed, vehicle side capped at {float(frac):g} of one core (cgroup quota), '
                  f'camera {hz:g} Hz: the whole paper_sim to DONE; load average '
                  f'{os.getloadavg()[0]:.1f}', flush=True)
            res = run_graph('composed', hz, 0.0, tmp, cpus, quota=float(frac))
            _row(f'cap {float(frac):g} {hz:g} Hz composed', res, hz, True)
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
