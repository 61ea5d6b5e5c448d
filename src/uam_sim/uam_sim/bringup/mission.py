"""``MissionClient``: drive a running UAM graph from a script (the verbs of a mission).

Modelled on nav2_simple_commander's ``BasicNavigator``: a class with verbs that owns its
own rclpy node, context and executor, so a user's script needs no ROS plumbing::

    from uam_common.modes import Mode
    from uam_sim.bringup import MissionClient

    client = MissionClient()                 # ROS_DOMAIN_ID from the environment
    # a vehicle under a namespace (uam-graph --namespace uav1, vehicle.launch.py
    # namespace:=uav1): MissionClient(namespace='uav1')
    try:
        client.wait_until_ready(mavlink=True)
        client.arm()
        client.offboard()
        client.start()
        client.wait_for_mode(Mode.DONE, timeout_s=120.0)
    finally:
        client.close()

Every verb waits (spinning the client's own executor, never a ROS callback, never a fixed
sleep) and raises ``MissionError`` with the reason when the graph refuses or does not
answer in time; a timeout names what was still missing.

Readiness: every node reports on ``diagnostics`` (``/diagnostics`` at the root;
diagnostic_msgs/DiagnosticArray, 1 Hz) whether it is ready, the key ``ready`` = ``yes``
or ``no: <the missing pieces>`` (``uam_common.diagnostics.READINESS``: inputs fresh,
first output produced).
``wait_until_ready`` waits until every node of ``nodes`` says ``yes``; ``start`` asks
``controller/start`` again after a ``not ready: ...`` refusal only once the controller's
status says ready again.

Services and topics used (relative names): ``fcu/arm``, ``fcu/offboard`` (std_srvs/SetBool;
the bridge answers ``requested ...`` at once and reports the COMMAND_ACK as ``command`` in
``fcu/state``, where ``arm``/``offboard`` wait for it), ``controller/start``,
``controller/abort`` (std_srvs/Trigger), ``controller/teach`` (std_srvs/SetBool), and the
latched ``controller/mode`` and ``fcu/state`` (std_msgs/String), and ``diagnostics``. With
``namespace`` the client's node lives in it, so every one of them resolves under it
(``/uav1/fcu/arm``, ``/uav1/diagnostics``): one client per vehicle of a domain.
"""

import json
import time
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger
from uam_bag.recorder import NODE_NAME as RECORDER
from uam_common.nodes import NODE_REGISTRY
from uam_common.ros import dds_profile
from uam_common.ros.node import make_executor
from uam_common.ros.qos import DIAGNOSTICS_TOPIC, LATCHED, TOPIC_QOS

DEFAULT_TIMEOUT_S = 30.0
# The vehicle-side nodes whose readiness wait_until_ready waits for (with ``mavlink``, i.e.
# through an autopilot bridge, also the bridge: whichever of the registry's bridges is up,
# so the same call serves the mavlink, px4 and mavros stacks); a graph with the simulator
# adds ``sim``.
VEHICLE_NODES = tuple(e.name for e in NODE_REGISTRY if e.vehicle and not e.stack)
BRIDGE_NODES = tuple(e.name for e in NODE_REGISTRY if e.stack)
CONTROLLER_NODE = 'hybrid_controller'


class MissionError(RuntimeError):
    """A mission step was refused or timed out; the message says which and why."""


