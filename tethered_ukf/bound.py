"""
The posterior Cramér-Rao bound (PCRB) of a simulated run: how well any estimator could do.

For a run of the simulator with the platform motion known, the bound is the covariance of
the error of the best (Bayesian, mean-square) estimator from the same data. It is
computed, as the tracking literature does for nearly linear problems (Tichavský et al.,
"Posterior Cramér-Rao bounds for discrete-time nonlinear filtering", 1998), by the
error-state Riccati recursion along the TRUE trajectory:

* error state (18): ``[dq1, dq2, dq3, dv (3), dθ (3), dba, dbg, dbm]``; the attitude error
  is the rotation vector of ``q ⊗ q_true⁻¹`` in ENU axes (:func:`retract`), the one the
  NEES of :mod:`tethered_ukf.evaluation` uses;
* ``F_k`` and the noise map ``G_k`` are central finite differences of the project's own
  process model (:meth:`tethered_ukf.model.TetheredHelicopterModel.f`) at the true state,
  with that step's IMU inputs and the known platform velocity and attitude; ``Q_k = G_k
  diag(σ²) G_kᵀ`` with the accelerometer and gyroscope noise levels this seed DREW (per
  axis, the simulator's), and no bias random walk (the simulator's biases are constant);
* ``H_k`` and the noise map ``L_k`` are finite differences of the observation model
  (:meth:`~tethered_ukf.model.TetheredHelicopterModel.h`): encoders, altimeter and the
  normalised magnetometer direction of eq. 52 at the stamps they were sampled, with the
  drawn encoder, altimeter and magnetometer noise; each measurement is whitened by the SVD
  of ``L_k diag(σ)``, so the direction's two informative components are kept and its
  singular third is dropped;
* the prior, the filter's own start (:func:`tethered_ukf.initialisation.initial_state`):
  the first state is the initialisation map of the first accelerometer sample (read as
  gravity plus bias), magnetometer (TRIAD's heading), altimeter and encoder samples and of
  the bias estimates, linearised at the truth, ``P0 = J C Jᵀ`` with ``C`` the drawn noise
  of those samples and a Gaussian prior on each bias with the variance of the uniform draw
  of the simulator, ``(k σ)² / 3`` for biases uniform in ``[-k σ, k σ]``; the velocity
  known (at rest, to 1 mm/s). It is the information the filter starts from: TRIAD leaves
  the magnetometer's small information on the tilt unused, and so does the bound.

:func:`riccati` gives the filtering bound ``P(k|k)``, :func:`rts_smoother` the smoothing
bound ``P(k|N)`` (Rauch-Tung-Striebel pass). The bound on each published variable (q1, q2,
q3, roll, pitch, yaw) is ``e_iᵀ E_k P E_kᵀ e_i`` with ``E_k`` the finite-difference Jacobian
of the variables in the error state; :func:`summarise` reports the root of its mean over
the run and the seeds, comparable to the root mean square over the seeds of the RMS
errors that ``tethered-ukf evaluate`` prints.

Harder scenarios (README "Results: harder scenarios"): noisy platform odometry enters as
what it is, white noise on the filter's inputs: the velocity noise (``σ_v`` per world axis,
a fresh odometry sample each IMU step) adds ``G_v σ_v² G_vᵀ`` to ``Q_k`` (``G_v`` the
finite-difference Jacobian of ``f`` in the platform velocity), the attitude noise
(``σ_θ``) adds ``|∂h_alt/∂θ_S|² σ_θ²`` to the altimeter's variance (the platform attitude
enters only the altimeter, eq. 50). Rotor vibration is left out: the vibration is noise
added to the IMU independently of the state, so the data with it can tell no more than the
data without it, and the bound of the same run without vibration is a true lower bound
(not a tight one: how much of the vibration a filter can average out is what the
efficiency then shows). White noise of the vibration's variance would not be a bound: the
vibration is narrow-band at the rotor frequency, far above the filter's bandwidth, where
integration averages most of it out, and a filter beats that "bound" (efficiency 0.64-0.97
on seeds 1-5 of ``config/hard_vibration.yaml``).

What it assumes: the geometry, gravity, Earth field and platform motion are exactly known
(as in the simulator; with noisy odometry, the Jacobians are taken at the odometry's
values), the noises white Gaussian at the drawn levels (the simulator's are), the aiding
samples fused at the IMU step at or after their stamp (exact for the simulator's
synchronous default timing), and the bound of the linearisation along the
truth, which for errors of a fraction of a degree is the exact PCRB to first order. It
bounds the estimate at the fusion horizon: the published estimate, carried over the
0.05 s fusion lag by the IMU alone (README "Timing"), can do no better.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import os
from typing import Any, Mapping, Sequence

import numpy as np

from . import model
from . import quaternion as quat
from .initialisation import FirstSamples, start_inputs_covariance, start_jacobian, StartNoise

__all__ = ['BOUND_KEYS', 'ERROR_SIZE', 'TUNING_ASSUMPTIONS', 'Bound', 'FilterTuning',
           'Trajectory', 'bias_prior_std', 'difference', 'lagged_covariances',
           'matched_tuning', 'pcrb', 'retract', 'riccati', 'rts_smoother', 'summarise',
           'trajectory_from_bag', 'tuned_filter']

#: The error state's size and the published variables the bound is reported for (the keys
#: of ``tethered-ukf evaluate``'s ``rms``).
ERROR_SIZE = 18
BOUND_KEYS = ('q1_deg', 'q2_deg', 'q3_m', 'roll_deg', 'pitch_deg', 'yaw_deg')
_UNIT = np.array([180.0 / math.pi, 180.0 / math.pi, 1.0] + [180.0 / math.pi] * 3)
_TH = slice(6, 9)
# Finite-difference steps: central differences, about 1e-5 of each component's typical
# error (rad, m, m/s, rad, m/s², rad/s, T), small enough for the curvature, large enough
# for the rounding of a 10 m tether length.
_STEP = np.array([1e-7, 1e-7, 1e-7, 1e-7, 1e-7, 1e-7, 1e-8, 1e-8, 1e-8,
                  1e-7, 1e-7, 1e-7, 1e-9, 1e-9, 1e-9, 1e-12, 1e-12, 1e-12])
_NOISE_STEP = np.array([1e-7] * 6 + [1e-9] * 9)
_MEAS_NOISE_STEP = np.array([1e-8, 1e-8, 1e-7, 1e-12, 1e-12, 1e-12])
_VELOCITY_PRIOR_STD = 1e-3


@dataclass(frozen=True)
class Trajectory:
    """
    One run's truth and inputs at the IMU instants (one row per step).

    Attributes
    ----------
    time_s
        (N,) IMU stamps, s.
    state
        (N, 19) true filter state (:mod:`tethered_ukf.model` layout, unit quaternion).
    accel_m_s2, gyro_rad_s
        (N, 3) the IMU inputs of the step ending at each stamp (bias included).
    platform_velocity_enu_m_s, platform_quat
        (N, 3), (N, 4) the known platform motion at each stamp.
    encoders, altimeter, magnetometer
        (N,) which sensors have a sample fused at each step.
    accel_std_m_s2, gyro_std_rad_s
        (3,) per-sample IMU noise levels.
    measurement_std
        (6,) ``[encoder q1, q2 (rad), altimeter (m), magnetometer x, y, z (T)]``.
    bias_prior_std
        (9,) prior standard deviations of the accelerometer, gyro, magnetometer biases.
    params
        The geometry and constants of the run (the simulator's).
    platform_velocity_std_m_s, platform_attitude_std_rad
        White noise of the platform odometry's velocity (per world axis) and attitude
        (rotation vector per axis); 0: exact.

    """

    time_s: np.ndarray
    state: np.ndarray
    accel_m_s2: np.ndarray
    gyro_rad_s: np.ndarray
    platform_velocity_enu_m_s: np.ndarray
    platform_quat: np.ndarray
    encoders: np.ndarray
    altimeter: np.ndarray
    magnetometer: np.ndarray
    accel_std_m_s2: np.ndarray
    gyro_std_rad_s: np.ndarray
    measurement_std: np.ndarray
    bias_prior_std: np.ndarray
    params: model.ModelParameters
    platform_velocity_std_m_s: float = 0.0
    platform_attitude_std_rad: float = 0.0


@dataclass(frozen=True)
class Bound:
    """
    The bound of one run: variances of the six published variables at each step.

    ``filtering`` and ``smoothing`` are (N, 6) in deg² (angles) and m² (q3), columns in
    the order of :data:`BOUND_KEYS`; ``lagged`` is the bound of an estimate at each step
    from the measurements up to ``lag_steps`` steps earlier and the IMU up to the step
    (what the filter publishes over its fusion lag), or None; ``tuned`` is NOT a bound
    but the mean squared error of the linearised Kalman filter that assumes a
    :class:`FilterTuning` instead of the drawn noise (:func:`tuned_filter`), or None.
    """

    time_s: np.ndarray
    filtering: np.ndarray
    smoothing: np.ndarray
    lagged: np.ndarray | None = None
    tuned: np.ndarray | None = None
    #: The same as ``tuned`` with one assumption of the tuning at a time set to what the
    #: run drew (:data:`TUNING_ASSUMPTIONS`, and ``all`` of them), when asked for.
    matched: Mapping[str, np.ndarray] | None = None
    #: (N, 9, 9) the filtering bound's covariance of the biases (accelerometer, gyro,
    #: magnetometer; m/s², rad/s, T), when asked for.
    bias_covariance: np.ndarray | None = None

    def mean_square(self) -> dict[str, dict[str, float]]:
        """
        Return the mean over the run of each variance, by bound kind and variable.

        The kinds: ``filtering``, ``smoothing``, and where computed ``lagged``, ``tuned``
        and ``tuned:<assumption>`` for each of :attr:`matched`.
        """
        kinds = {k: getattr(self, k) for k in ('filtering', 'smoothing', 'lagged', 'tuned')
                 if getattr(self, k) is not None}
        kinds.update({f'tuned:{name}': v for name, v in (self.matched or {}).items()})
        return {kind: dict(zip(BOUND_KEYS, (float(x) for x in v.mean(0))))
                for kind, v in kinds.items()}


def retract(x: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """
    Return the states ``x ⊞ δ``: (19,) ``x`` moved by each (18,) column of ``delta``.

    The attitude moves by ``q ← exp(½ δθ) ⊗ q`` (a rotation vector in ENU axes), the other
    components additively.
    """
    delta = np.asarray(delta, dtype=float).reshape(ERROR_SIZE, -1)
    X = np.repeat(np.asarray(x, dtype=float)[:, np.newaxis], delta.shape[1], axis=1)
    X[0:6] += delta[0:6]
    X[model.Q] = quat.multiply(quat.from_rotation_vector(delta[_TH]), X[model.Q])
    X[model.BA.start:] += delta[9:]
    return X


def difference(X: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Return ``X ⊟ x``: the (18, m) error of each column of ``X`` (19, m) from ``x``."""
    X = np.asarray(X, dtype=float).reshape(model.NX, -1)
    d = np.empty((ERROR_SIZE, X.shape[1]))
    d[0:6] = X[0:6] - x[0:6, np.newaxis]
    d[_TH] = quat.to_rotation_vector(quat.multiply(quat.normalise(X[model.Q]),
                                                   quat.conjugate(x[model.Q] /
                                                                  np.linalg.norm(x[model.Q]))))
    d[9:] = X[model.BA.start:] - x[model.BA.start:, np.newaxis]
    return d


def _state_columns(x: np.ndarray) -> np.ndarray:
    # x ⊞ (+h e_i) and x ⊞ (-h e_i), i = 0..17, as 36 columns
    steps = np.diag(_STEP)
    return retract(x, np.hstack((steps, -steps)))


def _process_jacobians(m: model.TetheredHelicopterModel, x: np.ndarray,
                       u: model.ProcessInput) -> tuple[np.ndarray, np.ndarray]:
    """Return ``F`` (18, 18) and ``G`` (18, 15) of one step at ``x``, by central differences."""
    n, nv = ERROR_SIZE, model.NV
    X = np.hstack((x[:, np.newaxis], _state_columns(x),
                   np.repeat(x[:, np.newaxis], 2 * nv, axis=1)))
    V = np.zeros((nv, X.shape[1]))
    V[:, 1 + 2 * n:1 + 2 * n + nv] = np.diag(_NOISE_STEP)
    V[:, 1 + 2 * n + nv:] = -np.diag(_NOISE_STEP)
    out = m.f(X, V, u)
    base = out[:, 0]
    d = difference(out[:, 1:], base)
    F = (d[:, :n] - d[:, n:2 * n]) / (2.0 * _STEP)
    G = (d[:, 2 * n:2 * n + nv] - d[:, 2 * n + nv:]) / (2.0 * _NOISE_STEP)
    return F, G


def _whiten(H: np.ndarray, L: np.ndarray, std: np.ndarray) -> np.ndarray:
    """Return ``W H`` with ``W`` whitening the noise ``L diag(std) n`` (full row rank)."""
    C = np.linalg.cholesky((L * std ** 2) @ L.T)
    return np.linalg.solve(C, H)


def _measurement_rows(m: model.TetheredHelicopterModel, x: np.ndarray,
                      u: model.MeasurementInput,
                      std: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the measurement Jacobians of the sensors in ``u`` at ``x``, projected.

    ``(H, L)``: (k, 18) in the error state and (k, 6) in the noise, both projected on the
    k directions the noise ``L diag(std)`` reaches (the unit magnetometer vector has two).
    """
    n, nn = ERROR_SIZE, model.NN
    X = np.hstack((x[:, np.newaxis], _state_columns(x),
                   np.repeat(x[:, np.newaxis], 2 * nn, axis=1)))
    N = np.zeros((nn, X.shape[1]))
    N[:, 1 + 2 * n:1 + 2 * n + nn] = np.diag(_MEAS_NOISE_STEP)
    N[:, 1 + 2 * n + nn:] = -np.diag(_MEAS_NOISE_STEP)
    y = m.h(X, N, u)
    H = (y[:, 1:1 + n] - y[:, 1 + n:1 + 2 * n]) / (2.0 * _STEP)
    L = (y[:, 1 + 2 * n:1 + 2 * n + nn] - y[:, 1 + 2 * n + nn:]) / (2.0 * _MEAS_NOISE_STEP)
    U, s, _ = np.linalg.svd(L * std, full_matrices=False)
    T = U[:, s > 1e-6 * s.max()].T
    return T @ H, T @ L


def _platform_velocity_map(m: model.TetheredHelicopterModel, x: np.ndarray,
                           u: model.ProcessInput) -> np.ndarray:
    """Return ``G_v`` (18, 3): the error state's change per platform velocity input."""
    h = 1e-6
    G = np.empty((ERROR_SIZE, 3))
    for i in range(3):
        cols = []
        for sign in (1.0, -1.0):
            v = np.array(u.platform_velocity_enu_m_s, dtype=float)
            v[i] += sign * h
            w = model.ProcessInput(accel_m_s2=u.accel_m_s2, gyro_rad_s=u.gyro_rad_s,
                                   gyro_prev_rad_s=u.gyro_prev_rad_s, dt_s=u.dt_s,
                                   platform_velocity_enu_m_s=v, platform_quat=u.platform_quat)
            cols.append(m.f(x[:, np.newaxis], np.zeros((model.NV, 1)), w)[:, 0])
        G[:, i] = difference(np.column_stack([cols[0]]), cols[1])[:, 0] / (2.0 * h)
    return G


def _altimeter_platform_gain(m: model.TetheredHelicopterModel, x: np.ndarray,
                             q_platform: np.ndarray) -> float:
    """Return ``|∂h_alt/∂θ_S|``, m/rad: the range's change per platform tilt error."""
    h = 1e-6
    J = np.empty(3)
    for i in range(3):
        d = np.zeros((3, 2))
        d[i] = (h, -h)
        qs = quat.multiply(quat.from_rotation_vector(d), np.repeat(q_platform[:, np.newaxis],
                                                                   2, axis=1))
        r = model.altimeter_range(x[model.P], x[model.Q], qs, m.params)
        J[i] = (r[0] - r[1]) / (2.0 * h)
    return float(np.linalg.norm(J))


def _start_prior(m: model.TetheredHelicopterModel, t: Trajectory, noise: StartNoise,
                 bias_std: np.ndarray, velocity_std: np.ndarray,
                 accel_count: int = 1, bias_covariance: np.ndarray | None = None
                 ) -> np.ndarray:
    """
    Return the (18, 18) covariance of the filter's first state, as the filter makes it.

    :func:`tethered_ukf.initialisation.initial_state`'s construction in the error state:
    the first state is the initialisation map of the first (noise-free, true) accelerometer,
    magnetometer, altimeter and encoder samples and of the true biases, linearised there;
    ``noise`` is the measurements' and ``bias_std`` the biases'; the accelerometer is the
    mean of ``accel_count`` samples (the estimator's ``initial.accel_window_s``), given
    here to the prior at the first step (the bound's start, which the filter's is not
    later than by more than that window). The velocity, which the map does not set, gets
    ``velocity_std``. ``bias_covariance`` (9, 9), when given, replaces the biases'
    ``diag(bias_std²)``: what a reset carries (:mod:`tethered_ukf.restart_bound`).
    """
    x = t.state[0]
    R = quat.rotation_matrix(x[model.Q])
    mu = model.MeasurementInput(altimeter=True, encoders=False,
                                platform_quat=t.platform_quat[0])
    range_m = float(m.h(x, None, mu)[0])
    first = FirstSamples(R.T @ np.array([0.0, 0.0, t.params.gravity_m_s2]) + x[model.BA],
                         accel_count, float(x[0]), float(x[1]),
                         R.T @ t.params.earth_field_enu_T + x[model.BM], range_m,
                         t.platform_velocity_enu_m_s[0], t.platform_quat[0])
    _, J = start_jacobian(first, x[model.BA.start:], t.params, difference)
    biases = np.diag(bias_std ** 2) if bias_covariance is None else bias_covariance
    P0 = J @ start_inputs_covariance(first, noise, biases) @ J.T
    P0[3:6, 3:6] += np.diag(velocity_std ** 2)
    return 0.5 * (P0 + P0.T)


def _output_jacobians(states: np.ndarray) -> np.ndarray:
    """Return (N, 6, 18) Jacobians of q1, q2, q3, roll, pitch, yaw in the error state."""
    n = len(states)
    E = np.zeros((n, 6, ERROR_SIZE))
    E[:, 0:3, 0:3] = np.eye(3)
    h = 1e-7
    q = states[:, model.Q].T                                        # (4, N)
    for j in range(3):
        dphi = np.zeros((3, n))
        dphi[j] = h
        plus = quat.euler_from_quaternion(quat.multiply(quat.from_rotation_vector(dphi), q))
        minus = quat.euler_from_quaternion(quat.multiply(quat.from_rotation_vector(-dphi), q))
        diff = (plus - minus + math.pi) % (2.0 * math.pi) - math.pi
        E[:, 3:6, 6 + j] = (diff / (2.0 * h)).T
    return E


def riccati(P0: np.ndarray, F: np.ndarray, Q: np.ndarray,
            H: Sequence[np.ndarray | None]) -> tuple[np.ndarray, np.ndarray]:
    """
    Run the Kalman covariance recursion: the filtering bound of a linearised problem.

    Step 0 is the prior ``P0`` updated with ``H[0]``; step k > 0 predicts with ``F[k]``
    and ``Q[k]`` (from step k-1 to k) and updates with ``H[k]``.

    Parameters
    ----------
    P0
        (n, n) prior covariance of step 0.
    F, Q
        (N, n, n) transition and process-noise covariance into each step (index 0 unused).
    H
        N whitened measurement matrices (k_i, n), noise covariance I, or None for none.

    Returns
    -------
    (P_filtered, P_predicted), each (N, n, n); ``P_predicted[0]`` is ``P0``.

    """
    steps, n = len(H), P0.shape[0]
    filtered = np.empty((steps, n, n))
    predicted = np.empty((steps, n, n))
    eye = np.eye(n)
    P = np.array(P0, dtype=float)
    for k in range(steps):
        if k > 0:
            P = F[k] @ P @ F[k].T + Q[k]
        predicted[k] = P
        Hk = H[k]
        if Hk is not None and len(Hk):
            PHt = P @ Hk.T
            S = Hk @ PHt + np.eye(len(Hk))
            K = np.linalg.solve(S, PHt.T).T
            A = eye - K @ Hk
            P = A @ P @ A.T + K @ K.T                  # Joseph form: stays symmetric PSD
        P = 0.5 * (P + P.T)
        filtered[k] = P
    return filtered, predicted


def rts_smoother(filtered: np.ndarray, predicted: np.ndarray, F: np.ndarray) -> np.ndarray:
    """
    Return the Rauch-Tung-Striebel smoothed covariances ``P(k|N)``, (N, n, n).

    ``C_k = P(k|k) F[k+1]ᵀ P(k+1|k)⁻¹``, ``P(k|N) = P(k|k) + C_k (P(k+1|N) - P(k+1|k)) C_kᵀ``.
    """
    smoothed = np.empty_like(filtered)
    smoothed[-1] = filtered[-1]
    for k in range(len(filtered) - 2, -1, -1):
        C = np.linalg.solve(predicted[k + 1], F[k + 1] @ filtered[k]).T
        P = filtered[k] + C @ (smoothed[k + 1] - predicted[k + 1]) @ C.T
        smoothed[k] = 0.5 * (P + P.T)
    return smoothed


@dataclass(frozen=True)
class FilterTuning:
    """
    The noise a filter assumes (the estimator's ``noise.*`` and ``initial.*``), SI units.

    Attributes
    ----------
    process_noise_std
        (15,) in the model's density units (:mod:`tethered_ukf.model`).
    measurement_noise_std
        (6,) encoders (rad), altimeter (m), magnetometer (T).
    initial_std
        (18,) of the error state.
    start_window_samples, start_acceleration_m_s2
        The start's accelerometer average and the vehicle acceleration it allows for
        (:class:`tethered_ukf.settings.EstimatorSettings`).

    """

    process_noise_std: np.ndarray
    measurement_noise_std: np.ndarray
    initial_std: np.ndarray
    start_window_samples: int = 1
    start_acceleration_m_s2: float = 0.0

    @classmethod
    def from_settings(cls, settings: Any, at_rest: bool = False) -> FilterTuning:
        """
        Take the tuning of :class:`tethered_ukf.settings.EstimatorSettings` (known mode).

        ``at_rest``: the filter's start found its window at rest
        (:mod:`tethered_ukf.stillness`) and took the rest's velocity and acceleration sigmas.
        """
        init = np.asarray(settings.initial_std, dtype=float)
        # the quaternion block's std is half the attitude's (estimator notes)
        error = np.concatenate((init[0:6], np.full(3, 2.0 * init[6]), init[10:19]))
        acceleration = float(settings.start_acceleration_m_s2)
        if at_rest:
            error[3:6] = settings.rest_velocity_m_s
            acceleration = float(settings.rest_acceleration_m_s2)
        return cls(np.asarray(settings.process_noise_std, dtype=float),
                   np.asarray(settings.measurement_noise_std, dtype=float), error,
                   int(settings.start_window_samples), acceleration)


#: What a :class:`FilterTuning` assumes that the run may contradict, in the order
#: :func:`matched_tuning` and ``tethered-ukf evaluate --tuning-costs`` give them.
TUNING_ASSUMPTIONS = ('process_noise', 'measurement_noise', 'start_velocity',
                      'start_acceleration', 'bias_prior', 'bias_walk')


def matched_tuning(t: Trajectory, tuning: FilterTuning, assumptions: Sequence[str]
                   ) -> FilterTuning:
    """
    Return ``tuning`` with the named assumptions set to what the run ``t`` drew.

    ``process_noise``: the accelerometer and gyro noise of each axis (the simulator's
    draw); ``measurement_noise``: the aiding sensors' (:attr:`Trajectory.measurement_std`);
    ``start_velocity``: known at rest, as the bound's prior; ``start_acceleration``: no
    vehicle acceleration over the start's window; ``bias_prior``: the bias draw's std;
    ``bias_walk``: no bias random walk (the simulator's biases are constant). With all of
    them the tuned filter is the bound's own Kalman filter: its error is the filtering
    bound (with exact platform odometry; noisy odometry is not part of a tuning).

    Raises
    ------
    ValueError
        An unknown assumption.

    """
    unknown = sorted(set(assumptions) - set(TUNING_ASSUMPTIONS))
    if unknown:
        raise ValueError(f'unknown tuning assumptions {unknown}; known: '
                         f'{", ".join(TUNING_ASSUMPTIONS)}')
    process = np.array(tuning.process_noise_std, dtype=float)
    measurement = np.array(tuning.measurement_noise_std, dtype=float)
    initial = np.array(tuning.initial_std, dtype=float)
    acceleration = tuning.start_acceleration_m_s2
    if 'process_noise' in assumptions:
        # the model's V is a density: a sample's std times the root of its step
        root_dt = math.sqrt(float(np.median(np.diff(t.time_s))))
        process[model.NA] = t.accel_std_m_s2 * root_dt
        process[model.NG] = t.gyro_std_rad_s * root_dt
    if 'bias_walk' in assumptions:
        process[model.NG.stop:] = 0.0
    if 'measurement_noise' in assumptions:
        measurement = np.array(t.measurement_std, dtype=float)
    if 'start_velocity' in assumptions:
        initial[3:6] = _VELOCITY_PRIOR_STD
    if 'bias_prior' in assumptions:
        initial[9:] = t.bias_prior_std
    if 'start_acceleration' in assumptions:
        acceleration = 0.0
    return FilterTuning(process, measurement, initial, tuning.start_window_samples,
                        acceleration)


def tuned_filter(P0: np.ndarray, F: np.ndarray, Q: np.ndarray, Q_assumed: np.ndarray,
                 rows: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray] | None],
                 P0_assumed: np.ndarray) -> np.ndarray:
    """
    Return the error covariance of a linear Kalman filter that assumes the wrong noise.

    The gains come from the assumed covariances (``Q_assumed``, each row's ``R_assumed``,
    ``P0_assumed``); the true error covariance is carried through the same gains with the
    true ones (``Q``, ``R``, ``P0``). With the assumed equal to the true it is
    :func:`riccati`'s filtering bound. Step 0 is the initialisation: no update.

    Parameters
    ----------
    P0, P0_assumed
        (n, n) true and assumed covariances of the initial error.
    F
        (N, n, n) transitions into each step (index 0 unused).
    Q, Q_assumed
        (N, n, n) true and assumed process-noise covariances.
    rows
        Per step ``(H, R, R_assumed)`` or None.

    Returns
    -------
    (N, n, n) covariances of the filter's error.

    """
    n = P0.shape[0]
    eye = np.eye(n)
    Pt, Pa = np.array(P0, dtype=float), np.array(P0_assumed, dtype=float)
    out = np.empty((len(rows), n, n))
    for k, r in enumerate(rows):
        if k > 0:
            Pt = F[k] @ Pt @ F[k].T + Q[k]
            Pa = F[k] @ Pa @ F[k].T + Q_assumed[k]
            if r is not None:
                H, R, Ra = r
                PHt = Pa @ H.T
                K = np.linalg.solve(H @ PHt + Ra, PHt.T).T
                A = eye - K @ H
                Pa = A @ Pa @ A.T + K @ Ra @ K.T
                Pt = A @ Pt @ A.T + K @ R @ K.T
        out[k] = 0.5 * (Pt + Pt.T)
    return out


