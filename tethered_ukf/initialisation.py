"""
The filter's first state, from the first measurements.

* Attitude by TRIAD from gravity and the magnetic field: at hover the accelerometer reads
  the specific force ``R(q)^T [0, 0, g]`` (thrust and tether tension balance gravity), the
  magnetometer ``R(q)^T B0`` plus its (unknown, here zero) bias. Gravity is trusted fully
  (it fixes roll and pitch); the field only fixes the heading.
  The accelerometer is the mean over ``initial.accel_window_s`` (:func:`accel_window`):
  each sample turned into the last one's body axes by the gyro, so that its noise and
  rotor vibration average down while the body turns.
* Tether angles q1, q2 straight from the encoders (eqs. 47-48).
* Tether length q3 by inverting the altimeter equation (eqs. 49-50), which is affine in
  q3: ``q_alt s3_z = q3 (R c3_H) . s3 + (R r_PH->PA) . s3``.
* Velocity: the platform's when known (a hovering helicopter moves with the anchor only
  through the tether, so this is the best guess), zero otherwise, its sigma grown by the
  platform's speed (a vehicle holding its position does not move with the anchor); biases
  zero, or those a reset carried over.

The initial covariance (:func:`initial_state`) is that of this map, not a diagonal guess.
The first state is a function ``x0 = g(z)`` of the first measurements and the bias
estimates, ``z = [accel (3), field (3), range, q1, q2, biases (9)]``: the tilt error is
the accelerometer's noise minus its bias error over g, the yaw error the magnetometer's
(and its bias's) through TRIAD, q3's the altimeter's through q1, q2 and the tilt. So
``P0 = J C Jᵀ`` with ``J = ∂g/∂z`` by central differences of the functions below and ``C``
the noise of what was measured and the biases' covariance (``initial.*`` or the one a
reset carried); the states the map does not set get their ``initial.*`` variances: the
velocity, and the yaw or q3 without the magnetometer or the altimeter. The tilt and the
accelerometer bias start fully correlated, as they are, and the filter need not learn it.

The accelerometer's part of ``C`` is what makes the start honest
(:func:`start_inputs_covariance`). The mean of N samples has the per-sample covariance
over N, the per-sample covariance being the configured noise or, where the samples
scatter more (rotor vibration, a buffeted start), their own scatter
(:func:`accel_sample_covariance`): a start on a vibrating airframe is as uncertain as
its samples say. And the mean holds the vehicle's own mean acceleration over the window,
which no accelerometer tells from a tilt (a horizontal 0.2 m/s^2 reads as a 1.2 deg
tilt): ``initial.acceleration_m_s2`` is its standard deviation per component, added in
full (it does not average down). Without these two terms a start in gusts or with rotor
vibration was 10-60 sigma wrong with innovations that looked normal, the tilt error
absorbed into the accelerometer bias for tens of seconds. A window in which the IMU shows
the vehicle at rest (:mod:`tethered_ukf.stillness`) takes the rest's smaller acceleration
and velocity sigmas instead (``initial.rest_*``).

Warm start (:class:`WarmStart`): after a jump of the IMU stamps the pre-jump filter, its
covariance grown by the process noise of the real gap, is a candidate prior: it is the
same vehicle if the clock only moved. It runs on the new stamps and must predict the first
encoder, altimeter and magnetometer samples within their innovation gates; then the
estimator continues from it, otherwise (a bag looped back to another flight) it starts
cold from the map above.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
import math
from typing import Any, NamedTuple

import numpy as np
from scipy.linalg import eigh

from . import fusion
from . import model
from . import quaternion as quat
from .model import ModelParameters, tether_direction_body
from .samples import ImuSample, Sample
from .srukf import SquareRootUKF
from .stillness import whitened, window_rest, WindowRest

__all__ = ['AccelWindow', 'ColdStart', 'FirstSamples', 'StartNoise', 'WarmStart',
           'accel_sample_covariance',
           'accel_window', 'attitude_from_gravity_and_field', 'cold_start', 'initial_state',
           'start_attitude', 'start_inputs_covariance', 'start_jacobian', 'start_state',
           'tether_length_from_altimeter']

#: Central-difference steps of the inputs ``z`` of :func:`start_state`: accelerometer
#: (m/s^2), field (T), range (m), encoders (rad), biases; about 1e-5 of each one's noise.
_Z_STEP = np.array([1e-5] * 3 + [1e-11] * 3 + [1e-6] + [1e-7] * 2
                   + [1e-5] * 3 + [1e-8] * 3 + [1e-11] * 3)
Z_SIZE = 18


def attitude_from_gravity_and_field(accel_body_m_s2: np.ndarray, field_body_T: np.ndarray,
                                    field_enu_T: np.ndarray) -> np.ndarray:
    """
    Return the body-to-ENU quaternion ``[q0, q4, q5, q6]`` that best explains both vectors.

    TRIAD with gravity as the primary vector: the specific force direction maps exactly to
    up, and the field direction fixes the rotation about it.

    Raises ``ValueError`` when the two body vectors are parallel (no heading information)
    or zero.
    """
    a = np.asarray(accel_body_m_s2, dtype=float)
    m = np.asarray(field_body_T, dtype=float)
    b0 = np.asarray(field_enu_T, dtype=float)

    def triad(first: np.ndarray, second: np.ndarray, what: str) -> np.ndarray:
        n1 = np.linalg.norm(first)
        cross = np.cross(first, second)
        n2 = np.linalg.norm(cross)
        if n1 == 0.0 or n2 < 1e-6 * n1 * np.linalg.norm(second):
            raise ValueError(f'cannot find the attitude: the {what} vectors are zero or '
                             'parallel to gravity')
        t1 = first / n1
        t2 = cross / n2
        return np.column_stack((t1, t2, np.cross(t1, t2)))

    body = triad(a, m, 'measured')
    world = triad(np.array([0.0, 0.0, 1.0]), b0, 'reference')
    R = world @ body.T
    return quat.from_rotation_matrix(R)


def tether_length_from_altimeter(range_m: float, q1_rad: float, q2_rad: float,
                                 q: np.ndarray, q_platform: np.ndarray,
                                 params: ModelParameters) -> float:
    """
    Invert eqs. 49-50 for the tether length q3 (m), given the angles and attitudes.

    Raises ``ValueError`` when the tether is parallel to the platform plane (the range does
    not depend on q3 there) or the result is not positive.
    """
    R = quat.rotation_matrix(np.asarray(q, dtype=float))
    s3 = quat.rotation_matrix(np.asarray(q_platform, dtype=float))[:, 2]
    c3 = R @ tether_direction_body(q1_rad, q2_rad)
    slope = float(c3 @ s3)
    if abs(slope) < 1e-3:
        raise ValueError('cannot find the tether length from the altimeter: the tether is '
                         'parallel to the platform plane')
    q3 = (range_m * s3[2] - float((R @ params.altimeter_from_joint_m) @ s3)) / slope
    if not q3 > 0.0:
        raise ValueError(f'the altimeter range {range_m:.3f} m gives a tether length '
                         f'{q3:.3f} m, which is not positive')
    return q3


def start_attitude(accel_m_s2: np.ndarray, field_T: np.ndarray | None,
                   field_enu_T: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Return the first attitude: TRIAD, or without a field, gravity's tilt and ``yaw_rad``."""
    if field_T is not None:
        return attitude_from_gravity_and_field(accel_m_s2, field_T, field_enu_T)
    # Any body vector off gravity gives TRIAD's tilt; turns about the vertical (which leave
    # the tilt exact) then set the yaw of eq. 56 (each leaves an error of second order in
    # the tilt: a few turns make it exact).
    a = np.asarray(accel_m_s2, dtype=float)
    helper = np.eye(3)[int(np.argmin(np.abs(a)))]
    q = attitude_from_gravity_and_field(a, helper, helper)
    for _ in range(4):
        turn = 0.5 * ((yaw_rad - quat.euler_from_quaternion(q)[2] + math.pi) % (2 * math.pi)
                      - math.pi)
        q = quat.normalise(quat.multiply(np.array([math.cos(turn), 0.0, 0.0,
                                                   math.sin(turn)]), q))
    return q


