"""ROS 2 node ``sim``: the simulated UAM, its camera and its force sensor (DESIGN §9, §11).

The plant (``uam_sim.world.plant``) follows the wall clock: a timer at ``tick_rate_hz`` advances
it by the ROS time elapsed since the last tick, capped at ``max_step_s`` (a late tick
never makes the simulation spiral; the time lost is counted in ``overruns`` and the stamp
origin moves forward by it, so stamps keep tracking the ROS clock). Every message is
stamped ``t0 + plant_time``, where ``t0`` is the ROS time of the first tick. A camera
frame is captured at the tick nearest to each camera instant (``k / camera rate``), at the
plant time that tick reached, and published at once: its stamp is its capture time and the
publication follows within the render time (about 1 ms), so the graph's latency figures do
not include the tick's phase; frame intervals jitter by up to one tick (5 ms at 200 Hz,
the default; the MAVLink endpoint is polled at every tick too). The state topics follow
the same rule at ``state_rate_hz``.

Actuation (parameter ``actuation``):
    ``force``: subscribes ``cmd/force`` (geometry_msgs/Vector3Stamped, thrust vector in W,
        N) and turns it into thrust + attitude with
        ``uam_common.thrust.thrust_vector_to_attitude`` at the scenario's heading yaw0. No
        command for ``command_timeout_s`` -> level hover at ``m g``.
    ``mavlink``: owns a ``uam_sim.world.autopilot.SimAutopilot`` on ``mavlink_url`` (speaking
        to ``mavlink_bridge``), polled at every tick and at every camera frame with the
        plant's true position, velocity and ground contact (in contact with a surface facing
        up); the plant tracks its setpoint or its documented fallback: disarmed 0 N, else the
        mode's hold, flown on the autopilot's own noisy, drifting estimate (``hold_*``).
        ``autopilot_frontend`` (``uam-graph --stack``) says how the autopilot is reached:
        ``mavlink`` (the above), ``px4`` (no MAVLink: the PX4 uXRCE-DDS stand-in
        ``uam_sim.world.ros.px4_standin`` under ``fmu_namespace``) or ``mavros`` (the MAVROS
        stand-in ``uam_sim.world.ros.mavros_standin`` under ``mavros_prefix``); both are
        front-ends of the same SimAutopilot, PX4 flavour. Whatever the front-end, the
        autopilot keeps flying the last setpoint for ``offboard_loss_timeout_s`` (PX4
        ``COM_OF_LOSS_T``, ArduPilot ``GUID_TIMEOUT``) after the setpoints stop: 0.5 s, the
        vehicle set up as docs/bridge.md asks for contact work (PX4 ships 1.0 s, with which a
        link loss at the stand-off came within 2 mm of the blade: docs/safety.md rule 16).
        Over MAVLink it is also the parameter the autopilot answers PARAM_REQUEST_READ with,
        which ``mavlink_bridge`` checks before it takes ``fcu/offboard true`` (above 0.5 s
        it refuses).
        Launch hold: until the autopilot is armed for the first time (and, in ``force``
        mode, until the first command) the plant is commanded level hover at ``m g``, as
        if a pilot held it at the start pose; after a disarm it falls.

Topics (relative names):
    publishes ``camera/image_raw`` (sensor_msgs/Image, mono8, SENSOR QoS, frame
        ``camera_optical``, stamp = capture time) and ``camera/camera_info``
        (sensor_msgs/CameraInfo, same stamp, RELIABLE) at the camera rate, delayed by
        ``camera_delay_frames`` frames (default 0: the real pipeline adds its own latency);
    publishes ``contact_wrench`` (geometry_msgs/WrenchStamped, frame ``base_link``): the
        force ON the UAM from the surface, f_e, in body FLU, noisy (the plant's sensor
        model: ``-R_s h_s``), torque zero; at ``state_rate_hz``;
    publishes ``imu`` (sensor_msgs/Imu, frame ``base_link``; topic name from
        ``imu_topic``): body attitude in W (ENU/FLU), angular velocity (FLU), specific
        force ``R^T (f_t R e3 + f_e + d) / m`` (FLU); at ``state_rate_hz``. With the bridge in
        the graph the bridge publishes ``imu`` and ``uam-graph`` moves this one to
        ``ground_truth/imu``;
    publishes ``ground_truth/odom`` (nav_msgs/Odometry, frame ``world``, child
        ``base_link``): position and attitude, and the twist in W (linear velocity and
        angular velocity both expressed in W); at ``state_rate_hz``;
    publishes ``ground_truth/contact_force`` (geometry_msgs/Vector3Stamped, frame ``world``):
        the true contact force ON the UAM, f_e in W, without the sensor's noise, bias or
        saturation (what the blade feels; ``contact_wrench`` is what the sensor says); at
        ``state_rate_hz``, only while a reader is matched;
    publishes ``ground_truth/autopilot_estimate`` (nav_msgs/Odometry, frame ``world``;
        mavlink actuation only): the simulated autopilot's own position and velocity
        estimate (noise and drift, ``uam_sim.world.hold``), what its hold modes fly on; at
        ``state_rate_hz``. Tools tell the hold's own drift from it (estimate - truth);
    publishes ``/tf_static`` (tf2_msgs/TFMessage, once): ``world -> surface`` and
        ``world -> tag``; ``/tf``: ``world -> base_link``, the ground truth, with the stamps
        and the pose of ``ground_truth/odom`` (``uam_sim.world.scene``);
    publishes ``sim/markers`` (visualization_msgs/MarkerArray, LATCHED, every
        ``MARKER_PERIOD_S`` of plant time): namespaces ``surface``, ``tag``, ``path_flown``
        (the tool tip every 0.1 s, coloured by the true contact force against the
        scenario's h*) and ``reference_path`` (the scenario trajectory's p* = p_tag - R_v q*
        on the surface);
    publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz): status ``sim``
        (``uam_common.ros.diagnostics.NodeDiagnostics``): cmd/force rate and latency (force
        mode), image and state rates, drops (bad commands, skipped frames); ``ready``
        (``uam_common.diagnostics.READINESS``): images and contact_wrench published within
        0.5 s.

Parameters: see ``PARAMETERS`` below (units and ranges in each description) and
``config/sim.yaml``. All are read-only (structural) except ``camera_rate_hz``, which may be
set at run time (``uam-graph --fault camera:...`` drops the camera rate that way), and
``link_silent_s`` (``--fault link:...`` on the px4 / mavros stacks stalls the stand-in's link:
``uam_sim.world.link_stall``).
"""

