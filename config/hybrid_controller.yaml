# Parameters of uam_control/hybrid_controller (see controller_node.py; units and ranges in
# uam_control/params.py). Defaults: the paper simulation, Table I; the sliding reference is
# the paper's q* = [0.05 t - 0.1, 0.1 sin t, 0.35] m for 10 s. Gains may change at run time.
# /**/hybrid_controller: this node in any namespace (a plain "hybrid_controller:" would apply in the root one only)
/**/hybrid_controller:
  ros__parameters:
    k_s: 2.0                                      # observer gain k_s of (14), 1/s
    lambda_: 2.0                                  # observer gain lambda of s = q_dot + lambda q (12), 1/s
    k_d: 3.0                                      # observer gain k_d of (15)
    k_c: 1.5                                      # positioning gain k_c of (26), 1/s
    gamma: 1.5                                    # positioning gain gamma of (26), 1/s
    M: 10.0                                       # target impedance inertia M of (30)
    C: 30.0                                       # target impedance damping C of (30) (needs C^2 >= 4 M K)
    K: 3.0                                        # target impedance stiffness K of (30)
    k_r: 2.0                                      # impedance gain k_r of (38), 1/s
    h_star_n: [0.0, 0.0, 5.0]                     # desired tool force h* in V, N
    f_min_n: 0.5                                  # smallest commanded thrust, N
    f_max_n: 30.0                                 # largest commanded thrust, N (> m g)
    max_tilt_rad: 0.6                             # tilt limit of the thrust direction, rad
    d_hat_limit_n: 10.0                           # bound on |d_hat| per axis, N
    force_filter_tau_s: 0.04                      # low-pass on the measured contact force, s
    contact_depth_m: 0.35                         # q*_z in contact and sliding, m
    standoff_m: 0.15                              # extra depth while positioning and in HOLD, m
    approach_xy_m: [-0.1, 0.0]                    # q*_x, q*_y while positioning, m
    tol_m: 0.02                                   # positioning tolerance on |e|, m
    t_settle_s: 1.0                               # time within tolerance before CONTACT, s
    f_detect_n: 1.0                               # contact detected when h_z exceeds this, N
    t_detect_s: 0.1                               # contact detected after h_z > f_detect_n for this long, s
    force_tol_n: 0.5                              # contact settled when |e_f,z| stays below this, N
    t_force_settle_s: 1.0                         # time the force stays settled before SLIDING, s
    force_filter_s: 0.5                           # low-pass of e_f used by the settle test, s
    f_approach_n: 2.0                             # desired force while approaching, N
    t_force_ramp_s: 1.0                           # h* ramp after contact onset, s
    t_abort_s: 0.05                               # low-pass of the force for the f_abort test, s
    t_contact_timeout_s: 15.0                     # no contact within this -> RETREAT, s
    t_lost_s: 0.5                                 # tag lost longer than this -> HOLD, s
    f_abort_n: 0.0                                # contact force above this -> RETREAT, N (0 = 2 h*_z)
    t_stale_s: 0.3                                # attitude or force data older than this -> HOLD, s
    retreat_depth_m: 0.6                          # q*_z of the retreat, m (> contact_depth_m)
    retreat_time_s: 4.0                           # RETREAT lasts this long before DONE, s
    t_lost_contact_s: 0.3                         # in or near contact, tag lost longer than this -> HOLD with a back-off, s
    t_hold_max_s: 1.0                             # longest commanding without image feedback, then HANDOVER, s
    t_hold_resume_s: 10.0                         # a HOLD that has not resumed within this hands over, s
    backoff_speed_mps: 0.1                        # largest speed of the HOLD / RETREAT references and of the blind back-off, m/s
    backoff_accel_mps2: 1.0                       # acceleration of the blind back-off, m/s^2
    backoff_distance_m: 0.06                      # length of the blind back-off along the surface normal, m
    blind_brake_1ps: 2.0                          # blind: the last image rate decays at this rate, 1/s (0 = no braking)
    approach_speed_mps: 0.1                       # largest approach speed in CONTACT before the touch, m/s
    touch_speed_mps: 0.03                         # approach speed within slow_zone_m of the contact depth, m/s
    slow_zone_m: 0.05                             # the slow part of the approach, m
    slide_ramp_s: 1.0                             # the sliding reference reaches its speed over this time, s (0: a jump)
    approach_overshoot_m: 0.05                    # the approach reference goes this far past the contact depth, m
    env_tilt_rad: 0.55                            # safety envelope: largest commanded tilt, rad
    env_thrust_frac: 0.95                         # safety envelope: largest commanded thrust / f_max_n
    env_accel_mps2: 4.0                           # safety envelope: largest commanded image acceleration, m/s^2
    env_jerk_mps3: 30.0                           # safety envelope: largest rate of the low-passed acceleration, m/s^3
    env_speed_mps: 0.6                            # safety envelope: largest image error rate |e_dot|, m/s
    env_filter_s: 0.1                             # safety envelope: low-pass of the acceleration for its rate, s
    env_time_s: 0.1                               # safety envelope: time outside it before the reaction, s
    env_distance_m: 0.25                          # safety envelope: largest growth of |e| beyond its value at the mode's entry, m
    auto_resume: false                            # HANDOVER -> POSITIONING by itself once the tag is tracked and still
    t_resume_s: 2.0                               # auto_resume: the tag tracked and still this long, s
    resume_rate_mps: 0.05                         # auto_resume: |q_dot| below this counts as still, m/s
    trajectory.type: 'ramp_sine'                  # sliding reference: ramp_sine | rectangle | raster | hold | file
    trajectory.file: ''                           # taught trajectory file (YAML/CSV) for type file
    trajectory.duration_s: 10.0                   # ramp_sine / hold: sliding duration, s
    trajectory.x0_m: -0.1                         # ramp_sine: q*_x at t = 0; hold: q*_x, m
    trajectory.x_rate_mps: 0.05                   # ramp_sine: q*_x rate, m/s
    trajectory.y_amp_m: 0.1                       # ramp_sine: q*_y amplitude, m
    trajectory.y_omega_radps: 1.0                 # ramp_sine: q*_y angular frequency, rad/s
    trajectory.y0_m: 0.0                          # hold: q*_y, m
    trajectory.center_m: [0.0, 0.0]               # rectangle: centre (q*_x, q*_y), m
    trajectory.origin_m: [-0.1, -0.05]            # raster: first corner (q*_x, q*_y), m
    trajectory.width_m: 0.12                      # rectangle / raster: extent along q_x, m
    trajectory.height_m: 0.08                     # rectangle / raster: extent along q_y, m
    trajectory.speed_mps: 0.02                    # rectangle: mean path speed, m/s
    trajectory.laps: 1                            # rectangle: number of laps
    trajectory.lines: 4                           # raster: number of passes
    trajectory.segment_s: 3.0                     # raster: duration of each segment, s
    control_rate_hz: 50.0                         # control rate of the tag-loss timer and of taught trajectories, Hz
    lost_periods: 1.5                             # the timer steps with q = None after this many control periods without a moment
    command_gap_s: 0.1                            # a timer step publishes its command only after this long without moments, s
    approach_at_trajectory_start: true            # position to the start (q*_x, q*_y) of the sliding trajectory instead of approach_xy_m
    auto_start: false                             # start (IDLE -> POSITIONING) on the first valid sample
    teach_output: 'taught_trajectory.yaml'        # file written when teaching ends (.yaml, .yml or .csv)
    teach_hold: false                             # in TEACH command the hover thrust m g e3 instead of nothing
    teach_smoothing_window_s: 0.5                 # local-polynomial smoothing window of the taught trajectory, s
    teach_a_star_px2: 0.0                         # a* stored with a taught trajectory, px^2 (0 = none)
    max_future_s: 0.5                             # messages stamped further ahead of the node clock are dropped, s
    method: proposed                              # proposed | proposed_ff | no_observer | ref23 | ref25 (uam-graph --method)
    friction.mu0: 0.1                             # proposed_ff: initial friction coefficient mu_hat (the surface's mu as known)
    friction.k_mu: 0.2                            # proposed_ff: adaptation gain of mu_hat (0: fixed mu0), 1/s
    friction.mu_max: 1.0                          # proposed_ff: largest mu_hat
    friction.v_eps_mps: 0.005                     # proposed_ff: regularisation speed of the friction direction, m/s
    friction.v_min_mps: 0.01                      # proposed_ff: least reference speed for the adaptation, m/s
    friction.h_min_n: 0.2                         # proposed_ff: least normal force for the model, N
    friction.h_adapt_n: 1.0                       # proposed_ff: least normal force for the adaptation, N
    friction.sensor_axes: 'normal'                # proposed_ff: the force sensor, normal (the model acts) or xyz (off)
