"""The MAVROS session of ``mavros_bridge`` (pure: no rclpy, no mavros_msgs; time passed in).

``MavrosSession`` is the ``uam_common.fcu.session.FcuSession`` of a vehicle MAVROS serves.
The node shell hands it what MAVROS publishes (duck-typed message objects) and carries out
what it asks through a ``MavrosWire``:

- ``on_state(State)``: ``connected``, ``armed``, ``mode`` (PX4 or ArduPilot mode names, as
  MAVROS prints them); the link is alive while a connected state was heard within
  ``link_timeout_s`` (MAVROS latches it and republishes at 1 Hz);
- ``on_imu(Imu)``: ``/mavros/imu/data`` is already FLU in ENU and stamped on the ROS clock by
  MAVROS' time sync; NaN or zero quaternions (``rx_corrupt``), zero, future or
  non-increasing stamps (``rx_stale``) are counted and never become samples; of more than
  ``MAX_SAMPLES_PER_SPIN`` between two spins the newest are kept and the older ones counted
  (``rx_flood``);
- ``on_target(AttitudeTarget)``: ``/mavros/setpoint_raw/target_attitude``, the thrust the
  autopilot flies with in its own modes: the hover-thrust learner's input.

Out: ``AttitudeTarget`` (``type_mask`` 7: attitude + thrust; ``orientation`` the FLU body in
ENU, MAVROS converts to NED/FRD; ``thrust`` in [0, 1] from the thrust model) at
``setpoint_rate_hz`` while the link is alive, at once for a command; service calls
``cmd/arming`` (CommandBool) and ``set_mode`` (SetMode ``custom_mode``): the wire returns a
future (``done()``, ``result()``) that :meth:`MavrosSession.spin` advances, never waited on.
An answer completes the ticket: arming ``success`` (else its MAV_RESULT ``result``), set_mode
``mode_sent``; no answer within ``ack_timeout_s`` is retried ``command_retries`` times, then
TIMEOUT.
"""

from dataclasses import dataclass
import math
from typing import Any, List, Optional, Protocol, Tuple

import numpy as np

from uam_common.errors import ConfigError
from uam_common.fcu.session import (AttitudeSample, CommandShaper, CommandTicket, HoverLearner,
                                    LinkStatus, ModeSettle, NO_ANSWER, PX4_PRESTREAM_S,
                                    RESULT_ACCEPTED, RESULT_DENIED, SampleQueue, SetpointStream,
                                    Watchdog, WatchdogState)
from uam_common.fcu.session import MAX_SAMPLES_PER_SPIN, MODE_SETTLE_S  # noqa: F401 (re-export)
from uam_common.settings import setting, validate
from uam_common.thrust_model import ThrustModel

ATTITUDE_THRUST_TYPE_MASK = 7        # ignore the three body rates
AUTOPILOT_CHOICES = ('px4', 'ardupilot')
# Mode names by autopilot and role (MAVROS prints PX4's and ArduCopter's names).
MODES = {
    'px4': {'offboard': 'OFFBOARD', 'hold': 'AUTO.LOITER', 'posctl': 'POSCTL',
            'land': 'AUTO.LAND'},
    'ardupilot': {'offboard': 'GUIDED_NOGPS', 'hold': 'LOITER', 'posctl': 'POSHOLD',
                  'land': 'LAND'},
}
ARM_COMMAND = 400        # MAV_CMD_COMPONENT_ARM_DISARM (the ticket's number)
SET_MODE_COMMAND = 176   # MAV_CMD_DO_SET_MODE


class MavrosConfigError(ConfigError):
    """A ``mavros_bridge`` setting is invalid; the message names it."""


