"""Player node: publish a bag's serialized messages with their recorded timing and QoS.

Node ``bag_player``. Publishes every recorded topic (or those in ``topics``) under its
recorded (absolute) name, as raw CDR bytes exactly as stored, with
``ros_qos.publisher_qos`` of the recorded offered profiles (a latched topic is latched
again). Timing follows the bag's receive times divided by ``rate``; ``start_s`` skips the
bag's first seconds; ``loop`` repeats; ``clock`` also publishes ``/clock``
(rosgraph_msgs/Clock, bag time) at least every 20 ms and before each message, for nodes
running with ``use_sim_time``. Topics whose type is not installed are skipped with a
warning.
"""

import math
import time
from typing import Callable, Dict, Iterable, Optional

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from uam_bag.errors import BagError
from uam_bag.reader import bag_info, read_raw
from uam_bag.ros_qos import message_class, publisher_qos

CLOCK_PERIOD_S = 0.02
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)


def _ns_to_time_msg(t_ns: int):
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(int(t_ns), 1_000_000_000)
    return msg


class Player(Node):
    """Publish the messages of the bag at ``path``; call ``run()``."""

    def __init__(self, path, *, rate: float = 1.0, loop: bool = False, start_s: float = 0.0,
                 topics: Optional[Iterable[str]] = None, clock: bool = False,
                 delay_s: float = 0.5, **kwargs) -> None:
        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0.0):
            raise BagError(path, f'rate = {rate!r} must be a finite number > 0')
        if not (math.isfinite(start_s) and start_s >= 0.0):
            raise BagError(path, f'start = {start_s!r} s must be >= 0')
        if not (math.isfinite(delay_s) and delay_s >= 0.0):
            raise BagError(path, f'delay = {delay_s!r} s must be >= 0')
        self.info = bag_info(path)
        if self.info.message_count == 0:
            raise BagError(path, 'the bag holds no messages')
        if start_s > self.info.duration_s:
            raise BagError(path, f'start = {start_s} s is past the end of the bag '
                                 f'({self.info.duration_s:.3f} s)')
        super().__init__('bag_player', **kwargs)
        self.path = path
        self.rate = float(rate)
        self.loop = bool(loop)
        self.start_ns = self.info.start_ns + int(round(start_s * 1e9))
        self.delay_s = float(delay_s)
        wanted = None if topics is None else {t if t.startswith('/') else '/' + t
                                              for t in topics}
        if wanted is not None:
            unknown = sorted(wanted - {t.name for t in self.info.topics})
            if unknown:
                raise BagError(path, f'topic(s) {", ".join(unknown)} not in the bag')
        self._pubs: Dict[str, object] = {}
        for topic in self.info.topics:
            if wanted is not None and topic.name not in wanted:
                continue
            try:
                cls = message_class(topic.msgtype)
            except ValueError as err:
                self.get_logger().warning(f'not playing {topic.name}: {err}')
                continue
            self._pubs[topic.name] = self.create_publisher(
                cls, topic.name, publisher_qos(topic.qos))
        if not self._pubs:
            raise BagError(path, 'no playable topic')
        self._clock_pub = self.create_publisher(Clock, '/clock', CLOCK_QOS) if clock else None
        self.published = 0

    @property
    def topics(self) -> list:
        """Return the topics this player publishes."""
        return sorted(self._pubs)

    def _publish_clock(self, t_ns: int) -> None:
        if self._clock_pub is not None:
            self._clock_pub.publish(_ns_to_time_msg(t_ns))

    def _wait_until(self, wall_target: float, wall0: float, should_stop: Callable[[], bool],
                    bag_target_ns: int) -> bool:
        """Sleep until ``wall_target`` (monotonic s); return False if asked to stop.

        ``/clock`` runs with the wall time scaled by ``rate`` but never passes
        ``bag_target_ns``, the time of the next message, so it never steps back.
        """
        while True:
            if should_stop():
                return False
            now = time.monotonic()
            remaining = wall_target - now
            if self._clock_pub is not None:
                elapsed_ns = max(0, int((now - wall0) * self.rate * 1e9))
                self._publish_clock(min(self.start_ns + elapsed_ns, bag_target_ns))
            if remaining <= 0.0:
                return True
            time.sleep(min(remaining, CLOCK_PERIOD_S))

    def run(self, should_stop: Callable[[], bool] = lambda: False) -> int:
        """Play the bag (repeatedly with ``loop``) until done or ``should_stop()``."""
        now = time.monotonic()
        if not self._wait_until(now + self.delay_s, now + self.delay_s, should_stop,
                                self.start_ns):
            return self.published
        topics = list(self._pubs)
        while True:
            wall0 = time.monotonic()
            for rec in read_raw(self.path, topics, self.start_ns):
                target = wall0 + (rec.t_ns - self.start_ns) * 1e-9 / self.rate
                if not self._wait_until(target, wall0, should_stop, rec.t_ns):
                    return self.published
                self._publish_clock(rec.t_ns)
                self._pubs[rec.topic].publish(rec.data)
                self.published += 1
            if not self.loop or should_stop():
                return self.published
