"""Helpers shared by the graph's node shells (rclpy; not a core).

- ``declare_table``: a parameter table -> declared parameters with ParameterDescriptors
  (description with units, ranges, read-only), values checked at start-up;
- ``DropCounter``: per-reason drop counters with a per-reason 2 s warning throttle;
- ``StampGate``: refuses stamps in the future of the node clock or out of order;
- ``camera_info_problem``: what is wrong with a CameraInfo, or None;
- ``AttitudeBuffer`` (IMU attitudes, slerp at a stamp) and ``InputCache`` (the imu,
  contact_wrench, cmd/force and disturbance inputs that several nodes share);
- ``NodeDiagnostics``: the node's ``/diagnostics`` status at 1 Hz (input and output rates,
  drop counters, main-input latency), the shell of ``uam_perception.diagnostics``;
- ``run_node``: the Jazzy ``main`` of every node (STYLE.md): init, build (a bad
  configuration is logged and gives a non-zero exit code), spin until SIGINT, SIGTERM or
  an external shutdown, then the node's last words, destroy, try_shutdown;
- ``make_executor``: the executor ``run_node`` spins in, chosen by ``UAM_EXECUTOR``.

Executors: rclpy's ``SingleThreadedExecutor`` rebuilds its wait set in Python on every
wake-up; profiled in the graph (py-spy, 50 Hz camera), that was about 60 % of each node's
CPU and, with six nodes on two cores, most of the image -> cmd/force latency. Jazzy's
``rclpy.experimental.EventsExecutor`` dispatches from C++ and is the default here
(``UAM_EXECUTOR=events``); ``UAM_EXECUTOR=single`` falls back to the classic executor.
The EventsExecutor is spun with ``spin_once`` in a loop: its ``spin()`` in rclpy 7.1.6
dispatched nothing here (no timer or service callback ran).
"""

import bisect
import math
import os
import signal
import time
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Type, Union

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
import numpy as np
from numpy.typing import NDArray
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
import rclpy
from rclpy.context import Context
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import CameraInfo, Imu

from uam_perception.conversions import (all_finite, quaternion_to_array, stamp_to_sec,
                                        vector3_to_array)
from uam_perception.diagnostics import HealthConfig, HealthReport, NodeHealth
from uam_perception.geometry import quat_normalize, quat_to_rot
from uam_perception.qos import DIAGNOSTICS_TOPIC, TOPIC_QOS

WARN_THROTTLE_S = 2.0
EXECUTOR_ENV = 'UAM_EXECUTOR'
EXECUTORS = ('events', 'single')
SPIN_TIMEOUT_S = 0.1      # the longest a signal waits for the spin loop to notice it

# name: (default, description, (lo, hi) or None, read_only)
ParamTable = Dict[str, Tuple[Any, str, Optional[Tuple[float, float]], bool]]


class NodeConfigError(ValueError):
    """A node parameter is invalid; the message names it, its value and the allowed range."""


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


class DropCounter:
    """Per-reason drop counters with a per-reason throttled warning.

    ``counts`` is the dict exposed as ``node.drops``. The throttle uses the monotonic wall
    clock (logging only, never the math).
    """

    def __init__(self, node: Node, throttle_s: float = WARN_THROTTLE_S) -> None:
        self._node = node
        self._throttle_s = throttle_s
        self.counts: Dict[str, int] = {}
        self._last_warn: Dict[str, float] = {}

    def drop(self, reason: str, detail: str) -> None:
        """Count one dropped message for ``reason`` and warn (at most every 2 s per reason)."""
        self.counts[reason] = self.counts.get(reason, 0) + 1
        now = time.monotonic()
        if now - self._last_warn.get(reason, -math.inf) >= self._throttle_s:
            self._last_warn[reason] = now
            self._node.get_logger().warning(
                f'dropped ({reason}, {self.counts[reason]} so far): {detail}')


class StampGate:
    """Refuse stamps in the future of the node clock or older than the last accepted one."""

    def __init__(self, drops: DropCounter, max_future_s: float) -> None:
        self._drops = drops
        self._max_future_s = max_future_s
        self._last: Dict[str, float] = {}

    def accept(self, topic: str, t_s: float, now_s: float, strict: bool = False) -> bool:
        """Return True if ``t_s`` may be used; count and warn otherwise.

        Args:
            topic: the key of the per-topic order check.
            t_s: the message stamp, s.
            now_s: the node clock, s.
            strict: also refuse a stamp equal to the last accepted one (a duplicate).
        """
        if not math.isfinite(t_s):
            self._drops.drop('bad_stamp', f'{topic}: stamp {t_s}')
            return False
        if t_s > now_s + self._max_future_s:
            self._drops.drop('future_stamp', f'{topic}: stamp {t_s:.3f} s is '
                             f'{t_s - now_s:.3f} s ahead of the clock')
            return False
        last = self._last.get(topic)
        if last is not None and (t_s < last or (strict and t_s == last)):
            self._drops.drop('out_of_order', f'{topic}: stamp {t_s:.6f} s is not after the '
                             f'last accepted {last:.6f} s')
            return False
        self._last[topic] = t_s
        return True


