"""
The filter's first state and its covariance: the linearised initialisation against a Monte Carlo.

The first state is a function of the first measurements and the bias estimates
(:mod:`tethered_ukf.initialisation`); its covariance must be that function's. Here the
measurement noise and the biases are drawn, the real initialisation map is run on each draw,
and the sample covariance of its error is compared with ``P0``.
"""

import math

import numpy as np
import pytest
from tethered_ukf import initialisation as init
from tethered_ukf import model
from tethered_ukf import quaternion as quat
from tethered_ukf.estimator import EstimatorSettings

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


@pytest.mark.parametrize('count', [1, 20])
def test_the_initial_covariance_is_that_of_the_initialisation(settings, count):
    # A slightly tilted platform, and the accelerometer averaged over `count` samples.
    platform = quat.quaternion_from_euler(math.radians(2.0), 0.0, 0.0)
    x_true, accel, field, range_m = truth(settings, platform)
    noise = init.StartNoise.from_settings(settings)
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
        a = accel + bias[i, :3] + (noise.accel_m_s2 * rng.standard_normal((count, 3))).mean(0)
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
    # sqrt(sigma_b^2 + sigma_n^2 / count), 0.93 for one sample and 0.996 for 20, not 0
    t = [keep.tolist().index(i) for i in (7, 8)]
    b = [keep.tolist().index(i) for i in (10, 11)]
    rho = []
    for C in (sample, predicted):
        Wt = np.linalg.inv(np.linalg.cholesky(C[np.ix_(t, t)]))
        Wb = np.linalg.inv(np.linalg.cholesky(C[np.ix_(b, b)]))
        rho.append(np.linalg.svd(Wt @ C[np.ix_(t, b)] @ Wb.T, compute_uv=False))
    expected = 0.1 / math.hypot(0.1, noise.accel_m_s2[0] / math.sqrt(count))
    assert rho[1] == pytest.approx(rho[0], abs=0.006)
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
