"""The ``fcu/arm`` / ``fcu/offboard`` exchange of every bridge (pure; time passed in).

The services answer at once; the exchange is advanced by the node's timer, never in the
service callback (px4_ros_com's offboard example does the same): wait for the setpoint
pre-stream (the intent), send the command (through the session or the hold rule), wait for
its answer, then record the outcome in ``command`` (``label``, ``state`` ``pending`` |
``accepted`` | ``failed``, ``result``), where clients read it from ``fcu/state``.

``fcu/offboard true`` first asks the front-end's ``offboard_gate`` (the MAVLink bridge: the
autopilot's offboard-loss time, ``uam_common.fcu.offboard_loss``): a refusal is the
service's answer and no exchange starts, so the intent is not taken.
"""

from dataclasses import dataclass
import math
from typing import Callable, Dict, Optional, Tuple

from uam_common.fcu.authority import FlightAuthority, Flying
from uam_common.fcu.session import CommandTicket, FcuSession, PX4_PRESTREAM_S


@dataclass
class Exchange:
    """One fcu/arm or fcu/offboard exchange, advanced by the timer (never in the callback)."""

    label: str
    offboard: bool                  # the offboard intent (else arm / disarm)
    enable: bool
    stream_deadline_s: float = math.inf   # the intent: the PX4 pre-stream must be up by then
    ticket: Optional[CommandTicket] = None
    ack_deadline_s: float = math.inf
    sent: bool = False              # the command (or the intent) went out


def arm_exchange(arm: bool) -> Exchange:
    """Return the exchange of ``fcu/arm`` ``arm``."""
    return Exchange('arm' if arm else 'disarm', False, bool(arm))


def offboard_exchange(enable: bool, now_s: float) -> Exchange:
    """Return the exchange of ``fcu/offboard`` ``enable`` asked at ``now_s``."""
    return Exchange('offboard' if enable else 'offboard off', True, bool(enable),
                    stream_deadline_s=now_s + PX4_PRESTREAM_S + 0.5)


class ExchangeRunner:
    """Runs one exchange at a time over a session and its hold rule.

    Args:
        session: the bridge session (arm requests, link state, pre-stream).
        authority: the hold rule (the offboard intent).
        on_command: called after ``command`` changed (the shell publishes ``fcu/state``).
        on_finish: called with ``(ok, text)`` when an exchange ends (the shell logs it).
        on_events: called when the hold rule may have events to log.
        no_answer: the result text of an unanswered command (MAVLink: ``no COMMAND_ACK``).
        offboard_gate: asked at ``fcu/offboard true`` with the time; a text refuses it (the
            service's answer), None lets it go ahead. Only that request asks it.
    """

    def __init__(self, session: FcuSession, authority: FlightAuthority,
                 on_command: Callable[[], None], on_finish: Callable[[bool, str], None],
                 on_events: Callable[[], None], no_answer: str = 'no answer',
                 offboard_gate: Optional[Callable[[float], Optional[str]]] = None) -> None:
        self.session = session
        self.authority = authority
        self.pending: Optional[Exchange] = None
        self.command: Optional[Dict[str, str]] = None
        self._on_command = on_command
        self._on_finish = on_finish
        self._on_events = on_events
        self.no_answer = no_answer
        self.offboard_gate = offboard_gate

    def start(self, exchange: Exchange, now_s: float) -> Tuple[bool, str]:
        """Begin ``exchange`` unless the link is down, another one pends or the gate refuses.

        Returns:
            ``(success, message)`` for the service's answer.
        """
        if not self.session.link_alive:
            return False, 'autopilot link down'
        if self.pending is not None:
            return False, f'busy: {self.pending.label} is still pending'
        if exchange.offboard and exchange.enable and self.offboard_gate is not None:
            refusal = self.offboard_gate(now_s)
            if refusal:
                return False, refusal
        self.pending = exchange
        self._set_command(exchange.label, 'pending', 'requested')
        self.advance(now_s)
        return True, f'requested {exchange.label}'

    def advance(self, now_s: float) -> None:
        """One step of the pending exchange: wait for the stream, send, wait for the answer."""
        ex = self.pending
        if ex is None:
            return
        session = self.session
        if not ex.sent:
            if not session.link_alive:
                self._finish(False, 'autopilot link down')
                return
            if ex.offboard and ex.enable and not session.offboard_ready(now_s):
                # the intent is taken once PX4 would accept OFFBOARD at once: the
                # controller's first command must not wait for the 1 s pre-stream
                if now_s > ex.stream_deadline_s:
                    self._finish(False, 'setpoint stream not established, '
                                 'offboard intent not taken')
                return
            ex.sent = True
            ex.ack_deadline_s = now_s + self.ack_wait_s()
            if not ex.offboard:
                ex.ticket = session.request_arm(ex.enable, now_s)
                return
            # fcu/offboard is the intent: the hold flies until the controller commands
            ex.ticket = self.authority.set_intent(ex.enable, now_s)
            self._on_events()
            if ex.ticket is None:
                self._finish(True, self.intent_text())
            return
        if ex.ticket.done:
            ok = ex.ticket.accepted
            if ex.offboard and ex.enable and not ok:
                self.authority.drop_intent(f'{ex.ticket.label} refused')
                self._on_events()
            text = f'{ex.ticket.label}: {ex.ticket.result_text}'
            self._finish(ok, f'{self.intent_text()} ({text})' if ex.offboard and ok else text)
        elif now_s > ex.ack_deadline_s:
            if ex.offboard and ex.enable:
                self.authority.drop_intent(f'{ex.ticket.label}: {self.no_answer}')
                self._on_events()
            self._finish(False, f'{ex.ticket.label}: {self.no_answer}')

    def intent_text(self) -> str:
        """Return what the offboard intent means now, for the exchange's result."""
        auth = self.authority
        mode = self.session.mode
        if not auth.intent:
            return f'offboard intent withdrawn; {mode} flies'
        if auth.flying is Flying.OFFBOARD:
            return f'offboard intent taken; {mode}: the controller commands'
        return f'offboard intent taken; {mode} flies until the controller commands'

    def ack_wait_s(self) -> float:
        """Return how long an answer is waited for, retries included, s."""
        cfg = self.session.config
        return cfg.ack_timeout_s * (cfg.command_retries + 1) + 0.1

    def _set_command(self, label: str, state: str, result: str) -> None:
        self.command = {'label': label, 'state': state, 'result': result}
        self._on_command()

    def _finish(self, ok: bool, result: str) -> None:
        label = self.pending.label
        self.pending = None
        self._set_command(label, 'accepted' if ok else 'failed', result)
        self._on_finish(ok, f'fcu/{label}: {result}')