@dataclass(frozen=True)
class AccelWindow:
    """
    The accelerometer samples of a cold start, in the last sample's body axes.

    Attributes
    ----------
    mean_m_s2
        (3,) their mean, m/s^2.
    count
        How many there are.
    scatter_m2_s4
        (3, 3) their covariance about the mean (N - 1 in the denominator), m^2/s^4;
        zeros for one sample.
    stamps_s, turns
        The samples' stamps, and (4, N) the rotations ``C_i`` into the last one's axes as
        unit quaternions (one per column, ``C_last`` the identity).
    rates_rad_s
        (N - 1, 3) the mean body rate over each interval, bias removed.

    """

    mean_m_s2: np.ndarray
    count: int
    scatter_m2_s4: np.ndarray
    stamps_s: np.ndarray
    turns: np.ndarray
    rates_rad_s: np.ndarray

    def to_last(self, stamp_s: float, vector: np.ndarray) -> np.ndarray:
        """
        Return a body-axes ``vector`` measured at ``stamp_s`` in the last sample's axes.

        A magnetometer sample is up to a period older than the start (100 ms at 10 Hz:
        3 deg of heading at 30 deg/s). Within the window the body turns at each
        interval's mean rate; before it, at the first interval's; after the last sample
        (a stamp ahead of the IMU) it is taken as at the last.
        """
        t = self.stamps_s
        v = np.asarray(vector, dtype=float)
        if len(t) < 2 or stamp_s >= t[-1]:
            return v
        k = min(max(int(np.searchsorted(t, stamp_s, side='right')) - 1, 0), len(t) - 2)
        # C(stamp) = C_{k+1} exp(-w_k (t_{k+1} - stamp))
        turn = quat.from_rotation_vector(-self.rates_rad_s[k] * (t[k + 1] - stamp_s))
        return quat.rotate(quat.multiply(self.turns[:, k + 1], turn), v)


