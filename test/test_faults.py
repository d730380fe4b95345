"""The fault-injection suite: what each fault does to a bag, the scores, one short run."""

import json
import math

import numpy as np
import pytest
from tethered_ukf import bag
from tethered_ukf.cli import main as cli_main
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.fault_scores import (euler_sigma, max_abs_error, ok_beyond_sigma_s,
                                       recovery_time_s)
from tethered_ukf.replay import input_topics, TRUTH_TOPICS
from tethered_ukf.sim.faults import default_faults, inject, select_faults

START_S = 2.0                  # every fault starts here in the short bag
NS = 1_000_000_000
SETTINGS = EstimatorSettings.load()
TOPICS = input_topics(SETTINGS)
FAULTS = {f.name: f for f in default_faults(START_S)}


@pytest.fixture(scope='module')
def source(tmp_path_factory):
    """Simulate 8 s of experiment 1 (long enough for the 5 s stuck encoder at 2 s)."""
    out = tmp_path_factory.mktemp('bags') / 'e1'
    assert cli_main(['simulate', '--quiet', '--scenario', 'experiment1', '--seed', '3',
                     '--duration', '8', '--out', str(out)]) == 0
    return out


@pytest.fixture(scope='module')
def faulted(source, tmp_path_factory):
    """Return a maker of the faulted copy of ``source``: name -> (Injection, path)."""
    made = {}
    root = tmp_path_factory.mktemp('faulted')

    def make(name):
        if name not in made:
            path = root / name
            made[name] = (inject(source, path, FAULTS[name], TOPICS,
                                 SETTINGS.parameters['encoder_joint_names']), path)
        return made[name]
    return make


def arrays(path, sensor):
    with bag.BagReader(path) as reader:
        return reader.arrays(TOPICS[sensor])


def window(a, t0_ns, start_s, duration_s):
    """Rows of ``a`` stamped in [start, start + duration)."""
    lo = t0_ns + round(start_s * NS)
    return (a.stamp_ns >= lo) & (a.stamp_ns < lo + round(duration_s * NS))


def t0_ns(path):
    return int(arrays(path, 'imu').stamp_ns[0])


@pytest.mark.parametrize('name, sensor, field, delta, rows', [
    ('gyro_spike', 'imu', 'angular_velocity_rad_s', [10.0, 0.0, 0.0], 1),
    ('accel_spike', 'imu', 'linear_acceleration_m_s2', [50.0, 0.0, 0.0], 1),
    ('encoder_spike', 'encoders', 'position', [math.radians(10.0), 0.0], 1),
    ('mag_step', 'magnetometer', 'field_T', [0.0, 43e-6, 0.0], 30),
    ('altimeter_step', 'altimeter', 'range_m', 5.0, 10),
    ('tether_slack', 'encoders', 'position', [math.radians(8.0), math.radians(4.0)], 400),
])
def test_offsets_change_only_the_window(source, faulted, name, sensor, field, delta, rows):
    injection, path = faulted(name)
    before, after = arrays(source, sensor), arrays(path, sensor)
    inside = window(before, t0_ns(source), START_S, FAULTS[name].duration_s)
    assert np.count_nonzero(inside) == rows == injection.changed[bag.topic_name(TOPICS[sensor])]
    np.testing.assert_array_equal(after.stamp_ns, before.stamp_ns)
    np.testing.assert_array_equal(after.log_time_ns, before.log_time_ns)
    difference = after[field] - before[field]
    # Range is a float32 in sensor_msgs/Range: 5 m is exact there only to ~1e-6.
    np.testing.assert_allclose(difference[inside], np.broadcast_to(delta, difference[inside]
                                                                   .shape), atol=2e-6)
    assert np.all(difference[~inside] == 0.0)
    if sensor == 'imu':      # the other IMU field is untouched
        other = ({'angular_velocity_rad_s', 'linear_acceleration_m_s2'} - {field}).pop()
        np.testing.assert_array_equal(after[other], before[other])


def test_outliers_are_every_third_sample_of_the_window(source, faulted):
    _, path = faulted('altimeter_outliers')
    before, after = arrays(source, 'altimeter'), arrays(path, 'altimeter')
    rows = np.flatnonzero(window(before, t0_ns(source), START_S, 1.0))
    assert len(rows) == 10
    changed = np.flatnonzero(after['range_m'] != before['range_m'])
    np.testing.assert_array_equal(changed, rows[[0, 3, 6, 9]])
    np.testing.assert_allclose(after['range_m'][changed] - before['range_m'][changed], -4.0,
                               atol=2e-6)


