# tethered_ukf estimator parameters (ROS 2 parameter-file format).
#   ros2 run tethered_ukf estimator_node --ros-args --params-file config/estimator.yaml
#   tethered-ukf replay BAG --config config/estimator.yaml
# Every parameter, its unit and its allowed range: tethered_ukf/config.py (ESTIMATOR_PARAMS).
# The values here are the built-in defaults.
# "/**" applies to whichever node is given this file, under any namespace or node name
# (a key "estimator_node:" is silently skipped by /uav/estimator_node).
/**:
  ros__parameters:
    frames:
      anchor: tether_anchor        # PS, ENU axes: parent frame of the pose
      base_link: base_link         # helicopter body, FLU, origin at the centre of mass
      imu: imu_link                # the frame_id each input's messages should carry
      magnetometer: magnetometer_link
      altimeter: altimeter_link
      encoders: base_link
      check_frame_ids: true        # a mismatch is counted and warned about once
    mounting:                      # sensor axes in base_link: roll, pitch, yaw [deg] of
                                   # base_link -> frames.<sensor>, as tf2 / URDF give them
      imu_rpy_deg: [0.0, 0.0, 0.0] # [180.0, 0.0, 0.0] for an FRD IMU
      magnetometer_rpy_deg: [0.0, 0.0, 0.0]
      from_tf: false               # live, with tf2_ros: the mounting from /tf_static
    inputs:
      use_message_covariance: false  # noise from the messages' covariances when valid
    autostart: true                # lifecycle: configure and activate at start
    executor: events               # rclpy's EventsExecutor (single: SingleThreadedExecutor)
    publish_tf: true               # live TF (tf2_ros): anchor -> base_link, platform -> anchor
    publish_sensor_tf: true        # static base_link -> sensor frames (false with a URDF)
    topics:
      imu: imu/data
      encoders: tether/joint_states
      magnetometer: magnetic_field
      altimeter: altimeter
      platform_odom: platform/odom
      odom: tethered_ukf/odom
      pose: tethered_ukf/pose
      tether: tethered_ukf/tether
      pose_with_covariance: tethered_ukf/pose_with_covariance
      tether_std: tethered_ukf/tether_std
    encoder_joint_names: [tether_q1, tether_q2]  # input and output names of q1, q2
    tether_length_joint_name: tether_q3          # output name of q3
    use_mag: true                  # false: no magnetometer (README "Sensor sets")
    use_altimeter: true            # false: no altimeter
    without_mag:
      initial_yaw_deg: 0.0         # use_mag false: the heading at the start (ENU yaw)
    without_altimeter:
      initial_tether_length_m: 10.0  # use_altimeter false: q3 at the start
    platform_motion: auto          # known | unknown | auto
    rate_hz: 100.0
    platform_timeout_s: 0.5        # auto mode: odometry older than this = platform unknown
    max_imu_gap_s: 0.5             # a longer IMU gap reinitialises the filter
    initialising_s: 3.0            # estimates flagged as initialising after a (re)start
    timing:                        # README "Timing"
      fusion_lag_s: 0.05           # fuse this far behind the newest IMU sample
      encoders_stamp_offset_s: 0.0 # added to each stamp (e.g. -0.03: stamped 30 ms late)
      magnetometer_stamp_offset_s: 0.0
      altimeter_stamp_offset_s: 0.0
      platform_stamp_offset_s: 0.0
      max_stamp_lead_s: 5.0        # stamps further ahead of the IMU are rejected (a busy
                                   # executor may hold the IMU back a second or more)
    noise:                         # paper Table I
      accel_density_ug_rthz: 400.0 # InvenSense MPU-6000
      gyro_rms_deg_s: 0.05
      encoder_rms_deg: 0.5         # US Digital MAE3
      altimeter_rms_m: 0.1         # Roke MRA Type 2
      magnetometer_rms_ut: 0.4     # Freescale MAG3110
      # Platform motion unknown: the anchor's unseen acceleration as velocity process noise
      platform_accel_density_m_s2_rthz: 0.5
      accel_bias_walk_m_s2_rts: 1.0e-4
      gyro_bias_walk_deg_s_rts: 1.0e-3
      mag_bias_walk_ut_rts: 1.0e-3
      adaptive: false              # true: each axis's noise measured from its own samples
      adaptive_window_samples: 1000  # (tethered_ukf/noise_estimation.py), clamped to
      adaptive_min_samples: 100      # [min_ratio, max_ratio] x the settings above (WARN
                                     # beyond integrity.vibration_warn_ratio x)
      adaptive_min_ratio: 0.1
      adaptive_max_ratio: 30.0     # rotor vibration reads as 10-30x a data sheet
    geometry:
      com_above_joint_m: 0.30      # d: HO above the tether joint PH along h3
      imu_from_com_m: [0.05, 0.0, 0.10]
      altimeter_from_joint_m: [0.25, 0.0, 0.05]
      gravity_m_s2: 9.80665
    ukf:
      alpha: 1.0
      beta: 2.0
      kappa: 0.0
      kernel: auto                 # auto | numpy | numba: the compiled step (and published
                                   # covariances) when importable
    gating:                        # README "Faults": chi^2 gates of the NIS (0: off)
      encoders_nis_gate: 25.0      # P(chi^2(2) > 25) = 4e-6, chi^2(1): 6e-7
      altimeter_nis_gate: 25.0
      magnetometer_nis_gate: 25.0
      encoders_reset_after_s: 5.0  # gated out this long: reset q1, q2 to the encoders
      altimeter_reset_after_s: 5.0 # ... q3 to the altimeter
      magnetometer_reset_after_s: 10.0  # ... yaw and the magnetometer bias
    imu:                           # implausible samples are held, not integrated
      max_angular_accel_rad_s2: 300.0
      max_accel_step_m_s2: 30.0
      implausible_confirm: 5       # this many agreeing implausible samples are real
      held_gyro_std_rad_s: 0.01    # noise of a held (stand-in) sample, per sample
      held_accel_std_m_s2: 0.1
      held_angular_accel_rad_s2: 0.05  # the least a held value drifts by (else the
      held_jerk_m_s3: 0.1              # vehicle's motion of the last 2 s)
    limits:                        # largest bias estimates, each axis
      accel_bias_m_s2: 0.5
      gyro_bias_deg_s: 5.0
      mag_bias_ut: 20.0
    integrity:                     # the health of each estimate (README "Faults")
      window_s: 1.0
      nis_warn: 3.0                # mean NIS per degree of freedom over the window
      nis_error: 10.0
      vibration_warn_ratio: 3.0    # WARN while the IMU shakes beyond 3x its noise.* settings
      encoders_stale_s: 0.5        # WARN when not fused for this long
      altimeter_stale_s: 1.0
      magnetometer_stale_s: 1.0
    stuck:                         # a value repeated bit for bit this long is refused
      encoders_s: 0.25             # (a frozen driver or counter); 0: no check
      altimeter_s: 0.0             # a radar altimeter at hover repeats its centimetre
      magnetometer_s: 1.0
    initial:                       # sigmas of the start: the velocity's and the biases' (the
                                   # rest follows from the first samples' noise,
                                   # tethered_ukf/initialisation.py), all of set_state's
      tether_angle_deg: 2.0
      tether_length_m: 0.5
      velocity_m_s: 0.5
      attitude_deg: 5.0
      accel_bias_m_s2: 0.1
      gyro_bias_deg_s: 0.2
      mag_bias_ut: 1.0
      accel_window_s: 0.5          # a cold start averages the accelerometer this long
      acceleration_m_s2: 0.2       # the vehicle's own mean acceleration over that window
      rest_variance_ratio: 2.0     # a window whose IMU reads only its noise is at rest
      rest_acceleration_m_s2: 0.01 # (0: never); a start at rest then takes these two
      rest_velocity_m_s: 0.5       # 0.02 if every still start is at rest on its anchor
      replay_window: true          # the filter runs through the window's own samples
    wmm:                           # B0 for eq. 51: Seville, WMM2010, as in the paper
      model: WMM2010
      latitude_deg: 37.41
      longitude_deg: -5.99
      altitude_m: 0.0
      decimal_year: 2012.5
