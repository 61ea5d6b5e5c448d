"""Running and configuring the graph's node shells (rclpy; not a core).

- ``settings_table``: settings dataclasses (``uam_common.settings``) -> a parameter table;
- ``declare_table``: a parameter table -> declared parameters with ParameterDescriptors
  (description with units, ranges, read-only), values checked at start-up;
- ``check_params_files``: a key of a ``--params-file`` that the node does not declare is a
  bad configuration naming the file and the key (rclpy would silently ignore it);
- ``node_now_s``: the node clock in seconds;
- ``run_node``: the Jazzy ``main`` of every node (STYLE.md): init, build (a bad
  configuration is logged and gives a non-zero exit code), spin until SIGINT, SIGTERM or
  an external shutdown, then the node's last words, destroy, try_shutdown;
- ``run_nodes``: the same for several nodes in one process, one context, one executor
  (the ``onboard`` container, ``uam_common.ros.components``);
- ``make_executor``: the executor ``run_node`` spins in, chosen by ``UAM_EXECUTOR``;
- ``apply_rt_priority``: SCHED_FIFO for every thread of a process (``UAM_RT_PRIORITY``),
  or the reason the system refused it.

The inputs (drop counters, stamp gates, the shared input cache) are in
``uam_common.ros.inputs``, the ``/diagnostics`` status in ``uam_common.ros.diagnostics``.

Executors: rclpy's ``SingleThreadedExecutor`` rebuilds its wait set in Python on every
wake-up; profiled in the graph (py-spy, 50 Hz camera), that was about 60 % of each node's
CPU and, with six nodes on two cores, most of the image -> cmd/force latency. Jazzy's
``rclpy.experimental.EventsExecutor`` dispatches from C++ and is the default here
(``UAM_EXECUTOR=events``); ``UAM_EXECUTOR=single`` falls back to the classic executor.
The EventsExecutor is spun with ``spin_once`` in a loop: its ``spin()`` in rclpy 7.1.6
dispatched nothing here (no timer or service callback ran).
"""

import math
import os
import re
import signal
import sys
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Type

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from uam_common.errors import ConfigError, NodeConfigError
from uam_common.launch_plan import RT_PRIORITY_ENV
from uam_common.settings import check_params_file, param_table
from uam_common.vehicle import VEHICLE_KEYS
import yaml

from . import dds_profile
from .callback_cpu import from_env as callback_cpu_from_env
from .local_delivery import dds_delivers_locally, ENABLE_ENV, LOCAL_BUDGET_S, LocalDelivery

EXECUTOR_ENV = 'UAM_EXECUTOR'
EXECUTORS = ('events', 'single')
SPIN_TIMEOUT_S = 0.1      # the longest a signal waits for the spin loop to notice it

# name: (default, description, (lo, hi) or None, read_only)
ParamTable = Dict[str, Tuple[Any, str, Optional[Tuple[float, float]], bool]]


def _ptype(value: Any) -> int:
    if isinstance(value, bool):
        return ParameterType.PARAMETER_BOOL
    if isinstance(value, int):
        return ParameterType.PARAMETER_INTEGER
    if isinstance(value, float):
        return ParameterType.PARAMETER_DOUBLE
    if isinstance(value, str):
        return ParameterType.PARAMETER_STRING
    if isinstance(value, (list, tuple)) and all(isinstance(v, float) for v in value):
        return ParameterType.PARAMETER_DOUBLE_ARRAY
    raise TypeError(f'no parameter type for default {value!r}')


def settings_table(*settings: Any, exclude: Sequence[str] = ()) -> ParamTable:
    """Return the ``declare_table`` input of settings dataclasses (``uam_common.settings``).

    Each field gives one parameter: its default, the description with its unit, its range
    (``FloatingPointRange`` / ``IntegerRange``) and ``read_only = not tunable``. An item may
    also be a table already generated (``uam_common.vehicle.vehicle_params('mass_kg')``).

    Raises:
        ValueError: when two items declare the same name (a setting is declared once).
    """
    out: ParamTable = {}
    for item in settings:
        table = item if isinstance(item, dict) else param_table(item, exclude)
        for name, spec in table.items():
            if name in out:
                raise ValueError(f'parameter {name} is declared twice')
            out[name] = spec
    return out


