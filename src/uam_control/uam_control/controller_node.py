"""ROS 2 node ``hybrid_controller``: the hybrid law and the mode machine (DESIGN §7-§9).

Thin shell around ``uam_control.controller.HybridController`` (and ``uam_control.teach``).

Topics (relative names):
    subscribes ``image_moments``, ``image_moments/rate`` (geometry_msgs/Vector3Stamped, V,
        RELIABLE): one control step per (q, q_dot) pair with the same stamp.
    subscribes ``disturbance`` (geometry_msgs/Vector3Stamped, W, N): the newest d_hat
        (zero before the first one).
    subscribes ``contact_wrench`` (geometry_msgs/WrenchStamped): force ON the UAM in the
        sensor frame (base_link rotated by ``sensor_rotation_zyx_rad``), to W with the
        ``imu`` attitude, ``f_e_w = R_wb R_bs f_s``; the newest, taken from its reader at
        each step (polled, ``uam_common.ros.polled``: no executor wake-up per sample).
    subscribes ``imu`` (sensor_msgs/Imu, LATEST: keep last 1): attitude of base_link in W
        (ENU); ``contact_wrench`` is LATEST too.
    subscribes ``fcu/state`` (std_msgs/String, LATCHED; the bridge's JSON): the first one
        with ``link_alive`` decides the start mode (``uam_control.rejoin``): the vehicle
        armed -> HANDOVER ("restarted in flight: ..."), it commands nothing; else IDLE.
    publishes ``cmd/force`` (geometry_msgs/Vector3Stamped, RELIABLE): thrust vector in W,
        N, frame ``world``, stamp = the stamp of the image_moments sample it was computed
        from (see Timer for steps without a sample); nothing in IDLE and TEACH (in TEACH
        the hover thrust m g e3 when ``teach_hold``).
    publishes ``controller/mode`` (std_msgs/String, LATCHED): ``'<MODE>: <reason>'`` with
        the core's transition text, at start-up (IDLE; HANDOVER once the first fcu/state
        shows the vehicle armed) and on every transition.
    publishes ``controller/error`` (geometry_msgs/Vector3Stamped, V): e = q - q*.
    publishes ``controller/markers`` (visualization_msgs/MarkerArray, LATCHED, 10 Hz,
        ``uam_common.scene.vehicle_markers``): namespaces ``tool_tip`` (sphere, frame
        ``tool_tip``), ``contact_force`` (arrow from the tool tip, frame ``force_sensor``,
        the newest contact_wrench force at 0.02 m/N, stamped as it), ``mode`` (text);
        only while someone subscribes (a viewer's topic: no CPU on the vehicle without one).
    publishes ``controller/force`` and ``controller/force_reference``
        (geometry_msgs/Vector3Stamped, V, N, 10 Hz, for plots): the contact force the tool
        applies, h = -R_v^T f_e_w, and h*.
    publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz): status
        ``hybrid_controller`` (``uam_common.ros.diagnostics.NodeDiagnostics``): input rates
        (``image_moments`` counts the pairs), cmd/force rate, drops, moments latency;
        ``ready`` (``uam_common.diagnostics.READINESS``): the moment pairs, disturbance,
        imu and contact_wrench fresh and controller/mode published.

Timer: at ``control_rate_hz`` the controller steps with q = None when no moment arrived
for more than ``lost_periods`` (1.5) periods, so tag loss leads to HOLD after ``t_lost_s``
(and a clean recovery when the tag returns). Such a step publishes its command only once
no moment arrived for ``command_gap_s`` (0.1 s): a frame that is merely late keeps the last
command (zero-order hold) instead of interleaving a blind q = None command with the real
ones. A blind command carries the stamp of the last moments sample (no newer image went
into it), so ``cmd/force`` stamps never go backwards when a late frame arrives after it.
Every moments pair resets the timer: while the images come it is never due (each wake-up
of the executor costs ~0.1 ms of CPU, issue 20), and it fires one period after the last
one, then every period, as before.
The core steps such a sample on the moments' timeline: the node clock minus the latency of
the last sample. Data ages (q, force, attitude) are the
node clock minus the newest stamp.

The ``method`` parameter (``uam_control.baselines.MethodSettings``, ``uam-graph --method``):
``ref23`` flies that method's PD positioning without the reference feed-forward; every other
method flies the proposed laws with the ``disturbance`` it gets (the observer node's
estimate, or for ``no_observer`` / ``ref23`` the hover feed-forward it publishes).
``proposed_ff``: this node owns the friction model (``uam_control.friction
.ContactFeedforward``, settings ``friction.*``: ``mu0`` the surface's mu, ``sensor_axes`` the
sensor flown; ``mu_hat`` adapts from the ``disturbance`` it gets). Each step takes the contact
force as the model gives it (with a normal sensor the reading put on the surface normal,
plus the friction ``f_mu`` from the previous step's ``q*_dot`` while SLIDING) and
publishes its known part ``f_model - f_e`` on ``controller/contact_feedforward``
(geometry_msgs/Vector3Stamped, W, N, frame ``world``, RELIABLE, stamped as ``cmd/force``),
which ``disturbance_observer`` and ``image_moments`` add to their measured ``f_e``.

Services:
    ``controller/start`` (std_srvs/Trigger): IDLE / HOLD / HANDOVER / DONE -> POSITIONING;
        refused with ``not ready: <the missing pieces>`` until the whole image pipeline
        is live: an ``image_moments`` / ``image_moments/rate`` pair and a ``disturbance``
        stamped within ``t_lost_s`` and ``imu`` and ``contact_wrench`` within
        ``t_stale_s`` (starting earlier would only trip the tag-lost or the stale-input
        failsafe, or, without the disturbance observer's hover estimate, command m g alone
        instead of the thrust the hold flew with), e.g. ``not ready: waiting for
        image_moments with image_moments/rate; waiting for disturbance``.
    ``controller/abort`` (std_srvs/Trigger): any flying mode -> RETREAT.
    ``controller/teach`` (std_srvs/SetBool): true -> TEACH, records q(t) from
        image_moments; false -> the recording is smoothed, resampled to
        ``control_rate_hz``, saved to ``teach_output`` (YAML or CSV by extension, with
        timestamps, a*, z* = ``contact_depth_m`` and the source) and becomes the SLIDING
        reference (the controller returns to IDLE); with ``approach_at_trajectory_start``
        the approach pose moves to its start.

Parameters: ``PARAMETERS``, generated from the settings: the tables of
``uam_control.params`` (gains, mission, ``trajectory.*``), the vehicle-wide ``mass_kg``,
``r_v_zyx_rad``, ``sensor_rotation_zyx_rad`` (``uam_common.vehicle``), ``TeachConfig``
(``control_rate_hz``, ``teach_smoothing_window_s``), ``ControllerNodeSettings`` and
``StampSettings``; see ``config/hybrid_controller.yaml``. The gains of
``uam_control.params.TUNABLE_GAINS`` may change at run time (``uam_common.ros.tunable``):
the on-set callback validates a change by building the ``ControllerConfig`` (refused with
its reason if invalid), the post-set callback applies it through
``HybridController.retune``, which keeps the state.

Bad input (dropped, counted in ``node.drops[reason]``, throttled warning, never a crash):
``bad_moments``, ``bad_rate``, ``bad_disturbance``, ``bad_wrench``, ``bad_imu``,
``future_stamp``, ``out_of_order``, ``no_attitude``, ``bad_fcu_state``.
"""

