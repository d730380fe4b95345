"""
The compiled published covariances (tethered_ukf.outputs_numba) equal the numpy path's.

To 1e-10 of each row's scale on seeded random horizon states and factors: lower
triangular, near-singular, full (not triangular, so every point is transformed), with the
quaternion's sign flipped, and with points of exactly the mean's attitude (the zero
rotation's branch); to 1e-13 of the full 39-point transform of test_fast_paths. An
estimate takes the kernel's covariances when it has one and the
numpy path's otherwise; a zero quaternion or a non-finite factor is declined to the numpy
path, which raises or returns its own result. The shipped bag's run on both kernels is
compared in test_srukf_kernel (its published covariances included).
"""

import numpy as np
import pytest
from test_fast_paths import _random_state as near_hover, _reference_transform
from test_srukf_kernel import assert_close as rows_close, random_filter
from tethered_ukf import model, outputs, srukf_kernel
from tethered_ukf import quaternion as quat
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.samples import ImuSample

pytest.importorskip('numba', reason='numba is not installed (the fast extra)')

D_M = 0.35
GYRO_NOISE_RAD_S = 8.7e-4


@pytest.fixture(scope='module')
def kernel():
    k = srukf_kernel.kernel_for('numba')
    assert k.wait(600.0), k.failed
    return k


@pytest.fixture(scope='module')
def settings():
    return EstimatorSettings.load()


def assert_close(new, ref, what):
    """Assert a finite (6, 6) ``new``, each row within 1e-10 of ``ref`` relative to its scale."""
    assert new.shape == (6, 6) and np.all(np.isfinite(new)), what
    rows_close(new, ref, what)


def random_state(rng, settings):
    """Return ``(x, S)``: a random horizon state and a random lower-triangular factor."""
    return random_filter(rng, settings, angle_rad=0.6)


def both(kernel, x, S):
    """Return the numpy path's and the kernel's ``(pose, twist)``; the kernel must serve."""
    ref = outputs._published_covariances(x, S, D_M, GYRO_NOISE_RAD_S)
    served = kernel.served
    new = kernel.published_covariances(x, S, D_M, GYRO_NOISE_RAD_S)
    assert new is not None and kernel.served == served + 1
    return ref, new


def compare(kernel, x, S, what):
    (pose_ref, twist_ref), (pose, twist) = both(kernel, x, S)
    assert_close(pose, pose_ref, f'{what}: pose')
    assert_close(twist, twist_ref, f'{what}: twist')
    return pose_ref, twist_ref


def test_random_lower_triangular_factors(kernel, settings):
    rng = np.random.default_rng(12)
    for i in range(200):
        x, S = random_state(rng, settings)
        pose, twist = compare(kernel, x, S, f'state {i}')
        # the transform was not trivially zero: the blocks carry the factor's spread
        assert pose[2, 2] > 0.0 and twist[3, 3] > GYRO_NOISE_RAD_S ** 2


def test_near_singular_factors(kernel, settings):
    rng = np.random.default_rng(13)
    for i in range(100):
        x, S = random_state(rng, settings)
        # a few directions all but lost (the factor's diagonal at 1e-9 of its scale), and
        # one exactly singular column
        for c in rng.choice(model.NX, 4, replace=False):
            S[c:, c] *= 1e-9
        S[:, rng.integers(model.NX)] = 0.0
        compare(kernel, x, S, f'state {i}')


def test_full_factors_transform_every_point(kernel, settings):
    rng = np.random.default_rng(14)
    for i in range(100):
        x, S = random_state(rng, settings)
        # S Q is a factor of the same covariance that is not triangular: its bias columns
        # move the position and attitude too (the numpy path then transforms all 39 points)
        Q, _ = np.linalg.qr(rng.normal(size=(model.NX, model.NX)))
        full = S @ Q
        assert np.count_nonzero(full[:model.Q.stop, model.Q.stop:])
        pose, twist = compare(kernel, x, full, f'state {i}')
        # the same covariance, so the same transform but for the points chosen
        pose_tri, twist_tri = outputs._published_covariances(x, S, D_M, GYRO_NOISE_RAD_S)
        assert not np.allclose(pose, pose_tri, rtol=1e-6, atol=0.0)


