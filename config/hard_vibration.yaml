# Harder scenario (issue 13): rotor vibration on the IMU, a simulator parameter file in
# the style of config/sim_realistic_timing.yaml (every other parameter takes its default).
#   tethered-ukf evaluate --sim-config config/hard_vibration.yaml --seeds 5 --jobs 2 --bound
#   tethered-ukf simulate --scenario experiment1 --config config/hard_vibration.yaml --out DIR
# What the vibration is and how it is sampled: tethered_ukf/sim/vibration.py; ranges:
# tethered_ukf/sim/parameters.py (SIM_PARAMS, vibration.*).
# A small helicopter's IMU on its dampers sees about 0.5-2 m/s^2 and 0.5-2 deg/s at the
# main-rotor frequency, 20-30 Hz (1200-1800 rpm). Here 27 Hz (1620 rpm); its harmonic,
# the blade passage of a two-bladed rotor, is 54 Hz and, point-sampled at the IMU's
# 100 Hz without an anti-alias filter, reads as 46 Hz. Per axis the vibration's rms is
# sqrt(A^2 (1 + 0.5^2) / 2 + band^2): accelerometer 0.85, 0.85, 1.22 m/s^2 (Table I's
# noise: 0.039), gyroscope 0.85, 0.85, 0.50 deg/s (Table I: 0.05).
sim_node:
  ros__parameters:
    vibration:
      rotor_hz: 27.0
      accel_amplitude_m_s2: [1.0, 1.0, 1.5]   # x, y (in-plane), z (the rotor's thrust axis)
      gyro_amplitude_deg_s: [1.0, 1.0, 0.5]   # roll, pitch, yaw
      harmonic_ratio: 0.5                     # 54 Hz at half the 27 Hz amplitude
      accel_band_std_m_s2: [0.3, 0.3, 0.3]    # broadband part around 27 Hz, 2 Hz wide
      gyro_band_std_deg_s: [0.3, 0.3, 0.3]
      band_width_hz: 2.0
