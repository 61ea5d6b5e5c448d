"""What every bridge session shares, whatever wire it speaks (pure; every time passed in).

- ``Watchdog``/``WatchdogState``: freshness of the ``cmd/force`` stream (hover setpoint after
  ``command_timeout_s``, the hold after ``failsafe_timeout_s``);
- ``CommandTicket``: one outstanding autopilot command (MAVLink COMMAND_LONG, PX4
  VehicleCommand, a MAVROS service call), completed by its answer or a timeout; results are
  MAV_RESULT numbers, which PX4's ``VehicleCommandAck.VEHICLE_CMD_RESULT_*`` share;
- ``HoverLearner``: the thrust the autopilot holds the vehicle with while it flies it itself,
  low-passed, not learnt in offboard nor for ``HOVER_LEARN_HOLDOFF_S`` after an offboard
  request (the autopilot may echo our own setpoints then);
- ``SetpointStream``: for how long the setpoint stream has run without a gap (PX4 wants > 2 Hz
  for 1 s before it accepts offboard), and when the next periodic setpoint is due;
- ``CommandShaper``: the controller's thrust vector -> the attitude (FLU in ENU) and normalised
  thrust every bridge sends, the level hover setpoint, the held yaw, the clamp count;
- ``SampleQueue``: the attitude samples between two spins (a flood keeps the newest);
- ``ModeSettle``: an accepted mode change against a late report of the mode before it;
- ``TicketBook``: the outstanding commands (a newer one of the same command supersedes,
  an answer completes, retries and TIMEOUT after ``ack_timeout_s``);
- ``AttitudeSample``/``LinkStatus``: what a session reports to its node shell;
- ``FcuSession``: the protocol ``uam_common.fcu.authority.FlightAuthority``, the exchange of
  ``uam_common.fcu.exchange`` and the shell ``uam_common.ros.fcu_shell`` use.
"""

from dataclasses import dataclass, field
import enum
import math
from typing import Any, Dict, List, Optional, Protocol, Tuple

import numpy as np

from uam_common.geometry import quat_to_rot
from uam_common.thrust import thrust_vector_to_attitude, ThrustLimits
from uam_common.thrust_model import ThrustModel

# PX4 needs the setpoint stream above 2 Hz for about 1 s before it accepts OFFBOARD;
# the bridges wait 0.2 s longer so that link latency and jitter cannot make them early.
PX4_PRESTREAM_S = 1.2
# Longest gap between two setpoints that still counts as one continuous stream.
STREAM_GAP_S = 0.5
HOVER_SEEN_GAIN = 0.05   # low-pass of the autopilot's own thrust per sample
HOVER_LEARN_HOLDOFF_S = 2.0   # no learning this long after an offboard request
# An accepted mode change is the mode from its answer on; a report still showing the mode
# before it (sent before the switch, read after the answer) is not taken for this long.
MODE_SETTLE_S = 0.5
# Attitude samples kept between two spins; beyond that the oldest are dropped and counted.
MAX_SAMPLES_PER_SPIN = 8

# MAV_RESULT (and PX4 VehicleCommandAck.VEHICLE_CMD_RESULT_*) numbers and names.
RESULT_ACCEPTED = 0
RESULT_TEMPORARILY_REJECTED = 1
RESULT_DENIED = 2
RESULT_UNSUPPORTED = 3
RESULT_FAILED = 4
RESULT_IN_PROGRESS = 5
RESULT_NAMES = {
    RESULT_ACCEPTED: 'ACCEPTED',
    RESULT_TEMPORARILY_REJECTED: 'TEMPORARILY_REJECTED',
    RESULT_DENIED: 'DENIED',
    RESULT_UNSUPPORTED: 'UNSUPPORTED',
    RESULT_FAILED: 'FAILED',
    RESULT_IN_PROGRESS: 'IN_PROGRESS',
}
NO_ANSWER = -1


def result_name(result: int) -> str:
    """Return the name of a MAV_RESULT number (``RESULT_<n>`` for an unknown one)."""
    return RESULT_NAMES.get(int(result), f'RESULT_{int(result)}')


class WatchdogState(enum.Enum):
    """Freshness of the force command stream."""

    NO_COMMAND = 'no_command'  # none received yet: hover setpoint, no failsafe
    ACTIVE = 'active'          # fresh command: it is sent
    STALE = 'stale'            # older than command_timeout_s: level hover setpoint
    FAILSAFE = 'failsafe'      # older than failsafe_timeout_s: hold mode requested


