"""Fiducial tag detector core (pure OpenCV, no ROS).

Finds one marker of a cv2.aruco dictionary (AprilTag 36h11 by default) in a grayscale
image and returns its four corners, in pixels, in cv2.aruco's order (top-left, top-right,
bottom-right, bottom-left of the marker bitmap). Pixel coordinates follow OpenCV: the
centre of the pixel in column ``j``, row ``i`` is ``(j, i)``.

Tracking: after a detection the next frame is searched first in a region of interest
around the last corners (their bounding box grown by ``roi_margin_px`` plus
``roi_margin_frac`` of its size).

Reacquisition (no track, or a miss in the tracking region): the frame is shrunk by
``reacquire_decimation`` (``cv2.INTER_AREA``, a box average) and searched with one
adaptive-threshold window. Each marker of the wanted id found there, and each of the few
quadrilaterals too small to decode there (a far tag), is scaled back up and searched again
at full resolution with the full search's settings, in a window around it (its bounding
box grown by 2.5 marker cells and a pad, see ``TagDetector.__init__``). Inside that window
the threshold image, the contour and the refinement are the whole frame's, so the corners
are the full search's; the decimated image only says where to look. Only when this finds
nothing is the whole frame searched at full resolution. ``TagDetector.last_path`` says
which path gave the last result.

Corner refinement ``'edge'`` (the default): cv2.aruco's corners sit on the centres of the
contour pixels, about half a pixel inside the true corner, and its ``subpix`` refinement
leaves a bias of 0.2-0.3 px. Here each of the four outer edges of the black border is
located instead: along ``edge_samples`` normals per edge (away from the corners) the
grey-level profile is sampled (bilinear) within the one-cell-wide black border and the
white quiet zone, the sub-pixel crossing of the mid level between dark and white is found,
a straight line is fitted to the crossings (total least squares) and adjacent lines are
intersected. Under a pinhole projection the edges are straight and a symmetric blur does
not move the mid-level crossing, so the result is unbiased. Markers with cells below
``_MIN_EDGE_CELL_PX`` keep cv2.aruco's corners.

The image edge: cv2.aruco's ``minDistanceToBorder`` (3 px by default) is set to 0 here: on
paper_sim renders the default lost every tag whose nearest corner lay within about 1.5
cells of the border (7-30 px; 15 of 400 random frames), all of which are found without
it. The edge refinement samples only pixels inside the image: a normal whose white side
runs off the image takes the white level of the tag's other normals, and one whose
crossing is not inside the image is left out.

No guessed corners: an edge whose crossings are too few (fewer than ``min_edge_frac`` of
``edge_samples``) or not on a straight line (crossings more than ``_INLIER_PX`` off the
line most of them agree on are dropped first, e.g. where the tool hides part of the edge)
is not refined from cv2.aruco's corners but refused, and the frame is a miss whose reason
is in ``last_reason``: ``'occluded'`` (an edge hidden inside the image), ``'at_edge'`` (a
corner or an edge outside the image), ``'left_image'`` (nothing found and the track was
within ``roi_margin_px`` plus a cell of the border: it may have moved out), ``'lost'``
(nothing found, the track was inside the image: hidden, blurred or gone), ``'not_found'``
(nothing found, no track), ``'bad_frame'``. The counts are ``lost_reasons``.

Before a frame is declared a miss it is searched again: tone-mapped when it is badly
exposed (``_search_exposure``), then sharpened (``_search_sharpened``, motion blur). A miss
costs these searches; a detection on the first paths does not.
"""

from dataclasses import dataclass
import math
from typing import Dict, Optional, Tuple

import cv2
import numpy as np
from uam_common.errors import ConfigError
from uam_common.settings import setting, validate

_REFINE = {
    'edge': cv2.aruco.CORNER_REFINE_NONE,
    'none': cv2.aruco.CORNER_REFINE_NONE,
    'subpix': cv2.aruco.CORNER_REFINE_SUBPIX,
    'contour': cv2.aruco.CORNER_REFINE_CONTOUR,
    'apriltag': cv2.aruco.CORNER_REFINE_APRILTAG,
}


# Reacquisition: quadrilaterals the decimated search could not decode are still confirmed
# at full resolution when their cells are below this size, decimated px (under about
# 2.5 px per cell the shrunk bits are too blurred to decode reliably; larger ones that fail
# are not the tag), at most _MAX_UNDECODED of them per frame.
_MIN_DECODE_CELL_PX = 3.0
_MAX_UNDECODED = 8
# The confirmation window: the marker's bounding box grown by this many cells (the quiet
# zone and more) plus a pad (see TagDetector.__init__).
_WINDOW_CELLS = 2.5

