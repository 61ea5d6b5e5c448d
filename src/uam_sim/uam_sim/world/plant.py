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

Contact: a plane with a compliant (or rigid) tool tip, Coulomb friction
(``uam_sim.world.contact``, whose module doc gives the model and its defaults).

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
from dataclasses import dataclass
import math
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import NDArray
from uam_common.errors import ConfigError
from uam_common.geometry import (GRAVITY_MPS2, is_rotation, quat_normalize,
                                 quat_normalize_floats, quat_to_rot, rot_to_quat)
from uam_common.settings import same_as, setting, validate
from uam_common.vehicle import VehicleSettings

from .attitude_loop import attitude_error, clamp_attitude_tilt
from .contact import compliant_contact, rigid_contact
from .disturbances import Disturbance


Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]

_V_EPS_MPS = 0.005
_NOISE_BLOCK = 256
SENSOR_AXES = ('xyz', 'normal')
_HISTORY = 128                  # attitude samples kept for attitude_at (0.256 s at 500 Hz)


class PlantConfigError(ConfigError):
    """A plant setting is invalid; the message names the field, the value and the range."""


def rotation_setting(name: str, value) -> Tuple[Tuple[float, ...], ...]:
    """Return the 3x3 rotation ``value`` as rows of floats (a ``kind='other'`` setting).

    Raises:
        PlantConfigError: naming ``name`` unless it is a rotation (orthonormal, det +1).
    """
    try:
        m = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PlantConfigError(f'{name} must be a 3x3 rotation matrix') from None
    if not is_rotation(m, tol=1e-6):
        raise PlantConfigError(f'{name} = {np.asarray(value).tolist()!r} is not a 3x3 rotation '
                               '(orthonormal, det +1, tolerance 1e-6)')
    return tuple(tuple(float(x) for x in row) for row in m)


_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True)
class SurfaceConfig:
    """The inspected plane and its contact model (``uam_sim.world.contact``)."""

    point_w: Tuple[float, float, float] = setting((0.0, 0.0, 0.0), lo=-1e3, hi=1e3, unit='m',
                                                  doc='a point of the plane in W')
    normal_w: Tuple[float, float, float] = setting(
        (0.0, 0.0, 1.0), lo=-1e6, hi=1e6, doc='outward normal in W (normalised here; not zero)')
    stiffness_n_per_m: float = setting(2000.0, lo=1.0, hi=1e6, unit='N/m',
                                       doc='normal spring constant')
    damping_ns_per_m: float = setting(80.0, lo=0.0, hi=1e5, unit='N s/m', doc='normal damping')
    friction_mu: float = setting(0.1, lo=0.0, hi=2.0, doc='Coulomb friction coefficient')
    friction_v_eps_mps: float = setting(_V_EPS_MPS, lo=1e-5, hi=1.0, unit='m/s',
                                        doc='regularisation speed of the friction')

    def __post_init__(self) -> None:
        validate(self, PlantConfigError)
        n = np.asarray(self.normal_w)
        if np.linalg.norm(n) < 1e-9:
            raise PlantConfigError(f'normal_w = {self.normal_w!r} must not be zero')
        object.__setattr__(self, 'normal_w', tuple(float(x) for x in n / np.linalg.norm(n)))


