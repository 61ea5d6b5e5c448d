"""What makes the simulated vehicle differ from the model the graph flies with (DESIGN §11).

Pure numpy, no ROS. The scenario's ``plant`` block and ``config/vehicle.yaml`` describe the
vehicle as its users believe it to be: the model. :class:`RealismConfig` (the scenario's
``realism`` block, on by default; ``--ideal-plant`` turns every term off) says how the real
one differs, and the sim node and the headless runner apply it through the same code:

- model error: the plant's mass is ``(1 + mass_error)`` times the model's; its thrust follows
  a quadratic curve in the normalised command ``u``, ``T(u) = (1 + hover_thrust_error) m_model
  g (u / u_hover)^2`` with ``u_hover`` the bridge's configured hover thrust, whatever model
  the bridge assumes (``config/mavlink_bridge.yaml``: quadratic); ``thrust_curve: model`` is
  exactly the bridge's model (the ideal plant); the thrust lags with ``thrust_lag_s`` (rotor
  spin-up); linear rotor drag ``rotor_drag_nspm`` (``uam_sim.world.plant``);
- attitude as an autopilot estimates it: ``R_est(t) = R_bias R(t - attitude_delay_s) R_noise``,
  a roll/pitch bias of ``attitude_bias_deg`` about a horizontal axis drawn per seed, white
  noise of ``attitude_noise_deg`` per sample and axis. The autopilot flies its estimate to
  the setpoint, so the true attitude settles at ``R_bias^T R_cmd``: the bias tilts the
  thrust, a force the observer has to find;
- the camera: its stamps are ``camera_imu_offset_s`` later than the capture (the attitude the
  virtual camera is rotated with belongs to another instant), and its mounting differs from
  the configured ``R_c`` by ``camera_mount_error_deg`` about an axis drawn per seed;
- the force sensor: ``force_sensor_axes`` (``xyz`` or ``normal``, one axis along the tool),
  a random-walk bias drift and a saturation (``uam_sim.world.plant``).

Seeds: the bias and mounting axes come from ``SeedSequence([seed, 11])``, the attitude noise
from ``SeedSequence([seed, 12])``; the same seed gives the same vehicle in both paths.
"""

from dataclasses import dataclass, replace
import math
from typing import Optional, Tuple

import numpy as np
from numpy.typing import NDArray
from uam_common.errors import ConfigError
from uam_common.geometry import GRAVITY_MPS2, quat_to_rot, rot_to_quat
from uam_common.settings import setting, validate
from uam_common.thrust_model import ThrustModel

from .plant import Plant, PlantConfig, SENSOR_AXES

Mat3 = NDArray[np.float64]


class RealismError(ConfigError):
    """A realism setting is invalid; the message names the field and the allowed range."""


THRUST_CURVES = ('quadratic', 'linear', 'model')     # model: exactly the bridge's model