def test_a_flipped_quaternion_gives_the_same_covariances(kernel, settings):
    rng = np.random.default_rng(15)
    for i in range(50):
        x, S = random_state(rng, settings)
        pose, twist = compare(kernel, x, S, f'state {i}')
        x[model.Q] *= -1.0
        S[model.Q] *= -1.0       # the same points, each as -q
        flipped = compare(kernel, x, S, f'state {i}, -q')
        assert_close(flipped[0], pose, f'state {i}: -q against q')
        assert_close(flipped[1], twist, f'state {i}: -q against q')


def test_points_of_the_means_attitude_take_the_zero_rotation_branch(kernel, settings):
    rng = np.random.default_rng(16)
    for i in range(50):
        x, S = random_state(rng, settings)
        x[model.Q] = [1.0, 0.0, 0.0, 0.0] if i % 2 else [-1.0, 0.0, 0.0, 0.0]
        # the tether and velocity columns leave the attitude exactly as the mean's: those
        # points' q_i q^-1 has a zero vector part (rotation angle / s is 0 / 0 there)
        S[model.Q, :model.Q.start] = 0.0
        q = x[model.Q] / np.linalg.norm(x[model.Q])
        rq = quat.multiply(q, quat.conjugate(x[model.Q]))
        assert np.array_equal(rq[1:], np.zeros(3))
        pose, _ = compare(kernel, x, S, f'state {i}')
        # the rotation still has the attitude columns' spread
        assert pose[3, 3] > 0.0 and pose[5, 5] > 0.0


@pytest.mark.parametrize('seed', range(6))
def test_the_kernel_equals_the_full_39_point_transform(kernel, seed):
    # test_fast_paths' reference (every point, vectorised, written before the numpy path's
    # shortcuts), held to the same 1e-13 of each block's scale as the numpy path there
    rng = np.random.default_rng(seed)
    x = near_hover(rng)
    A = rng.standard_normal((model.NX, model.NX)) * np.r_[[0.01] * 10, [1e-3] * 9]
    S = np.linalg.cholesky(A @ A.T + 1e-8 * np.eye(model.NX))
    if seed >= 4:
        S = S @ np.linalg.qr(rng.standard_normal((model.NX, model.NX)))[0]
    ref = _reference_transform(x, x, S, D_M, GYRO_NOISE_RAD_S)
    served = kernel.served
    pose, twist = kernel.published_covariances(x, S, D_M, GYRO_NOISE_RAD_S)
    assert kernel.served == served + 1
    for key, value in (('pose_covariance', pose), ('twist_covariance', twist)):
        scale = np.abs(ref[key]).max()
        assert np.abs(value - ref[key]).max() <= 1e-13 * scale, key


def test_an_estimate_takes_the_kernels_covariances_and_numpy_without_it(kernel, settings):
    rng = np.random.default_rng(17)
    x, S = random_state(rng, settings)
    imu = ImuSample(stamp_s=1.0, accel_m_s2=np.zeros(3), gyro_rad_s=np.full(3, 0.1))
    fields = {'platform_known': False, 'sensors': (), 'innovation': None, 'nis': {},
              'step_time_s': 0.0}
    with_kernel = outputs.describe(x, x, S, imu, D_M, GYRO_NOISE_RAD_S, kernel=kernel,
                                   **fields)
    without = outputs.describe(x, x, S, imu, D_M, GYRO_NOISE_RAD_S, **fields)
    served = kernel.served
    pose, twist = with_kernel.pose_covariance, with_kernel.twist_covariance
    assert kernel.served == served + 1
    assert np.array_equal(pose, kernel.published_covariances(x, S, D_M, GYRO_NOISE_RAD_S)[0])
    served = kernel.served
    assert_close(pose, without.pose_covariance, 'pose')
    assert_close(twist, without.twist_covariance, 'twist')
    assert kernel.served == served            # the estimate without a kernel: numpy


def test_a_zero_quaternion_is_declined_to_the_numpy_paths_error(kernel, settings):
    rng = np.random.default_rng(18)
    x, S = random_state(rng, settings)
    x[model.Q] = 0.0
    S[model.Q] = 0.0
    declined = kernel.declined
    assert kernel.published_covariances(x, S, D_M, GYRO_NOISE_RAD_S) is None
    assert kernel.declined == declined + 1
    imu = ImuSample(stamp_s=1.0, accel_m_s2=np.zeros(3), gyro_rad_s=np.zeros(3))
    estimate = outputs.describe(x, x, S, imu, D_M, GYRO_NOISE_RAD_S, kernel=kernel,
                                platform_known=False, sensors=(), innovation=None, nis={},
                                step_time_s=0.0)
    with pytest.raises(ValueError, match='cannot normalise a zero or non-finite quaternion'):
        estimate.pose_covariance


