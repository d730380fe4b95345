"""Bags: message <-> numpy round trips, rosbags and mcap_ros2 readings, errors, shipped bags."""

import math

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest

from tethered_ukf import bag
from tethered_ukf.cli import main
from tethered_ukf.config import default_config_path
from tethered_ukf.sim.parameters import load_sim_parameters
from tethered_ukf.sim.scenario import Scenario
from tethered_ukf.sim.sensors import SensorErrors
from tethered_ukf.sim.simulator import Simulation

SHIPPED = default_config_path('x').parent.parent / 'bags'
EPOCH_NS = 1000 * 10 ** 9
RATES = {'/imu/data': 100, '/tether/joint_states': 100, '/magnetic_field': 10,
         '/altimeter': 10, '/platform/odom': 100, '/sim/truth/odom': 100,
         '/sim/truth/tether': 100, '/sim/truth/biases': 1}
TYPES = {'/imu/data': bag.IMU, '/tether/joint_states': bag.JOINT_STATE,
         '/magnetic_field': bag.MAGNETIC_FIELD, '/altimeter': bag.RANGE,
         '/platform/odom': bag.ODOMETRY, '/sim/truth/odom': bag.ODOMETRY,
         '/sim/truth/tether': bag.JOINT_STATE, '/sim/truth/biases': bag.JOINT_STATE}