def accel_window(samples: Sequence[ImuSample],
                 gyro_bias_rad_s: np.ndarray | None = None) -> AccelWindow:
    """
    Return the mean and the scatter of ``samples``' specific force in the last one's axes.

    Between two samples the body turns by the interval's mean rate (a trapezoid; the
    quaternion propagation of eq. 35 for that rate), ``gyro_bias_rad_s`` removed: with
    ``R_{i+1} = R_i exp([w_i dt_i]x)`` the sample ``f_i`` reads ``C_i f_i`` in the last
    axes, ``C_i = C_{i+1} exp(-[w_i dt_i]x)``, ``C_last = I``. The mean is then
    ``R_last^T (a + g)`` with ``a`` the vehicle's mean acceleration over the window.

    Raises ``ValueError`` for no samples.
    """
    if not samples:
        raise ValueError('no accelerometer samples to start from')
    f = np.array([s.accel_m_s2 for s in samples], dtype=float)
    stamps = np.array([s.stamp_s for s in samples], dtype=float)
    bias = np.zeros(3) if gyro_bias_rad_s is None else np.asarray(gyro_bias_rad_s, float)
    w = np.array([s.gyro_rad_s for s in samples], dtype=float) - bias
    rates = 0.5 * (w[:-1] + w[1:])
    steps = quat.from_rotation_vector(-(rates * np.diff(stamps)[:, np.newaxis]).T)
    turns = np.empty((4, len(samples)))
    turns[:, -1] = quat.IDENTITY
    for k in range(len(samples) - 2, -1, -1):     # once per start: N compositions
        turns[:, k] = quat.multiply(turns[:, k + 1], steps[:, k])
    f = quat.rotate(turns, f.T).T
    mean = f.mean(axis=0)
    scatter = np.cov(f.T) if len(f) > 1 else np.zeros((3, 3))
    return AccelWindow(mean, len(f), scatter, stamps, turns, rates)


