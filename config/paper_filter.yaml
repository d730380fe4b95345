# The paper's own filter (Sandino and Bejar): with the platform motion unknown, vS = 0 and
# no added process noise for the anchor's unseen acceleration. Everything else is the
# default of config/estimator.yaml. The README's reproduction row:
#   tethered-ukf evaluate --seeds 20 --config config/paper_filter.yaml
/**:
  ros__parameters:
    noise:
      platform_accel_density_m_s2_rthz: 0.0
