"""Virtual camera, image moments (5)-(8) and the q_dot estimator (DESIGN §3)."""

import numpy as np
import pytest
from uam_common.geometry import rot_x, rot_y, rot_z, rot_zyx
from uam_perception.moments import image_moments, MomentsConfig, MomentsConfigError
from uam_perception.rate_estimator import (RateEstimator, RateEstimatorConfig,
                                           RateEstimatorConfigError)
from uam_perception.virtual_camera import camera_to_virtual, corners_to_virtual, ProjectionError

FOCAL = 220.0
K = np.array([[FOCAL, 0.0, 320.0], [0.0, FOCAL, 240.0], [0.0, 0.0, 1.0]])
R_V = rot_zyx(-np.pi / 2, 0.0, np.pi)          # camera looking down (Table I)
SIDE = 0.1


def _tag_corners_w(center):
    h = SIDE / 2
    return np.array(center) + np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])


def _project(points_w, p_cam, r_cam):
    pc = (points_w - p_cam) @ r_cam            # rows: R_cam^T (p - p_cam)
    assert np.all(pc[:, 2] > 0)
    return np.column_stack([K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2],
                            K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]])


def _q_from_pose(p_cam, r_body, r_c, tag_center):
    corners = _project(_tag_corners_w(tag_center), p_cam, r_body @ r_c)
    r_vc = camera_to_virtual(R_V, r_body, r_c)
    vpx = corners_to_virtual(corners, K, None, r_vc, FOCAL)
    return image_moments(vpx, MomentsConfig(focal_px=FOCAL, tag_size_m=SIDE, z_star_m=0.35))


@pytest.mark.parametrize('p_cam', [(0.0, 0.0, 0.35), (0.12, -0.05, 0.5), (-0.2, 0.1, 0.8)])
def test_moments_of_a_level_camera_are_centroid_and_depth(p_cam):
    p_cam = np.array(p_cam)
    tag = np.array([0.03, 0.02, 0.0])
    q = _q_from_pose(p_cam, np.eye(3), R_V, tag)
    np.testing.assert_allclose(q, R_V.T @ (tag - p_cam), atol=1e-6)
    assert q[2] == pytest.approx(p_cam[2], abs=1e-6)


@pytest.mark.parametrize('roll, pitch, yaw', [(0.2, 0.0, 0.0), (0.0, -0.25, 0.0),
                                              (0.15, 0.1, 0.0), (0.1, -0.1, 0.4)])
def test_tilted_camera_gives_the_level_q(roll, pitch, yaw):
    """The virtual camera removes roll and pitch (and, with the IMU yaw, yaw too)."""
    p_cam = np.array([0.1, -0.05, 0.45])
    tag = np.zeros(3)
    level = _q_from_pose(p_cam, np.eye(3), R_V, tag)
    r_body = rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)
    tilted = _q_from_pose(p_cam, r_body, R_V, tag)
    np.testing.assert_allclose(tilted, level, atol=1e-6)
    # without the rotation into V the tilt would show up as centimetres of error
    corners = _project(_tag_corners_w(tag), p_cam, r_body @ R_V)
    raw = image_moments(corners - K[:2, 2], MomentsConfig(FOCAL, SIDE, 0.35))
    assert np.abs(raw - R_V.T @ (tag - p_cam)).max() > 0.01


def test_distortion_is_removed_before_rotation():
    import cv2
    dist = np.array([-0.2, 0.05, 0.0, 0.0, 0.0])
    p_cam = np.array([0.1, 0.05, 0.4])
    pc = (_tag_corners_w(np.zeros(3)) - p_cam) @ R_V
    distorted, _ = cv2.projectPoints(pc, np.zeros(3), np.zeros(3), K, dist)
    vpx = corners_to_virtual(distorted.reshape(-1, 2), K, dist, np.eye(3), FOCAL)
    q = image_moments(vpx, MomentsConfig(FOCAL, SIDE, 0.35))
    np.testing.assert_allclose(q, R_V.T @ -p_cam, atol=1e-5)


