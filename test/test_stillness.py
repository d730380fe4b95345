"""
A start at rest knows it; a start in gusts, a turn or a frozen IMU is not taken for rest.

Before the rest test every cold start allowed 0.2 m/s^2 of the vehicle's own acceleration,
which a calm start at rest does not have (README "The start"). The velocity is another
matter: the IMU cannot see a uniform motion, so the rest's velocity sigma is the in-flight
one unless configured (a winch reeling in at a constant rate, test below).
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
    # the largest eigenvalue of 50 samples' whitened scatter: 1.30 on average
    assert 1.1 < np.mean(ratios) < 1.5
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
    off = rest(imu_window(), ratio=0.0)
    assert not off.at_rest and 'rest test off' in off.describe()
    # a frozen IMU (a driver republishing its last sample) tells nothing
    frozen = rest([imu_window()[0]] * 50)
    assert not frozen.at_rest and frozen.frozen and 'repeats its samples' in frozen.describe()
    # one sample: no scatter
    assert 'one IMU sample' in rest(imu_window(n=1)).describe()


def first_velocity_std(result):
    e = result.estimates[0]
    return np.sqrt(np.diag(e.covariance)[model.V])


def first_tilt_std_deg(result):
    """Return the first estimate's roll and pitch sigmas (rotation vector x, y), deg."""
    return np.degrees(np.sqrt(np.diag(result.estimates[0].pose_covariance)[3:5]))


@pytest.fixture(scope='module')
def starts(tmp_path_factory):
    """
    Replay 2 s of experiment 1, calm and in gusts (seed 4: its start moves).

    The first state's own covariance, what the rest test sets: made at the window's end,
    not run through the window (which shrinks it further: test_start_window).
    """
    tmp = tmp_path_factory.mktemp('rest')
    settings = EstimatorSettings.load(None, {'platform_motion': 'known',
                                             'initial.replay_window': False})
    calm = replay(simulated(tmp, 'experiment1', 1, seconds=2.0), settings, keep_estimates=True)
    gusty = replay(simulated(tmp, 'hard_gusts', 4, seconds=2.0), settings, keep_estimates=True)
    never = replay(simulated(tmp, 'experiment1', 2, seconds=2.0),
                   EstimatorSettings.load(None, {'platform_motion': 'known',
                                                 'initial.rest_variance_ratio': 0.0,
                                                 'initial.replay_window': False}),
                   keep_estimates=True)
    return calm, gusty, never


def test_the_calm_start_is_at_rest_and_starts_tighter(starts):
    calm, gusty, never = starts
    assert calm.counts['starts_at_rest'] == 1
    started = [e.message for e in calm.events if e.message.startswith('initialised')]
    assert '; at rest: gyro' in started[0], started
    # the tilt without the in-flight 0.2 m/s^2 (1.2 deg): the bias prior's 0.1 m/s^2 over
    # g, 0.6 deg, and the samples' noise
    assert np.all(first_tilt_std_deg(calm) < 0.75), first_tilt_std_deg(calm)
    assert never.counts.get('starts_at_rest', 0) == 0
    assert np.all(first_tilt_std_deg(never) > 1.2), first_tilt_std_deg(never)
    # the velocity keeps the in-flight sigma (initial.rest_velocity_m_s 0.5)
    assert np.all(first_velocity_std(calm) > 0.4)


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
    # That is the start of its latest samples; run through its window it finds the
    # helicopter's velocity (test_start_window).
    flight = read_flight(8.0)
    est, estimates, _, _ = run(flight, lambda sensor, s: None if sensor == 'imu'
                               and 4.0 <= s.stamp_s - T0 < 5.5 else s,
                               **{'initial.replay_window': False})
    assert est.counts['resets'] == 1 and est.counts['starts_at_rest'] == 1
    first = [e for e in estimates if e.stamp_s - T0 > 5.5][0]
    assert 5.9 < first.stamp_s - T0 < 6.3
    sigma = np.sqrt(np.diag(first.covariance)[model.V])
    truth = flight[1]
    k = int(np.argmin(np.abs(truth.stamp_s - first.stamp_s)))
    error = first.velocity_enu_m_s - truth.velocity_enu_m_s[k]
    assert abs(error[0]) > 1.5                      # the platform's speed, not the vehicle's
    assert np.all(np.abs(error) < 3.0 * sigma), (error, sigma)


def test_a_winch_reeling_in_at_a_constant_rate_is_not_confidently_wrong():
    # The IMU at rest while the tether shortens at 0.3 m/s: no IMU sees it. With the rest
    # velocity sigma the default keeps (0.5) the start covers it; told the vehicle only
    # starts still on its anchor (0.02) it is 5.9 sigma off after the window's run (its
    # altimeter samples, 0.1 m of noise at 10 Hz, pull it part of the way; 15 sigma at the
    # window's end without the run), which is why that is not the default.
    from test_estimator import Hover
    from tethered_ukf.estimator import Estimator
    from tethered_ukf.samples import PlatformSample

    class Winch(Hover):

        def truth(self, k):
            self.q3 = 10.0 - 0.3 * 0.01 * k
            return super().truth(k)

    def first_vertical_error_sigmas(**overrides):
        s = EstimatorSettings.load(None, {'platform_motion': 'known', **overrides})
        hover, est = Winch(s, seed=3), Estimator(s)
        for k in range(100):
            hover.feed(est, k)
            est.add(PlatformSample(hover.t0 + 0.01 * k, np.zeros(3), np.array([1., 0, 0, 0])))
            e = est.tick()
            if e is not None:
                assert est.counts['starts_at_rest'] == 1
                sigma = np.sqrt(np.diag(e.covariance)[model.V])
                return np.abs(e.velocity_enu_m_s + 0.3 * hover.c3_n) / sigma
        raise AssertionError('no estimate')

    assert np.all(first_vertical_error_sigmas() < 3.0)
    assert first_vertical_error_sigmas(**{'initial.rest_velocity_m_s': 0.02}).max() > 4.0
    assert first_vertical_error_sigmas(**{'initial.rest_velocity_m_s': 0.02,
                                          'initial.replay_window': False}).max() > 10.0