@pytest.mark.parametrize('name, sensor, removed', [
    ('encoder_dropout', 'encoders', 200), ('mag_dropout', 'magnetometer', 20),
    ('altimeter_dropout', 'altimeter', 20), ('imu_gap', 'imu', 200)])
def test_dropouts_remove_exactly_the_window(source, faulted, name, sensor, removed):
    injection, path = faulted(name)
    before, after = arrays(source, sensor), arrays(path, sensor)
    inside = window(before, t0_ns(source), START_S, 2.0)
    assert np.count_nonzero(inside) == removed
    assert injection.dropped[bag.topic_name(TOPICS[sensor])] == removed
    np.testing.assert_array_equal(after.stamp_ns, before.stamp_ns[~inside])
    # The other inputs are all there.
    for other in {'imu', 'encoders', 'magnetometer', 'altimeter'} - {sensor}:
        assert len(arrays(path, other)) == len(arrays(source, other))


def test_nan_burst_is_50_consecutive_imu_samples(source, faulted):
    _, path = faulted('imu_nan_burst')
    before, after = arrays(source, 'imu'), arrays(path, 'imu')
    nan = np.isnan(after['angular_velocity_rad_s']).all(axis=1)
    np.testing.assert_array_equal(nan, np.isnan(after['linear_acceleration_m_s2']).all(axis=1))
    rows = np.flatnonzero(nan)
    assert len(rows) == 50 and np.all(np.diff(rows) == 1)
    assert before.stamp_ns[rows[0]] - before.stamp_ns[0] == round(START_S * NS)
    np.testing.assert_array_equal(after['angular_velocity_rad_s'][~nan],
                                  before['angular_velocity_rad_s'][~nan])


@pytest.mark.parametrize('sensor', ['imu', 'encoders', 'magnetometer', 'altimeter'])
def test_stamp_glitch_moves_one_stamp_by_1000_s(source, faulted, sensor):
    name = {'magnetometer': 'mag'}.get(sensor, sensor)
    _, path = faulted(f'stamp_glitch_{name}')
    before, after = arrays(source, sensor), arrays(path, sensor)
    moved = np.flatnonzero(after.stamp_ns != before.stamp_ns)
    assert len(moved) == 1
    assert after.stamp_ns[moved[0]] - before.stamp_ns[moved[0]] == 1000 * NS
    assert before.stamp_ns[moved[0]] - t0_ns(source) == round(START_S * NS)
    np.testing.assert_array_equal(after.log_time_ns, before.log_time_ns)
    for field in after.fields:       # the data itself is right
        np.testing.assert_array_equal(after[field], before[field])


def test_time_jump_moves_every_input_stamp_after_the_start(source, faulted):
    injection, path = faulted('time_jump_back')
    start = t0_ns(source) + round(START_S * NS)
    for sensor in ('imu', 'encoders', 'magnetometer', 'altimeter', 'platform'):
        before, after = arrays(source, sensor), arrays(path, sensor)
        later = before.stamp_ns >= start
        assert np.count_nonzero(later) > 0
        assert injection.changed[bag.topic_name(TOPICS[sensor])] == np.count_nonzero(later)
        np.testing.assert_array_equal(after.stamp_ns - before.stamp_ns,
                                      np.where(later, -10 * NS, 0))
        np.testing.assert_array_equal(after.log_time_ns, before.log_time_ns)
    # The truth stays on the real clock: the run is scored against what happened.
    with bag.BagReader(source) as a, bag.BagReader(path) as b:
        for topic in TRUTH_TOPICS.values():
            assert list(a.raw_messages([topic])) == list(b.raw_messages([topic]))
        assert b.custom_data['tethered_ukf.fault'] == 'time_jump_back'
    stamps = np.array([1.0, 1.01, 1.02, -8.97, -8.96])
    np.testing.assert_allclose(FAULTS['time_jump_back'].true_stamps(stamps),
                               [1.0, 1.01, 1.02, 1.03, 1.04])
    np.testing.assert_array_equal(FAULTS['gyro_spike'].true_stamps(stamps), stamps)


def test_stuck_encoder_repeats_the_last_value(source, faulted):
    injection, path = faulted('encoder_stuck')
    before, after = arrays(source, 'encoders'), arrays(path, 'encoders')
    rows = np.flatnonzero(window(before, t0_ns(source), START_S, 5.0))
    assert len(rows) == 500 == injection.changed['/tether/joint_states']
    np.testing.assert_array_equal(after['position'][rows],
                                  np.tile(before['position'][rows[0] - 1], (500, 1)))
    assert np.ptp(before['position'][rows], axis=0).min() > 0.0   # the real ones move
    keep = np.ones(len(before), dtype=bool)
    keep[rows] = False
    np.testing.assert_array_equal(after['position'][keep], before['position'][keep])


