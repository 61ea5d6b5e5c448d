"""Reference image trajectories ``q*(t)`` with ``q*_dot`` and ``q*_ddot`` (DESIGN §8, §12).

Every trajectory has ``duration_s`` and ``sample(t_s) -> (q*, q*_dot, q*_ddot)`` with ``t_s``
the time since the trajectory started; before 0 and from ``duration_s`` on it holds its end
points with zero derivatives. Taught trajectories (``uam_control.teach``) share the interface.

:class:`TrajectorySettings` declares the sliding reference's settings once (the
``hybrid_controller``'s ``trajectory.*`` parameters and the scenario's
``mission.trajectory`` keys); :meth:`TrajectorySettings.build` makes the trajectory, whose
fields carry the same names (``x_rate_mps`` from the file to ``RampSine``).
"""

from dataclasses import dataclass
from typing import Any, Dict, Protocol, Tuple

import numpy as np
from numpy.typing import NDArray

from uam_common.errors import ConfigError, require_finite, require_positive
from uam_common.settings import default_of, setting, validate

Sample = Tuple[NDArray, NDArray, NDArray]


# The trajectory vocabulary: which fields of TrajectorySettings each type reads.
TRAJECTORY_FIELDS: Dict[str, Tuple[str, ...]] = {
    'ramp_sine': ('duration_s', 'x0_m', 'x_rate_mps', 'y_amp_m', 'y_omega_radps'),
    'rectangle': ('center_m', 'width_m', 'height_m', 'speed_mps', 'laps'),
    'raster': ('origin_m', 'width_m', 'height_m', 'lines', 'segment_s'),
    'hold': ('duration_s', 'x0_m', 'y0_m'),
    'file': ('file',),
}
TRAJECTORY_TYPES = tuple(TRAJECTORY_FIELDS)


def _traj(default: Any, doc: str, name: str, **kw: Any) -> Any:
    return setting(default, doc=doc, param=f'trajectory.{name}', **kw)


@dataclass(frozen=True)
class TrajectorySettings:
    """The sliding reference's settings: ``trajectory.<field>`` parameters, scenario keys.

    One declaration for the ``hybrid_controller`` node (``uam_control.params``) and the
    scenario schema (``uam_sim.world.scenario`` builds its trajectory fields from these);
    which fields a type reads is :data:`TRAJECTORY_FIELDS`; :meth:`build` makes the
    trajectory, whose fields have the same names.
    """

    type: str = _traj('ramp_sine', 'sliding reference: ramp_sine | rectangle | raster | hold | '
                      'file', 'type', choices=TRAJECTORY_TYPES)
    file: str = _traj('', 'taught trajectory file (YAML/CSV) for type file', 'file')
    duration_s: float = _traj(10.0, 'ramp_sine / hold: sliding duration', 'duration_s',
                              lo=1e-3, hi=1e5, unit='s')
    x0_m: float = _traj(-0.1, 'ramp_sine: q*_x at t = 0; hold: q*_x', 'x0_m',
                        lo=-10.0, hi=10.0, unit='m')
    x_rate_mps: float = _traj(0.05, 'ramp_sine: q*_x rate', 'x_rate_mps', lo=-1.0, hi=1.0,
                              unit='m/s')
    y_amp_m: float = _traj(0.1, 'ramp_sine: q*_y amplitude', 'y_amp_m', lo=0.0, hi=10.0,
                           unit='m')
    y_omega_radps: float = _traj(1.0, 'ramp_sine: q*_y angular frequency', 'y_omega_radps',
                                 lo=0.0, hi=100.0, unit='rad/s')
    y0_m: float = _traj(0.0, 'hold: q*_y', 'y0_m', lo=-10.0, hi=10.0, unit='m')
    center_m: Tuple[float, float] = _traj((0.0, 0.0), 'rectangle: centre (q*_x, q*_y)',
                                          'center_m', lo=-10.0, hi=10.0, unit='m')
    origin_m: Tuple[float, float] = _traj((-0.1, -0.05), 'raster: first corner (q*_x, q*_y)',
                                          'origin_m', unit='m')
    width_m: float = _traj(0.12, 'rectangle / raster: extent along q_x', 'width_m',
                           lo=1e-3, hi=10.0, unit='m')
    height_m: float = _traj(0.08, 'rectangle / raster: extent along q_y', 'height_m',
                            lo=1e-3, hi=10.0, unit='m')
    speed_mps: float = _traj(0.02, 'rectangle: mean path speed', 'speed_mps', lo=1e-3, hi=2.0,
                             unit='m/s')
    laps: int = _traj(1, 'rectangle: number of laps', 'laps', lo=1, hi=100)
    lines: int = _traj(4, 'raster: number of passes', 'lines', lo=2, hi=1000)
    segment_s: float = _traj(3.0, 'raster: duration of each segment', 'segment_s',
                             lo=1e-3, hi=1e5, unit='s')

    def __post_init__(self) -> None:
        validate(self)

    def build(self, z_m: float) -> 'Trajectory':
        """Return the trajectory these settings describe, ``q*_z = z_m`` (m).

        Raises:
            ConfigError: for a bad trajectory; ``OSError`` / ``ValueError`` from loading
                a ``file``.
        """
        if self.type == 'ramp_sine':
            return RampSine(x0_m=self.x0_m, x_rate_mps=self.x_rate_mps, y_amp_m=self.y_amp_m,
                            y_omega_radps=self.y_omega_radps, z_m=float(z_m),
                            duration_s=self.duration_s)
        if self.type == 'hold':
            return Hold((self.x0_m, self.y0_m, float(z_m)), duration_s=self.duration_s)
        if self.type == 'rectangle':
            side = rectangle(self.center_m, self.width_m, self.height_m, float(z_m),
                             rectangle_side_s(self.width_m, self.height_m, self.speed_mps))
            return side if self.laps == 1 else Laps(side, self.laps)
        if self.type == 'raster':
            return raster(self.origin_m, self.width_m, self.height_m, self.lines, float(z_m),
                          self.segment_s)
        if not self.file:
            raise ConfigError('trajectory.type = file needs trajectory.file (a path)')
        from .teach import load_trajectory
        return load_trajectory(self.file)


