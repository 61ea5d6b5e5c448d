"""ROS 2 node ``mavros_bridge``: the vehicle-side bridge contract over MAVROS.

The same contract as ``mavlink_bridge`` (docs/bridge.md; ``uam_common.ros.fcu_shell``):
``cmd/force`` and ``controller/mode`` in; ``imu``, ``fcu/state``, ``fcu/hover_thrust`` out;
``fcu/arm`` and ``fcu/offboard`` answered at once and advanced by the timer; the same watchdog,
hold rule and hover-thrust learning. The protocol is ``uam_mavros.session.MavrosSession``.

MAVROS side (under ``mavros_prefix``, default ``/mavros``):
    publishes ``setpoint_raw/attitude`` (mavros_msgs/AttitudeTarget, ``type_mask`` 7,
        ``orientation`` FLU in ENU, ``thrust`` in [0, 1] from the thrust model; sensor-data
        QoS as MAVROS' subscriber) at ``setpoint_rate_hz``;
    subscribes ``state`` (mavros_msgs/State, RELIABLE + TRANSIENT_LOCAL as MAVROS latches
        it), ``imu/data`` (sensor_msgs/Imu, best effort) and ``setpoint_raw/target_attitude``
        (the autopilot's own thrust, hover learning);
    calls ``cmd/arming`` (mavros_msgs/CommandBool) and ``set_mode`` (mavros_msgs/SetMode,
        ``custom_mode`` 'OFFBOARD', hold 'AUTO.LOITER'; with ``autopilot`` ardupilot
        'GUIDED_NOGPS', 'LOITER') with ``call_async``: the futures are advanced by the timer,
        no callback ever waits.

``imu`` keeps MAVROS' stamp (its time sync already put it on the ROS clock), never later
than the arrival. Bad input (NaN or zero quaternions, zero, future or non-increasing stamps,
a flood) is counted in ``fcu/state`` ``counters`` and ``/diagnostics`` and never reaches
``imu``.
"""

from dataclasses import dataclass
import sys
import time
from typing import Any, Optional, Sequence

from mavros_msgs.msg import AttitudeTarget, State
from mavros_msgs.srv import CommandBool, SetMode
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

from uam_common.errors import ConfigError, NodeConfigError
from uam_common.fcu.session import AttitudeSample
from uam_common.ros.conversions import quaternion_to_array, stamp_to_sec, vector3_to_array
from uam_common.ros.fcu_shell import FcuBridgeNode
from uam_common.ros.node import declare_table, ParamTable, run_node, settings_table
from uam_common.settings import from_params, param_names, setting
from uam_common.thrust_model import ThrustModel
from uam_common.vehicle import vehicle_params
from uam_mavros.session import (AttitudeTargetOut, MavrosConfig, MavrosConfigError,
                                MavrosSession)

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


@dataclass(frozen=True)
class MavrosNodeSettings:
    """The node shell's own settings (the session's are ``MavrosConfig``)."""

    resume_offboard: bool = setting(True, doc='keep the offboard intent through a hand-over')
    spin_rate_hz: float = setting(200.0, lo=20.0, hi=1000.0, unit='Hz',
                                  doc='rate at which the session is serviced')


PARAMETERS: ParamTable = settings_table(MavrosConfig, vehicle_params('mass_kg'), ThrustModel,
                                        MavrosNodeSettings)
_RENAMED = {**param_names(MavrosConfig), **param_names(ThrustModel)}


class _Wire:
    """The session's ``MavrosWire``: the setpoint publisher and the two service clients."""

    def __init__(self, node: 'MavrosBridgeNode', prefix: str) -> None:
        self._pub = node.create_publisher(AttitudeTarget, f'{prefix}/setpoint_raw/attitude',
                                          SENSOR_QOS)
        self._arming = node.create_client(CommandBool, f'{prefix}/cmd/arming')
        self._set_mode = node.create_client(SetMode, f'{prefix}/set_mode')

    def attitude(self, sp: AttitudeTargetOut) -> None:
        msg = AttitudeTarget()
        msg.type_mask = sp.type_mask
        msg.orientation.w, msg.orientation.x, msg.orientation.y, msg.orientation.z = \
            sp.orientation
        msg.thrust = sp.thrust
        self._pub.publish(msg)

    def call_arming(self, value: bool) -> Any:
        if not self._arming.service_is_ready():
            return None
        return self._arming.call_async(CommandBool.Request(value=bool(value)))

    def call_set_mode(self, custom_mode: str) -> Any:
        if not self._set_mode.service_is_ready():
            return None
        return self._set_mode.call_async(SetMode.Request(base_mode=0,
                                                         custom_mode=custom_mode))


