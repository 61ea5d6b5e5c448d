"""ENU/FLU <-> NED/FRD conversions and the thrust model of the MAVLink bridge."""

import math

import numpy as np
import pytest

from uam_bridge.frames import (D_FLU_FRD, enu_to_ned, flu_to_frd, FrameError, frd_to_flu,
                               ned_to_enu, quat_enu_flu_to_ned_frd, quat_ned_frd_to_enu_flu,
                               T_NED_ENU)
from uam_common.errors import ConfigError
from uam_common.geometry import quat_to_rot, rot_to_quat, rot_x, rot_y, rot_z, rot_zyx
from uam_common.thrust_model import ThrustModel

C45, S45 = math.cos(math.pi / 4), math.sin(math.pi / 4)
C15, S15 = math.cos(math.radians(15)), math.sin(math.radians(15))
C10, S10 = math.cos(math.radians(10)), math.sin(math.radians(10))
R2 = math.sqrt(2.0)

# (name, q_enu_flu, q_ned_frd) worked by hand: the FLU body heading east in ENU (level) is
# the FRD body yawed +90 deg in NED; FLU roll +30 (left side up) is FRD roll +30 (right side
# down); FLU pitch -20 (nose up) is FRD pitch +20 (nose up).
HAND_CASES = [
    ('level', [1.0, 0.0, 0.0, 0.0], [1 / R2, 0.0, 0.0, 1 / R2]),
    ('yaw 90 (north)', [C45, 0.0, 0.0, S45], [1.0, 0.0, 0.0, 0.0]),
    ('roll 30', [C15, S15, 0.0, 0.0], [C15 / R2, S15 / R2, S15 / R2, C15 / R2]),
    ('pitch -20', [C10, 0.0, -S10, 0.0], [C10 / R2, -S10 / R2, S10 / R2, C10 / R2]),
]


def _same_rotation(q_a, q_b):
    np.testing.assert_allclose(quat_to_rot(q_a), quat_to_rot(q_b), atol=1e-12)


@pytest.mark.parametrize('name,q_enu,q_ned', HAND_CASES, ids=[c[0] for c in HAND_CASES])
def test_hand_worked_quaternions_both_directions(name, q_enu, q_ned):
    _same_rotation(quat_enu_flu_to_ned_frd(q_enu), q_ned)
    _same_rotation(quat_ned_frd_to_enu_flu(q_ned), q_enu)


def test_hand_cases_match_euler_angles_in_ned():
    # Roll 30 deg in ENU/FLU is Rz(90) Rx(30) in NED/FRD; pitch -20 is Rz(90) Ry(+20).
    r = quat_to_rot(quat_enu_flu_to_ned_frd(rot_to_quat(rot_x(math.radians(30)))))
    np.testing.assert_allclose(r, rot_z(math.pi / 2) @ rot_x(math.radians(30)), atol=1e-12)
    r = quat_to_rot(quat_enu_flu_to_ned_frd(rot_to_quat(rot_y(math.radians(-20)))))
    np.testing.assert_allclose(r, rot_z(math.pi / 2) @ rot_y(math.radians(20)), atol=1e-12)


def test_quaternion_formula_equals_change_of_basis_matrices():
    rng = np.random.default_rng(0)
    for _ in range(200):
        a, b, c = rng.uniform(-math.pi, math.pi, 3)
        r_enu_flu = rot_zyx(a, b / 2, c)
        q_ned = quat_enu_flu_to_ned_frd(rot_to_quat(r_enu_flu))
        np.testing.assert_allclose(quat_to_rot(q_ned), T_NED_ENU @ r_enu_flu @ D_FLU_FRD,
                                   atol=1e-10)
        back = quat_ned_frd_to_enu_flu(q_ned)
        np.testing.assert_allclose(quat_to_rot(back), r_enu_flu, atol=1e-10)
        assert back[0] >= 0.0 and q_ned[0] >= 0.0
        assert abs(np.linalg.norm(q_ned) - 1.0) < 1e-12


def test_vector_conversions():
    v = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(enu_to_ned(v), [2.0, 1.0, -3.0])
    np.testing.assert_allclose(ned_to_enu(enu_to_ned(v)), v)
    np.testing.assert_allclose(flu_to_frd(v), [1.0, -2.0, -3.0])
    np.testing.assert_allclose(frd_to_flu(flu_to_frd(v)), v)
    np.testing.assert_allclose(enu_to_ned(v), T_NED_ENU @ v)


@pytest.mark.parametrize('bad', [[1.0, 0.0, 0.0], [np.nan, 0, 0, 1], [0, 0, 0, 0]])
def test_bad_quaternions_raise(bad):
    with pytest.raises(FrameError, match='q_enu_flu'):
        quat_enu_flu_to_ned_frd(bad)


def test_bad_vector_raises():
    with pytest.raises(FrameError, match='v_flu'):
        flu_to_frd([1.0, np.inf, 0.0])


