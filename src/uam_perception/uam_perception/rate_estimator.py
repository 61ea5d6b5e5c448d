"""Kalman estimate of the image-moment rate ``q_dot`` (DESIGN §3; the paper is silent).

A per-axis filter on ``[q, q_dot]`` driven by the model acceleration of (11),
``q_ddot = -R_v^T [(f + f_e + d_hat)/m - g e3]``, when the caller has it (commanded
thrust, measured contact force and disturbance estimate), and by a white-noise
acceleration otherwise. It is corrected by the measured ``q`` at the camera rate, takes a
variable ``dt``, predicts through dropped frames and refuses measurements that are older
than its state (late, out-of-order frames) or non-finite, counting each.
"""

from dataclasses import dataclass
import math
from typing import Optional

import numpy as np
from numpy.typing import NDArray

from uam_common.errors import ConfigError
from uam_common.geometry import vec3_floats
from uam_common.settings import setting, validate


class RateEstimatorConfigError(ConfigError):
    """Invalid estimator settings; the message names the field, the value and the range."""


@dataclass(frozen=True)
class RateEstimatorConfig:
    """Noise model of the filter.

    Attributes:
        accel_noise_mps2: std of the unmodelled acceleration (white noise), m/s^2 (> 0).
        meas_noise_m: std of the measured moments, m (> 0).
        max_gap_s: a gap longer than this resets the filter at the next measurement, s.
        init_rate_std_mps: initial std of ``q_dot`` after a (re)start, m/s.
    """

    accel_noise_mps2: float = setting(0.8, lo=1e-6, hi=1e3, unit='m/s^2',
                                      doc='estimator: unmodelled acceleration std')
    meas_noise_m: float = setting(0.002, lo=1e-7, hi=10.0, unit='m',
                                  doc='estimator: moment measurement std')
    max_gap_s: float = setting(0.5, lo=1e-3, hi=60.0, unit='s',
                               doc='estimator: a longer gap restarts it')
    init_rate_std_mps: float = setting(0.5, lo=1e-6, hi=100.0, unit='m/s',
                                       doc='estimator: q_dot std after a restart')

    def __post_init__(self) -> None:
        validate(self, RateEstimatorConfigError)


