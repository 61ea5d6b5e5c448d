"""ROS 2 node ``px4_bridge``: the vehicle-side bridge contract over PX4's uXRCE-DDS interface.

The same contract as ``mavlink_bridge`` (docs/bridge.md; ``uam_common.ros.fcu_shell``):
``cmd/force`` and ``controller/mode`` in; ``imu``, ``fcu/state``, ``fcu/hover_thrust`` out;
``fcu/arm`` and ``fcu/offboard`` answered at once and advanced by the timer; the same watchdog,
hold rule and hover-thrust learning. The protocol is ``uam_px4.session.Px4Session``.

PX4 side (px4_msgs, v1.16 layouts; topic names from each message's ``MESSAGE_VERSION``, under
``fmu_namespace``):
    publishes ``<ns>/fmu/in/offboard_control_mode`` (``attitude`` true) with every
        ``<ns>/fmu/in/vehicle_attitude_setpoint`` (``q_d`` NED/FRD, ``thrust_body[2]`` < 0 up)
        at ``setpoint_rate_hz``, only while the offboard stream is wanted (the controller
        commands, the offboard intent, offboard, the pre-stream); ``<ns>/fmu/in/
        vehicle_command`` (400 arm, 176 DO_SET_MODE; ``target_system`` from
        ``VehicleStatus.system_id``, ``from_external`` true). BEST_EFFORT, VOLATILE (PX4's
        readers match any writer).
    subscribes ``<ns>/fmu/out/vehicle_status_v1``, ``vehicle_attitude`` (or
        ``vehicle_odometry`` with ``attitude_source`` odometry: q and angular velocity),
        ``vehicle_command_ack``, ``vehicle_thrust_setpoint`` (hover learning) as PX4 writes
        them: BEST_EFFORT + TRANSIENT_LOCAL (a RELIABLE reader never matches PX4).

``imu`` is stamped with the attitude's ``timestamp_sample`` mapped onto the ROS clock
(``uam_common.fcu.timesync.BootClock``: the least delayed sample fixes the offset), not
its arrival. Bad input (NaN or zero quaternions, zero or non-increasing sample times, a flood,
a status of another system id, an ack for somebody else) is counted in ``fcu/state``
``counters`` and ``/diagnostics`` and never reaches ``imu``.
"""

from dataclasses import dataclass
import sys
import time
from typing import Optional, Sequence

from px4_msgs.msg import (OffboardControlMode, VehicleAttitude, VehicleAttitudeSetpoint,
                          VehicleCommand, VehicleCommandAck, VehicleOdometry, VehicleStatus,
                          VehicleThrustSetpoint)
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from uam_common.errors import ConfigError, NodeConfigError
from uam_common.fcu.session import AttitudeSample
from uam_common.fcu.timesync import BootClock
from uam_common.ros.fcu_shell import FcuBridgeNode
from uam_common.ros.node import declare_table, ParamTable, run_node, settings_table
from uam_common.settings import from_params, param_names, setting
from uam_common.thrust_model import ThrustModel
from uam_common.vehicle import vehicle_params
from uam_px4.session import (AttitudeSetpoint, Command, fmu_topic, Px4Config, Px4ConfigError,
                             Px4Session)

# PX4's /fmu/out writers: best effort, transient local, keep last.
PX4_OUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# PX4's /fmu/in readers: best effort, volatile.
PX4_IN_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
ATTITUDE_SOURCES = ('attitude', 'odometry')


@dataclass(frozen=True)
class Px4NodeSettings:
    """The node shell's own settings (the session's are ``Px4Config``)."""

    resume_offboard: bool = setting(True, doc='keep the offboard intent through a hand-over')
    spin_rate_hz: float = setting(200.0, lo=20.0, hi=1000.0, unit='Hz',
                                  doc='rate at which the session is serviced')
    attitude_source: str = setting('attitude', choices=ATTITUDE_SOURCES,
                                   doc='imu from vehicle_attitude (q; rates unknown) or '
                                       'vehicle_odometry (q and angular velocity)')


