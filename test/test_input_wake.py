"""The thread that wakes an executor when a descriptor has input (uam_common.ros.input_wake)."""

import os
import queue
import threading
import time

from uam_common.ros.input_wake import IDLE_BEFORE_BACKOFF, InputWake


class _Executor:
    """What InputWake uses of an executor: ``create_task``, run here by the test thread."""

    def __init__(self):
        self.tasks = queue.Queue()

    def create_task(self, callback):
        self.tasks.put(callback)

    def run_one(self, timeout_s=2.0):
        self.tasks.get(timeout=timeout_s)()


class _Node:
    def __init__(self, executor=None):
        self.executor = executor


def _wait(cond, timeout_s=2.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not cond():
        time.sleep(0.002)
    return cond()


def test_one_wakeup_per_arrival_until_served_and_it_drains_everything():
    r, w = os.pipe()
    ex = _Executor()
    got = []

    def serve():
        got.append(os.read(r, 4096))
        return True
    wake = InputWake(_Node(ex), r, serve, backoff_s=0.05)
    try:
        for chunk in (b'a', b'b', b'c'):
            os.write(w, chunk)
        assert _wait(lambda: ex.tasks.qsize() == 1)
        time.sleep(0.05)
        assert ex.tasks.qsize() == 1, 'posted again before the first wake-up was served'
        ex.run_one()
        assert got == [b'abc'] and wake.wakes == 1 and wake.idle_wakes == 0
        time.sleep(0.05)
        assert ex.tasks.empty(), 'woke with nothing to read'
        os.write(w, b'd')
        ex.run_one()
        assert got == [b'abc', b'd'] and wake.wakes == 2
    finally:
        wake.close()
        os.close(r)
        os.close(w)
    assert not wake.alive


def test_a_wakeup_that_reads_nothing_backs_off():
    r, w = os.pipe()
    os.write(w, b'stays readable')
    ex = _Executor()
    wake = InputWake(_Node(ex), r, lambda: False, backoff_s=0.1)
    try:
        end = time.monotonic() + 0.55
        while time.monotonic() < end:
            try:
                ex.run_one(timeout_s=0.01)
            except queue.Empty:
                pass
        # IDLE_BEFORE_BACKOFF at once, then once per backoff (6 at most in 0.55 s), not
        # once per poll
        assert IDLE_BEFORE_BACKOFF + 2 <= wake.wakes <= IDLE_BEFORE_BACKOFF + 6, wake.wakes
        assert wake.idle_wakes == wake.wakes
    finally:
        wake.close()
        os.close(r)
        os.close(w)


def test_one_wakeup_that_read_nothing_does_not_back_off():
    """A timer tick drained the input first, then a packet came: served at once."""
    r, w = os.pipe()
    ex = _Executor()
    got = []

    def serve():
        if not got:
            got.append(os.read(r, 64))      # as the timer tick would have: not this call's
            os.write(w, b'two')             # and the next packet arrives at once
            return False
        got.append(os.read(r, 64))
        return True
    wake = InputWake(_Node(ex), r, serve, backoff_s=5.0)
    try:
        os.write(w, b'one')
        ex.run_one()
        assert wake.idle_wakes == 1
        ex.run_one(timeout_s=1.0)           # not after the 5 s backoff
        assert got == [b'one', b'two']
    finally:
        wake.close()
        os.close(r)
        os.close(w)


def test_no_executor_yet_then_one():
    r, w = os.pipe()
    node = _Node()
    got = []
    wake = InputWake(node, r, lambda: bool(got.append(os.read(r, 64))) or True, backoff_s=0.02)
    try:
        os.write(w, b'early')
        time.sleep(0.1)
        assert wake.wakes == 0
        node.executor = ex = _Executor()
        ex.run_one()
        assert got == [b'early'] and wake.wakes == 1
    finally:
        wake.close()
        os.close(r)
        os.close(w)


def test_close_ends_the_thread_blocked_in_poll_or_waiting_for_its_wakeup():
    for pending in (False, True):
        r, w = os.pipe()
        ex = _Executor()
        calls = []
        wake = InputWake(_Node(ex), r, lambda: calls.append(1) or True, backoff_s=0.05)
        if pending:                      # posted, never served: the executor stopped
            os.write(w, b'x')
            assert _wait(lambda: ex.tasks.qsize() == 1)
        t0 = time.monotonic()
        wake.close()
        assert not wake.alive and time.monotonic() - t0 < 1.0
        wake.close()                     # idempotent
        if pending:
            ex.run_one()                 # a late run after close does not serve
            assert calls == []
        os.close(r)
        os.close(w)
    assert not [t for t in threading.enumerate() if t.name == 'input_wake']


def test_the_thread_runs_niced():
    """It must not preempt the executor thread on its core (module docstring)."""
    r, w = os.pipe()
    wake = InputWake(_Node(), r, lambda: True, backoff_s=0.05, nice=7)
    try:
        own = os.getpriority(os.PRIO_PROCESS, 0)
        assert _wait(lambda: os.getpriority(os.PRIO_PROCESS, wake._thread.native_id)
                     == max(7, own))
    finally:
        wake.close()
        os.close(r)
        os.close(w)