def _step_inputs(t: Trajectory, k: int) -> tuple[model.ProcessInput, model.MeasurementInput]:
    dt = float(t.time_s[k] - t.time_s[k - 1]) if k > 0 else 0.01
    pu = model.ProcessInput(accel_m_s2=t.accel_m_s2[k], gyro_rad_s=t.gyro_rad_s[k],
                            gyro_prev_rad_s=t.gyro_rad_s[max(k - 1, 0)], dt_s=dt,
                            platform_velocity_enu_m_s=t.platform_velocity_enu_m_s[k],
                            platform_quat=t.platform_quat[k])
    mu = model.MeasurementInput(altimeter=bool(t.altimeter[k]),
                                magnetometer=bool(t.magnetometer[k]),
                                platform_quat=t.platform_quat[k], encoders=bool(t.encoders[k]))
    return pu, mu


def lagged_covariances(filtered: np.ndarray, F: np.ndarray, Q: np.ndarray,
                       lag_steps: int) -> np.ndarray:
    """
    Return ``P(k | k - lag)``: each ``P(k-lag | k-lag)`` predicted ``lag`` steps, (N, n, n).

    The first ``lag`` steps start from ``P(0|0)``. Vectorised over the steps.
    """
    steps = len(filtered)
    k = np.arange(steps)
    start = np.maximum(k - lag_steps, 0)
    P = filtered[start].copy()
    for j in range(1, lag_steps + 1):
        idx = start + j
        move = idx <= k
        Fi, Qi = F[np.minimum(idx, steps - 1)], Q[np.minimum(idx, steps - 1)]
        moved = Fi @ P @ Fi.transpose(0, 2, 1) + Qi
        P = np.where(move[:, np.newaxis, np.newaxis], moved, P)
    return P


