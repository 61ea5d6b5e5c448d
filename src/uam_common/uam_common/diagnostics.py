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
    ``period (s)``: the length of the period;
    ``ready`` (with a ``ReadinessSpec``): ``yes``, or ``no: `` and the missing pieces.

Readiness (``ReadinessSpec``, ``Readiness``): a node is ready when every input it needs
has arrived within its ``max_age_s`` (fresh) and every output it must have produced has
been published at least once (or, with a ``max_age_s``, within that age). The missing
pieces are named: ``waiting for camera/image_raw`` (never received), ``imu 0.8 s old (>
0.5 s)`` (stale), ``no tag/corners produced yet``. ``READINESS`` is the definition for
every node of the graph (the module docstring of each node repeats it).

Levels:
    ``ERROR``: the drops of the period reach ``error_drop_fraction`` of the main input's
        messages of the period, or the latency p50 exceeds ``latency_error_s``;
    ``WARN``: anything dropped in the period, the latency p50 above ``latency_warn_s``, or
        the main input silent for the whole period after it had arrived before;
    ``WARN`` also while the node is not ready (the message starts ``not ready: ...``);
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
        ready_max_age_s: the default freshness of a readiness input, s (> 0).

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

    ready_max_age_s: float = setting(0.5, lo=1e-3, hi=3600.0, unit='s',
                                     doc='an input needed for readiness is fresh when it '
                                         'arrived at most this long ago')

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


@dataclass(frozen=True)
class ReadinessSpec:
    """What a node needs before it is ready (see the module docstring).

    Attributes:
        inputs: the topics (or links) that must be fresh, each ``(name, max_age_s)``;
            ``max_age_s`` None takes ``HealthConfig.ready_max_age_s``.
        outputs: the outputs that must have been produced, each ``(name, max_age_s)``;
            ``max_age_s`` None: at least once since the start, else within that age.
    """

    inputs: Tuple[Tuple[str, Optional[float]], ...] = ()
    outputs: Tuple[Tuple[str, Optional[float]], ...] = ()

    def __post_init__(self) -> None:
        for name, age in self.inputs + self.outputs:
            if age is not None and not (math.isfinite(age) and age > 0.0):
                raise HealthConfigError(f'readiness of {name}: max_age_s = {age!r} must be > 0')


def _needs(*names: str) -> Tuple[Tuple[str, Optional[float]], ...]:
    return tuple((n, None) for n in names)


# The readiness of an autopilot bridge, whichever stack it speaks: imu flowing.
BRIDGE_READINESS = ReadinessSpec((), (('imu', 0.5),))
# The readiness of every node of the graph, by node name. Inputs at the default freshness;
# an output with an age must keep flowing, one without must have been produced once.
READINESS: Dict[str, ReadinessSpec] = {
    # a frame and its camera_info flowing, the tag found in one (the corners are the output)
    'tag_detector': ReadinessSpec(_needs('camera/image_raw', 'camera/camera_info'),
                                  _needs('tag/corners')),
    # corners, camera_info and attitude flowing, one q (and q_dot) published
    'image_moments': ReadinessSpec(_needs('tag/corners', 'camera/camera_info', 'imu'),
                                   _needs('image_moments')),
    # the moment pairs, attitude and contact force flowing, one disturbance published
    # (before controller/start: the hover estimate the observer will start from)
    'disturbance_observer': ReadinessSpec(_needs('image_moments', 'imu', 'contact_wrench'),
                                          _needs('disturbance')),
    # the moment pairs (image_moments with its rate), the disturbance estimate, attitude
    # and contact force flowing; its first output is the latched controller/mode (cmd/force
    # follows the start)
    'hybrid_controller': ReadinessSpec(_needs('image_moments', 'disturbance', 'imu',
                                              'contact_wrench'),
                                       _needs('controller/mode')),
    # every bridge (uam_common.ros.fcu_shell): the autopilot's attitude stream flowing out
    # as imu (it only flows while the link to the autopilot is up); cmd/force follows
    # controller/start
    'mavlink_bridge': BRIDGE_READINESS,
    'px4_bridge': BRIDGE_READINESS,
    'mavros_bridge': BRIDGE_READINESS,
    # the simulator's camera and force sensor flowing
    'sim': ReadinessSpec((), (('camera/image_raw', 0.5), ('contact_wrench', 0.5))),
}


