"""Messages decoded a block at a time (bag.cdr.decode_doubles, BagReader.blocks) are rosbags'."""

from pathlib import Path

import numpy as np
import pytest
from tethered_ukf import bag
from tethered_ukf.bag import cdr

BAGS = Path(__file__).resolve().parents[1] / 'bags'
SHIPPED = BAGS / 'experiment1_seed1'


def _stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _doubles(msg):
    """Return the doubles of a rosbags Odometry or JointState, in their order in its CDR."""
    if hasattr(msg, 'pose'):
        p, t = msg.pose, msg.twist
        return np.concatenate((
            [p.pose.position.x, p.pose.position.y, p.pose.position.z,
             p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
             p.pose.orientation.w], p.covariance,
            [t.twist.linear.x, t.twist.linear.y, t.twist.linear.z,
             t.twist.angular.x, t.twist.angular.y, t.twist.angular.z], t.covariance))
    return np.concatenate((msg.position, msg.velocity, msg.effort))


def _assert_rosbags(block, raws, msgtype):
    assert block is not None
    messages = [bag.TYPESTORE.deserialize_cdr(r, msgtype) for r in raws]
    np.testing.assert_array_equal(block.stamp_ns, [_stamp_ns(m) for m in messages])
    assert block.stamp_ns.dtype == np.int64
    want = np.array([_doubles(m) for m in messages]).reshape(len(raws), -1)
    assert block.values.shape == want.shape and block.values.dtype == np.float64
    # bit for bit (NaNs too)
    np.testing.assert_array_equal(block.values.view(np.uint64), want.view(np.uint64))
    first = bag.record_from_cdr(raws[0], msgtype)
    assert block.record.frame_id == first.frame_id
    if msgtype == bag.JOINT_STATE:
        assert block.record.names == first.names


@pytest.mark.parametrize('topic, msgtype', [('/sim/truth/odom', bag.ODOMETRY),
                                            ('/platform/odom', bag.ODOMETRY),
                                            ('/sim/truth/tether', bag.JOINT_STATE),
                                            ('/tether/joint_states', bag.JOINT_STATE),
                                            ('/sim/truth/biases', bag.JOINT_STATE)])
def test_shipped_messages_decode_as_rosbags_does(topic, msgtype):
    with bag.BagReader(SHIPPED) as reader:
        raws = [raw for _, _, _, raw in reader.raw_messages({topic: msgtype})]
    assert len(raws) >= 50
    for start in range(0, len(raws), 997):
        _assert_rosbags(cdr.decode_doubles(raws[start:start + 997], msgtype),
                        raws[start:start + 997], msgtype)


@pytest.mark.parametrize('frame', ['', 'a', 'abc', 'abcd', 'odom_frame_x'])
@pytest.mark.parametrize('names', [(), ('',), ('a', 'bc'), ('tether_q1', '', 'tether_q3')])
def test_joint_states_of_any_strings_decode_as_rosbags_does(frame, names):
    rng = np.random.default_rng(len(frame) + 10 * len(names))
    k = len(names)
    for velocity in (True, False):
        raws = [bag.serialize(bag.joint_state_message(
            -3 + 10 ** 9 * j + 999_999_999 * (j % 2), frame, names, rng.standard_normal(k),
            rng.standard_normal(k) if velocity else (), rng.standard_normal(k)))
            for j in range(7)]
        _assert_rosbags(cdr.decode_doubles(raws, bag.JOINT_STATE), raws, bag.JOINT_STATE)


@pytest.mark.parametrize('frame, child', [('', ''), ('w', 'platform'), ('world', 'abcdefg')])
def test_odometry_of_any_frames_decodes_as_rosbags_does(frame, child):
    rng = np.random.default_rng(len(frame) * 7 + len(child))
    raws = []
    for j in range(5):
        v = rng.standard_normal(16)
        v[j] = np.nan if j == 2 else v[j]
        raws.append(bag.serialize(bag.odometry_message(
            2 ** 31 * 10 ** 9 - 10 ** 9 * j - 1, frame, child, v[:3], v[3:7], v[7:10],
            v[10:13], rng.standard_normal(36), rng.standard_normal(36))))
    _assert_rosbags(cdr.decode_doubles(raws, bag.ODOMETRY), raws, bag.ODOMETRY)


