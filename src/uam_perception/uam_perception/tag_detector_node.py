"""ROS 2 node ``tag_detector``: fiducial corners in the camera image (DESIGN §9).

Thin shell around ``uam_perception.detector.TagDetector``; images are decoded by the pure
``uam_perception.image_codec``.

Topics (relative names):
    subscribes ``camera/image_raw`` (sensor_msgs/Image, LATEST QoS: best effort, keep last
        1): mono8, mono16, rgb8, bgr8, rgba8 or bgra8, row padding (``step``) and
        ``is_bigendian`` honoured. A newer frame replaces one still waiting, so a detector
        that fell behind takes the newest frame instead of working through a backlog; a
        frame older than ``max_input_age_s`` (node clock minus its stamp) is skipped.
    subscribes ``camera/camera_info`` (sensor_msgs/CameraInfo, RELIABLE): only checked
        (focal length > 0, size equal to the images'; the detector works in pixels) and
        counted (``frames skipped``); each one taken at the next image (polled,
        ``uam_common.ros.polled``: no wake-up of its own).
    publishes ``tag/corners`` (geometry_msgs/PolygonStamped, RELIABLE): the four corners
        (x = u px, y = v px, z = 0) in cv2.aruco order (top-left, top-right, bottom-right,
        bottom-left of the marker bitmap); header = the image header (stamp and frame_id).
        Nothing is published for a frame without the tag.
    publishes ``tag/corners_marker`` (visualization_msgs/ImageMarker, RELIABLE): the same
        corners as a polygon over the image (for image viewers; image header), while
        someone subscribes (building and sending it cost the vehicle CPU, issue 20).
    publishes ``tag/debug_image`` (sensor_msgs/Image mono8, SENSOR QoS) when
        ``publish_debug_image`` is true and someone subscribes: the frame with the corners.
    publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz): status
        ``tag_detector`` (``uam_common.ros.diagnostics.NodeDiagnostics``): image and corners
        rates, drop counters, image latency (p50, max); ``ready``
        (``uam_common.diagnostics.READINESS``): images and camera_info fresh, tag/corners
        published once; and why frames had no tag:
        ``tag lost <reason>`` (cumulative count per reason of
        ``uam_perception.detector.LOST_REASONS``: ``occluded``, ``at_edge``,
        ``left_image``, ``lost``, ``not_found``, ``bad_frame``) and ``tag lost reason``
        (the last frame's, ``-`` when it had the tag). A refused detection (an edge hidden
        or off the image) is not published: the controller sees a lost tag as before.
        ``frames skipped``: frames the camera sent (one ``camera_info`` each) that were
        never processed because a newer one was (replaced in the keep-last-1 queue while
        the node was busy, stale, or refused; ``uam_perception.frame_skips``), and
        ``frames processed``. When the CPU is short the node works on the newest frame and
        this counter says how many it left out (0 without ``camera_info``).

Parameters: ``PARAMETERS``, generated from the settings dataclasses ``DetectorConfig``,
``TagDetectorNodeSettings`` and ``StampSettings`` (units and ranges in each description; it
uses no vehicle-wide value, see ``uam_common.vehicle``); see
``config/tag_detector.yaml``. All read-only (they build the detector).
``opencv_threads`` (default 1) sets OpenCV's threads for the whole process: the detection
takes the same time on one thread, and a second one spinning between frames cost 0.8 ms of
CPU per 50 Hz frame in a process free to use two cores (``benchmarks/bench_perception.py
--threads``; pinned to one CPU, OpenCV starts one thread anyway).

Frames without the tag are counted in ``node.tag_lost[reason]`` (the detector's
``lost_reasons``), with a throttled info log when the reason is other than ``not_found``.

Bad input (dropped, counted in ``node.drops[reason]``, throttled warning, never a crash):
``bad_encoding``, ``bad_size``, ``future_stamp`` (more than ``max_future_s`` ahead of the
node clock), ``out_of_order`` (older than the last accepted image), ``stale_frame`` (older
than ``max_input_age_s``), ``bad_camera_info``, ``camera_info_size_mismatch`` (the image is
still processed).

The node helpers it uses (parameter tables, drop counters, stamp gate, ``run_node``) live
in ``uam_common.ros`` (``node``, ``inputs``, ``diagnostics``).
"""

