"""Tests of teach-and-repeat: Teacher, TaughtTrajectory files, uam-teach from a bag."""

import math
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores

from uam_bag.writer import BagWriter
from uam_common.errors import ConfigError
from uam_control.teach import (load_trajectory, TaughtTrajectory, TeachConfig, Teacher, TeachError,
                               TrajectoryFileError)
from uam_sim.eval import teach_cli

STORE = get_typestore(Stores.ROS2_JAZZY)
V3S = 'geometry_msgs/msg/Vector3Stamped'


def truth(t: np.ndarray) -> np.ndarray:
    """Return the paper's sliding reference (Table I), q* = [0.05 t - 0.1, 0.1 sin t, 0.35]."""
    t = np.asarray(t, dtype=float)
    return np.stack([0.05 * t - 0.1, 0.1 * np.sin(t), 0.35 + 0.0 * t], axis=-1)


def truth_dot(t: np.ndarray) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    return np.stack([0.05 + 0.0 * t, 0.1 * np.cos(t), 0.0 * t], axis=-1)


def camera_samples(rng, duration_s=8.0, noise_m=0.0005, t0=1000.0):
    """Irregular ~30 Hz camera stamps (jitter +-5 ms) and noisy q."""
    dt = rng.uniform(0.028, 0.038, int(duration_s / 0.028) + 10)
    t = t0 + np.concatenate([[0.0], np.cumsum(dt)])
    t = t[t <= t0 + duration_s]
    q = truth(t - t0) + rng.normal(0.0, noise_m, (t.size, 3))
    return t, q


def max_error(traj, t0_offset, n=800, trim_s=0.0):
    ts = np.linspace(trim_s, traj.duration_s - trim_s, n)
    got = np.array([traj.sample(t)[0] for t in ts])
    return float(np.max(np.abs(got - truth(ts + t0_offset))))


def test_teacher_reproduces_known_trajectory_within_1mm():
    rng = np.random.default_rng(0)
    t, q = camera_samples(rng)
    teacher = Teacher(TeachConfig(rate_hz=50.0))
    for ti, qi in zip(t, q):
        assert teacher.add(ti, qi)
    traj = teacher.finish(a_star=7.9e3, z_star=0.35, source='unit test')
    assert traj.rate_hz == 50.0
    np.testing.assert_allclose(np.diff(traj.t_s), 0.02, atol=1e-12)
    assert traj.duration_s == pytest.approx(t[-1] - t[0], abs=0.02)
    assert max_error(traj, 0.0) < 1e-3
    # Derivatives for the feed-forward: q*_dot within 1 cm/s away from the ends.
    ts = np.linspace(0.5, traj.duration_s - 0.5, 200)
    qd = np.array([traj.sample(x)[1] for x in ts])
    assert np.max(np.abs(qd - truth_dot(ts))) < 0.01
    qdd = np.array([traj.sample(x)[2] for x in ts])
    expected_qdd = np.stack([0 * ts, -0.1 * np.sin(ts), 0 * ts], axis=-1)
    assert np.max(np.abs(qdd - expected_qdd)) < 0.05


def test_teacher_rejects_nan_and_out_of_order_with_counters():
    teacher = Teacher()
    assert teacher.add(1.0, [0.0, 0.0, 0.3])
    assert not teacher.add(float('nan'), [0.0, 0.0, 0.3])
    assert not teacher.add(1.1, [0.0, math.inf, 0.3])
    assert not teacher.add(1.1, [0.0, 'x', 0.3])
    assert not teacher.add(0.9, [0.0, 0.0, 0.3])
    assert not teacher.add(1.0, [0.0, 0.0, 0.3])
    assert teacher.add(1.2, [0.0, 0.0, 0.3])
    assert teacher.n_samples == 2
    assert teacher.rejected_nan == 3
    assert teacher.rejected_order == 2
    teacher.reset()
    assert teacher.n_samples == 0 and teacher.rejected_nan == 0


def test_teacher_too_short_raises():
    teacher = Teacher(TeachConfig(min_duration_s=1.0))
    for k in range(10):
        teacher.add(0.05 * k, [0.0, 0.0, 0.3])
    with pytest.raises(TeachError, match='need at least 1.0 s'):
        teacher.finish()
    with pytest.raises(TeachError, match='samples'):
        Teacher().finish()


