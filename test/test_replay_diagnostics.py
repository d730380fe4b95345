"""A replay's output bag carries /diagnostics, NIS and innovations; its summary judges in words."""

import json
from pathlib import Path

import numpy as np
import pytest
from tethered_ukf import bag
from tethered_ukf.cli import main as cli_main
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.evaluation import SENSORS
from tethered_ukf.replay import replay
from tethered_ukf.replay_diagnostics import (DIAGNOSTIC_ARRAY, DIAGNOSTICS, INNOVATION_TOPIC,
                                             NIS_TOPIC)

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / 'bags' / 'experiment1_seed1'


@pytest.fixture(scope='module')
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp('diag') / 'out'
    result = replay(SHIPPED, EstimatorSettings.load(overrides={'platform_motion': 'known'}),
                    out=out)
    messages = {DIAGNOSTICS: [], NIS_TOPIC: [], INNOVATION_TOPIC: []}
    types = {DIAGNOSTICS: DIAGNOSTIC_ARRAY, NIS_TOPIC: bag.JOINT_STATE,
             INNOVATION_TOPIC: bag.JOINT_STATE}
    with bag.BagReader(out) as reader:
        for topic, log_ns, _, raw in reader.raw_messages(types):
            messages[topic].append((log_ns, bag.TYPESTORE.deserialize_cdr(raw, types[topic])))
    return result, messages


def _values(status):
    return {kv.key: kv.value for kv in status.values}


def test_diagnostics_once_a_second_like_the_node(written):
    result, messages = written
    arrays = [m for _, m in messages[DIAGNOSTICS]]
    # 49.94 s of estimates: 49 whole seconds and the last, partial one
    assert len(arrays) == 50
    first, later = arrays[0].status, arrays[5].status
    assert [s.name for s in first] == [
        'estimator_node: filter', 'estimator_node: input /imu/data',
        'estimator_node: input /tether/joint_states', 'estimator_node: input /magnetic_field',
        'estimator_node: input /altimeter', 'estimator_node: input /platform/odom']
    # the node's rule: WARN 'initialising' over the first 3 s, then OK
    assert (first[0].level, first[0].message) == (1, 'initialising')
    assert (later[0].level, later[0].message) == (0, 'estimating')
    assert all(s.level == 0 and s.message == 'arriving' for s in later[1:])
    rates = [float(_values(s)['rate [Hz]']) for s in later[1:]]
    assert rates == pytest.approx([100.0, 100.0, 10.0, 10.0, 100.0], abs=1.0)
    v = _values(later[0])
    assert v['estimates'] == '100' and v['resets'] == '0'
    assert 0.0 < float(v['NIS altimeter mean (1 dof)']) < 1.0
    assert sum(int(_values(a.status[0])['estimates']) for a in arrays) == result.count


def test_nis_and_innovations_per_estimate(written):
    result, messages = written
    s = result.series
    fused_rows = np.flatnonzero(s.fused.any(axis=1))
    nis = messages[NIS_TOPIC]
    assert len(nis) == len(fused_rows) == result.count - 1
    for (log_ns, msg), row in zip(nis[::97], fused_rows[::97]):
        assert log_ns == round(s.stamp_s[row] * 1e9)
        expected = {sensor: s.nis[row, k] for k, sensor in enumerate(SENSORS)
                    if s.fused[row, k]}
        assert dict(zip(msg.name, msg.position)) == expected
        assert list(msg.effort) == [{'encoders': 2, 'altimeter': 1, 'magnetometer': 2}[n]
                                    for n in msg.name]
    # the simulator samples every sensor at an IMU instant: one update per tick, all written
    innovations = messages[INNOVATION_TOPIC]
    assert len(innovations) == len(nis)
    q1 = np.array([dict(zip(m.name, m.position))['encoders/q1'] for _, m in innovations])
    ranges = np.array([dict(zip(m.name, m.position))['altimeter/range']
                       for _, m in innovations if 'altimeter/range' in m.name])
    # the 10 Hz altimeter from 0.5 s on: the filter started at 0.49 s (its window)
    assert len(ranges) == 495
    # encoders drawn up to 0.5 deg rms, the altimeter's up to 0.1 m (bags/README.md)
    assert 0.05 < np.degrees(np.sqrt(np.mean(q1 ** 2))) < 0.5
    assert 0.005 < np.sqrt(np.mean(ranges ** 2)) < 0.1


def test_summary_says_a_too_small_noise_setting_in_words(tmp_path, capsys):
    config = tmp_path / 'small_altimeter_noise.yaml'
    config.write_text('/**:\n  ros__parameters:\n    platform_motion: known\n'
                      '    noise:\n      altimeter_rms_m: 0.005\n')
    assert cli_main(['replay', str(SHIPPED), '--config', str(config), '--no-out',
                     '--json']) == 0
    summary = json.loads(capsys.readouterr().out)
    verdict = summary['diagnostics']
    assert verdict['level'] == 'error'      # the integrity monitor's ERROR windows
    nis = summary['nis']['altimeter']['mean']
    assert 3.0 < nis < 10.0
    assert {'level': 'warn', 'text': f'altimeter NIS {nis:.3g} against 1 expected (mean of '
            f'{summary["nis"]["altimeter"]["count"]}): its noise setting is too small or the '
            'data is bad'} in verdict['lines']
    assert cli_main(['replay', str(SHIPPED), '--config', str(config), '--no-out']) == 0
    printed = capsys.readouterr().out
    assert "diagnostics (the node's /diagnostics rules over the run): ERROR" in printed
    assert '  WARN: altimeter NIS ' in printed


def test_a_clean_run_is_ok_with_notes():
    from tethered_ukf.replay_diagnostics import verdict
    summary = {'nis': {'altimeter': {'mean': 0.04, 'dof': 1, 'count': 499}},
               'health': {'ok': 0.94, 'warn': 0.06, 'error': 0.0,
                          'reasons': {'initialising': 295}},
               'rejected': {}, 'resets': 0}
    v = verdict(summary, EstimatorSettings.load().faults)
    assert v['level'] == 'ok'
    assert [x['level'] for x in v['lines']] == ['ok', 'ok']
    assert 'quieter than its noise setting' in v['lines'][0]['text']
