"""The PX4 uXRCE-DDS session of ``px4_bridge`` (pure: no rclpy, no px4_msgs; time passed in).

``Px4Session`` is the ``uam_common.fcu.session.FcuSession`` of PX4's own ROS 2 interface. The
node shell hands it what arrives on ``/fmu/out`` (duck-typed: any object with the px4_msgs
fields) and publishes on ``/fmu/in`` what it returns through a ``Px4Wire``:

- ``on_status(VehicleStatus)``: ``system_id`` (the target of our commands, unless
  ``target_system`` is set; a status from another system id is counted in ``rx_foreign``
  and ignored), armed (``arming_state`` 2), the mode from ``nav_state`` (14 OFFBOARD, 4
  AUTO.LOITER, ``uam_common.fcu.px4``); the link is alive while statuses arrive within
  ``link_timeout_s``;
- ``on_attitude(VehicleAttitude | VehicleOdometry)``: ``q`` (FRD -> NED) becomes the ENU/FLU
  sample stamped with ``timestamp_sample``; NaN or zero quaternions (``rx_corrupt``), zero or
  non-increasing sample times (``rx_stale``) are counted and never become samples; of more
  than ``MAX_SAMPLES_PER_SPIN`` samples between two spins (a flood) the newest are kept and
  the older ones dropped and counted (``rx_flood``);
- ``on_ack(VehicleCommandAck)``: answers our tickets; acks addressed to another system or
  component are counted (``rx_foreign``);
- ``on_thrust(VehicleThrustSetpoint)``: the thrust PX4 flies with in its own modes
  (``-xyz[2]``), the hover-thrust learner's input.

Out (``Px4Wire``): ``OffboardControlMode`` (``attitude`` true, the others false) with every
``VehicleAttitudeSetpoint`` (``q_d`` = the NED/FRD attitude, ``thrust_body`` = (0, 0, -u)),
at ``setpoint_rate_hz`` and at once for a command, but only while the offboard stream is
wanted: the controller commands (the watchdog is active), the offboard intent is held
(``intent``), PX4 is in offboard, or the exchange asked whether offboard may be requested
(the pre-stream, ``PRESTREAM_HOLD_S``). Otherwise nothing streams and PX4's ``COM_OF_LOSS_T``
is not armed by a stream nobody flies. ``VehicleCommand`` 400 (arm, ``param1`` 1/0) and 176
(DO_SET_MODE: 1, main mode, sub mode) to ``target_system`` / ``target_component``,
``from_external`` true, retried ``command_retries`` times ``ack_timeout_s`` apart. Outgoing
timestamps are 0: the client replaces them with its receipt time (robust to time sync).
"""

from dataclasses import dataclass
import math
from typing import List, Optional, Protocol, Tuple

import numpy as np

from uam_common.errors import ConfigError
from uam_common.fcu.frames import frd_to_flu, quat_enu_flu_to_ned_frd, quat_ned_frd_to_enu_flu
from uam_common.fcu.px4 import (ARMING_STATE_ARMED, MODE_NAV_STATES, nav_state_name,
                                NAV_STATE_OFFBOARD, PX4_HOLD_MODES, set_mode_params,
                                VEHICLE_CMD_COMPONENT_ARM_DISARM, VEHICLE_CMD_DO_SET_MODE)
from uam_common.fcu.session import (AttitudeSample, CommandShaper, CommandTicket, HoverLearner,
                                    LinkStatus, ModeSettle, PX4_PRESTREAM_S, SampleQueue,
                                    SetpointStream, TicketBook, Watchdog, WatchdogState)
from uam_common.fcu.session import MAX_SAMPLES_PER_SPIN, MODE_SETTLE_S  # noqa: F401 (re-export)
from uam_common.settings import setting, validate
from uam_common.thrust_model import ThrustModel

# The stream runs this long after the exchange asked whether offboard may be requested.
PRESTREAM_HOLD_S = 3.0
HOLD_CHOICES = ('hold', 'posctl')
FAILSAFE_CHOICES = ('hold', 'posctl', 'land')


class Px4ConfigError(ConfigError):
    """A ``px4_bridge`` setting is invalid; the message names it."""


