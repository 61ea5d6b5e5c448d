"""A CPU quota for a group of processes: the companion computer's budget on this machine.

A companion computer of the paper's class (an Atom, a Raspberry Pi) gives the vehicle side a
fraction of what one core of a bench machine gives. :class:`CpuQuota` makes such a budget
with a Linux control group: ``fraction`` of one core (0.25 = a quarter), enforced by the
kernel's CFS bandwidth control, whatever else runs. Processes join it before they exec
(:meth:`CpuQuota.join_self`, for ``preexec_fn``) or by pid (:meth:`CpuQuota.add`); their
children stay in it.

Either hierarchy serves, whichever the machine has writable:
- cgroup v2: ``<root>/<name>/cpu.max`` = ``"<quota> <period>"``, usage from ``cpu.stat``
  (``usage_usec``, ``nr_throttled``, ``throttled_usec``); needs the ``cpu`` controller in
  the parent's ``cgroup.subtree_control``;
- cgroup v1: ``<cpu>/<name>/cpu.cfs_quota_us`` and ``cpu.cfs_period_us``, usage from the
  ``cpuacct`` hierarchy's ``<cpuacct>/<name>/cpuacct.usage`` (ns) and throttling from
  ``cpu.stat``.
By default (``reserve``) the group also gets a high CFS weight (v1 ``cpu.shares``, v2
``cpu.weight``): the quota is then the vehicle's own budget, not an upper bound that other
jobs on a shared machine may eat into (a loaded bench machine otherwise gives one process
one share of a contended core, far below the quota).
Where neither is writable (no root, a container without them) the constructor raises
:class:`CpuQuotaError` saying what was tried. The group is removed on :meth:`close` once its
processes have ended.
"""

from dataclasses import dataclass
import os
import pathlib
from typing import Dict, List, Optional

PERIOD_US = 100_000
# The group's CFS weight with ``reserve`` (v1 ``cpu.shares``, default 1024; v2
# ``cpu.weight``, default 100, at most 10000): high, so that the budget is the vehicle's
# even on a machine that other jobs load (a companion computer's quarter core is its own).
RESERVE_SHARES_V1 = 65536
RESERVE_WEIGHT_V2 = 10000
V2_ROOT = pathlib.Path('/sys/fs/cgroup')
V2_UNIFIED = pathlib.Path('/sys/fs/cgroup/unified')
V1_CPU = pathlib.Path('/sys/fs/cgroup/cpu')
V1_CPUACCT = pathlib.Path('/sys/fs/cgroup/cpuacct')


class CpuQuotaError(RuntimeError):
    """No writable CPU controller, or a bad fraction; the message says what was tried."""


@dataclass(frozen=True)
class CpuUsage:
    """What the group used: CPU seconds, throttled periods and seconds (the kernel's)."""

    cpu_s: float
    nr_throttled: int
    throttled_s: float


def _read_kv(path: pathlib.Path) -> Dict[str, int]:
    out: Dict[str, int] = {}
    try:
        for line in path.read_text().splitlines():
            key, _, value = line.partition(' ')
            if value.strip().lstrip('-').isdigit():
                out[key] = int(value)
    except OSError:
        pass
    return out


def _v2_root() -> Optional[pathlib.Path]:
    """Return a cgroup v2 mount whose children can get the cpu controller, or None."""
    for root in (V2_ROOT, V2_UNIFIED):
        controllers = root / 'cgroup.controllers'
        if controllers.is_file() and 'cpu' in controllers.read_text().split():
            return root
    return None


