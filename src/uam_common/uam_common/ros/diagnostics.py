"""``NodeDiagnostics``: the node's ``/diagnostics`` status, the shell of ``diagnostics``."""

from typing import Any, Callable, Iterable, List, Mapping, Optional, Tuple, Union

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from uam_common.diagnostics import HealthConfig, HealthReport, NodeHealth, ReadinessSpec
from uam_common.ros.conversions import stamp_to_sec
from uam_common.ros.node import node_now_s
from uam_common.ros.qos import DIAGNOSTICS_TOPIC, TOPIC_QOS


DropSource = Union[Mapping[str, int], Callable[[], Mapping[str, int]]]


class NodeDiagnostics:
    """The node's health on ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) every period.

    One DiagnosticStatus named after the node (``hardware_id`` e.g. ``uam``), with the
    level, message and key/values of ``uam_common.diagnostics.NodeHealth``: input rates
    per topic, output rates, the drop counters by reason (cumulative) and the latency of
    ``main_input`` (node clock at arrival minus its stamp, p50 and max). The callbacks call
    ``input(topic, stamp)`` for every message received and ``output(topic)`` for every one
    published. With ``readiness`` (the node's entry of ``uam_common.diagnostics.READINESS``)
    the status also says whether the node is ready: the key
    ``ready`` (``yes`` or ``no: waiting for camera/image_raw``...) and, while not, level
    WARN with the message ``not ready: ...``; ``ready()`` asks the same at any time.

    Args:
        node: the node that publishes (the timer runs on its clock).
        drops: the node's drop counters (a dict such as ``DropCounter.counts``, or a
            callable returning one).
        main_input: the topic whose latency and silence are watched, or None.
        hardware_id: the DiagnosticStatus ``hardware_id``.
        period_s: the reporting period, s.
        config: the level thresholds.
        readiness: what the node needs to be ready (None: no readiness).
        extra: the node's own ``(key, value)`` pairs, appended to every status (e.g. the
            detector's lost-tag counts).
    """

    def __init__(self, node: Node, drops: DropSource, main_input: Optional[str] = None,
                 hardware_id: str = 'uam', period_s: float = 1.0,
                 config: HealthConfig = HealthConfig(),
                 readiness: Optional[ReadinessSpec] = None,
                 extra: Optional[Callable[[], Iterable[Tuple[str, str]]]] = None) -> None:
        self._node = node
        self._extra = extra
        self._polls: List[Callable[[], Any]] = []
        self._drops = drops if callable(drops) else (lambda: drops)
        self._main = main_input
        self.hardware_id = hardware_id
        self._track = readiness is not None
        self.health = NodeHealth(main_input, node_now_s(node), config, readiness)
        self.last: Optional[HealthReport] = None
        self._pub = node.create_publisher(
            DiagnosticArray, DIAGNOSTICS_TOPIC, TOPIC_QOS[DIAGNOSTICS_TOPIC],
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self._timer = node.create_timer(period_s, self.publish)

    def input(self, topic: str, stamp: Any = None, now_s: Optional[float] = None,
              count: int = 1) -> None:
        """Count a message received on ``topic``; its header ``stamp`` gives the latency.

        ``now_s``: the node clock the caller has just read (saves reading it again).
        ``count``: the messages it stands for (a polled reader's newest and the older ones).
        """
        latency = now = None
        if self._track or (stamp is not None and topic == self._main):
            now = node_now_s(self._node) if now_s is None else now_s
        if stamp is not None and topic == self._main:
            latency = now - stamp_to_sec(stamp)
        self.health.input(topic, latency, now, count)

    def poll_before_report(self, poll: Callable[[], Any]) -> None:
        """Call ``poll`` (a polled reader's) before each status and readiness answer.

        So a node that is not stepping (no images yet) still takes, checks and counts the
        newest sample of a polled topic once a period (``uam_common.ros.polled``).
        """
        self._polls.append(poll)

    def output(self, topic: str, now_s: Optional[float] = None) -> None:
        """Count a message published on ``topic``; ``now_s``: the node clock just read."""
        if self._track and now_s is None:
            now_s = node_now_s(self._node)
        self.health.output(topic, now_s if self._track else None)

    def ready(self) -> str:
        """Return ``yes``, ``no: <the missing pieces>``, or ``-`` without a readiness."""
        if self.health.readiness is None:
            return '-'
        for poll in self._polls:
            poll()
        return self.health.readiness.text(node_now_s(self._node))

    def publish(self) -> HealthReport:
        """Publish the status of the period that ends now; return it."""
        for poll in self._polls:
            poll()
        now = self._node.get_clock().now()
        report = self.health.report(now.nanoseconds * 1e-9, dict(self._drops()))
        pairs = list(report.values) + (list(self._extra()) if self._extra else [])
        status = DiagnosticStatus(
            level=bytes([report.level]), name=self._node.get_name(),
            message=report.message, hardware_id=self.hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in pairs])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = now.to_msg()
        self._pub.publish(msg)
        self.last = report
        return report