from dataclasses import dataclass
import sys
from typing import List, Optional, Sequence, Tuple

import cv2
from geometry_msgs.msg import PolygonStamped
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from uam_common.diagnostics import READINESS
from uam_common.errors import NodeConfigError
from uam_common.ros import fast_msgs, polled
from uam_common.ros.conversions import stamp_to_sec
from uam_common.ros.diagnostics import NodeDiagnostics
from uam_common.ros.inputs import camera_info_problem, DropCounter
from uam_common.ros.node import declare_table, node_now_s, ParamTable, run_node, settings_table
from uam_common.ros.qos import LATEST, RELIABLE, SENSOR
from uam_common.ros.viz import corners_image_marker
from uam_common.settings import from_params, setting
from uam_common.stamps import StampGate, StampSettings
from uam_perception.detector import DetectorConfig, DetectorConfigError, TagDetector
from uam_perception.frame_skips import FrameSkips
from uam_perception.image_codec import (decode_gray, encode_mono8, ImageSizeError,
                                        UnsupportedEncodingError)
from visualization_msgs.msg import ImageMarker


@dataclass(frozen=True)
class TagDetectorNodeSettings:
    """The node shell's own settings (the detector's are ``DetectorConfig``)."""

    publish_debug_image: bool = setting(False, doc='publish tag/debug_image (mono8 with the '
                                                   'corners)')
    max_input_age_s: float = setting(0.5, lo=0.001, hi=60.0, unit='s',
                                     doc='images older than this (node clock minus stamp) '
                                         'are skipped (default: the tag-loss time t_lost_s '
                                         'of the controller)')
    opencv_threads: int = setting(1, lo=0, hi=256,
                                  doc="OpenCV's threads in this process (cv2.setNumThreads; "
                                      "0 = OpenCV's own choice, one per core): 1 by default, "
                                      'the detection is no faster with more and the idle '
                                      'workers spin (issue 20)')


PARAMETERS: ParamTable = settings_table(DetectorConfig, TagDetectorNodeSettings, StampSettings)


