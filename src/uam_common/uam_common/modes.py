"""The controller's modes, one enum for every package (docs/design.md §8; pure, no rclpy).

``Mode`` is str-valued: a member equals its text (``Mode.HOLD == 'HOLD'``), formats as it
(``f'{Mode.HOLD}'`` and ``str(Mode.HOLD)`` give ``'HOLD'``) and serialises as it (JSON, the
``controller/mode`` text ``'<MODE>: <reason>'``, bags, the ``mode`` array of a run), so the
enum changes no topic, file or log. The controller (``uam_control.controller``) runs the
machine; the bridges (``uam_common.fcu.authority``) and the simulator read its mode from
``controller/mode`` and compare against these members, never against literals.

The two sets beside it answer different questions and differ on purpose:

- ``COMMANDING``: the modes in which the controller's step produces a thrust command
  (DONE hovers at the retreat depth; TEACH commands nothing unless ``teach_hold``);
- ``FLOWN``: the modes in which a bridge flies the controller's commands in the offboard
  mode (TEACH with ``teach_hold``'s hover; DONE is over: the autopilot's hold flies it).
"""

import enum
from typing import Tuple


class Mode(str, enum.Enum):
    """The hybrid controller's modes (str-valued: the text of ``controller/mode``)."""

    IDLE = 'IDLE'
    POSITIONING = 'POSITIONING'
    CONTACT = 'CONTACT'
    SLIDING = 'SLIDING'
    RETREAT = 'RETREAT'
    DONE = 'DONE'
    TEACH = 'TEACH'
    HOLD = 'HOLD'
    HANDOVER = 'HANDOVER'

    def __str__(self) -> str:
        """Return the mode's text (``'HOLD'``, not ``'Mode.HOLD'``)."""
        return self.value


MODES: Tuple[Mode, ...] = tuple(Mode)
# the controller's step commands the vehicle (uam_control.controller)
COMMANDING: Tuple[Mode, ...] = (Mode.POSITIONING, Mode.CONTACT, Mode.SLIDING, Mode.RETREAT,
                                Mode.DONE, Mode.HOLD)
# a bridge flies the controller's commands (offboard; uam_common.fcu.authority)
FLOWN: Tuple[Mode, ...] = (Mode.POSITIONING, Mode.CONTACT, Mode.SLIDING, Mode.RETREAT,
                           Mode.HOLD, Mode.TEACH)
# a run with faults waits through these (HOLD too: the controller bounds it itself)
FLYING: Tuple[Mode, ...] = (Mode.POSITIONING, Mode.CONTACT, Mode.SLIDING, Mode.RETREAT,
                            Mode.HOLD)


def controller_mode_name(text: str) -> str:
    """Return the mode name of a ``controller/mode`` text ``'<MODE>: <reason>'``."""
    return text.split(':', 1)[0].strip()