@dataclass(frozen=True)
class MavrosConfig:
    """Settings of the MAVROS session (validated; ``MavrosConfigError`` names the field)."""

    mavros_prefix: str = setting('/mavros', doc="MAVROS' namespace: /mavros (mavros 2.15.0 "
                                                'publishes under /mavros/mavros)')
    autopilot: str = setting('px4', choices=AUTOPILOT_CHOICES,
                             doc='px4 (OFFBOARD, AUTO.LOITER) | ardupilot (GUIDED_NOGPS, '
                                 'LOITER): the mode names')
    setpoint_rate_hz: float = setting(50.0, lo=5.0, hi=500.0, unit='Hz',
                                      doc='minimum setpoint_raw/attitude rate')
    command_timeout_s: float = setting(0.2, lo=0.01, hi=10.0, unit='s',
                                       doc='command age giving the level hover setpoint')
    failsafe_timeout_s: float = setting(1.0, lo=0.02, hi=60.0, unit='s',
                                        doc='command age giving the hold-mode request')
    failsafe_mode: str = setting('hold', choices=('hold', 'posctl', 'land'),
                                 doc='hold | posctl | land (the names of the autopilot)')
    hold_mode: str = setting('hold', choices=('hold', 'posctl'),
                             doc='the position hold that flies while the controller does not '
                                 'command: hold | posctl')
    link_timeout_s: float = setting(3.0, lo=0.1, hi=60.0, unit='s',
                                    doc='silence of a connected mavros/state after which the '
                                        'link is lost')
    ack_timeout_s: float = setting(1.0, lo=0.01, hi=10.0, unit='s',
                                   doc='wait for a service answer before a retry')
    command_retries: int = setting(1, lo=0, hi=10, doc='calls again of an unanswered service')
    max_tilt_rad: float = setting(0.6, lo=0.01, hi=1.5, unit='rad',
                                  doc='tilt limit of the attitude setpoint')
    yaw_ref_rad: float = setting(0.0, lo=-2 * math.pi, hi=2 * math.pi, unit='rad',
                                 doc='yaw reference in ENU when not holding the current yaw')
    hold_current_yaw: bool = setting(True, doc='hold the yaw measured when a command stream '
                                               'starts')

    def __post_init__(self) -> None:
        validate(self, MavrosConfigError)
        p = self.mavros_prefix
        if not p.startswith('/') or p.endswith('/') or ' ' in p:
            raise MavrosConfigError(f"mavros_prefix = {p!r} must be like '/mavros'")
        if self.failsafe_timeout_s <= self.command_timeout_s:
            raise MavrosConfigError(
                f'failsafe_timeout_s = {self.failsafe_timeout_s} must be > command_timeout_s'
                f' = {self.command_timeout_s}')


@dataclass(frozen=True)
class AttitudeTargetOut:
    """The fields of one ``AttitudeTarget``: ``orientation`` (w, x, y, z) FLU in ENU."""

    type_mask: int
    orientation: Tuple[float, float, float, float]
    thrust: float


class MavrosWire(Protocol):
    """Where the session's setpoints and service calls go (the node; fakes in tests)."""

    def attitude(self, sp: AttitudeTargetOut) -> None:
        """Publish ``setpoint_raw/attitude``."""

    def call_arming(self, value: bool) -> Any:
        """Call ``cmd/arming``; return its future (``done()``, ``result()``) or None."""

    def call_set_mode(self, custom_mode: str) -> Any:
        """Call ``set_mode``; return its future or None (service not there)."""


def attitude_target(q_enu_flu: np.ndarray, u: float) -> AttitudeTargetOut:
    """Return the ``AttitudeTarget`` of attitude ``q_enu_flu`` and thrust ``u`` in [0, 1]."""
    q = [float(c) for c in q_enu_flu]
    return AttitudeTargetOut(ATTITUDE_THRUST_TYPE_MASK, (q[0], q[1], q[2], q[3]),
                             float(min(1.0, max(0.0, u))))


def answer_result(kind: str, response: Any) -> int:
    """Return the MAV_RESULT of a service answer (``kind`` 'arm' or 'mode')."""
    if response is None:
        return RESULT_DENIED
    if kind == 'arm':
        if bool(response.success):
            return RESULT_ACCEPTED
        result = int(getattr(response, 'result', 0))
        return result if result != RESULT_ACCEPTED else RESULT_DENIED
    return RESULT_ACCEPTED if bool(response.mode_sent) else RESULT_DENIED


