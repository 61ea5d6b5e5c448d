# Paper experiment, Table IV, Task A (DESIGN §12): a vertical board in front, a taught
# rectangle. R_v = Rotzyx(-90, 0, -90) deg -> z_v = +X_w (x_v = -Y_w, y_v = -Z_w).
# The board is the plane x = 1.0 m facing -X_w; the tag (0.08 m) is on it at 1.5 m height.
# The arm points forward 0.6 m, so the tip touches the board at the depth q_z* = 0.6 m.
# In view: with c = 775 px the 0.08 m tag spans 103 px at 0.6 m; the rectangle
# q_x* in [-0.06, 0.06] m, q_y* in [-0.04, 0.04] m keeps it within u in [190, 450],
# v in [137, 343] px (level body); test_scenario.py checks it along the whole reference.
name: paper_experiment_a
description: Table IV Task A, board in front, slide along a taught rectangle
duration_s: 45.0
seed: 0
rates: {physics_hz: 500.0, camera_hz: 50.0, control_hz: 50.0}
camera_delay_frames: 1
disturbance:                    # Table IV: d ~ N(0, 0.1), band-limited (1 s)
  kind: random
  std_n: [0.1, 0.1, 0.1]
plant:
  mass_kg: 3.0
  attitude_tau_s: 0.1
  max_thrust_n: 60.0
  max_tilt_rad: 0.5
  tool_offset_b: [0.6, 0.0, 0.0]
  camera_offset_b: [0.0, 0.0, 0.0]
  sensor_noise_n: 0.1           # DESIGN §11 floor: the paper's Task A fez STD 0.113 N with the fan off
  sensor_bias_n: [0.02, 0.02, 0.02]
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
  contact_depth_m: 0.6
  retreat_m: 0.2
  # h* is 0.5 N and the board's damping 80 N s/m: touching at 6 mm/s keeps the onset
  # (about c v + f_detect) under 1.5 h* (docs/safety.md)
  touch_speed_mps: 0.006
  slow_zone_m: 0.04
  trajectory:
    type: rectangle
    center_m: [0.0, 0.0]
    width_m: 0.12
    height_m: 0.08
    speed_mps: 0.02
    laps: 1
