"""tethered_ukf.bag.cdr's hand-written CDR is rosbags' CDR, byte for byte and field by field."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from tethered_ukf import bag
from tethered_ukf.bag import cdr
from tethered_ukf.bag.records import record_from_cdr
from tethered_ukf.bag.tf import tf_message, Transform
from tethered_ukf.conversions import (estimate_cdr, estimate_cdr_with_tf, estimate_messages,
                                      estimate_transforms, Frames)
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.mounting import SampleConverter
from tethered_ukf.replay import input_topics
from tethered_ukf.scheduling import feed

BAGS = Path(__file__).resolve().parents[1] / 'bags'


def _assert_same_record(fast, slow):
    assert type(fast) is type(slow)
    for f in dataclasses.fields(slow):
        a, b = getattr(fast, f.name), getattr(slow, f.name)
        if isinstance(b, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape, f.name
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        else:
            assert type(a) is type(b) and a == b, (f.name, a, b)


@pytest.mark.parametrize('name', ['experiment1_seed1', 'experiment1_seed1_ideal'])
def test_every_message_of_the_shipped_bags_decodes_as_rosbags_decodes_it(name):
    with bag.BagReader(BAGS / name) as reader:
        typestore = reader._reader.typestore
        counts = {}
        for connection, _, raw in reader._reader.messages():
            if connection.msgtype == 'tf2_msgs/msg/TFMessage':
                # /tf is written for viewers, never read as an input: rosbags decodes it
                assert cdr.decode_record(raw, connection.msgtype) is None
                continue
            assert cdr.same_definitions(typestore, connection.msgtype)
            fast = cdr.decode_record(raw, connection.msgtype)
            assert fast is not None, connection.msgtype
            _assert_same_record(fast, record_from_cdr(raw, connection.msgtype,
                                                      reader._reader.deserialize))
            counts[connection.msgtype] = counts.get(connection.msgtype, 0) + 1
    # every input type of a replay, and the truth
    assert counts == {'sensor_msgs/msg/Imu': 5000, 'sensor_msgs/msg/JointState': 10050,
                      'sensor_msgs/msg/MagneticField': 500, 'sensor_msgs/msg/Range': 500,
                      'nav_msgs/msg/Odometry': 10000}


def _messages():
    q = [0.9, 0.1, -0.2, 0.3]
    return [
        bag.imu_message(1_700_000_000_123_456_789, 'imu_link', [0.1, -0.2, 0.3], [0.0, 0.1, 9.8],
                        [1e-6] * 3, [1e-4] * 3),
        bag.imu_message(5, 'imu', [0.1, -0.2, 0.3], [0.0, 0.1, 9.8], orientation_wxyz=q),
        bag.joint_state_message(12, 'base', ['q1', 'q2_long_name'], [0.1, -0.2]),
        bag.joint_state_message(12, '', [], []),
        bag.joint_state_message(13, 'b', ['x', 'yy', 'zzz'], [1, 2, 3], velocity=[4, 5, 6],
                                effort=[7, 8, 9]),
        bag.magnetic_field_message(14, 'mag', [2e-5, -1e-6, 4e-5], [1e-14] * 3),
        bag.range_message(15, 'alt', 10.25, 0.3, 100.0, 0.05, 0.01, 1),
        bag.range_message(16, 'alt2', float('inf'), 0.3, 100.0),
        bag.odometry_message(17, 'world', 'platform', [1, 2, 3], q, [0.1, 0.2, 0.3],
                             [0.01, 0.02, 0.03], np.arange(36.0), list(range(6))),
    ]


def test_built_messages_decode_as_rosbags_decodes_them():
    for msg in _messages():
        raw = bag.serialize(msg)
        _assert_same_record(cdr.decode_record(raw, msg.__msgtype__),
                            record_from_cdr(raw, msg.__msgtype__))


def test_bytes_rosbags_would_refuse_are_left_to_rosbags():
    # each corruption: the fast decoder declines, rosbags judges (as before: refuses here)
    for msg in _messages():
        raw = bag.serialize(msg)
        msgtype = msg.__msgtype__
        corrupt = [raw[:-1], raw[:len(raw) // 2], raw + b'\0' * 4,
                   b'\x00\x00' + raw[2:],                   # big endian
                   raw[:12] + b'\xff\xff\xff\x7f' + raw[16:]]  # frame id length
        for data in corrupt:
            assert cdr.decode_record(data, msgtype) is None
            with pytest.raises(bag.RecordError):
                record_from_cdr(data, msgtype)
        # a frame id without its terminating NUL, or not UTF-8
        n = int.from_bytes(raw[12:16], 'little')
        corrupt = [raw[:16 + n - 1] + b'\x01' + raw[16 + n:]]
        if n > 1:
            corrupt.append(raw[:16] + b'\xff' + raw[17:])
        for data in corrupt:
            assert cdr.decode_record(data, msgtype) is None
            with pytest.raises(bag.RecordError):
                record_from_cdr(data, msgtype)
        # up to three bytes of padding after the message: both take it
        _assert_same_record(cdr.decode_record(raw + b'\0\0\0', msgtype),
                            record_from_cdr(raw + b'\0\0\0', msgtype))
    assert cdr.decode_record(b'\x00\x01\x00\x00', bag.IMU) is None
    assert cdr.decode_record(bag.serialize(_messages()[0]), bag.CLOCK) is None


def test_an_inconsistent_joint_state_is_refused_as_before():
    msg = bag.joint_state_message(1, 'b', ['a', 'b'], [1.0, 2.0])
    msg.effort = np.array([1.0])
    raw = bag.TYPESTORE.serialize_cdr(msg, bag.JOINT_STATE)
    assert cdr.decode_record(raw, bag.JOINT_STATE) is None
    with pytest.raises(bag.RecordError, match='1 effort values for 2 names'):
        record_from_cdr(raw, bag.JOINT_STATE)


def test_another_definition_of_a_type_gets_no_fast_decoding():
    from rosbags.typesys import get_typestore, Stores
    humble = get_typestore(Stores.ROS2_HUMBLE)       # Range has no variance there
    assert not cdr.same_definitions(humble, bag.RANGE)
    assert cdr.same_definitions(humble, bag.IMU)
    assert not cdr.same_definitions(None, bag.IMU)
    assert not cdr.same_definitions(bag.TYPESTORE, bag.CLOCK)


@pytest.fixture(scope='module')
def estimates():
    settings = EstimatorSettings.load(overrides={'platform_motion': 'known'})
    topics = input_topics(settings)
    by_topic = {t: s for s, t in topics.items()}
    est = Estimator(settings)
    converter = SampleConverter.from_parameters(settings.parameters)
    out = []
    with bag.BagReader(BAGS / 'experiment1_seed1') as reader:
        wanted = {t: m for t, m in reader.topics.items() if t in by_topic}
        for topic, log_ns, record in reader.records(wanted):
            e = feed(est, by_topic[topic], converter.convert(est, by_topic[topic], record))
            if e is not None:
                out.append(e)
            if len(out) == 300:
                break
    return out


def test_estimate_outputs_are_the_bytes_of_their_messages(estimates):
    frames = Frames(anchor='tether_anchor', base_link='base_link_of_a_longer_name',
                    tether_names=('q1', 'q2', 'tether_length'))
    for e in estimates[::7]:
        messages = estimate_messages(e, frames)
        data = estimate_cdr(e, frames)
        assert data.keys() == messages.keys()
        for key, msg in messages.items():
            assert data[key] == bag.serialize(msg), key


def test_estimate_outputs_can_be_picked(estimates):
    e = estimates[-1]
    whole = estimate_cdr(e)
    picked = estimate_cdr(e, keys=['tether_std', 'odom'])
    assert list(picked) == ['tether_std', 'odom']
    assert picked == {k: whole[k] for k in picked}
    assert estimate_cdr(e, keys=[]) == {}
    with pytest.raises(KeyError):
        estimate_cdr(e, keys=['twist'])


def test_transforms_and_joint_states_are_the_bytes_of_their_messages():
    rng = np.random.default_rng(4)
    for k in range(1, 5):
        transforms = [Transform(10 ** 9 * j + 7, 'p' * j, 'child' * k, rng.standard_normal(3),
                                rng.standard_normal(4)) for j in range(k)]
        assert cdr.tf_cdr(transforms) == bag.serialize(tf_message(transforms))
    for names in ([], ['a'], ['ab', 'cde', 'f'], ['encoders/q1', 'encoders/q2']):
        values = rng.standard_normal(len(names))
        for effort in ((), values):
            assert cdr.joint_state_cdr(-5, 'fr', names, values, effort=effort) == \
                bag.serialize(bag.joint_state_message(-5, 'fr', names, values, effort=effort))
    with pytest.raises(ValueError, match='effort has 1 values for 2 names'):
        cdr.joint_state_cdr(0, '', ['a', 'b'], [1.0, 2.0], effort=[1.0])
    p, q = [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0]
    assert cdr.odometry_cdr(1, 'a', 'b', p, q, p, p, np.ones(6), np.eye(6)) == bag.serialize(
        bag.odometry_message(1, 'a', 'b', p, q, p, p, np.ones(6), np.eye(6)))
    with pytest.raises(ValueError, match='expected 43 values'):
        cdr.pose_with_covariance_stamped_cdr(1, 'a', p, q, np.eye(5))


@pytest.mark.parametrize('anchor, base_link, names', [
    ('', '', ('', '', '')),
    ('a', 'bc', ('q1', 'q2', 'q3')),
    ('tether_anchor', 'base_link', ('tether_q1', 'tether_q2', 'tether_q3')),
    ('anchor_of_seventeen', 'b' * 8, ('x' * 5, '', 'y' * 12)),
])
def test_estimate_layout_is_rosbags_for_any_frame_ids(estimates, anchor, base_link, names):
    # every string length modulo 4 and 8 moves the padding before the doubles
    frames = Frames(anchor, base_link, names)
    for e in estimates[::50] + estimates[-1:]:
        data, tf_data = estimate_cdr_with_tf(e, frames)
        messages = estimate_messages(e, frames)
        assert list(data) == list(messages)
        for key, msg in messages.items():
            assert data[key] == bag.serialize(msg), key
        assert tf_data == bag.serialize(tf_message(estimate_transforms(e, frames)))
        # the layout and the encoders one by one agree (the fallback)
        assert data == {k: estimate_cdr(e, frames, keys=[k])[k] for k in data}


def test_estimate_layout_declines_values_of_other_sizes():
    layout = cdr.EstimateLayout('a', 'b', ('q1', 'q2', 'q3'))
    p, q = np.arange(3.0), np.array([1.0, 0.0, 0.0, 0.0])
    whole = layout.encode(7, p, q, p, p, np.eye(6), np.eye(6), p, p)
    # a 6-entry covariance is its diagonal, as the encoders take it
    assert layout.encode(7, p, q, p, p, np.ones(6), np.ones(6), p, p) == whole
    assert whole[0] == cdr.odometry_cdr(7, 'a', 'b', p, q, p, p, np.eye(6), np.eye(6))
    assert layout.encode(7, p, q, p, p, np.eye(5), np.eye(6), p, p) is None
    assert layout.encode(7, p, q[:3], p, p, np.eye(6), np.eye(6), p, p) is None
    assert layout.encode(7, p, q, p, p, np.eye(6), np.eye(6), p[:2], p) is None
    with pytest.raises(ValueError, match='three tether names'):
        cdr.EstimateLayout('a', 'b', ('q1', 'q2'))


def test_transforms_of_cached_frame_layouts_are_rosbags_bytes():
    rng = np.random.default_rng(9)
    assert cdr.tf_cdr([]) == bag.serialize(tf_message([]))
    # the same ids again (the cached layout) with new values and stamps, and ids of every
    # length modulo 8 in between
    for parent, child in [('world', 'platform'), ('', ''), ('abc', 'abcdefgh'),
                          ('world', 'platform')]:
        for stamp in (0, 1, -1, 10 ** 9 - 1, 12 * 10 ** 9 + 5):
            transforms = [Transform(stamp, parent, child, rng.standard_normal(3),
                                    rng.standard_normal(4)),
                          Transform(stamp + 3, child, 'anchor', np.zeros(3),
                                    rng.standard_normal(4))]
            assert cdr.tf_cdr(transforms) == bag.serialize(tf_message(transforms))
    bad = Transform(0, 'a', 'b', np.zeros(2), np.ones(4))
    with pytest.raises(ValueError, match='expected 7 values, got 6'):
        cdr.tf_cdr([bad])