class MissionClient:
    """Verbs for a running graph, on a private rclpy context (see the module docstring).

    Args:
        domain_id: the ROS domain of the graph (None: ``ROS_DOMAIN_ID``).
        node_name: the name of the client's node.
        alive: called while waiting; a False return aborts the wait (``MissionError``),
            e.g. when the supervisor saw a node die.
        namespace: the vehicle's namespace (``uav1`` or ``/uav1``; '' or None: the root).
    """

    def __init__(self, domain_id: Optional[int] = None, node_name: str = 'mission_client',
                 alive: Optional[Callable[[], bool]] = None,
                 namespace: Optional[str] = None) -> None:
        dds_profile.prepare()     # before this process's first participant, if it is that
        self.context = rclpy.Context()
        kwargs = {} if domain_id is None else {'domain_id': int(domain_id)}
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO,
                   **kwargs)
        self.namespace = '/' + (namespace or '').strip('/')
        self.node = rclpy.create_node(node_name, namespace=self.namespace,
                                      context=self.context)
        self.executor = make_executor(context=self.context)   # the nodes' (UAM_EXECUTOR)
        self.executor.add_node(self.node)
        self._alive = alive or (lambda: True)
        self.t0 = time.monotonic()
        self.modes: List[Tuple[float, str]] = []     # (time since start, controller/mode)
        self.mode_entries: Dict[str, float] = {}     # first entry of each mode name
        self.mode_since = 0.0
        self.fcu: Dict[str, object] = {}
        # node name -> (client time of its last status, its ``ready`` value)
        self.readiness: Dict[str, Tuple[float, str]] = {}
        self.on_mode_text: Optional[Callable[[float, str], None]] = None
        self.node.create_subscription(String, 'controller/mode', self._on_mode, LATCHED)
        self.node.create_subscription(String, 'fcu/state', self._on_fcu, LATCHED)
        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics,
                                      TOPIC_QOS[DIAGNOSTICS_TOPIC])
        self._arm = self.node.create_client(SetBool, 'fcu/arm')
        self._offboard = self.node.create_client(SetBool, 'fcu/offboard')
        self._start = self.node.create_client(Trigger, 'controller/start')
        self._abort = self.node.create_client(Trigger, 'controller/abort')
        self._teach = self.node.create_client(SetBool, 'controller/teach')

    # ------------------------------------------------------------------ state
    def now(self) -> float:
        """Return the client's time, s since it started (the times of ``modes``)."""
        return time.monotonic() - self.t0

    @property
    def mode(self) -> str:
        """Return the controller's current mode name ('' before the first message)."""
        return self.modes[-1][1].split(':', 1)[0].strip() if self.modes else ''

    def _on_mode(self, msg: String) -> None:
        if self.modes and self.modes[-1][1] == msg.data:
            return
        t = self.now()
        self.modes.append((t, msg.data))
        self.mode_entries.setdefault(self.mode, t)
        self.mode_since = t
        if self.on_mode_text is not None:
            self.on_mode_text(t, msg.data)

    def _on_fcu(self, msg: String) -> None:
        try:
            state = json.loads(msg.data)
        except ValueError:
            state = {}
        self.fcu = state if isinstance(state, dict) else {}

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        t = self.now()
        for status in msg.status:
            ready = next((kv.value for kv in status.values if kv.key == 'ready'), None)
            if ready is not None:
                self.readiness[status.name.lstrip('/')] = (t, ready)

    def is_ready(self, node: str, since: float = -1.0) -> bool:
        """Return True when ``node``'s last status (received after ``since``) says ready."""
        t, ready = self.readiness.get(node, (None, ''))
        return t is not None and t > since and ready == 'yes'

    def not_ready(self, nodes: Sequence[str]) -> List[str]:
        """Return ``node: what it misses`` for each node of ``nodes`` that is not ready."""
        out = []
        for node in nodes:
            if node not in self.readiness:
                out.append(f'{node}: no /diagnostics status yet (not running, or still '
                           'starting)')
            elif not self.is_ready(node):
                text = self.readiness[node][1]
                out.append(f'{node}: {text[4:] if text.startswith("no: ") else text}')
        return out

    # ------------------------------------------------------------------ waiting
    def spin(self, seconds: float) -> None:
        """Process callbacks for about ``seconds``."""
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def wait_for(self, what: str, cond: Callable[[], bool],
                 timeout_s: float = DEFAULT_TIMEOUT_S,
                 detail: Optional[Callable[[], str]] = None) -> None:
        """Spin until ``cond()``; raise ``MissionError`` naming ``what`` on timeout.

        ``detail`` (optional) says what is still missing; its text ends the message.
        """
        end = time.monotonic() + timeout_s
        while not cond():
            if not self._alive():
                raise MissionError(f'stopped while waiting for {what}')
            if time.monotonic() > end:
                more = detail() if detail is not None else ''
                raise MissionError(f'timed out after {timeout_s:.0f} s waiting for {what}'
                                   + (f': {more}' if more else ''))
            self.executor.spin_once(timeout_sec=0.05)

    def _call(self, client, request, what: str, timeout_s: float):
        self.wait_for(f'the {what} service', client.service_is_ready, timeout_s)
        future = client.call_async(request)
        self.wait_for(f'the answer of {what}', future.done, timeout_s)
        return future.result()

    # ------------------------------------------------------------------ verbs
    def wait_until_ready(self, mavlink: bool = True,
                         timeout_s: float = DEFAULT_TIMEOUT_S,
                         nodes: Optional[Sequence[str]] = None) -> None:
        """Wait until the graph is ready to fly: services, mode and every node's readiness.

        It first waits until every node of ``nodes`` (default: ``VEHICLE_NODES`` and, with
        ``mavlink``, the bridge of whichever stack runs: one of ``BRIDGE_NODES``) is up
        (its first ``/diagnostics`` status: the process has started and built its node);
        with ``mavlink`` then for ``fcu/arm``, ``fcu/offboard`` and the autopilot link
        (``fcu/state`` ``link_alive``); then for ``controller/start`` and
        ``controller/mode``; then until every node says ``ready: yes``. Each wait has
        ``timeout_s``; a timeout names the nodes not up or not ready and what each misses
        (``image_moments: waiting for imu``).
        """
        bridges = BRIDGE_NODES if nodes is None and mavlink else ()

        def not_up() -> List[str]:
            missing = [n for n in (VEHICLE_NODES if nodes is None else nodes)
                       if n not in self.readiness]
            if bridges and not any(b in self.readiness for b in bridges):
                missing.append(' | '.join(bridges))
            return missing
        self.wait_for('every node to come up (its first /diagnostics status)',
                      lambda: not not_up(), timeout_s,
                      lambda: 'still starting: ' + ', '.join(not_up()))
        if nodes is None:
            nodes = VEHICLE_NODES + tuple(b for b in bridges if b in self.readiness)
        if mavlink:
            self.wait_for('fcu/arm and fcu/offboard', lambda: self._arm.service_is_ready()
                          and self._offboard.service_is_ready(), timeout_s)
            self.wait_for('the autopilot link (fcu/state link_alive)',
                          lambda: bool(self.fcu.get('link_alive')), timeout_s)
        self.wait_for('controller/start', self._start.service_is_ready, timeout_s)
        self.wait_for('controller/mode', lambda: bool(self.modes), timeout_s)
        self.wait_for('every node to be ready', lambda: not self.not_ready(nodes), timeout_s,
                      lambda: '; '.join(self.not_ready(nodes)))

    def wait_for_recorder(self, topic: Optional[str] = 'controller/mode',
                          timeout_s: float = DEFAULT_TIMEOUT_S) -> str:
        """Wait until the vehicle's ``uam-bag record`` (node ``bag_recorder``) reads ``topic``.

        Before the flight, so that the bag has it from the start and the recorder's
        participant and readers have joined before the vehicle flies (each one joining is
        discovery work for every process of the vehicle). ``topic`` None: until the node
        is in the graph (a recorder of topics that may never be published). Returns what
        was seen (``reads /ns/topic`` or ``is up``).
        """
        if topic is None:
            def present() -> bool:
                return (RECORDER, self.namespace) in self.node.get_node_names_and_namespaces()
            self.wait_for(f'the recorder (node {RECORDER})', present, timeout_s)
            return 'is up'
        name = self.namespace.rstrip('/') + '/' + topic.strip('/')

        def reading() -> bool:
            return any(i.node_name == RECORDER and i.node_namespace == self.namespace
                       for i in self.node.get_subscriptions_info_by_topic(name))
        self.wait_for(f'the recorder ({RECORDER} reading {name})', reading, timeout_s)
        return f'reads {name}'

    def _fcu_exchange(self, client, what: str, value: bool, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        answer = self._call(client, SetBool.Request(data=value), what, timeout_s)
        while (not answer.success and answer.message.startswith('not ready')
               and time.monotonic() < deadline):
            # the bridge is still reading the autopilot's offboard-loss time: ask again
            # once fcu/state shows the read has ended
            self.wait_for(f'{what} ({answer.message})', self._offboard_loss_read,
                          max(0.0, deadline - time.monotonic()))
            answer = self._call(client, SetBool.Request(data=value), what, timeout_s)
        if not answer.success:
            raise MissionError(f'{what} refused: {answer.message}')
        label = answer.message[len('requested '):] if answer.message.startswith(
            'requested ') else ''

        def finished() -> bool:
            cmd = self.fcu.get('command')
            return (isinstance(cmd, dict) and cmd.get('label') == label
                    and cmd.get('state') != 'pending')
        self.wait_for(f'the COMMAND_ACK of {what}', finished, timeout_s)
        cmd = self.fcu['command']
        if cmd.get('state') != 'accepted':
            raise MissionError(f'{what} failed: {cmd.get("result")}')
        return str(cmd.get('result', ''))

    def _offboard_loss_read(self) -> bool:
        loss = self.fcu.get('offboard_loss')
        return not isinstance(loss, dict) or loss.get('state') != 'reading'

    def arm(self, timeout_s: float = DEFAULT_TIMEOUT_S) -> str:
        """Arm through the bridge; return the autopilot's result once it ACKed."""
        return self._fcu_exchange(self._arm, 'fcu/arm', True, timeout_s)

    def disarm(self, timeout_s: float = DEFAULT_TIMEOUT_S) -> str:
        """Disarm through the bridge; return the autopilot's result once it ACKed."""
        return self._fcu_exchange(self._arm, 'fcu/arm', False, timeout_s)

    def offboard(self, enable: bool = True, timeout_s: float = DEFAULT_TIMEOUT_S) -> str:
        """Give the offboard intent (``enable`` False: withdraw it); return the result.

        The autopilot's own hold flies the vehicle until the controller commands; then the
        bridge switches to offboard by itself (docs/bridge.md, "Who flies"). A ``not ready``
        refusal (the bridge still reading the autopilot's offboard-loss time) is asked again
        once ``fcu/state`` shows the read ended; any other refusal (that time above the
        bridge's ``max_offboard_loss_s``: docs/safety.md rule 16) raises ``MissionError``.
        """
        return self._fcu_exchange(self._offboard, 'fcu/offboard', enable, timeout_s)

    def start(self, timeout_s: float = DEFAULT_TIMEOUT_S) -> str:
        """Start the mission (``controller/start``); return its message.

        The controller refuses to start until the image pipeline is live (``not ready:
        <the missing pieces>``: fresh image_moments with their rate, imu, contact_wrench).
        After such a refusal it is asked again once a newer ``/diagnostics`` status of
        ``hybrid_controller`` says ready, for at most ``timeout_s`` in all; the error then
        carries the controller's last answer.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            answer = self._call(self._start, Trigger.Request(), 'controller/start', timeout_s)
            if answer.success:
                return answer.message
            if not answer.message.startswith('not ready'):
                raise MissionError(f'controller/start refused: {answer.message}')
            refused, text = self.now(), answer.message
            try:
                self.wait_for('hybrid_controller to be ready',
                              lambda: self.is_ready(CONTROLLER_NODE, since=refused),
                              max(0.0, deadline - time.monotonic()))
            except MissionError:
                raise MissionError(f'controller/start refused for {timeout_s:.0f} s: '
                                   f'{text}') from None

    def abort(self, timeout_s: float = DEFAULT_TIMEOUT_S) -> str:
        """Abort the mission (``controller/abort``); return its message."""
        answer = self._call(self._abort, Trigger.Request(), 'controller/abort', timeout_s)
        if not answer.success:
            raise MissionError(f'controller/abort refused: {answer.message}')
        return answer.message

    def teach(self, enable: bool = True, timeout_s: float = DEFAULT_TIMEOUT_S) -> str:
        """Begin (or, ``enable`` False, end) a teach run (``controller/teach``)."""
        answer = self._call(self._teach, SetBool.Request(data=enable), 'controller/teach',
                            timeout_s)
        if not answer.success:
            raise MissionError(f'controller/teach refused: {answer.message}')
        return answer.message

    def wait_for_mode(self, mode: str, timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        """Wait until ``controller/mode`` names ``mode`` (a ``Mode``, or its text)."""
        self.wait_for(f'controller/mode {mode}', lambda: self.mode == mode, timeout_s)

    def close(self) -> None:
        """Destroy the node and shut the private context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
