"""The world the ``sim`` node simulates: plant, camera, tag and start pose (pure: no rclpy).

:class:`SimWorld` is built from a scenario (:func:`world_from_scenario`), or is
:func:`default_world`, a small built-in world shaped like ``paper_sim``, when no scenario is
named.

Frames: W is ENU, B is FLU, the camera an optical frame; rotations map child into parent.
"""

from dataclasses import dataclass, field
import math
from typing import Optional

import numpy as np
from uam_common.errors import ConfigError
from uam_common.geometry import rot_z, rot_zyx
from uam_common.settings import same_as, setting, validate

from .camera import CameraConfig, ImagingConfig, TagCamera
from .disturbances import Disturbance, DisturbanceSettings, GustConfig
from .plant import Plant, PlantConfig, SurfaceConfig
from .realism import RealismConfig, true_plant_config
from .scenario import Scenario

ACTUATIONS = ('force', 'mavlink')

# R_v of the paper's simulation (Table I): the camera looks down at a horizontal blade.
_PAPER_SIM_R_V_ZYX = (-math.pi / 2, 0.0, math.pi)


class SimWorldError(ConfigError):
    """A world setting is invalid; the message names the field and the allowed range."""


@dataclass
class SimWorld:
    """Everything the ``sim`` node simulates.

    Attributes:
        plant_config: physics of the UAM and the surface.
        camera_config: intrinsics, image formation and the fiducial.
        tag_center_w: tag centre in W, m.
        tag_R_w: tag frame in W (columns: tag x, tag y, outward normal).
        p0_w: initial body position in W, m.
        yaw0_rad: initial (and nominal) heading, rad.
        r_v: virtual camera attitude ``R_v`` in W (3x3).
        disturbance_kind: one of ``DISTURBANCE_KINDS`` (``DisturbanceSettings.kind``).
        gust: optional fan-like gust.
        camera_rate_hz: camera frame rate, Hz.
        control_rate_hz: rate of the controller (and of the disturbance's random draws), Hz.
        realism: how the real vehicle differs from ``plant_config``, the model
            (``uam_sim.world.realism``).
        disturbance_std_n: standard deviations of ``random`` / ``white`` (None: the paper's).
        disturbance_tau_s: correlation time of ``random``, s.
    """

    plant_config: PlantConfig = field(default_factory=PlantConfig)
    camera_config: CameraConfig = field(default_factory=CameraConfig)
    tag_center_w: np.ndarray = field(default_factory=lambda: np.zeros(3))
    tag_R_w: np.ndarray = field(default_factory=lambda: np.eye(3))
    p0_w: np.ndarray = field(default_factory=lambda: np.array([0.05, -0.15, 0.6]))
    yaw0_rad: float = 0.0
    r_v: np.ndarray = field(default_factory=lambda: rot_zyx(*_PAPER_SIM_R_V_ZYX))
    disturbance_kind: str = same_as(DisturbanceSettings, 'kind')
    gust: Optional[GustConfig] = None
    camera_rate_hz: float = same_as(ImagingConfig, 'frame_rate_hz')
    control_rate_hz: float = setting(50.0, lo=1.0, hi=1000.0, unit='Hz',
                                     doc='controller rate (and the disturbance draws)')
    realism: RealismConfig = field(default_factory=RealismConfig)
    disturbance_std_n: Optional[tuple] = None
    disturbance_tau_s: float = 1.0

    def __post_init__(self) -> None:
        validate(self, SimWorldError)

    def make_plant(self, seed: int) -> Plant:
        """Return a fresh plant (the real vehicle) at the start pose, level at ``yaw0_rad``.

        Seeds as ``uam_sim.world.scenario.Scenario``: plant ``seed``, disturbance ``seed + 1``.
        """
        disturbance = Disturbance(self.disturbance_kind, seed=seed + 1, gust=self.gust,
                                  sample_rate_hz=self.control_rate_hz,
                                  std_n=self.disturbance_std_n, tau_s=self.disturbance_tau_s)
        return Plant(true_plant_config(self.plant_config, self.realism, seed), self.p0_w,
                     rot_z(self.yaw0_rad), seed=seed, disturbance=disturbance)

    def make_camera(self, seed: int) -> TagCamera:
        """Return the tag camera, seeded ``seed + 2`` (as ``Scenario.make_camera``)."""
        return TagCamera(self.camera_config, self.tag_center_w, self.tag_R_w, seed=seed + 2)


def default_world() -> SimWorld:
    """Return the built-in world: ``paper_sim``'s geometry with the library defaults.

    Blade top surface z = 0 (normal +z), the tag lying on it at the origin, ``R_v =
    Rotzyx(-pi/2, 0, pi)`` and ``R_c = R_v`` (yaw0 = 0), the tool 0.35 m below the body
    along z_v, start 0.6 m above the blade. Used by tests and when ``scenario`` is empty.
    """
    r_v = rot_zyx(*_PAPER_SIM_R_V_ZYX)
    plant = PlantConfig(R_c=tuple(map(tuple, r_v)), surface=SurfaceConfig())
    return SimWorld(plant_config=plant, camera_config=CameraConfig(), r_v=r_v)


def world_from_scenario(scn: Scenario) -> SimWorld:
    """Return the world a ``uam_sim.world.scenario.Scenario`` describes."""
    return SimWorld(plant_config=scn.plant, camera_config=scn.camera,
                    tag_center_w=np.asarray(scn.tag_center_w, dtype=float),
                    tag_R_w=np.asarray(scn.tag_R_w, dtype=float),
                    p0_w=np.asarray(scn.p0_w, dtype=float), yaw0_rad=float(scn.yaw0_rad),
                    r_v=np.asarray(scn.R_v, dtype=float), disturbance_kind=scn.disturbance_kind,
                    gust=scn.gust, camera_rate_hz=float(scn.camera_hz),
                    control_rate_hz=float(scn.control_hz), realism=scn.realism,
                    disturbance_std_n=scn.disturbance_std_n,
                    disturbance_tau_s=scn.disturbance_tau_s)
