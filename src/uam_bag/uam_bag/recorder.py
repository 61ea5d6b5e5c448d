"""Recorder node: raw (serialized) subscriptions written to a crash-tolerant rosbag2 bag.

Node ``bag_recorder``. Subscribes to the given topics (names resolved in the node's
namespace) or, with ``all_topics``, to every topic discovered (except ``/rosout`` and
``/parameter_events``, and the topics matching ``exclude``, a regular expression searched
in the fully qualified name, as ``ros2 bag record --exclude-regex``: a ground station
records everything but ``camera/image_raw``, docs/deploy.md); discovery is polled every
``discovery_period_s``. A topic is
subscribed once a publisher is seen, with ``ros_qos.subscription_qos`` of the publishers'
profiles, and stored with those offered profiles and its type hash. Messages are stored as
received (CDR bytes, no conversion) with the receive time of the node clock. A timer
flushes the bag so that at most ``flush_period_s`` is lost if the process is killed.
Message types outside the Jazzy typestore are skipped with a warning and counted.
"""

import re
from typing import Dict, Iterable, Optional

from rclpy.node import Node

from uam_bag.errors import BagError
from uam_bag.ros_qos import message_class, subscription_qos, to_bag_qos
from uam_bag.writer import BagWriter

HIDDEN_TOPICS = frozenset({'/rosout', '/parameter_events'})
NODE_NAME = 'bag_recorder'     # what uam-graph waits for before arming (MissionClient)


class Recorder(Node):
    """Record topics into an open ``BagWriter`` (the caller closes it)."""

    def __init__(self, writer: BagWriter, topics: Optional[Iterable[str]] = None, *,
                 all_topics: bool = False, discovery_period_s: float = 0.5,
                 exclude: Optional[str] = None, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        if not all_topics and not topics:
            raise BagError(writer.path, 'no topics to record: give topic names or --all')
        try:
            self._exclude = re.compile(exclude) if exclude else None
        except re.error as err:
            raise BagError(writer.path, f'--exclude-regex {exclude!r}: {err}') from None
        self._writer = writer
        self._all = bool(all_topics)
        self._wanted = {self._qualify(t) for t in (topics or [])}
        self._subs: Dict[str, object] = {}
        self._skipped: Dict[str, str] = {}
        self.dropped = 0
        self.error: Optional[BagError] = None
        self._discover()
        self._discovery_timer = self.create_timer(discovery_period_s, self._discover)
        self._flush_timer = self.create_timer(min(0.1, writer.flush_period_s / 2),
                                              self._flush)

    def _qualify(self, name: str) -> str:
        """Return the fully qualified name of ``name`` in this node's namespace."""
        try:
            return self.resolve_topic_name(name)
        except Exception as err:  # rclpy raises its own InvalidTopicNameException
            raise BagError(self._writer.path, f'invalid topic name {name!r}: {err}') from None

    @property
    def subscribed(self) -> list:
        """Return the topics subscribed so far."""
        return sorted(self._subs)

    @property
    def counts(self) -> Dict[str, int]:
        """Return the number of messages written per topic."""
        return dict(self._writer.counts)

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self._skipped:
                continue
            if self._exclude is not None and self._exclude.search(topic):
                self._skipped[topic] = 'excluded'
                self.get_logger().info(f'not recording {topic}: excluded')
                continue
            if self._all:
                if topic in HIDDEN_TOPICS and topic not in self._wanted:
                    continue
            elif topic not in self._wanted:
                continue
            self._subscribe(topic, types)

    def _subscribe(self, topic: str, types) -> None:
        if len(types) != 1:
            self._skip(topic, f'{len(types)} types advertised ({", ".join(types)})')
            return
        msgtype = types[0]
        try:
            cls = message_class(msgtype)
        except ValueError as err:
            self._skip(topic, str(err))
            return
        infos = self.get_publishers_info_by_topic(topic)
        if not infos:
            return  # only subscribers so far; try again at the next discovery
        offered = [i.qos_profile for i in infos]
        try:
            conn = self._writer.add_topic(topic, msgtype, [to_bag_qos(q) for q in offered])
        except BagError as err:
            self._skip(topic, err.problem)
            return

        def callback(data: bytes, conn=conn) -> None:
            self._on_message(conn, data)

        self._subs[topic] = self.create_subscription(
            cls, topic, callback, subscription_qos(offered), raw=True)
        self.get_logger().info(f'recording {topic} ({msgtype})')

    def _skip(self, topic: str, reason: str) -> None:
        self._skipped[topic] = reason
        self.get_logger().warning(f'not recording {topic}: {reason}')

    def _on_message(self, conn, data: bytes) -> None:
        if self.error is not None:
            self.dropped += 1
            return
        try:
            self._writer.write(conn, self.get_clock().now().nanoseconds, data)
        except BagError as err:
            self.error = err
            self.dropped += 1
            self.get_logger().error(str(err))

    def _flush(self) -> None:
        if self.error is not None or not self._writer.is_open:
            return
        try:
            self._writer.flush_if_due()
        except BagError as err:
            self.error = err
            self.get_logger().error(str(err))
