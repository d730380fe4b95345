"""estimator_node in-process: the node and a driver in one executor, over real Fast DDS."""

from collections import deque
import dataclasses
import math
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy

from tethered_ukf import bag
from tethered_ukf import quaternion as quat
from tethered_ukf.config import ConfigError, default_config_path, ESTIMATOR_PARAMS, \
    load_parameters
from tethered_ukf.conversions import sample_from_record
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.nodes.common import make_executor, message_class, sensor_qos
from tethered_ukf.nodes.estimator_node import EstimatorNode
from tethered_ukf.replay import replay
from tethered_ukf.scheduling import feed

SHIPPED = default_config_path('x').parent.parent / 'bags' / 'experiment1_seed1'
INPUTS = {'/imu/data': 'imu', '/tether/joint_states': 'encoders',
          '/magnetic_field': 'magnetometer', '/altimeter': 'altimeter',
          '/platform/odom': 'platform'}
TYPES = {'/imu/data': bag.IMU, '/tether/joint_states': bag.JOINT_STATE,
         '/magnetic_field': bag.MAGNETIC_FIELD, '/altimeter': bag.RANGE,
         '/platform/odom': bag.ODOMETRY}
SECONDS = 8.0
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
#: Estimates missing at the start: the horizon runs the default fusion lag behind the IMU.
#: IMU samples without an estimate at the start: the filter starts at the last sample of
#: its start window, and the horizon runs the fusion lag behind the IMU.
MISSING = round(EstimatorSettings.load().fusion_lag_s * 100) \
    + EstimatorSettings.load().start_window_samples - 1


@pytest.fixture(scope='module')
def flight(tmp_path_factory):
    """Cut the shipped bag to its first seconds: the ticks, their replay and the truth."""
    path = tmp_path_factory.mktemp('flight') / 'first_seconds'
    ticks = {}
    with bag.BagReader(SHIPPED) as reader:
        topics = [(t, m, 'sensor') for t, m in reader.topics.items()]
        stop = reader.start_ns + int(SECONDS * 1e9)
        with bag.BagWriter(path, topics) as writer:
            for topic, log_ns, msgtype, data in reader.raw_messages(stop_ns=stop):
                writer.write(topic, log_ns, data)
                if topic in INPUTS:
                    ticks.setdefault(log_ns, []).append((topic, msgtype, data))
        truth = {int(r.stamp_ns): r for r in reader.read('/sim/truth/tether')
                 if r.stamp_ns < stop}
    return {'ticks': sorted(ticks.items()),
            'replay': replay(path, EstimatorSettings.load(), keep_estimates=True),
            'truth': truth}


def sample(topic, msgtype, data):
    """Convert as the node does."""
    msg = bag.TYPESTORE.deserialize_cdr(data, msgtype)
    return sample_from_record(INPUTS[topic], bag.record_from_message(msg, msgtype))


def tethers(estimates):
    return np.array([e.tether for e in estimates]), np.array([e.quaternion for e in estimates])


def test_a_lagging_executor_still_gives_the_replay_estimates(flight):
    # An executor that falls behind takes one message per topic and turn, so the 10 Hz
    # topics run ahead of the 100 Hz ones. Fed as they arrive (the node's rule), the
    # fusion horizon puts them back in stamp order: the replay's estimates, bit for bit.
    rng = np.random.default_rng(7)
    est = Estimator(EstimatorSettings.load())
    pending = {topic: deque() for topic in INPUTS}
    out = []

    def deliver(item):
        topic = item[0]
        estimate = feed(est, INPUTS[topic], sample(*item))
        if estimate is not None:
            out.append(estimate)

    for log_ns, messages in flight['ticks']:
        for topic, msgtype, data in messages:
            pending[topic].append((topic, msgtype, data))
        if rng.random() < 0.4:
            continue                                  # busy: the DDS queues fill
        for _ in range(rng.integers(1, 3)):           # one message per topic and turn
            for topic in INPUTS:
                if pending[topic]:
                    deliver(pending[topic].popleft())
    while any(pending.values()):                      # the executor catches up, as before
        for topic in INPUTS:
            if pending[topic]:
                deliver(pending[topic].popleft())
    expected = flight['replay'].estimates
    assert len(out) == len(expected) == int(SECONDS * 100) - MISSING
    assert sum(n for (_, reason), n in est.rejected.items() if reason == 'late') == 0
    got, want = tethers(out), tethers(expected)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


