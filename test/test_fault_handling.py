"""The estimator meets bad data: gated, held, limited, reset, and always reported."""

from dataclasses import replace
import math

import numpy as np
import pytest
from tethered_ukf import bag
from tethered_ukf import quaternion as quat
from tethered_ukf.config import default_config_path
from tethered_ukf.conversions import sample_from_record
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.integrity import IntegrityMonitor
from tethered_ukf.plausibility import ImuPlausibility, StuckSensor
from tethered_ukf.replay import input_topics, read_truth
from tethered_ukf.samples import ImuSample
from tethered_ukf.scheduling import feed

SHIPPED = default_config_path('x').parent.parent / 'bags' / 'experiment1_seed1'
SECONDS = 15.0
T0 = 1000.0


@pytest.fixture(scope='module')
def flight():
    """Read the first seconds of the shipped flight: samples in arrival order, truth."""
    return read_flight(SECONDS)


def read_flight(seconds, path=SHIPPED):
    """Read ``seconds`` of the shipped flight (or the bag at ``path``): samples, truth."""
    settings = EstimatorSettings.load(overrides={'platform_motion': 'known'})
    topics = input_topics(settings)
    by_topic = {t: s for s, t in topics.items()}
    samples = []
    with bag.BagReader(path) as reader:
        truth = read_truth(reader)
        stop = reader.start_ns + int(seconds * 1e9)
        for topic, log_ns, record in reader.records(list(topics.values())):
            if log_ns >= stop:
                break
            sensor = by_topic[topic]
            samples.append((sensor, sample_from_record(
                sensor, record, settings.parameters['encoder_joint_names'])))
    return samples, truth


def run(flight, change=lambda sensor, s: s, **overrides):
    """Feed the flight through ``change``; return the estimator, estimates and errors."""
    samples, truth = flight
    est = Estimator(EstimatorSettings.load(overrides={'platform_motion': 'known',
                                                      **overrides}))
    estimates = []
    for sensor, sample in samples:
        sample = change(sensor, sample)
        if sample is not None:
            e = feed(est, sensor, sample)
            if e is not None:
                estimates.append(e)
    rows = {round(t, 3): i for i, t in enumerate(truth.stamp_s)}
    index = np.array([rows[round(e.stamp_s, 3)] for e in estimates])
    t = np.array([e.stamp_s for e in estimates]) - T0
    tether = np.array([e.tether for e in estimates])
    error = np.abs(tether - truth.tether[index])
    error[:, :2] = np.degrees(error[:, :2])
    yaw = np.array([quat.euler_from_quaternion(e.quaternion)[2] for e in estimates])
    true_yaw = np.array([quat.euler_from_quaternion(q)[2] for q in truth.quaternion[index]])
    yaw_error = np.degrees(np.abs(np.angle(np.exp(1j * (yaw - true_yaw)))))
    return est, estimates, t, np.column_stack((error, yaw_error))


def between(t, a, b):
    return (t >= a) & (t < b)


def levels(estimates, mask):
    return {e.health for e, m in zip(estimates, mask) if m}


def test_clean_data_is_never_gated_and_healthy_after_initialising(flight):
    est, estimates, t, error = run(flight)
    assert not any(reason == 'innovation gate' for _, reason in est.rejected)
    assert est.counts.get('imu_samples_held', 0) == 0 and est.counts.get('bias_limited', 0) == 0
    settled = [e for e in estimates if not e.initialising]
    assert settled and all(e.health == 'ok' for e in settled)
    assert all(e.health == 'warn' and 'initialising' in e.health_reasons
               for e in estimates if e.initialising)


@pytest.mark.parametrize('field, spike', [('gyro_rad_s', [0.0, 0.0, 10.0]),
                                          ('accel_m_s2', [50.0, 0.0, 0.0])])
def test_an_impossible_imu_sample_is_held_not_integrated(flight, field, spike):
    # Integrated, one +10 rad/s sample turned the yaw by 37.7 deg for the rest of the flight.
    clean = run(flight)[3]

    def change(sensor, s):
        if sensor == 'imu' and abs(s.stamp_s - (T0 + 8.0)) < 1e-6:
            return replace(s, **{field: np.asarray(getattr(s, field)) + spike})
        return s

    est, estimates, t, error = run(flight, change)
    assert est.counts['imu_samples_held'] == 1
    assert np.abs(error - clean).max() < 0.05            # deg / m: as if nothing happened
    held = between(t, 8.05, 8.5)
    assert levels(estimates, held) == {'warn'}
    assert any('implausible IMU sample held' in r
               for e, m in zip(estimates, held) if m for r in e.health_reasons)


def test_an_altimeter_outlier_burst_is_gated_and_reported(flight):
    # Fused, +5 m for 1 s put q3 2.68 m (65 sigma) off, 17 s to recover.
    def change(sensor, s):
        if sensor == 'altimeter' and T0 + 10.0 <= s.stamp_s < T0 + 11.0:
            return replace(s, range_m=s.range_m + 5.0)
        return s

    est, estimates, t, error = run(flight, change)
    assert est.rejected[('altimeter', 'innovation gate')] == 10
    assert error[between(t, 10.0, 15.0), 2].max() < 0.05
    assert levels(estimates, between(t, 10.1, 11.0)) == {'error'}


def test_a_magnetic_disturbance_is_gated_and_yaw_holds(flight):
    # Fused, 43 uT sideways for 3 s gave a 15.9 deg yaw error.
    def change(sensor, s):
        if sensor == 'magnetometer' and T0 + 10.0 <= s.stamp_s < T0 + 13.0:
            return replace(s, field_T=np.asarray(s.field_T) + [0.0, 43e-6, 0.0])
        return s

    est, estimates, t, error = run(flight, change)
    assert est.rejected[('magnetometer', 'innovation gate')] == 30
    assert error[between(t, 10.0, 15.0), 3].max() < 1.0
    assert levels(estimates, between(t, 10.1, 13.0)) == {'error'}


