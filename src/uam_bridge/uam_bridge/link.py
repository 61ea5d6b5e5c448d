"""The bridge's MAVLink session core: pure pymavlink, no rclpy, every time passed in.

``BridgeLink`` owns one connection to the autopilot and does, each ``spin(now_s)``:

1. drain the input: packets from a system other than the autopilot's are dropped and
   counted, as are corrupt bytes, unknown message ids and refused signatures;
2. take the autopilot's system id and flavour (PX4 / ArduPilot) from its first HEARTBEAT
   (unless given), track armed state, mode and link liveness (``link_timeout_s``);
3. send our HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) every ``heartbeat_period_s``;
4. request ATTITUDE_QUATERNION at ``attitude_rate_hz`` with MAV_CMD_SET_MESSAGE_INTERVAL
   (repeated until the stream arrives);
5. run the command watchdog (``Watchdog``): no force command for ``command_timeout_s`` ->
   the level hover setpoint; for ``failsafe_timeout_s`` -> one request of the hold mode.
   The level hover's thrust is the one the autopilot last flew with in its own modes
   (ATTITUDE_TARGET.thrust while armed and not offboard, low-passed: its hover-thrust
   estimate), else the configured ``hover_thrust``: a miscalibrated ``hover_thrust`` used to
   drop the vehicle between the offboard switch and the controller's first command;
6. keep the SET_ATTITUDE_TARGET stream at ``setpoint_rate_hz``: ``submit_force`` sends a
   setpoint immediately, and ``spin`` re-sends the latest (or the hover setpoint) when no
   setpoint has gone out for one period (at the spin nearest to it). With the link lost,
   nothing is sent but heartbeats.
7. match COMMAND_ACKs to outstanding commands (``CommandTicket``), retrying up to
   ``command_retries`` times, ``ack_timeout_s`` apart;
8. read the autopilot's offboard-loss time (PX4 ``COM_OF_LOSS_T``, ArduPilot
   ``GUID_TIMEOUT``) once it is found, and again whenever the link comes back:
   PARAM_REQUEST_READ by name (``param_index`` -1), repeated every ``READ_PERIOD_S`` until a
   PARAM_VALUE of that name arrives, ``READ_TRIES`` times a round; any PARAM_VALUE of it
   (an autopilot broadcasts one when the parameter is set) updates the value.
   ``offboard_refusal`` is what ``fcu/offboard true`` asks before it takes the intent
   (``uam_common.fcu.offboard_loss``, docs/safety.md rule 16); nothing else asks it.

Frames: the force command comes in ENU (W), the attitude setpoint is built in ENU/FLU by
``uam_common.thrust.thrust_vector_to_attitude`` and converted to NED/FRD by ``frames``;
attitude samples go out in ENU/FLU.
"""

from dataclasses import dataclass
import math
from typing import List, Optional, Tuple

import numpy as np

from uam_common.fcu.frames import (quat_enu_flu_to_ned_frd, quat_ned_frd_to_enu_flu_floats,
                                   quat_norm4)
from uam_common.fcu.offboard_loss import OffboardLossGate, OffboardLossSettings
from uam_common.fcu.session import (AttitudeSample, CommandShaper, CommandTicket,  # noqa: F401
                                    HoverLearner, LinkStatus, MODE_SETTLE_S, ModeSettle,
                                    PX4_PRESTREAM_S, SetpointStream, STREAM_GAP_S, TicketBook,
                                    Watchdog, WatchdogState)
from uam_common.settings import setting, validate
from uam_common.thrust_model import ThrustModel

from .errors import BridgeConfigError
from .mav import (ATTITUDE_THRUST_TYPE_MASK, custom_mode_of, FAILSAFE_CHOICES, FAILSAFE_MODES,
                  MAV_AUTOPILOT_TO_NAME, mavlink, mode_name, OFFBOARD_MODE,
                  open_connection, PacketReader, param_value_of, set_mode_params,
                  signing_key_bytes)