@pytest.mark.parametrize('model', ['linear', 'quadratic'])
def test_thrust_model_round_trip_and_hover(model):
    tm = ThrustModel(mass_kg=1.5, hover_thrust=0.4, model=model)
    u, clamped = tm.to_normalized(1.5 * 9.81)
    assert u == pytest.approx(0.4) and not clamped
    for f in np.linspace(0.0, tm.max_thrust_n, 25):
        u, clamped = tm.to_normalized(f)
        assert 0.0 <= u <= 1.0 and not clamped
        assert tm.to_newton(u) == pytest.approx(f, rel=1e-9, abs=1e-12)


def test_thrust_model_shapes_and_clamps():
    lin = ThrustModel(mass_kg=2.0, hover_thrust=0.5, model='linear')
    quad = ThrustModel(mass_kg=2.0, hover_thrust=0.5, model='quadratic')
    w = 2.0 * 9.81
    assert lin.to_normalized(0.5 * w)[0] == pytest.approx(0.25)
    assert quad.to_normalized(0.25 * w)[0] == pytest.approx(0.25)
    assert lin.max_thrust_n == pytest.approx(2 * w)
    assert quad.max_thrust_n == pytest.approx(4 * w)
    assert lin.to_normalized(10 * w) == (1.0, True)
    assert lin.to_normalized(-1.0) == (0.0, True)
    assert lin.to_normalized(float('nan')) == (0.0, True)
    assert lin.to_newton(2.0) == pytest.approx(2 * w)


@pytest.mark.parametrize('kwargs,field', [
    (dict(mass_kg=0.0), 'mass_kg'),
    (dict(mass_kg=1.0, hover_thrust=1.2), 'hover_thrust'),
    (dict(mass_kg=1.0, model='cubic'), 'model'),
    (dict(mass_kg=float('nan')), 'mass_kg'),
])
def test_thrust_model_validation(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        ThrustModel(**kwargs)


def _bits(values):
    """Return the IEEE bits of float values (0.0 and -0.0 differ)."""
    return np.asarray(values, dtype=np.float64).view(np.int64)


def test_float_quaternion_path_is_bit_identical_to_numpy_for_float32_inputs():
    """quat_ned_frd_to_enu_flu_floats (the bridge's per-sample path) == the numpy function."""
    from uam_common.fcu.frames import quat_ned_frd_to_enu_flu_floats, quat_norm4
    rng = np.random.default_rng(20)
    q = rng.normal(size=(200_000, 4)) * rng.uniform(0.3, 3.0, size=(200_000, 1))
    q[:1000, 1:] = 0.0                             # exact axes and signed zeros
    q[1000:2000, 0] = -0.0
    q[2000:3000] = -q[2000:3000]
    q = q.astype(np.float32).astype(np.float64)    # MAVLink carries float32
    for row in q:
        a, b, c, d = (float(x) for x in row)
        assert quat_norm4(a, b, c, d) == float(np.linalg.norm(row))
        assert (_bits(quat_ned_frd_to_enu_flu_floats(a, b, c, d))
                == _bits(quat_ned_frd_to_enu_flu(row))).all(), row
    with pytest.raises(FrameError):
        quat_ned_frd_to_enu_flu_floats(math.nan, 0.0, 0.0, 1.0)
    with pytest.raises(FrameError):
        quat_ned_frd_to_enu_flu_floats(0.0, 0.0, 0.0, 0.0)


def test_attitude_samples_of_the_link_are_those_of_the_numpy_path():
    """ATTITUDE_QUATERNION through BridgeLink._handle, against the numpy conversion it had."""
    from uam_bridge.link import BridgeLink, LinkConfig
    from uam_bridge.mav import mavlink

    class _Conn:
        mav = None

        def recv(self, n):
            return b''

    link = BridgeLink(LinkConfig(), ThrustModel(mass_kg=1.5, hover_thrust=0.5), conn=_Conn())
    mav = mavlink.MAVLink(None)
    rng = np.random.default_rng(21)
    for i in range(20_000):
        q = rng.normal(size=4)
        q *= rng.uniform(0.4, 2.0) / np.linalg.norm(q)     # some below the 0.5 floor
        w = rng.normal(size=3) * 3.0
        if i % 7 == 0:
            w[i % 3] = 0.0
        msg = mav.decode(bytearray(mavlink.MAVLink_attitude_quaternion_message(
            i, *q, *w, [0.0] * 4).pack(mav)))   # float32 on the wire, as from an autopilot
        got = link._handle(msg, 1.0)
        q_np = np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float)
        w_np = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=float)
        if not np.linalg.norm(q_np) > 0.5:          # the numpy path's refusal
            assert got is None
            continue
        assert (_bits(got.q_enu_flu) == _bits(quat_ned_frd_to_enu_flu(q_np))).all()
        assert (_bits(got.omega_flu) == _bits(frd_to_flu(w_np))).all()
        assert got.q_enu_flu.dtype == got.omega_flu.dtype == np.float64
    corrupt = link.rx.corrupt
    for bad in ([math.nan, 0.0, 0.0, 1.0], [0.1, 0.1, 0.1, 0.1]):   # not finite, norm 0.2
        msg = mav.decode(bytearray(mavlink.MAVLink_attitude_quaternion_message(
            1, *bad, 0.0, 0.0, 0.0, [0.0] * 4).pack(mav)))
        assert link._handle(msg, 1.0) is None
    assert link.rx.corrupt == corrupt + 2