class Harness:
    """The node under test and a driver node publishing the flight, in one executor."""

    def __init__(self, overrides=(), args=None, outputs=None, namespace=''):
        """``namespace``: the node's (its relative topics under it), apart from another's."""
        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=args)
        self.node = EstimatorNode(context=self.context, namespace=namespace or None,
                                  parameter_overrides=[Parameter('use_sim_time', value=True),
                                                       *overrides])
        self.namespace = namespace
        self.driver = rclpy.create_node('driver', context=self.context)
        # the executor the node spins on when run (its executor parameter)
        self.executor = make_executor(self.node.values['executor'], context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.driver)
        self.pubs = {t: self.driver.create_publisher(
            message_class(m), namespace + t,
            RELIABLE if t == '/platform/odom' else sensor_qos()) for t, m in TYPES.items()}
        self.clock = self.driver.create_publisher(message_class(bag.CLOCK), '/clock', RELIABLE)
        self.received = {k: [] for k in ('odom', 'pose', 'tether', 'pose_cov', 'tether_std',
                                         'diagnostics')}
        for key, topic, msgtype in (('odom', '/tethered_ukf/odom', bag.ODOMETRY),
                                    ('pose', '/tethered_ukf/pose', bag.POSE_STAMPED),
                                    ('tether', '/tethered_ukf/tether', bag.JOINT_STATE),
                                    ('pose_cov', '/tethered_ukf/pose_with_covariance',
                                     bag.POSE_WITH_COVARIANCE_STAMPED),
                                    ('tether_std', '/tethered_ukf/tether_std',
                                     bag.VECTOR3_STAMPED),
                                    ('diagnostics', '/diagnostics',
                                     'diagnostic_msgs/msg/DiagnosticArray')):
            if outputs is None or key in outputs:
                self.subscribe(key, topic if key == 'diagnostics' else namespace + topic,
                               msgtype)
        self.spin_until(lambda: all(p.get_subscription_count() for p in self.pubs.values()),
                        10.0)

    def subscribe(self, key, topic, msgtype):
        """Subscribe to an output; wait (10 s at most) until the node's publisher sees it."""
        self.driver.create_subscription(message_class(msgtype), topic,
                                        self.received[key].append, RELIABLE)
        publisher = getattr(self.node, '_outputs', {}).get(key.replace('pose_cov',
                                                                       'pose_with_covariance'))
        if publisher is not None:
            self.spin_until(publisher.get_subscription_count, 10.0)

    def spin_until(self, done, timeout_s):
        steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
        end = steady.now().nanoseconds + timeout_s * 1e9
        while not done() and steady.now().nanoseconds < end:
            self.executor.spin_once(timeout_sec=0.001)
        return done()

    def play(self, ticks, period_s=0.0025):
        """
        Publish each tick (its /clock first) every ``period_s`` of wall time.

        A tick is published only once the node has received the IMU messages before it
        (waiting on counts, 10 s at most): on a loaded machine the best-effort queues
        would otherwise overflow, and these tests are about what the node computes.
        """
        steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
        next_ns = steady.now().nanoseconds
        imu = self.node.inputs['imu']
        sent = imu.received
        for log_ns, messages in ticks:
            self.spin_until(lambda: imu.received >= sent, 10.0)
            self.clock.publish(bag.serialize(bag.clock_message(log_ns)))
            for topic, _, data in messages:
                self.pubs[topic].publish(data)
                sent += topic == '/imu/data'
            next_ns += int(period_s * 1e9)
            # One timeout for every call: rclpy drops its ready list when the arguments change.
            while steady.now().nanoseconds < next_ns:
                self.executor.spin_once(timeout_sec=0.001)

    def set_parameters(self, *params):
        client = AsyncParameterClient(self.driver, 'estimator_node')
        assert client.wait_for_services(timeout_sec=10.0)
        future = client.set_parameters(list(params))
        assert self.spin_until(future.done, 10.0)
        return future.result().results

    def filter_statuses(self):
        return [s for m in self.received['diagnostics'] for s in m.status
                if s.name.endswith(': filter') and s.hardware_id == self.hardware_id]

    @property
    def hardware_id(self):
        """Return what this node's statuses carry (/diagnostics is every node's)."""
        return self.node.get_fully_qualified_name()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.driver.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture(scope='module')
def live(flight):
    """Start a harness and play the first 6 s of the flight."""
    harness = Harness()
    harness.play(flight['ticks'][:600])
    # tether_std is the last of each estimate's messages
    harness.spin_until(lambda: len(harness.received['tether_std']) >= 600 - MISSING, 60.0)
    yield harness
    harness.close()


def stamp_ns(msg):
    return msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec


def matrix(covariance):
    return np.asarray(covariance, dtype=float).reshape(6, 6)


