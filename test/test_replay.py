"""
Offline replay on simulator bags: accuracy, consistency, determinism and clear refusals.

The shipped bags (bags/README.md) are replayed as they are; the consistency check makes
its own shortened experiment 1 with the sensor noise at exactly the filter's Table I
values (``noise.random_std=false``), since the paper's "random up to sigma" draw makes any
filter tuned at sigma conservative.
"""

import dataclasses
import json
from pathlib import Path
import re
import subprocess
import sys

import numpy as np
import pytest
from tethered_ukf import bag
from tethered_ukf.cli import main as cli_main
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.evaluation import (EstimateSeries, nees, nees_band, nis_by_sensor,
                                     rms_errors, RMS_KEYS, series_from_outputs)
from tethered_ukf.replay import replay
from tethered_ukf.report import score

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / 'bags' / 'experiment1_seed1'
SHIPPED_IDEAL = ROOT / 'bags' / 'experiment1_seed1_ideal'

#: RMS of `tethered-ukf replay bags/experiment1_seed1 --platform MODE` (README, bags/README).
#: Since the start averages its accelerometer window and tests it for rest
#: (tethered_ukf/initialisation.py, tethered_ukf/stillness.py) and runs through that window
#: (tethered_ukf/start_window.py).
DOCUMENTED = {
    'known': {'q1_deg': 0.0274014, 'q2_deg': 0.0436059, 'q3_m': 0.0134525,
              'roll_deg': 0.160043, 'pitch_deg': 0.109813, 'yaw_deg': 0.384981},
    'unknown': {'q1_deg': 0.0843574, 'q2_deg': 0.136435, 'q3_m': 0.0360429,
                'roll_deg': 0.263129, 'pitch_deg': 0.316656, 'yaw_deg': 0.306475},
}
#: Estimates missing at the start: the filter starts at the last of its start window's
#: samples, and the horizon runs the default fusion lag behind the IMU.
MISSING = round(EstimatorSettings.load().fusion_lag_s * 100) \
    + EstimatorSettings.load().start_window_samples - 1


def settings(mode, **overrides):
    return EstimatorSettings.load(overrides={'platform_motion': mode, **overrides})


@pytest.fixture(scope='module')
def shipped():
    return {mode: replay(SHIPPED, settings(mode), keep_estimates=True)
            for mode in ('known', 'unknown')}


@pytest.mark.parametrize('mode', ['known', 'unknown'])
def test_shipped_bag_gives_the_documented_table(shipped, mode):
    result = shipped[mode]
    assert result.count == 5000 - MISSING and result.counts.get('resets', 0) == 0
    rms = rms_errors(result.series, result.truth)
    for key in RMS_KEYS:
        assert rms[key] == pytest.approx(DOCUMENTED[mode][key], rel=1e-3), key


def test_known_mode_beats_the_unknown_and_uses_the_platform(shipped):
    known, unknown = shipped['known'], shipped['unknown']
    assert all(e.platform_known for e in known.estimates[1:])
    assert not any(e.platform_known for e in unknown.estimates)
    a = rms_errors(known.series, known.truth)
    b = rms_errors(unknown.series, unknown.truth)
    assert a['q2_deg'] < b['q2_deg'] and a['pitch_deg'] < b['pitch_deg']


def test_ideal_sensors_converge_to_the_truth():
    """After the last platform move (t > 35 s) the ideal-sensor estimate sits on the truth."""
    result = replay(SHIPPED_IDEAL, settings('known'))
    s, truth = result.series, result.truth
    late = s.stamp_s - s.stamp_s[0] > 35.0
    tail = s.select(np.flatnonzero(late))
    rms = rms_errors(tail, truth)
    assert rms['q1_deg'] < 0.005 and rms['q2_deg'] < 0.005
    assert rms['q3_m'] < 0.002
    # Heading rests on the magnetometer, whose bias (zero here, but the filter cannot know)
    # trades against yaw until the vehicle turns: the slowest to settle.
    assert rms['roll_deg'] < 0.01 and rms['pitch_deg'] < 0.01 and rms['yaw_deg'] < 0.08


def test_filter_is_consistent_when_the_noise_matches_its_model(short_scenario, tmp_path):
    """30 s of experiment 1 with every sensor noise at exactly its Table I sigma."""
    out = tmp_path / 'bag'
    assert cli_main(['simulate', '--scenario', str(short_scenario('experiment1', 30.0)),
                     '--seed', '3', '--out', str(out), '--set', 'noise.random_std=false',
                     '--quiet']) == 0
    result = replay(out, settings('known'))
    _, values = nees(result.series, result.truth)
    lo, hi = nees_band(1)
    # The time average of one run's NEES: a consistent filter gives about 18 (dof).
    assert lo < values.mean() < hi
    assert 12.0 < values.mean() < 26.0, values.mean()
    nis = nis_by_sensor(result.series)
    for sensor, stats in nis.items():
        assert 0.8 * stats['dof'] < stats['mean'] < 1.2 * stats['dof'], (sensor, stats)