AUTOPILOT_CHOICES = ('auto', 'px4', 'ardupilot')
HOLD_CHOICES = ('hold', 'posctl')


@dataclass(frozen=True)
class LinkConfig:
    """Settings of the bridge session (validated; ``BridgeConfigError`` names the field).

    Attributes:
        fcu_url: pymavlink connection string (``udpin:host:port``, ``udpout:host:port``,
            ``tcp:host:port``, ``tcpin:host:port`` or a serial device such as
            ``/dev/ttyACM0``).
        baud: serial baud rate (ignored for network links).
        autopilot: ``'auto'`` (from the heartbeat), ``'px4'`` or ``'ardupilot'``.
        target_system: autopilot system id, 0 = from the first autopilot heartbeat.
        target_component: autopilot component id (1 = MAV_COMP_ID_AUTOPILOT1).
        source_system: our system id.
        source_component: our component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER).
        setpoint_rate_hz: minimum SET_ATTITUDE_TARGET rate, Hz, [5, 500].
        command_timeout_s: age of the last force command after which the level hover
            setpoint is sent, s.
        failsafe_timeout_s: age after which the hold mode is requested, s (> command
            timeout).
        failsafe_mode: ``'hold'`` (PX4 AUTO.LOITER, ArduPilot LOITER), ``'posctl'`` (PX4
            POSCTL, ArduPilot POSHOLD) or ``'land'`` (PX4 AUTO.LAND, ArduPilot LAND).
        hold_mode: the position hold that flies the vehicle whenever the controller does
            not command (``uam_bridge.authority``): ``'hold'`` or ``'posctl'`` (as above).
        link_timeout_s: heartbeat silence after which the link counts as lost, s.
        heartbeat_period_s: our heartbeat period, s.
        attitude_rate_hz: requested ATTITUDE_QUATERNION rate, Hz, [100, 1000].
        ack_timeout_s: wait for a COMMAND_ACK before a retry, s.
        command_retries: retransmissions of an unanswered command.
        signing_key: MAVLink 2 signing key (64 hex digits or a passphrase), '' = off.
        max_tilt_rad: tilt limit of the attitude setpoint, rad.
        yaw_ref_rad: yaw reference (ENU, rad) used when ``hold_current_yaw`` is False or
            no attitude has been received yet.
        hold_current_yaw: hold the yaw measured when the first command of a stream arrives.
    """

    fcu_url: str = setting('udpin:0.0.0.0:14540',
                           doc='pymavlink connection string: udpin:host:port, '
                               'udpout:host:port, tcp:host:port, or a serial device (with '
                               'baud)')
    baud: int = setting(921600, lo=1200, hi=12000000, unit='bit/s', doc='serial baud rate')
    autopilot: str = setting('auto', choices=AUTOPILOT_CHOICES,
                             doc='auto (from the heartbeat) | px4 | ardupilot')
    target_system: int = setting(0, lo=0, hi=255,
                                 doc='autopilot system id, 0 = from its first heartbeat')
    target_component: int = setting(1, lo=0, hi=255, doc='autopilot component id')
    source_system: int = setting(1, lo=1, hi=255, doc='our MAVLink system id')
    source_component: int = setting(191, lo=1, hi=255,
                                    doc='our MAVLink component id (191 = onboard computer)')
    setpoint_rate_hz: float = setting(50.0, lo=5.0, hi=500.0, unit='Hz',
                                      doc='minimum SET_ATTITUDE_TARGET rate')
    command_timeout_s: float = setting(0.2, lo=0.01, hi=10.0, unit='s',
                                       doc='command age giving the level hover setpoint')
    failsafe_timeout_s: float = setting(1.0, lo=0.02, hi=60.0, unit='s',
                                        doc='command age giving the hold-mode request')
    failsafe_mode: str = setting('hold', choices=FAILSAFE_CHOICES,
                                 doc='hold (PX4 AUTO.LOITER / ArduPilot ALT_HOLD) | posctl '
                                     '(PX4 POSCTL / ArduPilot ALT_HOLD) | land (AUTO.LAND / '
                                     'LAND)')
    hold_mode: str = setting('hold', choices=HOLD_CHOICES,
                             doc='the position hold that flies while the controller does not '
                                 'command: hold (PX4 AUTO.LOITER / ArduPilot LOITER) | posctl '
                                 '(PX4 POSCTL / ArduPilot POSHOLD)')
    link_timeout_s: float = setting(3.0, lo=0.1, hi=60.0, unit='s',
                                    doc='heartbeat silence after which the link is lost')
    heartbeat_period_s: float = setting(1.0, lo=0.05, hi=10.0, unit='s', ros=False,
                                        doc='our heartbeat period')
    attitude_rate_hz: float = setting(100.0, lo=100.0, hi=1000.0, unit='Hz',
                                      doc='requested ATTITUDE_QUATERNION rate')
    ack_timeout_s: float = setting(0.5, lo=0.01, hi=10.0, unit='s',
                                   doc='wait for COMMAND_ACK before a retry')
    command_retries: int = setting(2, lo=0, hi=10,
                                   doc='retransmissions of an unanswered command')
    signing_key: str = setting('', param='mavlink_signing_key',
                               doc='MAVLink 2 signing key: 64 hex digits or a passphrase '
                                   '(SHA-256); empty = signing off')
    max_tilt_rad: float = setting(0.6, lo=0.01, hi=1.5, unit='rad',
                                  doc='tilt limit of the attitude setpoint')
    yaw_ref_rad: float = setting(0.0, lo=-2 * math.pi, hi=2 * math.pi, unit='rad',
                                 doc='yaw reference in ENU when not holding the current yaw')
    hold_current_yaw: bool = setting(True, doc='hold the yaw measured when a command stream '
                                               'starts')

    def __post_init__(self) -> None:
        validate(self, BridgeConfigError)
        if not self.fcu_url.strip():
            raise BridgeConfigError(f'fcu_url = {self.fcu_url!r} must be a connection string')
        if self.failsafe_timeout_s <= self.command_timeout_s:
            raise BridgeConfigError(
                f'failsafe_timeout_s = {self.failsafe_timeout_s} must be > command_timeout_s'
                f' = {self.command_timeout_s}')


