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
3. ``uam-bag record -o DIR --all`` first when ``--bag`` is given (``--bag-topics``: only
   those, e.g. ``eval``, what ``uam-eval --bag`` reads: each topic recorded from the
   vehicle costs it a DDS write per message);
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
   .READINESS``), printed ``ready <t>: every node``; with ``--bag`` until each recorder
   reads ``controller/mode`` (with ``--bag-topics`` not naming it: until its node is up),
   printed ``recording <t>``, so the bag has the flight from its start and no participant
   joins while the vehicle flies; it arms and switches to offboard, each confirmed by the
   COMMAND_ACK that ``fcu/state`` reports (the bridge's services answer at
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
  on ``--stack px4|mavros`` (NODE ``sim`` or the stack's bridge) the stand-in's link stalls
  (the sim's ``link_silent_s``: ``uam_sim.world.link_stall``);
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
``ready <t>: every node``, ``recording <t>: bag_recorder reads <topic> | is up``,
``mode <t> <MODE>: <reason>``, ``fault <t> <kind> <node> ...``,
``bag: <DIR>``,
``exit <node> <code>``, ``summary {json}``.

Where the parts live: the processes (``Child``, ``Supervisor``, the domain, ports and CPU
lists) in ``uam_sim.bringup.processes``, the ROS-side watcher and the bring-up verbs in
``uam_sim.bringup.watcher``, the fault schedule in ``uam_sim.bringup.fault_runner``, the
client of tests and benchmarks (``GraphProcess``) in ``uam_sim.bringup.client``; this
module is the command line and :func:`run` (prepare -> start -> fly -> report).
"""

import argparse
import dataclasses
import json
import os
import pathlib
import re
import shutil
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

from uam_common.modes import FLYING, Mode
from uam_common.nodes import DEFAULT_STACK, graph_entries, node_entry, stacks
from uam_common.ros.node import executor_kind
from uam_control.baselines import NODE_METHODS
from uam_sim.world.scenario import load_scenario, Scenario
import yaml

from .cpu_quota import CpuQuota, CpuQuotaError
from .fault_runner import FaultRunner, parse_faults, relay_ports
from .faults import FaultReport, FaultSpec, UdpRelay
from .processes import (free_udp_ports, GraphError, namespace_args, ONBOARD, parse_cpus,
                        ros_domain, rt_report, say, StopSignal, Supervisor,
                        vehicle_namespaces)
from .scenario_params import (graph_nodes, GraphOptions, node_parameters, NodeParams,
                              params_file_args, write_params_files)
from .watcher import bring_up, Watcher

EXECUTABLES = {e.name: e.executable for e in graph_entries()}
EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
SETTLED_S = 5.0          # with faults: a non-flying mode held this long ends the run
FAULT_STEP_S = 0.02      # supervisor loop period while faults are scheduled, s
MAX_BUSY = 64
# summary keys of one vehicle: top-level with one vehicle, in ``vehicles`` rows always
VEHICLE_KEYS = ('final_mode', 'modes', 'fcu_mode_final', 'fcu_armed_final', 'recorded',
                'hold_drift_m', 'peak_force_n', 'peak_normal_force_n', 'force_samples',
                'fcu_modes', 'handover')


def _build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='uam-graph', description=__doc__.split('\n\n')[0])
    _add_flight_options(ap)
    _add_run_options(ap)
    return ap


def _add_flight_options(ap: argparse.ArgumentParser) -> None:
    """Add the options of what flies: the scenario, the stack, the nodes' parameters."""
    ap.add_argument('--scenario', default='paper_sim', help='scenario name or YAML path')
    ap.add_argument('--duration', type=float, default=None,
                    help="seconds of flight after controller/start (default: the scenario's)")
    ap.add_argument('--bag', default=None, metavar='DIR', help='record all topics into DIR')
    ap.add_argument('--bag-topics', default=None, metavar='LIST',
                    help='with --bag: record only these topics (comma-separated, relative '
                    "to the vehicle's namespace), or eval: those uam-eval --bag reads. Every "
                    'topic recorded from the vehicle is one more DDS write per message for it')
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
                    help='proposed | proposed_ff | no_observer | ref23 | ref25 (the '
                         "observer and controller nodes; default: their files' proposed)")
    ap.add_argument('--camera-rate-hz', type=float, default=0.0)
    ap.add_argument('--camera-delay-frames', type=int, default=0)
    ap.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                    help='extra parameter for one node (YAML value), repeatable')


def _add_run_options(ap: argparse.ArgumentParser) -> None:
    """Add the options of the run: logs, start-up, faults, placement, namespaces."""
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
                    's), kill (SIGKILL; FOR ignored), link (NODE sim or the bridge: the '
                    'autopilot link silent for FOR s; px4/mavros: in the stand-in), camera '
                    '(NODE sim: 10 Hz for FOR s), mark '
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


@dataclasses.dataclass
class _Plan:
    """What the arguments and the scenario decided before anything starts."""

    args: argparse.Namespace
    scn: Scenario
    duration_s: float
    namespaces: List[str]            # one per vehicle ('' = the root)
    ports: List[int]                 # the sims' MAVLink ports, one per vehicle
    bridge_port: Optional[int]       # the bridge's behind the link-fault relay, else None
    nodes: Tuple[str, ...]
    vehicle: Tuple[str, ...]         # the vehicle-side nodes
    specs: List[FaultSpec]
    cpus: Dict[str, Tuple[int, ...]]
    params_of: List[Dict[str, NodeParams]]     # one table per vehicle
    domain: int

    @property
    def multi(self) -> bool:
        """Return True with more than one vehicle."""
        return len(self.namespaces) > 1

    def named(self, ns: str, name: str) -> str:
        """Return the process name of ``name`` in vehicle ``ns`` (``uav1/sim``)."""
        return f'{ns}/{name}' if self.multi else name


def _check_timing(args: argparse.Namespace) -> None:
    """Raise ValueError for a bad ``--duration`` or ``--wait-before-start``."""
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f'--duration {args.duration} must be > 0')
    if not 0.0 <= args.wait_before_start <= 3600.0:
        raise ValueError(f'--wait-before-start {args.wait_before_start} must be in '
                         '[0, 3600] s')


