"""ROS 2 node ``mavlink_bridge``: force commands to a PX4 / ArduPilot autopilot over MAVLink.

Thin shell around ``uam_bridge.link.BridgeLink`` (DESIGN §10); all MAVLink logic is there, and
the contract shared with the other drone stacks (topics, services, exchange, hold rule,
``fcu/state``) is ``uam_common.ros.fcu_shell.FcuBridgeNode``.

Topics (relative names):
    subscribes ``cmd/force`` (geometry_msgs/Vector3Stamped, RELIABLE): thrust vector in W
        (ENU), N. Each message becomes one SET_ATTITUDE_TARGET (type_mask 7: attitude +
        thrust, NED/FRD quaternion, thrust normalised by the thrust model) at once; the
        stream is topped up to ``setpoint_rate_hz`` with the latest setpoint (or the level
        hover setpoint once the command is older than ``command_timeout_s``).
    publishes ``imu`` (sensor_msgs/Imu, RELIABLE): orientation of base_link (FLU) in ENU
        and angular velocity in FLU from ATTITUDE_QUATERNION; header.stamp is the
        autopilot's ``time_boot_ms`` on the ROS clock (``uam_common.fcu.timesync.BootClock``:
        the offset of the least delayed packet), so a packet the bridge read late keeps
        its own time; frame_id ``base_link``; linear acceleration unknown (covariance[0]
        = -1).
    publishes ``fcu/state`` (std_msgs/String, LATCHED): JSON object with ``link_alive``,
        ``autopilot``, ``target_system``, ``armed``, ``mode``, ``offboard``, ``watchdog``,
        ``command`` (the last ``fcu/arm`` / ``fcu/offboard`` exchange: ``label``, ``state``
        ``pending`` | ``accepted`` | ``failed``, ``result``; null before the first),
        ``flying`` (who flies the vehicle: ``none`` | ``hold`` | ``offboard``),
        ``offboard_intent``, ``wants`` (the hold rule's choice) and ``rule`` (why), and
        ``counters`` (rx ok / foreign / corrupt / unknown / bad signature, tx ..., the
        rule's offboard / hold requests); published on every change and at 1 Hz.
    publishes ``fcu/hover_thrust`` (std_msgs/Float64, LATCHED): the thrust, in the bridge
        model's newtons, that held the vehicle while its autopilot flew it
        (ATTITUDE_TARGET.thrust low-passed while armed and not in offboard); the observer
        starts from the hover-thrust error it shows; published when it moves by 0.5 %.
    publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz): status
        ``mavlink_bridge`` (``uam_common.ros.diagnostics.NodeDiagnostics``): cmd/force and imu
        rates, drops (bad commands, foreign / corrupt / badly signed packets), cmd/force
        latency (node clock minus its image stamp: the whole pipeline); ``ready``
        (``uam_common.diagnostics.BRIDGE_READINESS``, every bridge's): imu (the autopilot's
        attitude stream) published within 0.5 s.

Services (they never block: px4_ros_com's offboard example advances the exchange in its
timer, and so does this node):
    ``fcu/arm`` (std_srvs/SetBool): arm (true) / disarm (false).
    ``fcu/offboard`` (std_srvs/SetBool): true -> the offboard *intent*: the autopilot is put
        in (or left in) its position hold (``hold_mode``) until the controller commands,
        then OFFBOARD (PX4) / GUIDED_NOGPS (ArduPilot) at once (``uam_bridge.authority``);
        false -> the intent ends, the hold mode.
    Both answer at once: ``success`` true with ``requested ...`` when the exchange started,
    false when the link is down or another exchange is still pending. The timer sends the
    COMMAND_LONG (for the intent: once the PX4 pre-stream has run, so that the controller's
    first command is flown at once; then the hold request, if the autopilot is not in a
    hold already), and the COMMAND_ACK's result (or ``no COMMAND_ACK`` after ``ack_timeout_s *
    (command_retries + 1)``) goes to the log and to ``command`` in ``fcu/state``, where
    clients wait for it (``uam_sim.bringup.MissionClient``). A deferred service response is
    not used: rclpy 7.1.6's EventsExecutor (the default here) calls an ``async def``
    service callback without awaiting it and fails sending the coroutine as the response
    (TypeError), so the answer cannot wait for the ACK without blocking the callback.

Parameters: ``PARAMETERS``, generated from ``LinkConfig``, the vehicle-wide ``mass_kg``
(``uam_common.vehicle``), ``ThrustModel``, ``OffboardLossSettings`` and ``BridgeNodeSettings``
(units and ranges in each description); see ``config/mavlink_bridge.yaml``. Structural ones
(connection, ids, key) are read-only.

The autopilot's offboard-loss time (docs/safety.md rule 16): once the autopilot is found the
bridge reads PX4 ``COM_OF_LOSS_T`` / ArduPilot ``GUID_TIMEOUT`` (PARAM_REQUEST_READ, repeated
every second, five times a round, never blocking the timer: ``uam_bridge.link``). With
``offboard_loss_check`` ``refuse`` (default) ``fcu/offboard true`` is answered ``success``
false above ``max_offboard_loss_s`` (0.5 s), naming the parameter, its value, the limit and
how to set it, and while the value is unknown (``not ready: ... not read yet`` while it is
asked; then unanswered or not a time): a safety check fails closed, and each refusal asks
again (``uam_common.fcu.offboard_loss``); ``warn`` warns once and goes on; ``off`` does not
check. Only that request is gated: a vehicle found in offboard, the intent kept through a
hand-over, the hold and the watchdog never ask. The value and the verdict are in
``/diagnostics`` (``offboard_loss_s``, ``offboard_loss_check``), in ``fcu/state``
(``offboard_loss``) and logged once per verdict.

Who flies (docs/safety.md, ``uam_bridge.authority.FlightAuthority``): nobody flies the
vehicle open loop. Subscribes ``controller/mode`` (std_msgs/String, LATCHED). Offboard
carries the controller's commands and nothing else: with the intent, a commanding mode on
``controller/mode`` (or none heard at all) and fresh ``cmd/force``, the bridge requests the
offboard mode at once; HANDOVER, or ``cmd/force`` silent for ``failsafe_timeout_s`` ->
``failsafe_mode``; IDLE, DONE, TEACH without commands -> ``hold_mode``. A pilot's mode
change ends the intent. A bridge started on an armed vehicle reads its mode and armed
state from the heartbeat and switches nothing because it started (found in offboard: the
intent; no command for ``failsafe_timeout_s`` from the first heartbeat -> the hold).

Watchdog: no command for ``command_timeout_s`` -> level hover setpoint at the held yaw;
for ``failsafe_timeout_s`` -> the hold mode (``failsafe_mode``) is requested once;
autopilot heartbeat silent for ``link_timeout_s`` -> ``fcu/state`` says ``link_alive``
false and setpoints stop. On shutdown (Ctrl-C) the last words (hover setpoint and, in
offboard, the hold request) go out over MAVLink itself.
"""