import dataclasses
import json
import math
import sys
from typing import Any, Optional, Sequence, Tuple

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
import numpy as np
from numpy.typing import NDArray
from rclpy.node import Node
from sensor_msgs.msg import Imu
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from uam_common.diagnostics import READINESS
from uam_common.errors import ConfigError, NodeConfigError
from uam_common.geometry import E3, GRAVITY_MPS2, rot_zyx
from uam_common.modes import Mode
from uam_common.ros import fast_msgs
from uam_common.ros.conversions import (array_to_vector3, sec_to_stamp, stamp_to_sec,
                                        vector3_to_array)
from uam_common.ros.diagnostics import NodeDiagnostics
from uam_common.ros.inputs import DropCounter, InputCache, moment_handler
from uam_common.ros.node import declare_table, node_now_s, ParamTable, run_node, settings_table
from uam_common.ros.qos import CONTACT_FEEDFORWARD_TOPIC, LATCHED, LATEST, RELIABLE
from uam_common.ros.tunable import TunableGains
from uam_common.ros.viz import marker_array
from uam_common.scene import vehicle_markers
from uam_common.settings import from_params, setting
from uam_common.stamps import MomentPairs, StampGate, StampSettings
from uam_common.vehicle import vehicle_params
from uam_control.baselines import MethodSettings, pd_positioning_accel
from uam_control.config import ControllerConfig, MissionConfig
from uam_control.controller import ControlInput, HybridController
from uam_control.friction import ContactFeedforward, FrictionConfig
from uam_control.params import (controller_config_from_params, GAIN_PARAMETERS,
                                mission_config_from_params, MISSION_PARAMETERS,
                                trajectory_from_params, TRAJECTORY_PARAMETERS,
                                VEHICLE_GAIN_PARAMETERS, with_tuned_gains)
