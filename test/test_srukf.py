"""
The SR-UKF core against a plain full-covariance augmented UKF written here.

The reference propagates P itself (no square roots, no QR, no cholupdate), so agreement
checks the whole square-root machinery: QR time update, the signed zeroth-weight
cholupdate, the two triangular solves for the gain and the sequential downdates.
"""

import math

from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
import numpy as np
import pytest
from scipy.linalg import block_diag
from tethered_ukf.srukf import cholupdate, DowndateError, sigma_weights, SquareRootUKF

NX, NV, NN = 3, 2, 2
DT = 0.05


def f(X, V, u):
    """Mildly nonlinear oscillator where the process noise enters non-additively."""
    x0, x1, x2 = X
    v0, v1 = V
    return np.vstack((
        x0 + DT * x1 + 0.02 * np.sin(x2) * (1.0 + v0),
        x1 + DT * (-0.8 * x0 - 0.3 * x1 + 0.1 * np.cos(x0) + u) + 0.05 * v0 * (1.0 + 0.2 * x2),
        x2 + DT * (0.2 * np.sin(x0) - 0.1 * x2) + 0.03 * v1 * np.exp(0.1 * x1),
    ))


def h_full(X, N, u):
    """Range-like and bearing-like measurements, noise multiplying and adding."""
    x0, x1, x2 = X
    n0, n1 = N
    return np.vstack((
        np.sqrt(1.0 + x0 ** 2 + 0.5 * x1 ** 2) + 0.1 * n0,
        np.arctan2(x1 + 0.5 * x2, 2.0 + x0 ** 2) * (1.0 + 0.1 * n1) + 0.05 * n1,
    ))


def h_first(X, N, u):
    """Only the first component measured (multi-rate steps, the noise block still there)."""
    return h_full(X, N, u)[:1]


def reference_step(x, P, Rv, Rn, y, u, measured, alpha, beta, kappa):
    """Plain augmented UKF with full covariances (Julier/Wan-van der Merwe)."""
    L = NX + NV + NN
    lam = alpha ** 2 * (L + kappa) - L
    c = L + lam
    wm = np.full(2 * L + 1, 0.5 / c)
    wc = wm.copy()
    wm[0] = lam / c
    wc[0] = lam / c + 1.0 - alpha ** 2 + beta
    xa = np.concatenate((x, np.zeros(NV + NN)))
    A = np.linalg.cholesky(block_diag(P, Rv, Rn))
    chi = np.hstack((xa[:, None], xa[:, None] + math.sqrt(c) * A,
                     xa[:, None] - math.sqrt(c) * A))
    X = f(chi[:NX], chi[NX:NX + NV], u)
    x_pred = X @ wm
    dX = X - x_pred[:, None]
    P_pred = (dX * wc) @ dX.T
    if y is None:
        return x_pred, P_pred
    h = h_full if measured == 2 else h_first
    Y = h(X, chi[NX + NV:], u)
    y_pred = Y @ wm
    dY = Y - y_pred[:, None]
    Py = (dY * wc) @ dY.T
    Pxy = (dX * wc) @ dY.T
    K = Pxy @ np.linalg.inv(Py)
    return x_pred + K @ (y - y_pred), P_pred - K @ Py @ K.T


def simulate_measurements(steps, rng):
    """Truth trajectory and noisy measurements from the same models."""
    x = np.array([1.0, -0.5, 0.3])
    ys, us, kinds = [], [], []
    for k in range(steps):
        u = 0.3 * math.sin(0.05 * k)
        x = f(x[:, None], 0.3 * rng.standard_normal((NV, 1)), u)[:, 0]
        kind = 2 if k % 5 == 0 else (1 if k % 7 else 0)
        y = None
        if kind:
            y = h_full(x[:, None], rng.standard_normal((NN, 1)), u)[:kind, 0]
        ys.append(y)
        us.append(u)
        kinds.append(kind)
    return ys, us, kinds


@pytest.mark.parametrize('alpha, tolerance', [(1.0, 1e-9), (0.5, 1e-9), (0.1, 1e-9),
                                              (1e-3, 2e-8)])
