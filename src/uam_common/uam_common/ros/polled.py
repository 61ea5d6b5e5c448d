"""Subscriptions the executor never wakes for: the newest sample, taken when needed (issue 20).

Every DDS sample an ordinary subscription receives is an executor event of its own (about
0.12 ms of the vehicle process here before any work, ``benchmarks/bench_executor_wake.py``)
and a callback per subscriber. The force sensor's ``contact_wrench`` comes at 100 Hz (a real
F/T sensor gives 500-1000 Hz) to three nodes that keep only the newest sample and use it once
per image (50 Hz): two of every three wake-ups and conversions were thrown away.

A :class:`PolledSubscription` is a real rcl subscription of its node (``ros2 node info`` and
the graph list it, QoS matching as usual) that no executor knows: it is not in the node's
``subscriptions``, so the executor never waits on it. The node calls :meth:`poll` where it
needs the topic (at its step): the samples waiting in the reader are taken, and the newest
goes to the callback, once (``every=True``: each one waiting, oldest first); the older ones
are counted (``skipped``), never seen. With a keep-last 1 reader, DDS keeps only the newest
in the first place; the writer's sequence numbers say how many it replaced.

What differs from a subscription: the callback runs inside the caller's own callback, when
it asks, not when the sample arrives, so it must be cheap and must not block; a node that
stops asking sees nothing (the reader keeps its depth). A node's diagnostics still count
the sensor's rate: the callback reads ``stands_for``, the samples its one stands for, and
:func:`subscribe` has the node's ``NodeDiagnostics`` poll before each status, so a node
that is not stepping still takes, checks and counts the newest sample once a period.

``UAM_POLLED_READERS=0`` turns this off: the nodes then subscribe as before (an ordinary
subscription, a callback per sample).

Inside ``onboard`` with local delivery (``uam_common.ros.local_delivery``: the participant
ignores its own writers), a writer of the same process is paired through the bus, as for any
subscription: its messages are kept as the newest local sample and handed over at the next
``poll``.
"""

import math
import os
import time
from typing import Any, Callable, List, Optional

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription, SubscriptionEventCallbacks
from rclpy.type_support import check_is_valid_msg_type

from uam_common.ros.local_delivery import LocalDelivery

ENABLE_ENV = 'UAM_POLLED_READERS'
MAX_SEQUENCE_GAP = 100000   # a larger jump of a writer's sequence number: another writer


def enabled() -> bool:
    """Return False when ``UAM_POLLED_READERS`` is ``0`` (or ``false``, ``off``, ``no``)."""
    return os.environ.get(ENABLE_ENV, '1').strip().lower() not in ('0', 'false', 'off', 'no')


