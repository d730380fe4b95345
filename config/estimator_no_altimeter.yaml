# The estimator without an altimeter (README "Sensor sets"); the rest as config/estimator.yaml.
#   tethered-ukf replay BAG --config config/estimator_no_altimeter.yaml
# The tether length q3 starts at without_altimeter.initial_tether_length_m (here experiment
# 1's, 10 m) and is then kept by the dynamics alone.
/**:
  ros__parameters:
    use_altimeter: false
    without_altimeter:
      initial_tether_length_m: 10.0
