# Harder scenario (issue 13): experiment 1's moves made fast. The platform's 2 m moves
# last 0.5 s instead of 2 s (quintics: zero velocity and acceleration at both ends), the
# yaw reference steps in 0.25 s instead of 1 s, and the deck rolls, pitches and heaves.
#   tethered-ukf evaluate --scenario hard_fast_moves --seeds 5 --jobs 2 --bound
# Schema, units and ranges: tethered_ukf/sim/parameters.py (SCENARIO_PARAMS).
scenario:
  ros__parameters:
    description: "hard: experiment 1 with 0.5 s platform moves, 0.25 s yaw steps, a rolling, pitching, heaving deck"
    duration_s: 50.0
    feedback: truth                # the controller sees the true state
    reference: hold_position       # keep HO at its initial inertial position
    initial:
      tether_length_m: 10.0        # tether vertical, 10 m
      yaw_deg: 0.0
    yaw_reference:                 # 10 deg at 5 s, -10 deg at 15 s
      times_s: [5.0, 15.0]
      values_deg: [10.0, -10.0]
      transition_s: 0.25           # quintic blend; the reference turns at 75-150 deg/s
    platform:                      # steps in world ENU: forward (east), left (north), up
      initial_position_m: [0.0, 0.0, 0.0]
      heading_deg: 0.0
      step_times_s: [5.0, 15.0, 25.0]
      step_offsets_m: [2.0, 0.0, 0.0,
                       0.0, 2.0, 0.0,
                       0.0, 0.0, 2.0]
      step_duration_s: 0.5         # near-steps: 7.5 m/s and 46 m/s^2 at the peak (2 s: 1.9, 2.9)
      roll_amplitude_deg: 3.0      # a ship's deck: 3.8 deg/s at the peak
      roll_period_s: 5.0
      pitch_amplitude_deg: 2.0     # 3.1 deg/s at the peak
      pitch_period_s: 4.0
      heave_amplitude_m: 0.3       # 0.31 m/s, 0.33 m/s^2 at the peak
      heave_period_s: 6.0
    wind:
      mean_m_s: [0.0, 0.0, 0.0]
      gust_std_m_s: [0.0, 0.0, 0.0]
