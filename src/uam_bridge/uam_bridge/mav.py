"""MAVLink 2 plumbing shared by the bridge and the simulated autopilot (pymavlink, no rclpy).

- ``mavutil``/``mavlink``: pymavlink forced onto the MAVLink 2 wire protocol (needed for
  signing), ArduPilot dialect (a superset of ``common``).
- Mode tables: PX4 custom modes are ``main << 16 | sub << 24`` of ``HEARTBEAT.custom_mode``
  and are set with MAV_CMD_DO_SET_MODE(1, main, sub); ArduCopter custom modes are plain
  numbers, set with MAV_CMD_DO_SET_MODE(1, mode).
- ``open_connection``: pymavlink connection strings (``udpin:``, ``udpout:``, ``tcp:``,
  ``tcpin:``, or a serial device with a baud rate), optional signing.
- ``connection_fd``: the descriptor a connection's input arrives on, for a thread to wait
  on (``uam_common.ros.input_wake``), or None where it is not fixed;
- ``param_value_of``: the number in a PARAM_VALUE's float, per MAV_PARAM_TYPE and autopilot;
- ``PacketReader``: drains a connection without blocking and sorts what arrives into good
  messages and counted rejects (corrupt / bad CRC, unknown id, refused signature).
"""

from dataclasses import dataclass, field
import hashlib
import math
import os
import struct
from typing import Callable, Dict, List, Optional, Tuple

os.environ.setdefault('MAVLINK20', '1')
from pymavlink import mavutil  # noqa: E402  (MAVLINK20 must be set before the import)

from uam_common.fcu.px4 import PX4_MODES as _PX4_MODES  # noqa: E402,I100

if getattr(mavutil.mavlink, 'WIRE_PROTOCOL_VERSION', '1.0') != '2.0':
    os.environ['MAVLINK20'] = '1'
    mavutil.set_dialect('ardupilotmega')

mavlink = mavutil.mavlink

AUTOPILOTS = ('px4', 'ardupilot')

# PX4 (main mode, sub mode) by name: uam_common.fcu.px4 (shared with the uXRCE-DDS bridge).
PX4_MODES: Dict[str, Tuple[int, int]] = _PX4_MODES
# ArduCopter custom mode numbers by name.
ARDUCOPTER_MODES: Dict[str, int] = {
    'STABILIZE': 0,
    'ALT_HOLD': 2,
    'GUIDED': 4,
    'LOITER': 5,
    'LAND': 9,
    'POSHOLD': 16,
    'GUIDED_NOGPS': 20,
}
# The mode the bridge flies in, per autopilot.
OFFBOARD_MODE = {'px4': 'OFFBOARD', 'ardupilot': 'GUIDED_NOGPS'}
# Failsafe (hold) mode per autopilot and ``failsafe_mode`` setting.
FAILSAFE_MODES = {
    ('px4', 'hold'): 'AUTO.LOITER',
    ('px4', 'posctl'): 'POSCTL',
    ('px4', 'land'): 'AUTO.LAND',
    ('ardupilot', 'hold'): 'LOITER',
    ('ardupilot', 'posctl'): 'POSHOLD',
    ('ardupilot', 'land'): 'LAND',
}
FAILSAFE_CHOICES = ('hold', 'posctl', 'land')

MAV_AUTOPILOT_TO_NAME = {
    mavlink.MAV_AUTOPILOT_PX4: 'px4',
    mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: 'ardupilot',
}
NAME_TO_MAV_AUTOPILOT = {v: k for k, v in MAV_AUTOPILOT_TO_NAME.items()}

# SET_ATTITUDE_TARGET type_mask 7: ignore the three body rates, use attitude + thrust.
ATTITUDE_THRUST_TYPE_MASK = (
    mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)

MAV_RESULT_NAMES = {
    mavlink.MAV_RESULT_ACCEPTED: 'ACCEPTED',
    mavlink.MAV_RESULT_TEMPORARILY_REJECTED: 'TEMPORARILY_REJECTED',
    mavlink.MAV_RESULT_DENIED: 'DENIED',
    mavlink.MAV_RESULT_UNSUPPORTED: 'UNSUPPORTED',
    mavlink.MAV_RESULT_FAILED: 'FAILED',
    mavlink.MAV_RESULT_IN_PROGRESS: 'IN_PROGRESS',
}


