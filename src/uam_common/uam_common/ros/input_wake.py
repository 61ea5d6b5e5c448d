"""Wake a node's executor when a file descriptor has input (issue 20: the bridge's link).

``InputWake`` runs a daemon thread that only waits and wakes: it blocks in ``poll`` on the
descriptor, hands ``serve`` to the executor the node is spun in (``executor.create_task``)
and waits until that call has run before it polls again (the descriptor stays readable
until ``serve`` has drained it). ``serve`` runs on the executor thread like every other
callback, so the node's state is never touched from this thread. One wake-up carries what
has arrived by the time ``serve`` runs: several packets are drained by one call.

Why a task and not a guard condition: rclpy 7.1.6's ``EventsExecutor`` (the default here,
``uam_common.ros.node.make_executor``) refuses a node that owns a guard condition (its
``spin_once`` raises ``RuntimeError: Guard conditions not supported``); ``create_task`` posts
the call to its event queue (``asio::post``: thread-safe) and the ``SingleThreadedExecutor``
appends it under a lock and triggers its own guard condition. Both run it as one callback.

``serve`` returns True when it read something. A wake-up that found nothing is counted in
``idle_wakes``: one now and then is a timer tick of the node that drained the input first;
``IDLE_BEFORE_BACKOFF`` in a row is a descriptor readable for ever (a TCP peer gone, a
serial device unplugged), and the thread then waits ``backoff_s`` before each poll until a
wake-up reads something again, so a dead descriptor costs a few wake-ups a second, not a
core; the node's timer still runs.
"""

import os
import select
import threading
from typing import Callable, Optional

from rclpy.node import Node

POLL_EVENTS = select.POLLIN | select.POLLPRI | select.POLLERR | select.POLLHUP
JOIN_TIMEOUT_S = 2.0
# Wake-ups in a row that read nothing before the thread backs off: one alone is a timer
# tick that drained the input first (and a packet may arrive right after it).
IDLE_BEFORE_BACKOFF = 3


class InputWake:
    """A thread waking ``node``'s executor to run ``serve`` when ``fd`` has input.

    Args:
        node: the node whose executor runs ``serve`` (``node.executor``; until the node is
            added to one, the thread waits ``backoff_s`` between two looks).
        fd: the descriptor to wait on (a socket, a serial device).
        serve: called on the executor thread; returns True when it read input.
        backoff_s: the wait after a wake-up that found nothing, s.
        name: the thread's name.
    """

    def __init__(self, node: Node, fd: int, serve: Callable[[], bool], backoff_s: float,
                 name: str = 'input_wake') -> None:
        self.node = node
        self.fd = int(fd)
        self.serve = serve          # read at every wake-up: uam_common.ros.callback_cpu wraps it
        self.backoff_s = float(backoff_s)
        self.wakes = 0              # calls of serve posted
        self.idle_wakes = 0         # of them, the ones that found nothing
        self._served = threading.Event()
        self._stop = threading.Event()
        self._stopping = False
        self._idle = False
        self._stop_r, self._stop_w = os.pipe()
        self._poll = select.poll()
        self._poll.register(self.fd, POLL_EVENTS)
        self._poll.register(self._stop_r, select.POLLIN)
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
        os.write(self._stop_w, b'x')
        self._stop.set()
        self._served.set()
        if self._thread is not threading.current_thread():
            self._thread.join(JOIN_TIMEOUT_S)
        os.close(self._stop_r)
        os.close(self._stop_w)

    # ------------------------------------------------------------ the thread
    def _run(self) -> None:
        idle_run = 0            # wake-ups in a row that read nothing
        while not self._stopping:
            ready = dict(self._poll.poll())
            if self._stopping or self._stop_r in ready:
                return
            if self.fd not in ready:
                continue
            self._served.clear()
            if self._stopping:      # close() set _served before the clear: not waited for
                return
            if not self._post():
                self._stop.wait(self.backoff_s)     # no executor yet (or any more)
                continue
            self._served.wait()
            idle_run = idle_run + 1 if self._idle else 0
            if idle_run >= IDLE_BEFORE_BACKOFF:
                self._stop.wait(self.backoff_s)     # readable, nothing to read: stuck

    def _post(self) -> bool:
        """Hand ``_serve`` to the node's executor; False when there is none to take it."""
        executor: Optional[object] = self.node.executor
        if executor is None:
            return False
        try:
            executor.create_task(self._serve)
        except RuntimeError:          # an executor (or its guard condition) shut down
            return False
        self.wakes += 1
        return True

    # ------------------------------------------------------- executor thread
    def _serve(self) -> None:
        self._idle = False
        try:
            if not self._stopping:
                self._idle = not self.serve()
                self.idle_wakes += self._idle
        finally:
            self._served.set()
