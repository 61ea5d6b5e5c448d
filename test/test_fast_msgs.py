"""``uam_common.ros.fast_msgs``: the per-frame messages equal the constructors', byte for byte."""

import math
import os
import random
import struct
import subprocess
import sys

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Vector3, Wrench, WrenchStamped
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu
from std_msgs.msg import Header

from uam_common.ros import fast_msgs
from uam_common.ros.conversions import array_to_quaternion, array_to_vector3, sec_to_stamp

RNG = random.Random(20)


def _f(scale=100.0):
    return RNG.uniform(-scale, scale)


def _stamp_ref(t_s):
    """``sec_to_stamp`` as it was written before the fast builders."""
    t_s = max(0.0, float(t_s))
    sec = int(math.floor(t_s))
    nsec = int(round((t_s - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return Time(sec=sec, nanosec=nsec)


def _same(a, b):
    assert type(a) is type(b)
    assert a == b
    assert serialize_message(a) == serialize_message(b)


def test_the_fast_builders_are_in_use_here():
    assert fast_msgs.FAST
    assert fast_msgs.imu is fast_msgs._imu_fast


def test_uam_fast_msgs_0_takes_the_constructors():
    code = ('from uam_common.ros import fast_msgs as m; '
            'from geometry_msgs.msg import WrenchStamped; '
            'assert not m.FAST and m.imu is m._imu_ref and m.time_msg is m._time_ref; '
            'assert not m.FAST_DECODE and m.cdr_decoder(WrenchStamped) is None')
    env = dict(os.environ, UAM_FAST_MSGS='0')
    subprocess.run([sys.executable, '-c', code], env=env, check=True, timeout=60)


@pytest.mark.parametrize('t_s', [0.0, -3.0, 0.9999999999, 1.5, 1797869800.123456789,
                                 1797869800.9999999996, 2.0 ** 31 - 1.0])
def test_stamps_as_before(t_s):
    _same(sec_to_stamp(t_s), _stamp_ref(t_s))


def test_random_messages_equal_the_constructors_and_their_bytes():
    for _ in range(300):
        t_s = RNG.uniform(0.0, 2.0e9)
        stamp = _stamp_ref(t_s)
        _same(fast_msgs.time_msg(t_s), stamp)
        v = (_f(), _f(1e-3), _f(1e6))
        _same(array_to_vector3(v), Vector3(x=v[0], y=v[1], z=v[2]))
        q = (_f(1.0), _f(1.0), _f(1.0), _f(1.0))
        _same(array_to_quaternion(q), fast_msgs._quaternion_ref(*q))
        _same(fast_msgs.vector3_stamped(stamp, 'world', *v),
              fast_msgs._vector3_stamped_ref(stamp, 'world', *v))
        known = RNG.random() < 0.5
        _same(fast_msgs.imu(stamp, 'base_link', q, v, known),
              fast_msgs._imu_ref(stamp, 'base_link', q, v, known))
        header = fast_msgs._header_ref(stamp, 'camera_optical')
        points = [(RNG.uniform(0, 640), RNG.uniform(0, 480)) for _ in range(4)]
        _same(fast_msgs.polygon_stamped(header, points),
              fast_msgs._polygon_stamped_ref(header, points))


def test_an_imu_as_the_bridge_publishes_it():
    msg = fast_msgs.imu(sec_to_stamp(12.25), 'base_link', (1.0, 0.0, 0.0, 0.0),
                        (0.1, 0.2, 0.3), False)
    back = deserialize_message(serialize_message(msg), Imu)
    assert back.header.frame_id == 'base_link' and back.header.stamp.nanosec == 250_000_000
    assert back.angular_velocity_covariance[0] == -1.0        # not known
    assert back.linear_acceleration_covariance[0] == -1.0     # never known
    assert back.orientation.w == 1.0 and back.angular_velocity.z == 0.3


def test_the_shared_constant_arrays_cannot_be_changed():
    a = fast_msgs.imu(sec_to_stamp(1.0), 'base_link', (1.0, 0.0, 0.0, 0.0), (0, 0, 0), True)
    b = fast_msgs.imu(sec_to_stamp(2.0), 'base_link', (1.0, 0.0, 0.0, 0.0), (0, 0, 0), True)
    assert a.orientation_covariance is b.orientation_covariance
    with pytest.raises(ValueError):
        a.orientation_covariance[0] = 1.0
    with pytest.raises(ValueError):
        b.linear_acceleration_covariance[0] = 0.0
    # a field set whole is the message's own, as for any message
    a.orientation_covariance = [1.0] * 9
    assert b.orientation_covariance[0] == 0.0


def test_a_builder_that_differs_from_the_constructor_is_not_taken():
    def wrong_frame(stamp, frame_id, x, y, z):
        return fast_msgs._vector3_stamped_fast(stamp, frame_id + '_', x, y, z)

    def half_built(x, y, z):
        m = object.__new__(Vector3)
        m._x = float(x)
        return m

    def raises(*_args):
        raise AttributeError('no such slot')

    stamp = _stamp_ref(5.0)
    assert fast_msgs.same_as_constructor(fast_msgs._vector3_stamped_fast,
                                         fast_msgs._vector3_stamped_ref,
                                         (stamp, 'world', 1.0, 2.0, 3.0))
    assert not fast_msgs.same_as_constructor(wrong_frame, fast_msgs._vector3_stamped_ref,
                                             (stamp, 'world', 1.0, 2.0, 3.0))
    assert not fast_msgs.same_as_constructor(half_built, fast_msgs._vector3_ref,
                                             (1.0, 2.0, 3.0))
    assert not fast_msgs.same_as_constructor(raises, fast_msgs._vector3_ref, (1.0, 2.0, 3.0))


def _wrench(frame_id, values, sec=1797869800, nanosec=5):
    f, t = values[:3], values[3:]
    return WrenchStamped(header=Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame_id),
                         wrench=Wrench(force=Vector3(x=f[0], y=f[1], z=f[2]),
                                       torque=Vector3(x=t[0], y=t[1], z=t[2])))


def test_the_wrench_decoder_gives_deserialize_messages_message():
    assert fast_msgs.FAST_DECODE
    decode = fast_msgs.cdr_decoder(WrenchStamped)
    assert decode is fast_msgs._wrench_stamped_cdr
    assert fast_msgs.cdr_decoder(Imu) is None
    letters = 'abz_/09\u00e9\u4e2d'
    for _ in range(300):
        frame_id = ''.join(RNG.choice(letters) for _ in range(RNG.randrange(0, 20)))
        values = [RNG.choice([_f(), _f(1e-6), _f(1e9), 0.0, -0.0, math.inf, -math.inf,
                              math.nan]) for _ in range(6)]
        msg = _wrench(frame_id, values, RNG.randrange(-2 ** 31, 2 ** 31),
                      RNG.randrange(0, 2 ** 32))
        data = serialize_message(msg)
        got, want = fast_msgs._wrench_stamped_cdr_fast(data), deserialize_message(data,
                                                                                  WrenchStamped)
        assert type(got) is WrenchStamped
        assert got.header == want.header
        assert serialize_message(got) == data            # nan and -0.0 too, bit for bit
        if not any(math.isnan(v) for v in values):
            assert got == want


def test_what_the_wrench_decoder_cannot_read_goes_to_deserialize_message():
    data = serialize_message(_wrench('ft_sensor', [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]))
    for bad in (data[:15], data[:-1], b'\x00\x00' + data[2:],       # short; big-endian CDR
                data[:12] + b'\x00\x00\x00\x00' + data[16:],        # a string without its NUL
                data[:16] + b'\xff' + data[17:]):                    # not UTF-8
        assert fast_msgs._wrench_stamped_cdr_fast(bad) is None
    # big-endian bytes of the same wrench: deserialize_message reads them as before
    be = bytearray(b'\x00\x00\x00\x00')
    sec, nsec, n = struct.unpack_from('<iII', data, 4)
    be += struct.pack('>iII', sec, nsec, n) + data[16:16 + n]
    be += bytes((-(len(be) - 4)) % 8) + struct.pack('>6d', 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert fast_msgs._wrench_stamped_cdr(bytes(be)) == deserialize_message(data, WrenchStamped)


def test_a_decoder_that_differs_from_deserialize_message_is_not_taken():
    samples = fast_msgs._wrench_samples()
    assert fast_msgs.same_as_deserialized(fast_msgs._wrench_stamped_cdr_fast, samples)

    def unaligned(data):            # the doubles read right after the frame id, unpadded
        n = struct.unpack_from('<I', data, 12)[0]
        m = fast_msgs._wrench_stamped_cdr_fast(data)
        m.wrench.force.x = struct.unpack_from('<d', data, 16 + n)[0]
        return m

    assert not fast_msgs.same_as_deserialized(unaligned, samples)
    assert not fast_msgs.same_as_deserialized(lambda data: WrenchStamped(), samples)
    assert not fast_msgs.same_as_deserialized(lambda data: None, samples)
