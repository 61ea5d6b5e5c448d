"""``uam-graph``: run the whole UAM graph, one OS process per node, and supervise it.

    uam-graph [--scenario NAME|PATH] [--duration S] [--bag DIR] [--isolated]
              [--actuation mavlink|force] [--seed N] [--disturbance KIND]
              [--camera-rate-hz HZ] [--camera-delay-frames N] [--set NODE.PARAM=VALUE ...]
              [--log-dir DIR] [--params-dir DIR] [--no-start]

Flow:
1. the ROS domain: ``ROS_DOMAIN_ID`` of the environment, or with ``--isolated`` a random
   free one (printed as ``ROS_DOMAIN_ID=<n>``);
2. one params file per node, ``config/<node>.yaml`` merged with the scenario
   (``uam_sim.scenario_params``), written to a temporary folder (or ``--params-dir``);
3. ``uam-bag record -o DIR --all`` first when ``--bag`` is given;
4. every node as ``<venv>/bin/<exe> --ros-args --params-file F`` (executables next to
   ``sys.executable``; each child is told to die with this process);
5. a small in-process supervisor node waits for the services; with ``--actuation mavlink``
   (the default: controller -> ``cmd/force`` -> bridge -> MAVLink over UDP loopback -> the
   sim's autopilot -> plant) it waits for the autopilot link (``fcu/state``), calls
   ``fcu/arm`` then ``fcu/offboard`` and checks the answers; once ``image_moments`` and
   ``contact_wrench`` stream it calls ``controller/start`` (unless ``--no-start``), and
   follows ``controller/mode``, printing each transition;
6. the run ends at DONE, after ``--duration`` seconds (default: the scenario's), on
   Ctrl-C / SIGTERM, or when a node dies (reported with its exit code); then SIGINT to
   every child (the recorder last), a wait, SIGKILL for stragglers.

Exit codes: 0 on a clean run; 1 when a node died or the start-up failed (service missing,
arming refused, ...); 2 for bad arguments or a bad scenario. Lines printed on stdout are
meant to be read by people and by the graph test: ``ROS_DOMAIN_ID=<n>``,
``started <node> pid <pid>``, ``mode <t> <MODE>: <reason>``, ``bag: <DIR>``,
``exit <node> <code>``.
"""

import argparse
import ctypes
import json
import os
import pathlib
import random
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import Dict, List, Optional, Sequence, Tuple

import yaml

EXECUTABLES = {
    'sim': 'sim', 'tag_detector': 'tag_detector', 'image_moments': 'image_moments',
    'disturbance_observer': 'disturbance_observer', 'hybrid_controller': 'hybrid_controller',
    'mavlink_bridge': 'mavlink_bridge',
}
EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
DOMAIN_RANGE = (100, 200)
_RTPS_PORT = (7400, 250, 10)  # port base, domain gain, participant 0 unicast offset
_PR_SET_PDEATHSIG = 1


class GraphError(RuntimeError):
    """The graph could not be started or supervised; the message says what failed."""


def _say(text: str) -> None:
    sys.stdout.write(text + '\n')
    sys.stdout.flush()


def pick_free_domain(attempts: int = 30) -> int:
    """Return a random ROS domain id in [100, 200] whose first participant port is unused."""
    rng = random.SystemRandom()
    base, gain, offset = _RTPS_PORT
    domain = rng.randint(*DOMAIN_RANGE)
    for _ in range(attempts):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind(('0.0.0.0', base + gain * domain + offset))
                return domain
            except OSError:
                domain = rng.randint(*DOMAIN_RANGE)
    return domain


