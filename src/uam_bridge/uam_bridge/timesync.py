"""The autopilot's boot clock on the local clock: ``uam_common.fcu.timesync`` (shared core)."""

from uam_common.fcu.timesync import BootClock  # noqa: F401
