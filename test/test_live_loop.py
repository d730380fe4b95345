"""
Experiment 2 live: sim_node, estimator_node and controller_node in a closed loop.

The three nodes run as processes over Fast DDS on a 12 s copy of experiment 2 (the
platform moves 2 m east at 5 s and the yaw reference steps to 10 deg at the same time),
sim_node at 1x real time, the estimator with the platform motion unknown, and the recorder
beside them. The tether's verticality is judged on the recorded truth, as ``tethered-ukf
demo --scenario experiment2`` does, and compared with the offline closed loop of the same
flight (:func:`tethered_ukf.closed_loop.run_closed_loop`).

Measured on this 2-core machine with other engineers' tests running (load average about
10, but about 1 during the measurement): 1195 estimates, all became commands; sim_node held
trim for 12 controller steps, then flew 1189 on the commands, median 10 ms old (simulated
time since the estimate's stamp, as offline), p99 30 ms, max 60 ms. The true tether:
worst 9.17 deg at 7.2 s (offline 9.18 deg), RMS 2.520 deg (2.521), back under 1 deg 3.08 s
after the move (3.08), length error worst 0.145 m (0.145); RMS errors of the estimates
within 0.04 deg of the offline loop's. The test took 23 s.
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
from tethered_ukf.evaluation import rms_errors
from tethered_ukf.model import tether_direction_body
from tethered_ukf.replay import read_truth
from tethered_ukf.sim.parameters import load_sim_parameters
from tethered_ukf.sim.scenario import Scenario

pytestmark = [pytest.mark.ros, pytest.mark.slow]

COMMANDS = '/tether_controller/command'
RECORDED = ['/tethered_ukf/odom', '/tethered_ukf/tether', '/sim/truth/odom',
            '/sim/truth/tether', '/sim/truth/biases', '/imu/data', COMMANDS]
DURATION_S = 12.0
#: Bounds on the live flight, from the measurement in the module notes with a margin for
#: commands that a loaded machine delivers later: worst and RMS inclination (deg), worst
#: length error (m), controller steps held before the first command.
MAX_INCLINATION_DEG = 14.0
RMS_INCLINATION_DEG = 4.0
MAX_LENGTH_ERROR_M = 0.5
HELD_STEPS = 100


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
                    '-p', 'real_time_factor:=1.0', '-p', 'wait_for_subscribers:=2')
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
    flown, held = (int(v) for v in re.search(r'(\d+) controller steps flown on them, (\d+) '
                                             r'held trim', loop[0]).groups())
    assert flown + held == int(DURATION_S * 100) + 1, loop    # and the reference at 0 s
    assert held <= HELD_STEPS, loop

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

    scenario = Scenario.load(str(scenario_path))
    judged = recorded_verticality(truth, scenario, load_sim_parameters()['epoch_s'])
    offline = run_closed_loop(load_sim_parameters(), scenario,
                              EstimatorSettings.load(overrides={'platform_motion': 'unknown'}),
                              seed=1, feedback='estimate')
    expected = offline.verticality
    figures = {'live': judged, 'offline': expected, 'loop': loop[0]}
    assert judged['stable'], figures
    assert judged['max_inclination_deg'] < MAX_INCLINATION_DEG, figures
    assert judged['rms_inclination_deg'] < RMS_INCLINATION_DEG, figures
    assert judged['max_length_error_m'] < MAX_LENGTH_ERROR_M, figures
    # Back under 1 deg within the 10 s of the move.
    assert judged['move_times_s'] == [5.0] and judged['settle_s'][0] is not None, figures
    assert judged['settle_s'][0] < 10.0, figures
    # The live loop flies the offline one's flight, commands a little later under load.
    assert abs(judged['max_inclination_deg'] - expected['max_inclination_deg']) < 2.0, figures
    assert abs(judged['rms_inclination_deg'] - expected['rms_inclination_deg']) < 0.5, figures
    live_rms, offline_rms = rms_errors(live, truth), rms_errors(offline.series, offline.truth)
    for key, value in offline_rms.items():
        assert abs(live_rms[key] - value) <= 0.2 * value + 0.01, (key, live_rms, offline_rms)
