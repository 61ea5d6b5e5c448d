"""A simulated autopilot that speaks MAVLink 2 like PX4 or ArduCopter (pymavlink, no rclpy).

``SimAutopilot`` stands in for the flight controller so the bridge is exercised with real
bytes (DESIGN §11). It only speaks MAVLink; the caller owns the plant and, each step:

    ap.poll(now_s, R_enu_flu, omega_flu, position_w=p_w, velocity_w=v_w)  # input, estimate
    thrust_n, q_enu_flu = ap.actuation(R_enu_flu, p_w, v_w)  # what the attitude loop tracks

``p_w``/``v_w`` are the plant's TRUE position and velocity in W (ENU); the autopilot turns
them into its own noisy, drifting estimate (``uam_sim.world.hold.HoldEstimator``) and flies its
hold modes on that, never on the truth.

Behaviour:
- HEARTBEAT every ``heartbeat_period_s`` (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4 or
  ARDUPILOTMEGA, the flavour's custom mode, the armed flag).
- COMMAND_LONG answered with COMMAND_ACK: MAV_CMD_COMPONENT_ARM_DISARM,
  MAV_CMD_DO_SET_MODE (modes of ``uam_bridge.mav``), MAV_CMD_SET_MESSAGE_INTERVAL (only
  ATTITUDE_QUATERNION); other commands get MAV_RESULT_UNSUPPORTED. Like PX4, OFFBOARD is
  refused (TEMPORARILY_REJECTED) unless setpoints have streamed above 2 Hz for
  ``offboard_prestream_s``. Commands for another system id are ignored.
- SET_ATTITUDE_TARGET with the attitude + thrust type mask: the NED/FRD quaternion becomes
  the ENU/FLU attitude target and the normalised thrust becomes newtons through the
  vehicle's thrust curve (``thrust_curve``; by default the bridge's ``ThrustModel``).
- ATTITUDE_QUATERNION (NED/FRD) at the requested interval (none until requested, unless
  ``attitude_rate_hz`` is given), each followed, while armed in a hold mode, by
  ATTITUDE_TARGET with the normalised thrust its hold commands.
- Offboard loss: PX4 flavour leaves OFFBOARD for AUTO.LOITER when no setpoint arrived for
  ``offboard_loss_timeout_s`` (COM_OF_LOSS_T); the ArduPilot flavour stays in GUIDED_NOGPS
  and levels at hover thrust (its GUID_TIMEOUT behaviour).
- Parameters (``PARAMS``): that time is its one parameter, PX4 ``COM_OF_LOSS_T`` /
  ArduPilot ``GUID_TIMEOUT`` (REAL32, s). PARAM_REQUEST_READ by name (``param_index`` -1)
  or index and PARAM_REQUEST_LIST are answered with PARAM_VALUE (``param_count`` 1,
  ``param_index`` 0); PARAM_SET of it (finite, in the setting's range) sets
  ``offboard_loss_timeout_s`` and answers PARAM_VALUE. A name it does not have gets no
  answer, as on PX4 and ArduPilot.

Start mode: PX4 POSCTL, ArduCopter LOITER: a position hold, so an armed vehicle that
nobody commands holds where it was (it used to be ArduCopter STABILIZE, which levels open
loop and drifted with the wind). Plant fallback (``actuation``): disarmed -> 0 N, level at
the current yaw; offboard with a fresh setpoint -> that setpoint. Armed otherwise, the
mode decides (``HOLD_KIND``), flown by
``uam_sim.world.hold.PositionHold`` on the estimate, which captures the ESTIMATED position (and
the yaw) when the hold engages (on entering the mode, on arming in it, or on the first
truth given in it):
- position hold: PX4 POSCTL and AUTO.LOITER, ArduCopter LOITER, POSHOLD and GUIDED hold the
  captured position (~1 rad/s horizontal, ~1.5 rad/s vertical, integral on both) - so the
  vehicle stays within the estimate's error (a few cm of noise plus a drift of ~1.5
  cm/sqrt(s)) of where it was handed over, and wanders with that drift, as a real one does;
- altitude hold: PX4 ALTCTL, ArduCopter ALT_HOLD hold the captured altitude, level (no
  horizontal loop: a disturbance pushes the vehicle away);
- land: PX4 AUTO.LAND, ArduCopter LAND descend at ``land_speed_mps`` (0.5 m/s) holding the
  captured horizontal position; when ``poll`` is told ``on_ground`` for ``LAND_DETECT_S``
  (the plant's ground contact) the autopilot disarms; never told, it just keeps descending;
- anything else (MANUAL, STABILIZED, STABILIZE; PX4 OFFBOARD before its loss timeout;
  ArduPilot GUIDED_NOGPS after GUID_TIMEOUT) levels at hover thrust ``m g`` at the current
  yaw, with no position feedback.
A caller that never passes the truth (``position_w``/``velocity_w`` None) gets that level
hover in every mode: without a position the hold has nothing to hold.
"""

