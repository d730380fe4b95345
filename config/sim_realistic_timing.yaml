# tethered_ukf simulator with realistic sensor timing (ROS 2 parameter-file format).
#   tethered-ukf simulate --scenario experiment1 --config config/sim_realistic_timing.yaml \
#       --out DIR
#   ros2 run tethered_ukf sim_node --ros-args --params-file config/sim_realistic_timing.yaml
# Only the timing differs from the built-in defaults (config/sim.yaml); every other
# parameter takes its default. What the timing parameters mean: bags/README.md
# ("Sensor timing") and tethered_ukf/sim/timing.py; their ranges: tethered_ukf/sim/
# parameters.py (SIM_PARAMS, timing.*).
#   phase_s         the sample is taken this long after the IMU's sampling instant
#   jitter_s        +- this, uniformly: the actual instant varies; the header stamp is
#                   the actual instant and the value the truth there
#   delay_s         logged (bag log time) / published (sim_node) at stamp + delay_s
#   delay_jitter_s  +- this, uniformly, on the delay
#   drop_probability  a sample is lost with this probability (seeded)
sim_node:
  ros__parameters:
    timing:
      imu:                         # the grid: on time, delivered at once
        jitter_s: 0.0
        delay_s: 0.0
      encoders:                    # 100 Hz, 2 ms after the IMU, 1 ms late
        phase_s: 0.002
        jitter_s: 0.0005
        delay_s: 0.001
        drop_probability: 0.002
      magnetometer:                # 10 Hz, 3 ms after the IMU, 30 ms late
        phase_s: 0.003
        jitter_s: 0.0005
        delay_s: 0.030
        drop_probability: 0.002
      altimeter:                   # 10 Hz, 7 ms after the IMU, 40 ms late
        phase_s: 0.007
        jitter_s: 0.0005
        delay_s: 0.040
        drop_probability: 0.002
