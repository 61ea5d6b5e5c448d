"""Rigid-body plant of the aerial manipulator, surface contact and force sensor (DESIGN §11).

Pure numpy, no ROS. Frames: world W is ENU (z up), body B is FLU, the camera frame is an
optical frame (z forward, x right, y down). Rotation matrices map child into parent
(``v_w = R v_b``); quaternions are ``(w, x, y, z)``.

Translational dynamics, the paper's (1)-(2)::

    m p_ddot = f_t R e3 - m g e3 + f_e + d - k_drag (I - b3 b3^T) v

with ``f_t`` the thrust magnitude (clamped to ``[0, max_thrust_n]``; with ``thrust_lag_s``
a first-order lag of the commanded thrust, the rotors' spin-up), ``R`` the body attitude,
``f_e`` the contact force on the UAM and ``d`` the disturbance, both in W. The last term is
linear rotor drag (``rotor_drag_nspm``): the rotors resist the velocity in their own plane
(``b3 = R e3``).

Attitude: an inner loop with first-order lag. The commanded attitude (tilt clamped to
``max_tilt_rad`` keeping its heading) is tracked in the rotation-vector sense,
``omega_b = log(R^T R_cmd) / tau``; the update is the exact solution over a substep for a
constant command, so the loop is stable at any step. Torques from the contact are assumed
rejected by the autopilot's attitude loop (not modelled).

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

Force sensor: the reading is the force the TOOL APPLIES TO THE SURFACE, ``-f_e``, expressed
in the sensor frame S, ``h_s = R_s^T R^T (-f_e) + bias + noise``, where ``R_s`` (sensor in
B, ``sensor_R_b``) is a fixed mounting rotation, identity by default (S = B, FLU). The
noise is Gaussian with ``sensor_noise_n`` per axis, drawn once per ``advance`` call (the
sensor's sample), seeded. The bias drifts as a random walk (``sensor_bias_drift_n_per_sqrt_s``
per axis), and each axis saturates at ``sensor_saturation_n``. ``sensor_axes``: ``xyz``
measures all three axes; ``normal`` is a single-axis load cell along the tool (the unit
vector of ``tool_offset_b``): it reports only the component along that axis, so the
tangential friction is not measured. ``contact_force_w(noisy=True)`` maps that reading back
to the force on the UAM in W with the true attitude (a test view; the graph uses the
autopilot's estimate).

Integration: semi-implicit (symplectic) Euler at ``physics_rate_hz`` (>= 500 Hz).
"""

from collections import deque
from dataclasses import dataclass, field
import math
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import NDArray
from uam_common.geometry import (E3, GRAVITY_MPS2, is_rotation, quat_normalize,
                                 quat_normalize_floats, quat_to_rot, rot_to_quat)

from .disturbances import Disturbance


Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]

_V_EPS_MPS = 0.005
_NOISE_BLOCK = 256
SENSOR_AXES = ('xyz', 'normal')
_HISTORY = 128                  # attitude samples kept for attitude_at (0.256 s at 500 Hz)


class PlantConfigError(ValueError):
    """A plant setting is invalid; the message names the field, the value and the range."""


