# Experiment 2 of the paper (DESIGN §7): the same platform moves, the helicopter keeping
# the tether vertical, with the filter's estimate (platform motion unknown) as feedback.
# The estimator-in-the-loop run comes with the closed-loop issue; until then
#   tethered-ukf simulate --scenario experiment2 --feedback truth --out DIR
# runs it on truth feedback.
# Schema, units and ranges: tethered_ukf/sim/parameters.py (SCENARIO_PARAMS).
scenario:
  ros__parameters:
    description: "paper experiment 2: keep the tether vertical on estimate feedback while the platform moves"
    duration_s: 70.0
    feedback: estimate
    reference: tether_vertical     # HO stays above PS at the initial tether length
    initial:
      tether_length_m: 10.0
      yaw_deg: 0.0
    yaw_reference:                 # as experiment 1
      times_s: [5.0, 15.0]
      values_deg: [10.0, -10.0]
      transition_s: 1.0
    platform:
      initial_position_m: [0.0, 0.0, 0.0]
      heading_deg: 0.0
      step_times_s: [5.0, 15.0, 25.0]
      step_offsets_m: [2.0, 0.0, 0.0,
                       0.0, 2.0, 0.0,
                       0.0, 0.0, 2.0]
      step_duration_s: 2.0
      roll_amplitude_deg: 0.0
      pitch_amplitude_deg: 0.0
      heave_amplitude_m: 0.0
    wind:
      mean_m_s: [0.0, 0.0, 0.0]
      gust_std_m_s: [0.0, 0.0, 0.0]