class TagDetectorNode(Node):
    """The ``tag_detector`` node (see the module docstring).

    Raises:
        NodeConfigError: for a bad parameter (the detector settings are validated too).
    """

    def __init__(self, **kwargs) -> None:
        super().__init__('tag_detector', **kwargs)
        p = declare_table(self, PARAMETERS)
        try:
            cfg = from_params(DetectorConfig, p)
        except DetectorConfigError as exc:
            raise NodeConfigError(str(exc)) from None
        self.detector = TagDetector(cfg)
        if p['opencv_threads'] > 0:    # process-wide: in onboard, for every node of it
            cv2.setNumThreads(int(p['opencv_threads']))
        self._debug = bool(p['publish_debug_image'])
        self._drops = DropCounter(self)
        self.drops = self._drops.counts
        self._gate = StampGate(self._drops, p['max_future_s'])
        self._max_age_s = p['max_input_age_s']
        self.tag_lost = self.detector.lost_reasons
        self.skips = FrameSkips()
        self.diagnostics = NodeDiagnostics(self, self.drops, 'camera/image_raw',
                                           readiness=READINESS['tag_detector'],
                                           extra=self._lost_values)
        self._info_size: Optional[Tuple[int, int]] = None
        self.images = 0
        self.published = 0
        self._pub = self.create_publisher(PolygonStamped, 'tag/corners', RELIABLE)
        self._pub_marker = self.create_publisher(ImageMarker, 'tag/corners_marker', RELIABLE)
        self._pub_debug = self.create_publisher(Image, 'tag/debug_image', SENSOR) \
            if self._debug else None
        self.create_subscription(Image, 'camera/image_raw', self._on_image, LATEST)
        # polled: every one taken at each image, none wakes the process (issue 20)
        self._info_reader = polled.subscribe(self, CameraInfo, 'camera/camera_info', RELIABLE,
                                             self._on_info, every=True,
                                             diagnostics=self.diagnostics, same_body=True)
        self._info_problem: Optional[str] = None
        self.get_logger().info(f'tag_detector: {cfg.family} id {cfg.tag_id}, refine '
                               f'{cfg.refine}, debug image {self._debug}, OpenCV threads '
                               f'{cv2.getNumThreads()}')

    def _lost_values(self) -> List[Tuple[str, str]]:
        """Return the lost-tag keys of ``/diagnostics``: counts per reason, the last one."""
        values = [(f'tag lost {reason}', str(int(n))) for reason, n in self.tag_lost.items()]
        return values + [('tag lost reason', self.detector.last_reason or '-'),
                         ('frames skipped', str(self.skips.skipped)),
                         ('frames processed', str(self.skips.processed))]

    def _on_info(self, msg: CameraInfo, stamp_ns: int, repeat: bool) -> None:
        """Count the frame the camera offered; check an info that differs from the last."""
        self.diagnostics.input('camera/camera_info')
        self.skips.offered(stamp_ns)
        if not repeat:                  # the same info again: the same verdict (polled)
            self._info_problem = camera_info_problem(msg)
            if self._info_problem is None:
                self._info_size = (int(msg.width), int(msg.height))
        if self._info_problem is not None:
            self._drops.drop('bad_camera_info', self._info_problem)

    def _on_image(self, msg: Image) -> None:
        self.images += 1
        self._info_reader.poll()          # the camera_info that came since (polled)
        t_s, now_s = stamp_to_sec(msg.header.stamp), node_now_s(self)
        self.diagnostics.input('camera/image_raw', msg.header.stamp, now_s)
        if not self._gate.accept('camera/image_raw', t_s, now_s):
            return
        if now_s - t_s > self._max_age_s:
            self._drops.drop('stale_frame', f'image stamped {t_s:.3f} s is {now_s - t_s:.3f} s '
                             f'old (> max_input_age_s = {self._max_age_s} s)')
            return
        try:
            gray = decode_gray(msg.encoding, msg.width, msg.height, msg.step, msg.data,
                               bool(msg.is_bigendian))
        except UnsupportedEncodingError as exc:
            self._drops.drop('bad_encoding', str(exc))
            return
        except ImageSizeError as exc:
            self._drops.drop('bad_size', str(exc))
            return
        if self._info_size is not None and self._info_size != (0, 0) and \
                self._info_size != (msg.width, msg.height):
            self._drops.drop('camera_info_size_mismatch',
                             f'image {msg.width}x{msg.height} but camera_info '
                             f'{self._info_size[0]}x{self._info_size[1]} (image still used)')
        self.skips.took(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        corners = self.detector.detect(gray)
        reason = self.detector.last_reason
        if reason is not None and reason != 'not_found':
            self.get_logger().info(f'no tag in the frame: {reason}', throttle_duration_sec=2.0)
        if corners is not None:
            self._pub.publish(fast_msgs.polygon_stamped(msg.header, corners.tolist()))
            self.diagnostics.output('tag/corners')
            self.published += 1
            if self._pub_marker.get_subscription_count() > 0:   # for viewers: none, no cost
                self._pub_marker.publish(corners_image_marker(corners, msg.header))
        if self._pub_debug is not None and self._pub_debug.get_subscription_count() > 0:
            self._pub_debug.publish(self._debug_image(msg, gray, corners))

    @staticmethod
    def _debug_image(msg: Image, gray: np.ndarray,
                     corners: Optional[Sequence[Sequence[float]]]) -> Image:
        img = gray.copy()
        if corners is not None:
            pts = np.round(np.asarray(corners) * 16).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(img, [pts], True, 255, 1, cv2.LINE_AA, shift=4)
            cv2.circle(img, tuple(int(v) for v in pts[0, 0]), 5 * 16, 0, 1, cv2.LINE_AA, 4)
        enc, w, h, step, data = encode_mono8(img)
        out = Image(encoding=enc, width=w, height=h, step=step, is_bigendian=0)
        out.header = msg.header
        out.data = data
        return out


def main(args: Optional[Sequence[str]] = None) -> int:
    """Run the node until Ctrl-C; return 1 for a bad configuration."""
    return run_node(TagDetectorNode, 'tag_detector', args, (NodeConfigError, ValueError))


if __name__ == '__main__':
    sys.exit(main())
