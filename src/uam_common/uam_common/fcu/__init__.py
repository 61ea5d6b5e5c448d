"""The bridge core every drone-stack front-end shares (pure: no rclpy, no message packages).

- ``frames``: ENU/FLU <-> NED/FRD vectors and quaternions;
- ``session``: the command watchdog, command tickets, the hover-thrust learner, the setpoint
  stream tracker and ``FcuSession``, the protocol each front-end's session implements
  (MAVLink: ``uam_bridge.link.BridgeLink``; PX4 uXRCE-DDS: ``uam_px4.session``; MAVROS:
  ``uam_mavros.session``);
- ``authority``: the hold rule (who flies the vehicle) over any ``FcuSession``;
- ``exchange``: the non-blocking ``fcu/arm`` / ``fcu/offboard`` exchange state machine;
- ``state``: the ``fcu/state`` JSON body;
- ``offboard_loss``: the autopilot's offboard-loss time (PX4 ``COM_OF_LOSS_T``, ArduPilot
  ``GUID_TIMEOUT``) against ``max_offboard_loss_s``, the gate of ``fcu/offboard true``
  (docs/safety.md rule 16; read by the MAVLink bridge);
- ``timesync``: an autopilot clock mapped onto the local clock.

The ROS shell over these is ``uam_common.ros.fcu_shell.FcuBridgeNode``.
"""
