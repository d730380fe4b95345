"""TF in bags: the replay's and the simulator's /tf and /tf_static, read back with rosbags."""

from collections import defaultdict

import numpy as np
import pytest
from tethered_ukf import bag
from tethered_ukf import quaternion as quat
from tethered_ukf.bag.tf import TF_MESSAGE, transform_from_message
from tethered_ukf.commands.evaluate import simulate_seed
from tethered_ukf.config import ESTIMATOR_PARAMS, load_parameters
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.mounting import sensor_transforms
from tethered_ukf.replay import replay

DURATION_S = 5.0


def transforms(path, topic):
    """Return (log_ns, Transform) of every TransformStamped of a TF topic, in log order."""
    out = []
    with bag.BagReader(path) as reader:
        for _, log_ns, msgtype, data in reader.raw_messages({topic: TF_MESSAGE}):
            msg = bag.TYPESTORE.deserialize_cdr(data, msgtype)
            out += [(log_ns, transform_from_message(t)) for t in msg.transforms]
    return out


def by_edge(items):
    """Return the transforms grouped by (parent, child)."""
    edges = defaultdict(list)
    for _, t in items:
        edges[(t.parent, t.child)].append(t)
    return edges


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """Return a 5 s experiment-1 bag and its replays, platform known and unknown."""
    root = tmp_path_factory.mktemp('tf')
    sim = simulate_seed('experiment1', 1, False, [], DURATION_S, str(root / 'sim'))
    out = {'sim': sim}
    for mode in ('known', 'unknown'):
        settings = EstimatorSettings.from_parameters(
            load_parameters(ESTIMATOR_PARAMS, overrides={'platform_motion': mode}))
        out[mode] = str(root / mode)
        replay(sim, settings, out=out[mode])
    return out


def test_replay_tf_is_the_estimated_pose(runs):
    edges = by_edge(transforms(runs['known'], '/tf'))
    with bag.BagReader(runs['known']) as reader:
        odom = [r for _, _, r in reader.records({'/tethered_ukf/odom': bag.ODOMETRY})]
    body = edges[('tether_anchor', 'base_link')]
    assert len(body) == len(odom) > 440           # 5 s, less the start window and the lag
    for t, r in zip(body, odom):
        assert t.stamp_ns == r.stamp_ns
        np.testing.assert_array_equal(t.translation_m, r.position_m)
        np.testing.assert_array_equal(t.rotation_wxyz, r.orientation_wxyz)
    # hovering 10 m above the anchor, level
    assert body[-1].translation_m[2] == pytest.approx(10.0 + 0.3, abs=0.1)


