"""Image moments of the tag corners in the virtual camera, DESIGN §3, (7)-(8).

``ug, ng`` = centroid of the N virtual pixels; ``a = mu20 + mu02`` (central moments,
summed over the points); ``qz = z* sqrt(a*/a)``, ``qx = qz ug / c``, ``qy = qz ng / c``.
For a square tag of side ``s`` seen frontally at depth ``z*``: ``a* = 2 c^2 s^2 / z*^2``,
so ``qz`` is the depth and ``q`` is the tag centroid relative to the camera in V.
"""

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray
from uam_common.errors import ConfigError
from uam_common.settings import setting, validate


class MomentsConfigError(ConfigError):
    """Invalid moment settings; the message names the field, the value and the range."""


@dataclass(frozen=True)
class MomentsConfig:
    """Settings of the moment computation.

    Attributes:
        focal_px: virtual camera focal length ``c``, px (> 0).
        tag_size_m: side ``s`` of the square tag, m (> 0); gives ``a*`` at ``z*``.
        z_star_m: reference depth ``z*``, m (> 0).
        a_star_px2: reference ``a*`` (px^2); 0 (or None) derives it from ``tag_size_m`` (8).
    """

    focal_px: float = setting(220.0, lo=1e-3, hi=1e5, unit='px',
                              doc='virtual camera focal length c')
    tag_size_m: float = setting(0.1, lo=1e-4, hi=100.0, unit='m',
                                doc='side of the square tag (outer black border)')
    z_star_m: float = setting(0.35, lo=1e-4, hi=100.0, unit='m', doc='reference depth z* of (7)')
    a_star_px2: float = setting(0.0, lo=0.0, hi=1e12, unit='px^2',
                                doc='reference a* of (7)-(8); 0 = 2 c^2 s^2 / z*^2')

    def __post_init__(self) -> None:
        if self.a_star_px2 is None:
            object.__setattr__(self, 'a_star_px2', 0.0)
        validate(self, MomentsConfigError)

    @property
    def a_star(self) -> float:
        """Return ``a*`` (px^2): given (> 0), or ``2 c^2 s^2 / z*^2`` for the square tag (8)."""
        if self.a_star_px2 > 0.0:
            return float(self.a_star_px2)
        return 2.0 * self.focal_px ** 2 * self.tag_size_m ** 2 / self.z_star_m ** 2


def _centroid_area(pts: list) -> tuple:
    """Return ``(ug, ng, a)`` of points given as ``[[u, n], ...]`` (plain floats)."""
    n = len(pts)
    ug = sum(p[0] for p in pts) / n
    ng = sum(p[1] for p in pts) / n
    a = sum((u - ug) * (u - ug) + (v - ng) * (v - ng) for u, v in pts)
    return ug, ng, a


def moment_area(virtual_px: np.ndarray) -> float:
    """Return ``a = mu20 + mu02`` (px^2) of the points (N, 2): central moments summed over N."""
    pts = np.asarray(virtual_px, dtype=np.float64).reshape(-1, 2).tolist()
    if not pts:
        return 0.0
    return float(_centroid_area(pts)[2])


def image_moments(virtual_px: np.ndarray, config: MomentsConfig) -> NDArray:
    """Return ``q = [qx, qy, qz]`` (m, in V) of the virtual pixels (N, 2), eq. (7).

    Raises:
        ValueError: for fewer than 3 points, non-finite points or a degenerate (zero-area) set.
    """
    pts = np.asarray(virtual_px, dtype=np.float64).reshape(-1, 2).tolist()
    if len(pts) < 3 or not all(math.isfinite(u) and math.isfinite(v) for u, v in pts):
        raise ValueError(f'need >= 3 finite points, got {len(pts)}')
    ug, ng, a = _centroid_area(pts)
    if a < 1e-9:
        raise ValueError('the points are degenerate (zero spread)')
    qz = config.z_star_m * math.sqrt(config.a_star / a)
    return np.array([qz * ug / config.focal_px, qz * ng / config.focal_px, qz])
