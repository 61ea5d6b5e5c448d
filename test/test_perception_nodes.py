"""In-process tests of the ``tag_detector`` and ``image_moments`` nodes (private Context).

Each test builds the node with ``context=`` and ``parameter_overrides=``, a test node that
publishes synthetic messages, and spins a SingleThreadedExecutor in bounded loops.
"""

import math
import time

import cv2
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Point32, PolygonStamped, Vector3Stamped, WrenchStamped
from node_harness import NodeHarness
import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, Imu

from uam_common.attitude import AttitudeBuffer, slerp
from uam_common.diagnostics import ERROR, HealthConfig, HealthConfigError, NodeHealth, OK, WARN
from uam_common.geometry import quat_to_rot, rot_to_quat, rot_x, rot_zyx
from uam_common.ros.conversions import (array_to_quaternion, array_to_vector3, sec_to_stamp,
                                        stamp_to_sec, vector3_to_array)
from uam_common.ros.qos import RELIABLE, SENSOR
from uam_perception.image_moments_node import ImageMomentsNode
from uam_perception.tag_detector_node import NodeConfigError, TagDetectorNode

W, H = 320, 240
R_V = rot_zyx(-math.pi / 2, 0.0, math.pi)


def tag_image(x0: int = 100, y0: int = 60, side: int = 96):
    """Return a mono8 image with AprilTag 36h11 id 0 and its true corners (cv2.aruco order)."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    marker = cv2.aruco.generateImageMarker(dictionary, 0, side)
    img = np.full((H, W), 255, dtype=np.uint8)
    img[y0:y0 + side, x0:x0 + side] = marker
    # The black square spans pixel centres x0 .. x0 + side - 1: its outer edges are half a
    # pixel outside them.
    lo, hi = -0.5, side - 0.5
    corners = np.array([[x0 + lo, y0 + lo], [x0 + hi, y0 + lo], [x0 + hi, y0 + hi],
                        [x0 + lo, y0 + hi]])
    return img, corners


def image_msg(gray: np.ndarray, t_s: float, encoding: str = 'mono8') -> Image:
    if encoding == 'mono8':
        data, step = gray.tobytes(), gray.shape[1]
    elif encoding == 'bgr8':
        data, step = np.repeat(gray[..., None], 3, axis=2).tobytes(), 3 * gray.shape[1]
    else:
        raise ValueError(encoding)
    msg = Image(encoding=encoding, width=gray.shape[1], height=gray.shape[0], step=step)
    msg.header.stamp = sec_to_stamp(t_s)
    msg.header.frame_id = 'camera_optical'
    msg.data = data
    return msg


def camera_info(f: float = 220.0, t_s: float = 0.0) -> CameraInfo:
    msg = CameraInfo(width=W, height=H)
    msg.header.stamp = sec_to_stamp(t_s)
    msg.k = [f, 0.0, W / 2.0, 0.0, f, H / 2.0, 0.0, 0.0, 1.0]
    msg.d = [0.0] * 5
    return msg


class Harness(NodeHarness):
    """The perception nodes' harness: publishers added one by one, matched before a test."""

    def pub(self, topic, msg_type, qos=RELIABLE):
        self.pubs[topic] = self.tester.create_publisher(msg_type, topic, qos)
        return self.pubs[topic]

    def wait_matched(self, timeout_s: float = 3.0):
        if not self.spin_until(lambda: all(p.get_subscription_count() > 0
                                           for p in self.pubs.values()), timeout_s):
            raise AssertionError('publishers never matched')


@pytest.fixture
def detector(rclpy_context):
    node = TagDetectorNode(context=rclpy_context, parameter_overrides=[
        Parameter('publish_debug_image', value=True)])
    h = Harness(rclpy_context, node)
    h.pub('camera/image_raw', Image, SENSOR)
    h.pub('camera/camera_info', CameraInfo)
    h.collect('tag/corners', PolygonStamped)
    h.collect('tag/debug_image', Image, SENSOR)
    h.wait_matched()
    yield h
    h.close()