from uam_control.rejoin import knows_the_vehicle, start_mode
from uam_control.teach import TeachConfig, Teacher, TeachError
from visualization_msgs.msg import MarkerArray


@dataclasses.dataclass(frozen=True)
class ControllerNodeSettings:
    """The node shell's own settings (the rate and the smoothing are ``TeachConfig``'s)."""

    lost_periods: float = setting(1.5, lo=1.0, hi=100.0,
                                  doc='the timer steps with q = None after this many control '
                                      'periods without a moment')
    command_gap_s: float = setting(0.1, lo=0.0, hi=10.0, unit='s',
                                   doc='a timer step publishes its command only after this '
                                       'long without moments (shorter gaps keep the last '
                                       'command)')
    approach_at_trajectory_start: bool = setting(True, doc='position to the start (q*_x, q*_y) '
                                                           'of the sliding trajectory instead '
                                                           'of approach_xy_m (also after '
                                                           'teaching)')
    auto_start: bool = setting(False, doc='start (IDLE -> POSITIONING) on the first valid '
                                          'sample')
    teach_output: str = setting('taught_trajectory.yaml', doc='file written when teaching ends '
                                                              '(.yaml, .yml or .csv)')
    teach_hold: bool = setting(False, doc='in TEACH command the hover thrust m g e3 instead of '
                                          'nothing')
    teach_a_star_px2: float = setting(0.0, lo=0.0, hi=1e12, unit='px^2',
                                      doc='a* stored with a taught trajectory (0 = none)')


MARKER_PERIOD_S = 0.1    # controller/markers at 10 Hz

PARAMETERS: ParamTable = settings_table(
    VEHICLE_GAIN_PARAMETERS, GAIN_PARAMETERS, MISSION_PARAMETERS, TRAJECTORY_PARAMETERS,
    TeachConfig, ControllerNodeSettings, vehicle_params('sensor_rotation_zyx_rad'),
    StampSettings, MethodSettings, FrictionConfig)


