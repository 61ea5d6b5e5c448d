"""The processes of ``uam-graph``: start, watch and stop them, and the numbers they need.

No rclpy here (``uam_sim.bringup.graph`` is the CLI that uses it): :class:`Child` (one
process, its log, its CPUs), :class:`Supervisor` (the children, respawns, busy loops, the
stop sequence), :class:`StopSignal` (SIGINT / SIGTERM), the ROS domain
(:func:`pick_free_domain`), free MAVLink ports (:func:`free_udp_port`), the vehicles'
namespaces and the ``--cpus`` lists. Every line meant for the user goes through
:func:`say` (stdout, flushed: the graph test reads it).
"""

import ctypes
import os
import pathlib
import random
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import Dict, List, Optional, Sequence, Tuple

# --composed: the vehicle side as one process of the onboard container
ONBOARD = 'onboard'
CPU_GROUPS = ('vehicle', 'sim', 'busy', 'bag')
DOMAIN_RANGE = (100, 200)
_RTPS_PORT = (7400, 250, 10)  # port base, domain gain, participant 0 unicast offset
_FREE_PORT_OFFSETS = (200, 249)   # free_udp_port: offsets in a domain block no DDS uses
_PR_SET_PDEATHSIG = 1
BUSY_ARGV = ('sh', '-c', 'while :; do :; done')
MAX_VEHICLES = 16
_NS_RE = re.compile(r'^[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$')


class GraphError(RuntimeError):
    """The graph could not be started or supervised; the message says what failed."""


def say(text: str) -> None:
    """Print one line for the user (and the graph test) on stdout, flushed at once."""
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


def _ephemeral_low(default: int = 32768) -> int:
    """Return the lowest port the kernel hands to a socket bound to port 0 (Linux)."""
    try:
        with open('/proc/sys/net/ipv4/ip_local_port_range', encoding='ascii') as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return default


def free_udp_port(attempts: int = 50) -> int:
    """Return a UDP port on 127.0.0.1 that is free now and that nobody takes by chance.

    The port is chosen where neither the kernel nor DDS puts a socket of its own: below
    the ephemeral range (``ip_local_port_range``, 32768-60999 by default; a port there that
    was "free a moment ago" is the next one handed to any socket bound to port 0), and at
    offsets 200-249 of a DDS domain's block of 250 ports (Fast DDS participant ``i`` of
    domain ``d`` binds ``7400 + 250 d + 10 + 2 i`` and the next port: offset 200 would be
    participant 95). Seen in issue 16: the sim's MAVLink port, picked with port 0 in the
    ephemeral range, was bound by a DDS participant of a domain 100-200 before the bridge
    started ("Address already in use"); the bridge died, no imu, no image_moments, the
    controller stayed IDLE. Random among about 5 000 ports (so two graphs rarely pick the
    same) and bound once to check that it is free; after ``attempts`` taken ones, port 0.
    """
    rng = random.SystemRandom()
    base, gain, _ = _RTPS_PORT
    blocks = (_ephemeral_low() - base) // gain       # whole domain blocks below it
    for _ in range(attempts if blocks >= 2 else 0):
        port = base + gain * rng.randint(1, blocks - 1) + rng.randint(*_FREE_PORT_OFFSETS)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind(('127.0.0.1', port))
                return port
            except OSError:
                continue
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(('127.0.0.1', 0))
        return int(sock.getsockname()[1])


def free_udp_ports(first: int, count: int) -> List[int]:
    """Return one MAVLink port per vehicle, all apart, ``first`` the first vehicle's."""
    ports = [first]
    while len(ports) < count:
        port = free_udp_port()
        if port not in ports:
            ports.append(port)
    return ports


def ros_domain(isolated: bool) -> int:
    """Return the ROS domain: a random free one, or ``ROS_DOMAIN_ID`` of the environment.

    Raises:
        ValueError: when ``ROS_DOMAIN_ID`` is not a number.
    """
    if isolated:
        return pick_free_domain()
    try:
        return int(os.environ.get('ROS_DOMAIN_ID', '0') or 0)
    except ValueError:
        raise ValueError(f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]!r} is not a number'
                         ) from None


def _base(name: str) -> str:
    """Return a process name without its vehicle's prefix (``uav1/sim`` -> ``sim``)."""
    return name.rsplit('/', 1)[-1]


def vehicle_namespaces(namespace: str, vehicles: int) -> List[str]:
    """Return the namespace of each vehicle (``--namespace``, ``--vehicles``).

    One vehicle: ``[namespace]`` ('' = the root); N > 1: ``<prefix>1 .. <prefix>N`` with
    ``namespace`` as the prefix (default ``uav``).

    Raises:
        ValueError: for N < 1 or a namespace ROS does not accept.
    """
    ns = namespace.strip('/')
    if not 1 <= vehicles <= MAX_VEHICLES:
        raise ValueError(f'--vehicles {vehicles} must be in [1, {MAX_VEHICLES}]')
    if ns and not _NS_RE.match(ns):
        raise ValueError(f'--namespace {namespace!r}: expected names like uav1 or fleet/uav '
                         '(letters, digits, _; each part starting with a letter)')
    if vehicles == 1:
        return [ns]
    return [f'{ns or "uav"}{i}' for i in range(1, vehicles + 1)]