@pytest.fixture(scope='module')
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp('written') / 'estimates'
    return out, replay(SHIPPED, settings('known'), out=out)


def test_replay_is_deterministic(shipped, written):
    """Two replays of one bag (one also writing its estimates) agree bit for bit."""
    a, (_, b) = shipped['known'], written
    assert b.estimates is None and b.series.covariance is None
    for name in ('stamp_s', 'state', 'variance', 'nis', 'fused', 'nees_values'):
        np.testing.assert_array_equal(getattr(a.series, name), getattr(b.series, name))


def test_a_replay_without_sigmas_scores_the_same(shipped, tmp_path):
    """``keep_sigmas=False`` (the command without --plots) drops only the sigmas."""
    a = shipped['known']
    b = replay(SHIPPED, settings('known'), keep_sigmas=False)
    assert b.series.variance is None and b.series.euler_std_rad is None
    assert a.series.variance.shape == (a.count, 19)
    for name in ('stamp_s', 'state', 'euler_rad', 'nis', 'fused', 'nees_values', 'health'):
        np.testing.assert_array_equal(getattr(a.series, name), getattr(b.series, name))
    wall = ('wall_s', 'speed', 'step_time_ms')
    assert ({k: v for k, v in score(a).items() if k not in wall}
            == {k: v for k, v in score(b).items() if k not in wall})
    # a selection of rows keeps the sigmas absent
    assert b.series.select(np.arange(10)).variance is None
    from tethered_ukf.plots import replay_figures
    with pytest.raises(ValueError, match='keep_sigmas=True'):
        replay_figures(b, tmp_path / 'figures')
    assert not (tmp_path / 'figures').exists()