# Edge refinement of markers with cells of at least this, px (below: cv2.aruco's corners). On
# 60 paper_sim frames at 0.9 m (24 px tags) 2.0 gave a corner error of 0.12 mean / 0.39 px
# max, 2.5 (the first choice) 0.15 / 1.28 px: the tracking region's cv2.aruco corners of
# a tilted far tag, 0.5 px inside, fell under 2.5 px cells and were kept.
_MIN_EDGE_CELL_PX = 2.0
# The tracking region looks only at quadrilaterals whose perimeter is at least this part of
# the tracked tag's: the threshold image's specks and the bits' blobs are dropped before
# cv2.aruco fits and decodes them (its own bound, 3 % of the region's side, is a 5 px
# perimeter in a 177 px region; on 499 paper_sim regions the bound took cv2.aruco from
# 0.36 to 0.18 ms, same corners). The inner outline of the black border (6/8 of the
# tag's) stays in; a tag that shrank to half its size from one frame to the next is found
# by the searches after a miss.
_ROI_MIN_PERIMETER = 0.5
# Points of each edge profile (odd: the middle one sits on cv2.aruco's edge).
_PROFILE_POINTS = 17
# Edge refinement: a crossing further than this from its edge's fitted line is dropped and
# the line fitted again (the crossings scatter by ~0.05 px with 3 grey levels of noise; one
# near an occluder or a blurred-in dark blob is off by a pixel or more).
_OUTLIER_PX = 0.6
# A crossing within this of the line through two others agrees with them (the consensus of
# ``TagDetector._consensus``).
_INLIER_PX = 0.2
# A frame whose mean grey is outside these is searched again tone-mapped when the full search
# found nothing (``TagDetector._search_exposure``); paper_sim's frames have a mean of 110.
_OVER_EXPOSED = 150.0
_UNDER_EXPOSED = 45.0
# The reasons of a miss (see the module doc), in the order of ``lost_reasons``.
LOST_REASONS = ('occluded', 'at_edge', 'left_image', 'lost', 'not_found', 'bad_frame')

_NEXT = np.array([1, 2, 3, 0])
_PREV = np.array([3, 0, 1, 2])
# (x, y) reversed and multiplied by these: the right-hand (y, -x) and left-hand (-y, x)
# normals of a direction.
_TO_NORMAL = np.array([1.0, -1.0])
_TO_LEFT = np.array([-1.0, 1.0])


def _grown_box(pts: np.ndarray, margin_px: float,
               shape: Tuple[int, int]) -> Tuple[int, int, int, int]:
    """Return ``(x0, y0, x1, y1)``, px: the bounding box of ``pts`` grown, clipped to ``shape``.

    ``x1``, ``y1`` are exclusive; ``shape`` is the image's ``(height, width)``.
    """
    h, w = shape
    xs, ys = pts[:, 0].tolist(), pts[:, 1].tolist()
    return (max(0, int(min(xs) - margin_px)), max(0, int(min(ys) - margin_px)),
            min(w, int(math.ceil(max(xs) + margin_px)) + 1),
            min(h, int(math.ceil(max(ys) + margin_px)) + 1))


def _shortest_side(pts: np.ndarray) -> float:
    """Return the shortest side of the quadrilateral ``pts`` (4, 2), px."""
    xs, ys = pts[:, 0].tolist(), pts[:, 1].tolist()
    return math.sqrt(min((xs[k] - xs[k - 1]) ** 2 + (ys[k] - ys[k - 1]) ** 2
                         for k in range(4)))


class DetectorConfigError(ConfigError):
    """A detector setting is invalid; the message names the field, the value and the range."""


def _odd(name: str, value: int) -> None:
    if value % 2 == 0:
        raise DetectorConfigError(f'{name} = {value!r} must be odd (an adaptive-threshold '
                                  'window)')


