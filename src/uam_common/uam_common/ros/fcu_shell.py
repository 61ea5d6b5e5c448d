"""The ROS shell every bridge to an autopilot shares: one vehicle-side contract, any stack.

``mavlink_bridge``, ``px4_bridge`` and ``mavros_bridge`` are subclasses of it.

``FcuBridgeNode`` subclasses ``rclpy.node.Node``; a front-end declares its parameters, builds
its session (a ``uam_common.fcu.session.FcuSession``: the protocol adapter) and calls
:meth:`FcuBridgeNode.start_shell`, which gives it (docs/bridge.md):

- subscriptions ``cmd/force`` (geometry_msgs/Vector3Stamped, RELIABLE; non-finite vectors
  counted in ``bad_commands`` and dropped) and ``controller/mode`` (LATCHED: the hold rule);
- publishers ``imu`` (sensor_msgs/Imu, RELIABLE; the stamp from :meth:`imu_stamp_s`, the
  front-end's mapping of the autopilot's sample time onto the ROS clock), ``fcu/state``
  (LATCHED JSON, ``uam_common.fcu.state``: on every change and at 1 Hz) and
  ``fcu/hover_thrust`` (LATCHED, N: the learnt hover thrust, when it moves by 0.5 %);
- services ``fcu/arm`` and ``fcu/offboard`` (std_srvs/SetBool) answering at once, the
  exchange advanced by the timer (``uam_common.fcu.exchange``);
- the timer at ``spin_rate_hz``: the exchange, ``session.spin``, the hold rule, ``imu``,
  ``fcu/state``, ``fcu/hover_thrust``. A tick is cheap when nothing arrived: the state is
  compared by a key read off the session (``session_key``; the status and its JSON only
  when it changed or at 1 Hz), the ROS clock is read only for an attitude sample, the
  ``imu`` message filled field by field, the hover thrust converted only when it moved;
- with an ``InputWakeup`` (a front-end whose link has a file descriptor: ``mavlink_bridge``),
  the same tick also runs as soon as the autopilot's bytes arrive (``InputWake``: a thread
  waits on the descriptor and wakes the executor), and the timer runs at the wake-up's
  ``due_rate_hz`` only for what is due by time (heartbeat, setpoint top-up, watchdog, link
  timeout, exchanges), restarted by every tick of input: an attitude sample is published
  when it arrives, not at the next tick, and while the autopilot streams (100 Hz) the
  timer does not fire at all (issue 20);
- ``/diagnostics`` (``NodeDiagnostics``, with the front-end's own key/values) and, on
  shutdown, the session's last words;
- ``fcu/offboard true`` asks the front-end's ``offboard_gate`` first (``ExchangeRunner``): a
  refusal is answered ``success`` false with its text and logged.
"""

from dataclasses import dataclass
import math
import time
from typing import Callable, Dict, Iterable, Optional, Tuple

from geometry_msgs.msg import Vector3Stamped
from rclpy.node import Node
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64, String
from std_srvs.srv import SetBool

from uam_common.diagnostics import BRIDGE_READINESS
from uam_common.fcu.authority import FlightAuthority, Flying
from uam_common.fcu.exchange import arm_exchange, Exchange, ExchangeRunner, offboard_exchange
from uam_common.fcu.session import AttitudeSample, FcuSession
from uam_common.fcu.state import session_key, state_text
from uam_common.ros import fast_msgs
from uam_common.ros.conversions import all_finite, sec_to_stamp, vector3_to_array
from uam_common.ros.diagnostics import NodeDiagnostics
from uam_common.ros.input_wake import InputWake, THREAD_NICE
from uam_common.ros.node import node_now_s
from uam_common.ros.qos import LATCHED, RELIABLE


@dataclass(frozen=True)
class InputWakeup:
    """How a front-end's link wakes the shell (module docstring).

    Attributes:
        fd: a descriptor readable when the autopilot has sent something.
        rx_bytes: the bytes the session has read so far (a wake-up that read none backs
            off: ``InputWake``).
        due_rate_hz: the timer's rate meanwhile, Hz: what is due by time.
        nice: the waiting thread's nice value (``uam_common.ros.input_wake.THREAD_NICE``).
    """

    fd: int
    rx_bytes: Callable[[], int]
    due_rate_hz: float
    nice: int = THREAD_NICE


