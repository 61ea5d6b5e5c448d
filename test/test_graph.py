"""The whole graph as separate processes over DDS on an isolated domain (``uam-graph``).

A short ``paper_sim`` (start near the stand-off, 4 s of sliding) flown through the bridge:
controller -> cmd/force -> mavlink_bridge -> MAVLink over UDP -> sim autopilot -> plant.
A listener on the graph's domain checks the mode sequence, the contact force while sliding
and the image error; afterwards no process of the run may be left. Then the whole
``paper_sim`` beside one competing busy process (its bag must still meet the RMSE bounds),
and one fault (``--fault stop:tag_detector:SLIDING+1:2``) judged by the run's summary.
"""

import math
import pathlib
import subprocess
import threading
import time

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from uam_common.geometry import quat_to_rot
from uam_common.ros.conversions import quaternion_to_array, vector3_to_array
from uam_common.ros.qos import LATCHED, RELIABLE
from uam_sim.bringup.client import GraphProcess, pid_alive
from uam_sim.bringup.short_scenario import write_short_paper_sim
from uam_sim.world.scenario import load_scenario
import yaml

WALL_LIMIT_S = 75.0


@pytest.fixture
def short_scenario(tmp_path) -> pathlib.Path:
    """paper_sim with a 5 cm stand-off, the start 4 cm from it and a 4 s slide."""
    return write_short_paper_sim(tmp_path)


