"""The detector under a flight's image conditions: the edge, motion blur, exposure, occlusion.

Synthetic frames from the project's renderer (``uam_sim.world.camera.TagCamera``, paper_sim's
optics: blur 0.8 px, noise 3 grey levels, no corner jitter so the drawn corners are the
projected truth), each condition set explicitly; corners asserted against the geometry.
Deterministic (seeded, no timing): the comparison with AprilTag 3 and cv2.aruco is
``benchmarks/bench_detectors.py``.
"""

from dataclasses import replace

import numpy as np
import pytest
from uam_common.geometry import rot_zyx
from uam_perception.detector import DetectorConfig, DetectorConfigError, LOST_REASONS, \
    TagDetector
from uam_sim.world.camera import CameraConfig, CameraConfigError, IMAGING_OFF, ImagingConfig, \
    motion_kernel, TagCamera

R_V_SIM = rot_zyx(-np.pi / 2, 0.0, np.pi)        # looking down (Table I)
F_PX, W, H, S_M = 220.0, 640, 480, 0.1
# Corner error bounds (px, the largest of the four corners) against the drawn corners: on
# these renders the edge cases measured 0.08-0.29 px, near the border as far from it (the
# 147 px tag's 0.2 px is the renderer's, at 30 px too); over-exposure saturates the white
# side of each edge, which moves its mid-level crossing into the dark: at a gain of 2 to where
# the unsaturated profile is at 25 %, 0.67 sigma = 0.57 px per edge (sigma 0.85 px), 0.81 px
# at a corner (two edges), 1.02 px measured on the 147 px tag (AprilTag 3 on such frames:
# up to 1.08 px, bench_detectors.py).
ERR_PX = 0.35
ERR_OVER_EXPOSED_PX = 1.15
# Small tags streaked by several px (44 px by up to 6 px, 24 px by up to 4 px): the edge
# profiles no longer reach the plateaus of the one-cell border; 0.36 and 0.52 px measured
# (AprilTag 3 on such frames: see the benchmark).
ERR_BLURRED_SMALL_PX = 0.7


def _camera(imaging: ImagingConfig = IMAGING_OFF, seed: int = 1) -> TagCamera:
    cfg = CameraConfig(corner_jitter_px=0.0, imaging=imaging)
    return TagCamera(cfg, np.zeros(3), R_V_SIM @ rot_zyx(0.0, 0.0, np.pi), seed=seed)


def _pose(q_v, tilt=(0.0, 0.0, 0.0)):
    """Return the camera pose that sees the tag at ``q_v`` (m, camera x right, y down)."""
    return -R_V_SIM @ np.asarray(q_v, dtype=float), R_V_SIM @ rot_zyx(*tilt)


def _edge_pose(side: str, margin_px: float, q_z: float):
    """Return the pose whose nearest corner lies ``margin_px`` from the ``side`` border."""
    half = S_M / 2.0
    q = [0.0, 0.0, q_z]
    if side == 'left':
        q[0] = (margin_px - W / 2.0) * q_z / F_PX + half
    elif side == 'right':
        q[0] = (W - 1 - margin_px - W / 2.0) * q_z / F_PX - half
    elif side == 'top':
        q[1] = (margin_px - H / 2.0) * q_z / F_PX + half
    else:
        q[1] = (H - 1 - margin_px - H / 2.0) * q_z / F_PX - half
    return _pose(q)


def _err(found, cam) -> float:
    return float(np.max(np.linalg.norm(found - cam.last_rendered_corners, axis=1)))


@pytest.mark.parametrize('q_z', [0.15, 0.35, 0.9])          # tag sides 147, 63, 24 px
@pytest.mark.parametrize('side', ['left', 'right', 'top', 'bottom'])
def test_tag_near_the_image_edge_is_found_with_unbiased_corners(side, q_z):
    cam = _camera()
    for margin in (2.0, 4.0, 8.0, 16.0, 30.0):
        p, r = _edge_pose(side, margin, q_z)
        img = cam.render(p, r)
        drawn = cam.last_rendered_corners
        near = min(drawn[:, 0].min(), drawn[:, 1].min(), W - 1 - drawn[:, 0].max(),
                   H - 1 - drawn[:, 1].max())
        assert near == pytest.approx(margin, abs=0.01)
        for track in (False, True):        # after reset(), then with the track
            det = TagDetector()
            if track:
                assert det.detect(img) is not None
            found = det.detect(img)
            assert found is not None, (side, q_z, margin, det.last_reason)
            assert _err(found, cam) <= ERR_PX, (side, q_z, margin, track)


