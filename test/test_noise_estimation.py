"""The noise measured from the sensor streams (noise.adaptive) and the filter that takes it."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from tethered_ukf import model
from tethered_ukf.bound import trajectory_from_bag
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.noise_estimation import ChannelNoise, NoiseEstimates
from tethered_ukf.replay import input_topics, replay
from tethered_ukf.report import score
from tethered_ukf.samples import ImuSample

BAG = Path(__file__).resolve().parents[1] / 'bags' / 'experiment1_seed1'


def smooth_stream(std, n=3000, rate_hz=100.0, seed=0):
    """Return stamps and a slow sine (amplitude 10, 0.2 Hz) plus white noise of ``std``."""
    rng = np.random.default_rng(seed)
    t = 1000.0 + np.arange(n) / rate_hz
    signal = 10.0 * np.sin(2 * math.pi * 0.2 * t)[:, None] * np.ones(len(std))
    return t, signal + rng.normal(0.0, 1.0, (n, len(std))) * np.asarray(std)


def measured(t, x, window=2000, min_samples=100):
    channel = ChannelNoise(x.shape[1], window, min_samples)
    for stamp, values in zip(t, x):
        channel.add(stamp, values)
    return channel


def test_white_noise_on_a_moving_signal_is_measured_within_five_percent():
    # 10000 differences: the estimate's own scatter is about 1 % (5 % is five of it)
    t, x = smooth_stream([0.5, 2.0, 0.01], n=10000)
    assert measured(t, x, window=10000).std() == pytest.approx([0.5, 2.0, 0.01], rel=0.05)


def test_nothing_is_said_before_min_samples_and_the_window_keeps_the_newest():
    t, x = smooth_stream([1.0], n=60)
    assert measured(t, x, min_samples=100).std() is None
    # the noise changes from 1 to 0.1: a window of 500 sees only the new one
    t1, x1 = smooth_stream([1.0], n=2000)
    t2, x2 = smooth_stream([0.1], n=600, seed=1)
    channel = measured(np.concatenate((t1, t2 + 20.0)), np.vstack((x1, x2)), window=500)
    assert channel.std() == pytest.approx([0.1], rel=0.1)
    assert channel.count == 500


def test_spikes_and_steps_hardly_move_the_estimate():
    t, x = smooth_stream([0.2], n=3000)
    spiked = x.copy()
    spiked[::100] += 50.0            # 1 % of the samples, 250 sigma
    spiked[1500:1600] += 5.0         # a 1 s step of 25 sigma
    assert measured(t, spiked, window=3000).std() == pytest.approx([0.2], rel=0.1)


def test_a_quantised_sensor_at_rest_gets_its_quantisation_noise_not_zero():
    rng = np.random.default_rng(3)
    step = 0.088                                        # a 12-bit encoder, deg
    t = 1000.0 + np.arange(3000) / 100.0
    level = 114 * step                                  # at rest on a level's centre
    raw = level + rng.normal(0.0, 0.4 * step, 3000)
    x = (np.round(raw / step) * step)[:, None]
    actual = np.std(x[:, 0] - level)
    # about half the differences are 0: a median of them would say 0 or one step
    assert 0.4 < np.mean(np.diff(x[:, 0], 2) == 0.0) < 0.6
    assert measured(t, x, window=3000).std() == pytest.approx([actual], rel=0.15)


def test_gaps_and_uneven_or_non_finite_samples_break_the_run_instead_of_counting():
    t = 1000.0 + np.arange(400) / 100.0
    x = np.zeros((400, 1))
    x[200:, 0] = 100.0 * (t[200:] - t[200])            # a ramp: no second difference
    t[200:] += 0.5                                      # after a gap of half a second
    channel = ChannelNoise(1, 1000, 10)
    for stamp, values in zip(t, x):
        channel.add(stamp, values)
    assert channel.count == 398 - 2                     # the two triplets over the gap
    assert channel.std() == pytest.approx([0.0], abs=1e-9)
    channel.add(t[-1] + 0.01, [math.nan])
    channel.add(t[-1] + 0.02, [0.0])
    channel.add(t[-1] + 0.03, [0.0])
    assert channel.count == 396                         # a new run needs three samples
    channel.add(t[-1] + 0.01, [0.0])                    # not after the last: a new run
    assert channel.count == 396


def settings(**extra):
    return EstimatorSettings.load(None, {'noise.adaptive': True, **extra})


def feed_imu(estimates, std_accel, std_gyro, n=200, seed=0):
    rng = np.random.default_rng(seed)
    for k in range(n):
        estimates.take(ImuSample(1000.0 + 0.01 * k,
                                 np.array([0.0, 0.0, 9.8]) + rng.normal(0, std_accel, 3),
                                 rng.normal(0, std_gyro, 3)), [])


def test_each_estimate_is_clamped_to_its_ratio_range_of_the_configured_noise():
    s = settings(**{'noise.adaptive_min_samples': 50})
    configured = s.process_noise_std[model.NG] * math.sqrt(s.rate_hz)     # per sample
    accel = s.process_noise_std[model.NA] * math.sqrt(s.rate_hz)
    quiet = NoiseEstimates.from_settings(s)
    feed_imu(quiet, 1e-4 * accel[0], 1e-4 * configured[0])
    loud = NoiseEstimates.from_settings(s)
    feed_imu(loud, 100.0 * accel[0], 100.0 * configured[0])
    np.testing.assert_allclose(quiet.process_std()[0:6], 0.1 * s.process_noise_std[0:6])
    np.testing.assert_allclose(loud.process_std()[0:6], 30.0 * s.process_noise_std[0:6])
    # the bias walks are not measured
    np.testing.assert_array_equal(loud.process_std()[6:], s.process_noise_std[6:])
    # in between, taken as measured: half the configured
    half = NoiseEstimates.from_settings(s)
    feed_imu(half, 0.5 * accel[0], 0.5 * configured[0], n=2000)
    np.testing.assert_allclose(half.process_std()[0:6], 0.5 * s.process_noise_std[0:6],
                               rtol=0.08)


def test_the_unknown_platform_keeps_the_anchor_acceleration_added_to_the_measured_noise():
    s = settings(**{'noise.adaptive_min_samples': 50})
    estimates = NoiseEstimates.from_settings(s)
    accel = s.process_noise_std[model.NA] * math.sqrt(s.rate_hz)
    feed_imu(estimates, 0.5 * accel[0], 1e-9, n=2000)
    view = estimates.settings_for(s)
    added = (s.process_noise_std_unknown_platform[model.NA] ** 2
             - s.process_noise_std[model.NA] ** 2)
    np.testing.assert_allclose(view.process_noise_std_unknown_platform[model.NA] ** 2
                               - view.process_noise_std[model.NA] ** 2, added, rtol=1e-12)
    assert view.process_noise_std[model.NA] == pytest.approx(
        0.5 * s.process_noise_std[model.NA], rel=0.08)
    assert view.parameters is s.parameters and view.faults is s.faults


@pytest.fixture(scope='module')
def truth_std():
    return trajectory_from_bag(BAG, input_topics(EstimatorSettings.load()))


def feed_bag(est, bag):
    """Feed a bag's inputs to ``est`` as the replay does (its converter and scheduling)."""
    from tethered_ukf import bag as bags
    from tethered_ukf.replay import INPUT_TYPES
    from tethered_ukf.mounting import SampleConverter
    from tethered_ukf.scheduling import feed
    s = est.settings
    topics = input_topics(s)
    by_topic = {topics[k]: k for k in INPUT_TYPES}
    converter = SampleConverter.from_parameters(s.parameters)
    with bags.BagReader(bag) as reader:
        for topic, _, record in reader.records({topics[k]: INPUT_TYPES[k] for k in INPUT_TYPES}):
            feed(est, by_topic[topic], converter.convert(est, by_topic[topic], record))


