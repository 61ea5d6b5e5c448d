"""Messages between the nodes of one process handed over in Python, not through DDS (issue 20).

rclpy has no intra-process transport: in ``onboard`` every message from one node to another
was serialised, written to the DDS participant, read back, deserialised into a new Python
object and dispatched as an executor event of its own, once per subscriber. On the
vehicle's loop that was half of the events (about 780 of 1500 a second at 50 Hz: ``imu``
to three nodes, ``tag/corners``, ``image_moments`` and its rate to two, ``disturbance``,
``cmd/force`` to three) and about 0.1 ms of CPU each.

How it works, in a process that runs several nodes (``run_nodes(..., local_delivery=True)``,
what ``onboard`` does):

- the participant ignores its own endpoints: ``onboard`` points
  ``FASTRTPS_DEFAULT_PROFILES_FILE`` at ``onboard_fastdds.xml`` (Fast DDS's
  ``fastdds.ignore_local_endpoints``) before the first node exists, unless the user set a
  profile file of their own. Then a reader of this process never matches a writer of it;
  the graph (``ros2 topic info``, ``ros2 node info``) still lists every endpoint, since it
  is built from discovery, and other processes see all of them as before;
- :func:`dds_delivers_locally` asks the participant, with a publisher and a subscription
  of its own on a hidden topic: matched at once means DDS delivers locally (another rmw, or
  the user's profile without the property), and then nothing here is used and DDS goes on
  carrying everything, as before this module. The decision follows what the participant
  does, never what was asked of it, so a message is delivered once, never twice or not at
  all;
- otherwise :class:`LocalDelivery` wraps ``Node.create_publisher`` and
  ``create_subscription`` while the nodes are built (and their ``destroy_*``): every
  publisher of the process is paired with every subscription of the process on the same
  topic (the resolved name, after remapping and namespaces) and type whose QoS DDS would
  match (a RELIABLE reader needs a RELIABLE writer, a TRANSIENT_LOCAL reader a
  TRANSIENT_LOCAL writer). ``publish`` queues the message object for each paired
  subscription (a keep-last reader keeps its ``depth`` newest), keeps the last ``depth`` of a
  TRANSIENT_LOCAL writer for the readers that come later, and writes to DDS only while a
  reader of another process is matched (``get_subscription_count`` of the participant,
  which counts only those) or, for a TRANSIENT_LOCAL writer, always (its DDS history is
  what a reader of another process that comes later is given);
- subscriptions of the process on the same topic and type with exactly equal QoS share one
  DDS reader (``UAM_SHARED_READERS=0`` turns this part off): the first is the carrier;
  each later one is created on the hidden topic ``<topic>/_uam_shared``, which nobody
  writes (:class:`_SharedSubscription`), and the carrier's callback queues each DDS sample
  it takes for them, as a local publication (their depth, oldest first, never nested). So
  a sample from another process (the sim's ``contact_wrench`` at 100 Hz to three nodes,
  ``camera/camera_info`` to two) is taken, deserialised and dispatched by the executor
  once. A publisher of the process reaches every one of them through the pairing above,
  once. The choice of a hidden topic: rclpy 7.1 makes no subscription without an rcl
  reader, and a real one keeps everything else ordinary (the node lists it, the executor
  waits on it, ``destroy_subscription`` and ``destroy_node`` free it, ``callback_cpu``
  wraps it); ``topic_name`` and ``get_publisher_count`` answer for the topic it listens
  to (the carrier's DDS count and the local writers). The graph shows one reader of the
  topic per group and the others under ``<topic>/_uam_shared`` (hidden: ``ros2 topic
  list`` leaves it out). When the carrier is destroyed and others remain, a relay
  subscription of the bus on the first remaining member's node takes the reader over
  (a new DDS reader: what the writers send before it matched is not seen). Not shared:
  raw subscriptions, callbacks that take the message info, event callbacks or QoS
  overrides, and latched (TRANSIENT_LOCAL) readers, whose history DDS gives each new
  reader (rclpy 7.1 has no content-filtered subscriptions);
- the spin loop alternates: one executor event (``spin_once``, without waiting while a
  message is queued), then :meth:`LocalDelivery.drain_for` ``LOCAL_BUDGET_S``: the queued
  messages go to their subscriptions' callbacks (``Subscription.callback`` as it is then,
  so the CPU accounting of ``callback_cpu`` counts them), oldest first, until the queue is
  empty or half a millisecond has passed. So the messages go out in the order published
  and a timer or a DDS message waits at most the budget and one callback (handing over the
  whole chain image -> command at once starved the bridge's 200 Hz timer on a contended
  core: 10-60 ticks a second in three runs of ``bench_onboard.py`` at load 9-11 against
  56-126 with DDS; one message per event costs a ``spin_once`` of ~30 us each). A callback
  is never entered from inside another one.

What a node sees: the same callbacks with the same messages, sooner.
``get_subscription_count`` / ``get_publisher_count`` count the paired local endpoints as
well, as DDS did. Two things differ. The message object is shared: the publisher's and
every local subscriber's, so a node must not change a message after publishing it or
change one it received (none here does; DDS gave each subscriber a copy). The one case
that can be seen, a publisher refilling and publishing the same object again, is caught:
a warning (once per publisher), the counter ``reused``, the earlier publication still
queued left out and a copy handed over. And a service
or action client of one node cannot reach a server of another node in the same process
(DDS ignores it too; none of the vehicle nodes calls another); ``UAM_LOCAL_DELIVERY=0``
turns all of this off (DDS carries everything, as before).

Counters (``LocalDelivery.counts``): messages published, handed over locally, written to
DDS, left out (a keep-last reader's depth, a refilled object), objects published again,
DDS samples handed from a shared reader to the other subscriptions (``carried``).
"""

