"""Sensor models: drawn errors, noise statistics, the IMU at hover, lever arm, altimeter."""

import math

import numpy as np
from pygeomag import GeoMag
import pytest
from scipy.spatial.transform import Rotation

from tethered_ukf.sim import sensors
from tethered_ukf.sim.parameters import load_sim_parameters
from tethered_ukf.sim.scenario import Scenario
from tethered_ukf.sim.simulator import concatenate, Simulation

G = 9.80665


def run(scenario='experiment1', ideal=False, scenario_overrides=None, seed=None, **overrides):
    sim = Simulation(load_sim_parameters(None, overrides),
                     Scenario.load(scenario, scenario_overrides), ideal_sensors=ideal,
                     seed=seed)
    return sim, sim.run()


def test_nominal_noise_follows_the_filter_conventions():
    nominal = sensors.NominalNoise.from_parameters(load_sim_parameters())
    assert nominal.accel_m_s2 == pytest.approx(400e-6 * G * 10.0)      # 0.0392 m/s^2
    assert nominal.gyro_rad_s == pytest.approx(math.radians(0.05))
    assert nominal.encoder_rad == pytest.approx(math.radians(0.5))
    assert nominal.altimeter_m == 0.1
    assert nominal.magnetometer_T == pytest.approx(0.4e-6)


def test_drawn_errors_are_uniform_within_the_paper_bounds():
    nominal = sensors.NominalNoise.from_parameters(load_sim_parameters())
    draws = [sensors.SensorErrors.draw(nominal, np.random.default_rng(s)) for s in range(3000)]
    std = np.array([d.gyro_std_rad_s for d in draws]).ravel() / nominal.gyro_rad_s
    bias = np.array([d.accel_bias_m_s2 for d in draws]).ravel() / nominal.accel_m_s2
    assert 0.0 < std.min() and std.max() <= 1.0
    # 9000 draws each: tolerances are 4 standard errors.
    assert std.mean() == pytest.approx(0.5, abs=0.013)          # U(0, 1]: mean 1/2
    assert np.abs(bias).max() <= 2.0
    assert bias.mean() == pytest.approx(0.0, abs=0.05)
    assert bias.var() == pytest.approx(4.0 / 3.0, rel=0.04)     # U[-2, 2]: variance 4/3
    named = dict(draws[0].named())
    assert len(named) == 21 and named['altimeter_noise_std'] > 0.0
    restored = sensors.SensorErrors.from_named(named)
    np.testing.assert_array_equal(restored.mag_bias_T, draws[0].mag_bias_T)
    np.testing.assert_array_equal(restored.encoder_std_rad, draws[0].encoder_std_rad)


@pytest.fixture(scope='module')
def noisy():
    # Experiment 1 (the helicopter moves, the tether tilts), one seed, 50 s.
    return run('experiment1', seed=7)


@pytest.fixture(scope='module')
def ideal():
    return run('experiment1', ideal=True, seed=7)


def test_noise_std_and_bias_match_what_was_drawn(noisy, ideal):
    sim, data = noisy
    _, truth = ideal
    e = sim.errors
    # Same seed, same physics: the ideal run's readings are the noisy run's truth.
    cases = [
        ('imu', slice(0, 3), e.gyro_bias_rad_s, e.gyro_std_rad_s),
        ('imu', slice(3, 6), e.accel_bias_m_s2, e.accel_std_m_s2),
        ('magnetometer', slice(0, 3), e.mag_bias_T, e.mag_std_T),
        ('encoders', slice(0, 2), np.zeros(2), e.encoder_std_rad),
        ('altimeter', slice(0, 1), np.zeros(1), e.altimeter_std_m),
    ]
    for stream, columns, bias, std in cases:
        measured = data.readings[stream].values.reshape(len(data.readings[stream].rows), -1)
        exact = truth.readings[stream].values.reshape(measured.shape)
        error = (measured - exact)[:, columns]
        n = len(error)
        assert n >= 500, stream
        # Mean within 5 standard errors of the drawn bias, std within 6 of its own error.
        np.testing.assert_allclose(error.mean(axis=0), bias, atol=5 * std.max() / math.sqrt(n))
        np.testing.assert_allclose(error.std(axis=0), std, rtol=6 / math.sqrt(2 * n))
    assert np.abs(e.gyro_bias_rad_s).max() > 0.0 and np.abs(e.mag_bias_T).max() > 0.0


def test_ideal_sensors_have_no_errors(ideal):
    sim, _ = ideal
    assert all(v == 0.0 for _, v in sim.errors.named())


