"""Damaged bags: bad messages are skipped and counted, cut MCAP files salvaged, replays kept."""

import json
from pathlib import Path
import shutil
import tempfile

from cdr_strategies import damaged_bytes
from hypothesis import given, HealthCheck, settings as hsettings, strategies as st
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import MessageIndex
import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from tethered_ukf import bag
from tethered_ukf.cli import main as cli_main
from tethered_ukf.config import default_config_path
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.replay import replay
import yaml

DURATION_S = 10.0      # three MCAP chunks (rosbags closes one at 1 MiB uncompressed)
BAD_IMU_INDEX = 200    # the IMU message made undecodable (t = 2.00 s)
#: Estimates missing at the start: the horizon runs the default fusion lag behind the IMU.
#: IMU samples without an estimate at the start: the filter starts at the last sample of
#: its start window, and the horizon runs the fusion lag behind the IMU.
MISSING = round(EstimatorSettings.load().fusion_lag_s * 100) \
    + EstimatorSettings.load().start_window_samples - 1


def settings():
    return EstimatorSettings.load(None, {'platform_motion': 'known'})


@pytest.fixture(scope='module')
def simulated(tmp_path_factory):
    """Simulate a 10 s hover with ``tethered-ukf simulate``."""
    # conftest's short_scenario, once per module: every test here damages a copy of it.
    document = yaml.safe_load(default_config_path('hover.yaml').read_text())
    document['scenario']['ros__parameters']['duration_s'] = DURATION_S
    scenario = tmp_path_factory.mktemp('scenario') / 'hover.yaml'
    scenario.write_text(yaml.safe_dump(document))
    out = tmp_path_factory.mktemp('bags') / 'hover'
    assert cli_main(['simulate', '--quiet', '--scenario', str(scenario), '--out',
                     str(out)]) == 0
    with bag.BagReader(out) as reader:
        assert reader.end_ns - reader.start_ns == pytest.approx(DURATION_S * 1e9, rel=0.01)
    return out


@pytest.fixture(scope='module')
def clean(simulated):
    """Replay the undamaged bag."""
    result = replay(simulated, settings(), keep_estimates=True)
    assert len(result.estimates) == result.count == 1000 - MISSING and not result.problems
    return result


def copy_with(source, target, change):
    """Copy a bag message by message; ``change(topic, index on topic, data)`` -> data."""
    with bag.BagReader(source) as reader:
        topics = list(reader.topics.items())
        messages = list(reader.raw_messages())
    seen = {}
    with bag.BagWriter(target, topics) as writer:
        for topic, log_ns, _, data in messages:
            index = seen[topic] = seen.get(topic, -1) + 1
            writer.write(topic, log_ns, change(topic, index, data))
    return target


def cut(source, target, fraction):
    """Copy a bag directory with its MCAP file cut to ``fraction`` of its size."""
    shutil.copytree(source, target)
    (mcap,) = target.glob('*.mcap')
    size = mcap.stat().st_size
    with open(mcap, 'r+b') as stream:
        stream.truncate(int(size * fraction))
    return mcap, int(size * fraction)


def whole_chunk_messages(mcap, cut_at):
    """Count the messages of the chunks lying wholly before ``cut_at``, from the summary."""
    with open(mcap, 'rb') as stream:
        summary = make_reader(stream).get_summary()
        count = 0
        for chunk in summary.chunk_indexes:
            if chunk.chunk_start_offset + chunk.chunk_length > cut_at:
                continue
            for offset in chunk.message_index_offsets.values():
                stream.seek(offset + 9)          # past the opcode and the record length
                count += len(MessageIndex.read(ReadDataStream(stream)).records)
    return count, len(summary.chunk_indexes)


def run(capsys, *args):
    code = cli_main(['replay', *map(str, args), '--json'])
    captured = capsys.readouterr()
    warnings = [line for line in captured.err.splitlines() if 'warning' in line]
    return code, (json.loads(captured.out) if code == 0 else None), warnings, captured.err