@dataclass(frozen=True)
class Px4Config:
    """Settings of the PX4 uXRCE-DDS session (validated; ``Px4ConfigError`` names the field)."""

    fmu_namespace: str = setting('', doc="namespace of the vehicle's uXRCE-DDS topics: '' -> "
                                         '/fmu/..., /px4_1 -> /px4_1/fmu/...')
    target_system: int = setting(0, lo=0, hi=255, doc='MAV_SYS_ID of the vehicle, 0 = from '
                                                      'VehicleStatus.system_id')
    target_component: int = setting(1, lo=0, hi=255, doc='component of our commands')
    source_system: int = setting(1, lo=1, hi=255, doc='our system id (VehicleCommand.'
                                                      'source_system; acks come back to it)')
    source_component: int = setting(191, lo=1, hi=65535, doc='our component id')
    setpoint_rate_hz: float = setting(50.0, lo=5.0, hi=500.0, unit='Hz',
                                      doc='minimum attitude setpoint (and OffboardControlMode) '
                                          'rate while the offboard stream runs')
    command_timeout_s: float = setting(0.2, lo=0.01, hi=10.0, unit='s',
                                       doc='command age giving the level hover setpoint')
    failsafe_timeout_s: float = setting(1.0, lo=0.02, hi=60.0, unit='s',
                                        doc='command age giving the hold-mode request')
    failsafe_mode: str = setting('hold', choices=FAILSAFE_CHOICES,
                                 doc='hold (AUTO.LOITER) | posctl (POSCTL) | land (AUTO.LAND)')
    hold_mode: str = setting('hold', choices=HOLD_CHOICES,
                             doc='the position hold that flies while the controller does not '
                                 'command: hold (AUTO.LOITER) | posctl (POSCTL)')
    link_timeout_s: float = setting(3.0, lo=0.1, hi=60.0, unit='s',
                                    doc='VehicleStatus silence after which the link is lost')
    ack_timeout_s: float = setting(0.5, lo=0.01, hi=10.0, unit='s',
                                   doc='wait for VehicleCommandAck before a retry')
    command_retries: int = setting(2, lo=0, hi=10,
                                   doc='retransmissions of an unanswered command')
    max_tilt_rad: float = setting(0.6, lo=0.01, hi=1.5, unit='rad',
                                  doc='tilt limit of the attitude setpoint')
    yaw_ref_rad: float = setting(0.0, lo=-2 * math.pi, hi=2 * math.pi, unit='rad',
                                 doc='yaw reference in ENU when not holding the current yaw')
    hold_current_yaw: bool = setting(True, doc='hold the yaw measured when a command stream '
                                               'starts')

    def __post_init__(self) -> None:
        validate(self, Px4ConfigError)
        ns = self.fmu_namespace
        if ns and (not ns.startswith('/') or ns.endswith('/') or ' ' in ns):
            raise Px4ConfigError(f"fmu_namespace = {ns!r} must be '' or like '/px4_1'")
        if self.failsafe_timeout_s <= self.command_timeout_s:
            raise Px4ConfigError(
                f'failsafe_timeout_s = {self.failsafe_timeout_s} must be > command_timeout_s'
                f' = {self.command_timeout_s}')


def fmu_topic(namespace: str, direction: str, base: str, message_version: int = 0) -> str:
    """Return the uXRCE-DDS topic of ``base`` (``vehicle_status``), versioned as the client does.

    ``direction`` is ``'in'`` or ``'out'``; ``_v<N>`` is appended when the message's
    ``MESSAGE_VERSION`` is not 0 (v1.16 ``vehicle_status_v1``).
    """
    if direction not in ('in', 'out'):
        raise ValueError(f"direction = {direction!r} must be 'in' or 'out'")
    suffix = f'_v{int(message_version)}' if int(message_version) else ''
    return f'{namespace}/fmu/{direction}/{base}{suffix}'


@dataclass(frozen=True)
class AttitudeSetpoint:
    """The fields of one ``VehicleAttitudeSetpoint``: ``q_d`` (w, x, y, z) FRD -> NED."""

    q_d: Tuple[float, float, float, float]
    thrust_body: Tuple[float, float, float]


@dataclass(frozen=True)
class Command:
    """The fields of one ``VehicleCommand`` (``from_external`` is always true)."""

    command: int
    params: Tuple[float, ...]
    target_system: int
    target_component: int
    source_system: int
    source_component: int
    confirmation: int = 0
    from_external: bool = True


class Px4Wire(Protocol):
    """Where the session's ``/fmu/in`` messages go (the node's publishers; a list in tests)."""

    def offboard_mode(self) -> None:
        """Publish ``OffboardControlMode`` with ``attitude`` true."""

    def attitude_setpoint(self, sp: AttitudeSetpoint) -> None:
        """Publish ``VehicleAttitudeSetpoint``."""

    def command(self, cmd: Command) -> None:
        """Publish ``VehicleCommand``."""


