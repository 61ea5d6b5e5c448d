# Paper simulation, Table I (DESIGN §12): a horizontal blade below, camera looking down.
# Frames: W = ENU. R_v = Rotzyx(-90, 0, 180) deg -> z_v = -Z_w; q = R_v^T (p_tag - p_cam):
# x_v = -Y_w, y_v = -X_w, z_v = -Z_w.
# The blade top is the plane z = 0 with the tag lying on it; the arm tip hangs 0.35 m below
# the camera, so the tip touches the blade at the sliding depth q_z* = 0.35 m.
# In view: at q_z = 0.35 m with c = 220 px the sliding reference q_x* in [-0.1, 0.4] m,
# q_y* in [-0.1, 0.1] m keeps the 0.1 m tag within u in [226, 603], v in [146, 334] px
# (level body); test_scenario.py checks it along the whole reference.
name: paper_sim
description: Table I blade inspection, fly in, contact, slide q* = [0.05 t - 0.1, 0.1 sin t, 0.35]
duration_s: 34.0
seed: 0
rates: {physics_hz: 500.0, camera_hz: 50.0, control_hz: 50.0}
camera_delay_frames: 1
disturbance:
  kind: time_varying
plant:
  mass_kg: 1.5
  attitude_tau_s: 0.08
  max_thrust_n: 30.0
  max_tilt_rad: 0.6
  tool_offset_b: [0.0, 0.0, -0.35]
  camera_offset_b: [0.0, 0.0, 0.0]
  sensor_noise_n: 0.1           # DESIGN §11 floor: the paper's Task A fez STD 0.113 N with the fan off
  sensor_bias_n: [0.02, 0.02, 0.02]
  surface:
    point_w: [0.0, 0.0, 0.0]
    normal_w: [0.0, 0.0, 1.0]
    stiffness_n_per_m: 2500.0   # 5 N -> 2.0 mm (the static penetration is most of the z error)
    damping_ns_per_m: 90.0      # damping ratio 0.73 with 1.5 kg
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
  focal_px: 220.0
  blur_sigma_px: 0.8
  noise_sigma: 3.0
  corner_jitter_px: 0.35  # corner noise >= 0.3 px (DESIGN §11); pixel noise alone: ~0.1 px
  tag_family: DICT_APRILTAG_36h11
  tag_id: 0
  tag_size_m: 0.1
tag:
  center_w: [0.0, 0.0, 0.0]
  rot_zyx_deg: [-90.0, 0.0, 0.0]   # tag x = -Y_w (image right), y = +X_w (image up), z = +Z_w
virtual_camera:
  rot_zyx_deg: [-90.0, 0.0, 180.0]
start:
  p0_w: [0.1, -0.15, 0.9]   # q0 = [-0.15, 0.1, 0.9]: offset from the stand-off [-0.1, 0, 0.5]
  yaw0_deg: 0.0
controller:
  mass_kg: 1.5
  dt_s: 0.02
  focal_px: 220.0
  M: 10.0
  C: 30.0
  K: 3.0
  k_s: 2.0
  lambda_: 2.0
  k_d: 3.0
  k_c: 1.5
  gamma: 1.5
  k_r: 2.0
  h_star: [0.0, 0.0, 5.0]
  f_min: 0.5
  f_max: 30.0
  max_tilt: 0.6
mission:
  standoff_m: 0.15
  contact_depth_m: 0.35
  retreat_m: 0.2
  trajectory:
    type: ramp_sine
    duration_s: 10.0
    x0_m: -0.1
    x_rate_mps: 0.05
    y_amp_m: 0.1
    y_omega_radps: 1.0