@pytest.mark.ros
def test_one_estimate_per_imu_sample_with_consistent_stamps_frames_and_covariances(live, flight):
    imu = [n for n, msgs in flight['ticks'][:600] if any(t == '/imu/data' for t, _, _ in msgs)]
    odom, pose, tether, pose_cov, tether_std = (
        live.received[k] for k in ('odom', 'pose', 'tether', 'pose_cov', 'tether_std'))
    assert len(tether) == len(odom) == len(pose) == len(imu) - MISSING == 600 - MISSING
    assert len(pose_cov) == len(tether_std) == len(odom)
    stamps = [stamp_ns(m) for m in tether]
    # the data each estimate describes: every IMU sample once the horizon, a lag behind,
    # initialised the filter
    assert stamps == imu[MISSING:]
    assert [stamp_ns(m) for m in odom] == stamps == [stamp_ns(m) for m in pose]
    assert set(np.diff(stamps)) == {10 ** 7}          # 100 Hz
    for o, p, j, pc, sd in zip(odom, pose, tether, pose_cov, tether_std):
        assert (o.header.frame_id, o.child_frame_id) == ('tether_anchor', 'base_link')
        assert p.header.frame_id == 'tether_anchor' and p.pose == o.pose.pose
        assert pc.header == o.header and pc.pose == o.pose
        # the inputs' and the truth's names
        assert j.header.frame_id == 'base_link'
        assert list(j.name) == ['tether_q1', 'tether_q2', 'tether_q3']
        assert len(j.effort) == 3 and min(j.effort) > 0.0
        assert sd.header == j.header
        assert [sd.vector.x, sd.vector.y, sd.vector.z] == list(j.effort)
        for cov in (matrix(o.pose.covariance), matrix(o.twist.covariance)):
            scale = np.abs(cov).max()
            assert np.abs(cov - cov.T).max() <= 1e-12 * scale
            assert np.linalg.eigvalsh(cov).min() >= -1e-12 * scale
            assert (np.diag(cov) > 0).all()
    # Position in the pose is the tether's geometry: about q3 + d = 10.3 m above the anchor.
    assert odom[-1].pose.pose.position.z == pytest.approx(10.3, abs=0.05)
    # q3's standard deviation shrinks: 0.09 m at the first estimate (its 0.5 s window's
    # altimeter samples), 0.04 m after 8 s.
    assert tether[-1].effort[2] < 0.06 < tether[0].effort[2]


@pytest.mark.ros
def test_without_tf2_ros_the_node_runs_without_a_broadcaster(live):
    try:
        import tf2_ros  # noqa: F401
    except ImportError:
        assert live.node.tf_broadcaster is None     # and it estimated: the other tests
    else:                                           # a Jazzy install
        assert live.node.tf_broadcaster is not None


@pytest.mark.ros
def test_the_estimates_track_the_truth_and_equal_the_offline_replay(live, flight):
    tether = live.received['tether']
    got = np.array([m.position for m in tether])
    truth = np.array([flight['truth'][stamp_ns(m)].position for m in tether])
    late = slice(100, None)                            # after the first second
    assert np.degrees(np.abs(got[late, :2] - truth[late, :2])).max() < 0.3
    assert np.abs(got[late, 2] - truth[late, 2]).max() < 0.05
    offline, q_offline = tethers(flight['replay'].estimates[:len(tether)])
    q = np.array([[m.pose.pose.orientation.w, m.pose.pose.orientation.x,
                   m.pose.pose.orientation.y, m.pose.pose.orientation.z]
                  for m in live.received['odom']])
    # In one executor the inputs arrive in order: the live node is the replay, to the bit.
    assert np.array_equal(got, offline)
    assert np.abs(q - q_offline).max() < 1e-15
    assert np.abs(quat.normalise(q.T).T - q).max() < 1e-12


@pytest.mark.ros
def test_diagnostics_report_the_inputs_and_an_error_when_the_imu_goes_stale(live):
    def estimating():
        statuses = [{v.key: v.value for v in s.values} | {'level': s.level,
                                                          'message': s.message}
                    for s in live.filter_statuses()]
        return [s for s in statuses if s['output rate [Hz]'] != '0.0']

    assert live.spin_until(estimating, 3.0)
    first = estimating()[0]
    # Nothing wrong but, in a window that holds the first 3 s after the start, initialising.
    assert (first['level'], first['message']) in ((bytes([0]), 'estimating'),
                                                  (bytes([1]), 'initialising'))
    assert float(first['output rate [Hz]']) == pytest.approx(100.0, abs=0.5)
    assert float(first['step time mean [ms]']) > 0.0
    assert float(first['NIS encoders mean (2 dof)']) < 6.0
    assert first['BLAS threads'] == '1' and first['dropped samples'] == '0'
    inputs = [s for m in live.received['diagnostics'] for s in m.status
              if s.name.endswith('input /imu/data')]
    assert inputs and {v.key for v in inputs[-1].values} >= {'rate [Hz]', 'age [s]', 'lost'}
    # Nothing published for longer than max_imu_gap_s (0.5 s): stale IMU is an error.
    count = len(live.received['diagnostics'])
    assert live.spin_until(lambda: any(
        s.level == bytes([2]) and 'stale IMU' in s.message
        for m in live.received['diagnostics'][count:] for s in m.status
        if s.name.endswith(': filter')), 3.0)