from dataclasses import dataclass
import math
from typing import Callable, Optional, Tuple

import numpy as np

from uam_bridge.mav import (ATTITUDE_THRUST_TYPE_MASK, AUTOPILOTS, custom_mode_of, mavlink,
                            mode_from_set_mode, NAME_TO_MAV_AUTOPILOT, OFFBOARD_MODE,
                            open_connection, PacketReader, signing_key_bytes)
from uam_common.errors import ConfigError
from uam_common.fcu.frames import flu_to_frd, quat_enu_flu_to_ned_frd, quat_ned_frd_to_enu_flu
from uam_common.geometry import GRAVITY_MPS2, rot_to_quat, yaw_of
from uam_common.settings import default_of, setting, spec_of, validate
from uam_common.thrust_model import ThrustModel
from uam_common.vehicle import VehicleSettings
from uam_sim.world.hold import EstimateConfig, HoldConfig, HoldEstimator, PositionHold

# Gaps between setpoints above this end a "stream" (PX4 wants > 2 Hz).
STREAM_GAP_S = 0.5
# Its parameters, per flavour, in index order: all hold ``offboard_loss_timeout_s`` (s).
PARAMS = {'px4': ('COM_OF_LOSS_T',), 'ardupilot': ('GUID_TIMEOUT',)}
# Ground contact for this long in a landing mode is a touchdown: disarm (PX4 LNDMC_TRIG_TIME).
LAND_DETECT_S = 1.0
# The hold each mode flies when no offboard setpoint drives the vehicle (see the module doc).
HOLD_KIND = {
    ('px4', 'POSCTL'): 'position',
    ('px4', 'AUTO.LOITER'): 'position',
    ('px4', 'ALTCTL'): 'altitude',
    ('px4', 'AUTO.LAND'): 'land',
    ('ardupilot', 'LOITER'): 'position',
    ('ardupilot', 'POSHOLD'): 'position',
    ('ardupilot', 'GUIDED'): 'position',
    ('ardupilot', 'ALT_HOLD'): 'altitude',
    ('ardupilot', 'LAND'): 'land',
}


class AutopilotConfigError(ConfigError):
    """A SimAutopilot argument is invalid; the message names it."""


@dataclass(frozen=True)
class AutopilotSettings:
    """The scalar settings of a :class:`SimAutopilot` (its arguments of the same names)."""

    flavour: str = setting('px4', choices=AUTOPILOTS, doc='px4 | ardupilot')
    system_id: int = setting(1, lo=1, hi=255, doc='our MAVLink system id')
    offboard_loss_timeout_s: float = setting(
        0.5, lo=1e-6, hi=60.0, unit='s',
        doc='setpoint silence that ends OFFBOARD (PX4) or levels (ArduPilot)')
    offboard_prestream_s: float = setting(1.0, lo=1e-6, hi=60.0, unit='s',
                                          doc='stream duration PX4 requires before OFFBOARD')
    heartbeat_period_s: float = setting(1.0, lo=1e-6, hi=60.0, unit='s',
                                        doc='period of our HEARTBEAT')
    attitude_rate_hz: float = setting(0.0, lo=0.0, hi=1000.0, unit='Hz',
                                      doc='ATTITUDE_QUATERNION rate before any request (0 = none)')
    seed: int = setting(0, lo=0, hi=2 ** 63 - 1, doc="seed of the estimate's errors")

    def __post_init__(self) -> None:
        validate(self, AutopilotConfigError)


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
    holds_engaged: int = 0
    landings: int = 0
    params_sent: int = 0


