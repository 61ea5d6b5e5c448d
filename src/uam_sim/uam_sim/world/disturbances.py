"""External disturbance forces on the UAM (DESIGN §11), seeded and reproducible.

The paper's three disturbances, in N, in the world frame W (ENU):

- ``time_varying``: ``[0.05 sin t, 0.05 cos t, N(0, 0.1)]``;
- ``constant``: ``[0.05, 0.05, 0.1]``;
- ``random``: ``[N(0, 0.05), N(0, 0.05), N(0, 0.1)]``, band-limited: on each axis a
  first-order (Ornstein-Uhlenbeck) process with that standard deviation and a correlation
  time ``tau_s`` (1 s by default). The paper's figures show slow wandering, and white noise
  at the control rate is filtered away by the closed loop (0.40 cm against the paper's
  2.3-2.5 cm), so the band-limited process is the one the tables use;
- ``white``: the same standard deviations, white: a new draw every sample, held;
- ``none``: zero.

``N(0, s)`` is read as a normal draw with standard deviation ``s`` N. ``std_n`` overrides
the standard deviations of ``random`` and ``white`` (Task A: ``N(0, 0.1)`` on every axis,
Table IV).

Sampling: every random component is drawn at ``sample_rate_hz`` (50 Hz by default, the
controller rate) and held constant between draws (zero-order hold), so the statistics do
not depend on how often the physics integrator asks; the band-limited process is
discretised exactly at that rate (``x_k+1 = a x_k + sqrt(1 - a^2) s w_k``, ``a = exp(-1 /
(rate tau))``) and starts in its stationary distribution. The deterministic parts
(``0.05 sin t`` ...) are evaluated at the exact time. Draw ``k`` covers
``[k / rate, (k + 1) / rate)`` and is the ``k``-th value of a generator seeded with
``seed``: ``at(t)`` depends only on ``t`` and the seed, never on the order of queries.

An optional fan-like gust adds, along a unit direction, a slowly varying mean
``mean_n * (1 + variation * sin(2 pi t / period_s + phase))`` that ramps in linearly from
``start_s`` over ``ramp_s``, plus turbulence: a first-order (Ornstein-Uhlenbeck) process of
standard deviation ``turbulence_std_n`` (or ``turbulence_std_xyz_n`` per axis) and
correlation time ``turbulence_tau_s`` on each world axis, discretised exactly at
``sample_rate_hz`` and held between samples. With ``mean_n = 0`` and ``start_s = 0`` this
is Task B's fan: a zero-mean band-limited force, on from the start (DESIGN §11).
"""

from dataclasses import dataclass
import math
from typing import List, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import NDArray
from uam_common.errors import ConfigError
from uam_common.settings import setting, validate

Vec3 = NDArray[np.float64]

DISTURBANCE_KINDS = ('none', 'time_varying', 'constant', 'random', 'white')

_CONSTANT_N = np.array([0.05, 0.05, 0.1])
_RANDOM_STD_N = np.array([0.05, 0.05, 0.1])
_TIME_VARYING_AMP_N = 0.05
_TIME_VARYING_Z_STD_N = 0.1
_CONSTANT_XYZ = tuple(float(x) for x in _CONSTANT_N)
_RANDOM_STD_XYZ = tuple(float(x) for x in _RANDOM_STD_N)
_BLOCK = 4096


class DisturbanceError(ConfigError):
    """A disturbance setting is invalid; the message names the field and the allowed range."""


