"""``uam-graph``: run the whole UAM graph, one OS process per node, and supervise it.

    uam-graph [--scenario NAME|PATH] [--duration S] [--bag DIR] [--isolated]
              [--actuation mavlink|force] [--stack mavlink|px4|mavros] [--seed N]
              [--disturbance KIND] [--method M]
              [--camera-rate-hz HZ] [--camera-delay-frames N] [--set NODE.PARAM=VALUE ...]
              [--log-dir DIR] [--params-dir DIR] [--no-start] [--wait-before-start S]
              [--fault KIND:NODE:AT:FOR ...] [--respawn] [--busy N] [--report]
              [--composed] [--cpus GROUP=CPUS ...] [--rt-priority N] [--cpu-quota F]
              [--namespace NS] [--vehicles N]

Flow:
1. the ROS domain: ``ROS_DOMAIN_ID`` of the environment, or with ``--isolated`` a random
   free one (printed as ``ROS_DOMAIN_ID=<n>``);
2. one params file per node, ``config/<node>.yaml`` merged with the scenario
   (``uam_sim.bringup.scenario_params``), written to a temporary folder (or ``--params-dir``);
3. ``uam-bag record -o DIR --all`` first when ``--bag`` is given;
4. every node as ``<venv>/bin/<exe> --ros-args --params-file F`` (executables next to
   ``sys.executable``; each child is told to die with this process); with ``--composed``
   the vehicle side (``tag_detector`` ... ``mavlink_bridge``) is one process instead,
   ``<venv>/bin/onboard --components ... --params-dir D`` (``uam_common.ros.onboard``: the
   same nodes, names, params files, topics and services in one executor), and the sim
   another;
5. the public ``uam_sim.bringup.MissionClient`` waits until every node is up (its first
   ``/diagnostics`` status), then for the services; with ``--actuation
   mavlink`` (the default: controller -> ``cmd/force`` -> bridge -> MAVLink over UDP
   loopback -> the sim's autopilot -> plant) it waits for the autopilot link
   (``fcu/state``); then until every node of the graph says ``ready: yes`` on
   ``/diagnostics`` (inputs fresh, first output produced: ``uam_common.diagnostics
   .READINESS``), printed ``ready <t>: every node``; it arms and switches to offboard, each
   confirmed by the COMMAND_ACK that ``fcu/state`` reports (the bridge's services answer at
   once), and calls ``controller/start`` (unless ``--no-start``), which the controller
   refuses until the image pipeline is live (asked again once it reports ready). No step
   waits a fixed time; each has ``--startup-timeout`` and its error names what was missing
   (``timed out after 60 s waiting for every node to be ready: image_moments: waiting
   for imu``). Then it follows ``controller/mode``, printing each transition;
6. the run ends at DONE, after ``--duration`` seconds (default: the scenario's), on
   Ctrl-C / SIGTERM, or when a node dies (reported with its exit code); then SIGCONT and
   SIGINT to every child (the recorder last), a wait, SIGKILL for stragglers.

Namespaces and several vehicles (issue 23):
- ``--namespace NS``: every process is started with ``--ros-args -r __ns:=/NS -r
  /tf:=tf -r /tf_static:=tf_static`` (the ``onboard`` process takes them process-wide),
  so every topic and service is under ``/NS`` (``diagnostics`` is relative too); the
  ``--bag`` recorder runs there and records only ``/NS/...`` (``--exclude-regex``); the
  supervisor's ``MissionClient`` and the fault report's subscriptions live in ``/NS``.
- ``--vehicles N`` (N > 1): namespaces ``uav1`` .. ``uavN`` (``--namespace`` is then the
  prefix), one sim and one vehicle side each, in one domain; per vehicle its MAVLink port
  (``free_udp_port``), params folder (``--params-dir D``: ``D/uav1``, ...), bag (``--bag
  D``: ``D/uav1``, ...) and logs (``--log-dir D``: ``D/uav1/<process>.log``); processes
  are named ``uav1/sim``, ``uav1/onboard``, ... and the supervisor's lines of one vehicle
  start with its namespace (``uav1 mode ...``). Each bring-up step is done for every
  vehicle before the next, so the missions start together; the run ends when every
  vehicle is DONE (or on the usual failures). ``--fault`` needs one vehicle.

Fault injection (issue 9; specs parsed by ``uam_sim.bringup.faults``):
- ``--fault KIND:NODE:AT:FOR`` (repeatable). ``AT`` is ``MODE[+S]`` (S seconds after the
  first entry into MODE as printed on ``controller/mode``, e.g. ``SLIDING+1.5``) or plain
  seconds from ``controller/start``; faults act from controller/start on. KIND:
  ``stop`` SIGSTOP the node, SIGCONT after FOR s; ``kill`` SIGKILL it (FOR ignored);
  ``link`` (NODE ``sim`` or ``mavlink_bridge``) the MAVLink link silent for FOR s, both
  ways: with a link fault the sim talks to the bridge through a UDP relay inside uam-graph
  (``uam_sim.bringup.faults.UdpRelay``) that drops the datagrams, otherwise they talk directly;
  ``camera`` (NODE ``sim``) the camera at 10 Hz for FOR s, set through the sim's
  ``set_parameters`` service (``camera_rate_hz``) and set back after; ``mark`` no action,
  only the report (a fault-free reference). One ``fault <t> <kind> <node> ...`` line per
  action.
- ``--respawn``: a node that dies is restarted with the same argv and params (launch's
  respawn), printed ``respawn <node> pid <pid>``; the recorder is not restarted.
- ``--busy N``: N competing busy loops (``sh -c 'while :; do :; done'``) for the whole run,
  printed ``busy <i> pid <pid>``, killed first at the end.
- With ``--composed`` a fault on any vehicle node (``stop:tag_detector:...``,
  ``kill:hybrid_controller:...``) acts on the one ``onboard`` process, i.e. on all five
  nodes at once (its line says so); ``--respawn`` restarts all of them; NODE may also be
  ``onboard``. Link and camera faults are the same in both layouts.

Placement (issue 12):
- ``--cpus GROUP=CPUS`` (repeatable): pin the processes of GROUP to the CPU list (``0``,
  ``0,1``, ``0-1``) before they exec, so every thread inherits it (``taskset``). GROUP:
  ``vehicle`` (the vehicle-side processes: ``onboard``, or the five nodes), ``sim``,
  ``busy`` (the ``--busy`` loops), ``bag``, or one node name (separate layout). Printed
  ``cpus <name> <list>``.
- ``--rt-priority N``: the vehicle-side processes ask for SCHED_FIFO priority N
  (``UAM_RT_PRIORITY``, applied by ``uam_common.ros.node.run_nodes`` to every thread);
  printed after bring-up as ``rt-priority <name> <policy>`` with the policy each got (a
  refusal is explained in that process's log; it then runs with the normal scheduler).
- ``--cpu-quota F``: the vehicle-side processes share F of one core, a cgroup CPU quota
  (``uam_sim.bringup.cpu_quota.CpuQuota``), each moved in right after its start and
  printed as ``cpu-quota <name> <budget>``; the summary's ``cpu_quota`` holds the budget,
  the CPU seconds used and the throttled periods. Where the machine gives no writable
  cgroup the run is refused (exit 1) with what was tried, before any process starts. A
  respawned process runs uncapped.
- The report (with ``--fault``, ``--busy`` or ``--report``; the supervisor then listens to
  ``ground_truth/odom`` and ``contact_wrench``): per fault the ground-truth position at its
  start, the largest distance from it over the next 10 s and the peak force in that window;
  the peak ``|force|`` of ``contact_wrench`` and of the low-passed normal force over the
  run; the autopilot modes of ``fcu/state`` and whether one was a hold / land mode after
  OFFBOARD (a hand-over). With faults, the run goes on after DONE until every fault has
  ended and its 10 s window is observed, and it also ends once a mode other than
  POSITIONING / CONTACT / SLIDING / RETREAT / HOLD has lasted 5 s (HANDOVER, a respawned
  controller's IDLE; HOLD resumes or hands over by itself within ``t_hold_resume_s``;
  not the IDLE of a ``--no-start`` graph nobody has started yet); ``--duration`` caps it.
- Last line of every run: ``summary {json}`` (modes, final mode, faults with their report,
  respawns, deaths, pids, peak forces, autopilot modes, hand-over, hold drift when known,
  ``composed``, ``cpus``, ``rt_priority``: the requested priority and the policy of each
  vehicle-side process, ``cpu_quota``), and ``vehicles``: one row per vehicle (``namespace``,
  ``mavlink_port``, ``bag`` and the per-vehicle keys: modes, final mode, fcu mode, peak
  forces...). With N > 1 the per-vehicle keys are only in the rows and ``final_mode`` is
  theirs when they agree (else ``mixed``).

Exit codes: 0 on a clean run; 1 when a node died or the start-up failed (service missing,
arming refused, ...); 2 for bad arguments or a bad scenario. Lines printed on stdout are
meant to be read by people and by the graph test: ``ROS_DOMAIN_ID=<n>``,
``started <node> pid <pid>``, ``respawn <node> pid <pid>``, ``busy <i> pid <pid>``,
``cpus <name> <list>``, ``rt-priority <name> <policy>``, ``cpu-quota <name> <budget>``,
``ready <t>: every node``, ``mode <t> <MODE>: <reason>``, ``fault <t> <kind> <node> ...``,
``bag: <DIR>``,
``exit <node> <code>``, ``summary {json}``.
"""

