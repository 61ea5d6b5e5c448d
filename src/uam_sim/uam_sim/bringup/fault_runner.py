"""The ``--fault`` schedule of ``uam-graph``: check the specs, then act them out in time.

No rclpy here: the runner acts on the processes through the :class:`Supervisor`, on the
link through the :class:`UdpRelay` and on the camera through the watcher's
``set_parameters`` (``uam_sim.bringup.watcher``); the fault kinds, specs and the report
are ``uam_sim.bringup.faults``.
"""

import os
import signal
from typing import Dict, List, Optional, Sequence, Tuple, TYPE_CHECKING

from uam_control.controller import MODES

from .faults import CAMERA_FAULT_HZ, FaultError, FaultSpec, parse_fault, UdpRelay
from .processes import free_udp_port, say, Supervisor

if TYPE_CHECKING:       # for the annotations only: the watcher imports rclpy
    from .watcher import Watcher


def parse_faults(texts: Sequence[str], nodes: Sequence[str], actuation: str,
                 stack: str) -> List[FaultSpec]:
    """Return the ``--fault`` specs, checked against this graph.

    Raises:
        FaultError: for a bad spec or one this graph cannot act out.
    """
    specs = [parse_fault(text, nodes, MODES) for text in texts]
    if any(f.kind == 'link' for f in specs) and actuation != 'mavlink':
        raise FaultError('--fault link:...: needs --actuation mavlink (there is no MAVLink '
                         'link with --actuation force)')
    return specs


def relay_ports(faults: Sequence[str], overrides: Dict[str, Dict[str, object]],
                stack: str) -> Tuple[int, Optional[int]]:
    """Return ``(sim port, bridge port or None)``; with a link fault, route the bridge to it.

    With a ``link`` fault among the ``--fault`` texts the bridge listens on a port of its
    own (set in ``overrides``) and the relay joins it to the sim's; on the DDS stacks
    (``stack`` px4 or mavros) there is no relay: the link stalls in the sim's stand-in.

    Raises:
        FaultError: when ``--set`` already chose the link's address.
    """
    sim_port = free_udp_port()
    if stack != 'mavlink' or not any(f.split(':', 1)[0] == 'link' for f in faults):
        return sim_port, None       # the DDS stacks' link stalls in the sim's stand-in
    for node, name in (('sim', 'mavlink_url'), ('mavlink_bridge', 'fcu_url')):
        if name in overrides.get(node, {}):
            raise FaultError(f'--set {node}.{name} cannot be combined with a link fault (the '
                             'link then goes through the relay)')
    bridge_port = free_udp_port()
    overrides.setdefault('mavlink_bridge', {})['fcu_url'] = f'udpin:127.0.0.1:{bridge_port}'
    return sim_port, bridge_port