def test_the_filter_runs_on_the_noise_its_sensors_show(truth_std):
    s = EstimatorSettings.load(None, {'platform_motion': 'known', 'noise.adaptive': True})
    est = Estimator(s)
    feed_bag(est, BAG)
    t, per_sample = truth_std, np.sqrt(s.rate_hz)
    # the bag's sensors drew their noise in (0, sigma]: the filter runs on what they drew
    ukf_sn, ukf_sv = np.diag(est._ukf.Sn), np.diag(est._ukf.Sv)
    np.testing.assert_allclose(ukf_sn, t.measurement_std, rtol=0.12)
    np.testing.assert_allclose(ukf_sv[model.NG] * per_sample, t.gyro_std_rad_s, rtol=0.12)
    np.testing.assert_allclose(ukf_sv[model.NA] * per_sample, t.accel_std_m_s2, rtol=0.12)
    np.testing.assert_array_equal(est.noise_settings.measurement_noise_std, ukf_sn)
    reported = est.measured_noise()
    assert reported['noise.encoder_rms_deg'] == pytest.approx(
        np.degrees(t.measurement_std[0:2]), rel=0.12)
    assert reported['noise.gyro_rms_deg_s'] == pytest.approx(np.degrees(t.gyro_std_rad_s),
                                                             rel=0.12)
    # and off, on the configured noise, and nothing measured
    plain = Estimator(dataclasses.replace(s, adaptive_noise=False))
    feed_bag(plain, BAG)
    np.testing.assert_array_equal(np.diag(plain._ukf.Sn), s.measurement_noise_std)
    assert plain.measured_noise() is None