def _check_cpus(args: argparse.Namespace, nodes: Sequence[str], vehicle: Sequence[str]
                ) -> Dict[str, Tuple[int, ...]]:
    """Return the ``--cpus`` groups; raise ValueError for a vehicle node with --composed."""
    cpus = parse_cpus(args.cpus, nodes)
    if args.composed and set(cpus) & set(vehicle):
        raise ValueError(f'--cpus {sorted(set(cpus) & set(vehicle))[0]}=...: with '
                         '--composed the vehicle nodes share one process; pin it with '
                         '--cpus vehicle=... (or onboard=...)')
    return cpus


def _prepare(args: argparse.Namespace) -> _Plan:
    """Check the arguments, load the scenario, pick the ports and the domain (no process yet).

    Raises:
        ValueError: for a bad argument or scenario (the message says which).
    """
    _check_timing(args)
    executor_kind()      # a bad UAM_EXECUTOR stops here, not in every child
    if args.bag_topics is not None and not args.bag:
        raise ValueError('--bag-topics needs --bag DIR')
    args.bag_topic_list = bag_topics(args.bag_topics)
    scn = load_scenario(args.scenario)
    namespaces = vehicle_namespaces(args.namespace, args.vehicles)
    if len(namespaces) > 1 and args.fault:
        raise ValueError('--fault acts on one vehicle: not with --vehicles > 1')
    overrides = parse_set(args.set)
    sim_port, bridge_port = relay_ports(args.fault, overrides, args.stack)
    ports = free_udp_ports(sim_port, len(namespaces))
    options = GraphOptions(
        actuation=args.actuation, stack=args.stack, mavlink_port=sim_port, seed=args.seed,
        disturbance=args.disturbance, camera_rate_hz=args.camera_rate_hz,
        camera_delay_frames=args.camera_delay_frames, ideal_plant=args.ideal_plant,
        force_sensor=args.force_sensor, method=args.method, overrides=overrides)
    nodes = graph_nodes(options)
    vehicle = tuple(n for n in nodes if node_entry(n).vehicle)
    specs = parse_faults(args.fault, nodes + ((ONBOARD,) if args.composed else ()),
                         options.actuation, options.stack)
    if args.busy < 0 or args.busy > MAX_BUSY:
        raise ValueError(f'--busy {args.busy} must be in [0, {MAX_BUSY}]')
    cpus = _check_cpus(args, nodes, vehicle)
    if not 0 <= args.rt_priority <= 99:
        raise ValueError(f'--rt-priority {args.rt_priority} must be in [0, 99]')
    params_of = [node_parameters(scn, dataclasses.replace(options, mavlink_port=port))
                 for port in ports]
    return _Plan(args=args, scn=scn, namespaces=namespaces, ports=ports,
                 bridge_port=bridge_port, nodes=nodes, vehicle=vehicle, specs=specs,
                 cpus=cpus, params_of=params_of,
                 duration_s=scn.duration_s if args.duration is None else args.duration,
                 domain=ros_domain(args.isolated))