def test_tether_slack_is_gated_for_its_duration_and_reported(flight):
    # Fused, encoders +8/+4 deg for 4 s put q1 10.4 deg off and left a 4.5 deg yaw offset.
    clean = run(flight)[3]

    def change(sensor, s):
        if sensor == 'encoders' and T0 + 8.0 <= s.stamp_s < T0 + 12.0:
            return replace(s, q1_rad=s.q1_rad + math.radians(8.0),
                           q2_rad=s.q2_rad + math.radians(4.0))
        return s

    est, estimates, t, error = run(flight, change)
    assert est.rejected[('encoders', 'innovation gate')] == 400
    assert est.counts.get('encoders_resets', 0) == 0        # shorter than the lock-out time
    assert error[between(t, 8.0, 15.0), :2].max() < 0.5
    # reported from the first estimate after the lag (WARN while the window's mean NIS
    # climbs through 10), ERROR from 0.2 s on
    assert levels(estimates, between(t, 8.1, 12.0)) <= {'warn', 'error'}
    assert levels(estimates, between(t, 8.2, 12.0)) == {'error'}
    # From 1 s after the slack ends (the integrity window, plus the fusion lag by which the
    # health trails the estimate), within 2x the clean run's error (RMS per variable) or
    # within half the filtering bound of it (README, "Results": 0.019 / 0.020 / 0.009 /
    # 0.2 deg (m)), what 2 s of one seed can tell apart: q1, q2, q3, yaw 0.038 / 0.037 /
    # 0.010 / 0.17 against a clean 0.025 / 0.027 / 0.008 / 0.046 (before the start's
    # window: yaw 0.234 against 0.115)
    after = between(t, 13.1, 15.0)
    rms = np.sqrt(np.mean(error[after] ** 2, axis=0))
    clean_rms = np.sqrt(np.mean(clean[after] ** 2, axis=0))
    assert np.all(rms <= np.maximum(2.0 * clean_rms, clean_rms + [0.019, 0.020, 0.009, 0.2])), \
        (rms, clean_rms)
    assert levels(estimates, after) == {'ok'}


def test_a_sensor_that_disagrees_for_good_is_never_locked_out(flight):
    # A permanent +10 deg offset of q1 (a re-mounted encoder): gated, then after
    # gating.encoders_reset_after_s the tether angles are reset to the encoders and fused.
    def change(sensor, s):
        if sensor == 'encoders' and s.stamp_s >= T0 + 5.0:
            return replace(s, q1_rad=s.q1_rad + math.radians(10.0))
        return s

    est, estimates, t, error = run(flight, change, **{'gating.encoders_reset_after_s': 2.0})
    assert est.counts['encoders_resets'] == 1
    assert sum(n for (s, r), n in est.rejected.items() if r == 'innovation gate') <= 210
    assert any('encoders gated out for too long' in r for e in estimates
               for r in e.health_reasons)
    tail = between(t, 10.0, 15.0)
    assert error[tail, 0] == pytest.approx(np.full(tail.sum(), 10.0), abs=0.3)
    assert all('encoders' in e.nis for e, m in zip(estimates, tail) if m)


def test_bias_estimates_are_held_at_their_limits_and_reported(flight):
    est, estimates, t, error = run(flight, **{'limits.gyro_bias_deg_s': 1e-3})
    assert est.counts['bias_limited'] > 0
    limit = math.radians(1e-3)
    assert max(np.abs(e.gyro_bias_rad_s).max() for e in estimates) <= limit * (1 + 1e-12)
    assert any('a bias estimate is at its limit' in e.health_reasons for e in estimates)


def test_one_far_future_stamp_latches_no_sensor_out(flight):
    def change(sensor, s):
        if sensor == 'encoders' and abs(s.stamp_s - (T0 + 8.0)) < 1e-6:
            return replace(s, stamp_s=s.stamp_s + 1000.0)
        return s

    est, estimates, t, error = run(flight, change)
    assert est.rejected[('encoders', 'implausible stamp (ahead of the IMU)')] == 1
    assert all('encoders' in e.nis for e, m in zip(estimates, between(t, 8.2, 15.0)) if m)
    assert error[between(t, 8.0, 15.0), :2].max() < 0.3


def test_a_backward_time_jump_resets_cleanly_and_estimation_resumes(flight):
    # A clock that goes back: every stamp from 10 s on is 10 s earlier, the same flight
    # going on. The pre-jump state is confirmed by the first samples: a warm start, with
    # no transient (the clean run's estimates at the same instants, within their noise).
    def change(sensor, s):
        if s.stamp_s >= T0 + 10.0:
            s = replace(s, stamp_s=s.stamp_s - 10.0)
            if isinstance(s, ImuSample):
                s = replace(s, stamp_ns=round(s.stamp_s * 1e9))
        return s

    est, estimates = run(flight, change)[:2]
    clean = {round(e.stamp_s, 3): e for e in run(flight)[1]}
    assert est.counts['time_jumps'] == 1 and est.counts['initialisations'] == 2
    assert est.counts['warm_starts'] == 1 and est.counts['biases_carried'] == 0
    assert est.last_estimate is not None and est.last_estimate.stamp_s < T0 + 5.1
    stamps = np.array([e.stamp_s for e in estimates])
    after = estimates[np.flatnonzero(np.diff(stamps) < 0)[0] + 1:]
    assert after[0].stamp_s < T0 + 0.2 and after[0].initialising
    assert not any(e.initialising for e in after if e.stamp_s > T0 + 3.1)
    diff = []
    for e in after[:300]:
        c = clean[round(e.stamp_s + 10.0, 3)]
        turn = quat.multiply(e.quaternion, quat.conjugate(c.quaternion))
        diff.append(np.concatenate((np.degrees(np.abs(e.tether[:2] - c.tether[:2])),
                                    [abs(e.tether[2] - c.tether[2])],
                                    np.degrees(np.abs(quat.to_rotation_vector(turn))))))
    # (a cold start takes q1, q2 from one encoder sample: 0.5 deg of noise)
    assert np.all(np.max(diff, axis=0) < [0.03, 0.03, 0.01, 0.08, 0.08, 0.08])
    info = [ev.message for ev in est.pop_events() if ev.message.startswith('initialised')]
    assert info[-1].startswith('initialised (warm start from the pre-jump state, which the '
                               'first samples confirm: encoders NIS')


