"""Fault injection for ``uam-graph``: fault specs, the MAVLink relay, the fault report (pure).

No rclpy here: ``uam_sim.bringup.fault_runner`` acts on the processes and
``uam_sim.bringup.watcher`` feeds the supervisor's samples in.

A fault is ``KIND:NODE:AT:FOR`` (:func:`parse_fault`):

- ``stop``: SIGSTOP the node, SIGCONT it ``FOR`` s later;
- ``kill``: SIGKILL the node (``FOR`` is ignored and may be left out); with ``--respawn`` the
  supervisor restarts it with the same argv, otherwise the run ends with the node dead;
- ``link``: the MAVLink link between ``mavlink_bridge`` and ``sim`` silent for ``FOR`` s, both
  directions (:class:`UdpRelay` drops the datagrams); ``NODE`` names either end; on the DDS
  stacks (``px4_bridge``, ``mavros_bridge``) the sim's stand-in stalls its link for ``FOR`` s
  (``uam_sim.world.link_stall``), as a stalled uXRCE-DDS agent or MAVROS serial link does;
- ``camera``: the ``sim`` camera at ``CAMERA_FAULT_HZ`` for ``FOR`` s (``NODE`` is ``sim``);
- ``mark``: no action, only the report's bookkeeping (a fault-free reference run);
  ``NODE`` is ``-`` or any node.

``AT`` is ``MODE``, ``MODE+S`` (``SLIDING+1.5``: 1.5 s after the first entry into SLIDING as
``controller/mode`` announced it) or a plain number of seconds from ``controller/start``.

The report (:class:`FaultReport`) records per fault the ground-truth position at its start,
the largest distance from it over the next ``WINDOW_S`` seconds, the peak contact force
in that window and the autopilot hold's own drift over it (how far the autopilot's
position estimate moved against the truth: a hold flies the estimate, so the vehicle moves
that much without any fault of the graph's); for the whole flight the peak ``|force|``,
the peak low-passed normal force, the autopilot modes and whether one of them was a hold /
land mode (a hand-over).
:func:`judge` turns a summary into the fault matrix's pass / fail checks.
"""

from dataclasses import dataclass
import math
import select
import socket
import threading
import time
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

from uam_common.modes import Mode

KINDS = ('stop', 'kill', 'link', 'camera', 'mark')
LINK_ENDS = ('sim', 'mavlink_bridge', 'px4_bridge', 'mavros_bridge')
CAMERA_FAULT_HZ = 10.0
WINDOW_S = 10.0
MAX_FOR_S = 600.0
NORMAL_FORCE_TAU_S = 0.04        # the controller's force low-pass (ControllerConfig)
# Autopilot modes that mean the autopilot flies the vehicle itself (uam_bridge.mav names).
HANDOVER_FCU_MODES = ('AUTO.LOITER', 'AUTO.LAND', 'AUTO.RTL', 'POSCTL', 'LOITER', 'LAND',
                      'ALT_HOLD', 'RTL', 'BRAKE')
OFFBOARD_FCU_MODES = ('OFFBOARD', 'GUIDED_NOGPS')

Vec3 = Tuple[float, float, float]


class FaultError(ValueError):
    """A fault spec is invalid; the message names the field, the value and what is allowed."""