def free_udp_port() -> int:
    """Return a UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(('127.0.0.1', 0))
        return int(sock.getsockname()[1])


def _die_with_parent() -> None:
    """Run in the child before exec: SIGTERM it when uam-graph dies (Linux only)."""
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def parse_set(items: Sequence[str]) -> Dict[str, Dict[str, object]]:
    """Return ``--set node.param=value`` items as ``{node: {param: value}}`` (YAML values).

    Raises:
        ValueError: for an item without ``node.`` or ``=``.
    """
    out: Dict[str, Dict[str, object]] = {}
    for item in items:
        key, sep, text = item.partition('=')
        node, dot, param = key.partition('.')
        if not sep or not dot or not node or not param:
            raise ValueError(f'--set {item!r}: expected NODE.PARAM=VALUE')
        out.setdefault(node, {})[param] = yaml.safe_load(text) if text else ''
    return out


class Child:
    """One supervised process."""

    def __init__(self, name: str, argv: List[str], env: Dict[str, str],
                 log_dir: Optional[pathlib.Path]) -> None:
        self.name = name
        self.argv = argv
        self._log = None
        out = None
        if log_dir is not None:
            self._log = open(log_dir / f'{name}.log', 'wb')
            out = self._log
        self.proc = subprocess.Popen(argv, env=env, stdout=out, stderr=subprocess.STDOUT
                                     if out is not None else None, stdin=subprocess.DEVNULL,
                                     start_new_session=True, preexec_fn=_die_with_parent)
        self.stopping = False

    @property
    def pid(self) -> int:
        """Return the process id."""
        return self.proc.pid

    def poll(self) -> Optional[int]:
        """Return the exit code, or None while running."""
        return self.proc.poll()

    def close_log(self) -> None:
        """Close the log file."""
        if self._log is not None:
            self._log.close()
            self._log = None


class Supervisor:
    """Starts, watches and stops the children (see the module docstring)."""

    def __init__(self, env: Dict[str, str], log_dir: Optional[pathlib.Path]) -> None:
        self.env = env
        self.log_dir = log_dir
        self.children: List[Child] = []
        self.died: List[Tuple[str, int]] = []

    def start(self, name: str, argv: List[str]) -> Child:
        """Start one child and print its pid."""
        exe = argv[0]
        if not os.path.isfile(exe) or not os.access(exe, os.X_OK):
            raise GraphError(f'{name}: executable {exe} not found (are the packages '
                             'installed in this environment?)')
        child = Child(name, argv, self.env, self.log_dir)
        self.children.append(child)
        _say(f'started {name} pid {child.pid}')
        return child

    def check(self) -> Optional[Tuple[str, int]]:
        """Return ``(name, code)`` of a child that exited on its own, else None."""
        for child in self.children:
            code = child.poll()
            if code is not None and not child.stopping:
                child.stopping = True
                self.died.append((child.name, code))
                return child.name, code
        return None

    def stop(self, timeout_s: float = 8.0) -> Dict[str, int]:
        """SIGINT every child (the recorder last), wait, SIGKILL stragglers; return codes."""
        nodes = [c for c in self.children if c.name != 'bag']
        bags = [c for c in self.children if c.name == 'bag']
        codes: Dict[str, int] = {}
        for group, wait_s in ((nodes, timeout_s), (bags, timeout_s)):
            for child in group:
                child.stopping = True
                if child.poll() is None:
                    try:
                        child.proc.send_signal(signal.SIGINT)
                    except ProcessLookupError:
                        pass
            deadline = time.monotonic() + wait_s
            for child in group:
                # A SIGINT that lands while a child is still importing can be swallowed:
                # repeat it every second until the deadline.
                while child.poll() is None and time.monotonic() < deadline:
                    try:
                        child.proc.wait(min(1.0, max(0.0, deadline - time.monotonic())))
                    except subprocess.TimeoutExpired:
                        try:
                            child.proc.send_signal(signal.SIGINT)
                        except ProcessLookupError:
                            pass
                try:
                    child.proc.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    _say(f'{child.name} (pid {child.pid}) did not stop on SIGINT: SIGKILL')
                    child.proc.kill()
                    child.proc.wait(5.0)
                codes[child.name] = child.proc.returncode
                child.close_log()
        for name, code in codes.items():
            _say(f'exit {name} {code}')
        return codes


class _Stop:
    """Set by SIGINT / SIGTERM."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: Optional[int] = None

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum, _frame) -> None:
        self.signal = signum
        self.event.set()


