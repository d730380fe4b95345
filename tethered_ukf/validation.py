"""
Validation of raw sensor samples: shape, finiteness and physical range, one reason each.

:meth:`tethered_ukf.estimator.Estimator.add` runs the check of a sample's sensor before
anything else. A check returns None for a sample it accepts, or the reason it is
rejected (``'wrong shape'``, ``'non-finite'``, ``'out of range'``, ``'not a unit
quaternion'``), which the estimator counts per sensor and reason in
``Estimator.rejected`` instead of raising (README "Faults": bad data is counted and
reported, never fatal; the replay summary and ``/diagnostics`` show the counts). The
limits are beyond any sensor of the class (16 g, 2000 deg/s, a field of 5-500 uT, a
platform at 1000 m/s): a sample past them is a corrupt message, not a manoeuvre. The
finer judgements come after these, on samples that passed: impossible IMU changes and
stuck sensors (:mod:`tethered_ukf.plausibility`), stamps (:mod:`tethered_ukf.horizon`,
README "Timing") and innovations (:mod:`tethered_ukf.gating`).

The checks work on Python floats, not numpy: they run on every sample, where a dozen
numpy calls on a (3,) vector cost about 15 us. Imports no rclpy.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .samples import AltimeterSample, EncoderSample, ImuSample, MagnetometerSample, PlatformSample

__all__ = ['check_encoders', 'check_field', 'check_imu', 'check_platform', 'check_range']

_G0 = 9.80665
_DEG = math.pi / 180.0

#: Plausibility limits of raw samples (beyond any sensor of this class: 16 g, 2000 deg/s).
_ACCEL_LIMIT_M_S2 = 16.0 * _G0
_GYRO_LIMIT_RAD_S = 2000.0 * _DEG
_FIELD_LIMITS_T = (5e-6, 5e-4)
#: A platform faster than this (a ship, a truck: tens of m/s) is a corrupt message.
_PLATFORM_SPEED_LIMIT_M_S = 1000.0


def _finite(*values: Any) -> bool:
    return all(np.all(np.isfinite(np.asarray(v, dtype=float))) for v in values)


def _floats3(value: Any) -> list[float] | None:
    """Return the three components of a vector as floats, or None if it is not (3,)."""
    a = np.asarray(value, dtype=float)
    return a.tolist() if a.shape == (3,) else None


def check_imu(s: ImuSample) -> str | None:
    """Judge an IMU sample: accelerometer within 16 g (m/s^2), gyroscope 2000 deg/s."""
    # on floats: every IMU sample, where a dozen numpy calls on (3,) cost 15 us
    a, w = _floats3(s.accel_m_s2), _floats3(s.gyro_rad_s)
    if a is None or w is None:
        return 'wrong shape'
    if not all(map(math.isfinite, a + w)):
        return 'non-finite'
    # A component beyond the limit is out of range before its norm could overflow.
    if (max(map(abs, a)) > _ACCEL_LIMIT_M_S2 or max(map(abs, w)) > _GYRO_LIMIT_RAD_S
            or math.hypot(*a) > _ACCEL_LIMIT_M_S2
            or math.hypot(*w) > _GYRO_LIMIT_RAD_S):
        return 'out of range'
    return None


def check_encoders(s: EncoderSample) -> str | None:
    """Judge an encoder sample: ``|q1| <= pi`` and ``|q2| < pi / 2`` (rad)."""
    try:
        q1, q2 = float(s.q1_rad), float(s.q2_rad)
    except (TypeError, ValueError):
        return 'non-finite' if not _finite(s.q1_rad, s.q2_rad) else 'wrong shape'
    if not (math.isfinite(q1) and math.isfinite(q2)):
        return 'non-finite'
    if abs(q1) > math.pi or abs(q2) >= 0.5 * math.pi:
        return 'out of range'
    return None


def check_field(s: MagnetometerSample) -> str | None:
    """Judge a magnetometer sample: a field of 5 to 500 uT (T), no component beyond."""
    b = _floats3(s.field_T)
    if b is None:
        return 'wrong shape'
    if not all(map(math.isfinite, b)):
        return 'non-finite'
    if (max(map(abs, b)) > _FIELD_LIMITS_T[1]
            or not _FIELD_LIMITS_T[0] <= math.hypot(*b) <= _FIELD_LIMITS_T[1]):
        return 'out of range'
    return None


def check_range(s: AltimeterSample) -> str | None:
    """Judge an altimeter sample: a range above 0 m within the sensor's own limits (m)."""
    if math.isnan(s.range_m):
        return 'non-finite'
    # +-inf is REP-117's "no return" (too close, or nothing in range): out of range.
    if not (max(s.min_range_m, 0.0) <= s.range_m <= s.max_range_m) or s.range_m <= 0.0:
        return 'out of range'
    return None


def check_platform(s: PlatformSample) -> str | None:
    """Judge a platform sample: speed within 1000 m/s, a quaternion of norm 0.5 to 1.5."""
    v, q = np.asarray(s.velocity_enu_m_s, dtype=float), np.asarray(s.quat, dtype=float)
    if v.shape != (3,) or q.shape != (4,):
        return 'wrong shape'
    # in floats, like the other checks (every platform sample)
    vs, qs = v.tolist(), q.tolist()
    if not all(map(math.isfinite, vs + qs)):
        return 'non-finite'
    if max(map(abs, qs)) > 1.5 or not 0.5 <= math.sqrt(sum(c * c for c in qs)) <= 1.5:
        return 'not a unit quaternion'
    if max(map(abs, vs)) > _PLATFORM_SPEED_LIMIT_M_S:
        return 'out of range'
    return None