import argparse
import ctypes
import dataclasses
import json
import math
import os
import pathlib
import random
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import Dict, List, Optional, Sequence, Tuple

from uam_common.geometry import quat_to_rot
from uam_common.nodes import DEFAULT_STACK, graph_entries, node_entry, stacks
from uam_control.baselines import NODE_METHODS
import yaml


from .cpu_quota import CpuQuota, CpuQuotaError
from .faults import CAMERA_FAULT_HZ, FaultError, FaultReport, FaultSpec, parse_fault, UdpRelay

EXECUTABLES = {e.name: e.executable for e in graph_entries()}
# --composed: the vehicle side as one process of the onboard container
ONBOARD = 'onboard'
CPU_GROUPS = ('vehicle', 'sim', 'busy', 'bag')
EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
DOMAIN_RANGE = (100, 200)
_RTPS_PORT = (7400, 250, 10)  # port base, domain gain, participant 0 unicast offset
_FREE_PORT_OFFSETS = (200, 249)   # free_udp_port: offsets in a domain block no DDS uses
_PR_SET_PDEATHSIG = 1
BUSY_ARGV = ('sh', '-c', 'while :; do :; done')
# Modes a run with faults waits through: HOLD too, which the controller bounds itself
# (it resumes or hands over within t_hold_resume_s).
FLYING = ('POSITIONING', 'CONTACT', 'SLIDING', 'RETREAT', 'HOLD')
SETTLED_S = 5.0          # with faults: a non-flying mode held this long ends the run
FAULT_STEP_S = 0.02      # supervisor loop period while faults are scheduled, s
MAX_VEHICLES = 16
_NS_RE = re.compile(r'^[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$')
# summary keys of one vehicle: top-level with one vehicle, in ``vehicles`` rows always
VEHICLE_KEYS = ('final_mode', 'modes', 'fcu_mode_final', 'fcu_armed_final', 'recorded',
                'hold_drift_m', 'peak_force_n', 'peak_normal_force_n', 'force_samples',
                'fcu_modes', 'handover')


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
        _say(f'started {name} pid {child.pid}')
        if cpus:
            _say(f'cpus {name} {",".join(map(str, cpus))}')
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
            _say(f'busy {i} pid {proc.pid}')
        if cpus and count:
            _say(f'cpus busy {",".join(map(str, cpus))}')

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
                _say(f'{child.name} exited with code {code}')
                new = Child(child.name, child.argv, child.env, self.log_dir, append=True,
                            cpus=child.cpus)
                self.children[i] = new
                self.pids.append(new.pid)
                self.respawns[child.name] = self.respawns.get(child.name, 0) + 1
                _say(f'respawn {child.name} pid {new.pid}')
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
                _say(f'busy loop pid {proc.pid} did not die on SIGKILL')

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
    ap.add_argument('--stack', choices=stacks(), default=DEFAULT_STACK,
                    help='the drone stack between the bridge and the sim autopilot: mavlink '
                    '(mavlink_bridge, default), px4 (px4_bridge over the PX4 uXRCE-DDS '
                    'stand-in), mavros (mavros_bridge over the MAVROS stand-in)')
    ap.add_argument('--seed', type=int, default=None)
    ap.add_argument('--disturbance', default='',
                    help='none | time_varying | constant | random | white (default: the scenario)')
    ap.add_argument('--ideal-plant', action='store_true',
                    help="switch the scenario's realism terms off: the vehicle is its model")
    ap.add_argument('--force-sensor', default='', choices=('', 'xyz', 'normal'),
                    help="xyz | normal (one axis along the tool); default: the scenario's")
    ap.add_argument('--method', default='', choices=('',) + NODE_METHODS,
                    help='proposed | no_observer | ref23 | ref25 (the observer and '
                         "controller nodes; default: their files' proposed; proposed_ff "
                         'is headless only)')
    ap.add_argument('--camera-rate-hz', type=float, default=0.0)
    ap.add_argument('--camera-delay-frames', type=int, default=0)
    ap.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                    help='extra parameter for one node (YAML value), repeatable')
    ap.add_argument('--log-dir', default=None, help='write each node output to DIR/<node>.log')
    ap.add_argument('--params-dir', default=None, help='keep the params files in DIR')
    ap.add_argument('--no-start', action='store_true',
                    help='do not call controller/start (the graph idles until --duration)')
    ap.add_argument('--wait-before-start', type=float, default=0.0, metavar='S',
                    help='wait S seconds between fcu/offboard and controller/start (the '
                    "autopilot's hold flies the vehicle meanwhile)")
    ap.add_argument('--startup-timeout', type=float, default=60.0,
                    help='seconds each start-up step may wait (services, the autopilot link, '
                    "every node's readiness, the COMMAND_ACKs, controller/start)")
    ap.add_argument('--fault', action='append', default=[], metavar='KIND:NODE:AT:FOR',
                    help='inject a fault, repeatable. KIND: stop (SIGSTOP, SIGCONT after FOR '
                    's), kill (SIGKILL; FOR ignored), link (NODE sim or mavlink_bridge: the '
                    'MAVLink link silent for FOR s), camera (NODE sim: 10 Hz for FOR s), mark '
                    '(no action, report only). AT: MODE[+S] (S s after the first entry into '
                    'MODE, e.g. SLIDING+1.5) or seconds from controller/start. Example: '
                    'stop:tag_detector:SLIDING+1:2. With --composed, stop and kill of any '
                    'vehicle node act on the one onboard process (all five nodes)')
    ap.add_argument('--respawn', action='store_true',
                    help='restart a node that dies, with the same argv and params')
    ap.add_argument('--busy', type=int, default=0, metavar='N',
                    help='run N competing busy loops for the whole run')
    ap.add_argument('--report', action='store_true',
                    help='record the fault report (ground truth, contact force) without '
                    'faults; implied by --fault and --busy')
    ap.add_argument('--composed', action='store_true',
                    help='run the vehicle side as one onboard process (one executor) and the '
                    'sim as another, instead of one process per node')
    ap.add_argument('--cpus', action='append', default=[], metavar='GROUP=CPUS',
                    help='pin a group of processes to CPUs before exec, repeatable. GROUP: '
                    'vehicle (onboard or the five vehicle nodes), sim, busy, bag, or a node; '
                    'CPUS: 0 | 0,1 | 0-1. Example: --cpus vehicle=0 --cpus sim=1')
    ap.add_argument('--rt-priority', type=int, default=0, metavar='N',
                    help='SCHED_FIFO priority 1-99 for the vehicle-side processes (refused '
                    'without CAP_SYS_NICE / an rtprio limit: they then say so in their log '
                    'and run with the normal scheduler); 0 = off (default)')
    ap.add_argument('--cpu-quota', type=float, default=0.0, metavar='F',
                    help='cap the vehicle-side processes at F of one core (a cgroup: v2 '
                    'cpu.max or v1 cpu.cfs_quota_us; 0.25 = a quarter of a core, the '
                    "companion computer's budget); refused with the reason where neither is "
                    'writable; 0 = off (default)')
    ap.add_argument('--namespace', default='', metavar='NS',
                    help='run every node (and the recorder, the supervisor) under /NS; with '
                    '--vehicles N > 1 the prefix of the namespaces of the vehicles (default uav)')
    ap.add_argument('--vehicles', type=int, default=1, metavar='N',
                    help='N vehicles in one domain, each its own sim and vehicle side under '
                    'uav1 .. uavN, MAVLink ports and params apart; the run ends when every '
                    'one is done (default 1)')
    return ap


