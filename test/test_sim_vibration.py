"""Rotor vibration on the IMU and platform odometry noise (tethered_ukf/sim/vibration.py)."""

import math

import numpy as np
import pytest

from tethered_ukf.config import default_config_path
from tethered_ukf.sim.parameters import load_sim_parameters
from tethered_ukf.sim.scenario import Scenario
from tethered_ukf.sim.simulator import Simulation
from tethered_ukf.sim.topics import SimTopics
from tethered_ukf.sim.vibration import aliased_hz, VibrationParams, VibrationSource

VIBRATION = default_config_path('hard_vibration.yaml')
ODOMETRY = default_config_path('hard_platform_odometry_noise.yaml')


def run(path=None, seconds=20.0, ticks_per_batch=500, **overrides):
    sim = Simulation(load_sim_parameters(path, {'seed': 3, **overrides}),
                     Scenario.load('experiment1', {'duration_s': seconds}))
    return sim, sim.run(ticks_per_batch)


@pytest.fixture(scope='module')
def runs():
    """20 s of experiment 1, seed 3: without, with vibration, with noisy odometry."""
    return run(), run(VIBRATION), run(ODOMETRY)


def test_the_rotor_harmonic_aliases_at_the_imu_rate():
    assert aliased_hz(27.0, 100.0) == pytest.approx(27.0)
    assert aliased_hz(54.0, 100.0) == pytest.approx(46.0)
    assert aliased_hz(130.0, 100.0) == pytest.approx(30.0)


def test_band_noise_has_its_std_and_its_power_at_the_rotor_frequency():
    params = VibrationParams(27.0, np.zeros(3), np.zeros(3), 0.5, np.array([0.3, 0.3, 0.6]),
                             np.radians([0.3, 0.3, 0.3]), 2.0)
    source = VibrationSource(params, 100.0, np.random.default_rng(5))
    t = np.arange(200_000) * 0.01
    # in pieces, as the simulator's batches draw it: the state carries over
    x = np.concatenate([source.sample(t[i:i + 700]) for i in range(0, len(t), 700)])
    # 2000 s, correlation time ~1/(pi 2 Hz): 4000 independent stretches, ~2 % std error
    np.testing.assert_allclose(x.std(axis=0), params.band_std(), rtol=0.06)
    assert np.abs(x.mean(axis=0)).max() < 0.05 * params.band_std().max()
    power = np.abs(np.fft.rfft(x[:, 3])) ** 2
    f = np.fft.rfftfreq(len(x), 0.01)
    # a 2 Hz wide resonance: most of the power within 27 +- 5 Hz, its peak within 0.5 Hz
    assert power[np.abs(f - 27.0) < 5.0].sum() > 0.85 * power.sum()
    smooth = np.convolve(power, np.ones(201) / 201, mode='same')
    assert abs(f[np.argmax(smooth)] - 27.0) < 0.5


def test_vibration_has_the_variance_and_frequencies_configured(runs):
    (_, plain), (sim, shaken), _ = runs
    d = shaken.readings['imu'].values - plain.readings['imu'].values   # gyro, accel
    gyro_var, accel_var = sim.vibration.variance()
    # the shipped file: accel rms 0.85, 0.85, 1.22 m/s^2, gyro 0.85, 0.85, 0.50 deg/s
    np.testing.assert_allclose(np.sqrt(accel_var), [0.846, 0.846, 1.223], atol=1e-3)
    np.testing.assert_allclose(np.degrees(np.sqrt(gyro_var)), [0.846, 0.846, 0.496],
                               atol=1e-3)
    # 2000 samples: the sinusoids' share is exact over whole periods, the band noise's
    # (0.3 of ~0.85) has a ~15 % std error of its own variance: 5 % on the total std
    np.testing.assert_allclose(d[:, 3:].std(axis=0), np.sqrt(accel_var), rtol=0.05)
    np.testing.assert_allclose(d[:, :3].std(axis=0), np.sqrt(gyro_var), rtol=0.05)
    spectrum = np.abs(np.fft.rfft(d[:, 5]))
    f = np.fft.rfftfreq(len(d), 0.01)
    top = sorted(f[np.argsort(spectrum)[-2:]])
    # once per revolution at 27 Hz; the 54 Hz blade passage folds to 46 Hz
    assert top[0] == pytest.approx(27.0, abs=0.1) and top[1] == pytest.approx(46.0, abs=0.1)
    # everything else is untouched
    for stream in ('encoders', 'magnetometer', 'altimeter', 'platform'):
        np.testing.assert_array_equal(shaken.readings[stream].values,
                                      plain.readings[stream].values)
    np.testing.assert_array_equal(shaken.state, plain.state)


