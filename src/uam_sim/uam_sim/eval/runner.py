"""Headless closed loop: the very cores the nodes wrap, on the simulator's pixels (DESIGN §11-§12).

One control period (``1 / control_hz``):

1. the camera captures a frame at the camera rate: the tag is rendered into a grayscale
   image (or, with ``ideal_features``, its true corners are projected and given 0.3 px of
   Gaussian noise), the detector finds its corners, the corners are rotated into the
   virtual camera with the autopilot's attitude estimate at the frame's stamp and the
   configured ``R_c`` (5)-(6) and reduced to moments (7);
2. the frame reaches the controller ``camera_delay_frames`` frames later; the q_dot Kalman
   filter fuses it, driven by the model acceleration (11); the laws get the measured q and
   the estimated q_dot, as the ``image_moments`` node publishes them;
3. the observer (proposed: sliding mode (14)-(16); ref25: NDO; no_observer/ref23: none)
   updates ``d_hat``. Every method starts from the hover-thrust error the autopilot's own
   hover shows (the bridge's ``fcu/hover_thrust`` in the graph): the observers start their
   estimate from it, ``no_observer`` and ``ref23`` keep it as a constant feed-forward
   ``d_hat = (m g - T_hover) e3`` (the autopilot's knowledge, not an observer's); the
   hybrid controller steps its mode machine and law. The force
   they use is the sensor's reading turned into W with the attitude estimate, as the nodes
   do;
4. the thrust vector becomes an attitude + thrust setpoint; the vehicle
   (``uam_sim.world.realism.Airframe``: the bridge's thrust model, the real thrust curve,
   the autopilot flying its estimate) turns it into the plant's command; the plant
   integrates at its physics rate with contact, friction, noise, drag and disturbance.

Everything the laws get is the model's: the controller's mass, the configured camera
mounting, the bridge's thrust calibration (``config/mavlink_bridge.yaml``). The scenario's
``realism`` block makes the plant differ; ``RunOptions.ideal_plant`` removes it.
   In HANDOVER (the controller commands nothing) the simulated autopilot's position hold
   (``uam_sim.world.hold``) flies the plant on its own noisy, drifting estimate, as the sim node's
   autopilot does after the bridge's hand-over.

``RunOptions.blackout = (mode, offset_s, duration_s)`` loses every frame captured from
``offset_s`` after the first entry into ``mode`` for ``duration_s`` (a perception stall, for
the failsafe tests); the frames are counted as lost, as a missed detection would be.

Nothing in the loop reads the ground truth except the log used for the metrics.
"""

from collections import deque
from dataclasses import dataclass, field, replace
from typing import Deque, Dict, List, Optional, Tuple

import numpy as np
from uam_common.dynamics import image_acceleration
from uam_common.geometry import E3, GRAVITY_MPS2
from uam_common.thrust import thrust_vector_to_attitude
from uam_control.baselines import (METHODS, NdoConfig, NonlinearDisturbanceObserver,
                                   pd_positioning_accel)
from uam_control.controller import ControlInput, HANDOVER, HybridController, MODES
from uam_control.friction import ContactFeedforward
from uam_control.observer import DisturbanceObserver, hover_disturbance_w, ObserverConfig
from uam_perception.detector import DetectorConfig, TagDetector
from uam_perception.moments import image_moments
from uam_perception.rate_estimator import RateEstimator, RateEstimatorConfig
from uam_perception.virtual_camera import camera_to_virtual, corners_to_virtual, ProjectionError
from uam_sim.bringup.scenario_params import bridge_thrust_model
from uam_sim.world.hold import HoldEstimator, PositionHold
from uam_sim.world.plant import SENSOR_AXES
from uam_sim.world.realism import Airframe
from uam_sim.world.scenario import Scenario
from uam_sim.world.scenario_control import (controller_config, friction_config,
                                            mission_config, moments_config)


class RunError(ValueError):
    """Invalid run options; the message names the option and the allowed values."""


