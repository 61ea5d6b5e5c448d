"""CPU seconds of each node's callbacks in one process, for benchmarks (issue 20).

With ``UAM_CALLBACK_CPU_DIR=DIR`` in its environment, a process run by
``uam_common.ros.node.run_nodes`` (every node executable and the ``onboard`` container)
wraps the callback of each subscription, timer and service its nodes created by the time
they are built (and a node's ``input_wake``, ``uam_common.ros.input_wake``: kind ``wake``),
and adds the callback's thread CPU time (``time.thread_time``: the
executor runs the callbacks in one thread, so that is the CPU the callback itself used)
to a counter per ``<node> <kind> <name>``. At most once per ``period_s`` (checked after a
callback) and once at the end, it writes ``DIR/<process>_<pid>.json``::

    {"pid": 123, "process": "onboard", "wall_s": <time.monotonic()>,
     "process_cpu_s": <time.process_time()>,
     "callbacks": {"tag_detector sub camera/image_raw": [cpu_s, calls], ...}}

``process_cpu_s`` counts every thread of the process (DDS, the executor's own work), so
``process_cpu_s - sum(callbacks)`` is what no callback accounts for. A reader takes two
snapshots and subtracts them (``benchmarks/bench_onboard.py``). Without the variable,
nothing is wrapped and nothing costs anything.
"""

import json
import os
import pathlib
import time
from typing import Any, Callable, Dict, List, Optional

ENV = 'UAM_CALLBACK_CPU_DIR'
PERIOD_S = 1.0


class CallbackCpu:
    """Per-callback CPU counters of the nodes of this process (module docstring).

    Args:
        folder: where the snapshots go (created if missing).
        process: the process label in the file name (``onboard``, ``tag_detector``).
        period_s: the least time between two snapshots.
    """

    def __init__(self, folder: str, process: str, period_s: float = PERIOD_S) -> None:
        self.folder = pathlib.Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.path = self.folder / f'{process.replace("/", "_")}_{os.getpid()}.json'
        self.process = process
        self.period_s = float(period_s)
        self.counts: Dict[str, List[float]] = {}
        self._next_write = 0.0

    def wrap(self, node: Any) -> int:
        """Wrap the callbacks of ``node``'s subscriptions, timers and services; return how many.

        Call before the node is added to an executor (the executor reads ``callback`` then).
        """
        name = node.get_name()
        wrapped = 0
        for kind, entities in (('sub', node.subscriptions), ('timer', node.timers),
                               ('srv', node.services)):
            for i, entity in enumerate(entities):
                label = getattr(entity, 'topic_name', None) or getattr(
                    entity, 'srv_name', None) or f'{i}'
                if kind == 'timer':
                    label = f'{i} {entity.timer_period_ns * 1e-9:g}s'
                entity.callback = self._wrapped(f'{name} {kind} {label}', entity.callback)
                wrapped += 1
        wake = getattr(node, 'input_wake', None)     # uam_common.ros.input_wake (the bridge)
        if wake is not None:
            wake.serve = self._wrapped(f'{name} wake input', wake.serve)
            wrapped += 1
        return wrapped

    def _wrapped(self, key: str, callback: Callable[..., Any]) -> Callable[..., Any]:
        counter = self.counts.setdefault(key, [0.0, 0])
        clock = time.thread_time

        def timed(*args: Any) -> Any:
            t0 = clock()
            try:
                return callback(*args)
            finally:
                counter[0] += clock() - t0
                counter[1] += 1
                if time.monotonic() >= self._next_write:
                    self.write()
        return timed

    def snapshot(self) -> Dict[str, Any]:
        """Return the counters now (the JSON of the module docstring)."""
        return {'pid': os.getpid(), 'process': self.process, 'wall_s': time.monotonic(),
                'process_cpu_s': time.process_time(),
                'callbacks': {k: [v[0], int(v[1])] for k, v in self.counts.items()}}

    def write(self) -> None:
        """Write the snapshot (atomically: a reader never sees half a file)."""
        self._next_write = time.monotonic() + self.period_s
        tmp = self.path.with_suffix('.tmp')
        try:
            tmp.write_text(json.dumps(self.snapshot()))
            os.replace(tmp, self.path)
        except OSError:
            pass                # a benchmark aid: a full disk must not stop a node


def from_env(process: str) -> Optional[CallbackCpu]:
    """Return a :class:`CallbackCpu` when ``UAM_CALLBACK_CPU_DIR`` is set, else None."""
    folder = os.environ.get(ENV, '')
    return CallbackCpu(folder, process) if folder else None


def read_snapshots(folder: str) -> List[Dict[str, Any]]:
    """Return every snapshot in ``folder`` (one per process that wrote one)."""
    out = []
    for path in sorted(pathlib.Path(folder).glob('*.json')):
        try:
            out.append(json.loads(path.read_text()))
        except (OSError, ValueError):
            continue
    return out


def diff(before: Dict[str, Any], after: Dict[str, Any]) -> Dict[str, Any]:
    """Return ``after - before`` of one process: wall, process CPU and per-callback CPU/calls."""
    cb0 = before.get('callbacks', {})
    cbs = {k: [v[0] - cb0.get(k, [0.0, 0])[0], v[1] - cb0.get(k, [0.0, 0])[1]]
           for k, v in after.get('callbacks', {}).items()}
    return {'process': after.get('process'), 'wall_s': after['wall_s'] - before['wall_s'],
            'process_cpu_s': after['process_cpu_s'] - before['process_cpu_s'],
            'callbacks': cbs}