def pcrb(t: Trajectory, lag_steps: int = 0, tuning: FilterTuning | None = None,
         matched: Sequence[str] = (), bias_covariance: np.ndarray | None = None,
         velocity_std_m_s: float | None = None, keep_bias_covariance: bool = False) -> Bound:
    """
    Compute the filtering and smoothing bounds of one run (see the module notes).

    Parameters
    ----------
    t
        The run's truth, inputs, noise levels and geometry.
    lag_steps
        With > 0, also the bound over a fusion lag of this many IMU steps
        (:attr:`Bound.lagged`).
    tuning
        With one, also the mean squared error of the linearised filter of this tuning
        (:attr:`Bound.tuned`, :func:`tuned_filter`); the prior then averages the
        accelerometer over the tuning's start window, as that filter's start does (without
        one: over one sample).
    matched
        With a tuning: also that filter with each of these assumptions
        (:data:`TUNING_ASSUMPTIONS`, or ``all``) set alone to what the run drew
        (:func:`matched_tuning`, :attr:`Bound.matched`): what each costs.
    bias_covariance, velocity_std_m_s
        The prior's bias covariance (9, 9) and velocity sigma instead of the simulator's
        bias spread and a start at rest (a restart: :mod:`tethered_ukf.restart_bound`).
    keep_bias_covariance
        Keep the filtering bound's bias block at every step (:attr:`Bound.bias_covariance`).

    Returns
    -------
    Bound
        Variances of q1, q2, q3, roll, pitch, yaw at every step.

    """
    params = t.params
    m = model.TetheredHelicopterModel(params)
    steps, n = len(t.time_s), ERROR_SIZE
    noise_var = np.concatenate((t.accel_std_m_s2 ** 2, t.gyro_std_rad_s ** 2, np.zeros(9)))
    F = np.zeros((steps, n, n))
    Q = np.zeros((steps, n, n))
    H: list[np.ndarray | None] = [None] * steps
    rows: list[tuple[np.ndarray, np.ndarray] | None] = [None] * steps
    R_std: list[np.ndarray] = [t.measurement_std] * steps
    # the noise maps, for the tunings' process noise
    Gs = np.zeros((steps, n, len(noise_var))) if tuning is not None else None
    for k in range(steps):
        pu, mu = _step_inputs(t, k)
        if k > 0:
            # the Jacobians at the true state of the step's start, as the filter linearises
            # about its estimate there
            F[k], G = _process_jacobians(m, t.state[k - 1], pu)
            # the noise of one sample is std; the model's V is a density: std √dt
            Q[k] = (G * (noise_var * pu.dt_s)) @ G.T
            if t.platform_velocity_std_m_s > 0.0:
                # a fresh, noisy odometry velocity every step: white noise on the input
                Gv = _platform_velocity_map(m, t.state[k - 1], pu)
                Q[k] += (Gv * t.platform_velocity_std_m_s ** 2) @ Gv.T
            if Gs is not None:
                Gs[k] = G
        if mu.size:
            std_k = t.measurement_std
            if t.platform_attitude_std_rad > 0.0 and mu.altimeter:
                # the platform attitude's noise reaches the range: more altimeter noise
                gain = _altimeter_platform_gain(m, t.state[k], t.platform_quat[k])
                std_k = std_k.copy()
                std_k[2] = math.hypot(std_k[2], gain * t.platform_attitude_std_rad)
            rows[k] = _measurement_rows(m, t.state[k], mu, std_k)
            R_std[k] = std_k
            H[k] = _whiten(*rows[k], std_k)
    # The prior: the filter's first state made of the first samples, with the drawn noise
    # and the biases' draw; the velocity known (at rest). The first samples are in it.
    # The true noise and no vehicle acceleration: the simulator starts in trim, at rest.
    samples = 1 if tuning is None else tuning.start_window_samples
    P0 = _start_prior(m, t, StartNoise(t.accel_std_m_s2, t.measurement_std[3:6],
                                       float(t.measurement_std[2]), t.measurement_std[0:2]),
                      t.bias_prior_std, np.full(3, _VELOCITY_PRIOR_STD if velocity_std_m_s
                                                is None else velocity_std_m_s), samples,
                      bias_covariance)
    # Sampled after the IMU (realistic timing) the first samples come a step later: the
    # filter starts from them there; they are in the prior, not fused again.
    first = max((int(np.argmax(a)) for a in (t.encoders, t.altimeter, t.magnetometer)
                 if a.any()), default=0)
    for k in range(first + 1):
        H[k] = rows[k] = None
    filtered, predicted = riccati(P0, F, Q, H)
    smoothed = rts_smoother(filtered, predicted, F)
    E = _output_jacobians(t.state) * _UNIT[np.newaxis, :, np.newaxis]

    def variances(P: np.ndarray) -> np.ndarray:
        return np.einsum('kij,kjl,kil->ki', E, P, E)

    lagged = (variances(lagged_covariances(filtered, F, Q, lag_steps)) if lag_steps > 0
              else None)

    def tuned_variances(tn: FilterTuning) -> np.ndarray:
        # the tuning's std is already that of the model's V (a density)
        Qa = np.einsum('kij,j,klj->kil', Gs, tn.process_noise_std ** 2, Gs)
        triples = [None if r is None else
                   (r[0], (r[1] * std ** 2) @ r[1].T,
                    (r[1] * tn.measurement_noise_std ** 2) @ r[1].T)
                   for r, std in zip(rows, R_std)]
        # the filter's own start: the same construction with the noise it assumes
        sn, rate_hz = tn.measurement_noise_std, 1.0 / float(t.time_s[1] - t.time_s[0])
        assumed = StartNoise(tn.process_noise_std[model.NA] * math.sqrt(rate_hz),
                             sn[3:6], float(sn[2]), sn[0:2],
                             acceleration_m_s2=tn.start_acceleration_m_s2)
        P0a = _start_prior(m, t, assumed, tn.initial_std[9:], tn.initial_std[3:6], samples)
        return variances(tuned_filter(P0, F, Q, Qa, triples, P0a))

    tuned = matched_variances = None
    if tuning is not None:
        tuned = tuned_variances(tuning)
        if matched:
            matched_variances = {
                name: tuned_variances(matched_tuning(
                    t, tuning, TUNING_ASSUMPTIONS if name == 'all' else (name,)))
                for name in matched}
    return Bound(time_s=t.time_s, filtering=variances(filtered),
                 smoothing=variances(smoothed), lagged=lagged, tuned=tuned,
                 matched=matched_variances,
                 bias_covariance=filtered[:, 9:, 9:].copy() if keep_bias_covariance else None)