def _summary(code: int, sup: Supervisor, watch: Optional[Watcher],
             faults: Optional[FaultRunner],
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


class _Run:
    """One run of the graph: its processes, its watchers, its faults and what they saw."""

    def __init__(self, plan: _Plan) -> None:
        """Print the domain, write the params files and make the supervisor (nothing runs)."""
        args = plan.args
        self.plan, self.args = plan, args
        say(f'ROS_DOMAIN_ID={plan.domain}')
        for np_ in plan.params_of[0].values():
            if not np_.base_found:
                say(f'warning: config/{np_.node}.yaml not found; scenario values passed as '
                    'they are')
        self.own_dir = args.params_dir is None
        self.paths_of, self.params_dirs = self._write_params()
        log_dir = None
        if args.log_dir:
            log_dir = pathlib.Path(args.log_dir)
            log_dir.mkdir(parents=True, exist_ok=True)
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(plan.domain), PYTHONUNBUFFERED='1')
        self.vehicle_env = dict(self.env, UAM_RT_PRIORITY=str(args.rt_priority)) \
            if args.rt_priority else self.env
        self.bin_dir = pathlib.Path(sys.executable).parent
        # the processes of the vehicle side: the onboard container, or one per node; with
        # --vehicles each vehicle's names start with its namespace (uav1/onboard)
        vehicle_side = (ONBOARD,) if args.composed else plan.vehicle
        self.sup = Supervisor(self.env, log_dir, respawn=args.respawn, cpus=plan.cpus,
                              vehicle=[plan.named(ns, n) for ns in plan.namespaces
                                       for n in vehicle_side])
        if args.composed:
            self.sup.aliases = {plan.named(ns, n): plan.named(ns, ONBOARD)
                                for ns in plan.namespaces for n in plan.vehicle}
        self.stop = StopSignal()
        self.stop.install()
        self.bags = [os.path.join(args.bag, ns) if plan.multi else args.bag
                     for ns in plan.namespaces] if args.bag else []
        self.bag_topics = args.bag_topic_list
        self.watchers: List[Watcher] = []
        self.faults: Optional[FaultRunner] = None
        self.relay: Optional[UdpRelay] = None
        self.rt: Optional[Dict[str, object]] = None
        self.quota: Optional[CpuQuota] = None
        self.quota_used: Optional[Dict[str, object]] = None
        self.flight_start: Optional[float] = None
        self.fcu_finals: List[Dict[str, object]] = []

    def _write_params(self) -> Tuple[List[Dict[str, str]], List[pathlib.Path]]:
        """Write one params folder per vehicle; return the files and the folders."""
        plan, params_dir = self.plan, self.plan.args.params_dir
        paths_of, params_dirs = [], []
        for ns, params in zip(plan.namespaces, plan.params_of):
            out = os.path.join(params_dir, ns) if plan.multi and params_dir else params_dir
            paths_of.append(write_params_files(params, out))
            params_dirs.append(pathlib.Path(next(iter(paths_of[-1].values()))).parent)
            say(f'params{" " + ns if plan.multi else ""}: {params_dirs[-1]}')
        return paths_of, params_dirs

    # ------------------------------------------------------------------ start
    def start(self) -> None:
        """Start the relay, the busy loops, the recorders and the nodes; bring them up.

        Raises:
            GraphError: when a process or a bring-up step failed.
        """
        args, plan = self.args, self.plan
        if args.cpu_quota:
            try:
                self.quota = CpuQuota(args.cpu_quota)
            except CpuQuotaError as err:
                raise GraphError(f'--cpu-quota {args.cpu_quota:g}: {err}') from None
        if plan.bridge_port is not None:
            self._start_relay(plan.ports[0], plan.bridge_port)
        self.sup.start_busy(args.busy)
        self._start_bags()
        self._start_nodes()
        record = bool(plan.specs or args.busy or args.report)
        # the sim's parameters: the camera rate, and the stand-in's link on px4 / mavros
        camera = any(f.kind in ('camera', 'link') for f in plan.specs)
        for ns in plan.namespaces:
            self.watchers.append(Watcher(
                plan.domain, FaultReport() if record else None,
                plan.scn.plant.surface.normal_w, 'sim' if camera else None, self.alive,
                namespace=ns, label=f'{ns} ' if plan.multi else ''))
        self.faults = FaultRunner(plan.specs, self.sup, self.watchers[0], self.relay,
                                  args.camera_rate_hz)
        bring_up(self.watchers, plan.nodes, mavlink=args.actuation == 'mavlink',
                 timeout_s=args.startup_timeout, wait_s=args.wait_before_start,
                 start=not args.no_start, recorder=self._recorder_wait())
        if args.rt_priority:
            self.rt = rt_report(self.sup, args.rt_priority)

    def _recorder_wait(self) -> Tuple[bool, Optional[str]]:
        """Return (wait for the recorders, the topic each must read first; None: the node)."""
        if not self.bags:
            return False, None
        if self.bag_topics is None or 'controller/mode' in self.bag_topics:
            return True, 'controller/mode'
        return True, None       # listed topics may never be published: the node is enough

    def _start_relay(self, sim_port: int, bridge_port: int) -> None:
        try:
            self.relay = UdpRelay(sim_port, bridge_port)
        except OSError as err:
            raise GraphError(f'MAVLink relay on 127.0.0.1:{sim_port}: {err}') from None
        say(f'relay: sim -> 127.0.0.1:{sim_port} -> mavlink_bridge 127.0.0.1:{bridge_port}')

    def _start_bags(self) -> None:
        for ns, bag in zip(self.plan.namespaces, self.bags):
            if self.plan.multi:
                os.makedirs(self.args.bag, exist_ok=True)
            # --all records the whole domain: under a namespace only that vehicle's topics
            only = ['--exclude-regex', f'^/(?!{re.escape(ns)}/)'] if ns else []
            what = ['--all', *only] if self.bag_topics is None else list(self.bag_topics)
            self.sup.start(self.plan.named(ns, 'bag'), [
                str(self.bin_dir / 'uam-bag'), 'record', '-o', bag, *what,
                *(['--ros-args', *namespace_args(ns)] if ns else [])])

    def _start_nodes(self) -> None:
        plan, bin_dir = self.plan, self.bin_dir
        processes = ('sim', ONBOARD) if self.args.composed else plan.nodes
        for ns, paths, params_dir in zip(plan.namespaces, self.paths_of, self.params_dirs):
            for name in processes:
                if name == ONBOARD:
                    argv = [str(bin_dir / ONBOARD), '--components', ','.join(plan.vehicle),
                            '--params-dir', str(params_dir)]
                    argv += ['--ros-args', *namespace_args(ns)] if ns else []
                else:
                    argv = [str(bin_dir / node_entry(name).executable), '--ros-args',
                            *params_file_args(paths, name), *namespace_args(ns)]
                process = plan.named(ns, name)
                child = self.sup.start(process, argv, self.vehicle_env
                                       if process in self.sup.vehicle else self.env)
                if self.quota is not None and process in self.sup.vehicle:
                    self.quota.add(child.pid)
                    say(f'cpu-quota {process} {self.quota.describe()}')

    # -------------------------------------------------------------------- fly
    def alive(self) -> bool:
        """Return False once a node died (printed) or a signal asked to stop."""
        died = self.sup.check()
        if died is not None:
            say(f'{died[0]} died with exit code {died[1]}')
        return not self.sup.died and not self.stop.event.is_set()

    def finished(self, now: float) -> bool:
        """Return True when the flight is over (see the module docstring: the report)."""
        if not self.plan.specs:
            return all(w.mode == Mode.DONE for w in self.watchers)
        watch = self.watchers[0]
        if self.faults.busy() or not watch.report.windows_done(now):
            return False
        waiting = set(watch.mode_entries) == {Mode.IDLE}   # --no-start: nobody started it yet
        return watch.mode == Mode.DONE or (watch.mode not in FLYING and not waiting
                                           and now - watch.mode_since >= SETTLED_S)

    def fly(self) -> None:
        """Follow the flight (the faults acted out) until it ends; say why it ended."""
        watch = self.watchers[0]
        self.flight_start = watch.now()
        end = time.monotonic() + self.plan.duration_s
        step = FAULT_STEP_S if self.plan.specs else 0.1
        while self.alive() and time.monotonic() < end:
            self.faults.step(watch.now(), self.flight_start)
            if self.finished(watch.now()):
                break
            for w in self.watchers:
                w.spin(step / len(self.watchers))
        self.fcu_finals = [dict(w.fcu) if isinstance(w.fcu, dict) else {}
                           for w in self.watchers]
        modes_now = ', '.join(f'{w.label}{w.mode}' for w in self.watchers)
        if self.stop.event.is_set():
            say(f'stopping on signal {self.stop.signal}')
        elif all(w.mode == Mode.DONE for w in self.watchers):
            say('scenario done')
        elif not self.sup.died and time.monotonic() >= end:
            say(f'duration {self.plan.duration_s:g} s reached in mode {modes_now}')
        elif not self.sup.died:
            say(f'run settled in mode {modes_now} (faults over, windows observed)')

    def failed(self, err: GraphError) -> int:
        """Print why the start-up failed; return the exit code (0 when a signal stopped it)."""
        if self.stop.event.is_set():
            say(f'stopping on signal {self.stop.signal} (during start-up)')
            return EXIT_OK
        say(f'uam-graph: {err}')
        return EXIT_FAILED

    def shut_down(self) -> None:
        """End the faults, close the watchers, stop every process, remove own params."""
        if self.faults is not None:
            self.faults.finish_all(self.watchers[0].now())
        for w in self.watchers:
            w.close()
        self.sup.stop()
        if self.quota is not None:
            self.quota_used = self.quota.summary()
            self.quota.close()
        if self.relay is not None:
            self.relay.close()
        if self.own_dir:
            for params_dir in self.params_dirs:
                shutil.rmtree(params_dir, ignore_errors=True)

    # ----------------------------------------------------------------- report
    def report(self, code: int, t_wall0: float) -> int:
        """Print the deaths, the bags and the ``summary {json}`` line; return the exit code."""
        if self.sup.died:
            for name, died_code in self.sup.died:
                say(f'node {name} died with exit code {died_code}')
            code = EXIT_FAILED
        multi = self.plan.multi
        for ns, bag in zip(self.plan.namespaces, self.bags):
            say(f'bag{" " + ns if multi else ""}: {os.path.abspath(bag)}')
        say('summary ' + json.dumps(self._summary(code, t_wall0), sort_keys=True))
        return code

    def _summary(self, code: int, t_wall0: float) -> Dict[str, object]:
        plan, watchers, fcu_finals = self.plan, self.watchers, self.fcu_finals
        scn = plan.scn
        h_star = float(scn.controller['h_star'][2]) if 'h_star' in scn.controller else 0.0
        out = _summary(code, self.sup, watchers[0] if watchers else None, self.faults,
                       self.flight_start, fcu_finals[0] if fcu_finals else {}, h_star,
                       self.relay, t_wall0, self.rt)
        rows = []
        for i, ns in enumerate(plan.namespaces):
            w = watchers[i] if i < len(watchers) else None
            one = _summary(code, self.sup, w, None, self.flight_start,
                           fcu_finals[i] if i < len(fcu_finals) else {}, h_star, None,
                           t_wall0)
            rows.append(dict({k: one[k] for k in VEHICLE_KEYS}, namespace=ns,
                             mavlink_port=plan.ports[i],
                             bag=os.path.abspath(self.bags[i]) if self.bags else None))
        out['vehicles'] = rows
        out['cpu_quota'] = self.quota_used
        if plan.multi:      # one row per vehicle; the run's final_mode is theirs when they agree
            for key in VEHICLE_KEYS:
                out.pop(key)
            finals = {row['final_mode'] for row in rows}
            out['final_mode'] = finals.pop() if len(finals) == 1 else 'mixed'
        return out


