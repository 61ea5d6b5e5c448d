"""Flight bags: rosbag2 (MCAP, metadata version 9) record, play, info and repair.

Pure modules (no rclpy): ``errors``, ``writer``, ``reader``, ``repair``.
ROS modules: ``ros_qos``, ``recorder``, ``player``.
"""

from uam_bag.errors import BagError

__all__ = ['BagError']