def test_a_non_finite_factor_is_declined_and_numpy_gives_its_own_result(kernel, settings):
    rng = np.random.default_rng(19)
    x, S = random_state(rng, settings)
    S[model.V.start, 1] = np.nan             # the velocity: the twist's block only
    declined = kernel.declined
    assert kernel.published_covariances(x, S, D_M, GYRO_NOISE_RAD_S) is None
    assert kernel.declined == declined + 1
    pose, twist = outputs._published_covariances(x, S, D_M, GYRO_NOISE_RAD_S)
    assert np.isfinite(pose).all() and np.isnan(twist[:3, :3]).all()


def test_another_shape_is_declined(kernel):
    declined = kernel.declined
    assert kernel.published_covariances(np.zeros(12), np.eye(12), D_M, 0.0) is None
    # a view that is not contiguous is another type for the compiled signature
    x = np.zeros((model.NX, 2))[:, 0]
    x[model.Q.start] = 1.0
    assert kernel.published_covariances(x, np.eye(model.NX), D_M, 0.0) is None
    assert kernel.declined == declined + 2


def _numpy_step(tethered, x, accel, gyro, gyro_prev, vp, dt):
    """Return the output predictor's numpy step: f_mean, then the renormalisation."""
    from tethered_ukf.estimator import _normalise_attitude
    u = model.ProcessInput.trusted(accel_m_s2=accel, gyro_rad_s=gyro, gyro_prev_rad_s=gyro_prev,
                                   dt_s=dt, platform_velocity_enu_m_s=vp,
                                   platform_quat=quat.IDENTITY)
    out = tethered.f_mean(x, u)
    _normalise_attitude(out)
    return out


def test_the_compiled_output_step_is_f_mean_renormalised(kernel, settings):
    tethered = model.TetheredHelicopterModel(settings.model)
    rng = np.random.default_rng(21)
    worst = 0.0
    for i in range(300):
        x, _ = random_state(rng, settings)
        x[model.Q] *= rng.uniform(0.9, 1.1)          # the chain's states are near unit
        gyro = rng.normal(0.0, 0.5 if i % 3 else 0.0, 3)   # every third: no rotation at all
        accel = np.array([0.0, 0.0, settings.model.gravity_m_s2]) + rng.normal(0.0, 2.0, 3)
        gyro_prev = gyro + rng.normal(0.0, 0.02, 3)
        vp = rng.normal(0.0, 1.0, 3) if i % 2 else np.zeros(3)
        dt = rng.uniform(0.002, 0.05)
        ref = _numpy_step(tethered, x, accel, gyro, gyro_prev, vp, dt)
        served = kernel.served
        new = kernel.propagate_mean(tethered.params, x, accel, gyro, gyro_prev, vp, dt)
        assert new is not None and kernel.served == served + 1
        # one row scale for the whole state: the biases are copied, the rest computed
        scale = np.abs(ref).max()
        worst = max(worst, float(np.abs(new - ref).max() / scale))
        assert abs(float(np.linalg.norm(new[model.Q])) - 1.0) < 1e-15
    assert worst <= 1e-12, worst


def test_the_compiled_output_step_declines_to_numpy(kernel, settings):
    tethered = model.TetheredHelicopterModel(settings.model)
    x, _ = random_state(np.random.default_rng(22), settings)
    z = np.zeros(3)
    declined = kernel.declined
    zero = x.copy()
    zero[model.Q] = 0.0
    # a zero quaternion: numpy's f_mean raises its own error
    assert kernel.propagate_mean(tethered.params, zero, z, z, z, z, 0.01) is None
    with pytest.raises(ValueError, match='zero attitude quaternion'):
        _numpy_step(tethered, zero, z, z, z, z, 0.01)
    # a non-finite step, another size, a view that is not contiguous
    assert kernel.propagate_mean(tethered.params, x, np.full(3, np.inf), z, z, z, 0.01) is None
    assert kernel.propagate_mean(tethered.params, x[:12].copy(), z, z, z, z, 0.01) is None
    assert kernel.propagate_mean(tethered.params, x, np.zeros((3, 2))[:, 0], z, z, z,
                                 0.01) is None
    assert kernel.declined == declined + 4