class _Watch:
    """The supervisor's view of the graph: a ``MissionClient`` plus the fault report's inputs.

    The mission verbs (arm, offboard, start), the controller / fcu state and the nodes'
    readiness come from the public ``uam_sim.bringup.MissionClient``; on its node this adds,
    for the fault report, ground_truth/odom, the autopilot estimate and contact_wrench, and
    the sim's set_parameters for a camera fault.
    """

    def __init__(self, domain: int, report: Optional[FaultReport] = None,
                 normal_w: Sequence[float] = (0.0, 0.0, 1.0),
                 parameter_node: Optional[str] = None, alive=None, namespace: str = '',
                 label: str = '') -> None:
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import Odometry

        from uam_common.ros.qos import RELIABLE
        from uam_sim.bringup.mission import MissionClient

        self.client = MissionClient(domain, 'uam_graph', alive, namespace=namespace)
        self.label = label          # 'uav1 ' before its lines with --vehicles
        self.client.on_mode_text = self._on_mode_text
        self.node = self.client.node
        self.report = report
        self._normal_w = tuple(float(x) for x in normal_w)
        self._q_wxyz: Optional[Tuple[float, float, float, float]] = None
        self._param_client = None
        if parameter_node:      # made now, so that it is matched long before it is used
            from rcl_interfaces.srv import SetParameters
            self._param_client = self.node.create_client(
                SetParameters, f'{parameter_node}/set_parameters')
        if report is not None:
            from std_msgs.msg import String

            from uam_common.ros.qos import LATCHED
            self.node.create_subscription(String, 'fcu/state', self._on_fcu, LATCHED)
            self.node.create_subscription(Odometry, 'ground_truth/odom', self._on_odom, RELIABLE)
            self.node.create_subscription(Odometry, 'ground_truth/autopilot_estimate',
                                          self._on_estimate, RELIABLE)
            self.node.create_subscription(WrenchStamped, 'contact_wrench', self._on_wrench,
                                          RELIABLE)

    def _on_mode_text(self, t: float, text: str) -> None:
        _say(f'{self.label}mode {t:.2f} {text}')
        if self.report is not None:
            self.report.on_controller_mode(text.split(':', 1)[0].strip())

    # The client's state, under the names the supervisor and the fault schedule use.
    def now(self) -> float:
        """Return the supervisor's time (s since the client started, as the mode lines)."""
        return self.client.now()

    @property
    def modes(self) -> List[Tuple[float, str]]:
        """Return the controller/mode history ``(t, text)``."""
        return self.client.modes

    @property
    def mode_entries(self) -> Dict[str, float]:
        """Return the first entry time of each mode name."""
        return self.client.mode_entries

    @property
    def mode_since(self) -> float:
        """Return when the current mode began."""
        return self.client.mode_since

    @property
    def mode(self) -> str:
        """Return the current mode name ('' before the first message)."""
        return self.client.mode

    @property
    def fcu(self) -> Dict[str, object]:
        """Return the last fcu/state."""
        return self.client.fcu

    def spin(self, seconds: float) -> None:
        """Process callbacks for about ``seconds``."""
        self.client.spin(seconds)

    def close(self) -> None:
        """Destroy the node and shut the private context down."""
        self.client.close()

    def _on_fcu(self, msg) -> None:
        try:
            fcu = json.loads(msg.data)
        except ValueError:
            fcu = {}
        if isinstance(fcu, dict) and fcu.get('mode'):
            self.report.on_fcu_mode(str(fcu['mode']), bool(fcu.get('armed')))

    def _on_odom(self, msg) -> None:
        p, o = msg.pose.pose.position, msg.pose.pose.orientation
        self._q_wxyz = (o.w, o.x, o.y, o.z)
        self.report.on_position(self.now(), (p.x, p.y, p.z))

    def _on_estimate(self, msg) -> None:
        p = msg.pose.pose.position
        self.report.on_estimate(self.now(), (p.x, p.y, p.z))

    def _on_wrench(self, msg) -> None:
        f = msg.wrench.force
        normal = 0.0
        if self._q_wxyz is not None:
            r = quat_to_rot(self._q_wxyz)
            n = self._normal_w
            normal = sum(n[i] * (r[i][0] * f.x + r[i][1] * f.y + r[i][2] * f.z)
                         for i in range(3))
        st = msg.header.stamp
        self.report.on_force(self.now(), st.sec + 1e-9 * st.nanosec,
                             math.sqrt(f.x * f.x + f.y * f.y + f.z * f.z), normal)

    def set_parameter(self, name: str, value: float):
        """Send ``set_parameters`` of the ``parameter_node`` with one double; return the future."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        request = SetParameters.Request(parameters=[
            Parameter(name, Parameter.Type.DOUBLE, float(value)).to_parameter_msg()])
        return self._param_client.call_async(request)


class _Faults:
    """Acts the ``--fault`` specs out at their time and keeps what each one did."""

    def __init__(self, specs: Sequence[FaultSpec], sup: Supervisor, watch: _Watch,
                 relay: Optional[UdpRelay], camera_rate_hz: float) -> None:
        self.specs = list(specs)
        self.sup, self.watch, self.relay = sup, watch, relay
        self.camera_rate_hz = float(camera_rate_hz)        # what the sim was started with
        self.state = ['pending'] * len(self.specs)          # pending | active | done
        self.t_start: List[Optional[float]] = [None] * len(self.specs)
        self.t_end: List[Optional[float]] = [None] * len(self.specs)
        self.detail: List[Dict[str, object]] = [{} for _ in self.specs]
        self._answers: List[Tuple[int, str, float, object]] = []

    def _say(self, i: int, now: float, text: str) -> None:
        spec = self.specs[i]
        _say(f'fault {now:.2f} {spec.kind} {spec.node} {text}')

    def step(self, now: float, flight_start: Optional[float]) -> None:
        """Start and end the faults that are due at ``now`` (supervisor time, s)."""
        for i, spec in enumerate(self.specs):
            if self.state[i] == 'pending':
                t = spec.start_s(flight_start, self.watch.mode_entries)
                if t is not None and now >= t:
                    self._begin(i, now)
            elif self.state[i] == 'active' and now >= self.t_start[i] + spec.for_s:
                self._end(i, now)
        for item in list(self._answers):
            i, what, t_sent, future = item
            if future.done():
                self._answers.remove(item)
                result = future.result()
                ok = bool(result and result.results and result.results[0].successful)
                reason = '' if ok or not result or not result.results else \
                    f': {result.results[0].reason}'
                self.detail[i][f'{what}_ok'] = ok
                self._say(i, now, f'set_parameters ({what}) {"ok" if ok else "refused"}'
                          f'{reason} after {now - t_sent:.2f} s')
            elif now - t_sent > 5.0:
                self._answers.remove(item)
                self.detail[i][f'{what}_ok'] = False
                self._say(i, now, f'set_parameters ({what}): no answer in 5 s')

    def _set_camera(self, i: int, now: float, hz: float, what: str) -> None:
        self._answers.append((i, what, now, self.watch.set_parameter('camera_rate_hz', hz)))

    def _begin(self, i: int, now: float) -> None:
        spec = self.specs[i]
        self.t_start[i] = now
        self.state[i] = 'active'
        if self.watch.report is not None:
            self.watch.report.fault_started(i, now)
        where = self.sup.process_of(spec.node)
        where = f' (the {where} process: every vehicle node)' if where != spec.node else ''
        if spec.kind == 'stop':
            pid = self.sup.signal(spec.node, signal.SIGSTOP)
            self.detail[i]['pid'] = pid
            self._say(i, now, f'SIGSTOP pid {pid} for {spec.for_s:g} s{where}' if pid else
                      'not running: nothing stopped')
        elif spec.kind == 'kill':
            pid = self.sup.signal(spec.node, signal.SIGKILL)
            self.detail[i]['pid'] = pid
            self._say(i, now, f'SIGKILL pid {pid}{where}' if pid else
                      'not running: nothing killed')
            self._finish(i, now)
        elif spec.kind == 'link':
            self.relay.silence(spec.for_s)
            self.detail[i]['dropped_before'] = self.relay.counts['dropped']
            self._say(i, now, f'MAVLink link sim <-> mavlink_bridge silent for {spec.for_s:g} s')
        elif spec.kind == 'camera':
            self._set_camera(i, now, CAMERA_FAULT_HZ, 'drop')
            self._say(i, now, f'camera_rate_hz {CAMERA_FAULT_HZ:g} for {spec.for_s:g} s')
        else:
            self._say(i, now, 'mark (no action)')
            self._finish(i, now)

    def _end(self, i: int, now: float, why: str = '') -> None:
        spec = self.specs[i]
        if spec.kind == 'stop':
            pid = self.detail[i].get('pid')
            if pid:
                try:
                    os.kill(int(pid), signal.SIGCONT)
                    self._say(i, now, f'SIGCONT pid {pid}{why}')
                except ProcessLookupError:
                    self._say(i, now, f'pid {pid} gone before SIGCONT{why}')
        elif spec.kind == 'link':
            self.relay.silence(0.0)
            dropped = self.relay.counts['dropped'] - int(self.detail[i]['dropped_before'])
            self.detail[i]['dropped'] = dropped
            self._say(i, now, f'link restored ({dropped} datagrams dropped){why}')
        elif spec.kind == 'camera':
            self._set_camera(i, now, self.camera_rate_hz, 'restore')
            self._say(i, now, f'camera_rate_hz back to {self.camera_rate_hz:g}'
                      f'{" (the scenario rate)" if not self.camera_rate_hz else ""}{why}')
        self._finish(i, now)

    def _finish(self, i: int, now: float) -> None:
        self.state[i] = 'done'
        self.t_end[i] = now

    def finish_all(self, now: float) -> None:
        """End the active faults (SIGCONT, link back) because the run ends."""
        for i, state in enumerate(self.state):
            if state == 'active':
                self._end(i, now, ' (run ending)')

    def busy(self) -> bool:
        """Return True while a fault is active or a timed one is still to come."""
        return any(st == 'active' or (st == 'pending' and spec.mode is None)
                   for st, spec in zip(self.state, self.specs))

    def summary(self) -> List[Dict[str, object]]:
        """Return one dict per fault: the spec, when it acted and the report's window."""
        out = []
        for i, spec in enumerate(self.specs):
            item: Dict[str, object] = {
                'spec': spec.text, 'kind': spec.kind, 'node': spec.node,
                'fired': self.t_start[i] is not None, 't_start_s': self.t_start[i],
                't_end_s': self.t_end[i]}
            item.update(self.detail[i])
            item.pop('dropped_before', None)
            window = self.watch.report.window_summary(i) if self.watch.report else None
            item.update(window or {'p_w': None, 'max_dist_m': None, 'peak_force_n': None,
                                   'peak_after_n': None, 'window_s': None})
            out.append(item)
        return out