@dataclass(frozen=True)
class PlantConfig:
    """Physical parameters of the UAM plant (each setting's doc; DESIGN §11).

    ``mass_kg`` is the vehicle-wide mass (``uam_common.vehicle``); ``max_thrust_n`` must
    exceed its weight. ``R_c`` and ``sensor_R_b`` are 3x3 rotations.
    """

    mass_kg: float = same_as(VehicleSettings, 'mass_kg')
    attitude_tau_s: float = setting(0.08, lo=0.05, hi=2.0, unit='s',
                                    doc='time constant of the attitude inner loop')
    max_thrust_n: float = setting(40.0, lo=1e-6, hi=1e4, unit='N',
                                  doc='thrust limit (must exceed the weight)')
    max_tilt_rad: float = setting(0.6, lo=0.01, hi=1.5, unit='rad',
                                  doc='largest tilt of the body z axis from world up')
    physics_rate_hz: float = setting(500.0, lo=500.0, hi=1e5, unit='Hz',
                                     doc='fixed integration rate')
    tool_offset_b: Tuple[float, float, float] = setting(
        (0.0, 0.0, -0.35), lo=-5.0, hi=5.0, unit='m',
        doc='arm tip in B relative to the body origin')
    camera_offset_b: Tuple[float, float, float] = setting(
        (0.0, 0.0, 0.0), lo=-5.0, hi=5.0, unit='m', doc='camera optical centre in B')
    R_c: Tuple[Tuple[float, ...], ...] = setting(_IDENTITY, kind='other',
                                                 doc='camera optical frame in B (rotation)')
    sensor_R_b: Tuple[Tuple[float, ...], ...] = setting(
        _IDENTITY, kind='other', doc='force-sensor frame S in B (rotation), identity = FLU')
    sensor_noise_n: float = setting(0.05, lo=0.05, hi=10.0, unit='N',
                                    doc='force-sensor noise standard deviation per axis')
    sensor_bias_n: Tuple[float, float, float] = setting(
        (0.02, 0.02, 0.02), lo=-10.0, hi=10.0, unit='N', doc='sensor bias in S at the start')
    sensor_bias_drift_n_per_sqrt_s: float = setting(0.0, lo=0.0, hi=1.0, unit='N/sqrt(s)',
                                                    doc='random walk of the bias per axis')
    sensor_saturation_n: float = setting(1e4, lo=0.1, hi=1e4, unit='N',
                                         doc="the sensor's range per axis")
    sensor_axes: str = setting('xyz', choices=SENSOR_AXES,
                               doc='xyz (three-axis) | normal (one axis along the tool)')
    thrust_lag_s: float = setting(0.0, lo=0.0, hi=1.0, unit='s',
                                  doc='time constant of the thrust (rotor spin-up); 0 = none')
    rotor_drag_nspm: float = setting(0.0, lo=0.0, hi=10.0, unit='N s/m',
                                     doc='linear rotor drag coefficient')
    surface: SurfaceConfig = setting(SurfaceConfig(), kind='other', doc='the inspected plane')
    tool_stiffness_n_per_m: float = setting(
        0.0, lo=0.0, hi=1e6, unit='N/m',
        doc="the arm's normal compliance in series with the surface; 0 = a rigid arm")
    tool_damping_ns_per_m: float = setting(0.0, lo=0.0, hi=1e4, unit='N s/m',
                                           doc="the arm's normal damping")

    def __post_init__(self) -> None:
        validate(self, PlantConfigError)
        weight = self.mass_kg * GRAVITY_MPS2
        if self.max_thrust_n <= weight:
            raise PlantConfigError(f'max_thrust_n = {self.max_thrust_n!r} must exceed the weight '
                                   f'{weight:.3f} N')
        object.__setattr__(self, 'R_c', rotation_setting('R_c', self.R_c))
        object.__setattr__(self, 'sensor_R_b', rotation_setting('sensor_R_b', self.sensor_R_b))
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
        p0 = np.asarray(p0_w, dtype=float)
        if p0.shape != (3,) or not np.all(np.isfinite(p0)) or np.any(np.abs(p0) > 1e4):
            raise PlantConfigError(f'p0_w = {p0_w!r} must be 3 finite numbers within '
                                   '[-10000.0, 10000.0]')
        self._p = p0.copy()
        self._q = rot_to_quat(np.asarray(rotation_setting('R0', R0)))
        self._v = np.zeros(3)
        self._omega = np.zeros(3)
        self._t = 0.0
        self._step_index = 0
        self._dt = 1.0 / config.physics_rate_hz
        self._mass_kg = config.mass_kg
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
        self._thrust_cmd = self._mass_kg * GRAVITY_MPS2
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
            self._dt / self._mass_kg)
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
            fx, fy, fz, self._penetration, self._delta = compliant_contact(
                self._contact_params, self._tool, self._delta, *(float(x) for x in p),
                *(float(x) for x in v), tuple(float(x) for x in np.asarray(R).ravel()),
                *(float(x) for x in omega_b))
            return np.array([fx, fy, fz])
        fx, fy, fz, self._penetration = rigid_contact(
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
        m = self._mass_kg
        g = GRAVITY_MPS2
        thrust_cmd = self._thrust_cmd
        thrust = self._thrust
        thrust_frac = self._thrust_frac
        drag = self._drag
        history = self._history
        at = self._disturbance_at
        contact = rigid_contact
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
            # as attitude_loop.attitude_step, in closed form (cos and sin per substep, no log).
            cw, cx, cy, cz = q_cmd
            ew, ex, ey, ez = attitude_error(q, q_cmd)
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
                fx, fy, fz, pen, delta = compliant_contact(cp, tool, delta, px, py, pz, vx,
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
