"""ROS 2 node ``image_moments``: image moments q and their rate q_dot (DESIGN §3, §9).

Thin shell around ``uam_perception.virtual_camera`` (5)-(6), ``uam_perception.moments`` (7)-(8)
and ``uam_perception.rate_estimator`` (the q_dot Kalman filter driven by the model (11)).

Topics (relative names; QoS per topic in ``uam_common.ros.qos``):
    subscribes ``tag/corners`` (geometry_msgs/PolygonStamped, LATEST: keep last 1): 4
        corners in pixels; when several are waiting only the newest is taken.
    subscribes ``camera/camera_info`` (sensor_msgs/CameraInfo, RELIABLE): K and D, the
        newest, taken at each corners message (polled, ``uam_common.ros.polled``).
    subscribes ``imu`` (sensor_msgs/Imu, RELIABLE): orientation of base_link (FLU) in W
        (ENU). Every sample received is buffered for ``imu_buffer_s`` (the whole latency
        budget), and the attitude at the corners' stamp is the slerp between the two
        samples around it when they are at most ``max_attitude_gap_s`` apart (so a late
        image is used, not dropped), else the nearest sample within
        ``attitude_tolerance_s`` (also the longest extrapolation past the newest sample).
        Corners wait up to ``attitude_wait_s`` for a sample at or after their stamp (the
        bridge's IMU stream stalls for up to ~0.1 s under load), unless the newest sample is
        at most ``attitude_lead_s`` older than their stamp (its attitude is then held); when
        several are released together only the newest is used.
    subscribes ``cmd/force`` (geometry_msgs/Vector3Stamped, W, N, RELIABLE),
        ``contact_wrench`` (geometry_msgs/WrenchStamped, LATEST, force ON the UAM in the
        sensor frame) and ``disturbance`` (geometry_msgs/Vector3Stamped, W, N, RELIABLE):
        the newest of each (the wrench taken from its reader at each corners message: polled,
        ``uam_common.ros.polled``) drives the model acceleration
        ``q_ddot = -R_v^T ((f + f_e + d)/m - g e3)`` (11) that drives the estimator when
        ``use_model_input`` is true; each is used only while younger than
        ``model_input_timeout_s``, otherwise its term is left out (f missing: no model).
    subscribes ``controller/contact_feedforward`` (geometry_msgs/Vector3Stamped, W, N,
        RELIABLE): with ``proposed_ff`` the controller's known part of the contact force,
        added to ``f_e`` in (11) while as fresh (nobody publishes it otherwise).
    publishes ``image_moments`` (geometry_msgs/Vector3Stamped): measured q (m) in V, frame
        ``virtual_camera``, stamp = the image stamp, for every corners message giving a
        valid q.
    publishes ``image_moments/rate`` (geometry_msgs/Vector3Stamped): estimated q_dot (m/s),
        same frame and stamp. The estimator predicts through frames without a tag.
    publishes ``/tf_static`` (tf2_msgs/TFMessage, transient local, once): the mountings on
        ``base_link`` of ``camera_optical`` (``camera_offset_b_m``, ``r_c_zyx_rad``),
        ``tool_tip`` (``tool_offset_b_m``) and ``force_sensor`` (at the tool tip,
        ``sensor_rotation_zyx_rad``); and ``/tf`` at each ``image_moments`` message (its
        stamp): ``camera_optical -> virtual_camera`` (R_v in W at the image's attitude) and
        ``virtual_camera -> tag_seen`` (the tag centroid q, axes of V) while the tag is
        tracked (``uam_common.scene``), while someone subscribes to ``/tf`` (a viewer, the
        bag recorder: nobody on the vehicle needs it, issue 20).
    publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz): status
        ``image_moments`` (``uam_common.ros.diagnostics.NodeDiagnostics``): input rates,
        moments rate, drop counters, corners latency (p50, max); ``ready``
        (``uam_common.diagnostics.READINESS``): corners, camera_info and imu fresh,
        image_moments published once.

Parameters: ``PARAMETERS``, generated from ``MomentsConfig``, ``RateEstimatorConfig``, the
vehicle-wide ``uam_common.vehicle.VehicleSettings``, ``ImageMomentsNodeSettings`` and
``StampSettings``; see ``config/image_moments.yaml``. Frames: ``r_v_zyx_rad``
(R_v = Rz(a) Ry(b) Rx(c) in W), ``r_c_zyx_rad`` (camera optical frame in base_link),
``sensor_rotation_zyx_rad`` (force sensor in base_link); all read-only.

Bad input (dropped, counted in ``node.drops[reason]``, throttled warning, never a crash):
``bad_corners`` (not 4 finite points), ``bad_camera_info`` (zero focal length ...),
``no_camera_info``, ``no_attitude`` (the stamp outside the IMU history, past its newest
sample by more than ``attitude_tolerance_s``, or in a gap longer than
``max_attitude_gap_s``), ``bad_imu`` / ``bad_wrench`` / ``bad_force`` / ``bad_disturbance``
(NaN or inf), ``future_stamp``, ``out_of_order``, ``stale_corners`` (older corners released
together with newer ones), ``projection`` (corner behind the virtual image plane),
``degenerate`` (zero-area moments), ``estimator_refused``.
"""

