# Parameters of uam_px4/px4_bridge (see docs/stacks.md and px4_bridge_node.py).
# Defaults suit PX4 SITL / a vehicle whose uxrce_dds_client runs without a namespace.
# /**/px4_bridge: this node in any namespace (a plain "px4_bridge:" would apply in the root one only)
/**/px4_bridge:
  ros__parameters:
    fmu_namespace: ''                # '' -> /fmu/...; '/px4_1' -> /px4_1/fmu/... (uxrce_dds_client -n)
    target_system: 0                 # MAV_SYS_ID; 0 = from VehicleStatus.system_id
    target_component: 1
    source_system: 1                 # VehicleCommandAck comes back addressed to these
    source_component: 191
    hover_thrust: 0.5                # PX4 MPC_THR_HOVER
    thrust_model: 'quadratic'        # linear | quadratic (docs/stacks.md: identifying the thrust model)
    setpoint_rate_hz: 50.0           # VehicleAttitudeSetpoint + OffboardControlMode while the stream runs
    command_timeout_s: 0.2           # -> level hover setpoint
    failsafe_timeout_s: 1.0          # -> hold mode requested
    failsafe_mode: 'hold'            # hold (AUTO.LOITER) | posctl | land
    hold_mode: 'hold'                # hold | posctl: flies whenever the controller does not command
    link_timeout_s: 3.0              # VehicleStatus silence -> link lost
    ack_timeout_s: 0.5
    command_retries: 2
    max_tilt_rad: 0.6
    yaw_ref_rad: 0.0
    hold_current_yaw: true
    resume_offboard: true
    spin_rate_hz: 200.0
    attitude_source: 'attitude'      # attitude (vehicle_attitude) | odometry (vehicle_odometry: q + rates)
