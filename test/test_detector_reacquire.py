"""Reacquisition of a lost tag by uam_perception.detector: decimated search, full-res corners.

Deterministic (seeded renders, no jitter, no timing): the costs are measured by
``benchmarks/bench_perception.py``.
"""

import numpy as np
import pytest
from uam_common.geometry import rot_zyx
from uam_perception.detector import DetectorConfig, DetectorConfigError, TagDetector
from uam_sim.world.camera import CameraConfig, TagCamera

R_V_SIM = rot_zyx(-np.pi / 2, 0.0, np.pi)        # looking down (Table I)
# The reacquired corners come from the full search's settings inside a window: they equal
# the full-frame search's (1e-12 px on these renders, <= 0.005 px over 180 random
# paper_sim poses with pixel noise and corner jitter).
SAME_CORNERS_PX = 0.01
# pose name: (q_v = tag position seen from the camera, m; camera tilt rot_zyx, rad)
POSES = {
    'contact': ((0.05, 0.02, 0.35), (0.0, 0.0, 0.0)),             # 63 px tag, centre
    'close_up': ((0.0, 0.01, 0.12), (0.1, 0.05, -0.05)),          # 200 px tag
    'far_standoff': ((-0.1, 0.05, 0.9), (0.05, -0.05, 0.1)),      # 25 px tag
    'left_edge': ((-0.45, 0.0, 0.35), (0.0, 0.0, 0.0)),           # 6 px from the left
    'bottom_right': ((0.445, 0.315, 0.35), (0.0, 0.0, 0.0)),      # 8 px from two edges
    'tilted': ((0.1, -0.05, 0.5), (0.4, 0.15, -0.15)),            # perspective
}


def _camera(**kw) -> TagCamera:
    kw.setdefault('corner_jitter_px', 0.0)
    return TagCamera(CameraConfig(**kw), np.zeros(3), R_V_SIM @ rot_zyx(0.0, 0.0, np.pi), seed=1)


def _pose(name):
    q, tilt = POSES[name]
    return -R_V_SIM @ np.array(q), R_V_SIM @ rot_zyx(*tilt)


def _full_search(img, **kw) -> np.ndarray:
    """Return the corners of the full-resolution whole-frame search (no decimation)."""
    det = TagDetector(DetectorConfig(reacquire_decimation=1, **kw))
    found = det.detect(img)
    assert found is not None
    assert det.last_path == 'full' and det.decimated_searches == 0
    return found


@pytest.mark.parametrize('name', sorted(POSES))
def test_reacquisition_after_reset_gives_the_full_search_corners(name):
    cam = _camera()
    det = TagDetector()
    assert det.detect(cam.render(*_pose('contact'))) is not None   # a track ...
    det.reset()                                                     # ... lost
    p_cam, r_cam = _pose(name)
    img = cam.render(p_cam, r_cam)
    found = det.detect(img)
    assert found is not None
    assert det.last_path == 'decimated'
    assert det.stats['decimated_hits'] == 2 and det.stats['full_searches'] == 0
    np.testing.assert_allclose(found, _full_search(img), atol=SAME_CORNERS_PX)
    truth = cam.project_corners(p_cam, r_cam)
    assert np.max(np.abs(found - truth)) < 0.3


def test_a_miss_in_the_tracking_region_is_reacquired_decimated():
    cam = _camera()
    det = TagDetector()
    assert det.detect(cam.render(*_pose('left_edge'))) is not None
    # The tag jumps across the image: the tracking region misses, the decimated search finds.
    img = cam.render(*_pose('bottom_right'))
    found = det.detect(img)
    assert det.last_path == 'decimated'
    assert det.roi_hits == 0 and det.full_searches == 0 and det.decimated_hits == 2
    np.testing.assert_allclose(found, _full_search(img), atol=SAME_CORNERS_PX)
    assert det.detect(img) is not None and det.last_path == 'roi'


@pytest.mark.parametrize('decimation', [2, 3, 4])
def test_other_decimations_give_the_same_corners(decimation):
    # 3 does not divide 640: the frame is cropped to a multiple before shrinking.
    cam = _camera()
    det = TagDetector(DetectorConfig(reacquire_decimation=decimation))
    for name in ('close_up', 'contact', 'bottom_right'):
        img = cam.render(*_pose(name))
        det.reset()
        found = det.detect(img)
        assert det.last_path == 'decimated', name
        np.testing.assert_allclose(found, _full_search(img), atol=SAME_CORNERS_PX)


@pytest.mark.parametrize('refine', ['subpix', 'none'])
def test_other_refinements_give_the_same_corners(refine):
    cam = _camera()
    det = TagDetector(DetectorConfig(refine=refine))
    for name in ('close_up', 'far_standoff', 'tilted'):
        img = cam.render(*_pose(name))
        det.reset()
        found = det.detect(img)
        assert det.last_path == 'decimated', name
        np.testing.assert_allclose(found, _full_search(img, refine=refine),
                                   atol=SAME_CORNERS_PX)


@pytest.mark.parametrize('noise, texture', [(3.0, 12.0), (8.0, 40.0), (0.0, 0.0)])
def test_no_false_detection_without_a_tag_and_the_fallback_is_counted(noise, texture):
    cam = _camera(noise_sigma=noise, background_texture=texture)
    det = TagDetector()
    p_cam, _ = _pose('contact')
    # Camera looking up, away from the tag: background and noise only.
    for k in range(5):
        assert det.detect(cam.render(p_cam, rot_zyx(0.1 * k, 0.0, 0.0))) is None
        assert det.last_path is None
    assert det.decimated_searches == 5 and det.decimated_hits == 0
    assert det.full_searches == 5 and det.misses == 5


def test_another_id_is_not_reacquired():
    cam = TagCamera(CameraConfig(tag_id=5, corner_jitter_px=0.0), np.zeros(3),
                    R_V_SIM @ rot_zyx(0.0, 0.0, np.pi))
    det = TagDetector(DetectorConfig(tag_id=0))
    assert det.detect(cam.render(*_pose('contact'))) is None
    assert det.decimated_hits == 0 and det.full_searches == 1 and det.wrong_id >= 1


def test_decimation_one_searches_the_full_frame():
    det = TagDetector(DetectorConfig(reacquire_decimation=1))
    assert det.detect(_camera().render(*_pose('contact'))) is not None
    assert det.last_path == 'full' and det.decimated_searches == 0 and det.full_searches == 1


@pytest.mark.parametrize('field, value', [
    ('reacquire_decimation', 0), ('reacquire_decimation', 9), ('reacquire_decimation', 2.0),
    ('reacquire_decimation', True), ('reacquire_thresh_win_px', 4),
    ('reacquire_thresh_win_px', 1), ('reacquire_thresh_win_px', 101),
    ('reacquire_thresh_win_px', '5'),
])
def test_bad_reacquisition_settings_name_the_field(field, value):
    with pytest.raises(DetectorConfigError, match=field):
        DetectorConfig(**{field: value})
