# Static hover: tether vertical at 10 m, platform still, calm air (tests, steadiness).
# Schema, units and ranges: tethered_ukf/sim/parameters.py (SCENARIO_PARAMS).
scenario:
  ros__parameters:
    description: "static hover over a still platform, tether vertical at 10 m"
    duration_s: 30.0
    feedback: truth
    reference: hold_position
    initial:
      tether_length_m: 10.0
      yaw_deg: 0.0
    yaw_reference:
      times_s: []
      values_deg: []
    platform:
      initial_position_m: [0.0, 0.0, 0.0]
      step_times_s: []
      step_offsets_m: []
    wind:
      mean_m_s: [0.0, 0.0, 0.0]
      gust_std_m_s: [0.0, 0.0, 0.0]