from collections import deque
from dataclasses import dataclass
import sys
from typing import Any, Deque, Optional, Sequence, Tuple

from geometry_msgs.msg import PolygonStamped, Vector3Stamped
import numpy as np
from numpy.typing import NDArray
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Imu

from uam_common.attitude import AttitudeBuffer
from uam_common.diagnostics import READINESS
from uam_common.dynamics import image_acceleration
from uam_common.errors import NodeConfigError
from uam_common.geometry import quat_to_rot, rot_zyx
from uam_common.ros import fast_msgs, polled
from uam_common.ros.conversions import all_finite, stamp_to_sec
from uam_common.ros.diagnostics import NodeDiagnostics
from uam_common.ros.inputs import camera_info_problem, DropCounter, InputCache
from uam_common.ros.node import declare_table, node_now_s, ParamTable, run_node, settings_table
from uam_common.ros.qos import CONTACT_FEEDFORWARD_TOPIC, LATEST, RELIABLE
from uam_common.ros.viz import tf_message, tf_publisher
from uam_common.scene import mounting_transforms, tag_seen_transform, virtual_camera_transform
from uam_common.settings import from_params, setting
from uam_common.stamps import StampGate, StampSettings
from uam_common.vehicle import vehicle_params
from uam_perception.moments import image_moments, MomentsConfig, MomentsConfigError
from uam_perception.rate_estimator import (RateEstimator, RateEstimatorConfig,
                                           RateEstimatorConfigError)
from uam_perception.virtual_camera import camera_to_virtual, corners_to_virtual, ProjectionError


@dataclass(frozen=True)
class ImageMomentsNodeSettings:
    """The node shell's own settings: the model input and the attitude at the image stamp."""

    use_model_input: bool = setting(True, doc='drive the q_dot estimator by (11) with '
                                              'cmd/force, contact_wrench and disturbance')
    model_input_timeout_s: float = setting(0.2, lo=1e-3, hi=10.0, unit='s',
                                           doc='model inputs older than this are left out')
    imu_buffer_s: float = setting(1.0, lo=0.01, hi=60.0, unit='s',
                                  doc='IMU attitude history kept (covers the latency budget)')
    attitude_tolerance_s: float = setting(0.05, lo=1e-4, hi=5.0, unit='s',
                                          doc='largest distance of an IMU sample from the '
                                              'corners stamp when not interpolating '
                                              '(extrapolation past the newest sample '
                                              'included)')
    max_attitude_gap_s: float = setting(0.2, lo=1e-4, hi=5.0, unit='s',
                                        doc='longest gap between two IMU samples that the '
                                            'attitude is interpolated across')
    attitude_wait_s: float = setting(0.2, lo=0.0, hi=1.0, unit='s',
                                     doc='corners wait at most this long for an IMU sample at '
                                         'or after their stamp, to interpolate (0 = never '
                                         'wait)')
    attitude_lead_s: float = setting(0.015, lo=0.0, hi=0.1, unit='s',
                                     doc='corners at most this far past the newest IMU sample '
                                         'do not wait: its attitude is held over the gap')


PARAMETERS: ParamTable = settings_table(MomentsConfig, RateEstimatorConfig, vehicle_params(),
                                        ImageMomentsNodeSettings, StampSettings)


