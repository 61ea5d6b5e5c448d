"""A PX4 uXRCE-DDS stand-in: PX4's ROS 2 interface in front of ``SimAutopilot`` (pure).

The one simulated autopilot (``uam_sim.world.autopilot.SimAutopilot``, opened without
MAVLink) keeps its plant fallback, attitude estimate, holds and offboard-loss logic; this
front-end speaks for it as PX4's uxrce_dds_client does (the ROS glue, px4_msgs and PX4's QoS,
is ``uam_sim.world.ros.px4_standin``):

- in: ``OffboardControlMode`` with ``attitude`` true is the offboard heartbeat (others are
  ignored and counted); PX4 leaves OFFBOARD for AUTO.LOITER when it is older than
  ``COM_OF_LOSS_T`` (``offboard_loss_timeout_s``, 1 s as PX4's default) and refuses OFFBOARD
  until it has run ``offboard_prestream_s``; ``VehicleAttitudeSetpoint`` (``q_d`` FRD -> NED,
  ``-thrust_body[2]`` the normalised thrust) is the target; ``VehicleCommand`` 400 / 176 for
  ``system_id`` (or 0) with ``from_external`` true is executed and answered with a
  ``VehicleCommandAck`` addressed to its source system and component; a command for another
  system is dropped silently (counted here only);
- out: ``VehicleStatus`` (``system_id``, ``arming_state`` 2 / 1, ``nav_state`` of the mode:
  14 OFFBOARD, 4 AUTO.LOITER, 2 POSCTL) every ``status_period_s`` and on a change;
  ``VehicleAttitude`` (``q`` NED/FRD, ``timestamp_sample`` in PX4 boot microseconds) and
  ``VehicleOdometry`` (with the FRD body rates) at ``attitude_rate_hz``; while armed and not in
  offboard, ``VehicleThrustSetpoint`` with the thrust its hold flies;
- ``stall`` (``uam_sim.world.link_stall.LinkStall``): while the agent's link is stalled
  nothing is sent and whatever arrives is dropped (no heartbeat, no setpoint, no command
  executed or answered); the autopilot flies on by itself (``COM_OF_LOSS_T``).
"""

from dataclasses import dataclass
import math
from typing import Callable, Optional, Tuple

import numpy as np

from uam_common.fcu.frames import flu_to_frd, quat_enu_flu_to_ned_frd
from uam_common.fcu.px4 import (MODE_NAV_STATES, VEHICLE_CMD_COMPONENT_ARM_DISARM,
                                VEHICLE_CMD_DO_SET_MODE)
from uam_common.geometry import rot_to_quat
from uam_sim.world.autopilot import SimAutopilot
from uam_sim.world.link_stall import LinkStall

ARMING_STATE_DISARMED = 1
ARMING_STATE_ARMED = 2


@dataclass(frozen=True)
class StatusOut:
    """The fields of one ``VehicleStatus``."""

    timestamp_us: int
    system_id: int
    arming_state: int
    nav_state: int


@dataclass(frozen=True)
class AttitudeOut:
    """The fields of one ``VehicleAttitude`` / ``VehicleOdometry``."""

    timestamp_us: int
    timestamp_sample_us: int
    q: Tuple[float, float, float, float]
    angular_velocity: Tuple[float, float, float]


@dataclass(frozen=True)
class AckOut:
    """The fields of one ``VehicleCommandAck``."""

    timestamp_us: int
    command: int
    result: int
    target_system: int
    target_component: int


@dataclass
class Px4FrontEndCounters:
    """What the stand-in received and sent."""

    heartbeats: int = 0
    heartbeats_ignored: int = 0
    setpoints: int = 0
    setpoints_ignored: int = 0
    commands: int = 0
    commands_foreign: int = 0
    commands_ignored: int = 0
    acks: int = 0
    statuses: int = 0
    attitudes: int = 0


