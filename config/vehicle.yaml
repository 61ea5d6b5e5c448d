# Values the whole vehicle shares, read by every node: uam-graph and the launch file pass
# `--params-file config/vehicle.yaml --params-file config/<node>.yaml` (the ROS 2 wildcard
# node name /** applies them to whichever node declares them). Set once here, not in the
# per-node files (test/test_parameter_files.py checks); declared (range, unit, meaning) once,
# in uam_common/vehicle.py (VehicleSettings). A node refuses a key here that is neither its
# own nor vehicle-wide. Defaults: the paper simulation.
/**:
  ros__parameters:
    mass_kg: 1.5                                  # UAM mass m, kg (observer, controller, image_moments, mavlink_bridge)
    r_v_zyx_rad: [-1.5707963267948966, 0.0, 3.141592653589793]  # virtual camera attitude R_v = Rz(a) Ry(b) Rx(c) in W, rad
    r_c_zyx_rad: [-1.5707963267948966, 0.0, 3.141592653589793]  # camera attitude in base_link (looking down), Rotzyx, rad
    sensor_rotation_zyx_rad: [0.0, 0.0, 0.0]      # force-sensor frame in base_link, Rotzyx, rad (zero: the wrench is in FLU)
    camera_offset_b_m: [0.0, 0.0, 0.0]            # camera optical centre in base_link, m (tf base_link -> camera_optical)
    tool_offset_b_m: [0.0, 0.0, -0.35]            # tool tip in base_link, m (tf base_link -> tool_tip, force_sensor)
