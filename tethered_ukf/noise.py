"""
The SR-UKF's noise factors: the process noise ``Sv`` and measurement noise ``Sn`` of a step.

Square roots of the covariances, in the units of :mod:`tethered_ukf.model` (process noise
as densities: m/s^2/sqrt(Hz), rad/s/sqrt(Hz), bias walks per sqrt(s); measurement noise
in rad, m, T), built from :class:`tethered_ukf.settings.EstimatorSettings`:

* :func:`process_noise`: the configured ``Sv``, with the platform's acceleration added to
  the accelerometer rows while the platform motion is unknown (README "The filter",
  ``noise.platform_accel_density_m_s2_rthz``);
* :func:`held_process_noise`: ``Sv`` for a held IMU sample, whose values were not
  measured (``imu.held_*_std``, README "Faults");
* :func:`message_process_noise`, :func:`message_measurement_noise`: ``Sv`` and ``Sn``
  from the samples' own covariances, when ``inputs.use_message_covariance`` put them in
  the samples (README "Input covariances"; the messages' covariances are checked in
  :mod:`tethered_ukf.covariance`);
* :func:`measurement_noise`: the configured ``Sn``.

:class:`tethered_ukf.estimator.Estimator` chooses one per step. Imports no rclpy.
"""

from __future__ import annotations

import math

import numpy as np

from . import model
from .fusion import Batch
from .samples import ImuSample
from .settings import EstimatorSettings

__all__ = ['held_process_noise', 'measurement_noise', 'message_measurement_noise',
           'message_process_noise', 'process_noise']


def process_noise(settings: EstimatorSettings, platform_known: bool) -> np.ndarray:
    """Return the configured Sv (15, 15), for the platform motion known or unknown."""
    s = settings
    return np.diag(s.process_noise_std if platform_known
                   else s.process_noise_std_unknown_platform)


def measurement_noise(settings: EstimatorSettings) -> np.ndarray:
    """Return the configured Sn (6, 6): encoders rad, altimeter m, magnetometer T."""
    return np.diag(settings.measurement_noise_std)


def held_process_noise(settings: EstimatorSettings, platform_known: bool,
                       dt_s: float, held_for_s: float = 0.0, angular_accel_rad_s2: float = 0.0,
                       jerk_m_s3: float = 0.0, gyro_error_rad_s: np.ndarray | None = None,
                       accel_error_m_s2: np.ndarray | None = None) -> np.ndarray:
    """
    Return Sv for a held IMU sample over ``dt_s`` s: its values were not measured.

    ``held_for_s``: the time since the last measured sample. A held value drifts from the
    truth as the vehicle moves on, ``alpha tau`` for the gyro after ``tau`` s of hold and
    ``j tau`` for the accelerometer, ``alpha`` and ``j`` the vehicle's recent motion
    (``angular_accel_rad_s2``, ``jerk_m_s3``: :class:`tethered_ukf.plausibility.
    MotionLevel`) or at least ``imu.held_angular_accel_rad_s2`` and ``imu.held_jerk_m_s3``:
    the attitude's error ``alpha tau^2 / 2``, whose variance
    grows by ``alpha^2 tau^3 dt`` a step. A white input noise of density ``alpha
    tau^1.5`` gives that growth (the model's convention: density = per-sample std *
    sqrt(dt), the step's variance density^2 dt), and so for the velocity. A constant
    per-sample noise (the ``imu.held_*_std`` floor alone) let a 0.5 s NaN burst in gusts
    end 1.9 deg off with a sigma of 0.4 deg.

    ``gyro_error_rad_s``, ``accel_error_m_s2`` (3,): the expected error of the held value
    itself when the hold began (:class:`tethered_ukf.plausibility.StandIn`: its noise and
    lag), the same error every step of the hold: an attitude (velocity) error ``e tau``,
    whose variance grows by ``2 e^2 tau dt`` a step, the density ``e sqrt(2 tau)``. As
    white noise of the per-sample size it would grow as ``e sqrt(dt tau)``, a tenth of
    that after 0.5 s at 100 Hz.
    """
    f, std = settings.faults, np.diag(process_noise(settings, platform_known)).copy()
    # density = per-sample std * sqrt(dt) (tethered_ukf.model's noise convention)
    tau = max(float(held_for_s), 0.0)
    grow = tau ** 1.5
    jerk = max(f.held_jerk_m_s3, jerk_m_s3)
    angular = max(f.held_angular_accel_rad_s2, angular_accel_rad_s2)
    accel = np.hypot(math.hypot(f.held_accel_std_m_s2 * math.sqrt(dt_s), jerk * grow),
                     _constant_error_density(accel_error_m_s2, tau))
    gyro = np.hypot(math.hypot(f.held_gyro_std_rad_s * math.sqrt(dt_s), angular * grow),
                    _constant_error_density(gyro_error_rad_s, tau))
    std[model.NA] = np.maximum(std[model.NA], accel)
    std[model.NG] = np.maximum(std[model.NG], gyro)
    return np.diag(std)


def _constant_error_density(error: np.ndarray | None, tau_s: float) -> np.ndarray | float:
    """Return the density of a held value's constant ``error`` after ``tau_s`` s of hold."""
    if error is None:
        return 0.0
    return np.asarray(error, dtype=float) * math.sqrt(2.0 * tau_s)


def message_process_noise(settings: EstimatorSettings, imu: ImuSample,
                          known: bool) -> np.ndarray | None:
    """
    Return Sv from an IMU sample's own covariances, or None (the configured noise).

    A per-sample covariance ``C`` is the density covariance ``C / rate`` (the model's
    noise convention, as ``noise.gyro_rms_deg_s`` is converted); with the platform
    motion unknown the accelerometer block keeps the platform's density added.
    """
    accel, gyro = imu.accel_cov_m2_s4, imu.gyro_cov_rad2_s2
    if accel is None and gyro is None:
        return None
    s = settings
    sv = process_noise(settings, known)
    if accel is not None:
        extra = (s.process_noise_std_unknown_platform[model.NA] ** 2
                 - s.process_noise_std[model.NA] ** 2) if not known else np.zeros(3)
        sv[model.NA, model.NA] = np.linalg.cholesky(accel / s.rate_hz + np.diag(extra))
    if gyro is not None:
        sv[model.NG, model.NG] = np.linalg.cholesky(gyro / s.rate_hz)
    return sv


def message_measurement_noise(settings: EstimatorSettings, batch: Batch) -> np.ndarray | None:
    """Return Sn from a batch's samples' own covariances, or None (the configured)."""
    sn = None
    for _, sample in batch.samples:
        field = getattr(sample, 'field_cov_T2', None)
        variance = getattr(sample, 'variance_m2', None)
        if field is None and variance is None:
            continue
        if sn is None:
            sn = measurement_noise(settings)
        if field is not None:
            sn[model.N_MAG, model.N_MAG] = np.linalg.cholesky(field)
        else:
            sn[model.N_ALT, model.N_ALT] = math.sqrt(variance)
    return sn