class FcuBridgeNode(Node):
    """Base of the bridge nodes (module docstring); subclasses call :meth:`start_shell`."""

    session: FcuSession

    def start_shell(self, session: FcuSession, resume_offboard: bool, spin_rate_hz: float,
                    drops: Callable[[], Dict[str, int]], no_answer: str = 'no answer',
                    wakeup: Optional[InputWakeup] = None,
                    offboard_gate: Optional[Callable[[float], Optional[str]]] = None,
                    extra: Optional[Callable[[], Iterable[Tuple[str, str]]]] = None) -> None:
        """Create the shared topics, services and timer over ``session``.

        Args:
            session: the front-end's session (its protocol adapter).
            resume_offboard: keep the offboard intent through a hand-over.
            spin_rate_hz: the timer's rate, Hz (without ``wakeup``).
            drops: the front-end's drop counters for ``/diagnostics`` (``bad_command`` is
                added here).
            no_answer: the result text of an unanswered command.
            wakeup: tick when the link has input, and by the timer at its ``due_rate_hz``.
            offboard_gate: asked at ``fcu/offboard true`` (``ExchangeRunner``).
            extra: the front-end's own ``/diagnostics`` key/values.
        """
        self.session = session
        self.input_wake: Optional[InputWake] = None
        self.bad_commands = 0
        self._closed = False
        self._last_state_key: Optional[tuple] = None
        self._next_state_s = -math.inf
        self.diagnostics = NodeDiagnostics(
            self, lambda: dict({'bad_command': self.bad_commands}, **drops()), 'cmd/force',
            readiness=BRIDGE_READINESS, extra=extra)
        self._imu_pub = self.create_publisher(Imu, 'imu', RELIABLE)
        self._state_pub = self.create_publisher(String, 'fcu/state', LATCHED)
        self._hover_pub = self.create_publisher(Float64, 'fcu/hover_thrust', LATCHED)
        self._hover_sent: Optional[float] = None
        self._hover_u: Optional[float] = None
        self.create_subscription(Vector3Stamped, 'cmd/force', self._on_force, RELIABLE)
        self.authority = FlightAuthority(session, resume_offboard)
        self.exchanges = ExchangeRunner(
            session, self.authority,
            on_command=lambda: self._publish_state(time.monotonic(), force=True),
            on_finish=self._log_finish, on_events=self._log_events, no_answer=no_answer,
            offboard_gate=offboard_gate)
        self.create_subscription(String, 'controller/mode', self._on_mode, LATCHED)
        self.create_service(SetBool, 'fcu/arm', self._on_arm)
        self.create_service(SetBool, 'fcu/offboard', self._on_offboard)
        if wakeup is None:
            self._timer = self.create_timer(1.0 / spin_rate_hz, self._tick)
            return
        self._timer = self.create_timer(1.0 / wakeup.due_rate_hz, self._tick)
        self._rx_bytes = wakeup.rx_bytes
        self.input_wake = InputWake(self, wakeup.fd, self._on_input, 1.0 / wakeup.due_rate_hz,
                                    name=f'{self.get_name()}_input', nice=wakeup.nice)

    @property
    def command(self) -> Optional[Dict[str, str]]:
        """Return the last exchange's outcome (``fcu/state`` ``command``)."""
        return self.exchanges.command

    # ------------------------------------------------------- front-end hooks
    def imu_stamp_s(self, sample: AttitudeSample, rx_ros_s: float) -> float:
        """Return the ROS time of ``sample``, received at ``rx_ros_s`` (default: that), s."""
        return rx_ros_s

    def before_spin(self, now: float) -> None:
        """Hand the session what it needs before its spin (default: nothing)."""

    def after_spin(self, now: float) -> None:
        """Whatever the front-end does after the session's spin (default: nothing)."""

    def on_link_change(self, alive: bool) -> None:
        """Log a change of the link (front-ends name their autopilot)."""
        if alive:
            self.get_logger().info(f'autopilot {self.session.autopilot} system '
                                   f'{self.session.target_system} found, mode '
                                   f'{self.session.mode}')
        else:
            self.get_logger().error('autopilot link lost: setpoints stopped')

    # ------------------------------------------------------------- callbacks
    def _on_force(self, msg: Vector3Stamped) -> None:
        self.diagnostics.input('cmd/force', msg.header.stamp)
        f = vector3_to_array(msg.vector)
        if not all_finite(f):
            self.bad_commands += 1
            self.get_logger().warning(
                f'cmd/force not finite, dropped ({self.bad_commands} so far)',
                throttle_duration_sec=1.0)
            return
        now = time.monotonic()
        if not self.session.submit_force(f, now) and not self.session.link_alive:
            self.get_logger().warning('cmd/force while the autopilot link is down: not sent',
                                      throttle_duration_sec=2.0)
        elif self.authority.want is not Flying.OFFBOARD:
            self.authority.step(now)   # the first command: offboard at once, not next tick
            self._log_events()

    def _on_mode(self, msg: String) -> None:
        """Take the controller's mode: the hold rule may switch at once (HANDOVER, DONE)."""
        self.authority.on_controller_mode(msg.data, time.monotonic())
        self._log_events()

    def _log_events(self) -> None:
        for text in self.authority.take_events():
            if 'handed over' in text or 'by itself' in text or 'ended' in text:
                self.get_logger().warning(text)
            else:
                self.get_logger().info(text)

    def _log_finish(self, ok: bool, text: str) -> None:
        (self.get_logger().info if ok else self.get_logger().warning)(text)

    def _tick(self) -> None:
        now = time.monotonic()
        self.exchanges.advance(now)
        was_alive = self.session.link_alive
        self.before_spin(now)
        samples = self.session.spin(now)
        self.after_spin(now)
        self.authority.step(now)
        self._log_events()
        if samples:
            ros_now_s = node_now_s(self)   # one clock read for the tick's samples
            for sample in samples:
                rx_ros_s = ros_now_s - (now - sample.rx_s)
                self._imu_pub.publish(self._imu_msg(sample, self.imu_stamp_s(sample,
                                                                             rx_ros_s)))
                self.diagnostics.output('imu', ros_now_s)
        if self.session.link_alive != was_alive:
            self.on_link_change(self.session.link_alive)
        self._publish_state(now)
        self._publish_hover()

    def _on_input(self) -> bool:
        """Tick because the link has input; return True when the session read some.

        The tick did what was due by time too: the timer restarts its period, so while
        the autopilot streams faster than ``due_rate_hz`` it never fires.
        """
        before = self._rx_bytes()
        self._tick()
        self._timer.reset()
        return self._rx_bytes() != before

    def _publish_hover(self) -> None:
        u = self.session.hover_thrust_seen
        if u is None or u == self._hover_u:
            return
        self._hover_u = u
        model = self.session.thrust_model
        thrust_n = model.to_newton(u)
        if self._hover_sent is None or abs(thrust_n - self._hover_sent) > 0.005 * thrust_n:
            if self._hover_sent is None:
                self.get_logger().info(
                    f'the autopilot hovers at thrust {u:.3f} ({thrust_n:.2f} N in the '
                    f'model; configured {model.hover_thrust:.3f})')
            self._hover_sent = thrust_n
            self._hover_pub.publish(Float64(data=float(thrust_n)))

    @staticmethod
    def _imu_msg(sample: AttitudeSample, stamp_s: float) -> Imu:
        """Return a new ``imu`` message of ``sample``.

        New for every sample, never one refilled: in ``onboard`` the published object
        itself is handed to the subscribers of the same process (``local_delivery``), so a
        message must not change once published.
        """
        return fast_msgs.imu(sec_to_stamp(stamp_s), 'base_link', sample.q_enu_flu,
                             sample.omega_flu, sample.omega_known)

    def _publish_state(self, now: float, force: bool = False) -> None:
        key = session_key(self.session, self.exchanges.command, self.authority)
        if not force and key == self._last_state_key and now < self._next_state_s:
            return
        self._last_state_key = key
        self._next_state_s = now + 1.0
        self._state_pub.publish(String(data=state_text(self.session.status(),
                                                       self.exchanges.command,
                                                       self.authority, self.bad_commands)))

    def _start(self, exchange: Exchange, response: SetBool.Response) -> SetBool.Response:
        response.success, response.message = self.exchanges.start(exchange, time.monotonic())
        return response

    def _on_arm(self, request: SetBool.Request, response: SetBool.Response):
        return self._start(arm_exchange(bool(request.data)), response)

    def _on_offboard(self, request: SetBool.Request, response: SetBool.Response):
        response = self._start(offboard_exchange(bool(request.data), time.monotonic()),
                               response)
        if request.data and not response.success and self.session.link_alive \
                and not response.message.startswith('busy'):
            self.get_logger().warning(f'fcu/offboard true refused: {response.message}')
        return response

    # -------------------------------------------------------------- shutdown
    def close_link(self) -> None:
        """Send the session's last words (hover setpoint, hold request) and close it."""
        if self._closed:
            return
        self._closed = True
        if self.input_wake is not None:
            self.input_wake.close()     # before the descriptor it waits on is closed
        self.session.send_last_words(time.monotonic())
        self.session.close()

    def destroy_node(self) -> None:
        """Close the session, then destroy the node."""
        if getattr(self, 'session', None) is not None:
            self.close_link()
        super().destroy_node()
