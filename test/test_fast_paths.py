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
    for rows in (slice(0, 2), slice(2, 3), slice(3, 6), slice(0, 6), slice(None, 3), slice(0, 1)):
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


def _reference_transform(x, x_horizon, S, d, gyro_noise):
    """Return the output transform as it was written before (all 39 points, vectorised)."""
    from tethered_ukf import quaternion as quat
    nx = model.NX
    g = np.sqrt(nx)
    X = np.empty((nx, 2 * nx + 2))
    X[:, :2 * nx + 1] = x_horizon[:, None]
    X[:, 1:nx + 1] += g * S
    X[:, nx + 1:2 * nx + 1] -= g * S
    X[:, -1] = x
    q_points = quat.normalise(X[model.Q])
    r = quat.rotation_matrix(q_points)
    arm = X[2] * model.tether_direction_body(X[0], X[1])
    arm[2] += d
    position = np.einsum('mij,jm->im', r, arm)
    v_body = np.einsum('mji,jm->im', r, X[model.V])
    rotation = quat.to_rotation_vector(quat.multiply(q_points[:, :-1],
                                                     quat.conjugate(x_horizon[model.Q])))
    Z = np.vstack((position[:, :-1], rotation, v_body[:, :-1], -X[model.BG, :-1]))
    wm = np.full(2 * nx + 1, 0.5 / nx)
    wm[0] = 0.0
    wc = wm.copy()
    wc[0] = 2.0
    z_mean = Z @ wm
    z_mean[3:6] = 0.0
    dZ = Z - z_mean[:, None]
    C = (dZ * wc) @ dZ.T
    twist = C[6:, 6:].copy()
    twist[3:, 3:] += np.eye(3) * gyro_noise ** 2
    q = q_points[:, -1]
    return {'pose_covariance': C[:6, :6], 'twist_covariance': twist,
            'position_enu_m': position[:, -1], 'velocity_body_m_s': v_body[:, -1],
            'quaternion': q, 'euler_rad': quat.euler_from_quaternion(q),
            'covariance': S @ S.T, 'tether_std': np.sqrt(np.diag(S @ S.T)[:3])}


def _random_state(rng):
    x = np.zeros(model.NX)
    x[model.P] = [0.1, -0.2, 10.0] + 0.05 * rng.standard_normal(3)
    x[model.V] = 0.3 * rng.standard_normal(3)
    q = [0.9, 0.1, -0.3, 0.2] + 0.1 * rng.standard_normal(4)
    x[model.Q] = q / np.linalg.norm(q)
    x[model.BA.start:] = 1e-3 * rng.standard_normal(9)
    return x


@pytest.mark.parametrize('seed', range(6))
def test_published_quantities_equal_the_full_39_point_transform(seed):
    from tethered_ukf.outputs import describe
    from tethered_ukf.samples import ImuSample
    rng = np.random.default_rng(seed)
    x_horizon = _random_state(rng)
    x = x_horizon + 1e-3 * rng.standard_normal(model.NX)
    A = rng.standard_normal((model.NX, model.NX)) * np.r_[[0.01] * 10, [1e-3] * 9]
    S = np.linalg.cholesky(A @ A.T + 1e-8 * np.eye(model.NX))
    if seed >= 4:
        # a factor that is not triangular (none the filter makes): every point transformed
        S = S @ np.linalg.qr(rng.standard_normal((model.NX, model.NX)))[0]
    imu = ImuSample(12.5, np.array([0.1, 0.2, 9.8]), np.array([0.01, -0.02, 0.03]))
    e = describe(x, x_horizon, S, imu, 0.3, 0.002, platform_known=False, sensors=(),
                 innovation=None, nis={}, step_time_s=0.0)
    ref = _reference_transform(x, x_horizon, S, 0.3, 0.002)
    for key, value in ref.items():
        scale = max(np.abs(value).max(), 1e-300)
        assert np.abs(getattr(e, key) - value).max() <= 1e-13 * scale, key
    np.testing.assert_array_equal(e.angular_rate_body_rad_s, imu.gyro_rad_s - x[model.BG])
    np.testing.assert_array_equal(e.tether, x[:3])
    assert e.stamp_ns == 12_500_000_000
    # the estimate keeps its own copies: the filter's arrays may change after the tick
    before = e.pose_covariance.copy()
    S[:] = 0.0
    x_horizon[:] = 0.0
    assert e.covariance.any()
    np.testing.assert_array_equal(e.pose_covariance, before)