def accel_sample_covariance(configured_m2_s4: np.ndarray, scatter_m2_s4: np.ndarray | None
                            ) -> tuple[np.ndarray, float]:
    """
    Return the per-sample covariance a start takes and the scatter's largest variance ratio.

    The configured covariance where the samples scatter less, their scatter along the
    directions where they scatter more: in the configured noise's whitened axes
    (``W = L^-1 S L^-T``, ``L Lᵀ`` the configured) each eigenvalue of ``W`` below 1 is
    raised to 1. The ratio is ``W``'s largest eigenvalue (1 without a scatter): rotor
    vibration of 0.85 m/s^2 rms on a configured 0.039 gives about 500.
    """
    configured = np.asarray(configured_m2_s4, dtype=float)
    if scatter_m2_s4 is None or not np.any(scatter_m2_s4):
        return configured, 1.0
    L, W = whitened(configured, scatter_m2_s4)
    lam, V = eigh(W)
    LV = L @ V
    return (LV * np.maximum(lam, 1.0)) @ LV.T, float(lam[-1])


@dataclass(frozen=True)
class FirstSamples:
    """
    What the first state is made of.

    Attributes
    ----------
    accel_m_s2
        (3,) mean of the accelerometer samples averaged, m/s^2.
    accel_count
        How many were averaged.
    accel_scatter_m2_s4
        (3, 3) their scatter (:class:`AccelWindow`), or None (taken as the noise).
    q1_rad, q2_rad
        The encoder sample.
    field_T
        (3,) the magnetometer sample, or None (no magnetometer: the yaw is ``yaw_rad``).
    range_m
        The altimeter sample, or None (no altimeter: q3 is ``length_m``).
    platform_velocity_enu_m_s, platform_quat
        vS (the first velocity) and qS (the altimeter's plane).
    yaw_rad, length_m
        The yaw and q3 without a magnetometer or an altimeter.

    """

    accel_m_s2: np.ndarray
    accel_count: int
    q1_rad: float
    q2_rad: float
    field_T: np.ndarray | None
    range_m: float | None
    platform_velocity_enu_m_s: np.ndarray
    platform_quat: np.ndarray
    yaw_rad: float = 0.0
    length_m: float = 10.0
    accel_scatter_m2_s4: np.ndarray | None = None

    def z(self, biases: np.ndarray) -> np.ndarray:
        """Return the inputs ``z`` (18,) of :func:`start_state` (zeros for absent sensors)."""
        return np.concatenate((self.accel_m_s2,
                               np.zeros(3) if self.field_T is None else self.field_T,
                               [0.0 if self.range_m is None else self.range_m],
                               [self.q1_rad, self.q2_rad], biases))


@dataclass(frozen=True)
class StartNoise:
    """
    Per-sample noise std of the first measurements: m/s^2, T, m, rad (each (3,)/(1,)/(2,)).

    ``accel_cov_m2_s4`` and ``field_cov_T2``: full (3, 3) per-sample covariances that replace
    the accelerometer's and the magnetometer's stds when the messages gave their own
    (``inputs.use_message_covariance``); None: the stds. ``acceleration_m_s2``: the std of
    each component of the vehicle's own mean acceleration over the start's window
    (``initial.acceleration_m_s2``).
    """

    accel_m_s2: np.ndarray
    field_T: np.ndarray
    range_m: float
    encoders_rad: np.ndarray
    accel_cov_m2_s4: np.ndarray | None = None
    field_cov_T2: np.ndarray | None = None
    acceleration_m_s2: float = 0.0

    def with_messages(self, imu: Any, magnetometer: Any, altimeter: Any) -> StartNoise:
        """Return this noise with the first samples' own covariances where they carry one."""
        accel = getattr(imu, 'accel_cov_m2_s4', None)
        field = getattr(magnetometer, 'field_cov_T2', None)
        variance = getattr(altimeter, 'variance_m2', None)
        if accel is None and field is None and variance is None:
            return self
        return replace(self, accel_cov_m2_s4=accel, field_cov_T2=field,
                       range_m=self.range_m if variance is None else math.sqrt(variance))

    @classmethod
    def from_settings(cls, settings: Any) -> StartNoise:
        """Take the noise an :class:`tethered_ukf.settings.EstimatorSettings` assumes."""
        sn = np.asarray(settings.measurement_noise_std, dtype=float)
        # the model's accelerometer noise is a density: per-sample std = density / sqrt(dt)
        accel = np.asarray(settings.process_noise_std, dtype=float)[model.NA] \
            * math.sqrt(settings.rate_hz)
        return cls(accel, sn[3:6], float(sn[2]), sn[0:2],
                   acceleration_m_s2=float(getattr(settings, 'start_acceleration_m_s2', 0.0)))

    def accel_per_sample(self, scatter_m2_s4: np.ndarray | None = None
                         ) -> tuple[np.ndarray, float]:
        """Return the accelerometer's per-sample covariance and ratio against a scatter."""
        configured = (np.diag(np.asarray(self.accel_m_s2, dtype=float) ** 2 * np.ones(3))
                      if self.accel_cov_m2_s4 is None else self.accel_cov_m2_s4)
        return accel_sample_covariance(configured, scatter_m2_s4)


