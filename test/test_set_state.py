"""set_state: initialising from a given tether state and attitude instead of measurements."""

import math

import numpy as np
import pytest
from tethered_ukf import bag
from tethered_ukf import quaternion as quat
from tethered_ukf.commands.evaluate import simulate_seed
from tethered_ukf.conversions import INPUT_TYPES
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.mounting import SampleConverter
from tethered_ukf.replay import input_topics, read_truth
from tethered_ukf.scheduling import feed
from tethered_ukf.set_state import state_from_values

SETTINGS = EstimatorSettings.load()


@pytest.fixture(scope='module')
def flight(tmp_path_factory):
    """Return 10 s of experiment 1: its input samples in log order, and the truth."""
    path = simulate_seed('experiment1', 2, False, [], 10.0,
                         str(tmp_path_factory.mktemp('set_state') / 'hover'))
    topics = input_topics(SETTINGS)
    by_topic = {topics[s]: s for s in INPUT_TYPES}
    converter = SampleConverter.from_parameters(SETTINGS.parameters)
    scratch = Estimator(SETTINGS)
    with bag.BagReader(path) as reader:
        samples = [(by_topic[t], converter.convert(scratch, by_topic[t], r))
                   for t, _, r in reader.records({topics[s]: INPUT_TYPES[s]
                                                  for s in INPUT_TYPES})]
        truth = read_truth(reader)
    return samples, truth


def run(est, samples, sensors=None):
    """Feed samples (of the given sensors only); return the estimates."""
    out = []
    for sensor, sample in samples:
        if sensors is None or sensor in sensors:
            e = feed(est, sensor, sample)
            if e is not None:
                out.append(e)
    return out


def test_the_given_state_starts_the_filter_without_aiding_sensors(flight):
    samples, _ = flight
    first_second = [s for s in samples if s[1].stamp_s < samples[0][1].stamp_s + 1.0]
    # from measurements it needs the encoders, the magnetometer and the altimeter
    assert run(Estimator(SETTINGS), first_second, {'imu'}) == []
    est = Estimator(SETTINGS)
    given_q = quat.quaternion_from_euler(0.0, 0.0, math.radians(30.0))
    est.set_state([math.radians(5.0), math.radians(-3.0), 12.0], given_q)
    estimates = run(est, first_second, {'imu'})
    assert len(estimates) > 90
    events = [e.message for e in est.pop_events()]
    assert any(m.startswith('initialised from the state set: q1 5.00 deg, q2 -3.00 deg, '
                            'q3 12.00 m, yaw 30.0 deg') for m in events), events
    first = estimates[0]
    # the IMU alone moves it little over the first step
    np.testing.assert_allclose(first.tether, [math.radians(5.0), math.radians(-3.0), 12.0],
                               atol=1e-3)
    assert abs(quat.to_rotation_vector(quat.multiply(quat.conjugate(given_q),
                                                     first.quaternion))).max() < 1e-3
    # with the initial.* standard deviations
    assert first.tether_std[2] == pytest.approx(0.5, rel=0.05)


def test_from_a_state_near_the_truth_the_measurements_take_over(flight):
    samples, truth = flight
    est = Estimator(SETTINGS)
    start = samples[0][1].stamp_s
    # the truth at the start, 2 deg off in q1 and 5 deg in yaw, 1 m long
    q_true = truth.quaternion[0]
    yaw = quat.euler_from_quaternion(q_true)[2] + math.radians(5.0)
    given = truth.tether[0] + [math.radians(2.0), 0.0, 1.0]
    est.set_state(given, quat.quaternion_from_euler(0.0, 0.0, yaw))
    estimates = run(est, samples)
    later = [e for e in estimates if e.stamp_s > start + 5.0]
    stamps = np.array([e.stamp_s for e in later])
    rows = np.searchsorted(truth.stamp_s, stamps)
    error = np.array([e.tether for e in later]) - truth.tether[rows]
    assert np.degrees(np.abs(error[:, :2])).max() < 0.3
    assert np.abs(error[:, 2]).max() < 0.1
    # one initialisation, one reset (set_state's own), nothing gated
    assert est.counts['initialisations'] == est.counts['resets'] == 1
    assert not est.rejected


def test_a_running_filter_set_again_keeps_its_biases(flight):
    samples, truth = flight
    est = Estimator(SETTINGS)
    half = len(samples) // 2
    run(est, samples[:half])
    biases = est.last_estimate.state[-9:].copy()
    est.set_state(est.last_estimate.tether, est.last_estimate.quaternion)
    assert not est.initialised and est.counts['resets'] == 1
    after = run(est, samples[half:half + 50])
    assert est.counts['biases_carried'] == 1
    np.testing.assert_allclose(after[0].state[-9:], biases, atol=1e-3)


@pytest.mark.parametrize('values, message', [
    ({'q1_deg': 1.0, 'q2_deg': 0.0}, 'missing q3_m'),
    ({'q1_deg': 1.0, 'q2_deg': 0.0, 'q3_m': 5.0, 'yaw': 3.0}, 'unknown yaw'),
    ({'q1_deg': 1.0, 'q2_deg': 0.0, 'q3_m': 'x'}, 'q3_m must be a number'),
    ({'q1_deg': 1.0, 'q2_deg': 0.0, 'q3_m': 5.0, 'yaw_deg': 1.0,
      'quaternion_wxyz': [1.0, 0, 0, 0]}, 'not both'),
    ({'q1_deg': 1.0, 'q2_deg': 0.0, 'q3_m': 5.0, 'quaternion_wxyz': [1.0, 0]},
     'four numbers'),
])
def test_bad_requests_are_refused_with_the_reason(values, message):
    with pytest.raises(ValueError, match=message):
        state_from_values(values)


def test_requests_convert_degrees_and_either_attitude_form():
    tether, q = state_from_values({'q1_deg': 90.0, 'q2_deg': -45.0, 'q3_m': 7.5,
                                   'pitch_deg': 10.0})
    np.testing.assert_allclose(tether, [math.pi / 2, -math.pi / 4, 7.5])
    np.testing.assert_allclose(quat.euler_from_quaternion(q), [0.0, math.radians(10.0), 0.0],
                               atol=1e-15)
    _, q = state_from_values({'q1_deg': 0.0, 'q2_deg': 0.0, 'q3_m': 7.5,
                              'quaternion_wxyz': [0.0, 0.0, 0.0, 2.0]})
    np.testing.assert_array_equal(q, [0.0, 0.0, 0.0, 2.0])
    est = Estimator(SETTINGS)
    # 90 deg is out of the joints' range: the estimator refuses it
    with pytest.raises(ValueError, match='within'):
        est.set_state(tether, q)
    with pytest.raises(ValueError, match='zero'):
        est.set_state([0.0, 0.0, 5.0], [0.0, 0.0, 0.0, 0.0])
