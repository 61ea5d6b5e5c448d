"""Kalman estimate of the image-moment rate ``q_dot`` (DESIGN §3; the paper is silent).

A per-axis filter on ``[q, q_dot]`` driven by the model acceleration of (11),
``q_ddot = -R_v^T [(f + f_e + d_hat)/m - g e3]``, when the caller has it (commanded
thrust, measured contact force and disturbance estimate), and by a white-noise
acceleration otherwise. It is corrected by the measured ``q`` at the camera rate, takes a
variable ``dt``, predicts through dropped frames and refuses measurements that are older
than its state (late, out-of-order frames) or non-finite, counting each.
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import NDArray


class RateEstimatorConfigError(ValueError):
    """Invalid estimator settings; the message names the field and the allowed range."""


@dataclass(frozen=True)
class RateEstimatorConfig:
    """Noise model of the filter.

    Attributes:
        accel_noise_mps2: std of the unmodelled acceleration (white noise), m/s^2 (> 0).
        meas_noise_m: std of the measured moments, m (> 0).
        max_gap_s: a gap longer than this resets the filter at the next measurement, s.
        init_rate_std_mps: initial std of ``q_dot`` after a (re)start, m/s.
    """

    accel_noise_mps2: float = 0.2
    meas_noise_m: float = 0.002
    max_gap_s: float = 0.5
    init_rate_std_mps: float = 0.5

    def __post_init__(self) -> None:
        for name in ('accel_noise_mps2', 'meas_noise_m', 'max_gap_s', 'init_rate_std_mps'):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0.0:
                raise RateEstimatorConfigError(f'{name} = {v!r} must be a finite number > 0')


class RateEstimator:
    """Three independent 2-state Kalman filters sharing one clock.

    ``update(t_s, q, accel)`` advances to ``t_s`` with the model acceleration (or zero) and
    fuses ``q``; ``predict(t_s, accel)`` advances without a measurement (a dropped frame).
    """

    def __init__(self, config: RateEstimatorConfig = RateEstimatorConfig()) -> None:
        self.config = config
        self.t_s: Optional[float] = None
        self.x = np.zeros((3, 2))               # per axis [q, q_dot]
        self.p = np.zeros((3, 2, 2))
        self.rejected_late = 0
        self.rejected_nonfinite = 0
        self.resets = 0

    @property
    def initialized(self) -> bool:
        """Return True once a measurement has been fused."""
        return self.t_s is not None

    @property
    def q(self) -> NDArray:
        """Return the filtered ``q`` (3,), m."""
        return self.x[:, 0].copy()

    @property
    def q_dot(self) -> NDArray:
        """Return the estimated ``q_dot`` (3,), m/s."""
        return self.x[:, 1].copy()

    def reset(self) -> None:
        """Forget the state; the next measurement restarts the filter."""
        self.t_s = None
        self.resets += 1

    def _start(self, t_s: float, q: NDArray) -> None:
        c = self.config
        self.t_s = t_s
        self.x[:, 0] = q
        self.x[:, 1] = 0.0
        self.p[:] = np.diag([c.meas_noise_m ** 2, c.init_rate_std_mps ** 2])

    def _propagate(self, dt: float, accel: Optional[np.ndarray]) -> None:
        if dt <= 0.0:
            return
        a = np.zeros(3) if accel is None else np.asarray(accel, dtype=float)
        if not np.all(np.isfinite(a)):
            a = np.zeros(3)
        f = np.array([[1.0, dt], [0.0, 1.0]])
        g = np.array([0.5 * dt * dt, dt])
        self.x = self.x @ f.T + a[:, None] * g[None, :]
        qn = self.config.accel_noise_mps2 ** 2 * np.outer(g, g)
        self.p = f @ self.p @ f.T + qn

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
        return self.x[:, 0] + dt * self.x[:, 1] + 0.5 * dt * dt * a, self.x[:, 1] + dt * a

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
        q = np.asarray(q, dtype=float).reshape(3)
        if not np.all(np.isfinite(q)) or not np.isfinite(t_s):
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
        self._propagate(t_s - self.t_s, accel)
        self.t_s = t_s
        r = self.config.meas_noise_m ** 2
        s = self.p[:, 0, 0] + r                       # innovation variance per axis
        k = self.p[:, :, 0] / s[:, None]              # gain (3, 2)
        innov = q - self.x[:, 0]
        self.x += k * innov[:, None]
        # Joseph form keeps P symmetric positive definite.
        h = np.array([1.0, 0.0])
        for i in range(3):
            ikh = np.eye(2) - np.outer(k[i], h)
            self.p[i] = ikh @ self.p[i] @ ikh.T + r * np.outer(k[i], k[i])
        return True
