rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    tethered_ukf.sim.command: tethered-ukf simulate --scenario experiment1 
      --seed 1 --out bags/experiment1_seed1
    tethered_ukf.sim.earth_field_T: "[-9.62525626022031e-07, 2.7069399313625844e-05,
      -3.380595825588221e-05]\n"
    tethered_ukf.sim.ideal_sensors: 'false'
    tethered_ukf.sim.parameters: "scenario: experiment1\nseed: 1\nideal_sensors: false\n\
      epoch_s: 1000.0\nreal_time_factor: 1.0\nwait_for_subscribers: 0\nloop: false\n\
      command_timeout_s: 0.1\nphysics_rate_hz: 1000\ncontroller_rate_hz: 100\nrates.imu_hz:
      100\nrates.encoders_hz: 100\nrates.magnetometer_hz: 10\nrates.altimeter_hz:
      10\nrates.platform_hz: 100\nrates.truth_hz: 100\nrates.biases_hz: 1\nframes.world:
      world\nframes.platform: platform\nframes.anchor: tether_anchor\nframes.base_link:
      base_link\nframes.truth_base_link: base_link_truth\nframes.imu: imu_link\nframes.magnetometer:
      magnetometer_link\nframes.altimeter: altimeter_link\nframes.encoders: base_link\n\
      topics.imu: imu/data\ntopics.encoders: tether/joint_states\ntopics.magnetometer:
      magnetic_field\ntopics.altimeter: altimeter\ntopics.platform_odom: platform/odom\n\
      topics.truth_odom: sim/truth/odom\ntopics.truth_tether: sim/truth/tether\ntopics.truth_biases:
      sim/truth/biases\ntopics.clock: /clock\ntopics.tether_command: tether_controller/command\n\
      topics.command_flown: sim/closed_loop/flown\nencoder_joint_names: [tether_q1,
      tether_q2]\nvehicle.mass_kg: 13.0\nvehicle.inertia_kg_m2: [0.45, 1.3, 1.1]\n\
      vehicle.inertia_products_kg_m2: [0.0, 0.0, 0.0]\nvehicle.drag_linear_n_s_m:
      [0.5, 0.5, 1.0]\nvehicle.drag_quadratic_n_s2_m2: [0.25, 0.35, 0.6]\nvehicle.rotational_damping_n_m_s:
      [0.3, 0.3, 0.1]\nvehicle.thrust_time_constant_s: 0.05\nvehicle.torque_time_constant_s:
      0.03\nvehicle.thrust_max_n: 400.0\nvehicle.torque_max_n_m: [20.0, 20.0, 10.0]\n\
      geometry.com_above_joint_m: 0.3\ngeometry.imu_from_com_m: [0.05, 0.0, 0.1]\n\
      geometry.altimeter_from_joint_m: [0.25, 0.0, 0.05]\ngeometry.gravity_m_s2: 9.80665\n\
      mounting.imu_rpy_deg: [0.0, 0.0, 0.0]\nmounting.magnetometer_rpy_deg: [0.0,
      0.0, 0.0]\ntether.tension_n: 40.0\ncontroller.enabled: true\ncontroller.position_bandwidth_rad_s:
      1.2\ncontroller.integral_limit_m_s2: 3.0\ncontroller.max_tilt_deg: 30.0\ncontroller.attitude_bandwidth_rad_s:
      10.0\ncontroller.yaw_bandwidth_rad_s: 4.0\ncontroller.attitude_damping: 0.8\n\
      controller.tether_feedforward: true\nnoise.accel_density_ug_rthz: 400.0\nnoise.gyro_rms_deg_s:
      0.05\nnoise.encoder_rms_deg: 0.5\nnoise.altimeter_rms_m: 0.1\nnoise.magnetometer_rms_ut:
      0.4\nnoise.random_std: true\nnoise.bias_bound_sigmas: 2.0\nsensors.encoder_bits:
      0\nsensors.altimeter_min_range_m: 0.2\nsensors.altimeter_max_range_m: 100.0\n\
      sensors.altimeter_field_of_view_rad: 0.35\nwmm.model: WMM2010\nwmm.latitude_deg:
      37.41\nwmm.longitude_deg: -5.99\nwmm.altitude_m: 0.0\nwmm.decimal_year: 2012.5\n"
    tethered_ukf.sim.scenario: experiment1
    tethered_ukf.sim.scenario_parameters: "description: 'paper experiment 1: hover,
      platform steps 2 m forward/left/up, yaw 10/-10 deg'\nduration_s: 50.0\nfeedback:
      truth\nreference: hold_position\ninitial.tether_length_m: 10.0\ninitial.yaw_deg:
      0.0\nyaw_reference.times_s: [5.0, 15.0]\nyaw_reference.values_deg: [10.0, -10.0]\n\
      yaw_reference.transition_s: 1.0\nplatform.initial_position_m: [0.0, 0.0, 0.0]\n\
      platform.heading_deg: 0.0\nplatform.step_times_s: [5.0, 15.0, 25.0]\nplatform.step_offsets_m:
      [2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0]\nplatform.step_duration_s: 2.0\n\
      platform.roll_amplitude_deg: 0.0\nplatform.roll_period_s: 8.0\nplatform.pitch_amplitude_deg:
      0.0\nplatform.pitch_period_s: 6.0\nplatform.heave_amplitude_m: 0.0\nplatform.heave_period_s:
      10.0\nwind.mean_m_s: [0.0, 0.0, 0.0]\nwind.gust_std_m_s: [0.0, 0.0, 0.0]\nwind.gust_time_constant_s:
      3.0\nname: experiment1\n"
    tethered_ukf.sim.seed: '1'
    tethered_ukf.sim.sensor_errors: "{accel_bias_x: 0.031229794313943113, accel_bias_y:
      -0.051098840949224476, accel_bias_z: 0.022770026460361553,\n  gyro_bias_x: -0.000627612068212493,
      gyro_bias_y: -0.0014072201494136527, gyro_bias_z: 0.0010911040616273457,\n \
      \ mag_bias_x: -5.584007249081109e-07, mag_bias_y: 5.509699475722119e-07, mag_bias_z:
      -4.4778029975087605e-08,\n  accel_noise_std_x: 0.02583718791973894, accel_noise_std_y:
      0.026483607925446722, accel_noise_std_z: 0.03517165760801093,\n  gyro_noise_std_x:
      0.00020205323155358235, gyro_noise_std_y: 0.0008460861190078389, gyro_noise_std_z:
      0.0005803649851006628,\n  mag_noise_std_x: 3.10714782101791e-07, mag_noise_std_y:
      7.996062253895313e-08, mag_noise_std_z: 1.920668090321312e-07,\n  encoder_noise_std_q1:
      0.0031236829740250755, encoder_noise_std_q2: 0.006384182203078516, altimeter_noise_std:
      0.016501332942030413}\n"
    tethered_ukf.version: 0.1.0
    tethered_ukf.written_by: simulate
  duration:
    nanoseconds: 49990000000
  files:
  - duration:
      nanoseconds: 49990000000
    message_count: 36050
    path: experiment1_seed1.mcap
    starting_time:
      nanoseconds_since_epoch: 1000000000000
  message_count: 36050
  relative_file_paths:
  - experiment1_seed1.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1000000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 5000
    topic_metadata:
      name: /imu/data
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 5
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: best_effort
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: 
        RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 5000
    topic_metadata:
      name: /tether/joint_states
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 5
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: best_effort
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 500
    topic_metadata:
      name: /magnetic_field
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 5
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: best_effort
      serialization_format: cdr
      type: sensor_msgs/msg/MagneticField
      type_description_hash: 
        RIHS01_e80f32f56a20486c9923008fc1a1db07bbb273cbbf6a5b3bfa00835ee00e4dff
  - message_count: 500
    topic_metadata:
      name: /altimeter
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 5
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: best_effort
      serialization_format: cdr
      type: sensor_msgs/msg/Range
      type_description_hash: 
        RIHS01_b42b62562e93cbfe9d42b82fe5994dfa3d63d7d5c90a317981703f7388adff3a
  - message_count: 5000
    topic_metadata:
      name: /platform/odom
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 10
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 5000
    topic_metadata:
      name: /sim/truth/odom
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 10
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 5000
    topic_metadata:
      name: /sim/truth/tether
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 10
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 50
    topic_metadata:
      name: /sim/truth/biases
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 1
        durability: transient_local
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 10000
    topic_metadata:
      name: /tf
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 10
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: tf2_msgs/msg/TFMessage
      type_description_hash: 
        RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087
  version: 9