def declare_table(node: Node, table: ParamTable) -> Dict[str, Any]:
    """Declare every parameter of ``table`` with a descriptor; return ``{name: value}``.

    Ranges are enforced by rclpy (a bad override raises at declaration, a bad runtime set
    is refused); descriptions carry the units.

    Raises:
        NodeConfigError: for an override of the wrong type or outside its range.
    """
    values = {}
    for name, (default, text, bounds, read_only) in table.items():
        ptype = _ptype(default)
        desc = ParameterDescriptor(name=name, type=ptype, description=text,
                                   read_only=read_only)
        if bounds is not None and ptype == ParameterType.PARAMETER_DOUBLE:
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(bounds[0]), to_value=float(bounds[1]), step=0.0)]
        elif bounds is not None and ptype == ParameterType.PARAMETER_INTEGER:
            desc.integer_range = [IntegerRange(
                from_value=int(bounds[0]), to_value=int(bounds[1]), step=1)]
        try:
            value = node.declare_parameter(name, default, desc).value
        except Exception as exc:  # rclpy raises several unrelated types here
            raise NodeConfigError(f'parameter {name}: {exc}') from None
        if ptype == ParameterType.PARAMETER_DOUBLE_ARRAY:
            value = [float(v) for v in value]
            if len(value) != len(default):
                raise NodeConfigError(f'parameter {name} = {value} must have '
                                      f'{len(default)} numbers')
            if not all(math.isfinite(v) for v in value):
                raise NodeConfigError(f'parameter {name} = {value} must be finite')
        values[name] = value
    return values


def params_files(args: Sequence[str]) -> List[str]:
    """Return the ``--params-file`` paths of command-line arguments, in order.

    Only the ROS arguments count: those after ``--ros-args`` up to a ``--`` (rcl's rule).
    """
    out, ros = [], False
    items = list(args)
    for i, arg in enumerate(items):
        if arg == '--ros-args':
            ros = True
        elif arg == '--':
            ros = False
        elif ros and arg == '--params-file' and i + 1 < len(items):
            out.append(items[i + 1])
    return out


def _section_applies(section: str, node: Node) -> bool:
    """Return True when the params-file section ``section`` is for ``node`` (rcl's wildcards).

    ``/**`` and ``**`` are every node; ``*`` is one name token, ``**`` any number; a name
    without a leading slash is relative to the root namespace.
    """
    return section_matches(section, node.get_fully_qualified_name())


def section_matches(section: str, fqn: str) -> bool:
    """Return True when params-file section ``section`` applies to the node named ``fqn``.

    As rcl: the section's tokens are matched against the fully qualified node name; a
    ``**`` token stands for any number of tokens (none included, so ``/**/sim`` is ``/sim``
    as well as ``/uav1/sim``), ``*`` inside a token for any characters but ``/``; a section
    without a leading slash is in the root namespace (``sim`` is ``/sim`` only).
    """
    tokens = section.strip('/').split('/')
    pattern = ''.join('(?:/[^/]+)*' if token == '**' else
                      '/' + re.escape(token).replace(r'\*', '[^/]*') for token in tokens)
    return re.fullmatch(pattern, fqn) is not None