from collections import deque
import copy
import inspect
import os
import time
from typing import Any, Callable, Deque, Dict, List, Optional, Tuple
import uuid

import rclpy.logging
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription

from . import dds_profile

ENABLE_ENV = 'UAM_LOCAL_DELIVERY'
SHARE_ENV = 'UAM_SHARED_READERS'
SHARED_SUFFIX = '/_uam_shared'     # <topic>/_uam_shared: a subscription sharing a reader
PROFILE_ENVS = dds_profile.PROFILE_ENVS
PROFILE = dds_profile.ONBOARD
PROBE_TOPIC = '/_uam_local_delivery_probe'
LOCAL_BUDGET_S = 0.0005     # the longest run of local callbacks between two executor events


def enabled() -> bool:
    """Return False when ``UAM_LOCAL_DELIVERY`` is ``0`` (or ``false``, ``off``)."""
    return _env_on(ENABLE_ENV)


def shared_readers_enabled() -> bool:
    """Return False when ``UAM_SHARED_READERS`` is ``0``: every subscription its own reader."""
    return _env_on(SHARE_ENV)


def _env_on(name: str) -> bool:
    return os.environ.get(name, '1').strip().lower() not in ('0', 'false', 'off', 'no')


def prepare_participant() -> str:
    """Point Fast DDS at ``onboard_fastdds.xml`` unless the user has a profile file; say what.

    Call before the process creates its first node (Fast DDS reads the profiles once, when
    the first participant is made). The project's own ``fastdds.xml``, inherited from a
    parent process, is replaced (it has the same transports, without the property).
    With local delivery off the project's profile is kept: its transports are not about
    local delivery (``uam_common.ros.dds_profile``). Returns one line for the log.
    """
    if not enabled():
        return (f'local delivery off ({ENABLE_ENV}=0): DDS carries every message; '
                + dds_profile.prepare())
    theirs = dds_profile.users_profile()
    if theirs is not None:
        return (f"{theirs[0]}={theirs[1]} is the user's: local delivery only if it "
                'sets fastdds.ignore_local_endpoints')
    note = dds_profile.prepare(PROFILE, replace_ours=True)    # under LOCALHOST: its twin
    if os.environ.get(PROFILE_ENVS[0]) not in (str(PROFILE),
                                               str(dds_profile.ONBOARD_LOCALHOST)):
        return f'{note}: DDS carries every message'
    return note


