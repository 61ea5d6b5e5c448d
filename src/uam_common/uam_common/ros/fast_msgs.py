"""The per-frame messages built without their generated constructors (issue 20).

A generated rclpy message's ``__init__`` builds every field through its setter before the
first value is set: ``Imu()`` makes six sub-messages and three numpy arrays (each copied
once more by its setter), ``Vector3Stamped()`` three sub-messages. Right after a 5 ms
sleep (a node of ``onboard`` between two frames on a shared core) that was 186-197 us for
the bridge's ``Imu`` here, 24-28 us in a hot loop; the vehicle side builds about ten such
messages per 50 Hz frame. The builders below set the slots a rosidl Python class keeps its
fields in (``_`` + the field name) directly and share the constant arrays, read-only:
60-70 us after the sleep, 2-4 us hot, for the same message.

Each builder is checked once, at import, against the generated constructor: the same
message by ``==`` and the same CDR bytes for a sample of values. If they differ (another
rosidl generator) the module falls back to the constructors and ``FAST`` is False; either
way the messages are those of the generated classes. ``UAM_FAST_MSGS=0`` takes the
constructors too (for an A/B measurement, or to rule this module out). What differs: the
constant arrays (``Imu``'s covariances) are shared and read-only, so the rule that a node
never changes a message once built for publishing (docs/onboard.md, "Messages inside the
process") is enforced there.

The other way, for the sample the vehicle takes most (the force sensor's ``contact_wrench``,
polled by three nodes at each step: ``uam_common.ros.polled``): :func:`cdr_decoder` gives a
decoder of a ``WrenchStamped``'s little-endian CDR bytes (XCDR1, what Fast DDS writes) into
a message built by its slots. A take with its conversion to Python (``take_message`` not
raw, whose C conversion calls the generated constructors) cost 312-327 us per poll right
after a 20 ms sleep here, the raw take and ``struct`` 144-167 us. A sample in another
encoding, short, or with a frame id that is not UTF-8 goes to ``deserialize_message`` as
before; the decoder is checked at import against it (``==`` and the bytes once more, every
padding of the frame id) and not used where they differ or with ``UAM_FAST_MSGS=0``.
"""

import math
import os
import struct
from typing import Any, Callable, Dict, Iterable, Optional, Sequence, Tuple

from builtin_interfaces.msg import Time
from geometry_msgs.msg import (Point32, Polygon, PolygonStamped, Quaternion, Vector3,
                               Vector3Stamped, Wrench, WrenchStamped)
import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu
from std_msgs.msg import Header

_new = object.__new__


def _constant(values: Sequence[float]) -> np.ndarray:
    a = np.array(values, dtype=np.float64)
    a.flags.writeable = False
    return a


_ZERO9 = _constant([0.0] * 9)
_UNKNOWN9 = _constant([-1.0] + [0.0] * 8)      # covariance[0] = -1: the field is not known