@dataclass(frozen=True)
class RealismConfig:
    """How the simulated vehicle differs from its model (module doc); defaults = DESIGN §11."""

    mass_error: float = setting(0.08, lo=-0.5, hi=1.0, doc='plant mass / model mass - 1')
    hover_thrust_error: float = setting(-0.05, lo=-0.5, hi=0.5,
                                        doc='thrust at the configured hover command / model '
                                            'weight - 1')
    thrust_curve: str = setting('quadratic', choices=THRUST_CURVES,
                                doc="the plant's thrust in the command: quadratic | linear | "
                                    "model (exactly the bridge's)")
    thrust_lag_s: float = setting(0.03, lo=0.0, hi=1.0, unit='s',
                                  doc='thrust time constant (rotor spin-up)')
    rotor_drag_nspm: float = setting(0.1, lo=0.0, hi=10.0, unit='N s/m',
                                     doc='linear rotor drag in the rotor plane')
    attitude_bias_deg: float = setting(0.5, lo=0.0, hi=10.0, unit='deg',
                                       doc="roll/pitch bias of the autopilot's estimate")
    attitude_noise_deg: float = setting(0.2, lo=0.0, hi=10.0, unit='deg',
                                        doc='white noise of the estimate per axis')
    attitude_delay_s: float = setting(0.005, lo=0.0, hi=0.1, unit='s',
                                      doc='how late the estimate is')
    camera_imu_offset_s: float = setting(0.003, lo=-0.1, hi=0.1, unit='s',
                                         doc='camera stamp minus the true capture time')
    camera_mount_error_deg: float = setting(0.5, lo=0.0, hi=10.0, unit='deg',
                                            doc='true camera mounting vs the configured R_c')
    force_sensor_axes: str = setting('xyz', choices=SENSOR_AXES,
                                     doc='xyz (three-axis) | normal (one axis along the tool)')
    force_bias_drift_n_per_sqrt_s: float = setting(0.005, lo=0.0, hi=1.0, unit='N/sqrt(s)',
                                                   doc='random walk of the sensor bias')
    force_saturation_n: float = setting(30.0, lo=0.1, hi=1e4, unit='N',
                                        doc='sensor range per axis')

    def __post_init__(self) -> None:
        validate(self, RealismError)

    @classmethod
    def ideal(cls, force_sensor_axes: str = 'xyz') -> 'RealismConfig':
        """Return the vehicle that is its model (``--ideal-plant``): every term off."""
        return cls(mass_error=0.0, hover_thrust_error=0.0, thrust_curve='model',
                   thrust_lag_s=0.0, rotor_drag_nspm=0.0, attitude_bias_deg=0.0,
                   attitude_noise_deg=0.0, attitude_delay_s=0.0, camera_imu_offset_s=0.0,
                   camera_mount_error_deg=0.0, force_sensor_axes=force_sensor_axes,
                   force_bias_drift_n_per_sqrt_s=0.0, force_saturation_n=1e4)

    @property
    def is_ideal(self) -> bool:
        """Return True when the vehicle is its model (the sensor kind aside)."""
        return replace(self, force_sensor_axes='xyz') == RealismConfig.ideal()

    def flown(self, ideal_plant: bool = False, sensor: Optional[str] = None) -> 'RealismConfig':
        """Return the terms a run flies (the scenario's, the sim node's parameters).

        All off with ``ideal_plant`` (the sensor kind kept); ``force_sensor_axes`` replaced by
        ``sensor`` unless it is None.
        """
        out = RealismConfig.ideal(self.force_sensor_axes) if ideal_plant else self
        return out if sensor is None else replace(out, force_sensor_axes=sensor)


def _axis_rotation(axis: np.ndarray, angle_rad: float) -> Mat3:
    """Return the rotation by ``angle_rad`` about the unit ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=float)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle_rad) * kx + (1.0 - math.cos(angle_rad)) * (kx @ kx)


def _small_rotation(rng: np.random.Generator, angle_deg: float, horizontal: bool) -> Mat3:
    """Return a rotation of ``angle_deg`` about a random (horizontal) unit axis."""
    if horizontal:
        phi = rng.uniform(0.0, 2.0 * math.pi)
        axis = np.array([math.cos(phi), math.sin(phi), 0.0])
    else:
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
    return _axis_rotation(axis, math.radians(angle_deg))


def _seeded_errors(realism: RealismConfig, seed: int) -> Tuple[Mat3, Mat3]:
    """Return ``(R_bias, R_mount)`` of the vehicle of ``seed``.

    The attitude-estimate bias and the camera mounting error, both drawn from
    ``SeedSequence([seed, 11])`` (module doc), here only, in this order.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 11]))
    r_bias = _small_rotation(rng, realism.attitude_bias_deg, horizontal=True)
    r_mount = _small_rotation(rng, realism.camera_mount_error_deg, horizontal=False)
    return r_bias, r_mount


def true_plant_config(model: PlantConfig, realism: RealismConfig, seed: int) -> PlantConfig:
    """Return the plant as it really is: the model with the realism terms applied."""
    r_c = np.asarray(model.R_c) @ _seeded_errors(realism, seed)[1]
    mass = model.mass_kg * (1.0 + realism.mass_error)
    return replace(model, mass_kg=mass, max_thrust_n=max(model.max_thrust_n, 1.5 * mass *
                                                         GRAVITY_MPS2),
                   R_c=tuple(map(tuple, r_c)), thrust_lag_s=realism.thrust_lag_s,
                   rotor_drag_nspm=realism.rotor_drag_nspm,
                   sensor_axes=realism.force_sensor_axes,
                   sensor_bias_drift_n_per_sqrt_s=realism.force_bias_drift_n_per_sqrt_s,
                   sensor_saturation_n=realism.force_saturation_n)