def attitude_setpoint(q_ned_frd: np.ndarray, u: float) -> AttitudeSetpoint:
    """Return the setpoint of attitude ``q_ned_frd`` and normalised upward thrust ``u``."""
    q = [float(c) for c in q_ned_frd]
    return AttitudeSetpoint((q[0], q[1], q[2], q[3]), (0.0, 0.0, -float(u)))


def sample_of(q_ned_frd, omega_frd, timestamp_sample_us: int, rx_s: float
              ) -> Optional[AttitudeSample]:
    """Return the ENU/FLU sample of a PX4 attitude, or None for a bad quaternion / rate."""
    q = np.asarray(q_ned_frd, dtype=float).reshape(-1)
    if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 0.5:
        return None
    known = omega_frd is not None
    w = np.zeros(3) if omega_frd is None else np.asarray(omega_frd, dtype=float).reshape(-1)
    if w.shape != (3,) or not np.all(np.isfinite(w)):
        return None
    return AttitudeSample(quat_ned_frd_to_enu_flu(q), frd_to_flu(w) if known else w, rx_s,
                          timestamp_sample_us * 1e-3, omega_known=known)


@dataclass
class Px4Counters:
    """What the PX4 session received and sent."""

    rx_status: int = 0
    rx_attitude: int = 0
    rx_acks: int = 0
    rx_foreign: int = 0
    rx_corrupt: int = 0
    rx_stale: int = 0
    rx_flood: int = 0
    tx_offboard_mode: int = 0
    tx_setpoints: int = 0
    tx_hover_setpoints: int = 0
    tx_commands: int = 0


