"""One flight over the ground link: the vehicle graph on one host, the ground on the other.

``fly_over_link(link, case, ...)`` runs, in the two network namespaces of a
``uam_sim.bringup.netns.GroundLink``:

- on the vehicle host: ``uam-graph --no-start --bag <vehicle bag>`` (the five vehicle nodes
  and the sim standing in for the camera and the autopilot; its supervisor arms and
  switches to offboard, confirmed by the COMMAND_ACKs, then waits for ``controller/start``;
  optionally with ``--fault mark:sim:SLIDING+<keep>:0``, which only keeps the graph up after
  DONE long enough that the ground's view after a late cut can be watched);
- on the ground host: ``uam-bag record --all -x '^/camera/image_raw$'`` (every topic but
  the raw images, which stay on the vehicle: docs/deploy.md),
  ``ground_station --role echo`` (the listener of controller/mode and fcu/state) and
  ``ground_station --role mission`` (the operator's ``MissionClient``: controller/start
  once the vehicle is armed and offboard, then DONE).

``case``: ``reference`` (the link unlimited), ``limited`` (``tc tbf`` at ``rate`` on both
ends for the whole flight; with ``limit_block_s``, from the start on the limit is lifted
and put back every ``limit_block_s`` seconds, so that the same flight has images taken
with the limit and without it, under the same load of the machine) or ``cut`` (both ends
down ``cut_for_s`` seconds from ``cut_at_s`` after the vehicle entered SLIDING).
``TrialResult.link_windows`` says when (wall clock, as the image stamps) the link was
limited or cut.

The result (``TrialResult``) holds the vehicle's modes and final mode, the exit codes,
whether the ground's ``MissionClient`` saw DONE, the two bags (judged by
``uam_sim.eval.link_eval``: fez, image -> ``cmd/force`` latency, gaps, what the ground
recorded), the bytes each end sent, and after a cut how long the ground waited for
``fcu/state`` and for the vehicle's current ``controller/mode``. Times are
``CLOCK_MONOTONIC``, the one clock of every namespace.
"""

from dataclasses import dataclass, field
import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import threading
import time
from typing import Dict, List, Optional, Sequence, Tuple

from uam_common.modes import Mode

from .netns import GROUND, GroundLink, VEHICLE
from .processes import pick_free_domain

CASES = ('reference', 'limited', 'cut')
# What the ground does not subscribe to over the radio (docs/deploy.md): the raw images (a
# best-effort writer never backs off, so 640x480 x 50 Hz images would fill a 2 Mbit/s link
# and starve the operator's services and state), and what only the simulator has: its
# ground truth (odom, imu, the autopilot's estimate: 100 Hz each, 4.7 of the 8.7 MB the
# ground took in a 37 s flight) and its own markers. A real vehicle sends neither; they
# stay in the vehicle host's bag.
SIM_ONLY_TOPICS = ('/ground_truth/odom', '/ground_truth/imu', '/ground_truth/autopilot_estimate',
                   '/ground_truth/contact_force', '/sim/markers')
# The 3D view's streams (issue 21: tf per image and per state tick, the corner polygon per
# frame, the controller's markers at 10 Hz) and camera_info at the frame rate: with them the
# ground's share of a 2 Mbit/s link was still full (fcu/state 0 of 55 in one flight); watch
# them from the vehicle host or its bag.
VIEW_TOPICS = ('/tf', '/tag/corners_marker', '/controller/markers', '/camera/camera_info')
GROUND_EXCLUDE = '^(' + '|'.join(re.escape(t) for t in (
    '/camera/image_raw',) + SIM_ONLY_TOPICS + VIEW_TOPICS) + ')$'


class TrialError(RuntimeError):
    """A process of the trial did not come up or did not say what was expected."""