def custom_mode_of(autopilot: str, mode: str) -> int:
    """Return ``HEARTBEAT.custom_mode`` for ``mode`` of ``autopilot``.

    Raises:
        KeyError: for a mode the tables do not know.
    """
    if autopilot == 'px4':
        main, sub = PX4_MODES[mode]
        return (main << 16) | (sub << 24)
    return ARDUCOPTER_MODES[mode]


def mode_name(autopilot: str, custom_mode: int) -> str:
    """Return the mode name for ``custom_mode`` of ``autopilot`` (``'UNKNOWN(n)'`` if unknown)."""
    if autopilot == 'px4':
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        for name, (m, s) in PX4_MODES.items():
            if m == main and (s == sub or (s == 0 and main != 4)):
                return name
        return f'UNKNOWN({main}.{sub})'
    for name, num in ARDUCOPTER_MODES.items():
        if num == custom_mode:
            return name
    return f'UNKNOWN({custom_mode})'


def set_mode_params(autopilot: str, mode: str) -> Tuple[float, float, float]:
    """Return MAV_CMD_DO_SET_MODE ``(param1, param2, param3)`` selecting ``mode``.

    Raises:
        KeyError: for a mode the tables do not know.
    """
    flag = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if autopilot == 'px4':
        main, sub = PX4_MODES[mode]
        return flag, float(main), float(sub)
    return flag, float(ARDUCOPTER_MODES[mode]), 0.0


def mode_from_set_mode(autopilot: str, param2: float, param3: float) -> Optional[str]:
    """Return the mode name a MAV_CMD_DO_SET_MODE asks for, or None if unknown."""
    main, sub = int(round(param2)), int(round(param3))
    if autopilot == 'px4':
        for name, (m, s) in PX4_MODES.items():
            if (m, s) == (main, sub) or (m == main and s == 0 and main != 4):
                return name
        return None
    for name, num in ARDUCOPTER_MODES.items():
        if num == main:
            return name
    return None


# MAV_PARAM_TYPE of the integer parameters -> struct format of the value's bytes.
_PARAM_INT_FORMATS = {
    mavlink.MAV_PARAM_TYPE_UINT8: '<B', mavlink.MAV_PARAM_TYPE_INT8: '<b',
    mavlink.MAV_PARAM_TYPE_UINT16: '<H', mavlink.MAV_PARAM_TYPE_INT16: '<h',
    mavlink.MAV_PARAM_TYPE_UINT32: '<I', mavlink.MAV_PARAM_TYPE_INT32: '<i',
}


def param_value_of(autopilot: str, value: float, param_type: int) -> float:
    """Return the number a PARAM_VALUE carries in its float ``param_value``.

    MAV_PARAM_TYPE_REAL32 (``COM_OF_LOSS_T``, ``GUID_TIMEOUT``): the float itself. Integer
    types: PX4 puts the integer's bytes into the float (MAVLink's bytewise encoding,
    MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), ArduPilot converts the number (C cast).
    Any other type (REAL64, 64-bit integers: not carried in a float): NaN.
    """
    if param_type == mavlink.MAV_PARAM_TYPE_REAL32:
        return float(value)
    fmt = _PARAM_INT_FORMATS.get(int(param_type))
    if fmt is None:
        return math.nan
    if autopilot != 'px4':
        return float(value)
    raw = struct.pack('<f', float(value))[:struct.calcsize(fmt)]
    return float(struct.unpack(fmt, raw)[0])


def signing_key_bytes(key: str) -> bytes:
    """Return the 32-byte MAVLink 2 signing secret for ``key``.

    64 hexadecimal digits are taken as the raw key; anything else is a passphrase hashed
    with SHA-256 (MAVProxy's ``signing setup <passphrase>`` convention).

    Raises:
        ValueError: for an empty key.
    """
    key = key.strip()
    if not key:
        raise ValueError('signing key is empty')
    if len(key) == 64:
        try:
            return bytes.fromhex(key)
        except ValueError:
            pass
    return hashlib.sha256(key.encode('utf-8')).digest()


