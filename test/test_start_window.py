"""
The start runs through its window (tethered_ukf/start_window.py, README "The start").

The first state at the window's first sample, the filter run through the window's own
samples to its last.
"""

import numpy as np

from test_fault_handling import read_flight, run, T0
from tethered_ukf import model
from tethered_ukf.samples import EncoderSample, ImuSample, MagnetometerSample, PlatformSample
from tethered_ukf.start_window import KEEP_BEFORE_S, StartWindow


def imu(t):
    return ImuSample(t, np.array([0.0, 0.0, 9.8]), np.zeros(3))


def test_the_window_serves_every_sample_once_in_its_interval():
    window = StartWindow(4)
    old = EncoderSample(100.0 - KEEP_BEFORE_S - 0.01, 0.5, 0.5)     # dropped: too old
    window.add(None, None, [('encoders', old)])
    samples = {t: EncoderSample(t, t, -t) for t in (99.995, 100.005, 100.01, 100.025, 100.03)}
    mag = MagnetometerSample(100.012, np.array([2e-5, 0.0, -4e-5]))
    resumed = EncoderSample(100.0 - KEEP_BEFORE_S + 0.01, 0.1, 0.1)
    platform = [PlatformSample(100.0 + 0.01 * k, np.full(3, k), np.array([1.0, 0, 0, 0]))
                for k in range(5)]
    window.add(imu(99.99), platform[0], [])
    window.add(imu(100.0), platform[1], [('encoders', samples[99.995])])
    assert not window.full and len(window) == 2
    window.add(imu(100.01), platform[2], [('encoders', samples[100.005]),
                                          ('encoders', samples[100.01])])
    window.add(imu(100.02), platform[3], [('magnetometer', mag)])
    window.add(imu(100.03), platform[4], [('encoders', samples[100.025]),
                                          ('encoders', samples[100.03])])
    # the oldest IMU sample left the window (4 samples: 100.0-100.03); the first
    # platform sample is the one current at 100.0
    assert window.full and window.imu[0].stamp_s == 100.0
    assert window.first_platform() is platform[1]
    # the magnetometer's one sample tells no period: it is no first sample
    first = window.first_samples(['encoders', 'magnetometer', 'altimeter'])
    assert first == {'encoders': samples[99.995]}
    steps = list(window.steps(first.values()))
    assert [s.imu.stamp_s for s in steps] == [100.01, 100.02, 100.03]
    assert [s.platform for s in steps] == platform[2:]
    # each sample in its own interval (t_previous, t], the first state's ones left out
    assert [[x.stamp_s for _, x in s.aiding] for s in steps] == [
        [100.005, 100.01], [100.012], [100.025, 100.03]]
    # a sample older than KEEP_BEFORE_S is no sensor's nearest any more
    lone = StartWindow(2)
    lone.add(None, None, [('encoders', old)])
    lone.add(imu(100.0), None, [])
    assert lone.first_samples(['encoders']) == {}
    # a sensor whose samples resume 0.1 s into a window, 10 periods of it: no first sample
    late = StartWindow(2)
    late.add(imu(100.0), None, [('encoders', resumed)] + [
        ('encoders', EncoderSample(100.1 + 0.01 * k, 0.1, 0.1)) for k in range(3)])
    assert late.first_samples(['encoders']) == {}
    # platform samples that begin inside the window: the first state and the intervals
    # before them take the earliest, nearest in time (not the latest, a window later)
    deck = StartWindow(3)
    deck.add(imu(100.0), None, [])
    deck.add(imu(100.01), None, [])
    deck.add(imu(100.02), platform[2], [])
    deck.add(imu(100.03), platform[3], [])
    assert deck.first_platform() is platform[2]
    assert [s.platform for s in deck.steps([])] == [platform[2], platform[3]]
    window.clear()
    assert len(window) == 0 and window.first_platform() is None


def first_after_reset(flight, **overrides):
    """Return the first estimate after an IMU outage over 4-5.5 s, and its velocity error."""
    est, estimates, _, _ = run(flight, lambda sensor, s: None if sensor == 'imu'
                               and 4.0 <= s.stamp_s - T0 < 5.5 else s, **overrides)
    assert est.counts['resets'] == 1
    first = [e for e in estimates if e.stamp_s - T0 > 5.5][0]
    truth = flight[1]
    k = int(np.argmin(np.abs(truth.stamp_s - first.stamp_s)))
    sigma = np.sqrt(np.diag(first.covariance)[model.V])
    return est, first, first.velocity_enu_m_s - truth.velocity_enu_m_s[k], sigma


def test_a_start_during_a_platform_move_finds_the_vehicles_velocity_in_its_window():
    # The shipped flight's platform moves 2 m east over 5-7 s (1.9 m/s at 6 s) while the
    # helicopter holds its position; the start after the outage is made at about 6 s. Of
    # its latest samples alone it takes the platform's velocity (1.9 m/s off, its sigma
    # grown to cover that: test_stillness); through its window's encoders it finds the
    # helicopter's, within 0.1 m/s here.
    flight = read_flight(8.0)
    est, first, error, sigma = first_after_reset(flight)
    assert 5.9 < first.stamp_s - T0 < 6.3
    started = [e.message for e in est._events if e.message.startswith('initialised')]
    assert all('run through its 50 samples' in m for m in started) and len(started) == 2
    assert est.counts['start_window_steps'] == 2 * 49
    assert np.all(np.abs(error) < 0.15), error
    assert np.all(sigma[:2] < 0.2) and np.all(np.abs(error) < 3.0 * sigma), (error, sigma)
    est, first, error, sigma = first_after_reset(flight, **{'initial.replay_window': False})
    assert est.counts['start_window_steps'] == 0
    assert abs(error[0]) > 1.5 and sigma[0] > 1.5


def test_a_sensor_that_resumes_inside_the_window_starts_the_old_way():
    # The encoders silent from 4 s to 5.75 s, the IMU from 4 s to 5.5 s: the start's window
    # begins at 5.5 s, where the nearest encoder sample is 0.25 s away. A first state made
    # of it at 5.5 s was 2.45 m/s off with a sigma of 0.46 on a fast-moves seed (review);
    # such a start is made of the window's latest samples instead, as without the run.
    flight = read_flight(8.0)
    est, estimates, _, _ = run(flight, lambda sensor, s: None if (
        sensor == 'imu' and 4.0 <= s.stamp_s - T0 < 5.5
        or sensor == 'encoders' and 4.0 <= s.stamp_s - T0 < 5.75) else s)
    started = [e.message for e in est._events if e.message.startswith('initialised')]
    assert len(started) == 2 and 'run through' in started[0], started
    assert 'run through' not in started[1], started
    assert est.counts['start_window_steps'] == 49
    first = [e for e in estimates if e.stamp_s - T0 > 5.5][0]
    truth = flight[1]
    k = int(np.argmin(np.abs(truth.stamp_s - first.stamp_s)))
    sigma = np.sqrt(np.diag(first.covariance)[model.V])
    error = first.velocity_enu_m_s - truth.velocity_enu_m_s[k]
    assert np.all(np.abs(error) < 3.0 * sigma), (error, sigma)