@dataclass
class MavrosCounters:
    """What the MAVROS session received and sent."""

    rx_state: int = 0
    rx_imu: int = 0
    rx_corrupt: int = 0
    rx_stale: int = 0
    rx_flood: int = 0
    tx_setpoints: int = 0
    tx_hover_setpoints: int = 0
    tx_calls: int = 0
    tx_errors: int = 0


class _Call:
    """One service call of a ticket: its future and kind."""

    def __init__(self, ticket: CommandTicket, kind: str, arg: Any, future: Any) -> None:
        self.ticket, self.kind, self.arg, self.future = ticket, kind, arg, future


class MavrosSession:
    """MAVROS session (module docstring). Not thread-safe.

    Args:
        config: session settings.
        thrust_model: newton <-> normalised thrust mapping.
        wire: where setpoints and service calls go.
    """

    def __init__(self, config: MavrosConfig, thrust_model: ThrustModel,
                 wire: MavrosWire) -> None:
        self.config = config
        self.thrust_model = thrust_model
        self.wire = wire
        self.counters = MavrosCounters()
        self.watchdog = Watchdog(config.command_timeout_s, config.failsafe_timeout_s)
        self.autopilot = config.autopilot
        self.target_system = 0           # MAVROS addresses the vehicle itself
        self.armed = False
        self.connected = False
        self._mode = ''
        self.last_state_s: Optional[float] = None
        self.attitude: Optional[AttitudeSample] = None
        self.mode_request: Optional[CommandTicket] = None
        self.failsafe_requests = 0
        self._names = MODES[config.autopilot]
        self._shaper = CommandShaper(thrust_model, config.max_tilt_rad, config.yaw_ref_rad,
                                     config.hold_current_yaw)
        self._hover = HoverLearner()
        self._stream = SetpointStream()
        self._calls: List[_Call] = []
        self._samples = SampleQueue()
        self._last_stamp_s = 0.0
        self._link_alive = False
        self._settle = ModeSettle()

    # ----------------------------------------------------------------- status
    @property
    def link_alive(self) -> bool:
        """Return True while a connected ``State`` was heard within ``link_timeout_s``."""
        return self._link_alive

    @property
    def mode(self) -> str:
        """Return the autopilot's mode as MAVROS names it ('' before the first state)."""
        return self._mode

    @property
    def in_offboard(self) -> bool:
        """Return True in the offboard mode (OFFBOARD / GUIDED_NOGPS)."""
        return self._mode == self._names['offboard']

    @property
    def offboard_mode(self) -> str:
        """Return the name of the offboard mode."""
        return self._names['offboard']

    @property
    def failsafe_mode_name(self) -> str:
        """Return the hold the watchdog asks for."""
        return self._names[self.config.failsafe_mode]

    @property
    def hold_mode_name(self) -> str:
        """Return the position hold that flies while nobody commands."""
        return self._names[self.config.hold_mode]

    @property
    def hover_thrust_seen(self) -> Optional[float]:
        """Return the thrust the autopilot hovers with in its own modes (None: not seen)."""
        return self._hover.value

    def stream_duration_s(self, now_s: float) -> float:
        """Return for how long the setpoint stream has run without a gap > 0.5 s, s."""
        return self._stream.duration_s(now_s)

    def offboard_ready(self, now_s: float) -> bool:
        """Return True when the offboard mode may be requested (PX4: 1.2 s of stream)."""
        if not self._link_alive:
            return False
        if self.autopilot == 'px4':
            return self.stream_duration_s(now_s) >= PX4_PRESTREAM_S
        return True

    def status(self) -> LinkStatus:
        """Return a snapshot for ``fcu/state``."""
        c = self.counters
        counters = {
            'rx_state': c.rx_state, 'rx_imu': c.rx_imu, 'rx_corrupt': c.rx_corrupt,
            'rx_stale': c.rx_stale, 'rx_flood': c.rx_flood, 'tx_setpoints': c.tx_setpoints,
            'tx_hover_setpoints': c.tx_hover_setpoints, 'tx_calls': c.tx_calls,
            'tx_errors': c.tx_errors, 'clamped_commands': self._shaper.clamped,
            'failsafe_requests': self.failsafe_requests,
        }
        return LinkStatus(self._link_alive, self.autopilot, self.target_system, self.armed,
                          self._mode, self.in_offboard, self.watchdog.state.value, counters)

    # ------------------------------------------------------------- MAVROS out
    def on_state(self, msg, now_s: float) -> bool:
        """Take a ``State``; return False when it was counted and ignored."""
        try:
            connected, armed, mode = bool(msg.connected), bool(msg.armed), str(msg.mode)
        except (AttributeError, TypeError, ValueError):
            self.counters.rx_corrupt += 1
            return False
        self.counters.rx_state += 1
        self.connected = connected
        if not connected:
            self._link_alive = False
            self.last_state_s = None
            return True
        self.armed = armed
        if self._settle.takes(mode, now_s):
            self._mode = mode
        self.last_state_s = now_s
        self._link_alive = True
        return True

    def on_imu(self, q_wxyz, omega_flu, stamp_s: float, now_s: float, ros_now_s: float
               ) -> bool:
        """Take ``/mavros/imu/data`` (orientation FLU in ENU, rates FLU, its stamp, s).

        Returns:
            False when it was counted (corrupt, stale) and dropped.
        """
        q = np.asarray(q_wxyz, dtype=float).reshape(-1)
        w = np.asarray(omega_flu, dtype=float).reshape(-1)
        finite = q.shape == (4,) and w.shape == (3,) and bool(
            np.all(np.isfinite(q)) and np.all(np.isfinite(w)))
        if not finite or np.linalg.norm(q) < 0.5:
            self.counters.rx_corrupt += 1
            return False
        if not (math.isfinite(stamp_s) and 0.0 < stamp_s <= ros_now_s + 0.05) \
                or stamp_s <= self._last_stamp_s:
            self.counters.rx_stale += 1
            return False
        q = q / np.linalg.norm(q)
        sample = AttitudeSample(-q if q[0] < 0 else q, w, now_s, stamp_s * 1e3)
        if self._samples.push(sample):    # a flood: the oldest went, the newest is kept
            self.counters.rx_flood += 1
        self._last_stamp_s = stamp_s
        self.counters.rx_imu += 1
        self.attitude = sample
        return True

    def on_target(self, thrust: float, now_s: float) -> None:
        """Take ``setpoint_raw/target_attitude``'s thrust: the autopilot's own (hover learning)."""
        if self.armed:
            self._hover.observe(float(thrust), self.in_offboard, now_s)

    # ---------------------------------------------------------------- inputs
    def submit_force(self, f_enu_n: np.ndarray, now_s: float) -> bool:
        """Take a thrust vector command (N, ENU); True when a setpoint went out at once."""
        if not self._shaper.command(f_enu_n, self.attitude,
                                    self.watchdog.state is not WatchdogState.ACTIVE):
            return False
        self.watchdog.command(now_s)
        if not self._link_alive:
            return False
        self._send(self._shaper.q_enu, self._shaper.u, now_s)
        return True

    def request_arm(self, arm: bool, now_s: float) -> CommandTicket:
        """Call ``cmd/arming``; the ticket completes with the answer."""
        ticket = CommandTicket(ARM_COMMAND, (1.0 if arm else 0.0,), 'arm' if arm else 'disarm',
                               now_s)
        self._call(ticket, 'arm', bool(arm))
        return ticket

    def request_mode(self, mode: str, now_s: float) -> CommandTicket:
        """Call ``set_mode`` with ``custom_mode`` ``mode``."""
        ticket = CommandTicket(SET_MODE_COMMAND, (), f'mode {mode}', now_s, mode=mode)
        self._call(ticket, 'mode', mode)
        self.mode_request = ticket
        return ticket

    def request_offboard(self, enable: bool, now_s: float) -> CommandTicket:
        """Request the offboard mode (the caller checks ``offboard_ready``) or the hold."""
        if enable:
            self._hover.offboard_requested(now_s)
        return self.request_mode(self.offboard_mode if enable else self.failsafe_mode_name,
                                 now_s)

    # ------------------------------------------------------------------ spin
    def spin(self, now_s: float) -> List[AttitudeSample]:
        """Do what is due at ``now_s``; return the imu samples since the last spin."""
        samples = self._samples.take()
        self._link_alive = (self.connected and self.last_state_s is not None
                            and now_s - self.last_state_s < self.config.link_timeout_s)
        self._service_calls(now_s)
        if not self._link_alive:
            return samples
        state, entered_failsafe = self.watchdog.update(now_s)
        if entered_failsafe and self.in_offboard:
            self.failsafe_requests += 1
            self.request_mode(self.failsafe_mode_name, now_s)
        if self._stream.due(now_s, self.config.setpoint_rate_hz):
            if state is WatchdogState.ACTIVE and self._shaper.q_enu is not None:
                self._send(self._shaper.q_enu, self._shaper.u, now_s)
            else:
                self._send_hover(now_s)
        return samples

    def send_last_words(self, now_s: float) -> None:
        """On shutdown: a level hover setpoint and, in offboard, the hold request."""
        if self.last_state_s is None:
            return
        self._send_hover(now_s)
        if self.in_offboard:
            self.request_mode(self.failsafe_mode_name, now_s)

    def close(self) -> None:
        """Nothing to close: the node owns the publishers and clients."""

    # -------------------------------------------------------------- internals
    def _call(self, ticket: CommandTicket, kind: str, arg: Any) -> None:
        for old in self._calls:
            if old.kind == kind and not old.ticket.done:
                old.ticket.result, old.ticket.result_text = NO_ANSWER, 'SUPERSEDED'
        future = self._issue(kind, arg)
        self._calls = [c for c in self._calls if not c.ticket.done] + [
            _Call(ticket, kind, arg, future)]

    def _issue(self, kind: str, arg: Any) -> Any:
        future = self.wire.call_arming(arg) if kind == 'arm' else self.wire.call_set_mode(arg)
        if future is None:
            self.counters.tx_errors += 1
        else:
            self.counters.tx_calls += 1
        return future

    def _service_calls(self, now_s: float) -> None:
        for call in self._calls:
            ticket = call.ticket
            if ticket.done:
                continue
            if call.future is not None and call.future.done():
                try:
                    response = call.future.result()
                except Exception:   # noqa: BLE001 - a failed call is a refused command
                    response = None
                ticket.answer(answer_result(call.kind, response))
                if ticket.mode and ticket.accepted:
                    self._mode_accepted(ticket.mode, now_s)
                continue
            if now_s - ticket.sent_s < self.config.ack_timeout_s:
                continue
            if ticket.attempts > self.config.command_retries:
                ticket.result, ticket.result_text = NO_ANSWER, 'TIMEOUT'
                continue
            ticket.attempts += 1
            ticket.sent_s = now_s
            call.future = self._issue(call.kind, call.arg)
        self._calls = [c for c in self._calls if not c.ticket.done]

    def _mode_accepted(self, mode: str, now_s: float) -> None:
        self._settle.accepted(self._mode, mode, now_s)
        self._mode = mode

    def _send_hover(self, now_s: float) -> None:
        q, u = self._shaper.hover(self.attitude, self.watchdog.state is WatchdogState.NO_COMMAND,
                                  self._hover.value)
        self._send(q, u, now_s)
        self.counters.tx_hover_setpoints += 1

    def _send(self, q_enu_flu: np.ndarray, u: float, now_s: float) -> None:
        self.wire.attitude(attitude_target(q_enu_flu, u))
        self.counters.tx_setpoints += 1
        self._stream.sent(now_s)
