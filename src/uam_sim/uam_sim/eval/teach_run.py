"""The paper's Task A in the simulator: teach a path by hand, then repeat it in contact.

DESIGN §1, §8, §12. Two flights of the same scenario:

1. **Teach.** The controller is in ``TEACH`` and commands nothing; the motors are off.
   A person holds the UAM with the tool tip lightly pressed on the surface and moves it
   along the scenario's rectangle (or, for another trajectory type, along its ``q*(t)``
   path). The person is modelled as a *stiff hand-guiding force* on the plant (the
   plant's external-force input): a spring-damper to the hand's path plus the hand's
   feed-forward of weight and acceleration,

       f_hand = K_h (p_h - p) + C_h (v_h - v) + m (a_h + g e3),

   with ``C_h = 2 sqrt(K_h m)`` (critically damped). The hand path ``p_h(t)`` is the image
   path ``q_h(t)`` mapped through ``p = p_tag - R_v q`` and pushed along the surface normal
   so the tip presses with ``press_force_n``. ``q_h`` is human-like: each side of the
   rectangle is a minimum-jerk stroke (the bell-shaped speed of human reaching) with a
   seeded +-``side_time_jitter`` on its duration, a pause at every corner, a slow wander
   off the ideal line (``wander_mm``, 0.1-0.4 Hz) and a physiological tremor
   (``tremor_mm``, 8-12 Hz); the hand also wobbles the airframe's attitude by
   ``attitude_wobble_rad`` (0.2-0.6 Hz), which the virtual camera (5)-(6) must undo.
   Perception runs on rendered pixels (``runner._Perception``: render -> detector ->
   virtual moments (7)); every detected frame's ``q`` goes, stamped at capture, into
   ``uam_control.teach.Teacher``; on teach-off the samples are smoothed, resampled to the
   control rate and saved (YAML or CSV by extension). The true camera path is logged
   beside them for the check.
2. **Repeat.** A fresh flight from the scenario's start with the taught trajectory as
   the sliding reference: ``POSITIONING -> CONTACT -> SLIDING -> RETREAT -> DONE``. The
   taught trajectory is injected by giving ``run_closed_loop`` a copy of the scenario
   whose ``mission.trajectory`` is the ``TaughtTrajectory`` (the runner only calls its
   ``sample`` and ``duration_s``), so ``runner.py`` needs no hook.
3. **Metrics.** The paper's Table V could not be found in the stored material, so the
   columns are those of its Tables II/VI: x, y, z, qx, qy in cm and fez in N, RMSE / STD
   over the sliding phase after its first 2 s (``uam_sim.eval.metrics``), plus the tracking of
   the taught path in contact (true camera path vs ``q*``, force while sliding).
"""

from dataclasses import dataclass, field, replace
import json
import math
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

import numpy as np
from numpy.typing import NDArray
from uam_common.geometry import E3, GRAVITY_MPS2, rot_to_quat, rot_z, rot_zyx
from uam_common.modes import Mode
from uam_common.settings import setting, validate
from uam_control.controller import ControlInput, HybridController, TEACH
from uam_control.teach import (local_poly, TaughtTrajectory, TeachConfig, Teacher, TeachError,
                               TrajectoryFileError)
from uam_sim.eval import runner as _runner
from uam_sim.world.plant import Plant
from uam_sim.world.scenario import Scenario
from uam_sim.world.scenario_control import controller_config, mission_config, moments_config

from .metrics import compute_metrics, format_table, MetricsError, to_json
from .runner import _Perception, RunError, RunLog, RunOptions


Vec3 = NDArray[np.float64]
PathSample = Tuple[Vec3, Vec3, Vec3]


class TeachRunError(RunError):
    """Bad teach/repeat settings or a teaching flight that gave no trajectory."""