def test_detector_publishes_corners_with_the_image_header(detector):
    img, truth = tag_image()
    detector.pubs['camera/camera_info'].publish(camera_info())
    t = detector.now_s() - 0.01
    detector.pubs['camera/image_raw'].publish(image_msg(img, t))
    assert detector.spin_until(lambda: detector.got['tag/corners'])
    msg = detector.got['tag/corners'][0]
    assert msg.header.frame_id == 'camera_optical'
    assert abs(stamp_to_sec(msg.header.stamp) - t) < 1e-6
    pts = np.array([[p.x, p.y] for p in msg.polygon.points])
    assert pts.shape == (4, 2) and all(p.z == 0.0 for p in msg.polygon.points)
    np.testing.assert_allclose(pts, truth, atol=0.6)
    assert detector.spin_until(lambda: detector.got['tag/debug_image'])
    dbg = detector.got['tag/debug_image'][0]
    assert (dbg.encoding, dbg.width, dbg.height) == ('mono8', W, H)


def test_detector_bad_images_are_dropped_and_counted_node_keeps_running(detector):
    img, truth = tag_image()
    t0 = detector.now_s() - 0.3
    pub = detector.pubs['camera/image_raw']
    bad_enc = image_msg(img, t0)
    bad_enc.encoding = 'yuv422'
    short = image_msg(img, t0 + 0.01)
    short.data = bytes(W * H - 7)
    # One at a time: the subscription keeps only the newest frame.
    for n, msg in enumerate((bad_enc, short, image_msg(img, t0 + 100.0)), 1):   # last: future
        pub.publish(msg)
        assert detector.spin_until(lambda: sum(detector.node.drops.values()) >= n)
    assert detector.node.drops['bad_encoding'] == 1
    assert detector.node.drops['bad_size'] == 1
    assert detector.node.drops['future_stamp'] == 1
    assert detector.got['tag/corners'] == []
    detector.pubs['camera/camera_info'].publish(camera_info(f=0.0))
    pub.publish(image_msg(img, t0 + 0.2, 'bgr8'))     # a good colour frame still works
    assert detector.spin_until(lambda: detector.got['tag/corners'])
    pts = np.array([[p.x, p.y] for p in detector.got['tag/corners'][0].polygon.points])
    np.testing.assert_allclose(pts, truth, atol=0.6)
    pub.publish(image_msg(img, t0 + 0.1))             # older than the last accepted one
    assert detector.spin_until(lambda: detector.node.drops.get('out_of_order', 0) == 1)
    assert detector.node.drops['bad_camera_info'] == 1
    assert len(detector.got['tag/corners']) == 1


def test_detector_publishes_nothing_without_a_tag(detector):
    blank = np.full((H, W), 200, dtype=np.uint8)
    detector.pubs['camera/image_raw'].publish(image_msg(blank, detector.now_s()))
    assert detector.spin_until(lambda: detector.node.images == 1)
    detector.spin_for(0.1)
    assert detector.got['tag/corners'] == [] and detector.node.drops == {}


def test_detector_takes_the_newest_frame_and_skips_stale_ones(detector):
    img, truth = tag_image()
    pub = detector.pubs['camera/image_raw']
    now = detector.now_s()
    pub.publish(image_msg(img, now - 2.0))      # a frame from a backlog, > max_input_age_s old
    assert detector.spin_until(lambda: detector.node.drops.get('stale_frame') == 1)
    assert detector.got['tag/corners'] == []
    # Three frames arrive while the node is busy: only the newest is waiting afterwards.
    stamps = [now - 0.1 + 0.01 * k for k in range(3)]
    for t in stamps:
        pub.publish(image_msg(img, t))
    time.sleep(0.3)                             # not spinning: the frames queue up
    assert detector.spin_until(lambda: detector.got['tag/corners'])
    detector.spin_for(0.2)
    assert detector.node.images == 2
    assert [stamp_to_sec(m.header.stamp) for m in detector.got['tag/corners']] == \
        pytest.approx([stamps[-1]], abs=1e-6)
    assert detector.node.drops == {'stale_frame': 1}


def test_detector_counts_the_frames_it_left_out_on_diagnostics(detector):
    """Issue 20: degrade on purpose, and say so: ``frames skipped`` on /diagnostics."""
    detector.collect('/diagnostics', DiagnosticArray)
    img, _ = tag_image()
    pub, info = detector.pubs['camera/image_raw'], detector.pubs['camera/camera_info']
    now = detector.now_s()
    stale = now - 2.0
    info.publish(camera_info(t_s=stale))
    pub.publish(image_msg(img, stale))          # older than max_input_age_s: skipped
    assert detector.spin_until(lambda: detector.node.drops.get('stale_frame') == 1)
    stamps = [now - 0.1 + 0.01 * k for k in range(3)]
    for t in stamps:                            # three frames while the node is busy
        info.publish(camera_info(t_s=t))
        pub.publish(image_msg(img, t))
    time.sleep(0.3)
    assert detector.spin_until(lambda: detector.got['tag/corners'])
    assert detector.spin_until(lambda: detector.node.skips.skipped == 3)
    assert detector.node.skips.processed == 1   # only the newest went through the detector

    def reported():
        return [key_values(st) for st in statuses(detector.got['/diagnostics'],
                                                  'tag_detector')]
    assert detector.spin_until(lambda: any(v.get('frames skipped') == '3'
                                           for v in reported()), 3.5)
    assert [v['frames processed'] for v in reported() if v.get('frames skipped') == '3'][-1] \
        == '1'