def summarise(bounds: Sequence[Bound]) -> dict[str, dict[str, float]]:
    """Return the root of the mean over runs and steps of each variance (deg, m)."""
    out: dict[str, dict[str, float]] = {}
    kinds = ('filtering', 'smoothing') + tuple(
        k for k in ('lagged', 'tuned') if all(getattr(b, k) is not None for b in bounds))
    for kind in kinds:
        ms = np.mean([getattr(b, kind).mean(axis=0) for b in bounds], axis=0)
        out[kind] = dict(zip(BOUND_KEYS, (float(v) for v in np.sqrt(ms))))
    return out


def bias_prior_std(sim_params: Mapping[str, Any]) -> np.ndarray:
    """
    Return the (9,) std of the simulator's bias draw, uniform in ``[-k σ, k σ]``: ``k σ / √3``.

    Parameters
    ----------
    sim_params
        Validated simulator parameters (``noise.*``, ``rates.imu_hz``).

    """
    from .sim.sensors import NominalNoise

    nominal = NominalNoise.from_parameters(sim_params)
    k = float(sim_params['noise.bias_bound_sigmas']) / math.sqrt(3.0)
    return np.repeat([k * nominal.accel_m_s2, k * nominal.gyro_rad_s,
                      k * nominal.magnetometer_T], 3)


