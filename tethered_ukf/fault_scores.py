"""
Scoring a faulted run against the truth and against the clean run of the same flight.

The per-instant quantities are those of Table II, ``q1, q2`` (rad), ``q3`` (m), roll,
pitch, yaw (rad, eqs. 54-56), each with the filter's own standard deviation: the tether
ones are the estimate's ``tether_std``; the Euler angles' come from the quaternion block
of the filter's covariance, mapped through the Jacobian of the Euler angles of the
normalised quaternion (a radial perturbation of ``q`` changes no angle, so it takes the
filter's tangent-plane uncertainty only).

:func:`recovery_time_s` and :func:`ok_beyond_sigma_s` work on plain arrays, so they are
tested on series with hand-computed answers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np

from . import model
from . import quaternion as quat
from .evaluation import pair_by_stamp, TruthSeries

__all__ = ['ERROR_KEYS', 'ErrorSeries', 'align', 'error_series', 'euler_sigma',
           'max_abs_error', 'ok_beyond_sigma_s', 'recovery_time_s']

#: The variables, in the columns of :attr:`ErrorSeries.error` (rad, rad, m, rad x 3).
ERROR_KEYS = ('q1', 'q2', 'q3', 'roll', 'pitch', 'yaw')
_JACOBIAN_STEP = 1e-7


@dataclass
class ErrorSeries:
    """
    A run's estimates against the truth, one row per estimate paired with a truth sample.

    Attributes
    ----------
    stamp_s
        (N,) real time of each estimate, s (after :meth:`Fault.true_stamps`).
    error, sigma
        (N, 6) estimate minus truth and the filter's standard deviation, in the order of
        :data:`ERROR_KEYS` (rad, rad, m, rad, rad, rad).
    health
        (N,) ``ok``, ``warn`` or ``error``.
    reasons
        The health reasons of each estimate.
    initialising
        (N,) whether the estimate is in the filter's initialisation period.

    """

    stamp_s: np.ndarray
    error: np.ndarray
    sigma: np.ndarray
    health: np.ndarray
    reasons: list[tuple[str, ...]]
    initialising: np.ndarray


def _wrap(angle_rad: np.ndarray) -> np.ndarray:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def euler_sigma(q: np.ndarray, cov_q: np.ndarray) -> np.ndarray:
    """
    Return the standard deviations of roll, pitch, yaw from a quaternion's covariance.

    Parameters
    ----------
    q
        (N, 4) quaternions, scalar first.
    cov_q
        (N, 4, 4) their covariance.

    Returns
    -------
    numpy.ndarray
        (N, 3) rad: ``sqrt(diag(J P J^T))`` with ``J`` the central-difference Jacobian of
        the Euler angles of ``q / |q|``.

    """
    q = np.asarray(q, dtype=float)
    n = q.shape[0]
    J = np.empty((n, 3, 4))
    for k in range(4):
        dq = np.zeros(4)
        dq[k] = _JACOBIAN_STEP
        plus = quat.euler_from_quaternion(quat.normalise((q + dq).T))
        minus = quat.euler_from_quaternion(quat.normalise((q - dq).T))
        J[:, :, k] = (_wrap(plus - minus) / (2.0 * _JACOBIAN_STEP)).T
    P = J @ np.asarray(cov_q, dtype=float) @ J.transpose(0, 2, 1)
    return np.sqrt(np.clip(np.diagonal(P, axis1=1, axis2=2), 0.0, None))


def error_series(estimates: Sequence, truth: TruthSeries,
                 stamps_s: np.ndarray | None = None) -> ErrorSeries:
    """
    Pair a run's estimates with the truth and take errors and sigmas.

    Parameters
    ----------
    estimates
        :class:`tethered_ukf.outputs.Estimate` objects, in output order.
    truth
        The simulator's truth.
    stamps_s
        The real time of each estimate (default: its stamp).

    Returns
    -------
    ErrorSeries
        Only the estimates that share a stamp with the truth.

    """
    if stamps_s is None:
        stamps_s = np.array([e.stamp_s for e in estimates], dtype=float)
    i, j = pair_by_stamp(np.asarray(stamps_s, dtype=float), truth.stamp_s)
    est = [estimates[k] for k in i]
    if not est:
        empty = np.empty((0, 6))
        return ErrorSeries(np.empty(0), empty, empty.copy(), np.empty(0, dtype=object), [],
                           np.empty(0, dtype=bool))
    tether = np.array([e.tether for e in est])
    tether_std = np.array([e.tether_std for e in est])
    euler = np.array([e.euler_rad for e in est])
    q = np.array([e.state[model.Q] for e in est])
    cov_q = np.array([e.covariance[model.Q, model.Q] for e in est])
    truth_euler = quat.euler_from_quaternion(truth.quaternion[j].T).T
    error = np.hstack((tether - truth.tether[j], _wrap(euler - truth_euler)))
    sigma = np.hstack((tether_std, euler_sigma(q, cov_q)))
    # The health fields are being added to Estimate; until then every estimate is 'ok'.
    health = np.array([getattr(e, 'health', 'ok') for e in est], dtype=object)
    reasons = [tuple(getattr(e, 'health_reasons', ())) for e in est]
    return ErrorSeries(stamp_s=np.asarray(stamps_s, dtype=float)[i], error=error,
                       sigma=sigma, health=health, reasons=reasons,
                       initialising=np.array([bool(e.initialising) for e in est]))


def align(reference_s: np.ndarray, stamps_s: np.ndarray, values: np.ndarray) -> np.ndarray:
    """
    Return ``values`` (rows at ``stamps_s``) at the instants ``reference_s``, NaN where absent.

    Parameters
    ----------
    reference_s
        (M,) instants, s.
    stamps_s
        (N,) instants of the rows of ``values``, s.
    values
        (N, k) values.

    Returns
    -------
    numpy.ndarray
        (M, k).

    """
    out = np.full((len(reference_s),) + np.shape(values)[1:], np.nan)
    if len(reference_s) and len(stamps_s):
        i, j = pair_by_stamp(np.asarray(reference_s, dtype=float),
                             np.asarray(stamps_s, dtype=float))
        out[i] = np.asarray(values)[j]
    return out


def recovery_time_s(stamp_s: np.ndarray, error: np.ndarray, clean_error: np.ndarray,
                    end_s: float, factor: float = 2.0, sustain_s: float = 1.0) -> float | None:
    """
    Time after ``end_s`` until the error is back within ``factor`` x the clean run's.

    Recovered at the first instant ``t >= end_s`` such that over ``[t, t + sustain_s)``
    the RMS of every column of ``error`` is at most ``factor`` times the RMS of the same
    column of ``clean_error`` over the same instants. The RMS, not each instant: the
    clean error crosses zero, and no bound on a multiple of a zero-crossing value can be
    met for long by a run that differs from it at all. A window must be whole (it ends
    no later than the last instant plus one sample period) and a NaN in it (no estimate
    at that instant) fails it.

    Parameters
    ----------
    stamp_s
        (N,) instants, s, increasing, at a regular period.
    error, clean_error
        (N,) or (N, k) the faulted run's errors and the clean run's at those instants.
    end_s
        The fault's end, s.
    factor, sustain_s
        The bound and the window, s.

    Returns
    -------
    float or None
        ``t - end_s`` (s), or None when no window after ``end_s`` qualifies.

    """
    t = np.asarray(stamp_s, dtype=float)
    e = np.asarray(error, dtype=float).reshape(len(t), -1)
    c = np.asarray(clean_error, dtype=float).reshape(len(t), -1)
    if len(t) < 2:
        return None
    period = float(np.median(np.diff(t)))
    bad = np.isnan(e).any(axis=1) | np.isnan(c).any(axis=1)
    zero = np.zeros((1, e.shape[1]))
    se = np.vstack((zero, np.cumsum(np.where(np.isnan(e), 0.0, e) ** 2, axis=0)))
    sc = np.vstack((zero, np.cumsum(np.where(np.isnan(c), 0.0, c) ** 2, axis=0)))
    nbad = np.concatenate(([0], np.cumsum(bad)))
    # A tolerance of a tenth of a period keeps a float stamp grid from dropping a sample.
    stops = np.searchsorted(t, t + sustain_s - 0.1 * period)
    for i in np.flatnonzero(t >= end_s - 1e-9):
        k = stops[i]
        if t[i] + sustain_s > t[-1] + period + 0.1 * period:
            return None
        if nbad[k] - nbad[i]:
            continue
        # Sums of squares compare as the RMS do: the window's length cancels.
        if np.all(se[k] - se[i] <= factor ** 2 * (sc[k] - sc[i]) + 1e-30):
            # To the microsecond: float stamps put a whole-sample answer 1e-13 off.
            return round(float(t[i] - end_s), 6)
    return None


def ok_beyond_sigma_s(stamp_s: np.ndarray, error: np.ndarray, sigma: np.ndarray,
                      health: Sequence[str], initialising: np.ndarray,
                      n_sigma: float = 3.0, since_s: float = -math.inf) -> float:
    """
    Time with the status ``ok`` while some variable's error is beyond ``n_sigma`` sigma.

    Each estimate counts one sample period (the median spacing of ``stamp_s``):
    instants without an estimate publish nothing, so they count nothing. Estimates of
    the initialisation period, and those before ``since_s``, are left out.

    Parameters
    ----------
    stamp_s
        (N,) instants, s.
    error, sigma
        (N, k) errors and standard deviations.
    health
        (N,) ``ok``, ``warn`` or ``error``.
    initialising
        (N,) bool.
    n_sigma
        The bound, in sigmas.
    since_s
        Count from this instant on, s.

    Returns
    -------
    float
        Seconds.

    """
    t = np.asarray(stamp_s, dtype=float)
    if len(t) < 2:
        return 0.0
    period = float(np.median(np.diff(np.sort(t))))
    e = np.asarray(error, dtype=float).reshape(len(t), -1)
    s = np.asarray(sigma, dtype=float).reshape(len(t), -1)
    beyond = (np.abs(e) > n_sigma * s).any(axis=1)
    ok = np.array([h == 'ok' for h in health], dtype=bool)
    flagged = beyond & ok & ~np.asarray(initialising, dtype=bool) & (t >= since_s)
    return float(np.count_nonzero(flagged) * period)


def max_abs_error(stamp_s: np.ndarray, error: np.ndarray, start_s: float,
                  end_s: float) -> np.ndarray | None:
    """Return the (k,) largest ``|error|`` per column over ``[start_s, end_s]``, or None."""
    t = np.asarray(stamp_s, dtype=float)
    rows = (t >= start_s - 1e-9) & (t <= end_s + 1e-9)
    if not rows.any():
        return None
    return np.max(np.abs(np.asarray(error, dtype=float).reshape(len(t), -1)[rows]), axis=0)