def test_matches_full_covariance_ukf_over_200_steps(alpha, tolerance):
    beta, kappa = 2.0, 0.0
    _, _, wc = sigma_weights(NX + NV + NN, alpha, beta, kappa)
    if alpha < 1.0:
        assert wc[0] < 0.0, 'these alphas must exercise the downdate of eq. (18)'
    rng = np.random.default_rng(7)
    ys, us, kinds = simulate_measurements(200, rng)
    x0 = np.array([0.8, -0.3, 0.1])
    P0 = np.diag([0.3, 0.2, 0.1]) ** 2
    P0[0, 1] = P0[1, 0] = 0.01
    Rv = np.array([[0.09, 0.01], [0.01, 0.04]])
    Rn = np.diag([0.04, 0.01])
    ukf = SquareRootUKF(x0, np.linalg.cholesky(P0), np.linalg.cholesky(Rv),
                        np.linalg.cholesky(Rn), alpha=alpha, beta=beta, kappa=kappa)
    x_ref, P_ref = x0.copy(), P0.copy()
    worst_x = worst_p = 0.0
    for y, u, kind in zip(ys, us, kinds):
        h = h_full if kind == 2 else h_first
        ukf.step(f, h, y, u)
        x_ref, P_ref = reference_step(x_ref, P_ref, Rv, Rn, y, u, kind, alpha, beta, kappa)
        worst_x = max(worst_x, np.linalg.norm(ukf.x - x_ref) / np.linalg.norm(x_ref))
        worst_p = max(worst_p, np.linalg.norm(ukf.S @ ukf.S.T - P_ref) / np.linalg.norm(P_ref))
        assert np.allclose(ukf.S, np.tril(ukf.S), atol=0.0)
    assert worst_x < tolerance
    assert worst_p < tolerance
    # The filter did something: the covariance shrank from P0 and the estimate moved.
    assert np.trace(P_ref) < 0.5 * np.trace(P0)


def test_time_update_alone_and_nis():
    rng = np.random.default_rng(3)
    x0 = np.array([0.5, 0.0, -0.2])
    S0 = np.diag([0.2, 0.3, 0.1])
    Sv, Sn = 0.2 * np.eye(NV), np.diag([0.2, 0.1])
    ukf = SquareRootUKF(x0, S0, Sv, Sn)
    ukf.step(f, None, None, 0.0)
    x_ref, P_ref = reference_step(x0, S0 @ S0.T, Sv @ Sv.T, Sn @ Sn.T, None, 0.0, 0,
                                  1.0, 2.0, 0.0)
    np.testing.assert_allclose(ukf.x, x_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ukf.P, P_ref, rtol=1e-10, atol=1e-14)
    assert ukf.nis() is None
    y = h_full(x0[:, None], rng.standard_normal((NN, 1)), 0.0)[:, 0]
    ukf.step(f, h_full, y, 0.0)
    expected = ukf.innovation @ np.linalg.solve(ukf.Sy @ ukf.Sy.T, ukf.innovation)
    assert ukf.nis() == pytest.approx(expected, rel=1e-10)


def test_nis_is_chi_square_on_a_linear_gaussian_model():
    """On a linear model with matching noise the filter is consistent: E[NIS] = ny."""
    A = np.array([[1.0, 0.1], [0.0, 0.95]])
    H = np.array([[1.0, 0.0]])

    def f_lin(X, V, u):
        return A @ X + V

    def h_lin(X, N, u):
        return H @ X + N

    rng = np.random.default_rng(11)
    Sv, Sn = np.diag([0.05, 0.1]), np.array([[0.2]])
    ukf = SquareRootUKF(np.zeros(2), np.eye(2), Sv, Sn, alpha=0.5)
    x = rng.standard_normal(2)
    nis = []
    for _ in range(3000):
        x = A @ x + Sv @ rng.standard_normal(2)
        y = H @ x + Sn @ rng.standard_normal(1)
        ukf.step(f_lin, h_lin, y)
        nis.append(ukf.nis())
    mean = np.mean(nis[100:])
    # chi^2(1) mean 1, std of the mean sqrt(2/2900) = 0.026: a 4-sigma band.
    assert abs(mean - 1.0) < 0.11


def test_failed_downdate_leaves_the_filter_unchanged():
    # With beta < alpha^2 and a curved model the zeroth-point downdate (eq. 18) must fail
    # (srukf's module notes derive when); with beta = 2 it cannot.
    ukf = SquareRootUKF(np.zeros(3), np.eye(3), np.eye(NV), np.eye(NN), alpha=0.1,
                        beta=-0.5)

    def f_bad(X, V, u):
        return np.vstack((50.0 * (X[0] ** 2 + X[1] ** 2), X[1], X[2]))

    x_before, S_before = ukf.x.copy(), ukf.S.copy()
    with pytest.raises(DowndateError, match='positive definite'):
        ukf.step(f_bad, None, None)
    np.testing.assert_array_equal(ukf.x, x_before)
    np.testing.assert_array_equal(ukf.S, S_before)


