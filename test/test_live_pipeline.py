"""
The live pipeline as separate processes over Fast DDS, and the offline replay beside it.

sim_node or bag_player feed estimator_node, and the recorder records its estimates.

Live versus offline. With ``/clock`` the node feeds its inputs in the replay's order, so
the estimates are those of the replay as long as every message of an instant reaches the
node before the next instant's ``/clock`` does. On a loaded machine a 10 Hz sample
(magnetometer, altimeter) or a platform sample sometimes arrives after that and is used
one step (10 ms) later than offline: at that one step the estimates differ by about one
10 Hz correction, and from the next on by float noise and its echo. Measured on this
2-core machine (experiment 1, 50 s, sim_node at 3x beside the recorder and another
engineer's tests): 2 of 5000 estimates beyond 0.01 deg in attitude or 2 mm in q3; at
those, 0.032 deg (a late magnetometer) and, in another run, 7 mm (a late altimeter); at
all the others at most 0.0051 deg in attitude, 0.0032 deg in q1 and q2 and 1.8 mm in q3;
median 0.0004 deg and 0.04 mm. With bag_player at 3x on a quiet machine, 2000 of 2000
estimates were bit-identical. The tolerances below allow a few times those figures.
"""

import os
import subprocess
import sys
import time

from node_processes import stop, TopicCounter, wait
import numpy as np
import pytest

from tethered_ukf import bag
from tethered_ukf.commands.demo import compare, recorded_diagnostics, recorded_estimates
from tethered_ukf.config import default_config_path
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.evaluation import rms_errors
from tethered_ukf.replay import read_truth, replay

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SHIPPED = default_config_path('x').parent.parent / 'bags' / 'experiment1_seed1'
OUTPUTS = ['/tethered_ukf/odom', '/tethered_ukf/pose', '/tethered_ukf/tether',
           '/diagnostics:diagnostic_msgs/msg/DiagnosticArray']
INPUTS = ['imu/data', 'tether/joint_states', 'magnetic_field', 'altimeter', 'platform/odom']
#: Live versus offline (see the module docstring): the largest difference at any stamp,
#: which allows one 10 Hz correction used a step late, ...
TOLERANCE = {'q1_deg': 0.01, 'q2_deg': 0.01, 'q3_m': 0.05, 'attitude_deg': 0.2}
#: ... and the one at all but 1 % of the stamps.
CLOSE = {'q3_m': 0.002, 'attitude_deg': 0.01}
#: The start's window, less one (the filter starts at its last sample).
WINDOW = EstimatorSettings.load().start_window_samples - 1


def estimator(start, *extra, env=None):
    return start('estimator_node', '--ros-args', '--params-file',
                 str(default_config_path('estimator.yaml')), '-p', 'use_sim_time:=true',
                 *extra, env=env)


def test_sim_node_estimator_node_and_recorder_track_the_truth_at_100_hz(tmp_path, processes):
    scenario = tmp_path / 'short.yaml'
    scenario.write_text(default_config_path('experiment1.yaml').read_text()
                        .replace('duration_s: 50.0', 'duration_s: 10.0')
                        .replace('step_times_s: [5.0, 15.0, 25.0]', 'step_times_s: [2, 4, 6]')
                        .replace('times_s: [5.0, 15.0]', 'times_s: [2.0, 5.0]'))
    # BLAS may offer threads here: the node must still hold itself to one.
    env = {k: v for k, v in os.environ.items() if not k.endswith('_NUM_THREADS')}
    env['OPENBLAS_NUM_THREADS'] = '2'
    node = estimator(processes, env=env)
    recorder = processes('recorder', '--out', str(tmp_path / 'live'), '--topics', *OUTPUTS,
                         '/sim/truth/odom', '/sim/truth/tether', '/sim/truth/biases',
                         '/imu/data', '--discovery-timeout', '60', '--ros-args', '-p',
                         'use_sim_time:=true')
    # In real time: with a busy process per core beside it the node has the CPU for 1x
    # (README "Speed"), not always for 2x, and a backlog beyond its queues loses samples.
    with TopicCounter('/tethered_ukf/tether', bag.JOINT_STATE) as published:
        sim = processes('sim_node', '--ros-args', '-p', f'scenario:={scenario}',
                        '-p', 'real_time_factor:=1.0', '-p', 'wait_for_subscribers:=2')
        sim_err = wait(sim, 120.0)
        assert 'done: 10 s simulated' in sim_err
        # a node that fell behind catches up: wait for its last estimate, not for a time
        published.wait_for(995 - WINDOW, 60.0)
    time.sleep(0.5)
    started = time.monotonic()
    node_err = stop(node)
    stop(recorder)
    assert time.monotonic() - started < 10.0
    assert 'Traceback' not in node_err, node_err
    # one estimate per IMU sample once the filter started at its 50th IMU sample, at the
    # horizon, a fusion lag (5 samples) behind
    assert f'published {995 - WINDOW} estimates at 100.0 Hz' in node_err, node_err
    with bag.BagReader(tmp_path / 'live') as reader:
        live = recorded_estimates(reader)
        truth = read_truth(reader)
        imu = reader.arrays('/imu/data', bag.IMU)
        diagnostics = recorded_diagnostics(reader)
    # One estimate per IMU sample from the 55th on (the start's window, and the horizon a
    # lag behind), stamped with it, 10 ms apart.
    assert len(live.stamp_s) == len(imu) - 5 - WINDOW == 995 - WINDOW
    assert np.array_equal(np.round(live.stamp_s * 1e9).astype(np.int64),
                          imu.stamp_ns[5 + WINDOW:])
    assert set(np.diff(imu.stamp_ns)) == {10 ** 7}
    rms = rms_errors(live, truth)
    # The paper's Table II (platform motion known), on a shorter and harder run.
    assert rms['q1_deg'] < 0.1 and rms['q2_deg'] < 0.1 and rms['q3_m'] < 0.05, rms
    assert rms['roll_deg'] < 0.5 and rms['pitch_deg'] < 0.5 and rms['yaw_deg'] < 1.0, rms
    busy = [d for d in diagnostics if d['output rate [Hz]'] != '0.0']
    assert busy and all(d['BLAS threads'] == '1' for d in busy)
    assert all(abs(float(d['output rate [Hz]']) - 100.0) < 1.0 for d in busy[:-1])
    # OK throughout, but WARN 'initialising' over the first 3 s of estimates; on a loaded
    # machine the inputs may also come late for a moment, and the node says so
    # (stale inputs, stamps ahead of its clock, its /clock read late): allowed, but only
    # that (the estimates themselves are checked exactly above).

    def expected(d):
        if d['level'] == 0 or (d['level'] == 1 and d['message'] == 'initialising'):
            return True
        reasons = [r.strip() for r in d['message'].split(';')]
        return all('stale' in r or 'from the node clock' in r or r == 'initialising'
                   for r in reasons)
    assert all(expected(d) for d in busy[:-1]), [d['message'] for d in busy]
    assert busy[0]['message'] == 'initialising'


