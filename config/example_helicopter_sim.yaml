# Someone else's helicopter, made by the simulator: the flight of the worked example of
# docs/your_helicopter.md (renamed topics and joints, an FRD IMU, another geometry, Trondheim in 2026).
#   tethered-ukf simulate --config config/example_helicopter_sim.yaml --scenario experiment1 \
#       --seed 7 --out out/example_helicopter
# Only what differs from config/sim.yaml is set; schema: tethered_ukf/sim/parameters.py.
/**:
  ros__parameters:
    topics:
      imu: uav7/imu/data_raw
      encoders: uav7/tether/encoders
      magnetometer: uav7/mag
      altimeter: uav7/radar/range
      platform_odom: ship/odom
    mounting:                      # an FRD IMU (upside down, x forward)
      imu_rpy_deg: [180.0, 0.0, 0.0]
    encoder_joint_names: [gimbal_roll, gimbal_pitch]
    geometry:
      com_above_joint_m: 0.45
      imu_from_com_m: [-0.10, 0.02, 0.05]
      altimeter_from_joint_m: [0.30, -0.10, 0.0]
    wmm:
      model: WMM2025
      latitude_deg: 63.43
      longitude_deg: 10.40
      altitude_m: 50.0
      decimal_year: 2026.9
