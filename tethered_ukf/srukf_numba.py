"""
The SR-UKF step of the tethered model compiled with numba (imported only by srukf_kernel).

The same equations as :mod:`tethered_ukf.srukf` (eqs. 14-27) and the model's ``f`` and
``h`` (:mod:`tethered_ukf.model`, eqs. 33-53, with the fusion's interpolation to a sample's
stamp and the magnetometer's tangent plane, :mod:`tethered_ukf.fusion`), written as loops
over the 81 sigma-point columns: on these sizes numpy's per-call cost is most of the numpy
step's time. The QR of eqs. 17-18 is LAPACK's ``dgeqrf`` (through numba's own binding) of
the weighted deviations, with the 12 measurement-noise points, which ``f`` never sees and
which so equal the centre point, folded into its column (the same sum of outer products);
the measurement's QR (eqs. 21-22, at most 6 rows) a Householder loop here; the downdate
the same single factorisation as the numpy path (``S chol(I - W W^T)``, ``W = S^-1 U``).
Results agree with the numpy path to rounding (``test/test_srukf_kernel.py``), not to the
bit: the sums run in another order.

Every entry point has explicit argument types (no compilation at run time for an
unexpected type: a ``TypeError`` instead, which the caller turns into the numpy path) and
``cache=True``: the compiled code is stored beside this file, or where numba's cache
locators fall back to when that is read-only (``NUMBA_CACHE_DIR``, else the user's cache
directory), so only the first import on a machine compiles. A status of 0 means success;
any other value means "let the numpy path do it", which raises the numpy path's own error
(a non-finite ``f`` or ``h``, an impossible downdate).
"""

from __future__ import annotations

import math

import numba
from numba import boolean, float64, int64
from numba.np.linalg import _LAPACK, ensure_lapack
import numpy as np

__all__ = ['gated_step', 'measure', 'predict', 'update']

_JIT = {'cache': True, 'nogil': True, 'error_model': 'numpy'}
# LAPACK's dgeqrf through numba's own binding (scipy's cython_lapack, the LAPACK the numpy
# path calls): 6 us a call against 20 us for a Householder loop compiled here. An external
# function named by its symbol, so the compiled code can be cached.
ensure_lapack()
_dgeqrf = _LAPACK().numba_ez_geqrf(float64)
_KIND = ord('d')
#: Up to this many rows (a measurement's Sy) the QR is the loop here, which beats LAPACK's
#: call and workspace query; the 19 rows of S are LAPACK's.
_SMALL_QR = 6
_VEC = float64[::1]
_MAT = float64[:, :]

#: Status codes (the numpy path then runs and raises its own error).
OK = 0
NON_FINITE = 1
ZERO_QUATERNION = 2
SINGULAR = 3
NOT_POSITIVE = 4

#: Layout of ``prm``: d, IMU arm (3), altimeter arm (3), gravity, Earth field (3).
PRM_SIZE = 11


@numba.njit(inline='always', **_JIT)
def _rotation(qw: float, qx: float, qy: float, qz: float,
              k: float) -> tuple[float, float, float, float, float, float, float, float, float]:
    """Return R(q) row by row (eq. 39) of a quaternion of any norm, given k = 2 / |q|^2."""
    return (1.0 - k * (qy * qy + qz * qz), k * (qx * qy - qw * qz), k * (qx * qz + qw * qy),
            k * (qx * qy + qw * qz), 1.0 - k * (qx * qx + qz * qz), k * (qy * qz - qw * qx),
            k * (qx * qz - qw * qy), k * (qy * qz + qw * qx), 1.0 - k * (qx * qx + qy * qy))


@numba.njit(**_JIT)
def _dot(a: np.ndarray, i: int, b: np.ndarray, r: int, start: int, stop: int) -> float:
    """Return ``a[i, start:stop] . b[r, start:stop]``, four partial sums."""
    # four independent sums: one sum's chain of dependent additions is latency-bound
    s0 = s1 = s2 = s3 = 0.0
    j = start
    while j + 4 <= stop:
        s0 += a[i, j] * b[r, j]
        s1 += a[i, j + 1] * b[r, j + 1]
        s2 += a[i, j + 2] * b[r, j + 2]
        s3 += a[i, j + 3] * b[r, j + 3]
        j += 4
    while j < stop:
        s0 += a[i, j] * b[r, j]
        j += 1
    return (s0 + s1) + (s2 + s3)