class _Listener:
    """Collects mode, wrench, odometry and image error on the graph's domain (own thread)."""

    def __init__(self, domain: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('graph_test_listener', context=self.context)
        self.modes, self.wrenches, self.odoms, self.errors = [], [], [], []
        self.true_forces = []
        self.node.create_subscription(String, 'controller/mode', self._on_mode, LATCHED)
        self.node.create_subscription(WrenchStamped, 'contact_wrench', self._stamp(
            self.wrenches), RELIABLE)
        self.node.create_subscription(Odometry, 'ground_truth/odom', self._stamp(self.odoms),
                                      RELIABLE)
        self.node.create_subscription(Vector3Stamped, 'ground_truth/contact_force', self._stamp(
            self.true_forces), RELIABLE)
        self.node.create_subscription(Vector3Stamped, 'controller/error', self._stamp(
            self.errors), RELIABLE)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._run = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _stamp(self, sink):
        return lambda msg: sink.append((time.monotonic(), msg))

    def _on_mode(self, msg) -> None:
        self.modes.append((time.monotonic(), msg.data.split(':', 1)[0].strip()))

    def _spin(self) -> None:
        while self._run:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self._run = False
        self._thread.join(5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def sliding_forces(listener, r_v, t_a, t_b):
    """Return the contact force along the tool axis, N, received in [t_a, t_b] (monotonic).

    ``(measured, true)``: ``measured`` from ``contact_wrench`` (the sensor's noisy 100 Hz
    samples, rotated to W with the nearest ground-truth attitude), ``true`` from
    ``ground_truth/contact_force`` (the force on the blade, no sensor noise).
    """
    odom_t = np.array([t for t, _ in listener.odoms])
    measured = []
    for t, w in listener.wrenches:
        if not t_a <= t <= t_b or not len(odom_t):
            continue
        odom = listener.odoms[int(np.argmin(np.abs(odom_t - t)))][1]
        R = quat_to_rot(quaternion_to_array(odom.pose.pose.orientation))
        measured.append(float(-(r_v.T @ (R @ vector3_to_array(w.wrench.force)))[2]))
    true = [float(-(r_v.T @ vector3_to_array(m.vector))[2])
            for t, m in listener.true_forces if t_a <= t <= t_b]
    return np.asarray(measured), np.asarray(true)


def check_sliding_force(measured, true, h_star):
    """Assert the slide's force tracking: the force on the blade within 1 N of h*.

    99 % of the true samples within 1 N and none beyond 1.5 N, the sensor's RMS within
    0.5 N. Not every sample within 1 N: the short paper_sim flown headless (no timing, the
    same cores) peaks at 0.52-0.94 N over seeds 0-14 (issue 20, session 10), so a single
    100 Hz sensor sample of a graph run on a loaded machine went to 1.08 / 1.14 N (two runs of
    issue 20) with the rest of the slide as usual (p99 0.5-0.7 N measured beside a busy
    process).
    """
    assert len(measured) > 100 and len(true) > 100, ('force samples while sliding',
                                                     len(measured), len(true))
    err = np.abs(true - h_star)
    assert np.percentile(err, 99) <= 1.0, (np.percentile(err, 99), true.min(), true.max())
    assert err.max() <= 1.5, (err.max(), true.min(), true.max())
    assert np.sqrt(np.mean((measured - h_star) ** 2)) < 0.5


def _window(modes, name):
    """Return (t_start, t_end) of the first stay in mode ``name`` (end = inf if last)."""
    for i, (t, m) in enumerate(modes):
        if m == name:
            return t, modes[i + 1][0] if i + 1 < len(modes) else math.inf
    return None


def test_graph_flies_the_short_scenario_through_the_bridge(short_scenario, tmp_path):
    scn = load_scenario(str(short_scenario))
    r_v = scn.R_v
    h_star = float(scn.controller['h_star'][2])
    t0 = time.monotonic()
    graph = GraphProcess(['--scenario', str(short_scenario), '--isolated', '--duration', '30',
                          '--log-dir', str(tmp_path / 'logs')])
    listener = None
    try:
        listener = _Listener(graph.domain_id())
        code = graph.wait(WALL_LIMIT_S)
    finally:
        if listener is not None:
            listener.close()
        graph.stop()
    out = '\n'.join(graph.lines)
    logs = ''.join(f'\n== {p.name}\n' + p.read_text(errors='replace')[-1500:]
                   for p in sorted((tmp_path / 'logs').glob('*.log')))
    assert code == 0, out + logs
    assert time.monotonic() - t0 < WALL_LIMIT_S + 5
    # Every process of the run is gone.
    pids = graph.pids()
    assert set(pids) == {'sim', 'tag_detector', 'image_moments', 'disturbance_observer',
                         'hybrid_controller', 'mavlink_bridge'}
    assert not [n for n, pid in pids.items() if pid_alive(pid)]
    assert not pid_alive(graph.proc.pid)
    # The mode sequence, from the latched topic: IDLE -> POSITIONING -> CONTACT -> SLIDING,
    # no failsafe on the way.
    names = [m for _, m in listener.modes]
    assert names[:4] == ['IDLE', 'POSITIONING', 'CONTACT', 'SLIDING'], (names, out)
    # While sliding (after 0.5 s of it, until 0.3 s before its end, since the mode message
    # may trail the force by a few ticks): the force on the blade within 1 N of h*.
    t_a, t_b = _window(listener.modes, 'SLIDING')
    check_sliding_force(*sliding_forces(listener, r_v, t_a + 0.5, t_b - 0.3), h_star)
    # The image error |e_xy| = |q - q*| (controller/error) stays bounded while sliding.
    errs = np.array([np.linalg.norm(vector3_to_array(e.vector)[:2])
                     for t, e in listener.errors if t_a <= t <= t_b])
    assert len(errs) > 50
    rms = float(np.sqrt(np.mean(errs ** 2)))
    # Headless: max 3.1 cm, RMS 1.1 cm; the graph adds its latency.
    assert errs.max() < 0.08 and rms < 0.03, (errs.max(), rms)


def test_a_node_that_dies_stops_the_graph(tmp_path):
    graph = GraphProcess(['--isolated', '--actuation', 'force', '--duration', '20',
                          '--set', 'tag_detector.family=DICT_NOT_A_FAMILY',
                          '--log-dir', str(tmp_path / 'logs')])
    try:
        code = graph.wait(40.0)
    finally:
        graph.stop()
    out = '\n'.join(graph.lines)
    assert code == 1, out
    assert 'tag_detector died with exit code 1' in out, out
    pids = graph.pids()
    assert 'mavlink_bridge' not in pids and len(pids) == 5
    assert not [n for n, pid in pids.items() if pid_alive(pid)]


# ----------------------------------------------------------------- pure parts of uam-graph
def test_scenario_params_drive_every_node(tmp_path):
    from uam_common.geometry import rot_zyx
    from uam_sim.bringup.graph import parse_set
    from uam_sim.bringup.scenario_params import (GraphOptions, node_parameters, write_params_files,
                                                 zyx_from_rot)

    scn = load_scenario('paper_sim')
    overrides = parse_set(['hybrid_controller.t_lost_s=0.8', 'sim.seed=7'])
    params = node_parameters(scn, GraphOptions(mavlink_port=15123, overrides=overrides))
    assert list(params) == ['sim', 'tag_detector', 'image_moments', 'disturbance_observer',
                            'hybrid_controller', 'mavlink_bridge']
    sim = params['sim'].params
    assert sim['actuation'] == 'mavlink' and sim['imu_topic'] == 'ground_truth/imu'
    assert sim['mavlink_url'] == 'udpout:127.0.0.1:15123' and sim['seed'] == 7
    assert params['mavlink_bridge'].params['fcu_url'] == 'udpin:127.0.0.1:15123'
    ctrl = params['hybrid_controller'].params
    assert ctrl['t_lost_s'] == 0.8 and ctrl['k_r'] == 2.0 and ctrl['h_star_n'] == [0, 0, 5]
    assert ctrl['trajectory.type'] == 'ramp_sine' and ctrl['trajectory.duration_s'] == 10.0
    im = params['image_moments'].params
    np.testing.assert_allclose(rot_zyx(*im['r_c_zyx_rad']), scn.plant.R_c, atol=1e-12)
    np.testing.assert_allclose(rot_zyx(*zyx_from_rot(scn.R_v)), scn.R_v, atol=1e-12)
    assert isinstance(im['mass_kg'], float)
    # Written files parse back as /**/<node>: ros__parameters: (the node in any namespace)
    # with nested dotted names.
    paths = write_params_files(params, str(tmp_path))
    doc = yaml.safe_load(pathlib.Path(paths['hybrid_controller']).read_text())
    assert doc['/**/hybrid_controller']['ros__parameters']['trajectory']['type'] == 'ramp_sine'
    # Force actuation: no bridge, the sim takes cmd/force and publishes imu itself.
    forced = node_parameters(scn, GraphOptions(actuation='force'))
    assert 'mavlink_bridge' not in forced and forced['sim'].params['imu_topic'] == 'imu'


@pytest.mark.parametrize('kwargs, match', [
    ({'actuation': 'warp'}, 'actuation'),
    ({'disturbance': 'storm'}, 'disturbance'),
    ({'camera_rate_hz': -1.0}, 'camera_rate_hz'),
    ({'overrides': {'nobody': {'x': 1}}}, 'unknown node'),
])
def test_graph_options_are_validated(kwargs, match):
    from uam_sim.bringup.scenario_params import GraphOptions, ScenarioParamsError

    with pytest.raises(ScenarioParamsError, match=match):
        GraphOptions(**kwargs)


def test_bad_arguments_exit_2_before_starting_anything():
    for args in (['--scenario', 'no_such_scenario'], ['--duration', '-3'],
                 ['--set', 'sim_without_dot'], ['--bag-topics', 'eval'],
                 ['--bag', '/nonexistent/bag', '--bag-topics', ',']):
        graph = GraphProcess(['--isolated', *args])
        assert graph.wait(30.0) == 2, graph.lines
        assert not graph.pids()


def test_ctrl_c_stops_every_process(tmp_path):
    graph = GraphProcess(['--isolated', '--no-start', '--duration', '60',
                          '--log-dir', str(tmp_path / 'logs')])
    try:
        assert graph.wait_line('fcu/offboard:', 40.0) is not None, graph.lines
        time.sleep(1.0)
        pids = graph.pids()
        assert len(pids) == 6 and all(pid_alive(p) for p in pids.values())
        t0 = time.monotonic()
        graph.stop()
        code = graph.wait(30.0)
    finally:
        graph.stop()
    out = '\n'.join(graph.lines)
    assert code == 0, out
    assert 'stopping on signal 2' in out
    assert time.monotonic() - t0 < 15.0
    assert not [n for n, pid in pids.items() if pid_alive(pid)]
    assert all(f'exit {n} 0' in out for n in pids), out


# ------------------------------------------------------------- under load and under faults
def _busy_loop() -> subprocess.Popen:
    """Start one competing busy process (own session, so it can be killed whole)."""
    return subprocess.Popen(['sh', '-c', 'while :; do :; done'], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, start_new_session=True)


def test_graph_flies_paper_sim_beside_a_busy_process(tmp_path):
    """The whole paper_sim through the bridge with one core-eating process beside it."""
    from uam_sim.eval.bag_eval import bag_arrays, series_from_arrays
    from uam_sim.eval.eval_cli import BAG_END_TRIM_S
    from uam_sim.eval.metrics import compute_metrics

    scn = load_scenario('paper_sim')
    bag = tmp_path / 'bag'
    busy = _busy_loop()
    try:
        graph = GraphProcess(['--scenario', 'paper_sim', '--isolated', '--bag', str(bag),
                              '--log-dir', str(tmp_path / 'logs')])
        try:
            code = graph.wait(scn.duration_s + 60.0)
        finally:
            graph.stop()
    finally:
        busy.kill()
        busy.wait(5.0)
    out = '\n'.join(graph.lines)
    assert code == 0, out
    summary = graph.summary()
    assert [m for _, m in summary['modes']] == ['IDLE', 'POSITIONING', 'CONTACT', 'SLIDING',
                                                'RETREAT', 'DONE'], out
    assert not [p for p in graph.all_pids() + [graph.proc.pid] if pid_alive(p)]
    arrays, _ = bag_arrays(str(bag), scn)
    m = compute_metrics(series_from_arrays(arrays, scn), end_trim_s=BAG_END_TRIM_S)
    rmse = {c: m[c]['rmse'] for c in ('fez_n', 'qx_cm', 'qy_cm')}
    # Unloaded (README, the demo bag): fez 0.21-0.24 N, qx 0.37-0.42, qy 0.50-0.71 cm.
    assert rmse['fez_n'] <= 0.4 and rmse['qx_cm'] <= 1.2 and rmse['qy_cm'] <= 1.2, (rmse, out)


def test_a_stopped_tag_detector_while_sliding_is_survived(short_scenario, tmp_path):
    """SIGSTOP of tag_detector 1 s into SLIDING for 2 s: no overload, no flyaway (DESIGN §8).

    The blade never sees more than 2 h*, the vehicle stays within 0.5 m beyond the mission's
    own motion, and no process is left behind.
    """
    from uam_sim.bringup.faults import judge

    scn = load_scenario(str(short_scenario))
    h_star = float(scn.controller['h_star'][2])
    graph = GraphProcess(['--scenario', str(short_scenario), '--isolated', '--duration', '40',
                          '--fault', 'stop:tag_detector:SLIDING+1:2',
                          '--log-dir', str(tmp_path / 'logs')])
    try:
        code = graph.wait(WALL_LIMIT_S)
    finally:
        graph.stop()
    out = '\n'.join(graph.lines)
    assert code == 0, out
    assert not [p for p in graph.all_pids() + [graph.proc.pid] if pid_alive(p)], out
    summary = graph.summary()
    fault = summary['faults'][0]
    assert fault['fired'] and fault['window_s'] > 5.0, out
    assert [ln.split()[4] for ln in graph.lines if ln.startswith('fault ')] == [
        'SIGSTOP', 'SIGCONT'], out
    # The short slide's own motion from SLIDING+1 over 10 s is ~0.3 m (a `mark` run);
    # a flyaway is more than 0.5 m beyond it.
    checks = judge(dict(summary, peak_force_n=fault['peak_after_n']), 2.0 * h_star,
                   nominal_m=0.3)
    assert checks['force'], (fault['peak_after_n'], out)
    assert checks['flyaway'], (fault['max_dist_m'], out)
