"""Virtual camera: corners rotated into a frame without roll and pitch, DESIGN §3, (5)-(6).

The virtual camera V sits at the camera origin with a constant attitude ``R_v`` in W.
A pixel ray of the real camera C is rotated into V by ``R_vc = R_v^T R R_c`` (5) and
re-projected with the virtual focal length ``c`` (6):
``[vu, vn, 1]^T ~ F R_vc F^-1 [u, n, 1]^T``, ``F = diag(c, c, 1)``, pixel coordinates
taken from the principal point. With a real camera model the pixels are undistorted to
normalised coordinates first (``cv2.undistortPoints``), then rotated and re-projected.
"""

from typing import Optional

import cv2
import numpy as np
from numpy.typing import NDArray


class ProjectionError(ValueError):
    """A corner cannot be projected into the virtual camera (behind its image plane)."""


def camera_to_virtual(r_v: np.ndarray, r_wb: np.ndarray, r_c: np.ndarray) -> NDArray:
    """Return ``R_vc = R_v^T R R_c`` (5): camera-frame vectors into the virtual frame.

    Args:
        r_v: virtual camera attitude in W, (3, 3).
        r_wb: body attitude in W (from the IMU), (3, 3).
        r_c: camera attitude in the body frame (extrinsic), (3, 3).
    """
    return np.asarray(r_v).T @ np.asarray(r_wb) @ np.asarray(r_c)


def normalize_pixels(corners_px: np.ndarray, k: np.ndarray,
                     dist: Optional[np.ndarray] = None) -> NDArray:
    """Return normalised coordinates (N, 2) of pixel corners, undistorted if ``dist`` is given.

    Args:
        corners_px: pixel coordinates (N, 2), origin at the image's top-left pixel.
        k: camera matrix (3, 3) with fx, fy, cx, cy.
        dist: OpenCV distortion coefficients, or None / all zeros for a pinhole model.
    """
    return np.array(_normalized(corners_px, k, dist), dtype=np.float64).reshape(-1, 2)


def _normalized(corners_px: np.ndarray, k: np.ndarray, dist: Optional[np.ndarray]) -> list:
    """Return :func:`normalize_pixels` as a list of ``(x, y)`` pairs."""
    pts = np.asarray(corners_px, dtype=np.float64).reshape(-1, 2)
    k = np.asarray(k, dtype=np.float64)
    if dist is not None and np.count_nonzero(np.asarray(dist)):
        und = cv2.undistortPoints(pts.reshape(-1, 1, 2), k, np.asarray(dist, dtype=np.float64))
        return und.reshape(-1, 2).tolist()
    # A handful of corners: plain floats beat numpy's per-call overhead.
    fx, cx, fy, cy = float(k[0, 0]), float(k[0, 2]), float(k[1, 1]), float(k[1, 2])
    return [((u - cx) / fx, (v - cy) / fy) for u, v in pts.tolist()]


def virtual_pixels(normalized: np.ndarray, r_vc: np.ndarray, focal_px: float) -> NDArray:
    """Rotate normalised rays by ``R_vc`` and re-project with focal ``c`` (6).

    Returns the virtual pixel coordinates (N, 2) relative to the principal point.

    Raises:
        ProjectionError: if a rotated ray does not point in front of the virtual camera.
    """
    xy = np.asarray(normalized, dtype=np.float64).reshape(-1, 2).tolist()
    return np.array(_virtual(xy, r_vc, focal_px), dtype=np.float64).reshape(-1, 2)


def _virtual(xy: list, r_vc: np.ndarray, focal_px: float) -> list:
    """Return :func:`virtual_pixels` (6) of ``(x, y)`` pairs as a list of pairs."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(r_vc, dtype=float).tolist()
    c = float(focal_px)
    out = []
    for x, y in xy:
        zr = r20 * x + r21 * y + r22
        if zr <= 1e-6:
            raise ProjectionError('a tag corner lies behind the virtual image plane')
        out.append((c * (r00 * x + r01 * y + r02) / zr, c * (r10 * x + r11 * y + r12) / zr))
    return out


def corners_to_virtual(corners_px: np.ndarray, k: np.ndarray, dist: Optional[np.ndarray],
                       r_vc: np.ndarray, focal_px: float) -> NDArray:
    """Return the virtual pixels (N, 2) of pixel corners: undistort, rotate by R_vc, project."""
    # The two steps on lists: no array in between.
    vpx = _virtual(_normalized(corners_px, k, dist), r_vc, focal_px)
    return np.array(vpx, dtype=np.float64).reshape(-1, 2)
