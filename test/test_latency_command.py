"""
``tethered-ukf latency``: the live node measured beside a real-time bag.

Its figures are printed, never asserted against a speed: here only that they are measured
and consistent.
"""

import json
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.mark.parametrize('executor, outputs', [('events', []), ('single', ['--all-outputs'])])
def test_latency_reports_rate_latency_and_the_node_s_cpu(tmp_path, executor, outputs):
    done = subprocess.run([sys.executable, '-m', 'tethered_ukf', 'latency', '--duration', '6',
                           '--executor', executor, '--out', str(tmp_path), '--json', *outputs],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    # every estimate published reached the probe, one per IMU sample in data time
    assert result['estimates'] == result['published'] > 400
    assert result['rate_hz'] == pytest.approx(100.0, abs=0.5)
    assert result['executor'] == executor
    # the node spent CPU estimating, a Python thread's (and the middleware's threads')
    assert 0.0 < result['node_cpu_percent'] < 150.0
    assert result['node']['step_ms']['mean'] > 0.0
    assert result['latency_stamp_to_reception_ms']['median'] > 0.0
    # the player's own share: published at or after each stamp, before the estimate came
    late = result['player_late_ms']
    assert 0.0 <= late['median'] <= late['p99'] <= late['max']
    assert late['median'] < result['latency_stamp_to_reception_ms']['median']
    assert (tmp_path / 'estimator_node.log').is_file()
    # what the node wrote: the outputs read, each estimate's (odom alone, or all five)
    written = result['written']
    assert written['odom'] == result['published']
    others = [written[k] for k in ('pose', 'tether', 'pose_with_covariance', 'tether_std')]
    if outputs:
        assert result['outputs_read'] == 5 and others == [result['published']] * 4
    else:
        assert result['outputs_read'] == 1 and others == [0, 0, 0, 0]