class RateEstimator:
    """Three independent 2-state Kalman filters sharing one clock.

    ``update(t_s, q, accel)`` advances to ``t_s`` with the model acceleration (or zero) and
    fuses ``q``; ``predict(t_s, accel)`` advances without a measurement (a dropped frame).
    The state is kept in nested lists of floats, which the plain-float arithmetic reads and
    writes directly (arrays in and out of every step would cost more than the filter); the
    properties ``x`` and ``p`` return it as arrays.
    """

    def __init__(self, config: RateEstimatorConfig = RateEstimatorConfig()) -> None:
        self.config = config
        self.t_s: Optional[float] = None
        self._x = [[0.0, 0.0] for _ in range(3)]                      # per axis [q, q_dot]
        self._p = [[[0.0, 0.0], [0.0, 0.0]] for _ in range(3)]        # per axis 2 x 2
        self.rejected_late = 0
        self.rejected_nonfinite = 0
        self.resets = 0

    @property
    def initialized(self) -> bool:
        """Return True once a measurement has been fused."""
        return self.t_s is not None

    @property
    def x(self) -> NDArray:
        """Return the state (3, 2), per axis ``[q, q_dot]`` (a copy)."""
        return np.array(self._x)

    @property
    def p(self) -> NDArray:
        """Return the covariance (3, 2, 2), per axis (a copy)."""
        return np.array(self._p)

    @property
    def q(self) -> NDArray:
        """Return the filtered ``q`` (3,), m."""
        return np.array([xi[0] for xi in self._x])

    @property
    def q_dot(self) -> NDArray:
        """Return the estimated ``q_dot`` (3,), m/s."""
        return np.array([xi[1] for xi in self._x])

    def reset(self) -> None:
        """Forget the state; the next measurement restarts the filter."""
        self.t_s = None
        self.resets += 1

    def _start(self, t_s: float, q: list) -> None:
        c = self.config
        self.t_s = t_s
        self._x = [[qi, 0.0] for qi in q]
        self._p = [[[c.meas_noise_m ** 2, 0.0], [0.0, c.init_rate_std_mps ** 2]]
                   for _ in range(3)]

    def _propagate(self, dt: float, accel: Optional[np.ndarray]) -> None:
        """Predict by ``dt``: ``x <- F x + g a``, ``P <- F P F^T + sigma_a^2 g g^T``.

        ``F = [[1, dt], [0, 1]]``, ``g = [dt^2 / 2, dt]``, per axis, on plain floats (the
        3 x 2 x 2 numpy version spends its time in call overhead).
        """
        if dt <= 0.0:
            return
        self._x, self._p = self._predicted(dt, accel)

    def _predicted(self, dt: float, accel: Optional[np.ndarray]) -> tuple:
        """Return ``(x, P)`` predicted by ``dt`` > 0, as new nested lists (see ``_propagate``)."""
        a = (0.0, 0.0, 0.0) if accel is None else _finite3(accel)
        g0, g1 = 0.5 * dt * dt, dt
        qa = self.config.accel_noise_mps2 ** 2
        q00, q01, q11 = qa * (g0 * g0), qa * (g0 * g1), qa * (g1 * g1)
        x, p = [], []
        for (xi, vi), ai, ((p00, p01), (p10, p11)) in zip(self._x, a, self._p):
            x.append([xi + vi * dt + ai * g0, vi + ai * g1])
            # F P: rows [p00 + dt p10, p01 + dt p11], [p10, p11]; then (F P) F^T.
            a00, a01 = p00 + dt * p10, p01 + dt * p11
            p.append([[a00 + a01 * dt + q00, a01 + q01], [p10 + p11 * dt + q01, p11 + q11]])
        return x, p

    def extrapolate(self, t_s: float, accel: Optional[np.ndarray] = None) -> tuple:
        """Return ``(q, q_dot)`` predicted to ``t_s`` by the model, without changing the state.

        Compensates the camera latency: the filter's state is at the last frame's stamp,
        the controller acts at ``t_s``. Before the first frame, or for ``t_s`` not after
        the state time, it returns the current estimate.
        """
        if self.t_s is None or t_s <= self.t_s:
            return self.q, self.q_dot
        dt = t_s - self.t_s
        a = np.zeros(3) if accel is None or not np.all(np.isfinite(accel)) else \
            np.asarray(accel, dtype=float)
        x = self.x
        return x[:, 0] + dt * x[:, 1] + 0.5 * dt * dt * a, x[:, 1] + dt * a

    def predict(self, t_s: float, accel: Optional[np.ndarray] = None) -> None:
        """Advance the state to ``t_s`` without a measurement (``accel`` in m/s^2, or None)."""
        if self.t_s is None or t_s <= self.t_s:
            return
        self._propagate(t_s - self.t_s, accel)
        self.t_s = t_s

    def update(self, t_s: float, q: np.ndarray, accel: Optional[np.ndarray] = None) -> bool:
        """Advance to ``t_s`` and fuse the measured ``q`` (3,); return False if it was refused.

        A measurement stamped at or before the filter time is late and refused (counted);
        a non-finite one is refused (counted); one after a gap longer than ``max_gap_s``
        restarts the filter from it.
        """
        q = vec3_floats(q)
        if not all(math.isfinite(v) for v in q) or not math.isfinite(t_s):
            self.rejected_nonfinite += 1
            return False
        if self.t_s is None:
            self._start(t_s, q)
            return True
        if t_s <= self.t_s:
            self.rejected_late += 1
            return False
        if t_s - self.t_s > self.config.max_gap_s:
            self.resets += 1
            self._start(t_s, q)
            return True
        x, p = self._predicted(t_s - self.t_s, accel)
        self.t_s = t_s
        r = self.config.meas_noise_m ** 2
        for i, qi in enumerate(q):
            (p00, p01), (p10, p11) = p[i]
            s = p00 + r                                # innovation variance
            k0, k1 = p00 / s, p10 / s                  # gain
            innov = qi - x[i][0]
            x[i] = [x[i][0] + k0 * innov, x[i][1] + k1 * innov]
            # Joseph form keeps P symmetric positive definite: (I - k h) P (I - k h)^T + r k k^T
            # with h = [1, 0], I - k h = [[1 - k0, 0], [-k1, 1]].
            b00, b01 = (1.0 - k0) * p00, (1.0 - k0) * p01
            b10, b11 = -k1 * p00 + p10, -k1 * p01 + p11
            p[i] = [[b00 * (1.0 - k0) + r * (k0 * k0), b00 * -k1 + b01 + r * (k0 * k1)],
                    [b10 * (1.0 - k0) + r * (k1 * k0), b10 * -k1 + b11 + r * (k1 * k1)]]
        self._x, self._p = x, p
        return True


def _finite3(accel) -> tuple:
    """Return ``accel`` as three floats, or zeros if any is not finite."""
    a = vec3_floats(accel)
    if all(math.isfinite(v) for v in a):
        return tuple(a)
    return (0.0, 0.0, 0.0)