class Px4Session:
    """PX4 uXRCE-DDS session (module docstring). Not thread-safe.

    Args:
        config: session settings.
        thrust_model: newton <-> normalised thrust mapping.
        wire: where the ``/fmu/in`` messages go.
    """

    def __init__(self, config: Px4Config, thrust_model: ThrustModel, wire: Px4Wire) -> None:
        self.config = config
        self.thrust_model = thrust_model
        self.wire = wire
        self.counters = Px4Counters()
        self.watchdog = Watchdog(config.command_timeout_s, config.failsafe_timeout_s)
        self.autopilot = 'px4'
        self.target_system = int(config.target_system)
        self.armed = False
        self.nav_state: Optional[int] = None
        self.last_status_s: Optional[float] = None
        self.attitude: Optional[AttitudeSample] = None
        self.mode_request: Optional[CommandTicket] = None
        self.intent = False              # the hold rule's offboard intent (set by the shell)
        self.failsafe_requests = 0
        self._shaper = CommandShaper(thrust_model, config.max_tilt_rad, config.yaw_ref_rad,
                                     config.hold_current_yaw)
        self._hover = HoverLearner()
        self._stream = SetpointStream()
        self._prestream_until_s = -math.inf
        self._book = TicketBook()
        self._samples = SampleQueue()
        self._last_sample_us = 0
        self._link_alive = False
        self._settle = ModeSettle()

    # ----------------------------------------------------------------- status
    @property
    def link_alive(self) -> bool:
        """Return True while VehicleStatus arrives within ``link_timeout_s``."""
        return self._link_alive

    @property
    def mode(self) -> str:
        """Return PX4's mode name ('' before the first status)."""
        return '' if self.nav_state is None else nav_state_name(self.nav_state)

    @property
    def in_offboard(self) -> bool:
        """Return True in OFFBOARD (nav_state 14)."""
        return self.nav_state == NAV_STATE_OFFBOARD

    @property
    def offboard_mode(self) -> str:
        """Return 'OFFBOARD'."""
        return 'OFFBOARD'

    @property
    def failsafe_mode_name(self) -> str:
        """Return the hold the watchdog asks for."""
        return PX4_HOLD_MODES[self.config.failsafe_mode]

    @property
    def hold_mode_name(self) -> str:
        """Return the position hold that flies while nobody commands."""
        return PX4_HOLD_MODES[self.config.hold_mode]

    @property
    def hover_thrust_seen(self) -> Optional[float]:
        """Return the thrust PX4 hovers with in its own modes (None: not seen)."""
        return self._hover.value

    def streaming(self, now_s: float) -> bool:
        """Return True while the offboard stream is wanted (module docstring)."""
        return self._link_alive and (
            self.intent or self.in_offboard or now_s < self._prestream_until_s
            or self.watchdog.state is WatchdogState.ACTIVE)

    def stream_duration_s(self, now_s: float) -> float:
        """Return for how long the offboard stream has run without a gap > 0.5 s, s."""
        return self._stream.duration_s(now_s)

    def offboard_ready(self, now_s: float) -> bool:
        """Return True when OFFBOARD may be requested (the stream has run 1.2 s).

        Asking starts the pre-stream (for ``PRESTREAM_HOLD_S``): the exchange asks while it
        waits for it.
        """
        if not self._link_alive:
            return False
        self._prestream_until_s = max(self._prestream_until_s, now_s + PRESTREAM_HOLD_S)
        return self.stream_duration_s(now_s) >= PX4_PRESTREAM_S

    def status(self) -> LinkStatus:
        """Return a snapshot for ``fcu/state``."""
        c = self.counters
        counters = {
            'rx_status': c.rx_status, 'rx_attitude': c.rx_attitude, 'rx_acks': c.rx_acks,
            'rx_foreign': c.rx_foreign, 'rx_corrupt': c.rx_corrupt, 'rx_stale': c.rx_stale,
            'rx_flood': c.rx_flood, 'tx_offboard_mode': c.tx_offboard_mode,
            'tx_setpoints': c.tx_setpoints, 'tx_hover_setpoints': c.tx_hover_setpoints,
            'tx_commands': c.tx_commands, 'clamped_commands': self._shaper.clamped,
            'failsafe_requests': self.failsafe_requests,
        }
        return LinkStatus(self._link_alive, 'px4', self.target_system, self.armed, self.mode,
                          self.in_offboard, self.watchdog.state.value, counters)

    # ------------------------------------------------------------ /fmu/out
    def on_status(self, msg, now_s: float) -> bool:
        """Take a ``VehicleStatus``; return False when it was counted and ignored."""
        try:
            system_id, nav, arming = int(msg.system_id), int(msg.nav_state), \
                int(msg.arming_state)
        except (AttributeError, TypeError, ValueError):
            self.counters.rx_corrupt += 1
            return False
        if self.target_system == 0 and 1 <= system_id <= 255:
            self.target_system = system_id
        if system_id != self.target_system:
            self.counters.rx_foreign += 1
            return False
        self.counters.rx_status += 1
        self.armed = arming == ARMING_STATE_ARMED
        if self._settle.takes(nav, now_s):
            self.nav_state = nav
        self.last_status_s = now_s
        self._link_alive = True
        return True

    def on_attitude(self, msg, now_s: float, omega_frd=None) -> bool:
        """Take a ``VehicleAttitude`` (or, with its ``angular_velocity``, ``VehicleOdometry``).

        Returns:
            False when it was counted (corrupt, stale) and dropped.
        """
        try:
            ts = int(msg.timestamp_sample)
            q = msg.q
        except (AttributeError, TypeError, ValueError):
            self.counters.rx_corrupt += 1
            return False
        sample = sample_of(q, omega_frd, ts, now_s)
        if sample is None:
            self.counters.rx_corrupt += 1
            return False
        if ts <= 0 or ts <= self._last_sample_us:
            self.counters.rx_stale += 1
            return False
        if self._samples.push(sample):    # a flood: the oldest went, the newest is kept
            self.counters.rx_flood += 1
        self._last_sample_us = ts
        self.counters.rx_attitude += 1
        self.attitude = sample
        return True

    def on_ack(self, msg, now_s: float) -> bool:
        """Take a ``VehicleCommandAck``; return False when it is not for us."""
        try:
            command, result = int(msg.command), int(msg.result)
            to_system, to_component = int(msg.target_system), int(msg.target_component)
        except (AttributeError, TypeError, ValueError):
            self.counters.rx_corrupt += 1
            return False
        if (to_system, to_component) != (self.config.source_system,
                                         self.config.source_component):
            self.counters.rx_foreign += 1
            return False
        self.counters.rx_acks += 1
        ticket = self._book.answer(command, result, now_s)
        if ticket is not None and ticket.mode and ticket.accepted:
            self._mode_accepted(ticket.mode, now_s)
        return True

    def on_thrust(self, msg, now_s: float) -> None:
        """Take a ``VehicleThrustSetpoint``: PX4's own thrust while it flies (hover learning)."""
        try:
            u = -float(msg.xyz[2])
        except (AttributeError, TypeError, ValueError, IndexError):
            self.counters.rx_corrupt += 1
            return
        if self.armed:
            self._hover.observe(u, self.in_offboard, now_s)

    # ---------------------------------------------------------------- inputs
    def submit_force(self, f_enu_n: np.ndarray, now_s: float) -> bool:
        """Take a thrust vector command (N, ENU); True when a setpoint went out at once."""
        if not self._shaper.command(f_enu_n, self.attitude,
                                    self.watchdog.state is not WatchdogState.ACTIVE):
            return False
        self.watchdog.command(now_s)
        if not self._link_alive:
            return False
        self._send_setpoint(quat_enu_flu_to_ned_frd(self._shaper.q_enu), self._shaper.u, now_s)
        return True

    def request_arm(self, arm: bool, now_s: float) -> CommandTicket:
        """Send VehicleCommand 400; the ticket completes with the ack."""
        return self._send_command(VEHICLE_CMD_COMPONENT_ARM_DISARM,
                                  (1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0),
                                  'arm' if arm else 'disarm', now_s)

    def request_mode(self, mode: str, now_s: float) -> CommandTicket:
        """Send VehicleCommand 176 (DO_SET_MODE) for PX4 ``mode``.

        Raises:
            KeyError: for a mode ``uam_common.fcu.px4.PX4_MODES`` does not have.
        """
        p1, p2, p3 = set_mode_params(mode)
        ticket = self._send_command(VEHICLE_CMD_DO_SET_MODE, (p1, p2, p3, 0, 0, 0, 0),
                                    f'mode {mode}', now_s)
        ticket.mode = mode
        self.mode_request = ticket
        return ticket

    def request_offboard(self, enable: bool, now_s: float) -> CommandTicket:
        """Request OFFBOARD (the caller checks ``offboard_ready``), or the failsafe hold."""
        if enable:
            self._hover.offboard_requested(now_s)
        return self.request_mode('OFFBOARD' if enable else self.failsafe_mode_name, now_s)

    # ------------------------------------------------------------------ spin
    def spin(self, now_s: float) -> List[AttitudeSample]:
        """Do what is due at ``now_s``; return the attitude samples since the last spin."""
        samples = self._samples.take()
        self._link_alive = (self.last_status_s is not None
                            and now_s - self.last_status_s < self.config.link_timeout_s)
        if not self._link_alive:
            return samples
        state, entered_failsafe = self.watchdog.update(now_s)
        if entered_failsafe and self.in_offboard:
            self.failsafe_requests += 1
            self.request_mode(self.failsafe_mode_name, now_s)
        due = self._stream.due(now_s, self.config.setpoint_rate_hz)
        if self.streaming(now_s) and due:
            if state is WatchdogState.ACTIVE and self._shaper.q_enu is not None:
                self._send_setpoint(quat_enu_flu_to_ned_frd(self._shaper.q_enu),
                                    self._shaper.u, now_s)
            else:
                self._send_hover(now_s)
        self._service_tickets(now_s)
        return samples

    def send_last_words(self, now_s: float) -> None:
        """On shutdown: a level hover setpoint and, in offboard, the hold request."""
        if self.last_status_s is None:
            return
        if self.in_offboard:
            self._send_hover(now_s)
            self.request_mode(self.failsafe_mode_name, now_s)

    def close(self) -> None:
        """Nothing to close: the node owns the publishers."""

    # -------------------------------------------------------------- internals
    def _mode_accepted(self, mode: str, now_s: float) -> None:
        new = MODE_NAV_STATES[mode]
        self._settle.accepted(self.nav_state, new, now_s)
        self.nav_state = new

    def _send_hover(self, now_s: float) -> None:
        q_enu, u = self._shaper.hover(self.attitude,
                                      self.watchdog.state is WatchdogState.NO_COMMAND,
                                      self._hover.value)
        self._send_setpoint(quat_enu_flu_to_ned_frd(q_enu), u, now_s)
        self.counters.tx_hover_setpoints += 1

    def _send_setpoint(self, q_ned: np.ndarray, u: float, now_s: float) -> None:
        if not self.streaming(now_s):
            return
        self.wire.offboard_mode()
        self.counters.tx_offboard_mode += 1
        self.wire.attitude_setpoint(attitude_setpoint(q_ned, u))
        self.counters.tx_setpoints += 1
        self._stream.sent(now_s)

    def _send_command(self, command: int, params: Tuple[float, ...], label: str,
                      now_s: float) -> CommandTicket:
        ticket = self._book.issue(CommandTicket(command, tuple(float(p) for p in params), label,
                                                now_s))
        self._transmit(ticket, 0)
        return ticket

    def _transmit(self, ticket: CommandTicket, confirmation: int) -> None:
        cfg = self.config
        self.wire.command(Command(ticket.command, ticket.params, self.target_system,
                                  cfg.target_component, cfg.source_system,
                                  cfg.source_component, confirmation))
        self.counters.tx_commands += 1

    def _service_tickets(self, now_s: float) -> None:
        for ticket in self._book.retries(now_s, self.config.ack_timeout_s,
                                         self.config.command_retries):
            self._transmit(ticket, ticket.attempts - 1)