def test_bad_shapes_are_refused_with_a_reason():
    with pytest.raises(ValueError, match='lower-triangular'):
        SquareRootUKF(np.zeros(2), np.ones((2, 2)), np.eye(1), np.eye(1))
    with pytest.raises(ValueError, match='S0 must be 2x2'):
        SquareRootUKF(np.zeros(2), np.eye(3), np.eye(1), np.eye(1))
    ukf = SquareRootUKF(np.zeros(2), np.eye(2), np.eye(1), np.eye(1))
    with pytest.raises(ValueError, match='f returned shape'):
        ukf.step(lambda X, V, u: X[:1], None, None)
    with pytest.raises(ValueError, match='non-finite'):
        ukf.step(lambda X, V, u: X * np.nan, None, None)
    with pytest.raises(ValueError, match='Sv must be 1x1'):
        ukf.Sv = np.eye(2)
    with pytest.raises(ValueError, match='alpha'):
        sigma_weights(5, 0.0, 2.0, 0.0)


def test_weights_sum_to_one_and_default_alpha_has_non_negative_weights():
    for L in (7, 40):
        for alpha in (1.0, 0.5, 0.1):
            gamma, wm, wc = sigma_weights(L, alpha, 2.0, 0.0)
            assert wm.sum() == pytest.approx(1.0, abs=1e-12)
            assert gamma == pytest.approx(alpha * math.sqrt(L))
    _, wm, wc = sigma_weights(40, 1.0, 2.0, 0.0)
    assert wm.min() >= 0.0 and wc[0] == pytest.approx(2.0)


# -- cholupdate --------------------------------------------------------------------------

def lower_factors(n):
    """Strategy: well-conditioned lower-triangular factors with a positive diagonal."""
    return arrays(np.float64, (n, n), elements=st.floats(-1.0, 1.0)).map(
        lambda A: np.tril(A, -1) + np.diag(1.0 + np.abs(np.diag(A))))


@settings(max_examples=150, deadline=None)
@given(data=st.data(), n=st.integers(1, 8), k=st.integers(1, 4),
       w=st.floats(0.01, 10.0))
def test_cholupdate_update_property(data, n, k, w):
    S = data.draw(lower_factors(n))
    U = data.draw(arrays(np.float64, (n, k), elements=st.floats(-3.0, 3.0)))
    R = cholupdate(S, U, w)
    assert np.all(np.triu(R, 1) == 0.0) and np.all(np.diag(R) >= 0.0)
    np.testing.assert_allclose(R @ R.T, S @ S.T + w * U @ U.T, rtol=1e-10, atol=1e-10)


@settings(max_examples=150, deadline=None)
@given(data=st.data(), n=st.integers(1, 8), k=st.integers(1, 4),
       w=st.floats(0.01, 10.0), vector=st.booleans())
def test_cholupdate_downdate_undoes_an_update(data, n, k, w, vector):
    S = data.draw(lower_factors(n))
    U = data.draw(arrays(np.float64, (n, 1 if vector else k), elements=st.floats(-3.0, 3.0)))
    if vector:
        U = U[:, 0]
    up = cholupdate(S, U, w)
    down = cholupdate(up, U, -w)
    assert np.all(np.triu(down, 1) == 0.0)
    # The factor is unique with a positive diagonal, so the downdate returns S itself.
    np.testing.assert_allclose(down, S, rtol=1e-8, atol=1e-8)


def test_cholupdate_handles_negative_diagonals_from_lapack_qr():
    rng = np.random.default_rng(0)
    S = np.tril(rng.standard_normal((5, 5)))
    S[np.diag_indices(5)] = [-2.0, 1.5, -1.0, 3.0, -0.7]
    u = 0.1 * rng.standard_normal(5)
    for w in (0.5, -0.5):
        R = cholupdate(S, u, w)
        np.testing.assert_allclose(R @ R.T, S @ S.T + w * np.outer(u, u), atol=1e-12)
        assert np.all(np.diag(R) > 0.0)


def test_impossible_downdate_raises_a_clear_error():
    S = np.diag([1.0, 2.0, 3.0])
    with pytest.raises(DowndateError, match='not positive definite') as info:
        cholupdate(S, np.array([0.0, 2.5, 0.0]), -1.0)
    assert isinstance(info.value, np.linalg.LinAlgError)
    assert 'row 1' in str(info.value)
    # Downdating exactly to a singular matrix is refused too (not silently zero).
    with pytest.raises(DowndateError):
        cholupdate(S, np.array([1.0, 0.0, 0.0]), -1.0)
    # The input is never modified.
    np.testing.assert_array_equal(S, np.diag([1.0, 2.0, 3.0]))
