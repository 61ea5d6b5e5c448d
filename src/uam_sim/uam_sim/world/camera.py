"""Pinhole camera that renders the real fiducial into grayscale images (DESIGN §11).

Pure numpy + OpenCV, no ROS. The camera frame is an optical frame (z forward, x right,
y down); ``R_cam_w`` maps camera vectors into W. Pixel coordinates follow OpenCV: the
centre of the pixel in column ``j``, row ``i`` is ``(j, i)``.

Tag frame T (``tag_R_w`` columns): x to the right of the printed marker, y up, z the
outward normal of the printed face (towards a camera that sees it), origin at the centre;
``tag_size_m`` is the side of the black square (the marker's outer border), as in
``cv2.aruco``. Corners are listed in cv2.aruco's order: top-left, top-right,
bottom-right, bottom-left of the marker bitmap, i.e. T coordinates
``(-s/2, s/2), (s/2, s/2), (s/2, -s/2), (-s/2, -s/2)``.

Rendering: the bitmap from ``cv2.aruco.generateImageMarker`` (with a white quiet zone of
``quiet_zone_cells`` cells around it) is warped by the plane-induced homography into the
bounding box of its image only (the rest of the frame is a precomputed static background),
the optics blur (Gaussian, ``blur_sigma_px``, combined with the pixel's area integration
approximated by a Gaussian of variance 1/12 px^2) applied to the bitmap before sampling,
at the scale of the chosen level of a box-filtered mip pyramid (so edges keep their
sub-pixel position instead of snapping to the pixel grid), and given pixel noise (Gaussian,
``noise_sigma`` grey levels) from a precomputed, seeded noise bank read at a random offset
per frame. Each rendered corner is displaced by ``corner_jitter_px`` (Gaussian, per frame)
so the corner noise reaches the DESIGN §11 floor. Lens distortion is not rendered:
``D`` is all zeros.

What a flight adds (``ImagingConfig``, ``CameraConfig.imaging``; seeded, from a random
stream of its own, so with every term at 0 the images are those of the plain model):
motion blur along the tag's image velocity during the exposure (the corners' displacement
since the previous frame times ``exposure_s * frame_rate_hz``, a line kernel centred on the
frame's corners, which stay the mid-exposure truth); the exposure/gain (a slow sinusoidal
drift and random steps, a cloud or the sun on the blade, that the auto-exposure brings
back with a time constant; saturating at 255); vignetting (a radial fall-off of the
brightness); and the tool hiding part of the image (a dark polygon: the tool's segment,
fixed in the camera frame by the rigid mount, projected with its width).
"""

from dataclasses import dataclass
import math
from typing import Dict, Optional, Tuple

import cv2
import numpy as np
from numpy.typing import NDArray
from uam_common.errors import ConfigError
from uam_common.geometry import is_rotation, vec3_floats
from uam_common.settings import default_of, same_as, setting, validate
from uam_perception.detector import DetectorConfig

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]

_BITMAP_CELL_PX = 16
_NEAR_M = 0.02


class CameraConfigError(ConfigError):
    """A camera setting is invalid; the message names the field, the value and the range."""


def aruco_dictionary(family: str) -> 'cv2.aruco.Dictionary':
    """Return the predefined cv2.aruco dictionary called ``family`` (e.g. 'DICT_APRILTAG_36h11').

    Raises:
        ValueError: for a name cv2.aruco does not know.
    """
    if not isinstance(family, str) or not family.startswith('DICT_') or not hasattr(
            cv2.aruco, family):
        known = sorted(n for n in dir(cv2.aruco) if n.startswith('DICT_'))
        raise ValueError(f'tag_family = {family!r} is not a cv2.aruco dictionary; one of {known}')
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, family))