def test_a_bag_that_loops_back_to_another_flight_starts_cold(flight):
    # At 10 s the bag starts again: the stamps jump back 10 s and the data are the
    # flight's first seconds, before the 2 m move east and the yaw step of 5 s, so the
    # pre-jump state is another vehicle's. The first encoder sample refuses it: a cold
    # start, with the biases carried, no worse than the flight's own start.
    samples, truth = flight
    looped = [(n, s) for n, s in samples if s.stamp_s < T0 + 10.0] + [
        (n, s) for n, s in samples if s.stamp_s < T0 + 5.0]
    # Both starts are at rest (the start's rest test): before it, the restart allowed 0.2
    # m/s^2 of acceleration, and its tilt, with its carried biases, was looser than the
    # flight's own start, whose tilt error the bias prior dominates (q2 0.087 against
    # 0.067 deg); then q2 0.065 against 0.059, the rest better (yaw 0.30 against 0.94).
    # Both run through their windows (tethered_ukf/start_window.py), the restart's q2 is
    # 0.061 and the flight's own 0.046 (q1 0.030 against 0.036, q3 0.005 against 0.008,
    # yaw 0.29 against 0.86): one realisation of each, the restart's tilt the noisier.
    est, estimates, t, error = run((looped, truth))
    assert est.counts['time_jumps'] == 1 and est.counts['initialisations'] == 2
    assert est.counts['warm_starts'] == 0 and est.counts['biases_carried'] == 1
    assert est.counts['starts_at_rest'] == 2
    info = [ev.message for ev in est.pop_events() if ev.message.startswith('initialised')]
    assert info[-1].startswith('initialised (cold start, 50 accelerometer samples averaged; '
                               'at rest: ')
    assert ': the pre-jump state was refused, the encoders NIS' in info[-1]
    second = np.flatnonzero(np.diff(t) < 0)[0] + 1
    # the cold start's 50 accelerometer samples (0.49 s), then the fusion lag
    assert t[second] < 0.49 + 0.05 + 0.05
    # over the same instants of the same data, 1.6-4.9 s, no worse than the flight's own
    # start (the jump's first, held IMU samples, the other flight's, do not set the tilt)
    rows = np.arange(len(t))
    same = between(t, 1.6, 4.9)

    def rms(mask):
        return np.sqrt(np.mean(error[mask] ** 2, axis=0))
    restart, own = rms(same & (rows >= second)), rms(same & (rows < second))
    assert np.all(restart <= 1.35 * own), (restart, own)


def test_imu_plausibility_accepts_a_real_step_after_confirmation():
    check = ImuPlausibility(300.0, 30.0, confirm=3)

    def imu(k, a):
        return ImuSample(k * 0.01, np.array([0.0, 0.0, a]), np.zeros(3), k)
    first = imu(0, 9.8)
    assert check.check(first) == (first, True)
    held = [check.check(imu(k, 59.8)) for k in (1, 2)]
    assert [ok for _, ok in held] == [False, False]
    assert all(s.accel_m_s2[2] == 9.8 and s.stamp_ns == k for (s, _), k in zip(held, (1, 2)))
    assert check.check(imu(3, 59.8))[1]                  # the third agreeing sample: real
    assert check.check(imu(4, 59.9))[1]


def test_the_integrity_monitor_returns_to_ok_only_when_consistent_again():
    monitor = IntegrityMonitor(1.0, 3.0, 10.0, {'encoders': 0.5})
    monitor.start(0.0)
    for k in range(100):
        monitor.predicted('encoders', k * 0.01, 1.0, True)
    assert monitor.health(0.99, False).level == 'ok'
    for k in range(100, 120):
        monitor.predicted('encoders', k * 0.01, 60.0, False)
    health = monitor.health(1.19, False)
    assert health.level == 'error' and any('rejected by the innovation gate' in r
                                           for r in health.reasons)
    for k in range(120, 240):
        monitor.predicted('encoders', k * 0.01, 1.0, True)
    assert monitor.health(2.39, False).level == 'ok'
    assert monitor.health(3.0, False).reasons == ('no encoders fused for 0.6 s',)


def test_after_an_imu_outage_the_filter_restarts_with_its_biases(flight):
    # A 1 s IMU outage resets the filter; the biases it had learnt (and their covariance)
    # carry into the new initialisation, so 2 s after the outage every variable is within
    # 2x the clean run's error (relearnt from zero, a tilt/bias ambiguity of hover lasted
    # for tens of seconds).
    _, _, t_clean, clean = run(flight)

    def change(sensor, s):
        return None if sensor == 'imu' and T0 + 8.0 <= s.stamp_s < T0 + 9.0 else s

    est, estimates, t, error = run(flight, change)
    assert est.counts['time_jumps'] == 1 and est.counts['biases_carried'] == 1
    assert est.counts['initialisations'] == 2
    window, clean_window = between(t, 11.0, 15.0), between(t_clean, 11.0, 15.0)
    rms = np.sqrt(np.mean(error[window] ** 2, axis=0))
    assert np.all(rms <= 2.0 * np.sqrt(np.mean(clean[clean_window] ** 2, axis=0)))