class Px4FrontEnd:
    """PX4's uXRCE-DDS interface for one ``SimAutopilot`` (module docstring).

    Args:
        autopilot: the simulated autopilot, PX4 flavour, opened without MAVLink.
        send_status, send_attitude, send_ack, send_thrust: where the ``/fmu/out`` messages go
            (``send_thrust`` takes ``(timestamp_us, u)``).
        attitude_rate_hz: VehicleAttitude / VehicleOdometry rate, Hz.
        status_period_s: VehicleStatus period, s.
    """

    def __init__(self, autopilot: SimAutopilot, send_status: Callable[[StatusOut], None],
                 send_attitude: Callable[[AttitudeOut], None],
                 send_ack: Callable[[AckOut], None],
                 send_thrust: Callable[[int, float], None],
                 attitude_rate_hz: float = 100.0, status_period_s: float = 0.2) -> None:
        if autopilot.flavour != 'px4':
            raise ValueError('the PX4 front-end needs a px4-flavoured SimAutopilot')
        if not (math.isfinite(attitude_rate_hz) and 1.0 <= attitude_rate_hz <= 1000.0):
            raise ValueError(f'attitude_rate_hz = {attitude_rate_hz!r} must be in [1, 1000]')
        self.ap = autopilot
        self.counters = Px4FrontEndCounters()
        self.stall = LinkStall()
        self._send_status = send_status
        self._send_attitude = send_attitude
        self._send_ack = send_ack
        self._send_thrust = send_thrust
        self._attitude_period_s = 1.0 / attitude_rate_hz
        self._status_period_s = float(status_period_s)
        self._next_attitude_s = -math.inf
        self._last_attitude_s = -math.inf
        self._next_status_s = -math.inf
        self._t0_s: Optional[float] = None
        self._now_s = 0.0
        self._last_status: Optional[Tuple[bool, int]] = None

    def boot_us(self, now_s: float) -> int:
        """Return PX4's time since boot at ``now_s``, us (it booted 1 s before the first poll)."""
        if self._t0_s is None:
            self._t0_s = now_s - 1.0
        return int((now_s - self._t0_s) * 1e6)

    def nav_state(self) -> int:
        """Return the ``nav_state`` of the autopilot's mode."""
        return MODE_NAV_STATES[self.ap.mode]

    # ------------------------------------------------------------- /fmu/in
    def on_offboard_mode(self, msg) -> None:
        """Take an ``OffboardControlMode``: the heartbeat when it asks for attitude control."""
        if self.stall.drop_in(self._now_s):
            return
        if bool(msg.attitude) and not (msg.position or msg.velocity or msg.acceleration
                                       or msg.body_rate or msg.thrust_and_torque
                                       or msg.direct_actuator):
            self.counters.heartbeats += 1
            self.ap.offboard_signal(self._now_s)
        else:
            self.counters.heartbeats_ignored += 1

    def on_attitude_setpoint(self, msg) -> None:
        """Take a ``VehicleAttitudeSetpoint``: the attitude and thrust flown in offboard."""
        if self.stall.drop_in(self._now_s):
            return
        q = np.asarray(msg.q_d, dtype=float)
        t = np.asarray(msg.thrust_body, dtype=float)
        finite = q.shape == (4,) and t.shape == (3,) and bool(
            np.all(np.isfinite(q)) and np.all(np.isfinite(t)))
        if not finite or np.linalg.norm(q) < 0.5:
            self.counters.setpoints_ignored += 1
            return
        self.counters.setpoints += 1
        self.ap.take_target(float(min(1.0, max(0.0, -t[2]))), q)

    def on_command(self, msg) -> None:
        """Execute a ``VehicleCommand`` for us and answer it; drop one for another system."""
        if self.stall.drop_in(self._now_s):
            return
        if int(msg.target_system) not in (0, self.ap.system_id):
            self.counters.commands_foreign += 1     # PX4 drops it silently
            return
        if not msg.from_external:
            self.counters.commands_ignored += 1
            return
        self.counters.commands += 1
        cmd = int(msg.command)
        if cmd in (VEHICLE_CMD_COMPONENT_ARM_DISARM, VEHICLE_CMD_DO_SET_MODE):
            result = self.ap.command(cmd, float(msg.param1), float(msg.param2),
                                     float(msg.param3), self._now_s)
        else:
            result = 3   # UNSUPPORTED
        self.counters.acks += 1
        self._send_ack(AckOut(self.boot_us(self._now_s), cmd, int(result),
                              int(msg.source_system), int(msg.source_component)))
        self._publish_status(self._now_s)

    # ------------------------------------------------------------ /fmu/out
    def poll(self, now_s: float, attitude_r_enu_flu: np.ndarray,
             angular_velocity_flu: np.ndarray) -> None:
        """Send what is due at ``now_s`` (call after ``SimAutopilot.poll``)."""
        self._now_s = now_s
        if self.stall.hold_out(now_s):
            return
        status = (self.ap.armed, self.nav_state())
        if now_s >= self._next_status_s or status != self._last_status:
            self._publish_status(now_s)
        if now_s >= self._next_attitude_s and now_s > self._last_attitude_s:
            self._last_attitude_s = now_s        # one sample per instant, as PX4
            stamp = self.boot_us(now_s)
            q = quat_enu_flu_to_ned_frd(rot_to_quat(np.asarray(attitude_r_enu_flu,
                                                               dtype=float)))
            w = flu_to_frd(angular_velocity_flu)
            self._send_attitude(AttitudeOut(stamp, stamp, tuple(float(c) for c in q),
                                            tuple(float(c) for c in w)))
            self.counters.attitudes += 1
            u = None if self.ap.offboard else self.ap.own_thrust_u()
            if self.ap.armed and u is not None:
                self._send_thrust(stamp, float(u))
            self._next_attitude_s = max(self._next_attitude_s + self._attitude_period_s,
                                        now_s - self._attitude_period_s / 2)

    def _publish_status(self, now_s: float) -> None:
        self._last_status = (self.ap.armed, self.nav_state())
        self._next_status_s = now_s + self._status_period_s
        self._send_status(StatusOut(self.boot_us(now_s), self.ap.system_id,
                                    ARMING_STATE_ARMED if self.ap.armed
                                    else ARMING_STATE_DISARMED, self.nav_state()))
        self.counters.statuses += 1
