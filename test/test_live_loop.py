"""
Experiment 2 live: sim_node, estimator_node and controller_node in a closed loop.

The three nodes run as processes over Fast DDS on a 12 s copy of experiment 2 (the
platform moves 2 m east at 5 s and the yaw reference steps to 10 deg at the same time),
sim_node at half real time, the estimator with the platform motion unknown, and the recorder
beside them. The test judges what issue 10 asks of the live loop: stable, the true
tether's inclination bounded and back under 1 deg after the move (judged on the recorded
truth, as ``tethered-ukf demo --scenario experiment2`` does), every estimate turned into
a command and flown, and the commands' age reported.

The live flight depends on when the commands arrive, which the machine's load decides (a
machine with a busy process per core once delivered them so late that q1's RMS error
doubled against the offline loop). So the comparison with the offline loop
(:func:`tethered_ukf.closed_loop.run_closed_loop`) replays the live run's own delays:
sim_node records what each controller step flew on (``sim/closed_loop/flown``), and the
offline loop flies every step on the estimate of the same stamp. The two flights must then
agree to what the live estimator's own differences allow, whatever the load.

Measured on this 2-core machine at 0.5x. Idle: 1194 commands, 1192 steps flown on them,
9 held trim before the first, command age median 10 ms, p99 31 ms, max 40 ms (at 1x); the
true tether worst 9.13 deg, RMS 2.51 deg, back under 1 deg 3.08 s after the move. With a
busy process per core (load average 7-9): age median 10 ms, p99 100 ms, max 120 ms, the
simulation 3.0 s behind its pace; worst 9.15 deg, RMS 2.70 deg, back under 1 deg after
6.67 s, length error worst 0.41 m; q1 RMS 0.299 deg against 0.082 deg idle. The offline
loop with the live delays gave the same flight both times: the true tether within 1.1e-6
rad and 6.7e-7 m of the live one at every instant, the RMS errors equal to 1e-6 relative.
The test takes 30 s idle, 75 s loaded.
"""

import re
import time

from node_processes import stop, wait
import numpy as np
import pytest

from tethered_ukf import bag
from tethered_ukf import quaternion as quat
from tethered_ukf.closed_loop import run_closed_loop
from tethered_ukf.commands.demo import recorded_estimates, recorded_verticality
from tethered_ukf.config import default_config_path
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.evaluation import pair_by_stamp, rms_errors
from tethered_ukf.model import tether_direction_body
from tethered_ukf.replay import read_truth
from tethered_ukf.sim.parameters import load_sim_parameters
from tethered_ukf.sim.scenario import Scenario

pytestmark = [pytest.mark.ros, pytest.mark.slow]

COMMANDS = '/tether_controller/command'
FLOWN = '/sim/closed_loop/flown'
RECORDED = ['/tethered_ukf/odom', '/tethered_ukf/tether', '/sim/truth/odom',
            '/sim/truth/tether', '/sim/truth/biases', '/imu/data', COMMANDS, FLOWN]
DURATION_S = 12.0
#: Half real time: a busy process per core on this machine delayed the commands by up to
#: 0.3 s of wall time, which at 1x is 0.3 s of the helicopter's flight on a stale attitude,
#: and the loop diverged (inclination 140-170 deg in 3 of 3 runs); at 0.5x it held.
REAL_TIME_FACTOR = 0.5
#: Bounds on the live flight, from the measurement in the module notes with a margin for
#: commands that a loaded machine delivers later: worst and RMS inclination (deg), worst
#: length error (m), controller steps held before the first command.
MAX_INCLINATION_DEG = 14.0
RMS_INCLINATION_DEG = 4.0
MAX_LENGTH_ERROR_M = 1.0
HELD_STEPS = 100
#: How far the live true tether may be from the offline loop's with the live delays at
#: any instant: q1, q2 (rad), q3 (m).
TRUE_TETHER_RAD = 1e-3
TRUE_LENGTH_M = 1e-3