def _build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='uam-graph', description=__doc__.split('\n\n')[0])
    ap.add_argument('--scenario', default='paper_sim', help='scenario name or YAML path')
    ap.add_argument('--duration', type=float, default=None,
                    help="seconds of flight after controller/start (default: the scenario's)")
    ap.add_argument('--bag', default=None, metavar='DIR', help='record all topics into DIR')
    ap.add_argument('--isolated', action='store_true',
                    help='use a random free ROS_DOMAIN_ID instead of the environment one')
    ap.add_argument('--actuation', choices=('mavlink', 'force'), default='mavlink',
                    help='mavlink: through the bridge and the sim autopilot (default); '
                    'force: the sim takes cmd/force directly')
    ap.add_argument('--seed', type=int, default=None)
    ap.add_argument('--disturbance', default='',
                    help='none | time_varying | constant | random (default: the scenario)')
    ap.add_argument('--camera-rate-hz', type=float, default=0.0)
    ap.add_argument('--camera-delay-frames', type=int, default=0)
    ap.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                    help='extra parameter for one node (YAML value), repeatable')
    ap.add_argument('--log-dir', default=None, help='write each node output to DIR/<node>.log')
    ap.add_argument('--params-dir', default=None, help='keep the params files in DIR')
    ap.add_argument('--no-start', action='store_true',
                    help='do not call controller/start (the graph idles until --duration)')
    ap.add_argument('--startup-timeout', type=float, default=30.0,
                    help='seconds to wait for services and the autopilot link')
    return ap