class Readiness:
    """Tracks a ``ReadinessSpec``: when each input arrived and each output was produced.

    Args:
        spec: what is needed.
        default_age_s: the freshness of the inputs (and outputs) without their own, s.
    """

    def __init__(self, spec: ReadinessSpec, default_age_s: float = 0.5) -> None:
        self.spec = spec
        self._in = [(n, default_age_s if a is None else float(a)) for n, a in spec.inputs]
        self._out = [(n, a) for n, a in spec.outputs]
        self._seen: Dict[str, float] = {}
        self._made: Dict[str, float] = {}

    def seen(self, name: str, now_s: float) -> None:
        """Note that input ``name`` arrived at ``now_s`` (node clock, s)."""
        self._seen[name] = now_s

    def produced(self, name: str, now_s: float) -> None:
        """Note that output ``name`` was published at ``now_s`` (node clock, s)."""
        self._made[name] = now_s

    def missing(self, now_s: float) -> Tuple[str, ...]:
        """Return the missing pieces at ``now_s``, in the spec's order (empty: ready)."""
        out: List[str] = []
        for name, age in self._in:
            t = self._seen.get(name)
            if t is None:
                out.append(f'waiting for {name}')
            elif now_s - t > age:
                out.append(f'{name} {now_s - t:.1f} s old (> {age:g} s)')
        for name, age in self._out:
            t = self._made.get(name)
            if t is None:
                out.append(f'no {name} produced yet')
            elif age is not None and now_s - t > age:
                out.append(f'{name} last produced {now_s - t:.1f} s ago (> {age:g} s)')
        return tuple(out)

    def ready(self, now_s: float) -> bool:
        """Return True when nothing is missing at ``now_s``."""
        return not self.missing(now_s)

    def text(self, now_s: float) -> str:
        """Return ``yes`` or ``no: <the missing pieces>`` (the ``ready`` diagnostics value)."""
        missing = self.missing(now_s)
        return 'yes' if not missing else 'no: ' + '; '.join(missing)


def _ms(value_s: Optional[float]) -> str:
    return '-' if value_s is None else f'{1e3 * value_s:.1f}'


class NodeHealth:
    """Counters of one node between two reports (see the module docstring).

    Args:
        main_input: the topic whose latency and silence are watched, or None.
        start_s: the node clock when counting starts, s.
        config: the thresholds of the levels.
        readiness: what the node needs to be ready (None: no ``ready`` key).
    """

    def __init__(self, main_input: Optional[str], start_s: float,
                 config: HealthConfig = HealthConfig(),
                 readiness: Optional[ReadinessSpec] = None) -> None:
        self.main_input = main_input
        self.config = config
        self.readiness = None if readiness is None else Readiness(readiness,
                                                                  config.ready_max_age_s)
        self._t_last = float(start_s)
        self._inputs: Dict[str, int] = {} if main_input is None else {main_input: 0}
        self.received: Dict[str, int] = dict(self._inputs)     # since the start, by topic
        self._outputs: Dict[str, int] = {}
        self._latencies: List[float] = []
        self._main_seen = False
        self._drops_before = 0

    def input(self, topic: str, latency_s: Optional[float] = None,
              now_s: Optional[float] = None, count: int = 1) -> None:
        """Count one message received on ``topic`` at ``now_s`` (for the readiness), s.

        ``latency_s``: the main input's latency, s. ``count``: the messages it stands for
        (a polled reader's newest, with the older ones it never handed over).
        """
        if self.readiness is not None and now_s is not None:
            self.readiness.seen(topic, now_s)
        self._inputs[topic] = self._inputs.get(topic, 0) + count
        self.received[topic] = self.received.get(topic, 0) + count
        if latency_s is not None and topic == self.main_input and math.isfinite(latency_s):
            self._latencies.append(latency_s)

    def output(self, topic: str, now_s: Optional[float] = None) -> None:
        """Count one message published on ``topic`` at ``now_s`` (for the readiness), s."""
        if self.readiness is not None and now_s is not None:
            self.readiness.produced(topic, now_s)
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
        ready = None
        if self.readiness is not None:
            ready = self.readiness.text(now_s)
            if ready != 'yes':
                level = max(level, WARN)
                why.insert(0, 'not ready: ' + ready[len('no: '):])

        values: List[Tuple[str, str]] = [('main input', self.main_input or '-')]
        values += [(f'in {t} (Hz)', f'{n / period:.1f}') for t, n in self._inputs.items()]
        values += [(f'out {t} (Hz)', f'{n / period:.1f}') for t, n in self._outputs.items()]
        values += [(f'drop {r}', str(int(n))) for r, n in sorted(drops.items())]
        values += [('latency p50 (ms)', _ms(p50)), ('latency max (ms)', _ms(worst)),
                   ('period (s)', f'{period:.2f}')]
        if ready is not None:
            values.append(('ready', ready))
        for counts in (self._inputs, self._outputs):
            for topic in counts:
                counts[topic] = 0
        self._latencies = []
        return HealthReport(level, '; '.join(why) or 'ok', tuple(values))