def namespace_args(ns: str) -> List[str]:
    """Return the ``--ros-args`` rules that put a process's nodes under ``/ns``.

    tf2's absolute ``/tf`` and ``/tf_static`` are remapped into the namespace too (as
    multi-robot launch files do), so that two vehicles' frames never meet.
    """
    if not ns:
        return []
    return ['-r', f'__ns:=/{ns}', '-r', '/tf:=tf', '-r', '/tf_static:=tf_static']


def _die_with_parent() -> None:
    """Run in the child before exec: SIGTERM it when uam-graph dies (Linux only)."""
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def _child_setup(cpus: Optional[Sequence[int]]):
    """Return the child's pre-exec function: die with uam-graph, then the CPU affinity."""
    def setup() -> None:
        _die_with_parent()
        if cpus:
            os.sched_setaffinity(0, set(cpus))
    return setup


def parse_cpu_list(text: str) -> Tuple[int, ...]:
    """Return the CPUs of a list such as ``0``, ``0,1`` or ``0-3`` (sorted, distinct).

    Raises:
        ValueError: for a malformed list or a CPU this machine does not have.
    """
    cpus = set()
    n_cpus = os.cpu_count() or 1
    for part in text.split(','):
        lo, dash, hi = part.strip().partition('-')
        try:
            first, last = int(lo), int(hi if dash else lo)
        except ValueError:
            raise ValueError(f'CPU list {text!r}: expected numbers like 0,1 or 0-3') from None
        if not 0 <= first <= last < n_cpus:
            raise ValueError(f'CPU list {text!r}: CPUs are 0-{n_cpus - 1} here')
        cpus.update(range(first, last + 1))
    return tuple(sorted(cpus))


def parse_cpus(items: Sequence[str], nodes: Sequence[str]) -> Dict[str, Tuple[int, ...]]:
    """Return ``--cpus GROUP=CPUS`` items as ``{group: cpus}``.

    Raises:
        ValueError: for an item without ``=``, an unknown group or a bad CPU list.
    """
    out: Dict[str, Tuple[int, ...]] = {}
    groups = tuple(CPU_GROUPS) + tuple(nodes) + (ONBOARD,)
    for item in items:
        group, sep, text = item.partition('=')
        if not sep or group not in groups:
            raise ValueError(f'--cpus {item!r}: expected GROUP=CPUS with GROUP one of '
                             f'{", ".join(groups)}')
        out[group] = parse_cpu_list(text)
    return out


