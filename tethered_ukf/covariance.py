"""
Input messages' own covariances (``inputs.use_message_covariance``): valid, unknown or bad.

With the option on, the measurement noise of a sample is taken from its message where the
message type has a field for it and the field is valid, as robot_localization does, and
from the configured ``noise.*`` otherwise:

* sensor_msgs/Imu: ``angular_velocity_covariance`` ((rad/s)^2) and
  ``linear_acceleration_covariance`` ((m/s^2)^2), each 3x3 row-major in the IMU's axes,
  the noise of one sample;
* sensor_msgs/MagneticField: ``magnetic_field_covariance`` (T^2), 3x3 in its axes;
* sensor_msgs/Range: ``variance`` (m^2, added to the message in ROS 2 Jazzy);
* sensor_msgs/JointState has no covariance field: the encoders always use
  ``noise.encoder_rms_deg``; nav_msgs/Odometry of the platform is an input, not a
  measurement, and its covariance is not used.

REP-145: ``-1`` in element 0 means the quantity is unknown, and an all-zero covariance
means unknown too (the message's default); both fall back to the configured noise,
silently. A covariance with a non-finite entry, an asymmetric one or one that is not
positive definite (Cholesky fails) is *rejected*: the configured noise is used, and the
converter counts it and warns once per sensor (``tethered_ukf/mounting.py``). A valid
covariance is rotated into base_link with the sensor's mounting (``R C R^T``) and carried
in the sample; the estimator builds that fusion's noise factor from it
(:mod:`tethered_ukf.noise`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ['INVALID', 'UNKNOWN', 'VALID', 'check_covariance', 'check_variance']

#: Outcomes of a check.
VALID, UNKNOWN, INVALID = 'valid', 'unknown', 'invalid'
#: Relative asymmetry tolerated (a float32 or rounded driver's matrix).
_SYMMETRY_RTOL = 1e-6


def check_covariance(values: Any) -> tuple[str, np.ndarray | None]:
    """
    Judge a 3x3 covariance field of a message.

    Parameters
    ----------
    values
        9 entries (row-major) or a (3, 3) matrix.

    Returns
    -------
    tuple
        ``(VALID, the (3, 3) matrix)``, ``(UNKNOWN, None)`` for ``-1`` in element 0 or
        all zeros (REP-145), ``(INVALID, None)`` for a non-finite, asymmetric or
        non-positive-definite matrix.

    """
    c = np.asarray(values, dtype=float).reshape(3, 3)
    first = c[0, 0]
    if first == -1.0 or not np.any(c):
        return UNKNOWN, None
    if not np.all(np.isfinite(c)):
        return INVALID, None
    scale = float(np.max(np.abs(c)))
    if np.max(np.abs(c - c.T)) > _SYMMETRY_RTOL * scale:
        return INVALID, None
    c = 0.5 * (c + c.T)
    try:
        np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        return INVALID, None
    return VALID, c


def check_variance(value: float) -> tuple[str, float | None]:
    """
    Judge a scalar variance field (sensor_msgs/Range ``variance``, m^2).

    Returns
    -------
    tuple
        ``(VALID, value)`` for a positive finite number; ``(UNKNOWN, None)`` for 0 or -1
        (the message's default, REP-145's marker); ``(INVALID, None)`` otherwise.

    """
    v = float(value)
    if v == 0.0 or v == -1.0:
        return UNKNOWN, None
    if not np.isfinite(v) or v < 0.0:
        return INVALID, None
    return VALID, v
