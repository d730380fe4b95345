"""bag_player and recorder: a bag played onto ROS topics and recorded back, byte for byte."""

from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from node_processes import TopicCounter
import numpy as np
import pytest
from rosbags.interfaces import QosDurability, QosReliability

from tethered_ukf import bag
from tethered_ukf.nodes.common import sensor_qos

EPOCH_NS = 1000 * 10 ** 9
PLAYER = [sys.executable, '-m', 'tethered_ukf.nodes.bag_player']
RECORDER = [sys.executable, '-m', 'tethered_ukf.nodes.recorder']
LATCHED = '/latched'
SHIPPED = Path(__file__).resolve().parents[1] / 'bags' / 'experiment1_seed1'


def write_small_bag(path, seconds=0.5):
    """IMU at 100 Hz (sensor QoS), altimeter at 10 Hz (reliable), one latched JointState."""
    messages = []
    for k in range(int(seconds * 100)):
        t = EPOCH_NS + k * 10 ** 7
        imu = bag.imu_message(t, 'imu_link', [0.01 * k, 0, 0], [0, 0, 9.81])
        messages.append(('/imu/data', t, imu))
        if k % 10 == 0:
            messages.append(('/altimeter', t, bag.range_message(t, 'alt', 10.0 + k, 0.2, 100.0)))
    messages.insert(1, (LATCHED, EPOCH_NS, bag.joint_state_message(EPOCH_NS, 'x', ['a'], [1.0])))
    with bag.BagWriter(path, [('/imu/data', bag.IMU, 'sensor'), ('/altimeter', bag.RANGE),
                              (LATCHED, bag.JOINT_STATE, 'latched')]) as writer:
        for topic, t, msg in messages:
            writer.write(topic, t, msg)
    return [(topic, t, bag.serialize(msg)) for topic, t, msg in messages]


def test_raw_messages_are_the_stored_bytes_in_log_time_order(tmp_path):
    written = write_small_bag(tmp_path / 'small')
    with bag.BagReader(tmp_path / 'small') as reader:
        rows = list(reader.raw_messages())
        assert [(t, n, d) for t, n, _, d in rows] == sorted(
            written, key=lambda r: r[1])                   # log order, equal stamps stable
        assert {m for _, _, m, _ in rows} == {bag.IMU, bag.RANGE, bag.JOINT_STATE}
        window = list(reader.raw_messages({'altimeter': bag.RANGE},
                                          start_ns=EPOCH_NS + 1, stop_ns=EPOCH_NS + 3 * 10 ** 8))
        assert [n for _, n, _, _ in window] == [EPOCH_NS + 10 ** 8, EPOCH_NS + 2 * 10 ** 8]
        with pytest.raises(bag.BagError, match="no topic '/nope'"):
            list(reader.raw_messages(['/nope']))
        with pytest.raises(bag.BagError, match='expected sensor_msgs/msg/Imu'):
            list(reader.raw_messages({'/altimeter': bag.IMU}))
        assert reader.offered_qos('imu/data')[0].reliability == QosReliability.BEST_EFFORT
        assert reader.offered_qos(LATCHED)[0].durability == QosDurability.TRANSIENT_LOCAL
        assert reader.offered_qos('/nope') == []


def finish(process, timeout_s):
    try:
        out, err = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        out, err = process.communicate()
        pytest.fail(f'{process.args[2]} did not exit:\n{err}')
    return process.returncode, err


@pytest.fixture
def start():
    """Start node processes; kill any that a failing test left running."""
    started = []

    def run(command, *args):
        started.append(subprocess.Popen(command + list(args), stdout=subprocess.PIPE,
                                        stderr=subprocess.PIPE, text=True))
        return started[-1]
    yield run
    for process in started:
        if process.poll() is None:
            process.kill()
            process.communicate()