class Child:
    """One supervised process."""

    def __init__(self, name: str, argv: List[str], env: Dict[str, str],
                 log_dir: Optional[pathlib.Path], append: bool = False,
                 cpus: Optional[Sequence[int]] = None) -> None:
        self.name = name
        self.argv = argv
        self.env = env
        self.cpus = tuple(cpus) if cpus else None
        self._log = None
        out = None
        if log_dir is not None:
            path = log_dir / f'{name}.log'        # uav1/sim.log with --vehicles
            path.parent.mkdir(parents=True, exist_ok=True)
            self._log = open(path, 'ab' if append else 'wb')
            out = self._log
        self.proc = subprocess.Popen(argv, env=env, stdout=out, stderr=subprocess.STDOUT
                                     if out is not None else None, stdin=subprocess.DEVNULL,
                                     start_new_session=True,
                                     preexec_fn=_child_setup(self.cpus))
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

    def __init__(self, env: Dict[str, str], log_dir: Optional[pathlib.Path],
                 respawn: bool = False, cpus: Optional[Dict[str, Tuple[int, ...]]] = None,
                 vehicle: Sequence[str] = ()) -> None:
        self.env = env
        self.log_dir = log_dir
        self.respawn = respawn
        self.cpus = dict(cpus or {})
        self.vehicle = tuple(vehicle)      # the vehicle-side process names
        self.aliases: Dict[str, str] = {}  # node -> the process it runs in (--composed)
        self.children: List[Child] = []
        self.died: List[Tuple[str, int]] = []
        self.respawns: Dict[str, int] = {}
        self.pids: List[int] = []          # every process started, respawns and busy loops too
        self.busy: List[subprocess.Popen] = []

    def cpus_of(self, name: str) -> Optional[Tuple[int, ...]]:
        """Return the CPUs ``--cpus`` pins process ``name`` to (None: not pinned)."""
        if name in self.cpus:
            return self.cpus[name]
        if name in self.vehicle:
            return self.cpus.get('vehicle')
        name = _base(name)
        return self.cpus.get(name if name in CPU_GROUPS else '')

    def start(self, name: str, argv: List[str], env: Optional[Dict[str, str]] = None
              ) -> Child:
        """Start one child (its own ``env`` if given) and print its pid."""
        exe = argv[0]
        if not os.path.isfile(exe) or not os.access(exe, os.X_OK):
            raise GraphError(f'{name}: executable {exe} not found (are the packages '
                             'installed in this environment?)')
        cpus = self.cpus_of(name)
        child = Child(name, argv, env or self.env, self.log_dir, cpus=cpus)
        self.children.append(child)
        self.pids.append(child.pid)
        say(f'started {name} pid {child.pid}')
        if cpus:
            say(f'cpus {name} {",".join(map(str, cpus))}')
        return child

    def start_busy(self, count: int) -> None:
        """Start ``count`` competing busy loops (killed first by :meth:`stop`)."""
        cpus = self.cpus.get('busy')
        for i in range(count):
            proc = subprocess.Popen(BUSY_ARGV, stdin=subprocess.DEVNULL,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    start_new_session=True, preexec_fn=_child_setup(cpus))
            self.busy.append(proc)
            self.pids.append(proc.pid)
            say(f'busy {i} pid {proc.pid}')
        if cpus and count:
            say(f'cpus busy {",".join(map(str, cpus))}')

    def process_of(self, name: str) -> str:
        """Return the process node ``name`` runs in (``onboard`` for a composed one)."""
        return self.aliases.get(name, name)

    def child(self, name: str) -> Optional[Child]:
        """Return the running (latest) process of ``name`` (or of its container), or None."""
        name = self.process_of(name)
        for child in self.children:
            if child.name == name:
                return child
        return None

    def signal(self, name: str, sig: int) -> Optional[int]:
        """Send ``sig`` to the process of ``name``; return its pid (None if it is gone)."""
        child = self.child(name)
        if child is None or child.poll() is not None:
            return None
        try:
            os.kill(child.pid, sig)
        except ProcessLookupError:
            return None
        return child.pid

    def check(self) -> Optional[Tuple[str, int]]:
        """Return ``(name, code)`` of a child that exited on its own, else None.

        With ``respawn`` a node (not the recorder) that exited is started again with the
        same argv instead, its log appended to.
        """
        for i, child in enumerate(self.children):
            code = child.poll()
            if code is None or child.stopping:
                continue
            if self.respawn and _base(child.name) != 'bag':
                child.close_log()
                say(f'{child.name} exited with code {code}')
                new = Child(child.name, child.argv, child.env, self.log_dir, append=True,
                            cpus=child.cpus)
                self.children[i] = new
                self.pids.append(new.pid)
                self.respawns[child.name] = self.respawns.get(child.name, 0) + 1
                say(f'respawn {child.name} pid {new.pid}')
                continue
            child.stopping = True
            self.died.append((child.name, code))
            return child.name, code
        return None

    def _stop_busy(self) -> None:
        for proc in self.busy:
            if proc.poll() is None:
                proc.kill()
        for proc in self.busy:
            try:
                proc.wait(5.0)
            except subprocess.TimeoutExpired:
                say(f'busy loop pid {proc.pid} did not die on SIGKILL')

    def stop(self, timeout_s: float = 8.0) -> Dict[str, int]:
        """Stop everything; return the children's exit codes.

        The busy loops are killed first; then SIGCONT (a stopped child) and SIGINT to every
        child (the recorder last), a wait, SIGKILL for stragglers.
        """
        self._stop_busy()
        nodes = [c for c in self.children if _base(c.name) != 'bag']
        bags = [c for c in self.children if _base(c.name) == 'bag']
        codes: Dict[str, int] = {}
        for group, wait_s in ((nodes, timeout_s), (bags, timeout_s)):
            for child in group:
                child.stopping = True
                if child.poll() is None:
                    try:
                        child.proc.send_signal(signal.SIGCONT)   # a stopped child: wake it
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
                    say(f'{child.name} (pid {child.pid}) did not stop on SIGINT: SIGKILL')
                    child.proc.kill()
                    child.proc.wait(5.0)
                codes[child.name] = child.proc.returncode
                child.close_log()
        for name, code in codes.items():
            say(f'exit {name} {code}')
        return codes


class StopSignal:
    """Set by SIGINT / SIGTERM."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: Optional[int] = None

    def install(self) -> None:
        """Handle SIGINT and SIGTERM from now on."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum, _frame) -> None:
        self.signal = signum
        self.event.set()


def rt_report(sup: Supervisor, priority: int) -> Dict[str, object]:
    """Print and return the scheduling policy each vehicle-side process got."""
    names = {os.SCHED_FIFO: 'SCHED_FIFO', os.SCHED_RR: 'SCHED_RR', os.SCHED_OTHER: 'normal'}
    got: Dict[str, str] = {}
    for name in sup.vehicle:
        child = sup.child(name)
        if child is None or child.poll() is not None:
            continue
        try:
            policy = os.sched_getscheduler(child.pid)
        except OSError:
            continue
        got[name] = names.get(policy, str(policy))
        if policy == os.SCHED_FIFO:
            got[name] += f' {os.sched_getparam(child.pid).sched_priority}'
        note = '' if policy == os.SCHED_FIFO else ' (refused: see its log)'
        say(f'rt-priority {name} {got[name]}{note}')
    return {'requested': priority, 'policy': got}
