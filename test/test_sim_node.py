"""The ``sim`` node in-process: its outputs, their frames and stamps, and both actuations."""

import math
import time

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from node_harness import spin_for, spin_until
import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, Imu

from uam_common.geometry import quat_to_rot
from uam_common.ros.conversions import quaternion_to_array, stamp_to_sec, vector3_to_array
from uam_common.ros.qos import RELIABLE, SENSOR
from uam_perception.detector import DetectorConfig, TagDetector
from uam_sim.world.sim_node import SimClock, SimNode, SimNodeError, specific_force_b
from uam_sim.world.sim_world import default_world


class _Sink(Node):
    """Collects every output of the sim."""

    def __init__(self, context) -> None:
        super().__init__('sink', context=context)
        self.images, self.infos, self.wrenches, self.imus, self.odoms = [], [], [], [], []
        self.create_subscription(Image, 'camera/image_raw', self.images.append, SENSOR)
        self.create_subscription(CameraInfo, 'camera/camera_info', self.infos.append, RELIABLE)
        self.create_subscription(WrenchStamped, 'contact_wrench', self.wrenches.append,
                                 RELIABLE)
        self.create_subscription(Imu, 'imu', self.imus.append, RELIABLE)
        self.create_subscription(Odometry, 'ground_truth/odom', self.odoms.append, RELIABLE)
        self.force_pub = self.create_publisher(Vector3Stamped, 'cmd/force', RELIABLE)


@pytest.fixture
def graph(rclpy_context):
    nodes = []

    def make(**params):
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        sim = SimNode(context=rclpy_context, parameter_overrides=overrides)
        sink = _Sink(rclpy_context)
        executor = SingleThreadedExecutor(context=rclpy_context)
        executor.add_node(sim)
        executor.add_node(sink)
        nodes.append((sim, sink, executor))
        return sim, sink, executor

    yield make
    for sim, sink, executor in nodes:
        executor.shutdown()
        sim.close()
        sim.destroy_node()
        sink.destroy_node()


def test_sim_clock_caps_and_reanchors():
    clock = SimClock(max_step_s=0.05)
    assert clock.step(100.0, 0.0) == 0.0
    assert clock.step(100.01, 0.0) == pytest.approx(0.01)
    # A 1 s stall advances only 0.05 s and moves the stamp origin by the rest.
    assert clock.step(101.01, 0.01) == pytest.approx(0.05)
    assert clock.overruns == 1
    assert clock.lost_s == pytest.approx(0.95)
    assert clock.stamp_s(0.06) == pytest.approx(101.01)


def test_specific_force_at_hover_is_g_up():
    R = np.eye(3)
    a = specific_force_b(R, 1.5 * 9.81, np.zeros(3), np.zeros(3), 1.5)
    np.testing.assert_allclose(a, [0.0, 0.0, 9.81])


def test_outputs_frames_stamps_and_hover(graph):
    sim, sink, executor = graph(camera_rate_hz=50.0)
    t_start = sim.get_clock().now().nanoseconds * 1e-9
    spin_until(executor, lambda: len(sink.images) >= 25 and len(sink.odoms) >= 60, 1.5)
    assert len(sink.images) >= 20, 'camera frames at 50 Hz'
    assert len(sink.odoms) >= 50 and len(sink.imus) >= 50 and len(sink.wrenches) >= 50
    img = sink.images[-1]
    assert (img.width, img.height, img.encoding, img.step) == (640, 480, 'mono8', 640)
    assert img.header.frame_id == 'camera_optical' and len(img.data) == 640 * 480
    stamps = {stamp_to_sec(i.header.stamp) for i in sink.infos}
    assert stamp_to_sec(img.header.stamp) in stamps, 'camera_info carries the image stamp'
    info = sink.infos[-1]
    assert info.k[0] == pytest.approx(220.0) and info.k[2] == pytest.approx(320.0)
    # Frames 20 ms apart (ticks of 10 ms), stamps near the ROS clock. The sim runs on the
    # wall clock: on a loaded machine a tick can be late; the node then counts the late
    # tick and the skipped frame and does not burst to catch up. Only gaps the node itself
    # reported may leave the schedule.
    image_stamps = np.array([stamp_to_sec(i.header.stamp) for i in sink.images])
    gaps = np.diff(image_stamps)
    assert np.all(gaps > 0.005), 'no burst of frames after a late tick'
    reported = sim.counters['frames_skipped'] + sim.clock_map.overruns
    off_schedule = gaps >= 0.045
    assert np.count_nonzero(off_schedule) <= reported
    assert np.mean(gaps[~off_schedule]) == pytest.approx(0.02, abs=0.002)
    now = sim.get_clock().now().nanoseconds * 1e-9
    assert t_start - 0.1 <= image_stamps[0] and image_stamps[-1] <= now + 1e-3
    assert now - image_stamps[-1] < 0.3
    # The tag of the built-in world is in view and detectable.
    gray = np.frombuffer(bytes(img.data), np.uint8).reshape(480, 640)
    assert TagDetector(DetectorConfig()).detect(gray) is not None
    # Hover without commands: stays put (launch hold), level, accelerometer reads +g.
    odom = sink.odoms[-1]
    p = np.array([odom.pose.pose.position.x, odom.pose.pose.position.y,
                  odom.pose.pose.position.z])
    np.testing.assert_allclose(p, default_world().p0_w, atol=0.01)
    assert odom.header.frame_id == 'world' and odom.child_frame_id == 'base_link'
    imu = sink.imus[-1]
    assert imu.header.frame_id == 'base_link'
    np.testing.assert_allclose(vector3_to_array(imu.linear_acceleration), [0, 0, 9.81],
                               atol=0.05)
    np.testing.assert_allclose(abs(quaternion_to_array(imu.orientation)[0]), 1.0, atol=1e-6)
    # No contact in the air: the wrench is the sensor's noise and bias only.
    forces = np.array([vector3_to_array(w.wrench.force) for w in sink.wrenches])
    assert np.all(np.abs(forces.mean(axis=0)) < 0.06)
    assert 0.02 < forces[:, 2].std() < 0.1
    assert sink.wrenches[-1].header.frame_id == 'base_link'