class Airframe:
    """The vehicle between the graph and the plant: thrust curve, attitude estimate, stamps.

    Args:
        realism: the realism terms.
        model_thrust: the bridge's newton <-> normalised model (model mass, configured hover
            thrust and curve).
        seed: the scenario run's seed (module doc).
    """

    def __init__(self, realism: RealismConfig, model_thrust: ThrustModel, seed: int) -> None:
        self.realism = realism
        self.model_thrust = model_thrust
        self.r_bias = _seeded_errors(realism, seed)[0]
        self._noise_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 12]))
        self._noise_rad = math.radians(realism.attitude_noise_deg)
        self._hover_n = (1.0 + realism.hover_thrust_error) * model_thrust.hover_thrust_n

    # ---------------------------------------------------------------- commands -> plant
    def thrust_from_normalized(self, u: float) -> float:
        """Return the thrust the vehicle really makes for the normalised command ``u``, N."""
        if self.realism.thrust_curve == 'model':
            return (1.0 + self.realism.hover_thrust_error) * self.model_thrust.to_newton(u)
        u = min(max(float(u), 0.0), 1.0) if math.isfinite(float(u)) else 0.0
        ratio = u / self.model_thrust.hover_thrust
        return self._hover_n * (ratio * ratio if self.realism.thrust_curve == 'quadratic'
                                else ratio)

    def normalized_from_thrust(self, thrust_n: float) -> float:
        """Return the normalised command that makes ``thrust_n`` on the vehicle (the inverse)."""
        f = max(0.0, float(thrust_n)) if math.isfinite(float(thrust_n)) else 0.0
        if self.realism.thrust_curve == 'model':
            return self.model_thrust.to_normalized(f / (1.0 + self.realism.hover_thrust_error))[0]
        ratio = f / self._hover_n
        shape = math.sqrt(ratio) if self.realism.thrust_curve == 'quadratic' else ratio
        return min(1.0, self.model_thrust.hover_thrust * shape)

    def thrust_from_model(self, thrust_n: float) -> float:
        """Return the real thrust for a thrust the model means, N (through the bridge's ``u``)."""
        u, _ = self.model_thrust.to_normalized(thrust_n)
        return self.thrust_from_normalized(u)

    def attitude_target(self, q_cmd_wxyz: np.ndarray) -> np.ndarray:
        """Return the true attitude the autopilot settles at for a setpoint (``R_bias^T R``)."""
        if self.realism.attitude_bias_deg == 0.0:
            return np.asarray(q_cmd_wxyz, dtype=float)
        return rot_to_quat(self.r_bias.T @ quat_to_rot(np.asarray(q_cmd_wxyz, dtype=float)))

    def command(self, plant: Plant, thrust_model_n: float, q_cmd_wxyz: np.ndarray) -> None:
        """Fly ``plant`` at a thrust the model means and an attitude setpoint."""
        plant.command(self.thrust_from_model(thrust_model_n), self.attitude_target(q_cmd_wxyz))

    # -------------------------------------------------------------------- plant -> sensors
    def attitude_estimate(self, plant: Plant, t_s: float) -> Mat3:
        """Return the autopilot's attitude estimate for time ``t_s`` (module doc), 3x3."""
        r = self.realism
        if r.attitude_delay_s == 0.0 and t_s >= plant.t_s - 1e-9:
            R = plant.attitude_matrix()
        else:
            R = plant.attitude_at(t_s - r.attitude_delay_s)
        if r.attitude_bias_deg != 0.0:
            R = self.r_bias @ R
        if self._noise_rad > 0.0:
            rv = self._noise_rng.standard_normal(3) * self._noise_rad
            angle = float(np.linalg.norm(rv))
            if angle > 0.0:
                R = R @ _axis_rotation(rv / angle, angle)
        return R

    def camera_stamp(self, t_capture_s: float) -> float:
        """Return the stamp the camera puts on a frame captured at ``t_capture_s``, s."""
        return t_capture_s + self.realism.camera_imu_offset_s