def test_other_layouts_and_encodings_are_declined():
    def joint(stamp, frame='f', names=('a', 'b'), position=(1.0, 2.0)):
        return bag.serialize(bag.joint_state_message(stamp, frame, names, position))

    same = [joint(1), joint(2)]
    assert cdr.decode_doubles(same, bag.JOINT_STATE) is not None
    # a name, a frame id of the same length, another count: not one layout
    assert cdr.decode_doubles(same + [joint(3, names=('a', 'c'))], bag.JOINT_STATE) is None
    assert cdr.decode_doubles(same + [joint(3, frame='g')], bag.JOINT_STATE) is None
    assert cdr.decode_doubles(same + [joint(3, names=('a',), position=(1.0,))],
                              bag.JOINT_STATE) is None
    # big-endian CDR (rosbags reads it; the fixed layouts are little endian): declined
    msg = bag.joint_state_message(1, 'f', ('a', 'b'), (1.0, 2.0))
    big = bytes(bag.TYPESTORE.serialize_cdr(msg, bag.JOINT_STATE, little_endian=False))
    assert big[:2] == b'\x00\x00'
    assert cdr.decode_doubles([big, big], bag.JOINT_STATE) is None
    # a damaged first message; a type without a block decoder; nothing
    assert cdr.decode_doubles([same[0][:-8]] * 2, bag.JOINT_STATE) is None
    assert cdr.decode_doubles(same, bag.IMU) is None
    assert cdr.decode_doubles([], bag.JOINT_STATE) is None


def test_blocks_are_the_records_of_each_topic():
    topics = {'/sim/truth/tether': bag.JOINT_STATE, '/sim/truth/odom': bag.ODOMETRY,
              '/altimeter': bag.RANGE}
    with bag.BagReader(SHIPPED) as reader:
        slow = {t: [] for t in topics}
        for topic, _, record in reader.records(topics):
            slow[topic].append(record)
        got = {t: [] for t in topics}
        kinds = set()
        for topic, block in reader.blocks(topics, size=1000):
            kinds.add((topic, type(block).__name__))
            got[topic].append(block)
    assert kinds == {('/sim/truth/tether', 'DoublesBlock'), ('/sim/truth/odom', 'DoublesBlock'),
                     ('/altimeter', 'list')}
    assert got['/altimeter'] and sum(got['/altimeter'], []) == slow['/altimeter']
    for topic in ('/sim/truth/tether', '/sim/truth/odom'):
        assert [len(b.stamp_ns) for b in got[topic]][:-1] == [1000] * (len(got[topic]) - 1)
        stamps = np.concatenate([b.stamp_ns for b in got[topic]])
        np.testing.assert_array_equal(stamps, [r.stamp_ns for r in slow[topic]])
    values = np.concatenate([b.values for b in got['/sim/truth/tether']])
    np.testing.assert_array_equal(values[:, :3], [r.position for r in slow['/sim/truth/tether']])
    values = np.concatenate([b.values for b in got['/sim/truth/odom']])
    np.testing.assert_array_equal(values[:, [6, 3, 4, 5]],
                                  [r.orientation_wxyz for r in slow['/sim/truth/odom']])
    np.testing.assert_array_equal(values[:, 43:46],
                                  [r.linear_velocity_m_s for r in slow['/sim/truth/odom']])


def test_a_block_with_a_damaged_message_is_read_one_by_one_and_skips_as_records(tmp_path):
    path = tmp_path / 'damaged'
    good = [bag.serialize(bag.joint_state_message(10 ** 9 * j, 'f', ('a', 'b'),
                                                  (float(j), -float(j)))) for j in range(20)]
    raws = list(good)
    raws[7] = good[7][:-9]                        # cut short: rosbags cannot read it
    raws[13] = raws[13][:20] + b'\xff' * 8 + raws[13][28:]   # a name's count out of range
    with bag.BagWriter(path, [('/joints', bag.JOINT_STATE)]) as writer:
        for j, raw in enumerate(raws):
            writer.write('/joints', 10 ** 9 * j, raw)
    with bag.BagReader(path) as reader:
        want = [r for _, _, r in reader.records({'/joints': bag.JOINT_STATE})]
        want_problems = dict(reader.problems.skipped)
    with bag.BagReader(path) as reader:
        got = list(reader.blocks({'/joints': bag.JOINT_STATE}, size=8))
        problems = dict(reader.problems.skipped)
    assert [type(b).__name__ for _, b in got] == ['list', 'list', 'DoublesBlock']
    assert sum(sum(1 for _ in b) if isinstance(b, list) else len(b.stamp_ns)
               for _, b in got) == len(want) == 18
    one_by_one = sum((b for _, b in got[:2]), [])
    assert [r.stamp_ns for r in one_by_one] == [r.stamp_ns for r in want[:14]]
    np.testing.assert_array_equal([r.position for r in one_by_one],
                                  [r.position for r in want[:14]])
    np.testing.assert_array_equal(got[2][1].stamp_ns, [r.stamp_ns for r in want[14:]])
    assert problems == want_problems and sum(problems.values()) == 2


def test_blocks_refuse_an_empty_size_and_tf_takes_an_iterator():
    from tethered_ukf.bag.tf import tf_message, Transform

    with bag.BagReader(SHIPPED) as reader:
        with pytest.raises(ValueError, match='at least 1'):
            next(reader.blocks({'/sim/truth/odom': bag.ODOMETRY}, size=0))
    transforms = [Transform(10 ** 9 + k, 'a', f'child{k}', np.arange(3.0) + k,
                            np.array([1.0, 0.0, 0.0, 0.0])) for k in range(3)]
    assert cdr.tf_cdr(iter(transforms)) == bag.serialize(tf_message(transforms))
