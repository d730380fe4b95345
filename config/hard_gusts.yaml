# Harder scenario (issue 13): experiment 1 with wind and gusts; everything else as
# config/experiment1.yaml. The controller (truth feedback) fights the gusts, so the
# helicopter moves, tilts and turns more than in calm air.
#   tethered-ukf evaluate --scenario hard_gusts --seeds 5 --jobs 2 --bound
# Schema, units and ranges: tethered_ukf/sim/parameters.py (SCENARIO_PARAMS).
scenario:
  ros__parameters:
    description: "hard: experiment 1 in a 4 m/s breeze with 2 m/s gusts (3 s correlation)"
    duration_s: 50.0
    feedback: truth                # the controller sees the true state
    reference: hold_position       # keep HO at its initial inertial position
    initial:
      tether_length_m: 10.0        # tether vertical, 10 m
      yaw_deg: 0.0
    yaw_reference:                 # 10 deg at 5 s, -10 deg at 15 s
      times_s: [5.0, 15.0]
      values_deg: [10.0, -10.0]
      transition_s: 1.0            # quintic blend of each change
    platform:                      # steps in world ENU: forward (east), left (north), up
      initial_position_m: [0.0, 0.0, 0.0]
      heading_deg: 0.0
      step_times_s: [5.0, 15.0, 25.0]
      step_offsets_m: [2.0, 0.0, 0.0,
                       0.0, 2.0, 0.0,
                       0.0, 0.0, 2.0]
      step_duration_s: 2.0         # each 2 m step is a 2 s quintic move (fixed, not tuned)
      roll_amplitude_deg: 0.0
      pitch_amplitude_deg: 0.0
      heave_amplitude_m: 0.0
    wind:                          # a moderate breeze from the west-south-west, gusting
      mean_m_s: [4.0, 1.5, 0.0]    # air velocity, world ENU
      gust_std_m_s: [2.0, 2.0, 0.7]
      gust_time_constant_s: 3.0