class Watchdog:
    """Command watchdog; a pure state machine over the times it is given.

    ``update(now_s)`` returns ``(state, entered_failsafe)`` where ``entered_failsafe`` is True
    exactly once per loss of the command stream.
    """

    def __init__(self, command_timeout_s: float, failsafe_timeout_s: float) -> None:
        self.command_timeout_s = command_timeout_s
        self.failsafe_timeout_s = failsafe_timeout_s
        self.last_command_s: Optional[float] = None
        self.state = WatchdogState.NO_COMMAND

    def command(self, now_s: float) -> None:
        """Record a force command received at ``now_s``."""
        self.last_command_s = now_s
        self.state = WatchdogState.ACTIVE

    def update(self, now_s: float) -> Tuple[WatchdogState, bool]:
        """Advance to ``now_s``; return the state and whether FAILSAFE was just entered."""
        if self.last_command_s is None:
            return self.state, False
        age = now_s - self.last_command_s
        if age >= self.failsafe_timeout_s:
            new = WatchdogState.FAILSAFE
        elif age >= self.command_timeout_s:
            new = WatchdogState.STALE
        else:
            new = WatchdogState.ACTIVE
        entered = new is WatchdogState.FAILSAFE and self.state is not WatchdogState.FAILSAFE
        self.state = new
        return new, entered


@dataclass
class CommandTicket:
    """An outstanding autopilot command; ``result`` is set by its answer or by a timeout.

    ``result`` is the MAV_RESULT number (``None`` while pending, ``-1`` for no answer) and
    ``result_text`` its name ('ACCEPTED', 'DENIED', ..., 'TIMEOUT').
    """

    command: int
    params: Tuple[float, ...]
    label: str
    sent_s: float
    attempts: int = 1
    result: Optional[int] = None
    result_text: str = ''
    mode: str = ''          # a mode request: the mode it asks for

    @property
    def done(self) -> bool:
        """Return True once answered or timed out."""
        return self.result is not None

    @property
    def accepted(self) -> bool:
        """Return True when the autopilot answered ACCEPTED."""
        return self.result == RESULT_ACCEPTED

    def answer(self, result: int) -> None:
        """Complete the ticket with the autopilot's ``result``."""
        self.result = int(result)
        self.result_text = result_name(self.result)


class HoverLearner:
    """The normalised thrust the autopilot hovers with in its own modes (module docstring).

    ``value`` is None until the first sample; ``observe`` takes one thrust the autopilot
    flies with (a disarmed one reports 0: samples outside (0.02, 1) are ignored).
    """

    def __init__(self, gain: float = HOVER_SEEN_GAIN,
                 holdoff_s: float = HOVER_LEARN_HOLDOFF_S) -> None:
        self.gain = float(gain)
        self.holdoff_s = float(holdoff_s)
        self.value: Optional[float] = None
        self.offboard_requested_s = -math.inf

    def offboard_requested(self, now_s: float) -> None:
        """Note an offboard request: from here the autopilot may echo our setpoints."""
        self.offboard_requested_s = now_s

    def observe(self, u: float, in_offboard: bool, now_s: float) -> None:
        """Take the autopilot's thrust ``u`` (normalised) at ``now_s``."""
        own = not in_offboard and now_s - self.offboard_requested_s > self.holdoff_s
        if own and math.isfinite(u) and 0.02 < u < 1.0:
            h = self.value
            self.value = u if h is None else h + self.gain * (u - h)


class SetpointStream:
    """For how long setpoints have gone out without a gap > ``STREAM_GAP_S``."""

    def __init__(self) -> None:
        self.start_s: Optional[float] = None
        self.last_s = -math.inf
        self._last_spin_s = math.inf      # no spin yet: the first spin interval is 0

    def sent(self, now_s: float) -> None:
        """Note a setpoint sent at ``now_s``."""
        if now_s - self.last_s > STREAM_GAP_S or self.start_s is None:
            self.start_s = now_s
        self.last_s = now_s

    def duration_s(self, now_s: float) -> float:
        """Return for how long the stream has run without a gap > 0.5 s, s."""
        if self.start_s is None or now_s - self.last_s > STREAM_GAP_S:
            return 0.0
        return now_s - self.start_s

    def due(self, now_s: float, rate_hz: float) -> bool:
        """Return True when the periodic setpoint is due at this spin (call it at every spin).

        Due at the spin nearest to one period after the last setpoint (half a spin interval
        early at most): waiting for the first spin at or past it stretched the 20 ms period to
        22 ms with 2 ms spins and to 25 ms with the node's 5 ms timer.
        """
        period = 1.0 / rate_hz
        spin_dt = min(max(0.0, now_s - self._last_spin_s), period)
        self._last_spin_s = now_s
        return now_s - self.last_s + 0.5 * spin_dt >= period


