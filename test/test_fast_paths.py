"""The shortcuts of the estimator's hot path give what the checked, plain code gives."""

import numpy as np
import pytest
from tethered_ukf import model
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.integrity import IntegrityMonitor


def test_integrity_window_mean_survives_a_huge_nis_leaving_the_window():
    monitor = IntegrityMonitor(1.0, 3.0, 10.0, {'encoders': 10.0})
    monitor.start(0.0)
    # a wild value (1e20 per degree of freedom) then consistent ones at 2.9, just below the
    # warning threshold: a running sum that subtracted 1e20 again would have lost them all
    monitor.predicted('encoders', 0.0, 1e20, False)
    assert monitor.health(0.0, False).level == 'error'
    for k in range(1, 300):
        monitor.predicted('encoders', k * 0.01, 2.9, True)
    health = monitor.health(2.99, False)
    assert health.level == 'ok', health.reasons
    # and the window mean is exact: 3.1 per degree of freedom is a warning
    for k in range(300, 500):
        monitor.predicted('encoders', k * 0.01, 3.2, True)
    health = monitor.health(4.99, False)
    assert health.level == 'warn'
    assert health.reasons[0].startswith('encoders NIS 3.2 per degree of freedom')


@pytest.mark.parametrize('columns', [1, 81])
def test_trusted_process_input_propagates_like_the_validated_one(columns):
    settings = EstimatorSettings.load()
    tethered = model.TetheredHelicopterModel(settings.model)
    rng = np.random.default_rng(3)
    X = np.zeros((model.NX, columns))
    X[model.P] = [[0.1], [-0.2], [10.0]] + 0.01 * rng.standard_normal((3, columns))
    X[model.V] = 0.3 * rng.standard_normal((3, columns))
    X[model.Q] = [[0.98], [0.1], [-0.1], [0.15]] + 0.01 * rng.standard_normal((4, columns))
    X[model.BA.start:] = 1e-3 * rng.standard_normal((9, columns))
    V = rng.standard_normal((model.NV, columns))
    values = {'accel_m_s2': np.array([0.3, -0.2, 9.9]),
              'gyro_rad_s': np.array([0.1, 0.2, -0.3]),
              'gyro_prev_rad_s': np.array([0.09, 0.21, -0.3]), 'dt_s': 0.01,
              'platform_velocity_enu_m_s': np.array([0.5, 0.0, -0.1]),
              'platform_quat': np.array([1.0, 0.0, 0.0, 0.0])}
    checked = tethered.f(X, V, model.ProcessInput(**values))
    trusted = tethered.f(X, V, model.ProcessInput.trusted(**values))
    np.testing.assert_array_equal(trusted, checked)
    # and f on the columns agrees with the pure functions of the equations (eqs. 34, 46)
    q = X[model.Q] / np.linalg.norm(X[model.Q], axis=0)
    w_t = values['gyro_rad_s'][:, None] - X[model.BG] - V[model.NG] / np.sqrt(0.01)
    p_dot = model.tether_rates(X[model.P], q, X[model.V], w_t,
                               values['platform_velocity_enu_m_s'],
                               settings.model.com_above_joint_m)
    np.testing.assert_allclose(checked[model.P], X[model.P] + 0.01 * p_dot, rtol=0, atol=1e-13)


@pytest.mark.parametrize('seed', range(5))
def test_f_mean_is_f_without_noise_in_floats(seed):
    settings = EstimatorSettings.load()
    tethered = model.TetheredHelicopterModel(settings.model)
    rng = np.random.default_rng(seed)
    x = np.concatenate(([0.3, -0.2, 12.0], rng.standard_normal(3),
                        1.1 * rng.standard_normal(4),      # not a unit quaternion
                        0.05 * rng.standard_normal(6), 1e-6 * rng.standard_normal(3)))
    gyro = 0.5 * rng.standard_normal(3)
    u = model.ProcessInput(accel_m_s2=[0.2, 0.1, 9.7] + rng.standard_normal(3),
                           gyro_rad_s=gyro, gyro_prev_rad_s=gyro - 0.01,
                           dt_s=0.004 + 0.01 * rng.random(),
                           platform_velocity_enu_m_s=rng.standard_normal(3),
                           angular_accel_rad_s2=None if seed % 2 else rng.standard_normal(3))
    expected = tethered.f(x, None, u)
    got = tethered.f_mean(x, u)
    assert got.shape == (model.NX,)
    np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-15)
    # at rest with no rate: the exact zero-angle limit, the attitude unchanged
    u.gyro_rad_s[:] = x[model.BG]
    assert np.array_equal(tethered.f_mean(x, u)[model.Q], x[model.Q])


def test_block_nis_is_the_quadratic_form_of_the_block_covariance():
    from tethered_ukf.srukf import MeasurementPrediction
    rng = np.random.default_rng(11)
    Sy = np.tril(rng.standard_normal((6, 6))) + 3.0 * np.eye(6)
    mp = MeasurementPrediction(prediction=None, y=rng.standard_normal(6), Sy=Sy,
                               Pxy=np.zeros((19, 6)))
    y = rng.standard_normal(6)
    P = Sy @ Sy.T
    for rows in (slice(0, 2), slice(2, 3), slice(3, 6)):
        e = (y - mp.y)[rows]
        expected = e @ np.linalg.inv(P[rows, rows]) @ e
        assert mp.nis(y, rows) == pytest.approx(expected, rel=1e-12)
    z = np.linalg.solve(Sy, y - mp.y)
    assert mp.nis(y) == pytest.approx(z @ z, rel=1e-12)


@pytest.mark.parametrize('field', [[2e-5, -1e-5, 4e-5], [3e-5, 0.0, 0.0], [0.0, -2e-5, 0.0],
                                   [1e-5, 1e-5, 1e-5], [-4e-5, 3e-5, -1e-6]])
def test_tangent_basis_in_floats_is_the_cross_product_basis(field):
    from tethered_ukf.fusion import tangent_basis
    f = np.array(field)
    m = f / np.linalg.norm(f)
    helper = np.zeros(3)
    helper[np.argmin(np.abs(m))] = 1.0
    e1 = np.cross(m, helper)
    e1 /= np.linalg.norm(e1)
    B = tangent_basis(f)
    np.testing.assert_allclose(B, np.vstack((e1, np.cross(m, e1))), rtol=0, atol=1e-15)
    np.testing.assert_allclose(B @ B.T, np.eye(2), atol=1e-15)
    np.testing.assert_allclose(B @ m, 0.0, atol=1e-15)
