"""BootClock: the autopilot's boot time on the local clock, whatever the receive delays."""

import numpy as np
import pytest
from uam_bridge.timesync import BootClock


def test_the_least_delayed_packet_sets_the_offset_and_late_packets_keep_their_time():
    rng = np.random.default_rng(0)
    clock = BootClock()
    t0 = 1000.0                       # local time of the autopilot's boot
    errors = []
    for k in range(500):
        boot_ms = 20 * k
        delay = 0.002 + (0.3 if k % 50 == 7 else rng.exponential(0.02))   # busy companion
        stamp = clock.to_local(boot_ms, t0 + boot_ms * 1e-3 + delay)
        errors.append(stamp - (t0 + boot_ms * 1e-3))
    errors = np.array(errors[20:])
    assert errors.max() < 0.006 and errors.min() >= 0.0    # within the least delay, never early
    assert clock.resets == 0


def test_clock_drift_is_followed_and_a_reboot_restarts_the_offset():
    clock = BootClock(max_skew=1e-3)
    for k in range(1000):             # the local clock runs 0.5 ms/s fast: offset grows
        boot = 0.02 * k
        clock.to_local(int(round(boot * 1e3)), 5.0 + boot * 1.0005 + 0.001)
    assert clock.offset_s == pytest.approx(5.0 + 0.0005 * 19.98 + 0.001, abs=2e-3)
    stamp = clock.to_local(0, 100.0)  # rebooted: boot time went back to 0
    assert clock.resets == 1 and stamp == pytest.approx(100.0)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match='max_skew'):
        BootClock(max_skew=-1.0)
    with pytest.raises(ValueError, match='reset_s'):
        BootClock(reset_s=0.0)
