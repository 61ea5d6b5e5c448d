"""Wake a node's executor when a file descriptor has input (issue 20: the bridge's link).

``InputWake`` runs a daemon thread that only waits and wakes: it blocks in ``epoll`` on the
descriptor, registered one-shot, and hands ``serve`` to the executor the node is spun in
(``executor.create_task``). ``serve`` runs on the executor thread like every other
callback, so the node's state is never touched from this thread; after it, the executor
thread re-arms the descriptor (``epoll.modify``), and input that arrived meanwhile wakes
the thread again at once. So one wake-up per arrival, and one call drains what has arrived
by the time it runs: several packets at a time under load. The thread wakes once per
arrival and never waits for the call to finish.

Why a task and not a guard condition: rclpy 7.1.6's ``EventsExecutor`` (the default here,
``uam_common.ros.node.make_executor``) refuses a node that owns a guard condition (its
``spin_once`` raises ``RuntimeError: Guard conditions not supported``); ``create_task`` posts
the call to its event queue (``asio::post``: thread-safe) and the ``SingleThreadedExecutor``
appends it under a lock and triggers its own guard condition. Both run it as one callback.

``serve`` returns True when it read something. A wake-up that found nothing is counted in
``idle_wakes``: one now and then is a timer tick of the node that drained the input first;
``IDLE_BEFORE_BACKOFF`` in a row is a descriptor readable for ever (a TCP peer gone, a
serial device unplugged), and the descriptor is then re-armed only after ``backoff_s``,
until a wake-up reads something again, so a dead descriptor costs a few wake-ups a second,
not a core; the node's timer still runs.

The thread runs niced (``THREAD_NICE``): woken while the executor thread runs a callback,
it would preempt that callback on its core for nothing.
"""

import os
import select
import threading
from typing import Callable, Optional

from rclpy.node import Node

EPOLL_EVENTS = (select.EPOLLIN | select.EPOLLPRI | select.EPOLLERR | select.EPOLLHUP
                | select.EPOLLONESHOT)
JOIN_TIMEOUT_S = 2.0
# Wake-ups in a row that read nothing before the thread backs off: one alone is a timer
# tick that drained the input first (and a packet may arrive right after it).
IDLE_BEFORE_BACKOFF = 3
# The thread's default nice value: a sample that arrives while the executor thread runs a
# callback is served after that callback anyway, so waking up then only preempts it on its
# core (and takes the GIL from it). bench_onboard, 50 Hz composed, vehicle CPU per frame:
# nice 0 6.41-6.91 ms, nice 19 4.82-5.91 ms, main's polling bridge 4.71-7.40 ms; nice 19
# starved the thread for up to 100 ms under load in test_bridge_wake, nice 10 did not.
THREAD_NICE = 10
_STOP = b'x'        # on the control pipe: end the thread
_BACKOFF = b'b'     # on the control pipe: re-arm after backoff_s


class InputWake:
    """A thread waking ``node``'s executor to run ``serve`` when ``fd`` has input.

    Args:
        node: the node whose executor runs ``serve`` (``node.executor``; until the node is
            added to one, the thread waits ``backoff_s`` between two looks).
        fd: the descriptor to wait on (a socket, a serial device).
        serve: called on the executor thread; returns True when it read input.
        backoff_s: the wait after ``IDLE_BEFORE_BACKOFF`` wake-ups that found nothing, s.
        name: the thread's name.
        nice: the thread's nice value (``THREAD_NICE``; it can only be raised).
    """

    def __init__(self, node: Node, fd: int, serve: Callable[[], bool], backoff_s: float,
                 name: str = 'input_wake', nice: int = THREAD_NICE) -> None:
        self.node = node
        self.nice = int(nice)
        self.fd = int(fd)
        self.serve = serve          # read at every wake-up: uam_common.ros.callback_cpu wraps it
        self.backoff_s = float(backoff_s)
        self.wakes = 0              # wake-ups served (a call of serve the executor ran)
        self.idle_wakes = 0         # of them, the ones that found nothing
        self._idle_run = 0          # wake-ups in a row that found nothing
        self._stop = threading.Event()
        self._stopping = False
        self._ctl_r, self._ctl_w = os.pipe()
        self._epoll = select.epoll()
        self._epoll.register(self._ctl_r, select.EPOLLIN)
        self._epoll.register(self.fd, EPOLL_EVENTS)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    @property
    def alive(self) -> bool:
        """Return True while the thread runs."""
        return self._thread.is_alive()

    def close(self) -> None:
        """Stop the thread and wait for it (call before ``fd`` is closed); idempotent."""
        if self._stopping:
            return
        self._stopping = True
        self._stop.set()
        os.write(self._ctl_w, _STOP)
        if self._thread is not threading.current_thread():
            self._thread.join(JOIN_TIMEOUT_S)
        self._epoll.close()
        os.close(self._ctl_r)
        os.close(self._ctl_w)

    # ------------------------------------------------------------ the thread
    def _run(self) -> None:
        try:            # never preempt the executor thread on its core (module docstring)
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), self.nice)
        except OSError:
            pass
        while not self._stopping:
            events = self._epoll.poll()
            if self._stopping:
                return
            for fd, _ in events:
                if fd == self._ctl_r:
                    if _STOP in os.read(self._ctl_r, 64):
                        return
                    self._stop.wait(self.backoff_s)     # _BACKOFF: a dead descriptor
                    self._rearm()
                elif not self._post():
                    self._stop.wait(self.backoff_s)     # no executor yet (or any more)
                    self._rearm()

    def _post(self) -> bool:
        """Hand ``_serve`` to the node's executor; False when there is none to take it."""
        executor: Optional[object] = self.node.executor
        if executor is None:
            return False
        try:
            executor.create_task(self._serve)
        except RuntimeError:          # an executor (or its guard condition) shut down
            return False
        return True

    def _rearm(self) -> None:
        if self._stopping:
            return
        try:
            self._epoll.modify(self.fd, EPOLL_EVENTS)
        except (OSError, ValueError):     # closed under us: close() is ending the thread
            pass

    # ------------------------------------------------------- executor thread
    def _serve(self) -> None:
        if self._stopping:
            return
        self.wakes += 1       # counted here, with idle_wakes: one posted but not yet run is not
        idle = True
        try:
            idle = not self.serve()
        finally:
            self.idle_wakes += idle
            self._idle_run = self._idle_run + 1 if idle else 0
            if self._idle_run >= IDLE_BEFORE_BACKOFF:
                os.write(self._ctl_w, _BACKOFF)     # the thread re-arms after backoff_s
            else:
                self._rearm()
