# Harder scenario (issue 13): the estimator's lever arms 1-2 cm off the simulated
# vehicle's, an ESTIMATOR parameter file (the rest as config/estimator.yaml). The
# simulator keeps its geometry (config/sim.yaml: imu_from_com_m [0.05, 0.0, 0.10],
# altimeter_from_joint_m [0.25, 0.0, 0.05]); the filter is told otherwise:
#   tethered-ukf evaluate --config config/hard_miscalibration.yaml --seeds 5 --jobs 2 --bound
# The bound stays that of the correctly calibrated problem (the simulator's geometry), so
# the efficiency shows what the miscalibration costs.
/**:
  ros__parameters:
    geometry:
      imu_from_com_m: [0.065, -0.010, 0.090]         # 1.5, -1.0, -1.0 cm off
      altimeter_from_joint_m: [0.265, 0.015, 0.035]  # 1.5, 1.5, -1.5 cm off