class CommandShaper:
    """The controller's thrust vector -> the setpoint a bridge sends (module docstring).

    ``q_enu`` (w, x, y, z, the FLU body in ENU) and ``u`` (normalised) are the last command
    (``q_enu`` None before the first); ``clamped`` counts the commands the tilt, thrust or
    normalisation limits changed; the yaw is held at the heading measured when a command
    stream starts (``hold_current_yaw``) or at ``yaw_ref_rad``.
    """

    def __init__(self, thrust_model: ThrustModel, max_tilt_rad: float, yaw_ref_rad: float,
                 hold_current_yaw: bool) -> None:
        self.thrust_model = thrust_model
        self.limits = ThrustLimits(0.0, thrust_model.max_thrust_n, max_tilt_rad)
        self.yaw_ref_rad = float(yaw_ref_rad)
        self.hold_current_yaw = bool(hold_current_yaw)
        self.q_enu: Optional[np.ndarray] = None
        self.u = 0.0
        self.clamped = 0

    def latch_yaw(self, attitude: Optional['AttitudeSample']) -> None:
        """Hold the heading of ``attitude`` from now (with ``hold_current_yaw``)."""
        if self.hold_current_yaw and attitude is not None:
            r = quat_to_rot(attitude.q_enu_flu)
            self.yaw_ref_rad = float(math.atan2(r[1, 0], r[0, 0]))

    def command(self, f_enu_n: np.ndarray, attitude: Optional['AttitudeSample'],
                stream_starts: bool) -> bool:
        """Take a thrust vector (N, ENU); False (nothing taken) when it is not 3 finite numbers.

        ``stream_starts``: the first command of a stream (the watchdog not active): the yaw
        of ``attitude`` is latched first.
        """
        f = np.asarray(f_enu_n, dtype=float).reshape(-1)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            return False
        if stream_starts:
            self.latch_yaw(attitude)
        sp = thrust_vector_to_attitude(f, self.yaw_ref_rad, self.limits)
        u, u_clamped = self.thrust_model.to_normalized(sp.thrust_n)
        if u_clamped or sp.tilt_clamped or sp.thrust_clamped:
            self.clamped += 1
        self.q_enu = np.asarray(sp.q_wxyz, dtype=float)
        self.u = u
        return True

    def hover(self, attitude: Optional['AttitudeSample'], no_command: bool,
              hover_seen: Optional[float]) -> Tuple[np.ndarray, float]:
        """Return the level hover setpoint ``(q_enu, u)`` at the held yaw.

        ``no_command``: no command yet (the yaw of ``attitude`` is latched); ``u`` is the
        learnt ``hover_seen`` or the thrust model's hover thrust.
        """
        if no_command:
            self.latch_yaw(attitude)
        half = 0.5 * self.yaw_ref_rad
        q_enu = np.array([math.cos(half), 0.0, 0.0, math.sin(half)])
        return q_enu, hover_seen if hover_seen is not None else self.thrust_model.hover_thrust


class SampleQueue:
    """The attitude samples between two spins: at most ``limit``, the newest kept."""

    def __init__(self, limit: int = MAX_SAMPLES_PER_SPIN) -> None:
        self.limit = int(limit)
        self._items: List['AttitudeSample'] = []

    def push(self, sample: 'AttitudeSample') -> bool:
        """Add ``sample``; return True when the oldest was dropped to make room (a flood)."""
        flood = len(self._items) >= self.limit
        if flood:
            self._items.pop(0)
        self._items.append(sample)
        return flood

    def take(self) -> List['AttitudeSample']:
        """Return the samples since the last call and start anew."""
        items, self._items = self._items, []
        return items


class ModeSettle:
    """An accepted mode change against a late report of the mode before it (``MODE_SETTLE_S``).

    Modes are whatever the session compares (MAVLink custom mode, PX4 nav_state, a name).
    """

    def __init__(self, settle_s: float = MODE_SETTLE_S) -> None:
        self.settle_s = float(settle_s)
        self.before = None
        self.set_s = -math.inf

    def accepted(self, current, new, now_s: float) -> None:
        """Note that ``new`` was accepted at ``now_s`` while the mode was ``current``."""
        if new != current:
            self.before = current
            self.set_s = now_s

    def takes(self, reported, now_s: float) -> bool:
        """Return False for a report of the mode before an accepted change, within settle_s."""
        return not (reported == self.before and now_s - self.set_s < self.settle_s)


