"""
A starved estimator_node: the IMU samples it never got are counted and reported.

The node is stopped (SIGSTOP: a flight computer too busy to run it) while its IMU topic
is flooded, then resumed. Its best-effort subscription keeps the newest 500 samples; the
middleware drops the rest without a word to the node (Fast DDS here raises no
message_lost event for samples its queues overwrote or its transport dropped, on shared
memory or on UDP). The node still knows: the stamps it gets next jump, and it counts the
missing samples (``IMU gaps (samples)``, in ``dropped samples``) and says so in
``/diagnostics``.
"""

import signal
import time

import pytest

from tethered_ukf import bag
from tethered_ukf.config import default_config_path
from tethered_ukf.nodes.common import message_class, sensor_qos

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: Far more than the subscription's queue (500) and the transport hold.
FLOOD = 5000
BEFORE = 100
PERIOD_NS = 10_000_000


def _values(status):
    return {kv.key: kv.value for kv in status.values}


@pytest.mark.parametrize('executor', ['events', 'single'])
def test_a_starved_node_counts_and_reports_the_imu_samples_it_never_got(processes, executor):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    node = processes('estimator_node', '--ros-args', '--params-file',
                     str(default_config_path('estimator.yaml')), '-p', f'executor:={executor}')
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        probe = rclpy.create_node('starver', context=context)
        imu = probe.create_publisher(message_class(bag.IMU), '/imu/data', sensor_qos())
        statuses = []
        probe.create_subscription(message_class('diagnostic_msgs/msg/DiagnosticArray'),
                                  '/diagnostics', lambda m: statuses.extend(m.status),
                                  QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
        spinner = SingleThreadedExecutor(context=context)
        spinner.add_node(probe)

        def spin_until(done, timeout_s):
            end = time.monotonic() + timeout_s
            while not done() and time.monotonic() < end:
                spinner.spin_once(timeout_sec=0.01)
            return done()

        def filter_values():
            return [_values(s) for s in statuses if s.name.endswith(': filter')]

        def received(what='received'):
            values = [_values(s) for s in statuses if s.name.endswith('input /imu/data')]
            return int(values[-1][what]) if values else 0

        assert spin_until(lambda: imu.get_subscription_count() > 0 and statuses, 60.0)
        # a live stream on the system clock, the last sample stamped now
        first_ns = time.time_ns() - (BEFORE + FLOOD) * PERIOD_NS
        sample = (lambda k: bag.serialize(bag.imu_message(
            first_ns + k * PERIOD_NS, 'imu_link', [0.0, 0.0, 0.0], [0.0, 0.0, 9.81])))
        for k in range(BEFORE):
            imu.publish(sample(k))
            spin_until(lambda: False, 0.002)
        assert spin_until(lambda: received() >= BEFORE / 2, 30.0)
        node.send_signal(signal.SIGSTOP)
        try:
            for k in range(BEFORE, BEFORE + FLOOD):
                imu.publish(sample(k))
        finally:
            node.send_signal(signal.SIGCONT)

        def gaps():
            return max((int(v['IMU gaps (samples)']) for v in filter_values()), default=0)

        # the node takes its queue (the count unchanged over a second of polls) ...
        counts = []
        assert spin_until(lambda: counts.append(received()) or (
            len(counts) > 100 and counts[-1] == counts[-100]), 30.0)
        taken = received()
        assert BEFORE < taken < BEFORE + FLOOD / 2
        # ... and the stream goes on: the next sample's stamp jumps over the lost ones
        for k in range(BEFORE + FLOOD, BEFORE + FLOOD + 10):
            imu.publish(sample(k))
            spin_until(lambda: False, 0.01)
        assert spin_until(lambda: received() >= taken + 5 and gaps() >= FLOOD - taken, 30.0), \
            (received(), filter_values()[-1:])
        # every sample it never got is counted (the stamps' gaps between the samples it
        # accepted), and no more than that
        sent = BEFORE + FLOOD + 10
        assert spin_until(lambda: gaps() == sent - received('accepted'), 10.0), \
            (gaps(), received('accepted'), sent)
        latest = filter_values()[-1]
        assert int(latest['dropped samples']) >= gaps()
    finally:
        rclpy.shutdown(context=context)
    node.send_signal(signal.SIGINT)
    _, err = node.communicate(timeout=30)
    assert node.returncode == 0, err