def test_imu_reads_plus_g_on_h3_and_the_earth_field_at_hover():
    sim, data = run('hover', ideal=True, scenario_overrides={'duration_s': 2.0})
    imu = data.readings['imu'].values
    np.testing.assert_allclose(imu[:, :3], 0.0, atol=1e-12)
    np.testing.assert_allclose(imu[:, 3:], np.tile([0.0, 0.0, G], (len(imu), 1)), atol=1e-9)
    # Level and facing east: body axes are the world's, so the reading is B0 (ENU).
    geomag = GeoMag(coefficients_file='wmm/WMM_2010.COF').calculate(
        glat=37.41, glon=-5.99, alt=0.0, time=2012.5)
    b0 = np.array([geomag.y, geomag.x, -geomag.z]) * 1e-9
    np.testing.assert_allclose(data.readings['magnetometer'].values,
                               np.tile(b0, (20, 1)), rtol=1e-9)
    assert b0[2] < 0.0 and b0[1] > 2e-5                 # northern hemisphere: down, north


def test_accelerometer_lever_arm_matches_the_imu_trajectory():
    # A large lever arm, everything at 1 kHz, so central differences of the IMU's position
    # give its acceleration accurately.
    arm = [0.5, 0.3, -0.4]
    rates = {f'rates.{k}_hz': 1000 for k in ('imu', 'encoders', 'platform', 'truth')}
    sim, data = run('experiment1', ideal=True, scenario_overrides={'duration_s': 12.0},
                    **{'geometry.imu_from_com_m': arm, 'controller_rate_hz': 1000}, **rates)
    rot = Rotation.from_quat(data.quaternion[:, [1, 2, 3, 0]])
    imu_position = data.position_m + rot.apply(arm)
    h = 1e-3
    accel_world = (imu_position[2:] - 2 * imu_position[1:-1] + imu_position[:-2]) / h ** 2
    expected = rot[1:-1].inv().apply(accel_world + [0.0, 0.0, G])
    reading = data.readings['imu'].values[1:-1, 3:]
    at_com = rot[1:-1].inv().apply(data.acceleration_m_s2[1:-1] + [0.0, 0.0, G])
    # The lever arm matters here (well above the tolerance), and is modelled right.
    assert np.abs(at_com - expected).max() > 0.1
    assert np.abs(reading - expected).max() < 2e-3


def test_altimeter_solves_equation_49_over_a_rolling_deck():
    deck = {'platform.roll_amplitude_deg': 8.0, 'platform.pitch_amplitude_deg': 5.0,
            'platform.heave_amplitude_m': 0.3, 'duration_s': 12.0}
    sim, data = run('experiment1', ideal=True, scenario_overrides=deck)
    r = data.readings['altimeter'].rows
    rot = Rotation.from_quat(data.quaternion[r][:, [1, 2, 3, 0]])
    deck_rot = Rotation.from_quat(data.platform.quaternion[r][:, [1, 2, 3, 0]])
    joint = data.position_m[r] - 0.3 * rot.apply([0.0, 0.0, 1.0])
    pa = joint + rot.apply(sim.geometry.altimeter_from_joint_m)
    s1, s2 = deck_rot.apply([1.0, 0.0, 0.0]), deck_rot.apply([0.0, 1.0, 0.0])
    expected = []
    for i in range(len(r)):
        # x s1 + y s2 + q_alt n3 = PA - PS
        a = np.column_stack([s1[i], s2[i], [0.0, 0.0, 1.0]])
        expected.append(np.linalg.solve(a, pa[i] - data.platform.position_m[r][i])[2])
    np.testing.assert_allclose(data.readings['altimeter'].values, expected, atol=1e-9)
    flat = pa[:, 2] - data.platform.position_m[r][:, 2]
    assert np.abs(np.asarray(expected) - flat).max() > 0.05     # the tilt matters


def test_altimeter_span_and_encoder_quantisation():
    err = sensors.SensorErrors.ideal()
    rng = np.random.default_rng(0)
    out = sensors.altimeter(np.array([0.1, 5.0, 150.0]), err, rng, 0.2, 100.0)
    assert out[0] == -np.inf and out[1] == 5.0 and out[2] == np.inf
    step = 2 * math.pi / 4096
    q = sensors.encoders(np.array([0.1234, -0.5]), np.array([0.0, 0.7777]), err, rng, bits=12)
    np.testing.assert_allclose(q / step, np.round(q / step), atol=1e-9)
    assert np.abs(q - [[0.1234, 0.0], [-0.5, 0.7777]]).max() <= step / 2 + 1e-12


def test_readings_do_not_depend_on_the_batch_size():
    sim = Simulation(load_sim_parameters(), Scenario.load('experiment1', {'duration_s': 3.0}))
    a = concatenate(list(sim.batches(ticks_per_batch=7)))
    b = concatenate(list(sim.batches(ticks_per_batch=300)))
    for stream in ('imu', 'encoders', 'magnetometer', 'altimeter'):
        np.testing.assert_array_equal(a.readings[stream].rows, b.readings[stream].rows)
        np.testing.assert_array_equal(a.readings[stream].values, b.readings[stream].values)
    np.testing.assert_array_equal(a.state, b.state)
    other = Simulation(load_sim_parameters(), Scenario.load('experiment1', {'duration_s': 3.0}),
                       seed=2).run()
    assert not np.array_equal(other.readings['imu'].values, a.readings['imu'].values)