def test_replay_json_reports_the_measured_noise():
    s = EstimatorSettings.load(None, {'noise.adaptive': True})
    summary = score(replay(BAG, s))
    assert set(summary['measured_noise']) == {
        'noise.accel_density_ug_rthz', 'noise.gyro_rms_deg_s', 'noise.encoder_rms_deg',
        'noise.altimeter_rms_m', 'noise.magnetometer_rms_ut'}
    # Table I's sigmas bound every draw (0, sigma]; the measurement comes within 12 %
    assert max(summary['measured_noise']['noise.gyro_rms_deg_s']) < 0.05 * 1.12
    assert 'measured_noise' not in score(replay(BAG, EstimatorSettings.load()))


def test_the_shipped_measured_noise_config_tells_the_filter_the_simulators_bias_draw():
    from tethered_ukf.bound import bias_prior_std
    from tethered_ukf.config import default_config_path
    from tethered_ukf.sim.parameters import load_sim_parameters
    s = EstimatorSettings.load(default_config_path('estimator_measured_noise.yaml'))
    assert s.adaptive_noise and s.rest_velocity_m_s == 0.02
    # the filter's bias prior (the last nine of initial_std) is the draw's spread, to 0.1 %
    np.testing.assert_allclose(s.initial_std[10:], bias_prior_std(load_sim_parameters()),
                               rtol=1e-3)


def late_q1_error_deg(result, after_s=10.0):
    """Return the largest q1 error (deg) of a replay's estimates ``after_s`` into the run."""
    from tethered_ukf.evaluation import pair_by_stamp
    est, truth = result.series, result.truth
    i, j = pair_by_stamp(est.stamp_s, truth.stamp_s)
    late = est.stamp_s[i] - est.stamp_s[0] > after_s
    return float(np.degrees(np.max(np.abs(est.state[i, 0] - truth.tether[j, 0])[late])))


def test_a_noise_setting_far_below_the_measured_is_reported_and_replaced():
    # the shipped bag's encoders drew 0.18 and 0.36 deg; told 0.02 deg the filter is ten to
    # twenty times overconfident in them: its start goes 4 deg wrong and the gates lock the
    # encoders out. Measured, the noise is taken after a second; the lock-out's reset at 5 s
    # then holds (q1 within 0.14 deg after 10 s, 0.03 rms), reported all along.
    told = {'noise.encoder_rms_deg': 0.02}
    result = replay(BAG, EstimatorSettings.load(None, {'noise.adaptive': True, **told}))
    summary = score(result)
    reasons = summary['health']['reasons']
    loud = [r for r in reasons if r.startswith('encoders noise measured')]
    assert loud and reasons[loud[0]] > 0.9 * (summary['estimates'] - 150)
    assert late_q1_error_deg(result) < 0.2
    # unmeasured, the same setting never recovers: q1 tens of degrees off
    assert late_q1_error_deg(replay(BAG, EstimatorSettings.load(None, told))) > 5.0
    assert NoiseEstimates.from_settings(EstimatorSettings.load()).louder_than(3.0) == []


