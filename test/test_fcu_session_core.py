"""The session bookkeeping the three bridges share (``uam_common.fcu.session``), pure.

Command shaping and the held yaw, the level hover, the flood queue, the mode settle, the
ticket book and when the periodic setpoint is due: once here, for BridgeLink, Px4Session and
MavrosSession alike (their own tests fly them on their wires).
"""

import math

import numpy as np
import pytest

from uam_common.fcu.session import (AttitudeSample, CommandShaper, CommandTicket, ModeSettle,
                                    NO_ANSWER, RESULT_ACCEPTED, RESULT_IN_PROGRESS, SampleQueue,
                                    SetpointStream, TicketBook)
from uam_common.geometry import rot_to_quat, rot_z
from uam_common.thrust_model import ThrustModel

MODEL = ThrustModel(mass_kg=1.5, hover_thrust=0.45)
WEIGHT_N = 1.5 * 9.81


def _yawed(yaw):
    return AttitudeSample(rot_to_quat(rot_z(yaw)), np.zeros(3), 0.0, 0.0)


def _yaw_of(q):
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def test_shaper_refuses_bad_vectors_and_latches_the_yaw_when_a_stream_starts():
    sh = CommandShaper(MODEL, 0.6, 0.0, hold_current_yaw=True)
    for bad in ([0.0, float('nan'), 1.0], [1.0, 2.0], [0.0, 0.0, float('inf')]):
        assert not sh.command(bad, _yawed(0.3), True)
    assert sh.q_enu is None and sh.yaw_ref_rad == 0.0
    assert sh.command([0.0, 0.0, WEIGHT_N], _yawed(0.3), True)
    assert _yaw_of(sh.q_enu) == pytest.approx(0.3)
    assert sh.u == pytest.approx(0.45)                    # m g at the hover thrust
    assert sh.command([0.0, 0.0, WEIGHT_N], _yawed(-1.0), False)   # within a stream: kept
    assert _yaw_of(sh.q_enu) == pytest.approx(0.3) and sh.clamped == 0
    assert sh.command([WEIGHT_N, 0.0, WEIGHT_N], None, False)       # 45 deg > 0.6 rad
    assert sh.clamped == 1


def test_shaper_yaw_reference_without_hold_current_yaw():
    sh = CommandShaper(MODEL, 0.6, 1.2, hold_current_yaw=False)
    sh.command([0.0, 0.0, WEIGHT_N], _yawed(0.3), True)
    assert _yaw_of(sh.q_enu) == pytest.approx(1.2)


def test_shaper_level_hover_at_the_held_yaw_and_the_learnt_thrust():
    sh = CommandShaper(MODEL, 0.6, 0.0, hold_current_yaw=True)
    q, u = sh.hover(_yawed(0.5), no_command=True, hover_seen=None)
    assert _yaw_of(q) == pytest.approx(0.5) and u == pytest.approx(0.45)
    assert q[1] == 0.0 and q[2] == 0.0                   # level
    q, u = sh.hover(_yawed(-0.5), no_command=False, hover_seen=0.52)
    assert _yaw_of(q) == pytest.approx(0.5) and u == 0.52


def test_sample_queue_keeps_the_newest_of_a_flood():
    queue = SampleQueue(limit=3)
    floods = [queue.push(k) for k in range(5)]
    assert floods == [False, False, False, True, True]
    assert queue.take() == [2, 3, 4] and queue.take() == []


def test_mode_settle_ignores_a_late_report_of_the_mode_before():
    settle = ModeSettle(0.5)
    assert settle.takes('POSCTL', 0.0)
    settle.accepted('POSCTL', 'OFFBOARD', 10.0)
    assert not settle.takes('POSCTL', 10.4) and settle.takes('OFFBOARD', 10.4)
    assert settle.takes('POSCTL', 10.5)                   # after the settle: the truth
    settle.accepted('OFFBOARD', 'OFFBOARD', 20.0)         # no change: nothing to settle
    assert settle.takes('POSCTL', 20.1)


def test_ticket_book_supersedes_answers_retries_and_times_out():
    book = TicketBook()
    first = book.issue(CommandTicket(176, (), 'mode A', 0.0))
    second = book.issue(CommandTicket(176, (), 'mode B', 0.1))
    arm = book.issue(CommandTicket(400, (1.0,), 'arm', 0.1))
    assert first.result == NO_ANSWER and first.result_text == 'SUPERSEDED'
    assert book.tickets == [second, arm]
    assert book.answer(400, RESULT_IN_PROGRESS, 0.4) is None and arm.sent_s == 0.4
    assert book.retries(0.7, 0.5, 1) == [second]          # arm's timer was restarted
    assert second.attempts == 2 and second.sent_s == 0.7
    assert book.answer(176, RESULT_ACCEPTED, 0.8) is second and second.accepted
    assert book.retries(1.0, 0.5, 1) == [arm]
    assert book.retries(1.6, 0.5, 1) == [] and arm.result_text == 'TIMEOUT'
    assert book.tickets == [] and book.answer(400, RESULT_ACCEPTED, 2.0) is None


def test_setpoint_due_at_the_spin_nearest_one_period():
    stream = SetpointStream()
    sent = []
    t = 0.0
    for _ in range(400):                                   # 2 s of 5 ms spins, 50 Hz
        if stream.due(t, 50.0):
            stream.sent(t)
            sent.append(t)
        t += 0.005
    gaps = np.diff(sent)
    assert np.allclose(gaps, 0.02, atol=1e-9) and len(sent) == 100
    assert stream.duration_s(sent[-1]) == pytest.approx(sent[-1])   # no gap since t = 0