@dataclass(frozen=True)
class GustConfig:
    """A fan-like gust: slowly varying mean along a direction plus filtered turbulence.

    ``turbulence_std_xyz_n``, when given, replaces ``turbulence_std_n`` (a fan's force is not
    isotropic: Task B's is calibrated per axis, config/scenarios/paper_experiment_b.yaml).
    """

    direction_w: Tuple[float, float, float] = setting(
        (1.0, 0.0, 0.0), lo=-1e3, hi=1e3,
        doc='mean gust direction in W (normalised here; not zero)')
    mean_n: float = setting(0.3, lo=0.0, hi=50.0, unit='N', doc='mean force')
    variation: float = setting(0.3, lo=0.0, hi=1.0, doc='relative slow variation of the mean')
    period_s: float = setting(8.0, lo=1e-3, hi=1e4, unit='s', doc='slow variation period')
    phase_rad: float = setting(0.0, lo=-1e3, hi=1e3, unit='rad', doc='slow variation phase')
    turbulence_std_n: float = setting(0.1, lo=0.0, hi=50.0, unit='N',
                                      doc='turbulence std per axis')
    turbulence_tau_s: float = setting(0.5, lo=1e-3, hi=1e3, unit='s',
                                      doc='turbulence correlation time')
    start_s: float = setting(0.0, lo=0.0, hi=1e6, unit='s', doc='fan start')
    ramp_s: float = setting(1.0, lo=0.0, hi=1e6, unit='s', doc='fan spin-up')
    turbulence_std_xyz_n: Optional[Tuple[float, float, float]] = setting(
        None, kind='vec', size=3, optional=True, lo=0.0, hi=50.0, unit='N',
        doc='turbulence std per world axis (replaces turbulence_std_n)')

    def __post_init__(self) -> None:
        validate(self, DisturbanceError)
        d = np.asarray(self.direction_w)
        if np.linalg.norm(d) < 1e-9:
            raise DisturbanceError(
                f'direction_w = {self.direction_w!r} must be 3 finite numbers, not all zero')
        object.__setattr__(self, 'direction_w', tuple(float(x) for x in d / np.linalg.norm(d)))

    @property
    def turbulence_std_w(self) -> Tuple[float, float, float]:
        """Return the turbulence's standard deviation per world axis, N."""
        if self.turbulence_std_xyz_n is not None:
            return self.turbulence_std_xyz_n
        return (float(self.turbulence_std_n),) * 3

    def mean_w(self, t_s: float) -> Vec3:
        """Return the deterministic (mean) part of the gust force at ``t_s``, N, in W."""
        if t_s < self.start_s:
            return np.zeros(3)
        ramp = 1.0 if self.ramp_s <= 0.0 else min(1.0, (t_s - self.start_s) / self.ramp_s)
        mag = self.mean_n * (1.0 + self.variation * math.sin(
            2.0 * math.pi * t_s / self.period_s + self.phase_rad))
        return ramp * mag * np.asarray(self.direction_w)


@dataclass(frozen=True)
class DisturbanceSettings:
    """The settings of a :class:`Disturbance` (the scenario's ``disturbance`` block)."""

    kind: str = setting('none', choices=DISTURBANCE_KINDS, doc='the disturbance (module doc)')
    sample_rate_hz: float = setting(50.0, lo=1e-3, hi=1e4, unit='Hz',
                                    doc='rate of the zero-order-held random draws')
    std_n: Optional[Tuple[float, float, float]] = setting(
        None, kind='vec', size=3, optional=True, lo=0.0, hi=50.0, unit='N',
        doc="standard deviations of random / white per axis (default: the paper's "
            '[0.05, 0.05, 0.1])')
    tau_s: float = setting(1.0, lo=1e-3, hi=1e3, unit='s', doc='correlation time of random')

    def __post_init__(self) -> None:
        validate(self, DisturbanceError)


class _OuSeries:
    """A first-order (Ornstein-Uhlenbeck) process per axis, sampled at ``rate_hz``, stationary.

    ``sample(k)`` is the ``k``-th sample; samples are generated in blocks and kept.
    """

    def __init__(self, rng: np.random.Generator, std_n: Sequence[float], tau_s: float,
                 rate_hz: float) -> None:
        self._rng = rng
        self._std = np.asarray(std_n, dtype=float)
        self._a = math.exp(-1.0 / (rate_hz * tau_s))
        self._b = math.sqrt(max(0.0, 1.0 - self._a * self._a)) * self._std
        self._samples = np.zeros((0, 3))
        self._last = rng.standard_normal(3) * self._std     # the stationary distribution

    def sample(self, k: int) -> Vec3:
        a, b = self._a, self._b
        while k >= self._samples.shape[0]:
            w = self._rng.standard_normal((_BLOCK, 3))
            block = np.empty((_BLOCK, 3))
            x = self._last
            for i in range(_BLOCK):
                block[i] = x
                x = a * x + b * w[i]
            self._last = x
            self._samples = np.vstack([self._samples, block])
        return self._samples[k]


