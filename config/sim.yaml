# tethered_ukf simulator parameters (ROS 2 parameter-file format).
#   ros2 run tethered_ukf sim_node --ros-args --params-file config/sim.yaml
#   tethered-ukf simulate --config config/sim.yaml --scenario experiment1 --out DIR
# Every parameter, its unit and its allowed range: tethered_ukf/sim/parameters.py
# (SIM_PARAMS). The values here are the built-in defaults; geometry, noise, frames, topics
# and wmm equal the estimator's (config/estimator.yaml).
# "/**" applies to whichever node is given this file, under any namespace or node name
# (a key "sim_node:" is silently skipped by /uav/sim_node).
/**:
  ros__parameters:
    scenario: experiment1          # a name in config/ or a scenario file path
    seed: 1                        # sensor errors, noise and gusts all follow from it
    ideal_sensors: false           # true: no noise, no bias
    epoch_s: 1000.0                # header stamp of simulation time 0
    real_time_factor: 1.0          # sim_node only; 0 = as fast as it can publish
    wait_for_subscribers: 0        # sim_node only: IMU subscribers to wait for
    loop: false                    # sim_node only: restart at the scenario's end
    command_timeout_s: 0.1         # sim_node closed loop: none for this long -> trim
    physics_rate_hz: 1000          # RK4
    controller_rate_hz: 100
    rates:                         # each divides physics_rate_hz
      imu_hz: 100
      encoders_hz: 100
      magnetometer_hz: 10
      altimeter_hz: 10
      platform_hz: 100
      truth_hz: 100                # shares the IMU stamps
      biases_hz: 1
    frames:
      world: world                 # inertial frame N, ENU
      platform: platform           # S, origin at the anchor PS
      anchor: tether_anchor        # PS, ENU axes: parent of the truth pose
      base_link: base_link         # helicopter body, FLU, origin at the centre of mass
      truth_base_link: base_link_truth  # the truth's body frame in the bag's /tf
      imu: imu_link
      magnetometer: magnetometer_link
      altimeter: altimeter_link
      encoders: base_link
    mounting:                      # sensor axes in base_link (roll, pitch, yaw, deg; as
                                   # config/estimator.yaml): [180.0, 0.0, 0.0] mounts FRD
      imu_rpy_deg: [0.0, 0.0, 0.0]
      magnetometer_rpy_deg: [0.0, 0.0, 0.0]
    topics:
      imu: imu/data
      encoders: tether/joint_states
      magnetometer: magnetic_field
      altimeter: altimeter
      platform_odom: platform/odom
      truth_odom: sim/truth/odom
      truth_tether: sim/truth/tether
      truth_biases: sim/truth/biases
      clock: /clock
      tether_command: tether_controller/command   # in, closed loop (controller_node)
      command_flown: sim/closed_loop/flown        # out, closed loop: what each step flew
    encoder_joint_names: [tether_q1, tether_q2]
    vehicle:                       # a small (13 kg) helicopter
      mass_kg: 13.0
      inertia_kg_m2: [0.45, 1.3, 1.1]
      inertia_products_kg_m2: [0.0, 0.0, 0.0]
      drag_linear_n_s_m: [0.5, 0.5, 1.0]
      drag_quadratic_n_s2_m2: [0.25, 0.35, 0.6]
      rotational_damping_n_m_s: [0.3, 0.3, 0.1]
      thrust_time_constant_s: 0.05
      torque_time_constant_s: 0.03
      thrust_max_n: 400.0
      torque_max_n_m: [20.0, 20.0, 10.0]
    geometry:                      # as config/estimator.yaml
      com_above_joint_m: 0.30      # d: HO above the tether joint PH along h3
      imu_from_com_m: [0.05, 0.0, 0.10]
      altimeter_from_joint_m: [0.25, 0.0, 0.05]
      gravity_m_s2: 9.80665
    tether:
      tension_n: 40.0              # TC, kept by the winch
    controller:
      enabled: true
      position_bandwidth_rad_s: 1.2
      integral_limit_m_s2: 3.0
      max_tilt_deg: 30.0
      attitude_bandwidth_rad_s: 10.0
      yaw_bandwidth_rad_s: 4.0
      attitude_damping: 0.8
      tether_feedforward: true
    noise:                         # paper Table I, as config/estimator.yaml
      accel_density_ug_rthz: 400.0 # InvenSense MPU-6000
      gyro_rms_deg_s: 0.05
      encoder_rms_deg: 0.5         # US Digital MAE3
      altimeter_rms_m: 0.1         # Roke MRA Type 2
      magnetometer_rms_ut: 0.4     # Freescale MAG3110
      random_std: true             # each std uniform in (0, sigma], as the paper
      bias_bound_sigmas: 2.0       # accel/gyro/mag biases uniform in +-2 sigma
      platform_velocity_rms_m_s: 0.0   # platform/odom noise; 0: exact (see
      platform_attitude_rms_deg: 0.0   # config/hard_platform_odometry_noise.yaml)
    vibration:                     # rotor vibration on the IMU, off (amplitudes 0); see
      rotor_hz: 27.0               # config/hard_vibration.yaml and tethered_ukf/sim/vibration.py
      accel_amplitude_m_s2: [0.0, 0.0, 0.0]
      gyro_amplitude_deg_s: [0.0, 0.0, 0.0]
      harmonic_ratio: 0.5
      accel_band_std_m_s2: [0.0, 0.0, 0.0]
      gyro_band_std_deg_s: [0.0, 0.0, 0.0]
      band_width_hz: 2.0
    sensors:
      encoder_bits: 0              # 12 for the MAE3's quantisation; 0: none
      altimeter_min_range_m: 0.2
      altimeter_max_range_m: 100.0
      altimeter_field_of_view_rad: 0.35
    wmm:                           # B0: Seville, WMM2010, as in the paper
      model: WMM2010
      latitude_deg: 37.41
      longitude_deg: -5.99
      altitude_m: 0.0
      decimal_year: 2012.5
    timing:                        # per sensor, all 0: on the IMU's grid, logged at once
      # phase_s: sampled this long after the IMU; jitter_s: +- uniform on the sampling
      # instant (the stamp is the actual instant); delay_s (+- delay_jitter_s): logged /
      # published at stamp + delay; drop_probability: lost samples. See bags/README.md,
      # and config/sim_realistic_timing.yaml for a realistic set.
      imu:
        jitter_s: 0.0
        delay_s: 0.0
        delay_jitter_s: 0.0
        drop_probability: 0.0
      encoders:
        phase_s: 0.0
        jitter_s: 0.0
        delay_s: 0.0
        delay_jitter_s: 0.0
        drop_probability: 0.0
      magnetometer:
        phase_s: 0.0
        jitter_s: 0.0
        delay_s: 0.0
        delay_jitter_s: 0.0
        drop_probability: 0.0
      altimeter:
        phase_s: 0.0
        jitter_s: 0.0
        delay_s: 0.0
        delay_jitter_s: 0.0
        drop_probability: 0.0
      platform:
        phase_s: 0.0
        jitter_s: 0.0
        delay_s: 0.0
        delay_jitter_s: 0.0
        drop_probability: 0.0