@dataclass(frozen=True)
class RunOptions:
    """How to run a scenario.

    Attributes:
        method: one of ``METHODS``.
        disturbance: overrides the scenario's disturbance kind (None keeps it).
        seed: seeds the plant noise, the disturbance and the camera noise.
        ideal_features: skip rendering and detection (true corners + 0.3 px noise).
        duration_s: overrides the scenario's duration (None keeps it).
        corner_noise_px: corner noise of the ideal features, px.
        ideal_plant: switch every realism term off (the vehicle is its model).
        force_sensor: ``xyz`` or ``normal`` overrides the scenario's sensor (None keeps it).
    """

    method: str = 'proposed'
    disturbance: Optional[str] = None
    seed: int = 0
    ideal_features: bool = False
    duration_s: Optional[float] = None
    corner_noise_px: float = 0.3
    latency_compensation: bool = False
    blackout: Optional[Tuple[str, float, float]] = None
    ideal_plant: bool = False
    force_sensor: Optional[str] = None

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise RunError(f'method = {self.method!r}; allowed: {", ".join(METHODS)}')
        if self.force_sensor not in (None,) + SENSOR_AXES:
            raise RunError(f'force_sensor = {self.force_sensor!r}; allowed: '
                           f'{", ".join(SENSOR_AXES)}')
        if self.blackout is not None:
            try:
                mode, offset, length = self.blackout
                ok = mode in MODES and float(offset) >= 0.0 and float(length) > 0.0
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise RunError(f'blackout = {self.blackout!r}: expected (mode, offset_s >= 0, '
                               f'duration_s > 0) with mode one of {", ".join(MODES)}')


@dataclass
class RunLog:
    """Per control period, arrays over time (``t_s`` (N,)), plus the mode transitions."""

    scenario: str
    options: RunOptions
    t_s: List[float] = field(default_factory=list)
    mode: List[str] = field(default_factory=list)
    p_cam_w: List[np.ndarray] = field(default_factory=list)
    tool_w: List[np.ndarray] = field(default_factory=list)
    q_true: List[np.ndarray] = field(default_factory=list)
    q_meas: List[np.ndarray] = field(default_factory=list)
    q_dot_est: List[np.ndarray] = field(default_factory=list)
    q_star: List[np.ndarray] = field(default_factory=list)
    h_true: List[np.ndarray] = field(default_factory=list)
    h_star: np.ndarray = field(default_factory=lambda: np.zeros(3))
    d_true_w: List[np.ndarray] = field(default_factory=list)
    d_hat_w: List[np.ndarray] = field(default_factory=list)
    f_cmd_w: List[np.ndarray] = field(default_factory=list)
    corners_px: List[np.ndarray] = field(default_factory=list)
    transitions: List[Tuple[float, str, str]] = field(default_factory=list)
    frames: int = 0
    detections: int = 0
    lost_frames: int = 0
    p_tag_w: np.ndarray = field(default_factory=lambda: np.zeros(3))
    r_v: np.ndarray = field(default_factory=lambda: np.eye(3))

    def arrays(self) -> Dict[str, np.ndarray]:
        """Return every per-period series as a numpy array."""
        names = ('t_s', 'p_cam_w', 'tool_w', 'q_true', 'q_meas', 'q_dot_est', 'q_star',
                 'h_true', 'd_true_w', 'd_hat_w', 'f_cmd_w', 'corners_px')
        out = {n: np.asarray(getattr(self, n), dtype=float) for n in names}
        out['mode'] = np.asarray(self.mode)
        return out


class _Perception:
    """Detector -> virtual moments -> Kalman q_dot; the same cores as the perception nodes."""

    def __init__(self, scn: Scenario, opts: RunOptions) -> None:
        self.scn = scn
        self.opts = opts
        self.camera = scn.make_camera(opts.seed)
        info = self.camera.camera_info()
        self.k = np.asarray(info['K'], dtype=float)
        dist = np.asarray(info['D'], dtype=float)
        self.dist = dist if np.count_nonzero(dist) else None     # None: pinhole, no test per frame
        self.detector = TagDetector(DetectorConfig(family=scn.camera.tag_family,
                                                   tag_id=scn.camera.tag_id))
        self.moments_cfg = moments_config(scn)
        self.r_v = scn.R_v
        self.r_c = np.asarray(scn.plant.R_c)
        self.rng = np.random.default_rng(np.random.SeedSequence([opts.seed, 7]))

    def corners(self, p_cam: np.ndarray, r_cam: np.ndarray) -> Optional[np.ndarray]:
        """Return the tag corners seen in a frame captured at this pose, or None."""
        if self.opts.ideal_features:
            c = self.camera.project_corners(p_cam, r_cam)
            if not self.camera.corners_visible(c):
                return None
            return c + self.rng.normal(0.0, self.opts.corner_noise_px, c.shape)
        return self.detector.detect(self.camera.render(p_cam, r_cam))

    def moments(self, corners: np.ndarray, r_wb: np.ndarray) -> Optional[np.ndarray]:
        """Return q of the corners with the body attitude of the frame's stamp, or None."""
        r_vc = camera_to_virtual(self.r_v, r_wb, self.r_c)
        try:
            vpx = corners_to_virtual(corners, self.k, self.dist, r_vc,
                                     self.moments_cfg.focal_px)
            return image_moments(vpx, self.moments_cfg)
        except (ProjectionError, ValueError):
            return None