def test_force_command_moves_the_plant_and_bad_commands_are_counted(graph):
    sim, sink, executor = graph(camera_rate_hz=25.0)
    spin_until(executor, lambda: len(sink.odoms) > 5, 0.3)
    # Thrust vector tilted towards +x: the UAM accelerates along +x, roll/pitch follow.
    f_w = np.array([2.0, 0.0, 1.5 * 9.81])
    bad = Vector3Stamped()
    bad.vector.x = math.nan
    sink.force_pub.publish(bad)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        msg = Vector3Stamped()
        msg.header.frame_id = 'world'
        msg.vector.x, msg.vector.y, msg.vector.z = (float(v) for v in f_w)
        sink.force_pub.publish(msg)
        spin_for(executor, 0.02, step_s=0.01)
    assert sim.counters['bad_command'] == 1
    assert sim.counters['commands'] > 20
    odom = sink.odoms[-1]
    assert odom.twist.twist.linear.x > 0.3
    R = quat_to_rot(quaternion_to_array(odom.pose.pose.orientation))
    np.testing.assert_allclose(R[:, 2], f_w / np.linalg.norm(f_w), atol=0.02)


def test_mavlink_actuation_launch_hold_until_armed(graph, free_udp_port):
    port = free_udp_port()
    # Nobody answers: the autopilot stays disarmed and the plant keeps its launch hold.
    sim, sink, executor = graph(actuation='mavlink', mavlink_url=f'udpout:127.0.0.1:{port}')
    spin_until(executor, lambda: len(sink.odoms) > 60, 0.8)
    assert sim._autopilot is not None and not sim._autopilot.armed
    assert sim._autopilot.counters.heartbeats_sent >= 1
    z = sink.odoms[-1].pose.pose.position.z
    assert z == pytest.approx(default_world().p0_w[2], abs=0.01)


@pytest.mark.parametrize('name, value, match', [
    ('actuation', 'teleport', 'actuation'),
    ('disturbance', 'storm', 'disturbance'),
    ('tick_rate_hz', 5.0, 'tick_rate_hz'),
])
def test_bad_parameters_are_refused(rclpy_context, name, value, match):
    with pytest.raises(ValueError, match=match):
        node = SimNode(context=rclpy_context, parameter_overrides=[Parameter(name, value=value)])
        node.destroy_node()
    assert issubclass(SimNodeError, ValueError)


def test_scenario_world_is_the_headless_runners(graph):
    from uam_sim.world.scenario import load_scenario

    scn = load_scenario('paper_sim')
    sim, sink, executor = graph(scenario='paper_sim', seed=3)
    spin_until(executor, lambda: len(sink.odoms) > 20 and len(sink.images) > 5, 0.6)
    assert sim.world.disturbance_kind == scn.disturbance_kind == 'time_varying'
    np.testing.assert_allclose(sim.world.p0_w, scn.p0_w)
    np.testing.assert_allclose(sim.world.plant_config.R_c, scn.plant.R_c)
    odom = sink.odoms[0]
    p = [odom.pose.pose.position.x, odom.pose.pose.position.y, odom.pose.pose.position.z]
    np.testing.assert_allclose(p, scn.p0_w, atol=0.01)
    # The same camera (and seed offset) as the runner renders the same first frame.
    img = np.frombuffer(bytes(sink.images[0].data), np.uint8).reshape(480, 640)
    p_cam, r_cam = scn.make_plant(3).camera_pose_w()
    ref = scn.make_camera(3).render(p_cam, r_cam)
    corners = TagDetector(DetectorConfig()).detect(img)
    ref_corners = TagDetector(DetectorConfig()).detect(ref)
    assert corners is not None and ref_corners is not None
    np.testing.assert_allclose(corners, ref_corners, atol=1.0)
    assert sink.infos[0].k[0] == pytest.approx(scn.camera.focal_px)