def test_a_stuck_encoder_is_refused_and_reported_not_followed(flight):
    # Encoders repeating their value over the platform move at 5-7 s. Fused, they held the
    # estimate 3 deg from the truth at 50 sigma, reported OK (the fault suite's stuck
    # encoder); refused after stuck.encoders_s (0.25 s) they are a dropout.
    clean = run(flight)[3]
    held = {}

    def change(sensor, s):
        if sensor == 'encoders' and T0 + 4.5 <= s.stamp_s < T0 + 8.0:
            first = held.setdefault('value', s)
            return replace(s, q1_rad=first.q1_rad, q2_rad=first.q2_rad)
        return s

    est, estimates, t, error = run(flight, change)
    assert est.rejected[('encoders', 'stuck')] == 325     # 350 held, less the first 0.25 s
    # Refused, they leave the tether angles to the model for 3.25 s of a 2 m platform
    # move: q2 drifts by up to 6 deg, with its sigma growing to 1.6 deg, reported WARN.
    assert error[between(t, 4.5, 8.1), :2].max() < 6.5
    reasons = [r for e, m in zip(estimates, between(t, 4.9, 8.0)) if m for r in e.health_reasons]
    assert levels(estimates, between(t, 4.9, 8.0)) == {'warn'}
    assert any(r.startswith('encoders stuck: the same value for 0.25 s or more') for r in reasons)
    # From 1 s after the encoders move again: the tether angles within 2x the clean run's
    # error (1.8x); q3 (2.1x, 0.029 m) and the yaw, young at 8 s of flight, keep part of
    # what they drifted (the fault suite's stuck encoder, at 24.5 s, recovers in 0.1 s).
    after = between(t, 9.1, 15.0)
    rms = np.sqrt(np.mean(error[after] ** 2, axis=0))
    assert np.all(rms[:2] <= 2.0 * np.sqrt(np.mean(clean[after, :2] ** 2, axis=0)))
    assert rms[2] < 0.04 and error[after, 3].max() < 1.5
    # Without the check the same data is fused and followed, then fought: q1 diverges.
    error_off = run(flight, change, **{'stuck.encoders_s': 0.0})[3]
    assert error_off[between(t, 8.0, 15.0), 0].max() > 20.0


def test_stuck_sensor_check_judges_only_a_sensor_that_was_changing():
    check = StuckSensor(0.25)
    # 50 noisy samples (each differs), then one value repeated
    assert all(check.stuck_for_s(k * 0.01, [k * 1e-3, 0.2]) is None for k in range(50))
    value = [0.049, 0.2]
    # the value of the sample at 0.49 s, repeated up to 0.73 s: believable
    assert [check.stuck_for_s(0.49 + k * 0.01, value) for k in range(1, 25)] == [None] * 24
    assert check.stuck_for_s(0.74, value) == pytest.approx(0.25)   # 0.25 s: stuck
    assert check.stuck_for_s(0.75, [0.049, 0.2 + 1e-15]) is None     # it moved: fused again
    # A sensor that repeats values (quantised, at rest, noise-free) is never judged stuck.
    quantised = StuckSensor(0.25)
    values = [[round(0.3 * math.sin(k / 7.0), 1)] for k in range(2000)]
    assert all(quantised.stuck_for_s(k * 0.01, v) is None for k, v in enumerate(values))
    constant = StuckSensor(0.25)
    assert all(constant.stuck_for_s(k * 0.01, [1.0]) is None for k in range(1000))
    off = StuckSensor(0.0)
    assert all(off.stuck_for_s(k * 0.01, [k]) is None for k in range(50))
    assert all(off.stuck_for_s(1.0 + k * 0.01, [1.0]) is None for k in range(1000))


def test_a_quantised_sensors_chance_repeats_are_fused_as_new_measurements():
    # A 12-bit encoder (the MAE3's 0.088 deg steps: sim sensors.encoder_bits 12) with
    # 0.15 deg of noise changes its reading at 97 % of the samples, noisy by the stuck
    # test's rule; the other 3 % fall on the previous reading's steps by chance: new
    # measurements, not the old one again. Refused as 'repeated', simulated 50 s flights
    # with 12 bits lost 42, 29, 24 of them (seeds 1-3), each making the node's encoders
    # diagnostics WARN ('rejected (repeated x1) since the last report').
    rng = np.random.default_rng(12)
    step = 2.0 * math.pi / 4096
    check = StuckSensor(0.25)
    chance = refused = 0
    previous = None
    for k in range(3000):
        truth = 0.05 * math.sin(0.002 * k)
        value = tuple(round((truth + math.radians(0.15) * rng.standard_normal()) / step) * step
                      for _ in range(2))
        check.judge(0.01 * k, value)
        if value == previous:
            chance += 1
            refused += check.repeated
        previous = value
    assert chance > 50 and refused == 0
    # a stall is still judged stuck, at stuck.encoders_s (its first 0.25 s fused: for a
    # quantised sensor a repeat cannot tell a stall from chance)
    stall = [check.judge(29.99 + 0.01 * k, previous) for k in range(1, 31)]
    first = next(i for i, held in enumerate(stall) if held is not None)
    assert stall[first] == pytest.approx(0.25, abs=0.011) and not any(stall[:first])
    # an unquantised sensor's values never recur: its repeat is the old reading again
    smooth = StuckSensor(0.25)
    for k in range(100):
        smooth.judge(0.01 * k, (0.05 + 1e-3 * rng.standard_normal(),))
    smooth.judge(1.0, (0.05,))
    smooth.judge(1.01, (0.05,))
    assert smooth.repeated