@numba.njit(**_JIT)
def _dot_vector(a: np.ndarray, i: int, w: np.ndarray) -> float:
    """Return ``a[i] . w``, four partial sums."""
    s0 = s1 = s2 = s3 = 0.0
    k = w.shape[0]
    j = 0
    while j + 4 <= k:
        s0 += a[i, j] * w[j]
        s1 += a[i, j + 1] * w[j + 1]
        s2 += a[i, j + 2] * w[j + 2]
        s3 += a[i, j + 3] * w[j + 3]
        j += 4
    while j < k:
        s0 += a[i, j] * w[j]
        j += 1
    return (s0 + s1) + (s2 + s3)


@numba.njit(**_JIT)
def _householder_lq(A: np.ndarray) -> None:
    """Overwrite ``A`` (n, k) with ``L`` of ``A = L Q`` in its lower triangle (n small)."""
    n, k = A.shape
    for i in range(n):
        norm = math.sqrt(_dot(A, i, A, i, i, k))
        if norm == 0.0:
            continue
        x0 = A[i, i]
        alpha = -norm if x0 >= 0.0 else norm
        # v = row - alpha e_i, |v|^2 = 2 norm (norm + |x0|): the reflector I - v v^T 2/|v|^2
        A[i, i] = x0 - alpha
        beta = 1.0 / (norm * (norm + abs(x0)))
        for r in range(i + 1, n):
            t = beta * _dot(A, r, A, i, i, k)
            for j in range(i, k):
                A[r, j] -= t * A[i, j]
        A[i, i] = alpha


@numba.njit(**_JIT)
def _qr_lower(A: np.ndarray) -> np.ndarray:
    """Return lower ``S`` (non-negative diagonal), ``S S^T = A A^T``; ``A`` is overwritten."""
    n, k = A.shape
    if n <= _SMALL_QR:
        _householder_lq(A)
    else:
        tau = np.empty(n)
        # A (n, k) in C order is A^T (k, n) in LAPACK's column-major order; its R (upper,
        # n x n) is then the lower triangle of A[:, :n], as the loop above leaves it
        _dgeqrf(_KIND, k, n, A.ctypes, k, tau.ctypes)
    S = np.zeros((n, n))
    for j in range(n):
        sign = -1.0 if A[j, j] < 0.0 else 1.0
        for r in range(j, n):
            S[r, j] = A[r, j] * sign
    return S


@numba.njit(**_JIT)
def _solve_lower(L: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, int]:
    """Return ``(L^-1 B, status)`` by forward substitution."""
    n, m = B.shape
    X = np.empty((n, m))
    for i in range(n):
        d = L[i, i]
        if d == 0.0:
            return X, SINGULAR
        for c in range(m):
            s = B[i, c]
            for k in range(i):
                s -= L[i, k] * X[k, c]
            X[i, c] = s / d
    return X, OK


@numba.njit(**_JIT)
def _downdate(L: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, int]:
    """Return ``(factor of L L^T - U U^T, status)``: ``L chol(I - W W^T)``, ``W = L^-1 U``."""
    n, m = U.shape
    W, status = _solve_lower(L, U)
    if status != OK:
        return W, status
    C = np.zeros((n, n))
    for j in range(n):
        d = 1.0
        for c in range(m):
            d -= W[j, c] * W[j, c]
        for k in range(j):
            d -= C[j, k] * C[j, k]
        if not d > 0.0:
            return C, NOT_POSITIVE
        cjj = math.sqrt(d)
        C[j, j] = cjj
        for i in range(j + 1, n):
            s = 0.0
            for c in range(m):
                s -= W[i, c] * W[j, c]
            for k in range(j):
                s -= C[i, k] * C[j, k]
            C[i, j] = s / cjj
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = 0.0
            for k in range(j, i + 1):
                s += L[i, k] * C[k, j]
            out[i, j] = s
    return out, OK


@numba.njit(**_JIT)
def _weighted_factor(D: np.ndarray, sqrt_wc: np.ndarray, wc0: float) -> tuple[np.ndarray, int]:
    """Lower factor of ``sum_i Wc_i D_i D_i^T`` (srukf's ``_weighted_factor``)."""
    n, k = D.shape
    if wc0 >= 0.0:
        A = np.empty((n, k))
        for r in range(n):
            for j in range(k):
                A[r, j] = D[r, j] * sqrt_wc[j]
        return _qr_lower(A), OK
    A = np.empty((n, k - 1))
    U = np.empty((n, 1))
    for r in range(n):
        U[r, 0] = D[r, 0] * sqrt_wc[0]
        for j in range(1, k):
            A[r, j - 1] = D[r, j] * sqrt_wc[j]
    return _downdate(_qr_lower(A), U)


