# The paper's own filter (Sandino and Bejar): with the platform motion unknown, vS = 0 and
# no added process noise for the anchor's unseen acceleration, no innovation gates and no
# bias limits (the paper has neither). This filter explains the anchor's unseen
# acceleration with the accelerometer bias: its bias estimates leave the default limits
# (limits.accel_bias_m_s2 0.5) and its innovations exceed the default gates, and with either
# protection on it diverges (q3 off by 5 m with the limits alone, 220 m with the gates
# alone, on bags/experiment1_seed1), reported ERROR. Without both it gives the paper's
# figures. Nor does it have this package's start at rest (tethered_ukf/stillness.py): off,
# so every start allows the in-flight acceleration and velocity (with it, and a start
# told at rest, initial.rest_velocity_m_s 0.02, this overconfident filter's q2 and q3
# moved by 7 % and 8 % on seeds 1-20), nor its run through the start's window
# (tethered_ukf/start_window.py): off, the first state made of the latest samples at the
# window's end as the paper's at its first sample. Everything else is the
# default of config/estimator.yaml. The reproduction row:
#   tethered-ukf evaluate --seeds 20 --jobs 2 --config config/paper_filter.yaml
/**:
  ros__parameters:
    noise:
      platform_accel_density_m_s2_rthz: 0.0
    gating:
      encoders_nis_gate: 0.0
      altimeter_nis_gate: 0.0
      magnetometer_nis_gate: 0.0
    initial:
      rest_variance_ratio: 0.0
      replay_window: false
    limits:
      accel_bias_m_s2: 50.0
      gyro_bias_deg_s: 500.0
      mag_bias_ut: 500.0
