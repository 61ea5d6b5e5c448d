"""Sliding-mode disturbance observer on the image dynamics, DESIGN §4, (12)-(16).

``s = q_dot + lambda q``, ``s_tilde = s - s_hat``:

    s_hat_dot = lambda q_dot - R_v^T [(f + f_e + d_hat)/m - g e3] + k_s s_tilde   (14)
    d_hat     = d_o - k_d R_v s_tilde                                              (15)
    d_o_dot   = -(k_s k_d + 1) R_v s_tilde                                         (16)

The error dynamics ``s_tilde_dot = -k_s s_tilde - R_v^T d_tilde / m``,
``d_tilde_dot = d_dot + R_v s_tilde - (k_d/m) d_tilde`` are stable for all gains > 0.
The observer is integrated with explicit Euler steps of at most ``max_step_s`` (on plain
floats: the exact discretisation would change the closed-loop results for no gain here).
An optional known force (e.g. a friction model) can be added to the model term.
"""

from dataclasses import dataclass
import math
from typing import Optional

import numpy as np
from numpy.typing import NDArray
from uam_common.geometry import E3, GRAVITY_MPS2, vec3_floats
from uam_common.settings import MISSING, same_as, setting, validate
from uam_common.vehicle import VehicleSettings

from .config import ControllerConfig
from .laws import ForceFilter


@dataclass(frozen=True)
class ObserverConfig:
    """Observer gains and model.

    Attributes:
        mass_kg: m, kg; k_s, lambda_, k_d: gains of (14)-(16) (> 0);
        r_v: (3, 3) virtual camera attitude (rows); max_step_s: Euler sub-step, s;
        d_limit_n: |d_hat| is clipped to this per axis, N.
        force_filter_tau_s: low-pass of the measured contact force, s (0 = raw, the
            default: the observer's own dynamics low-pass ``d_hat``; a filtered force here
            only reappears in ``d_hat`` as ``f_e - f_e_filtered``).
        max_gap_s: a longer time between two image samples is not integrated (there was
            no image rate to integrate): ``s_hat`` restarts at the new ``s`` and ``d_hat``
            stays frozen at its last value, inside its bound, s (> 0).
    """

    mass_kg: float = same_as(VehicleSettings, 'mass_kg', MISSING)
    r_v: tuple = setting(kind='other', doc='virtual camera attitude R_v (rows)', ros=False)
    k_s: float = same_as(ControllerConfig, 'k_s')
    lambda_: float = same_as(ControllerConfig, 'lambda_')
    k_d: float = same_as(ControllerConfig, 'k_d')
    max_step_s: float = setting(0.005, lo=1e-6, hi=1.0, unit='s', doc='Euler sub-step')
    d_limit_n: float = same_as(ControllerConfig, 'd_hat_limit_n')
    force_filter_tau_s: float = setting(0.0, lo=0.0, hi=1.0, unit='s',
                                        doc='low-pass of the measured contact force (0 = raw)')
    max_gap_s: float = setting(0.2, lo=1e-3, hi=60.0, unit='s',
                               doc='a longer time between two image samples is not integrated')

    def __post_init__(self) -> None:
        validate(self)

    @classmethod
    def from_controller(cls, cfg: ControllerConfig) -> 'ObserverConfig':
        """Take the observer part of a ``ControllerConfig``."""
        return cls(mass_kg=cfg.mass_kg, r_v=cfg.r_v, k_s=cfg.k_s, lambda_=cfg.lambda_,
                   k_d=cfg.k_d, d_limit_n=cfg.d_hat_limit_n)


def hover_disturbance_w(mass_kg: float, hover_thrust_n: float,
                        hover_axis_w: Optional[NDArray] = None) -> NDArray:
    """Return the disturbance a hover reveals: ``m g e3 - T_hover a_hover`` (W, N).

    ``hover_thrust_n`` is the thrust, in the bridge model's newtons, that held the vehicle
    while its autopilot flew it (``fcu/hover_thrust``): where the model says ``m g``, the
    vehicle needed ``T_hover``, and the laws' ``- d_hat`` makes up the difference from the
    first command on (a heavier or weaker vehicle no longer drops while the observer
    learns what the hover already showed). ``hover_axis_w`` (default ``e3``) is the thrust
    direction the hold's attitude setpoint had, in the autopilot's (estimated) W: with a
    biased attitude estimate the hold trims the setpoint by the bias, and a level command
    would push sideways by ``T_hover sin(bias)`` (0.29 N at 0.5 deg on Task B's vehicle).
    """
    axis = E3 if hover_axis_w is None else np.asarray(hover_axis_w, dtype=float)
    axis = axis / float(np.linalg.norm(axis))
    return float(mass_kg) * GRAVITY_MPS2 * E3 - float(hover_thrust_n) * axis


