"""The values the whole vehicle shares (pure: no rclpy), declared once.

``config/vehicle.yaml`` holds them under the ROS 2 wildcard node name ``/**``; every node
that uses one declares it from :class:`VehicleSettings` (:func:`vehicle_params` gives the
table of the ones a node uses), and a core that takes one declares its field with
``uam_common.settings.same_as(VehicleSettings, name)``. A node that uses none still
accepts them in a ``/**`` section (they are the vehicle's, not a typo: see
``uam_common.ros.node.declare_table``).

Frames: rotations are three angles ``(a, b, c)`` of ``Rz(a) Ry(b) Rx(c)``, rad, mapping the
child frame into the parent (DESIGN §2).
"""

from dataclasses import dataclass
import math
from typing import Dict, Tuple

from uam_common.settings import param_table, ParamSpec, setting, validate

Vec3T = Tuple[float, float, float]

# The paper's virtual camera (and camera) looking down: Rz(-pi/2) Ry(0) Rx(pi).
DOWN_ZYX_RAD: Vec3T = (-math.pi / 2, 0.0, math.pi)


@dataclass(frozen=True)
class VehicleSettings:
    """Vehicle-wide values (``config/vehicle.yaml``)."""

    mass_kg: float = setting(1.5, lo=0.05, hi=100.0, unit='kg', doc='UAM mass m')
    r_v_zyx_rad: Vec3T = setting(DOWN_ZYX_RAD, unit='rad',
                                 doc='virtual camera attitude R_v = Rz(a) Ry(b) Rx(c) in W')
    r_c_zyx_rad: Vec3T = setting(DOWN_ZYX_RAD, unit='rad',
                                 doc='camera optical frame in base_link, Rotzyx')
    sensor_rotation_zyx_rad: Vec3T = setting((0.0, 0.0, 0.0), unit='rad',
                                             doc='force-sensor frame in base_link, Rotzyx '
                                                 '(zero: the wrench is in FLU)')
    camera_offset_b_m: Vec3T = setting((0.0, 0.0, 0.0), lo=-5.0, hi=5.0, unit='m',
                                       doc='camera optical centre in base_link (the tf '
                                           'mounting base_link -> camera_optical)')
    tool_offset_b_m: Vec3T = setting((0.0, 0.0, -0.35), lo=-5.0, hi=5.0, unit='m',
                                     doc='tool tip in base_link (the tf mountings base_link '
                                         '-> tool_tip, force_sensor)')

    def __post_init__(self) -> None:
        validate(self)


VEHICLE_KEYS: Tuple[str, ...] = tuple(VehicleSettings.__dataclass_fields__)


def vehicle_params(*names: str) -> Dict[str, ParamSpec]:
    """Return the parameter table of the vehicle-wide values ``names`` (all when none).

    Raises:
        KeyError: for a name that is not a vehicle-wide value.
    """
    table = param_table(VehicleSettings)
    return {n: table[n] for n in (names or VEHICLE_KEYS)}
