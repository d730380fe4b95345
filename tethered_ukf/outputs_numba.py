"""
The published covariances compiled with numba (imported only by srukf_kernel).

The unscented transform of :mod:`tethered_ukf.outputs` (its module notes): the posterior
sigma points ``x +- sqrt(nx) S`` of the horizon's mean and factor, each turned into the
position of HO (eq. 2, the d lever), the rotation vector of ``q_i q^-1`` (fixed ENU axes)
and the body velocity ``R^T v`` (R of eq. 39), with the bias-corrected body rate beside
them; their weighted covariance (alpha = 1, beta = 2) is the pose and twist covariance.
Written as one loop over the 39 points: numpy's per-call cost on these sizes is most of the
numpy transform's time. A column of ``S`` that moves none of q1..q3, v and q (a bias column
of the lower-triangular factor) gives two points with the mean's position, rotation and
body velocity, copied from it rather than computed again (the same numbers: ``x + 0`` is
``x``), whatever the factor's shape.

Results agree with the numpy path to rounding (``test/test_outputs_kernel.py``), not to
the bit: the sums run in another order. The entry point has explicit argument types and
``cache=True``, and the status codes of :mod:`tethered_ukf.srukf_numba`: 0 is success, any
other value means "let the numpy path do it", which raises its own error (a zero or
non-finite quaternion) or returns its own non-finite covariances.

The output predictor's step (:class:`tethered_ukf.outputs.OutputPredictor`, once per
estimate) is here too: :func:`propagate_mean`, the process model of the SR-UKF's compiled
time update (``srukf_numba._propagate``) on the one noise-free column of the mean, with
its quaternion renormalised, which is ``TetheredHelicopterModel.f_mean`` and the
estimator's renormalisation to rounding (``test/test_outputs_kernel.py``).
"""

from __future__ import annotations

import math

import numba
from numba import boolean, float64, int64
import numpy as np

from .srukf_numba import _JIT, _propagate, NON_FINITE, OK, PRM_SIZE, ZERO_QUATERNION

__all__ = ['follow', 'propagate_mean', 'published_covariances']

_VEC = float64[::1]
_MAT = float64[:, :]
#: State rows the transform reads: q1..q3 (0-2), v (3-5), q (6-9); the gyro bias (13-15).
_MOVING = 10
_BG = 13
#: Rows of a transformed point: position (0-2), rotation (3-5), body velocity (6-8) and
#: minus the gyro bias (9-11: the body rate but for the sample's constant rate).
_NZ = 12


