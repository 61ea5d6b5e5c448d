"""Benchmark: tag_detector + image_moments processing per 640x480 frame (cores, no ROS).

Frames are rendered by the scenario's camera along the ``paper_sim`` sliding reference
(pose jitter seeded), then timed per frame:
- decode: the ``sensor_msgs/Image`` payload -> grayscale array (``image_codec``);
- detect: ``TagDetector.detect`` (tracking, as in the node);
- moments: undistort + rotate into V + moments (7) + the q_dot Kalman update;
- total = decode + detect + moments (target: <= 2 ms median).

Then the detector alone on frames rendered at several distances (close range, the contact
depth, the stand-off, the far start), random lateral offsets and tilts, each frame timed
``--repeats`` times on three paths:
- track: ``detect`` with the track of the same frame (the tracking region);
- reacquire: ``detect`` after ``reset()`` (decimated search + full-resolution window);
- full: ``detect`` after ``reset()`` with ``reacquire_decimation=1`` (the whole frame at
  full resolution, the fallback), for comparison;
with the corner error of each path against the corners the renderer drew (px, max and
RMS of the corner distance) and the reacquisition target (<= 4 ms median per frame).

Then, with ``--baseline FILE`` (a ``detector.py`` of another revision, e.g. ``git show
main:src/uam_perception/uam_perception/detector.py > /tmp/detector_main.py``): this
checkout's ``TagDetector.detect`` against that one on the same sequence, interleaved (the
order alternates per pass, so that a load change on the shared machine hits both alike),
``--repeats`` passes: thread CPU and wall time per frame (median, p90) with the load
average, and the largest corner difference between the two on the sequence and on the
reacquisition poses' three paths (0 px: the same corners).

With ``--node``: the ``tag_detector`` node's image callback in-process (rclpy, no
executor: ``TagDetectorNode._on_image`` called with each sequence frame as a
``sensor_msgs/Image``, stamped now): its thread CPU per frame (median, p90) and the
shell's own part (the callback minus ``TagDetector.detect``).

With ``--threads``: the detector with OpenCV on one thread against OpenCV's default (one
per core), interleaved passes over the sequence at the camera's rate (a sleep between
frames, as in the node): the process CPU per frame over the whole pass (the sleeps
included: an idle OpenCV worker spins after each frame, outside ``detect``), the wall time
per frame (median, p99) and the corners' largest difference between the two.

Last, misses and corner error per image condition (``bench_detectors.py``'s frames: the
edge, motion blur, exposure, vignetting, tool occlusion, the flight's terms), the detector
after ``reset()``, with the target mean corner error <= 0.1 px where the optics alone are
at work (centred, edge, vignetting, flight); ``bench_detectors.py`` compares the same
frames with AprilTag 3 and cv2.aruco.

    python benchmarks/bench_perception.py [--frames N] [--scenario NAME] [--poses N]
                                          [--repeats N] [--baseline FILE] [--node]
                                          [--threads]

Prints each figure with its unit; MISSED beside a figure over its target; always exits 0.
"""

import argparse
from dataclasses import asdict
import importlib.util
import os
import sys
import time

import numpy as np

TARGET_MEDIAN_MS = 2.0
TARGET_ERROR_PX = 0.1
ERROR_TARGET_CONDITIONS = ('centred', 'edge', 'vignetting', 'flight')
REACQUIRE_TARGET_MEDIAN_MS = 4.0
# Distance groups of the reacquisition figures: (name, depth q_z of the tag, m).
DEPTHS = (('close 0.15 m', 0.15), ('contact 0.35 m', 0.35), ('stand-off 0.5 m', 0.5),
          ('far start 0.9 m', 0.9))
PATHS = ('track', 'reacquire', 'full')