class Disturbance:
    """Disturbance force ``d(t)`` in W, N: one of the paper's kinds plus an optional gust.

    Args:
        kind: one of ``DISTURBANCE_KINDS``.
        seed: seed of the random draws (same seed, same ``d(t)``).
        gust: optional fan-like gust added to the kind's force.
        sample_rate_hz: rate of the zero-order-held random draws, Hz, (0, 1e4].
        std_n: standard deviations of ``random`` / ``white`` per axis, N, each in [0, 50]
            (None: the paper's ``[0.05, 0.05, 0.1]``).
        tau_s: correlation time of ``random``, s, [1e-3, 1e3].

    Raises:
        DisturbanceError: for an unknown kind or a bad rate, standard deviation or time.
    """

    def __init__(self, kind: str, seed: int = 0, gust: Optional[GustConfig] = None,
                 sample_rate_hz: float = 50.0, std_n: Optional[Sequence[float]] = None,
                 tau_s: float = 1.0) -> None:
        if gust is not None and not isinstance(gust, GustConfig):
            raise DisturbanceError(f'gust = {gust!r} must be a GustConfig or None')
        settings = DisturbanceSettings(kind=kind, sample_rate_hz=sample_rate_hz, std_n=std_n,
                                       tau_s=tau_s)
        self.kind = settings.kind
        self.gust = gust
        self.sample_rate_hz = settings.sample_rate_hz
        self.std_n = _RANDOM_STD_XYZ if settings.std_n is None else settings.std_n
        self.tau_s = settings.tau_s
        ss = np.random.SeedSequence(int(seed))
        kind_seq, gust_seq = ss.spawn(2)
        self._rng_kind = np.random.default_rng(kind_seq)
        self._white = np.zeros((0, 3))
        self._white_k, self._white_row = -1, (0.0, 0.0, 0.0)
        self._ou_k, self._ou_row = -1, (0.0, 0.0, 0.0)
        self._band_k, self._band_row = -1, (0.0, 0.0, 0.0)
        self._band = (_OuSeries(self._rng_kind, self.std_n, self.tau_s, self.sample_rate_hz)
                      if kind == 'random' else None)
        self._turbulence = None if gust is None else _OuSeries(
            np.random.default_rng(gust_seq), gust.turbulence_std_w,
            gust.turbulence_tau_s, self.sample_rate_hz)

    def _index(self, t_s: float) -> int:
        return max(0, int(math.floor(t_s * self.sample_rate_hz + 1e-9)))

    def _white_sample(self, k: int) -> Vec3:
        while k >= self._white.shape[0]:
            self._white = np.vstack([self._white, self._rng_kind.standard_normal((_BLOCK, 3))])
        return self._white[k]

    def at(self, t_s: float) -> Vec3:
        """Return the disturbance force at time ``t_s`` (s, >= 0), N, in W, shape (3,)."""
        return np.array(self.at_xyz(t_s))

    def at_xyz(self, t_s: float) -> Tuple[float, float, float]:
        """Return :meth:`at` as three floats ``(dx, dy, dz)``, N."""
        return self.at_xyz_many((t_s,))[0]

    def at_xyz_many(self, times_s: Sequence[float]) -> List[Tuple[float, float, float]]:
        """Return :meth:`at_xyz` at each of ``times_s`` (s, >= 0): one call per run of substeps."""
        kind = self.kind
        if kind == 'time_varying':
            amp, std = _TIME_VARYING_AMP_N, _TIME_VARYING_Z_STD_N
            out = [(amp * math.sin(t), amp * math.cos(t), std * n[2])
                   for t, n in zip(times_s, self._held(times_s))]
        elif kind == 'constant':
            out = [_CONSTANT_XYZ] * len(times_s)
        elif kind == 'white':
            sx, sy, sz = self.std_n
            out = [(sx * n[0], sy * n[1], sz * n[2]) for n in self._held(times_s)]
        elif kind == 'random':
            out = []
            k, row = self._band_k, self._band_row
            for t in times_s:
                k_new = self._index(t)
                if k_new != k:
                    k, row = k_new, tuple(self._band.sample(k_new).tolist())
                out.append(row)
            self._band_k, self._band_row = k, row
        else:
            out = [(0.0, 0.0, 0.0)] * len(times_s)
        if self.gust is not None:
            out = [self._plus_gust(t, d) for t, d in zip(times_s, out)]
        return out

    def _plus_gust(self, t_s: float, d: Tuple[float, float, float]) -> Tuple[float, float, float]:
        """Return the force ``d`` plus the gust's mean and turbulence at ``t_s``."""
        dx, dy, dz = d
        g = self.gust
        if t_s >= g.start_s:
            ramp = 1.0 if g.ramp_s <= 0.0 else min(1.0, (t_s - g.start_s) / g.ramp_s)
            a = ramp * (g.mean_n * (1.0 + g.variation * math.sin(
                2.0 * math.pi * t_s / g.period_s + g.phase_rad)))
            ux, uy, uz = g.direction_w
            dx, dy, dz = dx + a * ux, dy + a * uy, dz + a * uz
        if t_s >= g.start_s and max(g.turbulence_std_w) > 0.0:
            k = self._index(t_s)
            if k != self._ou_k:
                self._ou_k, self._ou_row = k, tuple(self._turbulence.sample(k).tolist())
            ox, oy, oz = self._ou_row
            dx, dy, dz = dx + ox, dy + oy, dz + oz
        return dx, dy, dz

    def _held(self, times_s: Sequence[float]) -> List[Tuple[float, float, float]]:
        """Return the white draw of the hold interval containing each of ``times_s``, as floats."""
        rate = self.sample_rate_hz
        k, row = self._white_k, self._white_row
        out = []
        for t in times_s:
            x = t * rate + 1e-9                     # as in _index, without the calls
            if k < 0 or not k <= x < k + 1:
                k_new = max(0, int(math.floor(x)))
                if k_new != k:
                    k, row = k_new, tuple(self._white_sample(k_new).tolist())
            out.append(row)
        self._white_k, self._white_row = k, row
        return out
