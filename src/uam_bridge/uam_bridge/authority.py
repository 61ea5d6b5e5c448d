"""The hold rule: it lives in ``uam_common.fcu.authority``, shared by every bridge."""

from uam_common.fcu.authority import (COMMANDING_MODES, controller_mode_name,  # noqa: F401
                                      FlightAuthority, Flying, HANDOVER_MODE, REQUEST_WINDOW_S,
                                      RETRY_S)
