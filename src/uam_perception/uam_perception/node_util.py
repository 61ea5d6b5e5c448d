"""Helpers shared by the graph's node shells (rclpy; not a core).

- ``declare_table``: a parameter table -> declared parameters with ParameterDescriptors
  (description with units, ranges, read-only), values checked at start-up;
- ``DropCounter``: per-reason drop counters with a per-reason 2 s warning throttle;
- ``StampGate``: refuses stamps in the future of the node clock or out of order;
- ``camera_info_problem``: what is wrong with a CameraInfo, or None;
- ``run_node``: the Jazzy ``main`` of every node (STYLE.md): init, build (a bad
  configuration is logged and gives a non-zero exit code), spin until Ctrl-C or an
  external shutdown, then the node's last words, destroy, try_shutdown.
"""

import math
import time
from typing import Any, Callable, Dict, Optional, Sequence, Tuple, Type

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo

WARN_THROTTLE_S = 2.0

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
    """Run one node until Ctrl-C; return 0, or ``bad_config_code`` for a bad configuration.

    Args:
        factory: builds the node (raises one of ``config_errors`` for bad parameters).
        name: the logger name for the start-up error.
        args: command-line arguments for ``rclpy.init`` (``--ros-args ...``).
        config_errors: exceptions that mean "bad configuration" (logged, not raised).
        bad_config_code: the exit code for a bad configuration.
        on_close: the node's last words before it is destroyed (e.g. the bridge's final
            MAVLink setpoint), called after Ctrl-C has shut the ROS context down.
    """
    rclpy.init(args=args)
    try:
        node = factory()
    except config_errors as exc:
        rclpy.logging.get_logger(name).error(f'bad configuration: {exc}')
        rclpy.try_shutdown()
        return bad_config_code
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # Ctrl-C shuts the context down; a callback that was taking a message just then
        # raises RuntimeError (seen as exit code 1 of image_moments under uam-graph). That
        # is a normal shutdown; with the context still valid it is a real error.
        if rclpy.ok(context=node.context):
            raise
    finally:
        if on_close is not None:
            on_close(node)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