@dataclass(frozen=True)
class HandConfig:
    """How the person moves the UAM while teaching (each setting's doc)."""

    speed_mps: Optional[float] = setting(
        None, kind='float', optional=True, lo=1e-3, hi=1.0, unit='m/s',
        doc="mean path speed along each side; None = the scenario's rectangle speed_mps "
            '(0.02 m/s when the scenario has none)')
    corner_pause_s: float = setting(0.4, lo=0.0, hi=10.0, unit='s',
                                    doc='stop at each corner (and before the first stroke)')
    hold_s: float = setting(1.0, lo=0.0, hi=10.0, unit='s',
                            doc='still at the start and at the end of teaching')
    side_time_jitter: float = setting(0.1, lo=0.0, hi=0.5,
                                      doc="relative spread of each stroke's duration")
    wander_mm: float = setting(1.0, lo=0.0, hi=20.0, unit='mm',
                               doc='amplitude of the slow wander off the ideal path')
    tremor_mm: float = setting(0.3, lo=0.0, hi=5.0, unit='mm',
                               doc='amplitude of the 8-12 Hz tremor of the hand')
    attitude_wobble_rad: float = setting(0.01, lo=0.0, hi=0.1, unit='rad',
                                         doc='amplitude of the airframe wobble in the hand')
    press_force_n: Optional[float] = setting(
        None, kind='float', optional=True, lo=0.0, hi=20.0, unit='N',
        doc='normal force the hand presses the tip with; None = h*_z')
    stiffness_n_per_m: float = setting(3000.0, lo=100.0, hi=1e5, unit='N/m',
                                       doc='hand stiffness K_h')

    def __post_init__(self) -> None:
        validate(self, TeachRunError)


# -- the hand's image path -------------------------------------------------------------------
def _min_jerk(p0: Vec3, p1: Vec3, tau: float, t: float) -> PathSample:
    x = min(max(t / tau, 0.0), 1.0)
    s = 10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5
    ds = (30 * x ** 2 - 60 * x ** 3 + 30 * x ** 4) / tau
    dds = (60 * x - 180 * x ** 2 + 120 * x ** 3) / tau ** 2
    d = p1 - p0
    return p0 + s * d, ds * d, dds * d


class _Sines:
    """A seeded sum of sinusoids per axis with analytic derivatives (wander, tremor)."""

    def __init__(self, rng: np.random.Generator, amp: float, f_lo: float, f_hi: float,
                 axes: int, n: int = 3) -> None:
        self.w = 2.0 * math.pi * rng.uniform(f_lo, f_hi, (n, axes))
        self.phi = rng.uniform(0.0, 2.0 * math.pi, (n, axes))
        self.a = np.full((n, axes), amp / math.sqrt(n))

    def at(self, t: float) -> Tuple[NDArray, NDArray, NDArray]:
        arg = self.w * t + self.phi
        s, c = np.sin(arg), np.cos(arg)
        return ((self.a * s).sum(0), (self.a * self.w * c).sum(0),
                (-self.a * self.w ** 2 * s).sum(0))