@pytest.mark.ros
def test_bad_sensor_messages_are_counted_and_the_node_keeps_estimating(live, flight):
    ticks = flight['ticks'][600:700]
    t = ticks[0][0] - 5_000_000                       # between two ticks: not out of order
    est = live.node.est
    nan = float('nan')
    live.pubs['/imu/data'].publish(bag.serialize(bag.imu_message(t, 'imu', [0, 0, 0],
                                                                 [nan, 0, 9.8])))
    live.pubs['/imu/data'].publish(b'\x00\x01\x00\x00garbage')
    live.pubs['/tether/joint_states'].publish(bag.serialize(
        bag.joint_state_message(t, 'x', ['elbow', 'wrist'], [0.1, 0.2])))
    live.pubs['/altimeter'].publish(bag.serialize(bag.range_message(t, 'a', 150.0, 0.2,
                                                                    100.0)))
    live.pubs['/magnetic_field'].publish(bag.serialize(bag.magnetic_field_message(
        t, 'm', [0.0, 0.0, 0.0])))
    before = len(live.received['tether'])
    live.play(ticks)
    # The NaN IMU sample is held (the previous values at its stamp): one estimate more.
    assert live.spin_until(lambda: len(live.received['tether']) >= before + 101, 60.0)
    for key in (('imu', 'non-finite (held)'), ('imu', 'unreadable message'),
                ('encoders', 'missing joint names'), ('altimeter', 'out of range'),
                ('magnetometer', 'out of range')):
        assert est.rejected[key] == 1, (key, dict(est.rejected))
    assert est.counts.get('resets', 0) == 0 and est.counts['imu_samples_held'] == 1
    assert len(live.received['tether']) == before + 101
    count = len(live.received['diagnostics'])
    assert live.spin_until(lambda: any(
        'rejected' in s.message for m in live.received['diagnostics'][count:]
        for s in m.status), 3.0)


@pytest.mark.ros
def test_parameters_bad_values_are_refused_with_their_reason_noise_changes_apply(live):
    node = live.node
    results = live.set_parameters(Parameter('platform_motion', value='sometimes'))
    assert not results[0].successful
    assert "'platform_motion'" in results[0].reason and "'known'" in results[0].reason
    results = live.set_parameters(Parameter('noise.gyro_rms_deg_s', value=-1.0))
    assert not results[0].successful and 'noise.gyro_rms_deg_s' in results[0].reason
    results = live.set_parameters(Parameter('noise.gyro_rms_deg_s', value='loud'))
    assert not results[0].successful and 'type' in results[0].reason
    results = live.set_parameters(Parameter('rate_hz', value=50.0))
    assert not results[0].successful and 'read-only' in results[0].reason
    assert node.settings.rate_hz == 100.0 and node.settings.platform_motion == 'auto'
    results = live.set_parameters(Parameter('noise.encoder_rms_deg', value=1.5))
    assert results[0].successful, results[0].reason
    assert node.settings.measurement_noise_std[0] == pytest.approx(math.radians(1.5))
    assert node.est.settings is node.settings
    if node.est.initialised:
        assert node.est._ukf.Sn[0, 0] == pytest.approx(math.radians(1.5))
    assert node.get_parameter('noise.encoder_rms_deg').value == 1.5
    live.set_parameters(Parameter('noise.encoder_rms_deg', value=0.5))
    client = AsyncParameterClient(live.driver, 'estimator_node')
    future = client.describe_parameters(['noise.gyro_rms_deg_s', 'rate_hz'])
    assert live.spin_until(future.done, 10.0)
    gyro, rate = future.result().descriptors
    assert 'deg/s' in gyro.description and not gyro.read_only
    assert (gyro.floating_point_range[0].from_value,
            gyro.floating_point_range[0].to_value) == (1e-6, 100.0)
    assert rate.read_only