def test_replay_tf_has_the_platform_chain_when_the_platform_is_known(runs):
    edges = by_edge(transforms(runs['known'], '/tf'))
    with bag.BagReader(runs['sim']) as reader:
        platform = [r for _, _, r in reader.records({'/platform/odom': bag.ODOMETRY})]
    world = edges[('world', 'platform')]
    anchor = edges[('platform', 'tether_anchor')]
    assert len(world) == len(anchor) == len(platform) == int(DURATION_S * 100)
    for w, a, r in zip(world, anchor, platform):
        assert w.stamp_ns == a.stamp_ns == r.stamp_ns
        np.testing.assert_allclose(w.translation_m, r.position_m, atol=1e-12)
        np.testing.assert_array_equal(a.translation_m, np.zeros(3))
        # world -> platform -> tether_anchor: the anchor keeps the world's ENU axes
        np.testing.assert_allclose(quat.multiply(w.rotation_wxyz, a.rotation_wxyz),
                                   [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    # unknown platform motion: the platform odometry is not read, so no chain
    unknown = by_edge(transforms(runs['unknown'], '/tf'))
    assert set(unknown) == {('tether_anchor', 'base_link')}


def test_replay_tf_static_gives_the_sensor_frames(runs):
    static = transforms(runs['known'], '/tf_static')
    with bag.BagReader(runs['known']) as reader:
        start = reader.start_ns
        assert reader.offered_qos('/tf_static')[0].durability.name == 'TRANSIENT_LOCAL'
    edges = {(t.parent, t.child): t for _, t in static}
    assert set(edges) == {('base_link', 'imu_link'), ('base_link', 'magnetometer_link'),
                          ('base_link', 'altimeter_link')}
    assert all(t.stamp_ns == start for t in edges.values())
    imu = edges[('base_link', 'imu_link')]
    np.testing.assert_allclose(imu.translation_m, [0.05, 0.0, 0.10])
    np.testing.assert_allclose(imu.rotation_wxyz, [1.0, 0.0, 0.0, 0.0])
    altimeter = edges[('base_link', 'altimeter_link')]
    # PA: 0.25 m ahead and 0.05 m above the joint, which is 0.30 m below HO
    np.testing.assert_allclose(altimeter.translation_m, [0.25, 0.0, -0.25])
    # its x axis (the Range beam) points down
    np.testing.assert_allclose(quat.rotate(altimeter.rotation_wxyz, [1.0, 0.0, 0.0]),
                               [0.0, 0.0, -1.0], atol=1e-15)


def test_sensor_transforms_follow_the_mounting():
    values = load_parameters(ESTIMATOR_PARAMS, overrides={
        'mounting.imu_rpy_deg': [180.0, 0.0, 0.0],
        'mounting.magnetometer_rpy_deg': [0.0, 0.0, 90.0], 'frames.imu': 'px4_imu'})
    imu, mag, _ = sensor_transforms(values, 7)
    assert (imu.parent, imu.child, imu.stamp_ns) == ('base_link', 'px4_imu', 7)
    np.testing.assert_allclose(imu.rotation_wxyz, [0.0, 1.0, 0.0, 0.0], atol=1e-16)
    # a magnetometer turned 90 deg left: its x axis along base_link's y
    np.testing.assert_allclose(quat.rotate(mag.rotation_wxyz, [1.0, 0.0, 0.0]),
                               [0.0, 1.0, 0.0], atol=1e-15)


def test_simulated_bag_tf_is_the_truth(runs):
    edges = by_edge(transforms(runs['sim'], '/tf'))
    # the truth's body frame is not base_link: the estimator's TF owns that one
    assert set(edges) == {('world', 'platform'), ('platform', 'tether_anchor'),
                          ('tether_anchor', 'base_link_truth')}
    with bag.BagReader(runs['sim']) as reader:
        truth = [r for _, _, r in reader.records({'/sim/truth/odom': bag.ODOMETRY})]
    body = edges[('tether_anchor', 'base_link_truth')]
    assert len(body) == len(truth) == int(DURATION_S * 100)
    for t, r in zip(body, truth):
        assert t.stamp_ns == r.stamp_ns
        np.testing.assert_array_equal(t.translation_m, r.position_m)
        np.testing.assert_array_equal(t.rotation_wxyz, r.orientation_wxyz)


def test_live_transform_messages_carry_the_estimate(runs):
    # What estimator_node gives tf2_ros's broadcaster (tf2_ros is not installable from
    # PyPI, so the broadcast itself is checked on a Jazzy install only).
    estimator_node = pytest.importorskip('tethered_ukf.nodes.estimator_node')
    from tethered_ukf.conversions import estimate_transforms, Frames
    result = replay(runs['sim'], EstimatorSettings.load(), keep_estimates=True)
    estimate = result.estimates[-1]
    msg = estimator_node.transform_stamped(
        estimate_transforms(estimate, Frames('anchor_x', 'body_x'))[0])
    assert type(msg).__module__.startswith('geometry_msgs')
    assert (msg.header.frame_id, msg.child_frame_id) == ('anchor_x', 'body_x')
    assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == estimate.stamp_ns
    t, r = msg.transform.translation, msg.transform.rotation
    np.testing.assert_array_equal([t.x, t.y, t.z], estimate.position_enu_m)
    np.testing.assert_array_equal([r.w, r.x, r.y, r.z], estimate.quaternion)
    # the round trip through the rclpy message is exact
    back = transform_from_message(msg)
    np.testing.assert_array_equal(back.rotation_wxyz, estimate.quaternion)


def test_replay_outputs_the_pose_covariance_and_the_tether_sigmas(runs):
    # Beside the TF: PoseWithCovarianceStamped and the tether's standard deviations in a
    # Vector3Stamped; the JointState has the inputs' and the truth's joint names.
    def messages(reader, topic, msgtype):
        return [bag.TYPESTORE.deserialize_cdr(data, t)
                for _, _, t, data in reader.raw_messages({topic: msgtype})]

    with bag.BagReader(runs['known']) as reader:
        odom = [r for _, _, r in reader.records({'/tethered_ukf/odom': bag.ODOMETRY})]
        tether = [r for _, _, r in reader.records({'/tethered_ukf/tether': bag.JOINT_STATE})]
        pose = messages(reader, '/tethered_ukf/pose_with_covariance',
                        bag.POSE_WITH_COVARIANCE_STAMPED)
        sigma = messages(reader, '/tethered_ukf/tether_std', bag.VECTOR3_STAMPED)
    with bag.BagReader(runs['sim']) as reader:
        truth_names = next(iter(reader.records(
            {'/sim/truth/tether': bag.JOINT_STATE})))[2].names
        input_names = next(iter(reader.records(
            {'/tether/joint_states': bag.JOINT_STATE})))[2].names
    assert len(pose) == len(sigma) == len(odom) == len(tether)
    assert tether[0].names == truth_names == ('tether_q1', 'tether_q2', 'tether_q3')
    assert input_names == truth_names[:2]
    for o, j, p, s in zip(odom, tether, pose, sigma):
        assert p.header.frame_id == 'tether_anchor' and s.header.frame_id == 'base_link'
        assert (p.header.stamp.sec * 10**9 + p.header.stamp.nanosec == o.stamp_ns
                == s.header.stamp.sec * 10**9 + s.header.stamp.nanosec)
        np.testing.assert_array_equal(p.pose.covariance.reshape(6, 6), o.pose_covariance)
        np.testing.assert_array_equal([p.pose.pose.position.x, p.pose.pose.position.y,
                                       p.pose.pose.position.z], o.position_m)
        np.testing.assert_array_equal([s.vector.x, s.vector.y, s.vector.z], j.effort)
    # sigma(q3) shrinks as the altimeter is fused: 0.09 m at the first estimate (the start
    # window's samples), 0.04 m after 8 s
    assert sigma[-1].vector.z < 0.06 < sigma[0].vector.z