def _bring_up(watches: Sequence[_Watch], args, nodes: Sequence[str]) -> None:
    """Wait for ``nodes`` to be ready, arm, offboard and start through the ``MissionClient``.

    Each step is done for every vehicle (``watches``, one per vehicle) before the next, so
    that the missions start together.

    Raises:
        GraphError: when a step is refused or times out (``MissionError``'s reason).
    """
    from uam_sim.bringup.mission import MissionError

    t_out, w = args.startup_timeout, watches[0]
    try:
        for w in watches:
            w.client.wait_until_ready(mavlink=args.actuation == 'mavlink', timeout_s=t_out,
                                      nodes=nodes)
            _say(f'{w.label}ready {w.client.now():.2f}: every node ({", ".join(nodes)})')
        if args.actuation == 'mavlink':
            for w in watches:
                _say(f'{w.label}fcu/arm: {w.client.arm(t_out) or "ok"}')
                _say(f'{w.label}fcu/offboard: {w.client.offboard(True, t_out) or "ok"}')
            if args.wait_before_start > 0:     # an operator checking the vehicle: the
                _wait_before_start(watches[0], args.wait_before_start)   # autopilot's hold
        if args.no_start:
            return
        for w in watches:
            _say(f'{w.label}controller/start: {w.client.start(t_out) or "ok"}')
    except MissionError as err:
        raise GraphError(f'{w.label}{err}') from None