def _split_s(t_s: float) -> Tuple[int, int]:
    """Return float seconds (>= 0) as ``(sec, nanosec)``, as ``sec_to_stamp`` always did."""
    t_s = max(0.0, float(t_s))
    sec = int(math.floor(t_s))
    nsec = int(round((t_s - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return sec, nsec


# ----- the builders: slots set directly ---------------------------------------------------

def _time_of(sec: int, nsec: int) -> Time:
    m = _new(Time)
    m._check_fields = False
    m._sec = sec
    m._nanosec = nsec
    return m


def _time_fast(t_s: float) -> Time:
    return _time_of(*_split_s(t_s))


def _xyz(cls: Any, x: float, y: float, z: float) -> Any:
    """Return a ``Vector3``, ``Point32`` or ``Quaternion`` (``cls``) with x, y, z set."""
    m = _new(cls)
    m._check_fields = False
    m._x = float(x)
    m._y = float(y)
    m._z = float(z)
    return m


def _vector3_fast(x: float, y: float, z: float) -> Vector3:
    return _xyz(Vector3, x, y, z)


def _quaternion_fast(w: float, x: float, y: float, z: float) -> Quaternion:
    m = _xyz(Quaternion, x, y, z)
    m._w = float(w)
    return m


def _header_fast(stamp: Time, frame_id: str) -> Header:
    m = _new(Header)
    m._check_fields = False
    m._stamp = stamp
    m._frame_id = str(frame_id)
    return m


def _vector3_stamped_fast(stamp: Time, frame_id: str, x: float, y: float,
                          z: float) -> Vector3Stamped:
    m = _new(Vector3Stamped)
    m._check_fields = False
    m._header = _header_fast(stamp, frame_id)
    m._vector = _vector3_fast(x, y, z)
    return m


def _imu_fast(stamp: Time, frame_id: str, q_wxyz: Sequence[float], omega: Sequence[float],
              omega_known: bool) -> Imu:
    m = _new(Imu)
    m._check_fields = False
    m._header = _header_fast(stamp, frame_id)
    m._orientation = _quaternion_fast(q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3])
    m._orientation_covariance = _ZERO9
    m._angular_velocity = _vector3_fast(omega[0], omega[1], omega[2])
    m._angular_velocity_covariance = _ZERO9 if omega_known else _UNKNOWN9
    m._linear_acceleration = _vector3_fast(0.0, 0.0, 0.0)
    m._linear_acceleration_covariance = _UNKNOWN9
    return m


def _polygon_stamped_fast(header: Header, points_xy: Iterable[Sequence[float]]
                          ) -> PolygonStamped:
    poly = _new(Polygon)
    poly._check_fields = False
    poly._points = [_xyz(Point32, p[0], p[1], 0.0) for p in points_xy]
    m = _new(PolygonStamped)
    m._check_fields = False
    m._header = header
    m._polygon = poly
    return m


CDR_LE = b'\x00\x01'                   # the encapsulation of little-endian plain CDR (XCDR1)
_HEAD = struct.Struct('<iII')            # stamp sec, nanosec; the frame id's length with its NUL
_SIX = struct.Struct('<6d')              # force x y z, torque x y z


def _wrench_stamped_cdr_fast(data: bytes) -> Optional[WrenchStamped]:
    """Return the ``WrenchStamped`` of little-endian CDR ``data``, None where it is not one.

    Offsets count from the end of the 4-byte encapsulation, as CDR aligns: the 8-byte
    doubles follow the frame id (its length includes the NUL) padded to a multiple of 8.
    """
    if len(data) < 16 or data[:2] != CDR_LE:
        return None
    sec, nsec, n = _HEAD.unpack_from(data, 4)
    end = 16 + n
    off = end + (-(end - 4)) % 8
    if n < 1 or len(data) < off + 48 or data[end - 1] != 0:
        return None
    try:
        frame_id = data[16:end - 1].decode('utf-8')
    except UnicodeDecodeError:
        return None
    fx, fy, fz, tx, ty, tz = _SIX.unpack_from(data, off)
    wrench = _new(Wrench)
    wrench._check_fields = False
    wrench._force = _xyz(Vector3, fx, fy, fz)
    wrench._torque = _xyz(Vector3, tx, ty, tz)
    m = _new(WrenchStamped)
    m._check_fields = False
    m._header = _header_fast(_time_of(sec, nsec), frame_id)
    m._wrench = wrench
    return m


def _wrench_stamped_cdr(data: bytes) -> WrenchStamped:
    """Decode ``data`` (:func:`_wrench_stamped_cdr_fast`, else ``deserialize_message``)."""
    msg = _wrench_stamped_cdr_fast(data)
    return deserialize_message(data, WrenchStamped) if msg is None else msg


# ----- the same through the generated constructors (the reference, and the fallback) -----

def _time_ref(t_s: float) -> Time:
    sec, nsec = _split_s(t_s)
    return Time(sec=sec, nanosec=nsec)


def _vector3_ref(x: float, y: float, z: float) -> Vector3:
    return Vector3(x=float(x), y=float(y), z=float(z))


def _quaternion_ref(w: float, x: float, y: float, z: float) -> Quaternion:
    return Quaternion(w=float(w), x=float(x), y=float(y), z=float(z))


def _header_ref(stamp: Time, frame_id: str) -> Header:
    return Header(stamp=stamp, frame_id=str(frame_id))


def _vector3_stamped_ref(stamp: Time, frame_id: str, x: float, y: float,
                         z: float) -> Vector3Stamped:
    return Vector3Stamped(header=_header_ref(stamp, frame_id), vector=_vector3_ref(x, y, z))


def _imu_ref(stamp: Time, frame_id: str, q_wxyz: Sequence[float], omega: Sequence[float],
             omega_known: bool) -> Imu:
    msg = Imu()
    msg.header = _header_ref(stamp, frame_id)
    msg.orientation = _quaternion_ref(q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3])
    msg.angular_velocity = _vector3_ref(omega[0], omega[1], omega[2])
    msg.angular_velocity_covariance[0] = 0.0 if omega_known else -1.0
    msg.linear_acceleration_covariance[0] = -1.0
    return msg


def _polygon_stamped_ref(header: Header, points_xy: Iterable[Sequence[float]]
                         ) -> PolygonStamped:
    out = PolygonStamped()
    out.header = header
    out.polygon.points = [Point32(x=float(p[0]), y=float(p[1]), z=0.0) for p in points_xy]
    return out


# ----- checked once: the fast builder where it gives the constructor's message ------------

def _samples() -> Sequence[Tuple[str, Callable, Callable, Tuple]]:
    t = _time_ref(1797869800.123456789)
    return (
        ('time', _time_fast, _time_ref, (1797869800.999999999,)),
        ('vector3', _vector3_fast, _vector3_ref, (1.5, -2.25, 1e-300)),
        ('quaternion', _quaternion_fast, _quaternion_ref, (0.9, 0.1, -0.2, 0.3)),
        ('header', _header_fast, _header_ref, (t, 'camera_optical')),
        ('vector3_stamped', _vector3_stamped_fast, _vector3_stamped_ref,
         (t, 'world', 0.1, -14.7, 3.0)),
        ('imu', _imu_fast, _imu_ref, (t, 'base_link', (0.9, 0.1, -0.2, 0.3), (0.01, -0.5, 2.0),
                                      False)),
        ('imu_known', _imu_fast, _imu_ref, (t, 'base_link', (1.0, 0.0, 0.0, 0.0),
                                            (0.0, 0.0, 0.0), True)),
        ('polygon_stamped', _polygon_stamped_fast, _polygon_stamped_ref,
         (_header_ref(t, 'camera_optical'), [(1.5, 2.5), (640.25, 2.0), (3.0, 479.5),
                                             (0.0, 0.0)])),
    )


def same_as_constructor(fast: Callable, ref: Callable, args: Tuple) -> bool:
    """Return True when ``fast(*args)`` is ``ref(*args)``'s message: ``==`` and its CDR bytes."""
    try:
        a, b = fast(*args), ref(*args)
        return a == b and serialize_message(a) == serialize_message(b)
    except Exception:  # noqa: BLE001 (any failure: not the same; the constructors are used)
        return False


def _wrench_samples() -> Sequence[WrenchStamped]:
    """Wrenches whose frame ids take every padding before the doubles (0-7 bytes)."""
    out = []
    for k, frame_id in enumerate(['', 'w', 'ft', 'abc', 'tool', 'world', 'sensor', 'ft_link',
                                  'ft_sensor', 'cap\u00e9']):
        out.append(WrenchStamped(
            header=Header(stamp=Time(sec=1797869800 + k, nanosec=123456789 + k),
                          frame_id=frame_id),
            wrench=Wrench(force=Vector3(x=1.5 * k, y=-14.7, z=1e-300),
                          torque=Vector3(x=-0.0, y=2.0 ** -20, z=-3.25e7))))
    return out


def same_as_deserialized(decode: Callable[[bytes], Any], msgs: Sequence[Any]) -> bool:
    """Return True when ``decode`` gives ``deserialize_message``'s message for each of ``msgs``."""
    try:
        for msg in msgs:
            data = serialize_message(msg)
            a, b = decode(data), deserialize_message(data, type(msg))
            if type(a) is not type(b) or a != b or serialize_message(a) != data:
                return False
        return True
    except Exception:  # noqa: BLE001 (any failure: not the same; deserialize_message is used)
        return False


ENABLE_ENV = 'UAM_FAST_MSGS'
_ENABLED = os.environ.get(ENABLE_ENV, '1').strip().lower() not in ('0', 'false', 'off', 'no')
FAST = _ENABLED and all(same_as_constructor(fast, ref, args) for _, fast, ref, args in _samples())
FAST_DECODE = _ENABLED and same_as_deserialized(_wrench_stamped_cdr_fast, _wrench_samples())
_DECODERS: Dict[Any, Callable[[bytes], Any]] = \
    {WrenchStamped: _wrench_stamped_cdr} if FAST_DECODE else {}


def cdr_decoder(msg_type: Any) -> Optional[Callable[[bytes], Any]]:
    """Return the decoder of ``msg_type``'s CDR bytes into its message, None where there is none.

    None also with ``UAM_FAST_MSGS=0`` or where the decoder differs from
    ``deserialize_message`` (checked at import); the caller then deserializes.
    """
    return _DECODERS.get(msg_type)


if FAST:
    time_msg, vector3, quaternion, header = _time_fast, _vector3_fast, _quaternion_fast, \
        _header_fast
    vector3_stamped, imu, polygon_stamped = _vector3_stamped_fast, _imu_fast, \
        _polygon_stamped_fast
else:                                  # UAM_FAST_MSGS=0, or another rosidl generator
    time_msg, vector3, quaternion, header = _time_ref, _vector3_ref, _quaternion_ref, \
        _header_ref
    vector3_stamped, imu, polygon_stamped = _vector3_stamped_ref, _imu_ref, \
        _polygon_stamped_ref

__all__ = ['CDR_LE', 'cdr_decoder', 'ENABLE_ENV', 'FAST', 'FAST_DECODE', 'header', 'imu',
           'polygon_stamped', 'quaternion', 'same_as_constructor', 'same_as_deserialized',
           'time_msg', 'vector3', 'vector3_stamped']
