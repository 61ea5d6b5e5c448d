"""Reference image trajectories ``q*(t)`` with ``q*_dot`` and ``q*_ddot`` (DESIGN §8, §12).

Every trajectory has ``duration_s`` and ``sample(t_s) -> (q*, q*_dot, q*_ddot)`` with ``t_s``
the time since the trajectory started; before 0 and from ``duration_s`` on it holds its end
points with zero derivatives. Taught trajectories (``uam_control.teach``) share the interface.
"""

from dataclasses import dataclass
from typing import Any, Mapping, Protocol, Tuple

import numpy as np
from numpy.typing import NDArray

from uam_common.errors import ConfigError, require_finite, require_positive

Sample = Tuple[NDArray, NDArray, NDArray]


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
    """The paper's sliding reference (Table I): ``q* = [v t + x0, A sin(w t), z]``.

    Defaults give ``[0.05 t - 0.1, 0.1 sin t, 0.35]``.
    """

    x0_m: float = -0.1
    vx_mps: float = 0.05
    amp_y_m: float = 0.1
    omega_radps: float = 1.0
    z_m: float = 0.35
    duration_s: float = 12.0

    def __post_init__(self) -> None:
        for name in ('x0_m', 'vx_mps', 'amp_y_m', 'omega_radps'):
            require_finite(name, getattr(self, name))
        require_positive('z_m', self.z_m)
        require_positive('duration_s', self.duration_s)

    def sample(self, t_s: float) -> Sample:
        """Return the ramp + sine and its analytic derivatives."""
        t, moving = _clamped(t_s, self.duration_s)
        w = self.omega_radps
        q = np.array([self.x0_m + self.vx_mps * t, self.amp_y_m * np.sin(w * t), self.z_m])
        if not moving:
            return q, np.zeros(3), np.zeros(3)
        qd = np.array([self.vx_mps, self.amp_y_m * w * np.cos(w * t), 0.0])
        qdd = np.array([0.0, -self.amp_y_m * w * w * np.sin(w * t), 0.0])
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


def trajectory_from_mapping(spec: Mapping[str, Any]) -> Trajectory:
    """Build a parametric trajectory from a scenario mapping with a ``type`` key.

    Types: ``ramp_sine`` (RampSine fields), ``rectangle`` (center_xy_m, width_m, height_m,
    z_m, side_s), ``raster`` (origin_xy_m, width_m, height_m, lines, z_m, segment_s),
    ``hold`` (q, duration_s), ``file`` (path: a taught trajectory, ``uam_control.teach``).
    """
    spec = dict(spec)
    kind = spec.pop('type', None)
    try:
        if kind == 'ramp_sine':
            return RampSine(**spec)
        if kind == 'rectangle':
            return rectangle(**spec)
        if kind == 'raster':
            return raster(**spec)
        if kind == 'hold':
            return Hold(**spec)
        if kind == 'file':
            from .teach import load_trajectory
            return load_trajectory(spec['path'])
    except TypeError as exc:
        raise ConfigError(f'trajectory {kind!r}: {exc}') from None
    raise ConfigError(f'trajectory type = {kind!r}; allowed: ramp_sine, rectangle, raster, '
                      'hold, file')