import array
import collections
from dataclasses import dataclass
import math
import sys
from typing import Any, Deque, Dict, List, Optional, Sequence, Tuple

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, Imu

from uam_common.diagnostics import READINESS
from uam_common.errors import ConfigError, NodeConfigError
from uam_common.geometry import GRAVITY_MPS2, rot_to_quat
from uam_common.ros.conversions import (all_finite, array_to_quaternion, array_to_vector3,
                                        sec_to_stamp, vector3_to_array)
from uam_common.ros.diagnostics import NodeDiagnostics
from uam_common.ros.node import declare_table, ParamTable, run_node
from uam_common.ros.qos import LATCHED, RELIABLE, SENSOR
from uam_common.ros.viz import GrowingMarkers, tf_message, tf_publisher
from uam_common.scene import BASE_LINK, force_color, NS_PATH_FLOWN, Transform, WORLD
from uam_common.settings import from_params, param_table, same_as, setting, validate
from uam_common.thrust import thrust_vector_to_attitude, ThrustLimits
from uam_common.thrust_model import ThrustModel
from uam_sim.world.autopilot import SimAutopilot
from uam_sim.world.disturbances import DISTURBANCE_KINDS
from uam_sim.world.hold import EstimateConfig
from uam_sim.world.plant import SENSOR_AXES
from uam_sim.world.realism import Airframe
from uam_sim.world.scenario import load_scenario
from uam_sim.world.scene import PathRecorder, reference_path_w, world_markers, world_transforms
from uam_sim.world.sim_world import ACTUATIONS, default_world, SimWorld, world_from_scenario
from visualization_msgs.msg import MarkerArray


class SimNodeError(ConfigError):
    """A ``sim`` parameter is invalid; the message names it."""


def _estimate(name: str, doc: str) -> Any:
    """Return the ``hold_<name>`` parameter: the estimate setting ``name`` (its range, default)."""
    return same_as(EstimateConfig, name, param=f'hold_{name}', doc=doc)