def node_now_s(node: Node) -> float:
    """Return the node clock in seconds (ROS time, simulated when use_sim_time is set)."""
    return node.get_clock().now().nanoseconds * 1e-9


def camera_info_problem(msg: CameraInfo) -> Optional[str]:
    """Return why a CameraInfo cannot be used (zero or non-finite focal length), or None."""
    k = [float(v) for v in msg.k]
    if len(k) != 9 or not all(math.isfinite(v) for v in k):
        return f'K = {k} must be 9 finite numbers'
    if k[0] <= 0.0 or k[4] <= 0.0:
        return f'focal length fx = {k[0]}, fy = {k[4]} must be > 0'
    if not all(math.isfinite(float(v)) for v in msg.d):
        return f'D = {list(msg.d)} must be finite'
    return None


def run_node(factory: Callable[[], Node], name: str, args: Optional[Sequence[str]] = None,
             config_errors: Tuple[Type[BaseException], ...] = (ValueError,),
             bad_config_code: int = 1,
             on_close: Optional[Callable[[Node], None]] = None) -> int:
    """Run one node until SIGINT/SIGTERM; return 0, or ``bad_config_code`` for a bad configuration.

    The signals only set a flag: the spin loop ends between two callbacks and the ROS
    context is shut down after it, so no callback ever runs (or publishes) on a context
    that a signal shut down under it.

    Args:
        factory: builds the node (raises one of ``config_errors`` for bad parameters).
        name: the logger name for the start-up error.
        args: command-line arguments for ``rclpy.init`` (``--ros-args ...``).
        config_errors: exceptions that mean "bad configuration" (logged, not raised).
        bad_config_code: the exit code for a bad configuration.
        on_close: the node's last words before it is destroyed (e.g. the bridge's final
            MAVLink setpoint), called once the spin loop has stopped.
    """
    stop = []

    def on_signal(signum: int, _frame: Any) -> None:
        stop.append(signum)

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        try:
            executor = make_executor()
            node = factory()
        except (NodeConfigError,) + tuple(config_errors) as exc:
            rclpy.logging.get_logger(name).error(f'bad configuration: {exc}')
            return bad_config_code
        try:
            executor.add_node(node)
            while not stop and rclpy.ok(context=node.context):
                executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        except ExternalShutdownException:
            pass
        finally:
            if on_close is not None:
                on_close(node)
            executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
    finally:
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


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


def slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> NDArray:
    """Return the spherical interpolation of unit quaternions (w, x, y, z) at ``u`` in [0, 1]."""
    a, b = quat_normalize(q0), quat_normalize(q1)
    dot = float(np.dot(a, b))
    if dot < 0.0:
        b, dot = -b, -dot
    if dot > 0.9995:
        return quat_normalize(a + u * (b - a))
    theta = math.acos(min(1.0, dot))
    s = math.sin(theta)
    return quat_normalize((math.sin((1.0 - u) * theta) * a + math.sin(u * theta) * b) / s)