def _wait_before_start(watch: _Watch, wait_s: float) -> None:
    """Spin ``wait_s``; with the report, print how far the vehicle moved (ground truth)."""
    _say(f'waiting {wait_s:g} s before controller/start')
    report, end = watch.report, time.monotonic() + wait_s
    p0, moved = None, 0.0
    while time.monotonic() < end:
        watch.spin(min(0.1, max(0.0, end - time.monotonic())))
        if report is not None and report.p_w is not None:
            p0 = p0 or report.p_w
            moved = max(moved, math.dist(p0, report.p_w))
    if p0 is not None:
        _say(f'waited {wait_s:g} s: moved {moved:.3f} m (ground truth), autopilot '
             f'{watch.fcu.get("mode")} flying {watch.fcu.get("flying")}')


def _parse_faults(args, options, nodes: Sequence[str]) -> List[FaultSpec]:
    """Return the ``--fault`` specs, checked against this graph.

    Raises:
        ValueError: for a bad spec or one this graph cannot act out.
    """
    from uam_control.controller import MODES
    specs = [parse_fault(text, nodes, MODES) for text in args.fault]
    if any(f.kind == 'link' for f in specs) and options.actuation != 'mavlink':
        raise FaultError('--fault link:...: needs --actuation mavlink (there is no MAVLink '
                         'link with --actuation force)')
    if any(f.kind == 'link' for f in specs) and options.stack != 'mavlink':
        raise FaultError(f'--fault link:...: needs --stack mavlink (the relay is a UDP one; '
                         f'--stack {options.stack} speaks DDS)')
    if args.busy < 0 or args.busy > 64:
        raise ValueError(f'--busy {args.busy} must be in [0, 64]')
    return specs