class HandPath:
    """The image path ``q_h(t)`` (V, m) the person traces, with its derivatives.

    Args:
        corners_xy: the polygon's vertices ``(N, 2)`` in ``(q_x, q_y)``, m, first = start;
            a closed path repeats the first vertex at the end.
        depth_m: ``q_z`` of the path, m.
        hand: the person's settings; ``speed_mps`` must be set (not None).
        seed: seeds the stroke durations, the wander and the tremor.
    """

    def __init__(self, corners_xy: NDArray, depth_m: float, hand: HandConfig,
                 seed: int = 0) -> None:
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 11]))
        pts = np.asarray(corners_xy, dtype=float)
        self.points = np.column_stack([pts, np.full(len(pts), float(depth_m))])
        speed = float(hand.speed_mps)
        lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        jitter = 1.0 + hand.side_time_jitter * rng.uniform(-1.0, 1.0, len(lengths))
        self.stroke_s = np.maximum(lengths / speed * jitter, 1e-3)
        self.pause_s = float(hand.corner_pause_s)
        self.hold_s = float(hand.hold_s)
        starts = [self.hold_s]
        for tau in self.stroke_s[:-1]:
            starts.append(starts[-1] + tau + self.pause_s)
        self.starts = np.asarray(starts)
        self.duration_s = float(self.starts[-1] + self.stroke_s[-1] + self.hold_s)
        self.wander = _Sines(rng, 1e-3 * hand.wander_mm, 0.1, 0.4, 2)
        self.tremor = _Sines(rng, 1e-3 * hand.tremor_mm, 8.0, 12.0, 2)
        self.wobble = _Sines(rng, hand.attitude_wobble_rad, 0.2, 0.6, 3)

    def nominal(self, t_s: float) -> PathSample:
        """Return the ideal polygon path (minimum-jerk strokes, pauses) at ``t_s``."""
        t = float(t_s)
        k = int(np.searchsorted(self.starts, t, side='right')) - 1
        if k < 0:
            return self.points[0].copy(), np.zeros(3), np.zeros(3)
        tau = float(self.stroke_s[k])
        local = t - float(self.starts[k])
        if local >= tau:
            return self.points[k + 1].copy(), np.zeros(3), np.zeros(3)
        return _min_jerk(self.points[k], self.points[k + 1], tau, local)

    def at(self, t_s: float) -> PathSample:
        """Return ``(q_h, q_h_dot, q_h_ddot)``: the nominal path plus wander and tremor.

        Wander and tremor are in the surface plane (``q_x``, ``q_y``): along the normal the
        person presses (see :class:`HandGuide`). The wander fades in over the first hold.
        """
        q, qd, qdd = self.nominal(t_s)
        t = float(t_s)
        ramp = min(1.0, max(0.0, (t - 0.5 * self.hold_s) / max(0.5 * self.hold_s, 1e-6)))
        w, wd, wdd = self.wander.at(t)
        tr, trd, trdd = self.tremor.at(t)
        q[:2] += tr + ramp * (w - self.wander.at(0.0)[0])
        qd[:2] += trd + ramp * wd
        qdd[:2] += trdd + ramp * wdd
        return q, qd, qdd

    def attitude(self, t_s: float, yaw_rad: float) -> NDArray:
        """Return the airframe attitude the hand holds at ``t_s`` (3x3, level + wobble)."""
        a = self.wobble.at(float(t_s))[0]
        return rot_z(yaw_rad) @ rot_zyx(a[0], a[1], a[2])


def hand_path_for(scn: Scenario, hand: HandConfig, seed: int = 0) -> Tuple[HandPath, HandConfig]:
    """Return the path a person traces for ``scn``'s reference, and the hand with its speed.

    A ``rectangle`` reference is traced corner to corner from its (-x, -y) corner, ``laps``
    times; any other reference is sampled every second of its ``q*(t)`` as a polyline.
    """
    traj = scn.mission.trajectory
    p = dict(traj.params)
    speed = hand.speed_mps
    if traj.type == 'rectangle':
        cx, cy = p['center_m']
        hw, hh = 0.5 * p['width_m'], 0.5 * p['height_m']
        loop = [(cx - hw, cy - hh), (cx + hw, cy - hh), (cx + hw, cy + hh), (cx - hw, cy + hh)]
        corners = loop * int(p.get('laps', 1)) + [loop[0]]
        speed = p['speed_mps'] if speed is None else speed
    else:
        ts = np.linspace(0.0, traj.duration_s, max(2, int(math.ceil(traj.duration_s)) + 1))
        corners = [tuple(traj.sample(t)[0][:2]) for t in ts]
        speed = 0.02 if speed is None else speed
    hand = replace(hand, speed_mps=float(speed))
    return HandPath(np.asarray(corners), scn.mission.contact_depth_m, hand, seed), hand