PARAMETERS: ParamTable = settings_table(Px4Config, vehicle_params('mass_kg'), ThrustModel,
                                        Px4NodeSettings)
_RENAMED = {**param_names(Px4Config), **param_names(ThrustModel)}


def topic_of(namespace: str, direction: str, base: str, cls) -> str:
    """Return the topic of message class ``cls``, versioned by its ``MESSAGE_VERSION``."""
    return fmu_topic(namespace, direction, base, getattr(cls, 'MESSAGE_VERSION', 0))


class _Wire:
    """The session's ``Px4Wire``: px4_msgs on the /fmu/in publishers."""

    def __init__(self, node: 'Px4BridgeNode', namespace: str) -> None:
        self._mode_pub = node.create_publisher(
            OffboardControlMode,
            topic_of(namespace, 'in', 'offboard_control_mode', OffboardControlMode),
            PX4_IN_QOS)
        self._sp_pub = node.create_publisher(
            VehicleAttitudeSetpoint,
            topic_of(namespace, 'in', 'vehicle_attitude_setpoint', VehicleAttitudeSetpoint),
            PX4_IN_QOS)
        self._cmd_pub = node.create_publisher(
            VehicleCommand, topic_of(namespace, 'in', 'vehicle_command', VehicleCommand),
            PX4_IN_QOS)

    def offboard_mode(self) -> None:
        msg = OffboardControlMode()   # timestamp 0: the client stamps it on receipt
        msg.attitude = True
        self._mode_pub.publish(msg)

    def attitude_setpoint(self, sp: AttitudeSetpoint) -> None:
        msg = VehicleAttitudeSetpoint()
        msg.q_d = [float(c) for c in sp.q_d]
        msg.thrust_body = [float(c) for c in sp.thrust_body]
        self._sp_pub.publish(msg)

    def command(self, cmd: Command) -> None:
        self._cmd_pub.publish(command_msg(cmd))


def command_msg(cmd: Command) -> VehicleCommand:
    """Return the ``VehicleCommand`` of ``cmd``."""
    msg = VehicleCommand()
    msg.command = int(cmd.command)
    (msg.param1, msg.param2, msg.param3, msg.param4) = (float(p) for p in cmd.params[:4])
    msg.param5, msg.param6, msg.param7 = (float(p) for p in cmd.params[4:7])
    msg.target_system = int(cmd.target_system)
    msg.target_component = int(cmd.target_component)
    msg.source_system = int(cmd.source_system)
    msg.source_component = int(cmd.source_component)
    msg.confirmation = int(cmd.confirmation)
    msg.from_external = bool(cmd.from_external)
    return msg


