"""
IMU plausibility: a sample that implies a physically impossible change is held, not integrated.

A gyro sample that differs from the last plausible one by more than
``imu.max_angular_accel_rad_s2`` times the time between them, or an accelerometer sample
that differs by more than ``imu.max_accel_step_m_s2``, cannot come from the vehicle: a
bit flip, a bus glitch, a saturating spike. Integrated, one +10 rad/s gyro sample turns
the attitude by 5.7 degrees in 10 ms, and the filter then spends tens of seconds
explaining it with the biases. Such a sample is replaced by the last plausible one (a
zero-order hold at the new stamp), counted and reported. When
``imu.implausible_confirm`` consecutive samples are all implausible against the last
plausible one but agree with each other, the change is real (a hard landing, a mounting
shock) and they are accepted from then on. A sample with non-finite values is held the
same way for up to ``max_imu_gap_s`` (a burst of NaNs is no outage to reset for).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .samples import ImuSample

__all__ = ['ImuPlausibility']


class ImuPlausibility:
    """
    The plausibility check of consecutive IMU samples (see the module notes).

    Parameters
    ----------
    max_angular_accel_rad_s2
        Largest believable change of the body rate per second.
    max_accel_step_m_s2
        Largest believable change of the specific force between two samples.
    confirm
        Consecutive mutually consistent implausible samples that are accepted as real.

    """

    def __init__(self, max_angular_accel_rad_s2: float, max_accel_step_m_s2: float,
                 confirm: int) -> None:
        self.max_angular_accel_rad_s2 = float(max_angular_accel_rad_s2)
        self.max_accel_step_m_s2 = float(max_accel_step_m_s2)
        self.confirm = int(confirm)
        self.reset()

    def reset(self) -> None:
        """Forget the stream (a new time base)."""
        self._last: ImuSample | None = None
        self._suspects: list[ImuSample] = []

    def _plausible(self, reference: ImuSample, sample: ImuSample) -> bool:
        dt = max(sample.stamp_s - reference.stamp_s, 1e-6)
        dw = np.linalg.norm(np.asarray(sample.gyro_rad_s) - np.asarray(reference.gyro_rad_s))
        da = np.linalg.norm(np.asarray(sample.accel_m_s2) - np.asarray(reference.accel_m_s2))
        return dw <= self.max_angular_accel_rad_s2 * dt and da <= self.max_accel_step_m_s2

    def hold(self, sample: ImuSample, max_age_s: float) -> ImuSample | None:
        """
        Return the last plausible sample's values at ``sample``'s stamp, or None.

        For a sample that cannot be used at all (non-finite values): the stream stays
        continuous for up to ``max_age_s`` after the last plausible sample, instead of a gap
        that resets the filter. None when there is nothing recent to hold.
        """
        last = self._last
        if last is None or not 0.0 < sample.stamp_s - last.stamp_s <= max_age_s:
            return None
        return replace(last, stamp_s=sample.stamp_s, stamp_ns=sample.stamp_ns)

    def check(self, sample: ImuSample) -> tuple[ImuSample, bool]:
        """
        Return the sample to use and whether it is the original.

        An implausible sample comes back as the last plausible one's values at its own
        stamp (and integer stamp), with False.
        """
        last = self._last
        if last is None or self._plausible(last, sample):
            self._suspects.clear()
            self._last = sample
            return sample, True
        suspects = self._suspects
        if suspects and not self._plausible(suspects[-1], sample):
            suspects.clear()
        suspects.append(sample)
        if len(suspects) >= self.confirm:
            suspects.clear()
            self._last = sample
            return sample, True
        return replace(last, stamp_s=sample.stamp_s, stamp_ns=sample.stamp_ns), False