def test_tag_leaving_the_image_is_reported_not_guessed():
    cam = _camera()
    det = TagDetector()
    assert det.detect(cam.render(*_edge_pose('left', 10.0, 0.35))) is not None
    # Half of the tag beyond the left border: no corners, the reason says where it went.
    assert det.detect(cam.render(*_pose((-0.5, 0.0, 0.35)))) is None
    assert det.last_reason in ('left_image', 'at_edge')
    assert det.lost_reasons[det.last_reason] == 1
    # Gone altogether, no track any more: nothing seen.
    assert det.detect(cam.render(*_pose((-2.0, 0.0, 0.35)))) is None
    assert det.last_reason == 'not_found'
    assert sum(det.lost_reasons.values()) == det.misses == 2
    assert set(det.lost_reasons) == set(LOST_REASONS)


@pytest.mark.parametrize('q_z,max_streak_px',
                         [(0.15, 8.0), (0.35, 8.0), (0.5, 6.0), (0.9, 4.0)])
def test_motion_blurred_tag_is_found_at_its_mid_exposure_corners(q_z, max_streak_px):
    cam = _camera()
    rng = np.random.default_rng(3)
    for length in np.linspace(1.0, max_streak_px, 4):
        a = rng.uniform(0.0, 2.0 * np.pi)
        streak = length * np.array([np.cos(a), np.sin(a)])
        q = (rng.uniform(-0.3, 0.3) * q_z, rng.uniform(-0.3, 0.3) * q_z, q_z)
        img = cam.render(*_pose(q, rng.uniform(-0.1, 0.1, 3)), streak_px=streak)
        np.testing.assert_allclose(cam.last_streak_px, streak)
        det = TagDetector()
        found = det.detect(img)
        assert found is not None, (q_z, length, det.last_reason)
        bound = ERR_BLURRED_SMALL_PX if q_z >= 0.5 else ERR_PX
        assert _err(found, cam) <= bound, (q_z, length)


def test_motion_blur_comes_from_the_motion_between_frames():
    im = replace(IMAGING_OFF, exposure_s=0.004, frame_rate_hz=50.0)
    cam = _camera(im)
    cam.render(*_pose((0.0, 0.0, 0.35)))
    assert np.all(cam.last_streak_px == 0.0)             # no previous frame: no motion
    cam.render(*_pose((0.01, 0.0, 0.35)))                 # 1 cm in 20 ms at 0.35 m
    moved = F_PX * 0.01 / 0.35
    np.testing.assert_allclose(cam.last_streak_px, [moved * 0.004 * 50.0, 0.0], atol=1e-9)
    cam.new_view()
    cam.render(*_pose((0.02, 0.0, 0.35)))
    assert np.all(cam.last_streak_px == 0.0)
    k = motion_kernel(np.array([5.0, 0.0]))
    assert k.shape == (9, 9) and abs(float(k.sum()) - 1.0) < 1e-6
    np.testing.assert_allclose(k[4], k[4][::-1], atol=1e-6)    # centred: no shift
    assert np.count_nonzero(k.sum(axis=1) > 1e-6) == 1         # along the streak only
    assert motion_kernel(np.array([0.1, 0.0])) is None


@pytest.mark.parametrize('gain', [0.35, 0.5, 0.7, 1.3, 1.6, 2.0])
def test_badly_exposed_tag_is_found(gain):
    cam = _camera()
    rng = np.random.default_rng(int(gain * 100))
    for q_z in (0.15, 0.35, 0.5, 0.9):
        q = (rng.uniform(-0.4, 0.4) * q_z, rng.uniform(-0.4, 0.4) * q_z, q_z)
        img = cam.render(*_pose(q, rng.uniform(-0.1, 0.1, 3)), gain=gain)
        assert cam.last_gain == gain
        det = TagDetector()
        found = det.detect(img)
        assert found is not None, (gain, q_z, det.last_reason)
        bound = ERR_PX if gain < 1.0 else ERR_OVER_EXPOSED_PX
        assert _err(found, cam) <= bound, (gain, q_z)