def check_params_files(node: Node, args: Sequence[str]) -> None:
    """Refuse a key of the node's params files that the node does not declare.

    Every section that applies to the node (``/**``, ``/<name>``, ``<name>``, wildcards) is
    checked against the node's declared parameters (rclpy's own, ``use_sim_time`` and the
    like, included). Under a section for every node (``/**``) the vehicle-wide keys of
    ``uam_common.vehicle`` are accepted too: every node reads ``config/vehicle.yaml``,
    also one that uses none of them. Sections for other nodes are not checked.

    Args:
        node: the node, once it has declared its parameters.
        args: the command-line arguments it was started with (``--ros-args ...``).

    Raises:
        NodeConfigError: naming the file, the section and the key; also for a file that
            cannot be read or parsed.
    """
    for path in params_files(args):
        try:
            with open(path, encoding='utf-8') as stream:
                data = yaml.safe_load(stream)
        except (OSError, yaml.YAMLError) as exc:
            raise NodeConfigError(f'{path}: cannot read the params file ({exc})') from None

        def declared(section: str) -> Optional[List[str]]:
            if not _section_applies(section, node):
                return None
            names = list(node.list_parameters([], 0).names)
            every_node = '*' in section.rstrip('/').rsplit('/', 1)[-1]   # /**, /**/*
            return names + list(VEHICLE_KEYS) if every_node else names

        try:
            check_params_file(path, data, declared)
        except ConfigError as exc:
            raise NodeConfigError(f'{exc}; {node.get_name()} does not declare it') from None


def node_now_s(node: Node) -> float:
    """Return the node clock in seconds (ROS time, simulated when use_sim_time is set).

    Read from the clock's handle, as ``Clock.now`` does, without building an
    ``rclpy.time.Time`` (a third of the cost; the same nanoseconds).
    """
    handle = node.get_clock().handle
    with handle:
        return handle.get_now().nanoseconds * 1e-9


def run_node(factory: Callable[[], Node], name: str, args: Optional[Sequence[str]] = None,
             config_errors: Tuple[Type[BaseException], ...] = (ValueError,),
             bad_config_code: int = 1,
             on_close: Optional[Callable[[Node], None]] = None) -> int:
    """Run one node until SIGINT/SIGTERM; return 0, or ``bad_config_code`` for a bad configuration.

    The signals only set a flag: the spin loop ends between two callbacks and the ROS
    context is shut down after it, so no callback ever runs (or publishes) on a context
    that a signal shut down under it.

    Args:
        factory: builds the node (raises one of ``config_errors`` for bad parameters); a
            key of its ``--params-file`` that it does not declare is a bad configuration
            too (``check_params_files``).
        name: the logger name for the start-up error.
        args: command-line arguments for ``rclpy.init`` (``--ros-args ...``).
        config_errors: exceptions that mean "bad configuration" (logged, not raised).
        bad_config_code: the exit code for a bad configuration.
        on_close: the node's last words before it is destroyed (e.g. the bridge's final
            MAVLink setpoint), called once the spin loop has stopped.
    """
    return run_nodes([(name, factory)], name, args, config_errors, bad_config_code,
                     {name: on_close} if on_close is not None else None)


