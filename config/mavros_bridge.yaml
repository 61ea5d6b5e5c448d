# Parameters of uam_mavros/mavros_bridge (see docs/stacks.md and mavros_bridge_node.py).
# Defaults suit MAVROS on PX4 (mavros px4.launch) with its default /mavros namespace.
# /**/mavros_bridge: this node in any namespace (a plain "mavros_bridge:" would apply in the root one only)
/**/mavros_bridge:
  ros__parameters:
    mavros_prefix: '/mavros'         # mavros 2.15.0 publishes under /mavros/mavros: set it here
    autopilot: 'px4'                 # px4 (OFFBOARD, AUTO.LOITER) | ardupilot (GUIDED_NOGPS, LOITER)
    hover_thrust: 0.5                # PX4 MPC_THR_HOVER / ArduPilot MOT_THST_HOVER
    thrust_model: 'quadratic'        # linear | quadratic; MAVROS sends the number as it is (no thrust_scaling for PX4)
    setpoint_rate_hz: 50.0
    command_timeout_s: 0.2           # -> level hover setpoint
    failsafe_timeout_s: 1.0          # -> hold mode requested
    failsafe_mode: 'hold'            # hold | posctl | land
    hold_mode: 'hold'                # hold | posctl: flies whenever the controller does not command
    link_timeout_s: 3.0              # silence of a connected mavros/state -> link lost
    ack_timeout_s: 1.0               # wait for a service answer before calling again
    command_retries: 1
    max_tilt_rad: 0.6
    yaw_ref_rad: 0.0
    hold_current_yaw: true
    resume_offboard: true
    spin_rate_hz: 200.0
