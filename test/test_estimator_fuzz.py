"""Random samples never raise out of the estimator, and every one is accepted or counted."""

import math

from hypothesis import example, given, HealthCheck, settings, strategies as st
import numpy as np
import pytest
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.samples import (AltimeterSample, EncoderSample, ImuSample,
                                  MagnetometerSample, PlatformSample)
from tethered_ukf.scheduling import feed

SETTINGS = EstimatorSettings.load()
values = st.floats(allow_nan=True, allow_infinity=True, width=64)
small = st.floats(-1e3, 1e3)
stamps = st.one_of(st.floats(990.0, 1010.0), values)
vector3 = st.lists(st.one_of(values, small), min_size=3, max_size=3).map(np.array)


samples = st.one_of(
    st.tuples(st.just('imu'), st.builds(ImuSample, stamps, vector3, vector3, st.none())),
    st.tuples(st.just('encoders'), st.builds(EncoderSample, stamps, values, values)),
    st.tuples(st.just('magnetometer'),
              st.builds(MagnetometerSample, stamps, vector3.map(lambda v: v * 1e-6))),
    st.tuples(st.just('altimeter'), st.builds(AltimeterSample, stamps, values, values, values)),
    st.tuples(st.just('platform'), st.builds(
        PlatformSample, stamps, vector3,
        st.lists(st.one_of(values, small), min_size=4, max_size=4).map(np.array))))


def good(k):
    """Return the sane samples of tick k (100 Hz from 1000 s): the filter runs on them."""
    t = 1000.0 + 0.01 * k
    out = [('imu', ImuSample(t, np.array([0.0, 0.0, 9.80665]), np.zeros(3))),
           ('encoders', EncoderSample(t, 0.0, 0.0))]
    if k % 10 == 0:
        out += [('magnetometer', MagnetometerSample(t, np.array([0.0, 23e-6, -38e-6]))),
                ('altimeter', AltimeterSample(t, 10.0, 0.2, 100.0))]
    return out


def counted_twice(est):
    """
    Count the samples counted twice: accepted, then rejected at fusion.

    A gated or superseded sample was accepted into the horizon first. A non-finite IMU
    sample that is held is one message and one count (rejected 'non-finite (held)'), not
    two, though the last plausible values stand in at its stamp.
    """
    late = ('innovation gate', 'superseded (same instant)')
    return sum(n for (_, reason), n in est.rejected.items() if reason in late)


@pytest.fixture(scope='module')
def warm():
    """Return the samples that bring a filter to a running state (1 s of hover)."""
    return [s for k in range(100) for s in good(k)]


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(bad=st.lists(samples, min_size=1, max_size=30))
# a non-finite IMU sample held one tick after the warm stream (a CI fresh-clone run found
# the count off by one when held samples were still reckoned as counted twice)
@example(bad=[('imu', ImuSample(990.0, np.zeros(3), np.array([0.0, 0.0, 1.0]), None)),
              ('imu', ImuSample(1001.0, np.zeros(3), np.array([0.0, 0.0, np.inf]), None))])
@example(bad=[('imu', ImuSample(1001.0, np.zeros(3), np.array([0.0, 0.0, np.nan]), None))])
def test_random_samples_never_raise_and_are_all_accounted_for(warm, bad):
    est = Estimator(SETTINGS)
    for sensor, sample in warm:
        feed(est, sensor, sample)
    assert est.initialised
    before = sum(est.accepted.values()) + sum(est.rejected.values())
    twice = counted_twice(est)
    for sensor, sample in bad:
        estimate = feed(est, sensor, sample)
        if estimate is not None:
            assert np.all(np.isfinite(estimate.state))
            assert estimate.health in ('ok', 'warn', 'error')
    for k in range(100, 130):                      # and the good stream goes on
        for sensor, sample in good(k):
            feed(est, sensor, sample)
    after = sum(est.accepted.values()) + sum(est.rejected.values())
    # Every sample is accepted or rejected on arrival, once.
    fed = len(bad) + sum(len(good(k)) for k in range(100, 130))
    assert after - before == fed + counted_twice(est) - twice
    last = est.last_estimate
    assert last is None or np.all(np.isfinite(last.state))
    assert math.isfinite(est.horizon.time_s) or not est.initialised