def dds_delivers_locally(node: Node) -> bool:
    """Return True when the participant of ``node`` matches its own readers and writers.

    A publisher and a subscription of ``node`` on a hidden topic of its own (a random
    suffix: another process's probe, e.g. a second vehicle's starting at the same moment,
    must not be counted): Fast DDS pairs endpoints of one participant while it creates
    them, so the count is known at once.
    """
    from std_msgs.msg import Empty
    topic = f'{PROBE_TOPIC}_{uuid.uuid4().hex}'
    pub = node.create_publisher(Empty, topic, 1)
    sub = node.create_subscription(Empty, topic, lambda _msg: None, 1)
    try:
        return pub.get_subscription_count() > 0 or sub.get_publisher_count() > 0
    finally:
        node.destroy_subscription(sub)
        node.destroy_publisher(pub)


def _reliable(qos: QoSProfile) -> Optional[bool]:
    """Return True / False for RELIABLE / BEST_EFFORT, None for BEST_AVAILABLE (a reader's)."""
    if qos.reliability == ReliabilityPolicy.BEST_EFFORT:
        return False
    if qos.reliability == ReliabilityPolicy.BEST_AVAILABLE:
        return None
    return True                 # RELIABLE, or the rmw's default (reliable)


def _transient(qos: QoSProfile) -> Optional[bool]:
    """Return True / False for TRANSIENT_LOCAL / VOLATILE, None for BEST_AVAILABLE."""
    if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        return True
    if qos.durability == DurabilityPolicy.BEST_AVAILABLE:
        return None
    return False                # VOLATILE, or the rmw's default (volatile)


def qos_match(writer: QoSProfile, reader: QoSProfile) -> bool:
    """Return True when DDS would pair ``writer`` with ``reader`` (reliability, durability)."""
    if _reliable(reader) and _reliable(writer) is False:
        return False
    return not (_transient(reader) and _transient(writer) is False)


def _depth(qos: QoSProfile) -> Optional[int]:
    """Return the keep-last depth (None: keep all)."""
    if qos.history == HistoryPolicy.KEEP_ALL:
        return None
    return max(1, int(qos.depth))


class _Reader:
    """One subscription of the process: its queue of messages handed over to it."""

    def __init__(self, sub: Subscription, node: Optional[Node] = None,
                 shareable: bool = False) -> None:
        self.sub = sub
        self.node = node
        self.key = (sub.topic_name, sub.msg_type)
        self.qos = sub.qos_profile
        self.pending: Deque[Any] = deque(maxlen=_depth(sub.qos_profile))
        self.writers = 0
        self.alive = True
        self.shareable = shareable
        self.group: Optional['_Group'] = None

    def deliver(self, msg: Any) -> None:
        sub = self.sub
        if sub.raw:
            msg = msg if isinstance(msg, bytes) else serialize_message(msg)
        elif isinstance(msg, bytes):
            msg = deserialize_message(msg, sub.msg_type)
        if sub._callback_type is Subscription.CallbackType.WithMessageInfo:
            sub.callback(msg, {})
        else:
            sub.callback(msg)


class _SharedSubscription(Subscription):
    """A subscription whose DDS samples come from another's reader (its own is hidden).

    Its rclpy handle is a reader on ``<topic>/_uam_shared``, a hidden topic nobody writes
    (under the topic's own namespace, the same name in every run): the object stays an
    ordinary subscription of its node (``destroy_subscription``, the executor,
    ``callback_cpu``), and ``topic_name`` says the topic it listens to.
    """

    _uam_topic_name = ''

    @property
    def topic_name(self) -> str:
        return self._uam_topic_name


