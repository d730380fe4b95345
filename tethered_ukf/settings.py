"""
The estimator's settings in SI units, converted from the validated ``estimator.yaml`` values.

:class:`EstimatorSettings` is what :class:`tethered_ukf.estimator.Estimator` runs on
(the model's geometry, the noise of the process and of each measurement, the initial
standard deviations, the SR-UKF scaling, the timing of the fusion horizon, the sensor
switches), and :class:`FaultSettings` its fault handling (``gating.*``, ``imu.*``,
``limits.*``, ``integrity.*``, ``stuck.*``). Both are built with ``from_parameters``
from the parameter values that :mod:`tethered_ukf.config` validated, converting the
paper's units (deg, ug/sqrt(Hz), uT) to SI; :meth:`EstimatorSettings.load` reads a
parameter file. The parameters, their units and ranges: README "Parameters"
(``estimator_node``); the files and how they are layered: README "Configuration"; the
fault handling they configure: README "Faults". ``tethered_ukf.estimator`` re-exports
both classes, the name most callers use. Imports no rclpy.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
import math
import os
from typing import Any

import numpy as np

from . import model
from .config import ESTIMATOR_PARAMS, load_parameters
from .magnetic import earth_field_enu

__all__ = ['AIDING', 'EstimatorSettings', 'FaultSettings']

_G0 = 9.80665
_DEG = math.pi / 180.0

#: The aiding sensors, in the order their settings are listed.
AIDING = ('encoders', 'altimeter', 'magnetometer')


@dataclass(frozen=True)
class FaultSettings:
    """
    Fault handling (``gating.*``, ``imu.*``, ``limits.*``, ``integrity.*``), SI units.

    Attributes
    ----------
    nis_gate, reset_after_s
        Sensor -> chi^2 gate of its NIS (0: off) and lock-out time before a reset, s.
    max_angular_accel_rad_s2, max_accel_step_m_s2, implausible_confirm
        IMU plausibility (:mod:`tethered_ukf.plausibility`).
    held_gyro_std_rad_s, held_accel_std_m_s2
        Per-sample noise of a held IMU sample (one that stands in for an unusable one).
    held_angular_accel_rad_s2, held_jerk_m_s3
        The least a held value drifts from the truth by (:func:`tethered_ukf.noise.
        held_process_noise`; the vehicle's measured motion where larger).
    bias_limits
        (9,) largest accelerometer (m/s^2), gyroscope (rad/s), magnetometer (T) biases.
    window_s, nis_warn, nis_error, stale_s
        The integrity monitor (:mod:`tethered_ukf.integrity`).
    stuck_s
        Sensor -> how long a bit-identical value is believable, s (0: not checked;
        :class:`tethered_ukf.plausibility.StuckSensor`).
    vibration_warn_ratio
        IMU noise measured over configured beyond which the estimate is flagged (0: off;
        :mod:`tethered_ukf.vibration_monitor`).

    """

    nis_gate: Mapping[str, float] = field(default_factory=lambda: dict.fromkeys(AIDING, 25.0))
    reset_after_s: Mapping[str, float] = field(default_factory=lambda: {
        'encoders': 5.0, 'altimeter': 5.0, 'magnetometer': 10.0})
    max_angular_accel_rad_s2: float = 300.0
    max_accel_step_m_s2: float = 30.0
    implausible_confirm: int = 5
    held_gyro_std_rad_s: float = 0.01
    held_accel_std_m_s2: float = 0.1
    held_angular_accel_rad_s2: float = 0.05
    held_jerk_m_s3: float = 0.1
    bias_limits: np.ndarray = field(default_factory=lambda: np.concatenate((
        np.full(3, 0.5), np.full(3, 5.0 * _DEG), np.full(3, 20e-6))))
    window_s: float = 1.0
    nis_warn: float = 3.0
    nis_error: float = 10.0
    stale_s: Mapping[str, float] = field(default_factory=lambda: {
        'encoders': 0.5, 'altimeter': 1.0, 'magnetometer': 1.0})
    stuck_s: Mapping[str, float] = field(default_factory=lambda: {
        'encoders': 0.25, 'altimeter': 0.0, 'magnetometer': 1.0})
    vibration_warn_ratio: float = 3.0

    @classmethod
    def from_parameters(cls, v: Mapping[str, Any]) -> FaultSettings:
        """Convert validated parameter values (paper units) to SI settings."""
        return cls(
            nis_gate={s: v[f'gating.{s}_nis_gate'] for s in AIDING},
            reset_after_s={s: v[f'gating.{s}_reset_after_s'] for s in AIDING},
            max_angular_accel_rad_s2=v['imu.max_angular_accel_rad_s2'],
            max_accel_step_m_s2=v['imu.max_accel_step_m_s2'],
            implausible_confirm=v['imu.implausible_confirm'],
            held_gyro_std_rad_s=v['imu.held_gyro_std_rad_s'],
            held_accel_std_m_s2=v['imu.held_accel_std_m_s2'],
            held_angular_accel_rad_s2=v['imu.held_angular_accel_rad_s2'],
            held_jerk_m_s3=v['imu.held_jerk_m_s3'],
            bias_limits=np.concatenate((np.full(3, v['limits.accel_bias_m_s2']),
                                        np.full(3, v['limits.gyro_bias_deg_s'] * _DEG),
                                        np.full(3, v['limits.mag_bias_ut'] * 1e-6))),
            window_s=v['integrity.window_s'], nis_warn=v['integrity.nis_warn'],
            nis_error=v['integrity.nis_error'],
            stale_s={s: v[f'integrity.{s}_stale_s'] for s in AIDING},
            stuck_s={s: v[f'stuck.{s}_s'] for s in AIDING},
            vibration_warn_ratio=v['integrity.vibration_warn_ratio'])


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
    fusion_lag_s, stamp_offsets_s, max_stamp_lead_s
        The fusion horizon's lag behind the newest IMU sample, the offset added to each
        aiding sensor's stamps, and how far ahead of the IMU a stamp may be
        (:mod:`tethered_ukf.horizon`).
    initialising_s
        How long after an initialisation the estimates are flagged as initialising.
    switched_off
        The aiding sensors not to use (``use_mag``, ``use_altimeter`` false): their samples
        are ignored, uncounted as rejections, and nothing waits for them or misses them.
    initial_yaw_rad, initial_tether_length_m
        Where the heading and q3 start without the magnetometer or the altimeter.
    adaptive_noise, adaptive_window_samples, adaptive_min_samples, adaptive_ratio
        The noise measured from the streams (``noise.adaptive*``,
        :mod:`tethered_ukf.noise_estimation`): on, its window and the samples it needs, and
        the clamp (smallest, largest) relative to the configured std.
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
    fusion_lag_s: float = 0.05
    stamp_offsets_s: Mapping[str, float] = field(default_factory=dict)
    max_stamp_lead_s: float = 5.0
    initialising_s: float = 3.0
    faults: FaultSettings = field(default_factory=lambda: FaultSettings())
    switched_off: frozenset[str] = frozenset()
    initial_yaw_rad: float = 0.0
    initial_tether_length_m: float = 10.0
    start_window_samples: int = 1
    start_acceleration_m_s2: float = 0.0
    rest_variance_ratio: float = 0.0
    rest_velocity_m_s: float = 0.5
    rest_acceleration_m_s2: float = 0.01
    replay_window: bool = False
    adaptive_noise: bool = False
    adaptive_window_samples: int = 1000
    adaptive_min_samples: int = 100
    adaptive_ratio: tuple[float, float] = (0.1, 30.0)
    parameters: Mapping[str, Any] = field(default_factory=dict)
    kernel: str = 'auto'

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
                   max_imu_gap_s=v['max_imu_gap_s'], fusion_lag_s=v['timing.fusion_lag_s'],
                   stamp_offsets_s={s: v[f'timing.{s}_stamp_offset_s'] for s in
                                    ('encoders', 'magnetometer', 'altimeter', 'platform')},
                   max_stamp_lead_s=v['timing.max_stamp_lead_s'],
                   initialising_s=v['initialising_s'], faults=FaultSettings.from_parameters(v),
                   switched_off=frozenset(name for name, used in (
                       ('magnetometer', v['use_mag']), ('altimeter', v['use_altimeter']))
                       if not used),
                   initial_yaw_rad=v['without_mag.initial_yaw_deg'] * _DEG,
                   initial_tether_length_m=v['without_altimeter.initial_tether_length_m'],
                   start_window_samples=max(1, round(v['initial.accel_window_s'] * rate)),
                   start_acceleration_m_s2=v['initial.acceleration_m_s2'],
                   rest_variance_ratio=v['initial.rest_variance_ratio'],
                   rest_velocity_m_s=v['initial.rest_velocity_m_s'],
                   rest_acceleration_m_s2=v['initial.rest_acceleration_m_s2'],
                   replay_window=v['initial.replay_window'],
                   adaptive_noise=v['noise.adaptive'],
                   adaptive_window_samples=v['noise.adaptive_window_samples'],
                   adaptive_min_samples=v['noise.adaptive_min_samples'],
                   adaptive_ratio=(v['noise.adaptive_min_ratio'], v['noise.adaptive_max_ratio']),
                   parameters=dict(values), kernel=v['ukf.kernel'])

    @classmethod
    def load(cls, path: str | os.PathLike | None = None,
             overrides: Mapping[str, Any] | None = None,
             overrides_where: str | None = None) -> EstimatorSettings:
        """Read a parameter file (None: the built-in defaults), apply overrides, convert."""
        return cls.from_parameters(load_parameters(ESTIMATOR_PARAMS, path, 'estimator_node',
                                                   overrides, overrides_where))