def statuses(msgs, name):
    """Return the DiagnosticStatus entries named ``name`` in DiagnosticArray messages."""
    return [st for m in msgs for st in m.status if st.name == name]


def key_values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


def test_detector_diagnostics_carry_its_name_rates_and_drops(detector):
    detector.collect('/diagnostics', DiagnosticArray)
    got = detector.got['/diagnostics']
    img, _ = tag_image()
    bad = image_msg(img, detector.now_s())
    bad.encoding = 'yuv422'
    detector.pubs['camera/image_raw'].publish(bad)
    assert detector.spin_until(lambda: detector.node.drops.get('bad_encoding') == 1)
    detector.pubs['camera/image_raw'].publish(image_msg(img, detector.now_s()))
    assert detector.spin_until(lambda: detector.got['tag/corners'])

    def reported():
        return [st for st in statuses(got, 'tag_detector')
                if key_values(st).get('drop bad_encoding') == '1']
    assert detector.spin_until(lambda: any('out tag/corners (Hz)' in key_values(st)
                                           for st in reported()), 3.5)
    first = reported()[0]
    assert first.hardware_id == 'uam'
    assert first.level in (DiagnosticStatus.WARN, DiagnosticStatus.ERROR)
    assert 'dropped' in first.message
    values = key_values(reported()[-1])
    assert values['main input'] == 'camera/image_raw'
    assert float(values['in camera/image_raw (Hz)']) >= 0.0
    assert {'latency p50 (ms)', 'latency max (ms)', 'period (s)'} <= set(values)


def test_node_health_levels_rates_and_latency():
    h = NodeHealth('tag/corners', start_s=0.0)
    for k in range(10):
        h.input('tag/corners', latency_s=0.01 + 0.001 * k)
        h.input('imu')
        h.input('imu')
        h.output('image_moments')
    r = h.report(1.0, {})
    assert (r.level, r.message) == (OK, 'ok')
    assert r.value('in tag/corners (Hz)') == '10.0' and r.value('in imu (Hz)') == '20.0'
    assert r.value('out image_moments (Hz)') == '10.0'
    assert r.value('latency p50 (ms)') == '14.5' and r.value('latency max (ms)') == '19.0'
    t = 1.0
    for latency, level in ((0.2, WARN), (0.6, ERROR)):
        h.input('tag/corners', latency_s=latency)
        t += 1.0
        assert h.report(t, {}).level == level
    for drops, level in ((1, WARN), (6, ERROR)):            # 1, then 5 of 10 dropped
        for k in range(10):
            h.input('tag/corners', latency_s=0.01)
        t += 1.0
        r = h.report(t, {'no_attitude': drops})
        assert r.level == level and r.value('drop no_attitude') == str(drops)
        assert 'dropped' in r.message
    r = h.report(t + 1.0, {'no_attitude': 6})               # a silent period
    assert r.level == WARN and 'no tag/corners' in r.message
    assert r.value('in tag/corners (Hz)') == '0.0' and r.value('latency p50 (ms)') == '-'
    assert h.received == {'tag/corners': 32, 'imu': 20}
    with pytest.raises(HealthConfigError, match='latency_error_s'):
        HealthConfig(latency_warn_s=0.2, latency_error_s=0.1)


def test_detector_bad_parameter_raises_a_named_error(rclpy_context):
    with pytest.raises(NodeConfigError, match='family'):
        TagDetectorNode(context=rclpy_context,
                        parameter_overrides=[Parameter('family', value='APRIL')])
    with pytest.raises(NodeConfigError, match='min_side_px'):
        TagDetectorNode(context=rclpy_context,
                        parameter_overrides=[Parameter('min_side_px', value=1.0)])


# ----- image_moments --------------------------------------------------------------------

