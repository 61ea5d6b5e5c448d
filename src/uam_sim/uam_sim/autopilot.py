"""A simulated autopilot that speaks MAVLink 2 like PX4 or ArduCopter (pymavlink, no rclpy).

``SimAutopilot`` stands in for the flight controller so the bridge is exercised with real
bytes (DESIGN §11). It only speaks MAVLink; the caller owns the plant and, each step:

    ap.poll(now_s, R_enu_flu, omega_flu)   # input, heartbeats, ATTITUDE_QUATERNION
    thrust_n, q_enu_flu = ap.actuation(R_enu_flu)   # what the plant's attitude loop tracks

Behaviour:
- HEARTBEAT every ``heartbeat_period_s`` (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4 or
  ARDUPILOTMEGA, the flavour's custom mode, the armed flag).
- COMMAND_LONG answered with COMMAND_ACK: MAV_CMD_COMPONENT_ARM_DISARM,
  MAV_CMD_DO_SET_MODE (modes of ``uam_bridge.mav``), MAV_CMD_SET_MESSAGE_INTERVAL (only
  ATTITUDE_QUATERNION); other commands get MAV_RESULT_UNSUPPORTED. Like PX4, OFFBOARD is
  refused (TEMPORARILY_REJECTED) unless setpoints have streamed above 2 Hz for
  ``offboard_prestream_s``. Commands for another system id are ignored.
- SET_ATTITUDE_TARGET with the attitude + thrust type mask: the NED/FRD quaternion becomes
  the ENU/FLU attitude target and the normalised thrust becomes newtons through the same
  ``ThrustModel`` as the bridge.
- ATTITUDE_QUATERNION (NED/FRD) at the requested interval (none until requested, unless
  ``attitude_rate_hz`` is given).
- Offboard loss: PX4 flavour leaves OFFBOARD for AUTO.LOITER when no setpoint arrived for
  ``offboard_loss_timeout_s`` (COM_OF_LOSS_T); the ArduPilot flavour stays in GUIDED_NOGPS
  and levels at hover thrust (its GUID_TIMEOUT behaviour).

Plant fallback (``actuation``): disarmed -> 0 N, level at the current yaw; armed but not in
the offboard mode, or offboard without a fresh setpoint -> hover thrust ``m g``, level at the
current yaw (an idealised hold mode); offboard with a fresh setpoint -> that setpoint.
"""

from dataclasses import dataclass
import math
from typing import Optional, Tuple

import numpy as np

from uam_bridge.frames import (flu_to_frd, quat_enu_flu_to_ned_frd, quat_ned_frd_to_enu_flu)
from uam_bridge.mav import (ATTITUDE_THRUST_TYPE_MASK, AUTOPILOTS, custom_mode_of, mavlink,
                            mode_from_set_mode, NAME_TO_MAV_AUTOPILOT, OFFBOARD_MODE,
                            open_connection, PacketReader, signing_key_bytes)
from uam_bridge.thrust_model import ThrustModel
from uam_perception.geometry import rot_to_quat

# Gaps between setpoints above this end a "stream" (PX4 wants > 2 Hz).
STREAM_GAP_S = 0.5


class AutopilotConfigError(ValueError):
    """A SimAutopilot argument is invalid; the message names it."""


@dataclass
class AutopilotCounters:
    """What the simulated autopilot received and sent."""

    setpoints: int = 0
    setpoints_ignored: int = 0
    commands: int = 0
    acks: int = 0
    heartbeats_sent: int = 0
    attitudes_sent: int = 0
    offboard_losses: int = 0


