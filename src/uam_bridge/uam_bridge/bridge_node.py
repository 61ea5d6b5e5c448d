"""ROS 2 node ``mavlink_bridge``: force commands to a PX4 / ArduPilot autopilot over MAVLink.

Thin shell around ``uam_bridge.link.BridgeLink`` (DESIGN §10); all MAVLink logic is there.

Topics (relative names):
    subscribes ``cmd/force`` (geometry_msgs/Vector3Stamped, RELIABLE): thrust vector in W
        (ENU), N. Each message becomes one SET_ATTITUDE_TARGET (type_mask 7: attitude +
        thrust, NED/FRD quaternion, thrust normalised by the thrust model) at once; the
        stream is topped up to ``setpoint_rate_hz`` with the latest setpoint (or the level
        hover setpoint once the command is older than ``command_timeout_s``).
    publishes ``imu`` (sensor_msgs/Imu, RELIABLE): orientation of base_link (FLU) in ENU
        and angular velocity in FLU from ATTITUDE_QUATERNION; header.stamp is the
        autopilot's ``time_boot_ms`` on the ROS clock (``uam_bridge.timesync.BootClock``:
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
        (``uam_common.diagnostics.READINESS``): imu (the autopilot's attitude stream)
        published within 0.5 s.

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
(``uam_common.vehicle``), ``ThrustModel`` and ``BridgeNodeSettings`` (units and ranges in
each description); see ``config/mavlink_bridge.yaml``. Structural ones (connection, ids,
key) are read-only.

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
import json
import math
import sys
import time
from typing import Dict, Optional, Sequence

from geometry_msgs.msg import Vector3Stamped
from rclpy.node import Node
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64, String
from std_srvs.srv import SetBool

from uam_bridge.authority import FlightAuthority, Flying
from uam_bridge.errors import BridgeConfigError
from uam_bridge.link import BridgeLink, CommandTicket, LinkConfig, PX4_PRESTREAM_S
from uam_bridge.timesync import BootClock
from uam_common.diagnostics import READINESS
from uam_common.errors import ConfigError, NodeConfigError
from uam_common.ros.conversions import (all_finite, array_to_quaternion, array_to_vector3,
                                        sec_to_stamp, vector3_to_array)
from uam_common.ros.diagnostics import NodeDiagnostics
from uam_common.ros.node import declare_table, ParamTable, run_node, settings_table
from uam_common.ros.qos import LATCHED, RELIABLE
from uam_common.settings import from_params, param_names, setting
from uam_common.thrust_model import ThrustModel
from uam_common.vehicle import vehicle_params


@dataclass(frozen=True)
class BridgeNodeSettings:
    """The node shell's own settings (the session's are ``LinkConfig``)."""

    resume_offboard: bool = setting(True, doc='keep the offboard intent through a hand-over: '
                                              "the controller's next commands are flown "
                                              'again (false: fcu/offboard true again)')
    spin_rate_hz: float = setting(200.0, lo=20.0, hi=1000.0, unit='Hz',
                                  doc='rate at which the MAVLink link is serviced')


PARAMETERS: ParamTable = settings_table(LinkConfig, vehicle_params('mass_kg'), ThrustModel,
                                        BridgeNodeSettings)

# Core field names that differ from the parameter names (for the error messages).
_RENAMED = {**param_names(LinkConfig), **param_names(ThrustModel)}


@dataclass
class _Exchange:
    """One fcu/arm or fcu/offboard exchange, advanced by the timer (never in the callback)."""

    label: str
    offboard: bool                  # the offboard intent (else arm / disarm)
    enable: bool
    stream_deadline_s: float = math.inf   # the intent: the PX4 pre-stream must be up by then
    ticket: Optional[CommandTicket] = None
    ack_deadline_s: float = math.inf
    sent: bool = False              # the command (or the intent) went out


class BridgeNode(Node):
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
        except ConfigError as err:   # the thrust model's (uam_common) or the link's
            text = str(err)
            for core_name, param in _RENAMED.items():
                if text.startswith(core_name + ' '):
                    text = param + text[len(core_name):]
            raise BridgeConfigError(f'parameter {text}') from None
        self.link = BridgeLink(self._config, self._model)
        self.bad_commands = 0
        self._closed = False
        self._last_state_key: Optional[tuple] = None
        self._exchange: Optional[_Exchange] = None      # the fcu/arm or fcu/offboard one
        self.command: Optional[Dict[str, str]] = None   # its outcome, for fcu/state
        self._next_state_s = -math.inf
        self.diagnostics = NodeDiagnostics(self, lambda: {
            'bad_command': self.bad_commands, 'rx_foreign': self.link.rx.foreign,
            'rx_corrupt': self.link.rx.corrupt,
            'rx_bad_signature': self.link.rx.bad_signature}, 'cmd/force',
            readiness=READINESS['mavlink_bridge'])
        self._imu_pub = self.create_publisher(Imu, 'imu', RELIABLE)
        self._state_pub = self.create_publisher(String, 'fcu/state', LATCHED)
        self._hover_pub = self.create_publisher(Float64, 'fcu/hover_thrust', LATCHED)
        self._hover_sent: Optional[float] = None
        self.create_subscription(Vector3Stamped, 'cmd/force', self._on_force, RELIABLE)
        self._boot_clock = BootClock()
        self.authority = FlightAuthority(self.link, values['resume_offboard'])
        self.create_subscription(String, 'controller/mode', self._on_mode, LATCHED)
        self.create_service(SetBool, 'fcu/arm', self._on_arm)
        self.create_service(SetBool, 'fcu/offboard', self._on_offboard)
        self._timer = self.create_timer(1.0 / values['spin_rate_hz'], self._tick)
        self.get_logger().info(
            f'mavlink_bridge on {self._config.fcu_url} (autopilot {self._config.autopilot}, '
            f'{self._model.model} thrust model, hover {self._model.hover_thrust:.3f} at '
            f'{self._model.mass_kg:.3f} kg, signing '
            f'{"on" if self._config.signing_key else "off"}); waiting for the heartbeat')

    # ------------------------------------------------------------- callbacks
    def _on_force(self, msg: Vector3Stamped) -> None:
        self.diagnostics.input('cmd/force', msg.header.stamp)
        f = vector3_to_array(msg.vector)
        if not all_finite(f):
            self.bad_commands += 1
            self.get_logger().warning(
                f'cmd/force not finite, dropped ({self.bad_commands} so far)',
                throttle_duration_sec=1.0)
            return
        now = time.monotonic()
        if not self.link.submit_force(f, now) and not self.link.link_alive:
            self.get_logger().warning('cmd/force while the autopilot link is down: not sent',
                                      throttle_duration_sec=2.0)
        elif self.authority.want is not Flying.OFFBOARD:
            self.authority.step(now)   # the first command: offboard at once, not next tick
            self._log_events()

    def _on_mode(self, msg: String) -> None:
        """Take the controller's mode: the hold rule may switch at once (HANDOVER, DONE)."""
        self.authority.on_controller_mode(msg.data, time.monotonic())
        self._log_events()

    def _log_events(self) -> None:
        for text in self.authority.take_events():
            if 'handed over' in text or 'by itself' in text or 'ended' in text:
                self.get_logger().warning(text)
            else:
                self.get_logger().info(text)

    def _tick(self) -> None:
        now = time.monotonic()
        self._advance_exchange(now)
        was_alive = self.link.link_alive
        samples = self.link.spin(now)
        self.authority.step(now)
        self._log_events()
        for sample in samples:
            # the stamp is the autopilot's sample time on the local clock, not the (late,
            # jittering) time this process got to read it
            rx_ros_s = self.get_clock().now().nanoseconds * 1e-9 - (now - sample.rx_s)
            stamp_s = self._boot_clock.to_local(sample.time_boot_ms, rx_ros_s)
            self._imu_pub.publish(self._imu_msg(sample, stamp_s))
            self.diagnostics.output('imu')
        if self.link.link_alive != was_alive:
            if self.link.link_alive:
                self.get_logger().info(
                    f'autopilot {self.link.autopilot} system {self.link.target_system} '
                    f'found, mode {self.link.mode}')
            else:
                self.get_logger().error('autopilot link lost: no heartbeat for '
                                        f'{self._config.link_timeout_s} s, setpoints stopped')
        self._publish_state(now)
        self._publish_hover()

    def _publish_hover(self) -> None:
        u = self.link.hover_thrust_seen
        if u is None:
            return
        thrust_n = self.link.thrust_model.to_newton(u)
        if self._hover_sent is None or abs(thrust_n - self._hover_sent) > 0.005 * thrust_n:
            if self._hover_sent is None:
                self.get_logger().info(
                    f'the autopilot hovers at thrust {u:.3f} ({thrust_n:.2f} N in the '
                    f'model; configured {self.link.thrust_model.hover_thrust:.3f})')
            self._hover_sent = thrust_n
            self._hover_pub.publish(Float64(data=float(thrust_n)))

    def _imu_msg(self, sample, stamp_s: float) -> Imu:
        msg = Imu()
        msg.header.stamp = sec_to_stamp(stamp_s)
        msg.header.frame_id = 'base_link'
        msg.orientation = array_to_quaternion(sample.q_enu_flu)
        msg.angular_velocity = array_to_vector3(sample.omega_flu)
        msg.linear_acceleration_covariance[0] = -1.0
        return msg

    def _publish_state(self, now: float, force: bool = False) -> None:
        st = self.link.status()
        auth = self.authority
        key = (st.link_alive, st.autopilot, st.armed, st.mode, st.watchdog,
               json.dumps(self.command, sort_keys=True), auth.flying, auth.intent, auth.want,
               auth.reason)
        if not force and key == self._last_state_key and now < self._next_state_s:
            return
        self._last_state_key = key
        self._next_state_s = now + 1.0
        body = {'link_alive': st.link_alive, 'autopilot': st.autopilot,
                'target_system': st.target_system, 'armed': st.armed, 'mode': st.mode,
                'offboard': st.offboard, 'watchdog': st.watchdog, 'command': self.command,
                'flying': auth.flying.value, 'offboard_intent': auth.intent,
                'wants': auth.want.value, 'rule': auth.reason,
                'counters': dict(st.counters, bad_commands=self.bad_commands,
                                 offboard_requests=auth.offboard_requests,
                                 hold_requests=auth.hold_requests)}
        self._state_pub.publish(String(data=json.dumps(body, sort_keys=True)))

    def _start_exchange(self, exchange: '_Exchange', response: SetBool.Response
                        ) -> SetBool.Response:
        """Begin ``exchange`` unless the link is down or another one is pending; answer."""
        if not self.link.link_alive:
            response.success, response.message = False, 'autopilot link down'
        elif self._exchange is not None:
            response.success = False
            response.message = f'busy: {self._exchange.label} is still pending'
        else:
            self._exchange = exchange
            self._set_command(exchange.label, 'pending', 'requested')
            response.success, response.message = True, f'requested {exchange.label}'
            self._advance_exchange(time.monotonic())
        return response

    def _set_command(self, label: str, state: str, result: str) -> None:
        self.command = {'label': label, 'state': state, 'result': result}
        self._publish_state(time.monotonic(), force=True)

    def _advance_exchange(self, now: float) -> None:
        """One step of the pending exchange: wait for the stream, send, wait for the ACK."""
        ex = self._exchange
        if ex is None:
            return
        if not ex.sent:
            if not self.link.link_alive:
                self._finish_exchange(False, 'autopilot link down')
                return
            if ex.offboard and ex.enable and not self.link.offboard_ready(now):
                # the intent is taken once PX4 would accept OFFBOARD at once: the
                # controller's first command must not wait for the 1 s pre-stream
                if now > ex.stream_deadline_s:
                    self._finish_exchange(False, 'setpoint stream not established, '
                                          'offboard intent not taken')
                return
            ex.sent = True
            ex.ack_deadline_s = now + self._ack_wait_s()
            if not ex.offboard:
                ex.ticket = self.link.request_arm(ex.enable, now)
                return
            # fcu/offboard is the intent: the hold flies until the controller commands
            ex.ticket = self.authority.set_intent(ex.enable, now)
            self._log_events()
            if ex.ticket is None:
                self._finish_exchange(True, self._intent_text())
            return
        if ex.ticket.done:
            ok = ex.ticket.accepted
            if ex.offboard and ex.enable and not ok:
                self.authority.drop_intent(f'{ex.ticket.label} refused')
                self._log_events()
            text = f'{ex.ticket.label}: {ex.ticket.result_text}'
            self._finish_exchange(ok, f'{self._intent_text()} ({text})' if ex.offboard and ok
                                  else text)
        elif now > ex.ack_deadline_s:
            if ex.offboard and ex.enable:
                self.authority.drop_intent(f'{ex.ticket.label}: no COMMAND_ACK')
                self._log_events()
            self._finish_exchange(False, f'{ex.ticket.label}: no COMMAND_ACK')

    def _intent_text(self) -> str:
        """Return what the offboard intent means now, for the exchange's result."""
        auth = self.authority
        if not auth.intent:
            return f'offboard intent withdrawn; {self.link.mode} flies'
        if auth.flying is Flying.OFFBOARD:
            return f'offboard intent taken; {self.link.mode}: the controller commands'
        return (f'offboard intent taken; {self.link.mode} flies until the controller '
                'commands')

    def _ack_wait_s(self) -> float:
        cfg = self._config
        return cfg.ack_timeout_s * (cfg.command_retries + 1) + 0.1

    def _finish_exchange(self, ok: bool, result: str) -> None:
        label = self._exchange.label
        self._exchange = None
        self._set_command(label, 'accepted' if ok else 'failed', result)
        log = self.get_logger().info if ok else self.get_logger().warning
        log(f'fcu/{label}: {result}')

    def _on_arm(self, request: SetBool.Request, response: SetBool.Response):
        arm = bool(request.data)
        return self._start_exchange(_Exchange('arm' if arm else 'disarm', False, arm), response)

    def _on_offboard(self, request: SetBool.Request, response: SetBool.Response):
        enable = bool(request.data)
        exchange = _Exchange('offboard' if enable else 'offboard off', True, enable,
                             stream_deadline_s=time.monotonic() + PX4_PRESTREAM_S + 0.5)
        return self._start_exchange(exchange, response)

    # -------------------------------------------------------------- shutdown
    def close_link(self) -> None:
        """Send the last words over MAVLink (hover setpoint, hold request) and close it."""
        if self._closed:
            return
        self._closed = True
        self.link.send_last_words(time.monotonic())
        self.link.close()

    def destroy_node(self) -> None:
        """Close the MAVLink link, then destroy the node."""
        self.close_link()
        super().destroy_node()


def main(args: Optional[Sequence[str]] = None) -> int:
    """Run the bridge until Ctrl-C (its last words go over MAVLink); 2 for bad parameters."""
    return run_node(BridgeNode, 'mavlink_bridge', args, (BridgeConfigError, ValueError),
                    bad_config_code=2)


if __name__ == '__main__':
    sys.exit(main())
