# Experiment 2 of the paper (DESIGN §7): the same platform moves, the helicopter keeping
# the tether vertical, with the filter's estimate (platform motion unknown) as feedback.
# The closed loop (simulator, estimator with the platform motion unknown, and the tether
# controller of tethered_ukf/tether_control.py in one process, tethered_ukf/closed_loop.py):
#   tethered-ukf evaluate --scenario experiment2 --seeds 20 --jobs 2 [--feedback both]
# scores it against the paper's Table III, on the estimate's and the truth's feedback,
# with the tether's verticality (README "Results: the paper's experiment 2"). A bag of the
# flight on truth feedback (the simulator's own hover controller, no estimator):
#   tethered-ukf simulate --scenario experiment2 --feedback truth --out DIR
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