def _poses(scn, n: int, rng: np.random.Generator):
    """Yield camera poses along the sliding reference of the scenario (level body)."""
    traj = scn.mission.trajectory
    r_cam = np.asarray(scn.plant.R_c)
    from uam_common.geometry import rot_z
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
    from uam_sim.world.scenario import load_scenario
    from uam_sim.world.scenario_control import moments_config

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
    t_render, t_decode, t_detect, t_moments, cpu_detect = [], [], [], [], []
    misses = 0
    dt = 1.0 / scn.camera_hz
    for i, (p_cam, r_cam, r_wb) in enumerate(_poses(scn, frames, rng)):
        camera.new_view()   # the pose jitter is not motion: no motion blur from it
        t0 = time.perf_counter()
        payload = camera.render(p_cam, r_cam).tobytes()
        t1 = time.perf_counter()
        gray = decode_gray('mono8', w, h, w, payload)
        t2, c2 = time.perf_counter(), time.thread_time()
        corners = detector.detect(gray)
        t3 = time.perf_counter()
        cpu_detect.append(time.thread_time() - c2)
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
    print(f'  detector: {st["roi_hits"]} found in the tracking region, {st["decimated_hits"]} '
          f'reacquired decimated, {st["full_searches"]} full-frame searches')
    for name, values in (('render (sim, not counted)', t_render), ('decode', t_decode),
                         ('detect', t_detect), ('moments + q_dot', t_moments)):
        ms = np.asarray(values) * 1e3
        print(f'  {name:26s} median {np.median(ms):6.3f} ms   p99 {np.percentile(ms, 99):6.3f} ms')
    ms = np.asarray(cpu_detect) * 1e3
    print(f'  {"detect, thread CPU":26s} median {np.median(ms):6.3f} ms   p90 '
          f'{np.percentile(ms, 90):6.3f} ms')
    med = float(np.median(total))
    flag = '' if med <= TARGET_MEDIAN_MS else '   MISSED'
    print(f'  {"total per frame":26s} median {med:6.3f} ms   p99 '
          f'{np.percentile(total, 99):6.3f} ms   (target median <= {TARGET_MEDIAN_MS} ms){flag}')
    return 0


def _reacquire_poses(scn, camera, q_z: float, n: int, rng: np.random.Generator):
    """Yield ``(frame copy, drawn corners)`` at depth ``q_z``: random offsets and tilts."""
    from uam_common.geometry import rot_z, rot_zyx
    r_cam0 = rot_z(scn.yaw0_rad) @ np.asarray(scn.plant.R_c)
    half_u = 0.5 * scn.camera.width / scn.camera.focal_px
    half_v = 0.5 * scn.camera.height / scn.camera.focal_px
    made = 0
    while made < n:
        q = np.array([rng.uniform(-0.8, 0.8) * half_u * q_z,
                      rng.uniform(-0.8, 0.8) * half_v * q_z, q_z])
        r_cam = r_cam0 @ rot_zyx(*rng.uniform(-0.1, 0.1, 3))
        camera.new_view()   # unrelated poses: no motion blur from the jump
        frame = camera.render(scn.p_star_w(q), r_cam)
        drawn = camera.last_rendered_corners
        if drawn is None or not camera.corners_visible(drawn, 4.0):
            continue
        made += 1
        yield frame.copy(), drawn


def _timed(detector, frame: np.ndarray, reset: bool):
    """Return ``(seconds, corners, path)`` of one ``detect`` (after ``reset()`` if asked)."""
    if reset:
        detector.reset()
    t0 = time.perf_counter()
    corners = detector.detect(frame)
    return time.perf_counter() - t0, corners, detector.last_path


def _ms(values) -> str:
    ms = np.asarray(values) * 1e3
    return f'{np.median(ms):6.2f} /{np.percentile(ms, 90):6.2f}'


