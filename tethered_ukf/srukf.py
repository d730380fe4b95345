"""
The generic Square-Root Unscented Kalman Filter, augmented form (paper eqs. 9-31).

This is the algorithm of van der Merwe and Wan (2001) as the paper restates it, with the
process and measurement noise in the augmented state: ``xa = [x; v; n]``,
``Sa = blockdiag(Sx, Sv, Sn)``, ``L = nx + nv + nn``. It knows nothing of helicopters; a
model provides ``f(X, V, u)`` and ``h(X, N, u)`` evaluated on all sigma points at once
(one column per point).

One step (:meth:`SquareRootUKF.step`)::

    chi  = [xa, xa + gamma Sa, xa - gamma Sa]                       (14)
    X    = f(chi_x, chi_v, u);    x- = sum Wm_i X_i                 (15, 16)
    S-   = qr([sqrt(Wc_1) (X_1:2L - x-)])                           (17)
    S-   = cholupdate(S-, X_0 - x-, Wc_0)                           (18)
    Y    = h(X, chi_n, u);        y- = sum Wm_i Y_i                 (19, 20)
    Sy   = qr([sqrt(Wc_1) (Y_1:2L - y-)])                           (21)
    Sy   = cholupdate(Sy, Y_0 - y-, Wc_0)                           (22)
    Pxy  = sum Wc_i (X_i - x-)(Y_i - y-)^T                          (23)
    K    = (Pxy / Sy^T) / Sy                                        (24)
    x    = x- + K (y - y-)                                          (25)
    S    = cholupdate(S-, K Sy, -1)                                 (26, 27)

Weights (eqs. 28-31), with ``lambda = alpha^2 (L + kappa) - L``::

    gamma = sqrt(L + lambda)
    Wm_0 = lambda / (L + lambda);   Wc_0 = Wm_0 + 1 - alpha^2 + beta
    Wm_i = Wc_i = 1 / (2 (L + lambda)),   i = 1..2L

The measurement-noise block stays in the augmented state on every step, so ``L`` and the
weights never change; ``h`` returns only the components measured on this step (paper
eq. 53), and the columns of ``chi_n`` it does not use simply do not enter ``Y``.

Choice of ``alpha`` (default 1.0). For the 19-state tethered model ``L = 40``; with
``alpha = 1``, ``kappa = 0`` every weight is non-negative (``Wm_0 = 0``, ``Wc_0 = 2``), so the
means involve no cancellation and eq. (18) is always an update; the points sit ``sqrt(L)``
standard deviations out, which the model's mild nonlinearity tolerates. A small ``alpha``
(the common 1e-3) gives ``Wm_0 = 1 - 1/alpha^2 ~ -1e6``: the mean is then a difference of
huge terms and rounding grows as ``1/alpha^2`` (the tests measure it).

When can eq. (18) fail? Writing ``m`` for the ``Wm``-weighted mean of points 1..2L, the
weighted covariance is ``C + (1 - Wm_0) [Wm_0 + (1 - alpha^2 + beta)(1 - Wm_0)] d d^T`` with
``C`` positive semidefinite and ``d = X_0 - m``. For ``Wm_0 <= 0`` the bracket is
non-negative whenever ``beta >= alpha^2``, so with ``beta = 2`` the downdate of eq. (18) is
mathematically always possible, whatever ``alpha``; :class:`DowndateError` then means a
numerical loss of definiteness (or a ``beta`` below ``alpha^2`` with a curved model).

Numerical notes: LAPACK's QR may return negative diagonal entries; :func:`qr_lower` flips
the sign of those columns, which leaves ``S S^T`` unchanged. A downdate that would lose
positive definiteness raises :class:`DowndateError`; it is never skipped.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import math
from typing import Any

import numpy as np
from scipy.linalg import qr, solve_triangular

__all__ = ['DowndateError', 'MeasurementPrediction', 'Prediction', 'SquareRootUKF', 'cholupdate',
           'qr_lower', 'sigma_weights']

ProcessFn = Callable[[np.ndarray, np.ndarray, Any], np.ndarray]
MeasurementFn = Callable[[np.ndarray, np.ndarray, Any], np.ndarray]


class DowndateError(np.linalg.LinAlgError):
    """A Cholesky downdate that would make the factor lose positive definiteness."""


def qr_lower(A: np.ndarray) -> np.ndarray:
    """
    Return the paper's ``qr{A}``: the lower-triangular ``S`` with ``S S^T = A A^T``.

    ``A`` is ``(n, k)`` with ``k >= n``. The result is the transpose of the ``R`` of the QR
    factorisation of ``A^T``, with its diagonal made non-negative.
    """
    R = qr(A.T, mode='r', overwrite_a=True, check_finite=False)[0]
    n = A.shape[0]
    S = R[:n, :n].T.copy()
    negative = np.diagonal(S) < 0.0
    if negative.any():
        S[:, negative] *= -1.0
    return S


def cholupdate(S: np.ndarray, U: np.ndarray, w: float) -> np.ndarray:
    """
    Return the lower-triangular factor of ``S S^T + w U U^T``.

    Parameters
    ----------
    S
        ``(n, n)`` lower-triangular factor.
    U
        ``(n,)`` vector or ``(n, k)`` matrix whose columns are applied one after another
        (the paper's ``cholupdate{S, U, +-nu}``).
    w
        Weight of the update; a negative ``w`` is a downdate with ``sqrt(|w|) u``.

    Returns
    -------
    numpy.ndarray
        A new ``(n, n)`` lower-triangular factor with a non-negative diagonal; ``S`` is not
        modified.

    Raises
    ------
    DowndateError
        When a downdate would leave a non-positive diagonal entry, i.e. ``S S^T + w U U^T``
        is not positive definite.

    """
    L = np.array(S, dtype=float, copy=True)
    n = L.shape[0]
    if L.shape != (n, n):
        raise ValueError(f'cholupdate: S must be square, got shape {L.shape}')
    cols = np.asarray(U, dtype=float)
    if cols.ndim == 1:
        cols = cols[:, None]
    if cols.shape[0] != n:
        raise ValueError(f'cholupdate: U has {cols.shape[0]} rows, S is {n}x{n}')
    if w == 0.0:
        return L
    negative = np.diagonal(L) < 0.0
    if negative.any():
        L[:, negative] *= -1.0
    scale = math.sqrt(abs(w))
    if w > 0.0:
        # An update can never fail; one QR of [S, sqrt(w) U] does all columns at once.
        return qr_lower(np.hstack((L, scale * cols)))
    for j in range(cols.shape[1]):
        x = cols[:, j] * scale
        for k in range(n):
            xk = x[k]
            if xk == 0.0:
                continue
            lkk = L[k, k]
            r2 = (lkk - xk) * (lkk + xk)
            if not r2 > 0.0:
                raise DowndateError(
                    f'cholupdate: downdate of column {j} would make the factor lose positive '
                    f'definiteness at row {k} (diagonal {lkk:.6g}, downdate component '
                    f'{xk:.6g}): S S^T + w U U^T is not positive definite')
            # The stable "mixed" form of the hyperbolic rotation that zeroes x[k].
            r = math.sqrt(r2)
            c = r / lkk
            s = xk / lkk
            L[k, k] = r
            if k + 1 < n:
                below = L[k + 1:, k]
                below -= s * x[k + 1:]
                below /= c
                x[k + 1:] *= c
                x[k + 1:] -= s * below
    return L


def sigma_weights(L: int, alpha: float, beta: float, kappa: float
                  ) -> tuple[float, np.ndarray, np.ndarray]:
    """
    Return ``(gamma, Wm, Wc)`` for ``2L + 1`` sigma points (paper eqs. 28-31).

    Raises ``ValueError`` when ``L + lambda <= 0`` (the points would not be real).
    """
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f'alpha must be in (0, 1], got {alpha}')
    lam = alpha * alpha * (L + kappa) - L
    if L + lam <= 0.0:
        raise ValueError(f'L + lambda = {L + lam:g} must be positive '
                         f'(L={L}, alpha={alpha}, kappa={kappa})')
    gamma = math.sqrt(L + lam)
    Wm = np.full(2 * L + 1, 1.0 / (2.0 * (L + lam)))
    Wc = Wm.copy()
    Wm[0] = lam / (L + lam)
    Wc[0] = Wm[0] + 1.0 - alpha * alpha + beta
    return gamma, Wm, Wc


def _lower_factor(name: str, M: np.ndarray, n: int | None = None) -> np.ndarray:
    M = np.array(M, dtype=float, copy=True)
    if M.ndim != 2 or M.shape[0] != M.shape[1]:
        raise ValueError(f'{name} must be a square matrix, got shape {M.shape}')
    if n is not None and M.shape[0] != n:
        raise ValueError(f'{name} must be {n}x{n}, got {M.shape[0]}x{M.shape[1]}')
    if not np.all(np.isfinite(M)):
        raise ValueError(f'{name} has non-finite entries')
    if np.any(np.triu(M, 1) != 0.0):
        raise ValueError(f'{name} must be lower-triangular')
    return M


@dataclass(frozen=True)
class Prediction:
    """
    A time update before it is committed (:meth:`SquareRootUKF.predict`).

    Attributes
    ----------
    prior
        ``(nx, 2L+1)`` state part of the sigma points the step started from.
    points
        ``(nx, 2L+1)`` the points propagated by ``f`` (eq. 15).
    deviations
        ``points - x`` (for the cross covariance, eq. 23).
    x, S
        Predicted mean and square root (eqs. 16-18).
    noise
        ``(nn, 2L+1)`` measurement-noise sigma points.

    """

    prior: np.ndarray
    points: np.ndarray
    deviations: np.ndarray
    x: np.ndarray
    S: np.ndarray
    noise: np.ndarray


@dataclass(frozen=True)
class MeasurementPrediction:
    """Predicted measurement ``y-``, ``Sy`` and ``Pxy`` of one step (eqs. 19-23)."""

    prediction: Prediction
    y: np.ndarray
    Sy: np.ndarray
    Pxy: np.ndarray

    def nis(self, y: np.ndarray, rows: slice | None = None) -> float:
        """Normalised innovation squared of ``y`` (optionally of a block of rows)."""
        e = np.asarray(y, dtype=float) - self.y
        Sy = self.Sy
        if rows is not None:
            P = (Sy @ Sy.T)[rows, rows]
            e = e[rows]
            return float(e @ np.linalg.solve(P, e))
        z = solve_triangular(Sy, e, lower=True, check_finite=False)
        return float(z @ z)


class SquareRootUKF:
    """
    Augmented-form Square-Root Unscented Kalman Filter (paper eqs. 9-31).

    Parameters
    ----------
    x0
        ``(nx,)`` initial estimate (eq. 9).
    S0
        ``(nx, nx)`` lower-triangular, ``S0 S0^T = P0`` (eq. 10).
    Sv
        ``(nv, nv)`` lower-triangular square root of the process-noise covariance Rv.
    Sn
        ``(nn, nn)`` lower-triangular square root of the measurement-noise covariance Rn.
    alpha
        Sigma-point spread, in (0, 1]. Default 1.0 (see the module notes).
    beta
        Prior-knowledge parameter; 2 is optimal for Gaussian priors.
    kappa
        Secondary scaling parameter.

    Attributes
    ----------
    x, S
        The current estimate and the lower-triangular factor of its covariance.
    Sv, Sn
        Noise square roots; they may be replaced between steps (same shapes).
    innovation, Sy
        Of the last measurement update (``None`` after a time update alone), for
        consistency checks: the NIS is ``|Sy^-1 innovation|^2``.

    """

    def __init__(self, x0: np.ndarray, S0: np.ndarray, Sv: np.ndarray, Sn: np.ndarray,
                 alpha: float = 1.0, beta: float = 2.0, kappa: float = 0.0) -> None:
        x0 = np.array(x0, dtype=float, copy=True)
        if x0.ndim != 1:
            raise ValueError(f'x0 must be a vector, got shape {x0.shape}')
        self.nx = x0.shape[0]
        self._S = _lower_factor('S0', S0, self.nx)
        self._Sv = _lower_factor('Sv', Sv)
        self._Sn = _lower_factor('Sn', Sn)
        self.nv = self._Sv.shape[0]
        self.nn = self._Sn.shape[0]
        self.L = self.nx + self.nv + self.nn
        self.alpha, self.beta, self.kappa = float(alpha), float(beta), float(kappa)
        self.gamma, self.Wm, self.Wc = sigma_weights(self.L, self.alpha, self.beta, self.kappa)
        self._x = x0
        self.innovation: np.ndarray | None = None
        self.Sy: np.ndarray | None = None
        self.y_predicted: np.ndarray | None = None
        # The augmented sigma-point matrix: the noise blocks are constant between changes
        # of Sv/Sn, so they are written once and only the state block changes per step.
        self._chi = np.zeros((self.L, 2 * self.L + 1))
        self._write_noise_points()

    # -- state access ---------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        """``(nx,)`` current estimate."""
        return self._x

    @x.setter
    def x(self, value: np.ndarray) -> None:
        value = np.array(value, dtype=float, copy=True)
        if value.shape != (self.nx,):
            raise ValueError(f'x must have shape ({self.nx},), got {value.shape}')
        self._x = value

    @property
    def S(self) -> np.ndarray:
        """``(nx, nx)`` lower-triangular factor, ``S S^T = P``."""
        return self._S

    @S.setter
    def S(self, value: np.ndarray) -> None:
        self._S = _lower_factor('S', value, self.nx)

    @property
    def P(self) -> np.ndarray:
        """``(nx, nx)`` covariance ``S S^T``."""
        return self._S @ self._S.T

    @property
    def Sv(self) -> np.ndarray:
        """``(nv, nv)`` square root of the process-noise covariance."""
        return self._Sv

    @Sv.setter
    def Sv(self, value: np.ndarray) -> None:
        self._Sv = _lower_factor('Sv', value, self.nv)
        self._write_noise_points()

    @property
    def Sn(self) -> np.ndarray:
        """``(nn, nn)`` square root of the measurement-noise covariance."""
        return self._Sn

    @Sn.setter
    def Sn(self, value: np.ndarray) -> None:
        self._Sn = _lower_factor('Sn', value, self.nn)
        self._write_noise_points()

    def _write_noise_points(self) -> None:
        nx, nv, L, g = self.nx, self.nv, self.L, self.gamma
        chi = self._chi
        chi[nx:, :] = 0.0
        noise = np.zeros((L - nx, L - nx))
        noise[:nv, :nv] = self._Sv
        noise[nv:, nv:] = self._Sn
        chi[nx:, 1 + nx:1 + L] = g * noise
        chi[nx:, 1 + L + nx:] = -g * noise

    # -- the filter -------------------------------------------------------------------
    def sigma_points(self) -> np.ndarray:
        """Return the ``(L, 2L + 1)`` augmented sigma points of the current estimate (eq. 14)."""
        nx, L, g = self.nx, self.L, self.gamma
        chi = self._chi
        chi[:nx, :] = self._x[:, None]
        chi[:nx, 1:1 + nx] += g * self._S
        chi[:nx, 1 + L:1 + L + nx] -= g * self._S
        return chi

    def step(self, f: ProcessFn, h: MeasurementFn | None, y: np.ndarray | None,
             u: Any = None) -> None:
        """
        Run one time update and, when ``y`` is given, one measurement update.

        ``step(f, h, y, u)`` is :meth:`predict`, then :meth:`predict_measurement` and
        :meth:`update` when ``y`` is given; nothing is committed unless all succeed.

        Parameters
        ----------
        f
            ``f(X, V, u) -> (nx, 2L+1)``: the process model on the state points ``X``
            ``(nx, 2L+1)`` with process-noise points ``V`` ``(nv, 2L+1)``.
        h
            ``h(X, N, u) -> (ny, 2L+1)``: the measurement model on the propagated points
            with measurement-noise points ``N`` ``(nn, 2L+1)``; only this step's
            measured components. Unused when ``y`` is None.
        y
            ``(ny,)`` measurement, or None for a time update alone.
        u
            Exogenous input passed to ``f`` and ``h`` unchanged.

        Raises
        ------
        DowndateError
            When the covariance update would lose positive definiteness; the filter's
            state is left as it was before the step.
        ValueError
            When ``f`` or ``h`` return the wrong shape or non-finite values.

        """
        prediction = self.predict(f, u)
        if y is None:
            self.commit(prediction)
            return
        if h is None:
            raise ValueError('a measurement y needs a measurement function h')
        self.update(self.predict_measurement(prediction, h, u), y)

    def predict(self, f: ProcessFn, u: Any = None) -> Prediction:
        """
        Time update (eqs. 14-18), not yet committed: :meth:`commit` or :meth:`update` does.

        Returns
        -------
        Prediction
            The prior sigma points, the propagated ones, ``x-`` and ``S-``.

        """
        nx, nv = self.nx, self.nv
        chi = self.sigma_points()
        X = np.asarray(f(chi[:nx], chi[nx:nx + nv], u), dtype=float)
        if X.shape != (nx, chi.shape[1]):
            raise ValueError(f'f returned shape {X.shape}, expected {(nx, chi.shape[1])}')
        if not np.all(np.isfinite(X)):
            raise ValueError('f returned non-finite values')
        x_pred = X @ self.Wm
        dX = X - x_pred[:, None]
        S_pred = cholupdate(qr_lower(math.sqrt(self.Wc[1]) * dX[:, 1:]), dX[:, 0], self.Wc[0])
        return Prediction(prior=chi[:nx].copy(), points=X, deviations=dX, x=x_pred, S=S_pred,
                          noise=chi[nx + nv:].copy())

    def commit(self, prediction: Prediction) -> None:
        """Adopt a time update alone (no measurement this step)."""
        self._x, self._S = prediction.x, prediction.S
        self.innovation = self.Sy = self.y_predicted = None

    def predict_measurement(self, prediction: Prediction, h: MeasurementFn,
                            u: Any = None) -> MeasurementPrediction:
        """
        Predicted measurement, its square root and cross covariance (eqs. 19-23).

        ``h`` is called with the propagated points, the measurement-noise points and ``u``;
        it may read ``prediction.prior`` too (a measurement stamped inside the step is
        predicted on points interpolated between the two). Nothing is committed, so a
        caller can gate on the innovation before :meth:`update`.
        """
        Y = np.asarray(h(prediction.points, prediction.noise, u), dtype=float)
        columns = prediction.points.shape[1]
        if Y.ndim != 2 or Y.shape[1] != columns:
            raise ValueError(f'h returned shape {Y.shape}, expected (ny, {columns})')
        if not np.all(np.isfinite(Y)):
            raise ValueError('h returned non-finite values')
        Wm, Wc = self.Wm, self.Wc
        y_pred = Y @ Wm
        dY = Y - y_pred[:, None]
        Sy = cholupdate(qr_lower(math.sqrt(Wc[1]) * dY[:, 1:]), dY[:, 0], Wc[0])
        Pxy = (prediction.deviations * Wc) @ dY.T
        return MeasurementPrediction(prediction=prediction, y=y_pred, Sy=Sy, Pxy=Pxy)

    def update(self, mp: MeasurementPrediction, y: np.ndarray) -> None:
        """
        Measurement update with ``y`` and commit the step (eqs. 24-27).

        Raises
        ------
        DowndateError
            The covariance update would lose positive definiteness; nothing is changed.
        ValueError
            ``y`` has the wrong shape.

        """
        y = np.asarray(y, dtype=float).reshape(-1)
        if y.shape != mp.y.shape:
            raise ValueError(f'y has shape {y.shape}, expected {mp.y.shape}')
        Sy, pred = mp.Sy, mp.prediction
        # K Sy Sy^T = Pxy, by a forward then a backward substitution (eq. 24).
        Z = solve_triangular(Sy, mp.Pxy.T, lower=True, check_finite=False)
        K = solve_triangular(Sy.T, Z, lower=False, check_finite=False).T
        innovation = y - mp.y
        S_new = cholupdate(pred.S, K @ Sy, -1.0)
        self._x = pred.x + K @ innovation
        self._S = S_new
        self.innovation, self.Sy, self.y_predicted = innovation, Sy, mp.y

    def nis(self) -> float | None:
        """Normalised innovation squared of the last measurement update, or None."""
        if self.innovation is None or self.Sy is None:
            return None
        e = solve_triangular(self.Sy, self.innovation, lower=True, check_finite=False)
        return float(e @ e)
