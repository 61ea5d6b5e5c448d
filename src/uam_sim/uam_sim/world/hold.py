"""The simulated autopilot's own hold modes: its noisy estimate and its position loop (numpy).

A real autopilot holds position on what it believes, not on the truth (DESIGN §11): a GPS or
optical-flow estimate that is noisy and slowly drifts away from the real position, so a
vehicle in LOITER wanders with the estimate's drift. Two pure classes model that:

``HoldEstimator`` (``EstimateConfig``): the autopilot's position and velocity estimate,
``p_est = p + drift + n_p``, ``v_est = v + n_v``. The error is drawn at ``update_rate_hz``
(a GPS fix rate, default 10 Hz) and held between updates; the truth is added at every call,
so the estimate is not stale, only its error is piecewise constant. The error sequence
depends on the seed and the time only (draws per estimator tick), not on how often it is
asked for; the generator is ``np.random.default_rng([seed, ESTIMATE_STREAM])``, a stream
apart from the plant's and the camera's ``default_rng(seed)`` of the same seed. Defaults,
typical of a consumer GNSS receiver fused by an EKF:

- ``position_noise_m = 0.03``: white position noise per axis, m (range [0, 1]);
- ``velocity_noise_mps = 0.03``: white velocity noise per axis, m/s (range [0, 1]);
- ``drift_xy_m_per_sqrt_s = 0.015``: horizontal random walk, m/sqrt(s) (range [0, 0.2]):
  about 0.1 m after a minute, sqrt(t) growth;
- ``drift_z_m_per_sqrt_s = 0.005``: vertical (barometer) random walk, m/sqrt(s) ([0, 0.2]).

``PositionHold`` (``HoldConfig``): the hold loop of a multicopter, in the cascade PX4's
multicopter position controller uses: a P loop on the position error gives a velocity
set-point (clamped to the hold's speeds), a PI loop on the velocity error gives an
acceleration, ``f_w = m_model (a + g e3)`` the thrust vector, and
``uam_common.thrust.thrust_vector_to_attitude`` the attitude + thrust the plant's attitude
loop tracks (heading held at the yaw captured at entry). With ``kv = 2 zeta omega`` and
``kp = omega / (2 zeta)`` the loop without integral is ``s^2 + 2 zeta omega s + omega^2``:
defaults ``omega_xy = 1 rad/s``, ``omega_z = 1.5 rad/s``, ``zeta = 1`` (critically damped,
the bandwidth of a real position hold). Integral on the velocity error: ``ki_z = 2 /s^2``
(PX4's MPC_Z_VEL_I_ACC; takes up a mass or hover-thrust error - an 8 % heavier plant sags
~0.2 m at a hand-over; slowest pole 0.5 rad/s) and ``ki_xy = 0.4 /s^2`` (PX4's
MPC_XY_VEL_I_ACC; takes up a steady wind; slowest pole 0.19 rad/s), each clamped to
``max_integral_mps2``. Horizontal acceleration is clamped to ``g tan(max_tilt)`` before
the thrust vector is formed (altitude keeps priority), thrust to
``[min_thrust_ratio m g, max_thrust_n]``.

Kinds of hold (``HOLD_KINDS``): ``position`` holds the position captured at entry (PX4
POSCTL / AUTO.LOITER, ArduCopter LOITER / POSHOLD / GUIDED); ``altitude`` holds only the
captured altitude, level (no horizontal loop: the vehicle drifts with the wind, as PX4
ALTCTL and ArduCopter ALT_HOLD do with centred sticks); ``land`` holds the captured
horizontal position and descends at ``land_speed_mps``.

Frames: W is ENU (z up); positions m, velocities m/s, times s.
"""

from dataclasses import dataclass
import math
from typing import Optional, Tuple

