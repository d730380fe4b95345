"""sim_node, live: a real rclpy subscriber receives every topic at its rate, and /clock."""

from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy

from tethered_ukf.config import default_config_path

pytestmark = pytest.mark.ros

MODULE = [sys.executable, '-m', 'tethered_ukf.nodes.sim_node']
# Best effort, as the publisher's sensor-data QoS, but with a deep queue so that a busy
# test process does not drop what it has not yet handled (the machine is shared).
SENSOR = QoSProfile(depth=500, reliability=qos_profile_sensor_data.reliability)
RELIABLE = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
# Transient local as the publisher, so that a late subscriber gets the newest; deep, as the
# others: at depth 1 a lagging test process lost the 1 Hz sample that the next one replaced
# before it was taken (CI: stamps 1000, 1001, 1003 s).
LATCHED = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def topics():
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState, MagneticField, Range
    return {  # topic: (type, QoS, rate Hz)
        '/imu/data': (Imu, SENSOR, 100), '/tether/joint_states': (JointState, SENSOR, 100),
        '/magnetic_field': (MagneticField, SENSOR, 10), '/altimeter': (Range, SENSOR, 10),
        '/platform/odom': (Odometry, RELIABLE, 100), '/sim/truth/odom': (Odometry, RELIABLE, 100),
        '/sim/truth/tether': (JointState, RELIABLE, 100),
        '/sim/truth/biases': (JointState, LATCHED, 1),
        '/clock': (Clock, SENSOR, 100),
    }


