"""PX4's mode and command numbers, shared by every PX4 path (MAVLink and uXRCE-DDS; pure).

- ``PX4_MODES``: (main mode, sub mode) by name (``px4_custom_mode.h``), what
  MAV_CMD_DO_SET_MODE / ``VehicleCommand`` 176 take as ``param2`` / ``param3`` (``param1`` =
  1, custom mode);
- ``NAV_STATE_MODES``: ``VehicleStatus.nav_state`` -> the same mode names (14 = OFFBOARD,
  4 = AUTO.LOITER);
- ``VEHICLE_CMD_*`` numbers (MAV_CMD).
"""

from typing import Dict, Optional, Tuple

# PX4 (main mode, sub mode) by name; px4_custom_mode.h.
PX4_MODES: Dict[str, Tuple[int, int]] = {
    'MANUAL': (1, 0),
    'ALTCTL': (2, 0),
    'POSCTL': (3, 0),
    'AUTO.LOITER': (4, 3),
    'AUTO.LAND': (4, 6),
    'OFFBOARD': (6, 0),
    'STABILIZED': (7, 0),
}
# VehicleStatus.nav_state -> mode name (NAVIGATION_STATE_*).
NAV_STATE_MODES: Dict[int, str] = {
    0: 'MANUAL', 1: 'ALTCTL', 2: 'POSCTL', 3: 'AUTO.MISSION', 4: 'AUTO.LOITER', 5: 'AUTO.RTL',
    6: 'POSITION_SLOW', 10: 'ACRO', 12: 'DESCEND', 13: 'TERMINATION', 14: 'OFFBOARD',
    15: 'STABILIZED', 17: 'AUTO.TAKEOFF', 18: 'AUTO.LAND', 19: 'AUTO.FOLLOW_TARGET',
    20: 'AUTO.PRECLAND', 21: 'ORBIT', 22: 'AUTO.VTOL_TAKEOFF',
}
MODE_NAV_STATES: Dict[str, int] = {name: n for n, name in NAV_STATE_MODES.items()}
NAV_STATE_OFFBOARD = 14
ARMING_STATE_ARMED = 2
CUSTOM_MODE_FLAG = 1.0          # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

VEHICLE_CMD_DO_SET_MODE = 176
VEHICLE_CMD_COMPONENT_ARM_DISARM = 400

# Hold modes by setting (the MAVLink bridge's FAILSAFE_MODES for PX4).
PX4_HOLD_MODES = {'hold': 'AUTO.LOITER', 'posctl': 'POSCTL', 'land': 'AUTO.LAND'}


def nav_state_name(nav_state: int) -> str:
    """Return the mode name of a ``VehicleStatus.nav_state`` (``NAV_STATE_<n>`` if unknown)."""
    return NAV_STATE_MODES.get(int(nav_state), f'NAV_STATE_{int(nav_state)}')


def set_mode_params(mode: str) -> Tuple[float, float, float]:
    """Return DO_SET_MODE ``(param1, param2, param3)`` for PX4 ``mode``.

    Raises:
        KeyError: for a mode ``PX4_MODES`` does not have.
    """
    main, sub = PX4_MODES[mode]
    return CUSTOM_MODE_FLAG, float(main), float(sub)


def mode_of_set_mode(param2: float, param3: float) -> Optional[str]:
    """Return the PX4 mode a DO_SET_MODE's ``param2``/``param3`` ask for, or None."""
    main, sub = int(round(param2)), int(round(param3))
    for name, (m, s) in PX4_MODES.items():
        if (m, s) == (main, sub) or (m == main and s == 0 and main != 4):
            return name
    return None
