"""ROS glue of the simulated world: the drone-stack stand-ins (px4_msgs, mavros_msgs)."""