@dataclass(frozen=True)
class ImagingConfig:
    """What a flight does to the image beyond the optics (see the module doc).

    The defaults are those of a small global-shutter camera flying outdoors next to a
    blade; each setting's doc says why. All terms at 0 give the plain renderer.
    """

    exposure_s: float = setting(
        0.004, lo=0.0, hi=0.05, unit='s',
        doc='exposure time: motion blur along the image velocity (4 ms: an outdoor '
            'machine-vision exposure under cloud; paper_sim at 0.1 m/s and 0.5 rad/s gusts '
            'then streaks 0.2-0.5 px, a fast gust several px)')
    frame_rate_hz: float = setting(
        50.0, lo=1.0, hi=1000.0, unit='Hz',
        doc='frame rate the renders come at (the image velocity is the displacement since '
            'the previous frame times this; equal to rates.camera_hz)')
    gain_drift: float = setting(
        0.08, lo=0.0, hi=0.9,
        doc='relative amplitude of the slow exposure/gain drift (8 %: the auto-exposure '
            'hunting as the light and the view of the blade change)')
    gain_drift_period_s: float = setting(30.0, lo=0.1, hi=1e5, unit='s',
                                         doc='period of that drift')
    gain_step_rate_hz: float = setting(
        0.02, lo=0.0, hi=10.0, unit='1/s',
        doc='mean rate of sudden exposure steps (a cloud, the sun on the blade: about one '
            'a minute on a partly cloudy day)')
    gain_step: float = setting(
        0.3, lo=0.0, hi=0.9,
        doc='relative size of a step, random sign (30 %: the sun coming out or going in)')
    gain_recover_s: float = setting(
        0.5, lo=0.01, hi=100.0, unit='s',
        doc='time constant with which the auto-exposure takes a step back (0.5 s: typical '
            "of a camera's auto-exposure loop at 50 Hz)")
    vignetting: float = setting(
        0.3, lo=0.0, hi=0.9,
        doc='brightness lost at the image corners, falling off with the squared radius '
            '(30 %: a wide lens, 110 deg here, without shading correction)')
    tool_width_m: float = setting(
        0.0, lo=0.0, hi=0.5, unit='m',
        doc='width of the tool seen by the camera, 0 = not in view (the default: '
            "paper_sim's camera sits on the tool axis, where the rod would be seen end-on; "
            'a mount that looks past the tool sets this and the two ends below)')
    tool_root_c: Tuple[float, float, float] = setting(
        (0.0, 0.12, 0.05), lo=-10.0, hi=10.0, unit='m',
        doc='where the tool enters the view, in the camera frame (x right, y down, z ahead)')
    tool_tip_c: Tuple[float, float, float] = setting(
        (0.0, 0.03, 0.35), lo=-10.0, hi=10.0, unit='m',
        doc='the tool tip in the camera frame')
    tool_grey: float = setting(40.0, lo=0.0, hi=255.0,
                               doc='grey level of the tool (a dark matte arm)')

    def __post_init__(self) -> None:
        validate(self, CameraConfigError)

    @property
    def gain_varies(self) -> bool:
        """Return True when the exposure/gain is not constant."""
        return self.gain_drift > 0.0 or (self.gain_step_rate_hz > 0.0 and self.gain_step > 0.0)


# Every flight term off: the plain renderer (CameraConfig's default).
IMAGING_OFF = ImagingConfig(exposure_s=0.0, gain_drift=0.0, gain_step_rate_hz=0.0,
                            vignetting=0.0, tool_width_m=0.0)


def motion_kernel(streak_px: np.ndarray) -> Optional[np.ndarray]:
    """Return the normalised line kernel (odd square, float32) of a streak (2,) px, or None.

    The kernel is centred: a blurred edge keeps the position it has at mid-exposure. None
    for a streak under 0.25 px.
    """
    v = np.asarray(streak_px, dtype=float).reshape(2)
    n = float(np.hypot(v[0], v[1]))
    if not np.isfinite(n) or n < 0.25:
        return None
    half = int(math.ceil(0.5 * n)) + 1
    size = 2 * half + 1
    steps = max(2, int(math.ceil(4.0 * n)) + 1)
    k = np.zeros((size, size), np.float64)
    for t in np.linspace(-0.5, 0.5, steps):
        x, y = half + t * v[0], half + t * v[1]
        x0, y0 = int(math.floor(x)), int(math.floor(y))
        fx, fy = x - x0, y - y0
        k[y0, x0] += (1 - fx) * (1 - fy)
        k[y0, x0 + 1] += fx * (1 - fy)
        k[y0 + 1, x0] += (1 - fx) * fy
        k[y0 + 1, x0 + 1] += fx * fy
    return (k / k.sum()).astype(np.float32)


