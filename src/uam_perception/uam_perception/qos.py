"""Quality-of-service profiles of the UAM graph, defined once for every node.

- ``SENSOR``: best effort, keep last 5, volatile: camera images and other
  high-rate sensor streams where a late sample is worthless (rclpy's
  ``qos_profile_sensor_data``).
- ``RELIABLE``: reliable, keep last 10, volatile: control-rate streams
  (moments, disturbance, commands, wrench, imu) where every sample counts.
- ``LATCHED``: reliable, keep last 1, transient local: state topics such as
  ``controller/mode`` and ``fcu/state`` that a late joiner must still receive.
"""

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

SENSOR = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

RELIABLE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

# Topic -> profile, for tools (recorder, graph tests) that need the graph's QoS by name.
TOPIC_QOS = {
    'camera/image_raw': SENSOR,
    'camera/camera_info': RELIABLE,
    'tag/corners': RELIABLE,
    'tag/debug_image': SENSOR,
    'image_moments': RELIABLE,
    'image_moments/rate': RELIABLE,
    'disturbance': RELIABLE,
    'cmd/force': RELIABLE,
    'controller/mode': LATCHED,
    'controller/error': RELIABLE,
    'contact_wrench': RELIABLE,
    'imu': RELIABLE,
    'ground_truth/odom': RELIABLE,
    'fcu/state': LATCHED,
}