def test_an_undecodable_imu_message_is_skipped_counted_and_the_replay_completes(
        simulated, clean, tmp_path, capsys):
    damaged = copy_with(simulated, tmp_path / 'bad_imu', lambda topic, i, data: data[:20] if (
        topic == '/imu/data' and i == BAD_IMU_INDEX) else data)
    out = tmp_path / 'estimates'
    code, summary, warnings, _ = run(capsys, damaged, '--out', out, '--platform', 'known')
    assert code == 0
    assert summary['bag_problems'] == {'skipped': {'/imu/data: undecodable': 1},
                                       'skipped_total': 1, 'damage': []}
    assert summary['estimates'] == 999 - MISSING
    assert warnings == ['tethered-ukf replay: warning: '
                        f'{damaged}: skipped 1 message: /imu/data undecodable x1']
    # Up to the lost sample the estimates are the undamaged replay's, and the output bag
    # holds every estimate.
    result = replay(damaged, settings())
    before = BAD_IMU_INDEX - MISSING         # the estimates of the IMU samples before it
    np.testing.assert_array_equal(result.series.state[:before], clean.series.state[:before])
    assert abs(result.series.state[-1] - clean.series.state[-1]).max() < 1e-3
    assert (out / 'metadata.yaml').is_file()
    with bag.BagReader(out) as reader:
        odom = reader.arrays('tethered_ukf/odom', bag.ODOMETRY)
    assert len(odom) == 999 - MISSING
    assert before not in (odom.stamp_ns - odom.stamp_ns[0]) // 10**7


@pytest.mark.parametrize('positions', [1, 0])
def test_a_joint_state_with_fewer_positions_than_names_is_a_counted_rejection(
        simulated, tmp_path, capsys, positions):
    def shorten(topic, i, data):
        if topic != '/tether/joint_states' or i != 150:
            return data
        msg = bag.TYPESTORE.deserialize_cdr(data, bag.JOINT_STATE)
        assert len(msg.name) == 2
        msg.position = msg.position[:positions]
        return bag.serialize(msg)

    damaged = copy_with(simulated, tmp_path / 'bad_joints', shorten)
    with bag.BagReader(damaged) as reader:
        joints = reader.read('tether/joint_states')
        problems = reader.problems
    if positions == 1:
        # Neither one per name nor empty: not a JointState; the reader skips it.
        assert len(joints) == 999
        assert problems.skipped == {('/tether/joint_states', 'inconsistent joint state'): 1}
        assert '1 position values for 2 names' in problems.first_errors[
            ('/tether/joint_states', 'inconsistent joint state')]
    else:
        # Empty positions are legal (velocities only), but give the estimator no angles.
        assert len(joints) == 1000 and not problems
        with pytest.raises(bag.RecordError, match='0 positions for 2 names') as caught:
            joints[150].positions(['tether_q1', 'tether_q2'])
        assert caught.value.reason == 'no joint positions'
    code, summary, warnings, _ = run(capsys, damaged, '--no-out')
    assert code == 0 and summary['estimates'] == 1000 - MISSING
    if positions == 1:
        assert summary['bag_problems']['skipped'] == {
            '/tether/joint_states: inconsistent joint state': 1}
        assert summary['rejected'] == {} and len(warnings) == 1
    else:
        assert summary['bag_problems']['skipped_total'] == 0 and warnings == []
        assert summary['rejected'] == {'encoders: no joint positions': 1}


@pytest.mark.parametrize('fraction', [0.5, 0.9])
def test_a_cut_mcap_is_salvaged_up_to_its_last_whole_chunk(simulated, clean, tmp_path,
                                                           capsys, fraction):
    damaged = tmp_path / 'cut'
    mcap, size = cut(simulated, damaged, fraction)
    expected, chunks = whole_chunk_messages(simulated / mcap.name, size)
    assert chunks == 3 and expected > 0
    with pytest.raises(Exception, match='magic'):        # what rosbags alone makes of it
        with AnyReader([damaged]):
            pass
    with bag.BagReader(damaged) as reader:
        assert sum(reader.message_count(t) for t in reader.topics) == expected
        assert len(reader.problems.damage) == 1
        assert f'truncated after {expected} messages' in reader.problems.damage[0]
        imu = reader.message_count('imu/data')
    out = tmp_path / 'estimates'
    code, summary, warnings, _ = run(capsys, damaged, '--out', out, '--platform', 'known')
    assert code == 0
    assert len(warnings) == 1
    assert f'{mcap.name}: truncated after {expected} messages' in warnings[0]
    assert summary['bag_problems']['damage'] == [warnings[0].split(f'{damaged}: ', 1)[1]]
    # One estimate per salvaged IMU sample, but for the fusion lag at the end (the
    # whole chunks of 1 MiB hold a few seconds of this bag each).
    assert imu > 200
    assert summary['estimates'] == pytest.approx(imu - MISSING, abs=2)
    assert summary['rms']['q1_deg'] < 0.2
    # Every estimate but those of the last instants matches the undamaged replay.
    result = replay(damaged, settings())
    n = result.count - 2
    np.testing.assert_array_equal(result.series.state[:n], clean.series.state[:n])
    with bag.BagReader(out) as reader:
        assert reader.message_count('tethered_ukf/tether') == summary['estimates']


