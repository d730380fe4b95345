"""The IMU vibration monitor: the measured per-sample noise against the configured one."""

import math

import numpy as np
import pytest
from tethered_ukf.samples import ImuSample
from tethered_ukf.vibration_monitor import VibrationMonitor

ACCEL, GYRO = 0.0392, math.radians(0.05)     # the default per-sample noise at 100 Hz


def feed(monitor, accel, gyro, t0=0.0):
    for k, (a, w) in enumerate(zip(accel, gyro)):
        monitor.add(ImuSample(t0 + 0.01 * k, a, w))


def test_white_noise_at_its_setting_reads_one():
    rng = np.random.default_rng(1)
    m = VibrationMonitor(ACCEL, GYRO, 100.0, 1.0, 5.0)
    n = 3000
    feed(m, np.array([0.0, 0.0, 9.8]) + ACCEL * rng.standard_normal((n, 3)),
         GYRO * rng.standard_normal((n, 3)))
    accel, gyro = m.level
    # an exponential average over 100 samples of a chi-square: about 15 % per axis,
    # the largest of three axes somewhat above 1
    assert accel / ACCEL == pytest.approx(1.0, abs=0.3)
    assert gyro / GYRO == pytest.approx(1.0, abs=0.3)
    assert m.ratio < 1.4 and m.reason() is None


def test_rotor_vibration_reads_its_rms_and_is_reported():
    # 1 m/s^2 and 1 deg/s at 27 Hz, point-sampled at 100 Hz: rms 0.71 and 0.71 deg/s,
    # 18x the settings
    t = 0.01 * np.arange(2000)
    shake = np.sin(2 * math.pi * 27.0 * t)[:, None] * np.ones(3)
    m = VibrationMonitor(ACCEL, GYRO, 100.0, 1.0, 5.0)
    feed(m, np.array([0.0, 0.0, 9.8]) + 1.0 * shake, math.radians(1.0) * shake)
    accel, gyro = m.level
    # the third difference's gain at 27 Hz over its white-noise gain, sqrt(20): the
    # measure weighs a sinusoid by (2 sin(pi f / fs))^3 / sqrt(20) = 0.75
    gain = (2 * math.sin(math.pi * 0.27)) ** 3 / math.sqrt(20.0)
    assert accel == pytest.approx(gain * math.sqrt(0.5), rel=0.1)
    assert math.degrees(gyro) == pytest.approx(gain * math.sqrt(0.5), rel=0.1)
    assert m.ratio > 10.0
    assert m.reason().startswith('IMU vibration: accelerometer 0.53 m/s^2')
    # 0 turns the report off
    m.warn_ratio = 0.0
    assert m.reason() is None


def test_the_vehicles_own_motion_is_not_vibration():
    # A 60 deg yaw turn in 1 s (quintic) and a 3 m/s^2 acceleration ramp: smooth motion
    # the third difference leaves out, with the noise at its setting
    rng = np.random.default_rng(2)
    t = 0.01 * np.arange(300)
    s = np.clip(t - 1.0, 0.0, 1.0)
    yaw_rate = math.radians(60.0) * 30.0 * s ** 2 * (1 - s) ** 2      # d/dt of the quintic
    gyro = np.column_stack((np.zeros_like(t), np.zeros_like(t), yaw_rate))
    accel = np.column_stack((3.0 * s, np.zeros_like(t), np.full_like(t, 9.8)))
    m = VibrationMonitor(ACCEL, GYRO, 100.0, 1.0, 5.0)
    worst = 0.0
    for k in range(len(t)):
        m.add(ImuSample(t[k], accel[k] + ACCEL * rng.standard_normal(3),
                        gyro[k] + GYRO * rng.standard_normal(3)))
        worst = max(worst, m.ratio)
    assert 0.5 < worst < 2.0


def test_a_gap_starts_a_new_history_and_a_window_must_fill():
    m = VibrationMonitor(ACCEL, GYRO, 100.0, 1.0, 5.0)
    # before a window's worth of samples it claims nothing
    feed(m, [np.array([0.0, 0.0, 9.8])] * 50, [np.zeros(3)] * 50)
    assert m.ratio == 0.0
    # a 1 m/s^2 step across a 0.2 s gap is not noise: the history restarts
    feed(m, [np.array([0.0, 0.0, 9.8])] * 100, [np.zeros(3)] * 100, t0=1.0)
    feed(m, [np.array([1.0, 0.0, 9.8])] * 10, [np.zeros(3)] * 10, t0=2.2)
    assert m.level == (0.0, 0.0)