def run_reacquire(scenario: str, poses: int, repeats: int) -> int:
    """Time tracking, reacquisition and the full-frame search; print them; return 0."""
    from uam_perception.detector import DetectorConfig, TagDetector
    from uam_sim.world.scenario import load_scenario

    scn = load_scenario(scenario)
    camera = scn.make_camera(0)
    cfg = DetectorConfig(family=scn.camera.tag_family, tag_id=scn.camera.tag_id)
    det = TagDetector(cfg)
    full = TagDetector(DetectorConfig(family=cfg.family, tag_id=cfg.tag_id,
                                      reacquire_decimation=1))
    rng = np.random.default_rng(1)
    times = {k: [] for k in PATHS}
    errors = {k: [] for k in PATHS}
    paths = {k: {} for k in PATHS}
    print(f'reacquisition: {len(DEPTHS)} distances x {poses} poses of {scn.name}, '
          f'{scn.camera.width}x{scn.camera.height}, each timed {repeats} times; '
          f'decimation {cfg.reacquire_decimation}')
    print(f'  {"distance":16s} {"tag px":>6s}   ms median / p90:  {"track":>13s} '
          f'{"reacquire":>13s} {"full":>13s}   reacquire')
    for name, q_z in DEPTHS:
        group = {k: [] for k in PATHS}
        for frame, drawn in _reacquire_poses(scn, camera, q_z, poses, rng):
            det.reset()
            det.detect(frame)  # the track of the first 'track' timing; 'reacquire' renews it
            for _ in range(repeats):
                # Interleaved, so that a load change on the machine hits the three alike.
                for key, detector, reset in (('track', det, False), ('reacquire', det, True),
                                             ('full', full, True)):
                    dt, corners, path = _timed(detector, frame, reset)
                    group[key].append(dt)
                    paths[key][path] = paths[key].get(path, 0) + 1
                    if corners is not None:
                        errors[key].append(np.linalg.norm(corners - drawn, axis=1))
        med = np.median(group['reacquire']) * 1e3
        flag = 'met' if med <= REACQUIRE_TARGET_MEDIAN_MS else 'MISSED'
        side = scn.camera.focal_px * scn.camera.tag_size_m / q_z
        print(f'  {name:16s} {side:6.0f}   {"":17s}{_ms(group["track"])} '
              f'{_ms(group["reacquire"])} {_ms(group["full"])}   {flag}')
        for k in PATHS:
            times[k] += group[k]
    print(f'  {"all":16s} {"":6s}   {"":17s}{_ms(times["track"])} {_ms(times["reacquire"])} '
          f'{_ms(times["full"])}')
    for k in PATHS:
        err = np.concatenate(errors[k]) if errors[k] else np.array([np.nan])
        counts = ', '.join(f'{p} {n}' for p, n in sorted(paths[k].items(), key=str))
        print(f'  {k:9s} corner error vs drawn: max {np.max(err):5.3f} px, RMS '
              f'{np.sqrt(np.mean(err ** 2)):5.3f} px   paths: {counts}')
    med = float(np.median(times['reacquire'])) * 1e3
    flag = 'met' if med <= REACQUIRE_TARGET_MEDIAN_MS else 'MISSED'
    print(f'  reacquisition after reset(): median {med:.2f} ms '
          f'(target median <= {REACQUIRE_TARGET_MEDIAN_MS} ms) {flag}; full-frame search '
          f'median {np.median(times["full"]) * 1e3:.2f} ms')
    return 0


def _load_detector(path: str):
    """Return the module of the ``detector.py`` at ``path`` (another revision's)."""
    spec = importlib.util.spec_from_file_location('baseline_detector', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _corner_diff(a, b) -> float:
    """Return the largest corner difference of two results, px (inf: one of them missed)."""
    if a is None or b is None:
        return 0.0 if a is None and b is None else float('inf')
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))))