@pytest.fixture(scope='module')
def realistic_timing(tmp_path_factory):
    """16 s of experiment 1 with config/sim_realistic_timing.yaml: own stamps, late."""
    path = tmp_path_factory.mktemp('realistic') / 'bag'
    done = subprocess.run([sys.executable, '-m', 'tethered_ukf', 'simulate', '--scenario',
                           'experiment1', '--seed', '4', '--duration', '16', '--config',
                           str(default_config_path('sim_realistic_timing.yaml')), '--out',
                           str(path), '--quiet'], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return path


@pytest.mark.parametrize('which', ['shipped', 'realistic timing'])
def test_bag_player_into_estimator_node_equals_the_offline_replay(
        tmp_path, processes, which, request):
    # The realistic-timing bag logs each sample at its delivery (magnetometer 30 ms,
    # altimeter 40 ms after its stamp): the player publishes it that late.
    source = SHIPPED if which == 'shipped' else request.getfixturevalue('realistic_timing')
    seconds = 15.0
    # A lag of 0.2 s: a loaded machine may deliver a message tens of ms late, and within
    # the lag lateness changes nothing.
    lag = 0.2
    expected = int(seconds * 100) - round(lag * 100) - WINDOW
    # before the player starts, so as not to take the node's CPU while it plays
    offline = replay(source, EstimatorSettings.load(overrides={'timing.fusion_lag_s': lag}))
    node = estimator(processes, '-p', f'timing.fusion_lag_s:={lag}')
    recorder = processes('recorder', '--out', str(tmp_path / 'live'), '--topics', *OUTPUTS,
                         '--discovery-timeout', '60', '--ros-args', '-p', 'use_sim_time:=true')
    # The recorder creates its bag once subscribed; then give the matching a moment.
    deadline = time.monotonic() + 60.0
    while not (tmp_path / 'live').exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    # In real time, as the sim_node test above says why.
    with TopicCounter('/tethered_ukf/tether', bag.JOINT_STATE) as published:
        player = processes('bag_player', str(source), '--clock', '--duration', str(seconds),
                           '--topics', *INPUTS, '--wait-for', *INPUTS, '/clock',
                           '--delay', '1.0')
        wait(player, 120.0)
        published.wait_for(expected, 60.0)
    time.sleep(0.5)
    node_err = stop(node)
    stop(recorder)
    with bag.BagReader(tmp_path / 'live') as reader:
        live = recorded_estimates(reader)
    diff = compare(live, offline.series, CLOSE['q3_m'], CLOSE['attitude_deg'])
    diff['node'] = node_err.splitlines()[-1:]
    # The filter starts at its 50th IMU sample (0.49 s), when every sensor has sampled, with
    # realistic timing too (its first magnetometer sample 3 ms after the first IMU one).
    assert diff['common'] == len(live.stamp_s) == expected, diff
    for key, limit in TOLERANCE.items():
        assert diff[key] <= limit, diff
    # Late samples are rare and their effect transient.
    assert diff['beyond'] <= 0.01 * diff['common'], diff
    assert diff['q3_median_m'] < 1e-4 and diff['attitude_median_deg'] < 1e-3, diff


def test_make_demo_s_live_estimates_equal_the_offline_replay(tmp_path):
    # What `make demo` runs: sim_node into estimator_node and the recorder, then the
    # offline replay of the shipped bag (the same flight). A sensor subscription discovered
    # after sim_node started lost the first 10 Hz sample once, and the live filter started
    # 0.1 s late: 0 of 4985 estimates identical, all beyond the tolerance.
    # At 1x (make demo runs 3x): a loaded machine delivers within the lag at 1x, not at 3x.
    done = subprocess.run([sys.executable, '-m', 'tethered_ukf', 'demo', '--out',
                           str(tmp_path / 'demo'), '--no-figures', '--rate', '1'],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    line = next(x for x in done.stdout.splitlines() if 'live vs offline at' in x)
    common = int(line.split('live vs offline at ')[1].split()[0])
    beyond = int(line.split(' identical, ')[1].split()[0])
    # every estimate from the 55th IMU sample on (the start's window and the fusion lag),
    # 1 % of them late-ish
    assert common == 4995 - WINDOW, line
    assert beyond <= 0.01 * common, line
