# The paper's own filter (Sandino and Bejar): with the platform motion unknown, vS = 0 and
# no added process noise for the anchor's unseen acceleration, and no innovation gates
# (the paper has none; with the gates at their default 25 this filter's large innovations
# during the platform moves are gated out and it diverges, q3 off by ~190 m).
# Everything else is the default of config/estimator.yaml. The README's reproduction row:
#   tethered-ukf replay BAG --platform unknown --config config/paper_filter.yaml --json
/**:
  ros__parameters:
    noise:
      platform_accel_density_m_s2_rthz: 0.0
    gating:
      encoders_nis_gate: 0.0
      altimeter_nis_gate: 0.0
      magnetometer_nis_gate: 0.0
