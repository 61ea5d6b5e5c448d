"""Who flies the vehicle: the bridges' hold rule (DESIGN §8; pure, no rclpy, time passed in).

Nobody flies the vehicle open loop. ``FlightAuthority.step(now_s)`` decides whether the
autopilot's own position hold or the controller's commands (the offboard mode) fly the
vehicle, and asks the autopilot for that mode through the bridge's session (any
``uam_common.fcu.session.FcuSession``: MAVLink, PX4 uXRCE-DDS, MAVROS):

- ``fcu/offboard true`` is an *intent* (:meth:`FlightAuthority.set_intent`): the autopilot
  is put in (or left in) its position hold (``hold_mode``: PX4 AUTO.LOITER, ArduPilot
  LOITER) while the bridge's setpoint stream runs on (hover setpoints, not flown: the
  autopilot is in its hold), so PX4's "> 2 Hz for 1 s before OFFBOARD" is met long before
  it matters;
- the controller commands (``controller/mode`` names a mode of ``uam_common.modes.FLOWN``,
  or none was ever heard, and ``cmd/force`` is fresh): the offboard mode is requested at
  once, and the commands are flown from its COMMAND_ACK on;
- the commands stop: the hold again. ``failsafe_mode`` when commanding was lost (the
  controller handed over, or ``cmd/force`` stopped for ``failsafe_timeout_s`` while the
  controller was commanding or is gone), ``hold_mode`` when the controller is done with the
  vehicle (IDLE, DONE, TEACH without commands);
- the intent ends with ``fcu/offboard false``, a disarm, a mode somebody else chose (a mode
  change the bridge did not ask for, to anything but the offboard mode or a hold: the pilot
  took over), and, with ``resume_offboard`` False, with a hand-over. When the autopilot
  leaves offboard for a hold by itself (PX4's offboard-loss failsafe), the bridge does not
  ask for offboard again until the controller has stopped commanding and starts anew.
- A bridge (re)started on an armed vehicle reads the mode from the heartbeat and switches
  nothing because it started. Found in the offboard mode, that is the intent (somebody
  asked for it): fresh commands keep flying, and with none for ``failsafe_timeout_s`` after
  the first heartbeat the hold is requested, as the watchdog does for a stream that
  stopped. Found in a hold, it leaves the hold flying; the operator gives the intent again.

``Flying`` says who flies now (``fcu/state`` ``flying``): ``none`` (disarmed or no link),
``hold`` (armed, the autopilot flies in a mode of its own) or ``offboard``.
"""

import enum
import math
from typing import List, Optional, Tuple

from uam_common.fcu.session import CommandTicket, FcuSession, WatchdogState
from uam_common.modes import controller_mode_name, FLOWN, Mode

RETRY_S = 1.0           # a mode request that failed is sent again after this, s
REQUEST_WINDOW_S = 5.0  # a mode change within this of our request for it is ours, s


class Flying(str, enum.Enum):
    """Who flies the vehicle (str-valued: the text of ``fcu/state`` ``flying``)."""

    NONE = 'none'          # disarmed, or no autopilot link
    HOLD = 'hold'          # the autopilot's own mode (its position hold) flies it
    OFFBOARD = 'offboard'  # the controller's commands are flown