def test_a_nan_burst_is_bridged_with_the_noise_of_unmeasured_samples(flight):
    # 50 NaN IMU samples (0.5 s) at 8 s: held (the last plausible values stand in), their
    # noise growing with the hold as a held value drifts from the truth, so the covariance
    # covers what the hold misses.
    clean_est, clean_estimates, clean_t, clean = run(flight)

    def change(sensor, s):
        if sensor == 'imu' and T0 + 8.0 <= s.stamp_s < T0 + 8.5 - 1e-6:
            return replace(s, gyro_rad_s=np.full(3, np.nan))
        return s

    est, estimates, t, error = run(flight, change)
    assert est.counts['imu_samples_held'] == 50 and est.counts.get('resets', 0) == 0
    assert est.rejected[('imu', 'non-finite (held)')] == 50
    assert levels(estimates, between(t, 8.1, 8.5)) == {'warn'}
    after = between(t, 10.5, 15.0)
    rms = np.sqrt(np.mean(error[after] ** 2, axis=0))
    assert np.all(rms <= 1.5 * np.sqrt(np.mean(clean[after] ** 2, axis=0)))
    # the attitude's sigma (rad) at the end of the hold, against the measured samples':
    # imu.held_angular_accel_rad_s2 (0.05) x 0.5^2 / 2 = 0.36 deg of drift in quadrature
    # (more where the vehicle moved more before it), of which the encoders fused at 8.5 s
    # take some: at least half its variance is left
    end, clean_end = np.flatnonzero(t >= 8.5)[0], np.flatnonzero(clean_t >= 8.5)[0]
    held = np.sqrt(np.diag(estimates[end].pose_covariance)[3:])
    measured = np.sqrt(np.diag(clean_estimates[clean_end].pose_covariance)[3:])
    drift = 0.05 * 0.5 ** 2 / 2.0
    assert np.all(held[:2] ** 2 >= measured[:2] ** 2 + 0.5 * drift ** 2), (held, measured)
    assert np.all(held > measured)


def test_the_motion_level_is_the_vehicles_not_the_noise():
    # 0.3 rad/s^2 rms of angular acceleration (a 0.5 Hz swing) and sensor noise at its
    # setting: the noise is taken out, the swing read; the noise alone reads near 0
    from tethered_ukf.plausibility import MotionLevel
    rng = np.random.default_rng(5)
    gyro_std, accel_std = math.radians(0.05), 0.0392
    omega = 2 * math.pi * 0.5
    amplitude = 0.3 * math.sqrt(2.0) / omega          # rate amplitude for 0.3 rms accel
    swing, still = MotionLevel(gyro_std, accel_std), MotionLevel(gyro_std, accel_std)
    for k in range(2000):
        t = 0.01 * k
        w = amplitude * math.sin(omega * t) * np.ones(3)
        a = np.array([0.0, 0.0, 9.8]) + 0.5 * math.sqrt(2.0) / omega * math.sin(omega * t)
        noise_w, noise_a = gyro_std * rng.standard_normal(3), accel_std * rng.standard_normal(3)
        swing.add(ImuSample(t, a + noise_a, w + noise_w))
        still.add(ImuSample(t, np.array([0.0, 0.0, 9.8]) + noise_a, noise_w))
    assert swing.angular_accel_rad_s2 == pytest.approx(0.3, rel=0.2)
    assert swing.jerk_m_s3 == pytest.approx(0.5, rel=0.25)
    assert still.angular_accel_rad_s2 < 0.03 and still.jerk_m_s3 < 0.05


def test_a_held_values_noise_grows_as_its_drift():
    # density alpha tau^1.5: the attitude's variance after a hold tau is alpha^2 tau^4 / 4
    from tethered_ukf import model, noise
    settings = EstimatorSettings.load()
    dt, alpha, jerk = 0.01, 0.2, 0.7
    var_att = var_vel = 0.0
    for k in range(1, 51):
        std = np.diag(noise.held_process_noise(settings, True, dt, k * dt, alpha, jerk))
        var_att += std[model.NG][0] ** 2 * dt
        var_vel += std[model.NA][0] ** 2 * dt
    # the sum of tau^3 dt over 50 steps against the integral tau^4 / 4: 4 % above
    assert math.sqrt(var_att) == pytest.approx(alpha * 0.5 ** 2 / 2.0, rel=0.05)
    assert math.sqrt(var_vel) == pytest.approx(jerk * 0.5 ** 2 / 2.0, rel=0.05)
    # the floor of a short hold (a spike) and the configured least drift
    first = np.diag(noise.held_process_noise(settings, True, dt, dt))
    assert first[model.NG][0] == pytest.approx(math.hypot(
        0.01 * math.sqrt(dt), settings.faults.held_angular_accel_rad_s2 * dt ** 1.5))


def test_a_nan_burst_in_gusts_is_not_confidently_wrong():
    # 0.5 s of NaN IMU samples while gusts move the helicopter: its held values drift by
    # the vehicle's own motion, and the covariance grows with that (before: a constant
    # held noise, 1.9 deg off with 0.4 deg of sigma, 7.7 s OK beyond 3 sigma, never
    # recovered on seeds 1-3)
    import json
    from tethered_ukf.cli import main as cli_main
    import io
    import contextlib
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli_main(['evaluate', '--faults', '--scenario', 'hard_gusts', '--json',
                         '--fault', 'imu_nan_burst', '--duration', '16', '--fault-start', '8',
                         '--seeds', '3-3', '--jobs', '1']) == 0
    (fault,) = json.loads(out.getvalue())['faults']
    (run,) = fault['per_seed']
    assert fault['name'] == 'imu_nan_burst' and run['injection']['changed'] == {
        '/imu/data': 50}
    assert run['ok_beyond_3sigma_s'] == 0.0
    assert run['recovery_s'] is not None and run['recovery_s'] < 5.0
    assert run['meets_targets']['all']