def test_the_three_node_loop_keeps_the_tether_near_the_vertical(tmp_path, processes,
                                                                short_scenario):
    scenario_path = short_scenario('experiment2', DURATION_S)
    estimator = processes('estimator_node', '--ros-args', '--params-file',
                          str(default_config_path('estimator.yaml')), '-p',
                          'use_sim_time:=true', '-p', 'platform_motion:=unknown')
    controller = processes('controller_node')
    recorder = processes('recorder', '--out', str(tmp_path / 'live'), '--topics', *RECORDED,
                         '--discovery-timeout', '120', '--ros-args', '-p', 'use_sim_time:=true')
    # It waits for the estimator and the recorder on the IMU, and for the controller.
    sim = processes('sim_node', '--ros-args', '-p', f'scenario:={scenario_path}',
                    '-p', f'real_time_factor:={REAL_TIME_FACTOR}', '-p', 'wait_for_subscribers:=2')
    sim_err = wait(sim, 300.0)
    assert 'done: 12 s simulated' in sim_err, sim_err
    time.sleep(1.0)                              # the last messages in flight
    controller_err = stop(controller, timeout_s=30.0)
    stop(estimator, timeout_s=30.0)
    stop(recorder, timeout_s=30.0)
    assert 'Traceback' not in controller_err + sim_err

    # Every estimate became a command, and sim_node flew on them from the first tenth of
    # a second on (it holds trim until the first one).
    sent = [line for line in controller_err.splitlines() if 'published' in line]
    assert sent and 'rejected 0' in sent[-1], controller_err
    loop = [line for line in sim_err.splitlines() if 'closed loop:' in line]
    assert len(loop) == 1, sim_err
    flown, held, timed_out = (int(v) for v in re.search(
        r'(\d+) controller steps flown on them, (\d+) held trim \((\d+) of them in',
        loop[0]).groups())
    assert flown + held == int(DURATION_S * 100) + 1, loop    # and the reference at 0 s
    assert held - timed_out <= HELD_STEPS, loop

    with bag.BagReader(tmp_path / 'live') as reader:
        live = recorded_estimates(reader)
        truth = read_truth(reader)
        commands = reader.arrays(COMMANDS, bag.ODOMETRY)
        tether = reader.arrays('/tethered_ukf/tether', bag.JOINT_STATE)
    # The commands say what the estimates say: the joint at q3 along c3_N = R(q) c3_H.
    at = {int(s): i for i, s in enumerate(tether.stamp_ns)}
    rows = [i for i, s in enumerate(commands.stamp_ns) if int(s) in at]
    assert len(rows) >= 0.9 * len(commands) > 0.9 * 0.9 * DURATION_S * 100
    q123 = tether['position'][[at[int(commands.stamp_ns[i])] for i in rows]]
    joint = commands['position_m'][rows]
    direction = quat.rotate(quat.normalise(commands['orientation_wxyz'][rows].T),
                            tether_direction_body(q123[:, 0], q123[:, 1])).T
    assert np.allclose(joint, q123[:, 2:3] * direction, rtol=0.0, atol=1e-9)

    # What each controller step flew on, as sim_node recorded it: the age it reports.
    flown_steps = flown_record(tmp_path / 'live')
    assert len(flown_steps) == int(DURATION_S * 100) + 1
    assert sum(ref > 0 for _, ref in flown_steps) == flown
    ages_ms = np.array([(s - ref) * 1e-6 for s, ref in flown_steps if ref > 0])
    reported = re.search(r'command age \(simulated time since its estimate\) median (\d+) ms, '
                         r'p99 (\d+) ms, max (\d+) ms', loop[0])
    assert reported, loop
    assert [int(v) for v in reported.groups()] == [
        round(np.median(ages_ms)), round(np.percentile(ages_ms, 99)), round(ages_ms.max())]
    # Every estimate the controller received became a command (best effort may drop a few
    # on a loaded machine: its 'unpaired'), and sim_node flew on the newest command it had:
    # a step flies the newest, so one that a starved machine delivers together with the
    # next is superseded unflown (idle: 1192 of 1194 flown; a busy process per core: 57 %).
    published = int(re.search(r'published (\d+) commands', sent[-1]).group(1))
    assert len(commands) == published >= 0.9 * len(tether), (sent[-1], len(tether))
    order = [ref for _, ref in flown_steps if ref > 0]
    assert order == sorted(order) and set(order) <= {int(s) for s in commands.stamp_ns}
    assert len(set(order)) >= 0.4 * len(commands), (len(set(order)), len(commands))

    scenario = Scenario.load(str(scenario_path))
    judged = recorded_verticality(truth, scenario, load_sim_parameters()['epoch_s'])
    figures = {'live': judged, 'loop': loop[0]}
    assert judged['stable'], figures
    assert judged['max_inclination_deg'] < MAX_INCLINATION_DEG, figures
    assert judged['rms_inclination_deg'] < RMS_INCLINATION_DEG, figures
    assert judged['max_length_error_m'] < MAX_LENGTH_ERROR_M, figures
    # Back under 1 deg within the 10 s of the move.
    assert judged['move_times_s'] == [5.0] and judged['settle_s'][0] is not None, figures
    assert judged['settle_s'][0] < 10.0, figures

    # The offline loop with the live run's own delays flies the live flight.
    offline = run_closed_loop(load_sim_parameters(), scenario,
                              EstimatorSettings.load(overrides={'platform_motion': 'unknown'}),
                              seed=1, feedback='estimate', command_stamps_ns=dict(flown_steps))
    expected = offline.verticality
    figures['offline'] = expected
    assert offline.counts.get('schedule_missing', 0) == 0, offline.counts
    assert offline.counts.get('schedule_substituted', 0) <= 5, offline.counts
    i, j = pair_by_stamp(truth.stamp_s, offline.truth.stamp_s)
    assert len(i) >= DURATION_S * 100, (len(i), len(truth.stamp_s), len(offline.truth.stamp_s))
    true_gap = np.abs(truth.tether[i] - offline.truth.tether[j]).max(axis=0)
    figures['true tether, live - offline'] = true_gap.tolist()
    assert np.all(true_gap < [TRUE_TETHER_RAD, TRUE_TETHER_RAD, TRUE_LENGTH_M]), figures
    assert abs(judged['max_inclination_deg'] - expected['max_inclination_deg']) < 0.05, figures
    assert abs(judged['rms_inclination_deg'] - expected['rms_inclination_deg']) < 0.02, figures
    live_rms, offline_rms = rms_errors(live, truth), rms_errors(offline.series, offline.truth)
    for key, value in offline_rms.items():
        assert abs(live_rms[key] - value) <= 0.02 * value + 0.002, (key, live_rms, offline_rms)


def flown_record(path):
    """Return ``(step stamp, stamp of the command flown or 0)`` (ns) of a recorded run."""
    with bag.BagReader(path) as reader:
        return [(int(m.header.stamp.sec) * 10 ** 9 + int(m.header.stamp.nanosec),
                 int(m.time_ref.sec) * 10 ** 9 + int(m.time_ref.nanosec))
                for _, _, msgtype, data in reader.raw_messages([FLOWN])
                for m in [bag.TYPESTORE.deserialize_cdr(data, msgtype)]]


@pytest.mark.parametrize('names, message', [
    ('[tether_q1, tether_q1, tether_q3]', 'names a joint twice'),
    ('[tether_q1, tether_q2]', 'has 2 elements'),
    ('[tether_q1, "", tether_q3]', 'is not a list of non-empty strings'),
])
def test_controller_node_refuses_bad_joint_names_with_a_clear_error(names, message):
    import subprocess
    import sys
    result = subprocess.run([sys.executable, '-m', 'tethered_ukf.nodes.controller_node',
                             '--ros-args', '-p', f'tether_joint_names:={names}'],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "parameter 'tether_joint_names'" in result.stderr
    assert message in result.stderr and 'Traceback' not in result.stderr, result.stderr