class _Proc:
    """A child process whose stdout lines are collected with their arrival time."""

    def __init__(self, name: str, argv: Sequence[str], env: Dict[str, str],
                 log: Optional[pathlib.Path] = None, stdin: bool = False) -> None:
        self.name = name
        self.lines: List[Tuple[float, str]] = []
        self._log = open(log, 'w', encoding='utf-8') if log is not None else None
        self.proc = subprocess.Popen(list(argv), env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT,
                                     stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
                                     start_new_session=True)
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for raw in self.proc.stdout:
            line = raw.decode('utf-8', 'replace').rstrip('\n')
            with self._cond:
                self.lines.append((time.monotonic(), line))
                self._cond.notify_all()
            if self._log is not None:
                self._log.write(line + '\n')
                self._log.flush()
        with self._cond:
            self._cond.notify_all()

    def wait_line(self, prefix: str, timeout_s: float) -> Optional[Tuple[float, str]]:
        """Return ``(t, line)`` of the first line starting with ``prefix`` (None: none)."""
        end = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for item in self.lines:
                    if item[1].startswith(prefix):
                        return item
                left = end - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    return None
                self._cond.wait(min(left, 0.2))

    def send(self, text: str) -> None:
        """Write one line to the process's stdin."""
        self.proc.stdin.write((text + '\n').encode())
        self.proc.stdin.flush()

    def stop(self, timeout_s: float = 15.0, grace_s: float = 0.0) -> Optional[int]:
        """SIGINT the process after ``grace_s``, SIGKILL it after ``timeout_s``; return its code.

        ``grace_s``: how long it may take to exit by itself first.
        """
        try:
            self.proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            pass
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGINT)
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self._reader.join(5.0)
        if self._log is not None:
            self._log.close()
            self._log = None
        return self.proc.returncode

    def text(self) -> str:
        """Return every line so far."""
        return '\n'.join(line for _, line in self.lines)


@dataclass
class TrialResult:
    """What one flight over the link gave (see the module docstring); times in s."""

    case: str
    rate: Optional[str]
    final_mode: str = ''
    modes: List[str] = field(default_factory=list)
    mode_lines: List[str] = field(default_factory=list)   # the vehicle's, with the reasons
    vehicle_exit: Optional[int] = None
    ground_exit: Optional[int] = None
    ground_done: bool = False       # the ground's MissionClient saw DONE
    vehicle_bag: str = ''
    ground_bag: str = ''
    start_delay_s: Optional[float] = None   # ground's start sent -> vehicle POSITIONING
    t_cut: Optional[float] = None
    t_restore: Optional[float] = None
    wall_cut: Optional[float] = None       # the same instants on the wall clock (the stamps')
    wall_restore: Optional[float] = None
    link_windows: List[Tuple[float, float]] = field(default_factory=list)  # limited/cut, wall
    cut_mode: str = ''              # the vehicle's mode when the link went down
    fcu_after_s: Optional[float] = None      # first fcu/state on the ground after restore
    mode_after_s: Optional[float] = None     # vehicle's current mode on the ground after it
    mode_missed: Optional[bool] = None       # a transition happened while the link was down
    link_bytes: Dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    notes: List[str] = field(default_factory=list)

    def figures(self) -> str:
        """Return the trial's own figures on one line, for people."""
        def f(v, fmt):
            return format(v, fmt) if v is not None else '-'
        out = (f'{self.case:<9} final {self.final_mode or "-":<5} ground done '
               f'{int(self.ground_done)}, its start answered in '
               f'{f(self.start_delay_s, ".2f")} s  link tx vehicle '
               f'{self.link_bytes.get("vehicle_tx", 0) / 1e6:.1f} MB, ground '
               f'{self.link_bytes.get("ground_tx", 0) / 1e6:.1f} MB')
        if self.case == 'cut':
            out += (f'  cut in {self.cut_mode}: fcu/state after {f(self.fcu_after_s, ".2f")} s,'
                    f' mode after {f(self.mode_after_s, ".2f")} s'
                    f' (transition missed: {self.mode_missed})')
        return out + f'  wall {self.wall_s:.0f} s'


def _bin(name: str) -> str:
    return str(pathlib.Path(sys.executable).parent / name)


def _ground_view(res: TrialResult, vehicle: _Proc, echo: _Proc) -> None:
    """After a cut: how long the ground waited for fcu/state and the vehicle's mode."""
    restore = res.t_restore
    v_modes = [(t, line.split(' ', 2)[2]) for t, line in vehicle.lines
               if line.startswith('mode ')]
    g_modes = [(t, line.split(' ', 3)[3]) for t, line in echo.lines
               if line.startswith('rx ') and line.split(' ', 3)[2] == 'mode']
    fcus = [t for t, line in echo.lines if line.startswith('rx ') and ' fcu ' in line]
    after = [t for t in fcus if t > restore]
    res.fcu_after_s = after[0] - restore if after else None
    before_cut = [m for t, m in v_modes if t <= res.t_cut]
    current = [m for t, m in v_modes if t <= restore]
    res.cut_mode = before_cut[-1].split(':', 1)[0] if before_cut else ''
    if not current:
        return
    now_text = current[-1]
    res.mode_missed = len(current) > len(before_cut)
    seen = [t for t, m in g_modes if m == now_text]
    if seen:
        res.mode_after_s = max(0.0, seen[0] - restore) if res.mode_missed else 0.0


