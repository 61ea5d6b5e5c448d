"""Image dynamics of the UAM, DESIGN §3, (9) and (11).

With a static target, ``q_dot = -R_v^T v`` (9) and
``q_ddot = -R_v^T [(f + f_e + d)/m - g e3]`` (11), where ``f`` is the thrust vector in W,
``f_e`` the contact force on the UAM in W and ``d`` the disturbance in W.

The 3-vector arithmetic runs on plain floats: numpy's per-call overhead dominates it.
"""

import numpy as np
from numpy.typing import NDArray
from uam_common.geometry import GRAVITY_MPS2, vec3_floats


def _minus_rt_times(r_v: np.ndarray, x: float, y: float, z: float) -> NDArray:
    """Return ``-R_v^T [x, y, z]`` (3,)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(r_v, dtype=float).tolist()
    return np.array([-r00 * x - r10 * y - r20 * z, -r01 * x - r11 * y - r21 * z,
                     -r02 * x - r12 * y - r22 * z])


def image_acceleration(r_v: np.ndarray, mass_kg: float, f_w: np.ndarray, f_e_w: np.ndarray,
                       d_w: np.ndarray) -> NDArray:
    """Return ``q_ddot`` (3,), m/s^2, in V, eq. (11)."""
    tx, ty, tz = [(f + e + d) / mass_kg for f, e, d in
                  zip(vec3_floats(f_w), vec3_floats(f_e_w), vec3_floats(d_w))]
    return _minus_rt_times(r_v, tx, ty, tz - GRAVITY_MPS2)


def image_rate(r_v: np.ndarray, v_w: np.ndarray) -> NDArray:
    """Return ``q_dot`` (3,), m/s, of a camera moving at ``v_w`` past a static tag, eq. (9)."""
    return _minus_rt_times(r_v, *vec3_floats(v_w))


def tool_force_in_v(r_v: np.ndarray, f_e_w: np.ndarray) -> NDArray:
    """Return ``h = -R_v^T f_e`` (3,), N: the force the tool applies to the surface, in V (§6)."""
    return _minus_rt_times(r_v, *vec3_floats(f_e_w))