class AttitudeBuffer:
    """The last ``horizon_s`` of IMU attitudes; ``at(t_s)`` interpolates between them.

    ``at`` bisects the stamps (O(log n): a second at 250 Hz is 250 samples) and slerps
    between the two samples around the stamp when they are at most ``max_gap_s`` apart,
    so a late image still gets the attitude of its own instant. Outside such a pair it
    takes a sample within ``tolerance_s`` of the stamp (before the oldest sample, past the
    newest one, or beside a longer gap), else nothing.

    Args:
        horizon_s: history kept behind the newest sample, s (at least two samples stay).
        tolerance_s: the farthest a sample may be from the stamp when not interpolating
            (so also the longest extrapolation past the newest sample), s.
        max_gap_s: the longest gap between two samples that is interpolated across, s
            (None: ``2 * tolerance_s``).
    """

    def __init__(self, horizon_s: float, tolerance_s: float,
                 max_gap_s: Optional[float] = None) -> None:
        self.horizon_s = horizon_s
        self.tolerance_s = tolerance_s
        self.max_gap_s = 2.0 * tolerance_s if max_gap_s is None else max_gap_s
        self._t: List[float] = []
        self._q: List[NDArray] = []
        self._head = 0      # samples before it are older than the horizon

    def __len__(self) -> int:
        return len(self._t) - self._head

    def add(self, t_s: float, q_wxyz: np.ndarray) -> None:
        """Append a sample (stamps must not decrease; the caller checks the order)."""
        self._t.append(float(t_s))
        self._q.append(quat_normalize(q_wxyz))
        old = bisect.bisect_left(self._t, t_s - self.horizon_s, self._head)
        self._head = max(self._head, min(old, len(self._t) - 2))
        if self._head > 64 and 2 * self._head > len(self._t):     # amortised O(1)
            del self._t[:self._head]
            del self._q[:self._head]
            self._head = 0

    @property
    def latest(self) -> Optional[Tuple[float, NDArray]]:
        """Return the newest ``(t_s, q_wxyz)`` or None."""
        return (self._t[-1], self._q[-1]) if len(self) else None

    @property
    def oldest_s(self) -> Optional[float]:
        """Return the stamp of the oldest sample kept, or None."""
        return self._t[self._head] if len(self) else None

    def at(self, t_s: float) -> Optional[NDArray]:
        """Return the attitude quaternion (w, x, y, z) at ``t_s``, or None (see the class)."""
        if not len(self):
            return None
        i = bisect.bisect_left(self._t, t_s, self._head)
        if i < len(self._t) and self._t[i] == t_s:
            return self._q[i]
        if self._head < i < len(self._t):
            t0, t1 = self._t[i - 1], self._t[i]
            if t1 - t0 <= self.max_gap_s + 1e-9:
                return slerp(self._q[i - 1], self._q[i], (t_s - t0) / (t1 - t0))
        near = [k for k in (i - 1, i) if self._head <= k < len(self._t)]
        k = min(near, key=lambda j: abs(self._t[j] - t_s))
        return self._q[k] if abs(self._t[k] - t_s) <= self.tolerance_s + 1e-9 else None


def wrench_force_in_w(r_wb: np.ndarray, r_bs: np.ndarray, f_s: np.ndarray) -> NDArray:
    """Return ``f_e_w = R_wb R_bs f_s``: the sensor-frame force on the UAM in W, N."""
    return np.asarray(r_wb) @ np.asarray(r_bs) @ np.asarray(f_s, dtype=float)


class InputCache:
    """The inputs several nodes share: imu, contact_wrench, cmd/force and disturbance.

    Each message is checked (finite, ``StampGate``) and dropped with a count otherwise; the
    wrench is kept in W (attitude at its stamp). ``on_attitude`` (optional) runs after every
    accepted IMU sample. With ``diagnostics`` every message received is counted there under
    its topic.
    """

    def __init__(self, node: Node, drops: 'DropCounter', gate: 'StampGate', r_bs: NDArray,
                 horizon_s: float = 1.0, tolerance_s: float = 0.1,
                 on_attitude: Optional[Callable[[], None]] = None,
                 max_gap_s: float = 0.2,
                 diagnostics: Optional['NodeDiagnostics'] = None) -> None:
        self._node = node
        self._drops = drops
        self._gate = gate
        self._on_attitude = on_attitude
        self._diag = diagnostics
        self.r_bs = r_bs
        self.attitude = AttitudeBuffer(horizon_s=horizon_s, tolerance_s=tolerance_s,
                                       max_gap_s=max_gap_s)
        self.wrench: Optional[Tuple[float, NDArray]] = None
        self.force: Optional[Tuple[float, NDArray]] = None
        self.d_hat: Optional[Tuple[float, NDArray]] = None

    def on_imu(self, msg: Imu) -> None:
        """Buffer a finite attitude."""
        if self._diag is not None:
            self._diag.input('imu', msg.header.stamp)
        q = quaternion_to_array(msg.orientation)
        if not all_finite(q) or np.linalg.norm(q) < 1e-6:
            self._drops.drop('bad_imu', f'orientation {q.tolist()} is not a finite rotation')
            return
        t_s = stamp_to_sec(msg.header.stamp)
        if self._gate.accept('imu', t_s, node_now_s(self._node)):
            self.attitude.add(t_s, q)
            if self._on_attitude is not None:
                self._on_attitude()

    def on_wrench(self, msg: WrenchStamped) -> None:
        """Keep the newest finite contact force, converted to W."""
        if self._diag is not None:
            self._diag.input('contact_wrench', msg.header.stamp)
        f = vector3_to_array(msg.wrench.force)
        if not all_finite(f, vector3_to_array(msg.wrench.torque)):
            self._drops.drop('bad_wrench', f'contact_wrench force {f.tolist()} is not finite')
            return
        t_s = stamp_to_sec(msg.header.stamp)
        if not self._gate.accept('contact_wrench', t_s, node_now_s(self._node)):
            return
        q = self.attitude.at(t_s)
        if q is None and self.attitude.latest is not None:
            q = self.attitude.latest[1]
        if q is None:
            self._drops.drop('no_attitude', 'contact_wrench before any imu sample')
            return
        self.wrench = (t_s, wrench_force_in_w(quat_to_rot(q), self.r_bs, f))

    def _vector(self, msg: Vector3Stamped, topic: str, reason: str
                ) -> Optional[Tuple[float, NDArray]]:
        """Return ``(t_s, vector)`` of a finite, in-order Vector3Stamped, else count it."""
        if self._diag is not None:
            self._diag.input(topic, msg.header.stamp)
        v = vector3_to_array(msg.vector)
        if not all_finite(v):
            self._drops.drop(reason, f'{topic} {v.tolist()} is not finite')
            return None
        t_s = stamp_to_sec(msg.header.stamp)
        return (t_s, v) if self._gate.accept(topic, t_s, node_now_s(self._node)) else None

    def on_force(self, msg: Vector3Stamped) -> None:
        """Keep the newest finite thrust command."""
        self.force = self._vector(msg, 'cmd/force', 'bad_force') or self.force

    def on_disturbance(self, msg: Vector3Stamped) -> None:
        """Keep the newest finite disturbance estimate."""
        self.d_hat = self._vector(msg, 'disturbance', 'bad_disturbance') or self.d_hat

    def f_e_w(self) -> NDArray:
        """Return the newest contact force in W (zero before the first wrench)."""
        return np.zeros(3) if self.wrench is None else self.wrench[1].copy()