def start_state(first: FirstSamples, z: np.ndarray, params: ModelParameters) -> np.ndarray:
    """
    Return the first state (19,) from the inputs ``z`` (see :meth:`FirstSamples.z`).

    Raises ``ValueError`` when the attitude or the tether length cannot be found.
    """
    accel, field_T, range_m = z[0:3], z[3:6], float(z[6])
    biases = z[9:18]
    q = start_attitude(accel - biases[:3], None if first.field_T is None else
                       field_T - biases[6:], params.earth_field_enu_T, first.yaw_rad)
    q1, q2 = float(z[7]), float(z[8])
    q3 = first.length_m if first.range_m is None else tether_length_from_altimeter(
        range_m, q1, q2, q, first.platform_quat, params)
    x0 = np.zeros(model.NX)
    x0[model.P] = [q1, q2, q3]
    x0[model.V] = first.platform_velocity_enu_m_s
    x0[model.Q] = q
    x0[model.BA.start:model.BM.stop] = biases
    return x0


def _state_difference(X: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``X - x`` column by column, each quaternion on ``x``'s side of the sphere."""
    d = X - x[:, np.newaxis]
    flip = x[model.Q] @ X[model.Q] < 0.0
    d[model.Q, flip] = -X[model.Q][:, flip] - x[model.Q, np.newaxis]
    return d


def start_jacobian(first: FirstSamples, biases: np.ndarray, params: ModelParameters,
                   difference: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``x0`` and ``J = ∂x0/∂z`` by central differences of :func:`start_state`.

    Parameters
    ----------
    first, biases
        The samples and the bias estimates (9,) to linearise at.
    params
        The geometry and the Earth field.
    difference
        ``difference(X, x)``: the columns of ``X`` minus ``x`` in the coordinates of the
        Jacobian's rows (default the state's, the quaternion's sign aligned; the bound
        passes its error state's).

    """
    z = first.z(np.asarray(biases, dtype=float))
    x0 = start_state(first, z, params)
    plus = np.column_stack([start_state(first, z + h * e, params)
                            for h, e in zip(_Z_STEP, np.eye(Z_SIZE))])
    minus = np.column_stack([start_state(first, z - h * e, params)
                             for h, e in zip(_Z_STEP, np.eye(Z_SIZE))])
    diff = difference or _state_difference
    return x0, (diff(plus, x0) - diff(minus, x0)) / (2.0 * _Z_STEP)


def start_inputs_covariance(first: FirstSamples, noise: StartNoise,
                            bias_covariance: np.ndarray) -> np.ndarray:
    """
    Return the (18, 18) covariance of ``z``: the measurements' and the biases'.

    The accelerometer's block is the per-sample covariance (the noise, or the samples'
    larger scatter: :func:`accel_sample_covariance`) over the number averaged, plus
    ``noise.acceleration_m_s2`` squared for the vehicle's own mean acceleration (module
    notes).
    """
    var = np.concatenate((np.zeros(3),
                          np.asarray(noise.field_T, dtype=float) ** 2 * np.ones(3),
                          [noise.range_m ** 2], np.asarray(noise.encoders_rad) ** 2
                          * np.ones(2)))
    C = np.zeros((Z_SIZE, Z_SIZE))
    C[:9, :9] = np.diag(var)
    per_sample, _ = noise.accel_per_sample(first.accel_scatter_m2_s4)
    C[0:3, 0:3] = per_sample / max(first.accel_count, 1) \
        + noise.acceleration_m_s2 ** 2 * np.eye(3)
    if noise.field_cov_T2 is not None:
        C[3:6, 3:6] = noise.field_cov_T2
    C[9:, 9:] = bias_covariance
    return C


def initial_state(first: FirstSamples, biases: np.ndarray, bias_covariance: np.ndarray,
                  noise: StartNoise, params: ModelParameters,
                  initial_std: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the first state ``x0`` (19,) and the lower Cholesky factor ``S0`` of its covariance.

    ``P0 = J C Jᵀ`` (module notes) plus the ``initial_std`` variances of what the map does
    not set: the velocity, the yaw without a field, q3 without a range, and the
    quaternion's norm direction, which is unobservable and undriven (the estimator's
    notes: it keeps the variance ``(initial_std[Q] )^2`` it started with).

    Raises ``ValueError`` when the attitude or the tether length cannot be found.
    """
    x0, J = start_jacobian(first, biases, params)
    P = J @ start_inputs_covariance(first, noise, bias_covariance) @ J.T
    std = np.asarray(initial_std, dtype=float)
    P[model.V, model.V] += np.diag(std[model.V] ** 2)
    q = x0[model.Q]
    half = std[model.Q][0]          # the quaternion's std is half the rotation's
    P[model.Q, model.Q] += half ** 2 * np.outer(q, q)
    if first.field_T is None:
        # a rotation dpsi about the vertical moves q by 0.5 [0, 0, 0, dpsi] ⊗ q
        u = 0.5 * quat.multiply(np.array([0.0, 0.0, 0.0, 1.0]), q)
        P[model.Q, model.Q] += (2.0 * half) ** 2 * np.outer(u, u)
    if first.range_m is None:
        P[2, 2] += std[2] ** 2
    return x0, np.linalg.cholesky(0.5 * (P + P.T))