@dataclass(frozen=True)
class SimSettings:
    """The ``sim`` node's parameters (``PARAMETERS``), declared once; ``config/sim.yaml``."""

    scenario: str = setting('', doc='scenario name (config/scenarios/<name>.yaml) or path; '
                            'empty = the built-in paper_sim-shaped world')
    seed: int = setting(0, lo=0, hi=2 ** 31 - 1,
                        doc='seed of the force-sensor noise, the disturbance and the pixel noise')
    disturbance: str = setting('', choices=('',) + DISTURBANCE_KINDS,
                               doc='none | time_varying | constant | random | white; empty = '
                                   "the scenario's")
    ideal_plant: bool = setting(False, doc='switch every realism term off '
                                '(uam_sim.world.realism): the vehicle is its model')
    force_sensor_axes: str = setting('', choices=('',) + SENSOR_AXES,
                                     doc='xyz | normal (one axis along the tool); empty = the '
                                         "scenario's")
    actuation: str = setting('force', choices=ACTUATIONS,
                             doc='force (subscribe cmd/force) | mavlink (SimAutopilot on '
                                 'mavlink_url)')
    mavlink_url: str = setting('udpout:127.0.0.1:14540',
                               doc='pymavlink connection string of the simulated autopilot '
                                   '(the bridge listens with udpin on that port)')
    autopilot_flavour: str = setting('px4', choices=('px4', 'ardupilot'),
                                     doc='px4 | ardupilot')
    autopilot_frontend: str = setting(
        'mavlink', choices=('mavlink', 'px4', 'mavros'),
        doc='how the simulated autopilot is reached: mavlink (mavlink_url) | px4 (the '
            'uXRCE-DDS stand-in, px4_msgs under fmu_namespace) | mavros (the MAVROS stand-in '
            'under mavros_prefix)')
    fmu_namespace: str = setting('', doc="px4 front-end: namespace of its topics ('' -> "
                                 '/fmu/...)')
    mavros_prefix: str = setting('/mavros',
                                 doc='mavros front-end: prefix of its topics and services')
    hover_thrust: float = same_as(ThrustModel, 'hover_thrust', ros=True,
                                  doc='normalised hover thrust of the autopilot thrust model '
                                      "(must match the bridge's)")
    thrust_model: str = same_as(ThrustModel, 'model', param=None,
                                doc='linear | quadratic (must match the bridge)')
    hold_position_noise_m: float = _estimate(
        'position_noise_m', 'mavlink: white noise per axis of the position estimate of the '
        'autopilot')
    hold_velocity_noise_mps: float = _estimate(
        'velocity_noise_mps', 'mavlink: white noise per axis of the velocity estimate of the '
        'autopilot')
    hold_drift_xy_m_per_sqrt_s: float = _estimate(
        'drift_xy_m_per_sqrt_s', 'mavlink: horizontal random-walk drift of the estimate')
    hold_drift_z_m_per_sqrt_s: float = _estimate(
        'drift_z_m_per_sqrt_s', 'mavlink: vertical random-walk drift of the estimate')
    hold_seed: int = setting(-1, lo=-1, hi=2 ** 31 - 1,
                             doc="mavlink: seed of the estimate's errors; -1 = seed")
    offboard_loss_timeout_s: float = setting(
        0.5, lo=0.05, hi=60.0, unit='s',
        doc='mavlink: setpoint silence after which the autopilot stops flying the last '
            'setpoint (PX4 COM_OF_LOSS_T -> AUTO.LOITER; ArduPilot GUID_TIMEOUT -> level)')
    tick_rate_hz: float = setting(200.0, lo=10.0, hi=1000.0,
                                  doc='rate of the physics timer, Hz (frames are captured at '
                                      'the tick nearest to each camera instant)')
    state_rate_hz: float = setting(100.0, lo=1.0, hi=1000.0,
                                   doc='rate of imu, contact_wrench and ground_truth/odom, Hz '
                                       '(at most the tick rate)')
    max_step_s: float = setting(0.05, lo=0.001, hi=1.0, unit='s',
                                doc='largest plant advance per tick')
    camera_rate_hz: float = setting(0.0, lo=0.0, hi=1000.0, tunable=True,
                                    doc="camera frame rate, Hz; 0 = the scenario's; settable at "
                                        'run time (0 or [1, 1000]; the next frame comes at most '
                                        'one new period later)')
    link_silent_s: float = setting(0.0, lo=0.0, hi=600.0, unit='s', tunable=True,
                                   doc='px4 / mavros front-end: its link to the autopilot '
                                       'stalled for this many seconds from when it is set '
                                       '(settable at run time; 0 ends a stall; uam-graph '
                                       '--fault link:...)')
    camera_delay_frames: int = setting(0, lo=0, hi=50,
                                       doc='frames between capture and publication')
    command_timeout_s: float = setting(0.5, lo=0.01, hi=60.0, unit='s',
                                       doc='force mode: command age giving level hover')
    f_min_n: float = setting(0.5, lo=0.0, hi=1e4, unit='N', doc='force mode: smallest thrust')
    f_max_n: float = setting(30.0, lo=0.1, hi=1e4, unit='N', doc='force mode: largest thrust')
    max_tilt_rad: float = setting(0.6, lo=0.01, hi=1.5, unit='rad',
                                  doc='force mode: tilt limit of the attitude')
    imu_topic: str = setting('imu', doc='topic of the simulated IMU')

    def __post_init__(self) -> None:
        validate(self, SimNodeError)