DropSource = Union[Mapping[str, int], Callable[[], Mapping[str, int]]]


class NodeDiagnostics:
    """The node's health on ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) every period.

    One DiagnosticStatus named after the node (``hardware_id`` e.g. ``uam``), with the
    level, message and key/values of ``uam_perception.diagnostics.NodeHealth``: input rates
    per topic, output rates, the drop counters by reason (cumulative) and the latency of
    ``main_input`` (node clock at arrival minus its stamp, p50 and max). The callbacks call
    ``input(topic, stamp)`` for every message received and ``output(topic)`` for every one
    published.

    Args:
        node: the node that publishes (the timer runs on its clock).
        drops: the node's drop counters (a dict such as ``DropCounter.counts``, or a
            callable returning one).
        main_input: the topic whose latency and silence are watched, or None.
        hardware_id: the DiagnosticStatus ``hardware_id``.
        period_s: the reporting period, s.
        config: the level thresholds.
    """

    def __init__(self, node: Node, drops: DropSource, main_input: Optional[str] = None,
                 hardware_id: str = 'uam', period_s: float = 1.0,
                 config: HealthConfig = HealthConfig()) -> None:
        self._node = node
        self._drops = drops if callable(drops) else (lambda: drops)
        self._main = main_input
        self.hardware_id = hardware_id
        self.health = NodeHealth(main_input, node_now_s(node), config)
        self.last: Optional[HealthReport] = None
        self._pub = node.create_publisher(
            DiagnosticArray, DIAGNOSTICS_TOPIC, TOPIC_QOS[DIAGNOSTICS_TOPIC],
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self._timer = node.create_timer(period_s, self.publish)

    def input(self, topic: str, stamp: Any = None) -> None:
        """Count a message received on ``topic``; its header ``stamp`` gives the latency."""
        latency = None
        if stamp is not None and topic == self._main:
            latency = node_now_s(self._node) - stamp_to_sec(stamp)
        self.health.input(topic, latency)

    def output(self, topic: str) -> None:
        """Count a message published on ``topic``."""
        self.health.output(topic)

    def publish(self) -> HealthReport:
        """Publish the status of the period that ends now; return it."""
        now = self._node.get_clock().now()
        report = self.health.report(now.nanoseconds * 1e-9, dict(self._drops()))
        status = DiagnosticStatus(
            level=bytes([report.level]), name=self._node.get_name(),
            message=report.message, hardware_id=self.hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in report.values])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = now.to_msg()
        self._pub.publish(msg)
        self.last = report
        return report