def test_euler_angles_in_floats_are_the_vectorised_ones_also_at_gimbal_lock():
    from tethered_ukf import quaternion as quat
    from tethered_ukf.outputs import _euler
    rng = np.random.default_rng(5)
    qs = list(rng.standard_normal((200, 4)))
    half = np.sqrt(0.5)
    qs += [np.array([half, 0.0, half, 0.0]), np.array([half, 0.0, -half, 0.0]),
           np.array([0.5, 0.5, 0.5, -0.5]), np.array([1.0, 0.0, 0.0, 0.0])]
    for q in qs:
        q = q / np.linalg.norm(q)
        np.testing.assert_allclose(_euler(q), quat.euler_from_quaternion(q), rtol=0,
                                   atol=1e-15)


def test_attitude_normalised_in_floats_is_quat_normalise():
    from tethered_ukf import quaternion as quat
    from tethered_ukf.estimator import _normalise_attitude
    rng = np.random.default_rng(8)
    for _ in range(500):
        x = rng.standard_normal(model.NX)
        expected = quat.normalise(x[model.Q])
        _normalise_attitude(x)
        # the same to the last bit with numpy's (4,) dot product order here (one ulp allowed
        # for another build's order)
        np.testing.assert_allclose(x[model.Q], expected, rtol=2.3e-16, atol=0)
    with pytest.raises(ValueError, match='zero or non-finite'):
        _normalise_attitude(np.zeros(model.NX))


@pytest.mark.parametrize('columns', [6, 40])
def test_output_chain_correction_is_the_rotation_and_shift_of_every_column(columns):
    from tethered_ukf import quaternion as quat
    from tethered_ukf.outputs import OutputPredictor
    from tethered_ukf.samples import ImuSample
    rng = np.random.default_rng(2)
    # 40 columns: more than the chain's first buffer holds (a long fusion lag)
    states = [_random_state(rng) for _ in range(columns)]
    imus = [ImuSample(1.0 + 0.01 * k, np.zeros(3), np.zeros(3)) for k in range(columns)]
    step = iter(states[1:])
    predictor = OutputPredictor(lambda x, previous, imu: next(step))
    assert np.array_equal(predictor.follow(states[0], imus[0], tuple(imus[1:])), states[-1])
    # the horizon reaches the second sample with a corrected estimate of it
    x_h = states[1] + 1e-3 * rng.standard_normal(model.NX)
    x_h[model.Q] /= np.linalg.norm(x_h[model.Q])
    out = predictor.follow(x_h, imus[1], tuple(imus[2:]))
    # the code before: every column shifted by the error, its attitude rotated by it
    chain = np.array(states[1:]).T
    error = x_h - chain[:, 0]
    rotation = quat.multiply(x_h[model.Q], quat.conjugate(chain[model.Q, 0]))
    chain += error[:, None]
    chain[model.Q] = quat.normalise(quat.multiply(rotation[:, None],
                                                  chain[model.Q] - error[model.Q, None]))
    np.testing.assert_allclose(out, chain[:, -1], rtol=0, atol=1e-14)
    # and a second correction acts on the corrected chain, as the eager code's did
    x_h2 = chain[:, 1] + 1e-3 * rng.standard_normal(model.NX)
    x_h2[model.Q] /= np.linalg.norm(x_h2[model.Q])
    out = predictor.follow(x_h2, imus[2], tuple(imus[3:]))
    chain = chain[:, 1:]
    error = x_h2 - chain[:, 0]
    rotation = quat.multiply(x_h2[model.Q], quat.conjugate(chain[model.Q, 0]))
    chain += error[:, None]
    chain[model.Q] = quat.normalise(quat.multiply(rotation[:, None],
                                                  chain[model.Q] - error[model.Q, None]))
    np.testing.assert_allclose(out, chain[:, -1], rtol=0, atol=1e-14)