def first_covariance_after_a_reset(s, reset_at_s=25.0):
    """Feed BAG to an Estimator, reset it at ``reset_at_s``; return P when it restarted."""
    from tethered_ukf import bag as bags
    from tethered_ukf.mounting import SampleConverter
    from tethered_ukf.replay import INPUT_TYPES
    from tethered_ukf.scheduling import feed
    est = Estimator(s)
    topics = input_topics(s)
    by_topic = {topics[k]: k for k in INPUT_TYPES}
    converter = SampleConverter.from_parameters(s.parameters)
    was_reset = False
    with bags.BagReader(BAG) as reader:
        for topic, _, record in reader.records({topics[k]: INPUT_TYPES[k]
                                                for k in INPUT_TYPES}):
            sensor = by_topic[topic]
            sample = converter.convert(est, sensor, record)
            feed(est, sensor, sample)
            if not was_reset and sensor == 'imu' and sample.stamp_s - 1000.0 >= reset_at_s:
                est.reset('test')
                was_reset = True
            elif was_reset and est.initialised:
                return est, est._ukf.P.copy()
    raise AssertionError('the filter did not restart')


def test_after_a_reset_the_first_state_takes_the_measured_noise_not_the_configured():
    # The altimeter configured 2.5x quieter than the bag's: once measured (clamped at 3x,
    # so not held), the filter runs on the measured noise, and so must the first state's
    # covariance after a reset. Then the configured value no longer matters.
    base = EstimatorSettings.load(None, {'platform_motion': 'known', 'noise.adaptive': True})
    est, p_measured = first_covariance_after_a_reset(base)
    drawn = est.measured_noise()['noise.altimeter_rms_m'][0]
    assert drawn < 0.1                                   # (0, sigma] of Table I
    quiet = EstimatorSettings.load(None, {'platform_motion': 'known', 'noise.adaptive': True,
                                          'noise.altimeter_rms_m': drawn / 2.5})
    other, p_quiet = first_covariance_after_a_reset(quiet)
    np.testing.assert_allclose(np.diag(other._ukf.Sn), np.diag(est._ukf.Sn), rtol=1e-9)
    np.testing.assert_allclose(np.sqrt(np.diag(p_quiet)), np.sqrt(np.diag(p_measured)),
                               rtol=1e-6)


def test_the_published_angular_rate_covariance_takes_the_measured_gyro_noise():
    # The gyro configured 2.5x quieter than the bag's draw: the twist covariance's angular
    # block (bias uncertainty plus the gyro's white noise) must hold the measured noise.
    drawn = max(score(replay(BAG, settings()))['measured_noise']['noise.gyro_rms_deg_s'])
    s = EstimatorSettings.load(None, {'platform_motion': 'known', 'noise.adaptive': True,
                                      'noise.gyro_rms_deg_s': drawn / 2.5})
    est = Estimator(s)
    feed_bag(est, BAG)
    measured = math.radians(max(est.measured_noise()['noise.gyro_rms_deg_s']))
    assert measured == pytest.approx(math.radians(drawn), rel=0.02)
    # (the filter's noise is the one measured at the last whole second of IMU samples)
    taken = est.noise_settings.gyro_noise_rms_rad_s
    assert taken == pytest.approx(measured, rel=0.02)
    angular = np.sqrt(np.diag(est.last_estimate.twist_covariance)[3:6])
    assert np.all(angular >= taken)
    assert np.all(angular < 1.2 * taken)