class SimAutopilot:
    """MAVLink autopilot endpoint of the simulator (see the module docstring).

    Args:
        url: pymavlink connection string, e.g. ``'udpout:127.0.0.1:14540'`` (the bridge
            listens with ``udpin:0.0.0.0:14540``) or ``'udpin:127.0.0.1:14550'``.
        flavour: ``'px4'`` or ``'ardupilot'``.
        thrust_model: the same newton <-> normalised thrust model as the bridge's.
        system_id: our system id; component id is 1 (autopilot).
        signing_key: MAVLink 2 signing key (64 hex digits or passphrase) or None.
        offboard_loss_timeout_s: setpoint silence that ends OFFBOARD (PX4) or levels
            (ArduPilot), s.
        offboard_prestream_s: stream duration PX4 requires before OFFBOARD, s.
        heartbeat_period_s: heartbeat period, s.
        attitude_rate_hz: ATTITUDE_QUATERNION rate before any request, Hz (0 = none).

    Raises:
        AutopilotConfigError: for a bad flavour, id, timeout or key; OSError when the
        connection cannot be opened.
    """

    def __init__(self, url: str = 'udpout:127.0.0.1:14540', flavour: str = 'px4',
                 thrust_model: Optional[ThrustModel] = None, system_id: int = 1,
                 signing_key: Optional[str] = None, offboard_loss_timeout_s: float = 0.5,
                 offboard_prestream_s: float = 1.0, heartbeat_period_s: float = 1.0,
                 attitude_rate_hz: float = 0.0) -> None:
        if flavour not in AUTOPILOTS:
            raise AutopilotConfigError(f'flavour = {flavour!r} must be one of px4, ardupilot')
        if not 1 <= int(system_id) <= 255:
            raise AutopilotConfigError(f'system_id = {system_id!r} must be in [1, 255]')
        for name, value in (('offboard_loss_timeout_s', offboard_loss_timeout_s),
                            ('offboard_prestream_s', offboard_prestream_s),
                            ('heartbeat_period_s', heartbeat_period_s)):
            if not (math.isfinite(value) and 0.0 < value <= 60.0):
                raise AutopilotConfigError(f'{name} = {value!r} must be in (0, 60]')
        if not (math.isfinite(attitude_rate_hz) and 0.0 <= attitude_rate_hz <= 1000.0):
            raise AutopilotConfigError(
                f'attitude_rate_hz = {attitude_rate_hz!r} must be in [0, 1000]')
        key = None
        if signing_key:
            try:
                key = signing_key_bytes(signing_key)
            except ValueError as err:
                raise AutopilotConfigError(f'signing_key: {err}') from None
        self.flavour = flavour
        self.thrust_model = thrust_model or ThrustModel(mass_kg=1.5)
        self.system_id = int(system_id)
        self.offboard_loss_timeout_s = float(offboard_loss_timeout_s)
        self.offboard_prestream_s = float(offboard_prestream_s)
        self.heartbeat_period_s = float(heartbeat_period_s)
        self._conn = open_connection(url, 115200, self.system_id, 1, key, link_id=1)
        self._reader = PacketReader(self._conn)
        self.counters = AutopilotCounters()
        self.armed = False
        self.mode = 'POSCTL' if flavour == 'px4' else 'STABILIZE'
        self._t0_s: Optional[float] = None
        self._next_heartbeat_s = -math.inf
        self._attitude_period_s = 1.0 / attitude_rate_hz if attitude_rate_hz > 0 else 0.0
        self._next_attitude_s = -math.inf
        self._sp: Optional[Tuple[float, np.ndarray]] = None
        self._last_sp_s = -math.inf
        self._stream_start_s: Optional[float] = None
        self._now_s = 0.0
        self._mode_since_s = -math.inf

    # ---------------------------------------------------------------- state
    @property
    def offboard(self) -> bool:
        """Return True in the flavour's offboard mode (OFFBOARD / GUIDED_NOGPS)."""
        return self.mode == OFFBOARD_MODE[self.flavour]

    @property
    def attitude_interval_s(self) -> float:
        """Return the ATTITUDE_QUATERNION period in force, s (0 = not streamed)."""
        return self._attitude_period_s

    @property
    def rx(self):
        """Return the receive counters, a ``uam_bridge.mav.RxCounters``."""
        return self._reader.counters

    def stream_duration_s(self, now_s: float) -> float:
        """Return for how long setpoints have arrived without a gap > 0.5 s, s."""
        if self._stream_start_s is None or now_s - self._last_sp_s > STREAM_GAP_S:
            return 0.0
        return now_s - self._stream_start_s

    def setpoint(self) -> Optional[Tuple[float, np.ndarray]]:
        """Return ``(thrust_n, q_wxyz_enu_flu)`` of the last SET_ATTITUDE_TARGET.

        None when disarmed, not in the offboard mode, or when the last setpoint is older than
        ``offboard_loss_timeout_s`` (at the time of the last ``poll``).
        """
        if not self.armed or not self.offboard or self._sp is None:
            return None
        if self._now_s - self._last_sp_s > self.offboard_loss_timeout_s:
            return None
        return self._sp[0], self._sp[1].copy()

    def actuation(self, attitude_r_enu_flu: np.ndarray) -> Tuple[float, np.ndarray]:
        """Return what the plant tracks: ``setpoint()`` or the documented fallback.

        Fallback: level at the current yaw with 0 N when disarmed, ``m g`` when armed.
        """
        sp = self.setpoint()
        if sp is not None:
            return sp
        r = np.asarray(attitude_r_enu_flu, dtype=float)
        yaw = math.atan2(r[1, 0], r[0, 0])
        q = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        return (self.thrust_model.hover_thrust_n if self.armed else 0.0), q

    def set_mode(self, mode: str, now_s: float) -> None:
        """Switch to ``mode`` (a name of the flavour's table) at ``now_s``, as a pilot would.

        Raises:
            AutopilotConfigError: for a mode the flavour does not have.
        """
        try:
            custom_mode_of(self.flavour, mode)
        except KeyError:
            raise AutopilotConfigError(f'mode = {mode!r} is not a {self.flavour} mode') from None
        self.mode = mode
        self._mode_since_s = now_s

    # ----------------------------------------------------------------- poll
    def poll(self, now_s: float, attitude_r_enu_flu: np.ndarray,
             angular_velocity_flu: np.ndarray) -> None:
        """Process all pending input, then send the heartbeat and attitude when due.

        Args:
            now_s: simulation time, s (monotonic).
            attitude_r_enu_flu: body attitude in W, 3x3 rotation (FLU -> ENU).
            angular_velocity_flu: body rates in FLU, rad/s, shape (3,).
        """
        if self._t0_s is None:
            self._t0_s = now_s
        self._now_s = now_s
        for msg in self._reader.read(self._accept):
            self._handle(msg, now_s)
        if (self.flavour == 'px4' and self.offboard and now_s - max(
                self._last_sp_s, self._mode_since_s) > self.offboard_loss_timeout_s):
            self.mode = 'AUTO.LOITER'
            self.counters.offboard_losses += 1
        if now_s >= self._next_heartbeat_s:
            self._send_heartbeat()
            self._next_heartbeat_s = now_s + self.heartbeat_period_s
        if self._attitude_period_s > 0.0 and now_s >= self._next_attitude_s:
            self._send_attitude(now_s, attitude_r_enu_flu, angular_velocity_flu)
            # Keep the schedule on a grid; do not burst after a late poll.
            self._next_attitude_s = max(self._next_attitude_s + self._attitude_period_s,
                                        now_s - self._attitude_period_s / 2)

    def close(self) -> None:
        """Close the connection."""
        try:
            self._conn.close()
        except OSError:
            pass

    # ------------------------------------------------------------ internals
    def _boot_ms(self, now_s: float) -> int:
        return int(max(0.0, now_s - (self._t0_s or now_s)) * 1000.0) & 0xFFFFFFFF

    def _accept(self, msg) -> bool:
        target = getattr(msg, 'target_system', None)
        return target is None or target in (0, self.system_id)

    def _handle(self, msg, now_s: float) -> None:
        kind = msg.get_type()
        if kind == 'SET_ATTITUDE_TARGET':
            self._on_setpoint(msg, now_s)
        elif kind == 'COMMAND_LONG':
            self._on_command(msg, now_s)

    def _on_setpoint(self, msg, now_s: float) -> None:
        q = np.array(msg.q, dtype=float)
        if (msg.type_mask & ATTITUDE_THRUST_TYPE_MASK) != ATTITUDE_THRUST_TYPE_MASK \
                or (msg.type_mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) \
                or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 0.5 \
                or not math.isfinite(msg.thrust):
            self.counters.setpoints_ignored += 1
            return
        self.counters.setpoints += 1
        thrust_n = self.thrust_model.to_newton(msg.thrust)
        self._sp = (thrust_n, quat_ned_frd_to_enu_flu(q))
        if self._stream_start_s is None or now_s - self._last_sp_s > STREAM_GAP_S:
            self._stream_start_s = now_s
        self._last_sp_s = now_s

    def _on_command(self, msg, now_s: float) -> None:
        self.counters.commands += 1
        cmd = msg.command
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 > 0.5
            result = mavlink.MAV_RESULT_ACCEPTED
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            mode = mode_from_set_mode(self.flavour, msg.param2, msg.param3)
            if mode is None:
                result = mavlink.MAV_RESULT_DENIED
            elif (mode == OFFBOARD_MODE['px4'] and self.flavour == 'px4'
                  and self.stream_duration_s(now_s) < self.offboard_prestream_s):
                result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            else:
                self.set_mode(mode, now_s)
                result = mavlink.MAV_RESULT_ACCEPTED
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            if int(msg.param1) == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
                interval_us = msg.param2
                if interval_us < 0:
                    self._attitude_period_s = 0.0
                elif interval_us == 0:
                    self._attitude_period_s = 0.01
                else:
                    self._attitude_period_s = interval_us * 1e-6
                self._next_attitude_s = now_s
                result = mavlink.MAV_RESULT_ACCEPTED
            else:
                result = mavlink.MAV_RESULT_DENIED
        self._conn.mav.command_ack_send(cmd, result, 0, 0, msg.get_srcSystem(),
                                        msg.get_srcComponent())
        self.counters.acks += 1

    def _send_heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        self._conn.mav.heartbeat_send(
            mavlink.MAV_TYPE_QUADROTOR, NAME_TO_MAV_AUTOPILOT[self.flavour], base,
            custom_mode_of(self.flavour, self.mode),
            mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY)
        self.counters.heartbeats_sent += 1

    def _send_attitude(self, now_s: float, r_enu_flu: np.ndarray, omega_flu: np.ndarray) -> None:
        q_ned = quat_enu_flu_to_ned_frd(rot_to_quat(np.asarray(r_enu_flu, dtype=float)))
        w_frd = flu_to_frd(omega_flu)
        self._conn.mav.attitude_quaternion_send(
            self._boot_ms(now_s), *[float(c) for c in q_ned], *[float(c) for c in w_frd])
        self.counters.attitudes_sent += 1