class ImageMomentsNode(Node):
    """The ``image_moments`` node (see the module docstring).

    Raises:
        NodeConfigError: for a bad parameter.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__('image_moments', **kwargs)
        p = declare_table(self, PARAMETERS)
        try:
            self.moments_config = from_params(MomentsConfig, p)
            self.estimator = RateEstimator(from_params(RateEstimatorConfig, p))
        except (MomentsConfigError, RateEstimatorConfigError) as exc:
            raise NodeConfigError(str(exc)) from None
        self.r_v = rot_zyx(*p['r_v_zyx_rad'])
        self.r_c = rot_zyx(*p['r_c_zyx_rad'])
        self.r_bs = rot_zyx(*p['sensor_rotation_zyx_rad'])
        self.mass_kg = p['mass_kg']
        self._use_model = p['use_model_input']
        self._input_timeout_s = p['model_input_timeout_s']
        self._drops = DropCounter(self)
        self.drops = self._drops.counts
        self._gate = StampGate(self._drops, p['max_future_s'])
        self.diagnostics = NodeDiagnostics(self, self.drops, 'tag/corners',
                                           readiness=READINESS['image_moments'])
        self.inputs = InputCache(self, self._drops, self._gate, self.r_bs,
                                 horizon_s=p['imu_buffer_s'],
                                 tolerance_s=p['attitude_tolerance_s'],
                                 on_attitude=self._drain,
                                 max_gap_s=p['max_attitude_gap_s'],
                                 diagnostics=self.diagnostics)
        self._k: Optional[NDArray] = None
        self._attitude_wait_s = p['attitude_wait_s']
        self._attitude_lead_s = p['attitude_lead_s']
        self._pending: Deque[Tuple[float, NDArray, Any, float]] = deque()
        self._dist: Optional[NDArray] = None
        self.published = 0
        self._pub_q = self.create_publisher(Vector3Stamped, 'image_moments', RELIABLE)
        self._pub_rate = self.create_publisher(Vector3Stamped, 'image_moments/rate', RELIABLE)
        self._pub_tf = tf_publisher(self)
        self._pub_tf_static = tf_publisher(self, static=True)
        self._pub_tf_static.publish(tf_message(mounting_transforms(
            self.r_c, p['camera_offset_b_m'], self.r_bs, p['tool_offset_b_m']),
            self.get_clock().now().to_msg()))
        # Created in this order so that, with several messages ready, the executor hands
        # over the attitude and the model inputs before the corners that need them.
        self.create_subscription(Imu, 'imu', self.inputs.on_imu, RELIABLE)
        # polled: taken at each corners message (uam_common.ros.polled, issue 20)
        self._info_reader = polled.subscribe(self, CameraInfo, 'camera/camera_info', RELIABLE,
                                             self._on_info, diagnostics=self.diagnostics,
                                             same_body=True)
        self._info_problem: Optional[str] = None
        self.create_subscription(Vector3Stamped, 'cmd/force', self.inputs.on_force, RELIABLE)
        self.inputs.subscribe_wrench(LATEST)      # polled: taken at the step (issue 20)
        self.create_subscription(Vector3Stamped, 'disturbance', self.inputs.on_disturbance,
                                 RELIABLE)
        self.create_subscription(Vector3Stamped, CONTACT_FEEDFORWARD_TOPIC,
                                 self.inputs.on_contact_feedforward, RELIABLE)
        self.create_subscription(PolygonStamped, 'tag/corners', self._on_corners, LATEST)
        self.get_logger().info(
            f'image_moments: c = {p["focal_px"]} px, a* = {self.moments_config.a_star:.1f} '
            f'px^2, z* = {p["z_star_m"]} m, model input {self._use_model}')

    # ----- inputs ---------------------------------------------------------------------
    @property
    def attitude(self) -> AttitudeBuffer:
        """Return the IMU attitude buffer (``inputs.attitude``)."""
        return self.inputs.attitude

    def _on_info(self, msg: CameraInfo, _stamp_ns: int, repeat: bool) -> None:
        """Take K and D of an info that differs from the last (the same again: nothing new)."""
        self.diagnostics.input('camera/camera_info', count=self._info_reader.stands_for)
        if not repeat:
            self._info_problem = camera_info_problem(msg)
            if self._info_problem is None:
                self._k = np.asarray(msg.k, dtype=float).reshape(3, 3)
                self._dist = np.asarray(msg.d, dtype=float) if len(msg.d) else None
        if self._info_problem is not None:
            self._drops.drop('bad_camera_info', self._info_problem)

    # ----- the moments ----------------------------------------------------------------
    def _fresh(self, sample: Optional[Tuple[float, NDArray]], t_s: float) -> Optional[NDArray]:
        if sample is None or abs(t_s - sample[0]) > self._input_timeout_s:
            return None
        return sample[1]

    def model_acceleration(self, t_s: float) -> Optional[NDArray]:
        """Return ``q_ddot`` of (11) from the inputs fresh at ``t_s``, or None without f."""
        if not self._use_model:
            return None
        f = self._fresh(self.inputs.force, t_s)
        if f is None:
            return None
        f_e = self._fresh(self.inputs.wrench, t_s)
        known = self.inputs.known_w(t_s, self._input_timeout_s)
        if f_e is not None and known is not None:    # proposed_ff's model part (controller)
            f_e = f_e + known
        d = self._fresh(self.inputs.d_hat, t_s)
        return image_acceleration(self.r_v, self.mass_kg, f,
                                  np.zeros(3) if f_e is None else f_e,
                                  np.zeros(3) if d is None else d)

    def _on_corners(self, msg: PolygonStamped) -> None:
        self.diagnostics.input('tag/corners', msg.header.stamp)
        self._info_reader.poll()          # the newest camera_info (polled)
        pts = np.array([[p.x, p.y] for p in msg.polygon.points], dtype=float).reshape(-1, 2)
        if len(pts) != 4 or not all_finite(pts):
            self._drops.drop('bad_corners', f'{len(pts)} points, finite: {all_finite(pts)}')
            return
        t_s = stamp_to_sec(msg.header.stamp)
        if not self._gate.accept('tag/corners', t_s, node_now_s(self), strict=True):
            return
        if self._k is None:
            self._drops.drop('no_camera_info', 'no valid camera_info yet')
            return
        self._pending.append((t_s, pts, msg.header.stamp, node_now_s(self)))
        self._drain()

    def _drain(self) -> None:
        """Process the newest waiting corners once the attitude at their stamp is known.

        A corners message waits (at most ``attitude_wait_s``) while no IMU sample at or after
        its stamp has arrived, so that its attitude is interpolated rather than extrapolated,
        unless the newest sample is at most ``attitude_lead_s`` older than its stamp: then
        that sample's attitude is held over the gap. Waiting for the next 100 Hz sample was
        most of the image -> command latency (tag/corners -> image_moments 12 ms median),
        while the attitude moves by a fraction of a degree in 15 ms.
        When several are released at once (the IMU stream stalled), only the newest is
        turned into moments; the older ones are dropped as ``stale_corners``.
        """
        if not self._pending:
            return          # the common case after an imu sample: no clock read (issue 20)
        latest = self.attitude.latest
        now_s = node_now_s(self)
        ready = 0       # the released ones are a prefix: stamps and arrivals are in order
        for t_s, _, _, arrived_s in self._pending:
            bracketed = latest is not None and latest[0] >= t_s - self._attitude_lead_s
            if not (bracketed or now_s - arrived_s >= self._attitude_wait_s):
                break
            ready += 1
        if ready == 0:
            return
        for _ in range(ready - 1):
            t_s = self._pending.popleft()[0]
            self._drops.drop('stale_corners', f'corners stamped {t_s:.3f} s: newer corners '
                             'got their attitude at the same time')
        t_s, pts, stamp, _ = self._pending.popleft()
        self._process(t_s, pts, stamp)

    def _process(self, t_s: float, pts: NDArray, stamp: Any) -> None:
        q_att = self.attitude.at(t_s)
        if q_att is None:
            buf, latest = self.attitude, self.attitude.latest
            span = 'no imu sample' if latest is None else \
                f'imu history {buf.oldest_s:.3f}..{latest[0]:.3f} s'
            self._drops.drop('no_attitude', f'{span}: no attitude at the corners stamp '
                             f'{t_s:.3f} (gap > {buf.max_gap_s} s or more than '
                             f'{buf.tolerance_s} s outside)')
            return
        r_vc = camera_to_virtual(self.r_v, quat_to_rot(q_att), self.r_c)
        try:
            vpx = corners_to_virtual(pts, self._k, self._dist, r_vc,
                                     self.moments_config.focal_px)
        except ProjectionError as exc:
            self._drops.drop('projection', str(exc))
            return
        try:
            q = image_moments(vpx, self.moments_config)
        except ValueError as exc:
            self._drops.drop('degenerate', str(exc))
            return
        if not self.estimator.update(t_s, q, self.model_acceleration(t_s)):
            self._drops.drop('estimator_refused', f'q = {q.tolist()} at {t_s:.3f} s')
            return
        for pub, vec in ((self._pub_q, q), (self._pub_rate, self.estimator.q_dot)):
            pub.publish(fast_msgs.vector3_stamped(stamp, 'virtual_camera', vec[0], vec[1],
                                                  vec[2]))
        if self._pub_tf.get_subscription_count() > 0:
            self._pub_tf.publish(tf_message(
                (virtual_camera_transform(r_vc), tag_seen_transform(q)), stamp))
        self.diagnostics.output('image_moments')
        self.published += 1


def main(args: Optional[Sequence[str]] = None) -> int:
    """Run the node until Ctrl-C; return 1 for a bad configuration."""
    return run_node(ImageMomentsNode, 'image_moments', args, (NodeConfigError, ValueError))


if __name__ == '__main__':
    sys.exit(main())