@dataclass
class TxCounters:
    """Transmit counters of the bridge link."""

    heartbeats: int = 0
    setpoints: int = 0
    hover_setpoints: int = 0
    commands: int = 0
    interval_requests: int = 0
    param_requests: int = 0
    errors: int = 0


class BridgeLink:
    """MAVLink session of the bridge (see the module docstring). Not thread-safe.

    Args:
        config: session settings.
        thrust_model: newton <-> normalised thrust mapping.
        conn: an open pymavlink connection (tests); default: opened from ``config.fcu_url``.
        offboard_loss: how the autopilot's offboard-loss time gates ``fcu/offboard true``
            (``offboard_loss``: the ``OffboardLossGate``).

    Raises:
        BridgeConfigError: when the connection cannot be opened or the signing key is bad.
    """

    def __init__(self, config: LinkConfig, thrust_model: ThrustModel, conn=None,
                 offboard_loss: OffboardLossSettings = OffboardLossSettings()) -> None:
        self.config = config
        self.thrust_model = thrust_model
        key = None
        if config.signing_key:
            try:
                key = signing_key_bytes(config.signing_key)
            except ValueError as err:
                raise BridgeConfigError(f'signing_key: {err}') from None
        if conn is None:
            try:
                conn = open_connection(config.fcu_url, int(config.baud),
                                       int(config.source_system), int(config.source_component),
                                       key)
            except (OSError, ValueError) as err:
                raise BridgeConfigError(
                    f'fcu_url = {config.fcu_url!r} cannot be opened: {err}') from None
        self._conn = conn
        self._reader = PacketReader(conn)
        self.tx = TxCounters()
        self.watchdog = Watchdog(config.command_timeout_s, config.failsafe_timeout_s)
        self.target_system = int(config.target_system)
        self.autopilot = '' if config.autopilot == 'auto' else config.autopilot
        self.armed = False
        self.custom_mode = 0
        self.last_heartbeat_s: Optional[float] = None
        self.attitude: Optional[AttitudeSample] = None
        self._t0_s: Optional[float] = None
        self._next_heartbeat_s = -math.inf
        self._next_interval_request_s = -math.inf
        self._attitude_seen = False
        # the hover thrust the autopilot flies with in its own modes (ATTITUDE_TARGET)
        self._hover = HoverLearner()
        # the last DO_SET_MODE sent (its ticket: mode, time, outcome), for the hold rule
        self.mode_request: Optional[CommandTicket] = None
        # an ACCEPTED DO_SET_MODE against a heartbeat still showing the custom mode before it
        self._settle = ModeSettle(MODE_SETTLE_S)
        self._link_alive = False
        self._book = TicketBook()
        self._stream = SetpointStream()
        self._shaper = CommandShaper(thrust_model, config.max_tilt_rad, config.yaw_ref_rad,
                                     config.hold_current_yaw)
        self.failsafe_requests = 0
        # the autopilot's offboard-loss time, read once it is found (docs/safety.md rule 16)
        self.offboard_loss = OffboardLossGate(offboard_loss)

    # ----------------------------------------------------------------- status
    @property
    def link_alive(self) -> bool:
        """Return True while autopilot heartbeats arrive within ``link_timeout_s``."""
        return self._link_alive

    @property
    def mode(self) -> str:
        """Return the autopilot's mode name ('' before the first heartbeat)."""
        if not self.autopilot or self.last_heartbeat_s is None:
            return ''
        return mode_name(self.autopilot, self.custom_mode)

    @property
    def in_offboard(self) -> bool:
        """Return True in the mode the bridge flies (OFFBOARD / GUIDED_NOGPS)."""
        return bool(self.autopilot) and self.mode == OFFBOARD_MODE[self.autopilot]

    @property
    def rx(self):
        """Return the receive counters, a ``mav.RxCounters``."""
        return self._reader.counters

    @property
    def connection(self):
        """Return the pymavlink connection, for tests and diagnostics."""
        return self._conn

    @property
    def hover_thrust_seen(self) -> Optional[float]:
        """Return the thrust the autopilot hovers with in its own modes (None: not seen)."""
        return self._hover.value

    def stream_duration_s(self, now_s: float) -> float:
        """Return for how long the setpoint stream has run without a gap > 0.5 s, s."""
        return self._stream.duration_s(now_s)

    def offboard_ready(self, now_s: float) -> bool:
        """Return True when the offboard mode may be requested now (PX4: 1 s of stream)."""
        if not self._link_alive or not self.autopilot:
            return False
        if self.autopilot == 'px4':
            return self.stream_duration_s(now_s) >= PX4_PRESTREAM_S
        return True

    def status(self) -> LinkStatus:
        """Return a snapshot for ``fcu/state``."""
        rx = self.rx
        counters = {
            'rx_bytes': rx.bytes, 'rx_ok': rx.ok, 'rx_foreign': rx.foreign,
            'rx_corrupt': rx.corrupt, 'rx_unknown': rx.unknown,
            'rx_bad_signature': rx.bad_signature, 'tx_heartbeats': self.tx.heartbeats,
            'tx_setpoints': self.tx.setpoints, 'tx_hover_setpoints': self.tx.hover_setpoints,
            'tx_commands': self.tx.commands, 'tx_errors': self.tx.errors,
            'tx_param_requests': self.tx.param_requests,
            'bad_param_values': self.offboard_loss.bad_values,
            'clamped_commands': self._shaper.clamped,
            'failsafe_requests': self.failsafe_requests,
        }
        return LinkStatus(self._link_alive, self.autopilot or 'unknown', self.target_system,
                          self.armed, self.mode, self.in_offboard, self.watchdog.state.value,
                          counters, self.offboard_loss.status())

    def offboard_refusal(self, now_s: float) -> Optional[str]:
        """Return why ``fcu/offboard true`` is refused now (the offboard-loss time), or None.

        Only the operator's request for offboard asks this (``OffboardLossGate.refusal``).
        """
        return self.offboard_loss.refusal(now_s)

    # ---------------------------------------------------------------- inputs
    def submit_force(self, f_enu_n: np.ndarray, now_s: float) -> bool:
        """Take a thrust vector command (N, W = ENU) and send it at once.

        Returns:
            True when a SET_ATTITUDE_TARGET went out (the link is alive), else False.
            A non-finite vector is refused (False) and not counted as a command.
        """
        if not self._shaper.command(f_enu_n, self.attitude,
                                    self.watchdog.state is not WatchdogState.ACTIVE):
            return False
        self._start_clock(now_s)
        self.watchdog.command(now_s)
        if not self._link_alive:
            return False
        self._send_setpoint(quat_enu_flu_to_ned_frd(self._shaper.q_enu), self._shaper.u, now_s)
        return True

    def request_arm(self, arm: bool, now_s: float) -> CommandTicket:
        """Send MAV_CMD_COMPONENT_ARM_DISARM; the ticket completes with the COMMAND_ACK."""
        return self._send_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                  (1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0),
                                  'arm' if arm else 'disarm', now_s)

    def request_mode(self, mode: str, now_s: float) -> CommandTicket:
        """Send MAV_CMD_DO_SET_MODE for ``mode`` (a name of the autopilot's table).

        Raises:
            RuntimeError: before the autopilot flavour is known.
            KeyError: for a mode the autopilot's table does not know.
        """
        if not self.autopilot:
            raise RuntimeError('autopilot flavour unknown: no heartbeat yet')
        p1, p2, p3 = set_mode_params(self.autopilot, mode)
        ticket = self._send_command(mavlink.MAV_CMD_DO_SET_MODE, (p1, p2, p3, 0, 0, 0, 0),
                                    f'mode {mode}', now_s)
        ticket.mode = mode
        self.mode_request = ticket
        return ticket

    def request_offboard(self, enable: bool, now_s: float) -> CommandTicket:
        """Request the offboard mode (OFFBOARD / GUIDED_NOGPS), or the hold mode to leave it.

        The caller checks ``offboard_ready`` first on PX4 (the stream must have run 1 s).
        """
        if not self.autopilot:
            raise RuntimeError('autopilot flavour unknown: no heartbeat yet')
        if enable:
            # from here on ATTITUDE_TARGET may echo our own setpoints (the heartbeat that
            # shows the new mode can be a second late): stop learning the hover thrust
            self._hover.offboard_requested(now_s)
        return self.request_mode(self.offboard_mode if enable else self.failsafe_mode_name,
                                 now_s)

    @property
    def offboard_mode(self) -> str:
        """Return the name of the offboard mode of the detected autopilot."""
        return OFFBOARD_MODE.get(self.autopilot, '')

    @property
    def failsafe_mode_name(self) -> str:
        """Return the name of the hold mode requested by the watchdog."""
        return FAILSAFE_MODES.get((self.autopilot, self.config.failsafe_mode), '')

    @property
    def hold_mode_name(self) -> str:
        """Return the name of the position hold that flies while nobody commands."""
        return FAILSAFE_MODES.get((self.autopilot, self.config.hold_mode), '')

    # ------------------------------------------------------------------ spin
    def spin(self, now_s: float) -> List[AttitudeSample]:
        """Process input and do everything due at ``now_s``; return new attitude samples."""
        self._start_clock(now_s)
        samples = []
        for msg in self._reader.read(self._accept):
            sample = self._handle(msg, now_s)
            if sample is not None:
                samples.append(sample)
        was_alive = self._link_alive
        self._link_alive = (self.last_heartbeat_s is not None
                            and now_s - self.last_heartbeat_s < self.config.link_timeout_s)
        if self._link_alive and not was_alive and self.autopilot:
            # found, or back after a loss (the autopilot may have rebooted): read it (again)
            self.offboard_loss.begin(self.autopilot, now_s)
        if now_s >= self._next_heartbeat_s:
            self._send_heartbeat()
            self._next_heartbeat_s = now_s + self.config.heartbeat_period_s
        if not self._link_alive:
            return samples
        if not self._attitude_seen and now_s >= self._next_interval_request_s:
            self._request_attitude_interval(now_s)
            self._next_interval_request_s = now_s + 1.0
        if self.offboard_loss.due(now_s):
            self._send_param_read(self.offboard_loss.param)
        state, entered_failsafe = self.watchdog.update(now_s)
        if entered_failsafe and self.in_offboard and self.failsafe_mode_name:
            self.failsafe_requests += 1
            self.request_mode(self.failsafe_mode_name, now_s)
        # Re-sent at the spin nearest to one period after the last setpoint (SetpointStream.due)
        if self._stream.due(now_s, self.config.setpoint_rate_hz):
            if state is WatchdogState.ACTIVE and self._shaper.q_enu is not None:
                self._send_setpoint(quat_enu_flu_to_ned_frd(self._shaper.q_enu),
                                    self._shaper.u, now_s)
            else:
                self._send_hover(now_s)
        self._service_tickets(now_s)
        return samples

    def send_last_words(self, now_s: float) -> None:
        """On shutdown: a level hover setpoint and, when in offboard mode, the hold request.

        Sent directly over the link (no ACK is awaited); safe to call with the link lost.
        """
        if self.last_heartbeat_s is None:
            return
        self._send_hover(now_s)
        if self.in_offboard and self.failsafe_mode_name:
            self.request_mode(self.failsafe_mode_name, now_s)

    def close(self) -> None:
        """Close the connection."""
        try:
            self._conn.close()
        except OSError:
            pass

    # -------------------------------------------------------------- internals
    def _start_clock(self, now_s: float) -> None:
        if self._t0_s is None:
            self._t0_s = now_s

    def _boot_ms(self, now_s: float) -> int:
        return int(max(0.0, now_s - (self._t0_s or now_s)) * 1000.0) & 0xFFFFFFFF

    def _accept(self, msg) -> bool:
        src = msg.get_srcSystem()
        if self.target_system == 0:
            if (msg.get_type() == 'HEARTBEAT' and msg.get_srcComponent() == 1
                    and msg.autopilot in MAV_AUTOPILOT_TO_NAME):
                self.target_system = src
                return True
            return False
        return src == self.target_system

    def _handle(self, msg, now_s: float) -> Optional[AttitudeSample]:
        kind = msg.get_type()
        if kind == 'HEARTBEAT':
            if msg.get_srcComponent() != self.config.target_component:
                return None
            if not self.autopilot:
                self.autopilot = MAV_AUTOPILOT_TO_NAME.get(msg.autopilot, '')
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if self._settle.takes(int(msg.custom_mode), now_s):
                self.custom_mode = int(msg.custom_mode)
            self.last_heartbeat_s = now_s
        elif kind == 'ATTITUDE_QUATERNION':
            # plain floats, not numpy on 4-vectors (issue 20): bit-identical for MAVLink's
            # float32 fields (uam_common.fcu.frames.quat_ned_frd_to_enu_flu_floats)
            a, b, c, d = float(msg.q1), float(msg.q2), float(msg.q3), float(msg.q4)
            p, q, r = float(msg.rollspeed), float(msg.pitchspeed), float(msg.yawspeed)
            if not (math.isfinite(p) and math.isfinite(q) and math.isfinite(r)
                    and math.isfinite(a) and math.isfinite(b) and math.isfinite(c)
                    and math.isfinite(d) and quat_norm4(a, b, c, d) > 0.5):
                self._reader.counters.corrupt += 1
                return None
            self._attitude_seen = True
            self.attitude = AttitudeSample(
                np.array(quat_ned_frd_to_enu_flu_floats(a, b, c, d)), np.array((p, -q, -r)),
                now_s, int(msg.time_boot_ms))   # frd_to_flu: (x, -y, -z)
            return self.attitude
        elif kind == 'ATTITUDE_TARGET':
            u = float(msg.thrust)
            # While the autopilot flies the vehicle itself its thrust is what really holds it:
            # the calibration the level hover setpoint takes over with. Not in offboard, nor
            # from an offboard request until a heartbeat 2 s later shows another mode (its
            # echo of our setpoints); a disarmed autopilot reports 0 thrust.
            self._hover.observe(u, self.in_offboard, now_s)
        elif kind == 'COMMAND_ACK':
            ticket = self._book.answer(msg.command, int(msg.result), now_s)
            if ticket is not None and ticket.mode and ticket.accepted and self.autopilot:
                self._mode_accepted(ticket.mode, now_s)
        elif kind == 'PARAM_VALUE':
            gate = self.offboard_loss
            if (gate.param and msg.param_id == gate.param
                    and msg.get_srcComponent() == self.config.target_component):
                gate.take(param_value_of(self.autopilot, msg.param_value, msg.param_type),
                          now_s)
        return None

    def _mode_accepted(self, mode: str, now_s: float) -> None:
        """Take the mode of an ACCEPTED DO_SET_MODE at once (its heartbeat may be 1 s away)."""
        new = custom_mode_of(self.autopilot, mode)
        self._settle.accepted(self.custom_mode, new, now_s)
        self.custom_mode = new

    def _hover_setpoint(self) -> Tuple[np.ndarray, float]:
        q_enu, u = self._shaper.hover(self.attitude,
                                      self.watchdog.state is WatchdogState.NO_COMMAND,
                                      self.hover_thrust_seen)
        return quat_enu_flu_to_ned_frd(q_enu), u

    def _send_hover(self, now_s: float) -> None:
        q_ned, u = self._hover_setpoint()
        self._send_setpoint(q_ned, u, now_s)
        self.tx.hover_setpoints += 1

    def _send_setpoint(self, q_ned: np.ndarray, u: float, now_s: float) -> None:
        try:
            self._conn.mav.set_attitude_target_send(
                self._boot_ms(now_s), self.target_system, self.config.target_component,
                ATTITUDE_THRUST_TYPE_MASK, [float(c) for c in q_ned], 0.0, 0.0, 0.0, float(u))
        except OSError:
            self.tx.errors += 1
            return
        self.tx.setpoints += 1
        self._stream.sent(now_s)

    def _send_heartbeat(self) -> None:
        try:
            self._conn.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                          mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                          mavlink.MAV_STATE_ACTIVE)
        except OSError:
            self.tx.errors += 1
            return
        self.tx.heartbeats += 1

    def _request_attitude_interval(self, now_s: float) -> None:
        interval_us = 1e6 / self.config.attitude_rate_hz
        self._send_command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                           (float(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION), interval_us,
                            0, 0, 0, 0, 0), 'message interval', now_s)
        self.tx.interval_requests += 1

    def _send_param_read(self, name: str) -> None:
        try:
            self._conn.mav.param_request_read_send(self.target_system,
                                                   self.config.target_component,
                                                   name.encode('ascii'), -1)
        except OSError:
            self.tx.errors += 1
            return
        self.tx.param_requests += 1

    def _send_command(self, command: int, params: Tuple[float, ...], label: str,
                      now_s: float) -> CommandTicket:
        # A newer request of the same command supersedes a pending one.
        ticket = self._book.issue(CommandTicket(command, tuple(float(p) for p in params), label,
                                                now_s))
        self._transmit(ticket, 0)
        return ticket

    def _transmit(self, ticket: CommandTicket, confirmation: int) -> None:
        try:
            self._conn.mav.command_long_send(self.target_system, self.config.target_component,
                                             ticket.command, confirmation, *ticket.params)
        except OSError:
            self.tx.errors += 1
            return
        self.tx.commands += 1

    def _service_tickets(self, now_s: float) -> None:
        for ticket in self._book.retries(now_s, self.config.ack_timeout_s,
                                         self.config.command_retries):
            self._transmit(ticket, ticket.attempts - 1)