class TicketBook:
    """The outstanding commands of a session (``tickets``, pending first to last)."""

    def __init__(self) -> None:
        self.tickets: List[CommandTicket] = []

    def issue(self, ticket: CommandTicket) -> CommandTicket:
        """Add ``ticket``; a pending one of the same command is SUPERSEDED."""
        for old in self.tickets:
            if old.command == ticket.command and not old.done:
                old.result, old.result_text = NO_ANSWER, 'SUPERSEDED'
        self.tickets = [t for t in self.tickets if not t.done] + [ticket]
        return ticket

    def answer(self, command: int, result: int, now_s: float) -> Optional[CommandTicket]:
        """Complete the oldest pending ticket of ``command`` and return it.

        None when there is none, or for IN_PROGRESS (which restarts its timer).
        """
        for ticket in self.tickets:
            if ticket.command == command and not ticket.done:
                if result == RESULT_IN_PROGRESS:
                    ticket.sent_s = now_s
                    return None
                ticket.answer(result)
                return ticket
        return None

    def retries(self, now_s: float, ack_timeout_s: float, retries: int) -> List[CommandTicket]:
        """Return the tickets to send again now (``attempts`` and ``sent_s`` updated).

        One unanswered for ``ack_timeout_s`` is sent again ``retries`` times, then TIMEOUT;
        done tickets are dropped.
        """
        again = []
        for ticket in self.tickets:
            if ticket.done or now_s - ticket.sent_s < ack_timeout_s:
                continue
            if ticket.attempts > retries:
                ticket.result, ticket.result_text = NO_ANSWER, 'TIMEOUT'
                continue
            ticket.attempts += 1
            ticket.sent_s = now_s
            again.append(ticket)
        self.tickets = [t for t in self.tickets if not t.done]
        return again


@dataclass
class AttitudeSample:
    """One attitude of the autopilot converted to ENU/FLU.

    ``q_enu_flu`` (w, x, y, z) body attitude in ENU, ``omega_flu`` angular velocity in FLU
    (rad/s), ``rx_s`` the caller's time of receipt, ``time_boot_ms`` the autopilot's stamp
    of the sample (MAVLink ``time_boot_ms``; PX4 ``timestamp_sample`` / 1000), ``omega_known``
    False when the source carries no angular velocity (PX4 ``VehicleAttitude``: ``omega_flu``
    is zero and ``imu`` marks it unknown).
    """

    q_enu_flu: np.ndarray
    omega_flu: np.ndarray
    rx_s: float
    time_boot_ms: float
    omega_known: bool = True


@dataclass
class LinkStatus:
    """Snapshot of the session for ``fcu/state``."""

    link_alive: bool
    autopilot: str
    target_system: int
    armed: bool
    mode: str
    offboard: bool
    watchdog: str
    counters: Dict[str, int] = field(default_factory=dict)
    # the autopilot's offboard-loss time and its verdict (uam_common.fcu.offboard_loss), or
    # None where the stack cannot read it (PX4 uXRCE-DDS, MAVROS: docs/bridge.md)
    offboard_loss: Optional[Dict[str, Any]] = None


class SessionConfig(Protocol):
    """The settings the shared core reads from a session's configuration."""

    failsafe_timeout_s: float
    ack_timeout_s: float
    command_retries: int
    link_timeout_s: float


class FcuSession(Protocol):
    """One bridge session to an autopilot, whatever wire it speaks (module docstring)."""

    config: SessionConfig
    thrust_model: ThrustModel
    watchdog: Watchdog
    autopilot: str
    armed: bool
    target_system: int
    mode_request: Optional[CommandTicket]

    @property
    def link_alive(self) -> bool:
        """Return True while the autopilot is heard."""

    @property
    def mode(self) -> str:
        """Return the autopilot's mode name ('' before it is known)."""

    @property
    def in_offboard(self) -> bool:
        """Return True in the offboard mode."""

    @property
    def offboard_mode(self) -> str:
        """Return the name of the offboard mode."""

    @property
    def hold_mode_name(self) -> str:
        """Return the position hold that flies while nobody commands."""

    @property
    def failsafe_mode_name(self) -> str:
        """Return the hold the watchdog asks for."""

    @property
    def hover_thrust_seen(self) -> Optional[float]:
        """Return the learnt hover thrust (normalised) or None."""

    def offboard_ready(self, now_s: float) -> bool:
        """Return True when the offboard mode may be requested now."""

    def request_offboard(self, enable: bool, now_s: float) -> CommandTicket:
        """Request the offboard mode (or the failsafe hold)."""

    def request_mode(self, mode: str, now_s: float) -> CommandTicket:
        """Request ``mode``."""

    def request_arm(self, arm: bool, now_s: float) -> CommandTicket:
        """Arm or disarm."""

    def submit_force(self, f_enu_n: np.ndarray, now_s: float) -> bool:
        """Take a thrust vector command (N, ENU) and send it at once."""

    def spin(self, now_s: float) -> List[AttitudeSample]:
        """Do what is due at ``now_s``; return the new attitude samples."""

    def status(self) -> LinkStatus:
        """Return a snapshot for ``fcu/state``."""

    def send_last_words(self, now_s: float) -> None:
        """Send the last words: the hover setpoint and, in offboard, the hold request."""

    def close(self) -> None:
        """Close the session."""
