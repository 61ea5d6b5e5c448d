"""What only the simulator knows, for the 3D view: the world's frames and markers (pure).

``world -> surface`` (origin: the tag centre projected on the plane, z: the outward
normal) and ``world -> tag`` (``tag_R_w``: x right, y up, z out of the tag) are static;
``world -> base_link`` is the plant's ground truth. The markers of ``sim/markers``
(namespaces in ``uam_common.scene``): the surface patch, the tag, the path the tool tip
flew (coloured by the true contact force, ``uam_common.scene.force_color``) and the
reference path on the surface: the camera positions ``p* = p_tag - R_v q*(t)`` of the
scenario's trajectory, projected on the plane along its normal.
"""

from collections import deque
from typing import Deque, List, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import NDArray
from uam_common.scene import (CUBE, force_color, LINE_STRIP, MarkerSpec, NS_PATH_FLOWN,
                              NS_REFERENCE_PATH, NS_SURFACE, NS_TAG, SURFACE, TAG, Transform,
                              transform, WORLD)

SURFACE_PATCH_M = 1.2          # side of the square patch drawn around the tag
REFERENCE_SAMPLES = 200


def plane_frame(normal_w: Sequence[float]) -> NDArray:
    """Return a rotation whose z axis is ``normal_w`` (x: the world x or y axis, projected)."""
    n = np.asarray(normal_w, dtype=float)
    n = n / np.linalg.norm(n)
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = a - (a @ n) * n
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(n, x), n])


def project_on_plane(p_w: NDArray, point_w: Sequence[float], normal_w: Sequence[float]
                     ) -> NDArray:
    """Return the points ``p_w`` (N, 3) or (3,) projected on the plane along its normal."""
    n = np.asarray(normal_w, dtype=float)
    n = n / np.linalg.norm(n)
    p = np.asarray(p_w, dtype=float)
    return p - np.outer((p - np.asarray(point_w)) @ n, n).reshape(p.shape)


def world_transforms(point_w: Sequence[float], normal_w: Sequence[float],
                     tag_center_w: Sequence[float], tag_R_w: NDArray) -> Tuple[Transform, ...]:
    """Return the static ``world -> surface`` and ``world -> tag`` edges."""
    origin = project_on_plane(np.asarray(tag_center_w, dtype=float), point_w, normal_w)
    return (transform(WORLD, SURFACE, origin, plane_frame(normal_w)),
            transform(WORLD, TAG, tag_center_w, np.asarray(tag_R_w)))


def reference_path_w(trajectory, tag_center_w: Sequence[float], r_v: NDArray,
                     point_w: Sequence[float], normal_w: Sequence[float],
                     samples: int = REFERENCE_SAMPLES) -> NDArray:
    """Return the reference path on the surface (samples, 3), m, of ``trajectory``.

    ``trajectory.sample(t)[0]`` is q*(t) (m, in V) over ``[0, trajectory.duration_s]``.
    """
    ts = np.linspace(0.0, float(trajectory.duration_s), samples)
    q = np.array([np.asarray(trajectory.sample(float(t))[0], dtype=float) for t in ts])
    p_cam = np.asarray(tag_center_w, dtype=float) - q @ np.asarray(r_v).T
    return project_on_plane(p_cam, point_w, normal_w)


class PathRecorder:
    """The tool tip's path with its contact force, one sample per ``period_s`` (pure).

    Args:
        period_s: plant time between two samples, s.
        max_points: the oldest samples are dropped beyond this many.
    """

    def __init__(self, period_s: float = 0.1, max_points: int = 6000) -> None:
        self.period_s = float(period_s)
        self.points: Deque[Tuple[float, float, float]] = deque(maxlen=max_points)
        self.forces: Deque[float] = deque(maxlen=max_points)
        self._next_t_s = 0.0

    def add(self, t_s: float, tip_w: Sequence[float], force_n: float) -> bool:
        """Record the sample if one is due at plant time ``t_s``; return whether it was."""
        if t_s + 1e-9 < self._next_t_s:
            return False
        self._next_t_s = t_s + self.period_s
        self.points.append(tuple(float(v) for v in tip_w))
        self.forces.append(float(force_n))
        return True


def world_markers(tag_size_m: float, path: PathRecorder, h_star_n: float,
                  reference_w: Optional[NDArray] = None) -> List[MarkerSpec]:
    """Return the simulator's markers: surface, tag, path flown (``path`` so far), reference."""
    s = SURFACE_PATCH_M
    out = [MarkerSpec(NS_SURFACE, CUBE, SURFACE, (s, s, 0.004), (0.55, 0.55, 0.6, 0.6),
                      position=(0.0, 0.0, -0.002)),
           MarkerSpec(NS_TAG, CUBE, TAG, (tag_size_m, tag_size_m, 0.002), (0.0, 0.0, 0.0, 1.0),
                      position=(0.0, 0.0, 0.001))]
    out.append(MarkerSpec(NS_PATH_FLOWN, LINE_STRIP, WORLD, (0.004, 0.0, 0.0),
                          (1.0, 1.0, 1.0, 1.0), points=tuple(path.points),
                          colors=tuple(force_color(f, h_star_n) for f in path.forces)))
    if reference_w is not None and len(reference_w) >= 2:
        out.append(MarkerSpec(NS_REFERENCE_PATH, LINE_STRIP, WORLD, (0.003, 0.0, 0.0),
                              (1.0, 0.85, 0.0, 1.0),
                              points=tuple(tuple(float(v) for v in p) for p in reference_w)))
    return out
