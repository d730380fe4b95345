# The estimator on the noise its sensors show (noise.adaptive, tethered_ukf/noise_estimation.py)
# and told what the simulator draws (README "Results: the paper's experiment 1", the
# extension rows): the biases' prior is the spread of the simulator's draw (uniform in
# +-2 sigma of Table I: std 2 sigma / sqrt(3) = 0.0453 m/s^2, 0.0577 deg/s, 0.462 uT, as the
# posterior Cramer-Rao bound assumes), and a still start is a vehicle at rest on its anchor
# (initial.rest_velocity_m_s 0.02, as the bound's prior). The bound's own knowledge, given to
# the filter: the comparison of like with like for the efficiency. Picked on seeds 101-110.
# A real aircraft takes noise.adaptive alone; its bias priors are its own sensors', and a
# winch that may reel in at the start keeps the in-flight velocity sigma.
#   tethered-ukf evaluate --seeds 20 --jobs 2 --bound --config config/estimator_measured_noise.yaml
/**:
  ros__parameters:
    noise:
      adaptive: true
    initial:
      accel_bias_m_s2: 0.0453
      gyro_bias_deg_s: 0.0577
      mag_bias_ut: 0.462
      rest_velocity_m_s: 0.02