class FlightAuthority:
    """The hold rule over one ``FcuSession`` (see the module docstring). Not thread-safe.

    Args:
        link: the bridge session (its watchdog, mode, armed state and mode requests).
        resume_offboard: keep the intent through a hand-over, so that the controller's next
            commands (``controller/start``, ``auto_resume``) are flown again.

    Attributes:
        intent: the operator's offboard intent.
        controller_mode: the last ``controller/mode`` name (None: none heard yet).
        want, reason: the last decision (``Flying``) and why.
        events: log lines of what the rule did, taken by :meth:`take_events`.
        offboard_requests, hold_requests: mode requests sent.
    """

    def __init__(self, link: FcuSession, resume_offboard: bool = True) -> None:
        self.link = link
        self.resume_offboard = bool(resume_offboard)
        self.intent = False
        self.controller_mode: Optional[str] = None
        self.want = Flying.NONE
        self.reason = 'no autopilot link'
        self.events: List[str] = []
        self.offboard_requests = 0
        self.hold_requests = 0
        self._blocked = False        # left offboard by itself: not asked again this episode
        self._seen_mode: Optional[str] = None
        self._seen_armed = False
        self._link_up_s: Optional[float] = None
        self._last_request: Tuple[str, float] = ('', -math.inf)
        self._first_command_s: Optional[float] = None

    # ----------------------------------------------------------------- state
    @property
    def flying(self) -> Flying:
        """Return who flies the vehicle now."""
        link = self.link
        if not link.link_alive or not link.armed:
            return Flying.NONE
        return Flying.OFFBOARD if link.in_offboard else Flying.HOLD

    def take_events(self) -> List[str]:
        """Return the log lines since the last call and forget them."""
        out, self.events = self.events, []
        return out

    def _holds(self) -> Tuple[str, ...]:
        return tuple(m for m in (self.link.hold_mode_name, self.link.failsafe_mode_name) if m)

    def _commanding(self) -> bool:
        return self.controller_mode is None or self.controller_mode in FLOWN

    def _command_age_s(self, now_s: float) -> float:
        """Return the age of the last command, counted from the first heartbeat at most."""
        last = self.link.watchdog.last_command_s
        since = max(-math.inf if last is None else last,
                    -math.inf if self._link_up_s is None else self._link_up_s)
        return now_s - since

    # ----------------------------------------------------------------- inputs
    def set_intent(self, on: bool, now_s: float) -> Optional[CommandTicket]:
        """Take (``on``) or withdraw the operator's offboard intent (``fcu/offboard``).

        Returns:
            The hold-mode request this sent (its COMMAND_ACK completes the exchange), or
            None when the autopilot already is where the rule wants it.

        Raises:
            RuntimeError: before the autopilot flavour is known (no heartbeat yet).
        """
        link = self.link
        if not link.autopilot:
            raise RuntimeError('autopilot flavour unknown: no heartbeat yet')
        self.intent = bool(on)
        self._blocked = False
        self.events.append('offboard intent ' + (
            'taken: the autopilot hold flies until the controller commands' if on
            else 'withdrawn: the autopilot hold flies'))
        self._first_command_s = None
        if on and (link.in_offboard or link.mode in self._holds()):
            self._decide(now_s)
            return None
        if not on and link.mode in self._holds():
            self._decide(now_s)
            return None
        return self._request(link.hold_mode_name, now_s, 'fcu/offboard')

    def drop_intent(self, why: str) -> None:
        """End the offboard intent without a mode request (``why`` goes to the events)."""
        if self.intent:
            self.intent = False
            self.events.append(f'offboard intent ended: {why}')

    def on_controller_mode(self, text: str, now_s: float) -> None:
        """Take a ``controller/mode`` message and apply the rule at once."""
        mode = controller_mode_name(text)
        if mode == self.controller_mode:
            return
        self.controller_mode = mode
        if mode == Mode.HANDOVER:
            self.events.append(f'controller handed over ({text}); the autopilot is in '
                               f'{self.link.mode or "no mode"}')
            if not self.resume_offboard and self.intent:
                self.intent = False
                self.events.append('offboard intent ended by the hand-over '
                                   '(resume_offboard false)')
        self.step(now_s)

    # ------------------------------------------------------------------ rule
    def step(self, now_s: float) -> Flying:
        """Observe the autopilot, decide who flies and request the mode; return ``want``."""
        link = self.link
        if not link.link_alive or not link.autopilot:
            self.want, self.reason = Flying.NONE, 'no autopilot link'
            return self.want
        self._observe(now_s)
        mode = self._decide(now_s)
        if mode and mode != link.mode:
            self._request(mode, now_s, self.reason)
        return self.want

    def _observe(self, now_s: float) -> None:
        """Notice the first heartbeat, a disarm and mode changes the bridge did not ask for."""
        link = self.link
        mode, armed = link.mode, link.armed
        if self._link_up_s is None:
            self._link_up_s = now_s
            if armed:
                self.events.append(f'started on an armed vehicle in {mode}: the mode is '
                                   'read, not switched')
                if link.in_offboard:
                    self.intent = True
                    self.events.append(f'{mode} found: taken as the offboard intent')
        elif self._seen_armed and not armed and self.intent:
            self.intent = False
            self.events.append('disarmed: offboard intent ended')
        elif armed and mode != self._seen_mode and self._seen_mode is not None:
            req = link.mode_request
            ours = (req is not None and req.mode == mode and now_s - req.sent_s
                    < REQUEST_WINDOW_S and req.result_text not in ('TIMEOUT', 'SUPERSEDED'))
            if ours and mode == link.offboard_mode and self._first_command_s is not None:
                self.events.append(f"{mode}: the controller's commands fly, "
                                   f'{1000.0 * (now_s - self._first_command_s):.0f} ms after '
                                   'its first command')
            if not ours and mode in self._holds() and self._seen_mode == link.offboard_mode:
                self._blocked = True
                self.events.append(f'the autopilot left {self._seen_mode} for {mode} by itself: '
                                   'offboard is not asked again until the controller '
                                   'commands anew')
            elif not ours and mode != link.offboard_mode and mode not in self._holds() \
                    and self.intent:
                self.intent = False
                self.events.append(f'the autopilot switched to {mode} (not asked by the '
                                   'bridge: a pilot): offboard intent ended')
        self._seen_mode, self._seen_armed = mode, armed

    def _decide(self, now_s: float) -> str:
        """Set ``want``/``reason``; return the autopilot mode to ask for ('' = none)."""
        link = self.link
        age = self._command_age_s(now_s)
        fresh = link.watchdog.state is WatchdogState.ACTIVE
        flowing = age < link.config.failsafe_timeout_s   # from the first heartbeat at most
        if not fresh or not self._commanding():
            self._blocked = False            # the commanding episode is over
            self._first_command_s = None
        if not link.armed:
            self.want, self.reason = Flying.NONE, 'disarmed'
            return ''
        if self.controller_mode == Mode.HANDOVER:
            self.want, self.reason = Flying.HOLD, 'the controller handed over'
            return link.failsafe_mode_name if link.in_offboard else ''
        if not self._commanding():
            self.want = Flying.HOLD
            self.reason = f'the controller is in {self.controller_mode}: it does not command'
            return self._hold_mode_for(link.hold_mode_name)
        if link.in_offboard:
            if flowing:
                self.want, self.reason = Flying.OFFBOARD, 'the controller commands'
                return ''
            self.want = Flying.HOLD
            # no live figure here: the reason is part of fcu/state's change key
            self.reason = (f'no cmd/force for failsafe_timeout_s = '
                           f'{link.config.failsafe_timeout_s:g} s')
            return link.failsafe_mode_name
        if fresh and self.intent and not self._blocked:
            self.want, self.reason = Flying.OFFBOARD, 'the controller commands'
            if self._first_command_s is None:
                self._first_command_s = now_s
            return link.offboard_mode
        self.want = Flying.HOLD
        if fresh and not self.intent:
            self.reason = 'cmd/force without the offboard intent (fcu/offboard true)'
        elif fresh:
            self.reason = 'the autopilot left offboard by itself: waiting for a new start'
        else:
            self.reason = 'no command: the autopilot hold flies'
        return self._hold_mode_for(link.hold_mode_name)

    def _hold_mode_for(self, mode: str) -> str:
        """Return ``mode`` when the rule must put the autopilot there, else ''."""
        link = self.link
        if link.in_offboard:
            return mode
        if self.intent and link.mode not in self._holds():
            return mode
        return ''

    def _request(self, mode: str, now_s: float, why: str) -> Optional[CommandTicket]:
        """Ask for ``mode`` unless the same request is pending or failed < RETRY_S ago."""
        link = self.link
        if not mode:
            return None
        req = link.mode_request
        if req is not None and req.mode == mode and not req.done:
            return None
        last_mode, last_s = self._last_request
        if last_mode == mode and now_s - last_s < RETRY_S:
            return None
        if mode == link.offboard_mode:
            if not link.offboard_ready(now_s):
                return None
            ticket = link.request_offboard(True, now_s)
            self.offboard_requests += 1
            lag = '' if self._first_command_s is None else \
                f' {1000.0 * (now_s - self._first_command_s):.0f} ms after its first command'
            self.events.append(f'requesting {mode}: {why}{lag}')
        else:
            ticket = link.request_mode(mode, now_s)
            self.hold_requests += 1
            self.events.append(f'requesting {mode}: {why}')
        self._last_request = (mode, now_s)
        return ticket
