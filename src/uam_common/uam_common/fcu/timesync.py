"""The autopilot's boot clock on the local clock (pure; no rclpy).

ATTITUDE_QUATERNION carries ``time_boot_ms``, the autopilot's time of the sample. Stamping
the ``imu`` message with the bridge's receive time instead adds every delay of the way —
serial or UDP transport, and above all the bridge process waiting for a core on a busy
companion computer — to the attitude's apparent age, and makes it jitter: the virtual
camera then rotates an image by an attitude tens of milliseconds off, and during a fast
manoeuvre the moments jump (a 50 ms lag at 1 rad/s is 0.05 rad, 4.5 cm at 0.9 m range).

``BootClock`` maps boot time to local time the way MAVROS' time sync does without a
TIMESYNC exchange: the offset is the smallest ``rx - boot`` seen, the least delayed packet,
so a late packet keeps its own (earlier) stamp. The offset may grow by ``max_skew`` per
second (the two clocks drift apart) and restarts when the autopilot reboots (its boot time
goes backwards) or the offset jumps by more than ``reset_s`` (a clock step).
"""

from typing import Optional


class BootClock:
    """Autopilot boot time -> local time, ``t = boot_s + offset`` (see the module doc).

    Args:
        max_skew: how fast the offset may grow, s per s (clock drift allowance, >= 0).
        reset_s: an offset larger than the current one by this much restarts it, s (> 0).
    """

    def __init__(self, max_skew: float = 1e-3, reset_s: float = 1.0) -> None:
        if not max_skew >= 0.0:
            raise ValueError(f'max_skew = {max_skew!r} must be >= 0')
        if not reset_s > 0.0:
            raise ValueError(f'reset_s = {reset_s!r} must be > 0')
        self.max_skew = float(max_skew)
        self.reset_s = float(reset_s)
        self.offset_s: Optional[float] = None
        self.resets = 0
        self._last_boot_s: Optional[float] = None
        self._last_rx_s: Optional[float] = None

    def to_local(self, time_boot_ms: int, rx_s: float) -> float:
        """Return the local time of a sample stamped ``time_boot_ms``, received at ``rx_s``.

        The result is never later than ``rx_s``.
        """
        boot_s = time_boot_ms * 1e-3
        candidate = rx_s - boot_s
        rebooted = self._last_boot_s is not None and boot_s < self._last_boot_s
        if self.offset_s is None or rebooted or candidate > self.offset_s + self.reset_s:
            self.resets += self.offset_s is not None
            self.offset_s = candidate
        else:
            grown = self.offset_s + self.max_skew * max(0.0, rx_s - self._last_rx_s)
            self.offset_s = min(candidate, grown)
        self._last_boot_s = boot_s
        self._last_rx_s = rx_s
        return boot_s + self.offset_s