def _limit_biases_numpy(x, limits):
    """Hold the biases within the limits as gating.limit_biases did in numpy before."""
    biases = x[model.BA.start:model.BM.stop]
    if (np.abs(biases) > limits).any():
        x[model.BA.start:model.BM.stop] = np.clip(biases, -limits, limits)
        return True
    return False


def test_bias_limit_in_floats_is_the_numpy_test_and_clip():
    from tethered_ukf.gating import limit_biases
    limits = EstimatorSettings.load().faults.bias_limits
    rng = np.random.default_rng(31)
    beyond = 0
    for k in range(2000):
        x = rng.standard_normal(model.NX)
        x[model.BA.start:] = limits * rng.uniform(-1.2, 1.2, 9) * (k % 2)
        if k % 7 == 0:                       # exactly at a limit: within, on both sides
            i = rng.integers(9)
            x[model.BA.start + i] = limits[i] * rng.choice((-1.0, 1.0))
        if k % 11 == 0:
            x[model.BA.start + rng.integers(9)] = np.nan   # beyond no limit, in both
        a, b = x.copy(), x.copy()
        flag = limit_biases(a, limits)
        assert flag == _limit_biases_numpy(b, limits)
        np.testing.assert_array_equal(a, b)
        beyond += flag
    assert 300 < beyond < 1700               # both branches ran often


def test_attitude_quotients_in_floats_are_numpys_in_place_division():
    from tethered_ukf.estimator import _normalise_attitude
    rng = np.random.default_rng(32)
    for k in range(2000):
        x = rng.standard_normal(model.NX) * 10.0 ** rng.uniform(-3, 3)
        expected = x.copy()
        q = expected[model.Q]
        qw, qx, qy, qz = q.tolist()
        q /= np.sqrt((qw * qw + qy * qy) + (qx * qx + qz * qz))
        _normalise_attitude(x)
        np.testing.assert_array_equal(x, expected)


def _estimate_fields(rng):
    return {'platform_known': True, 'sensors': ('encoders', 'altimeter'),
            'innovation': rng.standard_normal(3), 'nis': {'encoders': 1.5, 'altimeter': 0.2},
            'step_time_s': 1e-4, 'fusion_stamp_s': 0.95, 'initialising': True,
            'health': 'warn', 'health_reasons': ('initialising',)}


def test_an_estimate_described_is_the_dataclass_built_by_its_init():
    from dataclasses import fields, MISSING
    from tethered_ukf.outputs import describe, Estimate
    from tethered_ukf.samples import ImuSample
    # describe fills the defaults as values: a default factory would need calling
    assert all(f.default_factory is MISSING for f in fields(Estimate))
    # describe fills the frozen dataclass without its __init__: nothing may need to run there
    assert not hasattr(Estimate, '__post_init__')
    rng = np.random.default_rng(33)
    x = _random_state(rng)
    S = np.tril(rng.standard_normal((model.NX, model.NX))) * 1e-2
    imu = ImuSample(1.0, rng.standard_normal(3), rng.standard_normal(3), stamp_ns=1_000_000_007)
    for given in (_estimate_fields(rng), {k: v for k, v in _estimate_fields(rng).items()
                                          if k in ('platform_known', 'sensors', 'innovation',
                                                   'nis', 'step_time_s')}):
        made = describe(x, x, S, imu, 0.35, 1e-3, **given)
        built = Estimate(stamp_s=1.0, stamp_ns=1_000_000_007, state=x.copy(),
                         horizon_state=x.copy(), sqrt_covariance=S.copy(),
                         gyro_rad_s=imu.gyro_rad_s.copy(), com_above_joint_m=0.35,
                         gyro_noise_rms_rad_s=1e-3, **given)
        assert type(made) is Estimate
        for f in fields(Estimate):
            a, b = getattr(made, f.name), getattr(built, f.name)
            if isinstance(a, np.ndarray):
                np.testing.assert_array_equal(a, b)
            else:
                assert a == b or (a != a and b != b), f.name     # the default NaN stamp
        np.testing.assert_array_equal(made.pose_covariance, built.pose_covariance)
        np.testing.assert_array_equal(made.euler_rad, built.euler_rad)
        with pytest.raises(AttributeError):
            made.health = 'ok'                # frozen as the dataclass is
    # the copies: the estimate keeps its values whatever the filter does next
    state = x.copy()
    made = describe(state, state, S, imu, 0.35, 1e-3, **_estimate_fields(rng))
    state[:] = 0.0
    assert made.state[2] == x[2] and made.horizon_state[2] == x[2]
    with pytest.raises(TypeError, match='unknown fields'):
        describe(x, x, S, imu, 0.35, 1e-3, stamp_s=2.0, **_estimate_fields(rng))
    with pytest.raises(TypeError, match='lacks'):
        describe(x, x, S, imu, 0.35, 1e-3, sensors=())