def bag_topics(spec: Optional[str]) -> Optional[List[str]]:
    """Return the relative topics of ``--bag-topics`` (``eval``: uam-eval's), None for all.

    Raises:
        ValueError: when the list names no topic.
    """
    if spec is None:
        return None
    if spec.strip() == 'eval':
        from uam_sim.eval.bag_eval import TOPICS
        return [t.lstrip('/') for t in TOPICS]
    topics = [t.strip().lstrip('/') for t in spec.split(',') if t.strip()]
    if not topics:
        raise ValueError(f'--bag-topics {spec!r}: no topic named')
    return topics


def run(argv: Optional[Sequence[str]] = None) -> int:
    """Run the graph (see the module docstring); return the exit code."""
    t_wall0 = time.monotonic()
    args = _build_parser().parse_args(argv)
    try:
        plan = _prepare(args)
    except ValueError as err:
        say(f'uam-graph: {err}')
        return EXIT_USAGE
    graph = _Run(plan)
    code = EXIT_OK
    try:
        graph.start()
        graph.fly()
    except GraphError as err:
        code = graph.failed(err)
    finally:
        graph.shut_down()
    return graph.report(code, t_wall0)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Console entry point of ``uam-graph``."""
    return run(argv)


if __name__ == '__main__':
    sys.exit(main())
