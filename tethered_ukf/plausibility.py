"""
Plausibility of raw samples: impossible IMU changes are held, stuck aiding sensors refused.

A gyro sample that differs from the last plausible one by more than
``imu.max_angular_accel_rad_s2`` times the time between them, or an accelerometer sample
that differs by more than ``imu.max_accel_step_m_s2``, cannot come from the vehicle: a
bit flip, a bus glitch, a saturating spike. Integrated, one +10 rad/s gyro sample turns
the attitude by 5.7 degrees in 10 ms, and the filter then spends tens of seconds
explaining it with the biases. Such a sample is replaced by the last plausible one (a
zero-order hold at the new stamp), counted and reported, and the filter integrates it
with the larger noise of a value that was not measured (``imu.held_gyro_std_rad_s``,
``imu.held_accel_std_m_s2`` per sample), growing with the hold as the held value drifts
from the truth at the vehicle's own recent angular acceleration and jerk
(:class:`MotionLevel`, :func:`tethered_ukf.noise.held_process_noise`), so its covariance
covers the hold and the aiding sensors pull the state back afterwards (instead of the
biases). When
``imu.implausible_confirm`` consecutive samples are all implausible against the last
plausible one but agree with each other, the change is real (a hard landing, a mounting
shock) and they are accepted from then on. A sample with non-finite values is held the
same way for up to ``max_imu_gap_s`` (a burst of NaNs is no outage to reset for).

A stuck aiding sensor (a frozen driver republishing its last reading, an encoder whose
counter stopped, a cable fault latching the bus value) repeats its value exactly, sample
after sample, while its noise alone would change it every sample. The filter cannot tell
it from the truth by its innovations: it follows it (three degrees of tether angle in a
5 s platform move, reported OK). :class:`StuckSensor` refuses a sensor's samples once
its value has been bit-identical for ``stuck.<sensor>_s``; the first sample that differs
is fused again. A quantised sensor at rest repeats its value too, and so does a noise-free
simulated one: only a sensor whose value changed from sample to sample before the run is
judged (a quantised sensor that sticks is not detected). The time is a parameter per
sensor, 0 turns the check off (the altimeter's default: a radar altimeter at hover reads
the same centimetre for seconds).
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace
import math

import numpy as np

from .samples import ImuSample, Sample

__all__ = ['ImuPlausibility', 'MotionLevel', 'StuckSensor', 'stuck_value']


class _RateOfChange:
    """The mean square rate of change of a 3-vector over a baseline, averaged exponentially."""

    def __init__(self, std: float, baseline_s: float, time_constant_s: float) -> None:
        self.baseline_s = float(baseline_s)
        self.time_constant_s = float(time_constant_s)
        # the sensor noise's share: two samples' noise over the baseline, three axes
        self.noise = 6.0 * float(std) ** 2 / self.baseline_s ** 2
        self._recent: deque[tuple[float, list[float]]] = deque()
        self.mean_square = 0.0
        self._last_s: float | None = None

    def add(self, t: float, values: list[float]) -> None:
        recent = self._recent
        recent.append((t, values))
        while len(recent) > 1 and t - recent[1][0] >= self.baseline_s - 1e-9:
            recent.popleft()
        t0, old = recent[0]
        span = t - t0
        if span > 2.0 * self.baseline_s:              # a gap: start again
            recent.clear()
            recent.append((t, values))
            return
        if span < 0.5 * self.baseline_s:
            return
        value = sum((values[i] - old[i]) ** 2 for i in range(3)) / span ** 2
        if self._last_s is None:
            self.mean_square = value
        else:
            self.mean_square += min(1.0, (t - self._last_s) / self.time_constant_s) * (
                value - self.mean_square)
        self._last_s = t

    @property
    def rms_per_axis(self) -> float:
        return math.sqrt(max(self.mean_square - self.noise, 0.0) / 3.0)


class MotionLevel:
    """
    How lively the vehicle has been: its recent angular acceleration and jerk.

    A held IMU value drifts from the truth as fast as the vehicle moves on
    (:func:`tethered_ukf.noise.held_process_noise`): a calm hover barely, a hover in gusts
    by 0.2 rad/s^2 and 0.7 m/s^3 (rms per axis, config/hard_gusts.yaml). The rate of change
    of the gyro over ``0.1 s`` and of the accelerometer over ``0.5 s`` (its noise is 45
    times the gyro's in these units: a longer baseline), squared, summed over the axes,
    averaged exponentially over ``time_constant_s``, less what the sensors' own noise puts
    in (``2 sigma^2 / baseline^2`` an axis), is the motion's mean square, per axis.

    Parameters
    ----------
    gyro_std_rad_s, accel_std_m_s2
        The sensors' per-sample noise.
    time_constant_s
        The average's time constant, s.

    """

    def __init__(self, gyro_std_rad_s: float, accel_std_m_s2: float,
                 time_constant_s: float = 2.0) -> None:
        self._gyro = _RateOfChange(gyro_std_rad_s, 0.1, time_constant_s)
        self._accel = _RateOfChange(accel_std_m_s2, 0.5, time_constant_s)

    def add(self, sample: ImuSample) -> None:
        """Take one measured IMU sample, in stamp order."""
        t = sample.stamp_s
        self._gyro.add(t, sample.gyro_rad_s.tolist())
        self._accel.add(t, sample.accel_m_s2.tolist())

    @property
    def angular_accel_rad_s2(self) -> float:
        """Return the recent rms angular acceleration per axis (noise removed), rad/s^2."""
        return self._gyro.rms_per_axis

    @property
    def jerk_m_s3(self) -> float:
        """Return the recent rms jerk of the specific force per axis (noise removed), m/s^3."""
        return self._accel.rms_per_axis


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
        # in floats (every IMU sample: numpy's norm on (3,) costs ten times the arithmetic)
        w1, w0 = np.asarray(sample.gyro_rad_s).tolist(), np.asarray(reference.gyro_rad_s).tolist()
        a1, a0 = np.asarray(sample.accel_m_s2).tolist(), np.asarray(reference.accel_m_s2).tolist()
        dw = math.hypot(w1[0] - w0[0], w1[1] - w0[1], w1[2] - w0[2])
        da = math.hypot(a1[0] - a0[0], a1[1] - a0[1], a1[2] - a0[2])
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
        return replace(last, stamp_s=sample.stamp_s, stamp_ns=sample.stamp_ns, held=True,
                       held_since_s=last.stamp_s)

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
        return replace(last, stamp_s=sample.stamp_s, stamp_ns=sample.stamp_ns,
                       held=True, held_since_s=last.stamp_s), False


class StuckSensor:
    """
    Refuse a sensor's samples while its value has not changed for too long.

    Only a sensor that changes its value from sample to sample (its noise does) can be
    judged stuck by repeating one: a quantised sensor at rest, or a noise-free simulated
    one, repeats its value legitimately. So a run of identical values is stuck only when,
    over the :data:`HISTORY` samples before the run, at least :data:`NOISY_FRACTION` of
    the samples differed from their predecessor.

    Parameters
    ----------
    stuck_s
        How long a bit-identical value is believable, s; 0 turns the check off.

    """

    #: Samples before a run of identical values that say whether the sensor is noisy.
    HISTORY = 50
    #: Fraction of them that must have changed value (a noisy, unquantised sensor).
    NOISY_FRACTION = 0.9

    def __init__(self, stuck_s: float) -> None:
        self.stuck_s = float(stuck_s)
        self.reset()

    def reset(self) -> None:
        """Forget the stream (a new time base)."""
        self._value: tuple[float, ...] | None = None
        self._since_s = 0.0
        self._run = 0
        self._changed: deque[bool] = deque(maxlen=self.HISTORY)
        self._noisy = False

    def stuck_for_s(self, stamp_s: float, value: np.ndarray) -> float | None:
        """
        Judge the next sample, in stamp order: how long it has been stuck, or None.

        Returns None for a believable sample, else the time its value has not changed, s.
        """
        # a tuple of floats: comparing it costs a tenth of np.array_equal (every sample)
        return self.judge(stamp_s, tuple(np.asarray(value, dtype=float).reshape(-1).tolist()))

    def judge(self, stamp_s: float, value: tuple[float, ...]) -> float | None:
        """Return :meth:`stuck_for_s` of a value given as a tuple of Python floats."""
        if self._value is None or value != self._value:
            self._changed.extend([False] * min(self._run, self.HISTORY))
            self._changed.append(self._value is not None)
            self._value, self._since_s, self._run = value, stamp_s, 0
            return None
        if self._run == 0:        # a run starts: was the sensor changing before it?
            self._noisy = (len(self._changed) == self.HISTORY
                           and sum(self._changed) >= self.NOISY_FRACTION * self.HISTORY)
        self._run += 1
        held_s = stamp_s - self._since_s
        if self.stuck_s > 0.0 and self._noisy and held_s >= self.stuck_s:
            return held_s
        return None


def stuck_value(sensor: str, sample: Sample) -> tuple[float, ...]:
    """
    Return an aiding sample's value as the stuck test compares it: Python floats.

    The encoders' two angles, the magnetometer's three components, the altimeter's range;
    what :meth:`~tethered_ukf.plausibility.StuckSensor.stuck_for_s` makes of the sample's
    arrays, without its numpy round trip (every sample).
    """
    if sensor == 'encoders':
        return (float(sample.q1_rad), float(sample.q2_rad))
    if sensor == 'magnetometer':
        return tuple(np.asarray(sample.field_T, dtype=float).reshape(-1).tolist())
    return (float(sample.range_m),)