@pytest.mark.ros
def test_reset_service_reinitialises_from_the_next_measurements(live, flight):
    from std_srvs.srv import Trigger
    client = live.driver.create_client(Trigger, '/estimator_node/reset')
    assert client.wait_for_service(timeout_sec=10.0)
    resets = live.node.est.counts.get('resets', 0)
    # the diagnostics from the call on: the one that reports the reset may come before the
    # play below ends, on a loaded machine
    count = len(live.received['diagnostics'])
    future = client.call_async(Trigger.Request())
    assert live.spin_until(future.done, 10.0)
    assert future.result().success and 'reinitialises' in future.result().message
    assert live.node.est.counts['resets'] == resets + 1 and not live.node.est.initialised
    before = len(live.received['tether'])
    live.play(flight['ticks'][700:800])
    live.spin_until(lambda: len(live.received['tether']) >= before + 40, 60.0)
    assert live.node.est.initialised
    # The first estimate after the reset is a fresh initialisation: wide again, q3 as
    # uncertain as the start window's altimeter samples make it (0.1 m noise: 0.090 m
    # measured after the module's other tests; 0.102 m run alone, where these ticks are a
    # forward time jump (below); 0.105 m, one sample's, before the start ran through its
    # window), over twice the settled filter's before the reset (0.039 m measured).
    restarted, settled = live.received['tether'][before], live.received['tether'][before - 1]
    assert 0.08 <= restarted.effort[2] <= 0.11
    assert restarted.effort[2] > 2.0 * settled.effort[2]
    # One estimate per tick; run alone, this test's ticks start 1 s after the last ones the
    # node saw: a forward time jump too (confirmed on its third sample), after which the
    # filter starts from fresh samples, not from the jump's held stand-ins, once its start
    # window of 50 is full (at 1007.49 s, the jump's at 1007.00 s; its two unconfirmed
    # samples rejected), then one per tick behind the 5-sample lag: 100 - 2 - 49 - 5 = 44,
    # 46 measured (85 of the 100 before the window); after the module's other tests, whose
    # ticks these follow without a jump, 51 (100 - 49)
    live.spin_until(lambda: False, 1.0)          # whatever else is in flight
    assert before + 40 <= len(live.received['tether']) <= before + 51
    assert live.spin_until(lambda: any(
        'filter reset (requested on ~/reset)' in s.message
        for m in live.received['diagnostics'][count:] for s in m.status), 3.0)


@pytest.mark.ros
def test_set_state_service_takes_a_state_or_refuses_it_with_the_reason(live):
    from rcl_interfaces.srv import SetParameters
    client = live.driver.create_client(SetParameters, '/estimator_node/set_state')
    assert client.wait_for_service(timeout_sec=10.0)

    def call(**values):
        request = SetParameters.Request(parameters=[
            Parameter(name, value=value).to_parameter_msg() for name, value in values.items()])
        future = client.call_async(request)
        assert live.spin_until(future.done, 10.0)
        return future.result().results

    resets = live.node.est.counts['resets']
    refused = call(q1_deg=1.0, q2_deg=0.5)
    assert len(refused) == 2 and not any(r.successful for r in refused)
    assert refused[0].reason == 'state not set: missing q3_m'
    assert live.node.est.counts['resets'] == resets
    done = call(q1_deg=1.0, q2_deg=0.5, q3_m=10.0, yaw_deg=20.0)
    assert [r.successful for r in done] == [True] * 4
    assert 'initialises from it' in done[0].reason
    # reset, waiting for the next IMU sample (test_set_state.py: what it initialises to)
    assert live.node.est.counts['resets'] == resets + 1 and not live.node.est.initialised


# The tests below start harnesses of their own. Those in a namespace of their own are
# apart from the live fixture's node; the others' drivers publish on the usual input
# topics in this process, which it hears: they all come after the last test that uses it
# (a stamp jump back from one broke its later tests).


def input_messages(array, topic, harness):
    name = f'input {harness.namespace}{topic}'
    return [s.message for s in array.status
            if s.name.endswith(name) and s.hardware_id == harness.hardware_id]


@pytest.mark.ros
def test_a_stream_slower_than_real_time_is_not_stale_but_a_missing_sensor_is(flight):
    # A 10 Hz magnetometer played at 0.17x real time: its samples 0.6 s of wall time apart,
    # none missing, and the IMU's every 60 ms: in data time the magnetometer keeps up. (A
    # busy machine made the shared harness that slow: 'magnetometer: stale (0.75 s)'.)
    harness = Harness(namespace='/apart')
    try:
        ticks = flight['ticks']
        harness.play(ticks[:60], period_s=0.06)
        slow = list(harness.received['diagnostics'])
        assert len(slow) >= 2
        for array in slow:
            assert not any('stale' in m
                           for m in input_messages(array, '/magnetic_field', harness))
        # Then the magnetometer stops while the IMU goes on: stale, on the wall clock and in
        # data time, while the IMU is arriving.
        count = len(harness.received['diagnostics'])
        silent = [(n, [m for m in messages if m[0] != '/magnetic_field'])
                  for n, messages in ticks[60:210]]
        harness.play(silent, period_s=0.02)
        during = harness.received['diagnostics'][count:]
        assert any(input_messages(a, '/imu/data', harness) == ['arriving']
                   and any('stale' in m for m in input_messages(a, '/magnetic_field', harness))
                   for a in during), [input_messages(a, '/magnetic_field', harness)
                                      for a in during]
    finally:
        harness.close()