from dataclasses import dataclass
import sys
from typing import Optional, Sequence

from uam_bridge.errors import BridgeConfigError
from uam_bridge.link import BridgeLink, LinkConfig
from uam_bridge.mav import connection_fd
from uam_common.errors import ConfigError, NodeConfigError
from uam_common.fcu.offboard_loss import OffboardLossSettings
from uam_common.fcu.session import AttitudeSample
from uam_common.fcu.timesync import BootClock
from uam_common.ros.fcu_shell import FcuBridgeNode, InputWakeup
from uam_common.ros.node import declare_table, ParamTable, run_node, settings_table
from uam_common.settings import from_params, param_names, setting
from uam_common.thrust_model import ThrustModel
from uam_common.vehicle import vehicle_params


@dataclass(frozen=True)
class BridgeNodeSettings:
    """The node shell's own settings (the session's are ``LinkConfig``)."""

    resume_offboard: bool = setting(True, doc='keep the offboard intent through a hand-over: '
                                              "the controller's next commands are flown "
                                              'again (false: fcu/offboard true again)')
    spin_rate_hz: float = setting(150.0, lo=20.0, hi=1000.0, unit='Hz',
                                  doc='rate at which the MAVLink link is serviced without '
                                      'wake_on_input (or a connection without a descriptor: '
                                      "tcpin); not the attitude stream's 100 Hz, whose "
                                      "phase would fix each sample's wait for a whole "
                                      'flight (docs/bridge.md)')
    wake_on_input: bool = setting(False,
                                  doc='service the link as soon as the autopilot sends '
                                      '(a thread waits on the connection); the timer then '
                                      'runs at due_rate_hz for what is due by time (off: '
                                      'no CPU gain measured in onboard, docs/bridge.md)')
    due_rate_hz: float = setting(50.0, lo=5.0, hi=1000.0, unit='Hz',
                                 doc='with wake_on_input, the timer rate: heartbeat, '
                                     'setpoint top-up (keep it >= setpoint_rate_hz), '
                                     'watchdog, link timeout, exchanges')
    input_nice: int = setting(10, lo=0, hi=19,
                              doc='with wake_on_input, the nice value of the thread waiting on '
                                  'the link (it must not preempt the executor thread)')