@dataclass(frozen=True)
class CameraConfig:
    """Intrinsics, image formation and the fiducial.

    ``cx, cy`` None mean the image centre; ``tag_id`` is the detector's setting (one range)
    and must name a marker of ``tag_family`` (the camera renders one: the detector's -1,
    "the first one found", is not one). ``corner_jitter_px`` gives the corner noise floor of
    DESIGN §11 (>= 0.3 px), which pixel noise alone does not reach with a sub-pixel detector;
    ``project_corners`` stays the unjittered truth. ``imaging`` (an ``ImagingConfig`` or a
    mapping of its fields): ``None`` (the default here) is ``IMAGING_OFF``, the plain
    renderer; a scenario's camera has ``ImagingConfig``'s flight defaults unless it says
    otherwise (``uam_sim.world.scenario``).
    """

    width: int = setting(640, lo=16, hi=8192, unit='px', doc='image width')
    height: int = setting(480, lo=16, hi=8192, unit='px', doc='image height')
    focal_px: float = setting(220.0, lo=10.0, hi=1e5, unit='px', doc='focal length c (fx = fy)')
    cx: Optional[float] = setting(None, kind='float', optional=True, unit='px',
                                  doc='principal point x (None: width / 2)')
    cy: Optional[float] = setting(None, kind='float', optional=True, unit='px',
                                  doc='principal point y (None: height / 2)')
    blur_sigma_px: float = setting(0.8, lo=0.0, hi=10.0, unit='px',
                                   doc='Gaussian blur of the optics (0 = none)')
    noise_sigma: float = setting(3.0, lo=0.0, hi=50.0, unit='grey levels',
                                 doc='pixel noise standard deviation')
    tag_family: str = setting('DICT_APRILTAG_36h11', doc='cv2.aruco dictionary name')
    tag_id: int = same_as(DetectorConfig, 'tag_id')
    tag_size_m: float = setting(0.1, lo=0.005, hi=5.0, unit='m',
                                doc="side of the marker's black square")
    quiet_zone_cells: int = setting(1, lo=1, hi=4, unit='marker cells',
                                    doc='white border around the marker')
    background_level: float = setting(110.0, lo=0.0, hi=255.0,
                                      doc='mean grey of the background')
    background_texture: float = setting(12.0, lo=0.0, hi=60.0,
                                        doc='standard deviation of the static background texture')
    corner_jitter_px: float = setting(0.35, lo=0.0, hi=5.0, unit='px',
                                      doc='per-frame Gaussian displacement of each rendered '
                                          'corner (vibration, rolling shutter, print flatness)')
    imaging: Optional[ImagingConfig] = setting(None, kind='other', optional=True,
                                               doc='what a flight adds (ImagingConfig)')

    def __post_init__(self) -> None:
        im = self.imaging
        if im is None:
            im = IMAGING_OFF
        elif isinstance(im, dict):
            im = ImagingConfig(**im)
        elif not isinstance(im, ImagingConfig):
            raise CameraConfigError(f'imaging = {im!r} must be an ImagingConfig or a mapping')
        object.__setattr__(self, 'imaging', im)
        validate(self, CameraConfigError)
        for name, size in (('cx', self.width), ('cy', self.height)):
            value = getattr(self, name)
            if value is None:
                object.__setattr__(self, name, size / 2.0)
            elif not 0.0 <= value <= size:
                raise CameraConfigError(f'{name} = {value!r} is outside the allowed range '
                                        f'[0, {size}]')
        try:
            dictionary = aruco_dictionary(self.tag_family)
        except ValueError as exc:
            raise CameraConfigError(str(exc)) from None
        n_ids = int(dictionary.bytesList.shape[0])
        if not 0 <= self.tag_id < n_ids:
            raise CameraConfigError(f'tag_id = {self.tag_id!r} is outside the allowed range '
                                    f'[0, {n_ids - 1}] of {self.tag_family} (the camera renders '
                                    'one marker)')

    @property
    def K(self) -> Mat3:
        """Return the 3x3 intrinsic matrix."""
        return np.array([[self.focal_px, 0.0, self.cx], [0.0, self.focal_px, self.cy],
                         [0.0, 0.0, 1.0]])


