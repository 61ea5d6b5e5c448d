"""How a (re)started controller joins the flight it finds (DESIGN §8; pure, no rclpy).

A ``hybrid_controller`` restarted in flight (``uam-graph --respawn``, launch's
``respawn:=true``) must not come back IDLE as if the vehicle stood on the ground, nor take
the vehicle back by itself. It learns the vehicle's state from the bridge's ``fcu/state``
(latched: reliable + transient local, so a subscriber that joins late still gets the last
one) and decides its start mode on the first one that knows the vehicle (the bridge hears
the autopilot: :func:`knows_the_vehicle`) with :func:`start_mode`:

- the vehicle is armed -> HANDOVER, with a reason that says so ("restarted in flight: the
  vehicle is armed and in AUTO.LOITER; the autopilot's hold flies it"). In HANDOVER the
  controller commands nothing, so the bridge's hold rule leaves (or puts) the vehicle in the
  autopilot's hold; ``controller/start`` (or ``auto_resume``) resumes as after any
  hand-over;
- not armed -> IDLE, as on the ground. Without a bridge (``actuation: force``) no
  ``fcu/state`` comes and the controller stays IDLE.

Armed is the one signal the autopilot gives on every link: a controller started by hand on
a vehicle a pilot is flying comes up in HANDOVER too, which is what it should do there.
"""

from typing import Any, Mapping, Optional, Tuple

from uam_common.modes import Mode


def knows_the_vehicle(fcu_state: Any) -> bool:
    """Return True for an ``fcu/state`` that can decide: the bridge hears the autopilot.

    A bridge that has just (re)started publishes its state before the first heartbeat
    (``link_alive`` false, ``armed`` false): that one says nothing about the vehicle and
    the decision waits for the next.
    """
    return isinstance(fcu_state, Mapping) and fcu_state.get('link_alive') is True


def start_mode(fcu_state: Mapping[str, Any]) -> Optional[Tuple[Mode, str]]:
    """Return ``(HANDOVER, reason)`` for an armed vehicle, None to stay IDLE.

    Args:
        fcu_state: the decoded JSON of one ``fcu/state`` message (``armed``, ``mode``,
            ``flying``, ...; missing keys count as unknown).
    """
    if not isinstance(fcu_state, Mapping) or fcu_state.get('armed') is not True:
        return None
    mode = str(fcu_state.get('mode') or 'an unknown mode')
    flying = fcu_state.get('flying')
    if flying == 'offboard':
        who = 'the bridge hands it to the autopilot hold'
    else:
        who = "the autopilot's hold flies it"
    return Mode.HANDOVER, f'restarted in flight: the vehicle is armed and in {mode}; {who}'