# name: (default, description with unit, (lo, hi) or None, read_only), from SimSettings
PARAMETERS: ParamTable = param_table(SimSettings)


MARKER_PERIOD_S = 0.5       # sim/markers, plant time


def specific_force_b(R: np.ndarray, thrust_n: float, f_e_w: np.ndarray, d_w: np.ndarray,
                     mass_kg: float) -> np.ndarray:
    """Return the accelerometer reading (specific force) in FLU, m/s^2.

    ``R^T (f_t R e3 + f_e + d) / m``: gravity is not felt, thrust and contact are.
    """
    f_w = thrust_n * R[:, 2] + np.asarray(f_e_w) + np.asarray(d_w)
    return R.T @ f_w / mass_kg


class SimClock:
    """Maps ROS time to plant advances and plant time to stamps (pure; see module doc).

    Args:
        max_step_s: largest advance per call, s.
    """

    def __init__(self, max_step_s: float) -> None:
        self.max_step_s = float(max_step_s)
        self.t0_s: Optional[float] = None
        self.overruns = 0
        self.lost_s = 0.0

    def step(self, now_s: float, plant_t_s: float) -> float:
        """Return how far to advance the plant at ROS time ``now_s`` (>= 0, capped)."""
        if self.t0_s is None:
            self.t0_s = now_s - plant_t_s
            return 0.0
        due = now_s - (self.t0_s + plant_t_s)
        if due > self.max_step_s:
            self.overruns += 1
            self.lost_s += due - self.max_step_s
            self.t0_s += due - self.max_step_s
            due = self.max_step_s
        return max(0.0, due)

    def stamp_s(self, plant_t_s: float) -> float:
        """Return the ROS time of plant time ``plant_t_s``, s."""
        return (self.t0_s or 0.0) + plant_t_s


def load_world(scenario: str) -> SimWorld:
    """Return the world of ``scenario`` ('' = :func:`default_world`)."""
    if not scenario:
        return default_world()
    return world_from_scenario(load_scenario(scenario))


