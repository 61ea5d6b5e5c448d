"""The health of one node over a reporting period, for ``/diagnostics`` (pure: no rclpy).

``NodeHealth`` counts what a node takes in and puts out between two reports and turns that
into one status: a level (``OK``, ``WARN``, ``ERROR``, the values of
diagnostic_msgs/DiagnosticStatus), a one-line message and key/value pairs. The node shell
(``uam_common.ros.diagnostics.NodeDiagnostics``) feeds it from the callbacks and publishes
the report as a DiagnosticStatus at 1 Hz.

Key/value pairs of a report (rates over the period since the previous report):
    ``main input``: the topic whose latency is measured (or ``-``);
    ``in <topic> (Hz)``: one per input topic seen so far (the main input from the start);
    ``out <topic> (Hz)``: one per output topic seen so far;
    ``drop <reason>``: the node's drop counters, cumulative;
    ``latency p50 (ms)``, ``latency max (ms)``: the main input's latency (the node clock at
        arrival minus the message stamp) over the period, ``-`` without a sample;
    ``period (s)``: the length of the period.

Levels:
    ``ERROR``: the drops of the period reach ``error_drop_fraction`` of the main input's
        messages of the period, or the latency p50 exceeds ``latency_error_s``;
    ``WARN``: anything dropped in the period, the latency p50 above ``latency_warn_s``, or
        the main input silent for the whole period after it had arrived before;
    ``OK`` otherwise.
"""

from dataclasses import dataclass
import math
from typing import Dict, List, Mapping, Optional, Tuple

from .errors import ConfigError
from .settings import setting, validate

OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = ('OK', 'WARN', 'ERROR')


class HealthConfigError(ConfigError):
    """A ``HealthConfig`` field is out of range; the message names it and its value."""


@dataclass(frozen=True)
class HealthConfig:
    """Thresholds of the levels.

    Attributes:
        latency_warn_s: main-input latency p50 above this -> WARN, s (> 0).
        latency_error_s: main-input latency p50 above this -> ERROR, s (>= latency_warn_s).
        error_drop_fraction: drops of a period at least this fraction of the main input's
            messages -> ERROR (> 0).

    Raises:
        HealthConfigError: for a value out of range.
    """

    latency_warn_s: float = setting(0.1, lo=1e-6, hi=3600.0, unit='s',
                                    doc='main-input latency p50 above this -> WARN')
    latency_error_s: float = setting(0.5, lo=1e-6, hi=3600.0, unit='s',
                                     doc='main-input latency p50 above this -> ERROR '
                                         '(>= latency_warn_s)')
    error_drop_fraction: float = setting(0.5, lo=1e-6, hi=1e6,
                                         doc='drops of a period at least this fraction of the '
                                             "main input's messages -> ERROR")

    def __post_init__(self) -> None:
        validate(self, HealthConfigError)
        if self.latency_error_s < self.latency_warn_s:
            raise HealthConfigError(f'latency_error_s = {self.latency_error_s} must be >= '
                                    f'latency_warn_s = {self.latency_warn_s}')


@dataclass(frozen=True)
class HealthReport:
    """One period's status: ``level`` (OK / WARN / ERROR), ``message`` and ``values``."""

    level: int
    message: str
    values: Tuple[Tuple[str, str], ...]

    def value(self, key: str) -> Optional[str]:
        """Return the value of ``key``, or None."""
        return dict(self.values).get(key)


def _ms(value_s: Optional[float]) -> str:
    return '-' if value_s is None else f'{1e3 * value_s:.1f}'


class NodeHealth:
    """Counters of one node between two reports (see the module docstring).

    Args:
        main_input: the topic whose latency and silence are watched, or None.
        start_s: the node clock when counting starts, s.
        config: the thresholds of the levels.
    """

    def __init__(self, main_input: Optional[str], start_s: float,
                 config: HealthConfig = HealthConfig()) -> None:
        self.main_input = main_input
        self.config = config
        self._t_last = float(start_s)
        self._inputs: Dict[str, int] = {} if main_input is None else {main_input: 0}
        self.received: Dict[str, int] = dict(self._inputs)     # since the start, by topic
        self._outputs: Dict[str, int] = {}
        self._latencies: List[float] = []
        self._main_seen = False
        self._drops_before = 0

    def input(self, topic: str, latency_s: Optional[float] = None) -> None:
        """Count one message received on ``topic``; ``latency_s`` for the main input, s."""
        self._inputs[topic] = self._inputs.get(topic, 0) + 1
        self.received[topic] = self.received.get(topic, 0) + 1
        if latency_s is not None and topic == self.main_input and math.isfinite(latency_s):
            self._latencies.append(latency_s)

    def output(self, topic: str) -> None:
        """Count one message published on ``topic``."""
        self._outputs[topic] = self._outputs.get(topic, 0) + 1

    def report(self, now_s: float, drops: Mapping[str, int]) -> HealthReport:
        """Return the status of the period ending at ``now_s`` and start the next one.

        Args:
            now_s: the node clock, s.
            drops: the node's cumulative drop counters by reason.
        """
        cfg = self.config
        period = max(now_s - self._t_last, 1e-9)
        self._t_last = now_s
        lat = sorted(self._latencies)
        p50 = None if not lat else (lat[(len(lat) - 1) // 2] + lat[len(lat) // 2]) / 2.0
        worst = lat[-1] if lat else None
        total_drops = sum(int(n) for n in drops.values())
        new_drops = total_drops - self._drops_before
        self._drops_before = total_drops
        main_count = self._inputs.get(self.main_input, 0) if self.main_input else 0

        level, why = OK, []
        if new_drops > 0:
            level = WARN
            why.append(f'{new_drops} dropped in {period:.1f} s')
            if main_count > 0 and new_drops >= cfg.error_drop_fraction * main_count:
                level = ERROR
                why[-1] += f' ({main_count} {self.main_input} received)'
        if p50 is not None and p50 > cfg.latency_warn_s:
            level = max(level, ERROR if p50 > cfg.latency_error_s else WARN)
            why.append(f'{self.main_input} latency p50 {_ms(p50)} ms')
        if self.main_input is not None and main_count == 0 and self._main_seen:
            level = max(level, WARN)
            why.append(f'no {self.main_input} for {period:.1f} s')
        self._main_seen = self._main_seen or main_count > 0

        values: List[Tuple[str, str]] = [('main input', self.main_input or '-')]
        values += [(f'in {t} (Hz)', f'{n / period:.1f}') for t, n in self._inputs.items()]
        values += [(f'out {t} (Hz)', f'{n / period:.1f}') for t, n in self._outputs.items()]
        values += [(f'drop {r}', str(int(n))) for r, n in sorted(drops.items())]
        values += [('latency p50 (ms)', _ms(p50)), ('latency max (ms)', _ms(worst)),
                   ('period (s)', f'{period:.2f}')]
        for counts in (self._inputs, self._outputs):
            for topic in counts:
                counts[topic] = 0
        self._latencies = []
        return HealthReport(level, '; '.join(why) or 'ok', tuple(values))
