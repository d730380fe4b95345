"""Raw samples are judged by shape, finiteness and range, with one reason each."""

import math

import numpy as np
import pytest
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.samples import (AltimeterSample, EncoderSample, ImuSample,
                                  MagnetometerSample, PlatformSample)
from tethered_ukf.validation import (check_encoders, check_field, check_imu, check_platform,
                                     check_range)

G0 = 9.80665
LEVEL = [0.0, 0.0, G0]


@pytest.mark.parametrize('accel, gyro, reason', [
    (LEVEL, [0.1, 0.0, 0.0], None),
    ([16.0 * G0 - 1e-9, 0.0, 0.0], [0.0, 0.0, 0.0], None),          # 16 g exactly is fine
    ([16.0 * G0 + 1e-6, 0.0, 0.0], [0.0, 0.0, 0.0], 'out of range'),
    ([12.0 * G0, 12.0 * G0, 0.0], [0.0, 0.0, 0.0], 'out of range'),  # the norm is 17 g
    (LEVEL, [math.radians(2001.0), 0.0, 0.0], 'out of range'),
    ([1e308, 1e308, 1e308], [0.0, 0.0, 0.0], 'out of range'),        # no overflow to nan
    (LEVEL, [math.nan, 0.0, 0.0], 'non-finite'),
    ([0.0, math.inf, 0.0], [0.0, 0.0, 0.0], 'non-finite'),
    ([0.0, 9.8], [0.0, 0.0, 0.0], 'wrong shape'),
])
def test_imu_samples(accel, gyro, reason):
    assert check_imu(ImuSample(1.0, np.array(accel), np.array(gyro))) == reason


@pytest.mark.parametrize('q1, q2, reason', [
    (0.3, -0.2, None),
    (math.pi, 0.0, None),
    (math.pi + 1e-9, 0.0, 'out of range'),
    (0.0, 0.5 * math.pi, 'out of range'),       # the helicopter level with the anchor
    (math.nan, 0.0, 'non-finite'),
    ([0.1, 0.2], 0.0, 'wrong shape'),
])
def test_encoder_samples(q1, q2, reason):
    assert check_encoders(EncoderSample(1.0, q1, q2)) == reason


@pytest.mark.parametrize('field_T, reason', [
    ([20e-6, 5e-6, -40e-6], None),
    ([4.9e-6, 0.0, 0.0], 'out of range'),        # weaker than anywhere on Earth
    ([0.0, 0.0, 5.01e-4], 'out of range'),
    ([math.nan, 0.0, 40e-6], 'non-finite'),
    ([40e-6, 0.0], 'wrong shape'),
])
def test_magnetometer_samples(field_T, reason):
    assert check_field(MagnetometerSample(1.0, np.array(field_T))) == reason


@pytest.mark.parametrize('range_m, reason', [
    (10.0, None),
    (0.0, 'out of range'),
    (math.inf, 'out of range'),                  # REP-117: no return
    (-math.inf, 'out of range'),
    (60.0, 'out of range'),                      # beyond the sensor's max_range_m
    (math.nan, 'non-finite'),
])
def test_altimeter_samples(range_m, reason):
    assert check_range(AltimeterSample(1.0, range_m, min_range_m=0.1,
                                       max_range_m=50.0)) == reason


@pytest.mark.parametrize('velocity, quat, reason', [
    ([2.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], None),
    ([2.0, 0.0, 0.0], [1.4, 0.0, 0.0, 0.0], None),           # normalised on arrival
    ([2.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], 'not a unit quaternion'),
    ([2.0, 0.0, 0.0], [1.6, 0.0, 0.0, 0.0], 'not a unit quaternion'),
    ([1001.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], 'out of range'),
    ([math.nan, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], 'non-finite'),
    ([2.0, 0.0], [1.0, 0.0, 0.0, 0.0], 'wrong shape'),
])
def test_platform_samples(velocity, quat, reason):
    assert check_platform(PlatformSample(1.0, np.array(velocity), np.array(quat))) == reason


def test_the_estimator_counts_each_rejection_by_its_reason():
    est = Estimator(EstimatorSettings.load())
    assert est.add(ImuSample(1.0, np.array(LEVEL), np.zeros(3)))
    assert not est.add(ImuSample(1.01, np.array([0.0, 0.0, 20.0 * G0]), np.zeros(3)))
    assert not est.add(MagnetometerSample(1.01, np.array([1e-6, 0.0, 0.0])))
    assert not est.add(EncoderSample(1.01, 0.0, 1.6))
    assert not est.add(PlatformSample(1.01, np.zeros(3), np.zeros(4)))
    assert dict(est.rejected) == {('imu', 'out of range'): 1,
                                  ('magnetometer', 'out of range'): 1,
                                  ('encoders', 'out of range'): 1,
                                  ('platform', 'not a unit quaternion'): 1}
    assert est.accepted['imu'] == 1