class Trajectory(Protocol):
    """A reference ``q*(t)``."""

    duration_s: float

    def sample(self, t_s: float) -> Sample:
        """Return ``(q*, q*_dot, q*_ddot)`` at ``t_s`` (s since the start)."""


def _clamped(t_s: float, duration_s: float) -> Tuple[float, bool]:
    """Return ``(t, moving)``: ``t_s`` clamped to [0, duration]; moving on [0, duration).

    The derivatives are right-continuous: at the start instant the reference already has
    its velocity, so the feed-forward acts from the first control step of SLIDING.
    """
    if t_s < 0.0:
        return 0.0, False
    if t_s >= duration_s:
        return duration_s, False
    return t_s, True


@dataclass(frozen=True)
class Hold:
    """A constant ``q*`` for ``duration_s``."""

    q: Tuple[float, float, float]
    duration_s: float = 1e9

    def sample(self, t_s: float) -> Sample:
        """Return the constant reference with zero derivatives."""
        return np.asarray(self.q, dtype=float), np.zeros(3), np.zeros(3)


@dataclass(frozen=True)
class RampSine:
    """The paper's sliding reference (Table I): ``q* = [x0 + x_rate t, y_amp sin(y_omega t), z]``.

    The defaults are ``TrajectorySettings``' (``[0.05 t - 0.1, 0.1 sin t, 0.35]``), over the
    12 s of Table I.
    """

    x0_m: float = default_of(TrajectorySettings, 'x0_m')
    x_rate_mps: float = default_of(TrajectorySettings, 'x_rate_mps')
    y_amp_m: float = default_of(TrajectorySettings, 'y_amp_m')
    y_omega_radps: float = default_of(TrajectorySettings, 'y_omega_radps')
    z_m: float = 0.35
    duration_s: float = 12.0

    def __post_init__(self) -> None:
        for name in ('x0_m', 'x_rate_mps', 'y_amp_m', 'y_omega_radps'):
            require_finite(name, getattr(self, name))
        require_positive('z_m', self.z_m)
        require_positive('duration_s', self.duration_s)

    def sample(self, t_s: float) -> Sample:
        """Return the ramp + sine and its analytic derivatives."""
        t, moving = _clamped(t_s, self.duration_s)
        w = self.y_omega_radps
        q = np.array([self.x0_m + self.x_rate_mps * t, self.y_amp_m * np.sin(w * t), self.z_m])
        if not moving:
            return q, np.zeros(3), np.zeros(3)
        qd = np.array([self.x_rate_mps, self.y_amp_m * w * np.cos(w * t), 0.0])
        qdd = np.array([0.0, -self.y_amp_m * w * w * np.sin(w * t), 0.0])
        return q, qd, qdd


