"""The ``fcu/state`` JSON of every bridge (pure): the same keys whatever the drone stack.

Keys: ``link_alive``, ``autopilot``, ``target_system``, ``armed``, ``mode``, ``offboard``,
``watchdog``, ``command`` (the last ``fcu/arm`` / ``fcu/offboard`` exchange, null before the
first), ``flying``, ``offboard_intent``, ``wants``, ``rule``, ``offboard_loss`` (the
autopilot's offboard-loss time and the check's verdict, ``uam_common.fcu.offboard_loss``; null
where the stack cannot read it) and ``counters`` (the session's, plus ``bad_commands``,
``offboard_requests``, ``hold_requests``).
"""

import json
from typing import Any, Dict, Optional

from uam_common.fcu.authority import FlightAuthority
from uam_common.fcu.session import FcuSession, LinkStatus


def session_key(session: FcuSession, command: Optional[Dict[str, str]],
                auth: FlightAuthority) -> tuple:
    """Return what, when it changes, makes the shell publish ``fcu/state`` at once.

    Read off the session without building its status (the counters) or any JSON: the shell
    compares it every tick. ``command`` is compared by value (the exchange replaces it, it
    never edits it in place).
    """
    return (session.link_alive, session.autopilot, session.armed, session.mode,
            session.watchdog.state, command, auth.flying, auth.intent, auth.want, auth.reason)


def state_body(st: LinkStatus, command: Optional[Dict[str, str]], auth: FlightAuthority,
               bad_commands: int) -> Dict[str, Any]:
    """Return the ``fcu/state`` object (module docstring)."""
    return {'link_alive': st.link_alive, 'autopilot': st.autopilot,
            'target_system': st.target_system, 'armed': st.armed, 'mode': st.mode,
            'offboard': st.offboard, 'watchdog': st.watchdog, 'command': command,
            'flying': auth.flying.value, 'offboard_intent': auth.intent,
            'wants': auth.want.value, 'rule': auth.reason, 'offboard_loss': st.offboard_loss,
            'counters': dict(st.counters, bad_commands=bad_commands,
                             offboard_requests=auth.offboard_requests,
                             hold_requests=auth.hold_requests)}


def state_text(st: LinkStatus, command: Optional[Dict[str, str]], auth: FlightAuthority,
               bad_commands: int) -> str:
    """Return the ``fcu/state`` JSON text (keys sorted)."""
    return json.dumps(state_body(st, command, auth, bad_commands), sort_keys=True)