class HandGuide:
    """The person's hand as an external force on the plant (see the module doc).

    Implements ``at(t_s) -> f_w`` (N, W), the interface the plant calls for its
    disturbance. Call :meth:`bind` with the plant once it exists.
    """

    def __init__(self, scn: Scenario, path: HandPath, hand: HandConfig) -> None:
        self.path = path
        self.mass_kg = scn.plant.mass_kg
        self.k = hand.stiffness_n_per_m
        self.c = 2.0 * math.sqrt(self.k * self.mass_kg)
        self.r_v = scn.R_v
        self.p_tag = np.asarray(scn.tag_center_w, dtype=float)
        self.cam_b = np.asarray(scn.plant.camera_offset_b, dtype=float)
        self.tool_b = np.asarray(scn.plant.tool_offset_b, dtype=float)
        surf = scn.plant.surface
        self.n = np.asarray(surf.normal_w, dtype=float)
        self.p_surf = np.asarray(surf.point_w, dtype=float)
        press = float(scn.controller.get('h_star', (0.0, 0.0, 0.5))[2]) \
            if hand.press_force_n is None else float(hand.press_force_n)
        self.press_n = max(press, 0.0)
        # tip below the surface by the spring's share, the hand deeper by its own share
        self.depth_m = self.press_n / surf.stiffness_n_per_m + self.press_n / self.k
        self.yaw = scn.yaw0_rad
        self._plant: Optional[Plant] = None

    def bind(self, plant: Plant) -> None:
        """Attach the hand to the plant it holds."""
        self._plant = plant

    def target(self, t_s: float) -> Tuple[Vec3, Vec3, Vec3]:
        """Return the hand's body position, velocity and acceleration in W at ``t_s``."""
        q, qd, qdd = self.path.at(t_s)
        r = self.path.attitude(t_s, self.yaw)
        p = self.p_tag - self.r_v @ q - r @ self.cam_b
        tip = p + r @ self.tool_b
        p = p + self.n * (-self.depth_m - float(self.n @ (tip - self.p_surf)))
        return p, -self.r_v @ qd, -self.r_v @ qdd

    def start_pose(self) -> Tuple[Vec3, NDArray]:
        """Return the body pose at which the hand's spring holds the press force at t = 0."""
        p, _, _ = self.target(0.0)
        return p + self.n * (self.press_n / self.k), self.path.attitude(0.0, self.yaw)

    def at(self, t_s: float) -> Vec3:
        """Return the hand's force on the UAM in W, N (weight support only until bound)."""
        f = self.mass_kg * GRAVITY_MPS2 * E3
        if self._plant is None:
            return f
        st = self._plant.state
        p_h, v_h, a_h = self.target(t_s)
        return f + self.k * (p_h - st.p_w) + self.c * (v_h - st.v_w) + self.mass_kg * a_h


# -- teaching --------------------------------------------------------------------------------
@dataclass
class TeachResult:
    """The taught trajectory and what the teaching flight logged.

    ``t_s`` (N,) capture times of the frames; ``q_true`` (N, 3) the true camera path in V;
    ``q_meas`` (N, 3) the moments from pixels (NaN where no tag); ``h`` (N, 3) the true tool
    force in V; ``t0_s`` the time of the first taught sample (trajectory time 0).
    """

    trajectory: TaughtTrajectory
    path: Optional[Path]
    t_s: NDArray
    q_true: NDArray
    q_meas: NDArray
    h: NDArray
    t0_s: float
    frames: int
    detections: int
    rejected: int
    modes: List[str] = field(default_factory=list)

    def path_error_mm(self) -> Dict[str, float]:
        """Return the taught trajectory minus the true camera path at the same times, mm.

        ``xy_rmse``/``xy_max`` (norm in the image plane) and ``z_rmse``/``z_max`` compare with
        the raw true path, whose hand tremor the smoothing removes on purpose;
        ``xy_rmse_smoothed``/``xy_max_smoothed``/``z_rmse_smoothed`` compare with the true
        path smoothed by the same local polynomial, i.e. the error perception adds.
        """
        tr = self.trajectory
        t_abs = tr.t_s + self.t0_s
        ok = (t_abs >= self.t_s[0]) & (t_abs <= self.t_s[-1])
        truth = np.column_stack([np.interp(t_abs[ok], self.t_s, self.q_true[:, i])
                                 for i in range(3)])
        smooth, _, _ = local_poly(self.t_s, self.q_true, t_abs[ok], tr.smoothing_window_s,
                                  tr.poly_order)
        out: Dict[str, float] = {}
        for suffix, ref in (('', truth), ('_smoothed', smooth)):
            err = (tr.q[ok] - ref) * 1e3
            exy = np.linalg.norm(err[:, :2], axis=1)
            out['xy_rmse' + suffix] = float(np.sqrt(np.mean(exy ** 2)))
            out['xy_max' + suffix] = float(exy.max())
            out['z_rmse' + suffix] = float(np.sqrt(np.mean(err[:, 2] ** 2)))
            out['z_max' + suffix] = float(np.abs(err[:, 2]).max())
        return out


