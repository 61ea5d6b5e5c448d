"""Benchmark: tag_detector + image_moments processing per 640x480 frame (cores, no ROS).

Frames are rendered by the scenario's camera along the ``paper_sim`` sliding reference
(pose jitter seeded), then timed per frame:
- decode: the ``sensor_msgs/Image`` payload -> grayscale array (``image_codec``);
- detect: ``TagDetector.detect`` (tracking, as in the node);
- moments: undistort + rotate into V + moments (7) + the q_dot Kalman update;
- total = decode + detect + moments (target: <= 2 ms median).

    python benchmarks/bench_perception.py [--frames N] [--scenario NAME]

Prints each figure with its unit; MISSED beside a figure over its target; always exits 0.
"""

import argparse
import sys
import time

import numpy as np

TARGET_MEDIAN_MS = 2.0


def _poses(scn, n: int, rng: np.random.Generator):
    """Yield camera poses along the sliding reference of the scenario (level body)."""
    traj = scn.mission.trajectory
    r_cam = np.asarray(scn.plant.R_c)
    from uam_perception.geometry import rot_z
    r_wb = rot_z(scn.yaw0_rad)
    for k in range(n):
        q_star = traj.sample(traj.duration_s * k / max(1, n - 1))[0]
        q = q_star + rng.normal(0.0, [0.01, 0.01, 0.005])
        p_cam = scn.p_star_w(q)
        yield p_cam, r_wb @ r_cam, r_wb


def run(frames: int, scenario: str) -> int:
    """Run the benchmark and print its figures; return 0."""
    from uam_perception.detector import DetectorConfig, TagDetector
    from uam_perception.image_codec import decode_gray
    from uam_perception.moments import image_moments
    from uam_perception.rate_estimator import RateEstimator
    from uam_perception.virtual_camera import camera_to_virtual, corners_to_virtual
    from uam_sim.scenario import load_scenario
    from uam_sim.scenario_control import moments_config

    scn = load_scenario(scenario)
    camera = scn.make_camera(0)
    info = camera.camera_info()
    k, dist = np.asarray(info['K']), np.asarray(info['D'])
    cfg = moments_config(scn)
    detector = TagDetector(DetectorConfig(family=scn.camera.tag_family,
                                          tag_id=scn.camera.tag_id))
    estimator = RateEstimator()
    rng = np.random.default_rng(0)
    w, h = scn.camera.width, scn.camera.height
    t_render, t_decode, t_detect, t_moments = [], [], [], []
    misses = 0
    dt = 1.0 / scn.camera_hz
    for i, (p_cam, r_cam, r_wb) in enumerate(_poses(scn, frames, rng)):
        t0 = time.perf_counter()
        payload = camera.render(p_cam, r_cam).tobytes()
        t1 = time.perf_counter()
        gray = decode_gray('mono8', w, h, w, payload)
        t2 = time.perf_counter()
        corners = detector.detect(gray)
        t3 = time.perf_counter()
        if corners is None:
            misses += 1
        else:
            r_vc = camera_to_virtual(scn.R_v, r_wb, np.asarray(scn.plant.R_c))
            vpx = corners_to_virtual(corners, k, dist, r_vc, cfg.focal_px)
            q = image_moments(vpx, cfg)
            estimator.update(i * dt, q, np.zeros(3))
        t4 = time.perf_counter()
        t_render.append(t1 - t0)
        t_decode.append(t2 - t1)
        t_detect.append(t3 - t2)
        t_moments.append(t4 - t3)
    total = np.add(np.add(t_decode, t_detect), t_moments) * 1e3
    print(f'bench_perception: {frames} frames {w}x{h} of {scn.name}, {misses} without a tag')
    st = detector.stats
    print(f'  detector: {st["roi_hits"]} found in the tracking region, '
          f'{st["full_searches"]} full-frame searches')
    for name, values in (('render (sim, not counted)', t_render), ('decode', t_decode),
                         ('detect', t_detect), ('moments + q_dot', t_moments)):
        ms = np.asarray(values) * 1e3
        print(f'  {name:26s} median {np.median(ms):6.3f} ms   p99 {np.percentile(ms, 99):6.3f} ms')
    med = float(np.median(total))
    flag = '' if med <= TARGET_MEDIAN_MS else '   MISSED'
    print(f'  {"total per frame":26s} median {med:6.3f} ms   p99 '
          f'{np.percentile(total, 99):6.3f} ms   (target median <= {TARGET_MEDIAN_MS} ms){flag}')
    return 0


def main(argv=None) -> int:
    """Command-line entry."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--frames', type=int, default=500)
    ap.add_argument('--scenario', default='paper_sim')
    args = ap.parse_args(argv)
    return run(max(10, args.frames), args.scenario)


if __name__ == '__main__':
    sys.exit(main())