def _start(link: GroundLink, scenario: str, out_dir: pathlib.Path, v_env: Dict[str, str],
           g_env: Dict[str, str], res: TrialResult, duration_s: float,
           keep_after_s: Optional[float], ground_exclude: Optional[str]) -> List[_Proc]:
    """Start the ground's recorder, listener and mission driver, then the vehicle graph.

    Returns them in that order once the vehicle is armed and in offboard and the ground
    has found its services.

    Raises:
        TrialError: when the vehicle or the ground did not come up.
    """
    ground_station = [sys.executable, '-m', 'uam_sim.bringup.ground_station']
    exclude = ['-x', ground_exclude] if ground_exclude else []
    procs = [_Proc('ground_bag', link.argv(GROUND, [
        _bin('uam-bag'), 'record', '--all', *exclude, '-o', res.ground_bag]), g_env,
        out_dir / 'ground_bag.log')]
    procs.append(_Proc('echo', link.argv(GROUND, ground_station + ['--role', 'echo']), g_env,
                       out_dir / 'ground_echo.log'))
    mission = _Proc('mission', link.argv(GROUND, ground_station + [
        '--role', 'mission', '--start-on-stdin']), g_env, out_dir / 'ground_mission.log',
        stdin=True)
    procs.append(mission)
    keep = [] if keep_after_s is None else ['--fault', f'mark:sim:SLIDING+{keep_after_s:g}:0']
    vehicle = _Proc('vehicle', link.argv(VEHICLE, [
        _bin('uam-graph'), '--scenario', scenario, '--no-start', '--bag', res.vehicle_bag,
        '--duration', f'{duration_s:g}', '--log-dir', str(out_dir / 'vehicle_logs'), *keep]),
        v_env, out_dir / 'vehicle.log')
    procs.append(vehicle)
    try:
        if vehicle.wait_line('fcu/offboard:', 90.0) is None:
            raise TrialError('the vehicle graph did not arm and switch to offboard:\n'
                             + vehicle.text())
        if mission.wait_line('ground ready', 60.0) is None:
            raise TrialError('the ground did not see the vehicle ready:\n' + mission.text())
    except TrialError:
        for proc in procs:
            proc.stop(5.0)
        raise
    return procs


def _first_mode_line(vehicle: _Proc, mode: str, timeout_s: float) -> Optional[float]:
    """Return when the vehicle graph printed its first ``mode <t> MODE:`` line (None: never)."""
    end = time.monotonic() + timeout_s
    while True:
        hit = next((t for t, line in list(vehicle.lines) if line.startswith('mode ')
                    and line.split(' ', 3)[2:3] == [f'{mode}:']), None)
        if hit is not None or vehicle.proc.poll() is not None or time.monotonic() >= end:
            return hit
        time.sleep(0.05)


def _collect(res: TrialResult, link: GroundLink, vehicle: _Proc, echo: _Proc,
             t_start: float) -> None:
    """Fill ``res`` from the vehicle's summary, the mode lines and the link counters."""
    summary = next((json.loads(line.split(' ', 1)[1]) for _, line in
                    reversed(vehicle.lines) if line.startswith('summary {')), {})
    res.final_mode = str(summary.get('final_mode', ''))
    res.modes = [m for _, m in summary.get('modes', [])]
    res.mode_lines = [line for _, line in vehicle.lines
                      if line.startswith(('mode ', 'fault ', 'exit ', 'node '))]
    positioning = _first_mode_line(vehicle, Mode.POSITIONING, 0.0)
    if positioning is not None:
        res.start_delay_s = positioning - t_start
    res.link_bytes = {'vehicle_tx': link.counters(VEHICLE)['tx_bytes'],
                      'ground_tx': link.counters(GROUND)['tx_bytes']}
    if res.t_restore is not None:
        _ground_view(res, vehicle, echo)


def _alternate_limit(link: GroundLink, rate: str, vehicle: _Proc, block_s: float,
                     timeout_s: float, res: TrialResult) -> None:
    """Lift and put back the limit every ``block_s`` until the vehicle's summary.

    The limit is on when called, its window open in ``res.link_windows`` (end ``inf``);
    each window is closed once the limit is lifted, the last one by the caller.
    """
    limited, end = True, time.monotonic() + timeout_s
    while vehicle.wait_line('summary {', block_s) is None and time.monotonic() < end:
        if limited:
            link.unlimit()
            res.link_windows[-1] = (res.link_windows[-1][0], time.time())
        else:
            link.limit(rate)
            res.link_windows.append((time.time(), float('inf')))
        limited = not limited