@pytest.mark.ros
def test_a_sensor_that_stops_when_the_imu_stamps_jump_back_is_stale(flight):
    # The clock and the IMU's stamps go back 2 s (a restarted simulator) and the
    # magnetometer sends nothing more: its newest stamp is then ahead of the IMU's, which
    # is no sign that it keeps up with the IMU in data time.
    harness = Harness(namespace='/apart')
    try:
        ticks = flight['ticks']
        harness.play(ticks[:300])
        count = len(harness.received['diagnostics'])
        replayed = [(n, [m for m in messages if m[0] != '/magnetic_field'])
                    for n, messages in ticks[100:300]]
        harness.play(replayed, period_s=0.02)
        during = harness.received['diagnostics'][count:]
        assert len(during) >= 2
        assert any(input_messages(a, '/imu/data', harness) == ['arriving']
                   and any('stale' in m for m in input_messages(a, '/magnetic_field', harness))
                   for a in during), [(input_messages(a, '/imu/data', harness),
                                       input_messages(a, '/magnetic_field', harness))
                                      for a in during]
    finally:
        harness.close()


@pytest.mark.ros
def test_diagnostics_give_the_noise_measured_from_the_streams_with_noise_adaptive(flight):
    harness = Harness(overrides=[Parameter('noise.adaptive', value=True),
                                 Parameter('noise.adaptive_min_samples', value=20)],
                      namespace='/apart')
    try:
        # 4 s: the magnetometer's 20 differences in the window at the 3 s update
        harness.play(flight['ticks'][:400])
        count = len(harness.received['diagnostics'])
        assert harness.spin_until(lambda: len(harness.received['diagnostics']) > count, 5.0)
        values = {v.key: v.value for v in harness.filter_statuses()[-1].values}
        gyro = [float(x) for x in values['measured noise.gyro_rms_deg_s'].split('/')]
        # the shipped bag's gyro drew its noise in (0, 0.05] deg/s per axis
        assert len(gyro) == 3 and all(0.0 < g < 0.05 * 1.15 for g in gyro)
        assert len(values['measured noise.magnetometer_rms_ut'].split('/')) == 3
        assert float(values['measured noise.altimeter_rms_m']) < 0.1 * 1.15
    finally:
        harness.close()


@pytest.mark.ros
def test_a_start_s_window_run_is_not_taken_for_steps_without_margin(flight):
    # The tick that starts the filter runs its window's 49 steps (initial.replay_window):
    # on a loaded machine 0.1 s and more, once. The margin is that of the steady ticks.
    harness = Harness()
    try:
        harness.play(flight['ticks'][:100])
        assert harness.spin_until(
            lambda: len(harness.received['tether']) >= 100 - MISSING, 60.0)
        node, estimate = harness.node, harness.node.est.last_estimate

        def window(*steps):
            count = len(harness.received['diagnostics'])
            node._on_diagnostics()                  # a new window
            for step_s, started in steps:
                node._publish(dataclasses.replace(estimate, step_time_s=step_s),
                              time.monotonic(), started)
            node._on_diagnostics()
            assert harness.spin_until(
                lambda: len(harness.received['diagnostics']) >= count + 2, 10.0)
            # the second of the two (the node's own timer may have sent more since)
            status = next(s for s in harness.received['diagnostics'][count + 1].status
                          if s.name.endswith(': filter'))
            return status.message, {v.key: v.value for v in status.values}

        message, values = window((0.2, True), *[(0.001, False)] * 20)
        assert 'margin' not in message and values['step time max [ms]'] == '200.000'
        assert values['step time mean [ms]'] == '1.000'
        message, values = window((0.2, False), *[(0.001, False)] * 20)
        assert 'mean step time 10.48 ms leaves no margin' in message, message
    finally:
        harness.close()


