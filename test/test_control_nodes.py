"""Tests of ``uam_control.params`` and the ``disturbance_observer`` / ``hybrid_controller`` nodes.

The nodes run in-process on a private Context with a SingleThreadedExecutor; a test node
publishes synthetic moments, wrenches, attitudes and commands and collects the outputs.
"""

import math
import os
import pathlib
import subprocess
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Point32, PolygonStamped, Vector3Stamped, WrenchStamped
from node_harness import NodeHarness
import numpy as np
import pytest
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Imu
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from uam_common.errors import ConfigError
from uam_common.geometry import E3, GRAVITY_MPS2, quat_to_rot, rot_to_quat, rot_z, rot_zyx
from uam_common.ros.conversions import (array_to_quaternion, array_to_vector3, sec_to_stamp,
                                        stamp_to_sec, vector3_to_array)
from uam_common.ros.qos import LATCHED, RELIABLE
from uam_common.thrust import thrust_vector_to_attitude, ThrustLimits
from uam_control.config import ControllerConfig, MissionConfig
from uam_control.controller import ControlInput, HybridController
from uam_control.controller_node import ControllerNode
from uam_control.observer_node import ObserverNode
from uam_control.params import (controller_config_from_params, mission_config_from_params,
                                params_from_controller_config, params_from_mission_config,
                                trajectory_from_params)
from uam_control.teach import load_trajectory, TaughtTrajectory
from uam_control.trajectory import RampSine
from uam_perception.image_moments_node import ImageMomentsNode
from uam_perception.tag_detector_node import NodeConfigError
from uam_sim.world.camera import CameraConfig, TagCamera
from uam_sim.world.plant import Plant, PlantConfig
import yaml

CONFIG = pathlib.Path(__file__).resolve().parent.parent / 'config'
R_V = rot_zyx(-math.pi / 2, 0.0, math.pi)
M_KG = 1.5


# ----- params (pure) --------------------------------------------------------------------

def test_default_parameters_are_table_i():
    assert controller_config_from_params({}) == ControllerConfig()
    m = mission_config_from_params({})
    assert m == MissionConfig()
    cfg = ControllerConfig(k_c=2.5, M=5.0, C=6.0, K=1.0)
    assert controller_config_from_params(params_from_controller_config(cfg)) == cfg
    assert mission_config_from_params(params_from_mission_config(m)) == m


@pytest.mark.parametrize('key,value,match', [
    ('C', 1.0, 'complex'), ('k_s', -1.0, 'k_s'), ('h_star_n', [0.0, math.nan, 1.0], 'h_star'),
    ('f_max_n', 10.0, 'weight')])
def test_bad_gains_name_the_field(key, value, match):
    with pytest.raises(ConfigError, match=match):
        controller_config_from_params({key: value})


def test_bad_mission_names_the_field():
    with pytest.raises(ConfigError, match='retreat_depth_m'):
        mission_config_from_params({'retreat_depth_m': 0.1})
    with pytest.raises(ConfigError, match='approach_xy_m'):
        mission_config_from_params({'approach_xy_m': [0.0]})


def test_trajectories_from_parameters():
    paper = trajectory_from_params({}, 0.35)
    ref = RampSine(x0_m=-0.1, x_rate_mps=0.05, y_amp_m=0.1, y_omega_radps=1.0, z_m=0.35,
                   duration_s=10.0)
    for t in (0.0, 1.3, 7.7):
        for a, b in zip(paper.sample(t), ref.sample(t)):
            np.testing.assert_allclose(a, b)
    rect = trajectory_from_params({'trajectory.type': 'rectangle', 'trajectory.laps': 2,
                                   'trajectory.width_m': 0.12, 'trajectory.height_m': 0.08,
                                   'trajectory.speed_mps': 0.02}, 0.3)
    assert rect.duration_s == pytest.approx(2 * 0.4 / 0.02)
    np.testing.assert_allclose(rect.sample(0.0)[0], [-0.06, -0.04, 0.3])
    np.testing.assert_allclose(rect.sample(5.0)[0], [0.06, -0.04, 0.3])      # first corner
    np.testing.assert_allclose(rect.sample(25.0)[0], [0.06, -0.04, 0.3])     # second lap
    raster = trajectory_from_params({'trajectory.type': 'raster', 'trajectory.lines': 3,
                                     'trajectory.segment_s': 2.0}, 0.3)
    assert raster.duration_s == pytest.approx(2.0 * 5)
    np.testing.assert_allclose(raster.sample(10.0)[0], [-0.1 + 0.12, -0.05 + 0.08, 0.3])
    hold = trajectory_from_params({'trajectory.type': 'hold', 'trajectory.x0_m': 0.01,
                                   'trajectory.y0_m': 0.02, 'trajectory.duration_s': 5.0}, 0.4)
    np.testing.assert_allclose(hold.sample(2.0)[0], [0.01, 0.02, 0.4])
    with pytest.raises(ConfigError, match='trajectory.type'):
        trajectory_from_params({'trajectory.type': 'spiral'}, 0.3)
    with pytest.raises(ConfigError, match='trajectory.file'):
        trajectory_from_params({'trajectory.type': 'file'}, 0.3)