class _Group:
    """The subscriptions of the process that share one DDS reader (same topic, type, QoS).

    ``carrier`` is the member whose own subscription holds the reader, or None once it was
    destroyed: then ``relay``, a subscription of the bus on the node of the first member,
    holds it.
    """

    def __init__(self, carrier: _Reader) -> None:
        self.members: List[_Reader] = [carrier]
        self.carrier: Optional[_Reader] = carrier
        self.relay: Optional[Subscription] = None
        self.relay_node: Optional[Node] = None

    def reader(self) -> Optional[Subscription]:
        """Return the subscription that holds the DDS reader."""
        return self.carrier.sub if self.carrier is not None else self.relay

    def dds_count(self) -> int:
        """Return the publishers of other processes matched by the reader."""
        sub = self.reader()
        return Subscription.get_publisher_count(sub) if sub is not None else 0


def _callback_takes_info(callback: Callable[..., Any]) -> bool:
    """Return True unless ``callback`` can be called with the message alone (as rclpy asks)."""
    try:
        inspect.signature(callback).bind(object())
        return False
    except (TypeError, ValueError):
        return True


def _shareable(args: Dict[str, Any]) -> Optional[QoSProfile]:
    """Return the QoS of a subscription that may share a reader, else None.

    ``args``: the arguments of ``Node.create_subscription``. Raw subscriptions, callbacks
    that take the message info, event callbacks, QoS overrides and latched readers
    (TRANSIENT_LOCAL, or BEST_AVAILABLE) keep a reader of their own.
    """
    if args.get('raw') or args.get('event_callbacks') is not None or \
            args.get('qos_overriding_options') is not None:
        return None
    qos = args.get('qos_profile')
    if isinstance(qos, int) and not isinstance(qos, bool) and qos >= 0:
        qos = QoSProfile(depth=qos)
    if not isinstance(qos, QoSProfile) or _transient(qos) is not False:
        return None
    callback = args.get('callback')
    if not callable(callback) or _callback_takes_info(callback):
        return None
    return qos


class _Writer:
    """One publisher of the process: its paired readers and, if latched, its history."""

    def __init__(self, pub: Any) -> None:
        self.pub = pub
        self.key = (pub.topic_name, pub.msg_type)
        self.qos = pub.qos_profile
        self.readers: List[_Reader] = []
        latched = _transient(pub.qos_profile) is True
        self.history: Optional[Deque[Any]] = (deque(maxlen=_depth(pub.qos_profile))
                                              if latched else None)
        self.last: Any = None          # the last object published (a refill is caught)
        self.warned = False


