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

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import math

import numpy as np
from scipy.stats import chi2

from . import model
from . import quaternion as quat
from .estimator import Estimate, MEASUREMENT_ROWS

__all__ = ['EstimateSeries', 'NEES_DIM', 'PAPER_TABLE_II', 'RMS_KEYS', 'TruthSeries',
           'nees', 'nees_band', 'nis_by_sensor', 'pair_by_stamp', 'rms_errors',
           'series_from_outputs']

#: The paper's Table II (experiment 1), RMS errors.
PAPER_TABLE_II: dict[str, dict[str, float]] = {
    'known': {'q1_deg': 0.0657, 'q2_deg': 0.0809, 'q3_m': 0.0501,
              'roll_deg': 0.1246, 'pitch_deg': 0.2361, 'yaw_deg': 0.7654},
    'unknown': {'q1_deg': 0.8519, 'q2_deg': 0.7468, 'q3_m': 0.4466,
                'roll_deg': 0.7094, 'pitch_deg': 1.7708, 'yaw_deg': 4.2032},
}
RMS_KEYS = ('q1_deg', 'q2_deg', 'q3_m', 'roll_deg', 'pitch_deg', 'yaw_deg')
NEES_DIM = 18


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
    """The estimates of a run as arrays, one row per estimate."""

    stamp_s: np.ndarray
    state: np.ndarray              # (N, 19)
    covariance: np.ndarray         # (N, 19, 19)
    euler_rad: np.ndarray          # (N, 3)
    step_time_s: np.ndarray        # (N,)
    sensors: list[tuple[str, ...]]
    nis: list[Mapping[str, float]]

    @classmethod
    def from_estimates(cls, estimates: Sequence[Estimate]) -> EstimateSeries:
        """Stack a run's estimates."""
        if not estimates:
            raise ValueError('no estimates')
        return cls(stamp_s=np.array([e.stamp_s for e in estimates]),
                   state=np.array([e.state for e in estimates]),
                   covariance=np.array([e.covariance for e in estimates]),
                   euler_rad=np.array([e.euler_rad for e in estimates]),
                   step_time_s=np.array([e.step_time_s for e in estimates]),
                   sensors=[e.sensors for e in estimates],
                   nis=[e.nis for e in estimates])

    def select(self, rows: np.ndarray) -> EstimateSeries:
        """Return the estimates at ``rows`` (an index array)."""
        return EstimateSeries(self.stamp_s[rows], self.state[rows], self.covariance[rows],
                              self.euler_rad[rows], self.step_time_s[rows],
                              [self.sensors[i] for i in rows], [self.nis[i] for i in rows])


def series_from_outputs(stamp_s: np.ndarray, tether: np.ndarray, quaternion: np.ndarray,
                        velocity_enu_m_s: np.ndarray | None = None) -> EstimateSeries:
    """
    Build the estimates of a recorded run from what its messages carry.

    A live run's estimates come back as messages (``tethered_ukf/tether`` and
    ``tethered_ukf/odom``), not :class:`~tethered_ukf.estimator.Estimate` objects; this
    fills what :func:`rms_errors` and the figures read. The rest (biases, covariances, step
    times) is NaN, so NEES and timing cannot be taken from it.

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
    return EstimateSeries(stamp_s=stamp_s, state=state,
                          covariance=np.full((n, model.NX, model.NX), np.nan),
                          euler_rad=quat.euler_from_quaternion(q.T).T.reshape(n, 3),
                          step_time_s=np.full(n, np.nan), sensors=[()] * n, nis=[{}] * n)


def pair_by_stamp(est_stamps: np.ndarray, truth_stamps: np.ndarray,
                  tolerance_s: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Return index arrays ``(i_est, i_truth)`` of estimate and truth rows sharing a stamp."""
    order = np.argsort(truth_stamps)
    sorted_truth = truth_stamps[order]
    pos = np.clip(np.searchsorted(sorted_truth, est_stamps), 1, max(len(sorted_truth) - 1, 1))
    left, right = sorted_truth[pos - 1], sorted_truth[np.minimum(pos, len(sorted_truth) - 1)]
    nearest = np.where(np.abs(est_stamps - left) <= np.abs(est_stamps - right), pos - 1, pos)
    nearest = np.minimum(nearest, len(sorted_truth) - 1)
    ok = np.abs(sorted_truth[nearest] - est_stamps) <= tolerance_s
    return np.flatnonzero(ok), order[nearest[ok]]


def _wrap(angle_rad: np.ndarray) -> np.ndarray:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def rms_errors(est: EstimateSeries, truth: TruthSeries) -> dict[str, float]:
    """RMS errors of Table II: q1, q2 (deg), q3 (m), roll, pitch, yaw (deg, eqs. 54-56)."""
    i, j = pair_by_stamp(est.stamp_s, truth.stamp_s)
    if len(i) == 0:
        raise ValueError('no estimate shares a stamp with the truth')
    dp = est.state[i][:, model.P] - truth.tether[j]
    de = _wrap(est.euler_rad[i] - quat.euler_from_quaternion(truth.quaternion[j].T).T)
    rms = np.sqrt(np.mean(np.hstack((dp, de)) ** 2, axis=0))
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
    """Return ``(stamps, nees)`` of the paired estimates (18 degrees of freedom each)."""
    i, j = pair_by_stamp(est.stamp_s, truth.stamp_s)
    x, P = est.state[i], est.covariance[i]
    q_est = x[:, model.Q]
    n = len(i)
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
    return est.stamp_s[i], np.einsum('ni,ni->n', e, np.linalg.solve(Pe, e[..., None])[..., 0])


def nees_band(runs: int, dim: int = NEES_DIM, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided band of the NEES averaged over ``runs`` independent runs."""
    lo, hi = chi2.ppf([(1 - confidence) / 2, (1 + confidence) / 2], dim * runs)
    return float(lo / runs), float(hi / runs)


def nis_by_sensor(est: EstimateSeries) -> dict[str, dict[str, float]]:
    """Average NIS per sensor and its degrees of freedom (magnetometer: 2, its tangent plane)."""
    out = {}
    for sensor, k in MEASUREMENT_ROWS.items():
        values = [n[sensor] for n in est.nis if sensor in n]
        if values:
            out[sensor] = {'mean': float(np.mean(values)), 'dof': k, 'count': len(values)}
    return out
