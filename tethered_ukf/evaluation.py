"""
Judging estimates against the simulator's truth: RMS errors (paper Table II), NEES, NIS.

Estimates and truth pair by stamp: the simulator samples truth at the same instants as
the 100 Hz sensors, and every estimate carries the stamp of the IMU sample it was
propagated to.

Consistency. The NEES of one estimate is ``e^T P_e^-1 e`` over the 18-dimensional error
``e = [q1, q2, q3, rotation (3), v_ENU (3), ba, bg, bm]``; the rotation error is the
rotation vector of ``q_true q_est^-1`` (fixed ENU axes) and its covariance is the exact
linear map of the quaternion block, ``dtheta = 2 R(q) Xi(q)^T dq``, with
``q (x) [0, v] = Xi(q) v``. For M independent runs the run-averaged NEES at each instant
is chi-square with ``18 M`` degrees of freedom divided by M; its 95 % two-sided interval
is the band that the average NEES of a consistent filter lies in.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
import math
import re

import numpy as np
# chi² quantiles from scipy.special: scipy.stats costs a replay 0.8 s of imports
from scipy.special import chdtri

from . import model
from . import quaternion as quat
from .estimator import Estimate, MEASUREMENT_ROWS
from .integrity import LEVELS

__all__ = ['EstimateSeries', 'NEES_DIM', 'PAPER_TABLE_II', 'PAPER_TABLE_III', 'RMS_KEYS',
           'SENSORS', 'SeriesRecorder', 'TruthSeries', 'nees', 'nees_band', 'nis_by_sensor',
           'pair_by_stamp', 'rms_errors', 'series_from_outputs']

#: The paper's Table II (experiment 1), RMS errors.
PAPER_TABLE_II: dict[str, dict[str, float]] = {
    'known': {'q1_deg': 0.0657, 'q2_deg': 0.0809, 'q3_m': 0.0501,
              'roll_deg': 0.1246, 'pitch_deg': 0.2361, 'yaw_deg': 0.7654},
    'unknown': {'q1_deg': 0.8519, 'q2_deg': 0.7468, 'q3_m': 0.4466,
                'roll_deg': 0.7094, 'pitch_deg': 1.7708, 'yaw_deg': 4.2032},
}
#: The paper's Table III (experiment 2: the tether kept vertical on the estimate's
#: feedback, platform motion unknown), RMS errors.
PAPER_TABLE_III: dict[str, dict[str, float]] = {
    'unknown': {'q1_deg': 0.6570, 'q2_deg': 0.6296, 'q3_m': 0.3392,
                'roll_deg': 0.8535, 'pitch_deg': 0.9829, 'yaw_deg': 7.6253},
}
RMS_KEYS = ('q1_deg', 'q2_deg', 'q3_m', 'roll_deg', 'pitch_deg', 'yaw_deg')
NEES_DIM = 18
#: The fused sensors, in the column order of :attr:`EstimateSeries.nis` and ``fused``.
SENSORS = tuple(MEASUREMENT_ROWS)


@dataclass
class TruthSeries:
    """Truth at the sensor instants: arrays with one row per stamp."""

    stamp_s: np.ndarray            # (N,)
    tether: np.ndarray             # (N, 3) q1, q2 rad, q3 m
    quaternion: np.ndarray         # (N, 4) body to ENU, scalar first
    velocity_enu_m_s: np.ndarray   # (N, 3) inertial velocity of HO
    biases: np.ndarray             # (N, 9) accelerometer m/s^2, gyro rad/s, magnetometer T


@dataclass
class EstimateSeries:
    """
    The estimates of a run as arrays, one row per estimate.

    A replay builds it one estimate at a time (:class:`SeriesRecorder`) and keeps no
    covariance matrices, only their diagonals: it takes each estimate's NEES against the
    run's truth as the estimate is made. :meth:`from_estimates` keeps the full covariances.

    Attributes
    ----------
    stamp_s
        (N,) stamps, s.
    state
        (N, 19) states ``[q1, q2, q3, v, q, ba, bg, bm]``.
    variance
        (N, 19) the diagonals of the covariances (NaN where unknown), or None when they
        were not kept (a replay's ``keep_sigmas=False``: only the figures read them).
    euler_rad
        (N, 3) roll, pitch, yaw (eqs. 54-56).
    step_time_s
        (N,) wall time of each tick, s (NaN where unknown).
    fused
        (N, 3) bool: column k is whether ``SENSORS[k]`` was fused in this tick.
    nis
        (N, 3) NIS per sensor of :data:`SENSORS`, NaN where that sensor was not fused.
    covariance
        (N, 19, 19) covariances, or None (a replay's series keeps none).
    nees_values
        (N,) NEES (18 dof) of each estimate against ``nees_truth``, NaN where the truth has
        no sample at its stamp; None when not taken.
    nees_truth
        The truth the NEES was taken against (the replay's), or None.
    health
        (N,) int8 index into :data:`tethered_ukf.integrity.LEVELS` (0 ok, 1 warn,
        2 error), or None where unknown.
    health_reasons
        How many estimates gave each reason (numbers in it replaced by ``#``).
    euler_std_rad
        (N, 3) standard deviations of roll, pitch, yaw from each full quaternion
        covariance (:func:`tethered_ukf.fault_scores.euler_sigma`), or None where unknown
        or not kept.

    """

    stamp_s: np.ndarray
    state: np.ndarray
    variance: np.ndarray | None
    euler_rad: np.ndarray
    step_time_s: np.ndarray
    fused: np.ndarray
    nis: np.ndarray
    covariance: np.ndarray | None = field(default=None, repr=False)
    nees_values: np.ndarray | None = field(default=None, repr=False)
    nees_truth: TruthSeries | None = field(default=None, repr=False, compare=False)
    health: np.ndarray | None = field(default=None, repr=False)
    health_reasons: Mapping[str, int] = field(default_factory=dict, repr=False)
    euler_std_rad: np.ndarray | None = field(default=None, repr=False)

    def __len__(self) -> int:
        """Return the number of estimates."""
        return len(self.stamp_s)

    @classmethod
    def from_estimates(cls, estimates: Sequence[Estimate]) -> EstimateSeries:
        """Stack a run's estimates, full covariances included."""
        if not estimates:
            raise ValueError('no estimates')
        covariance = np.array([e.covariance for e in estimates])
        nis = np.array([[e.nis.get(s, np.nan) for s in SENSORS] for e in estimates],
                       dtype=float).reshape(-1, len(SENSORS))
        fused = np.array([[s in e.sensors for s in SENSORS] for e in estimates],
                         dtype=bool).reshape(-1, len(SENSORS))
        return cls(stamp_s=np.array([e.stamp_s for e in estimates]),
                   state=np.array([e.state for e in estimates]),
                   variance=np.diagonal(covariance, axis1=1, axis2=2).copy(),
                   euler_rad=np.array([e.euler_rad for e in estimates]),
                   step_time_s=np.array([e.step_time_s for e in estimates]),
                   fused=fused, nis=nis, covariance=covariance,
                   health=np.array([LEVELS.index(e.health) for e in estimates], dtype=np.int8),
                   health_reasons=health_reason_counts(estimates),
                   euler_std_rad=_euler_std(np.array([e.state[model.Q] for e in estimates]),
                                            covariance[:, model.Q, model.Q]))

    def select(self, rows: np.ndarray) -> EstimateSeries:
        """Return the estimates at ``rows`` (an index or boolean array)."""
        def pick(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[rows]

        return EstimateSeries(self.stamp_s[rows], self.state[rows], pick(self.variance),
                              self.euler_rad[rows], self.step_time_s[rows], self.fused[rows],
                              self.nis[rows], pick(self.covariance), pick(self.nees_values),
                              self.nees_truth, pick(self.health), self.health_reasons,
                              pick(self.euler_std_rad))

    def fused_rows(self, sensor: str) -> np.ndarray:
        """Return the (N,) bool mask of the estimates whose tick fused ``sensor``."""
        return self.fused[:, SENSORS.index(sensor)]


def _euler_std(q: np.ndarray, cov_q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw standard deviations (N, 3), rad, of quaternions and covariances."""
    from .fault_scores import euler_sigma    # it imports this module
    return euler_sigma(q, cov_q)


def _reason_key(reason: str) -> str:
    """Return a health reason without its numbers, so that one cause counts once."""
    return re.sub(r'\d+(\.\d+)?', '#', reason)


def health_reason_counts(estimates: Sequence[Estimate]) -> dict[str, int]:
    """Count the estimates that gave each health reason (numbers replaced by ``#``)."""
    return dict(Counter(_reason_key(r) for e in estimates for r in e.health_reasons))


class SeriesRecorder:
    """
    Build an :class:`EstimateSeries` one estimate at a time, without keeping covariances.

    Each estimate leaves one row of small arrays (404 bytes: state, covariance diagonal,
    Euler angles and their sigmas, step time, NIS, NEES, health; 228 bytes without the
    sigmas), in buffers sized up front; its NEES against the truth is taken from its full
    covariance in blocks of ``block`` estimates, and the covariances are then dropped.
    Memory therefore grows by those rows alone, not by the 19x19 covariances or the
    (N, 18, 19) intermediates of a whole-run NEES.

    Parameters
    ----------
    truth
        The run's truth, or None (no NEES).
    capacity
        Rows to reserve: an upper bound of the estimates (one per IMU sample); the
        buffers grow if it is exceeded. Pages never written take no memory.
    block
        Estimates per NEES evaluation.
    sigmas
        Keep the covariance diagonals and the Euler-angle sigmas (``variance``,
        ``euler_std_rad``: 176 bytes an estimate, 60 MB an hour at 100 Hz). No score reads
        them, only the figures: without them they are None.

    """

    def __init__(self, truth: TruthSeries | None = None, capacity: int = 1024,
                 block: int = 256, sigmas: bool = True) -> None:
        self.truth = truth
        self._sigmas = bool(sigmas)
        self._index = _StampIndex(truth.stamp_s) if truth is not None else None
        self._block = max(int(block), 1)
        self._n = 0
        self._columns = self._empty(max(int(capacity), 1), self._sigmas)
        self._pending_rows: list[int] = []
        self._pending_covariance = np.empty((self._block, model.NX, model.NX))
        # The quaternion covariances waiting for their Euler-angle sigmas (any truth or none).
        self._euler_rows: list[int] = []
        self._euler_cov = np.empty((self._block, 4, 4))
        self._reasons: Counter[str] = Counter()

    @staticmethod
    def _empty(rows: int, sigmas: bool) -> dict[str, np.ndarray]:
        k = len(SENSORS)
        columns = {'stamp_s': np.empty(rows), 'state': np.empty((rows, model.NX)),
                   'euler_rad': np.empty((rows, 3)), 'step_time_s': np.empty(rows),
                   'fused': np.empty((rows, k), dtype=bool), 'nis': np.empty((rows, k)),
                   'nees_values': np.empty(rows), 'health': np.empty(rows, dtype=np.int8)}
        if sigmas:
            columns.update(variance=np.empty((rows, model.NX)),
                           euler_std_rad=np.empty((rows, 3)))
        return columns

    def __len__(self) -> int:
        """Return the number of estimates recorded."""
        return self._n

    def add(self, estimate: Estimate) -> None:
        """Record one estimate (its NEES is taken at the latest when its block is full)."""
        n = self._n
        c = self._columns
        if n == len(c['stamp_s']):
            grown = self._empty(2 * n, self._sigmas)
            for name, a in c.items():
                grown[name][:n] = a
            c = self._columns = grown
        c['stamp_s'][n] = estimate.stamp_s
        c['state'][n] = estimate.state
        c['euler_rad'][n] = estimate.euler_rad
        c['step_time_s'][n] = estimate.step_time_s
        c['fused'][n] = [s in estimate.sensors for s in SENSORS]
        c['nis'][n] = [estimate.nis.get(s, np.nan) for s in SENSORS]
        c['nees_values'][n] = np.nan
        c['health'][n] = LEVELS.index(estimate.health)
        for reason in estimate.health_reasons:
            self._reasons[_reason_key(reason)] += 1
        self._n = n + 1
        if self._sigmas:
            c['variance'][n] = np.diagonal(estimate.covariance)
            self._euler_cov[len(self._euler_rows)] = estimate.covariance[model.Q, model.Q]
            self._euler_rows.append(n)
            if len(self._euler_rows) == self._block:
                self._flush_euler()
        if self._index is not None:
            self._pending_covariance[len(self._pending_rows)] = estimate.covariance
            self._pending_rows.append(n)
            if len(self._pending_rows) == self._block:
                self._flush()

    def _flush(self) -> None:
        """Take the NEES of the pending estimates that have a truth sample at their stamp."""
        rows = np.array(self._pending_rows, dtype=int)
        self._pending_rows = []
        if not len(rows) or self._index is None or self.truth is None:
            return
        c = self._columns
        i, j = self._index.pair(c['stamp_s'][rows])
        if len(i):
            c['nees_values'][rows[i]] = _nees_rows(
                c['state'][rows[i]], self._pending_covariance[i], self.truth, j)

    def _flush_euler(self) -> None:
        """Take the Euler-angle sigmas of the pending estimates."""
        rows = np.array(self._euler_rows, dtype=int)
        self._euler_rows = []
        if len(rows):
            c = self._columns
            c['euler_std_rad'][rows] = _euler_std(c['state'][rows][:, model.Q],
                                                  self._euler_cov[:len(rows)])

    def series(self) -> EstimateSeries | None:
        """Return the series recorded so far, or None if there is no estimate."""
        self._flush()
        self._flush_euler()
        if not self._n:
            return None
        c = {name: a[:self._n] for name, a in self._columns.items()}
        nees_values = c.pop('nees_values') if self.truth is not None else None
        c.pop('nees_values', None)
        return EstimateSeries(**{'variance': None, **c}, nees_values=nees_values,
                              nees_truth=self.truth, health_reasons=dict(self._reasons))


def series_from_outputs(stamp_s: np.ndarray, tether: np.ndarray, quaternion: np.ndarray,
                        velocity_enu_m_s: np.ndarray | None = None) -> EstimateSeries:
    """
    Build the estimates of a recorded run from what its messages carry.

    A live run's estimates come back as messages (``tethered_ukf/tether`` and
    ``tethered_ukf/odom``), not :class:`~tethered_ukf.estimator.Estimate` objects; this
    fills what :func:`rms_errors` and the figures read. The rest (biases, variances, step
    times, NIS) is NaN and there are no covariances, so NEES and timing cannot be taken
    from it.

    Parameters
    ----------
    stamp_s
        (N,) stamps, s.
    tether
        (N, 3) q1, q2 (rad), q3 (m).
    quaternion
        (N, 4) body to ENU, scalar first.
    velocity_enu_m_s
        (N, 3) inertial velocity of HO, or None (NaN).

    Returns
    -------
    EstimateSeries
        The series.

    """
    stamp_s = np.asarray(stamp_s, dtype=float)
    n = len(stamp_s)
    q = np.asarray(quaternion, dtype=float).reshape(n, 4)
    state = np.full((n, model.NX), np.nan)
    state[:, model.P] = np.asarray(tether, dtype=float).reshape(n, 3)
    state[:, model.Q] = q
    if velocity_enu_m_s is not None:
        state[:, model.V] = np.asarray(velocity_enu_m_s, dtype=float).reshape(n, 3)
    k = len(SENSORS)
    return EstimateSeries(stamp_s=stamp_s, state=state, variance=np.full((n, model.NX), np.nan),
                          euler_rad=quat.euler_from_quaternion(q.T).T.reshape(n, 3),
                          step_time_s=np.full(n, np.nan), fused=np.zeros((n, k), dtype=bool),
                          nis=np.full((n, k), np.nan))


class _StampIndex:
    """
    Truth stamps in order, to pair estimates with them a block at a time.

    Stamps already strictly increasing (the simulator's truth) are used as they are, with no
    permutation or sorted copy (16 bytes a stamp, 11 MB for an hour at 100 Hz); others are
    sorted once.
    """

    def __init__(self, truth_stamps: np.ndarray) -> None:
        truth_stamps = np.asarray(truth_stamps)
        # Strictly: with ties the sort's order decides which of the equal stamps pairs.
        if len(truth_stamps) < 2 or bool(np.all(truth_stamps[1:] > truth_stamps[:-1])):
            self.order: np.ndarray | None = None
            self.sorted = truth_stamps
        else:
            self.order = np.argsort(truth_stamps)
            self.sorted = truth_stamps[self.order]

    def pair(self, est_stamps: np.ndarray,
             tolerance_s: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(i_est, i_truth)``: each estimate with the nearest truth stamp, if close."""
        est_stamps = np.asarray(est_stamps, dtype=float)
        n = len(est_stamps)
        # Each estimate pairs on its own: a block at a time, the temporaries are a block's
        # (a whole hour's would be some 40 bytes an estimate, 14 MB); the same pairs.
        i_est = np.empty(n, dtype=np.intp)
        i_truth = np.empty(n, dtype=np.intp)
        k = 0
        for start in range(0, n, _PAIR_BLOCK):
            ok, nearest = self._nearest(est_stamps[start:start + _PAIR_BLOCK], tolerance_s)
            rows = np.flatnonzero(ok)
            i_est[k:k + len(rows)] = rows + start
            i_truth[k:k + len(rows)] = nearest[rows]
            k += len(rows)
        i_est, i_truth = i_est[:k], i_truth[:k]
        return i_est, (i_truth if self.order is None else self.order[i_truth])

    def _nearest(self, est_stamps: np.ndarray,
                 tolerance_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Return the nearest truth row (sorted order) of each stamp, and whether it is close."""
        sorted_truth = self.sorted
        last = len(sorted_truth) - 1
        left = np.searchsorted(sorted_truth, est_stamps)
        np.clip(left, 1, max(last, 1), out=left)
        right = np.minimum(left, last)
        left -= 1
        # the right neighbour only where it is strictly nearer (ties go left)
        nearer_right = _distance(sorted_truth, left, est_stamps) > _distance(
            sorted_truth, right, est_stamps)
        nearest = left
        nearest += nearer_right
        np.minimum(nearest, last, out=nearest)
        return _distance(sorted_truth, nearest, est_stamps) <= tolerance_s, nearest


#: Estimates per block of :meth:`_StampIndex.pair`.
_PAIR_BLOCK = 65536


def _distance(sorted_truth: np.ndarray, rows: np.ndarray, est_stamps: np.ndarray) -> np.ndarray:
    """Return ``|sorted_truth[rows] - est_stamps|`` in one new array."""
    d = sorted_truth[rows]
    np.subtract(d, est_stamps, out=d)
    return np.abs(d, out=d)


def pair_by_stamp(est_stamps: np.ndarray, truth_stamps: np.ndarray,
                  tolerance_s: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Return index arrays ``(i_est, i_truth)`` of estimate and truth rows sharing a stamp."""
    return _StampIndex(truth_stamps).pair(est_stamps, tolerance_s)


def _wrap(angle_rad: np.ndarray) -> np.ndarray:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


#: Pairs per block of :func:`rms_errors`' Euler-angle temporaries (about 100 bytes a pair).
_RMS_BLOCK = 65536


def rms_errors(est: EstimateSeries, truth: TruthSeries) -> dict[str, float]:
    """RMS errors of Table II: q1, q2 (deg), q3 (m), roll, pitch, yaw (deg, eqs. 54-56)."""
    i, j = pair_by_stamp(est.stamp_s, truth.stamp_s)
    if len(i) == 0:
        raise ValueError('no estimate shares a stamp with the truth')
    # One (n, 6) error array, filled a block at a time: the whole-run temporaries of the
    # Euler angles would be several times its size. Element by element the same numbers.
    err = np.empty((len(i), 6))
    for start in range(0, len(i), _RMS_BLOCK):
        b = slice(start, start + _RMS_BLOCK)
        ib, jb = i[b], j[b]
        np.subtract(est.state[ib, model.P], truth.tether[jb], out=err[b, :3])
        err[b, 3:] = _wrap(est.euler_rad[ib] - quat.euler_from_quaternion(
            truth.quaternion[jb].T).T)
    del i, j
    rms = np.sqrt(np.mean(np.square(err, out=err), axis=0))
    deg = 180.0 / math.pi
    return {'q1_deg': rms[0] * deg, 'q2_deg': rms[1] * deg, 'q3_m': rms[2],
            'roll_deg': rms[3] * deg, 'pitch_deg': rms[4] * deg, 'yaw_deg': rms[5] * deg}


def _xi(q: np.ndarray) -> np.ndarray:
    """(N, 4, 3) matrices with ``q (x) [0, v] = Xi(q) v``."""
    basis = np.vstack((np.zeros(3), np.eye(3)))          # (4, 3): [0, e_k] as columns
    cols = [quat.multiply(q.T, np.repeat(basis[:, k:k + 1], q.shape[0], axis=1))
            for k in range(3)]
    return np.stack(cols, axis=-1).transpose(1, 0, 2)


def nees(est: EstimateSeries, truth: TruthSeries) -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``(stamps, nees)`` of the estimates paired with the truth (18 dof each).

    From the full covariances when the series has them; a replay's series has none, and
    gives the NEES it took against its own truth as the estimates were made.

    Raises
    ------
    ValueError
        The series has no covariances, and its NEES was not taken against this truth.

    """
    i, j = pair_by_stamp(est.stamp_s, truth.stamp_s)
    if est.covariance is not None:
        return est.stamp_s[i], _nees_rows(est.state[i], est.covariance[i], truth, j)
    if est.nees_values is None or est.nees_truth is not truth:
        raise ValueError('these estimates hold no covariances, and their NEES was not taken '
                         'against this truth (replay(..., keep_estimates=True) keeps them)')
    return est.stamp_s[i], est.nees_values[i]


def _nees_rows(x: np.ndarray, P: np.ndarray, truth: TruthSeries,
               j: np.ndarray) -> np.ndarray:
    """NEES of states ``x`` (n, 19) with covariances ``P`` (n, 19, 19) at truth rows ``j``."""
    q_est = x[:, model.Q]
    n = len(j)
    e = np.empty((n, NEES_DIM))
    e[:, 0:3] = truth.tether[j] - x[:, model.P]
    e[:, 3:6] = quat.to_rotation_vector(
        quat.multiply(truth.quaternion[j].T, quat.conjugate(q_est.T))).T
    e[:, 6:9] = truth.velocity_enu_m_s[j] - x[:, model.V]
    e[:, 9:18] = truth.biases[j] - x[:, 10:19]
    J = np.zeros((n, NEES_DIM, model.NX))
    J[:, 0:3, 0:3] = np.eye(3)
    J[:, 6:9, 3:6] = np.eye(3)
    J[:, 9:18, 10:19] = np.eye(9)
    R = quat.rotation_matrix(q_est.T)                    # (n, 3, 3)
    J[:, 3:6, 6:10] = 2.0 * R @ _xi(q_est).transpose(0, 2, 1)
    Pe = J @ P @ J.transpose(0, 2, 1)
    return np.einsum('ni,ni->n', e, np.linalg.solve(Pe, e[..., None])[..., 0])


def nees_band(runs: int, dim: int = NEES_DIM, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided band of the NEES averaged over ``runs`` independent runs."""
    # the chi² quantile q is chdtri(dof, 1 - q)
    lo, hi = chdtri(dim * runs, [(1 + confidence) / 2, (1 - confidence) / 2])
    return float(lo / runs), float(hi / runs)


def nis_by_sensor(est: EstimateSeries) -> dict[str, dict[str, float]]:
    """Average NIS per sensor and its degrees of freedom (magnetometer: 2, its tangent plane)."""
    out = {}
    for column, (sensor, k) in enumerate(MEASUREMENT_ROWS.items()):
        values = est.nis[est.fused[:, column], column]
        if len(values):
            out[sensor] = {'mean': float(np.mean(values)), 'dof': k, 'count': len(values)}
    return out
