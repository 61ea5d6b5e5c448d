"""A stalled link between a drone stack and its autopilot (pure): the stand-ins' link fault.

On a vehicle the DDS stacks fall silent when the uXRCE-DDS agent or MAVROS' serial link to
the flight controller stalls: nothing comes out of ``/fmu/out`` (``/mavros/...``), what is
sent to ``/fmu/in`` (setpoints, commands) never reaches the autopilot, which flies on by
itself (its offboard-loss logic: PX4 ``COM_OF_LOSS_T`` -> AUTO.LOITER). The stand-ins
(``uam_sim.world.px4_frontend``, ``mavros_frontend``) own one :class:`LinkStall` each and ask
it at every message in and out; ``uam-graph --fault link:sim:...`` (or the bridge's name)
starts one through the sim's ``link_silent_s`` parameter.
"""

from dataclasses import dataclass
import math

MAX_STALL_S = 600.0


@dataclass
class LinkStallCounters:
    """What the stall did: stalls begun, messages dropped inbound, outbound not sent."""

    stalls: int = 0
    dropped_in: int = 0
    held_out: int = 0


class LinkStall:
    """Silence of a stand-in's link from ``start`` for ``for_s`` seconds (its clock, s)."""

    def __init__(self) -> None:
        self.until_s = -math.inf
        self.counters = LinkStallCounters()

    def start(self, now_s: float, for_s: float) -> None:
        """Stall the link for ``for_s`` s from ``now_s`` (0 ends a stall at once).

        Raises:
            ValueError: ``for_s`` not finite or outside [0, ``MAX_STALL_S``].
        """
        if not (math.isfinite(for_s) and 0.0 <= for_s <= MAX_STALL_S):
            raise ValueError(f'link stall of {for_s!r} s must be in [0, {MAX_STALL_S:g}] s')
        if for_s > 0.0:
            self.counters.stalls += 1
        self.until_s = now_s + for_s

    def active(self, now_s: float) -> bool:
        """Return True while the link is stalled at ``now_s``."""
        return now_s < self.until_s

    def drop_in(self, now_s: float) -> bool:
        """Return True (and count it) when a message arriving at ``now_s`` is lost."""
        if self.active(now_s):
            self.counters.dropped_in += 1
            return True
        return False

    def hold_out(self, now_s: float) -> bool:
        """Return True (and count it) when nothing may be sent at ``now_s``."""
        if self.active(now_s):
            self.counters.held_out += 1
            return True
        return False
