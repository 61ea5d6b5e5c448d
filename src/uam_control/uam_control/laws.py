"""Visual positioning, visual impedance and the hybrid law, DESIGN §5-§7.

All laws produce an image-space acceleration ``a`` (V, m/s^2); the thrust vector is

    f = m R_v a - f_e - d_hat + m g e3                                   (§7)

Positioning (corrected (26)): ``e = q - q*``, ``s_c = e_dot + gamma e``,
``a_pos = k_c s_c + gamma e_dot - q*_ddot`` gives ``s_c_dot = -k_c s_c - R_v^T d_tilde/m``.
The paper prints ``-(k_c s_c + gamma e_dot)``, which gives ``s_c_dot = +k_c s_c + 2 gamma
e_dot`` and diverges; it is kept as ``positioning_accel_printed`` for the test that shows it.

Impedance (32)-(35), corrected (38): ``e_f = h - h*``, ``h = -R_v^T f_e``,
``sigma_dot + Gamma sigma = e_f / M``, ``r = e_dot + Lambda e - sigma``,
``a_imp = k_r r + Lambda e_dot + Gamma sigma - e_f/M - q*_ddot`` gives
``r_dot = -k_r r - R_v^T d_tilde / m`` (39). The printed (38) flips the signs of
``Gamma sigma`` and ``e_f / M``: ``impedance_accel_printed``.
"""

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from uam_common.geometry import E3, GRAVITY_MPS2

SELECT_PLANE = np.diag([1.0, 1.0, 0.0])   # S: positioning in x_v, y_v; impedance in z_v
SELECT_ALL = np.eye(3)                     # S = I: positioning on every axis


class Errors(NamedTuple):
    """Image errors ``e = q - q*`` and ``e_dot = q_dot - q*_dot`` (V)."""

    e: NDArray
    e_dot: NDArray


def image_errors(q: np.ndarray, q_dot: np.ndarray, q_star: np.ndarray,
                 q_star_dot: np.ndarray) -> Errors:
    """Return ``e`` and ``e_dot`` (§5)."""
    return Errors(np.asarray(q) - np.asarray(q_star), np.asarray(q_dot) - np.asarray(q_star_dot))


def positioning_accel(err: Errors, q_star_ddot: np.ndarray, k_c: float, gamma: float) -> NDArray:
    """Return ``a_pos = k_c s_c + gamma e_dot - q*_ddot`` (corrected (26)), m/s^2 in V."""
    s_c = err.e_dot + gamma * err.e
    return k_c * s_c + gamma * err.e_dot - np.asarray(q_star_ddot)


def positioning_accel_printed(err: Errors, q_star_ddot: np.ndarray, k_c: float,
                              gamma: float) -> NDArray:
    """Return the paper's printed (26): ``a = -(k_c s_c + gamma e_dot)`` (diverges; tests only)."""
    s_c = err.e_dot + gamma * err.e
    return -(k_c * s_c + gamma * err.e_dot) - np.asarray(q_star_ddot)


class ImpedanceFilter:
    """The force-error filter ``sigma_dot + Gamma sigma = e_f / M`` (35), integrated exactly."""

    def __init__(self, gamma_imp: float, m_imp: float) -> None:
        self.gamma_imp = float(gamma_imp)
        self.m_imp = float(m_imp)
        self.sigma = np.zeros(3)

    def reset(self) -> None:
        """Set ``sigma = 0`` (contact onset, §7)."""
        self.sigma = np.zeros(3)

    def retune(self, gamma_imp: float, m_imp: float) -> None:
        """Take new ``Gamma`` and ``M`` from the next update on; ``sigma`` is kept (bumpless)."""
        self.gamma_imp = float(gamma_imp)
        self.m_imp = float(m_imp)

    def update(self, dt_s: float, e_f: np.ndarray) -> NDArray:
        """Advance ``sigma`` by ``dt_s`` with ``e_f`` held (zero-order hold); return it."""
        if dt_s > 0.0:
            decay = math.exp(-self.gamma_imp * dt_s)
            self.sigma = decay * self.sigma + (1.0 - decay) / self.gamma_imp * (
                np.asarray(e_f, dtype=float) / self.m_imp)
        return self.sigma.copy()


class ForceFilter:
    """First-order low-pass of the measured contact force (N, W), ``tau_s`` = 0 passes through.

    The paper is silent on force-signal conditioning. With the sensor-noise floor of the
    simulator (0.05 N) the raw reading, fed forward in ``-f_e`` and into ``e_f``, excites
    the lightly damped contact mode of the impedance on a stiff surface
    (``sqrt(k_env / M)``); a 40 ms time constant removes most of it (README, evaluation).
    Only the laws use it; the observers take the raw force.
    """

    def __init__(self, tau_s: float) -> None:
        self.tau_s = float(tau_s)
        self.y: NDArray = np.zeros(3)
        self._started = False

    def reset(self) -> None:
        """Restart from the next sample."""
        self._started = False

    def update(self, dt_s: float, f: np.ndarray) -> NDArray:
        """Advance by ``dt_s`` with the new sample ``f`` and return the filtered force."""
        f = np.asarray(f, dtype=float)
        if not self._started or self.tau_s <= 0.0:
            self.y = f.copy()
            self._started = True
        elif dt_s > 0.0:
            self.y = self.y + (1.0 - math.exp(-dt_s / self.tau_s)) * (f - self.y)
        return self.y.copy()


def impedance_accel(err: Errors, sigma: np.ndarray, e_f: np.ndarray, q_star_ddot: np.ndarray,
                    k_r: float, lam: float, gam: float, m_imp: float) -> NDArray:
    """Return ``a_imp = k_r r + Lambda e_dot + Gamma sigma - e_f/M - q*_ddot``, (38) fixed."""
    r = err.e_dot + lam * err.e - np.asarray(sigma)                                    # (32)
    return (k_r * r + lam * err.e_dot + gam * np.asarray(sigma) - np.asarray(e_f) / m_imp
            - np.asarray(q_star_ddot))


def impedance_accel_printed(err: Errors, sigma: np.ndarray, e_f: np.ndarray,
                            q_star_ddot: np.ndarray, k_r: float, lam: float, gam: float,
                            m_imp: float) -> NDArray:
    """Return the paper's printed (38): signs of Gamma sigma and e_f/M flipped (tests only)."""
    r = err.e_dot + lam * err.e - np.asarray(sigma)
    return (k_r * r + lam * err.e_dot - gam * np.asarray(sigma) + np.asarray(e_f) / m_imp
            - np.asarray(q_star_ddot))


def hybrid_accel(a_pos: np.ndarray, a_imp: np.ndarray, selection: np.ndarray) -> NDArray:
    """Return ``S a_pos + (I - S) a_imp`` (§7)."""
    if selection is SELECT_PLANE:
        return np.array([a_pos[0], a_pos[1], a_imp[2]], dtype=float)
    if selection is SELECT_ALL:
        return np.array(a_pos, dtype=float)
    s = np.asarray(selection)
    return s @ np.asarray(a_pos) + (np.eye(3) - s) @ np.asarray(a_imp)


def thrust_vector(accel_v: np.ndarray, r_v: np.ndarray, mass_kg: float, f_e_w: np.ndarray,
                  d_hat_w: np.ndarray) -> NDArray:
    """Return ``f = m R_v a - f_e - d_hat + m g e3`` (W, N), §7."""
    return (mass_kg * np.asarray(r_v) @ np.asarray(accel_v) - np.asarray(f_e_w)
            - np.asarray(d_hat_w) + mass_kg * GRAVITY_MPS2 * E3)