@pytest.mark.ros
@pytest.mark.slow
def test_played_bag_is_recorded_back_byte_for_byte_with_its_timing_and_clock(tmp_path, start):
    written = write_small_bag(tmp_path / 'small')
    player = start(PLAYER, str(tmp_path / 'small'), '--clock', '--rate', '0.5',
                   '--wait-for', 'imu/data', 'altimeter', '/clock', '--delay', '0.5')
    recorder = start(RECORDER, '--out', str(tmp_path / 'copy'), '--topics', 'imu/data',
                     '/altimeter', LATCHED, '/clock', '--discovery-timeout', '30')
    status, err = finish(player, 60.0)
    assert status == 0, err
    assert 'played 56 messages' in err             # 50 + 5 + 1, and /clock besides
    time.sleep(0.5)
    recorder.send_signal(signal.SIGINT)
    status, rec_err = finish(recorder, 20.0)
    assert status == 0, rec_err
    assert '(sensor_msgs/msg/Imu, sensor)' in rec_err and '(sensor_msgs/msg/Range, reliable)' in \
        rec_err and f'{LATCHED} (sensor_msgs/msg/JointState, latched)' in rec_err
    with bag.BagReader(tmp_path / 'copy') as reader:
        got = {}
        for topic, log_ns, msgtype, data in reader.raw_messages():
            got.setdefault(topic, []).append((log_ns, data))
        clock = [bag.record_from_message(bag.TYPESTORE.deserialize_cdr(d, bag.CLOCK)).stamp_ns
                 for _, d in got['/clock']]
    for topic in ('/imu/data', '/altimeter', LATCHED):
        assert [d for _, d in got[topic]] == [d for t, _, d in written if t == topic], topic
    # /clock: each distinct log time once, before its messages.
    assert clock == sorted({t for _, t, _ in written})
    # Timing: 0.49 s of bag time played in 0.98 s at --rate 0.5. The player is never early
    # (each message waits for its instant), so its own playing time is at least that, on
    # any machine; a player that ignored the rate (0.49 s) or inverted it (0.245 s) would
    # be early. How late it may be, and the recorder's receive times, depend on the
    # machine's load (the recorder's log times bunched to a 2.2 ms median spacing once),
    # so no upper bound is asserted: a wall-clock rate is the benchmark's business.
    played_s = float(err.split('played 56 messages in ')[1].split(' s')[0])
    assert played_s >= 0.98 - 0.002, err
    log_times = np.array([n for n, _ in got['/imu/data']])
    assert np.all(np.diff(log_times) >= 0)


def _rosbags_restamped(data, msgtype, offset_ns, little_endian=True):
    msg = bag.TYPESTORE.deserialize_cdr(data, msgtype)
    if msgtype == bag.CLOCK:
        stamp = msg.clock
    else:
        stamp = msg.header.stamp
    total = stamp.sec * 10 ** 9 + stamp.nanosec + offset_ns
    stamp.sec, stamp.nanosec = divmod(total, 10 ** 9)
    return bag.TYPESTORE.serialize_cdr(msg, msgtype, little_endian=little_endian)


def test_restamping_shifts_the_stamp_in_place_as_rosbags_would():
    from tethered_ukf.nodes.bag_player import restamped
    with bag.BagReader(SHIPPED) as reader:
        seen = {}
        for topic, _, msgtype, data in reader.raw_messages(list(reader.topics)):
            seen.setdefault(msgtype, data)
    seen[bag.CLOCK] = bag.serialize(bag.clock_message(1_500_000_000))
    # a time first that is no header stamp: played unchanged, as the deserialising route does
    log = bag.TYPESTORE.types['rcl_interfaces/msg/Log']
    stamp = bag.TYPESTORE.types['builtin_interfaces/msg/Time'](sec=100, nanosec=5)
    data = bag.TYPESTORE.serialize_cdr(log(stamp=stamp, level=20, name='n', msg='m', file='f',
                                           function='g', line=1), 'rcl_interfaces/msg/Log')
    assert restamped(data, 'rcl_interfaces/msg/Log', 10 ** 9) == data
    assert {bag.IMU, bag.JOINT_STATE, bag.MAGNETIC_FIELD, bag.RANGE, bag.ODOMETRY} <= set(seen)
    # a carry into the seconds, a borrow from them, a shift to before 1970
    for offset in (1_797_000_000_999_999_999, -1_234_567_891, -10 ** 18):
        for msgtype, data in seen.items():
            if msgtype == 'tf2_msgs/msg/TFMessage':
                continue
            assert restamped(data, msgtype, offset) == _rosbags_restamped(data, msgtype,
                                                                          offset), msgtype
            big = bag.TYPESTORE.serialize_cdr(bag.TYPESTORE.deserialize_cdr(data, msgtype),
                                              msgtype, little_endian=False)
            assert restamped(big, msgtype, offset) == _rosbags_restamped(
                big, msgtype, offset, little_endian=False), msgtype


