"""
Timestamped sensor samples: what the estimator is fed, in SI units and package frames.

The ROS nodes and the bag reader convert messages to these at the boundary (ROS ``x, y,
z, w`` quaternions become scalar-first here), so the estimator never sees a message type.
Stamps are seconds of the data's own clock (header stamps), as floats.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ['AltimeterSample', 'EncoderSample', 'ImuSample', 'MagnetometerSample',
           'PlatformSample', 'Sample']


@dataclass(frozen=True)
class ImuSample:
    """
    Accelerometer specific force (m/s^2, FLU, +g up at rest) and body rate (rad/s).

    ``stamp_ns`` is the message's exact integer stamp when there is one: the estimates
    propagated to this sample carry it, since float seconds of a Unix time are only good
    to a quarter of a microsecond. ``held`` marks a stand-in for a sample that could not
    be used (:mod:`tethered_ukf.plausibility`): the recent plausible values' average at its
    stamp, the last of them measured at ``held_since_s``; ``held_gyro_error_rad_s`` and
    ``held_accel_error_m_s2`` the expected error of that average per axis (its noise and
    its lag behind the last sample: :class:`tethered_ukf.plausibility.StandIn`).
    ``accel_cov_m2_s4`` and ``gyro_cov_rad2_s2`` are the message's own per-sample noise
    covariances (3x3, base_link axes) when ``inputs.use_message_covariance`` is on and the
    message's are valid (:mod:`tethered_ukf.covariance`); None: the configured noise.
    """

    stamp_s: float
    accel_m_s2: np.ndarray
    gyro_rad_s: np.ndarray
    stamp_ns: int | None = None
    held: bool = False
    held_since_s: float | None = None
    held_gyro_error_rad_s: np.ndarray | None = None
    held_accel_error_m_s2: np.ndarray | None = None
    accel_cov_m2_s4: np.ndarray | None = None
    gyro_cov_rad2_s2: np.ndarray | None = None


@dataclass(frozen=True)
class EncoderSample:
    """Tether joint angles q1, q2 (rad), paper eqs. 47-48."""

    stamp_s: float
    q1_rad: float
    q2_rad: float


@dataclass(frozen=True)
class MagnetometerSample:
    """
    Magnetic field in the body frame, Tesla (paper eq. 51).

    ``field_cov_T2``: the message's noise covariance (3x3, base_link axes, T^2) when used
    and valid, else None (the configured noise).
    """

    stamp_s: float
    field_T: np.ndarray
    field_cov_T2: np.ndarray | None = None


@dataclass(frozen=True)
class AltimeterSample:
    """
    Radar altimeter range q_alt (m), paper eq. 50.

    ``min_range_m``/``max_range_m`` are the sensor's limits (sensor_msgs/Range); a range
    outside them is a no-return and is rejected. ``variance_m2``: the message's variance
    when used and valid, else None (the configured noise).
    """

    stamp_s: float
    range_m: float
    min_range_m: float = 0.0
    max_range_m: float = float('inf')
    variance_m2: float | None = None


@dataclass(frozen=True)
class PlatformSample:
    """Platform velocity (ENU, m/s) and attitude qS (scalar-first, S to N)."""

    stamp_s: float
    velocity_enu_m_s: np.ndarray
    quat: np.ndarray


Sample = ImuSample | EncoderSample | MagnetometerSample | AltimeterSample | PlatformSample