class SimNode(Node):
    """The ``sim`` node (see the module docstring).

    Raises:
        SimNodeError: for a bad parameter; the scenario's ValueError subclass for a bad
        scenario; OSError when the MAVLink endpoint cannot be opened.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__('sim', **kwargs)
        p = self._declare()
        world = load_world(p['scenario'])
        if p['disturbance']:
            world.disturbance_kind = p['disturbance']
            world.__post_init__()
        world.realism = world.realism.flown(p['ideal_plant'], p['force_sensor_axes'] or None)
        self.world = world
        self.plant = world.make_plant(p['seed'])
        self.mass_kg = self.plant.config.mass_kg       # the real vehicle's (ground truth)
        # What the graph flies with: the model's mass and the bridge's thrust calibration.
        model_thrust = ThrustModel(mass_kg=world.plant_config.mass_kg,
                                   hover_thrust=p['hover_thrust'], model=p['thrust_model'])
        self.airframe = Airframe(world.realism, model_thrust, p['seed'])
        self.camera = world.make_camera(p['seed'])
        self.camera_rate_hz = p['camera_rate_hz'] or world.camera_rate_hz
        self.camera_delay_frames = p['camera_delay_frames']
        self.clock_map = SimClock(p['max_step_s'])
        self.actuation = p['actuation']
        self.command_timeout_s = p['command_timeout_s']
        self.yaw_ref_rad = world.yaw0_rad
        self.counters: Dict[str, int] = collections.Counter()
        self.diagnostics = NodeDiagnostics(self, lambda: {
            k: self.counters[k] for k in ('bad_command', 'frames_skipped')},
            'cmd/force' if self.actuation == 'force' else None, readiness=READINESS['sim'])
        self.frames_published = 0
        self._delay: Deque[Tuple[float, bytes]] = collections.deque()
        self._last_cmd_s = -math.inf
        self._autopilot = None
        self._standin = None
        self._closed = False
        self._ever_armed = False
        if self.actuation == 'force':
            if p['f_max_n'] <= p['f_min_n']:
                raise SimNodeError(f'f_max_n = {p["f_max_n"]} must be > f_min_n = '
                                   f'{p["f_min_n"]}')
            self._limits = ThrustLimits(p['f_min_n'], p['f_max_n'], p['max_tilt_rad'])
            self.create_subscription(
                Vector3Stamped, 'cmd/force', self._on_force, RELIABLE,
                event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        else:
            estimate = EstimateConfig(
                position_noise_m=p['hold_position_noise_m'],
                velocity_noise_mps=p['hold_velocity_noise_mps'],
                drift_xy_m_per_sqrt_s=p['hold_drift_xy_m_per_sqrt_s'],
                drift_z_m_per_sqrt_s=p['hold_drift_z_m_per_sqrt_s'])
            frontend = p['autopilot_frontend']
            mavlink = frontend == 'mavlink'
            # the stand-ins are PX4 behind its own ROS 2 interface
            self._autopilot = SimAutopilot(
                p['mavlink_url'] if mavlink else None,
                flavour=p['autopilot_flavour'] if mavlink else 'px4',
                offboard_loss_timeout_s=p['offboard_loss_timeout_s'], thrust_model=model_thrust,
                estimate=estimate, seed=p['hold_seed'] if p['hold_seed'] >= 0 else p['seed'],
                thrust_curve=self.airframe.thrust_from_normalized, mass_kg=self.mass_kg,
                thrust_to_normalized=self.airframe.normalized_from_thrust)
            if frontend == 'px4':
                from uam_sim.world.ros.px4_standin import Px4StandIn
                self._standin = Px4StandIn(self, self._autopilot, p['fmu_namespace'])
            elif frontend == 'mavros':
                from uam_sim.world.ros.mavros_standin import MavrosStandIn
                self._standin = MavrosStandIn(self, self._autopilot, p['mavros_prefix'])
        self._hover()
        # No QoS event handlers: each one joins the executor's wait set at every tick.
        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        self._image_pub = self.create_publisher(Image, 'camera/image_raw', SENSOR,
                                                event_callbacks=quiet)
        self._info_pub = self.create_publisher(CameraInfo, 'camera/camera_info', RELIABLE,
                                               event_callbacks=quiet)
        self._wrench_pub = self.create_publisher(WrenchStamped, 'contact_wrench', RELIABLE,
                                                 event_callbacks=quiet)
        self._imu_pub = self.create_publisher(Imu, p['imu_topic'], RELIABLE,
                                              event_callbacks=quiet)
        self._odom_pub = self.create_publisher(Odometry, 'ground_truth/odom', RELIABLE,
                                               event_callbacks=quiet)
        self._truth_force_pub = self.create_publisher(
            Vector3Stamped, 'ground_truth/contact_force', RELIABLE, event_callbacks=quiet)
        self._estimate_pub = None if self._autopilot is None else self.create_publisher(
            Odometry, 'ground_truth/autopilot_estimate', RELIABLE, event_callbacks=quiet)
        self._info_template = self._camera_info_msg()
        self._init_scene(p['scenario'])
        self._next_frame_t_s = 0.0
        self._tick_s = 1.0 / p['tick_rate_hz']
        self._state_period_s = 1.0 / min(p['state_rate_hz'], p['tick_rate_hz'])
        self._next_state_t_s = 0.0
        self._timer = self.create_timer(1.0 / p['tick_rate_hz'], self._tick)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.get_logger().info(
            f'sim: scenario {p["scenario"] or "(built-in)"}, actuation {self.actuation}'
            + (f' on {p["mavlink_url"]}' if self._autopilot and self._standin is None else '')
            + (f' through the {p["autopilot_frontend"]} stand-in' if self._standin else '')
            + f', camera {self.camera_rate_hz:g} Hz delay {self.camera_delay_frames} frames, '
            f'tick {p["tick_rate_hz"]:g} Hz, disturbance {world.disturbance_kind}, '
            f'seed {p["seed"]}')

    # ------------------------------------------------------------------ set-up
    def _declare(self) -> Dict[str, Any]:
        """Declare ``PARAMETERS``; return their values, checked by ``SimSettings``."""
        try:
            p = declare_table(self, PARAMETERS)
        except NodeConfigError as err:
            raise SimNodeError(str(err)) from None
        from_params(SimSettings, p)
        return p

    def _on_set_parameters(self, params: List[Parameter]) -> SetParametersResult:
        for prm in params:
            if prm.name == 'camera_rate_hz' and 0.0 < prm.value < 1.0:
                return SetParametersResult(successful=False, reason=(
                    f'camera_rate_hz = {prm.value} must be 0 (the scenario rate) or in '
                    '[1, 1000] Hz'))
            if prm.name == 'link_silent_s' and self._standin is None:
                return SetParametersResult(successful=False, reason=(
                    'link_silent_s needs autopilot_frontend px4 or mavros (the MAVLink link '
                    "is stalled by uam-graph's UDP relay)"))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, params: List[Parameter]) -> None:
        for prm in params:
            if prm.name == 'camera_rate_hz':
                self.camera_rate_hz = float(prm.value) or self.world.camera_rate_hz
                # A slower rate takes effect after the frame already scheduled; a faster one
                # does not wait out the old, longer period.
                self._next_frame_t_s = min(self._next_frame_t_s,
                                           self.plant.t_s + 1.0 / self.camera_rate_hz)
                self.get_logger().info(f'camera rate now {self.camera_rate_hz:g} Hz')
            elif prm.name == 'link_silent_s' and self._standin is not None:
                stall = self._standin.frontend.stall
                stall.start(self.clock_map.stamp_s(self.plant.t_s), float(prm.value))
                self.get_logger().info(
                    f'stand-in link stalled for {prm.value:g} s' if prm.value else
                    f'stand-in link back ({stall.counters})')

    def _init_scene(self, scenario: str) -> None:
        """Publish the static frames; prepare the markers (``uam_sim.world.scene``)."""
        surface = self.world.plant_config.surface
        self._tf_pub = tf_publisher(self)
        self._tf_static_pub = tf_publisher(self, static=True)
        self._tf_static_pub.publish(tf_message(world_transforms(
            surface.point_w, surface.normal_w, self.world.tag_center_w, self.world.tag_R_w),
            self.get_clock().now().to_msg()))
        self._markers_pub = self.create_publisher(MarkerArray, 'sim/markers', LATCHED)
        self._path = PathRecorder()
        self._next_marker_t_s = 0.0
        self._h_star_n = 5.0
        reference_w = None
        if scenario:
            scn = load_scenario(scenario)
            self._h_star_n = float(scn.controller.get('h_star', [0.0, 0.0, 5.0])[2])
            reference_w = reference_path_w(scn.mission.trajectory, scn.tag_center_w, scn.R_v,
                                           surface.point_w, surface.normal_w)
        self._scene = GrowingMarkers(world_markers(self.camera.config.tag_size_m, self._path,
                                                   self._h_star_n, reference_w),
                                     max_points=self._path.points.maxlen)

    def _publish_scene(self, stamp) -> None:
        """Record the tool tip path; publish ``sim/markers`` when due."""
        st = self.plant.state
        n = np.asarray(self.world.plant_config.surface.normal_w)
        force_n = max(0.0, float(st.f_e_w @ n))
        tip = self.plant.tool_tip_w()
        if self._path.add(st.t_s, tip, force_n):
            self._scene.extend(NS_PATH_FLOWN, (tip,), (force_color(force_n, self._h_star_n),))
        if st.t_s + 1e-9 >= self._next_marker_t_s:
            self._next_marker_t_s = st.t_s + MARKER_PERIOD_S
            self._markers_pub.publish(self._scene.stamped(stamp))

    def _camera_info_msg(self) -> CameraInfo:
        info = self.camera.camera_info()
        msg = CameraInfo()
        msg.header.frame_id = 'camera_optical'
        msg.width = int(info['width'])
        msg.height = int(info['height'])
        msg.distortion_model = 'plumb_bob'
        K = np.asarray(info['K'], dtype=float)
        msg.k = [float(x) for x in K.reshape(9)]
        msg.d = [float(x) for x in np.asarray(info['D'], dtype=float)]
        msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        P = np.hstack([K, np.zeros((3, 1))])
        msg.p = [float(x) for x in P.reshape(12)]
        return msg

    # --------------------------------------------------------------- actuation
    def _hover(self) -> None:
        yaw = self.yaw_ref_rad
        q = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        self.plant.command(self.mass_kg * GRAVITY_MPS2, q)

    def _on_force(self, msg: Vector3Stamped) -> None:
        self.diagnostics.input('cmd/force', msg.header.stamp)
        f_w = vector3_to_array(msg.vector)
        if not all_finite(f_w):
            self.counters['bad_command'] += 1
            self.get_logger().warning(
                f'cmd/force not finite, dropped ({self.counters["bad_command"]} so far)',
                throttle_duration_sec=2.0)
            return
        sp = thrust_vector_to_attitude(f_w, self.yaw_ref_rad, self._limits)
        self.airframe.command(self.plant, sp.thrust_n, sp.q_wxyz)
        self._last_cmd_s = self.plant.t_s
        self.counters['commands'] += 1

    def _actuate(self) -> None:
        st = self.plant
        if self._autopilot is not None:
            state = st.state
            ground = state.in_contact and self.world.plant_config.surface.normal_w[2] > 0.7
            # The autopilot lives on the ROS clock of the plant's state (what the images are
            # stamped with): its boot clock runs on through a late tick as a real one does,
            # so the bridge can put its attitude stamps on the images' time line.
            # It sends and flies its own attitude estimate (bias, noise, late: realism).
            r_est = self.airframe.attitude_estimate(st, st.t_s)
            now_s = self.clock_map.stamp_s(st.t_s)
            self._autopilot.poll(now_s, r_est, state.omega_b,
                                 position_w=state.p_w, velocity_w=state.v_w, on_ground=ground)
            if self._standin is not None:
                self._standin.poll(now_s, r_est, state.omega_b)
            self._ever_armed = self._ever_armed or self._autopilot.armed
            if not self._ever_armed:
                self._hover()  # launch hold: hovered in place until the first arming
                return
            thrust, q = self._autopilot.actuation(r_est, state.p_w, state.v_w)
            self.plant.command(thrust, self.airframe.attitude_target(q))
        elif st.t_s - self._last_cmd_s > self.command_timeout_s:
            if math.isfinite(self._last_cmd_s):
                self.counters['command_timeouts'] += 1
                self.get_logger().warning('cmd/force stale: level hover',
                                          throttle_duration_sec=2.0)
                self._last_cmd_s = -math.inf
            self._hover()

    # -------------------------------------------------------------------- loop
    def _tick(self) -> None:
        now_s = self.get_clock().now().nanoseconds * 1e-9
        dt = self.clock_map.step(now_s, self.plant.t_s)
        self._actuate()
        self.plant.advance(dt)
        # A frame is captured at the tick nearest to each camera instant, at the plant time
        # reached (= now): published at once, its stamp is its capture time.
        if self.plant.t_s + 0.5 * self._tick_s >= self._next_frame_t_s:
            self._capture()
            period = 1.0 / self.camera_rate_hz
            self._next_frame_t_s += period
            if self._next_frame_t_s < self.plant.t_s - 0.5 * period:
                self.counters['frames_skipped'] += 1  # late: do not burst to catch up
                self._next_frame_t_s = self.plant.t_s + 0.5 * period
            self._actuate()
        if self.plant.t_s + 0.5 * self._tick_s >= self._next_state_t_s:
            self._publish_state()
            self._next_state_t_s = max(self._next_state_t_s + self._state_period_s,
                                       self.plant.t_s - 0.5 * self._state_period_s)

    def _capture(self) -> None:
        p_cam, R_cam = self.plant.camera_pose_w()
        frame = self.camera.render(p_cam, R_cam)
        self._delay.append((self.plant.t_s, frame.tobytes()))
        while len(self._delay) > self.camera_delay_frames:
            t_s, data = self._delay.popleft()
            self._publish_frame(t_s, data)

    def _publish_frame(self, t_s: float, data: bytes) -> None:
        # The camera's clock is off the autopilot's by camera_imu_offset_s (realism).
        stamp = sec_to_stamp(self.clock_map.stamp_s(self.airframe.camera_stamp(t_s)))
        cfg = self.camera.config
        img = Image()
        img.header.stamp = stamp
        img.header.frame_id = 'camera_optical'
        img.height = cfg.height
        img.width = cfg.width
        img.encoding = 'mono8'
        img.is_bigendian = 0
        img.step = cfg.width
        img.data = array.array('B', data)
        info = self._info_template
        info.header.stamp = stamp
        self._image_pub.publish(img)
        self.diagnostics.output('camera/image_raw')
        self._info_pub.publish(info)
        self.frames_published += 1

    def _publish_state(self) -> None:
        st = self.plant.state
        stamp = sec_to_stamp(self.clock_map.stamp_s(st.t_s))
        q = array_to_quaternion(rot_to_quat(st.R))
        wrench = WrenchStamped()
        wrench.header.stamp = stamp
        wrench.header.frame_id = 'base_link'
        R_s = np.asarray(self.world.plant_config.sensor_R_b)
        wrench.wrench.force = array_to_vector3(-(R_s @ self.plant.force_sensor(noisy=True)))
        self._wrench_pub.publish(wrench)
        self.diagnostics.output('contact_wrench')
        if self._truth_force_pub.get_subscription_count():     # a test, a tool: not for free
            truth = Vector3Stamped()
            truth.header.stamp = stamp
            truth.header.frame_id = 'world'
            truth.vector = array_to_vector3(self.plant.contact_force_w())
            self._truth_force_pub.publish(truth)
        imu = Imu()
        imu.header.stamp = stamp
        imu.header.frame_id = 'base_link'
        imu.orientation = q
        imu.angular_velocity = array_to_vector3(st.omega_b)
        imu.linear_acceleration = array_to_vector3(specific_force_b(
            st.R, st.thrust_n, st.f_e_w, self.plant.disturbance_w(), self.mass_kg))
        self._imu_pub.publish(imu)
        odom = Odometry()
        odom.header.stamp = stamp
        odom.header.frame_id = 'world'
        odom.child_frame_id = 'base_link'
        odom.pose.pose.position.x = float(st.p_w[0])
        odom.pose.pose.position.y = float(st.p_w[1])
        odom.pose.pose.position.z = float(st.p_w[2])
        odom.pose.pose.orientation = q
        odom.twist.twist.linear = array_to_vector3(st.v_w)
        odom.twist.twist.angular = array_to_vector3(st.R @ st.omega_b)
        self._odom_pub.publish(odom)
        self._tf_pub.publish(tf_message((Transform(
            WORLD, BASE_LINK, (float(st.p_w[0]), float(st.p_w[1]), float(st.p_w[2])),
            (q.w, q.x, q.y, q.z)),), stamp))
        self._publish_scene(stamp)
        if self._estimate_pub is not None:
            p_est = self._autopilot.estimate_position_w
            v_est = self._autopilot.estimate_velocity_w
            if p_est is not None and v_est is not None:
                est = Odometry()
                est.header.stamp = stamp
                est.header.frame_id = 'world'
                est.child_frame_id = 'base_link'
                est.pose.pose.position.x = float(p_est[0])
                est.pose.pose.position.y = float(p_est[1])
                est.pose.pose.position.z = float(p_est[2])
                est.pose.pose.orientation = q
                est.twist.twist.linear = array_to_vector3(v_est)
                self._estimate_pub.publish(est)

    def close(self) -> None:
        """Log the run's counters and close the MAVLink endpoint (idempotent)."""
        if not self._closed:
            self._closed = True
            # Not the node's logger: at Ctrl-C its rosout publisher is already gone.
            rclpy.logging.get_logger('sim_summary').info(
                f'sim: {self.frames_published} frames published, '
                f'{self.counters["frames_skipped"]} skipped, {self.clock_map.overruns} late '
                f'ticks ({self.clock_map.lost_s:.3f} s not simulated), counters '
                f'{dict(self.counters)}')
        if self._autopilot is not None:
            self._autopilot.close()
            self._autopilot = None


def main(args: Optional[Sequence[str]] = None) -> int:
    """Run the ``sim`` node until Ctrl-C; return 1 on a bad configuration."""
    return run_node(SimNode, 'sim', args, (ValueError, OSError, ImportError),
                    on_close=lambda node: node.close())


if __name__ == '__main__':
    sys.exit(main())