class TagCamera:
    """Render a fiducial lying on a plane, and project its true corners.

    Args:
        config: the camera and tag settings.
        tag_center_w: tag centre in W, m, shape (3,).
        tag_R_w: tag frame in W (columns: tag x, tag y, tag outward normal).
        seed: seed of the background texture and the pixel noise.

    Raises:
        CameraConfigError: for a bad pose.
    """

    def __init__(self, config: CameraConfig, tag_center_w: np.ndarray, tag_R_w: np.ndarray,
                 seed: int = 0) -> None:
        if not isinstance(config, CameraConfig):
            raise CameraConfigError(f'config = {config!r} must be a CameraConfig')
        c = np.asarray(tag_center_w, dtype=float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise CameraConfigError(f'tag_center_w = {tag_center_w!r} must be 3 finite numbers')
        R = np.asarray(tag_R_w, dtype=float)
        if not is_rotation(R):
            raise CameraConfigError('tag_R_w must be a 3x3 rotation matrix')
        self.config = config
        self.tag_center_w = c
        self.tag_R_w = R
        self._K = config.K
        s = config.tag_size_m / 2.0
        corners_t = np.array([[-s, s, 0.0], [s, s, 0.0], [s, -s, 0.0], [-s, -s, 0.0]])
        self._corners_w = c + corners_t @ R.T
        # Bitmap: marker (borderBits=1) + white quiet zone, as a box-filtered mip pyramid
        # (cells of 16, 8, 4, 2, 1 px) so that the warp never downsamples by more than 2:
        # the edges then keep their sub-pixel position instead of snapping to the grid.
        dictionary = aruco_dictionary(config.tag_family)
        cells = int(dictionary.markerSize) + 2
        self._cells = cells
        marker_px = cells * _BITMAP_CELL_PX
        marker = cv2.aruco.generateImageMarker(dictionary, config.tag_id, marker_px, borderBits=1)
        qz = config.quiet_zone_cells * _BITMAP_CELL_PX
        full = cv2.copyMakeBorder(marker, qz, qz, qz, qz, cv2.BORDER_CONSTANT, value=255)
        self._levels = []
        cell_px = _BITMAP_CELL_PX
        while cell_px >= 1:
            f = _BITMAP_CELL_PX // cell_px
            n_px = full.shape[0] // f
            bitmap = full if f == 1 else cv2.resize(full, (n_px, n_px),
                                                    interpolation=cv2.INTER_AREA)
            lo = config.quiet_zone_cells * cell_px - 0.5
            hi = lo + cells * cell_px
            src = np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi]], np.float32)
            self._levels.append((float(cell_px), bitmap, src))
            cell_px //= 2
        outer = s * (cells + 2 * config.quiet_zone_cells) / cells
        outer_t = np.array([[-outer, outer, 0.0], [outer, outer, 0.0], [outer, -outer, 0.0],
                            [-outer, -outer, 0.0]])
        self._outer_w = c + outer_t @ R.T
        # Static background and noise bank (seeded).
        rng = np.random.default_rng(np.random.SeedSequence(int(seed)))
        h, w = config.height, config.width
        tex = rng.standard_normal((h // 8 + 1, w // 8 + 1)) * config.background_texture
        tex = cv2.resize(tex, (w, h), interpolation=cv2.INTER_CUBIC)
        self._background = np.clip(config.background_level + tex, 0, 255).astype(np.uint8)
        self._frame = np.empty((h, w), np.uint8)
        self._noise_extra = 4096
        if config.noise_sigma > 0.0:
            bank = np.clip(np.round(rng.standard_normal(h * w + self._noise_extra)
                                    * config.noise_sigma), -255, 255)
            # Signed noise as two saturating uint8 images (one of them is 0 at each pixel):
            # frame + pos - neg equals the clipped signed sum, at uint8 speed.
            self._noise_pos = np.maximum(bank, 0).astype(np.uint8)
            self._noise_neg = np.maximum(-bank, 0).astype(np.uint8)
            self._has_noise = True
        else:
            self._has_noise = False
        self._rng = rng
        self._init_imaging(seed)
        self._blur_cache = {}
        self.frames_rendered = 0
        self.frames_tag_visible = 0
        self.last_rendered_corners: Optional[np.ndarray] = None

    def _init_imaging(self, seed: int) -> None:
        """Set up the flight terms of ``config.imaging`` (own seeded stream, see module doc)."""
        im = self.config.imaging
        h, w = self.config.height, self.config.width
        self._fx_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 22]))
        self._drift_phase = float(self._fx_rng.uniform(0.0, 2.0 * math.pi))
        self._step_gain = 1.0
        self._prev_corners: Optional[np.ndarray] = None
        self._vignette: Optional[np.ndarray] = None
        if im.vignetting > 0.0:
            jj, ii = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            r2 = ((jj - self.config.cx) ** 2 + (ii - self.config.cy) ** 2) / \
                (self.config.cx ** 2 + self.config.cy ** 2)
            # 255 = 1; the static background is vignetted once, the tag's box per frame.
            self._vignette = np.round(255.0 * (1.0 - im.vignetting * np.minimum(r2, 1.0))
                                      ).astype(np.uint8)
            self._plain_background = self._background
            self._background = cv2.multiply(self._background, self._vignette,
                                            scale=1.0 / 255.0)
        self.last_gain = 1.0
        self.last_streak_px = np.zeros(2)
        self.last_tool_polygon: Optional[np.ndarray] = None

    def new_view(self) -> None:
        """Forget the previous frame: the next render is not motion-blurred by the jump.

        For callers that render unrelated poses one after another (tests, benchmarks).
        """
        self._prev_corners = None

    def _motion(self, streak_px: Optional[np.ndarray], prev: Optional[np.ndarray],
                w: int) -> Optional[np.ndarray]:
        """Set ``last_streak_px`` for this frame and return its motion kernel (or None)."""
        im = self.config.imaging
        streak = np.zeros(2)
        if streak_px is not None:
            streak = np.asarray(streak_px, dtype=float).reshape(2)
        elif prev is not None and im.exposure_s > 0.0:
            move = (self._prev_corners - prev).mean(axis=0)
            if float(np.hypot(*move)) < 0.25 * w:   # a jump is a new view, not motion
                streak = move * im.exposure_s * im.frame_rate_hz
        self.last_streak_px = streak
        return motion_kernel(streak)

    def _gain(self) -> float:
        """Advance the exposure/gain process by one frame and return the frame's gain."""
        im = self.config.imaging
        dt = 1.0 / im.frame_rate_hz
        if im.gain_step_rate_hz > 0.0 and im.gain_step > 0.0 and \
                self._fx_rng.random() < im.gain_step_rate_hz * dt:
            sign = 1.0 if self._fx_rng.random() < 0.5 else -1.0
            self._step_gain *= 1.0 + sign * im.gain_step
        self._step_gain = 1.0 + (self._step_gain - 1.0) * math.exp(-dt / im.gain_recover_s)
        t = self.frames_rendered * dt
        drift = im.gain_drift * math.sin(2.0 * math.pi * t / im.gain_drift_period_s +
                                         self._drift_phase)
        return (1.0 + drift) * self._step_gain

    def _tool_polygon(self) -> Optional[np.ndarray]:
        """Return the tool's outline in pixels (4, 2), or None (not in view / no width)."""
        im = self.config.imaging
        if im.tool_width_m <= 0.0:
            return None
        a, b = np.asarray(im.tool_root_c, float), np.asarray(im.tool_tip_c, float)
        if a[2] < _NEAR_M or b[2] < _NEAR_M:
            return None
        axis = b - a
        side = np.cross(axis, 0.5 * (a + b))
        n = float(np.linalg.norm(side))
        if n < 1e-9:
            return None
        side *= 0.5 * im.tool_width_m / n
        pts = np.array([a - side, b - side, b + side, a + side])
        f, cx, cy = self.config.focal_px, self.config.cx, self.config.cy
        return np.column_stack([f * pts[:, 0] / pts[:, 2] + cx, f * pts[:, 1] / pts[:, 2] + cy])

    def _blurred(self, cell_src: float, bitmap: np.ndarray, sigma_src: float) -> np.ndarray:
        """Return the bitmap blurred by ``sigma_src`` (cached, sigma quantised to 5 %).

        A symmetric blur does not move an edge's mid-level crossing, so the quantisation
        changes only the edge width, never the corner positions.
        """
        if sigma_src <= 0.25:
            return bitmap
        key = (cell_src, int(round(math.log(sigma_src) / 0.05)))
        hit = self._blur_cache.get(key)
        if hit is None:
            if len(self._blur_cache) > 64:
                self._blur_cache.clear()
            hit = cv2.GaussianBlur(bitmap, (0, 0), math.exp(key[1] * 0.05),
                                   borderType=cv2.BORDER_REPLICATE)
            self._blur_cache[key] = hit
        return hit

    def camera_info(self) -> Dict[str, object]:
        """Return ``{'K', 'D', 'width', 'height'}`` (plumb-bob model, ``D`` zeros)."""
        return {'K': self._K.copy(), 'D': np.zeros(5), 'width': self.config.width,
                'height': self.config.height}

    def _project(self, pts_w: np.ndarray, p_cam_w: np.ndarray,
                 R_cam_w: np.ndarray) -> Optional[np.ndarray]:
        """Return pixels (N, 2) of points in W, or None if one is nearer than ``_NEAR_M``.

        A handful of points: plain floats beat numpy's per-call overhead.
        """
        px, py, pz = vec3_floats(p_cam_w)
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(
            R_cam_w, dtype=float).tolist()
        pts = pts_w.tolist() if isinstance(pts_w, np.ndarray) else np.asarray(pts_w).tolist()
        f, cx, cy = self.config.focal_px, self.config.cx, self.config.cy
        out = []
        for x, y, z in pts:
            dx, dy, dz = x - px, y - py, z - pz
            zc = dx * r02 + dy * r12 + dz * r22
            if zc < _NEAR_M:
                return None
            out.append(((dx * r00 + dy * r10 + dz * r20) / zc * f + cx,
                        (dx * r01 + dy * r11 + dz * r21) / zc * f + cy))
        return np.array(out)

    def project_corners(self, p_cam_w: np.ndarray, R_cam_w: np.ndarray) -> Optional[np.ndarray]:
        """Return the true tag corners in pixels, shape (4, 2), cv2.aruco order.

        ``None`` when a corner is behind (or within 2 cm of) the camera plane. Corners
        outside the image are returned as they are (not clipped).
        """
        return self._project(self._corners_w, p_cam_w, R_cam_w)

    def tag_visible(self, p_cam_w: np.ndarray, R_cam_w: np.ndarray,
                    margin_px: float = 0.0) -> bool:
        """Return True when all four corners project inside the image, ``margin_px`` in."""
        return self.corners_visible(self.project_corners(p_cam_w, R_cam_w), margin_px)

    def corners_visible(self, uv: Optional[np.ndarray], margin_px: float = 0.0) -> bool:
        """Return True when the projected corners ``uv`` (or None) lie inside the image."""
        if uv is None:
            return False
        u_hi = self.config.width - 1 - margin_px
        v_hi = self.config.height - 1 - margin_px
        return all(margin_px <= u <= u_hi and margin_px <= v <= v_hi for u, v in uv.tolist())

    def render(self, p_cam_w: np.ndarray, R_cam_w: np.ndarray,
               streak_px: Optional[np.ndarray] = None,
               gain: Optional[float] = None) -> np.ndarray:
        """Return the grayscale image (uint8, shape (height, width)) seen from the pose.

        The returned array is a buffer reused by the next call: copy it to keep it.
        The tag is drawn only when its face points towards the camera and its bitmap lies
        in front of the camera. Renders are taken to be consecutive frames (the motion
        blur comes from the displacement since the previous one, see the module doc);
        ``streak_px`` (2,) px, the tag's motion during the exposure, and ``gain`` replace
        the model's for this frame (tests, benchmarks). ``last_gain``,
        ``last_streak_px`` and ``last_tool_polygon`` say what the frame got.
        """
        cfg = self.config
        h, w = cfg.height, cfg.width
        frame = self._frame
        np.copyto(frame, self._background)
        self.frames_rendered += 1
        self.last_rendered_corners = None
        p_cam = np.asarray(p_cam_w, dtype=float)
        facing = float(self.tag_R_w[:, 2] @ (p_cam - self.tag_center_w)) > 0.0
        outer = self._project(self._outer_w, p_cam, R_cam_w) if facing else None
        im = cfg.imaging
        prev, self._prev_corners = self._prev_corners, None
        if outer is not None:
            corners = self._project(self._corners_w, p_cam, R_cam_w)
            self._prev_corners = corners
            side_px = float(np.max(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1)))
            cell_img = side_px / self._cells
            # The finest level that still downsamples by >= 2 (or the finest one).
            cell_src, bitmap, src = self._levels[0]
            for cell_px, bm, sc in self._levels:
                if cell_px >= 2.0 * cell_img:
                    cell_src, bitmap, src = cell_px, bm, sc
            # Optics blur and pixel-area integration applied before sampling, in bitmap px.
            sigma_src = (cell_src / cell_img) * math.sqrt(cfg.blur_sigma_px ** 2 + 1.0 / 12.0)
            bitmap = self._blurred(cell_src, bitmap, sigma_src)
            if cfg.corner_jitter_px > 0.0:
                corners = corners + self._rng.standard_normal((4, 2)) * cfg.corner_jitter_px
            self.last_rendered_corners = corners
            H = cv2.getPerspectiveTransform(src, corners.astype(np.float32))
            pad = 2
            x0 = max(0, int(math.floor(outer[:, 0].min())) - pad)
            y0 = max(0, int(math.floor(outer[:, 1].min())) - pad)
            x1 = min(w, int(math.ceil(outer[:, 0].max())) + pad + 1)
            y1 = min(h, int(math.ceil(outer[:, 1].max())) + pad + 1)
            if x1 > x0 and y1 > y0:
                if self.tag_visible(p_cam, R_cam_w):
                    self.frames_tag_visible += 1
                kernel = self._motion(streak_px, prev, w)
                if kernel is not None:   # the streak reaches beyond the bitmap's box
                    k = kernel.shape[0] // 2
                    x0, y0, x1, y1 = max(0, x0 - k), max(0, y0 - k), min(w, x1 + k), \
                        min(h, y1 + k)
                # The tag is drawn on the plain background, blurred, then vignetted.
                part = frame[y0:y1, x0:x1] if self._vignette is None else \
                    self._plain_background[y0:y1, x0:x1].copy()
                shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
                cv2.warpPerspective(bitmap, shift @ H, (x1 - x0, y1 - y0), dst=part,
                                    flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT)
                if kernel is not None:
                    cv2.filter2D(part, -1, kernel, dst=part, borderType=cv2.BORDER_REPLICATE)
                if self._vignette is not None:
                    cv2.multiply(part, self._vignette[y0:y1, x0:x1], dst=frame[y0:y1, x0:x1],
                                 scale=1.0 / 255.0)
        tool = self._tool_polygon()
        self.last_tool_polygon = tool
        if tool is not None:
            grey = float(im.tool_grey)
            if self._vignette is not None:
                u, v = tool.mean(axis=0)
                grey *= float(self._vignette[int(min(max(v, 0), h - 1)),
                                             int(min(max(u, 0), w - 1))]) / 255.0
            cv2.fillConvexPoly(frame, np.round(tool * 16).astype(np.int32), grey, cv2.LINE_AA, 4)
        g = float(gain) if gain is not None else (self._gain() if im.gain_varies else 1.0)
        self.last_gain = g
        if g != 1.0:
            lut = np.clip(np.arange(256) * g + 0.5, 0, 255).astype(np.uint8)
            cv2.LUT(frame, lut, dst=frame)
        if self._has_noise:
            off = int(self._rng.integers(0, self._noise_extra))
            cv2.add(frame, self._noise_pos[off:off + h * w].reshape(h, w), dst=frame)
            cv2.subtract(frame, self._noise_neg[off:off + h * w].reshape(h, w), dst=frame)
        return frame