def test_a_magnetometer_reset_keeps_the_tilt_and_its_covariance():
    # The lock-out reset of the magnetometer sets the yaw and the magnetometer bias; the
    # tilt and its covariance stay. Resetting the whole quaternion block to its 5 deg
    # initial sigma let the next samples of a wrong Earth field pull the tilt 4 deg while
    # the status said OK (test_your_helicopter's Seville field at Trondheim).
    from tethered_ukf import model
    from tethered_ukf.gating import reset_observed
    from tethered_ukf.samples import MagnetometerSample
    from tethered_ukf.srukf import SquareRootUKF

    s = EstimatorSettings.load(overrides={'platform_motion': 'known'})
    q = quat.quaternion_from_euler(math.radians(2.0), math.radians(-1.0), math.radians(30.0))
    x = np.concatenate(([0.01, -0.02, 10.0], np.zeros(3), q, np.zeros(9)))
    rng = np.random.default_rng(4)
    A = rng.normal(0.0, 1.0, (model.NX, model.NX)) * 1e-3
    P = A @ A.T + np.diag(np.full(model.NX, 1e-6))
    ukf = SquareRootUKF(x, np.linalg.cholesky(P), np.eye(15) * 1e-3, np.eye(6) * 1e-3)
    # a field measured with the vehicle at yaw 40 deg: the reset takes that heading
    R = quat.rotation_matrix(quat.quaternion_from_euler(math.radians(2.0), math.radians(-1.0),
                                                        math.radians(40.0)))
    field = R.T @ s.model.earth_field_enu_T
    accel = R.T @ np.array([0.0, 0.0, 9.80665])
    assert reset_observed(ukf, 'magnetometer', MagnetometerSample(0.0, field), accel,
                          np.array([1.0, 0.0, 0.0, 0.0]), s)
    roll, pitch, yaw = quat.euler_from_quaternion(ukf.x[model.Q])
    assert (math.degrees(roll), math.degrees(pitch)) == pytest.approx((2.0, -1.0), abs=1e-9)
    assert math.degrees(yaw) == pytest.approx(40.0, abs=0.05)
    # the covariance of the world-frame rotation vector 2 vec(dq (x) q*): the tilt's as
    # before, turned with the heading by 10 deg; the yaw's the initial sigma

    def rotation_covariance(state, cov):
        right = np.column_stack([quat.multiply(e, quat.conjugate(state[model.Q]))
                                 for e in np.eye(4)])
        G = 2.0 * right[1:]
        return G @ cov[model.Q, model.Q] @ G.T

    turn = quat.rotation_matrix(quat.multiply(ukf.x[model.Q], quat.conjugate(q)))
    assert np.degrees(np.arccos(turn[0, 0])) == pytest.approx(10.0, abs=0.05)
    before = turn @ rotation_covariance(x, P) @ turn.T
    after = rotation_covariance(ukf.x, ukf.P)
    np.testing.assert_allclose(after[:2, :2], before[:2, :2], rtol=1e-6)
    assert np.allclose(after[:2, 2], 0.0, atol=1e-15)
    assert math.sqrt(after[2, 2]) == pytest.approx(math.radians(5.0), rel=1e-6)
    np.testing.assert_allclose(ukf.P[model.BM, model.BM],
                               np.diag(s.initial_std[model.BM] ** 2), rtol=1e-12)
    assert not np.any(ukf.P[model.BM, :model.BM.start])


def test_a_held_value_is_the_recent_average_that_errs_least():
    from tethered_ukf.plausibility import StandIn
    rng = np.random.default_rng(11)
    accel_std, gyro_std, jerk = 0.039, math.radians(0.05), 0.1   # 100 Hz
    # a still vehicle: the accelerometer's best window is (2 sigma^2 / (rate m^2))^(1/3)
    # = 0.14 s, its error sqrt(sigma^2 / n + (m lag)^2) = 0.012 m/s^2, a third of one
    # sample's noise; the gyro's noise is small against its floor of motion: 1-2 samples
    errors, reported = [], []
    for trial in range(300):
        stand_in = StandIn(gyro_std, accel_std, None, 0.05, jerk)
        for k in range(40):
            stand_in.add(ImuSample(0.01 * k, np.array([0.0, 0.0, 9.8])
                                   + accel_std * rng.standard_normal(3),
                                   gyro_std * rng.standard_normal(3)))
        held = stand_in.held(ImuSample(0.40, np.full(3, np.nan), np.full(3, np.nan)))
        errors.append(held.accel_m_s2 - [0.0, 0.0, 9.8])
        reported.append(held.held_accel_error_m_s2)
    rms = np.sqrt(np.mean(np.square(errors)))
    assert rms == pytest.approx(0.011, rel=0.15) and rms < 0.35 * accel_std
    assert np.mean(reported) == pytest.approx(0.012, rel=0.1)     # noise and its lag
    assert held.held and held.stamp_s == 0.40 and held.held_since_s == pytest.approx(0.39)
    assert held.held_gyro_error_rad_s[0] <= gyro_std
    # A steady ramp of jerk 2 m/s^3 with no noise: an average would only lag, the last
    # sample stands in, its error nil.
    ramp = StandIn(gyro_std, 0.0, None, 0.0, 2.0)
    for k in range(40):
        ramp.add(ImuSample(0.01 * k, np.array([0.0, 0.0, 9.8 + 0.02 * k]), np.zeros(3)))
    held = ramp.held(ImuSample(0.40, np.full(3, np.nan), np.full(3, np.nan)))
    assert held.accel_m_s2[2] == pytest.approx(9.8 + 0.02 * 39) and np.all(
        held.held_accel_error_m_s2 == 0.0)


def test_a_held_values_own_error_grows_the_covariance_for_the_whole_hold():
    # a constant error e held for tau: the velocity is e tau off, so its variance after
    # 0.5 s is (e 0.5)^2 beside the drift's (jerk tau^2 / 2)^2, not e^2 dt tau
    from tethered_ukf import model, noise
    settings = EstimatorSettings.load()
    dt, error = 0.01, 0.012
    var_vel = var_drift = 0.0
    for k in range(1, 51):
        with_error = np.diag(noise.held_process_noise(
            settings, True, dt, k * dt, 0.0, 0.0, np.zeros(3), np.full(3, error)))
        without = np.diag(noise.held_process_noise(settings, True, dt, k * dt, 0.0, 0.0))
        var_vel += with_error[model.NA][2] ** 2 * dt
        var_drift += without[model.NA][2] ** 2 * dt
    assert math.sqrt(var_vel - var_drift) == pytest.approx(error * 0.5, rel=0.05)