def test_bad_moment_inputs_raise():
    cfg = MomentsConfig()
    with pytest.raises(ValueError, match='degenerate'):
        image_moments(np.zeros((4, 2)), cfg)
    with pytest.raises(ValueError, match='finite'):
        image_moments(np.array([[0, 0], [1, np.nan], [2, 2], [0, 3]]), cfg)
    with pytest.raises(ProjectionError):
        corners_to_virtual(np.array([[320.0, 240.0]] * 4), K, None, rot_x(np.pi), FOCAL)
    with pytest.raises(MomentsConfigError, match='tag_size_m'):
        MomentsConfig(tag_size_m=0.0)


def _noisy_track(dt_list, sigma=0.002, seed=0):
    rng = np.random.default_rng(seed)
    t = np.cumsum(dt_list)
    q = np.column_stack([0.05 * t - 0.1, 0.1 * np.sin(t), 0.35 + 0.02 * np.cos(0.5 * t)])
    qd = np.column_stack([np.full_like(t, 0.05), 0.1 * np.cos(t), -0.01 * np.sin(0.5 * t)])
    qdd = np.column_stack([np.zeros_like(t), -0.1 * np.sin(t), -0.005 * np.cos(0.5 * t)])
    return t, q + rng.normal(0, sigma, q.shape), qd, qdd


def _run(est, t, qm, qdd, use_model, drop=()):
    out = []
    for i, ti in enumerate(t):
        acc = qdd[i] if use_model else None
        if i in drop:
            est.predict(ti, acc)
        else:
            est.update(ti, qm[i], acc)
        out.append(est.q_dot)
    return np.array(out)


def test_rate_estimator_follows_known_trajectory():
    t, qm, qd, qdd = _noisy_track(np.full(1000, 0.02))
    # 2 mm measurement noise at 50 Hz. Driven by the model acceleration (11) the filter can
    # trust its prediction (0.1 m/s^2 residual): 5 mm/s; without the model input, 1 cm/s.
    with_model = _run(RateEstimator(RateEstimatorConfig(accel_noise_mps2=0.1)), t, qm, qdd,
                      True)
    without = _run(RateEstimator(RateEstimatorConfig(accel_noise_mps2=0.2)), t, qm, qdd,
                   False)
    rmse_model = np.sqrt(np.mean((with_model[100:] - qd[100:]) ** 2))
    rmse_plain = np.sqrt(np.mean((without[100:] - qd[100:]) ** 2))
    assert rmse_model < 0.005
    assert rmse_plain < 0.01
    assert rmse_model < rmse_plain
    # a finite-difference of the noisy q is far worse: the filter does real work
    fd = np.gradient(qm, t, axis=0)
    assert np.sqrt(np.mean((fd[100:] - qd[100:]) ** 2)) > 3 * rmse_model


def test_rate_estimator_dropped_frames_irregular_dt_and_late_frames():
    rng = np.random.default_rng(1)
    dts = rng.uniform(0.01, 0.04, 800)
    t, qm, qd, qdd = _noisy_track(dts)
    drop = set(range(300, 310)) | set(range(500, 800, 7))
    est = RateEstimator(RateEstimatorConfig(accel_noise_mps2=0.2))
    out = _run(est, t, qm, qdd, True, drop=drop)
    err = np.abs(out - qd)
    assert np.sqrt(np.mean(err[100:] ** 2)) < 0.015
    assert err[300:312].max() < 0.05         # ten dropped frames in a row stay bounded
    n = est.rejected_late
    assert not est.update(t[-1] - 0.01, qm[-1])          # late frame refused, counted
    assert est.rejected_late == n + 1
    assert not est.update(t[-1] + 0.02, np.array([np.nan, 0, 0]))
    assert est.rejected_nonfinite == 1
    assert est.update(t[-1] + 5.0, qm[-1])               # long gap: restart from the frame
    np.testing.assert_allclose(est.q, qm[-1])
    with pytest.raises(RateEstimatorConfigError, match='meas_noise_m'):
        RateEstimatorConfig(meas_noise_m=-1.0)
