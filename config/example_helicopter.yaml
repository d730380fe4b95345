# The estimator for the worked example of docs/your_helicopter.md, written by following
# the guide for the flight of config/example_helicopter_sim.yaml:
#   tethered-ukf replay out/example_helicopter --config config/example_helicopter.yaml
# Only what differs from config/estimator.yaml is set; schema: tethered_ukf/config.py.
/**:
  ros__parameters:
    topics:                        # guide, "Topics": the drivers' names
      imu: uav7/imu/data_raw
      encoders: uav7/tether/encoders
      magnetometer: uav7/mag
      altimeter: uav7/radar/range
      platform_odom: ship/odom
    mounting:                      # guide, "IMU and magnetometer": an FRD IMU
      imu_rpy_deg: [180.0, 0.0, 0.0]
    encoder_joint_names: [gimbal_roll, gimbal_pitch]   # JointState names of q1, q2
    geometry:                      # guide, "Geometry": measured on the helicopter
      com_above_joint_m: 0.45      # d: centre of mass HO above the tether joint PH
      imu_from_com_m: [-0.10, 0.02, 0.05]        # IMU from HO, body FLU
      altimeter_from_joint_m: [0.30, -0.10, 0.0] # altimeter PA from PH, body FLU
    wmm:                           # guide, "Magnetic field": where and when you fly
      model: WMM2025
      latitude_deg: 63.43          # Trondheim
      longitude_deg: 10.40
      altitude_m: 50.0
      decimal_year: 2026.9