class LocalDelivery:
    """Hand the messages of this process's publishers to its subscriptions (module docstring).

    ``LocalDelivery.active``: the installed one of the process, or None (what
    ``uam_common.ros.polled`` pairs its readers through).
    """

    active: Optional['LocalDelivery'] = None

    def __init__(self, share_readers: Optional[bool] = None) -> None:
        self.share_readers = shared_readers_enabled() if share_readers is None else \
            bool(share_readers)
        self._writers: Dict[Tuple[str, Any], List[_Writer]] = {}
        self._readers: Dict[Tuple[str, Any], List[_Reader]] = {}
        self._by_sub: Dict[int, _Reader] = {}
        self._by_pub: Dict[int, _Writer] = {}
        self._ready: Deque[_Reader] = deque()
        self._saved: Dict[str, Callable[..., Any]] = {}
        self._relays: Dict[int, _Group] = {}
        self._delivering = False       # a local delivery runs (not an executor event)
        self.counts = {'published': 0, 'local': 0, 'dds': 0, 'left_out': 0, 'reused': 0,
                       'carried': 0}

    # ----------------------------------------------------------- install
    def install(self) -> None:
        """Wrap ``Node``'s create/destroy of publishers and subscriptions (until uninstall)."""
        if self._saved:
            return
        bus = self
        self._saved = {name: getattr(Node, name) for name in (
            'create_publisher', 'create_subscription', 'destroy_publisher',
            'destroy_subscription')}
        saved = self._saved

        def create_publisher(node, *args, **kwargs):
            pub = saved['create_publisher'](node, *args, **kwargs)
            bus.add_publisher(pub)
            return pub

        signature = inspect.signature(saved['create_subscription'])

        def create_subscription(node, *args, **kwargs):
            try:
                call = signature.bind(node, *args, **kwargs).arguments
            except TypeError:
                call = None             # rclpy's own call says what is wrong
            if call is not None and bus.share_readers:
                sub = bus.subscribe_shared(node, call)
                if sub is not None:
                    return sub
            sub = saved['create_subscription'](node, *args, **kwargs)
            bus.add_subscription(sub, node, call is not None and _shareable(call) is not None)
            return sub

        def destroy_publisher(node, publisher):
            bus.remove_publisher(publisher)
            return saved['destroy_publisher'](node, publisher)

        def destroy_subscription(node, subscription):
            bus.remove_subscription(subscription)
            return saved['destroy_subscription'](node, subscription)

        Node.create_publisher = create_publisher
        Node.create_subscription = create_subscription
        Node.destroy_publisher = destroy_publisher
        Node.destroy_subscription = destroy_subscription
        LocalDelivery.active = self

    def uninstall(self) -> None:
        """Give ``Node`` its own methods back."""
        for name, fn in self._saved.items():
            setattr(Node, name, fn)
        self._saved = {}
        if LocalDelivery.active is self:
            LocalDelivery.active = None

    # ---------------------------------------------------------- registry
    def add_publisher(self, pub: Any) -> None:
        """Pair ``pub`` with the matching subscriptions and make its ``publish`` local-aware."""
        writer = _Writer(pub)
        self._writers.setdefault(writer.key, []).append(writer)
        self._by_pub[id(pub)] = writer
        for reader in self._readers.get(writer.key, ()):
            if reader.alive and qos_match(writer.qos, reader.qos):
                writer.readers.append(reader)
                reader.writers += 1
        dds_publish = pub.publish
        dds_count = pub.get_subscription_count
        msg_type = pub.msg_type
        counts = self.counts
        ready = self._ready
        latched = writer.history is not None

        def publish(msg: Any) -> None:
            if not isinstance(msg, (msg_type, bytes)):
                raise TypeError(f'Expected {msg_type}, got {type(msg)}')
            counts['published'] += 1
            if msg is writer.last and writer.readers:
                msg = self._reused(writer, msg)
            else:
                writer.last = msg
            for reader in writer.readers:
                if reader.pending.maxlen is not None and len(reader.pending) == \
                        reader.pending.maxlen:
                    counts['left_out'] += 1
                reader.pending.append(msg)
                ready.append(reader)
            counts['local'] += len(writer.readers)
            if writer.history is not None:
                writer.history.append(msg)
            if latched or dds_count() > 0:
                counts['dds'] += 1
                dds_publish(msg)

        pub.publish = publish
        pub.get_subscription_count = lambda: dds_count() + len(writer.readers)

    def _reused(self, writer: '_Writer', msg: Any) -> Any:
        """Return a copy of a message object published again (refilled) by ``writer``.

        Its earlier publication still waiting for a reader now holds the new contents: it
        is left out (that reader gets the new contents once, as a keep-last 1 reader
        would), and the reader gets a copy, which later refills cannot change.
        """
        self.counts['reused'] += 1
        if not writer.warned:
            writer.warned = True
            self._logger().warning(
                f'{writer.key[0]}: the same message object published again (refilled); '
                'its local subscribers get a copy of each (publish a new message instead: '
                'docs/onboard.md, messages inside the process)')
        for reader in writer.readers:
            kept = [m for m in reader.pending if m is not msg]
            if len(kept) != len(reader.pending):
                self.counts['left_out'] += len(reader.pending) - len(kept)
                reader.pending.clear()
                reader.pending.extend(kept)
        return copy.deepcopy(msg)

    @staticmethod
    def _logger():
        return rclpy.logging.get_logger('local_delivery')

    def add_subscription(self, sub: Subscription, node: Optional[Node] = None,
                         shareable: bool = False) -> _Reader:
        """Pair ``sub`` with the matching publishers; a latched one's history is queued.

        ``shareable``: a later subscription of the process on the same topic with the same
        type and QoS may take its DDS samples from this one's reader (``subscribe_shared``).
        """
        reader = _Reader(sub, node, shareable)
        self._readers.setdefault(reader.key, []).append(reader)
        self._by_sub[id(sub)] = reader
        for writer in self._writers.get(reader.key, ()):
            if qos_match(writer.qos, reader.qos):
                writer.readers.append(reader)
                reader.writers += 1
                if writer.history is not None and _transient(reader.qos):
                    for msg in writer.history:
                        reader.pending.append(msg)
                        self._ready.append(reader)
        dds_count = sub.get_publisher_count
        sub.get_publisher_count = lambda: dds_count() + reader.writers
        return reader

    # ---------------------------------------------------- shared readers
    def subscribe_shared(self, node: Node, call: Dict[str, Any]) -> Optional[Subscription]:
        """Create a subscription that takes its DDS samples from an earlier one's reader.

        ``call``: the arguments of ``Node.create_subscription``. Returns None (the caller
        creates an ordinary subscription) unless the subscription is shareable and one of
        the process on the same resolved topic, type and exactly equal QoS exists. Then
        the new one's own reader is on a hidden topic nobody writes (``_SharedSubscription``),
        the earlier one becomes the carrier of their group (``_carry``), and its messages
        reach the new one through the local queue.
        """
        qos = _shareable(call)
        if qos is None:
            return None
        key = (node.resolve_topic_name(call['topic']), call['msg_type'])
        peer = next((r for r in self._readers.get(key, ())
                     if r.alive and r.shareable and r.qos == qos), None)
        if peer is None:
            return None
        hidden = key[0] + SHARED_SUFFIX
        sub = self._saved['create_subscription'](
            node, call['msg_type'], hidden, call['callback'], qos,
            callback_group=call.get('callback_group'))
        sub.__class__ = _SharedSubscription
        sub._uam_topic_name = key[0]
        sub.topic = call['topic']
        reader = self.add_subscription(sub, node, True)
        group = peer.group if peer.group is not None else self._carry(peer)
        group.members.append(reader)
        reader.group = group
        sub.get_publisher_count = lambda: group.dds_count() + reader.writers
        return sub

    def _carry(self, carrier: _Reader) -> _Group:
        """Make ``carrier`` hand each DDS sample its callback takes to the rest of its group.

        Its callback is wrapped: called by the executor (a DDS sample), the message is
        queued for the other members first (their depth, oldest first, as any local
        delivery); called by a local delivery (a publisher of the process), it is not: that
        message was queued for every member already.
        """
        group = _Group(carrier)
        carrier.group = group
        own = carrier.sub.callback

        def carry(msg: Any) -> None:
            if not self._delivering:
                self._fan_out(group, msg, carrier)
            own(msg)

        carrier.sub.callback = carry
        return group

    def _fan_out(self, group: _Group, msg: Any, skip: Optional[_Reader]) -> None:
        """Queue a DDS sample for every member of ``group`` but ``skip``."""
        counts = self.counts
        for reader in group.members:
            if reader is skip:
                continue
            if reader.pending.maxlen is not None and len(reader.pending) == \
                    reader.pending.maxlen:
                counts['left_out'] += 1
            reader.pending.append(msg)
            self._ready.append(reader)
            counts['carried'] += 1

    def _rehome(self, group: _Group) -> None:
        """Keep a group without its carrier fed: its relay on the first member's node.

        With no member left the relay goes. A reader made anew matches the writers of other
        processes afresh (discovery): a sample they write meanwhile may be missed, as by any
        new subscription.
        """
        node = group.members[0].node if group.members else None
        if group.relay is not None and group.relay_node is node:
            return
        if group.relay is not None:
            relay, group.relay = group.relay, None
            self._relays.pop(id(relay), None)
            self._saved['destroy_subscription'](group.relay_node, relay)
        group.relay_node = node
        if node is None:
            return
        first = group.members[0]
        relay = self._saved['create_subscription'](
            node, first.key[1], first.key[0], lambda msg: self._fan_out(group, msg, None),
            first.qos)
        group.relay = relay
        self._relays[id(relay)] = group

    def shared(self) -> List[Tuple[str, int]]:
        """Return ``(topic, subscriptions)`` of every topic whose subscriptions share a reader."""
        groups = {id(r.group): r.group for readers in self._readers.values()
                  for r in readers if r.group is not None}
        return sorted((g.members[0].key[0], len(g.members)) for g in groups.values()
                      if g.members)

    def remove_publisher(self, pub: Any) -> None:
        """Unpair ``pub`` (its node destroys it)."""
        writer = self._by_pub.pop(id(pub), None)
        if writer is None:
            return
        self._writers[writer.key].remove(writer)
        for reader in writer.readers:
            reader.writers -= 1
        writer.readers = []

    def remove_subscription(self, sub: Subscription) -> None:
        """Unpair ``sub``: nothing more is handed to it."""
        reader = self._by_sub.pop(id(sub), None)
        if reader is None:
            group = self._relays.pop(id(sub), None)
            if group is not None:             # the relay itself: made anew if still needed
                group.relay = None
                group.relay_node = None
                if group.carrier is None:
                    self._rehome(group)
            return
        reader.alive = False
        reader.pending.clear()
        self._readers[reader.key].remove(reader)
        for writer in self._writers.get(reader.key, ()):
            if reader in writer.readers:
                writer.readers.remove(reader)
        group = reader.group
        if group is not None:
            group.members.remove(reader)
            if group.carrier is reader:
                group.carrier = None
            if group.carrier is None:
                self._rehome(group)

    def pairs(self) -> List[Tuple[str, int, int]]:
        """Return ``(topic, writers, readers)`` of every topic with a local pair."""
        out = []
        for key, writers in sorted(self._writers.items(), key=lambda kv: kv[0][0]):
            readers = {id(r) for w in writers for r in w.readers}
            if readers:
                out.append((key[0], len(writers), len(readers)))
        return out

    # ------------------------------------------------------------- drain
    @property
    def pending(self) -> bool:
        """Return True while a message waits for its subscription's callback."""
        return bool(self._ready)

    def drain_one(self) -> bool:
        """Run the callback of the oldest queued message; return False when none waited."""
        ready = self._ready
        while ready:
            reader = ready.popleft()
            if reader.pending and reader.alive:   # else left out by its depth, or destroyed
                self._delivering = True
                try:
                    reader.deliver(reader.pending.popleft())
                finally:
                    self._delivering = False
                return True
        return False

    def drain_for(self, budget_s: float) -> int:
        """Run queued callbacks, oldest first, until none waits or ``budget_s`` has passed.

        At least one runs when one waits; the budget is checked between callbacks, so a
        timer or a DDS message waits at most the budget and one callback. Returns how many
        ran.
        """
        end = time.perf_counter() + budget_s
        ran = 0
        while self.drain_one():
            ran += 1
            if time.perf_counter() >= end:
                break
        return ran

    def drain(self) -> int:
        """Run the callbacks of every message queued so far (and of those they publish).

        Returns:
            how many callbacks ran. A callback's exception propagates, as out of the
            executor's ``spin_once``.
        """
        ran = 0
        while self.drain_one():
            ran += 1
        return ran