class MavrosBridgeNode(FcuBridgeNode):
    """The ``mavros_bridge`` node (see the module docstring).

    Raises:
        MavrosConfigError: for a bad parameter.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__('mavros_bridge', **kwargs)
        try:
            values = declare_table(self, PARAMETERS)
        except NodeConfigError as err:
            raise MavrosConfigError(str(err)) from None
        try:
            self._model = from_params(ThrustModel, values, mass_kg=values['mass_kg'])
            self._config = from_params(MavrosConfig, values)
        except ConfigError as err:
            text = str(err)
            for core_name, param in _RENAMED.items():
                if text.startswith(core_name + ' '):
                    text = param + text[len(core_name):]
            raise MavrosConfigError(f'parameter {text}') from None
        prefix = self._config.mavros_prefix
        self.mavros = MavrosSession(self._config, self._model, _Wire(self, prefix))
        self.create_subscription(State, f'{prefix}/state', self._on_state, STATE_QOS)
        self.create_subscription(Imu, f'{prefix}/imu/data', self._on_imu, SENSOR_QOS)
        self.create_subscription(AttitudeTarget, f'{prefix}/setpoint_raw/target_attitude',
                                 self._on_target, SENSOR_QOS)
        c = self.mavros.counters
        self.start_shell(self.mavros, values['resume_offboard'], values['spin_rate_hz'],
                         lambda: {'rx_corrupt': c.rx_corrupt, 'rx_stale': c.rx_stale,
                                  'rx_flood': c.rx_flood},
                         no_answer='no service answer')
        self.get_logger().info(
            f'mavros_bridge on {prefix} ({self._config.autopilot} mode names, '
            f'{self._model.model} thrust model, hover {self._model.hover_thrust:.3f} at '
            f'{self._model.mass_kg:.3f} kg); waiting for a connected {prefix}/state')

    def _ros_now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_state(self, msg: State) -> None:
        self.mavros.on_state(msg, time.monotonic())

    def _on_imu(self, msg: Imu) -> None:
        if not self.mavros.on_imu(quaternion_to_array(msg.orientation),
                                  vector3_to_array(msg.angular_velocity),
                                  stamp_to_sec(msg.header.stamp), time.monotonic(),
                                  self._ros_now_s()):
            self.get_logger().warning('mavros imu/data dropped: bad quaternion or rates, '
                                      'zero/future/stale stamp or a flood (counted in '
                                      'fcu/state counters)', throttle_duration_sec=2.0)

    def _on_target(self, msg: AttitudeTarget) -> None:
        self.mavros.on_target(msg.thrust, time.monotonic())

    def imu_stamp_s(self, sample: AttitudeSample, rx_ros_s: float) -> float:
        """Return MAVROS' own stamp (already on the ROS clock), never after the arrival, s."""
        return min(sample.time_boot_ms * 1e-3, rx_ros_s)

    def on_link_change(self, alive: bool) -> None:
        """Log MAVROS connected or lost."""
        if alive:
            self.get_logger().info(f'MAVROS connected, {self._config.autopilot} in '
                                   f'{self.mavros.mode}')
        else:
            self.get_logger().error(f'MAVROS not connected or silent for '
                                    f'{self._config.link_timeout_s} s: setpoints stopped')


def main(args: Optional[Sequence[str]] = None) -> int:
    """Run the bridge until Ctrl-C; 2 for bad parameters."""
    return run_node(MavrosBridgeNode, 'mavros_bridge', args, (MavrosConfigError, ValueError),
                    bad_config_code=2)


if __name__ == '__main__':
    sys.exit(main())