def test_a_cut_mcap_without_its_metadata_or_as_a_file_is_salvaged_too(simulated, tmp_path):
    damaged = tmp_path / 'recording'
    mcap, size = cut(simulated, damaged, 0.9)
    expected, _ = whole_chunk_messages(simulated / mcap.name, size)
    (damaged / 'metadata.yaml').unlink()           # a recorder killed before writing it
    for path in (damaged, mcap):
        with bag.BagReader(path) as reader:
            assert len(reader.read('imu/data')) == reader.message_count('/imu/data') > 900
            assert sum(reader.message_count(t) for t in reader.topics) == expected
            assert reader.custom_data == {}


def test_nothing_readable_is_exit_status_2(simulated, tmp_path, capsys):
    damaged = tmp_path / 'cut'
    cut(simulated, damaged, 0.1)                      # inside the first chunk
    code, _, _, err = run(capsys, damaged, '--no-out')
    assert code == 2
    assert 'nothing readable' in err and 'truncated after 0 messages' in err


def test_an_interrupted_replay_leaves_a_readable_output_bag(simulated, clean, tmp_path):
    calls = []

    def progress(fraction):
        calls.append(fraction)
        if len(calls) == 2:                            # after 2000 input messages
            raise KeyboardInterrupt

    out = tmp_path / 'estimates'
    with pytest.raises(KeyboardInterrupt):
        replay(simulated, settings(), out=out, progress=progress)
    assert (out / 'metadata.yaml').is_file()
    with bag.BagReader(out) as reader:
        assert not reader.problems
        tether = reader.arrays('tethered_ukf/tether', bag.JOINT_STATE)
    # 2000 of 320 input messages a second: 6.25 s, less the start's, of estimates, each
    # the clean replay's
    assert 600 - MISSING <= len(tether) <= 630 - MISSING
    stamps = np.array([e.stamp_ns for e in clean.estimates[:len(tether)]])
    np.testing.assert_array_equal(tether.stamp_ns, stamps)
    np.testing.assert_allclose(tether['position'][:, 2],
                               [e.tether[2] for e in clean.estimates[:len(tether)]], rtol=1e-12)


def test_the_writer_finishes_the_bag_after_an_error(tmp_path):
    path = tmp_path / 'partial'
    with pytest.raises(ZeroDivisionError):
        with bag.BagWriter(path, [('/imu', bag.IMU)]) as writer:
            for i in range(3):
                writer.write('imu', i, bag.imu_message(i, 'imu', [0, 0, i], [0, 0, 9.8]))
            1 / 0
    with bag.BagReader(path) as reader:
        assert [r.angular_velocity_rad_s[2] for r in reader.read('imu')] == [0.0, 1.0, 2.0]


# ---------------------------------------------------------------------------------------
# Property tests: no bytes and no field values raise out of the record conversion.

VALID = {
    bag.IMU: bag.imu_message(5, 'imu_link', [0.1, -0.2, 0.3], [0.5, 0.6, 9.7]),
    bag.JOINT_STATE: bag.joint_state_message(5, 'base_link', ['tether_q1', 'tether_q2'],
                                             [0.1, -0.2], [0.0, 0.0]),
    bag.MAGNETIC_FIELD: bag.magnetic_field_message(5, 'mag', [2.7e-5, -1e-6, -3.4e-5]),
    bag.RANGE: bag.range_message(5, 'alt', 10.0, 0.2, 100.0),
    bag.ODOMETRY: bag.odometry_message(5, 'world', 'platform', [1, 2, 3], [1, 0, 0, 0],
                                       [0, 0, 0], [0, 0, 0]),
    bag.POSE_STAMPED: bag.pose_stamped_message(5, 'anchor', [1, 2, 3], [1, 0, 0, 0]),
    bag.CLOCK: bag.clock_message(5),
}
RECORD_TYPES = {bag.IMU: bag.ImuRecord, bag.JOINT_STATE: bag.JointStateRecord,
                bag.MAGNETIC_FIELD: bag.MagneticFieldRecord, bag.RANGE: bag.RangeRecord,
                bag.ODOMETRY: bag.OdometryRecord, bag.POSE_STAMPED: bag.PoseRecord,
                bag.CLOCK: bag.ClockRecord}
MSGTYPES = st.sampled_from(sorted(VALID))


@st.composite
def damaged_cdr(draw):
    """Draw random bytes, or a valid message's CDR cut short or partly overwritten."""
    msgtype = draw(MSGTYPES)
    return msgtype, draw(damaged_bytes(bag.serialize(VALID[msgtype])))