@numba.njit(**_JIT)
def _mean_deviations(Y: np.ndarray, Wm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n, k = Y.shape
    mean = np.zeros(n)
    for r in range(n):
        mean[r] = _dot_vector(Y, r, Wm)
    dY = np.empty((n, k))
    for r in range(n):
        for j in range(k):
            dY[r, j] = Y[r, j] - mean[r]
    return mean, dY


@numba.njit(**_JIT)
def _like_centre(chi: np.ndarray, j: int) -> bool:
    """Column ``j`` has the centre's state and no accelerometer or gyro noise."""
    for r in range(19):
        if chi[r, j] != chi[r, 0]:
            return False
    for r in range(19, 25):
        if chi[r, j] != 0.0:
            return False
    return True


@numba.njit(**_JIT)
def _centre_factor(D: np.ndarray, Wc: np.ndarray, sqrt_wc: np.ndarray,
                   centre: np.ndarray) -> np.ndarray:
    """
    Lower factor of ``sum_i Wc_i D_i D_i^T`` with every ``Wc_i >= 0``, columns merged.

    The columns equal to the centre's (``centre``) are one column with the sum of their
    weights: the same sum of outer products, a QR of 69 columns instead of 81.
    """
    n, k = D.shape
    w0 = Wc[0]
    kept = 1
    for j in range(1, k):
        if centre[j]:
            w0 += Wc[j]
        else:
            kept += 1
    A = np.empty((n, kept))
    s0 = math.sqrt(w0)
    for r in range(n):
        A[r, 0] = D[r, 0] * s0
        c = 1
        for j in range(1, k):
            if not centre[j]:
                A[r, c] = D[r, j] * sqrt_wc[j]
                c += 1
    return _qr_lower(A)


@numba.njit(**_JIT)
def _propagate(chi: np.ndarray, X: np.ndarray, centre: np.ndarray, prm: np.ndarray,
               accel: np.ndarray, gyro: np.ndarray, wdot: np.ndarray, vp: np.ndarray,
               dt: float) -> int:
    """
    Write ``f`` of every column of ``chi`` (state rows 0-18, noise 19-33) into ``X``.

    A column with the centre's state and no accelerometer or gyro noise (the bias-walk
    and the measurement-noise points: 30 of 81) is the centre's ``f`` but for the bias
    rows, which is what the full computation gives too; ``centre[j]`` is set when the
    column equals the centre's altogether (no bias-walk noise either: ``f`` never sees the
    measurement-noise points).
    """
    sqrt_dt = math.sqrt(dt)
    inv_sqrt_dt = 1.0 / sqrt_dt
    d = prm[0]
    rx, ry, rz = prm[1], prm[2], prm[3]
    g = prm[7]
    d0, d1, d2 = wdot[0], wdot[1], wdot[2]
    # the lever arm's w_dot x r is the same vector for every column (eq. 40)
    cx = d1 * rz - d2 * ry
    cy = d2 * rx - d0 * rz
    cz = d0 * ry - d1 * rx
    # Most columns share the centre's tether angles or its body rate exactly (S is lower
    # triangular, so only its first columns move q1 and q2): their sines and cosines are
    # those of the last column computed when the arguments are the same numbers.
    last_p1 = last_p2 = last_w_sq = math.nan
    sn1 = cs1 = sn2 = cs2 = dw = sin_half = 0.0
    for j in range(chi.shape[1]):
        centre[j] = False
        if j > 0 and _like_centre(chi, j):
            same = True
            for r in range(10):
                X[r, j] = X[r, 0]
            for r in range(9):                                                   # eqs. 36-38
                X[10 + r, j] = chi[10 + r, j] + chi[25 + r, j] * sqrt_dt
                same = same and chi[25 + r, j] == 0.0
            centre[j] = same
            continue
        p1, p2, q3 = chi[0, j], chi[1, j], chi[2, j]
        qw, qx, qy, qz = chi[6, j], chi[7, j], chi[8, j], chi[9, j]
        n2 = qw * qw + qx * qx + qy * qy + qz * qz
        if not n2 > 0.0:
            return ZERO_QUATERNION
        k = 2.0 / n2                                                             # eq. 39
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation(qw, qx, qy, qz, k)
        a0 = (accel[0] - chi[10, j]) - chi[19, j] * inv_sqrt_dt                  # eq. 41
        a1 = (accel[1] - chi[11, j]) - chi[20, j] * inv_sqrt_dt
        a2 = (accel[2] - chi[12, j]) - chi[21, j] * inv_sqrt_dt
        w0 = (gyro[0] - chi[13, j]) - chi[22, j] * inv_sqrt_dt                   # eq. 42
        w1 = (gyro[1] - chi[14, j]) - chi[23, j] * inv_sqrt_dt
        w2 = (gyro[2] - chi[15, j]) - chi[24, j] * inv_sqrt_dt
        w_dot_r = rx * w0 + ry * w1 + rz * w2                                    # eq. 40
        w_sq = w0 * w0 + w1 * w1 + w2 * w2
        s0 = a0 - w0 * w_dot_r + rx * w_sq - cx
        s1 = a1 - w1 * w_dot_r + ry * w_sq - cy
        s2 = a2 - w2 * w_dot_r + rz * w_sq - cz
        vd0 = r00 * s0 + r01 * s1 + r02 * s2                                     # eq. 34
        vd1 = r10 * s0 + r11 * s1 + r12 * s2
        vd2 = r20 * s0 + r21 * s1 + r22 * s2 - g
        e0, e1, e2 = chi[3, j] - vp[0], chi[4, j] - vp[1], chi[5, j] - vp[2]
        b0 = r00 * e0 + r10 * e1 + r20 * e2                                      # R^T (v - vS)
        b1 = r01 * e0 + r11 * e1 + r21 * e2
        b2 = r02 * e0 + r12 * e1 + r22 * e2
        if p1 != last_p1:
            sn1, cs1, last_p1 = math.sin(p1), math.cos(p1), p1
        if p2 != last_p2:
            sn2, cs2, last_p2 = math.sin(p2), math.cos(p2), p2
        c0, c1, c2 = sn2, -(sn1 * cs2), cs1 * cs2                                # eq. 46
        m0, m1, m2 = q3 * c0, q3 * c1, q3 * c2 + d
        t0 = b0 - (w1 * m2 - w2 * m1)
        t1 = b1 - (w2 * m0 - w0 * m2)
        t2 = b2 - (w0 * m1 - w1 * m0)
        dt_q3 = dt * (1.0 / q3)                                                  # eq. 44
        X[0, j] = p1 - (cs1 * t1 + sn1 * t2) * (dt_q3 / cs2)
        X[1, j] = p2 + (cs2 * t0 + sn2 * (sn1 * t1 - cs1 * t2)) * dt_q3
        X[2, j] = q3 + (c0 * t0 + c1 * t1 + c2 * t2) * dt
        X[3, j] = chi[3, j] + vd0 * dt
        X[4, j] = chi[4, j] + vd1 * dt
        X[5, j] = chi[5, j] + vd2 * dt
        angle = math.sqrt(w_sq) * dt                                             # eq. 35
        if w_sq != last_w_sq:
            half = 0.5 * angle
            dw, sin_half, last_w_sq = math.cos(half), math.sin(half), w_sq
        scale = sin_half * dt / max(angle, 1e-300)
        dx, dy, dz = w0 * scale, w1 * scale, w2 * scale
        X[6, j] = qw * dw - qx * dx - qy * dy - qz * dz
        X[7, j] = qw * dx + qx * dw + qy * dz - qz * dy
        X[8, j] = qw * dy - qx * dz + qy * dw + qz * dx
        X[9, j] = qw * dz + qx * dy - qy * dx + qz * dw
        for r in range(9):                                                       # eqs. 36-38
            X[10 + r, j] = chi[10 + r, j] + chi[25 + r, j] * sqrt_dt
        for r in range(19):
            if not math.isfinite(X[r, j]):
                return NON_FINITE
    return OK


@numba.njit((_VEC, _MAT, _MAT, float64, _VEC, _VEC, _VEC, _VEC, _VEC, _VEC, _VEC, boolean,
             _VEC, float64), **_JIT)
def predict(x, S, chi, gamma, Wm, Wc, sqrt_wc, prm, accel, gyro, wdot, derive, vp, dt):
    """
    Time update (eqs. 14-18) of the tethered model; ``chi`` gets the state sigma points.

    ``wdot`` is the angular acceleration (rad/s^2) of eq. 40, or with ``derive`` the
    previous gyro sample, from which it is ``(gyro - previous) / dt`` (ProcessInput's rule).
    Returns ``(prior, X, dX, x_pred, S_pred, noise, status)`` as srukf's ``Prediction``.
    """
    if derive:
        wdot = (gyro - wdot) / dt
    nx = x.shape[0]
    L, m = chi.shape
    for i in range(nx):                                                          # eq. 14
        xi = x[i]
        for j in range(m):
            chi[i, j] = xi
        for j in range(nx):
            gs = gamma * S[i, j]
            chi[i, 1 + j] = xi + gs
            chi[i, 1 + L + j] = xi - gs
    X = np.empty((nx, m))
    empty = np.empty((0, 0))
    centre = np.empty(m, dtype=np.bool_)
    status = _propagate(chi, X, centre, prm, accel, gyro, wdot, vp, dt)         # eq. 15
    if status != OK:
        return empty, empty, empty, np.empty(0), empty, empty, status
    x_pred, dX = _mean_deviations(X, Wm)                                         # eq. 16
    if Wc[0] >= 0.0:                                                             # eqs. 17, 18
        S_pred = _centre_factor(dX, Wc, sqrt_wc, centre)
    else:
        S_pred, status = _weighted_factor(dX, sqrt_wc, Wc[0])
    prior = chi[:nx].copy()
    noise = chi[nx + 15:].copy()
    return prior, X, dX, x_pred, S_pred, noise, status


@numba.njit((_MAT, _MAT, _MAT, _MAT, _VEC, _VEC, _MAT, int64, _VEC, _VEC, _VEC, _VEC), **_JIT)
def measure(points, prior, noise, dX, parts, platform_quat, basis, ny, Wm, Wc, sqrt_wc, prm):
    """
    Predicted measurement of stacked sensor parts (eqs. 19-23; fusion's ``stacked_h``).

    ``parts`` holds ``(kind, fraction, has_basis)`` per part: kind 0 the encoders, 1 the
    altimeter, 2 the magnetometer (projected on the rows of ``basis`` when it has one).
    Returns ``(y_pred, Sy, Pxy, status)``.
    """
    nx, m = points.shape
    Y = np.empty((ny, m))
    row = 0
    pw, px, py, pz = platform_quat[0], platform_quat[1], platform_quat[2], platform_quat[3]
    # s3 = R(qS) e3, the platform normal (eq. 50)
    s30 = 2.0 * (px * pz + pw * py)
    s31 = 2.0 * (py * pz - pw * px)
    s32 = 1.0 - 2.0 * (px * px + py * py)
    for p in range(parts.shape[0] // 3):
        kind = int(parts[3 * p])
        fraction = parts[3 * p + 1]
        has_basis = parts[3 * p + 2] != 0.0
        for j in range(m):
            if fraction == 1.0:
                q1, q2, q3 = points[0, j], points[1, j], points[2, j]
                qw, qx, qy, qz = points[6, j], points[7, j], points[8, j], points[9, j]
                bm0, bm1, bm2 = points[16, j], points[17, j], points[18, j]
            else:
                # the point interpolated to the sample's stamp (fusion module notes)
                q1 = prior[0, j] + fraction * (points[0, j] - prior[0, j])
                q2 = prior[1, j] + fraction * (points[1, j] - prior[1, j])
                q3 = prior[2, j] + fraction * (points[2, j] - prior[2, j])
                qw = prior[6, j] + fraction * (points[6, j] - prior[6, j])
                qx = prior[7, j] + fraction * (points[7, j] - prior[7, j])
                qy = prior[8, j] + fraction * (points[8, j] - prior[8, j])
                qz = prior[9, j] + fraction * (points[9, j] - prior[9, j])
                bm0 = prior[16, j] + fraction * (points[16, j] - prior[16, j])
                bm1 = prior[17, j] + fraction * (points[17, j] - prior[17, j])
                bm2 = prior[18, j] + fraction * (points[18, j] - prior[18, j])
            if kind == 0:
                Y[row, j] = q1 + noise[0, j]                                     # eq. 47
                Y[row + 1, j] = q2 + noise[1, j]                                 # eq. 48
                continue
            n2 = qw * qw + qx * qx + qy * qy + qz * qz
            if not n2 > 0.0:
                return np.empty(0), np.empty((0, 0)), np.empty((0, 0)), ZERO_QUATERNION
            k = 2.0 / n2                                                         # eq. 39
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation(qw, qx, qy, qz, k)
            if kind == 1:
                sn1, cs1, sn2, cs2 = math.sin(q1), math.cos(q1), math.sin(q2), math.cos(q2)
                h0 = q3 * sn2 + prm[4]
                h1 = q3 * -(sn1 * cs2) + prm[5]
                h2 = q3 * (cs1 * cs2) + prm[6]
                pa0 = r00 * h0 + r01 * h1 + r02 * h2                             # eq. 49
                pa1 = r10 * h0 + r11 * h1 + r12 * h2
                pa2 = r20 * h0 + r21 * h1 + r22 * h2
                Y[row, j] = (s30 * pa0 + s31 * pa1 + s32 * pa2) / s32 + noise[2, j]  # eq. 50
                continue
            f0, f1, f2 = prm[8], prm[9], prm[10]
            b0 = r00 * f0 + r10 * f1 + r20 * f2 + bm0 + noise[3, j]             # eq. 51
            b1 = r01 * f0 + r11 * f1 + r21 * f2 + bm1 + noise[4, j]
            b2 = r02 * f0 + r12 * f1 + r22 * f2 + bm2 + noise[5, j]
            nb = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
            u0, u1, u2 = b0 / nb, b1 / nb, b2 / nb                               # eq. 52
            if has_basis:
                # the direction in the plane orthogonal to the measured one (fusion notes)
                Y[row, j] = basis[0, 0] * u0 + basis[0, 1] * u1 + basis[0, 2] * u2
                Y[row + 1, j] = basis[1, 0] * u0 + basis[1, 1] * u1 + basis[1, 2] * u2
            else:
                Y[row, j] = u0
                Y[row + 1, j] = u1
                Y[row + 2, j] = u2
        row += 2 if kind == 0 else 1 if kind == 1 else 2 if has_basis else 3
    for r in range(ny):
        for j in range(m):
            if not math.isfinite(Y[r, j]):
                return np.empty(0), np.empty((0, 0)), np.empty((0, 0)), NON_FINITE
    y_pred, dY = _mean_deviations(Y, Wm)                                         # eq. 20
    Sy, status = _weighted_factor(dY, sqrt_wc, Wc[0])                           # eqs. 21, 22
    Pxy = np.empty((nx, ny))                                                     # eq. 23
    wdY = np.empty((ny, m))
    for r in range(ny):
        for j in range(m):
            wdY[r, j] = dY[r, j] * Wc[j]
    for r in range(ny):
        for i in range(nx):
            Pxy[i, r] = _dot(wdY, r, dX, i, 0, m)
    return y_pred, Sy, Pxy, status


@numba.njit((_VEC, _MAT, _MAT, _MAT, _VEC, _VEC), **_JIT)
def update(x_pred, S_pred, Pxy, Sy, y_pred, y):
    """
    Commit the measurement (eqs. 24-27) without forming ``K``, as srukf does.

    Returns ``(x, S, innovation, white, status)``; ``white = Sy^-1 innovation``.
    """
    nx, ny = Pxy.shape
    rhs = np.empty((ny, nx + 1))
    innovation = np.empty(ny)
    for r in range(ny):
        innovation[r] = y[r] - y_pred[r]
        for i in range(nx):
            rhs[r, i] = Pxy[i, r]
        rhs[r, nx] = innovation[r]
    Z, status = _solve_lower(Sy, rhs)
    if status != OK:
        return np.empty(0), np.empty((0, 0)), innovation, innovation, status
    U = np.empty((nx, ny))
    white = np.empty(ny)
    for r in range(ny):
        white[r] = Z[r, nx]
        for i in range(nx):
            U[i, r] = Z[r, i]
    S_new, status = _downdate(S_pred, U)                                         # eqs. 26, 27
    x_new = np.empty(nx)
    for i in range(nx):                                                          # eq. 25
        s = 0.0
        for r in range(ny):
            s += U[i, r] * white[r]
        x_new[i] = x_pred[i] + s
    return x_new, S_new, innovation, white, status


@numba.njit(**_JIT)
def _block_nis(Sy: np.ndarray, e: np.ndarray, start: int, stop: int) -> tuple[float, int]:
    """
    NIS of the rows ``start:stop`` of the innovation ``e`` (srukf's ``MeasurementPrediction.nis``).

    A leading block is whitened by ``Sy``'s leading triangle (``Sy`` is lower triangular);
    any other by the Cholesky factor of its rows' covariance ``Sy_r Sy_r^T``.
    """
    if start == 0:
        z = np.empty(stop)
        total = 0.0
        for i in range(stop):
            d = Sy[i, i]
            if d == 0.0:
                return 0.0, SINGULAR
            s = e[i]
            for k in range(i):
                s -= Sy[i, k] * z[k]
            z[i] = s / d
            total += z[i] * z[i]
        return total, OK
    n = stop - start
    C = np.zeros((n, n))
    for a in range(n):
        for b in range(a + 1):
            s = 0.0
            for k in range(stop):
                s += Sy[start + a, k] * Sy[start + b, k]
            C[a, b] = s
    for j in range(n):                                   # C's lower Cholesky factor, in place
        d = C[j, j]
        for k in range(j):
            d -= C[j, k] * C[j, k]
        if not d > 0.0:
            return 0.0, NOT_POSITIVE
        cjj = math.sqrt(d)
        C[j, j] = cjj
        for i in range(j + 1, n):
            s = C[i, j]
            for k in range(j):
                s -= C[i, k] * C[j, k]
            C[i, j] = s / cjj
    z = np.empty(n)
    total = 0.0
    for i in range(n):
        s = e[start + i]
        for k in range(i):
            s -= C[i, k] * z[k]
        z[i] = s / C[i, i]
        total += z[i] * z[i]
    return total, OK


@numba.njit((_VEC, _MAT, _MAT, float64, _VEC, _VEC, _VEC, _VEC, _VEC, _VEC, _VEC, boolean,
             _VEC, float64, _VEC, _VEC, _MAT, int64, _VEC, int64[::1], _VEC), **_JIT)
def gated_step(x, S, chi, gamma, Wm, Wc, sqrt_wc, prm, accel, gyro, wdot, derive, vp, dt,
               parts, platform_quat, basis, ny, y, ends, gates):
    """
    Step through the innovation gates in one call.

    :func:`predict`, :func:`measure`, each part's NIS and, when no part is beyond its gate,
    :func:`update`.

    ``ends`` are the parts' last rows (exclusive) in the stacked ``y``, ``gates`` their
    chi^2 gates (0: off). Returns ``(prior, X, dX, x_pred, S_pred, noise, y_pred, Sy, Pxy,
    nis, updated, x, S, innovation, white, status)``: with ``updated`` the measurement was
    fused (the last four as :func:`update`'s), without it some part was beyond its gate and
    the caller judges and fuses the others from the prediction.
    """
    empty, none = np.empty((0, 0)), np.empty(0)
    prior, X, dX, x_pred, S_pred, noise, status = predict(
        x, S, chi, gamma, Wm, Wc, sqrt_wc, prm, accel, gyro, wdot, derive, vp, dt)
    nis = np.zeros(ends.shape[0])
    if status != OK:
        return (prior, X, dX, x_pred, S_pred, noise, none, empty, empty, nis, False, none,
                empty, none, none, status)
    y_pred, Sy, Pxy, status = measure(X, prior, noise, dX, parts, platform_quat, basis, ny,
                                      Wm, Wc, sqrt_wc, prm)
    if status != OK:
        return (prior, X, dX, x_pred, S_pred, noise, y_pred, Sy, Pxy, nis, False, none, empty,
                none, none, status)
    e = np.empty(ny)
    for r in range(ny):
        e[r] = y[r] - y_pred[r]
    gated = False
    start = 0
    for p in range(ends.shape[0]):
        value, status = _block_nis(Sy, e, start, ends[p])
        if status != OK:
            return (prior, X, dX, x_pred, S_pred, noise, y_pred, Sy, Pxy, nis, False, none,
                    empty, none, none, status)
        nis[p] = value
        if gates[p] > 0.0 and value > gates[p]:
            gated = True
        start = ends[p]
    if gated:
        return (prior, X, dX, x_pred, S_pred, noise, y_pred, Sy, Pxy, nis, False, none, empty,
                none, none, OK)
    x_new, S_new, innovation, white, status = update(x_pred, S_pred, Pxy, Sy, y_pred, y)
    return (prior, X, dX, x_pred, S_pred, noise, y_pred, Sy, Pxy, nis, True, x_new, S_new,
            innovation, white, status)