class Px4BridgeNode(FcuBridgeNode):
    """The ``px4_bridge`` node (see the module docstring).

    Raises:
        Px4ConfigError: for a bad parameter.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__('px4_bridge', **kwargs)
        try:
            values = declare_table(self, PARAMETERS)
        except NodeConfigError as err:
            raise Px4ConfigError(str(err)) from None
        try:
            self._model = from_params(ThrustModel, values, mass_kg=values['mass_kg'])
            self._config = from_params(Px4Config, values)
        except ConfigError as err:
            text = str(err)
            for core_name, param in _RENAMED.items():
                if text.startswith(core_name + ' '):
                    text = param + text[len(core_name):]
            raise Px4ConfigError(f'parameter {text}') from None
        ns = self._config.fmu_namespace
        self.px4 = Px4Session(self._config, self._model, _Wire(self, ns))
        self._boot_clock = BootClock()
        odometry = values['attitude_source'] == 'odometry'
        self.create_subscription(VehicleStatus,
                                 topic_of(ns, 'out', 'vehicle_status', VehicleStatus),
                                 self._on_status, PX4_OUT_QOS)
        if odometry:
            self.create_subscription(VehicleOdometry,
                                     topic_of(ns, 'out', 'vehicle_odometry', VehicleOdometry),
                                     self._on_odometry, PX4_OUT_QOS)
        else:
            self.create_subscription(VehicleAttitude,
                                     topic_of(ns, 'out', 'vehicle_attitude', VehicleAttitude),
                                     self._on_attitude, PX4_OUT_QOS)
        self.create_subscription(VehicleCommandAck,
                                 topic_of(ns, 'out', 'vehicle_command_ack', VehicleCommandAck),
                                 self._on_ack, PX4_OUT_QOS)
        self.create_subscription(
            VehicleThrustSetpoint,
            topic_of(ns, 'out', 'vehicle_thrust_setpoint', VehicleThrustSetpoint),
            self._on_thrust, PX4_OUT_QOS)
        c = self.px4.counters
        self.start_shell(self.px4, values['resume_offboard'], values['spin_rate_hz'],
                         lambda: {'rx_foreign': c.rx_foreign, 'rx_corrupt': c.rx_corrupt,
                                  'rx_stale': c.rx_stale, 'rx_flood': c.rx_flood},
                         no_answer='no VehicleCommandAck')
        self.get_logger().info(
            f'px4_bridge on {topic_of(ns, "out", "vehicle_status", VehicleStatus)} '
            f'({self._model.model} thrust model, hover {self._model.hover_thrust:.3f} at '
            f'{self._model.mass_kg:.3f} kg, imu from vehicle_{values["attitude_source"]}); '
            'waiting for VehicleStatus')

    # ------------------------------------------------------------ /fmu/out
    def _bad(self, what: str) -> None:
        self.get_logger().warning(f'{what} (counted in fcu/state counters)',
                                  throttle_duration_sec=2.0)

    def _on_status(self, msg: VehicleStatus) -> None:
        if not self.px4.on_status(msg, time.monotonic()):
            self._bad(f'VehicleStatus of system {msg.system_id} ignored (ours: '
                      f'{self.px4.target_system})')

    def _on_attitude(self, msg: VehicleAttitude) -> None:
        if not self.px4.on_attitude(msg, time.monotonic()):
            self._bad('VehicleAttitude dropped: bad quaternion or stale/zero timestamp_sample '
                      'or a flood')

    def _on_odometry(self, msg: VehicleOdometry) -> None:
        if not self.px4.on_attitude(msg, time.monotonic(), omega_frd=msg.angular_velocity):
            self._bad('VehicleOdometry dropped: bad quaternion or rates, stale/zero '
                      'timestamp_sample or a flood')

    def _on_ack(self, msg: VehicleCommandAck) -> None:
        if not self.px4.on_ack(msg, time.monotonic()):
            self._bad(f'VehicleCommandAck for system {msg.target_system} component '
                      f'{msg.target_component} ignored')

    def _on_thrust(self, msg: VehicleThrustSetpoint) -> None:
        self.px4.on_thrust(msg, time.monotonic())

    # ---------------------------------------------------------------- hooks
    def before_spin(self, now: float) -> None:
        """Tell the session the offboard intent: it keeps the stream up while it is held."""
        self.px4.intent = self.authority.intent

    def imu_stamp_s(self, sample: AttitudeSample, rx_ros_s: float) -> float:
        """Return ``timestamp_sample`` on the ROS clock (``BootClock``), s."""
        return self._boot_clock.to_local(sample.time_boot_ms, rx_ros_s)

    def on_link_change(self, alive: bool) -> None:
        """Log PX4 found or lost."""
        if alive:
            self.get_logger().info(f'PX4 system {self.px4.target_system} found, mode '
                                   f'{self.px4.mode}')
        else:
            self.get_logger().error(f'PX4 lost: no VehicleStatus for '
                                    f'{self._config.link_timeout_s} s, setpoints stopped')


def main(args: Optional[Sequence[str]] = None) -> int:
    """Run the bridge until Ctrl-C; 2 for bad parameters."""
    return run_node(Px4BridgeNode, 'px4_bridge', args, (Px4ConfigError, ValueError),
                    bad_config_code=2)


if __name__ == '__main__':
    sys.exit(main())
