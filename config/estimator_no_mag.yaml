# The estimator without a magnetometer (README "Sensor sets"); the rest as config/estimator.yaml.
#   tethered-ukf replay BAG --config config/estimator_no_mag.yaml
# The heading starts at without_mag.initial_yaw_deg (here experiment 1's, 0: body x east)
# and is then kept by the gyroscopes and the platform moves alone.
/**:
  ros__parameters:
    use_mag: false
    without_mag:
      initial_yaw_deg: 0.0
