# Parameters of uam_control/disturbance_observer (see observer_node.py; units and ranges in
# uam_control/params.py). Defaults: the paper simulation, Table I (gains k_s, lambda, k_d
# may be changed at run time).
# /**/disturbance_observer: this node in any namespace (a plain "disturbance_observer:" would apply in the root one only)
/**/disturbance_observer:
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
    force_filter_tau_s: 0.04                      # force low-pass of the laws, s (the observer takes the raw force)
    input_timeout_s: 0.3                          # cmd/force older than this (vs the moments stamp) stops the observer, s
    max_future_s: 0.5                             # messages stamped further ahead of the node clock are dropped, s
    method: proposed                              # proposed | proposed_ff | no_observer | ref23 | ref25 (uam-graph --method)