@pytest.mark.parametrize('mode', ['known', 'unknown'])
def test_streamed_scores_are_those_of_the_full_covariances(shipped, mode):
    """The replay's NEES, taken estimate by estimate, is the whole-run one of its Estimates."""
    result = shipped[mode]
    full = EstimateSeries.from_estimates(result.estimates)
    assert full.covariance.shape == (5000 - MISSING, 19, 19)
    assert result.series.covariance is None
    stamps, streamed = nees(result.series, result.truth)
    full_stamps, values = nees(full, result.truth)
    np.testing.assert_array_equal(stamps, full_stamps)
    assert len(values) == result.count and 1.0 < values.mean() < 30.0
    np.testing.assert_allclose(streamed, values, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(result.series.variance,
                                  np.diagonal(full.covariance, axis1=1, axis2=2))
    # The Euler sigmas (block by block while streaming) are those of the full covariances.
    np.testing.assert_allclose(result.series.euler_std_rad, full.euler_std_rad, rtol=1e-12)
    streamed_score = score(result)
    full_score = score(dataclasses.replace(result, series=full))
    for key in ('rms', 'estimates', 'step_time_ms', 'data_s'):
        assert streamed_score[key] == pytest.approx(full_score[key], rel=1e-12), key
    nees_mean = full_score['nees']['mean']
    assert streamed_score['nees']['mean'] == pytest.approx(nees_mean, rel=1e-12)
    assert streamed_score['nis'].keys() == full_score['nis'].keys() == {
        'encoders', 'altimeter', 'magnetometer'}
    for sensor, stats in full_score['nis'].items():
        assert streamed_score['nis'][sensor] == pytest.approx(stats, rel=1e-12), sensor


def test_a_series_without_covariances_refuses_another_truths_nees(shipped):
    known, unknown = shipped['known'], shipped['unknown']
    with pytest.raises(ValueError, match='hold no covariances'):
        nees(known.series, unknown.truth)
    recorded = series_from_outputs(known.series.stamp_s, known.series.state[:, :3],
                                   known.series.state[:, 6:10])
    with pytest.raises(ValueError, match='hold no covariances'):
        nees(recorded, known.truth)


def test_output_bag_holds_the_estimates(shipped, written):
    out, result = written
    with bag.BagReader(out) as reader:
        outputs = {'/tethered_ukf/odom': bag.ODOMETRY,
                   '/tethered_ukf/pose': bag.POSE_STAMPED,
                   '/tethered_ukf/tether': bag.JOINT_STATE,
                   '/tethered_ukf/pose_with_covariance': bag.POSE_WITH_COVARIANCE_STAMPED,
                   '/tethered_ukf/tether_std': bag.VECTOR3_STAMPED}
        # and what the node would say (test_replay_diagnostics checks those), and TF
        # (test_tf.py)
        assert reader.topics == {**outputs,
                                 '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
                                 '/tethered_ukf/nis': bag.JOINT_STATE,
                                 '/tethered_ukf/innovation': bag.JOINT_STATE,
                                 '/tf': 'tf2_msgs/msg/TFMessage',
                                 '/tf_static': 'tf2_msgs/msg/TFMessage'}
        for topic in outputs:
            assert reader.message_count(topic) == 5000 - MISSING
        tether = reader.read('/tethered_ukf/tether')
        odom = reader.read('/tethered_ukf/odom')
    assert result.count == 5000 - MISSING
    # The written run is the shipped fixture's, bit for bit (test_replay_is_deterministic).
    e = shipped['known'].estimates[1234]
    assert tether[1234].stamp_ns == round(e.stamp_s * 1e9)
    np.testing.assert_allclose(tether[1234].position, e.tether)
    np.testing.assert_allclose(tether[1234].effort, e.tether_std)
    assert odom[1234].frame_id == 'tether_anchor' and odom[1234].child_frame_id == 'base_link'
    np.testing.assert_allclose(odom[1234].position_m, e.position_enu_m)
    np.testing.assert_allclose(odom[1234].pose_covariance, e.pose_covariance)


def run_cli(*args):
    return subprocess.run([sys.executable, '-m', 'tethered_ukf', *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def test_cli_json_summary():
    done = run_cli('replay', SHIPPED, '--platform', 'unknown', '--json', '--no-out')
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary['estimates'] == 5000 - MISSING
    assert summary['platform_motion'] == 'unknown'
    assert summary['rms']['q3_m'] == pytest.approx(DOCUMENTED['unknown']['q3_m'], rel=1e-3)
    assert summary['output'] is None
    assert summary['speed'] > 1.0
    # The integrity monitor: WARN over the first initialising_s (3 s) only, never ERROR.
    health = summary['health']
    assert health['warn'] == pytest.approx(295 / (5000 - MISSING), abs=1e-4)
    assert health['error'] == 0.0 and health['reasons'] == {'initialising': 295}


def test_cli_set_overrides_an_estimator_parameter():
    # A 0.2 s horizon: 20 IMU samples stay in it at the end of the bag, not 5.
    done = run_cli('replay', SHIPPED, '--set', 'timing.fusion_lag_s=0.2', '--json', '--no-out')
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)['estimates'] == 5000 - 20 - (MISSING - 5)
    done = run_cli('replay', SHIPPED, '--set', 'timing.fusion_lag=0.2', '--no-out')
    assert done.returncode == 2
    assert ("--set/--platform: unknown parameter 'timing.fusion_lag' (did you mean "
            "'timing.fusion_lag_s'?)") in done.stderr


def write_bag(path, topics):
    """Write a bag with one IMU message on each topic: enough to exercise the checks."""
    with bag.BagWriter(path, [(t, bag.IMU) for t in topics]) as writer:
        for topic in topics:
            writer.write(topic, 1, bag.imu_message(1, 'imu_link', [0, 0, 0], [0, 0, 9.8]))


@pytest.mark.parametrize('topics, message', [
    (['/imu/data'], r"has no topic '/tether/joint_states'; it has: /imu/data"),
    (['/imu/data', '/tether/joint_states'],
     r"topic '/tether/joint_states' in bag .* has type sensor_msgs/msg/Imu, expected "
     r'sensor_msgs/msg/JointState'),
    (None, 'is not a rosbag2 directory'),
])
def test_bad_bags_fail_with_a_clear_message_and_no_traceback(tmp_path, topics, message):
    path = tmp_path / 'bag'
    if topics is None:
        path.mkdir()
    else:
        write_bag(path, topics)
    done = run_cli('replay', path, '--no-out')
    assert done.returncode == 2
    assert 'Traceback' not in done.stderr
    assert re.search(message, done.stderr), done.stderr


def test_sqlite3_bags_replay_too(short_scenario, tmp_path):
    out = tmp_path / 'bag'
    assert cli_main(['simulate', '--scenario', str(short_scenario('hover', 5.0)), '--seed',
                     '2', '--out', str(out), '--storage', 'sqlite3', '--quiet']) == 0
    assert any(p.suffix == '.db3' for p in out.iterdir())
    result = replay(out, settings('known'))
    assert result.count == 500 - MISSING
    rms = rms_errors(result.series, result.truth)
    assert rms['q1_deg'] < 0.2 and rms['q3_m'] < 0.1


def test_copied_inputs_replay_again_without_truth(tmp_path):
    """An output bag with --copy-inputs holds no truth, and replays to the same estimates."""
    first_out = tmp_path / 'first'
    first = replay(SHIPPED_IDEAL, settings('known'), out=first_out, copy_inputs=True)
    with bag.BagReader(first_out) as reader:
        assert '/imu/data' in reader.topics and '/sim/truth/odom' not in reader.topics
        assert reader.message_count('/imu/data') == 5000
    second = replay(first_out, settings('known'))
    assert second.truth is None
    np.testing.assert_array_equal(first.series.state, second.series.state)
