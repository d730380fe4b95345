"""
The filter's first state and its covariance: the linearised initialisation against a Monte Carlo.

The first state is a function of the first measurements and the bias estimates
(:mod:`tethered_ukf.initialisation`); its covariance must be that function's. Here the
measurement noise and the biases are drawn, the real initialisation map is run on each draw,
and the sample covariance of its error is compared with ``P0``.
"""

import dataclasses
import math

import numpy as np
import pytest
from tethered_ukf import initialisation as init
from tethered_ukf import model
from tethered_ukf import quaternion as quat
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.samples import ImuSample

G = 9.80665
DRAWS = 4000


@pytest.fixture(scope='module')
def settings():
    return EstimatorSettings.load()


def truth(settings, platform_quat):
    """Return a tilted, turned helicopter on 9 m of tether and its true first samples."""
    q = quat.quaternion_from_euler(math.radians(1.5), math.radians(-2.0), math.radians(35.0))
    x = np.zeros(model.NX)
    x[model.P] = [math.radians(3.0), math.radians(-2.0), 9.0]
    x[model.Q] = q
    R = quat.rotation_matrix(q)
    s3 = quat.rotation_matrix(platform_quat)[:, 2]
    c3 = R @ model.tether_direction_body(x[0], x[1])
    # eqs. 49-50 forward: the range along the platform's normal, read vertically
    range_m = (x[2] * float(c3 @ s3) + float((R @ settings.model.altimeter_from_joint_m) @ s3)) \
        / s3[2]
    return x, R.T @ np.array([0.0, 0.0, G]), R.T @ settings.model.earth_field_enu_T, range_m


def projected(P, q):
    """Return P with the quaternion block's norm direction projected out."""
    T = np.eye(model.NX)
    T[model.Q, model.Q] -= np.outer(q, q)
    return T @ P @ T.T


@pytest.mark.parametrize('count, acceleration', [(1, 0.2), (20, 0.2), (1, 0.0), (20, 0.0)])
def test_the_initial_covariance_is_that_of_the_initialisation(settings, count, acceleration):
    # A slightly tilted platform, and the accelerometer averaged over `count` samples.
    platform = quat.quaternion_from_euler(math.radians(2.0), 0.0, 0.0)
    x_true, accel, field, range_m = truth(settings, platform)
    # the default vehicle acceleration, and none (where the averaging shows alone)
    noise = dataclasses.replace(init.StartNoise.from_settings(settings),
                                acceleration_m_s2=acceleration)
    # the bias prior of a reset: correlated, as the running filter leaves it
    A = np.diag(settings.initial_std[model.BA.start:])
    bias_cov = A @ (np.eye(9) + 0.3 * np.eye(9, k=6) + 0.3 * np.eye(9, k=-6)) @ A
    first = init.FirstSamples(accel, count, x_true[0], x_true[1], field, range_m,
                              np.zeros(3), platform)
    x0, S0 = init.initial_state(first, np.zeros(9), bias_cov, noise, settings.model,
                                settings.initial_std)
    P0 = S0 @ S0.T
    rng = np.random.default_rng(7)
    errors = np.empty((DRAWS, model.NX))
    bias = rng.multivariate_normal(np.zeros(9), bias_cov, size=DRAWS)
    for i in range(DRAWS):
        # the vehicle's own mean acceleration over the window reads as a tilt
        a = accel + bias[i, :3] + (noise.accel_m_s2 * rng.standard_normal((count, 3))).mean(0) \
            + noise.acceleration_m_s2 * rng.standard_normal(3)
        m = field + bias[i, 6:] + noise.field_T * rng.standard_normal(3)
        q1, q2 = x_true[:2] + noise.encoders_rad * rng.standard_normal(2)
        drawn = init.FirstSamples(a, count, q1, q2, m,
                                  range_m + noise.range_m * rng.standard_normal(), np.zeros(3),
                                  platform)
        # the estimator's bias estimate is 0, the truth the drawn bias
        x = init.start_state(drawn, drawn.z(np.zeros(9)), settings.model)
        truth_i = x_true.copy()
        truth_i[model.BA.start:] = bias[i]
        errors[i] = x - truth_i
    # the velocity is not the map's: its initial.* variance, no draw
    assert np.allclose(P0[model.V, model.V], np.diag(settings.initial_std[model.V] ** 2))
    keep = np.r_[0:3, 6:19]
    sample = projected(np.cov(errors.T), x_true[model.Q])[np.ix_(keep, keep)]
    predicted = projected(P0, x0[model.Q])[np.ix_(keep, keep)]
    std_s, std_p = np.sqrt(np.diag(sample)), np.sqrt(np.diag(predicted))
    informative = std_p > 0.0
    # 4000 draws: a standard deviation to about 1.1 %, a correlation to about 0.016
    assert np.allclose(std_s[informative], std_p[informative], rtol=0.06)
    corr_s = sample / np.outer(std_s, std_s)
    corr_p = predicted / np.outer(std_p, std_p)
    assert np.max(np.abs(corr_s - corr_p)) < 0.07
    # the tilt is the accelerometer bias over g: the canonical correlations of the tilt
    # (the quaternion's x, y) with the x, y accelerometer biases are about sigma_b /
    # sqrt(sigma_b^2 + sigma_n^2 / count + sigma_a^2), with sigma_a the vehicle's mean
    # acceleration (initial.acceleration_m_s2, 0.2): 0.44 for one sample or 20; without
    # it 0.93 for one sample and 0.996 for 20; not 0
    t = [keep.tolist().index(i) for i in (7, 8)]
    b = [keep.tolist().index(i) for i in (10, 11)]
    rho = []
    for C in (sample, predicted):
        Wt = np.linalg.inv(np.linalg.cholesky(C[np.ix_(t, t)]))
        Wb = np.linalg.inv(np.linalg.cholesky(C[np.ix_(b, b)]))
        rho.append(np.linalg.svd(Wt @ C[np.ix_(t, b)] @ Wb.T, compute_uv=False))
    assert init.StartNoise.from_settings(settings).acceleration_m_s2 == 0.2
    expected = 0.1 / math.hypot(0.1, noise.accel_m_s2[0] / math.sqrt(count),
                                noise.acceleration_m_s2)
    # a canonical correlation's standard error is about (1 - rho^2) / sqrt(draws); near 1
    # the sample's own spread dominates (0.006 at 4000 draws)
    assert rho[1] == pytest.approx(
        rho[0], abs=max(0.006, 3.0 * (1.0 - expected ** 2) / math.sqrt(DRAWS)))
    assert rho[1] == pytest.approx([expected, expected], abs=0.015)


