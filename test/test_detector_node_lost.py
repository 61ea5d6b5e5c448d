"""The ``tag_detector`` node says why a frame had no tag: a counter and ``/diagnostics`` keys.

In-process (private Context, SingleThreadedExecutor through ``node_harness``); frames from the
project's renderer: the tag in view, then half of it beyond the left border.
"""

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped
from node_harness import NodeHarness
import numpy as np
from sensor_msgs.msg import Image
from uam_common.geometry import rot_zyx
from uam_common.ros.conversions import sec_to_stamp
from uam_common.ros.qos import SENSOR
from uam_perception.detector import LOST_REASONS
from uam_perception.tag_detector_node import TagDetectorNode
from uam_sim.world.camera import CameraConfig, TagCamera

R_V_SIM = rot_zyx(-np.pi / 2, 0.0, np.pi)


def _frame(cam: TagCamera, q_v) -> np.ndarray:
    return cam.render(-R_V_SIM @ np.asarray(q_v, dtype=float), R_V_SIM).copy()


def _msg(gray: np.ndarray, t_s: float) -> Image:
    msg = Image(encoding='mono8', width=gray.shape[1], height=gray.shape[0],
                step=gray.shape[1])
    msg.header.stamp = sec_to_stamp(t_s)
    msg.header.frame_id = 'camera_optical'
    msg.data = gray.tobytes()
    return msg


def test_lost_tag_reason_is_counted_and_on_diagnostics_and_nothing_is_published(
        rclpy_context):
    node = TagDetectorNode(context=rclpy_context)
    h = NodeHarness(rclpy_context, node)
    try:
        pub = h.tester.create_publisher(Image, 'camera/image_raw', SENSOR)
        h.collect('tag/corners', PolygonStamped)
        h.collect('/diagnostics', DiagnosticArray)
        assert h.spin_until(lambda: pub.get_subscription_count() > 0, 3.0)
        cam = TagCamera(CameraConfig(corner_jitter_px=0.0), np.zeros(3),
                        R_V_SIM @ rot_zyx(0.0, 0.0, np.pi), seed=1)
        assert set(node.tag_lost) == set(LOST_REASONS)
        pub.publish(_msg(_frame(cam, (-0.42, 0.0, 0.35)), h.now_s() - 0.01))   # 15 px in
        assert h.spin_until(lambda: len(h.got['tag/corners']) == 1)
        assert node.tag_lost == {r: 0 for r in LOST_REASONS}
        pub.publish(_msg(_frame(cam, (-0.5, 0.0, 0.35)), h.now_s() - 0.005))   # half out
        assert h.spin_until(lambda: node.images == 2)
        lost = [r for r, n in node.tag_lost.items() if n]
        assert lost and set(lost) <= {'left_image', 'at_edge'}
        assert len(h.got['tag/corners']) == 1             # no corners for the lost frame

        def reported():
            for m in h.got['/diagnostics']:
                for st in m.status:
                    kv = {v.key: v.value for v in st.values}
                    if st.name == 'tag_detector' and kv.get(f'tag lost {lost[0]}') == '1':
                        return kv
            return None
        assert h.spin_until(lambda: reported() is not None, 3.5)
        kv = reported()
        assert kv['tag lost reason'] == lost[0]
        assert all(f'tag lost {r}' in kv for r in LOST_REASONS)
    finally:
        h.close()


def test_opencv_runs_on_the_threads_the_parameter_gives(rclpy_context):
    """``opencv_threads`` sets OpenCV's threads for the process (1 by default; 0 leaves it)."""
    import cv2
    from rclpy.parameter import Parameter
    before = cv2.getNumThreads()
    try:
        cv2.setNumThreads(3)
        TagDetectorNode(context=rclpy_context).destroy_node()
        assert cv2.getNumThreads() == 1
        TagDetectorNode(context=rclpy_context, parameter_overrides=[
            Parameter('opencv_threads', value=2)]).destroy_node()
        assert cv2.getNumThreads() == 2
        TagDetectorNode(context=rclpy_context, parameter_overrides=[
            Parameter('opencv_threads', value=0)]).destroy_node()
        assert cv2.getNumThreads() == 2
    finally:
        cv2.setNumThreads(before)
