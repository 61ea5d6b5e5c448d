"""The autopilot's offboard-loss time against the limit for contact work (pure; time passed in).

docs/safety.md rule 16: when the link to the autopilot stalls, it flies the last setpoint for
its offboard-loss time (PX4 ``COM_OF_LOSS_T``, 1.0 s as shipped; ArduPilot ``GUID_TIMEOUT``,
3 s), then its hold. Near the blade that has to be 0.5 s at most; nothing on the vehicle
checked it, so an operator who forgot it flew with PX4's second. ``OffboardLossGate`` holds
what a session read of that parameter and answers, for ``fcu/offboard true`` only, whether
the offboard intent may be taken:

- the value known and <= ``max_offboard_loss_s``: yes;
- the value known and above it: ``refuse`` says no, naming the parameter, its value, the
  limit and how to set it; ``warn`` warns once and says yes;
- the value not known: while the session is still asking (``READ_TRIES`` requests,
  ``READ_PERIOD_S`` apart) ``refuse`` says ``not ready: ... not read yet``; after the last
  request went unanswered, or with a value that is not a time (NaN, negative: counted in
  ``bad_values``), it stays unknown and ``refuse`` keeps saying no, with what to do.
  A flight-test engineer expects a safety check to fail closed: the check exists for the
  operator who did not look, and an autopilot whose parameters do not come back (a router
  that filters PARAM_* messages, a lossy radio) is exactly the one nobody has looked at.
  Every refusal starts a new round of requests, so a link that lost the first ones heals
  on the next call; an engineer who checked the value by hand sets ``warn``.
  ``warn`` says yes with one warning;
- ``off`` (or ``max_offboard_loss_s`` <= 0): always yes; the value is still read and shown.

The gate only ever answers the operator's request for offboard. Nothing else the bridge
does asks it: a vehicle found in offboard (a bridge restarted in flight), the intent kept
through a hand-over (``resume_offboard``), the hold, the watchdog and the last words are
never switched or delayed by it.

Events (``take_events``: ``(warning, text)``) say each verdict once, for the node's log;
``diagnostics`` gives the ``/diagnostics`` key/values, ``status`` the ``fcu/state`` object.
"""

from dataclasses import dataclass
import enum
import math
from typing import Dict, List, Optional, Tuple, Union

from uam_common.errors import ConfigError
from uam_common.settings import setting, validate

CHECK_CHOICES = ('refuse', 'warn', 'off')
# The parameter that holds the offboard-loss time, per autopilot flavour (s, REAL32 on both).
PARAM_NAMES = {'px4': 'COM_OF_LOSS_T', 'ardupilot': 'GUID_TIMEOUT'}
# Where an operator sets it.
HOW_TO_SET = {
    'px4': 'QGroundControl Vehicle Setup > Parameters, or MAVProxy: param set COM_OF_LOSS_T',
    'ardupilot': 'Mission Planner Config > Full Parameter List, or MAVProxy: param set '
                 'GUID_TIMEOUT',
}
READ_PERIOD_S = 1.0     # a parameter request is repeated this often while unanswered
READ_TRIES = 5          # requests per round before the value counts as not answered


class OffboardLossConfigError(ConfigError):
    """An offboard-loss setting is invalid; the message names it."""


@dataclass(frozen=True)
class OffboardLossSettings:
    """How the bridge checks the autopilot's offboard-loss time (module docstring).

    Attributes:
        max_offboard_loss_s: the longest offboard-loss time accepted, s (docs/safety.md
            rule 16: 0.5 s for contact work); 0 or negative: no check.
        offboard_loss_check: ``refuse`` (``fcu/offboard true`` is refused above the limit or
            while the value is unknown), ``warn`` (a warning, then offboard) or ``off``.
    """

    max_offboard_loss_s: float = setting(
        0.5, lo=-1.0, hi=60.0, unit='s',
        doc='longest autopilot offboard-loss time (PX4 COM_OF_LOSS_T, ArduPilot '
            'GUID_TIMEOUT) accepted for fcu/offboard true (docs/safety.md rule 16); 0 or '
            'negative: no check')
    offboard_loss_check: str = setting(
        'refuse', choices=CHECK_CHOICES,
        doc='refuse (fcu/offboard true refused above max_offboard_loss_s or while the value '
            'is unknown) | warn (a warning, offboard allowed) | off')

    def __post_init__(self) -> None:
        validate(self, OffboardLossConfigError)

    @property
    def checking(self) -> bool:
        """Return True when the value gates ``fcu/offboard true`` (or warns)."""
        return self.offboard_loss_check != 'off' and self.max_offboard_loss_s > 0.0