class DisturbanceObserver:
    """State ``(s_hat, d_o)`` of (14)-(16); ``update`` advances it by ``dt_s``."""

    def __init__(self, config: ObserverConfig) -> None:
        self.config = config
        self._set_gains(config)
        self.s_hat: Optional[NDArray] = None
        self.d_o = np.zeros(3)
        self._d_hat = np.zeros(3)
        self.s_tilde = np.zeros(3)
        self.gaps = 0          # image gaps longer than max_gap_s, not integrated
        self._force_filter = ForceFilter(config.force_filter_tau_s)

    def _set_gains(self, config: ObserverConfig) -> None:
        """Precompute the gain products of (14)-(16) (plain tuples for the float loop)."""
        self.r_v = np.asarray(config.r_v, dtype=float)
        k = config.k_s * config.k_d + 1.0
        self._kd_rv_m = config.k_d * self.r_v
        self._kd_rv = tuple(self._kd_rv_m.ravel().tolist())
        self._nrv_t = tuple((-self.r_v.T).ravel().tolist())
        self._do_gain = tuple((-k * self.r_v).ravel().tolist())

    def retune(self, config: ObserverConfig) -> None:
        """Take new gains (and model) from the next update on, keeping the state.

        ``s_hat``, ``d_o`` and the force filter's state carry over, so a retune is bumpless
        (``d_hat`` moves only through the new gains' action on ``s_tilde``).
        """
        self.config = config
        self._set_gains(config)
        self._force_filter.tau_s = float(config.force_filter_tau_s)

    @property
    def d_hat(self) -> NDArray:
        """Return the disturbance estimate in W (3,), N."""
        return self._d_hat.copy()

    def reset(self, d_hat_w: Optional[NDArray] = None) -> None:
        """Forget the state: the next update restarts from ``s_hat = s``, ``d_hat = d_hat_w``.

        ``d_hat_w`` (W, N; default 0) is the initial estimate, e.g. the hover-thrust error
        the autopilot's own hover revealed (:func:`hover_disturbance_w`); clipped per axis.
        """
        self.s_hat = None
        lim = self.config.d_limit_n
        d0 = np.zeros(3) if d_hat_w is None else np.clip(np.asarray(d_hat_w, dtype=float),
                                                         -lim, lim)
        self.d_o = d0.copy()
        self._d_hat = d0.copy()
        self._force_filter.reset()

    def update(self, dt_s: float, q: np.ndarray, q_dot: np.ndarray, f_w: np.ndarray,
               f_e_w: np.ndarray, known_w: Optional[np.ndarray] = None) -> NDArray:
        """Advance by ``dt_s`` with the current measurements and return ``d_hat`` (W, N).

        Args:
            dt_s: time since the previous update, s (<= 0 leaves the state unchanged).
            q, q_dot: image moments and their rate (V), m and m/s.
            f_w: thrust vector applied during the step (W), N.
            f_e_w: measured contact force on the UAM (W), N.
            known_w: an optional modelled force (W), N, added to the model of (14).
        """
        c = self.config
        # Plain floats: numpy's call overhead dominates 3-vector arithmetic.
        q0, q1, q2 = vec3_floats(q)
        v0, v1, v2 = vec3_floats(q_dot)
        lam = c.lambda_
        s0, s1, s2 = v0 + lam * q0, v1 + lam * q1, v2 + lam * q2      # s = q_dot + lambda q
        if self.s_hat is None:
            self.s_hat = np.array([s0, s1, s2])
        f_e = self._force_filter.update(dt_s, f_e_w)
        if dt_s <= 0.0:
            return self.d_hat
        if dt_s > c.max_gap_s:
            # no image rate over the gap: restart s_hat at s, keep d_o (d_hat frozen)
            self.s_hat = np.array([s0, s1, s2])
            self.s_tilde = np.zeros(3)
            self.gaps += 1
            lim = c.d_limit_n
            self._d_hat = np.array([min(max(x, -lim), lim) for x in self.d_o.tolist()])
            return self._d_hat.copy()
        ext = np.asarray(f_w, dtype=float) + f_e
        if known_w is not None:
            ext = ext + np.asarray(known_w, dtype=float)
        n = max(1, int(math.ceil(dt_s / c.max_step_s)))
        h = dt_s / n
        # q and q_dot are held over the interval; s_hat and d_o are integrated (14), (16).
        lq0, lq1, lq2 = lam * v0, lam * v1, lam * v2
        e0, e1, e2 = ext.tolist()
        h0, h1, h2 = self.s_hat.tolist()
        o0, o1, o2 = self.d_o.tolist()
        a00, a01, a02, a10, a11, a12, a20, a21, a22 = self._kd_rv      # k_d R_v
        b00, b01, b02, b10, b11, b12, b20, b21, b22 = self._nrv_t      # -R_v^T
        c00, c01, c02, c10, c11, c12, c20, c21, c22 = self._do_gain    # -(k_s k_d + 1) R_v
        m, ks, g = c.mass_kg, c.k_s, GRAVITY_MPS2
        for _ in range(n):
            t0, t1, t2 = s0 - h0, s1 - h1, s2 - h2                               # s_tilde
            d0 = o0 - (a00 * t0 + a01 * t1 + a02 * t2)                            # (15)
            d1 = o1 - (a10 * t0 + a11 * t1 + a12 * t2)
            d2 = o2 - (a20 * t0 + a21 * t1 + a22 * t2)
            u0, u1, u2 = (e0 + d0) / m, (e1 + d1) / m, (e2 + d2) / m - g
            h0 = h0 + h * (lq0 + (b00 * u0 + b01 * u1 + b02 * u2) + ks * t0)      # (14)
            h1 = h1 + h * (lq1 + (b10 * u0 + b11 * u1 + b12 * u2) + ks * t1)
            h2 = h2 + h * (lq2 + (b20 * u0 + b21 * u1 + b22 * u2) + ks * t2)
            o0 = o0 + h * (c00 * t0 + c01 * t1 + c02 * t2)                        # (16)
            o1 = o1 + h * (c10 * t0 + c11 * t1 + c12 * t2)
            o2 = o2 + h * (c20 * t0 + c21 * t1 + c22 * t2)
        self.s_hat = np.array([h0, h1, h2])
        self.d_o = np.array([o0, o1, o2])
        self.s_tilde = np.array([s0 - h0, s1 - h1, s2 - h2])
        # (15) at the end of the interval, clipped per axis (min/max: np.clip's overhead is
        # larger than the whole product).
        lim = c.d_limit_n
        self._d_hat = np.array([min(max(x, -lim), lim) for x in
                                (self.d_o - self._kd_rv_m @ self.s_tilde).tolist()])
        return self._d_hat.copy()