class _Watch:
    """The in-process rclpy supervisor node: services, fcu/state and controller/mode."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import String
        from std_srvs.srv import SetBool, Trigger

        from geometry_msgs.msg import Vector3Stamped, WrenchStamped

        from uam_perception.node_util import make_executor
        from uam_perception.qos import LATCHED, RELIABLE

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('uam_graph', context=self.context)
        self.executor = make_executor(context=self.context)   # the nodes' (UAM_EXECUTOR)
        self.executor.add_node(self.node)
        self.modes: List[Tuple[float, str]] = []
        self.fcu: Dict[str, object] = {}
        self.node.create_subscription(String, 'controller/mode', self._on_mode, LATCHED)
        self.node.create_subscription(String, 'fcu/state', self._on_fcu, LATCHED)
        # Data flow: the controller is started only once moments and wrenches stream.
        self.last_rx: Dict[str, float] = {}
        self._data_subs = [
            self.node.create_subscription(kind, topic, self._seen(topic), RELIABLE)
            for topic, kind in (('image_moments', Vector3Stamped),
                                ('contact_wrench', WrenchStamped))]
        self.arm = self.node.create_client(SetBool, 'fcu/arm')
        self.offboard = self.node.create_client(SetBool, 'fcu/offboard')
        self.start = self.node.create_client(Trigger, 'controller/start')
        self.SetBool, self.Trigger = SetBool, Trigger
        self.t0 = time.monotonic()

    def stop_watching_data(self) -> None:
        """Drop the start-up data subscriptions once the controller is started.

        They bring 150 messages/s the supervisor no longer needs; on 2 cores its CPU
        competes with the graph's own latency.
        """
        for sub in self._data_subs:
            self.node.destroy_subscription(sub)
        self._data_subs = []

    def _seen(self, topic: str):
        def callback(_msg) -> None:
            self.last_rx[topic] = time.monotonic()
        return callback

    def streaming(self, max_age_s: float = 0.5) -> bool:
        """Return True when image_moments and contact_wrench arrived in the last max_age_s."""
        now = time.monotonic()
        return all(now - self.last_rx.get(t, -1e9) < max_age_s
                   for t in ('image_moments', 'contact_wrench'))

    def _on_mode(self, msg) -> None:
        if self.modes and self.modes[-1][1] == msg.data:
            return
        t = time.monotonic() - self.t0
        self.modes.append((t, msg.data))
        _say(f'mode {t:.2f} {msg.data}')

    def _on_fcu(self, msg) -> None:
        try:
            self.fcu = json.loads(msg.data)
        except ValueError:
            self.fcu = {}

    @property
    def mode(self) -> str:
        """Return the current mode name ('' before the first message)."""
        return self.modes[-1][1].split(':', 1)[0].strip() if self.modes else ''

    def spin(self, seconds: float) -> None:
        """Process callbacks for about ``seconds``."""
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def call(self, client, request, timeout_s: float, alive) -> Optional[object]:
        """Call a service and wait for the answer (None on timeout or when ``alive()`` fails)."""
        future = client.call_async(request)
        end = time.monotonic() + timeout_s
        while not future.done() and time.monotonic() < end and alive():
            self.executor.spin_once(timeout_sec=0.05)
        return future.result() if future.done() else None

    def close(self) -> None:
        """Destroy the node and shut the private context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def _wait(what: str, cond, watch: _Watch, alive, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        if not alive():
            raise GraphError(f'stopped while waiting for {what}')
        if time.monotonic() > end:
            raise GraphError(f'timed out after {timeout_s:.0f} s waiting for {what}')
        watch.spin(0.1)


def _bring_up(watch: _Watch, args, alive) -> None:
    """Wait for the services and arm / switch to offboard / start, checking each answer."""
    t_out = args.startup_timeout
    if args.actuation == 'mavlink':
        _wait('fcu/arm and fcu/offboard', lambda: watch.arm.service_is_ready()
              and watch.offboard.service_is_ready(), watch, alive, t_out)
        _wait('the autopilot link (fcu/state link_alive)',
              lambda: bool(watch.fcu.get('link_alive')), watch, alive, t_out)
        for client, what in ((watch.arm, 'fcu/arm'), (watch.offboard, 'fcu/offboard')):
            answer = watch.call(client, watch.SetBool.Request(data=True), t_out, alive)
            if answer is None:
                raise GraphError(f'{what}: no answer within {t_out:.0f} s')
            if not answer.success:
                raise GraphError(f'{what} refused: {answer.message}')
            _say(f'{what}: {answer.message or "ok"}')
    _wait('controller/start', watch.start.service_is_ready, watch, alive, t_out)
    _wait('controller/mode', lambda: bool(watch.modes), watch, alive, t_out)
    _wait('image_moments and contact_wrench to stream', watch.streaming, watch, alive, t_out)
    watch.spin(0.5)
    if args.no_start:
        return
    answer = watch.call(watch.start, watch.Trigger.Request(), t_out, alive)
    if answer is None:
        raise GraphError(f'controller/start: no answer within {t_out:.0f} s')
    if not answer.success:
        raise GraphError(f'controller/start refused: {answer.message}')
    _say(f'controller/start: {answer.message or "ok"}')
    watch.stop_watching_data()


def run(argv: Optional[Sequence[str]] = None) -> int:
    """Run the graph (see the module docstring); return the exit code."""
    args = _build_parser().parse_args(argv)
    from uam_perception.node_util import executor_kind

    from .scenario import load_scenario
    from .scenario_params import (GraphOptions, graph_nodes, node_parameters,
                                  write_params_files)
    try:
        if args.duration is not None and not args.duration > 0:
            raise ValueError(f'--duration {args.duration} must be > 0')
        executor_kind()      # a bad UAM_EXECUTOR stops here, not in every child
        scn = load_scenario(args.scenario)
        options = GraphOptions(
            actuation=args.actuation, mavlink_port=free_udp_port(), seed=args.seed,
            disturbance=args.disturbance, camera_rate_hz=args.camera_rate_hz,
            camera_delay_frames=args.camera_delay_frames, overrides=parse_set(args.set))
        params = node_parameters(scn, options)
    except ValueError as err:
        _say(f'uam-graph: {err}')
        return EXIT_USAGE
    duration = scn.duration_s if args.duration is None else args.duration
    if args.isolated:
        domain = pick_free_domain()
    else:
        try:
            domain = int(os.environ.get('ROS_DOMAIN_ID', '0') or 0)
        except ValueError:
            _say(f'uam-graph: ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]!r} is not a number')
            return EXIT_USAGE
    _say(f'ROS_DOMAIN_ID={domain}')
    for np_ in params.values():
        if not np_.base_found:
            _say(f'warning: config/{np_.node}.yaml not found; scenario values passed as they '
                 'are')
        if np_.ignored:
            _say(f'warning: {np_.node} does not declare {list(np_.ignored)}: not applied')
    own_dir = args.params_dir is None
    paths = write_params_files(params, args.params_dir)
    params_dir = pathlib.Path(next(iter(paths.values()))).parent
    _say(f'params: {params_dir}')
    log_dir = None
    if args.log_dir:
        log_dir = pathlib.Path(args.log_dir)
        log_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    bin_dir = pathlib.Path(sys.executable).parent
    sup = Supervisor(env, log_dir)
    stop = _Stop()
    stop.install()
    watch = None
    code = EXIT_OK

    def alive() -> bool:
        died = sup.check()
        if died is not None:
            _say(f'{died[0]} died with exit code {died[1]}')
        return not sup.died and not stop.event.is_set()

    try:
        if args.bag:
            sup.start('bag', [str(bin_dir / 'uam-bag'), 'record', '-o', args.bag, '--all'])
        for node in graph_nodes(options):
            sup.start(node, [str(bin_dir / EXECUTABLES[node]), '--ros-args', '--params-file',
                             paths[node]])
        watch = _Watch(domain)
        _bring_up(watch, args, alive)
        end = time.monotonic() + duration
        while alive() and time.monotonic() < end and watch.mode != 'DONE':
            watch.spin(0.1)
        if stop.event.is_set():
            _say(f'stopping on signal {stop.signal}')
        elif watch.mode == 'DONE':
            _say('scenario done')
        elif not sup.died:
            _say(f'duration {duration:g} s reached in mode {watch.mode}')
    except GraphError as err:
        if stop.event.is_set():
            _say(f'stopping on signal {stop.signal} (during start-up)')
        else:
            _say(f'uam-graph: {err}')
            code = EXIT_FAILED
    finally:
        if watch is not None:
            watch.close()
        sup.stop()
        if own_dir:
            shutil.rmtree(params_dir, ignore_errors=True)
    if sup.died:
        for name, died_code in sup.died:
            _say(f'node {name} died with exit code {died_code}')
        code = EXIT_FAILED
    if args.bag:
        _say(f'bag: {os.path.abspath(args.bag)}')
    return code


class GraphProcess:
    """``uam-graph`` run as a child process, its stdout lines collected (tests, benchmarks).

    Args:
        args: ``uam-graph`` arguments (e.g. ``['--isolated', '--duration', '20']``).
        env: environment (default: this process's).
    """

    def __init__(self, args: Sequence[str], env: Optional[Dict[str, str]] = None) -> None:
        exe = pathlib.Path(sys.executable).parent / 'uam-graph'
        self.proc = subprocess.Popen([str(exe), *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=dict(env or os.environ, PYTHONUNBUFFERED='1'))
        self.lines: List[str] = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for raw in self.proc.stdout:
            with self._cond:
                self.lines.append(raw.decode('utf-8', 'replace').rstrip('\n'))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_line(self, prefix: str, timeout_s: float) -> Optional[str]:
        """Return the first line starting with ``prefix`` (None on timeout or exit)."""
        end = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for line in self.lines:
                    if line.startswith(prefix):
                        return line
                left = end - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    return None
                self._cond.wait(min(left, 0.2))

    def domain_id(self, timeout_s: float = 30.0) -> int:
        """Return the ROS domain the graph uses.

        Raises:
            GraphError: when the line did not come.
        """
        line = self.wait_line('ROS_DOMAIN_ID=', timeout_s)
        if line is None:
            raise GraphError('uam-graph printed no ROS_DOMAIN_ID: ' + ' | '.join(self.lines))
        return int(line.split('=', 1)[1])

    def pids(self) -> Dict[str, int]:
        """Return ``{node: pid}`` from the ``started <node> pid <pid>`` lines."""
        out = {}
        for line in list(self.lines):
            parts = line.split()
            if len(parts) == 4 and parts[0] == 'started' and parts[2] == 'pid':
                out[parts[1]] = int(parts[3])
        return out

    def wait(self, timeout_s: float) -> int:
        """Wait for the exit and return the code; SIGINT then SIGKILL it on timeout."""
        try:
            code = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            code = self.proc.returncode
        self._reader.join(5.0)
        return code

    def stop(self, timeout_s: float = 20.0) -> None:
        """SIGINT the graph (it stops its children); SIGKILL it if it does not exit."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)


def pid_alive(pid: int) -> bool:
    """Return True when ``pid`` exists and is not a zombie."""
    try:
        with open(f'/proc/{pid}/stat', 'r', encoding='ascii') as f:
            state = f.read().rsplit(')', 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != 'Z'


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Console entry point of ``uam-graph``."""
    return run(argv)


if __name__ == '__main__':
    sys.exit(main())