def open_connection(url: str, baud: int, source_system: int, source_component: int,
                    signing_key: Optional[bytes] = None, link_id: int = 0):
    """Open a pymavlink connection; with ``signing_key`` sign outgoing, refuse unsigned input.

    Raises:
        OSError / ValueError: when pymavlink cannot open ``url`` (bad address, busy port,
        missing serial device).
    """
    conn = mavutil.mavlink_connection(url, baud=baud, source_system=source_system,
                                      source_component=source_component, autoreconnect=False)
    conn.mav.robust_parsing = True
    if signing_key is not None:
        conn.setup_signing(signing_key, sign_outgoing=True,
                           allow_unsigned_callback=_refuse_unsigned, link_id=link_id)
    return conn


def connection_fd(conn) -> Optional[int]:
    """Return the descriptor ``conn``'s input arrives on, or None where there is none to wait on.

    UDP (``udpin``/``udpout``: the socket), TCP client (``tcp``: the socket) and serial
    connections (the device's descriptor; None where pyserial has none) keep one
    descriptor for their lifetime. ``tcpin`` swaps its listening socket for the accepted
    one, and anything else (a log file, a test double) is not waited on: None.
    """
    if isinstance(conn, (mavutil.mavudp, mavutil.mavtcp, mavutil.mavserial)):
        fd = getattr(conn, 'fd', None)
        return int(fd) if fd is not None else None
    return None


def _refuse_unsigned(_mav, _msg_id: int) -> bool:
    """Refuse every unsigned (or wrongly signed) packet when signing is on."""
    return False


@dataclass
class RxCounters:
    """Receive counters of one link (mutable, monotonically increasing)."""

    bytes: int = 0
    ok: int = 0
    foreign: int = 0
    corrupt: int = 0
    unknown: int = 0
    bad_signature: int = 0
    by_type: Dict[str, int] = field(default_factory=dict)


class PacketReader:
    """Drain a pymavlink connection without blocking and classify what arrives.

    ``read(accept)`` returns the decoded messages for which ``accept(msg)`` is True; the rest
    is counted in ``counters``: ``foreign`` (rejected by ``accept``), ``corrupt`` (bad
    prefix, length or CRC), ``unknown`` (message id not in the dialect), ``bad_signature``.
    """

    def __init__(self, conn, max_chunks: int = 256) -> None:
        self._conn = conn
        self._max_chunks = max_chunks
        self.counters = RxCounters()

    def read(self, accept: Callable[[object], bool]) -> List[object]:
        """Return the accepted messages received since the last call (never blocks)."""
        out: List[object] = []
        for _ in range(self._max_chunks):
            try:
                data = self._conn.recv(4096)
            except OSError:
                break
            if not data:
                break
            if isinstance(data, str):
                data = data.encode('latin-1')
            self.counters.bytes += len(data)
            self._parse(data, accept, out)
        return out

    def _parse(self, data: bytes, accept: Callable[[object], bool], out: List[object]) -> None:
        mav = self._conn.mav
        chunk = data
        while True:
            try:
                msg = mav.parse_char(chunk)
            except (mavlink.MAVError, struct.error, IndexError, TypeError, ValueError):
                self.counters.corrupt += 1
                msg = None
                chunk = b''
                if mav.buf_len() == 0:
                    return
                continue
            chunk = b''
            if msg is None:
                return
            self._classify(msg, accept, out)

    def _classify(self, msg, accept: Callable[[object], bool], out: List[object]) -> None:
        kind = msg.get_type()
        if kind == 'BAD_DATA':
            reason = str(getattr(msg, 'reason', ''))
            if 'signature' in reason:
                self.counters.bad_signature += 1
            elif 'unknown' in reason.lower():
                self.counters.unknown += 1
            else:
                self.counters.corrupt += 1
            return
        if kind.startswith('UNKNOWN'):
            self.counters.unknown += 1
            return
        if not accept(msg):
            self.counters.foreign += 1
            return
        self.counters.ok += 1
        self.counters.by_type[kind] = self.counters.by_type.get(kind, 0) + 1
        out.append(msg)
