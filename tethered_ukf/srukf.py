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
    K    = (Pxy / Sy^T) / Sy          (never formed, see below)     (24)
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
the sign of those columns, which leaves ``S S^T`` unchanged. With ``Wc_0 >= 0`` eqs. 17-18
(and 21-22) are one QR of all ``2L + 1`` weighted columns, the same factor as the QR and
its rank-1 update. A downdate (eq. 27, or eq. 18 with ``Wc_0 < 0``) is one factorisation,
``S S^T - U U^T = S (I - W W^T) S^T`` with ``W = S^-1 U``, the new factor
``S chol(I - W W^T)``, rather than one hyperbolic rotation per column; a downdate that
would lose positive definiteness (the Cholesky fails) raises :class:`DowndateError`; it is
never skipped. ``K`` of eq. 24 is never formed: eqs. 25-26 need only ``K Sy`` and
``K (y - y-)``, both from one forward substitution with ``Sy``. LAPACK (``dgeqrf``,
``dtrtrs``, ``dpotrf``) is called directly: scipy.linalg's checking wrappers cost more
than the work on these sizes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import math
from typing import Any

import numpy as np
from scipy.linalg import lapack

__all__ = ['DowndateError', 'MeasurementPrediction', 'Prediction', 'SquareRootUKF', 'cholupdate',
           'qr_lower', 'sigma_weights']

ProcessFn = Callable[[np.ndarray, np.ndarray, Any], np.ndarray]
MeasurementFn = Callable[[np.ndarray, np.ndarray, Any], np.ndarray]


class DowndateError(np.linalg.LinAlgError):
    """A Cholesky downdate that would make the factor lose positive definiteness."""


# LAPACK called directly (scipy.linalg's wrappers check and copy; they cost more than the
# work on these 19x81 matrices).
_dgeqrf = lapack.dgeqrf
_dtrtrs = lapack.dtrtrs
_dpotrf = lapack.dpotrf


