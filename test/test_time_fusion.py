"""
Time-correct fusion: off-grid stamps, late delivery, a lost stream, arrival order.

Every bag here is simulated with ``tethered-ukf simulate`` (8 s of experiment 1) and
replayed through the estimator; the bags of a modified delivery are copies of them made
with the project's bag tools (:mod:`tethered_ukf.bag`), the messages themselves unchanged.

Accuracy is scored after a settling time of :data:`SETTLE_S`: over the first 2 s of a
run the tether length settles from its initial error (whole-run q3 RMS 8.6 mm on this
8 s run with synchronous ideal sensors, 4.7 mm after 2 s; the 50 s run of the README
gives 4 mm over the whole run), so a whole-run bound of 5 mm cannot be met on a short run.
"""

import json
import math

import numpy as np
import pytest
from tethered_ukf import bag
from tethered_ukf.cli import main as cli_main
from tethered_ukf.config import default_config_path
from tethered_ukf.conversions import sample_from_record
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.evaluation import pair_by_stamp, rms_errors
from tethered_ukf.replay import input_topics, replay
from tethered_ukf.report import score
from tethered_ukf.scheduling import feed

DURATION_S = 8.0
SETTLE_S = 2.0
#: Whole-run RMS bounds after SETTLE_S (deg, except q3 in m).
BOUNDS = {'q1_deg': 0.02, 'q2_deg': 0.02, 'q3_m': 0.005, 'roll_deg': 0.05,
          'pitch_deg': 0.05, 'yaw_deg': 0.1}
#: Encoder phase offsets (ms) -> the simulator's phase_s. The simulator takes phases in
#: [0, 10 ms) (one encoder period): a negative phase -p is the phase 10 - p, the same
#: sampling instants relative to the IMU grid (0.1 ms before the next IMU sample is 9.9 ms
#: after the previous one). -5 ms and +5 ms are therefore the same bag: simulated once.
PHASES_MS = {-5.0: 0.005, -2.0: 0.008, -0.1: 0.0099, 0.1: 0.0001, 2.0: 0.002, 5.0: 0.005}
LAG_S = EstimatorSettings.load().fusion_lag_s
SENSORS = ('encoders', 'magnetometer', 'altimeter')


def settings(**overrides):
    return EstimatorSettings.load(None, {'platform_motion': 'known', **overrides})


def simulate(directory, name, *args):
    out = directory / name
    assert cli_main(['simulate', '--quiet', '--duration', str(DURATION_S), '--out', str(out),
                     *map(str, args)]) == 0
    return out


_REPLAYS = {}


def replayed(path):
    """Replay a bag with the default settings, once per bag."""
    if path not in _REPLAYS:
        _REPLAYS[path] = replay(path, settings())
    return _REPLAYS[path]


def settled_rms(result):
    stamps = result.series.stamp_s
    rows = np.flatnonzero(stamps - stamps[0] >= SETTLE_S)
    return rms_errors(result.series.select(rows), result.truth)


def copy_bag(source, target, change):
    """Copy a bag; ``change(topic, log_ns)`` gives the new log time, or None to drop it."""
    with bag.BagReader(source) as reader:
        topics = list(reader.topics.items())
        messages = []
        for i, (topic, log_ns, _, data) in enumerate(reader.raw_messages()):
            new = change(topic, log_ns)
            if new is not None:
                messages.append((new, i, topic, data))
    messages.sort()
    with bag.BagWriter(target, topics) as writer:
        for log_ns, _, topic, data in messages:
            writer.write(topic, log_ns, data)
    return target


def topic_of(sensor):
    return input_topics(settings())[sensor]