def test_vibration_does_not_depend_on_the_batching():
    _, a = run(VIBRATION, seconds=3.0, ticks_per_batch=500)
    _, b = run(VIBRATION, seconds=3.0, ticks_per_batch=7)
    np.testing.assert_array_equal(a.readings['imu'].values, b.readings['imu'].values)


def test_ideal_sensors_have_no_vibration():
    params = load_sim_parameters(VIBRATION)
    scenario = Scenario.load('experiment1', {'duration_s': 2.0})
    ideal = Simulation(params, scenario, ideal_sensors=True).run()
    plain = Simulation(load_sim_parameters(), scenario, ideal_sensors=True).run()
    np.testing.assert_array_equal(ideal.readings['imu'].values, plain.readings['imu'].values)


def _rotation_angle(q_noisy, q_true):
    # angle of q_noisy q_true^-1, rad
    dot = np.abs(np.einsum('ij,ij->i', q_noisy, q_true))
    return 2.0 * np.arccos(np.clip(dot, -1.0, 1.0))


def test_platform_odometry_noise_has_its_std_and_the_message_says_so(runs):
    (_, plain), _, (sim, noisy) = runs
    a, b = plain.readings['platform'].values, noisy.readings['platform'].values
    np.testing.assert_array_equal(b[:, 0:3], a[:, 0:3])        # the position stays exact
    dv = b[:, 7:10] - a[:, 7:10]
    # 2000 samples per axis: 1.6 % std error of the std, 5 % is 3 of them
    np.testing.assert_allclose(dv.std(axis=0), 0.05, rtol=0.05)
    assert np.abs(dv.mean(axis=0)).max() < 4 * 0.05 / math.sqrt(len(dv))
    # three independent axes of 0.1 deg: the angle is Maxwell distributed, rms sqrt(3) 0.1
    angle = np.degrees(_rotation_angle(b[:, 3:7], a[:, 3:7]))
    assert np.sqrt(np.mean(angle ** 2)) == pytest.approx(math.sqrt(3.0) * 0.1, rel=0.05)
    np.testing.assert_allclose(np.linalg.norm(b[:, 3:7], axis=1), 1.0, atol=1e-12)
    # the other sensors do not move
    for stream in ('imu', 'encoders', 'magnetometer', 'altimeter'):
        np.testing.assert_array_equal(noisy.readings[stream].values,
                                      plain.readings[stream].values)
    topic = sim.params['topics.platform_odom']
    message = next(m for _, _, t, m in SimTopics(sim).events(noisy) if t == topic)
    np.testing.assert_allclose(np.diag(message.pose.covariance.reshape(6, 6)),
                               [0, 0, 0] + [math.radians(0.1) ** 2] * 3)
    np.testing.assert_allclose(np.diag(message.twist.covariance.reshape(6, 6)),
                               [0.05 ** 2] * 3 + [0, 0, 0])


def test_exact_odometry_keeps_a_zero_covariance(runs):
    (sim, plain), _, _ = runs
    topic = sim.params['topics.platform_odom']
    message = next(m for _, _, t, m in SimTopics(sim).events(plain) if t == topic)
    assert not np.any(message.pose.covariance) and not np.any(message.twist.covariance)