def test_stuck_judged_on_floats_is_stuck_for_s_on_the_samples():
    from tethered_ukf.plausibility import StuckSensor
    rng = np.random.default_rng(34)
    # noisy, then a run of one value (stuck after 0.5 s), then noisy again; the same run
    # given as numpy values and as the estimator's floats
    values = [rng.standard_normal(2) for _ in range(60)] + [np.array([0.25, -0.5])] * 80
    values += [rng.standard_normal(2) for _ in range(20)]
    a, b = StuckSensor(0.5), StuckSensor(0.5)
    results = []
    for k, value in enumerate(values):
        stamp = 0.01 * k
        expected = a.stuck_for_s(stamp, np.float64(value))
        results.append(expected)
        assert b.judge(stamp, (float(value[0]), float(value[1]))) == expected
    assert results[-21] == pytest.approx(0.79) and results[-1] is None


def test_measurement_inputs_made_when_first_needed_are_the_trusted_ones():
    from tethered_ukf import fusion
    from tethered_ukf.samples import AltimeterSample, EncoderSample, MagnetometerSample
    q = np.array([0.99, 0.1, 0.0, -0.1])
    q /= np.linalg.norm(q)
    enc, alt = EncoderSample(1.005, 0.1, -0.2), AltimeterSample(1.01, 9.5)
    mag = MagnetometerSample(1.01, np.array([2e-5, 1e-6, -4e-5]))
    first = fusion.measurement_parts(fusion.Batch(1.01, (('encoders', enc),)), 1.0, q)
    parts = fusion.measurement_parts(
        fusion.Batch(1.01, (('encoders', enc), ('magnetometer', mag), ('altimeter', alt))),
        1.0, q)
    assert [p.sensor for p in parts] == ['encoders', 'altimeter', 'magnetometer']
    assert parts[0].inputs is first[0].inputs      # made once for this quaternion
    for part, flags in zip(parts, ((True, False, False), (False, True, False),
                                   (False, False, True))):
        trusted = model.MeasurementInput.trusted(encoders=flags[0], altimeter=flags[1],
                                                 magnetometer=flags[2], platform_quat=q)
        u = part.inputs
        assert (u.encoders, u.altimeter, u.magnetometer) == flags
        assert u.platform_quat is q and vars(u).keys() == vars(trusted).keys()
    assert parts[0].fraction == pytest.approx(0.5) and parts[1].fraction == 1.0
    # another quaternion object: inputs of its own
    other = fusion.measurement_parts(fusion.Batch(1.01, (('encoders', enc),)), 1.0, q.copy())
    assert other[0].inputs is not first[0].inputs


def test_finite_state_test_in_floats_is_numpys():
    from tethered_ukf.estimator import finite_state
    rng = np.random.default_rng(35)
    S = np.eye(model.NX)
    for k in range(3000):
        x = rng.standard_normal(model.NX) * 10.0 ** rng.uniform(-300, 300)
        if k % 3:
            x[rng.integers(model.NX)] = rng.choice((np.nan, np.inf, -np.inf, 1e308 * 10))
        assert finite_state(x, S) == bool(np.isfinite(x).all())
    bad = S.copy()
    bad[3, 2] = np.nan                                  # the factor is tested too
    assert not finite_state(np.zeros(model.NX), bad)