class ControllerNode(Node):
    """The ``hybrid_controller`` node (see the module docstring).

    Raises:
        NodeConfigError: for a bad parameter or trajectory (the message names it).
    """

    def __init__(self, **kwargs) -> None:
        super().__init__('hybrid_controller', **kwargs)
        p = declare_table(self, PARAMETERS)
        try:
            cfg = controller_config_from_params(p)
            mission = mission_config_from_params(p)
            trajectory = trajectory_from_params(p, mission.contact_depth_m)
            self._approach_at_start = p['approach_at_trajectory_start']
            mission = self._mission_for(mission, trajectory)
            self._teach_config = from_params(TeachConfig, p)
            self.method = from_params(MethodSettings, p).method
            friction = from_params(FrictionConfig, p)
        except (ConfigError, OSError, ValueError) as exc:
            raise NodeConfigError(str(exc)) from None
        if p['teach_output'].rsplit('.', 1)[-1].lower() not in ('yaml', 'yml', 'csv'):
            raise NodeConfigError(f'teach_output = {p["teach_output"]!r} must end in .yaml, '
                                  '.yml or .csv')
        if self.method == 'ref23':
            self.controller = HybridController(cfg, mission, trajectory,
                                               positioning=pd_positioning_accel,
                                               feedforward=False)
        else:
            self.controller = HybridController(cfg, mission, trajectory)
        self.teacher = Teacher(self._teach_config)
        self._period_s = 1.0 / p['control_rate_hz']
        self._lost_after_s = p['lost_periods'] * self._period_s
        self._command_gap_s = p['command_gap_s']
        self._auto_start = p['auto_start']
        self._auto_started = False
        self._teach_hold = p['teach_hold']
        self._drops = DropCounter(self)
        self.drops = self._drops.counts
        self._gate = StampGate(self._drops, p['max_future_s'])
        self.diagnostics = NodeDiagnostics(self, self.drops, 'image_moments',
                                           readiness=READINESS['hybrid_controller'])
        self.inputs = InputCache(self, self._drops, self._gate,
                                 rot_zyx(*p['sensor_rotation_zyx_rad']),
                                 diagnostics=self.diagnostics)
        self._pairs = MomentPairs()
        self._last_rx_s: Optional[float] = None
        self._last_stamp: Optional[Any] = None
        self._latency_s = 0.0
        self._logged = 0
        self.steps = 0
        self.lost_steps = 0
        self.commands = 0
        self._pub_force = self.create_publisher(Vector3Stamped, 'cmd/force', RELIABLE)
        self._pub_mode = self.create_publisher(String, 'controller/mode', LATCHED)
        self._pub_error = self.create_publisher(Vector3Stamped, 'controller/error', RELIABLE)
        self._pub_markers = self.create_publisher(MarkerArray, 'controller/markers', LATCHED)
        self._pub_h = self.create_publisher(Vector3Stamped, 'controller/force', RELIABLE)
        self._pub_h_star = self.create_publisher(Vector3Stamped, 'controller/force_reference',
                                                 RELIABLE)
        self._wrench_s: Optional[Tuple[Any, NDArray]] = None
        # proposed_ff: the friction model is this node's; its known force goes out each step
        self.friction = ContactFeedforward(friction, cfg.r_v) \
            if self.method == 'proposed_ff' else None
        self._pub_ff = self.create_publisher(Vector3Stamped, CONTACT_FEEDFORWARD_TOPIC,
                                             RELIABLE) if self.friction else None
        self._t_ff: Optional[float] = None
        # Inputs first: with several messages ready the executor serves them in this order.
        # Sensor inputs keep the newest sample only (a backlog is stale by definition).
        self.create_subscription(Imu, 'imu', self.inputs.on_imu, LATEST)
        self.inputs.subscribe_wrench(LATEST, self._on_wrench)   # polled (issue 20)
        self.create_subscription(Vector3Stamped, 'disturbance', self.inputs.on_disturbance,
                                 RELIABLE)
        self.create_subscription(Vector3Stamped, 'image_moments', moment_handler(
            self, self._drops, self._gate, self._pairs, 'q', self._on_pair), RELIABLE)
        self.create_subscription(Vector3Stamped, 'image_moments/rate', moment_handler(
            self, self._drops, self._gate, self._pairs, 'rate', self._on_pair), RELIABLE)
        # a controller restarted in flight joins it in HANDOVER (uam_control.rejoin)
        self._fcu_sub = self.create_subscription(String, 'fcu/state', self._on_fcu_state,
                                                 LATCHED)
        self.create_service(Trigger, 'controller/start', self._on_start)
        self.create_service(Trigger, 'controller/abort', self._on_abort)
        self.create_service(SetBool, 'controller/teach', self._on_teach)
        self.gains = TunableGains(self, p, with_tuned_gains, controller_config_from_params,
                                  self._retune)
        self._step_timer = self.create_timer(self._period_s, self._on_timer)
        self.create_timer(MARKER_PERIOD_S, self._publish_viz)
        self.mode_text = f'{self.controller.mode}: start-up'
        self._pub_mode.publish(String(data=self.mode_text))
        self.diagnostics.output('controller/mode')
        ff = f', friction model mu0 {friction.mu0}, k_mu {friction.k_mu} 1/s, ' \
            f'{friction.sensor_axes} sensor' if self.friction else ''
        self.get_logger().info(f'hybrid_controller: method {self.method}{ff}, m {cfg.mass_kg} '
                               f'kg, {p["trajectory.type"]} trajectory of '
                               f'{trajectory.duration_s:.1f} s, {p["control_rate_hz"]} Hz')

    def _on_wrench(self, msg: WrenchStamped) -> None:
        self.inputs.on_wrench(msg)
        self._wrench_s = (msg.header.stamp, vector3_to_array(msg.wrench.force))

    def _publish_viz(self) -> None:
        """Publish the markers and the force against h* (10 Hz; for viewers and plots)."""
        f_e = self.inputs.f_e_w()     # first: takes the newest contact_wrench (polled)
        stamp, force_s = self._wrench_s if self._wrench_s else (None, None)
        mode = self.mode_text.split(':', 1)[0]
        if self._pub_markers.get_subscription_count() > 0:     # viewers only (issue 20)
            self._pub_markers.publish(marker_array(vehicle_markers(force_s, mode), stamp))
        cfg = self.controller.config
        now = self.get_clock().now().to_msg()
        h = -(cfg.R_v.T @ f_e)
        for pub, vec in ((self._pub_h, h), (self._pub_h_star, cfg.h_star)):
            out = Vector3Stamped(vector=array_to_vector3(vec))
            out.header.stamp = now
            out.header.frame_id = 'virtual_camera'
            pub.publish(out)

    def _mission_for(self, mission: MissionConfig, trajectory: Any) -> MissionConfig:
        """Return ``mission`` approaching the trajectory's start when so configured."""
        if not self._approach_at_start:
            return mission
        q0 = np.asarray(trajectory.sample(0.0)[0], dtype=float)
        return dataclasses.replace(mission, approach_xy_m=(float(q0[0]), float(q0[1])))

    # ----- parameters -----------------------------------------------------------------
    def _retune(self, cfg: ControllerConfig) -> None:
        """Apply accepted gains through the core (``retune`` keeps its state)."""
        self.controller.retune(cfg)
        self.get_logger().info(f'gains now k_c {cfg.k_c}, gamma {cfg.gamma}, k_r {cfg.k_r}, '
                               f'M {cfg.M}, C {cfg.C}, K {cfg.K}, h* {list(cfg.h_star_n)}')

    # ----- services -------------------------------------------------------------------
    def _on_start(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        # Refused until the whole image pipeline is live: the image moments with their rate
        # (camera -> tag_detector -> image_moments) and the disturbance estimate younger
        # than t_lost, the attitude and the contact force younger than t_stale. Starting
        # earlier would only trip the tag-lost or the stale-input failsafe on the first steps.
        now = node_now_s(self)
        force_age, att_age = self._ages(now)
        mission = self.controller.mission
        missing = []
        if self._last_stamp is None:
            missing.append('waiting for image_moments with image_moments/rate')
        else:
            q_age = max(0.0, now - stamp_to_sec(self._last_stamp))
            if q_age > mission.t_lost_s:
                missing.append(f'image_moments {q_age:.2f} s old (t_lost {mission.t_lost_s:g} '
                               's)')
        # the disturbance estimate too (the observer's hover estimate before the start):
        # a first command without it is m g alone, short of the thrust the hold flew with
        if self.inputs.d_hat is None:
            missing.append('waiting for disturbance')
        else:
            d_age = max(0.0, now - self.inputs.d_hat[0])
            if d_age > mission.t_lost_s:
                missing.append(f'disturbance {d_age:.2f} s old (t_lost {mission.t_lost_s:g} s)')
        for name, age in (('imu', att_age), ('contact_wrench', force_age)):
            if math.isinf(age):
                missing.append(f'waiting for {name}')
            elif age > mission.t_stale_s:
                missing.append(f'{name} {age:.2f} s old (t_stale {mission.t_stale_s:g} s)')
        if missing:
            response.success = False
            response.message = 'not ready: ' + '; '.join(missing)
            return response
        response.success, response.message = self.controller.start('start service')
        return response

    def _on_abort(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        response.success, response.message = self.controller.abort('abort service')
        return response

    def _on_teach(self, request: SetBool.Request, response: SetBool.Response
                  ) -> SetBool.Response:
        c = self.controller
        if request.data:
            ok, text = c.teach(True)
            if ok:
                self.teacher.reset()
            response.success, response.message = ok, text
            return response
        if c.mode != Mode.TEACH:
            response.success, response.message = c.teach(False)
            return response
        p = self.gains.values
        a_star = p['teach_a_star_px2'] if p['teach_a_star_px2'] > 0.0 else None
        try:
            traj = self.teacher.finish(
                a_star=a_star, z_star=c.mission.contact_depth_m,
                source=f'hybrid_controller teach, {self.teacher.n_samples} samples of '
                       'image_moments')
            path = traj.save(p['teach_output'])
        except (TeachError, OSError, ValueError) as exc:
            response.success = False
            response.message = f'nothing saved, still teaching: {exc}'
            return response
        c.teach(False)
        c.set_trajectory(traj)
        c.mission = self._mission_for(c.mission, traj)
        response.success = True
        response.message = f'saved {traj.duration_s:.2f} s to {path}; it is the sliding ' \
                           'reference now'
        self.get_logger().info(response.message)
        return response

    # ----- inputs ---------------------------------------------------------------------
    def _on_fcu_state(self, msg: String) -> None:
        """Decide the start mode on the first fcu/state with the link: armed -> HANDOVER."""
        try:
            state = json.loads(msg.data)
        except ValueError:
            self._drops.drop('bad_fcu_state', f'fcu/state is not JSON: {msg.data[:40]!r}')
            return
        if self._fcu_sub is None or not knows_the_vehicle(state):
            return
        self.destroy_subscription(self._fcu_sub)   # only the first one decides
        self._fcu_sub = None
        decision = start_mode(state)
        if decision is None:
            return
        ok, _ = self.controller.rejoin(decision[1])
        if ok:
            self.get_logger().warning(decision[1])

    def _ages(self, now_s: float) -> Tuple[float, float]:
        wrench, att = self.inputs.wrench, self.inputs.attitude.latest
        force_age = float('inf') if wrench is None else max(0.0, now_s - wrench[0])
        att_age = float('inf') if att is None else max(0.0, now_s - att[0])
        return force_age, att_age

    def _on_pair(self, msg: Vector3Stamped, t_s: float, q: NDArray, q_dot: NDArray) -> None:
        self.diagnostics.input('image_moments', msg.header.stamp)
        now = node_now_s(self)
        self._last_rx_s = now
        self._step_timer.reset()      # not due while the images come (module docstring)
        self._last_stamp = msg.header.stamp
        self._latency_s = max(0.0, now - t_s)
        if self._auto_start and not self._auto_started and self.controller.mode == Mode.IDLE:
            self._auto_started = True
            self.controller.start('auto_start: first valid sample')
        self._step(t_s, q, q_dot, now, msg.header.stamp)
        if self.controller.mode == Mode.TEACH:      # after the step: it applies a pending TEACH
            self.teacher.add(t_s, q)

    def _on_timer(self) -> None:
        now = node_now_s(self)
        if self._last_rx_s is not None and now - self._last_rx_s <= self._lost_after_s:
            return
        self.lost_steps += 1
        t_s = now - self._latency_s
        publish = self._last_rx_s is None or now - self._last_rx_s > self._command_gap_s
        stamp = sec_to_stamp(t_s) if self._last_stamp is None else self._last_stamp
        self._step(t_s, None, None, now, stamp, publish)

    # ----- the step -------------------------------------------------------------------
    def _step(self, t_s: float, q: Optional[NDArray], q_dot: Optional[NDArray], now_s: float,
              stamp: Any, publish: bool = True) -> None:
        force_age, att_age = self._ages(now_s)
        d_hat = np.zeros(3) if self.inputs.d_hat is None else self.inputs.d_hat[1]
        f_e = self.inputs.f_e_w()
        if self.friction is not None:      # proposed_ff: the contact force as the model has it
            f_e = self._contact_feedforward(t_s, f_e, d_hat, stamp)
        out = self.controller.step(ControlInput(
            t_s=t_s, q=q, q_dot=q_dot, f_e_w=f_e, d_hat_w=d_hat,
            q_age_s=max(0.0, now_s - t_s), force_age_s=force_age, attitude_age_s=att_age))
        self.steps += 1
        if self.friction is not None:
            self.friction.stepped(out.q_star_dot, out.mode)
        entries = self.controller.log.entries
        for _, mode, reason in entries[self._logged:]:
            self.mode_text = f'{mode}: {reason}'
            self._pub_mode.publish(String(data=self.mode_text))
            self.get_logger().info(f'mode {self.mode_text}')
            self.diagnostics.output('controller/mode')
        self._logged = len(entries)
        f_w = out.f_w
        if f_w is None and out.mode == Mode.TEACH and self._teach_hold:
            f_w = self.controller.config.mass_kg * GRAVITY_MPS2 * E3
        if f_w is not None and publish:
            self._pub_force.publish(fast_msgs.vector3_stamped(stamp, 'world', f_w[0], f_w[1],
                                                              f_w[2]))
            self.diagnostics.output('cmd/force')
            self.commands += 1
        if q is not None:
            e = out.e
            self._pub_error.publish(fast_msgs.vector3_stamped(stamp, 'virtual_camera', e[0],
                                                              e[1], e[2]))

    def _contact_feedforward(self, t_s: float, f_e: NDArray, d_hat: NDArray, stamp: Any
                             ) -> NDArray:
        """Return the model's contact force of this step; publish its known part."""
        dt = 0.0 if self._t_ff is None else max(0.0, t_s - self._t_ff)
        self._t_ff = t_s
        f_model, known = self.friction.contact_force_w(f_e, d_hat, dt)
        if self._last_stamp is None:       # on the moments' timeline only (stamps in order)
            return f_model
        msg = Vector3Stamped(vector=array_to_vector3(known))
        msg.header.stamp = stamp
        msg.header.frame_id = 'world'
        self._pub_ff.publish(msg)
        return f_model


def main(args: Optional[Sequence[str]] = None) -> int:
    """Run the node until Ctrl-C; return 1 for a bad configuration."""
    return run_node(ControllerNode, 'hybrid_controller', args, (NodeConfigError, ValueError))


if __name__ == '__main__':
    sys.exit(main())