def test_sample_clamps_with_zero_derivatives_beyond_the_ends():
    t = np.linspace(0.0, 2.0, 101)
    traj = TaughtTrajectory(t, truth(t))
    for t_s in (-1.0, 0.0):
        q, qd, qdd = traj.sample(t_s)
        np.testing.assert_allclose(q, truth(0.0))
        np.testing.assert_array_equal(qd, np.zeros(3))
        np.testing.assert_array_equal(qdd, np.zeros(3))
    q, qd, qdd = traj.sample(5.0)
    np.testing.assert_allclose(q, truth(2.0))
    np.testing.assert_array_equal(qd, np.zeros(3))
    q, qd, qdd = traj.sample(1.0)
    assert q.shape == qd.shape == qdd.shape == (3,)
    np.testing.assert_allclose(q, truth(1.0), atol=1e-6)
    np.testing.assert_allclose(qd, truth_dot(1.0), atol=1e-4)


@pytest.mark.parametrize('suffix', ['.yaml', '.csv'])
def test_save_load_round_trip(tmp_path, suffix):
    rng = np.random.default_rng(1)
    t, q = camera_samples(rng, duration_s=3.0)
    teacher = Teacher()
    for ti, qi in zip(t, q):
        teacher.add(ti, qi)
    traj = teacher.finish(a_star=7902.0, z_star=0.35, source='round trip')
    path = traj.save(tmp_path / f'traj{suffix}')
    back = load_trajectory(path)
    np.testing.assert_allclose(back.t_s, traj.t_s, atol=1e-6)
    np.testing.assert_allclose(back.q, traj.q, atol=1e-8)
    np.testing.assert_allclose(back.q_dot, traj.q_dot, atol=1e-5)
    assert back.a_star == 7902.0 and back.z_star == 0.35
    assert back.source == 'round trip'
    assert back.rate_hz == 50.0


def _write_csv(path: Path, header: str, rows) -> Path:
    path.write_text(header + '\n' + '\n'.join(rows) + '\n', encoding='utf-8')
    return path


@pytest.mark.parametrize('header, rows, problem', [
    ('t,qx,qy', ['0,0,0', '1,0,0', '2,0,0'], 'missing column.*qz'),
    ('t,qx,qy,qz', ['0,0,0,0.3', '2,0,0,0.3', '1,0,0,0.3'], 'not strictly increasing at row 3'),
    ('t,qx,qy,qz', ['0,0,0,0.3', '1,nan,0,0.3', '2,0,0,0.3'], 'column qx row 2.*NaN'),
    ('t,qx,qy,qz', ['0,0,0,0.3', '1,0,0,0.3'], 'too short'),
    ('t,qx,qy,qz', ['0,0,0,0.3', '1,abc,0,0.3', '2,0,0,0.3'], 'not a number'),
    ('t,qx,qy,qz', ['0,0,0,0.3', '1,0,0', '2,0,0,0.3'], 'line 3'),
])
def test_bad_csv_is_a_clear_error_naming_the_file(tmp_path, header, rows, problem):
    path = _write_csv(tmp_path / 'bad.csv', header, rows)
    with pytest.raises(TrajectoryFileError, match=problem) as info:
        load_trajectory(path)
    assert str(path) in str(info.value)


def test_bad_yaml_files(tmp_path):
    missing = tmp_path / 'missing.yaml'
    missing.write_text('trajectory: {t: [0, 1, 2], qx: [0, 0, 0], qz: [0, 0, 0]}\n')
    with pytest.raises(TrajectoryFileError, match='missing column.*qy'):
        load_trajectory(missing)
    nan = tmp_path / 'nan.yaml'
    nan.write_text('trajectory: {t: [0, 1, 2], qx: [0, .nan, 0], qy: [0, 0, 0], '
                   'qz: [0, 0, 0]}\n')
    with pytest.raises(TrajectoryFileError, match='NaN'):
        load_trajectory(nan)
    garbage = tmp_path / 'garbage.yaml'
    garbage.write_text('[1, 2\n')
    with pytest.raises(TrajectoryFileError, match='not valid YAML'):
        load_trajectory(garbage)
    with pytest.raises(TrajectoryFileError, match='does not exist'):
        load_trajectory(tmp_path / 'nope.yaml')
    with pytest.raises(TrajectoryFileError, match='unknown extension'):
        load_trajectory(tmp_path / 'traj.txt')
    bad_star = tmp_path / 'star.yaml'
    bad_star.write_text('a_star: -3\ntrajectory: {t: [0, 1, 2], qx: [0, 0, 0], '
                        'qy: [0, 0, 0], qz: [0, 0, 0]}\n')
    with pytest.raises(TrajectoryFileError, match='a_star'):
        load_trajectory(bad_star)


