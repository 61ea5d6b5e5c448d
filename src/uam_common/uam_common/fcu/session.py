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
  for 1 s before it accepts offboard);
- ``AttitudeSample``/``LinkStatus``: what a session reports to its node shell;
- ``FcuSession``: the protocol ``uam_common.fcu.authority.FlightAuthority``, the exchange of
  ``uam_common.fcu.exchange`` and the shell ``uam_common.ros.fcu_shell`` use.
"""

from dataclasses import dataclass, field
import enum
import math
from typing import Dict, List, Optional, Protocol, Tuple

import numpy as np

from uam_common.thrust_model import ThrustModel

# PX4 needs the setpoint stream above 2 Hz for about 1 s before it accepts OFFBOARD;
# the bridges wait 0.2 s longer so that link latency and jitter cannot make them early.
PX4_PRESTREAM_S = 1.2
# Longest gap between two setpoints that still counts as one continuous stream.
STREAM_GAP_S = 0.5
HOVER_SEEN_GAIN = 0.05   # low-pass of the autopilot's own thrust per sample
HOVER_LEARN_HOLDOFF_S = 2.0   # no learning this long after an offboard request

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