def run_baseline(path: str, frames: int, scenario: str, poses: int, repeats: int) -> int:
    """Time this checkout's detector against the one at ``path``, interleaved; return 0."""
    from uam_perception import detector as this
    from uam_sim.world.scenario import load_scenario

    base = _load_detector(path)
    scn = load_scenario(scenario)
    camera = scn.make_camera(0)
    cfg = this.DetectorConfig(family=scn.camera.tag_family, tag_id=scn.camera.tag_id)
    dets = {'this': this.TagDetector(cfg),
            'baseline': base.TagDetector(base.DetectorConfig(**asdict(cfg)))}
    seq = []
    for p_cam, r_cam, _ in _poses(scn, frames, np.random.default_rng(0)):
        camera.new_view()
        seq.append(camera.render(p_cam, r_cam).copy())
    cpu = {k: [] for k in dets}
    wall = {k: [] for k in dets}
    worst = {'sequence': 0.0}
    load0 = os.getloadavg()
    for rep in range(repeats):
        order = ('this', 'baseline') if rep % 2 == 0 else ('baseline', 'this')
        for frame in seq:
            found = {}
            for k in order:
                t0, c0 = time.perf_counter(), time.thread_time()
                found[k] = dets[k].detect(frame)
                cpu[k].append(time.thread_time() - c0)
                wall[k].append(time.perf_counter() - t0)
            worst['sequence'] = max(worst['sequence'],
                                    _corner_diff(found['this'], found['baseline']))
    load1 = os.getloadavg()
    print(f'baseline {path}: TagDetector.detect on {frames} frames of {scn.name} (tracking), '
          f'{repeats} interleaved passes; load average {load0[0]:.2f} before, {load1[0]:.2f} '
          f'after')
    print(f'  {"":9s} {"thread CPU median / p90":>24s} {"wall median / p90":>20s}   paths')
    for k, det in dets.items():
        paths = f'{det.roi_hits} in the tracking region of {det.frames}'
        print(f'  {k:9s} {_ms(cpu[k]):>24s} ms {_ms(wall[k]):>17s} ms   {paths}')
    ratio = np.median(cpu['this']) / np.median(cpu['baseline'])
    print(f'  thread CPU median this / baseline: {ratio:.2f}')
    # The reacquisition poses: each path of both detectors on the same frame.
    fulls = {k: m.TagDetector(m.DetectorConfig(**dict(asdict(cfg), reacquire_decimation=1)))
             for k, m in (('this', this), ('baseline', base))}
    rng = np.random.default_rng(1)
    for _, q_z in DEPTHS:
        for frame, _ in _reacquire_poses(scn, camera, q_z, poses, rng):
            found = {}
            for k, det in dets.items():
                det.reset()
                reacquired = det.detect(frame)
                fulls[k].reset()
                found[k] = (det.detect(frame), reacquired, fulls[k].detect(frame))
            for i, path_name in enumerate(PATHS):
                worst[path_name] = max(worst.get(path_name, 0.0),
                                       _corner_diff(found['this'][i], found['baseline'][i]))
    print('  largest corner difference this - baseline (inf: a miss in one of them): ' +
          ', '.join(f'{k} {v:.2e} px' for k, v in worst.items()) +
          f' ({len(DEPTHS)} x {poses} reacquisition poses)')
    return 0


def run_node(frames: int, scenario: str, repeats: int) -> int:
    """Time the tag_detector node's image callback in-process; print it; return 0."""
    import rclpy
    from sensor_msgs.msg import Image
    from uam_perception.tag_detector_node import TagDetectorNode
    from uam_sim.bringup.processes import pick_free_domain
    from uam_sim.world.scenario import load_scenario

    scn = load_scenario(scenario)
    camera = scn.make_camera(0)
    w, h = scn.camera.width, scn.camera.height
    msgs = []
    for p_cam, r_cam, _ in _poses(scn, frames, np.random.default_rng(0)):
        camera.new_view()
        msg = Image(encoding='mono8', width=w, height=h, step=w, is_bigendian=0)
        msg.data = camera.render(p_cam, r_cam).tobytes()
        msgs.append(msg)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=pick_free_domain())
    node = TagDetectorNode(context=ctx)
    detector = node.detector
    detect = detector.detect
    inner = []

    def timed(gray):
        t0 = time.thread_time()
        try:
            return detect(gray)
        finally:
            inner.append(time.thread_time() - t0)

    detector.detect = timed
    total = []
    try:
        for _ in range(repeats):
            for msg in msgs:
                msg.header.stamp = node.get_clock().now().to_msg()
                t0 = time.thread_time()
                node._on_image(msg)
                total.append(time.thread_time() - t0)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    shell = np.asarray(total) - np.asarray(inner)
    print(f'node: tag_detector._on_image in-process, {frames} frames x {repeats}, '
          f'{node.published} corners published; load average {os.getloadavg()[0]:.2f}')
    print(f'  callback thread CPU median / p90 {_ms(total)} ms; the shell without '
          f'detect {_ms(shell)} ms')
    return 0


