"""The tf frames and markers of the 3D view, as plain values (pure: no rclpy, no messages).

Frames (REP-103 ENU/FLU, REP-105 names; each transform maps the child into the parent):

=================  ==================  ======================================================
frame              parent              published by
=================  ==================  ======================================================
``world``          (root)              -
``base_link``      ``world``           sim (ground truth, ``/tf`` at the state rate)
``surface``        ``world``           sim (``/tf_static``: the inspected plane, z = normal)
``tag``            ``world``           sim (``/tf_static``: x right, y up, z out of the tag)
``camera_optical`` ``base_link``       image_moments (``/tf_static``: ``camera_offset_b_m``,
                                       ``r_c_zyx_rad``)
``tool_tip``       ``base_link``       image_moments (``/tf_static``: ``tool_offset_b_m``)
``force_sensor``   ``base_link``       image_moments (``/tf_static``: at the tool tip,
                                       ``sensor_rotation_zyx_rad``)
``virtual_camera`` ``camera_optical``  image_moments (``/tf``, at each image stamp: R_v in W)
``tag_seen``       ``virtual_camera``  image_moments (``/tf``, while the tag is tracked: the
                                       tag centroid q, axes of V)
=================  ==================  ======================================================

Markers (namespaces): the vehicle's ``controller/markers`` (hybrid_controller):
``tool_tip``, ``contact_force`` (the force on the UAM from the surface as an arrow from the
tool tip, :data:`FORCE_ARROW_M_PER_N`), ``mode``; the simulator's ``sim/markers``
(``uam_sim.world.scene``): ``surface``, ``tag``, ``path_flown``, ``reference_path``.
"""

from dataclasses import dataclass
import math
from typing import List, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import NDArray

from uam_common.geometry import quat_to_rot, rot_to_quat

WORLD = 'world'
BASE_LINK = 'base_link'
SURFACE = 'surface'
TAG = 'tag'
CAMERA = 'camera_optical'
TOOL_TIP = 'tool_tip'
FORCE_SENSOR = 'force_sensor'
VIRTUAL_CAMERA = 'virtual_camera'
TAG_SEEN = 'tag_seen'

# Marker namespaces
NS_TOOL_TIP = 'tool_tip'
NS_CONTACT_FORCE = 'contact_force'
NS_MODE = 'mode'
NS_SURFACE = 'surface'
NS_TAG = 'tag'
NS_PATH_FLOWN = 'path_flown'
NS_REFERENCE_PATH = 'reference_path'
VEHICLE_NAMESPACES = (NS_TOOL_TIP, NS_CONTACT_FORCE, NS_MODE)
SIM_NAMESPACES = (NS_SURFACE, NS_TAG, NS_PATH_FLOWN, NS_REFERENCE_PATH)

FORCE_ARROW_M_PER_N = 0.02   # contact-force arrow length per newton (5 N: 10 cm)

# Marker kinds (the values of visualization_msgs/Marker's type constants)
ARROW, CUBE, SPHERE, LINE_STRIP, TEXT = 0, 1, 2, 4, 9

Rgba = Tuple[float, float, float, float]


@dataclass(frozen=True)
class Transform:
    """One tf edge: ``child`` in ``parent``: translation (m) and rotation ``(w, x, y, z)``."""

    parent: str
    child: str
    translation: Tuple[float, float, float]
    rotation_wxyz: Tuple[float, float, float, float]

    def matrix(self) -> NDArray:
        """Return the 4x4 homogeneous transform (parent <- child)."""
        T = np.eye(4)
        T[:3, :3] = quat_to_rot(self.rotation_wxyz)
        T[:3, 3] = self.translation
        return T


def transform(parent: str, child: str, p: Sequence[float], R: Optional[NDArray] = None
              ) -> Transform:
    """Return the edge ``parent -> child`` of position ``p`` (m) and rotation ``R`` (3x3)."""
    q = (1.0, 0.0, 0.0, 0.0) if R is None else tuple(float(v) for v in rot_to_quat(R))
    return Transform(parent, child, tuple(float(v) for v in p), q)