def test_lateness_figures_are_in_milliseconds():
    from tethered_ukf.nodes.bag_player import lateness_ms
    late = lateness_ms([0.001] * 98 + [0.010, 0.020])
    assert late['median'] == pytest.approx(1.0)
    assert late['max'] == pytest.approx(20.0)
    assert 1.0 < late['p99'] < 20.0
    assert all(np.isnan(v) for v in lateness_ms([]).values())


@pytest.mark.ros
def test_loop_and_restamp_keep_time_running_forward_from_now(tmp_path, start):
    write_small_bag(tmp_path / 'small', seconds=0.3)
    recorder = start(RECORDER, '--out', str(tmp_path / 'copy'), '--topics',
                     'imu/data:sensor_msgs/msg/Imu', '--discovery-timeout', '0')
    # the sensor-data QoS the bag's IMU topic was recorded with
    with TopicCounter('/imu/data', bag.IMU, sensor_qos(), matched=False) as played:
        # the recorder subscribed (it and this counter), however long a loaded machine
        # takes to start it: it records from the player's first pass on
        assert played.wait_for_subscribers(2, 60.0) >= 2
        played_at = time.time()
        player = start(PLAYER, str(tmp_path / 'small'), '--loop', '--restamp', '--topics',
                       'imu/data', '--wait-for', 'imu/data', '--delay', '0.3')
        # over six passes of 30, however long a loaded machine takes to start the player
        played.wait_for(200, 60.0)
    player.send_signal(signal.SIGINT)
    status, err = finish(player, 20.0)
    assert status == 0, err
    assert 'stopped after' in err and 'looping, restamped' in err
    assert re.search(r'/imu/data published after its schedule: median [\d.]+ ms, p99 [\d.]+ '
                     r'ms, max [\d.]+ ms', err), err
    recorder.send_signal(signal.SIGINT)
    status, rec_err = finish(recorder, 20.0)
    assert status == 0, rec_err
    with bag.BagReader(tmp_path / 'copy') as reader:
        stamps = reader.arrays('/imu/data', bag.IMU).stamp_ns
    # more than two passes of 30, so their joins are in it: a recorder starved on a loaded
    # machine keeps fewer than were played (72 of 130 once, with a busy process per core)
    assert len(stamps) > 60
    steps = np.diff(stamps)
    # One pass is 30 samples 10 ms apart; the next starts 10 ms after it ends: every stamp
    # on the 10 ms grid of the first, forward. A best-effort sample a loaded machine drops
    # leaves its slot empty (rare: at most 2 %); a pass shifted by anything but the bag's
    # span breaks the grid or goes back.
    assert (steps > 0).all() and (steps % 10 ** 7 == 0).all(), np.unique(steps)
    assert (steps // 10 ** 7 - 1).sum() <= 0.02 * len(steps), np.unique(steps)
    # restamped to the wall clock of the player's start (not the bag's 1000 s): within
    # the time a loaded machine takes to start it and play its first message
    assert abs(stamps[0] * 1e-9 - played_at) < 30.0


@pytest.mark.ros
@pytest.mark.parametrize('command, args, message', [
    (PLAYER, ['/nonexistent/bag'], 'no bag at /nonexistent/bag'),
    (PLAYER, ['BAG', '--topics', '/nope'], 'has no topic /nope'),
    (PLAYER, ['BAG', '--rate', '0'], '--rate must be positive'),
    (RECORDER, ['--out', 'BAG', '--topics', '/x:sensor_msgs/msg/Imu'], 'exists already'),
    (RECORDER, ['--out', 'OUT', '--topics', ':sensor_msgs/msg/Imu'], 'no topic name'),
])
def test_bad_arguments_exit_with_a_clear_error(tmp_path, start, command, args, message):
    write_small_bag(tmp_path / 'small', seconds=0.1)
    args = [str(tmp_path / 'small') if a == 'BAG' else str(tmp_path / 'out') if a == 'OUT'
            else a for a in args]
    status, err = finish(start(command, *args, '--discovery-timeout', '0')
                         if command is RECORDER else start(command, *args), 30.0)
    assert status == 2 and message in err and 'Traceback' not in err