class ReadState(str, enum.Enum):
    """Where the read of the parameter stands."""

    NOT_ASKED = 'not asked'       # no autopilot yet
    READING = 'reading'           # requests going out, no usable answer yet
    KNOWN = 'known'               # a valid value arrived (it may be re-read meanwhile)
    NO_ANSWER = 'no answer'       # READ_TRIES requests went unanswered
    BAD = 'bad value'             # the last answer was not a time (NaN, negative)


class OffboardLossGate:
    """The offboard-loss time read from the autopilot and its verdict (module docstring)."""

    def __init__(self, settings: OffboardLossSettings = OffboardLossSettings()) -> None:
        self.settings = settings
        self.param = ''
        self.flavour = ''
        self.value_s: Optional[float] = None
        self.state = ReadState.NOT_ASKED
        self.bad_values = 0
        self.requests = 0            # PARAM_REQUEST_READ (or the stack's) sent, in all
        self.tries = 0               # in the current round
        self._reading = False
        self._next_try_s = math.inf
        self._last_bad: Optional[float] = None
        self._said = ''
        self._events: List[Tuple[bool, str]] = []

    # ------------------------------------------------------------ the session's side
    def begin(self, flavour: str, now_s: float) -> None:
        """Start a round of requests for ``flavour``'s parameter (a known value is kept)."""
        if flavour not in PARAM_NAMES:
            return
        self.flavour = flavour
        self.param = PARAM_NAMES[flavour]
        self.tries = 0
        self._reading = True
        self._next_try_s = now_s
        if self.state is ReadState.NOT_ASKED:
            self.state = ReadState.READING

    @property
    def started(self) -> bool:
        """Return True once a round was begun (the autopilot's flavour is known)."""
        return bool(self.param)

    def due(self, now_s: float) -> bool:
        """Return True when a request is to go out now (the caller sends it).

        After ``READ_TRIES`` unanswered requests of a round, the round ends: a value read
        before stays; without one the state becomes ``NO_ANSWER`` (said once).
        """
        if not self._reading or now_s < self._next_try_s:
            return False
        if self.tries >= READ_TRIES:
            self._reading = False
            self._next_try_s = math.inf
            if self.state is ReadState.READING:
                self.state = ReadState.NO_ANSWER
                self._say()
            return False
        self.tries += 1
        self.requests += 1
        self._next_try_s = now_s + READ_PERIOD_S
        return True

    def take(self, value: float, now_s: float) -> None:
        """Take a value of the parameter the autopilot sent (an answer or its broadcast), s.

        NaN, infinite or negative: counted in ``bad_values``, the value becomes unknown.
        """
        self._reading = False
        self._next_try_s = math.inf
        v = float(value)
        if not math.isfinite(v) or v < 0.0:
            self.bad_values += 1
            self._last_bad = v
            self.value_s = None
            self.state = ReadState.BAD
        else:
            self.value_s = v
            self.state = ReadState.KNOWN
        self._say()

    # -------------------------------------------------------------- the verdict
    @property
    def verdict(self) -> str:
        """Return ``off``, ``ok``, ``over`` (above the limit) or ``unknown``."""
        if not self.settings.checking:
            return 'off'
        if self.state is not ReadState.KNOWN:
            return 'unknown'
        return 'ok' if self.value_s <= self.settings.max_offboard_loss_s else 'over'

    def refusal(self, now_s: float) -> Optional[str]:
        """Return why ``fcu/offboard true`` is refused now, or None when it may go ahead.

        A refusal (``refuse``, the value above the limit or unknown) starts a new round of
        requests unless one runs, so the next call sees a value changed since.
        """
        verdict = self.verdict
        if verdict in ('off', 'ok') or self.settings.offboard_loss_check != 'refuse':
            return None
        reading = self._reading
        if not reading and self.flavour:
            self.begin(self.flavour, now_s)
        if verdict == 'over':
            return (f'offboard refused: {self.param} on the autopilot is {self.value_s:.2f} s, '
                    f'above max_offboard_loss_s {self.settings.max_offboard_loss_s:.2f} s: '
                    f'after a link stall it flies the last setpoint blind that long '
                    f'(docs/safety.md rule 16). Set {self.param} to '
                    f'{self.settings.max_offboard_loss_s:g} s or less ({self._how()}) and '
                    f'call fcu/offboard again (the bridge reads it again now), or start the '
                    f'bridge with offboard_loss_check:=warn')
        if self.state is ReadState.NOT_ASKED:
            return 'not ready: no autopilot heartbeat yet, its offboard-loss time is not read'
        if self.state is ReadState.READING:
            return (f'not ready: {self.param} not read yet (request {self.tries} of '
                    f'{READ_TRIES}); offboard_loss_check is refuse')
        return (f'offboard refused: {self._unknown_text()}, so the offboard-loss time of the '
                f'autopilot is unknown (docs/safety.md rule 16); the bridge asks again now: call '
                f'fcu/offboard again, or, having checked {self.param} <= '
                f'{self.settings.max_offboard_loss_s:g} s on the autopilot, start the bridge '
                f'with offboard_loss_check:=warn')

    def take_events(self) -> List[Tuple[bool, str]]:
        """Return the ``(warning, text)`` events since the last call, for the node's log."""
        events, self._events = self._events, []
        return events

    def diagnostics(self) -> List[Tuple[str, str]]:
        """Return the ``/diagnostics`` key/values: ``offboard_loss_s``, ``offboard_loss_check``."""
        value = 'unknown' if self.value_s is None else f'{self.value_s:.3f}'
        return [('offboard_loss_s', value), ('offboard_loss_check', self._verdict_text())]

    def status(self) -> Dict[str, Union[str, float, int, None]]:
        """Return the ``fcu/state`` object ``offboard_loss``."""
        return {'param': self.param, 'value_s': self.value_s, 'state': self.state.value,
                'max_s': self.settings.max_offboard_loss_s,
                'check': self.settings.offboard_loss_check, 'verdict': self.verdict,
                'bad_values': self.bad_values}

    # ------------------------------------------------------------------ internals
    def _how(self) -> str:
        how = HOW_TO_SET.get(self.flavour)
        return f'{how} {self.settings.max_offboard_loss_s:g}' if how else 'the autopilot'

    def _unknown_text(self) -> str:
        if self.state is ReadState.BAD:
            return (f'the autopilot answered {self.param} = {self._last_bad!r}, not a time '
                    f'({self.bad_values} bad value{"s" if self.bad_values != 1 else ""} so far)')
        return (f'the autopilot did not answer PARAM_REQUEST_READ {self.param} '
                f'({READ_TRIES} requests, {READ_PERIOD_S:g} s apart)')

    def _verdict_text(self) -> str:
        check = self.settings.offboard_loss_check
        limit = self.settings.max_offboard_loss_s
        if not self.settings.checking:
            known = '' if self.value_s is None else f'; {self.param} {self.value_s:.2f} s'
            return f'off: not checked{known}'
        if self.state is ReadState.NOT_ASKED:
            return f'{check}: no autopilot yet'
        if self.state is ReadState.READING:
            return f'{check}: {self.param} not read yet'
        if self.state in (ReadState.NO_ANSWER, ReadState.BAD):
            return f'{check}: unknown: {self._unknown_text()}'
        if self.value_s <= limit:
            return f'ok: {self.param} {self.value_s:.2f} s <= {limit:.2f} s'
        return f'{check}: {self.param} {self.value_s:.2f} s > {limit:.2f} s'

    def _say(self) -> None:
        """Log the verdict once per change (a warning above the limit or unknown)."""
        text = self._verdict_text()
        if text == self._said:
            return
        self._said = text
        verdict = self.verdict
        warning = verdict in ('over', 'unknown')
        what = {'refuse': 'fcu/offboard true is refused',
                'warn': 'offboard_loss_check is warn: offboard is allowed anyway'}
        if verdict == 'over':
            text = (f'{self.param} on the autopilot is {self.value_s:.2f} s, above '
                    f'max_offboard_loss_s {self.settings.max_offboard_loss_s:.2f} s (after a '
                    f'link stall it flies the last setpoint blind that long, docs/safety.md '
                    f'rule 16): {what[self.settings.offboard_loss_check]}; set {self.param} '
                    f'({self._how()})')
        elif verdict == 'unknown':
            text = (f'{self._unknown_text()}: the offboard-loss time is unknown; '
                    f'{what[self.settings.offboard_loss_check]}')
        elif verdict == 'ok':
            text = (f'{self.param} on the autopilot is {self.value_s:.2f} s (max_offboard_loss_s '
                    f'{self.settings.max_offboard_loss_s:.2f} s): ok')
        else:
            known = 'unknown' if self.value_s is None else f'{self.value_s:.2f} s'
            text = f'{self.param} on the autopilot is {known}; offboard_loss_check is off'
        self._events.append((warning, text))