def teach(scn: Scenario, output: Optional[Union[str, Path]] = None,
          hand: HandConfig = HandConfig(), seed: int = 0, ideal_features: bool = False,
          smoothing_window_s: float = 0.5) -> TeachResult:
    """Fly the teaching flight of ``scn`` by hand and return the taught trajectory.

    The trajectory is resampled to the scenario's control rate and, when ``output`` is
    given, saved there (``.yaml``/``.yml``/``.csv``).

    Raises:
        TeachRunError: if teaching yields no usable trajectory (e.g. the tag never seen), or
            ``output`` has another extension (checked first) or cannot be written.
    """
    if output is not None and Path(output).suffix.lower() not in ('.yaml', '.yml', '.csv'):
        raise TeachRunError(f'{output}: the taught trajectory file must end in .yaml, .yml '
                            'or .csv')
    path, hand = hand_path_for(scn, hand, seed)
    guide = HandGuide(scn, path, hand)
    p0, r0 = guide.start_pose()
    plant = Plant(scn.plant, p0, r0, seed=seed, disturbance=guide)
    guide.bind(plant)
    plant.command(0.0, rot_to_quat(r0))                  # motors off: the hand carries it
    perception = _Perception(scn, RunOptions(seed=seed, ideal_features=ideal_features))
    cfg = controller_config(scn)
    controller = HybridController(cfg, mission_config(scn), scn.mission.trajectory)
    controller.teach(True)
    mcfg = moments_config(scn)
    teacher = Teacher(TeachConfig(rate_hz=scn.control_hz, smoothing_window_s=smoothing_window_s))
    dt = 1.0 / scn.control_hz
    cam_period = 1.0 / scn.camera_hz
    next_frame = 0.0
    t_log: List[float] = []
    q_true: List[Vec3] = []
    q_meas: List[Vec3] = []
    h_log: List[Vec3] = []
    modes: List[str] = []
    frames = detections = 0
    t0: Optional[float] = None
    n_steps = int(round(path.duration_s / dt))
    for k in range(n_steps + 1):
        t = k * dt
        st = plant.state
        if t + 1e-9 >= next_frame:
            next_frame += cam_period
            p_cam, r_cam = plant.camera_pose_w()
            corners = perception.corners(p_cam, r_cam)
            frames += 1
            q = None if corners is None else perception.moments(corners, st.R)
            detections += corners is not None
            if q is not None and teacher.add(t, q) and t0 is None:
                t0 = t
            t_log.append(t)
            q_true.append(scn.R_v.T @ (scn.tag_center_w - p_cam))
            q_meas.append(np.full(3, np.nan) if q is None else np.asarray(q, dtype=float))
            h_log.append(-scn.R_v.T @ st.f_e_w)
        out = controller.step(ControlInput(t, None, None, plant.contact_force_w(noisy=True),
                                           np.zeros(3)))
        if out.f_w is not None or out.mode != TEACH:
            raise TeachRunError(f'the controller commanded {out.f_w} in mode {out.mode}')
        modes.append(out.mode)
        # the hand's wobble of the airframe: the attitude loop follows it, thrust stays 0
        plant.command(0.0, rot_to_quat(path.attitude(t + dt, scn.yaw0_rad)))
        if k < n_steps:
            plant.advance(dt)
    controller.teach(False)
    try:
        traj = teacher.finish(a_star=mcfg.a_star, z_star=mcfg.z_star_m,
                              source=f'uam_sim.eval.teach_run: scenario {scn.name}, seed {seed}, '
                                     f'{teacher.n_samples} q samples from '
                                     f'{"ideal features" if ideal_features else "pixels"}')
    except TeachError as exc:
        raise TeachRunError(f'teaching gave no trajectory: {exc} ({detections}/{frames} '
                            'frames with the tag)') from None
    try:
        saved = None if output is None else traj.save(output)
    except TrajectoryFileError as exc:
        raise TeachRunError(str(exc)) from None
    return TeachResult(trajectory=traj, path=saved, t_s=np.asarray(t_log),
                       q_true=np.asarray(q_true), q_meas=np.asarray(q_meas),
                       h=np.asarray(h_log), t0_s=float(t0), frames=frames,
                       detections=detections,
                       rejected=teacher.rejected_nan + teacher.rejected_order, modes=modes)


