"""A MAVROS stand-in: what MAVROS on a PX4 vehicle offers, in front of ``SimAutopilot`` (pure).

The one simulated autopilot (``uam_sim.world.autopilot.SimAutopilot``, PX4 flavour, opened
without MAVLink) keeps its plant fallback, estimate, holds and offboard-loss logic; this
front-end speaks for it as MAVROS does (the ROS glue, mavros_msgs and MAVROS' QoS, is
``uam_sim.world.ros.mavros_standin``):

- ``state``: ``connected`` true, ``armed``, ``mode`` (PX4 names), latched, sent on a change and
  every ``state_period_s``;
- ``imu/data``: FLU in ENU with FLU rates, stamped with the sim's ROS time, at
  ``imu_rate_hz``; while armed and not in offboard, ``setpoint_raw/target_attitude`` with
  the thrust its own hold flies (MAVROS' ATTITUDE_TARGET echo);
- ``setpoint_raw/attitude``: ``type_mask`` with the three rate bits and neither the attitude
  nor the thrust ignored; the ENU/FLU orientation becomes the NED/FRD target and ``thrust`` the
  normalised thrust (counted as PX4 counts the stream; others ignored and counted);
- ``cmd/arming`` (arming through the autopilot: its MAV_RESULT in ``result``) and
  ``set_mode`` (``custom_mode`` a PX4 mode name: ``mode_sent`` false for an unknown name and,
  for OFFBOARD, until setpoints have streamed ``offboard_prestream_s``);
- ``stall`` (``uam_sim.world.link_stall.LinkStall``): while MAVROS' serial link is stalled
  nothing is published (no ``state``: MAVROS publishes it on the autopilot's heartbeats),
  setpoints are dropped, and a service call executes nothing: ``cmd/arming`` answers
  ``success`` false (MAVROS: no COMMAND_ACK), ``set_mode`` ``mode_sent`` false. (A ROS
  service cannot leave a request unanswered here: rclpy's executors raise on a callback
  that returns no response.) The autopilot flies on by itself (``COM_OF_LOSS_T``).
"""

from dataclasses import dataclass
import math
from typing import Callable, Optional, Tuple

import numpy as np

from uam_common.fcu.frames import quat_enu_flu_to_ned_frd
from uam_common.fcu.px4 import (PX4_MODES, set_mode_params, VEHICLE_CMD_COMPONENT_ARM_DISARM,
                                VEHICLE_CMD_DO_SET_MODE)
from uam_common.geometry import rot_to_quat
from uam_sim.world.autopilot import SimAutopilot
from uam_sim.world.link_stall import LinkStall

MAV_RESULT_FAILED = 4
RATES_IGNORED = 7
IGNORE_THRUST = 64
IGNORE_ATTITUDE = 128


@dataclass(frozen=True)
class StateOut:
    """The fields of one ``mavros_msgs/State``."""

    connected: bool
    armed: bool
    mode: str


@dataclass(frozen=True)
class ImuOut:
    """One ``imu/data``: stamp (s), orientation (w, x, y, z) FLU in ENU, FLU rates."""

    stamp_s: float
    orientation: Tuple[float, float, float, float]
    angular_velocity: Tuple[float, float, float]


@dataclass
class MavrosFrontEndCounters:
    """What the stand-in received and sent."""

    setpoints: int = 0
    setpoints_ignored: int = 0
    arming_calls: int = 0
    set_mode_calls: int = 0
    set_mode_refused: int = 0
    states: int = 0
    imus: int = 0


