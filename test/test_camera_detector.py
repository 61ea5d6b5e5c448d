"""Render -> detect tests of uam_sim.world.camera and uam_perception.detector."""

import subprocess
import sys

import cv2
import numpy as np
import pytest
from uam_common.geometry import rot_zyx
from uam_perception.detector import DetectorConfig, DetectorConfigError, TagDetector
from uam_sim.world.camera import CameraConfig, CameraConfigError, FrameDelay, TagCamera

R_V_SIM = rot_zyx(-np.pi / 2, 0.0, np.pi)        # looking down (Table I)
R_V_EXP = rot_zyx(-np.pi / 2, 0.0, -np.pi / 2)   # looking forward (Table IV)


def _sim_camera(**kw) -> TagCamera:
    # Tag on the blade at the origin, facing up, upright in the virtual image; no jitter
    # unless asked, so that the rendered corners are the projected truth.
    kw.setdefault('corner_jitter_px', 0.0)
    return TagCamera(CameraConfig(**kw), np.zeros(3), R_V_SIM @ rot_zyx(0.0, 0.0, np.pi), seed=1)


def _random_poses(rng, n, depth=(0.3, 0.7), lateral=0.15, tilt=0.12):
    for _ in range(n):
        q = np.array([rng.uniform(-lateral, lateral), rng.uniform(-lateral, lateral),
                      rng.uniform(*depth)])
        R_cam = R_V_SIM @ rot_zyx(*rng.uniform(-tilt, tilt, 3))
        yield -R_V_SIM @ q, R_cam


def test_project_corners_geometry_and_order():
    cam = _sim_camera()
    # Camera 0.5 m straight above the tag: a centred square of side c s / z = 44 px.
    uv = cam.project_corners(np.array([0.0, 0.0, 0.5]), R_V_SIM)
    half = 220.0 * 0.05 / 0.5
    np.testing.assert_allclose(uv, [[320 - half, 240 - half], [320 + half, 240 - half],
                                    [320 + half, 240 + half], [320 - half, 240 + half]])
    assert cam.project_corners(np.array([0.0, 0.0, -0.5]), R_V_SIM) is None


@pytest.mark.parametrize('blur, noise', [(0.8, 3.0), (1.0, 5.0), (0.6, 2.0)])
def test_render_then_detect_recovers_true_corners(blur, noise):
    cam = _sim_camera(blur_sigma_px=blur, noise_sigma=noise)
    det = TagDetector(DetectorConfig(track=False))
    rng = np.random.default_rng(0)
    errors = []
    for p_cam, R_cam in _random_poses(rng, 25):
        truth = cam.project_corners(p_cam, R_cam)
        if not cam.tag_visible(p_cam, R_cam, margin_px=8.0):
            continue
        found = det.detect(cam.render(p_cam, R_cam))
        assert found is not None
        errors.append(np.max(np.abs(found - truth)))
    assert len(errors) >= 20
    assert max(errors) < 0.5
    # And no half-pixel bias: the mean error is well below the bound.
    assert np.mean(errors) < 0.2


def test_corner_jitter_gives_the_design_noise_floor():
    cam = _sim_camera(corner_jitter_px=CameraConfig().corner_jitter_px)
    det = TagDetector()
    rng = np.random.default_rng(4)
    vs_truth, vs_drawn = [], []
    for p_cam, R_cam in _random_poses(rng, 40, lateral=0.1):
        found = det.detect(cam.render(p_cam, R_cam))
        assert found is not None
        vs_truth.append(found - cam.project_corners(p_cam, R_cam))
        vs_drawn.append(found - cam.last_rendered_corners)
    rms_truth = float(np.sqrt(np.mean(np.square(vs_truth))))
    # DESIGN §11: corner noise >= 0.3 px equivalent; the detector follows what was drawn.
    assert 0.3 <= rms_truth < 0.45
    assert float(np.max(np.abs(vs_drawn))) < 0.5


def test_experiment_geometry_large_focal_length():
    cfg = CameraConfig(focal_px=775.0, tag_size_m=0.08, corner_jitter_px=0.0)
    board_tag_R = R_V_EXP @ rot_zyx(0.0, 0.0, np.pi)
    cam = TagCamera(cfg, np.array([1.0, 0.0, 1.5]), board_tag_R, seed=3)
    det = TagDetector()
    rng = np.random.default_rng(1)
    for _ in range(10):
        q = np.array([rng.uniform(-0.06, 0.06), rng.uniform(-0.04, 0.04), rng.uniform(0.5, 0.8)])
        p_cam = np.array([1.0, 0.0, 1.5]) - R_V_EXP @ q
        R_cam = R_V_EXP @ rot_zyx(*rng.uniform(-0.03, 0.03, 3))
        found = det.detect(cam.render(p_cam, R_cam))
        assert found is not None
        assert np.max(np.abs(found - cam.project_corners(p_cam, R_cam))) < 0.5


def test_tracking_uses_the_roi_and_stays_accurate():
    cam = _sim_camera()
    det = TagDetector()
    for k in range(60):
        t = 0.02 * k
        q = np.array([0.05 * t - 0.1, 0.1 * np.sin(t), 0.35])
        p_cam = -R_V_SIM @ q
        found = det.detect(cam.render(p_cam, R_V_SIM))
        assert found is not None
        assert np.max(np.abs(found - cam.project_corners(p_cam, R_V_SIM))) < 0.5
    assert det.roi_hits >= 58
    assert det.full_searches <= 2
    assert det.stats['detections'] == 60