class CpuQuota:
    """``fraction`` of one core for the processes that join (module docstring).

    Args:
        fraction: the budget in cores, (0, number of CPUs]; 0.25 = a quarter of one core.
        name: the group's name (unique per run: ``uam_<pid>`` by default).
        v2_root, v1_cpu, v1_cpuacct: the hierarchies (tests point them at a folder).
        reserve: also give the group a high CFS weight (``RESERVE_SHARES_V1`` /
            ``RESERVE_WEIGHT_V2``): the quota caps it, and the weight makes sure it gets
            its budget when other processes compete for the core; False keeps the
            default weight (the budget is then an upper bound only).
    """

    def __init__(self, fraction: float, name: Optional[str] = None,
                 v2_root: Optional[pathlib.Path] = None,
                 v1_cpu: pathlib.Path = V1_CPU, v1_cpuacct: pathlib.Path = V1_CPUACCT,
                 reserve: bool = True) -> None:
        ncpu = os.cpu_count() or 1
        if not (fraction > 0.0 and fraction <= ncpu):
            raise CpuQuotaError(f'cpu quota {fraction!r}: expected a fraction of one core in '
                                f'(0, {ncpu}]')
        self.fraction = float(fraction)
        self.quota_us = max(1000, int(round(self.fraction * PERIOD_US)))
        self.name = name or f'uam_{os.getpid()}'
        self.reserve = bool(reserve)
        self.dirs: List[pathlib.Path] = []
        tried = []
        root = v2_root if v2_root is not None else _v2_root()
        if root is not None:
            try:
                self._make_v2(root)
                return
            except OSError as err:
                tried.append(f'cgroup v2 at {root}: {err}')
                self._remove_dirs()
        else:
            tried.append('cgroup v2: no mount with the cpu controller')
        try:
            self._make_v1(v1_cpu, v1_cpuacct)
        except OSError as err:
            tried.append(f'cgroup v1 at {v1_cpu}: {err}')
            self._remove_dirs()
            raise CpuQuotaError('cannot cap the CPU: ' + '; '.join(tried)
                                + ' (needs root, or a delegated cgroup)') from None

    # ----------------------------------------------------------------- set-up
    def _make_v2(self, root: pathlib.Path) -> None:
        control = root / 'cgroup.subtree_control'
        if 'cpu' not in control.read_text().split():
            control.write_text('+cpu')
        group = root / self.name
        group.mkdir(exist_ok=True)
        self.dirs = [group]
        (group / 'cpu.max').write_text(f'{self.quota_us} {PERIOD_US}')
        if self.reserve:
            (group / 'cpu.weight').write_text(str(RESERVE_WEIGHT_V2))
        self.version = 2
        self._procs = [group / 'cgroup.procs']
        self._stat = group / 'cpu.stat'
        self._usage = None

    def _make_v1(self, cpu: pathlib.Path, cpuacct: pathlib.Path) -> None:
        group = cpu / self.name
        group.mkdir(exist_ok=True)
        self.dirs = [group]
        (group / 'cpu.cfs_period_us').write_text(str(PERIOD_US))
        (group / 'cpu.cfs_quota_us').write_text(str(self.quota_us))
        if self.reserve:
            (group / 'cpu.shares').write_text(str(RESERVE_SHARES_V1))
        self._procs = [group / 'cgroup.procs']
        self._usage = None
        if (cpuacct / 'cgroup.procs').exists() and cpuacct.resolve() != cpu.resolve():
            acct = cpuacct / self.name
            acct.mkdir(exist_ok=True)
            self.dirs.append(acct)
            self._procs.append(acct / 'cgroup.procs')
            self._usage = acct / 'cpuacct.usage'
        elif (group / 'cpuacct.usage').exists():    # cpu,cpuacct mounted together
            self._usage = group / 'cpuacct.usage'
        self.version = 1
        self._stat = group / 'cpu.stat'

    # ----------------------------------------------------------------- members
    def add(self, pid: int) -> None:
        """Move process ``pid`` (all its threads) into the group."""
        for procs in self._procs:
            procs.write_text(str(int(pid)))

    def join_self(self) -> None:
        """Move the calling process into the group (for ``subprocess``'s ``preexec_fn``)."""
        self.add(os.getpid())

    def pids(self) -> List[int]:
        """Return the processes in the group now."""
        try:
            return [int(x) for x in self._procs[0].read_text().split()]
        except OSError:
            return []

    def usage(self) -> CpuUsage:
        """Return what the group has used so far."""
        stat = _read_kv(self._stat)
        if self.version == 2:
            cpu_s = stat.get('usage_usec', 0) * 1e-6
            throttled_s = stat.get('throttled_usec', 0) * 1e-6
        else:
            try:
                cpu_s = int(self._usage.read_text()) * 1e-9 if self._usage else float('nan')
            except (OSError, ValueError):
                cpu_s = float('nan')
            throttled_s = stat.get('throttled_time', 0) * 1e-9
        return CpuUsage(cpu_s=cpu_s, nr_throttled=stat.get('nr_throttled', 0),
                        throttled_s=throttled_s)

    def summary(self) -> Dict[str, object]:
        """Return the budget and the group's use so far, JSON-ready (for a run's report)."""
        used = self.usage()
        return {'fraction': self.fraction, 'quota_us': self.quota_us, 'period_us': PERIOD_US,
                'cgroup': f'v{self.version} {self.dirs[0] if self.dirs else ""}',
                'cpu_s': round(used.cpu_s, 3), 'nr_throttled': used.nr_throttled,
                'throttled_s': round(used.throttled_s, 3)}

    def describe(self) -> str:
        """Return a line for logs: the budget and the file that enforces it."""
        knob = 'cpu.max' if self.version == 2 else 'cpu.cfs_quota_us'
        return (f'{self.fraction:.2f} of one core ({self.quota_us} of {PERIOD_US} us, '
                f'cgroup v{self.version} {self.dirs[0]}/{knob})')

    # ----------------------------------------------------------------- end
    def _remove_dirs(self) -> None:
        for folder in reversed(self.dirs):
            try:
                folder.rmdir()
            except OSError:
                pass
        self.dirs = []

    def close(self) -> None:
        """Remove the group (once its processes have ended; a busy group is left)."""
        self._remove_dirs()

    def __enter__(self) -> 'CpuQuota':
        return self

    def __exit__(self, *_exc) -> None:
        self.close()
