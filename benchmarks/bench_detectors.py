"""Benchmark: the project's TagDetector against AprilTag 3 and cv2.aruco, per image condition.

Frames are rendered by the project's camera (``uam_sim.world.camera.TagCamera``, paper_sim's
optics: blur 0.8 px, noise 3 grey levels, corner jitter 0.35 px) at four distances (0.15,
0.35, 0.5 and 0.9 m: tag sides of about 150, 63, 44 and 24 px), random positions in the
view and tilts up to 0.1 rad, under one condition each:

- ``centred``: the plain renderer, every corner at least 2 px inside the image;
- ``edge``: the nearest corner 2-30 px from the border;
- ``motion blur``: a streak of 1-6 px in a random direction during the exposure;
- ``exposure``: a gain of 0.35-0.7 (under-exposed) or 1.3-2.0 (over-exposed, saturating);
- ``vignetting``: 50 % of the brightness lost at the image corners;
- ``occlusion``: the tool (3 cm wide, its tip 2 cm in front of the tag) reaching over the
  tag's edge from outside (part of the border and quiet zone hidden, sometimes a corner);
- ``flight``: paper_sim's own flight terms (``camera.imaging`` defaults: vignetting, gain
  drift and steps) with a streak of 0-2 px.

Every detector sees the same frames, interleaved frame by frame (a load change on the
machine hits them alike): ``TagDetector`` with the track of the same frame (``track``, as
in flight) and after ``reset()`` (``reacquire``), cv2.aruco with its sub-pixel refinement,
and AprilTag 3 (``pupil_apriltags``, one thread, decimation 2 and 1). AprilTag 3 puts the
centre of the pixel in column j at x = j + 0.5 (OpenCV and this project: x = j): 0.5 px is
subtracted from its corners, and its corner order is matched to cv2.aruco's. Per detector
and condition: frames found, misses, corner error against the corners the renderer drew
(mean / max, px), ``wrong`` (found with a corner more than 1 px off: a guess), the median
time per frame; for ``TagDetector`` also the misses by reason (``last_reason``). Then the
targets of each condition: misses <= AprilTag 3 (decimate 2)'s, tracking median <= 0.3x
its median, mean corner error <= its error.

``pupil_apriltags`` is a benchmark-only dependency: ``make bench`` installs
``requirements-bench.txt``; by hand ``.venv/bin/python -m pip install -r
requirements-bench.txt``. Without it the AprilTag rows and the targets are left out.

    python benchmarks/bench_detectors.py [--frames N] [--conditions a,b] [--repeats N]

Prints each figure with its unit; MISSED beside a target not met; always exits 0.
"""

import argparse
from dataclasses import replace
import sys
import time
from typing import Callable, Dict, List, Optional, Tuple

import cv2
import numpy as np

DEPTHS = (0.15, 0.35, 0.5, 0.9)
CONDITIONS = ('centred', 'edge', 'motion blur', 'exposure', 'vignetting', 'occlusion',
              'flight')
WRONG_PX = 1.0
TIME_RATIO = 0.3
INSTALL_HINT = ('pupil_apriltags is not installed: AprilTag 3 is left out. Install the '
                'benchmark dependencies with `make bench` or `.venv/bin/python -m pip install '
                '-r requirements-bench.txt`.')


def _apriltag_detectors() -> Dict[str, Callable[[np.ndarray], Optional[np.ndarray]]]:
    """Return AprilTag 3 detectors by name (empty without ``pupil_apriltags``)."""
    try:
        from pupil_apriltags import Detector
    except ImportError:
        print(INSTALL_HINT)
        return {}
    out = {}
    for dec in (2, 1):
        at = Detector(families='tag36h11', nthreads=1, quad_decimate=float(dec),
                      refine_edges=1, decode_sharpening=0.25)

        def run(img, at=at):
            for d in at.detect(img):
                if d.tag_id == 0:
                    # Pixel-centre convention: AprilTag's pixel j spans [j, j + 1).
                    return np.asarray(d.corners, dtype=np.float64) - 0.5
            return None
        out[f'AprilTag 3 dec {dec}'] = run
    return out


def _aruco_detector() -> Callable[[np.ndarray], Optional[np.ndarray]]:
    """Return cv2.aruco (AprilTag 36h11, sub-pixel refinement, its other defaults)."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params)

    def run(img):
        corners, ids, _ = det.detectMarkers(img)
        if ids is None:
            return None
        for c, i in zip(corners, ids.reshape(-1)):
            if int(i) == 0:
                return np.asarray(c, dtype=np.float64).reshape(4, 2)
        return None
    return run


def _matched(found: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Return the per-corner distances (4,) px for the corner order closest to ``truth``.

    AprilTag lists its corners in another order than cv2.aruco; the order is a convention,
    not an error, so the best cyclic shift in either direction is taken.
    """
    best = None
    for seq in (found, found[::-1]):
        for k in range(4):
            d = np.linalg.norm(np.roll(seq, k, axis=0) - truth, axis=1)
            if best is None or d.mean() < best.mean():
                best = d
    return best