def test_without_magnetometer_and_altimeter_the_yaw_and_q3_keep_their_initial_sigma(settings):
    x_true, accel, _, _ = truth(settings, quat.IDENTITY.copy())
    first = init.FirstSamples(accel, 1, x_true[0], x_true[1], None, None, np.zeros(3),
                              quat.IDENTITY.copy(), yaw_rad=0.4, length_m=12.0)
    x0, S0 = init.initial_state(first, np.zeros(9), np.diag(settings.initial_std[10:] ** 2),
                                init.StartNoise.from_settings(settings), settings.model,
                                settings.initial_std)
    P0 = S0 @ S0.T
    assert x0[2] == 12.0 and math.sqrt(P0[2, 2]) == pytest.approx(settings.initial_std[2])
    assert quat.euler_from_quaternion(x0[model.Q])[2] == pytest.approx(0.4, abs=1e-9)
    # the yaw's variance: a rotation about the vertical of sigma initial.attitude_deg
    u = 0.5 * quat.multiply(np.array([0.0, 0.0, 0.0, 1.0]), x0[model.Q])
    u /= np.linalg.norm(u)
    yaw_std = 2.0 * math.sqrt(u @ P0[model.Q, model.Q] @ u)
    assert yaw_std == pytest.approx(2.0 * settings.initial_std[model.Q][0], rel=0.01)


