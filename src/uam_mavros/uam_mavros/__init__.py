"""MAVROS (mavros_msgs): the ``mavros_bridge`` front-end of the shared bridge core."""