@hsettings(max_examples=400, deadline=None)
@given(damaged_cdr())
def test_any_bytes_give_a_record_or_a_counted_reason(case):
    msgtype, data = case
    try:
        record = bag.record_from_cdr(data, msgtype)
    except bag.RecordError as exc:
        assert exc.reason in ('undecodable', 'inconsistent joint state', 'inconsistent message')
        return
    assert isinstance(record, RECORD_TYPES[msgtype])
    if msgtype == bag.JOINT_STATE:
        try:
            assert record.positions(record.names[:2]).shape == (len(record.names[:2]),)
        except bag.RecordError as exc:
            assert exc.reason == 'no joint positions'


FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)
ARRAYS = st.lists(FLOATS, max_size=40).map(lambda v: np.array(v, dtype=np.float64))


@st.composite
def odd_messages(draw):
    """Draw a message of a supported type with random values and array sizes in fields."""
    msgtype = draw(MSGTYPES)
    msg = bag.TYPESTORE.deserialize_cdr(bag.serialize(VALID[msgtype]), msgtype)
    if hasattr(msg, 'header'):
        msg.header.stamp.sec = draw(st.integers(-2**31, 2**31 - 1))
        msg.header.stamp.nanosec = draw(st.integers(0, 2**32 - 1))
        msg.header.frame_id = draw(st.text(max_size=8))
    if msgtype == bag.IMU:
        msg.angular_velocity.x = draw(FLOATS)
        msg.linear_acceleration_covariance = draw(ARRAYS)
        msg.orientation_covariance = draw(ARRAYS)
    elif msgtype == bag.JOINT_STATE:
        msg.name = draw(st.lists(st.text(max_size=10), max_size=4))
        msg.position, msg.velocity, msg.effort = draw(ARRAYS), draw(ARRAYS), draw(ARRAYS)
    elif msgtype == bag.MAGNETIC_FIELD:
        msg.magnetic_field.z = draw(FLOATS)
        msg.magnetic_field_covariance = draw(ARRAYS)
    elif msgtype == bag.RANGE:
        msg.range, msg.min_range, msg.max_range = draw(FLOATS), draw(FLOATS), draw(FLOATS)
    elif msgtype == bag.ODOMETRY:
        msg.pose.pose.orientation.w = draw(FLOATS)
        msg.pose.covariance, msg.twist.covariance = draw(ARRAYS), draw(ARRAYS)
    elif msgtype == bag.POSE_STAMPED:
        msg.pose.position.y = draw(FLOATS)
    else:
        msg.clock.sec = draw(st.integers(-2**31, 2**31 - 1))
    return msgtype, msg


@hsettings(max_examples=400, deadline=None)
@given(odd_messages(), st.lists(st.text(max_size=10), max_size=3))
def test_any_field_values_give_a_record_or_a_counted_reason(case, wanted):
    msgtype, msg = case
    try:
        record = bag.record_from_message(msg, msgtype)
    except bag.RecordError as exc:
        assert exc.reason in ('inconsistent joint state', 'inconsistent message')
        if msgtype == bag.IMU:
            assert (msg.linear_acceleration_covariance.size != 9
                    or msg.orientation_covariance.size == 0)
        return
    assert isinstance(record, RECORD_TYPES[msgtype])
    if msgtype == bag.IMU:
        assert record.linear_acceleration_covariance.shape == (3, 3)
    if msgtype == bag.JOINT_STATE:
        assert all(a.size in (0, len(msg.name)) for a in (msg.position, msg.velocity,
                                                          msg.effort))
        try:
            assert len(record.positions(wanted)) == len(wanted)
        except bag.RecordError as exc:
            assert exc.reason in ('missing joint names', 'no joint positions')


@hsettings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(damaged_cdr(), min_size=1, max_size=4))
def test_the_reader_skips_and_counts_what_does_not_convert(cases):
    """Real bags with damaged messages between valid ones: every message is yielded or counted."""
    topics = {f'/t{i}': msgtype for i, (msgtype, _) in enumerate(cases)}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 'bag'
        with bag.BagWriter(path, list(topics.items())) as writer:
            for i, (msgtype, data) in enumerate(cases):
                writer.write(f'/t{i}', 3 * i, VALID[msgtype])
                writer.write(f'/t{i}', 3 * i + 1, data)
                writer.write(f'/t{i}', 3 * i + 2, VALID[msgtype])
        with bag.BagReader(path) as reader:
            records = list(reader.records())
            again = list(reader.records())         # counted once however often it is read
            problems = reader.problems
    assert len(records) == len(again)
    assert len(records) + problems.skipped_total == 3 * len(cases)
    # Every valid message is read; each damaged one is read or counted on its own topic.
    times = {log_ns for _, log_ns, _ in records}
    assert times >= {3 * i + k for i in range(len(cases)) for k in (0, 2)}
    for i in range(len(cases)):
        counted = sum(c for (t, _), c in problems.skipped.items() if t == f'/t{i}')
        assert (3 * i + 1 in times) + counted == 1
