"""The simulated autopilot's attitude loop: tilt clamp and first-order tracking (pure).

The loop ``uam_sim.world.plant`` integrates: the commanded attitude (tilt clamped to
``max_tilt_rad`` keeping its heading, :func:`clamp_attitude_tilt`) is tracked in the
rotation-vector sense, ``omega_b = log(R^T R_cmd) / tau``, whose error is
:func:`attitude_error`. :func:`attitude_step` is one substep of that recursion; the plant
runs its closed form (the error keeps its axis and shrinks by ``1 - frac`` per substep).
Quaternions are ``(w, x, y, z)`` floats; rotation matrices map body into world (W ENU).
"""

import math
from typing import Optional, Tuple

import numpy as np
from numpy.typing import NDArray
from uam_common.geometry import E3

Mat3 = NDArray[np.float64]


def clamp_attitude_tilt(R_cmd: Mat3, max_tilt_rad: float) -> Tuple[Mat3, bool]:
    """Return ``(R, clamped)``: ``R_cmd`` with its body-z tilt limited, heading kept.

    The tilt is the angle between the commanded body z axis and world up; when it exceeds
    ``max_tilt_rad`` the z axis is rotated towards up in its vertical plane and the body x
    axis is rebuilt from the commanded heading.
    """
    z = R_cmd[:, 2]
    tilt = math.acos(max(-1.0, min(1.0, float(z[2]))))
    if tilt <= max_tilt_rad:
        return R_cmd, False
    horiz = np.array([z[0], z[1], 0.0])
    hn = float(np.linalg.norm(horiz))
    az_dir = horiz / hn if hn > 1e-12 else np.array([1.0, 0.0, 0.0])
    z_new = math.sin(max_tilt_rad) * az_dir + math.cos(max_tilt_rad) * E3
    x_cmd = R_cmd[:, 0]
    heading = np.array([x_cmd[0], x_cmd[1], 0.0])
    if np.linalg.norm(heading) < 1e-6:
        heading = np.cross(R_cmd[:, 1], E3)
    y_new = np.cross(z_new, heading)
    y_new /= np.linalg.norm(y_new)
    x_new = np.cross(y_new, z_new)
    return np.column_stack([x_new, y_new, z_new]), True


def attitude_error(q: tuple, q_cmd: tuple) -> Tuple[float, float, float, float]:
    """Return ``e = conj(q) q_cmd`` as ``(w, x, y, z)``, on the short way (``w >= 0``).

    ``q``, ``q_cmd``: unit quaternions ``(w, x, y, z)`` as floats. The rotation-vector error
    of the attitude loop is ``2 atan2(|e_xyz|, e_w) e_xyz / |e_xyz|`` .
    """
    qw, qx, qy, qz = q
    cw, cx, cy, cz = q_cmd
    ew = qw * cw + qx * cx + qy * cy + qz * cz
    ex = qw * cx - qx * cw - qy * cz + qz * cy
    ey = qw * cy + qx * cz - qy * cw - qz * cx
    ez = qw * cz - qx * cy + qy * cx - qz * cw
    if ew < 0.0:
        return -ew, -ex, -ey, -ez
    return ew, ex, ey, ez


def attitude_step(q: tuple, q_cmd: tuple, frac: float, tau_s: float) -> Optional[tuple]:
    """Advance the attitude one substep: ``(q, R9, wx, wy, wz)``, or None once converged.

    Moves ``q`` a fraction ``frac = 1 - exp(-dt / tau)`` of the rotation-vector error
    ``log(conj(q) q_cmd)`` towards ``q_cmd``; ``omega_b = log(...) / tau``. ``R9`` is the new
    attitude matrix, row-major. Plain float arithmetic.
    """
    qw, qx, qy, qz = q
    ew, ex, ey, ez = attitude_error(q, q_cmd)
    sv = math.sqrt(ex * ex + ey * ey + ez * ez)
    if sv < 1e-12:
        return None
    k = 2.0 * math.atan2(sv, ew) / sv  # rotation vector = k * (ex, ey, ez)
    kt = k / tau_s
    half = 0.5 * frac * k * sv  # half of the rotation angle applied
    sh = math.sin(half) / sv
    dw, dx, dy, dz = math.cos(half), sh * ex, sh * ey, sh * ez
    nw = qw * dw - qx * dx - qy * dy - qz * dz
    nx = qw * dx + qx * dw + qy * dz - qz * dy
    ny = qw * dy - qx * dz + qy * dw + qz * dx
    nz = qw * dz + qx * dy - qy * dx + qz * dw
    n = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    w, x, y, z = nw * n, nx * n, ny * n, nz * n
    R9 = (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
          2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
          2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
    return (w, x, y, z), R9, ex * kt, ey * kt, ez * kt