def _solve_lower(L: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return ``L^-1 b`` for a lower-triangular, non-singular ``L``."""
    x, info = _dtrtrs(L, b, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError(f'singular triangular factor (row {info - 1})')
    return x


def _tril_mask(n: int) -> np.ndarray:
    mask = _TRIL_MASKS.get(n)
    if mask is None:
        mask = _TRIL_MASKS[n] = np.tri(n)
    return mask


# Lower-triangular masks by size: multiplying by one zeroes the strict upper triangle.
_TRIL_MASKS: dict[int, np.ndarray] = {}
# Workspace of dgeqrf: n * block size (LAPACK's optimum for these small panels).
_QR_BLOCK = 64


def qr_lower(A: np.ndarray) -> np.ndarray:
    """
    Return the paper's ``qr{A}``: the lower-triangular ``S`` with ``S S^T = A A^T``.

    ``A`` is ``(n, k)`` with ``k >= n``. The result is the transpose of the ``R`` of the QR
    factorisation of ``A^T``, with its diagonal made non-negative. ``A`` may be
    overwritten (it is when C-contiguous: ``A^T`` is then LAPACK's column-major input).
    """
    n = A.shape[0]
    # LAPACK directly: scipy.linalg.qr costs 3x the factorisation on these sizes
    qr, _, _, info = _dgeqrf(A.T, lwork=_QR_BLOCK * n, overwrite_a=True)
    if info != 0:
        raise ValueError(f'qr_lower: LAPACK dgeqrf failed (info {info})')
    R = qr[:n, :n]
    # S = R^T with the reflectors (below R's diagonal) zeroed and each column's sign made
    # that of a non-negative diagonal, which leaves S S^T unchanged
    signs = np.where(np.diagonal(R) < 0.0, -1.0, 1.0)
    return R.T * (_tril_mask(n) * signs)


def _downdate(L: np.ndarray, U: np.ndarray) -> np.ndarray:
    """
    Return the lower factor of ``L L^T - U U^T`` (``L`` lower, non-negative diagonal).

    One factorisation instead of ``k`` sequential hyperbolic rotations:
    ``L L^T - U U^T = L (I - W W^T) L^T`` with ``W = L^-1 U``, so the new factor is
    ``L chol(I - W W^T)``; the downdate is impossible exactly when ``I - W W^T`` is not
    positive definite (the Cholesky fails).
    """
    n = L.shape[0]
    W, info = _dtrtrs(L, U, lower=1)
    if info != 0:
        raise DowndateError(f'cholupdate: the factor is singular at row {info - 1}: S S^T + w '
                            'U U^T is not positive definite')
    M = np.eye(n)
    M -= W @ W.T
    C, info = _dpotrf(M, lower=1, clean=1, overwrite_a=1)
    if info != 0:
        row = info - 1
        raise DowndateError(
            f'cholupdate: the downdate would make the factor lose positive definiteness at '
            f'row {row} (pivot {M[row, row]:.6g} of I - W W^T, W = S^-1 sqrt(-w) U): '
            'S S^T + w U U^T is not positive definite')
    # a product of lower-triangular factors with positive diagonals: lower, same signs
    return L @ C


def cholupdate(S: np.ndarray, U: np.ndarray, w: float) -> np.ndarray:
    """
    Return the lower-triangular factor of ``S S^T + w U U^T``.

    Parameters
    ----------
    S
        ``(n, n)`` lower-triangular factor.
    U
        ``(n,)`` vector or ``(n, k)`` matrix of ``k`` columns (the paper's
        ``cholupdate{S, U, +-nu}``, all columns applied at once).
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
    return _downdate(L, scale * cols)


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
    """
    Predicted measurement ``y-``, ``Sy`` and ``Pxy`` of one step (eqs. 19-23).

    ``Sy`` is lower triangular (``Sy Sy^T = Pyy``; both the numpy and the compiled step
    make it so), which :meth:`nis` and the update's triangular solves rely on.
    """

    prediction: Prediction
    y: np.ndarray
    Sy: np.ndarray
    Pxy: np.ndarray

    def nis(self, y: np.ndarray, rows: slice | None = None) -> float:
        """Normalised innovation squared of ``y`` (optionally of a block of rows)."""
        e = np.asarray(y, dtype=float) - self.y
        Sy = self.Sy
        if rows is not None and not rows.start and rows.stop is not None \
                and rows.step in (None, 1):
            # a leading block: Sy is lower triangular, so its first rows are zero beyond
            # their own columns and the block's factor is Sy's leading triangle (the gate's
            # every step: its first sensor, often its only one)
            stop = rows.stop
            if stop >= len(e):
                z = _solve_lower(Sy, e)
            else:
                z = _solve_lower(Sy[:stop, :stop], e[:stop])
            return float(z @ z)
        if rows is not None:
            # the block's covariance is that of its rows of Sy: (Sy Sy^T)[r, r] = Sy_r Sy_r^T,
            # whitened by its Cholesky factor (LAPACK directly: np.linalg.solve's machinery
            # costs 5x the work on these 1-3 rows)
            Sy_rows = Sy[rows]
            e = e[rows]
            C, info = _dpotrf(Sy_rows @ Sy_rows.T, lower=1, clean=1)
            if info != 0:
                # not positive definite: the general solve, and its error if singular
                return float(e @ np.linalg.solve(Sy_rows @ Sy_rows.T, e))
            z = _solve_lower(C, e)
            return float(z @ z)
        z = _solve_lower(Sy, e)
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
        self._white: np.ndarray | None = None
        self._white_of: np.ndarray | None = None
        # sqrt(|Wc_i|): the column weights of the square-root factors (eqs. 17, 18)
        self._sqrt_wc = np.sqrt(np.abs(self.Wc))
        self.Sy: np.ndarray | None = None
        self.y_predicted: np.ndarray | None = None
        # The augmented sigma-point matrix: the noise blocks are constant between changes
        # of Sv/Sn, so they are written once and only the state block changes per step.
        self._chi = np.zeros((self.L, 2 * self.L + 1))
        self._write_noise_points()
        #: Optional compiled step (:mod:`tethered_ukf.srukf_kernel`): predict,
        #: predict_measurement and update offer it their work first and run the numpy code
        #: below when it declines (None / False).
        self.kernel: Any = None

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
        if self.kernel is not None and (done := self.kernel.predict(self, f, u)) is not None:
            return done
        nx, nv = self.nx, self.nv
        chi = self.sigma_points()
        X = np.asarray(f(chi[:nx], chi[nx:nx + nv], u), dtype=float)
        if X.shape != (nx, chi.shape[1]):
            raise ValueError(f'f returned shape {X.shape}, expected {(nx, chi.shape[1])}')
        if not np.isfinite(X).all():
            raise ValueError('f returned non-finite values')
        x_pred = X @ self.Wm
        dX = X - x_pred[:, None]
        S_pred = self._weighted_factor(dX)
        return Prediction(prior=chi[:nx].copy(), points=X, deviations=dX, x=x_pred, S=S_pred,
                          noise=chi[nx + nv:].copy())

    def commit(self, prediction: Prediction) -> None:
        """Adopt a time update alone (no measurement this step)."""
        self._x, self._S = prediction.x, prediction.S
        self.innovation = self.Sy = self.y_predicted = None

    def _weighted_factor(self, D: np.ndarray) -> np.ndarray:
        """
        Return the lower factor of ``sum_i Wc_i D_i D_i^T`` (eqs. 17-18, 21-22).

        With ``Wc_0 >= 0`` eq. 18's rank-1 update of eq. 17's QR is the same factor as one
        QR of all ``2L + 1`` weighted columns, which is what is done; a negative ``Wc_0``
        (small alpha) is the downdate of eq. 18 after the QR of columns 1..2L.
        """
        if self.Wc[0] >= 0.0:
            return qr_lower(D * self._sqrt_wc)
        return _downdate(qr_lower(D[:, 1:] * self._sqrt_wc[1:]), D[:, :1] * self._sqrt_wc[0])

    def predict_measurement(self, prediction: Prediction, h: MeasurementFn,
                            u: Any = None) -> MeasurementPrediction:
        """
        Predicted measurement, its square root and cross covariance (eqs. 19-23).

        ``h`` is called with the propagated points, the measurement-noise points and ``u``;
        it may read ``prediction.prior`` too (a measurement stamped inside the step is
        predicted on points interpolated between the two). Nothing is committed, so a
        caller can gate on the innovation before :meth:`update`.
        """
        if self.kernel is not None and (
                done := self.kernel.predict_measurement(self, prediction, h, u)) is not None:
            return done
        Y = np.asarray(h(prediction.points, prediction.noise, u), dtype=float)
        columns = prediction.points.shape[1]
        if Y.ndim != 2 or Y.shape[1] != columns:
            raise ValueError(f'h returned shape {Y.shape}, expected (ny, {columns})')
        if not np.isfinite(Y).all():
            raise ValueError('h returned non-finite values')
        Wm, Wc = self.Wm, self.Wc
        y_pred = Y @ Wm
        dY = Y - y_pred[:, None]
        Sy = self._weighted_factor(dY)
        Pxy = ((dY * Wc) @ prediction.deviations.T).T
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
        if self.kernel is not None and self.kernel.update(self, mp, y):
            return
        y = np.asarray(y, dtype=float).reshape(-1)
        if y.shape != mp.y.shape:
            raise ValueError(f'y has shape {y.shape}, expected {mp.y.shape}')
        Sy, pred = mp.Sy, mp.prediction
        innovation = y - mp.y
        ny = innovation.shape[0]
        # K is never formed: with K = Pxy Sy^-T Sy^-1 (eq. 24), eq. 26's U = K Sy is
        # (Sy^-1 Pxy^T)^T and eq. 25's K (y - y-) is U (Sy^-1 (y - y-)); one forward
        # substitution gives both, and the second is the whitened innovation of the NIS.
        rhs = np.empty((ny, self.nx + 1), order='F')
        rhs[:, :-1] = mp.Pxy.T
        rhs[:, -1] = innovation
        Z = _solve_lower(Sy, rhs)
        U = Z[:, :-1].T
        white = Z[:, -1]
        S_new = _downdate(pred.S, U)                                     # eqs. 26, 27
        self._x = pred.x + U @ white
        self._S = S_new
        self.innovation, self.Sy, self.y_predicted = innovation, Sy, mp.y
        # Sy^-1 innovation, kept for nis() (recomputed if innovation is replaced)
        self._white, self._white_of = white, innovation

    def nis(self) -> float | None:
        """Normalised innovation squared of the last measurement update, or None."""
        if self.innovation is None or self.Sy is None:
            return None
        if self._white is None or self._white_of is not self.innovation:
            self._white = _solve_lower(self.Sy, self.innovation)
            self._white_of = self.innovation
        return float(self._white @ self._white)