@dataclass(frozen=True)
class FaultSpec:
    """One ``--fault KIND:NODE:AT:FOR``.

    Attributes:
        kind: one of ``KINDS``.
        node: the node it acts on (``-`` for ``mark``).
        mode: the mode whose first entry starts the clock, or None (from controller/start).
        offset_s: seconds after that entry (or after controller/start), >= 0.
        for_s: duration of the fault, s (0 for ``kill`` and ``mark``).
    """

    kind: str
    node: str
    mode: Optional[str] = None
    offset_s: float = 0.0
    for_s: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise FaultError(f'kind = {self.kind!r} must be one of {", ".join(KINDS)}')
        if not (math.isfinite(self.offset_s) and 0.0 <= self.offset_s <= 3600.0):
            raise FaultError(f'offset = {self.offset_s!r} s must be in [0, 3600]')
        if not (math.isfinite(self.for_s) and 0.0 <= self.for_s <= MAX_FOR_S):
            raise FaultError(f'FOR = {self.for_s!r} s must be in [0, {MAX_FOR_S:g}]')
        if self.kind in ('stop', 'link', 'camera') and self.for_s <= 0.0:
            raise FaultError(f'{self.kind}: FOR = {self.for_s!r} s must be > 0')
        if self.kind == 'link' and self.node not in LINK_ENDS:
            raise FaultError(f'link: NODE = {self.node!r} must be one of {", ".join(LINK_ENDS)}'
                             ' (either end of the autopilot link)')
        if self.kind == 'camera' and self.node != 'sim':
            raise FaultError(f'camera: NODE = {self.node!r} must be sim')

    @property
    def text(self) -> str:
        """Return the spec as ``KIND:NODE:AT:FOR``."""
        at = f'{self.offset_s:g}' if self.mode is None else (
            self.mode + (f'+{self.offset_s:g}' if self.offset_s else ''))
        return f'{self.kind}:{self.node}:{at}:{self.for_s:g}'

    def start_s(self, flight_start_s: Optional[float],
                mode_entries: Mapping[str, float]) -> Optional[float]:
        """Return when the fault starts (the clock of the arguments), None while unknown.

        Args:
            flight_start_s: when controller/start answered (None before).
            mode_entries: first entry time of each mode seen so far.
        """
        if self.mode is None:
            return None if flight_start_s is None else flight_start_s + self.offset_s
        entry = mode_entries.get(self.mode)
        return None if entry is None else entry + self.offset_s


