"""The hold rule: it lives in ``uam_common.fcu.authority``, shared by every bridge."""

from uam_common.fcu.authority import (controller_mode_name, FlightAuthority,  # noqa: F401
                                      Flying, REQUEST_WINDOW_S, RETRY_S)
