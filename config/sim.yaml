# Parameters of uam_sim/sim (see sim_node.py for units and ranges).
# uam-graph writes its own copy with the scenario, seed, actuation and MAVLink port filled in.
# /**/sim: this node in any namespace (a plain "sim:" would apply in the root one only)
/**/sim:
  ros__parameters:
    scenario: 'paper_sim'            # config/scenarios/<name>.yaml, or a path; '' = built-in
    seed: 0
    disturbance: ''                  # '' = the scenario's; none | time_varying | constant | random | white
    ideal_plant: false               # true: every realism term off (the vehicle is its model)
    force_sensor_axes: ''            # '' = the scenario's; xyz | normal (one axis along the tool)
    actuation: 'force'               # force (cmd/force) | mavlink (simulated autopilot)
    mavlink_url: 'udpout:127.0.0.1:14540'   # the bridge listens with udpin on this port
    autopilot_flavour: 'px4'         # px4 | ardupilot
    autopilot_frontend: 'mavlink'    # mavlink (mavlink_url) | px4 (uXRCE-DDS stand-in) | mavros (MAVROS stand-in)
    fmu_namespace: ''                # px4 front-end: '' -> /fmu/..., '/px4_1' -> /px4_1/fmu/...
    mavros_prefix: '/mavros'         # mavros front-end: prefix of its topics and services
    hover_thrust: 0.5                # must match mavlink_bridge's thrust model
    thrust_model: 'quadratic'
    # mavlink: the autopilot's own position/velocity estimate its hold modes fly on
    hold_position_noise_m: 0.03      # white noise per axis (GNSS-like)
    hold_velocity_noise_mps: 0.03
    hold_drift_xy_m_per_sqrt_s: 0.015  # horizontal random walk: ~0.1 m after a minute
    hold_drift_z_m_per_sqrt_s: 0.005   # barometer drift
    hold_seed: -1                    # -1 = seed
    offboard_loss_timeout_s: 0.5     # COM_OF_LOSS_T / GUID_TIMEOUT: the last setpoint is flown this long; the bridge reads it (> 0.5: fcu/offboard refused)
    tick_rate_hz: 200.0              # physics timer; frames at the tick nearest each camera instant
    state_rate_hz: 100.0             # imu, contact_wrench, ground_truth/odom
    max_step_s: 0.05                 # cap on one advance (no spiral after a late tick)
    camera_rate_hz: 0.0              # 0 = the scenario's (50 Hz)
    camera_delay_frames: 0           # the real pipeline adds its own latency in the graph
    command_timeout_s: 0.5           # force mode: stale cmd/force -> level hover
    f_min_n: 0.5
    f_max_n: 30.0
    max_tilt_rad: 0.6
    imu_topic: 'imu'                 # uam-graph uses ground_truth/imu when the bridge runs
