"""The DDS stacks' link-silent fault: the stand-ins' stalled link (``uam_sim.world.link_stall``).

No DDS: each stack's session, hold rule and exchange against its stand-in front-end on a
virtual clock (the rigs of test_px4_session and test_mavros_session). While the stall lasts
nothing comes out of the stand-in and nothing sent to it reaches the one simulated
autopilot, which leaves OFFBOARD for AUTO.LOITER by its own COM_OF_LOSS_T (1 s); after it the
stand-in speaks again and the bridge sees the hold.
"""

from types import SimpleNamespace

import numpy as np
import pytest

from test_mavros_session import Rig as MavrosRig
from test_px4_session import Rig as Px4Rig
from uam_common.fcu.authority import Flying
from uam_common.fcu.exchange import arm_exchange, offboard_exchange
from uam_sim.world.link_stall import LinkStall

WEIGHT_N = 1.5 * 9.81
STALL_S = 2.0


def _in_offboard(r):
    assert r.run(1.0, lambda: r.s.link_alive)
    assert r.exchange(arm_exchange(True))[0]
    assert r.exchange(offboard_exchange(True, r.t))[0]
    r.force = np.array([0.0, 0.0, WEIGHT_N])
    assert r.run(1.0, lambda: r.ap.mode == 'OFFBOARD' and r.rule.flying is Flying.OFFBOARD)
    r.run(0.5)


def _stall_and_lose_offboard(r):
    """Stall the link for STALL_S; return when the autopilot left OFFBOARD, s after the start."""
    t0 = r.t
    r.fe.stall.start(r.t, STALL_S)
    assert r.run(STALL_S, lambda: r.ap.mode != 'OFFBOARD')
    lost_after = r.t - t0
    r.run(t0 + STALL_S - 0.01 - r.t)         # the rest of the stall
    assert r.fe.stall.active(r.t)
    return lost_after


def test_link_stall_bounds_and_counters():
    stall = LinkStall()
    assert not stall.active(0.0) and not stall.drop_in(0.0) and not stall.hold_out(0.0)
    stall.start(10.0, 2.0)
    assert stall.drop_in(10.0) and stall.hold_out(11.99) and not stall.active(12.0)
    stall.start(12.5, 1.0)
    stall.start(12.6, 0.0)                    # 0 ends it at once
    assert not stall.active(12.6)
    assert (stall.counters.stalls, stall.counters.dropped_in, stall.counters.held_out) == \
        (2, 1, 1)
    for bad in (-1.0, float('nan'), 601.0):
        with pytest.raises(ValueError, match='link stall'):
            stall.start(0.0, bad)


def test_px4_stand_in_falls_silent_and_the_autopilot_flies_its_hold():
    """No /fmu/out, /fmu/in dropped (no heartbeat, setpoint, command, ack) for 2 s."""
    r = Px4Rig()
    _in_offboard(r)
    c = r.fe.counters
    before = (c.statuses, c.attitudes, c.heartbeats, c.setpoints, c.commands, c.acks)
    heard = (r.s.counters.rx_status, r.s.counters.rx_attitude)
    lost_after = _stall_and_lose_offboard(r)
    assert 1.0 <= lost_after < 1.1                       # COM_OF_LOSS_T, not the bridge
    assert r.ap.mode == 'AUTO.LOITER' and r.ap.counters.offboard_losses == 1
    disarm = SimpleNamespace(command=400, param1=0.0, param2=0.0, param3=0.0,
                             target_system=1, target_component=1, source_system=1,
                             source_component=191, from_external=True)
    r.fe.on_command(disarm)                              # lost on the stalled link
    assert r.ap.armed
    assert (c.statuses, c.attitudes, c.heartbeats, c.setpoints, c.commands, c.acks) == before
    assert (r.s.counters.rx_status, r.s.counters.rx_attitude) == heard   # heard nothing
    assert r.fe.stall.counters.dropped_in > 2 * 50       # the bridge kept streaming at 50 Hz
    assert r.s.link_alive and r.s.mode == 'OFFBOARD'     # its last word, 2 s old
    assert r.run(0.5, lambda: r.s.mode == 'AUTO.LOITER')  # the link back: the hold is seen
    assert c.statuses > before[0] and c.attitudes > before[1]
    assert r.run(0.5, lambda: r.rule.flying is Flying.HOLD)
    assert r.ap.armed and r.ap.mode == 'AUTO.LOITER'


def test_mavros_stand_in_falls_silent_and_the_autopilot_flies_its_hold():
    """No state / imu/data, setpoints dropped, services execute nothing for 2 s."""
    r = MavrosRig()
    _in_offboard(r)
    c = r.fe.counters
    before = (c.states, c.imus, c.setpoints)
    samples = len(r.samples)
    lost_after = _stall_and_lose_offboard(r)
    assert 1.0 <= lost_after < 1.1
    assert r.ap.mode == 'AUTO.LOITER' and r.ap.counters.offboard_losses == 1
    assert r.fe.on_arming(False) == (False, 4) and r.ap.armed       # no COMMAND_ACK
    assert r.fe.on_set_mode('POSCTL') is False and r.ap.mode == 'AUTO.LOITER'
    assert (c.states, c.imus, c.setpoints) == before and len(r.samples) == samples
    assert r.fe.stall.counters.dropped_in > 2 * 50
    assert r.s.link_alive and r.s.mode == 'OFFBOARD'
    assert r.run(0.5, lambda: r.s.mode == 'AUTO.LOITER')
    assert c.states > before[0] and c.imus > before[1] and len(r.samples) > samples
    assert r.run(0.5, lambda: r.rule.flying is Flying.HOLD)
    assert r.ap.armed and r.ap.mode == 'AUTO.LOITER'