def test_edge_refinement_takes_the_corners_in_either_order():
    # The outward normals follow the quadrilateral's orientation (cv2.aruco's corners run
    # clockwise on the screen; the refinement must not depend on it).
    cam = _sim_camera()
    det = TagDetector()
    p_cam = -R_V_SIM @ np.array([0.02, -0.01, 0.35])
    r_cam = R_V_SIM @ rot_zyx(0.05, -0.04, 0.03)
    img = cam.render(p_cam, r_cam)
    aruco = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11))
    corners, ids, _ = aruco.detectMarkers(img)
    assert ids is not None and len(ids) == 1
    pts = np.asarray(corners[0], dtype=np.float64).reshape(4, 2)
    cw, why_cw = det._refine_edges(img, pts)
    ccw, why_ccw = det._refine_edges(img, pts[::-1].copy())
    assert why_cw is None and why_ccw is None
    assert det.edge_fallbacks == 0
    np.testing.assert_allclose(ccw[::-1], cw, atol=0.02)
    assert np.max(np.abs(cw - cam.project_corners(p_cam, r_cam))) < 0.3


def test_lost_tag_returns_none_and_counts():
    cam = _sim_camera()
    det = TagDetector()
    assert det.detect(cam.render(np.array([0.0, 0.0, 0.4]), R_V_SIM)) is not None
    # Camera moved far sideways: the tag is out of the image.
    assert det.detect(cam.render(np.array([0.0, 3.0, 0.4]), R_V_SIM)) is None
    # Camera below the blade looking down: the tag is behind it.
    assert det.detect(cam.render(np.array([0.0, 0.0, -0.4]), R_V_SIM)) is None
    # Camera looking up from above: the tag is behind the camera.
    assert det.detect(cam.render(np.array([0.0, 0.0, 0.4]), rot_zyx(0.0, 0.0, 0.0))) is None
    assert det.misses == 3 and det.detections == 1 and det.frames == 4


def test_wrong_id_is_not_reported():
    cam = TagCamera(CameraConfig(tag_id=5, corner_jitter_px=0.0), np.zeros(3),
                    R_V_SIM @ rot_zyx(0.0, 0.0, np.pi))
    img = cam.render(np.array([0.0, 0.0, 0.4]), R_V_SIM)
    det = TagDetector(DetectorConfig(tag_id=0))
    assert det.detect(img) is None
    assert det.wrong_id >= 1
    assert TagDetector(DetectorConfig(tag_id=-1)).detect(img) is not None
    assert TagDetector(DetectorConfig(tag_id=5)).detect(img) is not None


def test_malformed_frames_do_not_raise():
    det = TagDetector()
    assert det.detect(np.zeros((480, 640), np.float32)) is None
    assert det.detect(np.zeros((4, 4), np.uint8)) is None
    assert det.detect(np.zeros((2, 3, 4, 5), np.uint8)) is None
    assert det.bad_frames == 3
    cam = _sim_camera()
    bgr = cv2.cvtColor(cam.render(np.array([0.0, 0.0, 0.4]), R_V_SIM), cv2.COLOR_GRAY2BGR)
    assert det.detect(bgr) is not None


def test_render_is_seeded_and_noisy():
    p, R = np.array([0.05, 0.02, 0.45]), R_V_SIM
    a = _sim_camera().render(p, R).copy()
    b = _sim_camera().render(p, R).copy()
    np.testing.assert_array_equal(a, b)
    cam = _sim_camera()
    c1 = cam.render(p, R).copy()
    c2 = cam.render(p, R).copy()
    diff = c1.astype(float) - c2.astype(float)
    assert 2.0 < diff.std() < 6.0  # two frames of noise sigma 3: std of the difference ~4.2
    assert a.shape == (480, 640) and a.dtype == np.uint8


def test_camera_info_and_config_errors():
    info = _sim_camera().camera_info()
    np.testing.assert_allclose(info['K'], [[220, 0, 320], [0, 220, 240], [0, 0, 1]])
    np.testing.assert_array_equal(info['D'], np.zeros(5))
    assert (info['width'], info['height']) == (640, 480)
    with pytest.raises(CameraConfigError, match='focal_px'):
        CameraConfig(focal_px=-1.0)
    with pytest.raises(CameraConfigError, match='tag_family'):
        CameraConfig(tag_family='DICT_NOPE')
    with pytest.raises(CameraConfigError, match='tag_id'):
        CameraConfig(tag_id=10 ** 6)
    with pytest.raises(DetectorConfigError, match='refine'):
        DetectorConfig(refine='magic')
    with pytest.raises(DetectorConfigError, match='thresh_win_min_px'):
        DetectorConfig(thresh_win_min_px=4)
    with pytest.raises(DetectorConfigError, match='thresh_win_min_px'):
        DetectorConfig(thresh_win_min_px=17)


def test_cores_do_not_import_rclpy():
    code = ('import sys; sys.modules["rclpy"] = None\n'
            'import uam_perception.detector, uam_sim.world.camera, uam_sim.world.plant\n'
            'import uam_sim.world.disturbances, uam_sim.world.scenario\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize('delay', [0, 1, 3])
def test_frame_delay_delivers_frames_late_with_their_capture_stamp(delay):
    line = FrameDelay(delay)
    buf = np.zeros(3)
    out = []
    for k in range(6):
        buf[:] = k
        got = line.push(0.02 * k, buf)
        out.append(got)
    assert out[:delay] == [None] * delay
    for k in range(delay, 6):
        stamp, frame = out[k]
        assert stamp == pytest.approx(0.02 * (k - delay))
        np.testing.assert_array_equal(frame, k - delay)  # copied, not the reused buffer
    with pytest.raises(CameraConfigError, match='delay_frames'):
        FrameDelay(-1)
