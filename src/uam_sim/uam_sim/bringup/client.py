"""A client for tests and benchmarks: ``uam-graph`` as a child process, its lines read back.

:class:`GraphProcess` starts ``uam-graph`` (next to ``sys.executable``), collects its stdout
lines in a thread and parses the ones it prints for people and tests (``ROS_DOMAIN_ID=``,
``started <node> pid <pid>``, ``summary {json}``, ...); :func:`pid_alive` tells whether a
process it printed is still there. No rclpy here.
"""

import json
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time
from typing import Dict, List, Optional, Sequence

from .processes import GraphError


class GraphProcess:
    """``uam-graph`` run as a child process, its stdout lines collected (tests, benchmarks).

    Args:
        args: ``uam-graph`` arguments (e.g. ``['--isolated', '--duration', '20']``).
        env: environment (default: this process's).
    """

    def __init__(self, args: Sequence[str], env: Optional[Dict[str, str]] = None) -> None:
        exe = pathlib.Path(sys.executable).parent / 'uam-graph'
        self.proc = subprocess.Popen([str(exe), *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=dict(env or os.environ, PYTHONUNBUFFERED='1'))
        self.lines: List[str] = []
        self.line_times: List[float] = []        # time.monotonic() at each line's arrival
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for raw in self.proc.stdout:
            with self._cond:
                self.lines.append(raw.decode('utf-8', 'replace').rstrip('\n'))
                self.line_times.append(time.monotonic())
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_line(self, prefix: str, timeout_s: float) -> Optional[str]:
        """Return the first line starting with ``prefix`` (None on timeout or exit)."""
        end = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for line in self.lines:
                    if line.startswith(prefix):
                        return line
                left = end - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    return None
                self._cond.wait(min(left, 0.2))

    def line_time(self, prefix: str) -> Optional[float]:
        """Return when the first line starting with ``prefix`` arrived (monotonic s), or None.

        The arrival, not when a caller noticed it: a test that was busy when the line came
        still times the graph's own steps.
        """
        with self._cond:
            for line, t_s in zip(self.lines, self.line_times):
                if line.startswith(prefix):
                    return t_s
        return None

    def domain_id(self, timeout_s: float = 30.0) -> int:
        """Return the ROS domain the graph uses.

        Raises:
            GraphError: when the line did not come.
        """
        line = self.wait_line('ROS_DOMAIN_ID=', timeout_s)
        if line is None:
            raise GraphError('uam-graph printed no ROS_DOMAIN_ID: ' + ' | '.join(self.lines))
        return int(line.split('=', 1)[1])

    def pids(self) -> Dict[str, int]:
        """Return ``{node: pid}`` from the ``started <node> pid <pid>`` lines."""
        out = {}
        for line in list(self.lines):
            parts = line.split()
            if len(parts) == 4 and parts[0] == 'started' and parts[2] == 'pid':
                out[parts[1]] = int(parts[3])
        return out

    def all_pids(self) -> List[int]:
        """Return every pid the run printed: nodes, respawned nodes, busy loops, recorder."""
        out = []
        for line in list(self.lines):
            parts = line.split()
            if len(parts) == 4 and parts[0] in ('started', 'respawn', 'busy') \
                    and parts[2] == 'pid':
                out.append(int(parts[3]))
        return out

    def summary(self) -> Optional[Dict[str, object]]:
        """Return the ``summary {json}`` of the run (None before the run printed it)."""
        for line in reversed(list(self.lines)):
            if line.startswith('summary {'):
                return json.loads(line.split(' ', 1)[1])
        return None

    def wait(self, timeout_s: float) -> int:
        """Wait for the exit and return the code; SIGINT then SIGKILL it on timeout."""
        try:
            code = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            code = self.proc.returncode
        self._reader.join(5.0)
        return code

    def stop(self, timeout_s: float = 20.0) -> None:
        """SIGINT the graph (it stops its children); SIGKILL it if it does not exit."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)


def pid_alive(pid: int) -> bool:
    """Return True when ``pid`` exists and is not a zombie."""
    try:
        with open(f'/proc/{pid}/stat', 'r', encoding='ascii') as f:
            state = f.read().rsplit(')', 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != 'Z'