def test_the_estimators_output_chain_is_the_same_with_and_without_the_kernel(kernel, settings):
    from tethered_ukf.estimator import Estimator
    est = Estimator(settings)
    assert est.kernel is kernel
    rng = np.random.default_rng(23)
    x, _ = random_state(rng, settings)
    imus = [ImuSample(1.0 + 0.01 * k, np.array([0.1, -0.2, 9.8]) + rng.normal(0.0, 0.1, 3),
                      rng.normal(0.0, 0.2, 3)) for k in range(6)]
    est._platform_known = False
    served = kernel.served
    compiled = est._propagate_mean(x, imus[0], imus[1])
    assert kernel.served == served + 1
    est.kernel = None
    try:
        reference = est._propagate_mean(x, imus[0], imus[1])
    finally:
        est.kernel = kernel
    assert np.abs(compiled - reference).max() <= 1e-12 * np.abs(reference).max()


def _chains(kernel, settings, seed, lag):
    """Return an estimator-like pair of output predictors: the compiled one and numpy's."""
    from tethered_ukf.outputs import OutputPredictor
    tethered = model.TetheredHelicopterModel(settings.model)
    vp = np.array([0.2, -0.1, 0.05])

    def step(x, previous, imu):
        return _numpy_step(tethered, x, imu.accel_m_s2, imu.gyro_rad_s, previous.gyro_rad_s,
                           vp, imu.stamp_s - previous.stamp_s)

    def compiled(rows, n, old, shift, turn, x_horizon, rebuild, steps):
        return kernel.follow(tethered.params, rows, n, old, shift, turn, x_horizon, rebuild,
                             steps, vp)

    return OutputPredictor(step, compiled), OutputPredictor(step)


@pytest.mark.parametrize('lag', [1, 6, 40])
def test_the_compiled_output_chain_is_the_numpy_chain(kernel, settings, lag):
    # 40 samples of lag: a chain longer than any buffer it started with
    rng = np.random.default_rng(24 + lag)
    fast, slow = _chains(kernel, settings, 24, lag)
    imus = [ImuSample(1.0 + 0.01 * k, np.array([0.1, -0.2, 9.8]) + rng.normal(0.0, 0.3, 3),
                      rng.normal(0.0, 0.3, 3)) for k in range(lag + 120)]
    x, _ = random_state(rng, settings)
    served = kernel.served
    for k in range(100):
        # the horizon at sample k, corrected a little; now and then several new samples at
        # once (a late tick), a reset (a chain from nothing) and a horizon that jumped
        # past the chain (rebuilt)
        x = x + 1e-3 * rng.standard_normal(model.NX)
        x[model.Q] /= np.linalg.norm(x[model.Q])
        newest = k + lag + (2 if k % 17 == 5 else 0)
        if k == 40:
            fast.clear()
            slow.clear()
        horizon = k + 3 if k == 70 else k
        a = fast.follow(x, imus[horizon], tuple(imus[horizon + 1:newest + 1]))
        b = slow.follow(x, imus[horizon], tuple(imus[horizon + 1:newest + 1]))
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), k
        assert fast._stamps == slow._stamps and fast._last_imu is slow._last_imu
    assert kernel.served == served + 100


def test_a_declined_compiled_chain_step_leaves_the_chain_to_numpy(kernel, settings):
    rng = np.random.default_rng(25)
    fast, slow = _chains(kernel, settings, 25, 5)
    imus = [ImuSample(1.0 + 0.01 * k, np.array([0.0, 0.0, 9.8]), rng.normal(0.0, 0.2, 3))
            for k in range(12)]
    x, _ = random_state(rng, settings)
    for k in range(3):
        fast.follow(x, imus[k], tuple(imus[k + 1:k + 6]))
        slow.follow(x, imus[k], tuple(imus[k + 1:k + 6]))
    # a sample whose step fails (a non-finite rate): the compiled step declines, the
    # chain is as it was, and numpy's step raises its own error from it
    bad = ImuSample(imus[8].stamp_s + 0.01, np.zeros(3), np.full(3, np.inf))
    declined = kernel.declined
    with pytest.raises(ValueError):
        fast.follow(x, imus[3], tuple(imus[4:9]) + (bad,))
    assert kernel.declined == declined + 1
    # the chain goes on (numpy's form now, then the compiled one again), equal to numpy's
    for k in range(3, 6):
        a = fast.follow(x, imus[k], tuple(imus[k + 1:k + 6]))
        b = slow.follow(x, imus[k], tuple(imus[k + 1:k + 6]))
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
    assert fast._rows is not None             # back on the compiled rows
