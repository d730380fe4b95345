"""
A start at rest knows it; a start in gusts or a turn does not take it for rest (issue 13).

Before the rest test every cold start allowed 0.2 m/s^2 of the vehicle's own acceleration
and 0.5 m/s of velocity, which a calm start at rest does not have: 10-20 % of the calm
flight's RMS in roll, pitch and the tether over seeds 101-106 (README "The start").
"""

import math

import numpy as np
import pytest

from test_fault_handling import read_flight, run, T0
from test_start import simulated
from tethered_ukf import model
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.replay import replay
from tethered_ukf.samples import ImuSample
from tethered_ukf.stillness import window_rest

GYRO_STD = np.full(3, math.radians(0.05))      # noise.gyro_rms_deg_s
BIAS_STD = np.full(3, math.radians(0.2))       # initial.gyro_bias_deg_s


def imu_window(rate_rad_s=(0.0, 0.0, 0.0), gyro_std=GYRO_STD, n=50, seed=0):
    rng = np.random.default_rng(seed)
    return [ImuSample(stamp_s=0.01 * k,
                      accel_m_s2=np.array([0.0, 0.0, 9.80665]) + rng.normal(0.0, 0.039, 3),
                      gyro_rad_s=np.asarray(rate_rad_s) + rng.normal(0.0, 1.0, 3) * gyro_std)
            for k in range(n)]


def rest(window, accel_ratio=1.0, ratio=2.0, bias=np.zeros(3)):
    return window_rest(window, np.diag(GYRO_STD ** 2), bias, BIAS_STD, accel_ratio, ratio)


def test_an_imu_reading_its_noise_is_at_rest():
    ratios = []
    for seed in range(20):
        r = rest(imu_window(seed=seed))
        assert r.at_rest, r
        ratios.append(r.gyro_ratio)
    # the largest eigenvalue of 50 samples' whitened scatter: about 1 + 2 sqrt(3/49)
    assert 1.0 < np.mean(ratios) < 1.8
    assert 'at rest: gyro' in rest(imu_window()).describe()


def test_motion_a_turn_or_vibration_is_not_rest():
    # the gyro scattering 2x its noise (4x its variance): gusts read 8-1600x
    moving = rest(imu_window(gyro_std=2.0 * GYRO_STD))
    assert not moving.at_rest and moving.gyro_ratio > 3.0
    # a steady turn of 2 deg/s, far beyond the gyro bias's 0.2 deg/s sigma
    turning = rest(imu_window(rate_rad_s=(0.0, 0.0, math.radians(2.0))))
    assert not turning.at_rest and turning.turn_sigmas > 9.0 and turning.gyro_ratio < 2.0
    assert 'not at rest' in turning.describe() and 'mean rate' in turning.describe()
    # the same rate is rest when it is the gyro bias a reset carried
    carried = rest(imu_window(rate_rad_s=(0.0, 0.0, math.radians(2.0))),
                   bias=np.array([0.0, 0.0, math.radians(2.0)]))
    assert carried.at_rest
    # the accelerometer shaking (rotor vibration: a ratio of about 500)
    assert not rest(imu_window(), accel_ratio=500.0).at_rest
    # 0: never at rest
    assert not rest(imu_window(), ratio=0.0).at_rest


def first_velocity_std(result):
    e = result.estimates[0]
    return np.sqrt(np.diag(e.covariance)[model.V])


@pytest.fixture(scope='module')
def starts(tmp_path_factory):
    """Replay 2 s of experiment 1, calm and in gusts (seed 4: its start moves)."""
    tmp = tmp_path_factory.mktemp('rest')
    settings = EstimatorSettings.load(None, {'platform_motion': 'known'})
    calm = replay(simulated(tmp, 'experiment1', 1, seconds=2.0), settings, keep_estimates=True)
    gusty = replay(simulated(tmp, 'hard_gusts', 4, seconds=2.0), settings, keep_estimates=True)
    never = replay(simulated(tmp, 'experiment1', 2, seconds=2.0),
                   EstimatorSettings.load(None, {'platform_motion': 'known',
                                                 'initial.rest_variance_ratio': 0.0}),
                   keep_estimates=True)
    return calm, gusty, never


def test_the_calm_start_is_at_rest_and_starts_tighter(starts):
    calm, gusty, never = starts
    assert calm.counts['starts_at_rest'] == 1
    started = [e.message for e in calm.events if e.message.startswith('initialised')]
    assert '; at rest: gyro' in started[0], started
    # the first estimate's velocity sigma: 0.02 m/s at rest (plus 55 ms of propagation),
    # against the 0.5 m/s of a start that does not know it
    assert np.all(first_velocity_std(calm) < 0.03)
    assert never.counts.get('starts_at_rest', 0) == 0
    assert np.all(first_velocity_std(never) > 0.4)


def test_a_start_in_gusts_is_not_taken_for_rest(starts):
    _, gusty, _ = starts
    # seed 4's start accelerates 0.21 m/s^2 horizontally: its gyro reads far above noise
    assert gusty.counts.get('starts_at_rest', 0) == 0
    started = [e.message for e in gusty.events if e.message.startswith('initialised')]
    assert 'not at rest' in started[0], started
    assert np.all(first_velocity_std(gusty) > 0.4)


def test_a_start_during_a_platform_move_allows_for_the_platform_speed():
    # The shipped flight's platform moves 2 m east over 5-7 s (1.9 m/s at 6 s) while the
    # helicopter holds its position. An IMU outage over 4-5.5 s resets the filter; its cold
    # start at about 6 s takes the platform's velocity, 1.9 m/s from the truth (0). With
    # the in-flight sigma alone (0.5 m/s) that was 3.7 sigma off, and 90 sigma with the
    # rest's 0.02 had the IMU been at rest (here the helicopter turns: its 10 deg yaw step).
    flight = read_flight(8.0)
    est, estimates, _, _ = run(flight, lambda sensor, s: None if sensor == 'imu'
                               and 4.0 <= s.stamp_s - T0 < 5.5 else s)
    assert est.counts['resets'] == 1 and est.counts['starts_at_rest'] == 1
    first = [e for e in estimates if e.stamp_s - T0 > 5.5][0]
    assert 5.9 < first.stamp_s - T0 < 6.3
    sigma = np.sqrt(np.diag(first.covariance)[model.V])
    truth = flight[1]
    k = int(np.argmin(np.abs(truth.stamp_s - first.stamp_s)))
    error = first.velocity_enu_m_s - truth.velocity_enu_m_s[k]
    assert abs(error[0]) > 1.5                      # the platform's speed, not the vehicle's
    assert np.all(np.abs(error) < 3.0 * sigma), (error, sigma)