@pytest.mark.ros
def test_lifecycle_without_autostart_waits_for_configure_and_activate(flight):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    harness = Harness([Parameter('autostart', value=False)])
    try:
        get = harness.driver.create_client(GetState, '/estimator_node/get_state')
        change = harness.driver.create_client(ChangeState, '/estimator_node/change_state')
        assert get.wait_for_service(timeout_sec=10.0)

        def call(client, request):
            future = client.call_async(request)
            assert harness.spin_until(future.done, 10.0)
            return future.result()

        assert call(get, GetState.Request()).current_state.label == 'unconfigured'
        harness.play(flight['ticks'][:100])
        # play waits for each tick's IMU message but the last one's
        assert harness.spin_until(lambda: harness.node.inputs['imu'].received == 100, 10.0)
        imu = harness.node.inputs['imu'].received
        harness.spin_until(lambda: False, 0.2)      # whatever else is in flight
        assert harness.received['tether'] == []
        assert harness.node.est.rejected[('imu', 'inactive')] == imu
        for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
            assert call(change, ChangeState.Request(
                transition=Transition(id=transition))).success
        assert call(get, GetState.Request()).current_state.label == 'active'
        # configure made a new estimator: nothing of the inactive time is left
        assert not harness.node.est.rejected
        harness.play(flight['ticks'][100:300])
        harness.spin_until(lambda: len(harness.received['tether_std']) >= 200 - MISSING,
                           60.0)
        assert len(harness.received['tether']) == 200 - MISSING
    finally:
        harness.close()


@pytest.mark.ros
def test_estimates_carry_their_imu_stamp_exactly_even_in_unix_time(flight):
    # Float seconds of a Unix-time stamp are good to 0.24 us only; the header must still
    # be the IMU message's own stamp, to the nanosecond, for exact-time pairing.
    from tethered_ukf.nodes.bag_player import restamped
    offset = 1_797_000_000_123_456_789 - flight['ticks'][0][0]
    ticks = [(n + offset, [(t, m, restamped(d, m, offset)) for t, m, d in msgs])
             for n, msgs in flight['ticks'][:100]]
    harness = Harness()
    try:
        harness.play(ticks)
        assert harness.spin_until(
            lambda: len(harness.received['tether']) >= 100 - MISSING, 60.0)
        stamps = [stamp_ns(m) for m in harness.received['tether']]
        assert stamps == [n for n, _ in ticks[MISSING:]]
        assert [stamp_ns(m) for m in harness.received['odom']] == stamps
    finally:
        harness.close()


@pytest.mark.ros
def test_an_output_nobody_reads_is_not_sent_and_a_late_reader_gets_it(flight):
    # The node encodes and writes only the outputs with a subscriber (volatile topics: an
    # output without one reaches nobody), and starts on one as soon as a reader matches.
    # the outputs on topics of their own: the module's other harness (the live fixture)
    # reads and writes the usual ones in this process
    own = {key: f'/lazy_test/{key}' for key in ('odom', 'pose', 'tether',
                                                'pose_with_covariance', 'tether_std')}
    harness = Harness(overrides=[Parameter(f'topics.{k}', value=t) for k, t in own.items()],
                      outputs=())
    try:
        harness.subscribe('odom', own['odom'], bag.ODOMETRY)
        harness.play(flight['ticks'][:150])
        assert harness.spin_until(lambda: len(harness.received['odom']) >= 150 - MISSING, 60.0)
        outputs = harness.node._outputs
        assert outputs['tether_std'].get_subscription_count() == 0
        assert harness.received['tether_std'] == []
        assert harness.node.sent == {'odom': 150 - MISSING, 'pose': 0, 'tether': 0,
                                     'pose_with_covariance': 0, 'tether_std': 0}
        harness.subscribe('tether_std', own['tether_std'], bag.VECTOR3_STAMPED)
        harness.play(flight['ticks'][150:250])
        assert harness.spin_until(lambda: len(harness.received['odom']) >= 250 - MISSING, 60.0)
        assert harness.spin_until(lambda: len(harness.received['tether_std']) >= 100, 60.0)
        assert harness.node.sent['tether_std'] == 100
        assert harness.node.sent['odom'] == 250 - MISSING
        late = [stamp_ns(m) for m in harness.received['tether_std']]
        assert late == [stamp_ns(m) for m in harness.received['odom'][-100:]]
        offline = flight['replay'].estimates[150 - MISSING:250 - MISSING]
        np.testing.assert_array_equal([[m.vector.x, m.vector.y, m.vector.z]
                                       for m in harness.received['tether_std']],
                                      [e.tether_std for e in offline])
    finally:
        harness.close()


@pytest.mark.ros
def test_on_the_single_threaded_executor_too_the_node_is_the_replay(flight):
    # executor: single, the fallback where rclpy has no EventsExecutor (the default here)
    harness = Harness(overrides=[Parameter('executor', value='single')])
    try:
        assert isinstance(harness.executor, SingleThreadedExecutor)
        harness.play(flight['ticks'][:200])
        assert harness.spin_until(
            lambda: len(harness.received['tether']) >= 200 - MISSING, 60.0)
        got = np.array([m.position for m in harness.received['tether']])
        offline, _ = tethers(flight['replay'].estimates[:len(got)])
        assert len(got) == 200 - MISSING and np.array_equal(got, offline)
    finally:
        harness.close()


