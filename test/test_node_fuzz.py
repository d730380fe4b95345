"""
Property tests of the live node's input callback: no bytes, no field values raise out of it.

The real ``EstimatorNode`` (real rclpy context, Fast DDS) is built once; its subscription
callback receives what rclpy hands it for ``raw=True`` subscriptions, the serialised CDR,
and is called here directly with random, cut and overwritten messages and with valid
messages of random field values. Each call must return, and each message must be counted:
received by its input, and accepted or rejected (with a reason) by the estimator.
"""

from cdr_strategies import damaged_bytes
from hypothesis import given, HealthCheck, settings as hsettings, strategies as st
import numpy as np
import pytest
import rclpy
from tethered_ukf import bag
from tethered_ukf.conversions import INPUT_TYPES
from tethered_ukf.nodes.estimator_node import EstimatorNode

pytestmark = pytest.mark.ros

NS = 1_000_000_000
FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)
FLOATS32 = st.floats(allow_nan=True, allow_infinity=True, width=32)    # sensor_msgs/Range
VECTORS = st.lists(FLOATS, min_size=3, max_size=3)
STAMPS = st.integers(-2**31 * NS, (2**31 - 1) * NS)    # int32 seconds


def valid(sensor, stamp_ns):
    """Build a plausible message of ``sensor`` stamped ``stamp_ns``."""
    if sensor == 'imu':
        return bag.imu_message(stamp_ns, 'imu_link', [0.0, 0.0, 0.01], [0.1, 0.0, 9.8])
    if sensor == 'encoders':
        return bag.joint_state_message(stamp_ns, 'tether_anchor', ['tether_q1', 'tether_q2'],
                                       [0.05, -0.03])
    if sensor == 'magnetometer':
        return bag.magnetic_field_message(stamp_ns, 'mag_link', [2.7e-5, -1e-6, -3.4e-5])
    if sensor == 'altimeter':
        return bag.range_message(stamp_ns, 'altimeter_link', 9.9, 0.2, 100.0)
    return bag.odometry_message(stamp_ns, 'world', 'platform', [0, 0, 0], [1, 0, 0, 0],
                                [0, 0, 0], [0, 0, 0])


@st.composite
def damaged(draw):
    """Draw a sensor and bytes: random, or its valid message cut or partly overwritten."""
    sensor = draw(st.sampled_from(sorted(INPUT_TYPES)))
    return sensor, draw(damaged_bytes(bag.serialize(valid(sensor, 5 * NS))))


@st.composite
def odd_values(draw):
    """Draw a sensor and a well-formed message of it with random stamp and field values."""
    sensor = draw(st.sampled_from(sorted(INPUT_TYPES)))
    stamp = draw(STAMPS)
    if sensor == 'imu':
        msg = bag.imu_message(stamp, draw(st.text(max_size=8)), draw(VECTORS), draw(VECTORS))
    elif sensor == 'encoders':
        names = draw(st.lists(st.sampled_from(['tether_q1', 'tether_q2', 'x', '']),
                              max_size=4))
        positions = draw(st.lists(FLOATS, max_size=4))
        msg = bag.joint_state_message(stamp, '', [], [])
        msg.name = names
        msg.position = np.array(positions, dtype=float)
    elif sensor == 'magnetometer':
        msg = bag.magnetic_field_message(stamp, 'mag', draw(VECTORS))
    elif sensor == 'altimeter':
        msg = bag.range_message(stamp, 'alt', draw(FLOATS32), draw(FLOATS32), draw(FLOATS32))
    else:
        msg = bag.odometry_message(stamp, 'world', 'platform', draw(VECTORS),
                                   draw(st.lists(FLOATS, min_size=4, max_size=4)),
                                   draw(VECTORS), draw(VECTORS))
    return sensor, bag.serialize(msg)


@pytest.fixture(scope='module')
def node():
    context = rclpy.Context()
    rclpy.init(context=context, args=['--ros-args', '-p', 'platform_motion:=known'])
    try:
        node = EstimatorNode(context=context)
        yield node
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def counted(node, sensor):
    est = node.est
    return (node.inputs[sensor].received, est.accepted[sensor],
            sum(n for (s, _), n in est.rejected.items() if s == sensor))


def call(node, sensor, data):
    received, accepted, rejected = counted(node, sensor)
    node._on_message(sensor, INPUT_TYPES[sensor], data)     # must not raise
    after = counted(node, sensor)
    assert after[0] == received + 1
    assert (after[1] - accepted) + (after[2] - rejected) == 1


@hsettings(max_examples=300, deadline=None, suppress_health_check=[
    HealthCheck.function_scoped_fixture])
@given(damaged())
def test_any_bytes_on_any_input_are_counted_and_never_raise(node, case):
    call(node, *case)


@hsettings(max_examples=300, deadline=None, suppress_health_check=[
    HealthCheck.function_scoped_fixture])
@given(odd_values())
def test_any_field_values_on_any_input_are_counted_and_never_raise(node, case):
    call(node, *case)


def test_after_the_fuzz_valid_data_still_estimates(node):
    # Whatever stamps the fuzz left behind, a stream of valid data at 1000 s is either
    # its continuation or, three samples on, a confirmed new time base: the filter runs.
    start = 1000 * NS
    for k in range(300):
        stamp = start + k * NS // 100
        for sensor in ('platform', 'encoders', 'imu'):
            call(node, sensor, bag.serialize(valid(sensor, stamp)))
        if k % 10 == 0:
            for sensor in ('magnetometer', 'altimeter'):
                call(node, sensor, bag.serialize(valid(sensor, stamp)))
    assert node.est.initialised and node.published > 0
