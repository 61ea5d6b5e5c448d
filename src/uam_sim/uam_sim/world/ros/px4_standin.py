"""ROS glue of the PX4 uXRCE-DDS stand-in (``uam_sim.world.px4_frontend``): px4_msgs, PX4's QoS.

``Px4StandIn(node, autopilot, namespace)`` creates, under ``<namespace>/fmu``, what PX4's
client does: ``/fmu/out`` writers BEST_EFFORT + TRANSIENT_LOCAL (``vehicle_status_v1``,
``vehicle_attitude``, ``vehicle_odometry``, ``vehicle_command_ack``,
``vehicle_thrust_setpoint``; names versioned by ``MESSAGE_VERSION``) and ``/fmu/in`` readers
BEST_EFFORT + VOLATILE (``offboard_control_mode``, ``vehicle_attitude_setpoint``,
``vehicle_command``). The sim node calls :meth:`poll` after each ``SimAutopilot.poll``.
"""

from px4_msgs.msg import (OffboardControlMode, VehicleAttitude, VehicleAttitudeSetpoint,
                          VehicleCommand, VehicleCommandAck, VehicleOdometry, VehicleStatus,
                          VehicleThrustSetpoint)
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from uam_sim.world.autopilot import SimAutopilot
from uam_sim.world.px4_frontend import AckOut, AttitudeOut, Px4FrontEnd, StatusOut

OUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
IN_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                    reliability=ReliabilityPolicy.BEST_EFFORT,
                    durability=DurabilityPolicy.VOLATILE)


def _topic(namespace: str, direction: str, base: str, cls) -> str:
    version = int(getattr(cls, 'MESSAGE_VERSION', 0))
    return f'{namespace}/fmu/{direction}/{base}' + (f'_v{version}' if version else '')


class Px4StandIn:
    """The uXRCE-DDS topics of one simulated PX4 (module docstring)."""

    def __init__(self, node: Node, autopilot: SimAutopilot, namespace: str = '',
                 attitude_rate_hz: float = 100.0) -> None:
        ns = namespace.rstrip('/')
        pub = node.create_publisher
        self._status_pub = pub(VehicleStatus, _topic(ns, 'out', 'vehicle_status',
                                                     VehicleStatus), OUT_QOS)
        self._att_pub = pub(VehicleAttitude, _topic(ns, 'out', 'vehicle_attitude',
                                                    VehicleAttitude), OUT_QOS)
        self._odom_pub = pub(VehicleOdometry, _topic(ns, 'out', 'vehicle_odometry',
                                                     VehicleOdometry), OUT_QOS)
        self._ack_pub = pub(VehicleCommandAck, _topic(ns, 'out', 'vehicle_command_ack',
                                                      VehicleCommandAck), OUT_QOS)
        self._thrust_pub = pub(VehicleThrustSetpoint, _topic(
            ns, 'out', 'vehicle_thrust_setpoint', VehicleThrustSetpoint), OUT_QOS)
        self.frontend = Px4FrontEnd(autopilot, self._status, self._attitude, self._ack,
                                    self._thrust, attitude_rate_hz=attitude_rate_hz)
        sub = node.create_subscription
        sub(OffboardControlMode, _topic(ns, 'in', 'offboard_control_mode',
                                        OffboardControlMode),
            self.frontend.on_offboard_mode, IN_QOS)
        sub(VehicleAttitudeSetpoint, _topic(ns, 'in', 'vehicle_attitude_setpoint',
                                            VehicleAttitudeSetpoint),
            self.frontend.on_attitude_setpoint, IN_QOS)
        sub(VehicleCommand, _topic(ns, 'in', 'vehicle_command', VehicleCommand),
            self.frontend.on_command, IN_QOS)

    def poll(self, now_s: float, attitude_r_enu_flu, angular_velocity_flu) -> None:
        """Publish what is due (after ``SimAutopilot.poll``)."""
        self.frontend.poll(now_s, attitude_r_enu_flu, angular_velocity_flu)

    def _status(self, st: StatusOut) -> None:
        msg = VehicleStatus()
        msg.timestamp = st.timestamp_us
        msg.system_id = st.system_id
        msg.arming_state = st.arming_state
        msg.nav_state = st.nav_state
        msg.nav_state_user_intention = st.nav_state
        self._status_pub.publish(msg)

    def _attitude(self, att: AttitudeOut) -> None:
        msg = VehicleAttitude()
        msg.timestamp = att.timestamp_us
        msg.timestamp_sample = att.timestamp_sample_us
        msg.q = list(att.q)
        self._att_pub.publish(msg)
        odom = VehicleOdometry()
        odom.timestamp = att.timestamp_us
        odom.timestamp_sample = att.timestamp_sample_us
        odom.pose_frame = VehicleOdometry.POSE_FRAME_NED
        odom.q = list(att.q)
        odom.position = [float('nan')] * 3
        odom.velocity = [float('nan')] * 3
        odom.angular_velocity = list(att.angular_velocity)
        self._odom_pub.publish(odom)

    def _ack(self, ack: AckOut) -> None:
        msg = VehicleCommandAck()
        msg.timestamp = ack.timestamp_us
        msg.command = ack.command
        msg.result = ack.result
        msg.target_system = ack.target_system
        msg.target_component = ack.target_component
        self._ack_pub.publish(msg)

    def _thrust(self, timestamp_us: int, u: float) -> None:
        msg = VehicleThrustSetpoint()
        msg.timestamp = timestamp_us
        msg.timestamp_sample = timestamp_us
        msg.xyz = [0.0, 0.0, -float(u)]
        self._thrust_pub.publish(msg)
