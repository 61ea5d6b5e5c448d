"""ROS glue of the MAVROS stand-in (``uam_sim.world.mavros_frontend``): mavros_msgs, its QoS.

``MavrosStandIn(node, autopilot, prefix)`` offers under ``prefix`` what MAVROS does:
``state`` (RELIABLE + TRANSIENT_LOCAL), ``imu/data`` and ``setpoint_raw/target_attitude``
(best effort), subscribes ``setpoint_raw/attitude`` (sensor-data QoS) and serves
``cmd/arming`` and ``set_mode``. The sim node calls :meth:`poll` after each
``SimAutopilot.poll``.
"""

from mavros_msgs.msg import AttitudeTarget, State
from mavros_msgs.srv import CommandBool, SetMode
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

from uam_common.ros.conversions import sec_to_stamp
from uam_sim.world.autopilot import SimAutopilot
from uam_sim.world.mavros_frontend import ImuOut, MavrosFrontEnd, StateOut

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


class MavrosStandIn:
    """MAVROS' topics and services for one simulated PX4 (module docstring)."""

    def __init__(self, node: Node, autopilot: SimAutopilot, prefix: str = '/mavros') -> None:
        p = prefix.rstrip('/')
        self._state_pub = node.create_publisher(State, f'{p}/state', STATE_QOS)
        self._imu_pub = node.create_publisher(Imu, f'{p}/imu/data', SENSOR_QOS)
        self._target_pub = node.create_publisher(AttitudeTarget,
                                                 f'{p}/setpoint_raw/target_attitude',
                                                 SENSOR_QOS)
        self.frontend = MavrosFrontEnd(autopilot, self._state, self._imu, self._target)
        node.create_subscription(AttitudeTarget, f'{p}/setpoint_raw/attitude',
                                 self._on_attitude, SENSOR_QOS)
        node.create_service(CommandBool, f'{p}/cmd/arming', self._on_arming)
        node.create_service(SetMode, f'{p}/set_mode', self._on_set_mode)

    def poll(self, now_s: float, attitude_r_enu_flu, angular_velocity_flu) -> None:
        """Publish what is due (after ``SimAutopilot.poll``)."""
        self.frontend.poll(now_s, attitude_r_enu_flu, angular_velocity_flu)

    def _on_attitude(self, msg: AttitudeTarget) -> None:
        o = msg.orientation
        self.frontend.on_attitude(msg.type_mask, (o.w, o.x, o.y, o.z), msg.thrust)

    def _on_arming(self, request, response):
        response.success, response.result = self.frontend.on_arming(bool(request.value))
        return response

    def _on_set_mode(self, request, response):
        response.mode_sent = self.frontend.on_set_mode(request.custom_mode)
        return response

    def _state(self, st: StateOut) -> None:
        msg = State()
        msg.connected, msg.armed, msg.mode = st.connected, st.armed, st.mode
        msg.guided = st.mode == 'OFFBOARD'
        self._state_pub.publish(msg)

    def _imu(self, imu: ImuOut) -> None:
        msg = Imu()
        msg.header.stamp = sec_to_stamp(imu.stamp_s)
        msg.header.frame_id = 'base_link'
        msg.orientation.w, msg.orientation.x, msg.orientation.y, msg.orientation.z = \
            imu.orientation
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = \
            imu.angular_velocity
        self._imu_pub.publish(msg)

    def _target(self, stamp_s: float, u: float) -> None:
        msg = AttitudeTarget()
        msg.header.stamp = sec_to_stamp(stamp_s)
        msg.type_mask = 7
        msg.thrust = float(u)
        self._target_pub.publish(msg)