# -- repeating -------------------------------------------------------------------------------
APPROACH_BUDGET_S = 20.0   # positioning (~4 s) + slow approach (~8 s) + force settling


def with_trajectory(scn: Scenario, trajectory: TaughtTrajectory) -> Scenario:
    """Return a copy of ``scn`` whose sliding reference is ``trajectory``.

    ``run_closed_loop`` uses the reference only through ``sample``/``duration_s`` (the
    controller) and ``sample(0)`` (the approach point of ``mission_config``), which a
    ``TaughtTrajectory`` provides.
    """
    return replace(scn, mission=replace(scn.mission, trajectory=trajectory))


def repeat_duration_s(scn: Scenario, trajectory: TaughtTrajectory) -> float:
    """Return a flight time long enough to approach, slide the whole trajectory and retreat."""
    return APPROACH_BUDGET_S + trajectory.duration_s + mission_config(scn).retreat_time_s + 1.0


def repeat(scn: Scenario, trajectory: TaughtTrajectory, opts: RunOptions = RunOptions()
           ) -> Tuple[Scenario, RunLog]:
    """Fly ``scn`` from its start with ``trajectory`` as the sliding reference.

    ``opts.duration_s`` None means :func:`repeat_duration_s`. Returns the scenario
    actually flown (for the metrics) and the run's log.
    """
    flown = with_trajectory(scn, trajectory)
    if opts.duration_s is None:
        opts = replace(opts, duration_s=repeat_duration_s(scn, trajectory))
    return flown, _runner.run_closed_loop(flown, opts)


def contact_tracking(log: RunLog, skip_s: float = 2.0) -> Dict[str, float]:
    """Return how the sliding phase (after ``skip_s``) tracked the taught path in contact.

    Keys: ``q_true_rmse_mm``/``q_true_max_mm`` (true camera path minus ``q*`` in the image
    plane), ``fez_max_n`` (largest ``|h_z - h*_z|``), ``contact_fraction`` (share of the
    window with a positive normal force), ``sliding_s`` (length of the whole SLIDING phase).
    """
    a = log.arrays()
    sl = a['mode'] == Mode.SLIDING
    if not sl.any():
        raise MetricsError('the run never reached SLIDING')
    t_sl = a['t_s'][sl]
    w = sl & (a['t_s'] >= t_sl[0] + skip_s)
    if not w.any():
        raise MetricsError(f'SLIDING lasted {t_sl[-1] - t_sl[0]:.2f} s, not more than {skip_s} s')
    e = np.linalg.norm((a['q_true'][w] - a['q_star'][w])[:, :2], axis=1) * 1e3
    hz = a['h_true'][w, 2]
    return {'q_true_rmse_mm': float(np.sqrt(np.mean(e ** 2))), 'q_true_max_mm': float(e.max()),
            'fez_max_n': float(np.abs(hz - float(log.h_star[2])).max()),
            'contact_fraction': float(np.mean(hz > 0.0)),
            'sliding_s': float(t_sl[-1] - t_sl[0])}


@dataclass
class TaskAResult:
    """Teach + repeat: the teaching result, the flown scenario and log, the metrics."""

    taught: TeachResult
    scenario: Scenario
    log: RunLog
    metrics: Dict[str, object]
    tracking: Dict[str, float]