import numpy as np
from numpy.typing import NDArray
from uam_common.errors import ConfigError
from uam_common.geometry import E3, GRAVITY_MPS2
from uam_common.settings import default_of, setting, validate
from uam_common.thrust import thrust_vector_to_attitude, ThrustLimits
from uam_common.vehicle import VehicleSettings

Vec3 = NDArray[np.float64]

HOLD_KINDS = ('position', 'altitude', 'land')

# Second seed word of the estimate's generator (keeps it apart from other users of a seed).
ESTIMATE_STREAM = 0x401D
# Ticks drawn per block when catching up on a long gap (memory bound, same sequence).
_DRAW_BLOCK = 4096


class HoldConfigError(ConfigError):
    """A hold or estimate setting is invalid; the message names it, its value and range."""


@dataclass(frozen=True)
class EstimateConfig:
    """Errors of the autopilot's position/velocity estimate (numbers in the module doc)."""

    position_noise_m: float = setting(0.03, lo=0.0, hi=1.0, unit='m',
                                      doc='white position noise per axis')
    velocity_noise_mps: float = setting(0.03, lo=0.0, hi=1.0, unit='m/s',
                                        doc='white velocity noise per axis')
    drift_xy_m_per_sqrt_s: float = setting(0.015, lo=0.0, hi=0.2, unit='m/sqrt(s)',
                                           doc='horizontal random-walk drift')
    drift_z_m_per_sqrt_s: float = setting(0.005, lo=0.0, hi=0.2, unit='m/sqrt(s)',
                                          doc='vertical random-walk drift')
    update_rate_hz: float = setting(10.0, lo=1.0, hi=1000.0, unit='Hz',
                                    doc='rate at which the error is redrawn (held between)')

    def __post_init__(self) -> None:
        validate(self, HoldConfigError)


@dataclass(frozen=True)
class HoldConfig:
    """Gains and limits of the hold loop (numbers in the module doc)."""

    omega_xy_rad_s: float = setting(1.0, lo=0.1, hi=5.0, unit='rad/s',
                                    doc='horizontal bandwidth')
    omega_z_rad_s: float = setting(1.5, lo=0.1, hi=5.0, unit='rad/s', doc='vertical bandwidth')
    damping: float = setting(1.0, lo=0.5, hi=2.0, doc='damping ratio of both loops')
    ki_xy_per_s2: float = setting(0.4, lo=0.0, hi=2.0, unit='1/s^2',
                                  doc='horizontal velocity-error integral gain')
    ki_z_per_s2: float = setting(2.0, lo=0.0, hi=4.0, unit='1/s^2',
                                 doc='vertical velocity-error integral gain')
    max_integral_mps2: float = setting(3.0, lo=0.0, hi=5.0, unit='m/s^2',
                                       doc='bound of each integral (xy as a norm)')
    max_speed_xy_mps: float = setting(1.0, lo=0.1, hi=20.0, unit='m/s',
                                      doc='horizontal speed limit of the hold')
    max_climb_mps: float = setting(1.0, lo=0.1, hi=10.0, unit='m/s', doc='climb-rate limit')
    max_descent_mps: float = setting(1.0, lo=0.1, hi=10.0, unit='m/s',
                                     doc='descent-rate limit')
    land_speed_mps: float = setting(0.5, lo=0.1, hi=3.0, unit='m/s',
                                    doc='descent rate while landing')
    max_tilt_rad: float = setting(0.35, lo=0.05, hi=1.0, unit='rad',
                                  doc='tilt limit of the hold')
    min_thrust_ratio: float = setting(0.1, lo=0.0, hi=0.9,
                                      doc='smallest thrust as a fraction of the model weight')

    def __post_init__(self) -> None:
        validate(self, HoldConfigError)