@dataclass(frozen=True)
class FrameDelaySettings:
    """The delay of :class:`FrameDelay`."""

    delay_frames: int = setting(1, lo=0, hi=1000, unit='frames',
                                doc='frames between capture and delivery')

    def __post_init__(self) -> None:
        validate(self, CameraConfigError)


class FrameDelay:
    """Deliver camera frames ``delay_frames`` frames after their capture (DESIGN §11).

    ``push(stamp_s, item)`` stores a frame captured at ``stamp_s`` and returns the
    ``(stamp_s, item)`` pushed ``delay_frames`` calls earlier, or ``None`` while the line
    fills. ``delay_frames = 0`` passes frames straight through. NumPy arrays are copied on
    push, since :meth:`TagCamera.render` reuses its buffer. The stamp stays the capture
    time, so the consumer sees the true latency.

    Raises:
        CameraConfigError: for a negative or non-integer delay.
    """

    def __init__(self, delay_frames: int = default_of(FrameDelaySettings, 'delay_frames')
                 ) -> None:
        self.delay_frames = FrameDelaySettings(delay_frames).delay_frames
        self._line: list = []

    def push(self, stamp_s: float, item: object) -> Optional[Tuple[float, object]]:
        """Store a frame and return the one due now (or ``None``)."""
        if isinstance(item, np.ndarray):
            item = item.copy()
        self._line.append((float(stamp_s), item))
        if len(self._line) > self.delay_frames:
            return self._line.pop(0)
        return None

    def clear(self) -> None:
        """Drop the frames in flight."""
        self._line.clear()
