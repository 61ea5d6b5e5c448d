"""tf and marker messages from the plain values of ``uam_common.scene``.

``/tf`` and ``/tf_static`` carry ``tf2_msgs/msg/TFMessage`` (absolute names, as tf2 has
them; QoS ``qos.TF`` and ``qos.TF_STATIC``). A venv without a ROS install gets tf2_msgs from
the fixture of ``interfaces/`` (``tools/build_interfaces.py``, run by the set-up).
"""

from typing import Iterable, Optional

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, TransformStamped
from rclpy.node import Node
from rclpy.publisher import Publisher
from std_msgs.msg import ColorRGBA, Header
from tf2_msgs.msg import TFMessage

from uam_common.ros.qos import TF, TF_STATIC
from uam_common.scene import MarkerSpec, Transform
from visualization_msgs.msg import ImageMarker, Marker, MarkerArray

TF_TOPIC = '/tf'
TF_STATIC_TOPIC = '/tf_static'


def transform_msg(tf: Transform, stamp: Time) -> TransformStamped:
    """Return one ``TransformStamped`` of a :class:`~uam_common.scene.Transform`."""
    msg = TransformStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = tf.parent
    msg.child_frame_id = tf.child
    t = msg.transform.translation
    t.x, t.y, t.z = tf.translation
    r = msg.transform.rotation
    r.w, r.x, r.y, r.z = tf.rotation_wxyz
    return msg


def tf_message(transforms: Iterable[Transform], stamp: Time) -> TFMessage:
    """Return a ``TFMessage`` of the transforms, all stamped ``stamp``."""
    return TFMessage(transforms=[transform_msg(tf, stamp) for tf in transforms])


def tf_publisher(node: Node, static: bool = False) -> Publisher:
    """Return a ``TFMessage`` publisher on ``/tf`` or (``static``) ``/tf_static``."""
    return node.create_publisher(TFMessage, TF_STATIC_TOPIC if static else TF_TOPIC,
                                 TF_STATIC if static else TF)


def _color(rgba) -> ColorRGBA:
    return ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def marker_msg(spec: MarkerSpec, stamp: Time) -> Marker:
    """Return the ``visualization_msgs/Marker`` of a :class:`~uam_common.scene.MarkerSpec`."""
    m = Marker()
    m.header.stamp = stamp
    m.header.frame_id = spec.frame
    m.ns = spec.ns
    m.id = int(spec.id)
    m.type = int(spec.kind)
    m.action = Marker.DELETE if spec.delete else Marker.ADD
    m.pose.position.x, m.pose.position.y, m.pose.position.z = spec.position
    o = m.pose.orientation
    o.w, o.x, o.y, o.z = spec.rotation_wxyz
    m.scale.x, m.scale.y, m.scale.z = spec.scale
    m.color = _color(spec.color)
    m.lifetime = Duration()
    m.frame_locked = spec.frame != 'world'
    m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in spec.points]
    m.colors = [_color(c) for c in spec.colors]
    m.text = spec.text
    return m


def marker_array(specs: Iterable[MarkerSpec], stamp: Optional[Time]) -> MarkerArray:
    """Return a ``MarkerArray`` of the specs, all stamped ``stamp`` (None: zero)."""
    stamp = Time() if stamp is None else stamp
    return MarkerArray(markers=[marker_msg(s, stamp) for s in specs])


class GrowingMarkers:
    """A ``MarkerArray`` built once whose line strips grow in place.

    Building a message point by point costs ~10 us per point in Python: a path of a few
    hundred points rebuilt at every publication stalled the simulator's tick for 16 ms.
    Here each point is converted once, when it is added; a publication only re-stamps the
    markers and serializes them. A strip longer than ``max_points`` loses its oldest half.
    """

    def __init__(self, specs: Iterable[MarkerSpec], max_points: int = 6000) -> None:
        self.msg = marker_array(specs, None)
        self._by_ns = {m.ns: m for m in self.msg.markers}
        self.max_points = int(max_points)

    def extend(self, ns: str, points, colors=()) -> None:
        """Append points (m) and, optionally, one colour per point to marker ``ns``."""
        m = self._by_ns[ns]
        m.points.extend(Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points)
        m.colors.extend(_color(c) for c in colors)
        if len(m.points) > self.max_points:
            cut = len(m.points) // 2
            del m.points[:cut]
            del m.colors[:min(cut, len(m.colors))]

    def stamped(self, stamp: Time) -> MarkerArray:
        """Return the array with every marker stamped ``stamp`` (the same object)."""
        for m in self.msg.markers:
            m.header.stamp = stamp
        return self.msg


CORNERS_COLOR = (0.1, 1.0, 0.2, 1.0)


def corners_image_marker(corners_px, header: Header) -> ImageMarker:
    """Return the detected tag outline as an ``ImageMarker`` polygon (pixels, image header).

    Image viewers (Foxglove's Image panel, rqt) draw it over the frame of the same stamp.
    """
    m = ImageMarker()
    m.header = header
    m.ns = 'tag_corners'
    m.type = ImageMarker.POLYGON
    m.action = ImageMarker.ADD
    m.scale = 2.0
    m.outline_color = _color(CORNERS_COLOR)
    m.filled = 0
    m.lifetime = Duration(sec=0, nanosec=200_000_000)
    m.points = [Point(x=float(u), y=float(v), z=0.0) for u, v in corners_px]
    return m
