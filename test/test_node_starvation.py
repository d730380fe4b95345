"""
A starved estimator_node: the IMU samples it never got are counted, once, and reported.

The node is stopped (SIGSTOP: a flight computer too busy to run it) while its IMU topic
is flooded, then resumed. Its best-effort subscription cannot hold the flood and Fast DDS
drops what does not fit. The node hears of it twice: the middleware's message_lost event
(through the node's executor: the EventsExecutor by default, the SingleThreadedExecutor
too), counted as the IMU input's ``lost``, and, once the stream goes on, the gap in the
stamps of the samples it accepted (``IMU gaps (samples)``: lost, dropped or rejected
samples alike). ``dropped samples`` counts each missing IMU sample once, and the IMU
input's status is WARN with the count.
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
AFTER = 10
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
        reports = []              # (the filter's values, the IMU input's status) per message

        def on_diagnostics(msg):
            by_name = {s.name.rsplit(': ', 1)[-1]: s for s in msg.status}
            if 'filter' in by_name and 'input /imu/data' in by_name:
                reports.append((_values(by_name['filter']), by_name['input /imu/data']))

        probe.create_subscription(message_class('diagnostic_msgs/msg/DiagnosticArray'),
                                  '/diagnostics', on_diagnostics,
                                  QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
        spinner = SingleThreadedExecutor(context=context)
        spinner.add_node(probe)

        def spin_until(done, timeout_s):
            end = time.monotonic() + timeout_s
            while not done() and time.monotonic() < end:
                spinner.spin_once(timeout_sec=0.01)
            return done()

        def imu_value(key):
            return int(_values(reports[-1][1])[key]) if reports else 0

        assert spin_until(lambda: imu.get_subscription_count() > 0 and reports, 60.0)
        # a live stream on the system clock, the last sample stamped about now
        first_ns = time.time_ns() - (BEFORE + FLOOD) * PERIOD_NS
        sample = (lambda k: bag.serialize(bag.imu_message(
            first_ns + k * PERIOD_NS, 'imu_link', [0.0, 0.0, 0.0], [0.0, 0.0, 9.81])))
        for k in range(BEFORE):
            imu.publish(sample(k))
            spin_until(lambda: False, 0.002)
        assert spin_until(lambda: imu_value('received') >= BEFORE, 30.0)
        node.send_signal(signal.SIGSTOP)
        try:
            for k in range(BEFORE, BEFORE + FLOOD):
                imu.publish(sample(k))
        finally:
            node.send_signal(signal.SIGCONT)
        # the node takes what its queue kept: two reports made after the resume agree
        resumed = len(reports)
        assert spin_until(lambda: len(reports) >= resumed + 3
                          and imu_value('received') == int(_values(reports[-2][1])['received']),
                          60.0)
        # ... and the stream goes on: the next sample's stamp jumps over the missing ones
        sent = BEFORE + FLOOD + AFTER
        for k in range(BEFORE + FLOOD, sent):
            imu.publish(sample(k))
            spin_until(lambda: False, 0.01)

        def settled():
            filter_values, _ = reports[-1]
            accepted = imu_value('accepted')
            return accepted >= BEFORE + AFTER // 2 and \
                int(filter_values['IMU gaps (samples)']) == sent - accepted

        # every sample it did not accept is a gap in its accepted stamps (the flood's
        # lost ones, and any it rejected), and no more
        assert spin_until(settled, 60.0), reports[-1][0]
        filter_values, status = reports[-1]
        gaps, lost = int(filter_values['IMU gaps (samples)']), imu_value('lost')
        assert gaps > FLOOD / 2
        # the middleware told it of most of them, never of more than it did not receive
        assert 0 < lost <= sent - imu_value('received')
        # counted once: the larger of the two (no other input here, nothing in the horizon)
        assert int(filter_values['dropped samples']) == max(gaps, lost)
        # and reported: WARN with the count, in the report that first saw them
        lost_reports = [s for _, s in reports if 'lost since the last report' in s.message]
        assert lost_reports and all(ord(s.level) >= 1 for s in lost_reports)
    finally:
        rclpy.shutdown(context=context)
    node.send_signal(signal.SIGINT)
    _, err = node.communicate(timeout=30)
    assert node.returncode == 0, err