def _make_observer(method: str, cfg) -> Optional[object]:
    if method in ('proposed', 'proposed_ff'):
        return DisturbanceObserver(ObserverConfig.from_controller(cfg))
    if method == 'ref25':
        return NonlinearDisturbanceObserver(NdoConfig(mass_kg=cfg.mass_kg, r_v=cfg.r_v))
    return None


def run_scenario(scn: Scenario, opts: RunOptions) -> Scenario:
    """Return the scenario as the run flies it: realism off or the sensor kind replaced."""
    return replace(scn, realism=scn.realism.flown(opts.ideal_plant, opts.force_sensor))


def run_closed_loop(scn: Scenario, opts: RunOptions = RunOptions()) -> RunLog:
    """Fly a scenario headless and return the log (see the module doc for the loop)."""
    scn = run_scenario(scn, opts)
    cfg = controller_config(scn)
    mission = mission_config(scn)
    plant = scn.make_plant(opts.seed, opts.disturbance)
    airframe = Airframe(scn.realism, bridge_thrust_model(cfg.mass_kg), opts.seed)
    r_s = np.asarray(scn.plant.sensor_R_b)
    # proposed_ff: the friction model starts from the surface's mu as the operator knows it
    # (the graph's hybrid_controller owns the same ContactFeedforward: friction_config)
    friction = ContactFeedforward(friction_config(scn), scn.R_v) \
        if opts.method == 'proposed_ff' else None
    perception = _Perception(scn, opts)
    estimator = RateEstimator(RateEstimatorConfig())
    observer = _make_observer(opts.method, cfg)
    # Every method starts from the hover the autopilot's own hold flew (the bridge's
    # fcu/hover_thrust, in the model's newtons, along the hold's trimmed thrust axis: level
    # in truth is R_bias e3 in the autopilot's estimate): the observers start their estimate
    # from it, the methods without one keep it as a constant feed-forward.
    weight_n = plant.config.mass_kg * GRAVITY_MPS2
    hover_n = airframe.model_thrust.to_newton(airframe.normalized_from_thrust(weight_n))
    d_hover = hover_disturbance_w(cfg.mass_kg, hover_n, airframe.r_bias @ E3)
    if observer is not None:
        observer.reset(d_hover)
    if opts.method == 'ref23':
        controller = HybridController(cfg, mission, scn.mission.trajectory,
                                      positioning=pd_positioning_accel, feedforward=False)
    else:
        controller = HybridController(cfg, mission, scn.mission.trajectory)
    r_v = scn.R_v
    dt = 1.0 / scn.control_hz
    cam_period = 1.0 / scn.camera_hz
    delay_s = scn.camera_delay_frames * cam_period
    duration = scn.duration_s if opts.duration_s is None else float(opts.duration_s)
    # (capture time, stamp, q, corners): released by the capture time, stamped by the camera
    queue: Deque[Tuple[float, float, Optional[np.ndarray], Optional[np.ndarray]]] = deque()
    log = RunLog(scenario=scn.name, options=opts, h_star=cfg.h_star, p_tag_w=scn.tag_center_w,
                 r_v=r_v)
    f_cmd = cfg.mass_kg * GRAVITY_MPS2 * E3
    d_hat = np.clip(d_hover, -cfg.d_hat_limit_n, cfg.d_hat_limit_n)
    next_frame = 0.0
    t_obs: Optional[float] = None
    q_last: Optional[np.ndarray] = None
    nan3 = np.full(3, np.nan)
    nan42 = np.full((4, 2), np.nan)
    # The autopilot's hold flies the real vehicle (its hover-thrust estimate has converged).
    hold = PositionHold(mass_kg=plant.config.mass_kg, max_thrust_n=cfg.thrust.f_max_n)
    hold_estimate = HoldEstimator(seed=opts.seed)
    blackout_t0: Optional[float] = None
    controller.start('scenario start')
    n_steps = int(round(duration / dt))
    for k in range(n_steps + 1):
        t = k * dt
        f_e_true = plant.contact_force_w()
        p_cam, r_cam = plant.camera_pose_w()       # (the pose stays until plant.advance)
        if opts.blackout is not None and blackout_t0 is None and \
                controller.mode == opts.blackout[0]:
            blackout_t0 = t + float(opts.blackout[1])
        if t + 1e-9 >= next_frame:
            next_frame += cam_period
            dark = blackout_t0 is not None and \
                blackout_t0 <= t < blackout_t0 + float(opts.blackout[2])
            corners = None if dark else perception.corners(p_cam, r_cam)
            log.frames += 1
            stamp = airframe.camera_stamp(t)
            q = None if corners is None else perception.moments(
                corners, airframe.attitude_estimate(plant, stamp))
            log.detections += corners is not None
            queue.append((t, stamp, q, corners))
        # The wrench in W with the autopilot's attitude, as the nodes turn it (f_e = R R_s f_s).
        f_e_meas = -(airframe.attitude_estimate(plant, t) @ (r_s @ plant.force_sensor()))
        if friction is not None:       # friction as a known part of the contact force
            f_e_meas = friction.contact_force_w(f_e_meas, d_hat, dt)[0]
        new_q = None
        shown = None
        while queue and queue[0][0] + delay_s <= t + 1e-9:
            _, t_cap, q, corners = queue.popleft()
            shown = corners
            accel = image_acceleration(r_v, cfg.mass_kg, f_cmd, f_e_meas, d_hat)
            if q is None:
                log.lost_frames += 1
                estimator.predict(t_cap, accel)
                new_q = None
            elif estimator.update(t_cap, q, accel):
                if opts.latency_compensation:
                    q_now, qd_now = estimator.extrapolate(t, accel)
                    new_q = (q_now, qd_now, t_cap)
                else:
                    new_q = (q, estimator.q_dot, t_cap)      # as image_moments publishes
        have = new_q is not None
        if have:
            q_m, qd_m, t_cap = new_q
            q_last = q_m
            if observer is not None:
                d_hat = observer.update(0.0 if t_obs is None else t_cap - t_obs, q_m, qd_m,
                                        f_cmd, f_e_meas)
            t_obs = t_cap
        out = controller.step(ControlInput(
            t, new_q[0] if have else None, new_q[1] if have else None, f_e_meas, d_hat,
            q_age_s=(t - new_q[2]) if have else 0.0))
        if friction is not None:
            friction.stepped(out.q_star_dot, out.mode)
        if out.mode == HANDOVER:
            st = plant.state
            p_est, v_est = hold_estimate.update(t, st.p_w, st.v_w)
            if hold.kind is None:
                hold.engage('position', p_est, scn.yaw0_rad)
            thrust_n, q_sp = hold.command(dt, p_est, v_est)
            plant.command(thrust_n, airframe.attitude_target(q_sp))
        else:
            hold.release()
            if out.f_w is not None:
                f_cmd = out.f_w
            sp = thrust_vector_to_attitude(f_cmd, scn.yaw0_rad, cfg.thrust)
            airframe.command(plant, sp.thrust_n, sp.q_wxyz)
        log.t_s.append(t)
        log.mode.append(out.mode)
        log.p_cam_w.append(p_cam)
        log.tool_w.append(plant.tool_tip_w())
        # (the arrays appended are fresh copies from the cores: no further copy needed)
        log.q_meas.append(q_last if q_last is not None else nan3)
        log.q_dot_est.append(estimator.q_dot)
        log.q_star.append(out.q_star)
        log.h_true.append(f_e_true)
        log.d_true_w.append(plant.disturbance_w())
        log.d_hat_w.append(d_hat)
        log.f_cmd_w.append(f_cmd)
        log.corners_px.append(shown if shown is not None else nan42)
        if k < n_steps:
            plant.advance(dt)
    # q_true = R_v^T (p_tag - p_cam) and h = -R_v^T f_e, for the whole run at once
    log.q_true = list((scn.tag_center_w[None, :] - np.asarray(log.p_cam_w)) @ r_v)
    log.h_true = list(-np.asarray(log.h_true) @ r_v)
    log.transitions = list(controller.log.entries)
    return log