class HoldEstimator:
    """The autopilot's position and velocity estimate: truth + seeded noise and drift.

    Args:
        config: the error model.
        seed: seed of the error sequence, >= 0 (``default_rng([seed, ESTIMATE_STREAM])``).

    Attributes:
        position_w, velocity_w: the last estimate in W (None before the first update).
        drift_w: the current drift, m, in W.
    """

    def __init__(self, config: Optional[EstimateConfig] = None, seed: int = 0) -> None:
        self.config = config or EstimateConfig()
        self._rng = np.random.default_rng([int(seed), ESTIMATE_STREAM])
        c = self.config
        self._period_s = 1.0 / c.update_rate_hz
        step = math.sqrt(self._period_s)
        self._drift_step = np.array([c.drift_xy_m_per_sqrt_s, c.drift_xy_m_per_sqrt_s,
                                     c.drift_z_m_per_sqrt_s]) * step
        self._t0_s: Optional[float] = None
        self._ticks = 0
        self.drift_w = np.zeros(3)
        self._noise_p = np.zeros(3)
        self._noise_v = np.zeros(3)
        self.position_w: Optional[Vec3] = None
        self.velocity_w: Optional[Vec3] = None

    def update(self, t_s: float, position_w: np.ndarray,
               velocity_w: np.ndarray) -> Tuple[Vec3, Vec3]:
        """Return ``(p_est, v_est)`` in W for the true ``position_w``, ``velocity_w`` at ``t_s``.

        The error is advanced to ``t_s`` (one draw of drift increment, position and velocity
        noise per estimator tick since the last call); a call at the same or an earlier time
        reuses the current error.
        """
        if self._t0_s is None:
            self._t0_s = float(t_s)
            self._draw(1, first=True)
        due = int(math.floor((float(t_s) - self._t0_s) / self._period_s + 1e-9))
        while due > self._ticks:
            n = min(due - self._ticks, _DRAW_BLOCK)
            self._draw(n)
            self._ticks += n
        self.position_w = np.asarray(position_w, dtype=float) + self.drift_w + self._noise_p
        self.velocity_w = np.asarray(velocity_w, dtype=float) + self._noise_v
        return self.position_w.copy(), self.velocity_w.copy()

    def _draw(self, n: int, first: bool = False) -> None:
        z = self._rng.standard_normal((n, 9))
        if not first:
            self.drift_w = self.drift_w + self._drift_step * z[:, 0:3].sum(axis=0)
        self._noise_p = z[-1, 3:6] * self.config.position_noise_m
        self._noise_v = z[-1, 6:9] * self.config.velocity_noise_mps