@dataclass(frozen=True)
class DetectorConfig:
    """Settings of :class:`TagDetector`.

    Attributes:
        family: cv2.aruco dictionary name, e.g. 'DICT_APRILTAG_36h11'.
        tag_id: id to report, or -1 for the first marker found (below the dictionary size).
        refine: corner refinement, one of 'edge', 'none', 'subpix', 'contour', 'apriltag'.
        edge_samples: normals sampled per edge by the edge refinement, [3, 100].
        subpix_win_px: half window of the sub-pixel refinement, px, [1, 20].
        roi_margin_px: fixed margin of the tracking region, px, [0, 1000].
        roi_margin_frac: margin of the tracking region relative to the tag size, [0, 5].
        track: search around the last detection first.
        min_side_px: smallest accepted marker side, px, [4, 1000].
        thresh_win_min_px, thresh_win_max_px: smallest and largest adaptive-threshold
            window, px, odd, [3, 99], min <= max; windows are tried from the smallest in
            steps of 10 px (cv2.aruco's defaults are (3, 23); two windows halve the search
            time). ``thresh_win_px`` is the pair.
        roi_thresh_win_px: the single adaptive-threshold window used in the tracking region,
            px, odd, [3, 99] (one pass: 2-3x faster; a miss falls back to the full search).
        reacquire_decimation: shrink factor of the reacquisition search, integer [1, 8];
            1 turns it off (a lost track is searched in the full frame at once).
        min_edge_frac: the smallest fraction of the ``edge_samples`` crossings an edge must
            keep on its line to be refined, [0.1, 1]; fewer: the detection is refused as
            occluded or at the edge instead of falling back to cv2.aruco's corners.
        reacquire_thresh_win_px: the single adaptive-threshold window of the reacquisition
            search, in decimated px, odd, [3, 99] (3 found as many tags as 5 or 7 in
            renders with noise up to 12 grey levels and blur up to 1.5 px, at a quarter of
            the cost; the corners come from the full-resolution search anyway).
    """

    family: str = setting('DICT_APRILTAG_36h11', doc='cv2.aruco dictionary of the tag')
    tag_id: int = setting(0, lo=-1, hi=4095, doc='id of the tag to track, -1 = the first one '
                                                 'found')
    refine: str = setting('edge', choices=tuple(_REFINE),
                          doc='corner refinement: edge | none | subpix | contour | apriltag')
    edge_samples: int = setting(12, lo=3, hi=100,
                                doc='normals sampled per edge by the edge refinement')
    min_edge_frac: float = setting(0.34, lo=0.1, hi=1.0, ros=False,
                                   doc="smallest fraction of an edge's crossings on its line "
                                       '(fewer: refused as occluded, not guessed)')
    subpix_win_px: int = setting(4, lo=1, hi=20, unit='px',
                                 doc='half window of the sub-pixel refinement')
    roi_margin_px: float = setting(24.0, lo=0.0, hi=1000.0, unit='px',
                                   doc='fixed margin of the tracking region')
    roi_margin_frac: float = setting(0.5, lo=0.0, hi=5.0,
                                     doc='tracking-region margin relative to the tag size')
    track: bool = setting(True, doc='search around the last detection first')
    min_side_px: float = setting(8.0, lo=4.0, hi=1000.0, unit='px',
                                 doc='smallest accepted tag side')
    thresh_win_min_px: int = setting(5, lo=3, hi=99, unit='px',
                                     doc='smallest adaptive-threshold window (odd)')
    thresh_win_max_px: int = setting(15, lo=3, hi=99, unit='px',
                                     doc='largest adaptive-threshold window (odd)')
    roi_thresh_win_px: int = setting(7, lo=3, hi=99, unit='px', ros=False,
                                     doc='adaptive-threshold window of the tracking region '
                                         '(odd)')
    reacquire_decimation: int = setting(2, lo=1, hi=8,
                                        doc='shrink factor of the search after a lost track '
                                            '(1 = the full-frame search only)')
    reacquire_thresh_win_px: int = setting(3, lo=3, hi=99, unit='px',
                                           doc='adaptive-threshold window of that decimated '
                                               'search (odd)')

    def __post_init__(self) -> None:
        validate(self, DetectorConfigError)
        if not self.family.startswith('DICT_') or not hasattr(cv2.aruco, self.family):
            raise DetectorConfigError(
                f'family = {self.family!r} is not a cv2.aruco dictionary name (DICT_...)')
        n_ids = int(cv2.aruco.getPredefinedDictionary(
            getattr(cv2.aruco, self.family)).bytesList.shape[0])
        if self.tag_id >= n_ids:
            raise DetectorConfigError(
                f'tag_id = {self.tag_id!r} is outside the allowed range [-1, {n_ids - 1}] '
                f'of {self.family}')
        for name in ('thresh_win_min_px', 'thresh_win_max_px', 'roi_thresh_win_px',
                     'reacquire_thresh_win_px'):
            _odd(name, getattr(self, name))
        if self.thresh_win_min_px > self.thresh_win_max_px:
            raise DetectorConfigError(
                f'thresh_win_min_px = {self.thresh_win_min_px} must be <= thresh_win_max_px '
                f'= {self.thresh_win_max_px}')

    @property
    def thresh_win_px(self) -> Tuple[int, int]:
        """Return ``(thresh_win_min_px, thresh_win_max_px)``, px."""
        return (int(self.thresh_win_min_px), int(self.thresh_win_max_px))