def run_nodes(factories: Sequence[Tuple[str, Callable[[], Node]]], name: str,
              args: Optional[Sequence[str]] = None,
              config_errors: Tuple[Type[BaseException], ...] = (ValueError,),
              bad_config_code: int = 1,
              on_close: Optional[Dict[str, Callable[[Node], None]]] = None,
              node_args: Optional[Dict[str, Sequence[str]]] = None,
              local_delivery: bool = False) -> int:
    """Run several nodes in one process, one context and one executor (``run_node``'s loop).

    The nodes are built in order (a bad configuration of any of them, an undeclared key of
    its params files included, is logged with its name and gives ``bad_config_code``,
    after the ones already built are destroyed), then
    spun together until SIGINT/SIGTERM or an external shutdown. Then, in reverse order,
    each node's ``on_close`` and ``destroy_node``. With ``UAM_RT_PRIORITY`` set, the
    process asks for SCHED_FIFO once the nodes are built (:func:`apply_rt_priority`); with
    ``UAM_CALLBACK_CPU_DIR`` set, each callback's CPU time is counted
    (``uam_common.ros.callback_cpu``).

    Args:
        factories: ``(label, factory)`` pairs; ``label`` names the node in messages and
            in ``on_close``.
        name: the logger name for start-up messages.
        args: command-line arguments for ``rclpy.init`` (the global ``--ros-args``).
        config_errors: exceptions that mean "bad configuration" (logged, not raised).
        bad_config_code: the exit code for a bad configuration.
        on_close: ``{label: last words}``, called once the spin loop has stopped.
        node_args: ``{label: the node's own --ros-args}`` (its ``cli_args``): their
            params files are checked against that node (``check_params_files``), as are
            those of the process-wide ``args`` against every node.
        local_delivery: hand messages between the nodes over in Python where the DDS
            participant ignores its own endpoints (``uam_common.ros.local_delivery``;
            where it does not, DDS carries them as before).
    """
    stop = []

    def on_signal(signum: int, _frame: Any) -> None:
        stop.append(signum)

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    profile_note = dds_profile.prepare()     # the project's Fast DDS profile, unless set
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    if not dds_profile.active():     # the user's file, off or missing: say so, once
        rclpy.logging.get_logger(name).info(profile_note)
    global_args = sys.argv if args is None else args
    nodes: List[Tuple[str, Node]] = []
    bus: Optional[LocalDelivery] = None
    try:
        label = name
        try:
            if local_delivery:
                bus = _start_local_delivery(name)
            executor = make_executor()
            priority = rt_priority_from_env()
            for label, factory in factories:
                nodes.append((label, factory()))
                check_params_files(nodes[-1][1], list(global_args) + list(
                    (node_args or {}).get(label, ())))
        except (NodeConfigError,) + tuple(config_errors) as exc:
            of = '' if len(factories) == 1 or label == name else f' of {label}'
            rclpy.logging.get_logger(name).error(f'bad configuration{of}: {exc}')
            for _, node in reversed(nodes):
                node.destroy_node()
            return bad_config_code
        if priority is not None:
            problem = apply_rt_priority(priority)
            logger = rclpy.logging.get_logger(name)
            if problem:
                logger.warning(problem)
            else:
                logger.info(f'SCHED_FIFO priority {priority} for every thread of the process')
        if bus is not None:
            pairs = bus.pairs()
            shared = bus.shared()
            readers = (f'; one DDS reader for {len(shared)} topics ('
                       + ', '.join(f'{topic} x{n}' for topic, n in shared) + ')'
                       if shared else '')
            rclpy.logging.get_logger(name).info(
                f'local delivery: {len(pairs)} topics between the nodes of this process '
                f'without DDS ({", ".join(topic for topic, _, _ in pairs)}){readers}')
        accounting = callback_cpu_from_env(name)
        try:
            for _, node in nodes:
                if accounting is not None:
                    accounting.wrap(node)
                executor.add_node(node)
            while not stop and rclpy.ok(context=nodes[0][1].context):
                if bus is None:
                    executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
                else:
                    # local deliveries between executor events, a budget at a time: a timer
                    # or a DDS message waits at most the budget and one callback
                    executor.spin_once(timeout_sec=0.0 if bus.pending else SPIN_TIMEOUT_S)
                    bus.drain_for(LOCAL_BUDGET_S)
        except ExternalShutdownException:
            pass
        finally:
            for label, node in reversed(nodes):
                if on_close and on_close.get(label) is not None:
                    on_close[label](node)
            executor.shutdown(timeout_sec=1.0)
            for _, node in reversed(nodes):
                node.destroy_node()
            if accounting is not None:
                accounting.write()
    finally:
        if bus is not None:
            bus.uninstall()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            # Stopping on a signal: a repeated one (a supervisor asks again while a loaded
            # process is still tearing down) must not turn into a KeyboardInterrupt that
            # ends the interpreter with -SIGINT after a clean shutdown.
            signal.signal(sig, signal.SIG_IGN if stop else handler)
    return 0