def run_threads(frames: int, scenario: str, passes: int) -> int:
    """Time the detector on one OpenCV thread against OpenCV's default; print it; return 0."""
    import cv2
    from uam_perception.detector import DetectorConfig, TagDetector
    from uam_sim.world.scenario import load_scenario

    scn = load_scenario(scenario)
    camera = scn.make_camera(0)
    seq = []
    for p_cam, r_cam, _ in _poses(scn, frames, np.random.default_rng(0)):
        camera.new_view()
        seq.append(camera.render(p_cam, r_cam).copy())
    default = cv2.getNumThreads()
    period = 1.0 / scn.camera_hz
    figures = {1: [], default: []}
    corners = {}
    for k in range(passes):
        for n in ((1, default) if k % 2 == 0 else (default, 1)):
            cv2.setNumThreads(n)
            detector = TagDetector(DetectorConfig(family=scn.camera.tag_family,
                                                  tag_id=scn.camera.tag_id))
            walls, found = [], []
            cpu0 = time.process_time()
            for gray in seq:
                t0 = time.perf_counter()
                found.append(detector.detect(gray))
                wall = time.perf_counter() - t0
                walls.append(wall)
                time.sleep(max(0.0, period - wall))
            cpu = (time.process_time() - cpu0) / len(seq)
            figures[n].append((cpu, np.median(walls), np.percentile(walls, 99)))
            corners.setdefault(n, found)
    cv2.setNumThreads(default)
    diff = max((_corner_diff(a, b) for a, b in zip(corners[1], corners[default])), default=0.0)
    print(f'bench_perception --threads: {frames} frames of {scenario} at {scn.camera_hz:g} Hz, '
          f'{passes} passes each, interleaved, load {os.getloadavg()[0]:.2f}')
    for n in (1, default):
        v = np.median(np.asarray(figures[n]), axis=0) * 1e3
        print(f'  OpenCV threads {n}: process CPU per frame {v[0]:6.3f} ms, detect wall median '
              f'{v[1]:6.3f} ms, p99 {v[2]:6.3f} ms')
    print(f'  largest corner difference between the two: {diff:.3g} px')
    return 0


def run_conditions(frames: int) -> int:
    """Print the detector's misses and corner error per image condition; return 0."""
    import os
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_detectors import CONDITIONS, DEPTHS, _frames
    from uam_perception.detector import TagDetector
    from uam_sim.world.scenario import load_scenario

    scn = load_scenario('paper_sim')
    det = TagDetector()
    rng = np.random.default_rng(7)
    print(f'conditions: {len(DEPTHS)} distances x {frames} frames each, TagDetector after '
          f'reset() (target mean corner error <= {TARGET_ERROR_PX} px on '
          f'{", ".join(ERROR_TARGET_CONDITIONS)})')
    for cond in CONDITIONS:
        errs, misses, n, reasons = [], 0, 0, {}
        for frame, drawn in _frames(scn, cond, frames, rng):
            n += 1
            det.reset()
            found = det.detect(frame)
            if found is None:
                misses += 1
                reasons[det.last_reason] = reasons.get(det.last_reason, 0) + 1
            else:
                errs.append(np.linalg.norm(found - drawn, axis=1))
        e = np.concatenate(errs) if errs else np.array([np.nan])
        flag = ''
        if cond in ERROR_TARGET_CONDITIONS:
            flag = '   met' if np.mean(e) <= TARGET_ERROR_PX else '   MISSED'
        why = ', '.join(f'{k} {v}' for k, v in reasons.items())
        print(f'  {cond:12s} {n:4d} frames, {misses:3d} misses{f" ({why})" if why else ""}, '
              f'corner error mean {np.mean(e):5.3f} / max {np.max(e):5.2f} px{flag}')
    return 0


def main(argv=None) -> int:
    """Command-line entry."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--frames', type=int, default=500)
    ap.add_argument('--scenario', default='paper_sim')
    ap.add_argument('--poses', type=int, default=30, help='frames per distance (reacquisition)')
    ap.add_argument('--repeats', type=int, default=5, help='timings per frame and path')
    ap.add_argument('--condition-frames', type=int, default=25,
                    help='frames per distance and image condition')
    ap.add_argument('--baseline', metavar='FILE',
                    help="another revision's detector.py to time this one against")
    ap.add_argument('--node', action='store_true',
                    help="time the tag_detector node's image callback in-process (rclpy)")
    ap.add_argument('--threads', action='store_true',
                    help="OpenCV on one thread against OpenCV's default, then exit")
    args = ap.parse_args(argv)
    if args.threads:
        return run_threads(max(10, min(args.frames, 300)), args.scenario, max(2, args.repeats))
    run(max(10, args.frames), args.scenario)
    run_reacquire(args.scenario, max(3, args.poses), max(1, args.repeats))
    if args.baseline:
        run_baseline(args.baseline, max(10, args.frames), args.scenario, max(3, args.poses),
                     max(2, args.repeats))
    if args.node:
        run_node(max(10, args.frames), args.scenario, max(1, args.repeats))
    return run_conditions(max(1, args.condition_frames))


if __name__ == '__main__':
    sys.exit(main())
