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

``same_body=True`` (a type whose first field is its ``std_msgs/Header``: the camera's
info): the samples are taken as their CDR bytes, and one whose bytes after the header's
stamp are those of the sample before is not deserialized again: the callback gets
``(msg, stamp_ns, repeat)``, the message of the last sample that differed (its own header
stamp is that one's: read ``stamp_ns``) and ``repeat`` True, so a node checks and converts
a CameraInfo once, not once per frame (deserializing one took 54 us hot here, the raw take
7 us).

A type with a CDR decoder (``uam_common.ros.fast_msgs.cdr_decoder``: the ``WrenchStamped``
of ``contact_wrench``) is taken as its bytes and decoded by it: the message built by its
slots instead of by rclpy's conversion, which calls the generated constructors (312-327
against 144-167 us per poll right after a 20 ms sleep here); equal messages, checked at
import.

``UAM_POLLED_READERS=0`` turns this off: the nodes then subscribe as before (an ordinary
subscription, a callback per sample; with ``same_body``, ``repeat`` is always False).

Inside ``onboard`` with local delivery (``uam_common.ros.local_delivery``: the participant
ignores its own writers), a writer of the same process is paired through the bus, as for any
subscription: its messages are kept as the newest local sample and handed over at the next
``poll``.
"""

import math
import os
import struct
import time
from typing import Any, Callable, List, Optional, Tuple

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription, SubscriptionEventCallbacks
from rclpy.type_support import check_is_valid_msg_type

from uam_common.ros import fast_msgs
from uam_common.ros.local_delivery import LocalDelivery

ENABLE_ENV = 'UAM_POLLED_READERS'
MAX_SEQUENCE_GAP = 100000   # a larger jump of a writer's sequence number: another writer
_STAMP = struct.Struct('<iI')   # std_msgs/Header.stamp: sec, nanosec, right after it


def stamp_ns_of(msg: Any) -> int:
    """Return a message's ``header.stamp`` in nanoseconds."""
    stamp = msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _check_same_body(msg_type: Any) -> None:
    """Raise ValueError unless ``msg_type``'s first field is its ``std_msgs/Header``."""
    fields = list(msg_type.get_fields_and_field_types().items())
    if not fields or fields[0] != ('header', 'std_msgs/Header'):
        raise ValueError(f'same_body needs a type whose first field is its std_msgs/Header, '
                         f'not {msg_type.__name__}')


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

    ``same_body``: take CDR bytes and deserialize only a sample that differs from the one
    before past its header stamp (module docstring); the callback gets ``(msg, stamp_ns,
    repeat)``. Counters as without it; ``deserialized`` counts the samples converted (with
    ``same_body`` or a CDR decoder; 0 for a type rclpy converts as it takes it).

    Counters: ``taken`` (samples read from the reader or handed over locally), ``arrived``
    (samples the writers sent, from their sequence numbers: with a keep-last reader DDS
    replaces the older ones before they are taken; exact for one writer, about right for
    several), ``used`` (handed to the callback) and ``skipped`` (arrived, never used: a newer
    one came before the next ``poll``). ``stands_for``: the samples the one handed over last
    stands for (itself and those skipped before it), for the node's input rate.
    """

    def __init__(self, node: Node, msg_type: Any, topic: str, qos: QoSProfile,
                 callback: Callable[..., None], every: bool = False,
                 min_interval_s: float = 0.0, same_body: bool = False) -> None:
        if same_body:
            _check_same_body(msg_type)
        self.msg_type = msg_type
        self.every = bool(every)
        self.same_body = bool(same_body)
        # CDR bytes decoded here (fast_msgs), or None: rclpy converts each sample it takes
        self._decode = None if self.same_body else fast_msgs.cdr_decoder(msg_type)
        self._body: Optional[bytes] = None          # the last sample's bytes after its stamp
        self._body_msg: Any = None                  # ... and that sample's message
        self.deserialized = 0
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
        raw = self.same_body or self._decode is not None
        while True:
            with handle:
                taken = handle.take_message(self.msg_type, raw)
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
        if not self.same_body:
            decode = self._decode
            for msg in waiting:
                if decode is not None and isinstance(msg, bytes):   # else a local message
                    msg = decode(msg)
                    self.deserialized += 1
                self._callback(msg)
            return True
        for sample in waiting:
            self._callback(*self._message_of(sample))
        return True

    def _message_of(self, sample: Any) -> Tuple[Any, int, bool]:
        """Return ``(msg, stamp_ns, repeat)`` of a sample: CDR bytes, or a local message."""
        if not isinstance(sample, (bytes, bytearray, memoryview)):
            self._body = None                   # a local message: as it is
            return sample, stamp_ns_of(sample), False
        data = bytes(sample)
        if len(data) < 12 or data[:2] != fast_msgs.CDR_LE:
            self._body = None                   # another encoding: deserialized every time
            msg = deserialize_message(data, self.msg_type)
            self.deserialized += 1
            return msg, stamp_ns_of(msg), False
        sec, nanosec = _STAMP.unpack_from(data, 4)
        stamp_ns = sec * 1_000_000_000 + nanosec
        body = data[12:]
        if body == self._body:
            return self._body_msg, stamp_ns, True
        msg = deserialize_message(data, self.msg_type)
        self.deserialized += 1
        self._body, self._body_msg = body, msg
        return msg, stamp_ns, False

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
              callback: Callable[..., None], every: bool = False,
              diagnostics: Any = None, min_interval_s: float = 0.0,
              same_body: bool = False) -> Any:
    """Return a :class:`PolledSubscription`, or an ordinary one with ``UAM_POLLED_READERS=0``.

    Either way the result has ``poll()`` (nothing to do for the ordinary one, whose
    callback the executor calls) and ``stands_for``. ``diagnostics`` (a
    ``NodeDiagnostics``): polled before each status, so a node that is not stepping still
    takes, checks and counts the topic once a period. ``same_body``: the callback takes
    ``(msg, stamp_ns, repeat)`` either way (``repeat`` always False for the ordinary one).
    """
    if not enabled():
        if same_body:
            _check_same_body(msg_type)
            plain = callback

            def callback(msg: Any) -> None:
                plain(msg, stamp_ns_of(msg), False)
        return _Ordinary(node.create_subscription(msg_type, topic, callback, qos))
    reader = PolledSubscription(node, msg_type, topic, qos, callback, every, min_interval_s,
                                same_body)
    if diagnostics is not None:
        diagnostics.poll_before_report(reader.poll)
    return reader