def test_a_frozen_imu_repeating_its_last_sample_does_not_make_the_filter_trust_it_more():
    # A driver that republishes its last IMU reading (no stuck test guards the IMU): its
    # differences are all 0, and taken as noise they brought the IMU rows down to the
    # clamp's floor (0.1x) within half a window: a filter overconfident in a dead sensor.
    s = settings(**{'noise.adaptive_min_samples': 50})
    estimates = NoiseEstimates.from_settings(s)
    accel = s.process_noise_std[model.NA] * math.sqrt(s.rate_hz)
    gyro = s.process_noise_std[model.NG] * math.sqrt(s.rate_hz)
    feed_imu(estimates, 0.5 * accel[0], 0.5 * gyro[0], n=1000)
    np.testing.assert_allclose(estimates.process_std()[0:6], 0.5 * s.process_noise_std[0:6],
                               rtol=0.1)
    last = ImuSample(1000.0 + 0.01 * 999, np.array([0.0, 0.0, 9.8]), np.zeros(3))
    for k in range(1000, 2500):
        estimates.take(dataclasses.replace(last, stamp_s=1000.0 + 0.01 * k), [])
    # no longer measured (the window holds no difference): the configured noise
    assert estimates.imu.std() is None
    np.testing.assert_array_equal(estimates.process_std(), s.process_noise_std)
    np.testing.assert_array_equal(estimates.settings_for(s).process_noise_std,
                                  s.process_noise_std)


def test_a_sensor_that_smooths_its_noise_may_raise_the_setting_but_never_lower_it():
    # a 4-sample moving average (DC gain 1) of white noise of std 1: at the low frequencies
    # a filter uses it is still noise of about std 1, but the narrow second differences see
    # a fifth of it (0.2). The wide ones tell it from white noise (variance ratio 2).
    rng = np.random.default_rng(5)
    raw = rng.normal(0.0, 1.0, 4003)
    smoothed = np.convolve(raw, np.ones(4) / 4, mode='valid')[:, None]
    t = 1000.0 + np.arange(len(smoothed)) / 100.0
    channel = measured(t, smoothed, window=4000)
    std, not_white = channel.measure()
    assert not_white.all() and 0.2 < std[0] < 0.4
    white = measured(*smooth_stream([1.0], n=4000), window=4000)
    assert not white.measure()[1].any()
    # told 1.0 (right), the smoothed sensor keeps 1.0, where the white one at 0.3 would go
    s = settings(**{'noise.altimeter_rms_m': 1.0, 'noise.adaptive_min_samples': 50})
    estimates = NoiseEstimates.from_settings(s)
    for stamp, value in zip(t, smoothed[:, 0]):
        estimates.add('altimeter', stamp, (value,))
    assert estimates.measurement_std()[2] == pytest.approx(1.0)
    quiet = NoiseEstimates.from_settings(s)
    _, x = smooth_stream([0.3], n=4000)
    for stamp, value in zip(t, x[:, 0]):
        quiet.add('altimeter', stamp, (value,))
    assert quiet.measurement_std()[2] == pytest.approx(0.3, rel=0.05)


def test_a_sensor_the_gate_rejects_stops_lowering_its_noise(tmp_path):
    # Fast platform moves with the platform motion unknown: the encoders' innovations hold
    # the anchor's unseen acceleration, which their measured noise (seed 4's q1 drew
    # 0.03 deg) does not, and which the 0.5 deg setting covers. On the measured noise alone
    # the gate rejected them for 10 s and q1 went 40 deg off. The first rejections now
    # make the measured noise raise-only for the flight.
    from tethered_ukf.commands.evaluate import simulate_seed
    bag = simulate_seed('hard_fast_moves', 4, False, [], 16.0, str(tmp_path / 'fast'))
    s = EstimatorSettings.load(None, {'platform_motion': 'unknown', 'noise.adaptive': True})
    result = replay(bag, s)
    told = [e for e in result.events if e.message.startswith('encoders rejected by its '
                                                             'innovation gate: its measured')]
    assert told and told[0].level == 'warn' and result.counts['noise_distrusted'] >= 1
    assert late_q1_error_deg(result, after_s=0.0) < 5.0
    plain = replay(bag, dataclasses.replace(s, adaptive_noise=False))
    assert late_q1_error_deg(plain, after_s=0.0) < 5.0