def test_make_executor_gives_the_kind_asked_for_and_refuses_others():
    from rclpy.experimental import EventsExecutor
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        events = make_executor('events', context=context)
        assert type(events) is type(EventsExecutor(context=context))
        assert not isinstance(events, SingleThreadedExecutor)
        assert isinstance(make_executor('single', context=context), SingleThreadedExecutor)
        with pytest.raises(ValueError, match="executor 'threads': expected one of events"):
            make_executor('threads', context=context)
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.ros
def test_stamps_from_another_clock_are_estimated_and_reported(flight):
    # Sensor stamps of 1000 s into a node on the system clock (no use_sim_time): the
    # estimates still flow, and the diagnostics say why the ages look wrong.
    harness = Harness(overrides=[Parameter('use_sim_time', value=False)])
    try:
        harness.play(flight['ticks'][:150])
        assert harness.spin_until(
            lambda: len(harness.received['tether']) >= 150 - MISSING, 60.0)
        harness.play(flight['ticks'][150:300], period_s=0.01)
        assert harness.spin_until(
            lambda: len(harness.received['tether']) >= 300 - MISSING, 60.0)
        assert len(harness.received['tether']) == 300 - MISSING
        assert any('from the node clock' in s.message and s.level == bytes([1])
                   for m in harness.received['diagnostics'] for s in m.status
                   if s.name.endswith('input /imu/data'))
    finally:
        harness.close()


@pytest.mark.ros
def test_parameter_files_load_and_bad_ones_are_refused_with_the_reason(tmp_path):
    shipped = default_config_path('estimator.yaml')
    good = tmp_path / 'good.yaml'
    good.write_text('estimator_node:\n  ros__parameters:\n    platform_motion: unknown\n'
                    '    noise:\n      encoder_rms_deg: 0.7\n    topics:\n      imu: my/imu\n')

    def same_as_loader(node):
        return node.values == load_parameters(ESTIMATOR_PARAMS, shipped)

    def as_written(node):
        return (node.settings.platform_motion == 'unknown'
                and node.inputs['imu'].topic == '/my/imu'
                and node.settings.measurement_noise_std[0] == pytest.approx(math.radians(0.7)))

    for path, check in ((shipped, same_as_loader), (good, as_written)):
        context = rclpy.Context()
        rclpy.init(context=context, args=['--ros-args', '--params-file', str(path)])
        try:
            node = EstimatorNode(context=context)
            assert check(node)
            node.destroy_node()
        finally:
            rclpy.shutdown(context=context)
    for text, message in (('noise:\n      encoder_rms_deg: 50.0', 'noise.encoder_rms_deg'),
                          ('rate_hz: 100', 'decimal point'),
                          ('executor: threads', 'executor')):
        bad = tmp_path / 'bad.yaml'
        bad.write_text(f'estimator_node:\n  ros__parameters:\n    {text}\n')
        context = rclpy.Context()
        rclpy.init(context=context, args=['--ros-args', '--params-file', str(bad)])
        try:
            with pytest.raises(ConfigError, match=message):
                EstimatorNode(context=context)
        finally:
            rclpy.shutdown(context=context)


@pytest.mark.ros
def test_a_switched_off_sensor_is_neither_subscribed_nor_awaited():
    context = rclpy.Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file',
                                      str(default_config_path('estimator_no_mag.yaml'))])
    try:
        node = EstimatorNode(context=context)
        assert set(node.inputs) == {'imu', 'encoders', 'altimeter', 'platform'}
        statuses = node.diagnostics()
        message = statuses[0].message
        assert message.endswith('not initialised (waiting for imu, encoders, altimeter)')
        assert 'altimeter: no valid sample' in message and 'magnetometer' not in message
        assert not any('magnetic_field' in s.name for s in statuses)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.ros
@pytest.mark.parametrize('args, message', [
    (['-p', 'noise.gyro_rms_deg_s:=-1.0'], "parameter 'noise.gyro_rms_deg_s'"),
    (['-p', 'rate_hz:=100'], 'decimal point'),
    (['-p', 'platform_motion:=sometimes'], "one of 'known', 'unknown', 'auto'"),
    # Here tf2_ros is not importable: the TF mounting is refused, not silently ignored.
    (['-p', 'mounting.from_tf:=true'], "parameter 'mounting.from_tf' = True needs tf2_ros, "
                                       'which is not importable'),
])
def test_the_executable_refuses_bad_parameters_with_a_clear_error(args, message):
    import subprocess
    import sys
    result = subprocess.run([sys.executable, '-m', 'tethered_ukf.nodes.estimator_node',
                             '--ros-args', *args], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and message in result.stderr, result.stderr
    assert 'Traceback' not in result.stderr