def test_vignetted_tag_in_the_image_corner_is_found():
    cam = _camera(replace(IMAGING_OFF, vignetting=0.6))
    plain = _camera()
    p, r = _pose((0.21, 0.14, 0.35))                      # near the bottom-right corner
    img = cam.render(p, r)
    ref = plain.render(p, r)
    assert float(img[470, 630]) < 0.6 * float(ref[470, 630])   # the corner is darker
    assert abs(int(img[240, 320]) - int(ref[240, 320])) <= 1    # the centre is not
    found = TagDetector().detect(img)
    assert found is not None and _err(found, cam) <= ERR_PX


def _tool_over(q_v, offset, direction, width_m=0.03) -> ImagingConfig:
    """Return a tool whose tip lies at ``offset`` (m, camera frame) from the tag centre."""
    centre = np.asarray(q_v, dtype=float)
    d = np.array([np.cos(direction), np.sin(direction), 0.0])
    tip = centre + offset * d + np.array([0.0, 0.0, -0.02])
    root = tip + 0.3 * d + np.array([0.0, 0.0, -0.15])
    return replace(IMAGING_OFF, tool_width_m=width_m, tool_root_c=tuple(root),
                   tool_tip_c=tuple(tip))


def test_partly_occluded_tag_gives_true_corners_or_a_reason_never_a_guess():
    q_v = (0.02, 0.01, 0.35)
    rng = np.random.default_rng(5)
    refused = found_n = 0
    for k in range(24):
        im = _tool_over(q_v, rng.uniform(0.045, 0.08), rng.uniform(0.0, 2.0 * np.pi))
        cam = _camera(im, seed=k)
        img = cam.render(*_pose(q_v))
        assert cam.last_tool_polygon is not None
        det = TagDetector()
        found = det.detect(img)
        if found is None:
            refused += 1
            assert det.last_reason in ('occluded', 'not_found'), det.last_reason
        else:
            found_n += 1
            assert _err(found, cam) <= ERR_PX + 0.1, k
    assert found_n > 0 and refused > 0


def test_imaging_settings_are_validated_and_off_renders_the_plain_model():
    with pytest.raises(CameraConfigError, match='vignetting'):
        ImagingConfig(vignetting=1.5)
    with pytest.raises(CameraConfigError, match='exposure_s'):
        ImagingConfig(exposure_s=-1.0)
    with pytest.raises(CameraConfigError, match='imaging'):
        CameraConfig(imaging=3)
    with pytest.raises(DetectorConfigError, match='min_edge_frac'):
        DetectorConfig(min_edge_frac=0.0)
    assert CameraConfig().imaging == IMAGING_OFF
    assert CameraConfig(imaging={'vignetting': 0.2}).imaging.vignetting == 0.2
    p, r = _pose((0.0, 0.0, 0.35))
    a = _camera().render(p, r).copy()
    b = _camera(replace(IMAGING_OFF, gain_drift_period_s=5.0)).render(p, r).copy()
    np.testing.assert_array_equal(a, b)


def test_flight_gain_drifts_and_steps_seeded():
    im = ImagingConfig(gain_drift=0.1, gain_drift_period_s=2.0, gain_step_rate_hz=2.0,
                       gain_step=0.3, gain_recover_s=0.2, vignetting=0.0, exposure_s=0.0)
    gains = []
    for seed in (4, 4, 5):
        cam = _camera(im, seed=seed)
        g = []
        for _ in range(200):
            cam.render(*_pose((0.0, 0.0, 0.35)))
            g.append(cam.last_gain)
        gains.append(np.array(g))
    np.testing.assert_array_equal(gains[0], gains[1])
    assert not np.array_equal(gains[0], gains[2])
    assert gains[0].min() < 0.85 and gains[0].max() > 1.15     # drift and steps
    jumps = np.abs(np.diff(gains[0]))
    assert jumps.max() > 0.15 and np.median(jumps) < 0.02     # steps, else a slow drift