def test_the_window_turns_each_sample_into_the_last_ones_axes():
    # A body coning at up to 30 deg/s for 0.5 s: its gravity reading turns by up to 8 deg.
    # In the last sample's axes every sample must read the same specific force.
    from scipy.spatial.transform import Rotation
    rate_hz, n = 100.0, 50
    t = np.arange(n) / rate_hz
    w = np.column_stack((np.radians(30.0) * np.cos(2.0 * t), np.radians(20.0) * np.sin(3.0 * t),
                         np.full(n, np.radians(10.0))))
    # the body's attitude by the same trapezoid, on a 100x finer grid (the truth)
    fine = 100
    R = [Rotation.identity()]
    for k in range(n - 1):
        for j in range(fine):
            s = (j + 0.5) / fine
            turn = ((1 - s) * w[k] + s * w[k + 1]) / rate_hz / fine
            R.append(R[-1] * Rotation.from_rotvec(turn))
    fine_R, R = R, R[::fine]
    gravity = np.array([0.0, 0.0, G])
    samples = [ImuSample(t[k], R[k].inv().apply(gravity), w[k]) for k in range(n)]
    window = init.accel_window(samples)
    expected = R[-1].inv().apply(gravity)
    # the trapezoid's second-order error against the finer truth: well under 1e-3 m/s^2
    assert np.allclose(window.mean_m_s2, expected, atol=2e-3)
    assert np.max(np.abs(window.scatter_m2_s4)) < 1e-5
    # without the gyro the mean is off by the turn: about 0.5 m/s^2 (3 deg)
    plain = np.mean([s.accel_m_s2 for s in samples], axis=0)
    assert np.linalg.norm(plain - expected) > 0.3
    assert window.count == n
    # a gyro bias is taken out of the rates: a biased gyro gives the same mean
    biased = [ImuSample(s.stamp_s, s.accel_m_s2, s.gyro_rad_s + 0.01) for s in samples]
    assert np.allclose(init.accel_window(biased, np.full(3, 0.01)).mean_m_s2,
                       window.mean_m_s2, atol=1e-12)
    # a field sample between two IMU samples (a magnetometer's, older than the start)
    field = np.array([0.0, 23e-6, -41e-6])
    tau = t[30] + 0.5 / rate_hz
    read = fine_R[30 * fine + fine // 2].inv().apply(field)
    assert np.allclose(window.to_last(tau, read), R[-1].inv().apply(field), atol=1e-8)
    assert np.linalg.norm(read - R[-1].inv().apply(field)) > 1e-6   # it did turn
    assert np.allclose(window.to_last(t[-1] + 0.1, read), read)      # ahead: as it is
    with pytest.raises(ValueError, match='no accelerometer samples'):
        init.accel_window([])


def test_to_last_is_exact_where_the_rate_is_the_trapezoids():
    # A body whose rate is constant over each interval, at the mean of the gyro samples at
    # its ends, turning about an axis that changes from one interval to the next: the
    # window's rotations are then exact, and so is a vector's at any stamp (or the
    # composition order, which does not commute here, is wrong).
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(11)
    n, dt = 30, 0.01
    r = rng.normal(0.0, 1.0, (n - 1, 3))                     # rad/s per interval
    w = np.zeros((n, 3))
    w[0] = rng.normal(0.0, 1.0, 3)
    for k in range(n - 1):
        w[k + 1] = 2.0 * r[k] - w[k]
    R = [Rotation.identity()]
    for k in range(n - 1):
        R.append(R[-1] * Rotation.from_rotvec(r[k] * dt))
    t = 5.0 + dt * np.arange(n)
    samples = [ImuSample(t[k], R[k].inv().apply([0.0, 0.0, G]), w[k]) for k in range(n)]
    window = init.accel_window(samples)
    field = np.array([0.0, 23e-6, -41e-6])
    expected = R[-1].inv().apply(field)
    for tau, truth in ((t[7] + 0.3 * dt, R[7] * Rotation.from_rotvec(r[7] * 0.3 * dt)),
                       (t[0] - 0.2, R[0] * Rotation.from_rotvec(-r[0] * 0.2))):
        read = truth.inv().apply(field)
        assert np.allclose(window.to_last(tau, read), expected, rtol=0.0, atol=1e-17)
        assert np.linalg.norm(read - expected) > 1e-6           # it did turn
    assert np.allclose(window.mean_m_s2, np.mean([R[-1].inv().apply([0.0, 0.0, G])] * n,
                                                 axis=0), atol=1e-12)


def test_a_start_takes_the_scatter_where_it_exceeds_the_noise(settings):
    noise = init.StartNoise.from_settings(settings)
    configured = np.diag(noise.accel_m_s2 ** 2)
    rng = np.random.default_rng(3)
    # calm samples: the configured noise, unchanged but for the sampling spread of 50
    calm = noise.accel_m_s2 * rng.standard_normal((50, 3))
    cov, ratio = noise.accel_per_sample(np.cov(calm.T))
    assert 1.0 <= ratio < 2.0
    assert np.all(np.diag(cov) >= np.diag(configured) - 1e-18)
    assert np.allclose(np.sqrt(np.diag(cov)), noise.accel_m_s2, rtol=0.45)
    # vibration along x and y of 0.85 m/s^2 rms (config/hard_vibration.yaml): taken
    shaken = calm + np.column_stack((0.85 * np.sqrt(2.0) * np.sin(np.arange(50) * 1.7),
                                     0.85 * np.sqrt(2.0) * np.cos(np.arange(50) * 1.7),
                                     np.zeros(50)))
    cov, ratio = noise.accel_per_sample(np.cov(shaken.T))
    assert ratio > init_ratio_floor(noise)
    assert np.sqrt(cov[0, 0]) == pytest.approx(0.85, rel=0.1)
    assert np.sqrt(cov[2, 2]) == pytest.approx(noise.accel_m_s2[2], rel=0.45)
    # the covariance is the scatter's along its large directions, PSD everywhere
    assert np.all(np.linalg.eigvalsh(cov) > 0.0)
    # and the start's covariance of the mean: the per-sample over N plus the acceleration
    first = init.FirstSamples(np.array([0.0, 0.0, G]), 50, 0.0, 0.0, None, None, np.zeros(3),
                              quat.IDENTITY.copy(), accel_scatter_m2_s4=np.cov(shaken.T))
    C = init.start_inputs_covariance(first, noise, np.eye(9))
    assert np.allclose(C[0:3, 0:3], cov / 50 + 0.2 ** 2 * np.eye(3), rtol=1e-12)
    assert init.accel_sample_covariance(configured, None) == (configured, 1.0)


def init_ratio_floor(noise):
    """Return half the variance ratio of 0.85 m/s^2 of vibration to the configured noise."""
    return 0.5 * (0.85 / noise.accel_m_s2[0]) ** 2
