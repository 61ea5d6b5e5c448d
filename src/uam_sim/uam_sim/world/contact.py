"""Contact of the arm tip with the inspected plane, friction included (DESIGN §11).

Pure float arithmetic, no ROS, no numpy (numpy is slow on 3-vectors): called at every physics
substep by ``uam_sim.world.plant``. Frames and units as there: W is ENU, forces N, m, s.

Contact: a plane through ``point_w`` with outward unit normal ``n``. The arm tip sits at
the body-frame offset ``tool_offset_b``. Penetration ``delta = max(0, -n . (p_tip -
point_w))``; the normal force is ``max(0, k delta - c n . v_tip)`` along ``n`` (pushes,
never pulls). Coulomb friction of magnitude ``mu N`` opposes the tangential tip velocity,
regularised as ``-mu N tanh(|v_t| / v_eps) v_t / |v_t|``; ``v_eps`` is raised to at least
``mu N dt / m`` so the equivalent viscous term stays inside the stability region of the
semi-implicit Euler step. Defaults: ``k = 2000 N/m`` (a stiff plastic or composite panel
behind a compliant tool tip), ``c = 80 N s/m`` (damping ratio 0.73 for 1.5 kg, 0.52 for
3 kg), ``mu = 0.1``; 5 N then penetrates 2.5 mm.

Compliant tool (``tool_stiffness_n_per_m`` > 0): the arm between the body and its tip gives
along the surface normal, a spring ``k_t`` with damping ``c_t`` in series with the surface's
``k, c`` (the paper's servo arm). With ``P`` the penetration the undeflected tip would have and
``delta >= 0`` the tool's compression, the tip penetrates ``P - delta``; the massless tip
balances ``k_t delta + c_t delta_dot = k (P - delta) + c (P_dot - delta_dot)``, integrated
exactly per substep with ``P_dot`` held (first order, time constant ``(c_t + c) / (k_t +
k)``); out of contact ``delta`` relaxes at ``k_t / c_t``. The normal force is the tool's,
``k_t delta + c_t delta_dot``; at rest the stiffness is ``k k_t / (k + k_t)``. Defaults:
``k_t = 0`` (rigid arm, the earlier model). Task B's arm: k_t = 83.3 N/m, 80 N/m with its
2000 N/m board (config/scenarios/paper_experiment_b.yaml).
"""

import math
from typing import Tuple


def _with_friction(normal: float, params: tuple, ux: float, uy: float, uz: float,
                   vn: float) -> Tuple[float, float, float]:
    """Return the normal force ``normal`` (N, > 0) along ``n`` plus the Coulomb friction.

    ``u`` is the tip velocity in W, ``vn = n . u``; ``params`` as :func:`rigid_contact`'s.
    """
    (nx, ny, nz), _, _, _, _, mu, v_eps0, dt_m = params
    fx, fy, fz = normal * nx, normal * ny, normal * nz
    ex, ey, ez = ux - vn * nx, uy - vn * ny, uz - vn * nz
    speed = math.sqrt(ex * ex + ey * ey + ez * ez)
    if speed > 1e-12:
        fric = mu * normal
        v_eps = max(v_eps0, fric * dt_m)
        a = fric * math.tanh(speed / v_eps) / speed
        fx, fy, fz = fx - a * ex, fy - a * ey, fz - a * ez
    return fx, fy, fz


def rigid_contact(params: tuple, px: float, py: float, pz: float, vx: float, vy: float,
                  vz: float, R9: tuple, wx: float, wy: float,
                  wz: float) -> Tuple[float, float, float, float]:
    """Return ``(fx, fy, fz, penetration)``: the contact force on the UAM in W, N, and m.

    ``params`` is ``(n, p_surf, tool_b, k, c, mu, v_eps, dt / m)`` with 3-tuples of floats;
    ``R9`` the body attitude row-major. Plain float arithmetic (module doc).
    """
    (nx, ny, nz), (sx, sy, sz), (bx, by, bz), k, c, mu, _, _ = params
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R9
    tx = px + (r00 * bx + r01 * by + r02 * bz)
    ty = py + (r10 * bx + r11 * by + r12 * bz)
    tz = pz + (r20 * bx + r21 * by + r22 * bz)
    dist = nx * (tx - sx) + ny * (ty - sy) + nz * (tz - sz)
    if dist >= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    pen = -dist
    # Tip velocity v + R (omega x b).
    cx, cy, cz = wy * bz - wz * by, wz * bx - wx * bz, wx * by - wy * bx
    ux = vx + (r00 * cx + r01 * cy + r02 * cz)
    uy = vy + (r10 * cx + r11 * cy + r12 * cz)
    uz = vz + (r20 * cx + r21 * cy + r22 * cz)
    vn = nx * ux + ny * uy + nz * uz
    normal = k * pen - c * vn
    if normal <= 0.0:
        return 0.0, 0.0, 0.0, pen
    if mu <= 0.0:
        return normal * nx, normal * ny, normal * nz, pen
    fx, fy, fz = _with_friction(normal, params, ux, uy, uz, vn)
    return fx, fy, fz, pen


def compliant_contact(params: tuple, tool: tuple, delta: float, px: float, py: float,
                      pz: float, vx: float, vy: float, vz: float, R9: tuple, wx: float,
                      wy: float, wz: float) -> Tuple[float, float, float, float, float]:
    """Return ``(fx, fy, fz, penetration, delta)`` with the compliant tool (module doc).

    ``tool`` is ``(k_t, c_t, dt)``; ``delta`` the tool's compression before the substep, m.
    The contact force is on the UAM in W, N; the penetration is the tip's, m.
    """
    (nx, ny, nz), (sx, sy, sz), (bx, by, bz), k, c, mu, _, _ = params
    k_t, c_t, dt = tool
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R9
    tx = px + (r00 * bx + r01 * by + r02 * bz)
    ty = py + (r10 * bx + r11 * by + r12 * bz)
    tz = pz + (r20 * bx + r21 * by + r22 * bz)
    p_rigid = -(nx * (tx - sx) + ny * (ty - sy) + nz * (tz - sz))
    if p_rigid <= delta:
        # the tip is off the surface: the tool relaxes on its own spring and damper
        delta = delta * math.exp(-dt * k_t / c_t) if c_t > 0.0 else 0.0
        if p_rigid <= delta:
            return 0.0, 0.0, 0.0, 0.0, delta
    cx, cy, cz = wy * bz - wz * by, wz * bx - wx * bz, wx * by - wy * bx
    ux = vx + (r00 * cx + r01 * cy + r02 * cz)
    uy = vy + (r10 * cx + r11 * cy + r12 * cz)
    uz = vz + (r20 * cx + r21 * cy + r22 * cz)
    vn = nx * ux + ny * uy + nz * uz
    p_dot = -vn
    kk, cc = k + k_t, c + c_t
    target = (k * p_rigid + c * p_dot) / kk
    if cc > 0.0:
        tau = cc / kk
        delta = target + (delta - target) * math.exp(-dt / tau)
        delta_dot = (target - delta) / tau
    else:
        delta, delta_dot = target, 0.0
    if delta < 0.0:
        delta, delta_dot = 0.0, 0.0
    pen = max(0.0, p_rigid - delta)
    normal = k_t * delta + c_t * delta_dot
    if normal <= 0.0 or pen <= 0.0:
        return 0.0, 0.0, 0.0, pen, delta
    if mu <= 0.0:
        return normal * nx, normal * ny, normal * nz, pen, delta
    fx, fy, fz = _with_friction(normal, params, ux, uy, uz, vn)
    return fx, fy, fz, pen, delta