class ColdStart(NamedTuple):
    """
    The first state of :func:`cold_start` and what its window said.

    ``scatter_ratio`` is the largest variance ratio of the accelerometer's scatter to its
    configured noise (:func:`accel_sample_covariance`; 1 for a given state or one sample):
    the caller reports a start on a vibrating or moving airframe. ``rest`` is the window's
    rest test, None for a state set by ``set_state``.
    """

    x0: np.ndarray
    S0: np.ndarray
    scatter_ratio: float
    rest: WindowRest | None


def cold_start(settings: Any, window: Sequence[ImuSample], recent: Mapping[str, Sample],
               given: tuple[np.ndarray, np.ndarray] | None,
               carried: tuple[np.ndarray, np.ndarray] | None, platform_velocity_enu_m_s:
               np.ndarray, platform_quat: np.ndarray,
               imu: Any = None, at_first: bool = False,
               fields: Sequence[Any] = ()) -> ColdStart:
    """
    Return the estimator's first state and what its window said (:class:`ColdStart`).

    A window at rest (:func:`tethered_ukf.stillness.window_rest`) starts with the rest's
    velocity and acceleration sigmas (``initial.rest_velocity_m_s``,
    ``initial.rest_acceleration_m_s2``) in place of the in-flight ones.

    Parameters
    ----------
    settings
        The :class:`tethered_ukf.settings.EstimatorSettings`.
    window
        The IMU samples to average the accelerometer over (:func:`accel_window`), the
        last one the start's, at least one.
    recent
        Sensor -> its latest sample: the encoders', and the magnetometer's and the
        altimeter's unless they are switched off.
    given
        ``([q1, q2, q3], quaternion)`` of ``set_state``, or None; then it sets those, with
        the diagonal ``initial.*`` covariance.
    carried
        The bias estimates and their (9, 9) covariance a reset carried, or None (zero,
        ``initial.*``).
    platform_velocity_enu_m_s, platform_quat
        vS (the first velocity) and qS.
    imu
        The IMU sample of the start: its accelerometer covariance, and the magnetometer's
        and the altimeter's in ``recent``, replace the configured noise where the messages
        gave their own (``inputs.use_message_covariance``).
    at_first
        Make the state at the window's first sample instead of its last (the window's
        run, :mod:`tethered_ukf.start_window`): the mean, its scatter and the field are
        turned into the first sample's axes; ``recent`` holds the samples nearest to it.
    fields
        Magnetometer samples to average for the heading, each turned into the start's
        axes (the window's, with ``at_first``), in place of ``recent``'s one: its noise
        over their number (the heading of one sample at 0.4 uT of noise is 0.8 deg off).

    Raises
    ------
    ValueError
        The attitude or the tether length cannot be found.

    """
    s = settings
    biases, bias_cov = carried if carried is not None else (
        np.zeros(9), np.diag(s.initial_std[model.BA.start:] ** 2))
    if given is not None:
        (q1, q2, q3), q = given
        S0 = np.diag(s.initial_std)
        S0[model.BA.start:, model.BA.start:] = np.linalg.cholesky(bias_cov)
        return ColdStart(np.concatenate(([q1, q2, q3], platform_velocity_enu_m_s, q, biases)),
                         S0, 1.0, None)
    enc, mag, alt = recent['encoders'], recent.get('magnetometer'), recent.get('altimeter')
    accel = accel_window(window, biases[3:6])
    noise = StartNoise.from_settings(s).with_messages(imu, mag, alt)
    scatter = noise.accel_per_sample(accel.scatter_m2_s4)[1]
    gyro_cov = getattr(imu, 'gyro_cov_rad2_s2', None)
    if gyro_cov is None:
        gyro_cov = np.diag(np.full(3, s.gyro_noise_rms_rad_s ** 2))
    rest = window_rest(window, gyro_cov, biases[3:6], np.sqrt(np.diag(bias_cov)[3:6]),
                       scatter, s.rest_variance_ratio)
    initial_std = s.initial_std.copy()
    if rest.at_rest:
        noise = replace(noise, acceleration_m_s2=s.rest_acceleration_m_s2)
        initial_std[model.V] = s.rest_velocity_m_s
    # The velocity starts as the platform's: a vehicle on the deck moves with the anchor,
    # but one holding its own position does not, and the truth lies between vS and 0 (a
    # start during a platform move). The IMU cannot tell which; the window's encoder
    # slopes could (README "The start": a deck underway starts loose).
    initial_std[model.V] = np.hypot(initial_std[model.V],
                                    np.asarray(platform_velocity_enu_m_s, dtype=float))
    mean, spread = accel.mean_m_s2, accel.scatter_m2_s4
    field = None if mag is None else accel.to_last(mag.stamp_s, mag.field_T)
    if mag is not None and len(fields) > 1:
        field = np.mean([accel.to_last(f.stamp_s, f.field_T) for f in fields], axis=0)
        n = len(fields)
        noise = replace(noise, field_T=np.asarray(noise.field_T) / math.sqrt(n),
                        field_cov_T2=None if noise.field_cov_T2 is None
                        else noise.field_cov_T2 / n)
    if at_first:
        C = quat.rotation_matrix(accel.turns[:, 0])     # first sample's axes -> last's
        mean, spread = C.T @ mean, C.T @ spread @ C
        field = None if field is None else C.T @ field
        # the messages' own covariances, in the last sample's axes, turned alike
        noise = replace(noise, **{name: C.T @ value @ C for name, value in (
            ('accel_cov_m2_s4', noise.accel_cov_m2_s4), ('field_cov_T2', noise.field_cov_T2))
            if value is not None})
    first = FirstSamples(mean, accel.count, enc.q1_rad, enc.q2_rad, field,
                         None if alt is None else alt.range_m,
                         np.asarray(platform_velocity_enu_m_s, dtype=float), platform_quat,
                         s.initial_yaw_rad, s.initial_tether_length_m, spread)
    x0, S0 = initial_state(first, biases, bias_cov, noise, s.model, initial_std)
    return ColdStart(x0, S0, scatter, rest)