class PositionHold:
    """A multicopter hold loop on an estimate (see the module doc).

    Args:
        config: gains and limits.
        mass_kg: the autopilot's model mass (its hover thrust / g), kg.
        max_thrust_n: largest thrust the autopilot commands, N.

    Attributes:
        kind: the engaged hold (one of ``HOLD_KINDS``) or None.
        setpoint_w: the hold set-point in W, m (None when not engaged; x, y NaN in an
            ``altitude`` hold; z follows the estimate while landing).
        yaw_rad: the heading held, rad.
        integral_mps2: the integral terms, m/s^2.
    """

    def __init__(self, config: Optional[HoldConfig] = None,
                 mass_kg: float = default_of(VehicleSettings, 'mass_kg'),
                 max_thrust_n: float = 30.0) -> None:
        self.config = c = config or HoldConfig()
        if not (math.isfinite(mass_kg) and mass_kg > 0.0):
            raise HoldConfigError(f'mass_kg = {mass_kg!r} must be > 0')
        weight = mass_kg * GRAVITY_MPS2
        if not (math.isfinite(max_thrust_n) and max_thrust_n > weight):
            raise HoldConfigError(f'max_thrust_n = {max_thrust_n!r} must exceed the model '
                                  f'weight {weight:.3f} N')
        self.mass_kg = float(mass_kg)
        self._limits = ThrustLimits(c.min_thrust_ratio * weight, float(max_thrust_n),
                                    c.max_tilt_rad)
        omega = np.array([c.omega_xy_rad_s, c.omega_xy_rad_s, c.omega_z_rad_s])
        self._kv = 2.0 * c.damping * omega
        self._kp = omega / (2.0 * c.damping)
        self._ki = np.array([c.ki_xy_per_s2, c.ki_xy_per_s2, c.ki_z_per_s2])
        self._a_xy_max = GRAVITY_MPS2 * math.tan(c.max_tilt_rad)
        self.kind: Optional[str] = None
        self.setpoint_w: Optional[Vec3] = None
        self.yaw_rad = 0.0
        self.integral_mps2 = np.zeros(3)

    def engage(self, kind: str, position_est_w: np.ndarray, yaw_rad: float) -> None:
        """Capture the estimated position and the heading; reset the integrals.

        Raises:
            HoldConfigError: for a kind not in ``HOLD_KINDS``.
        """
        if kind not in HOLD_KINDS:
            raise HoldConfigError(f'kind = {kind!r} must be one of {HOLD_KINDS}')
        self.kind = kind
        self.setpoint_w = np.asarray(position_est_w, dtype=float).copy()
        if kind == 'altitude':
            self.setpoint_w[:2] = np.nan
        self.yaw_rad = float(yaw_rad)
        self.integral_mps2 = np.zeros(3)

    def release(self) -> None:
        """Disengage (the set-point becomes None)."""
        self.kind = None
        self.setpoint_w = None

    def velocity_setpoint(self, position_est_w: np.ndarray) -> Vec3:
        """Return the velocity set-point in W, m/s, for the estimated position (engaged)."""
        c = self.config
        sp = self.setpoint_w
        p = np.asarray(position_est_w, dtype=float)
        v_sp = np.zeros(3)
        if self.kind != 'altitude':
            v_sp[:2] = self._kp[:2] * (sp[:2] - p[:2])
            speed = float(np.hypot(v_sp[0], v_sp[1]))
            if speed > c.max_speed_xy_mps:
                v_sp[:2] *= c.max_speed_xy_mps / speed
        if self.kind == 'land':
            v_sp[2] = -c.land_speed_mps
        else:
            v_sp[2] = min(max(self._kp[2] * (sp[2] - p[2]), -c.max_descent_mps),
                          c.max_climb_mps)
        return v_sp

    def command(self, dt_s: float, position_est_w: np.ndarray,
                velocity_est_w: np.ndarray) -> Tuple[float, np.ndarray]:
        """Return ``(thrust_n, q_wxyz)`` in W for the estimate; advance the integrals by ``dt_s``.

        Raises:
            RuntimeError: when not engaged.
        """
        if self.kind is None:
            raise RuntimeError('PositionHold.command called while not engaged')
        c = self.config
        p = np.asarray(position_est_w, dtype=float)
        v = np.asarray(velocity_est_w, dtype=float)
        if self.kind == 'land':
            self.setpoint_w[2] = p[2]
        err_v = self.velocity_setpoint(p) - v
        if self.kind == 'altitude':
            err_v[:2] = 0.0
        if dt_s > 0.0:
            self.integral_mps2 = self.integral_mps2 + self._ki * err_v * dt_s
            i_xy = float(np.hypot(self.integral_mps2[0], self.integral_mps2[1]))
            if i_xy > c.max_integral_mps2:
                self.integral_mps2[:2] *= c.max_integral_mps2 / i_xy
            self.integral_mps2[2] = min(max(self.integral_mps2[2], -c.max_integral_mps2),
                                        c.max_integral_mps2)
        a = self._kv * err_v + self.integral_mps2
        if self.kind == 'altitude':
            a[:2] = 0.0
        a_xy = float(np.hypot(a[0], a[1]))
        if a_xy > self._a_xy_max:
            a[:2] *= self._a_xy_max / a_xy
        sp = thrust_vector_to_attitude(self.mass_kg * (a + GRAVITY_MPS2 * E3), self.yaw_rad,
                                       self._limits)
        return sp.thrust_n, sp.q_wxyz