def _relay_options(args, overrides: Dict[str, Dict[str, object]]
                   ) -> Tuple[int, Optional[int]]:
    """Return ``(sim port, bridge port or None)``; with a relay, route the bridge to it."""
    sim_port = free_udp_port()
    if not any(f.split(':', 1)[0] == 'link' for f in args.fault):
        return sim_port, None
    for node, name in (('sim', 'mavlink_url'), ('mavlink_bridge', 'fcu_url')):
        if name in overrides.get(node, {}):
            raise FaultError(f'--set {node}.{name} cannot be combined with a link fault (the '
                             'link then goes through the relay)')
    bridge_port = free_udp_port()
    overrides.setdefault('mavlink_bridge', {})['fcu_url'] = f'udpin:127.0.0.1:{bridge_port}'
    return sim_port, bridge_port


def _rt_report(sup: Supervisor, priority: int) -> Dict[str, object]:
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
        _say(f'rt-priority {name} {got[name]}{note}')
    return {'requested': priority, 'policy': got}


def _summary(code: int, sup: Supervisor, watch: Optional[_Watch], faults: Optional[_Faults],
             flight_start: Optional[float], fcu_final: Dict[str, object], h_star_n: float,
             relay: Optional[UdpRelay], t_wall0: float,
             rt: Optional[Dict[str, object]] = None) -> Dict[str, object]:
    report = watch.report if watch is not None else None
    modes = [[round(t, 3), m.split(':', 1)[0].strip()] for t, m in watch.modes] if watch else []
    out: Dict[str, object] = {
        'exit_code': code, 'final_mode': modes[-1][1] if modes else '', 'modes': modes,
        'flight_start_s': flight_start, 'faults': faults.summary() if faults else [],
        'respawns': dict(sup.respawns), 'died': [list(d) for d in sup.died],
        'busy': len(sup.busy), 'pids': list(sup.pids), 'h_star_n': h_star_n,
        'fcu_mode_final': str(fcu_final.get('mode', '')),
        'fcu_armed_final': bool(fcu_final.get('armed')), 'recorded': report is not None,
        'relay': dict(relay.counts) if relay is not None else None,
        'wall_s': round(time.monotonic() - t_wall0, 2),
        # how far the autopilot's own estimate moved against the truth over the fault
        # windows (ground_truth/autopilot_estimate; None with --actuation force)
        'hold_drift_m': report.hold_drift_m() if report is not None else None,
        'composed': bool(sup.aliases), 'cpus': {k: list(v) for k, v in sup.cpus.items()},
        'rt_priority': rt,
    }
    if report is not None:
        out.update({'peak_force_n': report.peak_force_n,
                    'peak_normal_force_n': report.peak_normal_n,
                    'force_samples': report.force_samples, 'fcu_modes': report.fcu_modes,
                    'handover': report.handover})
    else:
        out.update({'peak_force_n': None, 'peak_normal_force_n': None, 'force_samples': 0,
                    'fcu_modes': [], 'handover': None})
    return out