class WarmStart:
    """
    The pre-jump filter as a candidate prior after a jump of the IMU stamps (module notes).

    Parameters
    ----------
    ukf
        The filter as it was before the jump (it is advanced here, not copied).
    gap_s
        The real time from its last step to the first sample of the new stamps, s: the
        fusion lag plus one IMU period when the stream continued, at most the configured
        largest IMU gap. Its process noise grows the covariance (the first prediction).
    tethered
        The process and observation models.
    gates
        Sensor -> χ² gate of its NIS (the estimator's ``gating.*``).
    needed
        The aiding sensors each of which must agree once.

    """

    def __init__(self, ukf: SquareRootUKF, gap_s: float, tethered: model.TetheredHelicopterModel,
                 gates: Mapping[str, float], needed: Sequence[str]) -> None:
        self.ukf = ukf
        self.gap_s = float(gap_s)
        self._model = tethered
        self._gates = dict(gates)
        self._waiting = set(needed)
        self._previous: ImuSample | None = None
        #: Sensor -> NIS of its first sample against the candidate.
        self.nis: dict[str, float] = {}
        #: Why the candidate was refused, once it was.
        self.refused: str | None = None

    def step(self, imu: ImuSample, aiding: Sequence[tuple[str, Sample]],
             platform_velocity_enu_m_s: np.ndarray, platform_quat: np.ndarray) -> bool | None:
        """
        Advance the candidate over one IMU interval and judge its aiding samples.

        Each sample within its gate is fused (the candidate stays the best estimate of the
        same vehicle); one beyond it refuses the candidate. Returns True once every needed
        sensor agreed, False when refused, None while undecided.
        """
        previous = self._previous
        dt = self.gap_s if previous is None else imu.stamp_s - previous.stamp_s
        start = imu.stamp_s - dt
        ukf = self.ukf
        gyro_prev = np.asarray((imu if previous is None else previous).gyro_rad_s, dtype=float)
        # the whole interval's angular acceleration, also for a split sub-step (as the
        # estimator's steps: model.ProcessInput)
        angular_accel = (np.asarray(imu.gyro_rad_s, dtype=float) - gyro_prev) / dt
        try:
            for batch in fusion.batches(start, imu.stamp_s, aiding):
                if batch.end_s - start < fusion.MIN_STEP_S:
                    continue
                process = model.ProcessInput.trusted(
                    accel_m_s2=imu.accel_m_s2, gyro_rad_s=imu.gyro_rad_s,
                    gyro_prev_rad_s=gyro_prev, dt_s=batch.end_s - start,
                    platform_velocity_enu_m_s=platform_velocity_enu_m_s,
                    platform_quat=platform_quat, angular_accel_rad_s2=angular_accel)
                prediction = ukf.predict(self._model.f, process)
                parts = fusion.measurement_parts(batch, start, platform_quat)
                if not parts:
                    ukf.commit(prediction)
                    start = batch.end_s
                    continue
                mp = ukf.predict_measurement(prediction,
                                             fusion.stacked_h(self._model, prediction, parts))
                y = np.concatenate([p.y for p in parts])
                row = 0
                for part in parts:
                    size = fusion.MEASUREMENT_ROWS[part.sensor]
                    value = mp.nis(y, slice(row, row + size))
                    row += size
                    gate = self._gates.get(part.sensor, 0.0)
                    self.nis.setdefault(part.sensor, value)
                    if not gate > 0.0:
                        self.refused = f'no innovation gate for the {part.sensor}'
                    elif value > gate:
                        self.refused = (f'the {part.sensor} NIS {value:.3g} against it exceeds '
                                        f'the gate {gate:g}')
                    if self.refused is not None:
                        return False
                    self._waiting.discard(part.sensor)
                ukf.update(mp, y)
                start = batch.end_s
                x = ukf.x.copy()
                x[model.Q] = quat.normalise(x[model.Q])
                ukf.x = x
        except (np.linalg.LinAlgError, ValueError) as exc:
            self.refused = f'it failed: {exc}'
            return False
        self._previous = imu
        return not self._waiting or None

    def describe(self) -> str:
        """Return the NIS of each sensor's first sample, for the event."""
        return ', '.join(f'{s} NIS {v:.2f}' for s, v in self.nis.items())