def _number(field_name: str, text: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise FaultError(f'--fault {spec!r}: {field_name} = {text!r} is not a number') from None
    return value


def parse_fault(spec: str, nodes: Sequence[str], modes: Sequence[str]) -> FaultSpec:
    """Return the :class:`FaultSpec` of ``KIND:NODE:AT:FOR`` (``FOR`` optional for kill, mark).

    Args:
        spec: the ``--fault`` argument.
        nodes: the nodes of this graph (a fault on another one is refused).
        modes: the controller's mode names (``AT`` may name one).

    Raises:
        FaultError: naming the part that is wrong.
    """
    parts = spec.split(':')
    if len(parts) == 3 and parts[0] in ('kill', 'mark'):
        parts.append('0')
    if len(parts) != 4:
        raise FaultError(f'--fault {spec!r}: expected KIND:NODE:AT:FOR (e.g. '
                         'stop:tag_detector:SLIDING+1:2)')
    kind, node, at, for_text = (p.strip() for p in parts)
    if kind not in KINDS:
        raise FaultError(f'--fault {spec!r}: KIND = {kind!r} must be one of {", ".join(KINDS)}')
    if not (kind == 'mark' and node == '-') and node not in nodes:
        raise FaultError(f'--fault {spec!r}: NODE = {node!r} is not a node of this graph '
                         f'({", ".join(nodes)})')
    name, plus, offset = at.partition('+')
    try:
        float(at)
        timed = True
    except ValueError:
        timed = False
    if not timed:
        if name not in modes:
            raise FaultError(f'--fault {spec!r}: mode {name!r} must be one of '
                             f'{", ".join(modes)}')
        mode: Optional[str] = name
        offset_s = _number('offset', offset, spec) if plus else 0.0
    else:
        mode = None
        offset_s = _number('AT', at, spec)
    try:
        return FaultSpec(kind, node, mode, offset_s, _number('FOR', for_text, spec))
    except FaultError as err:
        raise FaultError(f'--fault {spec!r}: {err}') from None


class UdpRelay:
    """Forward UDP datagrams both ways between a ``udpout`` client and a ``udpin`` server.

    The client (the sim's autopilot) sends to ``127.0.0.1:listen_port``; the relay forwards
    to ``127.0.0.1:target_port`` (the bridge) from its own socket and sends the answers back
    to the client's last address. :meth:`silence` drops every datagram, both directions,
    for a while. A thread does the forwarding; :meth:`close` stops it. ``tap`` (optional)
    is called in that thread with ``(direction, datagram, t_rx)`` for every datagram
    forwarded (``to_server`` / ``to_client``, ``t_rx`` = ``time.time()`` at receipt): the
    benchmarks timestamp the bridge's setpoints on the wire with it.

    Raises:
        OSError: when ``listen_port`` cannot be bound.
    """

    def __init__(self, listen_port: int, target_port: int, host: str = '127.0.0.1',
                 tap: Optional[Callable[[str, bytes, float], None]] = None) -> None:
        self._tap = tap
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._front.bind((host, int(listen_port)))
            self._back.bind((host, 0))
        except OSError:
            self._front.close()
            self._back.close()
            raise
        self._target = (host, int(target_port))
        self._client: Optional[Tuple[str, int]] = None
        self._silent_until = -math.inf
        self._lock = threading.Lock()
        self.counts = {'to_server': 0, 'to_client': 0, 'dropped': 0, 'errors': 0}
        self._run = True
        self._thread = threading.Thread(target=self._loop, name='mavlink-relay', daemon=True)
        self._thread.start()

    @property
    def silent(self) -> bool:
        """Return True while datagrams are dropped."""
        return time.monotonic() < self._silent_until

    def silence(self, duration_s: float) -> None:
        """Drop every datagram, both directions, for ``duration_s`` from now."""
        with self._lock:
            self._silent_until = time.monotonic() + float(duration_s)

    def _loop(self) -> None:
        socks = [self._front, self._back]
        while self._run:
            try:
                ready, _, _ = select.select(socks, [], [], 0.1)
            except (OSError, ValueError):
                return
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                    t_rx = time.time()
                except OSError:           # e.g. ICMP port unreachable before the bridge binds
                    self.counts['errors'] += 1
                    continue
                if sock is self._front:
                    self._client = addr
                    dest, key = self._target, 'to_server'
                else:
                    dest, key = self._client, 'to_client'
                if dest is None:
                    continue
                if self.silent:
                    self.counts['dropped'] += 1
                    continue
                try:
                    (self._back if sock is self._front else self._front).sendto(data, dest)
                    self.counts[key] += 1
                except OSError:
                    self.counts['errors'] += 1
                    continue
                if self._tap is not None:
                    self._tap(key, data, t_rx)

    def close(self) -> None:
        """Stop forwarding and close both sockets (idempotent)."""
        if self._run:
            self._run = False
            self._thread.join(2.0)
            self._front.close()
            self._back.close()


class LowPass:
    """First-order low-pass on scalar samples, time constant ``tau_s`` (s, > 0)."""

    def __init__(self, tau_s: float) -> None:
        self.tau_s = float(tau_s)
        self.y: Optional[float] = None
        self._t: Optional[float] = None

    def update(self, t_s: float, x: float) -> float:
        """Return the filtered value after sample ``x`` at time ``t_s`` (s)."""
        if self.y is None or self._t is None:
            self.y = float(x)
        elif t_s > self._t:
            self.y += (1.0 - math.exp(-(t_s - self._t) / self.tau_s)) * (float(x) - self.y)
        self._t = t_s if self._t is None else max(self._t, t_s)
        return self.y


@dataclass
class FaultWindow:
    """What followed one fault: the position at its start and the worst that came after.

    ``max_dist_m`` and ``peak_force_n`` cover ``WINDOW_S`` from the start, ``peak_after_n``
    the rest of the run.
    """

    t_start_s: float
    p0_w: Optional[Vec3]
    max_dist_m: float = 0.0
    peak_force_n: float = 0.0
    peak_after_n: float = 0.0
    t_last_s: float = -math.inf
    err0_w: Optional[Vec3] = None       # autopilot estimate - truth at the start
    hold_drift_m: Optional[float] = None
    end_dist_m: float = 0.0             # where the vehicle ended up: the last distance

    def covered_s(self) -> float:
        """Return how much of the window was observed, s."""
        return max(0.0, min(WINDOW_S, self.t_last_s - self.t_start_s))


class FaultReport:
    """Samples of the flight -> the ``summary`` of ``uam-graph`` (see the module docstring).

    Times are the supervisor's (monotonic, s); the low-pass runs on the message stamps.
    """

    def __init__(self) -> None:
        self.p_w: Optional[Vec3] = None
        self.windows: Dict[int, FaultWindow] = {}
        self.peak_force_n = 0.0
        self.peak_normal_n = 0.0
        self.force_samples = 0
        self.fcu_modes: List[str] = []
        self._normal = LowPass(NORMAL_FORCE_TAU_S)
        self._offboard_seen = False
        self._done = False
        self.handover = False

    def on_position(self, t_s: float, p_w: Sequence[float]) -> None:
        """Add a ground-truth position (m, W) received at ``t_s``."""
        self.p_w = (float(p_w[0]), float(p_w[1]), float(p_w[2]))
        for w in self.windows.values():
            if w.p0_w is None:
                w.p0_w = self.p_w
            w.end_dist_m = math.dist(w.p0_w, self.p_w)
            if t_s <= w.t_start_s + WINDOW_S:
                w.max_dist_m = max(w.max_dist_m, w.end_dist_m)
                w.t_last_s = max(w.t_last_s, t_s)

    def on_estimate(self, t_s: float, p_est_w: Sequence[float]) -> None:
        """Add the autopilot's own position estimate (m, W) received at ``t_s``."""
        if self.p_w is None:
            return
        err = tuple(float(p_est_w[i]) - self.p_w[i] for i in range(3))
        for w in self.windows.values():
            if w.err0_w is None:
                w.err0_w = err
                w.hold_drift_m = 0.0
            elif t_s <= w.t_start_s + WINDOW_S:
                w.hold_drift_m = max(w.hold_drift_m, math.dist(w.err0_w, err))

    def on_force(self, t_s: float, stamp_s: float, magnitude_n: float, normal_n: float) -> None:
        """Add a contact force sample: ``|f|`` and its component along the surface normal, N."""
        self.force_samples += 1
        self.peak_force_n = max(self.peak_force_n, float(magnitude_n))
        self.peak_normal_n = max(self.peak_normal_n, self._normal.update(stamp_s, normal_n))
        for w in self.windows.values():
            if w.t_start_s <= t_s:
                w.peak_after_n = max(w.peak_after_n, float(magnitude_n))
                if t_s <= w.t_start_s + WINDOW_S:
                    w.peak_force_n = max(w.peak_force_n, float(magnitude_n))

    def on_fcu_mode(self, mode: str, armed: bool = True) -> None:
        """Add the autopilot mode of an ``fcu/state`` message (a hand-over needs it armed)."""
        if not self.fcu_modes or self.fcu_modes[-1] != mode:
            self.fcu_modes.append(mode)
        if mode in OFFBOARD_FCU_MODES:
            self._offboard_seen = True
        elif self._offboard_seen and armed and mode in HANDOVER_FCU_MODES and not self._done:
            self.handover = True

    def on_controller_mode(self, mode: str) -> None:
        """Add a controller mode name: the hold that follows DONE is the end, not a hand-over."""
        self._done = mode == Mode.DONE

    def fault_started(self, index: int, t_s: float) -> None:
        """Open the window of fault ``index`` at ``t_s`` (at the last position received)."""
        self.windows[index] = FaultWindow(t_s, self.p_w)

    def windows_done(self, now_s: float) -> bool:
        """Return True when every opened window has run its ``WINDOW_S``."""
        return all(now_s >= w.t_start_s + WINDOW_S for w in self.windows.values())

    def window_summary(self, index: int) -> Optional[Dict[str, Any]]:
        """Return the report of fault ``index`` (None if it never started)."""
        w = self.windows.get(index)
        if w is None:
            return None
        return {'p_w': list(w.p0_w) if w.p0_w else None, 'max_dist_m': w.max_dist_m,
                'peak_force_n': w.peak_force_n, 'peak_after_n': w.peak_after_n,
                'hold_drift_m': w.hold_drift_m, 'window_s': w.covered_s(),
                'end_dist_m': w.end_dist_m}

    def hold_drift_m(self) -> Optional[float]:
        """Return the largest hold drift over the windows (None without an estimate)."""
        drifts = [w.hold_drift_m for w in self.windows.values() if w.hold_drift_m is not None]
        return max(drifts) if drifts else None


def judge(summary: Mapping[str, Any], force_limit_n: float, flyaway_m: float = 0.5,
          nominal_m: float = 0.0) -> Dict[str, Any]:
    """Return the fault matrix's checks of one ``uam-graph`` summary.

    Args:
        summary: the ``summary {json}`` of the run.
        force_limit_n: the largest contact force allowed, N (2 h*).
        flyaway_m: allowed distance beyond the allowance, m.
        nominal_m: the motion the mission itself makes in the window, m (from a fault-free
            run with a ``mark`` at the same instant; 0 when unknown).

    A run ends well in DONE (the autopilot in offboard, or in its hold: since issue 16 the
    bridge hands the vehicle to the hold at DONE) or in a clean hand-over (armed in a hold).
    Where the vehicle ended up (``end_dist_m``, from the position at the fault) counts like
    the 10 s window unless the mission went on to DONE. A respawned controller (``respawns``
    names ``hybrid_controller`` or ``onboard``) must have rejoined: not IDLE at the end.

    Returns:
        ``{'force': bool, 'flyaway': bool, 'ended': bool, 'rejoined': bool, 'dist_m': float
        or None, 'end_dist_m': float or None, 'allowance_m': float, 'ok': bool}``
        (``flyaway`` True = no flyaway).
    """
    drift = summary.get('hold_drift_m')
    allowance = float(nominal_m) + (float(drift) if drift is not None else 0.0)
    faults = summary.get('faults', [])
    dists = [f['max_dist_m'] for f in faults if f.get('max_dist_m') is not None]
    dist = max(dists) if dists else None
    ends = [f['end_dist_m'] for f in faults if f.get('end_dist_m') is not None]
    end_dist = max(ends) if ends else None
    force_ok = summary.get('peak_force_n') is not None and summary['peak_force_n'] <= force_limit_n
    final = summary.get('final_mode')
    fly_ok = dist is None or dist <= allowance + flyaway_m
    if final != Mode.DONE and end_dist is not None:
        fly_ok = fly_ok and end_dist <= allowance + flyaway_m
    fcu_final = summary.get('fcu_mode_final') or ''
    armed = summary.get('fcu_armed_final', True)
    handed = fcu_final in HANDOVER_FCU_MODES and bool(armed)
    done = final == Mode.DONE and (not fcu_final or fcu_final in OFFBOARD_FCU_MODES or handed)
    ended = (done or handed) and not summary.get('died')
    respawned = set(summary.get('respawns') or {}) & {'hybrid_controller', 'onboard'}
    rejoined = not respawned or final != Mode.IDLE
    return {'force': force_ok, 'flyaway': fly_ok, 'ended': ended, 'rejoined': rejoined,
            'dist_m': dist, 'end_dist_m': end_dist, 'allowance_m': allowance,
            'ok': force_ok and fly_ok and ended and rejoined}