class FaultRunner:
    """Acts the ``--fault`` specs out at their time and keeps what each one did."""

    def __init__(self, specs: Sequence[FaultSpec], sup: Supervisor, watch: 'Watcher',
                 relay: Optional[UdpRelay], camera_rate_hz: float) -> None:
        self.specs = list(specs)
        self.sup, self.watch, self.relay = sup, watch, relay
        self.camera_rate_hz = float(camera_rate_hz)        # what the sim was started with
        self.state = ['pending'] * len(self.specs)          # pending | active | done
        self.t_start: List[Optional[float]] = [None] * len(self.specs)
        self.t_end: List[Optional[float]] = [None] * len(self.specs)
        self.detail: List[Dict[str, object]] = [{} for _ in self.specs]
        self._answers: List[Tuple[int, str, float, object]] = []

    def _say(self, i: int, now: float, text: str) -> None:
        spec = self.specs[i]
        say(f'fault {now:.2f} {spec.kind} {spec.node} {text}')

    def step(self, now: float, flight_start: Optional[float]) -> None:
        """Start and end the faults that are due at ``now`` (supervisor time, s)."""
        for i, spec in enumerate(self.specs):
            if self.state[i] == 'pending':
                t = spec.start_s(flight_start, self.watch.mode_entries)
                if t is not None and now >= t:
                    self._begin(i, now)
            elif self.state[i] == 'active' and now >= self.t_start[i] + spec.for_s:
                self._end(i, now)
        for item in list(self._answers):
            i, what, t_sent, future = item
            if future.done():
                self._answers.remove(item)
                result = future.result()
                ok = bool(result and result.results and result.results[0].successful)
                reason = '' if ok or not result or not result.results else \
                    f': {result.results[0].reason}'
                self.detail[i][f'{what}_ok'] = ok
                self._say(i, now, f'set_parameters ({what}) {"ok" if ok else "refused"}'
                          f'{reason} after {now - t_sent:.2f} s')
            elif now - t_sent > 5.0:
                self._answers.remove(item)
                self.detail[i][f'{what}_ok'] = False
                self._say(i, now, f'set_parameters ({what}): no answer in 5 s')

    def _set_camera(self, i: int, now: float, hz: float, what: str) -> None:
        self._set_param(i, now, 'camera_rate_hz', hz, what)

    def _set_param(self, i: int, now: float, name: str, value: float, what: str) -> None:
        self._answers.append((i, what, now, self.watch.set_parameter(name, value)))

    def _begin(self, i: int, now: float) -> None:
        spec = self.specs[i]
        self.t_start[i] = now
        self.state[i] = 'active'
        if self.watch.report is not None:
            self.watch.report.fault_started(i, now)
        where = self.sup.process_of(spec.node)
        where = f' (the {where} process: every vehicle node)' if where != spec.node else ''
        if spec.kind == 'stop':
            pid = self.sup.signal(spec.node, signal.SIGSTOP)
            self.detail[i]['pid'] = pid
            self._say(i, now, f'SIGSTOP pid {pid} for {spec.for_s:g} s{where}' if pid else
                      'not running: nothing stopped')
        elif spec.kind == 'kill':
            pid = self.sup.signal(spec.node, signal.SIGKILL)
            self.detail[i]['pid'] = pid
            self._say(i, now, f'SIGKILL pid {pid}{where}' if pid else
                      'not running: nothing killed')
            self._finish(i, now)
        elif spec.kind == 'link' and self.relay is None:    # px4 / mavros: the stand-in
            self._set_param(i, now, 'link_silent_s', spec.for_s, 'stall')
            self._say(i, now, f"the stand-in's link stalled for {spec.for_s:g} s")
        elif spec.kind == 'link':
            self.relay.silence(spec.for_s)
            self.detail[i]['dropped_before'] = self.relay.counts['dropped']
            self._say(i, now, f'MAVLink link sim <-> mavlink_bridge silent for {spec.for_s:g} s')
        elif spec.kind == 'camera':
            self._set_camera(i, now, CAMERA_FAULT_HZ, 'drop')
            self._say(i, now, f'camera_rate_hz {CAMERA_FAULT_HZ:g} for {spec.for_s:g} s')
        else:
            self._say(i, now, 'mark (no action)')
            self._finish(i, now)

    def _end(self, i: int, now: float, why: str = '') -> None:
        spec = self.specs[i]
        if spec.kind == 'stop':
            pid = self.detail[i].get('pid')
            if pid:
                try:
                    os.kill(int(pid), signal.SIGCONT)
                    self._say(i, now, f'SIGCONT pid {pid}{why}')
                except ProcessLookupError:
                    self._say(i, now, f'pid {pid} gone before SIGCONT{why}')
        elif spec.kind == 'link' and self.relay is None:
            self._set_param(i, now, 'link_silent_s', 0.0, 'resume')
            self._say(i, now, f"the stand-in's link back{why}")
        elif spec.kind == 'link':
            self.relay.silence(0.0)
            dropped = self.relay.counts['dropped'] - int(self.detail[i]['dropped_before'])
            self.detail[i]['dropped'] = dropped
            self._say(i, now, f'link restored ({dropped} datagrams dropped){why}')
        elif spec.kind == 'camera':
            self._set_camera(i, now, self.camera_rate_hz, 'restore')
            self._say(i, now, f'camera_rate_hz back to {self.camera_rate_hz:g}'
                      f'{" (the scenario rate)" if not self.camera_rate_hz else ""}{why}')
        self._finish(i, now)

    def _finish(self, i: int, now: float) -> None:
        self.state[i] = 'done'
        self.t_end[i] = now

    def finish_all(self, now: float) -> None:
        """End the active faults (SIGCONT, link back) because the run ends."""
        for i, state in enumerate(self.state):
            if state == 'active':
                self._end(i, now, ' (run ending)')

    def busy(self) -> bool:
        """Return True while a fault is active or a timed one is still to come."""
        return any(st == 'active' or (st == 'pending' and spec.mode is None)
                   for st, spec in zip(self.state, self.specs))

    def summary(self) -> List[Dict[str, object]]:
        """Return one dict per fault: the spec, when it acted and the report's window."""
        out = []
        for i, spec in enumerate(self.specs):
            item: Dict[str, object] = {
                'spec': spec.text, 'kind': spec.kind, 'node': spec.node,
                'fired': self.t_start[i] is not None, 't_start_s': self.t_start[i],
                't_end_s': self.t_end[i]}
            item.update(self.detail[i])
            item.pop('dropped_before', None)
            window = self.watch.report.window_summary(i) if self.watch.report else None
            item.update(window or {'p_w': None, 'max_dist_m': None, 'peak_force_n': None,
                                   'peak_after_n': None, 'window_s': None})
            out.append(item)
        return out