class Listener:
    """A plain rclpy node recording (wall time, stamp, message) for each topic."""

    def __init__(self, wanted):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('sim_node_test_listener', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received = {t: [] for t in wanted}
        for topic, (msg_type, qos, _) in wanted.items():
            self.node.create_subscription(msg_type, topic, self._callback(topic), qos)

    def _callback(self, topic):
        def record(msg):
            stamp = msg.clock if topic == '/clock' else msg.header.stamp
            self.received[topic].append((time.monotonic(),
                                         stamp.sec * 10 ** 9 + stamp.nanosec, msg))
        return record

    def spin_while(self, keep_going, timeout_s):
        end = time.monotonic() + timeout_s
        while keep_going() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def listener():
    made = []

    def make(wanted):
        made.append(Listener(wanted))
        return made[0]
    yield make
    for item in made:
        item.close()


def start(*ros_args):
    args = MODULE + (['--ros-args', *ros_args] if ros_args else [])
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(process, timeout_s=10.0):
    try:
        out, err = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        out, err = process.communicate()
        pytest.fail(f'sim_node did not exit:\n{err}')
    return process.returncode, out, err


def short_scenario(tmp_path, duration_s):
    text = default_config_path('experiment1.yaml').read_text()
    path = tmp_path / 'short.yaml'
    path.write_text(text.replace('duration_s: 50.0', f'duration_s: {duration_s}')
                    .replace('step_times_s: [5.0, 15.0, 25.0]', 'step_times_s: [0.5, 1, 2]'))
    return path


@pytest.mark.slow
def test_every_topic_arrives_at_its_rate(tmp_path, listener):
    wanted = topics()
    ears = listener(wanted)
    duration, rtf = 4.0, 4.0
    process = start('-p', f'scenario:={short_scenario(tmp_path, duration)}',
                    '-p', f'real_time_factor:={rtf}', '-p', 'wait_for_subscribers:=1')
    started = time.monotonic()
    ears.spin_while(lambda: process.poll() is None, 60.0)
    ran_s = time.monotonic() - started
    ears.spin_while(lambda: True, 0.5)          # the last messages in flight
    status, _, err = finish(process)
    assert status == 0, err
    # paced by the real-time factor: never faster than asked by the node's own clock of
    # the run (the process's wall time holds its imports and hides a run too fast; a
    # loaded machine may make it slower, which is not this test's concern)
    pace = re.search(r'done: 4 s simulated in [0-9.]+ s \(([0-9.]+)x real time\)', err)
    assert pace is not None, err
    assert float(pace.group(1)) <= 1.05 * rtf, err
    assert ran_s > 0.9 * duration / rtf, ran_s
    for topic, (_, _, rate) in wanted.items():
        got = ears.received[topic]
        expected = int(duration * rate)
        # Subscribers can match a little after the start: allow a few early losses (one
        # of the 4 messages of a 1 Hz topic).
        assert min(0.85 * expected, expected - 1) <= len(got) <= expected, (topic, len(got))
        stamps = np.array([s for _, s, _ in got])
        assert stamps[0] >= 1000 * 10 ** 9
        if len(stamps) > 2:
            assert np.median(np.diff(stamps)) == 10 ** 9 // rate, topic
            assert (np.diff(stamps) > 0).all(), topic

    imu = [m for _, _, m in ears.received['/imu/data']]
    assert np.mean([m.linear_acceleration.z for m in imu]) == pytest.approx(9.81, abs=0.3)
    assert imu[0].header.frame_id == 'imu_link' and imu[0].orientation_covariance[0] == -1.0
    assert tuple(ears.received['/tether/joint_states'][0][2].name) == ('tether_q1', 'tether_q2')
    biases = ears.received['/sim/truth/biases'][0][2]
    assert len(biases.name) == 21 and biases.name[0] == 'accel_bias_x'
    odom = ears.received['/sim/truth/odom'][0][2]
    assert (odom.header.frame_id, odom.child_frame_id) == ('tether_anchor', 'base_link')
    assert odom.pose.pose.position.z == pytest.approx(10.3, abs=0.01)


@pytest.mark.slow
def test_a_run_at_real_time_is_never_faster_by_its_own_clock(tmp_path, listener):
    # The wall times a test takes hold the process's start (its import alone took 2.8 s
    # on a loaded machine) and the receptions' lag, which only hide a run too fast; the
    # node's own wall time of the run, from its first message, does not ('done: 2 s
    # simulated in Y s (Zx real time)'). Unpaced, such runs went at 1.3-1.9x on a loaded
    # 2-core machine.
    ears = listener(topics())
    process = start('-p', f'scenario:={short_scenario(tmp_path, 2.0)}',
                    '-p', 'real_time_factor:=1.0', '-p', 'wait_for_subscribers:=1')
    ears.spin_while(lambda: process.poll() is None, 60.0)
    status, _, err = finish(process)
    assert status == 0, err
    pace = re.search(r'done: 2 s simulated in [0-9.]+ s \(([0-9.]+)x real time\)', err)
    assert pace is not None, err
    assert float(pace.group(1)) <= 1.05, err


def test_without_arguments_it_runs_experiment1_in_real_time_and_stops_on_ctrl_c(listener):
    clock = {'/clock': topics()['/clock']}
    ears = listener(clock)
    entry = shutil.which('sim_node', path=str(Path(sys.executable).parent))
    spawned = time.monotonic()
    process = subprocess.Popen([entry] if entry else MODULE, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    ears.spin_while(lambda: len(ears.received['/clock']) < 250 and process.poll() is None,
                    30.0)
    process.send_signal(signal.SIGINT)
    status, _, err = finish(process)
    assert status == 0, err
    assert 'scenario experiment1' in err and 'seed 1' in err and 'real-time factor 1x' in err
    got = ears.received['/clock']
    assert len(got) >= 250
    wall = np.array([w for w, _, _ in got])
    stamps = np.array([s for _, s, _ in got])
    assert stamps[0] >= 1000 * 10 ** 9 and np.median(np.diff(stamps)) == 10 ** 7
    # Paced at real time: never faster, from its start at 1000 s (a loaded machine may make
    # it slower, and the listener's reception times, which a lagging test process bunches,
    # say nothing finer: a rate between receptions read 1.28x beside two busy loops).
    assert wall[-1] - spawned > 0.95 * (stamps[-1] * 1e-9 - 1000.0)


@pytest.mark.parametrize('args, message', [
    (['-p', 'rates.imu_hz:=300'], 'must divide physics_rate_hz'),
    (['-p', 'real_time_factor:=3'], 'decimal point'),
    (['-p', 'scenario:=nope'], "no scenario 'nope'"),
])
def test_bad_parameters_exit_with_a_clear_error(args, message):
    status, _, err = finish(start(*args), timeout_s=30.0)
    assert status == 2 and message in err and 'Traceback' not in err


def test_loop_restarts_the_scenario_with_stamps_that_keep_increasing(tmp_path, listener):
    clock = {'/clock': topics()['/clock']}
    ears = listener(clock)
    process = start('-p', f'scenario:={short_scenario(tmp_path, 0.5)}', '-p', 'loop:=true',
                    '-p', 'real_time_factor:=2.0')

    def span_s():
        got = ears.received['/clock']
        return (got[-1][1] - got[0][1]) * 1e-9 if got else 0.0
    # Discovery can take a while: wait until what arrived spans two restarts at least.
    ears.spin_while(lambda: span_s() < 1.2 and process.poll() is None, 30.0)
    assert span_s() >= 1.2
    assert process.poll() is None                  # still running after two loops
    process.send_signal(signal.SIGINT)
    status, _, err = finish(process)
    assert status == 0, err
    assert err.count('scenario short done') >= 2
    stamps = np.array([s for _, s, _ in ears.received['/clock']])
    steps = np.diff(stamps)
    # Continuous across the restarts: every step a whole tick (best effort may drop one).
    assert (steps > 0).all() and (steps % 10 ** 7 == 0).all() and np.median(steps) == 10 ** 7


def answer_clock(ears, commands, process, epoch_ns, height_at):
    """
    Answer each /clock with a controller command until ``process`` ends, as a controller.

    ``height_at(t, first)`` gives the commanded PH height (m) at ``t`` s from the epoch, or
    None for no command; ``first``: no command was sent yet. Return the stamps sent.
    """
    from nav_msgs.msg import Odometry
    sent = []

    def running():
        got = ears.received['/clock']
        if got and not (sent and sent[-1] == got[-1][1]):
            stamp = got[-1][1]
            z = height_at((stamp - epoch_ns) * 1e-9, not sent)
            if z is not None:
                msg = Odometry()
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10 ** 9)
                msg.header.frame_id, msg.child_frame_id = 'tether_anchor', 'base_link'
                msg.pose.pose.orientation.w = 1.0
                msg.pose.pose.position.z = z
                commands.publish(msg)
                sent.append(stamp)
        return process.poll() is None
    ears.spin_while(running, 120.0)
    return sent


def test_closed_loop_holds_trim_until_the_first_command_then_flies_on_them(tmp_path, listener):
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import TimeReference
    scenario = tmp_path / 'closed.yaml'
    scenario.write_text(default_config_path('experiment2.yaml').read_text()
                        .replace('duration_s: 70.0', 'duration_s: 3.0'))
    wanted = {t: topics()[t] for t in ('/imu/data', '/sim/truth/odom', '/clock')}
    wanted['/sim/closed_loop/flown'] = (TimeReference, RELIABLE, 100)
    ears = listener(wanted)
    commands = ears.node.create_publisher(Odometry, '/tether_controller/command', RELIABLE)
    epoch_ns = 1000 * 10 ** 9                     # config/sim.yaml epoch_s
    # It waits for this IMU subscriber and for the command publisher.
    process = start('-p', f'scenario:={scenario}', '-p', 'real_time_factor:=1.0',
                    '-p', 'wait_for_subscribers:=1')
    # Nothing before 1 s; the first is not a state (counted and not flown); the trim
    # input, then PH 1 m low from 2 s.
    sent = answer_clock(ears, commands, process, epoch_ns, lambda t, first: (
        None if t < 1.0 else float('nan') if first else 10.0 if t < 2.0 else 9.0))
    ears.spin_while(lambda: True, 0.5)
    status, _, err = finish(process)
    assert status == 0, err
    assert 'closed loop on the commands of /tether_controller/command' in err
    summary = [line for line in err.splitlines() if 'closed loop:' in line]
    assert summary and ' 1 rejected' in summary[0], err
    numbers = summary[0].split('closed loop: ')[1]
    received = int(numbers.split(' commands received')[0])
    flown = int(numbers.split('; ')[1].split(' controller steps')[0])
    held = int(numbers.split('on them, ')[1].split(' held trim')[0])
    # The commands up to the newest one flown arrived (reliable, in order; the first, not
    # finite, counted as rejected, not received), but for those a stalled spin thread of
    # sim_node let its keep-last-10 queue drop (harmless: it flies the newest): at least 9
    # in 10. The answers this test process sent later, behind the simulation on a loaded
    # machine, came after its end (the last tick's always).
    flown_refs = [m.time_ref.sec * 10 ** 9 + m.time_ref.nanosec
                  for _, _, m in ears.received['/sim/closed_loop/flown'] if m.source == 'command']
    assert flown_refs, summary
    before_last_flown = sum(stamp <= max(flown_refs) for stamp in sent) - 1
    assert 0.9 * before_last_flown <= received <= len(sent) - 1 and received > 50, (
        summary, len(sent), before_last_flown)
    # 300 controller steps and the reference at 0 s; the first second at least held.
    assert flown + held == 301 and held >= 100 and flown > 50, summary
    truth = [(s, m.pose.pose.position.z) for _, s, m in ears.received['/sim/truth/odom']]
    assert len(truth) > 250
    early = [z for s, z in truth if s - epoch_ns < 2 * 10 ** 9]
    # Held trim, then the trim input itself: the hover stays exact, 10.3 m up (L + d).
    assert early and max(abs(z - 10.3) for z in early) < 1e-3, early[-1]
    # Told PH is 1 m too low, the hover controller climbs.
    assert truth[-1][1] > 10.3 + 0.02, truth[-1]


def test_closed_loop_falls_back_to_trim_when_the_commands_stop_and_flies_again(tmp_path,
                                                                               listener):
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import TimeReference
    scenario = tmp_path / 'closed.yaml'
    scenario.write_text(default_config_path('experiment2.yaml').read_text()
                        .replace('duration_s: 70.0', 'duration_s: 3.0'))
    # sim_node waits for this IMU subscriber and for the command publisher.
    wanted = {'/imu/data': topics()['/imu/data'], '/clock': topics()['/clock'],
              '/sim/closed_loop/flown': (TimeReference, RELIABLE, 100)}
    ears = listener(wanted)
    commands = ears.node.create_publisher(Odometry, '/tether_controller/command', RELIABLE)
    epoch_ns = 1000 * 10 ** 9                     # config/sim.yaml epoch_s
    # At half real time: this test process answers every /clock, and must keep up with it
    # on a loaded machine (what it asserts is in simulated time).
    process = start('-p', f'scenario:={scenario}', '-p', 'real_time_factor:=0.5',
                    '-p', 'wait_for_subscribers:=1', '-p', 'command_timeout_s:=0.1')
    # From 0.5 s on, except from 1.2 s to 2 s: the controller stops.
    answer_clock(ears, commands, process, epoch_ns,
                 lambda t, first: None if t < 0.5 or 1.2 <= t < 2.0 else 10.0)
    ears.spin_while(lambda: len(ears.received['/sim/closed_loop/flown']) < 301, 5.0)
    status, _, err = finish(process)
    assert status == 0, err
    # Logged once, however many outages a loaded test process adds to the real one.
    assert err.count('commands stopped: none new since') == 1, err
    assert 'commands resumed at' in err, err
    summary = [line for line in err.splitlines() if 'closed loop:' in line]
    assert len(summary) == 1, err
    timed_out, outages = (int(v) for v in re.search(
        r'\((\d+) of them in (\d+) outages, no command for more than 100 ms\)',
        summary[0]).groups())

    # What every controller step flew on, as sim_node recorded it.
    steps = [(s, m.source, m.time_ref.sec * 10 ** 9 + m.time_ref.nanosec)
             for _, s, m in ears.received['/sim/closed_loop/flown']]
    assert len(steps) == 301 and [s for s, _, _ in steps] == sorted(s for s, _, _ in steps)
    assert sum(source == 'timeout' for _, source, _ in steps) == timed_out
    assert all(ref <= s and (source == 'command') == (ref > 0) for s, source, ref in steps)
    flown = [(s, ref) for s, source, ref in steps if source == 'command']
    # Before the gap: the last command flown; in it, trim from 100 ms after that command
    # arrived (its step, at or a little after its stamp) until a new one arrives after 2 s.
    last = max(ref for _, ref in flown if ref < epoch_ns + 1.2e9)
    first_after = min(s for s, ref in flown if ref >= epoch_ns + 2.0e9)
    gap = [(s, source) for s, source, _ in steps if last < s < first_after]
    timeouts = [s for s, source in gap if source == 'timeout']
    assert timeouts and all(source in ('command', 'timeout') for _, source in gap), gap
    arrived = min(s for s, ref in flown if ref == last)
    assert (timeouts[0] - arrived) * 1e-9 == pytest.approx(0.11, abs=1e-9), gap[:15]
    # Every step from then to the resumption held trim: the 0.8 s gap less the timeout
    # and the last command's delivery, 69 steps measured.
    assert all(source == 'timeout' for s, source in gap if s >= timeouts[0])
    assert len(timeouts) >= 60 and outages >= 1, (len(timeouts), summary)
    # After the resumption, the commands are flown again.
    assert (first_after - epoch_ns) * 1e-9 < 2.6 and len([s for s, _ in flown
                                                          if s >= first_after]) > 20