class _Scene:
    """Random poses of paper_sim's camera over its tag (seeded)."""

    def __init__(self, scn, rng: np.random.Generator) -> None:
        from uam_common.geometry import rot_z
        self.scn = scn
        self.rng = rng
        self.r_cam0 = rot_z(scn.yaw0_rad) @ np.asarray(scn.plant.R_c)
        self.w, self.h = scn.camera.width, scn.camera.height

    def pose(self, q_z: float, edge: bool, probe) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(p_cam, R_cam, corners)`` with all corners inside (edge: 2-30 px)."""
        from uam_common.geometry import rot_zyx
        f = self.scn.camera.focal_px
        half_u, half_v = 0.5 * self.w / f * q_z, 0.5 * self.h / f * q_z
        while True:
            q = np.array([self.rng.uniform(-1, 1) * half_u, self.rng.uniform(-1, 1) * half_v,
                          q_z])
            r_cam = self.r_cam0 @ rot_zyx(*self.rng.uniform(-0.1, 0.1, 3))
            p_cam = self.scn.p_star_w(q)
            c = probe.project_corners(p_cam, r_cam)
            if c is None:
                continue
            near = min(c[:, 0].min(), c[:, 1].min(), self.w - 1 - c[:, 0].max(),
                       self.h - 1 - c[:, 1].max())
            if (2.5 <= near <= 29.5) if edge else near >= 2.5:
                return p_cam, r_cam, c


def _frames(scn, condition: str, n: int, rng: np.random.Generator):
    """Yield ``(frame, drawn corners)`` of a condition: ``n`` per distance."""
    from uam_sim.world.camera import IMAGING_OFF, TagCamera
    plain = replace(scn.camera, imaging=IMAGING_OFF)
    scene = _Scene(scn, rng)
    base = TagCamera(plain, scn.tag_center_w, scn.tag_R_w, seed=0)
    flight = TagCamera(replace(scn.camera, imaging=scn.camera.imaging), scn.tag_center_w,
                       scn.tag_R_w, seed=1)
    vign = TagCamera(replace(plain, imaging=replace(IMAGING_OFF, vignetting=0.5)),
                     scn.tag_center_w, scn.tag_R_w, seed=2)
    for q_z in DEPTHS:
        for _ in range(n):
            p_cam, r_cam, _ = scene.pose(q_z, condition == 'edge', base)
            streak, gain, cam = None, None, base
            if condition == 'motion blur':
                a = rng.uniform(0.0, 2.0 * np.pi)
                streak = rng.uniform(1.0, 6.0) * np.array([np.cos(a), np.sin(a)])
            elif condition == 'exposure':
                gain = rng.uniform(0.35, 0.7) if rng.random() < 0.5 else rng.uniform(1.3, 2.0)
            elif condition == 'vignetting':
                cam = vign
            elif condition == 'flight':
                cam = flight
                a = rng.uniform(0.0, 2.0 * np.pi)
                streak = rng.uniform(0.0, 2.0) * np.array([np.cos(a), np.sin(a)])
            elif condition == 'occlusion':
                cam = _occluded_camera(scn, plain, p_cam, r_cam, rng)
            cam.new_view()
            frame = cam.render(p_cam, r_cam, streak_px=streak, gain=gain).copy()
            yield frame, cam.last_rendered_corners


def _occluded_camera(scn, plain, p_cam, r_cam, rng: np.random.Generator):
    """Return a camera whose tool (3 cm wide) reaches over the tag's edge from outside.

    The tip lies 0.45-0.8 tag sides from the tag's centre in a random direction, 2 cm in
    front of the tag, the tool coming from further out: it hides part of the border and
    quiet zone (sometimes a corner), as the tool does beside the tag in contact.
    """
    from uam_sim.world.camera import IMAGING_OFF, TagCamera
    centre_c = r_cam.T @ (scn.tag_center_w - p_cam)
    s = scn.camera.tag_size_m
    a = rng.uniform(0.0, 2.0 * np.pi)
    out = np.array([np.cos(a), np.sin(a), 0.0])
    tip = centre_c + rng.uniform(0.45, 0.8) * s * out + np.array([0.0, 0.0, -0.02])
    root = tip + 0.3 * out + np.array([0.0, 0.0, -0.5 * tip[2]])
    imaging = replace(IMAGING_OFF, tool_width_m=0.03, tool_root_c=tuple(root),
                      tool_tip_c=tuple(tip))
    return TagCamera(replace(plain, imaging=imaging), scn.tag_center_w, scn.tag_R_w,
                     seed=int(rng.integers(1 << 30)))


def run(frames: int, conditions: List[str], repeats: int) -> int:
    """Render each condition, run every detector on the same frames, print; return 0."""
    from uam_perception.detector import DetectorConfig, LOST_REASONS, TagDetector
    from uam_sim.world.scenario import load_scenario

    scn = load_scenario('paper_sim')
    ours = TagDetector(DetectorConfig(family=scn.camera.tag_family, tag_id=scn.camera.tag_id))

    def primed(img):
        ours.reset()
        ours.detect(img)    # the track of this frame, as in flight (not timed)

    # name: (untimed preparation or None, the timed detection)
    detectors: Dict[str, Tuple[Optional[Callable], Callable]] = {
        'TagDetector track': (primed, ours.detect),
        'TagDetector reacquire': (lambda img: ours.reset(), ours.detect),
        'cv2.aruco subpix': (None, _aruco_detector())}
    detectors.update({k: (None, fn) for k, fn in _apriltag_detectors().items()})
    at2 = 'AprilTag 3 dec 2'
    print(f'bench_detectors: paper_sim camera {scn.camera.width}x{scn.camera.height}, '
          f'{len(DEPTHS)} distances x {frames} frames per condition, each detector timed '
          f'{repeats}x per frame (median), interleaved')
    rng = np.random.default_rng(22)
    summary = []
    for cond in conditions:
        times = {k: [] for k in detectors}
        errs = {k: [] for k in detectors}
        wrong = {k: 0 for k in detectors}
        misses = {k: 0 for k in detectors}
        reasons = {r: 0 for r in LOST_REASONS}
        n = 0
        for frame, drawn in _frames(scn, cond, frames, rng):
            n += 1
            for name, (prepare, fn) in detectors.items():
                best, found = np.inf, None
                for _ in range(repeats):
                    if prepare is not None:
                        prepare(frame)
                    t0 = time.perf_counter()
                    found = fn(frame)
                    best = min(best, time.perf_counter() - t0)
                times[name].append(best)
                if found is None:
                    misses[name] += 1
                    if name == 'TagDetector reacquire':
                        reasons[ours.last_reason] += 1
                    continue
                d = _matched(found, drawn)
                errs[name].append(d)
                wrong[name] += int(d.max() > WRONG_PX)
        print(f'\n  {cond} ({n} frames)')
        print(f'    {"detector":22s} {"found":>6s} {"misses":>6s} {"err mean / max px":>18s} '
              f'{"wrong":>5s} {"median ms":>9s}')
        for name in detectors:
            e = np.concatenate(errs[name]) if errs[name] else np.array([np.nan])
            print(f'    {name:22s} {n - misses[name]:6d} {misses[name]:6d} '
                  f'{np.mean(e):8.3f} / {np.max(e):6.2f} {wrong[name]:5d} '
                  f'{np.median(times[name]) * 1e3:9.2f}')
        lost = ', '.join(f'{r} {c}' for r, c in reasons.items() if c)
        print(f'    TagDetector misses by reason (after reset): {lost or "none"}')
        if at2 in detectors:
            summary.append(_targets(cond, misses, errs, times, at2))
    if summary:
        print('\n  targets vs AprilTag 3 (decimate 2): misses <=, tracking median <= '
              f'{TIME_RATIO}x, mean corner error <=')
        for line in summary:
            print('    ' + line)
    return 0


def _targets(cond, misses, errs, times, at2) -> str:
    """Return one condition's target line: each met or MISSED, with its figures."""
    ours = 'TagDetector track'
    err = {k: float(np.mean(np.concatenate(errs[k]))) if errs[k] else float('nan')
           for k in (ours, at2)}
    med = {k: float(np.median(times[k])) * 1e3 for k in (ours, at2)}
    checks = (('misses', misses[ours] <= misses[at2], f'{misses[ours]} vs {misses[at2]}'),
              ('time', med[ours] <= TIME_RATIO * med[at2],
               f'{med[ours]:.2f} vs {TIME_RATIO} x {med[at2]:.2f} ms'),
              ('error', err[ours] <= err[at2], f'{err[ours]:.3f} vs {err[at2]:.3f} px'))
    return f'{cond:12s} ' + '; '.join(
        f'{k} {fig} {"met" if ok else "MISSED"}' for k, ok, fig in checks)


def main(argv=None) -> int:
    """Command-line entry."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--frames', type=int, default=25, help='frames per distance and condition')
    ap.add_argument('--conditions', default=','.join(CONDITIONS),
                    help=f'comma-separated, of: {", ".join(CONDITIONS)}')
    ap.add_argument('--repeats', type=int, default=1, help='timings per frame (the fastest)')
    args = ap.parse_args(argv)
    conds = [c.strip() for c in args.conditions.split(',') if c.strip()]
    bad = [c for c in conds if c not in CONDITIONS]
    if bad:
        ap.error(f'unknown condition(s) {bad}; allowed: {list(CONDITIONS)}')
    return run(max(1, args.frames), conds, max(1, args.repeats))


if __name__ == '__main__':
    sys.exit(main())