def test_a_nan_burst_after_a_noisy_sample_leaves_no_velocity_error(flight):
    # The sample before a 0.5 s NaN burst reads the vertical specific force 0.06 m/s^2
    # high (1.5 sigma of its noise): held alone it put 3 cm/s into the vertical velocity
    # over the hold (2 sigma of the filter's); the stand-in averages it away.
    samples, _ = flight
    before = max(s.stamp_s for sensor, s in samples
                 if sensor == 'imu' and s.stamp_s < T0 + 8.0 - 1e-6)

    def burst(sensor, s):
        if sensor == 'imu' and T0 + 8.0 <= s.stamp_s < T0 + 8.5 - 1e-6:
            return replace(s, accel_m_s2=np.full(3, np.nan))
        return s

    def noisy_then_burst(sensor, s):
        if sensor == 'imu' and abs(s.stamp_s - before) < 1e-9:
            return replace(s, accel_m_s2=np.asarray(s.accel_m_s2) + [0.0, 0.0, 0.06])
        return burst(sensor, s)

    _, plain, t, _ = run(flight, burst)
    _, noisy, _, _ = run(flight, noisy_then_burst)
    end = np.flatnonzero(t >= 8.5)[0]
    # the vertical velocity's difference the one sample makes: 0.06 x 0.5 s / 14 samples
    assert abs(noisy[end].state[5] - plain[end].state[5]) < 0.006


@pytest.mark.parametrize('every', [12, 2])
def test_a_noisy_sensors_repeated_reading_is_refused_as_no_new_measurement(flight, every):
    # A driver republishing its last encoder reading at a new stamp now and then (every
    # 12th sample), or always (every other sample: a driver at twice its sensor's rate,
    # no longer noisy by the fraction, but its values continuous, not a quantised
    # sensor's): the repeat is the old noise again, not an independent measurement, so
    # the estimate is the one without those samples at all (before: fused, counted twice).
    def every_12th(sensor, s, seen):
        if sensor != 'encoders':
            return False
        seen['k'] = seen.get('k', -1) + 1
        return seen['k'] % every == every - 1 and T0 + 3.0 < s.stamp_s < T0 + SECONDS - 1.0

    republished, last = {'n': 0}, {}

    def republish(sensor, s):
        if every_12th(sensor, s, republished):
            republished['n'] += 1
            return replace(s, q1_rad=last['s'].q1_rad, q2_rad=last['s'].q2_rad)
        if sensor == 'encoders':
            last['s'] = s
        return s

    seen = {}
    est, estimates, _, _ = run(flight, republish)
    _, dropped, _, _ = run(flight, lambda sensor, s: None if every_12th(sensor, s, seen)
                           else s)
    assert republished['n'] > 80
    assert est.rejected[('encoders', 'repeated')] == republished['n'], every
    assert est.rejected.get(('encoders', 'stuck'), 0) == 0
    assert len(estimates) == len(dropped)
    np.testing.assert_allclose([e.state for e in estimates], [e.state for e in dropped],
                               rtol=0.0, atol=1e-12)
    # a quantised sensor repeats legitimately: fused (the stuck test's noisy rule)
    check = StuckSensor(0.25)
    for k in range(200):
        check.judge(k * 0.01, (round(0.3 * math.sin(k / 7.0), 1),))
        assert not check.repeated


