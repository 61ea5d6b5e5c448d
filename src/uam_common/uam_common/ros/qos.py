"""Quality-of-service profiles of the UAM graph, defined once for every node.

- ``SENSOR``: best effort, keep last 5, volatile: camera images and other
  high-rate sensor streams where a late sample is worthless (rclpy's
  ``qos_profile_sensor_data``); what the sim offers its images with.
- ``LATEST``: best effort, keep last 1, volatile: a subscription that wants only the
  newest sample of a stream. A newer sample replaces one still waiting in the queue, so a
  node that fell behind takes the newest and never works through a backlog. Best effort
  matches both reliable and best-effort publishers (a reliable subscription would not
  match a best-effort publisher).
- ``RELIABLE``: reliable, keep last 10, volatile: control-rate streams
  (moments, disturbance, commands, wrench, imu) where every sample counts; what every
  publisher of those streams offers.
- ``LATCHED``: reliable, keep last 1, transient local: state topics such as
  ``controller/mode`` and ``fcu/state`` that a late joiner must still receive.

Subscriptions, per topic and node (publishers keep the profile of ``TOPIC_QOS``):

- ``camera/image_raw`` in ``tag_detector``: ``LATEST``. A frame is only worth detecting
  while it is the newest one; a stale one is dropped by its stamp (``stale_frame``).
- ``tag/corners`` in ``image_moments``: ``LATEST``: only the newest corners are turned
  into moments when several are waiting.
- ``imu`` in ``image_moments``: ``RELIABLE``: every sample that arrives is buffered (the
  attitude is looked up at the corners' stamp, up to a second back); when the queue
  overflows, the buffer interpolates across the gap (``max_attitude_gap_s``).
- ``imu`` in ``disturbance_observer`` and ``hybrid_controller``: ``LATEST``: they use
  the newest attitude only (the wrench conversion and the attitude age).
- ``contact_wrench`` in ``image_moments``, ``disturbance_observer`` and
  ``hybrid_controller``: ``LATEST``: each keeps only the newest force.
- everything else (``image_moments``, its rate, ``cmd/force``, ``disturbance``,
  ``camera/camera_info``): the profile of ``TOPIC_QOS``.

``/diagnostics`` (diagnostic_msgs/DiagnosticArray, absolute name, every node at 1 Hz) is
``RELIABLE`` as the ROS convention has it (reliable, keep last); ``uam-bag record --all``
records it (the Jazzy typestore of ``rosbags`` knows diagnostic_msgs).
"""

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

SENSOR = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

LATEST = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

RELIABLE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

# tf2's own profiles: /tf reliable, keep last 100, volatile; /tf_static reliable, keep last
# 1, transient local (each publisher sends all of its static transforms in one message).
TF = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

TF_STATIC = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

# Relative, as every topic of a vehicle: ``/diagnostics`` at the root, ``/uav1/diagnostics``
# under a namespace, so that the readiness of one vehicle's nodes never reaches the
# MissionClient of another in the same domain (the statuses are named by node name only).
DIAGNOSTICS_TOPIC = 'diagnostics'

# The known part of the contact force (geometry_msgs/Vector3Stamped, W, N) that a
# hybrid_controller flying proposed_ff publishes (uam_control.friction.ContactFeedforward);
# disturbance_observer and image_moments add it to the measured f_e.
CONTACT_FEEDFORWARD_TOPIC = 'controller/contact_feedforward'

# Topic -> the profile its publishers offer, for tools (recorder, graph tests) that need
# the graph's QoS by name.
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
    DIAGNOSTICS_TOPIC: RELIABLE,
    '/tf': TF,
    '/tf_static': TF_STATIC,
    'sim/markers': LATCHED,
    'controller/markers': LATCHED,
    'controller/force': RELIABLE,
    'controller/force_reference': RELIABLE,
    'tag/corners_marker': RELIABLE,
    CONTACT_FEEDFORWARD_TOPIC: RELIABLE,
}