def task_a(scn: Scenario, output: Optional[Union[str, Path]] = None,
           opts: RunOptions = RunOptions(), hand: HandConfig = HandConfig()) -> TaskAResult:
    """Teach by hand, repeat in contact, and compute the table metrics (module doc).

    The teaching flight uses ``opts.seed`` and ``opts.ideal_features``; the repeat flight
    uses all of ``opts``.

    Raises:
        TeachRunError: teaching gave no trajectory.
        uam_sim.eval.metrics.MetricsError: the repeat never slid for more than 2 s.
    """
    from .bag_eval import series_from_arrays
    taught = teach(scn, output, hand, seed=opts.seed, ideal_features=opts.ideal_features)
    flown, log = repeat(scn, taught.trajectory, opts)
    metrics = compute_metrics(series_from_arrays(log.arrays(), flown))
    return TaskAResult(taught, flown, log, metrics, contact_tracking(log))


# -- reporting -------------------------------------------------------------------------------
def format_report(res: TaskAResult) -> str:
    """Return the Table V block (x, y, z, qx, qy cm, fez N; RMSE / STD) with its context."""
    scn = res.scenario
    opts = res.log.options
    tr = res.taught
    err = tr.path_error_mm()
    w0, w1 = res.metrics['window_s']
    feats = 'ideal features' if opts.ideal_features else 'pixels'
    title = (
        f'Task A (teach by hand, repeat in contact): scenario {scn.name}, method '
        f'{opts.method}, disturbance {opts.disturbance or scn.disturbance_kind}, seed '
        f'{opts.seed}, {feats}\n'
        f'taught: {tr.trajectory.duration_s:.2f} s, {tr.trajectory.t_s.size} samples at '
        f'{tr.trajectory.rate_hz:g} Hz from {tr.detections}/{tr.frames} frames; taught minus '
        f'true camera path: xy RMSE {err["xy_rmse"]:.3f} mm (max {err["xy_max"]:.3f}; '
        f'{err["xy_rmse_smoothed"]:.3f} / {err["xy_max_smoothed"]:.3f} against the equally '
        f'smoothed truth), z RMSE {err["z_rmse"]:.3f} mm\n'
        f'repeat: {res.log.detections}/{res.log.frames} frames; window: sliding after its '
        f'first 2 s, t = {w0:.2f}..{w1:.2f} s; surface k = '
        f'{scn.plant.surface.stiffness_n_per_m:g} N/m, mu = {scn.plant.surface.friction_mu:g}, '
        f'sensor noise {scn.plant.sensor_noise_n:g} N\n'
        "columns as the paper's Tables II/VI (Table V itself not available here)")
    lines = [format_table([(f'{opts.method} (taught)', res.metrics)], None, title)]
    t = res.tracking
    lines.append(f'in contact: true path vs q* RMSE {t["q_true_rmse_mm"]:.2f} mm (max '
                 f'{t["q_true_max_mm"]:.2f}), |h_z - h*_z| max {t["fez_max_n"]:.3f} N, '
                 f'contact {100.0 * t["contact_fraction"]:.1f} % of the window')
    lines.append('modes:')
    lines += [f'  {tt:7.2f} s  {m:<12} {r}' for tt, m, r in res.log.transitions]
    return '\n'.join(lines)


def report_json(res: TaskAResult) -> str:
    """Return the ``uam-eval --json`` document of the repeat, with a ``teach`` section."""
    doc = json.loads(to_json(res.metrics, res.log.transitions, 1))
    tr = res.taught
    doc['teach'] = {
        'trajectory_file': None if tr.path is None else str(tr.path),
        'duration_s': tr.trajectory.duration_s, 'samples': int(tr.trajectory.t_s.size),
        'frames': tr.frames, 'detections': tr.detections,
        'path_error_mm': tr.path_error_mm(),
    }
    doc['contact_tracking'] = dict(res.tracking)
    return json.dumps(doc, indent=2)