def square_corners(q_v: np.ndarray, s: float = 0.1, f: float = 220.0) -> np.ndarray:
    """Return the pixel corners (camera = virtual camera, R_vc = I) of a tag centred at q_v."""
    pts = []
    for dx, dy in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
        p = q_v + np.array([dx * s / 2, dy * s / 2, 0.0])
        pts.append([f * p[0] / p[2] + W / 2.0, f * p[1] / p[2] + H / 2.0])
    return np.array(pts)


def corners_msg(px: np.ndarray, t_s: float) -> PolygonStamped:
    msg = PolygonStamped()
    msg.header.stamp = sec_to_stamp(t_s)
    msg.header.frame_id = 'camera_optical'
    msg.polygon.points = [Point32(x=float(u), y=float(v), z=0.0) for u, v in px]
    return msg


def imu_msg(r_wb: np.ndarray, t_s: float) -> Imu:
    msg = Imu()
    msg.header.stamp = sec_to_stamp(t_s)
    msg.header.frame_id = 'base_link'
    msg.orientation = array_to_quaternion(rot_to_quat(r_wb))
    return msg


def vec_msg(v, t_s: float, frame: str = 'world') -> Vector3Stamped:
    msg = Vector3Stamped()
    msg.header.stamp = sec_to_stamp(t_s)
    msg.header.frame_id = frame
    msg.vector = array_to_vector3(v)
    return msg


def make_moments(context, **overrides):
    node = ImageMomentsNode(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in overrides.items()])
    h = Harness(context, node)
    for topic, typ in (('tag/corners', PolygonStamped), ('camera/camera_info', CameraInfo),
                       ('imu', Imu), ('cmd/force', Vector3Stamped),
                       ('contact_wrench', WrenchStamped), ('disturbance', Vector3Stamped)):
        h.pub(topic, typ)
    h.collect('image_moments', Vector3Stamped)
    h.collect('image_moments/rate', Vector3Stamped)
    h.wait_matched()
    return h


@pytest.fixture
def moments(rclpy_context):
    h = make_moments(rclpy_context)
    yield h
    h.close()


@pytest.fixture
def moments_no_wait(rclpy_context):
    h = make_moments(rclpy_context, attitude_wait_s=0.0)
    yield h
    h.close()


def test_moments_of_a_frontal_tag_and_the_rate_of_a_moving_one(moments):
    h = moments
    h.pubs['camera/camera_info'].publish(camera_info())
    assert h.spin_until(lambda: h.node._k is not None)
    level = np.eye(3)
    t0 = h.now_s() - 2.0
    dt, v = 0.02, np.array([0.1, -0.05, 0.0])      # q_dot in V, m/s
    n = 40
    h.pubs['imu'].publish(imu_msg(level, t0 - dt))
    assert h.spin_until(lambda: h.node.attitude.latest is not None)
    received = h.node.diagnostics.health.received
    for k in range(n):
        h.pubs['imu'].publish(imu_msg(level, t0 + k * dt))
        q = np.array([-0.05, 0.02, 0.35]) + v * k * dt
        h.pubs['tag/corners'].publish(corners_msg(square_corners(q), t0 + k * dt))
        # the corners subscription keeps only the newest message: let each one be taken
        assert h.spin_until(lambda: received['tag/corners'] == k + 1)
    assert h.spin_until(lambda: len(h.got['image_moments/rate']) == n)
    qs = h.got['image_moments']
    assert qs[0].header.frame_id == 'virtual_camera'
    assert abs(stamp_to_sec(qs[5].header.stamp) - (t0 + 5 * dt)) < 1e-6
    np.testing.assert_allclose(vector3_to_array(qs[0].vector), [-0.05, 0.02, 0.35], atol=1e-6)
    last = np.array([-0.05, 0.02, 0.35]) + v * (n - 1) * dt
    np.testing.assert_allclose(vector3_to_array(qs[-1].vector), last, atol=1e-6)
    rate = vector3_to_array(h.got['image_moments/rate'][-1].vector)
    np.testing.assert_allclose(rate, v, atol=0.01)
    assert h.node.drops == {}


