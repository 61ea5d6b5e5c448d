# Parameters of uam_perception/image_moments (see image_moments_node.py for units and ranges).
# Defaults: the paper's simulation, Table I (c = 220 px, R_v = Rotzyx(-pi/2, 0, pi), m = 1.5 kg).
# /**/image_moments: this node in any namespace (a plain "image_moments:" would apply in the root one only)
/**/image_moments:
  ros__parameters:
    focal_px: 220.0
    tag_size_m: 0.1
    z_star_m: 0.35
    a_star_px2: 0.0                                     # 0 = 2 c^2 s^2 / z*^2
    use_model_input: true
    model_input_timeout_s: 0.2
    accel_noise_mps2: 0.8
    meas_noise_m: 0.002
    max_gap_s: 0.5
    init_rate_std_mps: 0.5
    imu_buffer_s: 1.0
    attitude_tolerance_s: 0.05     # nearest sample / extrapolation when not interpolating
    max_attitude_gap_s: 0.2        # longest imu gap interpolated across (slerp)
    attitude_wait_s: 0.2           # corners wait this long for an imu sample after their stamp
    attitude_lead_s: 0.015         # ... unless the newest is at most this much older (it is held)
    max_future_s: 0.5