def rt_priority_from_env() -> Optional[int]:
    """Return the SCHED_FIFO priority of ``UAM_RT_PRIORITY`` (1-99), None when unset or 0.

    Raises:
        NodeConfigError: for a value that is not an integer in [0, 99].
    """
    text = os.environ.get(RT_PRIORITY_ENV, '').strip()
    if not text:
        return None
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 99:
        raise NodeConfigError(f'{RT_PRIORITY_ENV}={text!r}: expected an integer in [0, 99] '
                              '(0 = the normal scheduler)')
    return value or None


def apply_rt_priority(priority: int, pid: int = 0) -> Optional[str]:
    """Put every thread of process ``pid`` (0: this one) under SCHED_FIFO ``priority``.

    Threads started later inherit the policy from the thread that starts them. Returns
    None on success, else the reason it was refused (the process keeps the normal
    scheduler): without CAP_SYS_NICE or an ``rtprio`` limit (``ulimit -r``,
    /etc/security/limits.conf) Linux refuses SCHED_FIFO with EPERM.
    """
    if not hasattr(os, 'sched_setscheduler'):
        return f'SCHED_FIFO priority {priority}: not available on this system'
    task_dir = f'/proc/{pid or "self"}/task'
    try:
        tids = sorted(int(t) for t in os.listdir(task_dir))
    except OSError:
        tids = [pid]
    refused = []
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except ProcessLookupError:
            continue            # a thread that ended meanwhile
        except OSError as exc:
            refused.append(exc)
    if refused:
        exc = refused[0]
        return (f'SCHED_FIFO priority {priority} refused ({exc.strerror or exc}) for '
                f'{len(refused)} of {len(tids)} threads: running with the normal scheduler '
                '(needs root, CAP_SYS_NICE or an rtprio limit >= the priority, see '
                '`ulimit -r` and /etc/security/limits.conf)')
    return None


def executor_kind(kind: Optional[str] = None) -> str:
    """Return the executor name, ``events`` or ``single``; None reads ``UAM_EXECUTOR``.

    Raises:
        NodeConfigError: for any other value.
    """
    if kind is None:
        kind = os.environ.get(EXECUTOR_ENV, '') or 'events'
    kind = kind.strip().lower()
    if kind not in EXECUTORS:
        raise NodeConfigError(f'{EXECUTOR_ENV}={kind!r}: expected one of {", ".join(EXECUTORS)}')
    return kind


def _start_local_delivery(name: str) -> Optional[LocalDelivery]:
    """Return an installed :class:`LocalDelivery` when DDS does not deliver locally, else None.

    Asked of a hidden probe node, before any of the process's nodes is built.
    """
    logger = rclpy.logging.get_logger(name)
    probe = rclpy.create_node('_uam_local_delivery_probe')
    try:
        local_dds = dds_delivers_locally(probe)
    finally:
        probe.destroy_node()
    if local_dds:
        logger.info('local delivery off: DDS delivers between the nodes of this process '
                    f'(the participant does not ignore its own endpoints; {ENABLE_ENV}, '
                    'docs/onboard.md)')
        return None
    bus = LocalDelivery()
    bus.install()
    return bus


def make_executor(kind: Optional[str] = None, context: Optional[Context] = None) -> Executor:
    """Return the executor for one node process: ``events`` (default) or ``single``.

    Args:
        kind: ``events`` (rclpy.experimental.EventsExecutor) or ``single``
            (SingleThreadedExecutor); None reads ``UAM_EXECUTOR`` (default ``events``).
        context: the ROS context (None: the default one).

    Raises:
        NodeConfigError: for any other value (the node refuses to start).
    """
    if executor_kind(kind) == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:   # rclpy before 7.1.4 (Jazzy) has none
            rclpy.logging.get_logger('run_node').warning(
                'this rclpy has no EventsExecutor: using the SingleThreadedExecutor')
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)