PARAMETERS: ParamTable = settings_table(LinkConfig, vehicle_params('mass_kg'), ThrustModel,
                                        OffboardLossSettings, BridgeNodeSettings)

# Core field names that differ from the parameter names (for the error messages).
_RENAMED = {**param_names(LinkConfig), **param_names(ThrustModel),
            **param_names(OffboardLossSettings)}


class BridgeNode(FcuBridgeNode):
    """The ``mavlink_bridge`` node (see the module docstring).

    Raises:
        BridgeConfigError: for a bad parameter or a connection that cannot be opened.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__('mavlink_bridge', **kwargs)
        try:
            values = declare_table(self, PARAMETERS)
        except NodeConfigError as err:
            raise BridgeConfigError(str(err)) from None
        try:
            self._model = from_params(ThrustModel, values, mass_kg=values['mass_kg'])
            self._config = from_params(LinkConfig, values)
            offboard_loss = from_params(OffboardLossSettings, values)
        except ConfigError as err:   # the thrust model's (uam_common) or the link's
            text = str(err)
            for core_name, param in _RENAMED.items():
                if text.startswith(core_name + ' '):
                    text = param + text[len(core_name):]
            raise BridgeConfigError(f'parameter {text}') from None
        self.link = BridgeLink(self._config, self._model, offboard_loss=offboard_loss)
        self._boot_clock = BootClock()
        fd = connection_fd(self.link.connection) if values['wake_on_input'] else None
        wakeup = None if fd is None else InputWakeup(fd, lambda: self.link.rx.bytes,
                                                     values['due_rate_hz'], values['input_nice'])
        self.start_shell(self.link, values['resume_offboard'], values['spin_rate_hz'],
                         lambda: {'rx_foreign': self.link.rx.foreign,
                                  'rx_corrupt': self.link.rx.corrupt,
                                  'rx_bad_signature': self.link.rx.bad_signature,
                                  'bad_param_value': self.link.offboard_loss.bad_values},
                         no_answer='no COMMAND_ACK', wakeup=wakeup,
                         offboard_gate=self.link.offboard_refusal,
                         extra=self.link.offboard_loss.diagnostics)
        self.get_logger().info(
            f'mavlink_bridge on {self._config.fcu_url} (autopilot {self._config.autopilot}, '
            f'{self._model.model} thrust model, hover {self._model.hover_thrust:.3f} at '
            f'{self._model.mass_kg:.3f} kg, signing '
            f'{"on" if self._config.signing_key else "off"}, offboard-loss check '
            f'{offboard_loss.offboard_loss_check} at {offboard_loss.max_offboard_loss_s:g} s); '
            f'waiting for the heartbeat')

    def after_spin(self, now: float) -> None:
        """Log each verdict on the autopilot's offboard-loss time once; publish it at once."""
        events = self.link.offboard_loss.take_events()
        for warning, text in events:
            (self.get_logger().warning if warning else self.get_logger().info)(text)
        if events:      # fcu/state offboard_loss: a client waiting for the read sees it now
            self._publish_state(now, force=True)

    def imu_stamp_s(self, sample: AttitudeSample, rx_ros_s: float) -> float:
        """Return the autopilot's sample time on the ROS clock (``BootClock``), s."""
        # the stamp is the autopilot's sample time on the local clock, not the (late,
        # jittering) time this process got to read it
        return self._boot_clock.to_local(sample.time_boot_ms, rx_ros_s)

    def on_link_change(self, alive: bool) -> None:
        """Log the autopilot found or the link lost."""
        if alive:
            self.get_logger().info(
                f'autopilot {self.link.autopilot} system {self.link.target_system} '
                f'found, mode {self.link.mode}')
        else:
            self.get_logger().error('autopilot link lost: no heartbeat for '
                                    f'{self._config.link_timeout_s} s, setpoints stopped')

    def close_link(self) -> None:
        """Send the last words over MAVLink (hover setpoint, hold request) and close it."""
        super().close_link()


def main(args: Optional[Sequence[str]] = None) -> int:
    """Run the bridge until Ctrl-C (its last words go over MAVLink); 2 for bad parameters."""
    return run_node(BridgeNode, 'mavlink_bridge', args, (BridgeConfigError, ValueError),
                    bad_config_code=2)


if __name__ == '__main__':
    sys.exit(main())
