"""Comparison methods of the paper's Table III, in the same image terms as the core.

- ``no_observer``: the proposed laws with ``d_hat = 0``.
- ``ref23``: image-based impedance force tracking without disturbance compensation and PD
  image positioning, ``a_pos = k_p e + k_v e_dot`` with ``k_p = k_c gamma``,
  ``k_v = k_c + gamma`` (the same closed-loop poles as the proposed positioning), no
  reference feed-forward ``q*_ddot`` and ``d_hat = 0``.
- ``ref25``: the proposed laws with a first-order nonlinear disturbance observer (NDO)
  instead of the sliding-mode observer: ``d_hat_dot = L (m v_dot - f - f_e + m g e3 - d_hat)``
  with ``v = -R_v q_dot`` (9), realised without the acceleration through
  ``z = d_hat - L m v``: ``z_dot = -L (z + L m v + f + f_e - m g e3)``.
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import NDArray
from uam_common.geometry import E3, GRAVITY_MPS2
from uam_common.settings import MISSING, same_as, setting, validate
from uam_common.vehicle import VehicleSettings

from .config import ControllerConfig
from .laws import Errors, ForceFilter

# proposed: the paper's method (DESIGN §4-§7); proposed_ff: the same with friction as a known
# force (uam_control.friction, DESIGN §13); no_observer: proposed with d_hat = 0;
# ref23 / ref25: the paper's compared methods.
METHODS = ('proposed', 'proposed_ff', 'no_observer', 'ref23', 'ref25')
# the methods without a disturbance observer: they keep the hover feed-forward as d_hat
NO_OBSERVER_METHODS = ('no_observer', 'ref23')
# the methods the nodes fly: all of them (proposed_ff: the controller owns the friction model
# and publishes its part of the contact force, uam_control.friction.ContactFeedforward)
NODE_METHODS = METHODS


@dataclass(frozen=True)
class MethodSettings:
    """Which method a node flies (``uam-graph --method``; the headless ``--method``)."""

    method: str = setting('proposed', choices=NODE_METHODS,
                          doc='proposed | proposed_ff | no_observer | ref23 | ref25 (the '
                              'observer node: sliding mode, the NDO of ref25, or only the '
                              "hover feed-forward; the controller: ref23's PD law; "
                              'proposed_ff: the friction model in both)')

    def __post_init__(self) -> None:
        validate(self)


def pd_positioning_accel(err: Errors, q_star_ddot: np.ndarray, k_c: float,
                         gamma: float) -> NDArray:
    """Return the ``ref23`` PD positioning ``a = k_c gamma e + (k_c + gamma) e_dot``.

    ``q_star_ddot`` is ignored: ref23 has no reference feed-forward.
    """
    return k_c * gamma * err.e + (k_c + gamma) * err.e_dot


@dataclass(frozen=True)
class NdoConfig:
    """First-order NDO settings: ``mass_kg`` (> 0), bandwidth ``gain_l`` (1/s, > 0), ``r_v``."""

    mass_kg: float = same_as(VehicleSettings, 'mass_kg', MISSING)
    r_v: tuple = setting(kind='other', doc='virtual camera attitude R_v (rows)', ros=False)
    gain_l: float = setting(2.0, lo=1e-6, hi=1e6, unit='1/s', doc='NDO bandwidth L')
    d_limit_n: float = same_as(ControllerConfig, 'd_hat_limit_n')
    force_filter_tau_s: float = same_as(ControllerConfig, 'force_filter_tau_s', 0.0)

    def __post_init__(self) -> None:
        validate(self)


class NonlinearDisturbanceObserver:
    """The ``ref25`` observer; same ``update`` signature as ``DisturbanceObserver``."""

    def __init__(self, config: NdoConfig) -> None:
        self.config = config
        self.r_v = np.asarray(config.r_v, dtype=float)
        self.z = None
        self._d_hat = np.zeros(3)
        self._d0 = np.zeros(3)
        self._force_filter = ForceFilter(config.force_filter_tau_s)

    @property
    def d_hat(self) -> NDArray:
        """Return the disturbance estimate in W (3,), N."""
        return self._d_hat.copy()

    def reset(self, d_hat_w: Optional[NDArray] = None) -> None:
        """Forget the state: the next update restarts from ``d_hat = d_hat_w`` (default 0).

        ``d_hat_w`` (W, N) is e.g. the hover-thrust error the autopilot's hover revealed
        (``uam_control.observer.hover_disturbance_w``); clipped per axis.
        """
        lim = self.config.d_limit_n
        self.z = None
        self._d0 = np.zeros(3) if d_hat_w is None else np.clip(
            np.asarray(d_hat_w, dtype=float), -lim, lim)
        self._d_hat = self._d0.copy()
        self._force_filter.reset()

    def update(self, dt_s: float, q: np.ndarray, q_dot: np.ndarray, f_w: np.ndarray,
               f_e_w: np.ndarray, known_w=None) -> NDArray:
        """Advance by ``dt_s`` (s) and return ``d_hat`` (W, N); ``q`` is unused."""
        c = self.config
        v = -self.r_v @ np.asarray(q_dot, dtype=float)
        p = c.gain_l * c.mass_kg * v
        if self.z is None:
            self.z = self._d0 - p             # d_hat starts at d0 (reset)
        if dt_s > 0.0:
            ext = np.asarray(f_w, dtype=float) + self._force_filter.update(dt_s, f_e_w)
            if known_w is not None:
                ext = ext + np.asarray(known_w, dtype=float)
            zdot = -c.gain_l * (self.z + p + ext - c.mass_kg * GRAVITY_MPS2 * E3)
            # exact for z over the step with v and the inputs held
            decay = np.exp(-c.gain_l * dt_s)
            target = self.z + zdot / c.gain_l
            self.z = target + (self.z - target) * decay
        self._d_hat = np.clip(self.z + p, -c.d_limit_n, c.d_limit_n)
        return self.d_hat
