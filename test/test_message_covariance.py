"""Input covariances (inputs.use_message_covariance): the checks, the converter, the filter."""

import numpy as np
import pytest
from tethered_ukf import bag
from tethered_ukf.commands.evaluate import simulate_seed
from tethered_ukf.config import ESTIMATOR_PARAMS, load_parameters
from tethered_ukf.covariance import check_covariance, check_variance, INVALID, UNKNOWN, VALID
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.mounting import SampleConverter
from tethered_ukf.replay import replay
from tethered_ukf.report import score

DURATION_S = 15.0
#: The simulated sensors' true noise, written into their messages (random_std off, so the
#: messages' nominal sigmas are the true ones): 3 to 4 times the configured defaults.
TRUE_NOISE = {'noise.gyro_rms_deg_s': 0.2, 'noise.accel_density_ug_rthz': 1200.0,
              'noise.magnetometer_rms_ut': 1.5, 'noise.altimeter_rms_m': 0.3}


def settings(**overrides):
    """Return estimator settings with the given dotted-name overrides."""
    return EstimatorSettings.from_parameters(
        load_parameters(ESTIMATOR_PARAMS, overrides=overrides))


@pytest.mark.parametrize('values, verdict', [
    ([-1.0] + [0.0] * 8, UNKNOWN),                          # REP-145: unknown
    ([0.0] * 9, UNKNOWN),                                   # the message's default
    (np.diag([1e-4, 2e-4, 3e-4]).ravel(), VALID),
    ([1e-4, 1e-5, 0, 1e-5, 2e-4, 0, 0, 0, 3e-4], VALID),
    ([np.nan] + [0.0] * 8, INVALID),
    (np.diag([1e-4, np.inf, 1e-4]).ravel(), INVALID),
    (np.diag([1e-4, -1e-4, 1e-4]).ravel(), INVALID),       # not positive definite
    ([1e-4, 2e-4, 0, 2e-4, 1e-4, 0, 0, 0, 1e-4], INVALID),  # |rho| > 1
    ([1e-4, 1e-5, 0, 0, 2e-4, 0, 0, 0, 3e-4], INVALID),     # asymmetric
])
def test_covariance_fields_are_judged_as_rep_145_says(values, verdict):
    got, matrix = check_covariance(values)
    assert got == verdict
    assert (matrix is not None) == (verdict == VALID)
    if matrix is not None:
        np.testing.assert_array_equal(matrix, np.reshape(values, (3, 3)))


def test_range_variance_is_judged():
    assert check_variance(0.01) == (VALID, 0.01)
    assert check_variance(0.0) == (UNKNOWN, None) and check_variance(-1.0) == (UNKNOWN, None)
    assert check_variance(-0.5)[0] == INVALID and check_variance(float('nan'))[0] == INVALID


def imu_record(gyro_cov, accel_cov, stamp_ns=10 ** 9):
    msg = bag.imu_message(stamp_ns, 'imu_link', [0.01, 0.02, 0.03], [0.1, 0.2, -9.8],
                          gyro_cov, accel_cov)
    return bag.record_from_message(msg, bag.IMU)


def test_converter_rotates_valid_covariances_and_counts_bad_ones_once():
    values = load_parameters(ESTIMATOR_PARAMS, overrides={
        'inputs.use_message_covariance': True, 'mounting.imu_rpy_deg': [0.0, 0.0, 90.0]})
    converter = SampleConverter.from_parameters(values)
    est = Estimator(EstimatorSettings.from_parameters(values))
    gyro = np.diag([1e-6, 4e-6, 9e-6])
    sample = converter.convert(est, 'imu', imu_record(gyro, [2e-3] * 3))
    # turned 90 deg left: the sensor's x axis is base_link's y
    np.testing.assert_allclose(sample.gyro_cov_rad2_s2, np.diag([4e-6, 1e-6, 9e-6]),
                               atol=1e-21)
    np.testing.assert_allclose(sample.accel_cov_m2_s4, np.diag([2e-3] * 3), atol=1e-18)
    # unknown (zeros, -1): the configured noise, not counted
    unknown = converter.convert(est, 'imu', imu_record(None, [-1.0] + [0.0] * 8))
    assert unknown.gyro_cov_rad2_s2 is None and unknown.accel_cov_m2_s4 is None
    # a bad one: the configured noise; counted each time, warned once
    for k in range(3):
        bad = converter.convert(est, 'imu', imu_record(np.diag([1e-6, -1e-6, 1e-6]),
                                                       [2e-3] * 3, 10 ** 9 + k))
        assert bad.gyro_cov_rad2_s2 is None and bad.accel_cov_m2_s4 is not None
    assert est.counts['covariance_rejected.imu'] == 3
    assert sum('covariance not usable' in e.message for e in est.pop_events()) == 1
    # JointState has no covariance field; the option off leaves every sample alone
    off = SampleConverter.from_parameters(load_parameters(ESTIMATOR_PARAMS))
    assert off.convert(est, 'imu', imu_record(gyro, [2e-3] * 3)).gyro_cov_rad2_s2 is None


@pytest.fixture(scope='module')
def noisy_bag(tmp_path_factory):
    """Experiment 1, seed 1, 15 s, its sensors 3-4x noisier than the defaults say."""
    root = tmp_path_factory.mktemp('covariance')
    sim_set = ['noise.random_std=false'] + [f'{k}={v}' for k, v in TRUE_NOISE.items()]
    return simulate_seed('experiment1', 1, False, sim_set, DURATION_S, str(root / 'noisy'))


def test_messages_true_covariance_overrides_a_wrong_configured_noise(noisy_bag):
    with bag.BagReader(noisy_bag) as reader:
        imu = next(r for _, _, r in reader.records({'/imu/data': bag.IMU}))
    # The simulator writes the per-sample variance: (0.2 deg/s)^2.
    assert imu.angular_velocity_covariance[0, 0] == pytest.approx(np.radians(0.2) ** 2)
    right = score(replay(noisy_bag, settings(**TRUE_NOISE)))
    wrong = score(replay(noisy_bag, settings()))
    result = replay(noisy_bag, settings(**{'inputs.use_message_covariance': True}))
    told = score(result)
    # one estimate per IMU sample after the start's window (0.49 s) and the lag
    assert told['estimates'] == right['estimates'] > int(DURATION_S * 100) - 60
    for key, value in right['rms'].items():
        # the same noise, reached through a Cholesky factor instead of a diagonal
        assert told['rms'][key] == pytest.approx(value, rel=1e-6, abs=1e-9), key
    assert not any(k.startswith('covariance_rejected') for k in result.counts)
    # The wrong configured noise alone is measurably worse, and its NIS says so (measured:
    # yaw 1.97 against 1.65 deg, q3 0.177 against 0.088 m; NIS magnetometer 9.2 against
    # 2.1, altimeter 5.8 against 1.0; the right noise's start is at rest, the wrong one's
    # is not: its IMU reads 11-21x the configured noise variance).
    assert wrong['rms']['yaw_deg'] > 1.1 * right['rms']['yaw_deg'], (wrong, right)
    assert wrong['rms']['q3_m'] > 1.5 * right['rms']['q3_m'], (wrong, right)
    assert wrong['nis']['magnetometer']['mean'] > 3 * told['nis']['magnetometer']['mean']
    assert wrong['nis']['altimeter']['mean'] > 3 * told['nis']['altimeter']['mean']