@numba.njit(**_JIT)
def _transform(p: np.ndarray, d: float, cw: float, cx: float, cy: float, cz: float,
               Z: np.ndarray, j: int) -> bool:
    """
    Write rows 0-8 of point ``p`` (its state rows 0-9) into column ``j`` of ``Z``.

    ``(cw, cx, cy, cz)`` is the conjugate of the mean's quaternion. Return False for a
    zero or non-finite quaternion.
    """
    qw, qx, qy, qz = p[6], p[7], p[8], p[9]
    n2 = ((qw * qw + qx * qx) + qy * qy) + qz * qz
    if not (n2 > 0.0 and n2 < math.inf):
        return False
    n = math.sqrt(n2)
    qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
    # eq. 39
    r00 = 1.0 + 2.0 * (-qy * qy - qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 + 2.0 * (-qx * qx - qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 + 2.0 * (-qx * qx - qy * qy)
    # eq. 2 with the d lever: R (q3 [s2, -s1 c2, c1 c2] + d e3)
    s1, c1 = math.sin(p[0]), math.cos(p[0])
    s2, c2 = math.sin(p[1]), math.cos(p[1])
    a0 = s2 * p[2]
    a1 = (-s1 * c2) * p[2]
    a2 = (c1 * c2) * p[2] + d
    Z[0, j] = r00 * a0 + r01 * a1 + r02 * a2
    Z[1, j] = r10 * a0 + r11 * a1 + r12 * a2
    Z[2, j] = r20 * a0 + r21 * a1 + r22 * a2
    v0, v1, v2 = p[3], p[4], p[5]
    Z[6, j] = r00 * v0 + r10 * v1 + r20 * v2
    Z[7, j] = r01 * v0 + r11 * v1 + r21 * v2
    Z[8, j] = r02 * v0 + r12 * v1 + r22 * v2
    # the rotation vector of q_i q^-1, q and -q alike: the Hamilton product q_i ⊗ conj(q)
    w = qw * cw - qx * cx - qy * cy - qz * cz
    ex = qw * cx + qx * cw + qy * cz - qz * cy
    ey = qw * cy - qx * cz + qy * cw + qz * cx
    ez = qw * cz + qx * cy - qy * cx + qz * cw
    if w < 0.0:
        w, ex, ey, ez = -w, -ex, -ey, -ez
    s = math.sqrt((ex * ex + ey * ey) + ez * ez)
    if s > 0.0:
        k = 2.0 * math.atan2(s, w) / s
    else:
        # angle / s -> 2 / w as s -> 0
        k = 2.0 / (w if w > 0.0 else 1.0)
    Z[3, j] = k * ex
    Z[4, j] = k * ey
    Z[5, j] = k * ez
    return True


@numba.njit(**_JIT)
def _block(dZ: np.ndarray, Wc: np.ndarray, start: int, out: np.ndarray) -> None:
    """Write ``sum_j Wc_j dZ_j dZ_j^T`` of rows ``start .. start + 5`` into ``out`` (6, 6)."""
    m = dZ.shape[1]
    for a in range(6):
        for b in range(a + 1):
            acc = 0.0
            for j in range(m):
                acc += (dZ[start + a, j] * Wc[j]) * dZ[start + b, j]
            out[a, b] = acc
            out[b, a] = acc


@numba.njit((_VEC, _MAT, float64, float64, float64, _VEC, _VEC), **_JIT)
def published_covariances(x, S, com_above_joint_m, gyro_noise_rms_rad_s, gamma, Wm, Wc):
    """
    Return ``(pose (6, 6), twist (6, 6), status)``: the transform of the module notes.

    ``x`` (19,) and ``S`` (19, 19) are the horizon's mean and covariance factor, ``gamma``
    sqrt(nx) and ``Wm``, ``Wc`` the transform's 2 nx + 1 weights (tethered_ukf.outputs);
    the gyroscope's noise (rad/s rms) is added to the angular-rate variance.
    """
    nx = x.shape[0]
    m = 2 * nx + 1
    pose = np.zeros((6, 6))
    twist = np.zeros((6, 6))
    Z = np.empty((_NZ, m))
    p = np.empty(_MOVING)
    for r in range(_MOVING):
        p[r] = x[r]
    cw, cx, cy, cz = x[6], -x[7], -x[8], -x[9]
    if not _transform(p, com_above_joint_m, cw, cx, cy, cz, Z, 0):
        return pose, twist, int64(ZERO_QUATERNION)
    for r in range(3):
        Z[9 + r, 0] = -x[_BG + r]
    for c in range(nx):
        moving = False
        for r in range(_MOVING):
            if S[r, c] != 0.0:
                moving = True
                break
        for half in range(2):
            j = 1 + c + half * nx
            sign = 1.0 - 2.0 * half
            if moving:
                for r in range(_MOVING):
                    p[r] = x[r] + sign * (gamma * S[r, c])
                if not _transform(p, com_above_joint_m, cw, cx, cy, cz, Z, j):
                    return pose, twist, int64(ZERO_QUATERNION)
            else:
                for r in range(9):
                    Z[r, j] = Z[r, 0]
            for r in range(3):
                Z[9 + r, j] = -x[_BG + r] - sign * (gamma * S[_BG + r, c])
    # deviations from the weighted mean; the rotation is measured from the mean's attitude
    for r in range(_NZ):
        mean = 0.0
        if r < 3 or r >= 6:
            for j in range(m):
                mean += Z[r, j] * Wm[j]
        for j in range(m):
            Z[r, j] -= mean
    _block(Z, Wc, 0, pose)
    _block(Z, Wc, 6, twist)
    variance = gyro_noise_rms_rad_s ** 2
    for a in range(3, 6):
        twist[a, a] += variance
    for a in range(6):
        for b in range(6):
            if not (math.isfinite(pose[a, b]) and math.isfinite(twist[a, b])):
                return pose, twist, int64(NON_FINITE)
    return pose, twist, int64(OK)


#: Rows of a sigma point of the compiled time update: the state and the process noise.
_CHI_ROWS = 34
#: propagate_mean's status for inputs of other sizes (the loops index 19 states, 3 axes).
WRONG_SHAPE = 5


@numba.njit(**_JIT)
def _mean_step(x, prm, accel, gyro, gyro_prev, vp, dt, out):
    """Write propagate_mean's step of ``x`` into ``out``; return its status."""
    nx = x.shape[0]
    if nx != 19 or out.shape[0] != 19 or prm.shape[0] != PRM_SIZE or accel.shape[0] != 3 \
            or gyro.shape[0] != 3 or gyro_prev.shape[0] != 3 or vp.shape[0] != 3:
        return WRONG_SHAPE
    chi = np.zeros((_CHI_ROWS, 1))
    for r in range(nx):
        chi[r, 0] = x[r]
    X = np.empty((nx, 1))
    centre = np.empty(1, dtype=np.bool_)
    wdot = (gyro - gyro_prev) / dt
    status = _propagate(chi, X, centre, prm, accel, gyro, wdot, vp, dt)
    if status != OK:
        return status
    for r in range(nx):
        out[r] = X[r, 0]
    qw, qx, qy, qz = out[6], out[7], out[8], out[9]
    n = math.sqrt((qw * qw + qy * qy) + (qx * qx + qz * qz))
    if not (math.isfinite(n) and n > 0.0):
        return ZERO_QUATERNION
    for r in range(6, 10):
        out[r] /= n
    return OK


@numba.njit((_VEC, _VEC, _VEC, _VEC, _VEC, _VEC, float64), **_JIT)
def propagate_mean(x, prm, accel, gyro, gyro_prev, vp, dt):
    """
    Return ``(x_next (19,), status)``: one noise-free process step of ``x`` (eqs. 33-46).

    ``prm`` are srukf_numba's model parameters, ``accel`` and ``gyro`` the IMU sample's,
    ``gyro_prev`` the previous sample's rate (the angular acceleration is their difference
    over ``dt``, ProcessInput's rule), ``vp`` the platform velocity. The quaternion of the
    result is scaled to unit norm, its sum in the order of the estimator's
    ``_normalise_attitude``.
    """
    out = np.empty(x.shape[0])
    return out, int64(_mean_step(x, prm, accel, gyro, gyro_prev, vp, dt, out))


@numba.njit(inline='always')
def _product(pw, px, py, pz, qw, qx, qy, qz):
    """Return the Hamilton product ``p ⊗ q`` (outputs._product)."""
    return (pw * qw - px * qx - py * qy - pz * qz, pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx, pw * qz + px * qy - py * qx + pz * qw)


@numba.njit(**_JIT)
def _read(stored, j, shift, tw, tx, ty, tz, x):
    """Write column ``j`` of the chain into ``x`` (OutputPredictor._state); False: no unit."""
    for r in range(19):
        x[r] = stored[j, r] + shift[r]
    w, a, b, c = _product(tw, tx, ty, tz, x[6], x[7], x[8], x[9])
    n = math.sqrt(((w * w + a * a) + b * b) + c * c)
    if not (math.isfinite(n) and n > 0.0):
        return False
    x[6], x[7], x[8], x[9] = w / n, a / n, b / n, c / n
    return True


@numba.njit(**_JIT)
def _write(stored, j, shift, tw, tx, ty, tz, x):
    """Store ``x`` as column ``j`` in the corrections' frame (OutputPredictor._store)."""
    for r in range(19):
        stored[j, r] = x[r] - shift[r]
    stored[j, 6], stored[j, 7], stored[j, 8], stored[j, 9] = _product(
        tw, -tx, -ty, -tz, x[6], x[7], x[8], x[9])


_ROWS_C = float64[:, ::1]


@numba.njit((_ROWS_C, int64, int64, _VEC, _VEC, _VEC, boolean, _ROWS_C, _ROWS_C, _ROWS_C,
             _VEC, _VEC, _VEC), **_JIT)
def follow(stored, n, old, shift, turn, x_horizon, rebuild, accel, gyro, gyro_prev, dt, vp,
           prm):
    """
    Return ``(stored, n, shift, turn, x_out, status)``: OutputPredictor.follow's arithmetic.

    ``stored`` holds the chain's ``n`` columns as rows (the corrections' frame), ``shift``
    and ``turn`` are E and G (tethered_ukf.outputs.OutputPredictor). The oldest ``old`` are
    dropped; with ``rebuild`` the chain restarts from ``x_horizon``, else the correction
    that takes its first column to ``x_horizon`` is applied; then one step of the mean is
    appended per row of ``accel``, ``gyro``, ``gyro_prev`` and ``dt`` (the new IMU
    samples, ``vp`` the platform velocity). The inputs are not written: new arrays are
    returned, so a failed status (then the numpy path runs) leaves the chain as it was.
    """
    k = accel.shape[0]
    if stored.shape[1] != 19 or shift.shape[0] != 19 or turn.shape[0] != 4 \
            or x_horizon.shape[0] != 19 or gyro.shape[0] != k or gyro_prev.shape[0] != k \
            or dt.shape[0] != k or not 0 <= old <= n <= stored.shape[0] \
            or not (rebuild or old < n):
        return stored, n, shift, turn, x_horizon, int64(WRONG_SHAPE)
    m = 0 if rebuild else n - old
    rows = max(stored.shape[0], m + k + 1)
    chain = np.empty((rows, 19))
    E = shift.copy()
    tw, tx, ty, tz = turn[0], turn[1], turn[2], turn[3]
    x = np.empty(19)
    if rebuild:
        for r in range(19):
            E[r] = 0.0
        tw, tx, ty, tz = 1.0, 0.0, 0.0, 0.0
        _write(chain, 0, E, tw, tx, ty, tz, x_horizon)
        m = 1
    else:
        for j in range(m):
            for r in range(19):
                chain[j, r] = stored[old + j, r]
        if not _read(chain, 0, E, tw, tx, ty, tz, x):
            return chain, m, E, turn, x, int64(ZERO_QUATERNION)
        for r in range(19):
            if r < 6 or r >= 10:
                E[r] += x_horizon[r] - x[r]
        w, a, b, c = _product(x_horizon[6], x_horizon[7], x_horizon[8], x_horizon[9],
                              x[6], -x[7], -x[8], -x[9])
        w, a, b, c = _product(w, a, b, c, tw, tx, ty, tz)
        nrm = math.sqrt(((w * w + a * a) + b * b) + c * c)
        if not (math.isfinite(nrm) and nrm > 0.0):
            return chain, m, E, turn, x, int64(ZERO_QUATERNION)
        tw, tx, ty, tz = w / nrm, a / nrm, b / nrm, c / nrm
    if not _read(chain, m - 1, E, tw, tx, ty, tz, x):      # m >= 1: the horizon's
        return chain, m, E, turn, x, int64(ZERO_QUATERNION)
    out = np.empty(19)
    for i in range(k):
        status = _mean_step(x, prm, accel[i], gyro[i], gyro_prev[i], vp, dt[i], out)
        if status != OK:
            return chain, m, E, turn, x, int64(status)
        _write(chain, m, E, tw, tx, ty, tz, out)
        m += 1
        for r in range(19):
            x[r] = out[r]
    G = np.empty(4)
    G[0], G[1], G[2], G[3] = tw, tx, ty, tz
    return chain, m, E, G, x, int64(OK)