def test_file_trajectory_replays_a_taught_one(rclpy_context, tmp_path):
    t = np.linspace(0.0, 2.0, 101)
    q = np.column_stack([0.02 + 0.03 * t, 0.01 * np.sin(t), np.full_like(t, 0.35)])
    TaughtTrajectory(t, q, z_star=0.35, source='test').save(tmp_path / 'taught.csv')
    params = {'trajectory.type': 'file', 'trajectory.file': str(tmp_path / 'taught.csv')}
    traj = trajectory_from_params(params, 0.35)
    assert traj.duration_s == pytest.approx(2.0)
    q_star, qd_star, _ = traj.sample(1.0)
    np.testing.assert_allclose(q_star, [0.05, 0.01 * math.sin(1.0), 0.35], atol=1e-3)
    np.testing.assert_allclose(qd_star[0], 0.03, atol=1e-3)
    node = ControllerNode(context=rclpy_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    try:
        np.testing.assert_allclose(node.controller.mission.approach_xy_m, [0.02, 0.0],
                                   atol=1e-3)
        assert node.controller.trajectory.duration_s == pytest.approx(2.0)
    finally:
        node.destroy_node()


# ----- node harness ---------------------------------------------------------------------

class Harness(NodeHarness):
    """The control nodes' harness: their input publishers and a 50 Hz imu/wrench feed."""

    def __init__(self, context, node):
        super().__init__(context, node)
        for topic, typ in (('image_moments', Vector3Stamped),
                           ('image_moments/rate', Vector3Stamped),
                           ('cmd/force', Vector3Stamped), ('disturbance', Vector3Stamped),
                           ('contact_wrench', WrenchStamped), ('imu', Imu)):
            self.pubs[topic] = self.tester.create_publisher(typ, topic, RELIABLE)
        self.r_wb = np.eye(3)
        self.f_s = np.zeros(3)
        self.feed_sensors = True
        # the observer's stand-in for a controller under test: a disturbance estimate with
        # every moment pair, as the observer node publishes its hover estimate before the
        # start (None: no disturbance, for the tests of the controller's readiness)
        self.d_hat_with_pairs = None
        self.tester.create_timer(0.02, self._sensors)

    def _sensors(self):
        if not self.feed_sensors:
            return
        t = self.now_s()
        imu = Imu()
        imu.header.stamp = sec_to_stamp(t)
        imu.orientation = array_to_quaternion(rot_to_quat(self.r_wb))
        self.pubs['imu'].publish(imu)
        w = WrenchStamped()
        w.header.stamp = sec_to_stamp(t)
        w.header.frame_id = 'base_link'
        w.wrench.force = array_to_vector3(self.f_s)
        self.pubs['contact_wrench'].publish(w)

    def publish_vec(self, topic, v, t_s):
        msg = Vector3Stamped()
        msg.header.stamp = sec_to_stamp(t_s)
        msg.vector = array_to_vector3(v)
        self.pubs[topic].publish(msg)

    def publish_pair(self, q, q_dot, t_s):
        self.publish_vec('image_moments', q, t_s)
        self.publish_vec('image_moments/rate', q_dot, t_s)
        if self.d_hat_with_pairs is not None:
            self.publish_vec('disturbance', self.d_hat_with_pairs, t_s)

    def wait_matched(self):
        assert self.spin_until(lambda: all(p.get_subscription_count() > 0
                                           for p in self.pubs.values()))
        assert self.spin_until(lambda: self.node.inputs.attitude.latest is not None
                               and self.node.inputs.wrench is not None)
        self.node.drops.clear()     # a wrench may beat the first imu sample at start-up

    def call(self, srv_type, name, request, timeout_s=3.0):
        client = self.tester.create_client(srv_type, name)
        assert self.spin_until(client.service_is_ready)
        future = client.call_async(request)
        assert self.spin_until(future.done, timeout_s)
        self.tester.destroy_client(client)
        return future.result()

    def set_params(self, node_name, params):
        req = SetParametersAtomically.Request(parameters=[p.to_parameter_msg() for p in params])
        return self.call(SetParametersAtomically, f'/{node_name}/set_parameters_atomically',
                         req).result


# ----- disturbance_observer ---------------------------------------------------------------

@pytest.fixture
def observer(rclpy_context):
    node = ObserverNode(context=rclpy_context)
    h = Harness(rclpy_context, node)
    h.collect('disturbance', Vector3Stamped)
    h.wait_matched()
    yield h
    h.close()


def run_static(h, f_w, n=150, dt=0.04):
    """Feed a UAM at rest (q constant, q_dot 0) with the command ``f_w``; return d_hat msgs."""
    q = np.array([0.01, -0.02, 0.4])
    t0 = h.now_s() - n * dt - 0.5
    start = len(h.got['disturbance'])
    done0 = h.node.updates + h.node.skipped
    # a fresh contact force first: a step with one older than input_timeout_s stands by
    # without output (seen when the feed had been paused and its next tick came after the
    # first pair)
    assert h.spin_until(lambda: h.node.inputs.wrench is not None
                        and h.now_s() - h.node.inputs.wrench[0] < 0.1)
    h.publish_vec('cmd/force', f_w, t0 - dt)
    assert h.spin_until(lambda: h.node.inputs.force is not None
                        and h.node.inputs.force[0] == pytest.approx(t0 - dt))
    for k in range(n):
        t = t0 + k * dt
        h.publish_vec('cmd/force', f_w, t)
        h.publish_pair(q, np.zeros(3), t)
        assert h.spin_until(lambda: h.node.updates + h.node.skipped >= done0 + k + 1, 1.0)
    assert h.spin_until(lambda: len(h.got['disturbance']) >= start + n, 1.0)
    return h.got['disturbance'][start:]


def test_observer_waits_for_a_fresh_contact_force(observer):
    """No d_hat from a contact force taken as zero (a respawned observer, a stalled sensor)."""
    h = observer
    h.feed_sensors = False
    h.spin_for(0.1)
    h.node.inputs.wrench = None               # as a fresh process before its first wrench
    n_pub, skipped = len(h.got['disturbance']), h.node.skipped
    f_w = np.array([0.0, 0.0, 1.5 * GRAVITY_MPS2])
    for k in range(5):
        t = h.now_s() - 0.02
        h.publish_vec('cmd/force', f_w, t)
        h.publish_pair(np.array([0.0, 0.0, 0.4]), np.zeros(3), t)
        assert h.spin_until(lambda: h.node.skipped >= skipped + k + 1, 1.0)
    assert len(h.got['disturbance']) == n_pub and h.node.updates == 0
    h.feed_sensors = True                     # the wrench is back: the observer runs
    assert h.spin_until(lambda: h.node.inputs.wrench is not None)
    for _ in range(3):
        t = h.now_s() - 0.02
        h.publish_vec('cmd/force', f_w, t)
        h.publish_pair(np.array([0.0, 0.0, 0.4]), np.zeros(3), t)
        h.spin_for(0.05)
    assert h.spin_until(lambda: h.node.updates > 0)


def test_observer_converges_to_a_constant_disturbance_with_contact_in_body(observer):
    h = observer
    # Body yawed by 90 deg: a sensor force along body x is along W +y.
    h.r_wb = rot_z(math.pi / 2)
    h.f_s = np.array([0.4, 0.0, 0.0])
    h.spin_until(lambda: h.node.inputs.wrench is not None and abs(
        h.node.inputs.wrench[1][1] - 0.4) < 1e-9)
    np.testing.assert_allclose(h.node.inputs.f_e_w(), [0.0, 0.4, 0.0], atol=1e-9)
    d_true = np.array([0.05, -0.1, 0.2])
    f_e_w = np.array([0.0, 0.4, 0.0])
    f_w = M_KG * GRAVITY_MPS2 * E3 - d_true - f_e_w      # at rest: f + f_e + d = m g e3
    out = run_static(h, f_w)
    assert len(out) == 150
    assert out[-1].header.frame_id == 'world'
    d_hat = vector3_to_array(out[-1].vector)
    np.testing.assert_allclose(d_hat, d_true, atol=0.01)
    assert np.linalg.norm(vector3_to_array(out[5].vector) - d_true) > 0.02   # it converged
    assert h.node.drops == {}


def test_observer_bad_inputs_and_runtime_gains(observer):
    h = observer
    # imu and contact_wrench keep only the newest sample (LATEST): the feed would replace
    # the bad ones before the observer takes them
    h.feed_sensors = False
    h.spin_for(0.1)
    t0 = h.now_s() - 1.0
    h.publish_vec('cmd/force', [math.nan, 0.0, 14.0], t0)
    h.publish_vec('image_moments', [0.0, math.inf, 0.3], t0)
    h.publish_vec('image_moments/rate', [math.nan, 0.0, 0.0], t0)
    h.publish_vec('image_moments', [0.0, 0.0, 0.3], t0 + 30.0)
    bad = WrenchStamped()
    bad.header.stamp = sec_to_stamp(t0)
    bad.wrench.torque.x = math.inf
    h.pubs['contact_wrench'].publish(bad)
    bad_imu = Imu()
    bad_imu.header.stamp = sec_to_stamp(t0)
    bad_imu.orientation.w = math.nan
    h.pubs['imu'].publish(bad_imu)
    want = {'bad_force': 1, 'bad_moments': 1, 'bad_rate': 1, 'future_stamp': 1,
            'bad_wrench': 1, 'bad_imu': 1}
    assert h.spin_until(lambda: all(h.node.drops.get(k) == v for k, v in want.items()))
    h.feed_sensors = True
    # No command: the observer waits (counted), then runs once commands come.
    h.publish_pair([0.0, 0.0, 0.3], [0.0, 0.0, 0.0], t0 + 0.1)
    assert h.spin_until(lambda: h.node.skipped == 1)
    res = h.set_params('disturbance_observer', [Parameter('k_s', value=-1.0)])
    assert not res.successful
    res = h.set_params('disturbance_observer', [Parameter('mass_kg', value=2.0)])
    assert not res.successful and 'read-only' in res.reason
    res = h.set_params('disturbance_observer', [Parameter('k_d', value=5.0)])
    assert res.successful and h.node.observer.config.k_d == 5.0
    out = run_static(h, M_KG * GRAVITY_MPS2 * E3, n=5)
    assert len(out) == 5


def diagnostics_of(h, name):
    """Return the key/values of the DiagnosticStatus entries named ``name`` received so far."""
    return [(st, {kv.key: kv.value for kv in st.values})
            for m in h.got['/diagnostics'] for st in m.status if st.name == name]


def test_observer_diagnostics_carry_its_name_input_rates_and_drops(observer):
    h = observer
    h.collect('/diagnostics', DiagnosticArray)
    h.publish_vec('cmd/force', [math.nan, 0.0, 14.0], h.now_s())
    assert h.spin_until(lambda: h.node.drops.get('bad_force') == 1)
    assert h.spin_until(lambda: any(v.get('drop bad_force') == '1' and 'in imu (Hz)' in v
                                    for _, v in diagnostics_of(h, 'disturbance_observer')),
                        3.5)
    st, values = [d for d in diagnostics_of(h, 'disturbance_observer')
                  if d[1].get('drop bad_force') == '1'][0]
    assert st.hardware_id == 'uam' and st.level != DiagnosticStatus.OK   # dropped this period
    assert values['main input'] == 'image_moments'
    assert float(values['in imu (Hz)']) > 10.0                # the harness feeds 50 Hz
    assert float(values['in contact_wrench (Hz)']) > 10.0


# ----- hybrid_controller ------------------------------------------------------------------

def make_controller(context, **overrides):
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    node = ControllerNode(context=context, parameter_overrides=params)
    h = Harness(context, node)
    h.d_hat_with_pairs = np.zeros(3)
    h.collect('cmd/force', Vector3Stamped)
    h.collect('controller/error', Vector3Stamped)
    h.collect('controller/mode', String, LATCHED)
    h.wait_matched()
    return h


@pytest.fixture
def controller(rclpy_context):
    h = make_controller(rclpy_context, t_settle_s=0.2, tol_m=0.05)
    yield h
    h.close()


def modes(h):
    return [m.data for m in h.got['controller/mode']]


def start(h, attempts=20, q=(-0.1, 0.0, 0.5)):
    """Call controller/start after a fresh moment pair at ``q``; again while 'not ready'.

    The pair is stamped 20 ms behind the clock, so a pair a test publishes afterwards
    ("now - 10 ms") is always newer (an older one is dropped as out of order).
    """
    for _ in range(attempts):
        h.publish_pair(q, (0.0, 0.0, 0.0), h.now_s() - 0.02)
        assert h.spin_until(lambda: h.node.diagnostics.ready() == 'yes')
        res = h.call(Trigger, 'controller/start', Trigger.Request())
        if not res.message.startswith('not ready'):
            return res
        h.spin_for(0.1)
    return res


def feed(h, q, n, dt=0.02, q_dot=(0.0, 0.0, 0.0)):
    """Publish ``n`` pairs at the controller rate stamped just behind the clock."""
    for _ in range(n):
        h.publish_pair(q, q_dot, h.now_s() - 0.005)
        h.spin_for(dt)


def test_controller_latched_mode_start_and_commands_with_the_moment_stamp(controller):
    h = controller
    assert h.spin_until(lambda: modes(h) == ['IDLE: start-up'])
    q = np.array([-0.1, 0.0, 0.5])                   # the approach pose: e = 0
    t = h.now_s() - 0.01
    h.publish_pair(q, [0.0, 0.0, 0.0], t)
    h.spin_for(0.1)
    assert h.got['cmd/force'] == []                 # IDLE commands nothing
    res = start(h)
    assert res.success and 'POSITIONING' in res.message
    t = h.now_s() - 0.01
    h.publish_pair(q, [0.0, 0.0, 0.0], t)

    def stamped_t():
        return [c for c in h.got['cmd/force'] if abs(stamp_to_sec(c.header.stamp) - t) < 1e-6]
    assert h.spin_until(stamped_t)
    cmd = stamped_t()[0]
    assert cmd.header.frame_id == 'world'
    # The same sample through the core: at e = 0, no d_hat, no contact -> hover.
    ref = HybridController(ControllerConfig(), h.node.controller.mission,
                           h.node.controller.trajectory)
    ref.start()
    expect = ref.step(ControlInput(t, q, np.zeros(3), np.zeros(3), np.zeros(3))).f_w
    np.testing.assert_allclose(vector3_to_array(cmd.vector), expect, atol=1e-9)
    np.testing.assert_allclose(expect, M_KG * GRAVITY_MPS2 * E3, atol=1e-9)
    assert h.spin_until(lambda: any(
        m.startswith('POSITIONING: IDLE -> POSITIONING: start service') for m in modes(h)))
    res = h.call(Trigger, 'controller/start', Trigger.Request())
    assert not res.success
    # A late joiner still gets the last mode (latched).
    late = []
    h.tester.create_subscription(String, 'controller/mode', late.append, LATCHED)
    assert h.spin_until(lambda: late)
    assert late[-1].data.startswith('POSITIONING')
    # Its /diagnostics status counts the commands it published.
    h.collect('/diagnostics', DiagnosticArray)
    assert h.spin_until(lambda: any('out cmd/force (Hz)' in v
                                    for _, v in diagnostics_of(h, 'hybrid_controller')), 3.5)


def test_controller_tag_lost_goes_to_hold_and_recovers(controller):
    h = controller
    start(h)
    q_pos = np.array([-0.1, 0.0, 0.5])
    feed(h, q_pos, 5)
    assert h.node.controller.mode == 'POSITIONING'
    t_lost = time.monotonic()
    assert h.spin_until(lambda: any(m.startswith('HOLD') for m in modes(h)), 3.0)
    assert time.monotonic() - t_lost >= 0.45
    hold = [m for m in modes(h) if m.startswith('HOLD')][0]
    assert 'tag lost for more than t_lost = 0.5 s' in hold
    assert h.node.lost_steps > 10
    n_cmd = len(h.got['cmd/force'])
    h.spin_for(0.1)
    assert len(h.got['cmd/force']) > n_cmd          # HOLD keeps commanding
    feed(h, q_pos, 25)                              # the tag is back, at the stand-off
    assert h.spin_until(lambda: any('tag back and settled: resuming' in m for m in modes(h)))
    assert h.node.controller.mode in ('POSITIONING', 'CONTACT')


def test_controller_force_above_f_abort_retreats(controller):
    h = controller
    start(h)
    feed(h, [-0.1, 0.0, 0.5], 3)
    h.f_s = np.array([0.0, 0.0, 30.0])              # surface pushes the UAM up: h_z = 30 N
    assert h.spin_until(lambda: h.node.inputs.f_e_w()[2] == 30.0)
    feed(h, [-0.1, 0.0, 0.5], 3)
    assert h.spin_until(lambda: any(
        m.startswith('RETREAT') and 'above f_abort' in m for m in modes(h)))
    res = h.call(Trigger, 'controller/abort', Trigger.Request())
    assert not res.success                          # already retreating


def test_controller_stale_force_data_holds(controller):
    h = controller
    start(h)
    feed(h, [-0.1, 0.0, 0.5], 3)
    h.feed_sensors = False
    feed(h, [-0.1, 0.0, 0.5], 25)
    assert h.spin_until(lambda: any(m.startswith('HOLD') and 'stale' in m for m in modes(h)))


def test_controller_teach_records_saves_and_replays(rclpy_context, tmp_path):
    out_file = tmp_path / 'taught.yaml'
    h = make_controller(rclpy_context, teach_output=str(out_file), teach_hold=True)
    try:
        res = h.call(SetBool, 'controller/teach', SetBool.Request(data=True))
        assert res.success
        q0 = np.array([0.0, 0.0, 0.35])
        t_start = h.now_s()
        stamps = []
        for _ in range(40):
            t = h.now_s() - 0.005
            q = q0 + np.array([0.05 * (t - t_start), 0.0, 0.0])
            h.publish_pair(q, [0.05, 0.0, 0.0], t)
            stamps.append(t)
            h.spin_for(0.02)
        assert h.node.controller.mode == 'TEACH'
        assert h.spin_until(lambda: h.node.teacher.n_samples == 40)
        hold = vector3_to_array(h.got['cmd/force'][-1].vector)
        np.testing.assert_allclose(hold, M_KG * GRAVITY_MPS2 * E3)
        res = h.call(SetBool, 'controller/teach', SetBool.Request(data=False))
        assert res.success, res.message
        assert out_file.exists() and str(out_file) in res.message
        traj = load_trajectory(out_file)
        assert traj.z_star == pytest.approx(0.35)
        assert traj.duration_s == pytest.approx(stamps[-1] - stamps[0], abs=0.03)
        q_first = h.node.controller.trajectory.sample(0.0)[0]
        q_end = traj.sample(traj.duration_s)[0]
        assert q_end[0] - q_first[0] == pytest.approx(0.05 * traj.duration_s, abs=0.003)
        # The approach pose moved to the taught start (approach_at_trajectory_start).
        np.testing.assert_allclose(h.node.controller.mission.approach_xy_m, q_first[:2])
        assert abs(q_first[0]) < 0.003
        assert traj.sample(0.5 * traj.duration_s)[1][0] == pytest.approx(0.05, abs=0.005)
        assert h.node.controller.trajectory is not None
        assert h.node.controller.trajectory.duration_s == pytest.approx(traj.duration_s)
        feed(h, q0, 2)
        assert h.spin_until(lambda: modes(h)[-1] == 'IDLE: TEACH -> IDLE: teach finished')
        res = h.call(SetBool, 'controller/teach', SetBool.Request(data=False))
        assert not res.success
    finally:
        h.close()


def test_controller_teach_too_short_is_refused(rclpy_context, tmp_path):
    h = make_controller(rclpy_context, teach_output=str(tmp_path / 'x.csv'))
    try:
        assert h.call(SetBool, 'controller/teach', SetBool.Request(data=True)).success
        feed(h, [0.0, 0.0, 0.35], 2)
        res = h.call(SetBool, 'controller/teach', SetBool.Request(data=False))
        assert not res.success and 'still teaching' in res.message
        assert h.node.controller.mode == 'TEACH'
        assert h.got['cmd/force'] == []                 # teach_hold false: nothing
    finally:
        h.close()


def test_controller_runtime_gains_are_validated(controller):
    h = controller
    res = h.set_params('hybrid_controller', [Parameter('k_c', value=2.5)])
    assert res.successful and h.node.controller.config.k_c == 2.5
    res = h.set_params('hybrid_controller', [Parameter('C', value=1.0)])
    assert not res.successful and 'complex' in res.reason
    assert h.node.controller.config.C == 30.0
    res = h.set_params('hybrid_controller', [Parameter('M', value=5.0),
                                             Parameter('C', value=6.0),
                                             Parameter('K', value=1.0)])
    assert res.successful, res.reason
    assert h.node.controller.Lambda_ == pytest.approx(1.0)
    assert h.node.controller.filter.gamma_imp == pytest.approx(0.2)
    res = h.set_params('hybrid_controller', [Parameter('t_lost_s', value=2.0)])
    assert not res.successful


def test_controller_bad_moments_are_dropped(controller):
    h = controller
    h.d_hat_with_pairs = None                   # the counts are of the moments' drops
    t = h.now_s() - 0.5
    h.publish_pair([math.nan, 0.0, 0.3], [0.0, 0.0, 0.0], t)
    h.publish_pair([0.0, 0.0, 0.3], [0.0, 0.0, 0.0], t + 0.1)
    h.publish_pair([0.0, 0.0, 0.3], [0.0, 0.0, 0.0], t + 0.05)        # out of order
    h.publish_pair([0.0, 0.0, 0.3], [0.0, 0.0, 0.0], t + 20.0)        # future
    h.publish_vec('disturbance', [0.0, math.inf, 0.0], t)
    want = {'bad_moments': 1, 'out_of_order': 2, 'future_stamp': 2, 'bad_disturbance': 1}
    assert h.spin_until(lambda: all(h.node.drops.get(k) == v for k, v in want.items()))
    h.feed_sensors = True
    assert len(h.got['controller/error']) == 1


@pytest.mark.parametrize('overrides,match', [
    ({'C': 1.0}, 'complex'), ({'trajectory.type': 'spiral'}, 'trajectory.type'),
    ({'trajectory.type': 'file', 'trajectory.file': '/nonexistent/t.yaml'}, 't.yaml'),
    ({'teach_output': 'out.txt'}, 'teach_output'), ({'tol_m': -1.0}, 'tol_m')])
def test_controller_bad_configuration_raises(rclpy_context, overrides, match):
    with pytest.raises(NodeConfigError, match=match):
        ControllerNode(context=rclpy_context,
                       parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


@pytest.mark.parametrize('method', ['no_observer', 'ref23'])
def test_observer_node_without_an_observer_publishes_the_hover_feed_forward(
        rclpy_context, method):
    """no_observer / ref23 start where the observer methods do: from the autopilot's hover."""
    from std_msgs.msg import Float64
    node = ObserverNode(context=rclpy_context,
                        parameter_overrides=[Parameter('method', value=method)])
    h = Harness(rclpy_context, node)
    h.collect('disturbance', Vector3Stamped)
    hover = h.tester.create_publisher(Float64, 'fcu/hover_thrust', LATCHED)
    h.wait_matched()
    assert node.observer is None
    thrust = 1.5 * GRAVITY_MPS2 * 1.1                 # the vehicle needed 10 % more
    hover.publish(Float64(data=thrust))
    assert h.spin_until(lambda: node._d0 is not None)
    for k in range(5):                                # no cmd/force: the feed-forward needs none
        h.publish_pair(np.array([0.0, 0.0, 0.4]), np.zeros(3), h.now_s() - 0.02)
        h.spin_for(0.02)
    assert h.spin_until(lambda: len(h.got['disturbance']) >= 5)
    for msg in h.got['disturbance']:
        np.testing.assert_allclose(vector3_to_array(msg.vector),
                                   [0.0, 0.0, 1.5 * GRAVITY_MPS2 - thrust], atol=1e-9)
    h.close()


@pytest.mark.parametrize('method', ['proposed', 'ref25'])
def test_observer_publishes_its_hover_estimate_until_commands_flow(rclpy_context, method):
    """Before controller/start the estimate is the hover's: the first command is bumpless."""
    from std_msgs.msg import Float64
    node = ObserverNode(context=rclpy_context,
                        parameter_overrides=[Parameter('method', value=method)])
    h = Harness(rclpy_context, node)
    h.collect('disturbance', Vector3Stamped)
    hover = h.tester.create_publisher(Float64, 'fcu/hover_thrust', LATCHED)
    h.wait_matched()
    assert node.observer is not None
    thrust = 1.5 * GRAVITY_MPS2 * 1.12                # the vehicle needed 12 % more
    d0 = [0.0, 0.0, 1.5 * GRAVITY_MPS2 - thrust]
    hover.publish(Float64(data=thrust))
    assert h.spin_until(lambda: node._d0 is not None)
    for _ in range(5):                                # no cmd/force yet: nobody commands
        h.publish_pair(np.array([0.0, 0.0, 0.4]), np.zeros(3), h.now_s() - 0.02)
        h.spin_for(0.02)
    assert h.spin_until(lambda: len(h.got['disturbance']) >= 5)
    for msg in h.got['disturbance']:
        np.testing.assert_allclose(vector3_to_array(msg.vector), d0, atol=1e-9)
    assert node.updates == 0 and node.initial_published >= 5 and node.skipped >= 5
    # commands flow (the vehicle hovers on thrust = T_hover): the estimator runs from d0
    n = len(h.got['disturbance'])
    f_w = np.array([0.0, 0.0, thrust])
    for _ in range(5):
        t = h.now_s() - 0.02
        h.publish_vec('cmd/force', f_w, t)
        h.publish_pair(np.array([0.0, 0.0, 0.4]), np.zeros(3), t)
        h.spin_for(0.02)
    assert h.spin_until(lambda: node.updates >= 3)
    for msg in h.got['disturbance'][n:]:
        np.testing.assert_allclose(vector3_to_array(msg.vector), d0, atol=0.05)
    h.close()


def test_method_parameter_chooses_the_estimator_and_the_law(rclpy_context):
    from uam_control.baselines import NonlinearDisturbanceObserver, pd_positioning_accel
    from uam_control.observer import DisturbanceObserver
    obs = ObserverNode(context=rclpy_context,
                       parameter_overrides=[Parameter('method', value='ref25')])
    assert isinstance(obs.observer, NonlinearDisturbanceObserver)
    obs.destroy_node()
    obs = ObserverNode(context=rclpy_context)
    assert isinstance(obs.observer, DisturbanceObserver) and obs.method == 'proposed'
    obs.destroy_node()
    ctrl = ControllerNode(context=rclpy_context,
                          parameter_overrides=[Parameter('method', value='ref23')])
    assert ctrl.controller.positioning is pd_positioning_accel
    assert not ctrl.controller.feedforward
    ctrl.destroy_node()
    with pytest.raises(NodeConfigError, match='method'):
        ObserverNode(context=rclpy_context,
                     parameter_overrides=[Parameter('method', value='nope')])


def test_observer_bad_configuration_raises(rclpy_context):
    with pytest.raises(NodeConfigError, match='weight'):
        ObserverNode(context=rclpy_context,
                     parameter_overrides=[Parameter('f_max_n', value=5.0)])


def test_executable_exits_non_zero_on_bad_parameters(venv_bin, ros_domain_id):
    exe = venv_bin / 'hybrid_controller'
    assert exe.exists(), exe
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    proc = subprocess.run([str(exe), '--ros-args', '-p', 'C:=1.0'], env=env,
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 1
    assert 'bad configuration' in proc.stderr and 'complex' in proc.stderr


@pytest.mark.parametrize('namespace', ['/', '/uav1'])
@pytest.mark.parametrize('name', ['disturbance_observer', 'hybrid_controller', 'tag_detector',
                                  'image_moments'])
def test_nodes_load_their_parameter_file_through_rcl(name, namespace, ros_domain_id, tmp_path):
    """The files parse with rcl's YAML parser (dotted names included) and take effect.

    Also under a namespace (a launch file's ``namespace:=uav1``): the files name their node
    ``/**/<node>``, which rcl matches in any namespace (a plain ``<node>:`` only in the root).
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from uam_perception.tag_detector_node import TagDetectorNode

    cls = {'disturbance_observer': ObserverNode, 'hybrid_controller': ControllerNode,
           'tag_detector': TagDetectorNode, 'image_moments': ImageMomentsNode}[name]
    text = (CONFIG / f'{name}.yaml').read_text()
    text = text.replace('max_future_s: 0.5', 'max_future_s: 0.25')
    text = text.replace('trajectory.duration_s: 10.0', 'trajectory.duration_s: 7.0')
    path = tmp_path / f'{name}.yaml'
    path.write_text(text)
    values = yaml.safe_load(text)[f'/**/{name}']['ros__parameters']
    assert values['max_future_s'] == 0.25
    context = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(path), '-r', f'__ns:={namespace}'],
               context=context, domain_id=ros_domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = cls(context=context)
        try:
            assert node.get_namespace() == namespace
            for key, value in values.items():
                got = node.get_parameter(key).value
                if isinstance(value, list):
                    np.testing.assert_allclose(list(got), value, err_msg=key)
                else:
                    assert got == value, key
            if name == 'hybrid_controller':
                assert node.controller.trajectory.duration_s == 7.0
        finally:
            node.destroy_node()
    finally:
        context.try_shutdown()


def test_closed_loop_in_process_positions_then_makes_contact(rclpy_context):
    """image_moments + disturbance_observer + hybrid_controller close the loop on the plant.

    The test node plays the simulator: it advances ``uam_sim.world.plant.Plant`` by the elapsed
    clock time at 50 Hz, publishes the attitude, the contact wrench (force on the UAM in
    base_link) and the projected tag corners, and applies every ``cmd/force``. Starting 6 cm
    off the approach pose, the UAM must settle there and go on to CONTACT and touch the
    surface: a sign or frame error anywhere in the chain makes it diverge instead.
    """
    plant = Plant(PlantConfig(R_c=tuple(map(tuple, R_V)), sensor_noise_n=0.05),
                  p0_w=np.array([-0.1 - 0.04, 0.0 + 0.03, 0.55 + 0.35]), R0=np.eye(3),
                  seed=0)
    camera = TagCamera(CameraConfig(width=640, height=480), np.zeros(3), np.eye(3))
    mom = ImageMomentsNode(context=rclpy_context)
    obs = ObserverNode(context=rclpy_context)
    # t_stale / t_lost at 1 s: a loaded test machine can stall this one-thread loop (and
    # t_hold_max, the blind limit, must stay above t_lost).
    h = make_controller(rclpy_context, auto_start=True, t_settle_s=0.3, tol_m=0.02,
                        t_stale_s=1.0, t_lost_s=1.0, t_hold_max_s=2.0)
    h.executor.add_node(mom)
    h.executor.add_node(obs)
    h.feed_sensors = False
    limits = ThrustLimits()
    corners_pub = h.tester.create_publisher(PolygonStamped, 'tag/corners', RELIABLE)
    info_pub = h.tester.create_publisher(CameraInfo, 'camera/camera_info', RELIABLE)

    def on_cmd(msg):
        sp = thrust_vector_to_attitude(vector3_to_array(msg.vector), 0.0, limits)
        plant.command(sp.thrust_n, sp.q_wxyz)

    h.tester.create_subscription(Vector3Stamped, 'cmd/force', on_cmd, RELIABLE)
    clock = {'t': None}
    log = []

    def tick():
        now = h.now_s()
        if clock['t'] is not None:
            plant.advance(min(0.05, now - clock['t']))
        clock['t'] = now
        stamp = sec_to_stamp(now)
        r_wb = quat_to_rot(plant.attitude_q())
        imu = Imu()
        imu.header.stamp = stamp
        imu.orientation = array_to_quaternion(plant.attitude_q())
        h.pubs['imu'].publish(imu)
        w = WrenchStamped()
        w.header.stamp = stamp
        w.header.frame_id = 'base_link'
        w.wrench.force = array_to_vector3(r_wb.T @ plant.contact_force_w(noisy=True))
        h.pubs['contact_wrench'].publish(w)
        p_cam, r_cam = plant.camera_pose_w()
        px = camera.project_corners(p_cam, r_cam)
        if px is not None:
            msg = PolygonStamped()
            msg.header.stamp = stamp
            msg.polygon.points = [Point32(x=float(u), y=float(v)) for u, v in px]
            corners_pub.publish(msg)
        info = CameraInfo(width=640, height=480)
        info.k = [220.0, 0.0, 320.0, 0.0, 220.0, 240.0, 0.0, 0.0, 1.0]
        info_pub.publish(info)
        log.append((h.node.controller.mode, p_cam.copy(), plant.tool_tip_w()[2]))

    try:
        h.tester.create_timer(0.02, tick)
        reached = h.spin_until(lambda: h.node.controller.mode == 'CONTACT' and any(
            tip < 0.0 for mode, _, tip in log if mode == 'CONTACT'), 8.0)
        assert reached, (modes(h), log[-1] if log else None)
        p_settled = [p for mode, p, _ in log if mode == 'CONTACT'][0]
        # Settled at the approach pose: camera 0.5 m above the tag, at q* = (-0.1, 0).
        q_cam = R_V.T @ (np.zeros(3) - p_settled)
        np.testing.assert_allclose(q_cam, [-0.1, 0.0, 0.5], atol=0.03)
        assert mom.drops.get('no_camera_info', 0) <= 2 and obs.updates > 50
        # Commands keep the moments' stamps in order: nothing downstream is refused as late.
        assert 'out_of_order' not in mom.drops and 'out_of_order' not in obs.drops
        assert not any(m.startswith('HOLD') or m.startswith('RETREAT') for m in modes(h)), \
            modes(h)
    finally:
        h.close()
        mom.destroy_node()
        obs.destroy_node()