def stamps_and_log_times(path, sensor):
    with bag.BagReader(path) as reader:
        rows = [(r.stamp_ns, log) for _, log, r in reader.records([topic_of(sensor)])]
    return np.array(rows, dtype=np.int64).reshape(-1, 2)


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Simulate every bag of this module once."""
    d = tmp_path_factory.mktemp('bags')
    out = {'ideal': simulate(d, 'ideal', '--ideal-sensors')}
    for phase in sorted(set(PHASES_MS.values())):
        out[phase] = simulate(d, f'phase_{phase:g}', '--ideal-sensors',
                              '--set', f'timing.encoders.phase_s={phase}')
    out['noisy'] = simulate(d, 'noisy')
    for delay in (0.04, 0.08):
        out[f'delay_{delay:g}'] = simulate(
            d, f'delay_{delay:g}', '--set', f'timing.altimeter.delay_s={delay}',
            '--set', f'timing.magnetometer.delay_s={delay}')
    out['realistic'] = simulate(d, 'realistic', '--ideal-sensors', '--config',
                                default_config_path('sim_realistic_timing.yaml'))
    return out


@pytest.fixture(scope='module')
def ideal(bags):
    return replay(bags['ideal'], settings())


@pytest.fixture(scope='module')
def noisy(bags):
    return replay(bags['noisy'], settings())


def test_synchronous_ideal_sensors_meet_the_bounds_after_settling(ideal):
    rms = settled_rms(ideal)
    for key, bound in BOUNDS.items():
        assert rms[key] <= bound, (key, rms[key])
    # The settling time was needed for q3 alone while the filter started with q3
    # independent of the tilt; started with the initialisation map's covariance, its
    # whole-run RMS is inside the bound too (1.1 mm).
    assert rms_errors(ideal.series, ideal.truth)['q3_m'] <= BOUNDS['q3_m']


@pytest.mark.parametrize('phase_ms', sorted(PHASES_MS))
def test_encoders_off_the_imu_instants_are_fused_at_their_stamps(bags, ideal, phase_ms):
    phase_s = PHASES_MS[phase_ms]
    path = bags[phase_s]
    enc = stamps_and_log_times(path, 'encoders')
    imu = stamps_and_log_times(path, 'imu')
    # The bag is what it claims: every encoder stamp phase_s after an IMU stamp.
    offsets = (enc[:, 0] - imu[0, 0]) % 10_000_000
    assert np.all(offsets == round(phase_s * 1e9))
    result = replayed(path)
    assert not result.rejected
    assert result.accepted['encoders'] == len(enc)
    rms = settled_rms(result)
    reference = settled_rms(ideal)
    for key, bound in BOUNDS.items():
        assert rms[key] <= bound, (key, rms[key])
        # Off-grid encoders cost nothing measurable against the synchronous bag.
        assert rms[key] == pytest.approx(reference[key], rel=0.1, abs=2e-4), key


def test_samples_delivered_40_ms_late_are_fused_as_if_on_time(bags, noisy):
    path = bags['delay_0.04']
    for sensor in ('altimeter', 'magnetometer'):
        rows = stamps_and_log_times(path, sensor)
        assert np.all(rows[:, 1] - rows[:, 0] == 40_000_000)
        # Same stamps as the synchronous bag.
        np.testing.assert_array_equal(rows[:, 0], stamps_and_log_times(bags['noisy'],
                                                                       sensor)[:, 0])
    late = replay(path, settings())
    assert not late.rejected and not noisy.rejected
    assert late.accepted == noisy.accepted
    assert late.accepted['altimeter'] == late.accepted['magnetometer'] == 80
    assert late.count == noisy.count > 700
    np.testing.assert_array_equal(late.series.stamp_s, noisy.series.stamp_s)
    np.testing.assert_allclose(late.series.state, noisy.series.state, rtol=0, atol=1e-12)
    fused = late.series.fused_rows('altimeter')
    np.testing.assert_array_equal(fused, noisy.series.fused_rows('altimeter'))
    assert fused.sum() > 70


def test_samples_delivered_80_ms_late_are_rejected_as_late(bags, capsys):
    path = bags['delay_0.08']
    count = len(stamps_and_log_times(path, 'altimeter'))
    result = replay(path, settings())
    # Every altimeter and magnetometer sample is older than the horizon when it arrives,
    # so none is fused, and without them the filter never initialises.
    assert result.rejected == {('altimeter', 'late'): count, ('magnetometer', 'late'): count}
    assert 'altimeter' not in result.accepted and 'magnetometer' not in result.accepted
    assert result.count == 0 and result.series is None
    # The command line refuses the run and says why.
    assert cli_main(['replay', str(path), '--platform', 'known', '--json']) == 2
    err = capsys.readouterr().err
    assert 'the estimator never started' in err
    assert f"('altimeter', 'late'): {count}" in err
    assert f"('magnetometer', 'late'): {count}" in err
    assert ('altimeter and magnetometer samples were dropped as late (delivered more than '
            'timing.fusion_lag_s = 0.05 s after their stamps): raise it') in err
    # Raised past the delay, the same bag replays.
    assert cli_main(['replay', str(path), '--platform', 'known', '--no-out', '--json',
                     '--set', 'timing.fusion_lag_s=0.1']) == 0
    assert json.loads(capsys.readouterr().out)['rejected'] == {}


def test_a_sensor_late_beyond_the_lag_mid_run_is_never_fused(bags, noisy, tmp_path):
    start = stamps_and_log_times(bags['noisy'], 'imu')[0, 0]
    alt = topic_of('altimeter')
    switch = start + 3_000_000_000

    def delay(topic, log_ns):
        return log_ns + 80_000_000 if topic == alt and log_ns >= switch else log_ns

    path = copy_bag(bags['noisy'], tmp_path / 'late_altimeter', delay)
    result = replay(path, settings(), keep_estimates=True)
    late = sum(1 for s, _ in stamps_and_log_times(path, 'altimeter') if s >= switch)
    assert late == 50
    assert result.rejected == {('altimeter', 'late'): late}
    assert result.accepted['altimeter'] == noisy.accepted['altimeter'] - late
    # What `tethered-ukf replay --json` reports.
    assert score(result)['rejected'] == {'altimeter: late': late}
    after = [e for e in result.estimates if e.fusion_stamp_s >= switch * 1e-9]
    assert len(after) > 400
    assert not any('altimeter' in e.sensors or 'altimeter' in e.nis for e in after)
    assert sum('magnetometer' in e.sensors for e in after) >= 45
    # Until the switch the estimates are the synchronous bag's.
    before = np.flatnonzero(result.series.stamp_s < switch * 1e-9)
    np.testing.assert_array_equal(result.series.state[before], noisy.series.state[before])


def test_a_lost_encoder_stream_blocks_no_other_sensor(bags, noisy, tmp_path):
    start = stamps_and_log_times(bags['noisy'], 'imu')[0, 0]
    enc = topic_of('encoders')
    cut = start + 2_000_000_000

    def drop(topic, log_ns):
        return None if topic == enc and log_ns > cut else log_ns

    path = copy_bag(bags['noisy'], tmp_path / 'no_encoders', drop)
    result = replay(path, settings(), keep_estimates=True)
    assert not result.rejected and not result.counts.get('resets')
    assert len(result.estimates) == result.count == noisy.count
    assert np.all(np.isfinite(result.series.state))
    after = [e for e in result.estimates if e.fusion_stamp_s > cut * 1e-9]
    assert len(after) > 550
    assert not any('encoders' in e.sensors for e in after)
    for sensor in ('magnetometer', 'altimeter'):
        fused = [e for e in after if sensor in e.sensors]
        assert len(fused) >= 55
        assert all(sensor in e.nis and math.isfinite(e.nis[sensor]) for e in fused)
    # Without encoders the tether angles are no longer measured (only integrated from the
    # IMU, the altimeter measuring height alone): they drift, by several degrees in 6 s,
    # but the filter knows it: its standard deviations grow with the error, which stays
    # within 3 of them for q1, q2 and q3.
    assert after[-1].tether_std[0] > 5.0 * after[0].tether_std[0]
    i, j = pair_by_stamp(np.array([e.stamp_s for e in after]), result.truth.stamp_s)
    z = (np.array([after[k].tether for k in i]) - result.truth.tether[j]) / np.array(
        [after[k].tether_std for k in i])
    assert len(i) == len(after) and np.all(np.abs(z) < 3.0)


def arrivals(path):
    """Read a bag's input samples: ``(sensor, sample)`` in stamp order."""
    topics = input_topics(settings())
    by_topic = {t: s for s, t in topics.items()}
    joint_names = settings().parameters['encoder_joint_names']
    with bag.BagReader(path) as reader:
        wanted = {t: m for t, m in reader.topics.items() if t in by_topic}
        samples = [(by_topic[t], sample_from_record(by_topic[t], r, joint_names))
                   for t, _, r in reader.records(wanted)]
    return sorted(samples, key=lambda s: s[1].stamp_s)