def test_stuck_values_are_each_sensor_s_whole_sample():
    from tethered_ukf.plausibility import StuckSensor, stuck_value
    from tethered_ukf.samples import AltimeterSample, EncoderSample, MagnetometerSample
    field = np.array([2e-5, 1e-6, -4e-5])
    samples = {'encoders': EncoderSample(1.0, 0.1, -0.2),
               'magnetometer': MagnetometerSample(1.0, field),
               'altimeter': AltimeterSample(1.0, 9.5)}
    arrays = {'encoders': np.array([0.1, -0.2]), 'magnetometer': field,
              'altimeter': np.array([9.5])}
    for sensor, sample in samples.items():
        value = stuck_value(sensor, sample)
        assert value == tuple(arrays[sensor].tolist())
        assert all(type(v) is float for v in value)

    # a noisy stream, then one in which only q2 (or only the field's z) changes: not stuck
    def first(k):
        return 1e-3 * min(k, 60)                        # changes, then holds from k = 60
    for sensor, changing in (('encoders', lambda k: EncoderSample(0.01 * k, first(k),
                                                                  0.001 * k)),
                             ('magnetometer', lambda k: MagnetometerSample(
                                 0.01 * k, np.array([first(k), first(k), 1e-9 * k])))):
        check, frozen = StuckSensor(0.1), StuckSensor(0.1)
        assert all(check.judge(0.01 * k, stuck_value(sensor, changing(k))) is None
                   for k in range(200)), sensor
        # the held components alone would be stuck
        assert any(frozen.judge(0.01 * k, stuck_value(sensor, changing(k))[:1]) is not None
                   for k in range(200)), sensor


def test_the_stand_in_keeps_its_window_alone_and_averages_as_over_the_whole_stream():
    from tethered_ukf.plausibility import StandIn
    from tethered_ukf.samples import ImuSample
    rng = np.random.default_rng(35)
    gyro_std, accel_std = 0.003, 0.04
    # 100 Hz for 3 s, a 0.125 s gap, 0.1 s more: the window reaches across the gap
    stamps = [0.01 * k for k in range(300)] + [3.115 + 0.01 * k for k in range(10)]
    stream = [ImuSample(t, np.array([0.0, 0.0, 9.8]) + accel_std * rng.standard_normal(3),
                        np.array([0.3 * t, 0.0, 0.0]) + gyro_std * rng.standard_normal(3))
              for t in stamps]
    stand_in = StandIn(gyro_std, accel_std, None, 0.05, 0.1)
    for sample in stream:
        stand_in.add(sample)
    # kept: the samples averaged, not the last 500 (5 s at 100 Hz, all of them sifted at
    # every hold's first sample: 190 us, over the tick's budget)
    assert len(stand_in._recent) == 14

    def reference(values, std, rate):
        # every n over the whole stream, the window's limit applied to it
        last = stamps[-1]
        best = None
        for n in range(1, len(stream) + 1):
            if last - stamps[-n] > StandIn.MAX_WINDOW_S:
                break
            lag = last - np.mean(stamps[-n:])
            var = std ** 2 / n + (rate * lag) ** 2
            if best is None or var < best[0]:
                best = (var, np.mean(values[-n:], axis=0))
        return best

    held = stand_in.held(ImuSample(3.215, np.full(3, np.nan), np.full(3, np.nan)))
    var, mean = reference(np.array([s.accel_m_s2 for s in stream]), accel_std, 0.1)
    np.testing.assert_allclose(held.accel_m_s2, mean, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(held.held_accel_error_m_s2, np.sqrt(var), rtol=1e-12)
    var, mean = reference(np.array([s.gyro_rad_s for s in stream]), gyro_std, 0.05)
    np.testing.assert_allclose(held.gyro_rad_s, mean, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(held.held_gyro_error_rad_s, np.sqrt(var), rtol=1e-12)
    assert held.stamp_s == 3.215 and held.held_since_s == stamps[-1]