def run(argv: Optional[Sequence[str]] = None) -> int:
    """Run the graph (see the module docstring); return the exit code."""
    t_wall0 = time.monotonic()
    args = _build_parser().parse_args(argv)
    from uam_common.ros.node import executor_kind

    from uam_sim.world.scenario import load_scenario
    from .scenario_params import (graph_nodes, GraphOptions, node_parameters, params_file_args,
                                  write_params_files)
    try:
        if args.duration is not None and not args.duration > 0:
            raise ValueError(f'--duration {args.duration} must be > 0')
        if not 0.0 <= args.wait_before_start <= 3600.0:
            raise ValueError(f'--wait-before-start {args.wait_before_start} must be in '
                             '[0, 3600] s')
        executor_kind()      # a bad UAM_EXECUTOR stops here, not in every child
        scn = load_scenario(args.scenario)
        namespaces = vehicle_namespaces(args.namespace, args.vehicles)
        multi = len(namespaces) > 1
        if multi and args.fault:
            raise ValueError('--fault acts on one vehicle: not with --vehicles > 1')
        overrides = parse_set(args.set)
        sim_port, bridge_port = _relay_options(args, overrides)
        ports = [sim_port]
        while len(ports) < len(namespaces):     # one MAVLink port per vehicle, all apart
            port = free_udp_port()
            if port not in ports:
                ports.append(port)
        options = GraphOptions(
            actuation=args.actuation, stack=args.stack, mavlink_port=sim_port, seed=args.seed,
            disturbance=args.disturbance, camera_rate_hz=args.camera_rate_hz,
            camera_delay_frames=args.camera_delay_frames, ideal_plant=args.ideal_plant,
            force_sensor=args.force_sensor, method=args.method, overrides=overrides)
        nodes = graph_nodes(options)
        vehicle = tuple(n for n in nodes if node_entry(n).vehicle)
        specs = _parse_faults(args, options, nodes + ((ONBOARD,) if args.composed else ()))
        cpus = parse_cpus(args.cpus, nodes)
        if args.composed and set(cpus) & set(vehicle):
            raise ValueError(f'--cpus {sorted(set(cpus) & set(vehicle))[0]}=...: with '
                             '--composed the vehicle nodes share one process; pin it with '
                             '--cpus vehicle=... (or onboard=...)')
        if not 0 <= args.rt_priority <= 99:
            raise ValueError(f'--rt-priority {args.rt_priority} must be in [0, 99]')
        params_of = [node_parameters(scn, dataclasses.replace(options, mavlink_port=port))
                     for port in ports]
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
    for np_ in params_of[0].values():
        if not np_.base_found:
            _say(f'warning: config/{np_.node}.yaml not found; scenario values passed as they '
                 'are')
    own_dir = args.params_dir is None
    paths_of, params_dirs = [], []       # one params folder per vehicle
    for ns, params in zip(namespaces, params_of):
        out = os.path.join(args.params_dir, ns) if multi and args.params_dir else \
            args.params_dir
        paths_of.append(write_params_files(params, out))
        params_dirs.append(pathlib.Path(next(iter(paths_of[-1].values()))).parent)
        _say(f'params{" " + ns if multi else ""}: {params_dirs[-1]}')
    log_dir = None
    if args.log_dir:
        log_dir = pathlib.Path(args.log_dir)
        log_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    bin_dir = pathlib.Path(sys.executable).parent
    # the processes of the vehicle side: the onboard container, or one per node; with
    # --vehicles each vehicle's names start with its namespace (uav1/onboard)
    processes = (('sim', ONBOARD) if args.composed else nodes)

    def named(ns: str, name: str) -> str:
        return f'{ns}/{name}' if multi else name
    sup = Supervisor(env, log_dir, respawn=args.respawn, cpus=cpus,
                     vehicle=[named(ns, n) for ns in namespaces
                              for n in ((ONBOARD,) if args.composed else vehicle)])
    if args.composed:
        sup.aliases = {named(ns, n): named(ns, ONBOARD) for ns in namespaces for n in vehicle}
    vehicle_env = dict(env, UAM_RT_PRIORITY=str(args.rt_priority)) if args.rt_priority \
        else env
    rt: Optional[Dict[str, object]] = None
    stop = _Stop()
    stop.install()
    watch: Optional[_Watch] = None
    watches: List[_Watch] = []
    bags = [os.path.join(args.bag, ns) if multi else args.bag for ns in namespaces] \
        if args.bag else []
    faults: Optional[_Faults] = None
    relay: Optional[UdpRelay] = None
    flight_start: Optional[float] = None
    fcu_final: Dict[str, object] = {}
    fcu_finals: List[Dict[str, object]] = []
    code = EXIT_OK
    record = bool(specs or args.busy or args.report)
    quota: Optional[CpuQuota] = None

    def alive() -> bool:
        died = sup.check()
        if died is not None:
            _say(f'{died[0]} died with exit code {died[1]}')
        return not sup.died and not stop.event.is_set()

    def finished(now: float) -> bool:
        if not specs:
            return all(w.mode == 'DONE' for w in watches)
        if faults.busy() or not watch.report.windows_done(now):
            return False
        waiting = set(watch.mode_entries) == {'IDLE'}   # --no-start: nobody started it yet
        return watch.mode == 'DONE' or (watch.mode not in FLYING and not waiting
                                        and now - watch.mode_since >= SETTLED_S)

    try:
        if args.cpu_quota:
            try:
                quota = CpuQuota(args.cpu_quota)
            except CpuQuotaError as err:
                raise GraphError(f'--cpu-quota {args.cpu_quota:g}: {err}') from None
        if bridge_port is not None:
            try:
                relay = UdpRelay(sim_port, bridge_port)
            except OSError as err:
                raise GraphError(f'MAVLink relay on 127.0.0.1:{sim_port}: {err}') from None
            _say(f'relay: sim -> 127.0.0.1:{sim_port} -> mavlink_bridge 127.0.0.1:'
                 f'{bridge_port}')
        sup.start_busy(args.busy)
        for ns, bag in zip(namespaces, bags):
            if multi:
                os.makedirs(args.bag, exist_ok=True)
            # --all records the whole domain: under a namespace only that vehicle's topics
            only = ['--exclude-regex', f'^/(?!{re.escape(ns)}/)'] if ns else []
            sup.start(named(ns, 'bag'), [str(bin_dir / 'uam-bag'), 'record', '-o', bag,
                                         '--all', *only,
                                         *(['--ros-args', *namespace_args(ns)] if ns else [])])
        for ns, paths, params_dir in zip(namespaces, paths_of, params_dirs):
            for name in processes:
                if name == ONBOARD:
                    argv = [str(bin_dir / ONBOARD), '--components', ','.join(vehicle),
                            '--params-dir', str(params_dir)]
                    argv += ['--ros-args', *namespace_args(ns)] if ns else []
                else:
                    argv = [str(bin_dir / node_entry(name).executable), '--ros-args',
                            *params_file_args(paths, name), *namespace_args(ns)]
                child = sup.start(named(ns, name), argv,
                                  vehicle_env if named(ns, name) in sup.vehicle else env)
                if quota is not None and named(ns, name) in sup.vehicle:
                    quota.add(child.pid)
                    _say(f'cpu-quota {named(ns, name)} {quota.describe()}')
        for ns in namespaces:
            watches.append(_Watch(domain, FaultReport() if record else None,
                                  scn.plant.surface.normal_w,
                                  'sim' if any(f.kind == 'camera' for f in specs) else None,
                                  alive, namespace=ns, label=f'{ns} ' if multi else ''))
        watch = watches[0]
        faults = _Faults(specs, sup, watch, relay, args.camera_rate_hz)
        _bring_up(watches, args, nodes)
        if args.rt_priority:
            rt = _rt_report(sup, args.rt_priority)
        flight_start = watch.now()
        end = time.monotonic() + duration
        step = FAULT_STEP_S if specs else 0.1
        while alive() and time.monotonic() < end:
            faults.step(watch.now(), flight_start)
            if finished(watch.now()):
                break
            for w in watches:
                w.spin(step / len(watches))
        fcu_finals = [dict(w.fcu) if isinstance(w.fcu, dict) else {} for w in watches]
        fcu_final = fcu_finals[0]
        modes_now = ', '.join(f'{w.label}{w.mode}' for w in watches)
        if stop.event.is_set():
            _say(f'stopping on signal {stop.signal}')
        elif all(w.mode == 'DONE' for w in watches):
            _say('scenario done')
        elif not sup.died and time.monotonic() >= end:
            _say(f'duration {duration:g} s reached in mode {modes_now}')
        elif not sup.died:
            _say(f'run settled in mode {modes_now} (faults over, windows observed)')
    except GraphError as err:
        if stop.event.is_set():
            _say(f'stopping on signal {stop.signal} (during start-up)')
        else:
            _say(f'uam-graph: {err}')
            code = EXIT_FAILED
    finally:
        if faults is not None:
            faults.finish_all(watch.now())
        for w in watches:
            w.close()
        sup.stop()
        quota_used = quota.summary() if quota is not None else None
        if quota is not None:
            quota.close()
        if relay is not None:
            relay.close()
        if own_dir:
            for params_dir in params_dirs:
                shutil.rmtree(params_dir, ignore_errors=True)
    if sup.died:
        for name, died_code in sup.died:
            _say(f'node {name} died with exit code {died_code}')
        code = EXIT_FAILED
    for ns, bag in zip(namespaces, bags):
        _say(f'bag{" " + ns if multi else ""}: {os.path.abspath(bag)}')
    h_star = float(scn.controller['h_star'][2]) if 'h_star' in scn.controller else 0.0
    out = _summary(code, sup, watch, faults, flight_start, fcu_final, h_star, relay, t_wall0,
                   rt)
    rows = []
    for i, ns in enumerate(namespaces):
        w = watches[i] if i < len(watches) else None
        one = _summary(code, sup, w, None, flight_start, fcu_finals[i] if i < len(fcu_finals)
                       else {}, h_star, None, t_wall0)
        rows.append(dict({k: one[k] for k in VEHICLE_KEYS}, namespace=ns,
                         mavlink_port=ports[i], bag=os.path.abspath(bags[i]) if bags else None))
    out['vehicles'] = rows
    out['cpu_quota'] = quota_used
    if multi:       # one row per vehicle; the run's final_mode is theirs when they agree
        for key in VEHICLE_KEYS:
            out.pop(key)
        finals = {row['final_mode'] for row in rows}
        out['final_mode'] = finals.pop() if len(finals) == 1 else 'mixed'
    _say('summary ' + json.dumps(out, sort_keys=True))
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
        self.line_times: List[float] = []        # time.monotonic() at each line's arrival
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for raw in self.proc.stdout:
            with self._cond:
                self.lines.append(raw.decode('utf-8', 'replace').rstrip('\n'))
                self.line_times.append(time.monotonic())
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

    def line_time(self, prefix: str) -> Optional[float]:
        """Return when the first line starting with ``prefix`` arrived (monotonic s), or None.

        The arrival, not when a caller noticed it: a test that was busy when the line came
        still times the graph's own steps.
        """
        with self._cond:
            for line, t_s in zip(self.lines, self.line_times):
                if line.startswith(prefix):
                    return t_s
        return None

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

    def all_pids(self) -> List[int]:
        """Return every pid the run printed: nodes, respawned nodes, busy loops, recorder."""
        out = []
        for line in list(self.lines):
            parts = line.split()
            if len(parts) == 4 and parts[0] in ('started', 'respawn', 'busy') \
                    and parts[2] == 'pid':
                out.append(int(parts[3]))
        return out

    def summary(self) -> Optional[Dict[str, object]]:
        """Return the ``summary {json}`` of the run (None before the run printed it)."""
        for line in reversed(list(self.lines)):
            if line.startswith('summary {'):
                return json.loads(line.split(' ', 1)[1])
        return None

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