@pytest.mark.parametrize('field, value', [
    ('rate_hz', 0.0), ('rate_hz', float('nan')), ('smoothing_window_s', -1.0),
    ('poly_order', 7), ('min_duration_s', -0.1)])
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ConfigError, match=field):
        TeachConfig(**{field: value})


def _teaching_bag(path: Path, rng, duration_s=6.0, t0=1000.0) -> np.ndarray:
    """Write a bag of q samples on /image_moments; return their stamps."""
    t, q = camera_samples(rng, duration_s=duration_s, t0=t0)
    cls = STORE.types[V3S]
    header_cls = STORE.types['std_msgs/msg/Header']
    time_cls = STORE.types['builtin_interfaces/msg/Time']
    vec_cls = STORE.types['geometry_msgs/msg/Vector3']
    with BagWriter(path) as writer:
        conn = writer.add_topic('/image_moments', V3S)
        for ti, qi in zip(t, q):
            sec = int(ti)
            stamp = time_cls(sec=sec, nanosec=int(round((ti - sec) * 1e9)))
            msg = cls(header=header_cls(stamp=stamp, frame_id='virtual_camera'),
                      vector=vec_cls(x=qi[0], y=qi[1], z=qi[2]))
            # Receive times lag the stamps, as in a real graph.
            writer.write(conn, int(ti * 1e9) + 20_000_000, STORE.serialize_cdr(msg, V3S))
    return t


def test_uam_teach_from_bag_reproduces_trajectory(tmp_path):
    rng = np.random.default_rng(2)
    bag = tmp_path / 'teach_bag'
    stamps = _teaching_bag(bag, rng) - 1000.0
    out = tmp_path / 'traj.yaml'
    rc = teach_cli.main(['--from-bag', str(bag), '-o', str(out), '--rate', '50',
                         '--params', str(Path(__file__).parents[1] / 'config'
                                         / 'image_moments.yaml')])
    assert rc == 0
    traj = load_trajectory(out)
    assert traj.z_star == 0.35
    assert traj.a_star == pytest.approx(2 * 220.0 ** 2 * 0.1 ** 2 / 0.35 ** 2)
    assert 'teach_bag' in traj.source
    assert max_error(traj, 0.0) < 1e-3

    # A window of the flight: starts 1 s in, lasts 3 s.
    out2 = tmp_path / 'part.csv'
    assert teach_cli.main(['--from-bag', str(bag), '-o', str(out2), '--start', '1',
                           '--end', '4']) == 0
    part = load_trajectory(out2)
    assert part.duration_s == pytest.approx(3.0, abs=0.05)
    first = float(stamps[stamps >= 1.0][0])  # the window starts at the first sample >= 1 s
    assert max_error(part, first) < 1e-3


def test_uam_teach_errors_are_one_line(tmp_path):
    proc = subprocess.run(
        [sys.executable, '-m', 'uam_sim.eval.teach_cli', '--from-bag', str(tmp_path / 'nope'),
         '-o', str(tmp_path / 'x.yaml')], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert 'Traceback' not in proc.stderr
    assert 'does not exist' in proc.stderr and 'nope' in proc.stderr
    bag = tmp_path / 'b'
    _teaching_bag(bag, np.random.default_rng(3), duration_s=1.0)
    assert teach_cli.main(['--from-bag', str(bag), '-o', str(tmp_path / 'x.txt')]) == 2
    assert teach_cli.main(['--from-bag', str(bag), '-o', str(tmp_path / 'x.yaml'),
                           '--topic', 'other']) == 2
    assert teach_cli.main(['--from-bag', str(bag), '-o', str(tmp_path / 'x.yaml'),
                           '--start', '5']) == 2