def _smooth_segment(p0: NDArray, p1: NDArray, tau: float, t: float) -> Sample:
    """Minimum-jerk move from p0 to p1 over ``tau``, sampled at ``t`` in [0, tau]."""
    x = np.clip(t / tau, 0.0, 1.0)
    s = 10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5
    ds = (30 * x ** 2 - 60 * x ** 3 + 30 * x ** 4) / tau
    dds = (60 * x - 180 * x ** 2 + 120 * x ** 3) / tau ** 2
    d = p1 - p0
    return p0 + s * d, ds * d, dds * d


@dataclass(frozen=True)
class Waypoints:
    """Minimum-jerk moves through ``points`` (N, 3) in the image, each lasting ``segment_s``.

    Used for the rectangle (Task A) and the raster scan.
    """

    points: Tuple[Tuple[float, float, float], ...]
    segment_s: float

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2 or not np.all(np.isfinite(pts)):
            raise ConfigError(f'points must be >= 2 finite rows of 3 numbers, got {self.points!r}')
        require_positive('segment_s', self.segment_s)

    @property
    def duration_s(self) -> float:  # type: ignore[override]
        """Return the total duration, s."""
        return self.segment_s * (len(self.points) - 1)

    def sample(self, t_s: float) -> Sample:
        """Return the reference on the current segment."""
        pts = np.asarray(self.points, dtype=float)
        t = float(np.clip(t_s, 0.0, self.duration_s))
        i = min(int(t // self.segment_s), len(pts) - 2)
        return _smooth_segment(pts[i], pts[i + 1], self.segment_s, t - i * self.segment_s)


def rectangle(center_xy_m: Tuple[float, float], width_m: float, height_m: float, z_m: float,
              side_s: float) -> Waypoints:
    """Return a closed rectangle in the image plane (the paper's Task A), corner first."""
    cx, cy = center_xy_m
    w, h = width_m / 2.0, height_m / 2.0
    pts = [(cx - w, cy - h, z_m), (cx + w, cy - h, z_m), (cx + w, cy + h, z_m),
           (cx - w, cy + h, z_m), (cx - w, cy - h, z_m)]
    return Waypoints(tuple(pts), side_s)


def raster(origin_xy_m: Tuple[float, float], width_m: float, height_m: float, lines: int,
           z_m: float, segment_s: float) -> Waypoints:
    """Return a boustrophedon raster over a ``width x height`` area with ``lines`` passes."""
    if lines < 2:
        raise ConfigError(f'lines = {lines} must be >= 2')
    x0, y0 = origin_xy_m
    pts = []
    for i in range(lines):
        y = y0 + height_m * i / (lines - 1)
        xs = (x0, x0 + width_m) if i % 2 == 0 else (x0 + width_m, x0)
        pts += [(xs[0], y, z_m), (xs[1], y, z_m)]
    return Waypoints(tuple(pts), segment_s)


def rectangle_side_s(width_m: float, height_m: float, speed_mps: float) -> float:
    """Return the duration of each side of a rectangle run at the mean speed ``speed_mps``, s.

    The perimeter over the speed, shared by the four sides (minimum-jerk moves).
    """
    return 2.0 * (width_m + height_m) / (4.0 * speed_mps)


class Laps:
    """A trajectory repeated ``laps`` times (the rectangle of Task A run several times)."""

    def __init__(self, base: Trajectory, laps: int) -> None:
        self.base = base
        self.laps = laps
        self.duration_s = base.duration_s * laps

    def sample(self, t_s: float) -> Sample:
        """Return the base trajectory's sample in the current lap."""
        d = self.base.duration_s
        if t_s >= self.duration_s:
            return self.base.sample(d)
        if t_s <= 0.0:
            return self.base.sample(0.0)
        return self.base.sample(t_s - d * min(self.laps - 1, int(t_s // d)))