class TagDetector:
    """Detect one fiducial per frame, tracking it with a region of interest.

    Counters (read-only use): ``frames``, ``detections``, ``misses``, ``roi_hits`` (found
    in the tracking region), ``decimated_searches`` and ``decimated_hits`` (reacquisition
    searches run and found, see the module doc), ``full_searches`` (full-resolution searches
    of the whole frame), ``exposure_searches`` (badly exposed frames searched again
    tone-mapped, ``_search_exposure``), ``sharpened_searches`` (misses searched again
    sharpened, ``_search_sharpened``), ``wrong_id`` (markers of another id seen at full
    resolution), ``bad_frames`` (images refused as malformed), ``edge_fallbacks`` (markers
    that kept cv2.aruco's corners: cells under 2 px, or no edge with contrast),
    ``lost_reasons`` (misses by reason, ``LOST_REASONS``). ``last_path`` names the path of
    the last detection: 'roi', 'decimated', 'full', 'exposure', 'sharpened', or ``None`` for a
    miss;
    ``last_reason`` the reason of the last miss (module doc), ``None`` for a detection.
    """

    def __init__(self, config: DetectorConfig = DetectorConfig()) -> None:
        if not isinstance(config, DetectorConfig):
            raise DetectorConfigError(f'config = {config!r} must be a DetectorConfig')
        self.config = config
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, config.family))
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = _REFINE[config.refine]
        params.cornerRefinementWinSize = int(config.subpix_win_px)
        params.cornerRefinementMinAccuracy = 0.01
        params.cornerRefinementMaxIterations = 50
        params.adaptiveThreshWinSizeMin = int(config.thresh_win_px[0])
        params.adaptiveThreshWinSizeMax = int(config.thresh_win_px[1])
        params.adaptiveThreshWinSizeStep = 10
        params.minDistanceToBorder = 0   # see the module doc: the image edge
        self._detector = cv2.aruco.ArucoDetector(dictionary, params)
        roi_params = cv2.aruco.DetectorParameters()
        roi_params.cornerRefinementMethod = params.cornerRefinementMethod
        roi_params.cornerRefinementWinSize = params.cornerRefinementWinSize
        roi_params.cornerRefinementMinAccuracy = params.cornerRefinementMinAccuracy
        roi_params.cornerRefinementMaxIterations = params.cornerRefinementMaxIterations
        roi_params.adaptiveThreshWinSizeMin = int(config.roi_thresh_win_px)
        roi_params.adaptiveThreshWinSizeMax = int(config.roi_thresh_win_px)
        roi_params.minDistanceToBorder = 0
        self._roi_params = roi_params
        self._roi_detector = cv2.aruco.ArucoDetector(dictionary, roi_params)
        small_params = cv2.aruco.DetectorParameters()
        small_params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        small_params.adaptiveThreshWinSizeMin = int(config.reacquire_thresh_win_px)
        small_params.adaptiveThreshWinSizeMax = int(config.reacquire_thresh_win_px)
        small_params.minDistanceToBorder = 0
        self._small_detector = cv2.aruco.ArucoDetector(dictionary, small_params)
        # The full search's settings for the confirmation window, its smallest perimeter
        # rescaled per window to the whole frame's in px (cv2.aruco's is relative to the
        # image: a small window would otherwise let dozens of noise specks through). The
        # largest stays relative: 4 window sides bound any marker inside the window, and a
        # larger bound lets the window's own outline in, which hides the marker.
        self._window_params = cv2.aruco.DetectorParameters()
        for name in ('cornerRefinementMethod', 'cornerRefinementWinSize',
                     'cornerRefinementMinAccuracy', 'cornerRefinementMaxIterations',
                     'adaptiveThreshWinSizeMin', 'adaptiveThreshWinSizeMax',
                     'adaptiveThreshWinSizeStep', 'minDistanceToBorder'):
            setattr(self._window_params, name, getattr(params, name))
        self._window_detector = cv2.aruco.ArucoDetector(dictionary, self._window_params)
        sharp_params = cv2.aruco.DetectorParameters()
        for name in ('cornerRefinementMethod', 'cornerRefinementWinSize',
                     'cornerRefinementMinAccuracy', 'cornerRefinementMaxIterations',
                     'adaptiveThreshWinSizeMin', 'adaptiveThreshWinSizeMax',
                     'adaptiveThreshWinSizeStep', 'minDistanceToBorder'):
            setattr(sharp_params, name, getattr(params, name))
        sharp_params.perspectiveRemovePixelPerCell = 8
        sharp_params.perspectiveRemoveIgnoredMarginPerCell = 0.3
        self._sharp_detector = cv2.aruco.ArucoDetector(dictionary, sharp_params)
        self._min_perimeter_rate = float(params.minMarkerPerimeterRate)
        # Confirmation window of a reacquired marker: _WINDOW_CELLS cells plus this pad:
        # the guess's error (2 decimated px), half the largest threshold window (so the
        # threshold image around the marker is the whole frame's) and 5 px to spare. On 261
        # random paper_sim frames 2 cells gave the same result and 1.5 cells lost one tag.
        self._window_pad_px = 2.0 * config.reacquire_decimation + \
            config.thresh_win_px[1] // 2 + 5.0
        self._cells = int(dictionary.markerSize) + 2
        n = int(config.edge_samples)
        self._edge_t = np.linspace(0.15, 0.85, n)
        self._pairs = np.triu_indices(n, 1)
        self._rows = np.arange(4 * n)
        # 17 points across +-reach: the crossing is interpolated linearly between two of
        # them, which biases it by a part of their spacing; on 48 paper_sim frames 17 points
        # gave a mean corner error of 0.044 px, 13 0.048, 9 (the first choice) 0.074.
        self._prof_u = np.linspace(-1.0, 1.0, _PROFILE_POINTS)
        self.edge_fallbacks = 0
        self.exposure_searches = 0
        self.sharpened_searches = 0
        levels = np.arange(256) / 255.0
        self._lut_over = np.round(255.0 * levels ** 2.0).astype(np.uint8)
        self._lut_under = np.round(255.0 * levels ** 0.5).astype(np.uint8)
        self._last: Optional[np.ndarray] = None
        self.frames = 0
        self.detections = 0
        self.misses = 0
        self.roi_hits = 0
        self.decimated_searches = 0
        self.decimated_hits = 0
        self.full_searches = 0
        self.wrong_id = 0
        self.bad_frames = 0
        self.last_path: Optional[str] = None
        self.last_reason: Optional[str] = None
        self.lost_reasons: Dict[str, int] = {r: 0 for r in LOST_REASONS}
        self._refused: Optional[str] = None

    @property
    def stats(self) -> Dict[str, int]:
        """Return the counters as a dict."""
        return {k: getattr(self, k) for k in (
            'frames', 'detections', 'misses', 'roi_hits', 'decimated_searches',
            'decimated_hits', 'full_searches', 'exposure_searches', 'sharpened_searches',
            'wrong_id', 'bad_frames', 'edge_fallbacks')}

    def reset(self) -> None:
        """Forget the tracked corners (the next frame is searched without a track)."""
        self._last = None

    def _fit_lines(self, q: np.ndarray,
                   ok: Optional[np.ndarray]) -> Tuple[np.ndarray, np.ndarray]:
        """Return the total-least-squares line of each edge: centroids (4, 2), directions (4, 2).

        ``q`` (4, S, 2) are the crossings, ``ok`` (4, S) the ones to use (>= 2 per edge),
        ``None`` for all of them.
        """
        if ok is None:
            c = q.sum(axis=1) / q.shape[1]
            r = q - c[:, None, :]
        else:
            w = ok.astype(np.float64)
            c = (q * w[..., None]).sum(axis=1) / ok.sum(axis=1)[:, None]
            r = (q - c[:, None, :]) * w[..., None]
        rx, ry = r[..., 0], r[..., 1]
        sxx, syy, sxy = np.array((rx * rx, ry * ry, rx * ry)).sum(axis=2)
        ang = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
        return c, np.array((np.cos(ang), np.sin(ang))).T

    def _consensus(self, q: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """Return (4, S) the crossings within ``_INLIER_PX`` of each edge's best pair line.

        ``q`` (4, S, 2) are the crossings, px, ``ok`` (4, S) the usable ones.
        """
        i, j = self._pairs
        d = q[:, j, :] - q[:, i, :]                                        # (4, P, 2)
        n = np.stack([-d[..., 1], d[..., 0]], axis=-1)
        n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-9)
        r = ((q[:, None, :, :] - q[:, i, None, :]) * n[:, :, None, :]).sum(-1)  # (4, P, S)
        good = (np.abs(r) <= _INLIER_PX) & ok[:, None, :] & (ok[:, i] & ok[:, j])[..., None]
        # MSAC score: an inlier counts the more the closer it lies, so that of two lines
        # with as many inliers the one through them, not a tilted one, wins.
        score = np.where(good, 1.0 - (r / _INLIER_PX) ** 2, 0.0).sum(axis=2)
        best = np.argmax(score, axis=1)
        return good[np.arange(4), best]

    def _refine_edges(self, gray: np.ndarray,
                      pts: np.ndarray) -> Tuple[Optional[np.ndarray], Optional[str]]:
        """Return ``(corners, None)`` refined by fitting the four outer edges (module doc).

        Returns ``(None, reason)`` with ``reason`` ``'occluded'`` or ``'at_edge'`` when an
        edge keeps too few crossings on its line or a corner falls outside ``gray``, and
        cv2.aruco's corners ``(pts, None)`` for markers with cells under ``_MIN_EDGE_CELL_PX``.

        Written for the tracking path's budget (issue 20): numpy's reductions cost several
        times an element-wise step on arrays this small, so the four corners' scalars are
        Python floats, a tag whose samples all lie inside the image (the common case) skips
        the masks of the image edge, and one whose crossings are all usable skips the
        weights; the arithmetic of the corners is the same either way.
        """
        ab = pts[_NEXT] - pts
        length = np.sqrt(ab[:, 0] * ab[:, 0] + ab[:, 1] * ab[:, 1])
        cell = float(length.sum()) / 4.0 / self._cells
        if cell < _MIN_EDGE_CELL_PX or min(length.tolist()) < 1e-6:
            self.edge_fallbacks += 1
            return pts, None
        h, w = gray.shape
        reach = min(0.7 * cell, 6.0)
        # The normals (d_y, -d_x) of the edge directions d point out of a quadrilateral
        # whose corners run clockwise on the screen (positive shoelace sum, y down), into a
        # counter-clockwise one; cv2.aruco's quadrilaterals are convex, so one sign serves
        # the four edges.
        (x0, y0), (x1, y1), (x2, y2), (x3, y3) = pts.tolist()
        turn = (x0 * y1 - x1 * y0) + (x1 * y2 - x2 * y1) + (x2 * y3 - x3 * y2) + \
            (x3 * y0 - x0 * y3)
        normal = (ab / length[:, None])[:, ::-1] * (_TO_NORMAL if turn >= 0.0 else _TO_LEFT)
        base = pts[:, None, :] + self._edge_t[None, :, None] * ab[:, None, :]  # (4, S, 2)
        offs = reach * self._prof_u  # (M,)
        n_s, n_m = self._edge_t.size, offs.size
        # (4, S, M, 2): base + offs * normal, the products formed once per edge.
        samp = base[:, :, None, :] + (offs[:, None] * normal[:, None, :])[:, None, :, :]
        maps = samp.reshape(4 * n_s, n_m, 2).astype(np.float32)
        prof = cv2.remap(gray, maps, None, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
        half = n_m // 2
        # Every sample lies within ``reach`` of an edge, so inside the corners' bounding box
        # grown by it (and a margin for the float32 rounding of the maps).
        grow = reach + 0.01
        all_in = (min(x0, x1, x2, x3) >= grow and min(y0, y1, y2, y3) >= grow
                  and max(x0, x1, x2, x3) <= w - 1 - grow
                  and max(y0, y1, y2, y3) <= h - 1 - grow)
        if all_in:
            lo = prof[:, :half].min(axis=1)
            hi = prof[:, half + 1:].max(axis=1)
        else:
            inside = ((maps[..., 0] >= 0.0) & (maps[..., 0] <= w - 1) & (maps[..., 1] >= 0.0)
                      & (maps[..., 1] <= h - 1))
            lo = np.where(inside[:, :half], prof[:, :half], np.inf).min(axis=1)
            hi = np.where(inside[:, half + 1:], prof[:, half + 1:], -np.inf).max(axis=1)
            # A normal whose white (or dark) side lies off the image takes the other
            # normals' level; the crossing itself must still be inside the image (below).
            for level in (lo, hi):
                known = np.isfinite(level)
                if not np.all(known):
                    if np.count_nonzero(known) < 3:
                        return None, 'at_edge'
                    level[~known] = np.median(level[known])
        mid = 0.5 * (lo + hi)
        # First index from the dark side at which the profile reaches the mid level.
        idx = np.argmax(prof >= mid[:, None], axis=1)
        rows = self._rows
        i1 = np.maximum(idx, 1)
        i0 = i1 - 1
        v0, v1 = prof[rows, i0], prof[rows, i1]
        ok = ((hi - lo > 20.0) & (idx > 0) & (v1 > v0)).reshape(4, n_s)
        edge_in = None   # per edge: all its crossings inside the image (None: all are)
        if not all_in:
            in_img = (inside[rows, i1] & inside[rows, i0]).reshape(4, n_s)
            ok &= in_img
            edge_in = in_img.all(axis=1)
        frac = (mid - v0) / np.maximum(v1 - v0, 1e-9)
        o_edge = (offs[i0] + frac * (offs[1] - offs[0])).reshape(4, n_s)
        q = base + o_edge[..., None] * normal[:, None, :]  # (4, S, 2)
        need = max(3, int(math.ceil(self.config.min_edge_frac * n_s)))

        def refused(keep: np.ndarray) -> Optional[str]:
            short = keep.sum(axis=1) < need
            if not short.any():
                return None
            # An edge that lost its crossings off the image is at the edge, else hidden.
            return 'at_edge' if edge_in is not None and np.any(short & ~edge_in) else 'occluded'

        every = bool(ok.all())
        if not every:
            short = ok.sum(axis=1) < need
            if short.all() and (edge_in is None or edge_in.all()):
                # No edge has the contrast (a far, blurred or badly exposed tag), none is
                # hidden by anything in particular: cv2.aruco's corners, as for small markers.
                self.edge_fallbacks += 1
                return pts, None
            if short.any():
                return None, refused(ok)
        # The line through the two crossings that most others lie on (all pairs: a tool over
        # part of an edge leaves crossings shifted by less than a pixel that a least-squares
        # fit would follow), then the least-squares line of those, checked once more.
        # A clean edge (every crossing within _INLIER_PX of the least-squares line, the
        # common case) skips the consensus.
        c, t = self._fit_lines(q, None if every else ok)
        res = ((q - c[:, None, :]) * (t[:, ::-1] * _TO_LEFT)[:, None, :]).sum(-1)
        if (np.abs(res).max() > _INLIER_PX) if every else \
                (ok & (np.abs(res) > _INLIER_PX)).any():
            ok &= self._consensus(q, ok)
            why = refused(ok)
            if why is not None:
                return None, why
            c, t = self._fit_lines(q, ok)
            res = ((q - c[:, None, :]) * (t[:, ::-1] * _TO_LEFT)[:, None, :]).sum(-1)
            ok &= np.abs(res) <= _OUTLIER_PX
            why = refused(ok)
            if why is not None:
                return None, why
            c, t = self._fit_lines(q, ok)
        # Corner i = intersection of edge i-1 and edge i: c1 + s t1 = c + u t.
        c1, t1 = c[_PREV], t[_PREV]
        det = t1[:, 1] * t[:, 0] - t1[:, 0] * t[:, 1]
        if min(abs(v) for v in det.tolist()) < 1e-6:
            return None, 'occluded'
        dc = c - c1
        s1 = (dc[:, 1] * t[:, 0] - dc[:, 0] * t[:, 1]) / det
        out = c1 + s1[:, None] * t1
        if max(abs(v) for v in (out - pts).ravel().tolist()) > max(2.0, cell):
            return None, 'occluded'
        (x0, y0), (x1, y1), (x2, y2), (x3, y3) = out.tolist()
        if min(x0, y0, x1, y1, x2, y2, x3, y3) < 0.0 or max(x0, x1, x2, x3) > w - 1 or \
                max(y0, y1, y2, y3) > h - 1:
            return None, 'at_edge'
        return out, None

    def _search(self, gray: np.ndarray, x0: int, y0: int,
                detector: 'cv2.aruco.ArucoDetector',
                refine_gray: Optional[np.ndarray] = None) -> Optional[np.ndarray]:
        """Return the wanted marker's corners found in ``gray`` (+ ``x0, y0``), or None.

        The edges are refined in ``refine_gray`` when given (the frame itself, when
        ``gray`` is a tone-mapped copy), else in ``gray``.
        """
        corners, ids, _ = detector.detectMarkers(gray)
        if ids is None or len(ids) == 0:
            return None
        want = int(self.config.tag_id)
        for c, i in zip(corners, ids.reshape(-1)):
            if want >= 0 and int(i) != want:
                self.wrong_id += 1
                continue
            pts = np.asarray(c, dtype=np.float64).reshape(4, 2)
            if _shortest_side(pts) < self.config.min_side_px:
                continue
            if self.config.refine == 'edge':
                pts, why = self._refine_edges(gray if refine_gray is None else refine_gray, pts)
                if pts is None:
                    self._refused = why
                    continue
            return pts + np.array([x0, y0], dtype=np.float64)
        return None

    def _reacquire(self, gray: np.ndarray) -> Optional[np.ndarray]:
        """Search the decimated frame, then confirm each candidate at full resolution.

        Candidates are the decimated markers of the wanted id, then (at most
        ``_MAX_UNDECODED``) the quadrilaterals the decimated search could not decode because
        their cells are under ``_MIN_DECODE_CELL_PX`` decimated px (a far tag). Returns the
        corners (4, 2) px of the full image, or ``None`` when no candidate is confirmed.
        """
        d = self.config.reacquire_decimation
        h, w = gray.shape
        hs, ws = h // d, w // d
        if min(hs, ws) < 16:
            return None
        self.decimated_searches += 1
        # Crop to a multiple of d so that the scale is exactly d on both axes.
        small = cv2.resize(gray[:hs * d, :ws * d], (ws, hs), interpolation=cv2.INTER_AREA)
        corners, ids, rejected = self._small_detector.detectMarkers(small)
        want = int(self.config.tag_id)
        quads = []
        if ids is not None:
            quads = [c for c, i in zip(corners, ids.reshape(-1)) if want < 0 or int(i) == want]
        undecoded = 0
        for c in rejected:
            q = np.asarray(c, dtype=np.float64).reshape(4, 2)
            cell = float(np.max(np.linalg.norm(q - q[_NEXT], axis=1))) / self._cells
            if cell < _MIN_DECODE_CELL_PX and undecoded < _MAX_UNDECODED:
                quads.append(q)
                undecoded += 1
        for c in quads:
            # Decimated pixel (j, i) covers full pixels [d j, d j + d): centre d j + (d - 1) / 2.
            guess = np.asarray(c, dtype=np.float64).reshape(4, 2) * d + 0.5 * (d - 1)
            side = float(np.max(np.linalg.norm(guess - guess[_NEXT], axis=1)))
            margin = _WINDOW_CELLS * side / self._cells + self._window_pad_px
            x0, y0, x1, y1 = _grown_box(guess, margin, (h, w))
            if x1 - x0 < 16 or y1 - y0 < 16:
                continue
            # The full search's settings: inside the window it sees the same threshold
            # image, contour and refinement as in the whole frame, hence the same corners.
            self._window_params.minMarkerPerimeterRate = \
                self._min_perimeter_rate * max(h, w) / max(x1 - x0, y1 - y0)
            self._window_detector.setDetectorParameters(self._window_params)
            found = self._search(gray[y0:y1, x0:x1], x0, y0, self._window_detector)
            if found is not None:
                return found
        return None

    def _search_exposure(self, img: np.ndarray) -> Optional[np.ndarray]:
        """Search a badly exposed frame again, tone-mapped; return the corners or None.

        Over-exposed (mean grey above ``_OVER_EXPOSED``): a gamma of 2 darkens the greys
        next to white, so that a thin black border that saturation left grey separates the
        bits from the quiet zone again; under-exposed (mean below ``_UNDER_EXPOSED``): a
        gamma of 0.5. cv2.aruco runs on the mapped copy, the edges are refined on the frame
        itself (a curved tone map would move the mid-level crossings).
        """
        mean = float(cv2.mean(img)[0])
        if _UNDER_EXPOSED <= mean <= _OVER_EXPOSED:
            return None
        self.exposure_searches += 1
        lut = self._lut_over if mean > _OVER_EXPOSED else self._lut_under
        return self._search(cv2.LUT(img, lut), 0, 0, self._detector, refine_gray=img)

    def _search_sharpened(self, img: np.ndarray) -> Optional[np.ndarray]:
        """Search the frame again sharpened (the last resort of a miss); corners or None.

        Motion blur smears the bits of a small tag: an unsharp mask (Gaussian of 1 px,
        amount 1) and 8 px per cell in the bit sampling (cv2.aruco: 4) read 27 of 36 far
        tags (24 px) streaked by 4-6 px, against 15 without (AprilTag 3, decimate 2, about
        24). The edges are refined on the frame itself: a symmetric blur and a symmetric
        mask do not move the mid-level crossings.
        """
        self.sharpened_searches += 1
        soft = cv2.GaussianBlur(img, (0, 0), 1.0)
        sharp = cv2.addWeighted(img, 2.0, soft, -1.0, 0.0)
        return self._search(sharp, 0, 0, self._sharp_detector, refine_gray=img)

    def _miss_reason(self, shape: Tuple[int, int]) -> str:
        """Return why this frame is a miss (see the module doc), from the refusals and track."""
        if self._refused is not None:
            return self._refused
        if self._last is None:
            return 'not_found'
        h, w = shape
        size = float(np.max(self._last.max(axis=0) - self._last.min(axis=0)))
        near = self.config.roi_margin_px + size / self._cells
        lo, hi = self._last.min(axis=0), self._last.max(axis=0)
        if lo[0] < near or lo[1] < near or hi[0] > w - 1 - near or hi[1] > h - 1 - near:
            return 'left_image'
        return 'lost'

    def detect(self, gray: np.ndarray) -> Optional[np.ndarray]:
        """Return the tag corners, shape (4, 2) float64 px in cv2.aruco order, or ``None``.

        ``gray`` must be a 2-D uint8 image (a 3-channel BGR image is converted). Malformed
        input returns ``None`` and counts in ``bad_frames``, it never raises. A miss says
        why in ``last_reason`` (counted in ``lost_reasons``).
        """
        self.frames += 1
        self.last_path = None
        self.last_reason = None
        self._refused = None
        img = np.asarray(gray)
        if img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        if img.ndim != 2 or img.dtype != np.uint8 or min(img.shape) < 16:
            self.bad_frames += 1
            self.misses += 1
            self.last_reason = 'bad_frame'
            self.lost_reasons['bad_frame'] += 1
            return None
        found, path = None, None
        if self.config.track and self._last is not None:
            h, w = img.shape
            xs, ys = self._last[:, 0].tolist(), self._last[:, 1].tolist()
            size = max(max(xs) - min(xs), max(ys) - min(ys))
            m = self.config.roi_margin_px + self.config.roi_margin_frac * size
            x0, y0, x1, y1 = _grown_box(self._last, m, (h, w))
            if x1 - x0 >= 16 and y1 - y0 >= 16 and (x1 - x0) * (y1 - y0) < 0.8 * w * h:
                # Quadrilaterals of at least _ROI_MIN_PERIMETER of the tracked tag's
                # perimeter only (cv2.aruco's bound is relative to the region's size).
                perimeter = sum(math.hypot(xs[k] - xs[k - 1], ys[k] - ys[k - 1])
                                for k in range(4))
                self._roi_params.minMarkerPerimeterRate = max(
                    self._min_perimeter_rate,
                    _ROI_MIN_PERIMETER * perimeter / max(x1 - x0, y1 - y0))
                self._roi_detector.setDetectorParameters(self._roi_params)
                found = self._search(img[y0:y1, x0:x1], x0, y0, self._roi_detector)
                if found is not None:
                    self.roi_hits += 1
                    path = 'roi'
        if found is None and self.config.reacquire_decimation > 1:
            found = self._reacquire(img)
            if found is not None:
                self.decimated_hits += 1
                path = 'decimated'
        if found is None:
            self.full_searches += 1
            found = self._search(img, 0, 0, self._detector)
            if found is not None:
                path = 'full'
        if found is None:
            found = self._search_exposure(img)
            if found is not None:
                path = 'exposure'
        if found is None:
            found = self._search_sharpened(img)
            if found is not None:
                path = 'sharpened'
        self.last_path = path
        if found is None:
            self.misses += 1
            self.last_reason = self._miss_reason(img.shape)
            self.lost_reasons[self.last_reason] += 1
        else:
            self.detections += 1
        self._last = found
        return found