def trajectory_from_bag(path: str | os.PathLike,
                        topics: Mapping[str, str] | None = None) -> Trajectory:
    """
    Read a simulated bag's truth, IMU, platform and sensor stamps as a :class:`Trajectory`.

    The geometry, the Earth field and the bias prior come from the simulator parameters
    the bag records (``metadata.yaml`` ``custom_data``), the noise levels from its truth
    biases topic.

    Parameters
    ----------
    path
        A bag written by ``tethered-ukf simulate`` (with its ``sim/truth/*`` topics).
    topics
        Sensor -> input topic (``imu``, ``encoders``, ``magnetometer``, ``altimeter``,
        ``platform``); default the simulator's.

    Raises
    ------
    ValueError
        The bag has no truth or no simulator parameters, its sensors are ideal (no
        noise: no bound), or an IMU stamp has no truth sample.

    """
    import yaml

    from . import bag
    from .replay import TRUTH_TOPICS
    from .sim.sensors import SensorErrors

    topics = dict(topics or {'imu': '/imu/data', 'encoders': '/tether/joint_states',
                             'magnetometer': '/magnetic_field', 'altimeter': '/altimeter',
                             'platform': '/platform/odom'})
    with bag.BagReader(path) as reader:
        if not all(t in reader.topics for t in TRUTH_TOPICS.values()):
            raise ValueError(f'{path}: no simulator truth topics, so no bound')
        imu = reader.arrays(topics['imu'])
        enc_ns = reader.arrays(topics['encoders']).stamp_ns
        mag_ns = reader.arrays(topics['magnetometer']).stamp_ns
        alt = reader.arrays(topics['altimeter'])
        platform = reader.arrays(topics['platform'])
        tether = reader.arrays(TRUTH_TOPICS['tether'])
        odom = reader.arrays(TRUTH_TOPICS['odom'])
        first = next(iter(reader.records({TRUTH_TOPICS['biases']: bag.JOINT_STATE})))[2]
        custom = reader.custom_data
    if not {'tethered_ukf.sim.parameters', 'tethered_ukf.sim.earth_field_T'} <= set(custom):
        raise ValueError(f'{path}: the bag does not record its simulator parameters')
    sim_params = yaml.safe_load(custom['tethered_ukf.sim.parameters'])
    if custom.get('tethered_ukf.sim.ideal_sensors') == 'true':
        raise ValueError(f'{path}: ideal sensors have no noise, so no bound')
    errors = SensorErrors.from_named(first.as_dict())
    params = model.ModelParameters(
        com_above_joint_m=sim_params['geometry.com_above_joint_m'],
        imu_from_com_m=np.array(sim_params['geometry.imu_from_com_m']),
        altimeter_from_joint_m=np.array(sim_params['geometry.altimeter_from_joint_m']),
        gravity_m_s2=sim_params['geometry.gravity_m_s2'],
        earth_field_enu_T=np.array(yaml.safe_load(custom['tethered_ukf.sim.earth_field_T'])))
    t_ns = imu.stamp_ns
    # the truth of each IMU stamp (the simulator samples both on the same ticks)
    i_tether = _rows_at(tether.stamp_ns, t_ns, 'truth tether')
    i_odom = _rows_at(odom.stamp_ns, t_ns, 'truth odometry')
    names = list(tether.names)
    cols = [names.index(f'tether_q{i}') for i in (1, 2, 3)]
    q = odom['orientation_wxyz'][i_odom]
    state = np.zeros((len(t_ns), model.NX))
    state[:, model.P] = tether['position'][i_tether][:, cols]
    state[:, model.V] = quat.rotate(q.T, odom['linear_velocity_m_s'][i_odom].T).T
    state[:, model.Q] = q
    biases = np.concatenate((errors.accel_bias_m_s2, errors.gyro_bias_rad_s, errors.mag_bias_T))
    state[:, model.BA.start:] = biases
    # the platform odometry in force at each IMU stamp (its twist is in platform axes)
    j = np.clip(np.searchsorted(platform.stamp_ns, t_ns, side='right') - 1, 0, None)
    q_platform = platform['orientation_wxyz'][j]
    v_platform = quat.rotate(q_platform.T, platform['linear_velocity_m_s'][j].T).T

    def fused_at(stamps_ns: np.ndarray) -> np.ndarray:
        # a sample stamped in (t_{k-1}, t_k] is fused by step k
        at = np.zeros(len(t_ns), dtype=bool)
        k = np.searchsorted(t_ns, stamps_ns, side='left')
        at[k[k < len(t_ns)]] = True
        return at

    valid_alt = np.isfinite(alt['range_m'])
    return Trajectory(
        time_s=(t_ns - t_ns[0]) * 1e-9, state=state,
        accel_m_s2=imu['linear_acceleration_m_s2'],
        # the true rate plus the bias: the gyroscope without its noise
        gyro_rad_s=odom['angular_velocity_rad_s'][i_odom] + errors.gyro_bias_rad_s,
        platform_velocity_enu_m_s=v_platform, platform_quat=q_platform,
        encoders=fused_at(enc_ns), altimeter=fused_at(alt.stamp_ns[valid_alt]),
        magnetometer=fused_at(mag_ns),
        # rotor vibration left out: a true lower bound (see the module notes)
        accel_std_m_s2=errors.accel_std_m_s2, gyro_std_rad_s=errors.gyro_std_rad_s,
        measurement_std=np.concatenate((errors.encoder_std_rad, errors.altimeter_std_m,
                                        errors.mag_std_T)),
        bias_prior_std=bias_prior_std(sim_params), params=params,
        platform_velocity_std_m_s=float(sim_params.get('noise.platform_velocity_rms_m_s', 0.0)),
        platform_attitude_std_rad=math.radians(
            sim_params.get('noise.platform_attitude_rms_deg', 0.0)))


def _rows_at(stamps_ns: np.ndarray, wanted_ns: np.ndarray, what: str) -> np.ndarray:
    order = np.argsort(stamps_ns, kind='stable')
    s = stamps_ns[order]
    i = np.clip(np.searchsorted(s, wanted_ns), 0, len(s) - 1)
    if not np.array_equal(s[i], wanted_ns):
        raise ValueError(f'the {what} is not sampled at every IMU stamp: the bound needs the '
                         'truth at the IMU instants')
    return order[i]
