# Harder scenario (issue 13): noisy platform odometry, a simulator parameter file in the
# style of config/sim_realistic_timing.yaml (every other parameter takes its default).
#   tethered-ukf evaluate --sim-config config/hard_platform_odometry_noise.yaml --seeds 5 \
#       --jobs 2 --bound
# White noise on each platform/odom sample (100 Hz): velocity per world axis and
# attitude (a small rotation per world axis), about what a GNSS-aided INS on a ship or a
# truck gives; the position stays exact (the estimator does not use it). The message's
# covariance carries the variances (pose: attitude; twist: velocity). The estimator's
# known mode takes the velocity and attitude as exact (it reads no odometry covariance).
sim_node:
  ros__parameters:
    noise:
      platform_velocity_rms_m_s: 0.05
      platform_attitude_rms_deg: 0.1