def test_a_quantised_sensors_repeats_are_fused_and_a_continuous_ones_refused():
    # Changes that are whole multiples of one quantum (12-bit encoder counts, a
    # calibration offset) say quantised: its repeats are real readings. The same stream
    # unquantised, each value published twice, says continuous: its repeats are refused.
    rng = np.random.default_rng(3)
    quantum = 2.0 * math.pi / 4096
    angle = 0.05 + 0.3 * quantum * np.cumsum(rng.standard_normal(400))
    other = 0.2 + 0.3 * quantum * np.cumsum(rng.standard_normal(400))
    counts = np.round(angle / quantum) * quantum + 0.0123
    quantised, continuous = StuckSensor(0.25), StuckSensor(0.25)
    repeats = refused = 0
    for k, value in enumerate(counts):
        quantised.judge(0.01 * k, (float(value), 0.1))
        repeats += quantised.repeated is False and k > 0 and value == counts[k - 1]
        assert not quantised.repeated
        continuous.judge(0.01 * k, (float(angle[k // 2 * 2]), float(other[k // 2 * 2])))
        refused += continuous.repeated
    assert repeats > 100                  # the quantised stream repeats often, all fused
    # every second sample from the 21st change on (StuckSensor.MIN_STEPS)
    assert refused == 200 - StuckSensor.MIN_STEPS


@pytest.mark.parametrize('disorder', ['swapped pair', 'stamp glitch'])
def test_a_stamp_the_horizon_refuses_is_not_judged_plausible_nor_held(disorder):
    # A late IMU message (two swapped at 100 Hz) or one with a +1000 s stamp is the
    # horizon's to refuse ('out of order', 'stamp jump (unconfirmed)'). Judged for its
    # values first, against a reference 10 ms newer (the time floored at 1 us), the late
    # one read 4000 rad/s^2 of noise and was counted held, with an 'implausible IMU
    # sample held' warning for the horizon's refusal; the glitch became the reference
    # and the next 4 real samples were held against it, each with that warning.
    est = Estimator(EstimatorSettings.load())
    rng = np.random.default_rng(36)
    stamps = [T0 + 0.01 * k for k in range(300)]
    if disorder == 'swapped pair':
        stamps[150], stamps[151] = stamps[151], stamps[150]
        refused = {('imu', 'out of order'): 1}
    else:
        stamps[150] += 1000.0
        refused = {('imu', 'stamp jump (unconfirmed)'): 1}
    for t in stamps:
        est.add(ImuSample(t, np.array([0.0, 0.0, 9.81]) + 0.04 * rng.standard_normal(3),
                          0.003 * rng.standard_normal(3)))
    assert dict(est.rejected) == refused
    assert est.counts['imu_samples_held'] == 0
    assert est.accepted['imu'] == 299
    assert est.integrity.health(stamps[-1], False).reasons == ()


def test_a_held_samples_published_angular_rate_covers_its_drift_in_gusts(tmp_path):
    # 0.5 s of NaN IMU samples in gusts: the published angular rate is the stand-in's
    # (less the bias), and the vehicle's angular acceleration takes the truth away from
    # it. Its published covariance held only the measured gyro's noise: 0.15 rad/s off
    # with 0.0009 rad/s of sigma, 94 % of the held estimates beyond 3 sigma.
    from tethered_ukf.cli import main as cli_main
    out = tmp_path / 'gusts'
    assert cli_main(['simulate', '--scenario', 'hard_gusts', '--duration', '14', '--seed', '1',
                     '--out', str(out), '--quiet']) == 0
    flight = read_flight(14.0, out)

    def burst(sensor, s):
        if sensor == 'imu' and T0 + 12.0 <= s.stamp_s < T0 + 12.5 - 1e-6:
            return replace(s, accel_m_s2=np.full(3, np.nan), gyro_rad_s=np.full(3, np.nan))
        return s

    _, clean, t, _ = run(flight)
    _, held, t_held, _ = run(flight, burst)
    assert np.array_equal(t, t_held)
    during = np.flatnonzero(between(t, 12.0, 12.5 - 1e-6))
    assert len(during) == 50 and all(held[i].stamp_s == clean[i].stamp_s for i in during)
    # the clean run's rate: its gyro's, to 0.05 deg/s of noise
    error = np.array([held[i].angular_rate_body_rad_s - clean[i].angular_rate_body_rad_s
                      for i in during])
    std = np.array([np.sqrt(np.diag(held[i].twist_covariance)[3:6]) for i in during])
    assert np.max(np.abs(error)) > 0.1             # the held rate does drift off
    assert np.max(np.abs(error) / std) < 3.0
    # a measured sample's rate keeps the gyro's noise
    after = np.flatnonzero(t >= 12.5)[0]
    assert np.sqrt(np.diag(held[after].twist_covariance)[3:6]) == pytest.approx(
        np.sqrt(np.diag(clean[after].twist_covariance)[3:6]), rel=0.5)


def test_the_stand_in_takes_each_axis_noise_and_the_filters_measured_one():
    # A measured accelerometer noise of 0.005 m/s^2 on x and y and 0.039 on z (seed 2's
    # draw): z's best window is about 15 samples, x's and y's about 4 (the drift of the
    # floor's 0.1 m/s^3 outweighs their noise sooner); one std for all would average x
    # and y as long as z, and report their error as z's.
    from tethered_ukf.plausibility import StandIn
    rng = np.random.default_rng(8)
    accel_std = np.array([0.005, 0.005, 0.039])
    stand_in = StandIn(math.radians(0.05), accel_std, None, 0.05, 0.1)
    for k in range(40):
        stand_in.add(ImuSample(0.01 * k, np.array([0.0, 0.0, 9.8])
                               + accel_std * rng.standard_normal(3), np.zeros(3)))
    held = stand_in.held(ImuSample(0.40, np.full(3, np.nan), np.full(3, np.nan)))
    n = np.arange(1.0, 26.0)
    lag = (n - 1.0) * 0.01 / 2.0
    for axis, std in enumerate(accel_std):
        expected = np.min(np.sqrt(std ** 2 / n + (0.1 * lag) ** 2))
        assert held.held_accel_error_m_s2[axis] == pytest.approx(expected, rel=1e-9)
    assert held.held_accel_error_m_s2[2] > 2.0 * held.held_accel_error_m_s2[0]
    # the same std on every axis: one window, as a single std gives
    same = StandIn(math.radians(0.05), np.full(3, 0.039), None, 0.05, 0.1)
    single = StandIn(math.radians(0.05), 0.039, None, 0.05, 0.1)
    for k in range(40):
        sample = ImuSample(0.01 * k, np.array([0.0, 0.0, 9.8]) + 0.039 * rng.standard_normal(3),
                           np.zeros(3))
        same.add(sample)
        single.add(sample)
    nan = ImuSample(0.40, np.full(3, np.nan), np.full(3, np.nan))
    assert np.array_equal(same.held(nan).accel_m_s2, single.held(nan).accel_m_s2)
    # the estimator hands the noise it runs on to the stand-in: the configured one
    est = Estimator(EstimatorSettings.load())
    assert np.allclose(est._imu_check.stand_in.accel_std_m_s2, 0.0392266, rtol=1e-9)


def test_a_measured_imu_noise_reaches_the_stand_in_and_the_motion_level(flight):
    # noise.adaptive: the shipped flight's accelerometer measures 0.64-0.90x of the setting per
    # axis; the stand-in and the motion level take what the filter runs on, per axis
    from tethered_ukf.estimator import _imu_noise_per_axis
    est = run(flight, **{'noise.adaptive': True})[0]
    gyro, accel = _imu_noise_per_axis(est.noise_settings)
    stand_in = est._imu_check.stand_in
    assert np.array_equal(stand_in.accel_std_m_s2, accel)
    assert np.array_equal(stand_in.gyro_std_rad_s, gyro)
    assert not np.allclose(accel, 0.0392266, rtol=0.05)          # measured, not configured
    assert est.motion._accel.noise == pytest.approx(2.0 * np.sum(accel ** 2) / 0.5 ** 2)