def fly_over_link(link: GroundLink, case: str, scenario: str, out_dir: pathlib.Path,
                  rate: str = '2mbit', cut_at_s: float = 2.0, cut_for_s: float = 5.0,
                  keep_after_s: Optional[float] = None, duration_s: float = 120.0,
                  domain: Optional[int] = None,
                  ground_exclude: Optional[str] = GROUND_EXCLUDE,
                  limit_block_s: Optional[float] = None) -> TrialResult:
    """Fly ``scenario`` once over ``link`` in ``case`` (see the module docstring).

    Args:
        link: the set-up namespaces (its rate limit is removed at the end).
        case: ``reference``, ``limited`` or ``cut``.
        scenario: scenario name or YAML path (as ``uam-graph --scenario``).
        out_dir: where the bags and the logs go (``vehicle_bag``, ``ground_bag``, ``*.log``).
        rate: the tbf rate of ``limited``.
        limit_block_s: ``limited`` only: with a value, from the start on the limit is
            lifted and put back every that many seconds; None: on for the whole flight.
        cut_at_s, cut_for_s: the cut of ``cut``, from the vehicle's SLIDING on.
        keep_after_s: with a value, ``--fault mark:sim:SLIDING+<value>:0`` keeps the vehicle
            graph up until SLIDING + value + 10 s (its report window) even after DONE, so
            that the ground's view after a late cut is watched; None: it ends at DONE.
        duration_s: the vehicle graph's ``--duration`` (from its bring-up on).
        domain: the ROS domain (default: a random one; the namespaces isolate it anyway).
        ground_exclude: the ground recorder's ``--exclude-regex`` (default: the raw
            images, which must not cross the radio, docs/deploy.md; None: record all).

    Raises:
        TrialError: when the graph or the ground did not come up; ValueError: bad case.
    """
    if case not in CASES:
        raise ValueError(f'case {case!r}: expected one of {", ".join(CASES)}')
    t_wall = time.monotonic()
    out_dir.mkdir(parents=True, exist_ok=True)
    res = TrialResult(case=case, rate=rate if case == 'limited' else None)
    base = dict(os.environ, PYTHONUNBUFFERED='1',
                ROS_DOMAIN_ID=str(domain if domain is not None else pick_free_domain()))
    v_env, g_env = link.env(VEHICLE, base), link.env(GROUND, base)
    vehicle_bag, ground_bag = str(out_dir / 'vehicle_bag'), str(out_dir / 'ground_bag')
    res.vehicle_bag, res.ground_bag = vehicle_bag, ground_bag
    procs: List[_Proc] = []
    if case == 'limited':
        link.limit(rate)
        res.link_windows.append((time.time(), float('inf')))
    try:
        procs = _start(link, scenario, out_dir, v_env, g_env, res, duration_s, keep_after_s,
                       ground_exclude)
        vehicle, echo, mission = procs[-1], procs[1], procs[2]
        mission.send('start')
        t_start = time.monotonic()
        if case == 'limited' and limit_block_s is not None:
            _alternate_limit(link, rate, vehicle, limit_block_s, duration_s + 30.0, res)
        sliding = _first_mode_line(vehicle, Mode.SLIDING, duration_s)
        if sliding is None:
            res.notes.append('SLIDING never reached')
        elif case == 'cut':
            time.sleep(max(0.0, sliding + cut_at_s - time.monotonic()))
            res.t_cut, res.wall_cut = time.monotonic(), time.time()
            link.cut()
            time.sleep(cut_for_s)
            link.restore()
            res.t_restore, res.wall_restore = time.monotonic(), time.time()
            res.link_windows.append((res.wall_cut, res.wall_restore))
        if vehicle.wait_line('summary {', duration_s + 30.0) is None:
            res.notes.append('the vehicle graph printed no summary')
        res.vehicle_exit = vehicle.stop(30.0, grace_s=30.0)
        res.ground_exit = mission.stop()
        res.ground_done = mission.wait_line('ground done', 0.0) is not None
        for proc in procs:
            proc.stop()
        _collect(res, link, vehicle, echo, t_start)
    finally:
        for proc in procs:
            proc.stop(5.0)
        if case == 'limited':
            link.unlimit()
            if res.link_windows and res.link_windows[-1][1] == float('inf'):
                res.link_windows[-1] = (res.link_windows[-1][0], time.time())
        res.wall_s = time.monotonic() - t_wall
    return res
