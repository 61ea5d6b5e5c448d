"""Image dynamics of the UAM, DESIGN §3, (9) and (11).

With a static target, ``q_dot = -R_v^T v`` (9) and
``q_ddot = -R_v^T [(f + f_e + d)/m - g e3]`` (11), where ``f`` is the thrust vector in W,
``f_e`` the contact force on the UAM in W and ``d`` the disturbance in W.
"""

import numpy as np
from numpy.typing import NDArray
from uam_perception.geometry import E3, GRAVITY_MPS2


def image_acceleration(r_v: np.ndarray, mass_kg: float, f_w: np.ndarray, f_e_w: np.ndarray,
                       d_w: np.ndarray) -> NDArray:
    """Return ``q_ddot`` (3,), m/s^2, in V, eq. (11)."""
    total = (np.asarray(f_w) + np.asarray(f_e_w) + np.asarray(d_w)) / mass_kg - GRAVITY_MPS2 * E3
    return -np.asarray(r_v).T @ total


def image_rate(r_v: np.ndarray, v_w: np.ndarray) -> NDArray:
    """Return ``q_dot`` (3,), m/s, of a camera moving at ``v_w`` past a static tag, eq. (9)."""
    return -np.asarray(r_v).T @ np.asarray(v_w)


def tool_force_in_v(r_v: np.ndarray, f_e_w: np.ndarray) -> NDArray:
    """Return ``h = -R_v^T f_e`` (3,), N: the force the tool applies to the surface, in V (§6)."""
    return -np.asarray(r_v).T @ np.asarray(f_e_w)