def read_ros2(path):
    """Decode an MCAP file with mcap_ros2 alone: (topic, schema name, log time, message)."""
    with open(path, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return [(c.topic, s.name, m.log_time, ros)
                for s, c, m, ros in reader.iter_decoded_messages()]


def one_of_each():
    q = np.array([0.9, 0.1, -0.3, 0.2])
    q /= np.linalg.norm(q)
    return q, [
        ('/imu', bag.imu_message(EPOCH_NS + 5, 'imu_link', [0.1, -0.2, 0.3], [0.5, 0.6, 9.7],
                                 [1e-6] * 3, np.diag([1e-3, 2e-3, 3e-3]))),
        ('/imu_oriented', bag.imu_message(EPOCH_NS + 6, 'imu_link', [0, 0, 0], [0, 0, 9.8],
                                          orientation_wxyz=q)),
        ('/joints', bag.joint_state_message(EPOCH_NS + 7, 'base_link', ['a', 'b', 'c'],
                                            [1.0, 2.0, 3.0], [0.1, 0.2, 0.3])),
        ('/mag', bag.magnetic_field_message(EPOCH_NS + 8, 'mag', [2.7e-5, -1e-6, -3.4e-5],
                                            [1.6e-13] * 3)),
        ('/range', bag.range_message(EPOCH_NS + 9, 'alt', 10.25, 0.2, 100.0, 0.35, 0.01)),
        ('/range_far', bag.range_message(EPOCH_NS + 10, 'alt', math.inf, 0.2, 100.0)),
        ('/odom', bag.odometry_message(EPOCH_NS + 11, 'world', 'platform', [1.0, 2.0, 3.0], q,
                                       [0.5, -0.5, 0.1], [0.01, 0.02, 0.03], [1.0] * 6)),
        ('/pose', bag.pose_stamped_message(EPOCH_NS + 12, 'tether_anchor', [4, 5, 6], q)),
        ('/clock', bag.clock_message(EPOCH_NS + 13)),
    ]


def test_every_message_type_round_trips_with_rosbags_and_mcap_ros2(tmp_path):
    q, messages = one_of_each()
    path = tmp_path / 'types'
    with bag.BagWriter(path, [(t, m.__msgtype__) for t, m in messages]) as writer:
        for topic, msg in messages:
            stamp = getattr(getattr(msg, 'header', None), 'stamp', None) or msg.clock
            writer.write(topic, stamp.sec * 10 ** 9 + stamp.nanosec, msg)
    with bag.BagReader(path) as reader:
        records = {t: r for t, _, r in reader.records()}
    imu = records['/imu']
    assert imu.stamp_ns == EPOCH_NS + 5 and imu.frame_id == 'imu_link'
    np.testing.assert_array_equal(imu.angular_velocity_rad_s, [0.1, -0.2, 0.3])
    np.testing.assert_array_equal(imu.linear_acceleration_m_s2, [0.5, 0.6, 9.7])
    assert imu.orientation_wxyz is None
    np.testing.assert_array_equal(np.diag(imu.linear_acceleration_covariance), [1e-3, 2e-3, 3e-3])
    np.testing.assert_allclose(records['/imu_oriented'].orientation_wxyz, q)
    joints = records['/joints']
    assert joints.names == ('a', 'b', 'c') and joints.as_dict() == {'a': 1, 'b': 2, 'c': 3}
    np.testing.assert_array_equal(joints.positions(['c', 'a']), [3.0, 1.0])
    np.testing.assert_array_equal(joints.velocity, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(records['/mag'].field_T, [2.7e-5, -1e-6, -3.4e-5])
    assert records['/range'].range_m == pytest.approx(10.25) and records['/range'].valid
    assert records['/range_far'].range_m == math.inf and not records['/range_far'].valid
    odom = records['/odom']
    assert (odom.frame_id, odom.child_frame_id) == ('world', 'platform')
    np.testing.assert_allclose(odom.orientation_wxyz, q)
    np.testing.assert_array_equal(odom.linear_velocity_m_s, [0.5, -0.5, 0.1])
    np.testing.assert_array_equal(np.diag(odom.pose_covariance), [1.0] * 6)
    np.testing.assert_array_equal(records['/pose'].position_m, [4, 5, 6])
    assert records['/clock'].stamp_ns == EPOCH_NS + 13

    # An independent reader sees ROS's x, y, z, w order and the -1 "no orientation" flag.
    ros = {topic: msg for topic, _, _, msg in read_ros2(path / 'types.mcap')}
    o = ros['/imu_oriented'].orientation
    np.testing.assert_allclose([o.x, o.y, o.z, o.w], [q[1], q[2], q[3], q[0]])
    assert ros['/imu'].orientation_covariance[0] == -1.0
    assert ros['/pose'].header.frame_id == 'tether_anchor'
    assert ros['/clock'].clock.sec == 1000 and ros['/clock'].clock.nanosec == 13


def test_reader_errors_name_what_is_wrong(tmp_path):
    _, messages = one_of_each()
    path = tmp_path / 'few'
    with bag.BagWriter(path, [('/imu', bag.IMU), ('/joints', bag.JOINT_STATE)]) as writer:
        writer.write('imu', EPOCH_NS, messages[0][1])
        writer.write('joints', EPOCH_NS, messages[2][1])
        with pytest.raises(bag.BagError, match="'/nope' was not declared"):
            writer.write('nope', EPOCH_NS, messages[0][1])
    with bag.BagReader(path) as reader:
        with pytest.raises(bag.BagError, match=r"no topic '/altimeter'; it has: /imu \("):
            reader.require({'altimeter': bag.RANGE})
        with pytest.raises(bag.BagError, match=r"'/imu' .* has type sensor_msgs/msg/Imu, "
                                               r'expected sensor_msgs/msg/Range'):
            list(reader.records({'/imu': bag.RANGE}))
        with pytest.raises(bag.BagError, match="no entry 'tether_q1'"):
            reader.read('joints')[0].positions(['tether_q1'])
    with pytest.raises(bag.BagError, match='no bag at'):
        bag.BagReader(tmp_path / 'missing')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(bag.BagError, match='not a rosbag2 directory'):
        bag.BagReader(tmp_path / 'empty')
    with pytest.raises(bag.BagError, match='exists already'):
        bag.BagWriter(path, [])


@pytest.fixture(scope='module')
def simulated(tmp_path_factory):
    scenario = tmp_path_factory.mktemp('scenario') / 'steps.yaml'
    scenario.write_text(default_config_path('experiment1.yaml').read_text()
                        .replace('duration_s: 50.0', 'duration_s: 6.0')
                        .replace('step_times_s: [5.0, 15.0, 25.0]', 'step_times_s: [1, 2, 3]')
                        .replace('times_s: [5.0, 15.0]', 'times_s: [1.0, 3.0]'))
    out = tmp_path_factory.mktemp('bags') / 'steps'
    assert main(['simulate', '--quiet', '--scenario', str(scenario), '--seed', '4',
                 '--out', str(out)]) == 0
    return out


def test_simulated_bag_counts_rates_and_stamps(simulated):
    with bag.BagReader(simulated) as reader:
        # the inputs and the truth, and /tf (test_tf.py reads it)
        assert reader.topics == {**TYPES, '/tf': 'tf2_msgs/msg/TFMessage'}
        for topic, rate in RATES.items():
            arrays = reader.arrays(topic)
            assert len(arrays) == 6 * rate, topic
            np.testing.assert_array_equal(arrays.stamp_ns, arrays.log_time_ns)
            assert arrays.stamp_ns[0] == EPOCH_NS
            assert set(np.diff(arrays.stamp_ns)) == {10 ** 9 // rate}, topic
        imu = reader.arrays('imu/data', bag.IMU)
        truth = reader.arrays('sim/truth/odom', bag.ODOMETRY)
        mag = reader.arrays('magnetic_field', bag.MAGNETIC_FIELD)
        np.testing.assert_array_equal(imu.stamp_ns, truth.stamp_ns)
        np.testing.assert_array_equal(mag.stamp_ns, imu.stamp_ns[::10])
        assert imu.frame_id == 'imu_link' and truth.frame_id == 'tether_anchor'
        assert reader.start_ns == EPOCH_NS and reader.end_ns == EPOCH_NS + 5_990_000_000
        tether = reader.arrays('sim/truth/tether')
        assert tether.names == ('tether_q1', 'tether_q2', 'tether_q3')
        np.testing.assert_allclose(tether['position'][0], [0.0, 0.0, 10.0], atol=1e-12)
        # The truth pose is HO from the anchor: 10 m of tether plus d = 0.3 m, at first.
        np.testing.assert_allclose(truth['position_m'][0], [0.0, 0.0, 10.3], atol=1e-12)
        assert reader.message_count('/altimeter') == 60 and reader.message_count('x') == 0
    with open(simulated / 'steps.mcap', 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}


def test_mcap_ros2_reads_the_same_data_independently(simulated):
    ros, schemas = {}, {}
    for topic, schema, _, msg in read_ros2(simulated / 'steps.mcap'):
        ros.setdefault(topic, []).append(msg)
        schemas[topic] = schema
    # /tf: the platform chain and the truth body at each 100 Hz tick
    assert {t: len(v) for t, v in ros.items()} == {
        **{t: 6 * r for t, r in RATES.items()}, '/tf': 2 * 600}
    assert schemas == {**TYPES, '/tf': 'tf2_msgs/msg/TFMessage'}
    assert {t.child_frame_id for m in ros['/tf'] for t in m.transforms} == {
        'platform', 'tether_anchor', 'base_link_truth'}
    with bag.BagReader(simulated) as reader:
        imu = reader.arrays('imu/data')
        alt = reader.arrays('altimeter')
        odom = reader.arrays('platform/odom')
        joints = reader.arrays('tether/joint_states')
    accel = np.array([[m.linear_acceleration.x, m.linear_acceleration.y,
                       m.linear_acceleration.z] for m in ros['/imu/data']])
    np.testing.assert_array_equal(accel, imu['linear_acceleration_m_s2'])
    assert accel[:, 2].mean() == pytest.approx(9.81, abs=0.2)
    ranges = np.array([m.range for m in ros['/altimeter']])
    np.testing.assert_allclose(ranges, alt['range_m'], rtol=1e-7)     # float32 on the wire
    assert ros['/altimeter'][0].min_range == pytest.approx(0.2)
    stamps = np.array([m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec
                       for m in ros['/platform/odom']])
    np.testing.assert_array_equal(stamps, odom.stamp_ns)
    x = np.array([m.pose.pose.position.x for m in ros['/platform/odom']])
    np.testing.assert_array_equal(x, odom['position_m'][:, 0])
    assert x[-1] == pytest.approx(2.0)                               # the first 2 m step
    names = {tuple(m.name) for m in ros['/tether/joint_states']}
    assert names == {('tether_q1', 'tether_q2')}
    np.testing.assert_array_equal([m.position[0] for m in ros['/tether/joint_states']],
                                  joints['position'][:, 0])


def test_arrays_stacked_in_chunks_equal_one_stack(simulated, tmp_path, monkeypatch):
    """``arrays`` stacks a few thousand records at a time; the chunks join seamlessly."""
    with bag.BagReader(simulated) as reader:
        whole = {topic: reader.arrays(topic) for topic in RATES}
        monkeypatch.setattr(bag.reader, '_ARRAYS_CHUNK', 7)
        for topic, expected in whole.items():
            chunked = reader.arrays(topic)
            assert len(chunked) == len(expected) == 6 * RATES[topic], topic
            np.testing.assert_array_equal(chunked.stamp_ns, expected.stamp_ns)
            np.testing.assert_array_equal(chunked.log_time_ns, expected.log_time_ns)
            assert chunked.fields.keys() == expected.fields.keys()
            for name, values in expected.fields.items():
                np.testing.assert_array_equal(chunked[name], values, err_msg=name)
            assert (chunked.names, chunked.frame_id) == (expected.names, expected.frame_id)
    # A joint renamed in a later chunk is refused with its index in the topic.
    path = tmp_path / 'renamed'
    with bag.BagWriter(path, [('/joints', bag.JOINT_STATE)]) as writer:
        for i in range(12):
            names = ['a', 'b'] if i != 9 else ['a', 'c']
            writer.write('joints', EPOCH_NS + i, bag.joint_state_message(
                EPOCH_NS + i, 'base_link', names, [1.0, 2.0]))
    with bag.BagReader(path) as reader:
        with pytest.raises(bag.BagError, match=r"message 9 has entries \('a', 'c'\), the "
                                               r"first had \('a', 'b'\)"):
            reader.arrays('joints')


def test_records_come_in_log_time_order(simulated):
    with bag.BagReader(simulated) as reader:
        times = [t for _, t, _ in reader.records(['imu/data', 'altimeter', 'magnetic_field'])]
    assert len(times) == 600 + 60 + 60 and times == sorted(times)


@pytest.mark.parametrize('name, ideal', [('experiment1_seed1', False),
                                         ('experiment1_seed1_ideal', True)])
def test_shipped_bags_are_what_the_command_makes(name, ideal):
    path = SHIPPED / name
    size = sum(f.stat().st_size for f in path.iterdir())
    assert 0.5e6 < size < 8e6
    with bag.BagReader(path) as reader:
        # Made again with /tf (the platform chain and the truth body at each tick) when
        # simulated bags gained it; their other topics stayed bit-identical.
        assert reader.topics == {**TYPES, '/tf': 'tf2_msgs/msg/TFMessage'}
        assert {t: reader.message_count(t) for t in reader.topics} == {
            **{t: 50 * r for t, r in RATES.items()}, '/tf': 2 * 50 * 100}
        meta = reader.custom_data
        errors = SensorErrors.from_named(reader.read('sim/truth/biases')[0].as_dict())
        imu = reader.arrays('imu/data')
        truth = reader.arrays('sim/truth/tether')
    assert meta['tethered_ukf.sim.scenario'] == 'experiment1'
    assert meta['tethered_ukf.sim.seed'] == '1'
    assert meta['tethered_ukf.sim.ideal_sensors'] == str(ideal).lower()
    # The same command today gives the same run: errors, sensors and truth.
    sim = Simulation(load_sim_parameters(), Scenario.load('experiment1', {'duration_s': 2.0}),
                     seed=1, ideal_sensors=ideal)
    for mine, shipped in zip(sim.errors.named(), errors.named()):
        assert mine[1] == pytest.approx(shipped[1], rel=1e-12, abs=1e-300), mine[0]
    run = sim.run()
    np.testing.assert_allclose(imu['linear_acceleration_m_s2'][:200],
                               run.readings['imu'].values[:, 3:], rtol=0, atol=1e-9)
    np.testing.assert_allclose(truth['position'][:200, 0], run.tether.q1_rad, atol=1e-12)
