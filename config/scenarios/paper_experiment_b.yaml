# Paper experiment, Table IV, Task B (DESIGN §12): the board of Task A, 30 s of contact
# under the fan (run with and without the observer).
# R_v = Rotzyx(-90, 0, -90) deg -> z_v = +X_w (x_v = -Y_w, y_v = -Z_w).
# The board is the plane x = 1.0 m facing -X_w; the tag (0.08 m) is on it at 1.5 m height.
# The arm points forward 0.6 m (compliant: 6 mm under h*), so q_z* = 0.594 m in contact.
# In view: with c = 775 px the 0.08 m tag spans 103 px at 0.6 m, centred in the image
# while holding q* = [0, 0, 0.594]; test_scenario.py checks it.
# The fan (DESIGN §11): the paper says only that a small fan faces the work area, and its
# no-observer row has RMSE ~ STD on every image axis, so its force is zero-mean: a
# band-limited force per world axis, on from the start. Its amplitudes are calibrated on the
# paper's no-observer row ONLY (docs/paper_tables.md, "Task B: the fan"): Y_W (along the
# board, = -x_v) on qx 0.80 cm, Z_W (= -y_v) on qy 0.45 cm, X_W (the board normal) on fez
# STD 0.26 N; the proposed and [23] rows are then predictions. Correlation time 1 s, not
# fitted: DESIGN §11's band-limited disturbance (the paper's random rows), the slow
# wandering of a fan's wake over a work area of about a metre.
name: paper_experiment_b
description: Table IV Task B, 30 s of contact on the board under a fan (zero-mean, on from the start)
duration_s: 52.0
seed: 0
rates: {physics_hz: 500.0, camera_hz: 50.0, control_hz: 50.0}
camera_delay_frames: 1
disturbance:
  kind: none
  gust:                 # the fan: zero mean, band-limited, on from the start (see above)
    direction_w: [0.0, 1.0, 0.0]
    mean_n: 0.0
    turbulence_std_xyz_n: [0.17, 0.04, 0.0]   # N per W axis: the calibration (docs/paper_tables.md)
    turbulence_tau_s: 1.0
    start_s: 0.0
    ramp_s: 0.0
plant:
  mass_kg: 3.0
  attitude_tau_s: 0.1
  max_thrust_n: 60.0
  max_tilt_rad: 0.5
  tool_offset_b: [0.6, 0.0, 0.0]
  camera_offset_b: [0.0, 0.0, 0.0]
  sensor_noise_n: 0.1           # the paper's Task A floor: fez STD 0.113 N with the fan off
  sensor_bias_n: [0.02, 0.02, 0.02]
  # The servo arm's normal compliance (plant.py): Table VI's fez-STD / x-STD is 66-92 N/m
  # in all three columns (the force follows the position through ~80 N/m), so the arm is
  # 83.3 N/m, 80 N/m in series with the 2000 N/m board. Damping 2 N s/m: the arm's corner
  # k_t / c_t = 42 rad/s lies well above the loop's ~2 rad/s, a spring where it matters.
  tool_stiffness_n_per_m: 83.3
  tool_damping_ns_per_m: 2.0
  surface:
    point_w: [1.0, 0.0, 0.0]
    normal_w: [-1.0, 0.0, 0.0]
    stiffness_n_per_m: 2000.0   # 0.5 N -> 0.25 mm
    damping_ns_per_m: 80.0      # damping ratio 0.52 with 3 kg
    friction_mu: 0.1
realism:                        # how the real vehicle differs from the model above (DESIGN §11)
  mass_error: 0.08              # plant mass = 1.08 x the model's
  hover_thrust_error: -0.05          # thrust at the configured hover command = 0.95 x the model weight
  thrust_curve: quadratic       # T ~ u^2 (config/mavlink_bridge.yaml: thrust_model quadratic)
  thrust_lag_s: 0.03
  rotor_drag_nspm: 0.1
  attitude_bias_deg: 0.5        # roll/pitch bias of the autopilot's estimate, axis per seed
  attitude_noise_deg: 0.2
  attitude_delay_s: 0.005
  camera_imu_offset_s: 0.003
  camera_mount_error_deg: 0.5
  force_sensor_axes: xyz        # xyz | normal (uam-eval --force-sensor)
  force_bias_drift_n_per_sqrt_s: 0.005
  force_saturation_n: 30.0
camera:
  width: 640
  height: 480
  focal_px: 775.0
  blur_sigma_px: 0.8
  noise_sigma: 3.0
  corner_jitter_px: 0.35  # corner noise >= 0.3 px (DESIGN §11); pixel noise alone: ~0.1 px
  tag_family: DICT_APRILTAG_36h11
  tag_id: 0
  tag_size_m: 0.08
tag:
  center_w: [1.0, 0.0, 1.5]
  rot_zyx_deg: [-90.0, 0.0, 90.0]   # tag x = -Y_w, y = +Z_w, z = -X_w (facing the UAM)
virtual_camera:
  rot_zyx_deg: [-90.0, 0.0, -90.0]
start:
  p0_w: [0.1, 0.05, 1.47]   # q0 = [0.05, -0.03, 0.9]: offset from the stand-off [-0.06, -0.04, 0.75]
  yaw0_deg: 0.0
controller:
  mass_kg: 3.0
  dt_s: 0.02
  focal_px: 775.0
  M: 5.0
  C: 6.0
  K: 1.0
  k_s: 1.2
  lambda_: 2.0
  k_d: 2.0
  k_c: 1.5
  gamma: 1.5
  k_r: 1.0
  h_star: [0.0, 0.0, 0.5]
  f_min: 1.0
  f_max: 60.0
  max_tilt: 0.5
mission:
  standoff_m: 0.15
  # q*_z in contact: the arm (0.6 m) compressed by h* / 83.3 N/m = 6 mm, so that x (the
  # normal) measures the error from where h* holds, not the arm's static compression
  contact_depth_m: 0.594
  retreat_m: 0.2
  # h* is 0.5 N and the board's damping 80 N s/m: touching at 6 mm/s keeps the onset
  # (about c v + f_detect) under 1.5 h* (docs/safety.md)
  touch_speed_mps: 0.006
  slow_zone_m: 0.04
  # Task B holds 0.5 N on a board under a fan's gusts: 2 h* = 1.0 N is within the gusts'
  # force swing (seen: 1.01 N low-passed at 19 s), so the board case aborts at 3 h*
  f_abort_n: 1.5
  trajectory:
    type: hold
    duration_s: 30.0
    x0_m: 0.0
    y0_m: 0.0
