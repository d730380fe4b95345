"""
The multi-rate estimator: sensor samples in, one SR-UKF step per tick, estimates out.

This is the one object that the live node (``estimator_node``) and the offline replay
(``tethered-ukf replay``) both drive, so the two give the same estimates. It imports no
rclpy.

Scheduling (paper eq. 53). Samples are pushed with :meth:`Estimator.add` as they arrive;
:meth:`Estimator.tick` runs every 10 ms. A tick that finds a new IMU sample runs one
SR-UKF step: the time update uses that latest IMU sample over the real elapsed time
since the previous step's IMU sample (the stamps' difference, never a nominal 0.01 s),
and the measurement update uses the encoders plus the magnetometer and altimeter when a
new 10 Hz sample arrived since their last use. A tick without a new IMU sample does
nothing (counted). A tick with a new IMU sample but no new encoder sample is a time
update alone, and a pending 10 Hz sample waits for the next encoder sample (encoders
and IMU share the 100 Hz clock, so this only happens when one of them drops a sample).
An estimate carries the stamp of the IMU sample it was propagated to: the time of the
data it describes.

Magnetometer direction (eqs. 51-52). The measurement is the unit vector of the field;
a unit vector has two degrees of freedom, so its 3x3 predicted covariance is singular
along the vector itself, and the unscented mean of unit vectors is shorter than one by
about ``|nm|^2 / |B|^2``. Fed as three components, that spurious radial innovation
(~5e-5, every 10 Hz step) passes through a near-singular ``Sy`` into yaw and the
magnetometer bias, which a static hover cannot tell apart: with ideal sensors the yaw
drifted by 0.15 deg in 20 s, and by 0.8 deg with a 40 times quieter magnetometer. The
estimator therefore measures the direction in the plane orthogonal to the measured unit
vector ``m``: ``y = T m = 0`` and ``h = T (B_H / |B_H|)``, with ``T`` (2x3) an orthonormal
basis of that plane fixed for the step. This is eq. 52's measurement, with its null
direction removed.

Platform motion (paper §V): ``known`` feeds the platform velocity vS (eq. 46) and
attitude qS (eq. 50) from the platform odometry; ``unknown`` uses zeros and the identity;
``auto`` is known while odometry no older than ``platform_timeout_s`` arrives and
unknown otherwise, and reports each switch as an event. While the motion is unknown the
filter's velocity is in effect relative to an anchor it believes still, so the anchor's
acceleration is an unmodelled input to it: the velocity process noise then also carries
``noise.platform_accel_density_m_s2_rthz`` (added in quadrature to the accelerometer's).
This departs from the paper, which only zeroes vS; with it at 0 the filter is the
paper's, and the platform moves of experiment 1 are then explained by tilting the
attitude estimate (roll errors of 15 deg, see the README's table).

Unit quaternion. The model propagates each sigma point's quaternion by a rotation of the
4-vector and reads only its direction (see :mod:`tethered_ukf.model`). After every step
the mean quaternion is renormalised; the covariance is left as it is. Its component
along the quaternion itself (the norm direction) is unobservable and undriven, so it
keeps the variance it started with and no correlation with the rest of the state: an
inert regulariser that keeps ``S`` non-singular (DESIGN §5's trap) without biasing any
estimate. Projecting it out instead would make ``S`` singular. ``test_estimator``
checks with NEES that this keeps the filter consistent.

Initialisation: from the first measurements (:mod:`tethered_ukf.initialisation`), with
the diagonal initial covariance of the ``initial.*`` parameters. The quaternion block is
``(sigma_att / 2)^2 I_4``: a small rotation ``dtheta`` moves the quaternion by
``dtheta / 2``, and the isotropic block gives the norm direction the same variance.

Robustness: a sample that is non-finite, out of order, a duplicate, or outside the
sensor's range is rejected and counted per reason (:attr:`Estimator.rejected`), never
raised to the caller. A filter failure (lost positive definiteness, non-finite state) or
an IMU gap longer than ``max_imu_gap_s`` reinitialises the filter from the next
measurements; each such reset is counted and reported as an event, so the estimate is
never lost silently.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Mapping
from dataclasses import dataclass, field
import math
import os
import time
from typing import Any

import numpy as np

from . import model
from . import quaternion as quat
from .config import ESTIMATOR_PARAMS, load_parameters
from .initialisation import attitude_from_gravity_and_field, tether_length_from_altimeter
from .magnetic import earth_field_enu
from .samples import (AltimeterSample, EncoderSample, ImuSample, MagnetometerSample,
                      PlatformSample, Sample)
from .srukf import SquareRootUKF

__all__ = ['Estimate', 'Estimator', 'EstimatorSettings', 'Event', 'MEASUREMENT_ROWS']

_G0 = 9.80665
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class EstimatorSettings:
    """
    The estimator's configuration in SI units, built from the ``estimator.yaml`` values.

    Attributes
    ----------
    model
        Geometry, gravity and B0 for the process and observation models.
    process_noise_std
        (15,) diagonal of Sv in the model's density units: accelerometer m/s^2/sqrt(Hz),
        gyroscope rad/s/sqrt(Hz), bias walks per sqrt(s) (see :mod:`tethered_ukf.model`).
    process_noise_std_unknown_platform
        The same while the platform motion is unknown: the accelerometer rows also carry
        the anchor's unseen acceleration.
    measurement_noise_std
        (6,) diagonal of Sn: encoders rad, altimeter m, magnetometer T.
    initial_std
        (19,) initial standard deviations of the state.
    gyro_noise_rms_rad_s
        Gyroscope noise per sample, for the angular-rate covariance of the output.
    alpha, beta, kappa
        SR-UKF scaling (DESIGN §5).
    platform_motion
        ``known``, ``unknown`` or ``auto``.
    rate_hz, platform_timeout_s, max_imu_gap_s
        Tick rate, auto-mode odometry timeout, IMU gap that forces a reset.
    parameters : Mapping
        The validated parameter values it was built from (dotted names).

    """

    model: model.ModelParameters
    process_noise_std: np.ndarray
    process_noise_std_unknown_platform: np.ndarray
    measurement_noise_std: np.ndarray
    initial_std: np.ndarray
    gyro_noise_rms_rad_s: float
    alpha: float
    beta: float
    kappa: float
    platform_motion: str
    rate_hz: float
    platform_timeout_s: float
    max_imu_gap_s: float
    parameters: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> EstimatorSettings:
        """Convert validated parameter values (paper units) to SI settings."""
        v = values
        field_enu = earth_field_enu(v['wmm.latitude_deg'], v['wmm.longitude_deg'],
                                    v['wmm.altitude_m'], v['wmm.decimal_year'],
                                    v['wmm.model'])
        params = model.ModelParameters(
            com_above_joint_m=v['geometry.com_above_joint_m'],
            imu_from_com_m=np.array(v['geometry.imu_from_com_m']),
            altimeter_from_joint_m=np.array(v['geometry.altimeter_from_joint_m']),
            gravity_m_s2=v['geometry.gravity_m_s2'],
            earth_field_enu_T=field_enu)
        rate = v['rate_hz']
        gyro_rms = v['noise.gyro_rms_deg_s'] * _DEG
        accel_density = v['noise.accel_density_ug_rthz'] * 1e-6 * _G0
        process = np.concatenate((
            np.full(3, accel_density),
            np.full(3, gyro_rms / math.sqrt(rate)),
            np.full(3, v['noise.accel_bias_walk_m_s2_rts']),
            np.full(3, v['noise.gyro_bias_walk_deg_s_rts'] * _DEG),
            np.full(3, v['noise.mag_bias_walk_ut_rts'] * 1e-6)))
        unknown = process.copy()
        unknown[model.NA] = math.hypot(accel_density,
                                       v['noise.platform_accel_density_m_s2_rthz'])
        measurement = np.array([v['noise.encoder_rms_deg'] * _DEG] * 2
                               + [v['noise.altimeter_rms_m']]
                               + [v['noise.magnetometer_rms_ut'] * 1e-6] * 3)
        initial = np.concatenate((
            np.full(2, v['initial.tether_angle_deg'] * _DEG),
            [v['initial.tether_length_m']],
            np.full(3, v['initial.velocity_m_s']),
            np.full(4, 0.5 * v['initial.attitude_deg'] * _DEG),
            np.full(3, v['initial.accel_bias_m_s2']),
            np.full(3, v['initial.gyro_bias_deg_s'] * _DEG),
            np.full(3, v['initial.mag_bias_ut'] * 1e-6)))
        return cls(model=params, process_noise_std=process,
                   process_noise_std_unknown_platform=unknown, measurement_noise_std=measurement,
                   initial_std=initial, gyro_noise_rms_rad_s=gyro_rms,
                   alpha=v['ukf.alpha'], beta=v['ukf.beta'], kappa=v['ukf.kappa'],
                   platform_motion=v['platform_motion'], rate_hz=rate,
                   platform_timeout_s=v['platform_timeout_s'],
                   max_imu_gap_s=v['max_imu_gap_s'], parameters=dict(values))

    @classmethod
    def load(cls, path: str | os.PathLike | None = None,
             overrides: Mapping[str, Any] | None = None) -> EstimatorSettings:
        """Read a parameter file (None: the built-in defaults) and convert it."""
        return cls.from_parameters(load_parameters(ESTIMATOR_PARAMS, path, 'estimator_node',
                                                   overrides))


@dataclass(frozen=True)
class Event:
    """Something a user should hear about: a reset, a mode switch (level: info/warn/error)."""

    stamp_s: float
    level: str
    message: str


@dataclass(frozen=True)
class Estimate:
    """
    The estimate after one filter step, stamped with the IMU sample it was propagated to.

    Attributes
    ----------
    stamp_s, stamp_ns
        Time of the data this describes, s, and as the IMU message's exact integer ns.
    state, covariance
        (19,) state ``[q1, q2, q3, v, q, ba, bg, bm]`` and its (19, 19) covariance.
    tether, tether_std
        ``[q1 (rad), q2 (rad), q3 (m)]`` and their standard deviations.
    position_enu_m
        p_PS->HO, the centre of mass relative to the anchor, ENU axes.
    quaternion
        Unit body-to-ENU attitude ``[q0, q4, q5, q6]``.
    euler_rad
        roll, pitch, yaw by the paper's eqs. 54-56.
    pose_covariance
        (6, 6) covariance of ``[position (m), rotation (rad)]``; the rotation is a small
        rotation about the fixed ENU axes (the ``nav_msgs/Odometry`` convention), from the
        filter's own posterior sigma points (an unscented transform, exact rotation
        vectors, no linearisation).
    velocity_enu_m_s, velocity_body_m_s
        Velocity of HO (inertial, ENU) and the same vector in the body axes.
    angular_rate_body_rad_s
        Bias-corrected body rate of the latest IMU sample.
    twist_covariance
        (6, 6) covariance of ``[velocity_body, angular_rate_body]`` (the angular block
        adds the gyroscope's white noise to the bias uncertainty).
    accel_bias_m_s2, gyro_bias_rad_s, mag_bias_T
        Bias estimates.
    platform_known
        Whether platform motion was fed to this step.
    sensors
        The sensors of the measurement update: a subset of ``encoders``, ``altimeter``,
        ``magnetometer`` (empty for a time update alone).
    innovation, nis
        Innovation of the step and its normalised innovation squared per sensor (the
        magnetometer's in its 2-D tangent plane, see :meth:`Estimator.tick`).
    step_time_s
        Wall time of the SR-UKF step and this estimate's computation.

    """

    stamp_s: float
    stamp_ns: int
    state: np.ndarray
    covariance: np.ndarray
    tether: np.ndarray
    tether_std: np.ndarray
    position_enu_m: np.ndarray
    quaternion: np.ndarray
    euler_rad: np.ndarray
    pose_covariance: np.ndarray
    velocity_enu_m_s: np.ndarray
    velocity_body_m_s: np.ndarray
    angular_rate_body_rad_s: np.ndarray
    twist_covariance: np.ndarray
    accel_bias_m_s2: np.ndarray
    gyro_bias_rad_s: np.ndarray
    mag_bias_T: np.ndarray
    platform_known: bool
    sensors: tuple[str, ...]
    innovation: np.ndarray | None
    nis: Mapping[str, float]
    step_time_s: float


#: Plausibility limits of raw samples (beyond any sensor of this class: 16 g, 2000 deg/s).
_ACCEL_LIMIT_M_S2 = 16.0 * _G0
_GYRO_LIMIT_RAD_S = 2000.0 * _DEG
_FIELD_LIMITS_T = (5e-6, 5e-4)


#: Rows of each sensor in the measurement vector (the magnetometer in its tangent plane),
#: which are also the degrees of freedom of its NIS.
MEASUREMENT_ROWS = {'encoders': 2, 'altimeter': 1, 'magnetometer': 2}

#: Weights of the unscented transform of the published quantities: the 2 nx + 1 posterior
#: points x +- sqrt(nx) S (alpha = 1, beta = 2, kappa = 0).
_OUTPUT_WM = np.full(2 * model.NX + 1, 0.5 / model.NX)
_OUTPUT_WM[0] = 0.0
_OUTPUT_WC = _OUTPUT_WM.copy()
_OUTPUT_WC[0] = 2.0


def _tangent_basis(field: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal basis of the plane orthogonal to ``field``."""
    m = np.asarray(field, dtype=float) / np.linalg.norm(field)
    helper = np.zeros(3)
    helper[np.argmin(np.abs(m))] = 1.0
    e1 = np.cross(m, helper)
    e1 /= np.linalg.norm(e1)
    return np.vstack((e1, np.cross(m, e1)))


def _project_magnetometer(h: Any, basis: np.ndarray) -> Any:
    """Wrap ``h`` so its last three rows (the unit field, eq. 52) become ``basis @ rows``."""
    def projected(X: np.ndarray, N: np.ndarray, u: Any) -> np.ndarray:
        Y = h(X, N, u)
        return np.vstack((Y[:-3], basis @ Y[-3:]))
    return projected


class Estimator:
    """
    Multi-rate SR-UKF estimator of the tethered helicopter (paper §IV, eq. 53).

    Parameters
    ----------
    settings
        The configuration; :meth:`EstimatorSettings.load` reads it from a file.

    Attributes
    ----------
    accepted, rejected
        Counters of samples: ``accepted[sensor]`` and ``rejected[(sensor, reason)]``.
    counts
        Other counters: ``steps``, ``time_updates_only``, ``ticks_without_imu``, ``resets``.

    """

    SENSORS = ('imu', 'encoders', 'magnetometer', 'altimeter', 'platform')

    def __init__(self, settings: EstimatorSettings) -> None:
        self.settings = settings
        self._model = model.TetheredHelicopterModel(settings.model)
        self.accepted: Counter[str] = Counter()
        self.rejected: Counter[tuple[str, str]] = Counter()
        self.counts: Counter[str] = Counter()
        self._events: deque[Event] = deque(maxlen=100)
        self._latest: dict[str, Any] = dict.fromkeys(self.SENSORS)
        self._last_estimate: Estimate | None = None
        self._platform_known: bool | None = None
        self.reset('start')

    # -- configuration ------------------------------------------------------------------
    def set_noise(self, settings: EstimatorSettings) -> None:
        """Adopt the noise of ``settings`` (run-time change); the state is kept."""
        self.settings = settings
        if self._ukf is not None:
            self._ukf.Sv = self._process_noise(self._sv_known)
            self._ukf.Sn = np.diag(settings.measurement_noise_std)

    def _process_noise(self, platform_known: bool) -> np.ndarray:
        s = self.settings
        return np.diag(s.process_noise_std if platform_known
                       else s.process_noise_std_unknown_platform)

    def _use_process_noise(self, platform_known: bool) -> None:
        """Switch Sv when the platform motion becomes known or unknown."""
        if platform_known != self._sv_known:
            self._ukf.Sv = self._process_noise(platform_known)
            self._sv_known = platform_known

    def reset(self, reason: str = 'requested') -> None:
        """Drop the filter; it reinitialises from the next measurements."""
        self._ukf: SquareRootUKF | None = None
        self._sv_known = True
        self._last_imu: ImuSample | None = None
        self._used: dict[str, float] = {}
        self._accel_window: deque[np.ndarray] = deque(maxlen=20)
        if reason != 'start':
            self.counts['resets'] += 1
            stamp = self._latest['imu'].stamp_s if self._latest['imu'] is not None else 0.0
            self._event(stamp, 'warn', f'filter reset ({reason}); reinitialising from the '
                                       'next measurements')

    @property
    def initialised(self) -> bool:
        """Whether the filter is running (False until the first measurements arrived)."""
        return self._ukf is not None

    @property
    def last_estimate(self) -> Estimate | None:
        """Return the latest estimate, or None before the first one (or after a reset)."""
        return self._last_estimate

    def pop_events(self) -> list[Event]:
        """Return and forget the events since the last call (resets, mode switches)."""
        events = list(self._events)
        self._events.clear()
        return events

    def latest_stamp(self, sensor: str) -> float | None:
        """Stamp of the latest accepted sample of ``sensor``, or None."""
        sample = self._latest[sensor]
        return None if sample is None else sample.stamp_s

    def _event(self, stamp_s: float, level: str, message: str) -> None:
        self._events.append(Event(stamp_s, level, message))

    # -- input ----------------------------------------------------------------------------
    def add(self, sample: Sample) -> bool:
        """
        Accept a sensor sample, or reject and count it; return whether it was accepted.

        Never raises on bad data: a non-finite value, an out-of-order or duplicate stamp, or
        a value outside the sensor's plausible range is counted in :attr:`rejected`.
        """
        if isinstance(sample, ImuSample):
            sensor, reason = 'imu', self._check_imu(sample)
        elif isinstance(sample, EncoderSample):
            sensor, reason = 'encoders', self._check_encoders(sample)
        elif isinstance(sample, MagnetometerSample):
            sensor, reason = 'magnetometer', self._check_field(sample)
        elif isinstance(sample, AltimeterSample):
            sensor, reason = 'altimeter', self._check_range(sample)
        elif isinstance(sample, PlatformSample):
            sensor, reason = 'platform', self._check_platform(sample)
            if reason is None:
                sample = PlatformSample(sample.stamp_s,
                                        np.asarray(sample.velocity_enu_m_s, dtype=float),
                                        quat.normalise(np.asarray(sample.quat, dtype=float)))
        else:
            raise TypeError(f'not a sensor sample: {type(sample).__name__}')
        if reason is None:
            previous = self._latest[sensor]
            if not math.isfinite(sample.stamp_s):
                reason = 'non-finite stamp'
            elif previous is not None and sample.stamp_s < previous.stamp_s:
                reason = 'out of order'
            elif previous is not None and sample.stamp_s == previous.stamp_s:
                reason = 'duplicate stamp'
        if reason is not None:
            self.rejected[(sensor, reason)] += 1
            return False
        self._latest[sensor] = sample
        self.accepted[sensor] += 1
        if sensor == 'imu' and self._ukf is None:
            self._accel_window.append(np.asarray(sample.accel_m_s2, dtype=float))
        return True

    @staticmethod
    def _finite(*values: Any) -> bool:
        return all(np.all(np.isfinite(np.asarray(v, dtype=float))) for v in values)

    def _check_imu(self, s: ImuSample) -> str | None:
        a, w = np.asarray(s.accel_m_s2, dtype=float), np.asarray(s.gyro_rad_s, dtype=float)
        if a.shape != (3,) or w.shape != (3,):
            return 'wrong shape'
        if not self._finite(a, w):
            return 'non-finite'
        if np.linalg.norm(a) > _ACCEL_LIMIT_M_S2 or np.linalg.norm(w) > _GYRO_LIMIT_RAD_S:
            return 'out of range'
        return None

    def _check_encoders(self, s: EncoderSample) -> str | None:
        if not self._finite(s.q1_rad, s.q2_rad):
            return 'non-finite'
        if abs(s.q1_rad) > math.pi or abs(s.q2_rad) >= 0.5 * math.pi:
            return 'out of range'
        return None

    def _check_field(self, s: MagnetometerSample) -> str | None:
        b = np.asarray(s.field_T, dtype=float)
        if b.shape != (3,):
            return 'wrong shape'
        if not self._finite(b):
            return 'non-finite'
        if not _FIELD_LIMITS_T[0] <= np.linalg.norm(b) <= _FIELD_LIMITS_T[1]:
            return 'out of range'
        return None

    def _check_range(self, s: AltimeterSample) -> str | None:
        if math.isnan(s.range_m):
            return 'non-finite'
        # +-inf is REP-117's "no return" (too close, or nothing in range): out of range.
        if not (max(s.min_range_m, 0.0) <= s.range_m <= s.max_range_m) or s.range_m <= 0.0:
            return 'out of range'
        return None

    def _check_platform(self, s: PlatformSample) -> str | None:
        v, q = np.asarray(s.velocity_enu_m_s, dtype=float), np.asarray(s.quat, dtype=float)
        if v.shape != (3,) or q.shape != (4,):
            return 'wrong shape'
        if not self._finite(v, q):
            return 'non-finite'
        if np.linalg.norm(q) < 0.5 or np.linalg.norm(q) > 1.5:
            return 'not a unit quaternion'
        return None

    def _is_new(self, sensor: str) -> bool:
        sample = self._latest[sensor]
        return sample is not None and sample.stamp_s > self._used.get(sensor, -math.inf)

    # -- platform motion ------------------------------------------------------------------
    def _platform(self, stamp_s: float) -> tuple[np.ndarray, np.ndarray, bool]:
        mode = self.settings.platform_motion
        sample = self._latest['platform']
        known = sample is not None and (
            mode == 'known'
            or (mode == 'auto' and stamp_s - sample.stamp_s <= self.settings.platform_timeout_s))
        if mode == 'auto' and known != self._platform_known:
            if self._platform_known is not None or known:
                self._event(stamp_s, 'info', 'platform motion is now '
                            + ('known (platform odometry arriving)' if known else
                               'unknown (no recent platform odometry)'))
        if mode == 'known' and sample is None:
            self.counts['known_mode_without_platform'] += 1
        self._platform_known = known
        if known:
            return sample.velocity_enu_m_s, sample.quat, True
        return np.zeros(3), quat.IDENTITY.copy(), False

    # -- the filter -----------------------------------------------------------------------
    def tick(self) -> Estimate | None:
        """
        Run one filter step if a new IMU sample arrived; return its estimate, else None.

        The first tick with every sensor present initialises the filter and returns the
        initial estimate.
        """
        imu = self._latest['imu']
        if imu is None or (self._last_imu is not None and imu.stamp_s <= self._last_imu.stamp_s):
            self.counts['ticks_without_imu'] += 1
            return None
        started = time.perf_counter()
        if self._ukf is None:
            return self._initialise(imu, started)
        dt = imu.stamp_s - self._last_imu.stamp_s
        if dt > self.settings.max_imu_gap_s:
            self.reset(f'IMU gap of {dt:.3f} s')
            return None
        v_platform, q_platform, known = self._platform(imu.stamp_s)
        self._use_process_noise(known)
        process = model.ProcessInput(
            accel_m_s2=imu.accel_m_s2, gyro_rad_s=imu.gyro_rad_s,
            gyro_prev_rad_s=self._last_imu.gyro_rad_s, dt_s=dt,
            platform_velocity_enu_m_s=v_platform, platform_quat=q_platform)
        sensors: tuple[str, ...] = ()
        y = None
        measurement = model.MeasurementInput(platform_quat=q_platform)
        h = self._model.h
        if self._is_new('encoders'):
            altimeter, magnetometer = self._is_new('altimeter'), self._is_new('magnetometer')
            measurement = model.MeasurementInput(altimeter=altimeter, magnetometer=magnetometer,
                                                 platform_quat=q_platform)
            y = self._measurement_vector(altimeter)
            if magnetometer:
                basis = _tangent_basis(self._latest['magnetometer'].field_T)
                y = np.concatenate((y, np.zeros(2)))
                h = _project_magnetometer(self._model.h, basis)
            sensors = ('encoders',) + (('altimeter',) if altimeter else ()) \
                + (('magnetometer',) if magnetometer else ())
        else:
            self.counts['time_updates_only'] += 1
        ukf = self._ukf
        try:
            ukf.step(self._model.f, h, y, model.StepInput(process, measurement))
            x = ukf.x.copy()
            x[model.Q] = quat.normalise(x[model.Q])
            ukf.x = x
            if not np.all(np.isfinite(x)) or not np.all(np.isfinite(ukf.S)):
                raise ValueError('non-finite state')
        except (np.linalg.LinAlgError, ValueError) as exc:
            self.counts['filter_failures'] += 1
            self.reset(f'filter failure: {exc}')
            return None
        for sensor in sensors:
            self._used[sensor] = self._latest[sensor].stamp_s
        self.counts['steps'] += 1
        self._last_imu = imu
        nis = self._nis(sensors) if y is not None else {}
        return self._publishable(imu, known, sensors, nis, started)

    def _measurement_vector(self, altimeter: bool) -> np.ndarray:
        enc = self._latest['encoders']
        y = [enc.q1_rad, enc.q2_rad]
        if altimeter:
            y.append(self._latest['altimeter'].range_m)
        return np.array(y)

    def _nis(self, sensors: tuple[str, ...]) -> dict[str, float]:
        """
        NIS per sensor from the step's innovation and its covariance ``Sy Sy^T``.

        Degrees of freedom: encoders 2, altimeter 1, magnetometer 2 (its tangent plane).
        """
        ukf = self._ukf
        nu, Py = ukf.innovation, ukf.Sy @ ukf.Sy.T
        out: dict[str, float] = {}
        row = 0
        for sensor in sensors:
            size = MEASUREMENT_ROWS[sensor]
            block = slice(row, row + size)
            e = nu[block]
            out[sensor] = float(e @ np.linalg.solve(Py[block, block], e))
            row += size
        return out

    def _initialise(self, imu: ImuSample, started: float) -> Estimate | None:
        latest = self._latest
        needed = ['encoders', 'magnetometer', 'altimeter']
        if self.settings.platform_motion == 'known':
            needed.append('platform')
        if any(latest[s] is None for s in needed):
            self.counts['ticks_waiting_for_sensors'] += 1
            return None
        prm = self.settings.model
        v_platform, q_platform, known = self._platform(imu.stamp_s)
        enc, mag, alt = latest['encoders'], latest['magnetometer'], latest['altimeter']
        accel = np.mean(self._accel_window, axis=0) if self._accel_window else imu.accel_m_s2
        try:
            q = attitude_from_gravity_and_field(accel, mag.field_T, prm.earth_field_enu_T)
            q3 = tether_length_from_altimeter(alt.range_m, enc.q1_rad, enc.q2_rad, q,
                                              q_platform, prm)
        except ValueError as exc:
            self.counts['initialisation_failures'] += 1
            self._event(imu.stamp_s, 'warn', f'cannot initialise yet: {exc}')
            return None
        x0 = np.zeros(model.NX)
        x0[model.P] = [enc.q1_rad, enc.q2_rad, q3]
        x0[model.V] = v_platform
        x0[model.Q] = q
        s = self.settings
        self._sv_known = known
        self._ukf = SquareRootUKF(x0, np.diag(s.initial_std), self._process_noise(known),
                                  np.diag(s.measurement_noise_std), s.alpha, s.beta, s.kappa)
        for sensor in needed:
            self._used[sensor] = latest[sensor].stamp_s
        self._last_imu = imu
        self.counts['initialisations'] += 1
        self._event(imu.stamp_s, 'info',
                    f'initialised: q1 {math.degrees(enc.q1_rad):.2f} deg, q2 '
                    f'{math.degrees(enc.q2_rad):.2f} deg, q3 {q3:.2f} m, yaw '
                    f'{math.degrees(quat.euler_from_quaternion(q)[2]):.1f} deg')
        return self._publishable(imu, known, tuple(needed[:3]), {}, started)

    def _publishable(self, imu: ImuSample, known: bool, sensors: tuple[str, ...],
                     nis: Mapping[str, float], started: float) -> Estimate:
        estimate = self._describe(imu, known, sensors, nis, started)
        self._last_estimate = estimate
        return estimate

    def _describe(self, imu: ImuSample, known: bool, sensors: tuple[str, ...],
                  nis: Mapping[str, float], started: float) -> Estimate:
        """
        Turn the filter state into the published quantities.

        Position, rotation and body velocity are nonlinear in the state: their joint
        covariance comes from the posterior sigma points ``x +- sqrt(nx) S`` (an unscented
        transform with alpha = 1, beta = 2), with the rotation of each point taken exactly
        as the rotation vector of ``q_i q^-1`` (fixed ENU axes).
        """
        ukf = self._ukf
        x, S = ukf.x, ukf.S
        nx = model.NX
        g = math.sqrt(nx)
        X = np.hstack((x[:, None], x[:, None] + g * S, x[:, None] - g * S))
        wm, wc = _OUTPUT_WM, _OUTPUT_WC
        q_mean = x[model.Q]
        q_points = quat.normalise(X[model.Q])
        d = self.settings.model.com_above_joint_m
        position = model.position_from_anchor(X[model.P], q_points, d)
        rotation = quat.to_rotation_vector(quat.multiply(q_points, quat.conjugate(q_mean)))
        v_body = quat.rotate_inverse(q_points, X[model.V])
        Z = np.vstack((position, rotation, v_body, -X[model.BG]))
        z_mean = Z @ wm
        z_mean[3:6] = 0.0                     # the rotation is measured from the mean
        dZ = Z - z_mean[:, None]
        C = (dZ * wc) @ dZ.T
        twist_cov = C[6:, 6:].copy()
        twist_cov[3:, 3:] += np.eye(3) * self.settings.gyro_noise_rms_rad_s ** 2
        P = ukf.P
        v_enu = x[model.V].copy()
        return Estimate(
            stamp_s=imu.stamp_s,
            stamp_ns=imu.stamp_ns if imu.stamp_ns is not None else round(imu.stamp_s * 1e9),
            state=x.copy(), covariance=P,
            tether=x[model.P].copy(), tether_std=np.sqrt(np.diag(P)[model.P]),
            position_enu_m=position[:, 0].copy(),        # column 0 is the mean itself
            quaternion=q_mean.copy(), euler_rad=quat.euler_from_quaternion(q_mean),
            pose_covariance=C[:6, :6], velocity_enu_m_s=v_enu,
            velocity_body_m_s=v_body[:, 0].copy(),
            angular_rate_body_rad_s=np.asarray(imu.gyro_rad_s) - x[model.BG],
            twist_covariance=twist_cov, accel_bias_m_s2=x[model.BA].copy(),
            gyro_bias_rad_s=x[model.BG].copy(), mag_bias_T=x[model.BM].copy(),
            platform_known=known, sensors=sensors,
            innovation=None if ukf.innovation is None or not nis else ukf.innovation.copy(),
            nis=dict(nis), step_time_s=time.perf_counter() - started)