class PolledSubscription:
    """One topic's newest sample for ``callback``, taken at :meth:`poll` (module docstring).

    ``every``: hand over every sample waiting, oldest first (what the reader's depth kept),
    not only the newest: for a node that must see each one (the detector counts frames by
    their ``camera_info``) but need not be woken for it. ``min_interval_s``: a ``poll``
    sooner than this after the last one takes nothing (each take from an empty reader
    costs tens of microseconds here; a step reads its inputs several times within one).

    Counters: ``taken`` (samples read from the reader or handed over locally), ``arrived``
    (samples the writers sent, from their sequence numbers: with a keep-last reader DDS
    replaces the older ones before they are taken; exact for one writer, about right for
    several), ``used`` (handed to the callback) and ``skipped`` (arrived, never used: a newer
    one came before the next ``poll``). ``stands_for``: the samples the one handed over last
    stands for (itself and those skipped before it), for the node's input rate.
    """

    def __init__(self, node: Node, msg_type: Any, topic: str, qos: QoSProfile,
                 callback: Callable[[Any], None], every: bool = False,
                 min_interval_s: float = 0.0) -> None:
        self.msg_type = msg_type
        self.every = bool(every)
        self.min_interval_s = float(min_interval_s)
        self._polled_at = -math.inf
        self._callback = callback
        self._local: List[Any] = []
        self._local_count = 0
        self._last_seq: Optional[int] = None
        self.taken = 0
        self.arrived = 0
        self.used = 0
        self.skipped = 0
        self.stands_for = 0
        check_is_valid_msg_type(msg_type)       # also imports its type support
        with node.handle:
            handle = _rclpy.Subscription(node.handle, msg_type, topic, qos.get_c_qos_profile())
        # an rclpy Subscription object around the handle, never added to the node: what the
        # local-delivery bus pairs writers with; its callback keeps the local messages
        self._sub: Optional[Subscription] = Subscription(
            handle, msg_type, topic, self._keep_local, node.default_callback_group, qos, False,
            SubscriptionEventCallbacks())
        self._bus = LocalDelivery.active
        if self._bus is not None:
            self._bus.add_subscription(self._sub, node)
        self._node = node
        self._node_destroy = node.destroy_node
        node.destroy_node = self._destroy_with_node     # the handle goes with its node

    @property
    def topic_name(self) -> str:
        """Return the resolved topic name."""
        return self._sub.topic_name if self._sub is not None else ''

    def get_publisher_count(self) -> int:
        """Return the writers matched (DDS, and the process's own through local delivery)."""
        return self._sub.get_publisher_count() if self._sub is not None else 0

    def _keep_local(self, msg: Any) -> None:
        self.taken += 1
        self._local_count += 1
        if self.every:
            self._local.append(msg)
        else:
            self._local[:] = [msg]

    def _sent(self, info: Any) -> int:
        """Return how many samples the writer sent up to this one since the last taken."""
        seq = info.get('publication_sequence_number') if isinstance(info, dict) else None
        if not isinstance(seq, int):
            return 1
        last, self._last_seq = self._last_seq, seq
        if last is None or not 0 < seq - last <= MAX_SEQUENCE_GAP:
            return 1                    # the first, a writer restarted, or another writer
        return seq - last

    def poll(self) -> bool:
        """Hand the samples not yet seen to the callback (the newest, or ``every`` one).

        Return True if there was one.
        """
        if self._sub is None:             # destroyed
            return False
        if self.min_interval_s > 0.0:     # asked again within one step: nothing new to take
            now = time.monotonic()
            if now - self._polled_at < self.min_interval_s:
                return False
            self._polled_at = now
        waiting, count = self._local, self._local_count
        self._local, self._local_count = [], 0
        handle = self._sub.handle
        while True:
            with handle:
                taken = handle.take_message(self.msg_type, False)
            if taken is None:
                break
            self.taken += 1
            count += self._sent(taken[1])
            if self.every:
                waiting.append(taken[0])
            else:
                waiting[:] = [taken[0]]
        if not waiting:
            return False
        self.arrived += count
        self.used += len(waiting)
        self.skipped += count - len(waiting)
        self.stands_for = count
        for msg in waiting:
            self._callback(msg)
        return True

    def destroy(self) -> None:
        """Free the reader (also done by the node's ``destroy_node``)."""
        sub, self._sub = self._sub, None
        if sub is None:
            return
        if self._bus is not None:
            self._bus.remove_subscription(sub)
        sub.destroy()

    def _destroy_with_node(self) -> Any:
        self.destroy()
        self._node.__dict__.pop('destroy_node', None)
        return self._node_destroy()


class _Ordinary:
    """What :func:`subscribe` returns with ``UAM_POLLED_READERS=0``: nothing to poll."""

    stands_for = 1

    def __init__(self, sub: Subscription) -> None:
        self.subscription = sub

    @staticmethod
    def poll() -> bool:
        return False


def subscribe(node: Node, msg_type: Any, topic: str, qos: QoSProfile,
              callback: Callable[[Any], None], every: bool = False,
              diagnostics: Any = None, min_interval_s: float = 0.0) -> Any:
    """Return a :class:`PolledSubscription`, or an ordinary one with ``UAM_POLLED_READERS=0``.

    Either way the result has ``poll()`` (nothing to do for the ordinary one, whose
    callback the executor calls) and ``stands_for``. ``diagnostics`` (a
    ``NodeDiagnostics``): polled before each status, so a node that is not stepping still
    takes, checks and counts the topic once a period.
    """
    if not enabled():
        return _Ordinary(node.create_subscription(msg_type, topic, callback, qos))
    reader = PolledSubscription(node, msg_type, topic, qos, callback, every, min_interval_s)
    if diagnostics is not None:
        diagnostics.poll_before_report(reader.poll)
    return reader