class SimAutopilot:
    """MAVLink autopilot endpoint of the simulator (see the module docstring).

    The autopilot logic (modes, arming, the offboard stream and its loss, the holds) is
    reached without MAVLink too, by the other front-ends (``uam_sim.world.px4_frontend``,
    ``uam_sim.world.mavros_frontend``): ``url`` None opens no connection, and
    :meth:`offboard_signal`, :meth:`take_target`, :meth:`command` and :meth:`own_thrust_u`
    are what the MAVLink wire maps onto.

    Args:
        url: pymavlink connection string, e.g. ``'udpout:127.0.0.1:14540'`` (the bridge
            listens with ``udpin:0.0.0.0:14540``) or ``'udpin:127.0.0.1:14550'``; None: no
            MAVLink (another front-end speaks for it).
        flavour: ``'px4'`` or ``'ardupilot'``.
        thrust_model: the same newton <-> normalised thrust model as the bridge's.
        system_id: our system id; component id is 1 (autopilot).
        signing_key: MAVLink 2 signing key (64 hex digits or passphrase) or None.
        offboard_loss_timeout_s: setpoint silence that ends OFFBOARD (PX4) or levels
            (ArduPilot), s.
        offboard_prestream_s: stream duration PX4 requires before OFFBOARD, s.
        heartbeat_period_s: heartbeat period, s.
        attitude_rate_hz: ATTITUDE_QUATERNION rate before any request, Hz (0 = none).
        hold: gains and limits of the hold modes (``uam_sim.world.hold.HoldConfig``).
        estimate: noise and drift of the autopilot's own position/velocity estimate
            (``uam_sim.world.hold.EstimateConfig``).
        seed: seed of the estimate's errors.
        thrust_curve: the vehicle's real thrust, N, for a normalised command (default: the
            ``thrust_model``'s; the sim gives ``uam_sim.world.realism.Airframe``'s).
        mass_kg: the mass its hold modes fly with, kg (default the model's). The sim
            gives the plant's: a real autopilot's hover-thrust estimator has converged on
            the vehicle it flies.
        thrust_to_normalized: the inverse of ``thrust_curve`` (N -> u), for the thrust its
            ATTITUDE_TARGET reports while a hold mode flies.

    Attributes:
        mode: the current mode name (``uam_bridge.mav`` tables); ``armed``.
        estimator: the ``HoldEstimator``; ``estimate_position_w``/``estimate_velocity_w``
            its last estimate (None before the first truth).
        hold: the ``PositionHold``; ``hold_kind`` and ``hold_setpoint_w`` (None when no
            hold is engaged).

    Raises:
        AutopilotConfigError: for a bad flavour, id, timeout or key; HoldConfigError for a
        bad hold; OSError when the connection cannot be opened.
    """

    def __init__(self, url: Optional[str] = 'udpout:127.0.0.1:14540', flavour: str = 'px4',
                 thrust_model: Optional[ThrustModel] = None, system_id: int = 1,
                 signing_key: Optional[str] = None, offboard_loss_timeout_s: float = 0.5,
                 offboard_prestream_s: float = 1.0, heartbeat_period_s: float = 1.0,
                 attitude_rate_hz: float = 0.0, hold: Optional[HoldConfig] = None,
                 estimate: Optional[EstimateConfig] = None, seed: int = 0,
                 thrust_curve: Optional[Callable[[float], float]] = None,
                 mass_kg: Optional[float] = None,
                 thrust_to_normalized: Optional[Callable[[float], float]] = None) -> None:
        AutopilotSettings(flavour=flavour, system_id=system_id,
                          offboard_loss_timeout_s=offboard_loss_timeout_s,
                          offboard_prestream_s=offboard_prestream_s,
                          heartbeat_period_s=heartbeat_period_s,
                          attitude_rate_hz=attitude_rate_hz, seed=seed)
        key = None
        if signing_key:
            try:
                key = signing_key_bytes(signing_key)
            except ValueError as err:
                raise AutopilotConfigError(f'signing_key: {err}') from None
        self.flavour = flavour
        self.thrust_model = thrust_model or ThrustModel(
            mass_kg=default_of(VehicleSettings, 'mass_kg'))
        self._thrust_curve = thrust_curve or self.thrust_model.to_newton
        self._thrust_to_u = thrust_to_normalized or (
            lambda f: self.thrust_model.to_normalized(f)[0])
        self._own_thrust_n: Optional[float] = None     # what its hold last commanded, N
        hold_mass_kg = self.thrust_model.mass_kg if mass_kg is None else float(mass_kg)
        self.hover_thrust_n = hold_mass_kg * GRAVITY_MPS2
        self.system_id = int(system_id)
        self.offboard_loss_timeout_s = float(offboard_loss_timeout_s)
        self.offboard_prestream_s = float(offboard_prestream_s)
        self.heartbeat_period_s = float(heartbeat_period_s)
        self.estimator = HoldEstimator(estimate, seed)
        self.hold = PositionHold(hold, hold_mass_kg, self.thrust_model.max_thrust_n)
        self._conn = None if url is None else open_connection(url, 115200, self.system_id, 1,
                                                              key, link_id=1)
        self._reader = None if self._conn is None else PacketReader(self._conn)
        self.counters = AutopilotCounters()
        self.armed = False
        # Armed, it flies a position hold (the pilot's hover at the start pose, handed over
        # in the hold mode), never an open-loop level hover: PX4 POSCTL, ArduCopter LOITER.
        self.mode = 'POSCTL' if flavour == 'px4' else 'LOITER'
        self._t0_s: Optional[float] = None
        self._next_heartbeat_s = -math.inf
        self._attitude_period_s = 1.0 / attitude_rate_hz if attitude_rate_hz > 0 else 0.0
        self._next_attitude_s = -math.inf
        self._sp: Optional[Tuple[float, np.ndarray]] = None
        self._last_sp_s = -math.inf
        self._stream_start_s: Optional[float] = None
        self._now_s = 0.0
        self._mode_since_s = -math.inf
        self._hold_mode: Optional[str] = None     # the mode the engaged hold belongs to
        self._hold_t_s = 0.0
        self._ground_since_s: Optional[float] = None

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

    @property
    def estimate_position_w(self) -> Optional[np.ndarray]:
        """Return the autopilot's position estimate in W, m (None before any truth)."""
        p = self.estimator.position_w
        return None if p is None else p.copy()

    @property
    def estimate_velocity_w(self) -> Optional[np.ndarray]:
        """Return the autopilot's velocity estimate in W, m/s (None before any truth)."""
        v = self.estimator.velocity_w
        return None if v is None else v.copy()

    @property
    def hold_kind(self) -> Optional[str]:
        """Return the engaged hold (``'position'``, ``'altitude'``, ``'land'``) or None."""
        return self.hold.kind

    @property
    def hold_setpoint_w(self) -> Optional[np.ndarray]:
        """Return the engaged hold's set-point in W, m (estimate frame), or None."""
        sp = self.hold.setpoint_w
        return None if sp is None else sp.copy()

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

    def actuation(self, attitude_r_enu_flu: np.ndarray,
                  position_w: Optional[np.ndarray] = None,
                  velocity_w: Optional[np.ndarray] = None) -> Tuple[float, np.ndarray]:
        """Return what the plant tracks: ``setpoint()`` or the mode's fallback (module doc).

        Args:
            attitude_r_enu_flu: body attitude in W, 3x3 rotation (FLU -> ENU).
            position_w: the plant's true position in W, m, shape (3,), or None.
            velocity_w: the plant's true velocity in W, m/s, shape (3,), or None.

        Returns:
            ``(thrust_n, q_wxyz_enu_flu)``. The hold loop's integrals advance by the time
            since the last call (the time of the last ``poll``).
        """
        sp = self.setpoint()
        if sp is not None:
            return sp
        if position_w is not None and velocity_w is not None:
            self.estimator.update(self._now_s, position_w, velocity_w)
        self._sync_hold(attitude_r_enu_flu)
        dt_s = max(0.0, self._now_s - self._hold_t_s)
        self._hold_t_s = self._now_s
        if self.hold.kind is not None:
            thrust_n, q = self.hold.command(dt_s, self.estimator.position_w,
                                            self.estimator.velocity_w)
            self._own_thrust_n = thrust_n
            return thrust_n, q
        yaw = yaw_of(attitude_r_enu_flu)
        q = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        return (self.hover_thrust_n if self.armed else 0.0), q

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
             angular_velocity_flu: np.ndarray, position_w: Optional[np.ndarray] = None,
             velocity_w: Optional[np.ndarray] = None,
             on_ground: Optional[bool] = None) -> None:
        """Process all pending input, update the estimate and the hold, send what is due.

        Args:
            now_s: simulation time, s (monotonic).
            attitude_r_enu_flu: body attitude in W, 3x3 rotation (FLU -> ENU).
            angular_velocity_flu: body rates in FLU, rad/s, shape (3,).
            position_w: the plant's true position in W, m, shape (3,); None = not known
                (the hold modes then level at hover).
            velocity_w: the plant's true velocity in W, m/s, shape (3,), or None.
            on_ground: the plant's ground contact; in a landing mode for ``LAND_DETECT_S``
                it disarms. None = not known (the landing never ends).
        """
        if self._t0_s is None:
            self._t0_s = now_s
        self._now_s = now_s
        if self._reader is not None:
            for msg in self._reader.read(self._accept):
                self._handle(msg, now_s)
        if (self.flavour == 'px4' and self.offboard and now_s - max(
                self._last_sp_s, self._mode_since_s) > self.offboard_loss_timeout_s):
            self.mode = 'AUTO.LOITER'
            self._mode_since_s = now_s
            self.counters.offboard_losses += 1
        if position_w is not None and velocity_w is not None:
            self.estimator.update(now_s, position_w, velocity_w)
        self._sync_hold(attitude_r_enu_flu)
        self._detect_touchdown(now_s, on_ground)
        if self._conn is None:
            return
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
        if self._conn is None:
            return
        try:
            self._conn.close()
        except OSError:
            pass

    # ------------------------------------------------- the front-ends' inputs
    def offboard_signal(self, now_s: float) -> None:
        """Take the offboard heartbeat (MAVLink: a setpoint; PX4: OffboardControlMode)."""
        if self._stream_start_s is None or now_s - self._last_sp_s > STREAM_GAP_S:
            self._stream_start_s = now_s
        self._last_sp_s = now_s

    def take_target(self, u: float, q_ned_frd: np.ndarray) -> None:
        """Take an attitude + normalised thrust target (NED/FRD), flown in offboard."""
        self.counters.setpoints += 1
        self._sp = (self._thrust_curve(u), quat_ned_frd_to_enu_flu(q_ned_frd))

    def command(self, cmd: int, param1: float, param2: float, param3: float,
                now_s: float) -> int:
        """Execute arm (400) or DO_SET_MODE (176); return the MAV_RESULT."""
        self.counters.commands += 1
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = param1 > 0.5
            result = mavlink.MAV_RESULT_ACCEPTED
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            mode = mode_from_set_mode(self.flavour, param2, param3)
            if mode is None:
                result = mavlink.MAV_RESULT_DENIED
            elif (mode == OFFBOARD_MODE['px4'] and self.flavour == 'px4'
                  and self.stream_duration_s(now_s) < self.offboard_prestream_s):
                result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            else:
                self.set_mode(mode, now_s)
                result = mavlink.MAV_RESULT_ACCEPTED
        return result

    def own_thrust_u(self) -> Optional[float]:
        """Return the normalised thrust its own hold last commanded (None: none yet)."""
        return self._own_u()

    # ------------------------------------------------------------ internals
    def _sync_hold(self, attitude_r_enu_flu: np.ndarray) -> None:
        """Engage the mode's hold (capturing the estimate) or release it, as the state asks."""
        kind = HOLD_KIND.get((self.flavour, self.mode)) if self.armed else None
        if kind is None or self.estimator.position_w is None:
            if self.hold.kind is not None:
                self.hold.release()
            self._hold_mode = None
            return
        if self._hold_mode != self.mode or self.hold.kind is None:
            self.hold.engage(kind, self.estimator.position_w, yaw_of(attitude_r_enu_flu))
            self._hold_mode = self.mode
            self._hold_t_s = self._now_s
            self.counters.holds_engaged += 1

    def _detect_touchdown(self, now_s: float, on_ground: Optional[bool]) -> None:
        """Disarm after ``LAND_DETECT_S`` of ground contact in a landing mode."""
        if not (self.armed and on_ground and HOLD_KIND.get((self.flavour, self.mode)) == 'land'):
            self._ground_since_s = None
            return
        if self._ground_since_s is None:
            self._ground_since_s = now_s
        if now_s - self._ground_since_s >= LAND_DETECT_S:
            self.armed = False
            self._ground_since_s = None
            self.hold.release()
            self._hold_mode = None
            self.counters.landings += 1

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
        elif kind in ('PARAM_REQUEST_READ', 'PARAM_REQUEST_LIST', 'PARAM_SET'):
            self._on_param(msg)

    def _on_param(self, msg) -> None:
        """Answer a parameter request (module docstring); unknown names: no answer."""
        names = PARAMS[self.flavour]
        kind = msg.get_type()
        if kind == 'PARAM_REQUEST_LIST':
            for index in range(len(names)):
                self._send_param(index)
            return
        if kind == 'PARAM_REQUEST_READ' and msg.param_index >= 0:
            if msg.param_index < len(names):
                self._send_param(msg.param_index)
            return
        if msg.param_id not in names:
            return
        if kind == 'PARAM_SET':
            lo, hi = spec_of(AutopilotSettings, 'offboard_loss_timeout_s').bounds
            value = float(msg.param_value)
            if msg.param_type == mavlink.MAV_PARAM_TYPE_REAL32 and lo <= value <= hi:
                self.offboard_loss_timeout_s = value
        self._send_param(names.index(msg.param_id))

    def _send_param(self, index: int) -> None:
        names = PARAMS[self.flavour]
        self._conn.mav.param_value_send(names[index].encode('ascii'),
                                        float(self.offboard_loss_timeout_s),
                                        mavlink.MAV_PARAM_TYPE_REAL32, len(names), index)
        self.counters.params_sent += 1

    def _on_setpoint(self, msg, now_s: float) -> None:
        q = np.array(msg.q, dtype=float)
        if (msg.type_mask & ATTITUDE_THRUST_TYPE_MASK) != ATTITUDE_THRUST_TYPE_MASK \
                or (msg.type_mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) \
                or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 0.5 \
                or not math.isfinite(msg.thrust):
            self.counters.setpoints_ignored += 1
            return
        self.take_target(msg.thrust, q)
        self.offboard_signal(now_s)

    def _on_command(self, msg, now_s: float) -> None:
        cmd = msg.command
        result = self.command(cmd, msg.param1, msg.param2, msg.param3, now_s)
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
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
        # ATTITUDE_TARGET as PX4 streams it: the thrust its own hold commands (the vehicle's
        # real hover thrust); PX4 echoes offboard setpoints there too, the sim does not
        u = None if self.offboard else self._own_u()
        if self.armed and u is not None:
            self._conn.mav.attitude_target_send(
                self._boot_ms(now_s), mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
                [float(c) for c in q_ned], 0.0, 0.0, 0.0, float(u))

    def _own_u(self) -> Optional[float]:
        if self._own_thrust_n is None or self._thrust_to_u is None:
            return None
        return float(self._thrust_to_u(self._own_thrust_n))