def mounting_transforms(r_c: NDArray, camera_offset_b: Sequence[float], r_bs: NDArray,
                        tool_offset_b: Sequence[float]) -> Tuple[Transform, ...]:
    """Return the static mountings on ``base_link``: camera, tool tip, force sensor.

    ``r_c``: camera optical frame in base_link; ``r_bs``: force-sensor frame in base_link
    (3x3). The sensor is drawn at the tool tip (the project models no sensor position).
    """
    return (transform(BASE_LINK, CAMERA, camera_offset_b, r_c),
            transform(BASE_LINK, TOOL_TIP, tool_offset_b),
            transform(BASE_LINK, FORCE_SENSOR, tool_offset_b, r_bs))


def virtual_camera_transform(r_vc: NDArray) -> Transform:
    """Return ``camera_optical -> virtual_camera`` of ``r_vc = R_v^T R R_c`` (5).

    The virtual camera sits at the camera with the attitude R_v in W: in the camera frame
    its rotation is ``R_vc^T``.
    """
    return transform(CAMERA, VIRTUAL_CAMERA, (0.0, 0.0, 0.0), np.asarray(r_vc).T)


def tag_seen_transform(q_v: Sequence[float]) -> Transform:
    """Return ``virtual_camera -> tag_seen``: the tag centroid ``q`` (m, in V), axes of V."""
    return transform(VIRTUAL_CAMERA, TAG_SEEN, q_v)


@dataclass(frozen=True)
class MarkerSpec:
    """One marker: what ``uam_common.ros.viz.marker_msg`` turns into a Marker.

    ``scale``: per kind as in visualization_msgs/Marker (arrow: shaft and head diameter,
    head length; line strip: width in x; text: height in z). ``points`` (m, in ``frame``)
    for arrows and line strips; ``colors`` one per point (optional).
    """

    ns: str
    kind: int
    frame: str
    scale: Tuple[float, float, float]
    color: Rgba
    position: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation_wxyz: Tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    points: Tuple[Tuple[float, float, float], ...] = ()
    colors: Tuple[Rgba, ...] = ()
    text: str = ''
    id: int = 0
    delete: bool = False


def force_color(force_n: float, h_star_n: float) -> Rgba:
    """Return blue (no force) -> green (h*) -> red (2 h* and more) for a contact force, N."""
    x = min(max(force_n / max(2.0 * h_star_n, 1e-9), 0.0), 1.0)
    if x < 0.5:
        return (0.0, 2.0 * x, 1.0 - 2.0 * x, 1.0)
    return (2.0 * x - 1.0, 2.0 - 2.0 * x, 0.0, 1.0)


def vehicle_markers(force_s: Optional[Sequence[float]], mode: str,
                    m_per_n: float = FORCE_ARROW_M_PER_N) -> List[MarkerSpec]:
    """Return the vehicle's markers: the tool tip, the contact force arrow, the mode text.

    ``force_s``: the newest contact force in the force-sensor frame (N, force ON the UAM,
    as on ``contact_wrench``), None before the first; the arrow starts at the tool tip and
    is ``m_per_n`` metres per newton long (deleted below 0.05 N).
    """
    out = [MarkerSpec(NS_TOOL_TIP, SPHERE, TOOL_TIP, (0.03, 0.03, 0.03), (1.0, 0.6, 0.0, 1.0))]
    f = None if force_s is None else [float(v) for v in force_s]
    if f is None or not all(math.isfinite(v) for v in f) or math.hypot(*f) < 0.05:
        out.append(MarkerSpec(NS_CONTACT_FORCE, ARROW, FORCE_SENSOR, (0.01, 0.02, 0.02),
                              (1.0, 0.1, 0.1, 1.0), delete=True))
    else:
        end = tuple(m_per_n * v for v in f)
        out.append(MarkerSpec(NS_CONTACT_FORCE, ARROW, FORCE_SENSOR, (0.01, 0.02, 0.02),
                              (1.0, 0.1, 0.1, 1.0), points=((0.0, 0.0, 0.0), end),
                              text=f'{math.hypot(*f):.2f} N'))
    out.append(MarkerSpec(NS_MODE, TEXT, BASE_LINK, (0.0, 0.0, 0.06), (1.0, 1.0, 1.0, 1.0),
                          position=(0.0, 0.0, 0.25), text=mode))
    return out