class MavrosFrontEnd:
    """MAVROS' topics and services for one ``SimAutopilot`` (module docstring).

    Args:
        autopilot: the simulated autopilot, PX4 flavour, opened without MAVLink.
        send_state, send_imu: where ``state`` and ``imu/data`` go.
        send_target: where ``setpoint_raw/target_attitude``'s thrust goes (``(stamp_s, u)``).
        imu_rate_hz: ``imu/data`` rate, Hz.
        state_period_s: ``state`` period, s.
    """

    def __init__(self, autopilot: SimAutopilot, send_state: Callable[[StateOut], None],
                 send_imu: Callable[[ImuOut], None],
                 send_target: Callable[[float, float], None], imu_rate_hz: float = 100.0,
                 state_period_s: float = 1.0) -> None:
        if autopilot.flavour != 'px4':
            raise ValueError('the MAVROS front-end needs a px4-flavoured SimAutopilot')
        if not (math.isfinite(imu_rate_hz) and 1.0 <= imu_rate_hz <= 1000.0):
            raise ValueError(f'imu_rate_hz = {imu_rate_hz!r} must be in [1, 1000]')
        self.ap = autopilot
        self.counters = MavrosFrontEndCounters()
        self.stall = LinkStall()
        self._send_state = send_state
        self._send_imu = send_imu
        self._send_target = send_target
        self._imu_period_s = 1.0 / imu_rate_hz
        self._state_period_s = float(state_period_s)
        self._next_imu_s = -math.inf
        self._last_imu_s = -math.inf
        self._next_state_s = -math.inf
        self._last_state: Optional[StateOut] = None
        self._now_s = 0.0

    def state(self) -> StateOut:
        """Return the state MAVROS shows now."""
        return StateOut(True, bool(self.ap.armed), self.ap.mode)

    # ----------------------------------------------------------- bridge side
    def on_attitude(self, type_mask: int, q_enu_flu, thrust: float) -> bool:
        """Take a ``setpoint_raw/attitude``; return False when it was ignored."""
        if self.stall.drop_in(self._now_s):
            return False
        q = np.asarray(q_enu_flu, dtype=float)
        if (int(type_mask) & RATES_IGNORED) != RATES_IGNORED \
                or int(type_mask) & (IGNORE_THRUST | IGNORE_ATTITUDE) \
                or q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 0.5 \
                or not math.isfinite(thrust):
            self.counters.setpoints_ignored += 1
            return False
        self.counters.setpoints += 1
        self.ap.take_target(float(min(1.0, max(0.0, thrust))), quat_enu_flu_to_ned_frd(q))
        self.ap.offboard_signal(self._now_s)
        return True

    def on_arming(self, value: bool) -> Tuple[bool, int]:
        """Serve ``cmd/arming``: ``(success, MAV_RESULT)`` from the autopilot."""
        self.counters.arming_calls += 1
        if self.stall.drop_in(self._now_s):
            return False, MAV_RESULT_FAILED
        result = self.ap.command(VEHICLE_CMD_COMPONENT_ARM_DISARM, 1.0 if value else 0.0,
                                 0.0, 0.0, self._now_s)
        self._publish_state(self._now_s)
        return result == 0, int(result)

    def on_set_mode(self, custom_mode: str) -> bool:
        """Serve ``set_mode``: ``mode_sent`` (False: unknown mode, or OFFBOARD too early)."""
        self.counters.set_mode_calls += 1
        if self.stall.drop_in(self._now_s):
            return False
        if custom_mode not in PX4_MODES:
            self.counters.set_mode_refused += 1
            return False
        p1, p2, p3 = set_mode_params(custom_mode)
        result = self.ap.command(VEHICLE_CMD_DO_SET_MODE, p1, p2, p3, self._now_s)
        if result != 0:
            self.counters.set_mode_refused += 1
        self._publish_state(self._now_s)
        return result == 0

    # ------------------------------------------------------------------ out
    def poll(self, now_s: float, attitude_r_enu_flu: np.ndarray,
             angular_velocity_flu: np.ndarray) -> None:
        """Send what is due at ``now_s`` (call after ``SimAutopilot.poll``)."""
        self._now_s = now_s
        if self.stall.hold_out(now_s):
            return
        if now_s >= self._next_state_s or self.state() != self._last_state:
            self._publish_state(now_s)
        if now_s >= self._next_imu_s and now_s > self._last_imu_s:   # one sample per instant
            self._last_imu_s = now_s
            q = rot_to_quat(np.asarray(attitude_r_enu_flu, dtype=float))
            w = np.asarray(angular_velocity_flu, dtype=float)
            self._send_imu(ImuOut(now_s, tuple(float(c) for c in q),
                                  tuple(float(c) for c in w)))
            self.counters.imus += 1
            u = None if self.ap.offboard else self.ap.own_thrust_u()
            if self.ap.armed and u is not None:
                self._send_target(now_s, float(u))
            self._next_imu_s = max(self._next_imu_s + self._imu_period_s,
                                   now_s - self._imu_period_s / 2)

    def _publish_state(self, now_s: float) -> None:
        self._last_state = self.state()
        self._next_state_s = now_s + self._state_period_s
        self._send_state(self._last_state)
        self.counters.states += 1