def run(samples):
    est = Estimator(settings())
    estimates = [e for sensor, s in samples if (e := feed(est, sensor, s)) is not None]
    return est, estimates


def test_arrival_order_within_the_lag_does_not_change_the_estimates(bags):
    in_order = arrivals(bags['realistic'])
    rng = np.random.default_rng(7)
    delay = [0.0 if sensor == 'imu' else rng.uniform(0.0, 0.04) for sensor, _ in in_order]
    arrival = [s.stamp_s + d for (_, s), d in zip(in_order, delay)]
    shuffled = [in_order[i] for i in sorted(range(len(in_order)), key=arrival.__getitem__)]
    assert shuffled != in_order
    imu = [s for sensor, s in shuffled if sensor == 'imu']
    assert imu == [s for sensor, s in in_order if sensor == 'imu']
    a, est_a = run(in_order)
    b, est_b = run(shuffled)
    assert not a.rejected and not b.rejected and a.accepted == b.accepted
    assert len(est_a) == len(est_b) > 700
    np.testing.assert_array_equal(np.array([e.state for e in est_a]),
                                  np.array([e.state for e in est_b]))
    np.testing.assert_array_equal(np.array([e.covariance for e in est_a]),
                                  np.array([e.covariance for e in est_b]))


def test_realistic_sensor_timing_meets_the_ideal_bounds(bags, ideal):
    path = bags['realistic']
    rows = {s: stamps_and_log_times(path, s) for s in SENSORS}
    # The bag's timing is the shipped configuration's: off the grid and late.
    assert np.median(rows['altimeter'][:, 1] - rows['altimeter'][:, 0]) == 40_000_000
    assert np.median(rows['magnetometer'][:, 1] - rows['magnetometer'][:, 0]) == 30_000_000
    assert np.any((rows['encoders'][:, 0] - rows['encoders'][0, 0]) % 10_000_000 != 0)
    result = replay(path, settings())
    assert not result.rejected
    for sensor in SENSORS:
        assert result.accepted[sensor] == len(rows[sensor])
    rms = settled_rms(result)
    for key, bound in BOUNDS.items():
        assert rms[key] <= bound, (key, rms[key])
