"""``MissionClient``: drive a running UAM graph from a script (the verbs of a mission).

Modelled on nav2_simple_commander's ``BasicNavigator``: a class with verbs that owns its
own rclpy node, context and executor, so a user's script needs no ROS plumbing::

    from uam_sim.bringup import MissionClient

    client = MissionClient()                 # ROS_DOMAIN_ID from the environment
    try:
        client.wait_until_ready(mavlink=True)
        client.arm()
        client.offboard()
        client.start()
        client.wait_for_mode('DONE', timeout_s=120.0)
    finally:
        client.close()

Every verb waits (spinning the client's own executor, never a ROS callback) and raises
``MissionError`` with the reason when the graph refuses or does not answer in time.

Services and topics used (relative names): ``fcu/arm``, ``fcu/offboard`` (std_srvs/SetBool;
the bridge answers ``requested ...`` at once and reports the COMMAND_ACK as ``command`` in
``fcu/state``, where ``arm``/``offboard`` wait for it), ``controller/start``,
``controller/abort`` (std_srvs/Trigger), ``controller/teach`` (std_srvs/SetBool), and the
latched ``controller/mode`` and ``fcu/state`` (std_msgs/String).
"""

import json
import time
from typing import Callable, Dict, List, Optional, Tuple

import rclpy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger
from uam_common.ros.node import make_executor
from uam_common.ros.qos import LATCHED

DEFAULT_TIMEOUT_S = 30.0


class MissionError(RuntimeError):
    """A mission step was refused or timed out; the message says which and why."""


class MissionClient:
    """Verbs for a running graph, on a private rclpy context (see the module docstring).

    Args:
        domain_id: the ROS domain of the graph (None: ``ROS_DOMAIN_ID``).
        node_name: the name of the client's node.
        alive: called while waiting; a False return aborts the wait (``MissionError``),
            e.g. when the supervisor saw a node die.
    """

    def __init__(self, domain_id: Optional[int] = None, node_name: str = 'mission_client',
                 alive: Optional[Callable[[], bool]] = None) -> None:
        self.context = rclpy.Context()
        kwargs = {} if domain_id is None else {'domain_id': int(domain_id)}
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO,
                   **kwargs)
        self.node = rclpy.create_node(node_name, context=self.context)
        self.executor = make_executor(context=self.context)   # the nodes' (UAM_EXECUTOR)
        self.executor.add_node(self.node)
        self._alive = alive or (lambda: True)
        self.t0 = time.monotonic()
        self.modes: List[Tuple[float, str]] = []     # (time since start, controller/mode)
        self.mode_entries: Dict[str, float] = {}     # first entry of each mode name
        self.mode_since = 0.0
        self.fcu: Dict[str, object] = {}
        self.on_mode_text: Optional[Callable[[float, str], None]] = None
        self.node.create_subscription(String, 'controller/mode', self._on_mode, LATCHED)
        self.node.create_subscription(String, 'fcu/state', self._on_fcu, LATCHED)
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
                 timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        """Spin until ``cond()``; raise ``MissionError`` naming ``what`` on timeout."""
        end = time.monotonic() + timeout_s
        while not cond():
            if not self._alive():
                raise MissionError(f'stopped while waiting for {what}')
            if time.monotonic() > end:
                raise MissionError(f'timed out after {timeout_s:.0f} s waiting for {what}')
            self.spin(0.1)

    def _call(self, client, request, what: str, timeout_s: float):
        self.wait_for(f'the {what} service', client.service_is_ready, timeout_s)
        future = client.call_async(request)
        self.wait_for(f'the answer of {what}', future.done, timeout_s)
        return future.result()

    # ------------------------------------------------------------------ verbs
    def wait_until_ready(self, mavlink: bool = True,
                         timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        """Wait for the controller's services and mode (with ``mavlink``: the bridge too).

        With ``mavlink`` it first waits for ``fcu/arm``, ``fcu/offboard`` and the autopilot
        link (``fcu/state`` ``link_alive``).
        """
        if mavlink:
            self.wait_for('fcu/arm and fcu/offboard', lambda: self._arm.service_is_ready()
                          and self._offboard.service_is_ready(), timeout_s)
            self.wait_for('the autopilot link (fcu/state link_alive)',
                          lambda: bool(self.fcu.get('link_alive')), timeout_s)
        self.wait_for('controller/start', self._start.service_is_ready, timeout_s)
        self.wait_for('controller/mode', lambda: bool(self.modes), timeout_s)

    def _fcu_exchange(self, client, what: str, value: bool, timeout_s: float) -> str:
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

    def arm(self, timeout_s: float = DEFAULT_TIMEOUT_S) -> str:
        """Arm through the bridge; return the autopilot's result once it ACKed."""
        return self._fcu_exchange(self._arm, 'fcu/arm', True, timeout_s)

    def disarm(self, timeout_s: float = DEFAULT_TIMEOUT_S) -> str:
        """Disarm through the bridge; return the autopilot's result once it ACKed."""
        return self._fcu_exchange(self._arm, 'fcu/arm', False, timeout_s)

    def offboard(self, enable: bool = True, timeout_s: float = DEFAULT_TIMEOUT_S) -> str:
        """Give the offboard intent (``enable`` False: withdraw it); return the result.

        The autopilot's own hold flies the vehicle until the controller commands; then the
        bridge switches to offboard by itself (docs/bridge.md, "Who flies").
        """
        return self._fcu_exchange(self._offboard, 'fcu/offboard', enable, timeout_s)

    def start(self, timeout_s: float = DEFAULT_TIMEOUT_S, retry_s: float = 0.2) -> str:
        """Start the mission (``controller/start``); return its message.

        The controller refuses to start until its own imu and contact_wrench inputs are
        fresh (``not ready: ...``): it is asked again until then, for at most ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            answer = self._call(self._start, Trigger.Request(), 'controller/start', timeout_s)
            if answer.success:
                return answer.message
            if not answer.message.startswith('not ready') or time.monotonic() > deadline:
                raise MissionError(f'controller/start refused: {answer.message}')
            self.spin(retry_s)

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
        """Wait until ``controller/mode`` names ``mode`` (e.g. ``SLIDING``, ``DONE``)."""
        self.wait_for(f'controller/mode {mode}', lambda: self.mode == mode, timeout_s)

    def close(self) -> None:
        """Destroy the node and shut the private context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
