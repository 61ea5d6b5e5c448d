"""PX4 over uXRCE-DDS (px4_msgs): the ``px4_bridge`` front-end of the shared bridge core."""