def test_fault_table_and_selection():
    table = default_faults()
    assert len({f.name for f in table}) == len(table) == 18
    stuck = next(f for f in table if f.name == 'encoder_stuck')
    # Experiment 1's third platform move is 25-27 s: the stuck encoder spans it.
    assert stuck.start_s <= 25.0 and stuck.end_s >= 27.0
    picked = select_faults(['imu_gap', 'gyro_spike'])
    assert [f.name for f in picked] == ['gyro_spike', 'imu_gap']
    with pytest.raises(ValueError, match="unknown fault 'gyro'; the faults are: gyro_spike"):
        select_faults(['gyro'])


def test_recovery_time_on_hand_computed_series():
    t = np.arange(101) * 0.1                     # 0..10 s at 10 Hz: a window is 10 samples
    clean = np.ones(101)
    fault = np.where(t < 3.0 - 1e-9, 5.0, 1.5)   # 1.5 < 2 x 1 once the 5s are out of it
    # A window holding one 5 (25) and nine 1.5 (20.25) has 45.25 > 4 x 10: not yet.
    assert recovery_time_s(t, fault, clean, end_s=2.0) == pytest.approx(1.0)
    assert recovery_time_s(t, fault, clean, end_s=2.0, factor=1.4) is None    # 1.5 > 1.4
    # The RMS, not each sample: one 4 among nine 1s (16 + 9 = 25 <= 40) is within 2x.
    spike = np.ones(101)
    spike[35] = 4.0
    assert recovery_time_s(t, spike, clean, end_s=3.0) == pytest.approx(0.0)
    # No estimate (NaN) fails every window that holds it: [3.0, 4.0) is missing.
    gap = np.where((t > 3.0 - 1e-9) & (t < 4.0 - 1e-9), np.nan, 1.0)
    assert recovery_time_s(t, gap, clean, end_s=2.5) == pytest.approx(1.5)
    # Two variables: the later one decides (q1 from 3 s, q2 from 4 s: one 7 among nine
    # 1s is 49 + 9 = 58 > 40, while one 5 would have been 34, within).
    two = np.column_stack((fault, np.where(t < 4.0 - 1e-9, 7.0, 1.0)))
    assert recovery_time_s(t, two, np.ones((101, 2)), end_s=2.0) == pytest.approx(2.0)
    # The last whole window starts at 9.0 s; from 9.5 s none is whole.
    assert recovery_time_s(t, clean, clean, end_s=9.0) == pytest.approx(0.0)
    assert recovery_time_s(t, clean, clean, end_s=9.5) is None


def test_ok_beyond_3_sigma_on_hand_computed_series():
    t = 100.0 + np.arange(1000) * 0.01
    error = np.zeros((1000, 3))
    sigma = np.ones((1000, 3))
    health = np.array(['ok'] * 1000, dtype=object)
    initialising = np.zeros(1000, dtype=bool)
    error[:100, 0] = 9.0                         # initialising: not counted
    initialising[:100] = True
    error[200:250, 0] = 3.5                      # 0.5 s beyond 3 sigma ...
    health[220:230] = 'warn'                     # ... 0.1 s of it reported
    error[500:510, 2] = -3.01                    # 0.1 s on the third variable
    error[700:800, 1] = 2.99                     # within 3 sigma
    assert ok_beyond_sigma_s(t, error, sigma, health, initialising) == pytest.approx(0.5)
    assert ok_beyond_sigma_s(t, error, sigma, health, initialising,
                             since_s=104.0) == pytest.approx(0.1)
    assert ok_beyond_sigma_s(t, error, sigma, health, initialising,
                             n_sigma=2.0) == pytest.approx(1.5)
    np.testing.assert_allclose(max_abs_error(t, error, 102.0, 108.0), [3.5, 2.99, 3.01])
    assert max_abs_error(t, error, 120.0, 121.0) is None


def test_euler_sigma_of_a_small_rotation():
    # A rotation dtheta about x moves the identity quaternion by [0, dtheta / 2, 0, 0].
    s = math.radians(0.5)
    cov = np.diag([0.0, s * s / 4, 0.0, 0.0])[None]
    np.testing.assert_allclose(euler_sigma(np.array([[1.0, 0, 0, 0]]), cov),
                               [[s, 0.0, 0.0]], atol=1e-9)
    # Yawed by 90 deg, a rotation about the fixed ENU z axis is still all yaw, and a
    # perturbation along q itself (its norm) is no rotation at all.
    q = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    dq = 0.5 * s * np.array([-q[3], 0.0, 0.0, q[0]])     # [0, 0, 0, s] (x) q / 2
    cov = (np.outer(dq, dq) + 0.01 * np.outer(q, q))[None]
    np.testing.assert_allclose(euler_sigma(q[None], cov), [[0.0, 0.0, s]], atol=1e-8)