def test_tilted_body_is_derotated_by_the_imu_attitude(moments):
    h = moments
    h.pubs['camera/camera_info'].publish(camera_info())
    assert h.spin_until(lambda: h.node._k is not None)
    tilt = rot_x(0.2)                       # body roll 0.2 rad
    q_true = np.array([0.03, -0.02, 0.4])   # tag centre relative to the camera in V
    # Camera frame = R_c = R_v at a level body; with the tilt, camera vectors map to V by
    # R_vc = R_v^T R R_v, so the camera sees p_c = R_vc^T p_v.
    r_vc = R_V.T @ tilt @ R_V
    corners_v = [q_true + np.array([dx * 0.05, dy * 0.05, 0.0])
                 for dx, dy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    px = []
    for p_v in corners_v:
        p_c = r_vc.T @ p_v
        px.append([220.0 * p_c[0] / p_c[2] + W / 2.0, 220.0 * p_c[1] / p_c[2] + H / 2.0])
    t0 = h.now_s() - 1.0
    h.pubs['imu'].publish(imu_msg(tilt, t0 - 0.01))
    h.pubs['imu'].publish(imu_msg(tilt, t0 + 0.01))
    h.spin_for(0.1)
    h.pubs['tag/corners'].publish(corners_msg(np.array(px), t0))
    assert h.spin_until(lambda: h.got['image_moments'])
    np.testing.assert_allclose(vector3_to_array(h.got['image_moments'][0].vector), q_true,
                               atol=1e-6)


def test_moments_bad_inputs_are_dropped_and_counted(moments_no_wait):
    h = moments_no_wait
    t0 = h.now_s() - 1.0
    good = square_corners(np.array([0.0, 0.0, 0.35]))
    h.pubs['tag/corners'].publish(corners_msg(good, t0))            # no camera_info yet
    assert h.spin_until(lambda: h.node.drops.get('no_camera_info') == 1)
    h.pubs['camera/camera_info'].publish(camera_info(f=0.0))
    assert h.spin_until(lambda: h.node.drops.get('bad_camera_info') == 1)
    h.pubs['tag/corners'].publish(corners_msg(good, t0 + 0.01))
    assert h.spin_until(lambda: h.node.drops.get('no_camera_info') == 2)
    h.pubs['camera/camera_info'].publish(camera_info())
    assert h.spin_until(lambda: h.node._k is not None)
    h.pubs['tag/corners'].publish(corners_msg(good, t0 + 0.02))     # no imu yet
    assert h.spin_until(lambda: h.node.drops.get('no_attitude') == 1)
    bad_imu = imu_msg(np.eye(3), t0)
    bad_imu.orientation.x = math.nan
    h.pubs['imu'].publish(bad_imu)
    assert h.spin_until(lambda: h.node.drops.get('bad_imu') == 1)
    for k in range(5):
        h.pubs['imu'].publish(imu_msg(np.eye(3), t0 + 0.02 * k))
    assert h.spin_until(lambda: h.node.attitude.latest is not None
                        and h.node.attitude.latest[0] >= t0 + 0.08 - 1e-6)
    h.pubs['cmd/force'].publish(vec_msg([math.inf, 0.0, 14.7], t0))
    wrench = WrenchStamped()
    wrench.header.stamp = sec_to_stamp(t0)
    wrench.wrench.force.z = math.nan
    h.pubs['contact_wrench'].publish(wrench)
    h.pubs['disturbance'].publish(vec_msg([0.0, math.nan, 0.0], t0))
    nan_pts = good.copy()
    nan_pts[2, 0] = math.nan
    # One at a time: the corners subscription keeps only the newest message.
    received = h.node.diagnostics.health.received
    for px, t in ((nan_pts, 0.03), (good[:3], 0.03), (np.zeros((4, 2)) + 5.0, 0.04),
                  (good, 0.06),                                     # accepted
                  (good, 0.05),                                     # out of order
                  (good, 50.0)):                                    # future
        seen = received['tag/corners']
        h.pubs['tag/corners'].publish(corners_msg(px, t0 + t))
        assert h.spin_until(lambda: received['tag/corners'] > seen)
    d = h.node.drops
    want = {'future_stamp': 1, 'bad_force': 1, 'bad_wrench': 1, 'bad_disturbance': 1,
            'bad_corners': 2, 'degenerate': 1, 'out_of_order': 1}
    assert h.spin_until(lambda: all(d.get(k) == v for k, v in want.items()))
    assert d['bad_force'] == 1 and d['bad_wrench'] == 1 and d['bad_disturbance'] == 1
    assert d['bad_corners'] == 2 and d['degenerate'] == 1 and d['out_of_order'] == 1
    assert len(h.got['image_moments']) == 1
    np.testing.assert_allclose(vector3_to_array(h.got['image_moments'][0].vector),
                               [0.0, 0.0, 0.35], atol=1e-6)


@pytest.mark.parametrize('wait_s', [0.0, 0.5])
def test_corners_wait_for_the_attitude_at_their_stamp(rclpy_context, wait_s):
    h = make_moments(rclpy_context, attitude_wait_s=wait_s)
    try:
        h.pubs['camera/camera_info'].publish(camera_info())
        assert h.spin_until(lambda: h.node._k is not None)
        t0 = h.now_s() - 1.0
        h.pubs['imu'].publish(imu_msg(np.eye(3), t0 - 0.2))         # too old for t0
        assert h.spin_until(lambda: h.node.attitude.latest is not None)
        h.pubs['tag/corners'].publish(corners_msg(square_corners(np.array([0, 0, 0.35])), t0))
        h.spin_for(0.05)
        tilt = rot_x(0.1)
        h.pubs['imu'].publish(imu_msg(tilt, t0 + 0.01))             # arrives after the corners
        if wait_s == 0.0:
            assert h.spin_until(lambda: h.node.drops.get('no_attitude') == 1)
            assert h.got['image_moments'] == []
        else:
            assert h.spin_until(lambda: h.got['image_moments'])
            q = vector3_to_array(h.got['image_moments'][0].vector)
            # Derotated by the attitude that arrived late (0.1 rad roll), not by the old one.
            assert abs(q[0]) + abs(q[1]) > 0.01 and h.node.drops == {}
    finally:
        h.close()


def tilted_corners(q_v: np.ndarray, r_wb: np.ndarray, s: float = 0.1, f: float = 220.0):
    """Return the pixel corners of a tag centred at ``q_v`` (V) seen from a body at ``r_wb``.

    Camera frame = R_c = R_v at a level body; with the attitude, camera vectors map to V by
    R_vc = R_v^T R R_v, so the camera sees p_c = R_vc^T p_v.
    """
    r_vc = R_V.T @ r_wb @ R_V
    px = []
    for dx, dy in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
        p_c = r_vc.T @ (q_v + np.array([dx * s / 2, dy * s / 2, 0.0]))
        px.append([f * p_c[0] / p_c[2] + W / 2.0, f * p_c[1] / p_c[2] + H / 2.0])
    return np.array(px)


def test_moments_use_corners_half_a_second_late_when_the_imu_history_covers_them(moments):
    h = moments
    h.pubs['camera/camera_info'].publish(camera_info())
    assert h.spin_until(lambda: h.node._k is not None)
    now = h.now_s()
    t_img = now - 0.5
    # IMU history at 20 Hz, level before the image and rolled by 0.15 rad after it, with a
    # 150 ms gap around the image stamp: the attitude at the stamp is 0.4 of the way.
    before = [t_img - 0.06 - 0.05 * k for k in range(8)][::-1]
    after = [t_img + 0.09 + 0.05 * k for k in range(9)]
    for t in before + after:
        h.pubs['imu'].publish(imu_msg(np.eye(3) if t < t_img else rot_x(0.15), t))
        assert h.spin_until(lambda: h.node.attitude.latest is not None
                            and h.node.attitude.latest[0] == pytest.approx(t, abs=1e-6))
    q_true = np.array([0.03, -0.02, 0.4])
    h.pubs['tag/corners'].publish(corners_msg(tilted_corners(q_true, rot_x(0.06)), t_img))
    assert h.spin_until(lambda: h.got['image_moments'])
    assert h.now_s() - t_img >= 0.5
    np.testing.assert_allclose(vector3_to_array(h.got['image_moments'][0].vector), q_true,
                               atol=1e-6)
    assert h.node.drops == {}


def test_moments_diagnostics_name_and_drop_counters(moments):
    h = moments
    h.collect('/diagnostics', DiagnosticArray)
    h.pubs['tag/corners'].publish(corners_msg(square_corners(np.array([0, 0, 0.35])),
                                              h.now_s()))          # no camera_info yet
    assert h.spin_until(lambda: h.node.drops.get('no_camera_info') == 1)
    assert h.spin_until(lambda: any(
        key_values(st).get('drop no_camera_info') == '1'
        for st in statuses(h.got['/diagnostics'], 'image_moments')), 3.5)
    values = key_values(statuses(h.got['/diagnostics'], 'image_moments')[-1])
    assert values['main input'] == 'tag/corners'


def test_corners_released_together_only_the_newest_is_used(rclpy_context):
    # attitude_wait_s 0.2 s by default; no lead, so that both corners wait
    h = make_moments(rclpy_context, attitude_lead_s=0.0)
    try:
        _released_together(h)
    finally:
        h.close()


def test_corners_just_past_the_newest_imu_sample_do_not_wait(rclpy_context):
    h = make_moments(rclpy_context)            # attitude_lead_s 0.015 s by default
    try:
        h.pubs['camera/camera_info'].publish(camera_info())
        assert h.spin_until(lambda: h.node._k is not None)
        t0 = h.now_s() - 0.1
        h.pubs['imu'].publish(imu_msg(np.eye(3), t0 - 0.01))
        assert h.spin_until(lambda: h.node.attitude.latest is not None)
        h.pubs['tag/corners'].publish(corners_msg(square_corners(np.array([0, 0, 0.35])), t0))
        assert h.spin_until(lambda: h.got['image_moments'])     # no newer sample came
        np.testing.assert_allclose(vector3_to_array(h.got['image_moments'][0].vector),
                                   [0.0, 0.0, 0.35], atol=1e-6)
        # 30 ms past the newest sample is beyond the lead: it waits
        h.pubs['tag/corners'].publish(corners_msg(square_corners(np.array([0, 0, 0.35])),
                                                  t0 + 0.03))
        h.spin_for(0.05)
        assert len(h.got['image_moments']) == 1
    finally:
        h.close()


def _released_together(h):
    h.pubs['camera/camera_info'].publish(camera_info())
    assert h.spin_until(lambda: h.node._k is not None)
    t0 = h.now_s() - 0.1
    h.pubs['imu'].publish(imu_msg(np.eye(3), t0 - 0.01))
    assert h.spin_until(lambda: h.node.attitude.latest is not None)
    received = h.node.diagnostics.health.received
    for k in range(2):                          # the IMU stream stalls: both corners wait
        h.pubs['tag/corners'].publish(corners_msg(square_corners(np.array([0, 0, 0.35])),
                                                  t0 + 0.02 * k))
        assert h.spin_until(lambda: received['tag/corners'] == k + 1)
    assert h.got['image_moments'] == []
    h.pubs['imu'].publish(imu_msg(np.eye(3), t0 + 0.03))
    assert h.spin_until(lambda: h.got['image_moments'])
    h.spin_for(0.05)
    assert [stamp_to_sec(m.header.stamp) for m in h.got['image_moments']] == \
        pytest.approx([t0 + 0.02], abs=1e-6)
    assert h.node.drops == {'stale_corners': 1}


def test_model_input_drives_the_rate_estimate(moments):
    """With the model (11) the rate follows an accelerating tag between measurements."""
    h = moments
    node = h.node
    t0 = h.now_s() - 1.0
    f = np.array([1.5, 0.0, 1.5 * 9.81])              # 1 m/s^2 along +x of W
    h.pubs['imu'].publish(imu_msg(np.eye(3), t0))
    h.pubs['cmd/force'].publish(vec_msg(f, t0))
    assert h.spin_until(lambda: node.inputs.force is not None and node.attitude.latest is not None)
    a = node.model_acceleration(t0 + 0.01)
    np.testing.assert_allclose(a, -R_V.T @ np.array([1.0, 0.0, 0.0]), atol=1e-9)
    assert node.model_acceleration(t0 + 1.0) is None   # the command is stale by then


def test_attitude_buffer_interpolates_and_refuses_far_stamps():
    buf = AttitudeBuffer(horizon_s=1.0, tolerance_s=0.05)
    assert buf.at(0.0) is None
    q0, q1 = rot_to_quat(np.eye(3)), rot_to_quat(rot_x(0.2))
    buf.add(1.0, q0)
    buf.add(1.02, q1)
    np.testing.assert_allclose(quat_to_rot(buf.at(1.01)), rot_x(0.1), atol=1e-9)
    np.testing.assert_allclose(buf.at(1.05), q1)          # newest, within tolerance
    assert buf.at(1.2) is None and buf.at(0.5) is None
    np.testing.assert_allclose(slerp(q0, q1, 0.25), rot_to_quat(rot_x(0.05)), atol=1e-9)


def test_attitude_buffer_interpolates_across_a_150_ms_gap():
    buf = AttitudeBuffer(horizon_s=1.0, tolerance_s=0.02, max_gap_s=0.2)
    buf.add(10.0, rot_to_quat(np.eye(3)))
    buf.add(10.15, rot_to_quat(rot_x(0.15)))
    for t, roll in ((10.0, 0.0), (10.05, 0.05), (10.075, 0.075), (10.15, 0.15)):
        np.testing.assert_allclose(quat_to_rot(buf.at(t)), rot_x(roll), atol=1e-9)
    narrow = AttitudeBuffer(horizon_s=1.0, tolerance_s=0.02, max_gap_s=0.1)
    narrow.add(10.0, rot_to_quat(np.eye(3)))
    narrow.add(10.15, rot_to_quat(rot_x(0.15)))
    assert narrow.at(10.075) is None                      # the gap is longer than allowed
    np.testing.assert_allclose(narrow.at(10.01), rot_to_quat(np.eye(3)))   # nearest


def test_attitude_buffer_serves_an_image_0_8_s_late_and_refuses_out_of_range_stamps():
    buf = AttitudeBuffer(horizon_s=1.0, tolerance_s=0.02, max_gap_s=0.2)
    rate_hz, t_end = 250.0, 3.0
    for k in range(int(t_end * rate_hz) + 1):           # roll = 0.1 rad/s * t, at 250 Hz
        buf.add(k / rate_hz, rot_to_quat(rot_x(0.1 * k / rate_hz)))
    assert len(buf) == 251 and buf.oldest_s == pytest.approx(t_end - 1.0)
    t_img = t_end - 0.8 + 0.0013                         # between two samples
    np.testing.assert_allclose(quat_to_rot(buf.at(t_img)), rot_x(0.1 * t_img), atol=1e-9)
    np.testing.assert_allclose(quat_to_rot(buf.at(t_end + 0.01)), rot_x(0.1 * t_end),
                               atol=1e-9)                # extrapolation within tolerance
    assert buf.at(t_end + 0.03) is None                   # past the newest sample
    assert buf.at(t_end - 1.05) is None                   # older than the history
    assert buf.at(-5.0) is None and buf.at(100.0) is None


def test_rendered_tag_through_detector_and_moments_gives_the_true_q(rclpy_context):
    """The perception chain on pixels: sim camera render -> tag_detector -> image_moments."""
    from uam_sim.world.camera import CameraConfig, TagCamera

    cam_cfg = CameraConfig(width=W, height=H, focal_px=220.0, noise_sigma=1.0,
                           corner_jitter_px=0.0)
    tag_w = np.array([0.3, -0.2, 0.0])
    camera = TagCamera(cam_cfg, tag_w, np.eye(3), seed=0)   # tag flat on the ground, face up
    det = TagDetectorNode(context=rclpy_context)
    mom = ImageMomentsNode(context=rclpy_context)           # R_c = R_v: the camera looks down
    h = Harness(rclpy_context, det)
    h.executor.add_node(mom)
    try:
        h.pub('camera/image_raw', Image, SENSOR)
        info_pub = h.pub('camera/camera_info', CameraInfo)
        imu_pub = h.pub('imu', Imu)
        h.collect('image_moments', Vector3Stamped)
        h.wait_matched()
        assert h.spin_until(lambda: mom.count_subscribers('tag/corners') > 0
                            and det.count_publishers('tag/corners') > 0)
        info_pub.publish(camera_info())
        assert h.spin_until(lambda: mom._k is not None)
        cases = [(np.array([0.33, -0.17, 0.40]), rot_x(0.08)),
                 (np.array([0.27, -0.22, 0.35]), rot_zyx(0.3, -0.06, 0.0))]
        for k, (p_cam, r_wb) in enumerate(cases):
            t = h.now_s() - 0.2 + 0.05 * k
            imu_pub.publish(imu_msg(r_wb, t - 0.01))
            imu_pub.publish(imu_msg(r_wb, t + 0.01))
            assert h.spin_until(lambda: mom.attitude.latest is not None
                                and mom.attitude.latest[0] > t)
            img = camera.render(p_cam, r_wb @ R_V).copy()
            n = len(h.got['image_moments'])
            h.pubs['camera/image_raw'].publish(image_msg(img, t))
            assert h.spin_until(lambda: len(h.got['image_moments']) == n + 1), det.detector.stats
            q = vector3_to_array(h.got['image_moments'][-1].vector)
            q_true = R_V.T @ (tag_w - p_cam)
            np.testing.assert_allclose(q, q_true, atol=2e-3)
        assert det.drops == {} and mom.drops == {}
    finally:
        h.close()
        mom.destroy_node()