def _num(name: str, value: float, lo: float, hi: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise PlantConfigError(f'{name} = {value!r} is not a number') from None
    if not math.isfinite(v) or not lo <= v <= hi:
        raise PlantConfigError(f'{name} = {value!r} is outside the allowed range [{lo}, {hi}]')
    return v


def _vec3(name: str, value, bound: float) -> Tuple[float, float, float]:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PlantConfigError(f'{name} = {value!r} must be 3 numbers') from None
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(np.abs(a) > bound):
        raise PlantConfigError(
            f'{name} = {value!r} must be 3 finite numbers within [-{bound}, {bound}]')
    return tuple(float(x) for x in a)


def _rot(name: str, value) -> Tuple[Tuple[float, ...], ...]:
    try:
        m = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PlantConfigError(f'{name} must be a 3x3 rotation matrix') from None
    if not is_rotation(m, tol=1e-6):
        raise PlantConfigError(f'{name} = {np.asarray(value).tolist()!r} is not a 3x3 rotation '
                               '(orthonormal, det +1, tolerance 1e-6)')
    return tuple(tuple(float(x) for x in row) for row in m)


@dataclass(frozen=True)
class SurfaceConfig:
    """The inspected plane and its contact model.

    Attributes:
        point_w: a point of the plane in W, m, each within [-1e3, 1e3].
        normal_w: outward normal in W (normalised here; not zero).
        stiffness_n_per_m: normal spring constant, N/m, [1, 1e6].
        damping_ns_per_m: normal damping, N s/m, [0, 1e5].
        friction_mu: Coulomb friction coefficient, [0, 2].
        friction_v_eps_mps: regularisation speed of the friction, m/s, [1e-5, 1].
    """

    point_w: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    normal_w: Tuple[float, float, float] = (0.0, 0.0, 1.0)
    stiffness_n_per_m: float = 2000.0
    damping_ns_per_m: float = 80.0
    friction_mu: float = 0.1
    friction_v_eps_mps: float = _V_EPS_MPS

    def __post_init__(self) -> None:
        object.__setattr__(self, 'point_w', _vec3('point_w', self.point_w, 1e3))
        n = np.asarray(_vec3('normal_w', self.normal_w, 1e6))
        if np.linalg.norm(n) < 1e-9:
            raise PlantConfigError(f'normal_w = {self.normal_w!r} must not be zero')
        object.__setattr__(self, 'normal_w', tuple(float(x) for x in n / np.linalg.norm(n)))
        _num('stiffness_n_per_m', self.stiffness_n_per_m, 1.0, 1e6)
        _num('damping_ns_per_m', self.damping_ns_per_m, 0.0, 1e5)
        _num('friction_mu', self.friction_mu, 0.0, 2.0)
        _num('friction_v_eps_mps', self.friction_v_eps_mps, 1e-5, 1.0)


@dataclass(frozen=True)
class PlantConfig:
    """Physical parameters of the UAM plant.

    Attributes:
        mass_kg: total mass, kg, [0.05, 100].
        attitude_tau_s: time constant of the attitude inner loop, s, [0.05, 2] (DESIGN §11).
        max_thrust_n: thrust limit, N, (0, 1e4]; must exceed the weight.
        max_tilt_rad: largest tilt of the body z axis from world up, rad, [0.01, 1.5].
        physics_rate_hz: fixed integration rate, Hz, [500, 1e5].
        tool_offset_b: arm tip in B relative to the body origin, m, each within [-5, 5].
        camera_offset_b: camera optical centre in B, m, each within [-5, 5].
        R_c: camera optical frame in B (3x3 rotation).
        sensor_R_b: force-sensor frame S in B (3x3 rotation), identity = FLU.
        sensor_noise_n: force-sensor noise standard deviation per axis, N, [0.05, 10].
        sensor_bias_n: sensor bias in S at the start, N, each within [-10, 10].
        sensor_bias_drift_n_per_sqrt_s: random walk of the bias per axis, N/sqrt(s), [0, 1].
        sensor_saturation_n: the sensor's range per axis, N, [0.1, 1e4].
        sensor_axes: ``xyz`` (three-axis) or ``normal`` (one axis along the tool).
        tool_stiffness_n_per_m: the arm's normal compliance in series with the surface,
            N/m, [0, 1e6]; 0 = a rigid arm (module doc).
        tool_damping_ns_per_m: the arm's normal damping, N s/m, [0, 1e4].
        thrust_lag_s: time constant of the thrust (rotor spin-up), s, [0, 1]; 0 = none.
        rotor_drag_nspm: linear rotor drag coefficient, N s/m, [0, 10].
        surface: the inspected plane.
    """

    mass_kg: float = 1.5
    attitude_tau_s: float = 0.08
    max_thrust_n: float = 40.0
    max_tilt_rad: float = 0.6
    physics_rate_hz: float = 500.0
    tool_offset_b: Tuple[float, float, float] = (0.0, 0.0, -0.35)
    camera_offset_b: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    R_c: Tuple[Tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    sensor_R_b: Tuple[Tuple[float, ...], ...] = (
        (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    sensor_noise_n: float = 0.05
    sensor_bias_n: Tuple[float, float, float] = (0.02, 0.02, 0.02)
    sensor_bias_drift_n_per_sqrt_s: float = 0.0
    sensor_saturation_n: float = 1e4
    sensor_axes: str = 'xyz'
    thrust_lag_s: float = 0.0
    rotor_drag_nspm: float = 0.0
    surface: SurfaceConfig = field(default_factory=SurfaceConfig)
    tool_stiffness_n_per_m: float = 0.0
    tool_damping_ns_per_m: float = 0.0

    def __post_init__(self) -> None:
        m = _num('mass_kg', self.mass_kg, 0.05, 100.0)
        _num('attitude_tau_s', self.attitude_tau_s, 0.05, 2.0)
        f = _num('max_thrust_n', self.max_thrust_n, 1e-6, 1e4)
        if f <= m * GRAVITY_MPS2:
            raise PlantConfigError(f'max_thrust_n = {self.max_thrust_n!r} must exceed the weight '
                                   f'{m * GRAVITY_MPS2:.3f} N')
        _num('max_tilt_rad', self.max_tilt_rad, 0.01, 1.5)
        _num('physics_rate_hz', self.physics_rate_hz, 500.0, 1e5)
        object.__setattr__(self, 'tool_offset_b', _vec3('tool_offset_b', self.tool_offset_b, 5.0))
        object.__setattr__(self, 'camera_offset_b',
                           _vec3('camera_offset_b', self.camera_offset_b, 5.0))
        object.__setattr__(self, 'R_c', _rot('R_c', self.R_c))
        object.__setattr__(self, 'sensor_R_b', _rot('sensor_R_b', self.sensor_R_b))
        _num('sensor_noise_n', self.sensor_noise_n, 0.05, 10.0)
        object.__setattr__(self, 'sensor_bias_n',
                           _vec3('sensor_bias_n', self.sensor_bias_n, 10.0))
        _num('sensor_bias_drift_n_per_sqrt_s', self.sensor_bias_drift_n_per_sqrt_s, 0.0, 1.0)
        _num('sensor_saturation_n', self.sensor_saturation_n, 0.1, 1e4)
        if self.sensor_axes not in SENSOR_AXES:
            raise PlantConfigError(f'sensor_axes = {self.sensor_axes!r} must be one of '
                                   f'{SENSOR_AXES}')
        _num('thrust_lag_s', self.thrust_lag_s, 0.0, 1.0)
        _num('rotor_drag_nspm', self.rotor_drag_nspm, 0.0, 10.0)
        _num('tool_stiffness_n_per_m', self.tool_stiffness_n_per_m, 0.0, 1e6)
        _num('tool_damping_ns_per_m', self.tool_damping_ns_per_m, 0.0, 1e4)
        if not isinstance(self.surface, SurfaceConfig):
            raise PlantConfigError(f'surface = {self.surface!r} must be a SurfaceConfig')


@dataclass
class PlantState:
    """Snapshot of the plant (copies; mutating it does not change the plant).

    Attributes:
        t_s: simulated time, s.
        p_w: body origin in W, m.
        v_w: body velocity in W, m/s.
        R: body attitude in W (3x3).
        omega_b: body angular rate in B, rad/s.
        f_e_w: true contact force on the UAM in W, N.
        in_contact: True when the tip penetrates the surface.
        penetration_m: tip penetration depth, m (>= 0).
        thrust_n: applied (clamped) thrust magnitude, N.
    """

    t_s: float
    p_w: Vec3
    v_w: Vec3
    R: Mat3
    omega_b: Vec3
    f_e_w: Vec3
    in_contact: bool
    penetration_m: float
    thrust_n: float

    @property
    def q_wxyz(self) -> np.ndarray:
        """Return the body attitude as a ``(w, x, y, z)`` quaternion."""
        return rot_to_quat(self.R)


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


def _disturbance_xyz(disturbance) -> Optional[Callable[[Sequence[float]], List[tuple]]]:
    """Return ``times -> [(dx, dy, dz), ...]`` for a disturbance model (None for none).

    Uses the model's ``at_xyz_many`` when it has one, else wraps its ``at``.
    """
    if disturbance is None:
        return None
    fast = getattr(disturbance, 'at_xyz_many', None)
    if fast is not None:
        return fast

    def at_xyz(t_s: float) -> Tuple[float, float, float]:
        dx, dy, dz = (float(x) for x in np.asarray(disturbance.at(t_s), dtype=float))
        return dx, dy, dz

    return lambda times_s: [at_xyz(t) for t in times_s]


def _contact(params: tuple, px: float, py: float, pz: float, vx: float, vy: float,
             vz: float, R9: tuple, wx: float, wy: float,
             wz: float) -> Tuple[float, float, float, float]:
    """Return ``(fx, fy, fz, penetration)``: the contact force on the UAM in W, N, and m.

    ``params`` is ``(n, p_surf, tool_b, k, c, mu, v_eps, dt / m)`` with 3-tuples of floats;
    ``R9`` the body attitude row-major. Plain float arithmetic (see the module doc).
    """
    (nx, ny, nz), (sx, sy, sz), (bx, by, bz), k, c, mu, v_eps0, dt_m = params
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
    fx, fy, fz = normal * nx, normal * ny, normal * nz
    if mu > 0.0:
        ex, ey, ez = ux - vn * nx, uy - vn * ny, uz - vn * nz
        speed = math.sqrt(ex * ex + ey * ey + ez * ez)
        if speed > 1e-12:
            fric = mu * normal
            v_eps = max(v_eps0, fric * dt_m)
            a = fric * math.tanh(speed / v_eps) / speed
            fx, fy, fz = fx - a * ex, fy - a * ey, fz - a * ez
    return fx, fy, fz, pen


def _contact_compliant(params: tuple, tool: tuple, delta: float, px: float, py: float,
                       pz: float, vx: float, vy: float, vz: float, R9: tuple, wx: float,
                       wy: float, wz: float) -> Tuple[float, float, float, float, float]:
    """Return ``(fx, fy, fz, penetration, delta)`` with the compliant tool (module doc).

    ``tool`` is ``(k_t, c_t, dt)``; ``delta`` the tool's compression before the substep, m.
    The contact force is on the UAM in W, N; the penetration is the tip's, m.
    """
    (nx, ny, nz), (sx, sy, sz), (bx, by, bz), k, c, mu, v_eps0, dt_m = params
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
    fx, fy, fz = normal * nx, normal * ny, normal * nz
    if mu > 0.0:
        ex, ey, ez = ux - vn * nx, uy - vn * ny, uz - vn * nz
        speed = math.sqrt(ex * ex + ey * ey + ez * ez)
        if speed > 1e-12:
            fric = mu * normal
            v_eps = max(v_eps0, fric * dt_m)
            a = fric * math.tanh(speed / v_eps) / speed
            fx, fy, fz = fx - a * ex, fy - a * ey, fz - a * ez
    return fx, fy, fz, pen, delta


def _attitude_step(q: tuple, q_cmd: tuple, frac: float, tau_s: float) -> Optional[tuple]:
    """Advance the attitude one substep: ``(q, R9, wx, wy, wz)``, or None once converged.

    Moves ``q`` a fraction ``frac = 1 - exp(-dt / tau)`` of the rotation-vector error
    ``log(conj(q) q_cmd)`` towards ``q_cmd``; ``omega_b = log(...) / tau``. ``R9`` is the new
    attitude matrix, row-major. Plain float arithmetic (see the module doc).
    """
    qw, qx, qy, qz = q
    cw, cx, cy, cz = q_cmd
    # e = conj(q) * q_cmd
    ew = qw * cw + qx * cx + qy * cy + qz * cz
    ex = qw * cx - qx * cw - qy * cz + qz * cy
    ey = qw * cy + qx * cz - qy * cw - qz * cx
    ez = qw * cz - qx * cy + qy * cx - qz * cw
    if ew < 0.0:
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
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


class Plant:
    """The simulated UAM: integrate with :meth:`advance`, command with :meth:`command`.

    Args:
        config: physical parameters.
        p0_w: initial body position in W, m, shape (3,).
        R0: initial body attitude in W, 3x3 rotation.
        seed: seed of the force-sensor noise.
        disturbance: external force model; ``None`` means no disturbance.

    Raises:
        PlantConfigError: for a bad initial state.
    """

    def __init__(self, config: PlantConfig, p0_w: np.ndarray, R0: np.ndarray,
                 seed: int = 0, disturbance: Optional[Disturbance] = None) -> None:
        if not isinstance(config, PlantConfig):
            raise PlantConfigError(f'config = {config!r} must be a PlantConfig')
        self.config = config
        self._p = np.asarray(_vec3('p0_w', p0_w, 1e4), dtype=float)
        self._q = rot_to_quat(np.asarray(_rot('R0', R0)))
        self._v = np.zeros(3)
        self._omega = np.zeros(3)
        self._t = 0.0
        self._step_index = 0
        self._dt = 1.0 / config.physics_rate_hz
        self._m = config.mass_kg
        self._tool_b = np.asarray(config.tool_offset_b)
        self._cam_b = np.asarray(config.camera_offset_b)
        self._R_c = np.asarray(config.R_c)
        self._R_s = np.asarray(config.sensor_R_b)
        self._bias = np.asarray(config.sensor_bias_n, dtype=float)
        self._pose_w: Optional[Tuple[Vec3, Mat3]] = None
        s = config.surface
        self._n = np.asarray(s.normal_w)
        self._p_surf = np.asarray(s.point_w)
        self._disturbance = disturbance
        self._rng = np.random.default_rng(np.random.SeedSequence(int(seed)))
        self._thrust_cmd = self._m * GRAVITY_MPS2
        self._thrust = self._thrust_cmd         # applied (lagged) thrust
        self._thrust_frac = (1.0 if config.thrust_lag_s <= 0.0
                             else 1.0 - math.exp(-self._dt / config.thrust_lag_s))
        self._drag = float(config.rotor_drag_nspm)
        tool_s = self._R_s.T @ self._tool_b
        self._axis_s = tool_s / max(float(np.linalg.norm(tool_s)), 1e-12)
        self._drift_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 5]))
        self._history: deque = deque(maxlen=_HISTORY)
        self._q_cmd = self._q.copy()
        self._att_active = False
        self.thrust_clamped = False
        self.tilt_clamped = False
        self._disturbance_at = _disturbance_xyz(disturbance)
        self._d_xyz = (0.0, 0.0, 0.0) if disturbance is None else self._disturbance_at((0.0,))[0]
        self._d = np.array(self._d_xyz)
        self._penetration = 0.0
        self._R = quat_to_rot(self._q)
        self._att_frac = 1.0 - math.exp(-self._dt / config.attitude_tau_s)
        self._contact_params = (
            tuple(float(x) for x in s.normal_w), tuple(float(x) for x in s.point_w),
            tuple(float(x) for x in config.tool_offset_b), float(s.stiffness_n_per_m),
            float(s.damping_ns_per_m), float(s.friction_mu), float(s.friction_v_eps_mps),
            self._dt / self._m)
        self._tool = (float(config.tool_stiffness_n_per_m), float(config.tool_damping_ns_per_m),
                      self._dt)
        self._delta = 0.0                       # the compliant tool's compression, m
        self._f_e = self._contact_force(self._p, self._v, self._R, self._omega)
        self._noise_block = np.empty((0, 3))
        self._noise_next = 0
        self._noise = self._next_noise()
        self._history.append((0.0, tuple(self._q.tolist())))

    # ----------------------------------------------------------------------------- inputs
    def command(self, thrust_n: float, attitude_q: np.ndarray) -> None:
        """Set the thrust magnitude (N) and desired body attitude ``(w, x, y, z)`` in W.

        The thrust is clamped to ``[0, max_thrust_n]`` and the tilt to ``max_tilt_rad``
        (``thrust_clamped`` / ``tilt_clamped`` tell). Non-finite inputs raise ValueError
        and leave the previous command in place.
        """
        t = float(thrust_n)
        if not math.isfinite(t):
            raise ValueError(f'thrust_n = {thrust_n!r} must be finite')
        wxyz = quat_normalize_floats(*np.asarray(attitude_q, dtype=float).reshape(4).tolist())
        q = np.array(wxyz)
        self.thrust_clamped = not 0.0 <= t <= self.config.max_thrust_n
        self._thrust_cmd = min(max(t, 0.0), self.config.max_thrust_n)
        if self.config.thrust_lag_s <= 0.0:
            self._thrust = self._thrust_cmd         # no lag: applied at once
        # The tilt needs only R[2, 2] (as quat_to_rot computes it); build R when clamping.
        _, x, y, _ = quat_normalize_floats(*wxyz)
        r22 = 1 - 2 * (x * x + y * y)
        if math.acos(max(-1.0, min(1.0, r22))) <= self.config.max_tilt_rad:
            self.tilt_clamped = False
            self._q_cmd = q
        else:
            R_cmd, self.tilt_clamped = clamp_attitude_tilt(quat_to_rot(q),
                                                           self.config.max_tilt_rad)
            self._q_cmd = rot_to_quat(R_cmd) if self.tilt_clamped else q
        self._att_active = True

    # ------------------------------------------------------------------------ integration
    def _contact_force(self, p: Vec3, v: Vec3, R: Mat3, omega_b: Vec3) -> Vec3:
        """Return the contact force on the UAM in W for a state; sets ``_penetration``."""
        if self._tool[0] > 0.0:
            fx, fy, fz, self._penetration, self._delta = _contact_compliant(
                self._contact_params, self._tool, self._delta, *(float(x) for x in p),
                *(float(x) for x in v), tuple(float(x) for x in np.asarray(R).ravel()),
                *(float(x) for x in omega_b))
            return np.array([fx, fy, fz])
        fx, fy, fz, self._penetration = _contact(
            self._contact_params, *(float(x) for x in p), *(float(x) for x in v),
            tuple(float(x) for x in np.asarray(R).ravel()), *(float(x) for x in omega_b))
        return np.array([fx, fy, fz])

    def _integrate(self, n: int) -> None:
        """Run ``n`` semi-implicit Euler substeps on plain floats (numpy is slow on 3-vectors).

        Per substep, with ``f_e`` the contact force at the step start and ``d`` the
        disturbance at the step start: the thrust's first-order lag, ``v += dt ((f_t R e3 +
        f_e + d + f_drag) / m - g e3)``, ``p += dt v``; then the attitude loop's exact
        first-order step; then the contact force at the new state. The attitude of every
        substep is kept for :meth:`attitude_at`.
        """
        dt = self._dt
        m = self._m
        g = GRAVITY_MPS2
        thrust_cmd = self._thrust_cmd
        thrust = self._thrust
        thrust_frac = self._thrust_frac
        drag = self._drag
        history = self._history
        at = self._disturbance_at
        contact = _contact
        cp = self._contact_params
        (nx, ny, nz), (sx, sy, sz) = cp[0], cp[1]
        reach = math.sqrt(sum(b * b for b in cp[2])) + 0.01
        tau = self.config.attitude_tau_s
        frac = self._att_frac
        px, py, pz = self._p.tolist()
        vx, vy, vz = self._v.tolist()
        fx, fy, fz = self._f_e.tolist()
        wx, wy, wz = self._omega.tolist()
        q = tuple(self._q.tolist())
        q_cmd = tuple(self._q_cmd.tolist())
        R9 = tuple(self._R.ravel().tolist())
        active = self._att_active
        if active:
            # The command is constant over this advance, so the rotation-vector error keeps
            # its axis u and shrinks by (1 - frac) per substep: e_k = exp(theta_k u / 2) with
            # theta_k = (1 - frac)^k theta_0, and q_k = q_cmd conj(e_k) - the same recursion
            # as _attitude_step, in closed form (cos and sin per substep, no log).
            qw, qx, qy, qz = q
            cw, cx, cy, cz = q_cmd
            ew = qw * cw + qx * cx + qy * cy + qz * cz
            ex = qw * cx - qx * cw - qy * cz + qz * cy
            ey = qw * cy + qx * cz - qy * cw - qz * cx
            ez = qw * cz - qx * cy + qy * cx - qz * cw
            if ew < 0.0:
                ew, ex, ey, ez = -ew, -ex, -ey, -ez
            sv = math.sqrt(ex * ex + ey * ey + ez * ez)
            if sv < 1e-12:
                active = False
                wx = wy = wz = 0.0
            else:
                theta = 2.0 * math.atan2(sv, ew)
                ux, uy, uz = ex / sv, ey / sv, ez / sv
                keep = 1.0 - frac
        pen = self._penetration
        tool = self._tool
        compliant = tool[0] > 0.0
        delta = self._delta
        d = self._d_xyz
        index = self._step_index
        times = [(index + i) * dt for i in range(n)]
        for d in [(0.0, 0.0, 0.0)] * n if at is None else at(times):
            thrust += thrust_frac * (thrust_cmd - thrust)
            if drag > 0.0:
                b3x, b3y, b3z = R9[2], R9[5], R9[8]
                vb = vx * b3x + vy * b3y + vz * b3z
                dgx = -drag * (vx - vb * b3x)
                dgy = -drag * (vy - vb * b3y)
                dgz = -drag * (vz - vb * b3z)
            else:
                dgx = dgy = dgz = 0.0
            ax = (thrust * R9[2] + fx + d[0] + dgx) / m
            ay = (thrust * R9[5] + fy + d[1] + dgy) / m
            az = (thrust * R9[8] + fz + d[2] + dgz) / m - g
            vx = vx + dt * ax
            vy = vy + dt * ay
            vz = vz + dt * az
            px = px + dt * vx
            py = py + dt * vy
            pz = pz + dt * vz
            # Attitude inner loop: exact first-order decay of the rotation-vector error.
            if active:
                if math.sin(0.5 * theta) < 1e-12:
                    wx = wy = wz = 0.0
                    active = False
                else:
                    k = theta / tau                     # omega_b = error before the step / tau
                    wx, wy, wz = k * ux, k * uy, k * uz
                    theta *= keep
                    half = 0.5 * theta
                    dw, sh = math.cos(half), -math.sin(half)
                    dx, dy, dz = sh * ux, sh * uy, sh * uz
                    w = cw * dw - cx * dx - cy * dy - cz * dz
                    x = cw * dx + cx * dw + cy * dz - cz * dy
                    y = cw * dy - cx * dz + cy * dw + cz * dx
                    z = cw * dz + cx * dy - cy * dx + cz * dw
                    q = (w, x, y, z)
                    R9 = (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                          2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                          2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
            index += 1
            history.append((index * dt, q))
            # The tip is within |tool_offset_b| of the body origin: farther from the plane
            # than that (plus a margin), there is no contact to compute.
            if nx * (px - sx) + ny * (py - sy) + nz * (pz - sz) > reach:
                fx = fy = fz = pen = delta = 0.0
            elif compliant:
                fx, fy, fz, pen, delta = _contact_compliant(cp, tool, delta, px, py, pz, vx,
                                                            vy, vz, R9, wx, wy, wz)
            else:
                fx, fy, fz, pen = contact(cp, px, py, pz, vx, vy, vz, R9, wx, wy, wz)
        self._step_index = index
        self._thrust = thrust
        self._t = index * dt
        self._p = np.array([px, py, pz])
        self._v = np.array([vx, vy, vz])
        self._f_e = np.array([fx, fy, fz])
        self._omega = np.array([wx, wy, wz])
        self._q = np.array(q)
        self._R = np.array(R9).reshape(3, 3)
        self._att_active = active
        self._penetration = pen
        self._delta = delta
        self._d_xyz = d
        self._d = np.array(d)
        self._pose_w = None

    def advance(self, dt_s: float) -> int:
        """Integrate ``dt_s`` seconds in fixed physics substeps; return the substep count.

        The number of substeps is ``round(dt_s * physics_rate_hz)`` (a remainder below half a
        substep is carried by the absolute time: the plant's clock is ``k / physics_rate_hz``).
        A new force-sensor noise sample is drawn at the end.

        Raises:
            ValueError: for a negative or non-finite ``dt_s``.
        """
        dt = float(dt_s)
        if not math.isfinite(dt) or dt < 0.0:
            raise ValueError(f'dt_s = {dt_s!r} must be finite and >= 0')
        target = int(round((self._t + dt) * self.config.physics_rate_hz + 1e-9))
        n = max(0, target - self._step_index)
        if n > 0:
            self._integrate(n)
            drift = self.config.sensor_bias_drift_n_per_sqrt_s
            if drift > 0.0:
                self._bias = self._bias + drift * math.sqrt(n * self._dt) * \
                    self._drift_rng.standard_normal(3)
        self._noise = self._next_noise()
        return n

    def _next_noise(self) -> Vec3:
        """Return the next force-sensor noise sample, N per axis (a read-only row).

        Drawn in blocks of ``_NOISE_BLOCK`` samples: the same sequence as three normal draws
        per sample, without a call of the generator per sample.
        """
        i = self._noise_next
        if i == len(self._noise_block):
            self._noise_block = (self._rng.standard_normal((_NOISE_BLOCK, 3))
                                 * self.config.sensor_noise_n)
            self._noise_block.flags.writeable = False
            i = 0
        self._noise_next = i + 1
        return self._noise_block[i]

    # ---------------------------------------------------------------------------- outputs
    @property
    def t_s(self) -> float:
        """Return the simulated time, s."""
        return self._t

    @property
    def state(self) -> PlantState:
        """Return a copy of the current state."""
        return PlantState(
            t_s=self._t, p_w=self._p.copy(), v_w=self._v.copy(), R=self._R.copy(),
            omega_b=self._omega.copy(), f_e_w=self._f_e.copy(),
            in_contact=self._penetration > 0.0, penetration_m=self._penetration,
            thrust_n=self._thrust)

    def attitude_matrix(self) -> Mat3:
        """Return the body attitude in W as a 3x3 rotation (a copy; cheaper than ``state``)."""
        return self._R.copy()

    def attitude_at(self, t_s: float) -> Mat3:
        """Return the body attitude at the past time ``t_s`` (nearest substep), 3x3.

        Substeps of the last ``_HISTORY`` are kept; earlier times give the oldest kept, later
        ones the current attitude.
        """
        hist = self._history
        if t_s >= hist[-1][0]:
            return self._R.copy()
        best = hist[0]
        for item in reversed(hist):
            if item[0] <= t_s + 0.5 * self._dt:
                best = item
                break
        return quat_to_rot(np.asarray(best[1]))

    def attitude_q(self) -> np.ndarray:
        """Return the body attitude ``(w, x, y, z)`` in W."""
        return quat_normalize(self._q)

    def camera_pose_w(self) -> Tuple[Vec3, Mat3]:
        """Return ``(p_cam_w, R_cam_w)``: the camera optical frame's origin and attitude in W."""
        if self._pose_w is None:
            R = self._R
            self._pose_w = (self._p + R @ self._cam_b, R @ self._R_c)
        p_cam, R_cam = self._pose_w
        return p_cam.copy(), R_cam.copy()

    def tool_tip_w(self) -> Vec3:
        """Return the arm tip position in W, m."""
        return self._p + self._R @ self._tool_b

    def force_sensor(self, noisy: bool = True) -> Vec3:
        """Return the sensor reading in S, N: the force the tool applies to the surface.

        ``h_s = R_s^T R^T (-f_e) + bias + noise``, projected on the tool axis for a ``normal``
        sensor and clipped at the saturation; ``noisy=False`` gives the noise- and bias-free
        three-axis truth.
        """
        R = self._R
        truth = self._R_s.T @ (R.T @ (-self._f_e))
        if not noisy:
            return truth
        reading = truth + self._bias + self._noise
        if self.config.sensor_axes == 'normal':
            reading = float(reading @ self._axis_s) * self._axis_s
        limit = self.config.sensor_saturation_n
        return np.clip(reading, -limit, limit)

    def contact_force_w(self, noisy: bool = False) -> Vec3:
        """Return the contact force on the UAM in W, ``f_e``, N.

        ``noisy=True`` returns what the sensor implies: ``-R R_s h_s`` with bias and noise.
        """
        if not noisy:
            return self._f_e.copy()
        R = self._R
        return -(R @ (self._R_s @ self.force_sensor(noisy=True)))

    def disturbance_w(self) -> Vec3:
        """Return the disturbance force applied during the last substep, N, in W."""
        return self._d.copy()