def test_evaluate_faults_json_end_to_end(capsys):
    assert cli_main(['evaluate', '--faults', '--json', '--duration', '9', '--fault-start',
                     '4', '--fault', 'gyro_spike', '--fault', 'encoder_dropout',
                     '--jobs', '2']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['seeds'] == [1] and out['duration_s'] == 9.0
    (clean,) = out['clean']
    assert clean['estimates'] == 900 - round(SETTINGS.fusion_lag_s * 100) \
        - (SETTINGS.start_window_samples - 1)
    assert 0.0 < clean['rms']['q1'] < 1.0 and 0.0 < clean['rms']['q3'] < 0.2
    faults = {f['name']: f for f in out['faults']}
    assert list(faults) == ['gyro_spike', 'encoder_dropout']
    spike, dropout = faults['gyro_spike'], faults['encoder_dropout']
    assert spike['start_s'] == 4.0 and spike['duration_s'] == 0.01
    (s,), (d,) = spike['per_seed'], dropout['per_seed']
    assert s['injection']['changed'] == {'/imu/data': 1}
    assert d['injection']['dropped'] == {'/tether/joint_states': 200}
    # Without encoders for 2 s there is nothing to reject, and nothing is fused: the
    # published estimates keep coming, one per IMU sample.
    assert d['rejected_total'] == 0 and d['estimates'] == clean['estimates']
    for f, r in ((spike, s), (dropout, d)):
        end = f['start_s'] + f['duration_s']
        assert set(r['max_error']) == {'q1', 'q2', 'q3', 'roll', 'pitch', 'yaw'}
        assert all(v >= 0.0 for v in r['max_error'].values())
        # The last whole 1 s window after the end starts 1 s before the last estimate.
        assert r['recovery_s'] is None or 0.0 <= r['recovery_s'] <= 9.0 - end - 1.0 + 0.011
        assert (r['recovery_nominal_s'] is None
                or 0.0 <= r['recovery_nominal_s'] <= 9.0 - end - 1.0 + 0.011)
        assert r['reported'] == bool(r['reported_by'])
        met = r['meets_targets']
        assert met['all'] == (met['recovery'] and met['reported'] and met['ok_beyond_3sigma'])
        assert met['recovery'] == (r['recovery_s'] is not None and r['recovery_s'] <= 5.0)
        assert 0.0 <= r['ok_beyond_3sigma_s'] <= 9.0 - 4.0
    # The worst over one seed is that seed's.
    assert spike['worst']['recovery_s'] == s['recovery_s']
    assert spike['worst']['recovery_nominal_s'] == s['recovery_nominal_s']


def test_evaluate_faults_bound_gives_the_restarts_own_recovery(capsys):
    # An IMU outage resets the filter; --bound adds how soon the bound of a restart at its
    # end is back within 2x of the bound without it; the other faults get nothing.
    assert cli_main(['evaluate', '--faults', '--bound', '--json', '--duration', '10',
                     '--fault-start', '3', '--fault', 'imu_gap', '--fault', 'gyro_spike',
                     '--jobs', '2']) == 0
    faults = {f['name']: f for f in json.loads(capsys.readouterr().out)['faults']}
    (gap,), (spike,) = faults['imu_gap']['per_seed'], faults['gyro_spike']['per_seed']
    assert gap['bound_recovery_s'] is not None and 0.0 < gap['bound_recovery_s'] < 5.0
    assert 'bound_recovery_s' not in spike
    assert cli_main(['evaluate', '--faults', '--bound', '--tuning-costs']) == 2


def test_evaluate_faults_refuses_bad_requests(capsys):
    assert cli_main(['evaluate', '--faults', '--fault', 'gyro']) == 2
    assert "unknown fault 'gyro'" in capsys.readouterr().err
    assert cli_main(['evaluate', '--faults', '--duration', '5', '--fault-start', '4',
                     '--fault', 'imu_gap']) == 2
    assert 'fault imu_gap ends at 6 s, too late in a 5 s run' in capsys.readouterr().err
    assert cli_main(['evaluate', '--fault', 'imu_gap']) == 2
    assert '--fault and --fault-start need --faults' in capsys.readouterr().err
