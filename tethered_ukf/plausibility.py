"""
Plausibility of raw samples: impossible IMU changes are held, stuck aiding sensors refused.

A gyro sample that differs from the last plausible one by more than
``imu.max_angular_accel_rad_s2`` times the time between them, or an accelerometer sample
that differs by more than ``imu.max_accel_step_m_s2``, cannot come from the vehicle: a
bit flip, a bus glitch, a saturating spike. Integrated, one +10 rad/s gyro sample turns
the attitude by 5.7 degrees in 10 ms, and the filter then spends tens of seconds
explaining it with the biases. Such a sample is replaced by a stand-in (:class:`StandIn`:
the average of the last plausible samples, at the new stamp), counted and reported, and
the filter integrates it with the larger noise of a value that was not measured
(``imu.held_gyro_std_rad_s``, ``imu.held_accel_std_m_s2`` per sample), growing with the
hold as the held value drifts from the truth at the vehicle's own recent angular
acceleration and jerk (:class:`MotionLevel`), and with the stand-in's own error, constant
over the hold (:func:`tethered_ukf.noise.held_process_noise`), so its covariance covers
the hold and the aiding sensors pull the state back afterwards (instead of the biases).

Why an average, not the last sample: a held value's noise does not average out over the
hold as a measured sample's does, it is the same error every step. The last sample of
seed 2's experiment-1 flight before a 0.5 s NaN burst read the vertical specific force
0.060 m/s^2 above the burst's mean (its noise, 0.039 m/s^2 per sample: 1.5 sigma), and
held, it left the vertical velocity 3 cm/s off (2 sigma of the filter's), the height 4 cm
off 3 s later; the mean of the ten samples before it was 0.002 m/s^2 off. An average lags
the vehicle's motion by half its window, so the window is chosen per quantity to make the
expected error least (noise / n against the motion's drift over the lag): in a calm hover
about 0.15 s for the accelerometer, whose noise is large against its jerk, and one or two
samples for the gyro. When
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

__all__ = ['ImuPlausibility', 'MotionLevel', 'StandIn', 'StuckSensor', 'stuck_value']


class _RateOfChange:
    """The mean square rate of change of a 3-vector over a baseline, averaged exponentially."""

    def __init__(self, std: float, baseline_s: float, time_constant_s: float) -> None:
        self.baseline_s = float(baseline_s)
        self.time_constant_s = float(time_constant_s)
        self.set_noise(std)
        self._recent: deque[tuple[float, list[float]]] = deque()
        self.mean_square = 0.0
        self._last_s: float | None = None

    def set_noise(self, std: float | np.ndarray) -> None:
        # the sensor noise's share: two samples' noise over the baseline, summed over the
        # three axes (one std for all, or one per axis)
        variance = np.broadcast_to(np.square(np.asarray(std, dtype=float)), (3,))
        self.noise = 2.0 * float(variance.sum()) / self.baseline_s ** 2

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

    def set_noise(self, gyro_std_rad_s: np.ndarray, accel_std_m_s2: np.ndarray) -> None:
        """Take the sensors' per-sample noise per axis (a measured one), keeping the history."""
        self._gyro.set_noise(gyro_std_rad_s)
        self._accel.set_noise(accel_std_m_s2)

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


class StandIn:
    """
    The values a held IMU sample takes: recent plausible samples averaged (module notes).

    Per quantity (gyro, accelerometer) the average is over the last ``n`` plausible
    samples, ``n`` making the expected error of the average at the last sample's instant
    least: ``sigma^2 / n + (m lag)^2``, ``sigma`` the per-sample noise, ``m`` the
    vehicle's rate of change of the quantity (:class:`MotionLevel`, at least the
    configured floor) and ``lag`` the average's lag behind the last sample. The root of
    that least value, per axis, goes with the stand-in (``ImuSample.held_*_error_*``):
    the filter adds it as an error that stays for the whole hold.

    Parameters
    ----------
    gyro_std_rad_s, accel_std_m_s2
        The sensors' per-sample noise, one for all axes or (3,) per axis.
    motion
        The vehicle's recent motion (None: none but the floors).
    angular_accel_floor_rad_s2, jerk_floor_m_s3
        The least motion assumed (``imu.held_angular_accel_rad_s2``, ``imu.held_jerk_m_s3``).
        With no noise and no motion the last sample stands in alone.

    """

    #: The longest average, s (a calm hover's best accelerometer window is 0.15 s).
    MAX_WINDOW_S = 0.25
    #: The most samples kept for it (0.25 s at 2 kHz).
    MAX_SAMPLES = 500

    def __init__(self, gyro_std_rad_s: float | np.ndarray, accel_std_m_s2: float | np.ndarray,
                 motion: MotionLevel | None = None, angular_accel_floor_rad_s2: float = 0.0,
                 jerk_floor_m_s3: float = 0.0) -> None:
        self.gyro_std_rad_s = gyro_std_rad_s
        self.accel_std_m_s2 = accel_std_m_s2
        self.motion = motion
        self.angular_accel_floor_rad_s2 = float(angular_accel_floor_rad_s2)
        self.jerk_floor_m_s3 = float(jerk_floor_m_s3)
        self._recent: deque[ImuSample] = deque(maxlen=self.MAX_SAMPLES)
        self._cached: tuple[ImuSample, tuple] | None = None

    def reset(self) -> None:
        """Forget the stream (a new time base)."""
        self._recent.clear()
        self._cached = None

    def add(self, sample: ImuSample) -> None:
        """Take one plausible measured sample, in stamp order."""
        recent = self._recent
        recent.append(sample)
        # only the window is averaged: sifting the 500 samples kept at 100 Hz (5 s) at a
        # hold's first sample took its stand-in 94 us of the tick's 150, the window's 26
        # (and arrays of the samples averaged alone) 50 us
        while sample.stamp_s - recent[0].stamp_s > self.MAX_WINDOW_S:
            recent.popleft()

    def held(self, sample: ImuSample) -> ImuSample:
        """Return the stand-in for ``sample`` (the last plausible sample must be added)."""
        last = self._recent[-1]
        cached = self._cached
        if cached is None or cached[0] is not last:
            # the same values for every sample of one hold
            cached = self._cached = (last, self._average(last))
        gyro, gyro_error, accel, accel_error = cached[1]
        return replace(last, stamp_s=sample.stamp_s, stamp_ns=sample.stamp_ns,
                       gyro_rad_s=gyro, accel_m_s2=accel, held=True,
                       held_since_s=last.stamp_s, held_gyro_error_rad_s=gyro_error,
                       held_accel_error_m_s2=accel_error, accel_cov_m2_s4=None,
                       gyro_cov_rad2_s2=None)

    def _average(self, last: ImuSample) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray]:
        t_last = last.stamp_s
        # add() keeps the window alone
        newest_first = list(reversed(self._recent))
        # the mean of the newest n (n = 1, 2, ...) and its lag behind the newest stamp,
        # shared by both quantities; only the samples averaged become arrays
        stamps = np.array([s.stamp_s for s in newest_first])
        n = np.arange(1.0, len(stamps) + 1.0)
        lag_sq = (t_last - np.cumsum(stamps) / n) ** 2
        motion = self.motion
        angular, jerk = ((0.0, 0.0) if motion is None
                         else (motion.angular_accel_rad_s2, motion.jerk_m_s3))
        out = []
        for name, std, rate in (
                ('gyro_rad_s', self.gyro_std_rad_s, max(self.angular_accel_floor_rad_s2, angular)),
                ('accel_m_s2', self.accel_std_m_s2, max(self.jerk_floor_m_s3, jerk))):
            # per axis: a measured noise (noise.adaptive) differs from axis to axis
            variance = np.broadcast_to(np.square(np.asarray(std, dtype=float)), (3,))
            error_var = variance / n[:, np.newaxis] + rate ** 2 * lag_sq[:, np.newaxis]
            k = np.argmin(error_var, axis=0)
            values = np.array([getattr(s, name) for s in newest_first[:int(k.max()) + 1]],
                              dtype=float)
            if k.min() == k.max():
                mean = values.mean(axis=0)
            else:
                mean = np.array([values[:j + 1, axis].mean() for axis, j in enumerate(k)])
            out += [mean, np.sqrt(error_var[k, np.arange(3)])]
        return tuple(out)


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
    stand_in
        What a held sample takes (default: the last plausible sample's values).

    """

    def __init__(self, max_angular_accel_rad_s2: float, max_accel_step_m_s2: float,
                 confirm: int, stand_in: StandIn | None = None) -> None:
        self.max_angular_accel_rad_s2 = float(max_angular_accel_rad_s2)
        self.max_accel_step_m_s2 = float(max_accel_step_m_s2)
        self.confirm = int(confirm)
        # without a noise and a motion level: the last plausible sample stands in
        self.stand_in = StandIn(0.0, 0.0) if stand_in is None else stand_in
        self.reset()

    def reset(self) -> None:
        """Forget the stream (a new time base)."""
        self._last: ImuSample | None = None
        self._suspects: list[ImuSample] = []
        self.stand_in.reset()

    def _accept(self, sample: ImuSample) -> None:
        self._last = sample
        self.stand_in.add(sample)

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
        Return the stand-in for ``sample`` (:class:`StandIn`), or None.

        For a sample that cannot be used at all (non-finite values): the stream stays
        continuous for up to ``max_age_s`` after the last plausible sample, instead of a gap
        that resets the filter. None when there is nothing recent to hold.
        """
        last = self._last
        if last is None or not 0.0 < sample.stamp_s - last.stamp_s <= max_age_s:
            return None
        return self.stand_in.held(sample)

    def check(self, sample: ImuSample) -> tuple[ImuSample, bool]:
        """
        Return the sample to use and whether it is the original.

        An implausible sample comes back as the stand-in (:class:`StandIn`) at its own
        stamp (and integer stamp), with False.
        """
        last = self._last
        if last is None or self._plausible(last, sample):
            self._suspects.clear()
            self._accept(sample)
            return sample, True
        suspects = self._suspects
        if suspects and not self._plausible(suspects[-1], sample):
            suspects.clear()
        suspects.append(sample)
        if len(suspects) >= self.confirm:
            suspects.clear()
            # a real change: the samples before it no longer stand for the vehicle
            self.stand_in.reset()
            self._accept(sample)
            return sample, True
        return self.stand_in.held(sample), False


class StuckSensor:
    """
    Refuse a sensor's samples while its value has not changed for too long.

    Only a sensor that changes its value from sample to sample (its noise does) can be
    judged stuck by repeating one: a quantised sensor at rest, or a noise-free simulated
    one, repeats its value legitimately. So a run of identical values is stuck only when,
    over the :data:`HISTORY` samples before the run, at least :data:`NOISY_FRACTION` of
    the samples differed from their predecessor.

    An unquantised sensor's repeated value is no new measurement even before the run is
    long enough to be called stuck: its noise would have changed it, so it is the old
    reading again (a driver republishing, or the start of a stall), and fused it would
    count the same noise twice as if it were independent. :attr:`repeated` says so of the
    sample just judged, and the estimator refuses it without a health reason (counted as
    ``repeated``, which the node's input diagnostics show); at ``stuck_s`` the run is
    reported in the health.
    Before, the first 0.25 s of a stall during a platform move were fused: the fault
    suite's stuck encoder on seed 2 held q2 3-4.4 sigma off, reported OK for 0.09 s,
    before the report came.

    Which repeats are the old reading again is told by the sensor's values, not by how
    often it repeats. A quantised sensor's noisy readings fall on the previous one's step
    by chance (a 12-bit encoder, 0.088 deg steps, with 0.15 deg of noise: 3 % of its
    samples, though noisy by the fraction above): each a new measurement, fused. Its
    changes of value are whole multiples of one quantum (:func:`_on_a_lattice`, over the
    last :data:`STEPS` changes of each component); a continuous sensor's are not, and only
    its repeats are refused (:attr:`repeated`). So too those of a driver that publishes
    faster than its sensor measures (a 50 Hz encoder read at 100 Hz repeats every other
    value, not noisy by the fraction), though such a sensor is never called stuck (a
    stall hides among its repeats); a quantised sensor's stall is, at ``stuck_s``.

    Parameters
    ----------
    stuck_s
        How long a bit-identical value is believable, s; 0 turns the check off.

    """

    #: Samples before a run of identical values that say whether the sensor is noisy.
    HISTORY = 50
    #: Fraction of them that must have changed value (a noisy, unquantised sensor).
    NOISY_FRACTION = 0.9
    #: Changes of value kept to tell a continuous sensor from a quantised one.
    STEPS = 50
    #: Fewest changes of a component for that verdict (fewer: taken as quantised).
    MIN_STEPS = 20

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
        self._steps: deque[tuple[float, ...]] = deque(maxlen=self.STEPS)
        self._continuous: bool | None = None
        #: Whether the sample just judged repeats a noisy sensor's previous value (the
        #: check on): no new measurement, stuck or not yet.
        self.repeated = False

    def stuck_for_s(self, stamp_s: float, value: np.ndarray) -> float | None:
        """
        Judge the next sample, in stamp order: how long it has been stuck, or None.

        Returns None for a believable sample, else the time its value has not changed, s.
        """
        # a tuple of floats: comparing it costs a tenth of np.array_equal (every sample)
        return self.judge(stamp_s, tuple(np.asarray(value, dtype=float).reshape(-1).tolist()))

    def judge(self, stamp_s: float, value: tuple[float, ...]) -> float | None:
        """Return :meth:`stuck_for_s` of a value given as a tuple of Python floats."""
        last = self._value
        if last is None or value != last:
            self._changed.extend([False] * min(self._run, self.HISTORY))
            self._changed.append(last is not None)
            if last is not None and len(last) == len(value):
                self._steps.append(tuple(abs(a - b) for a, b in zip(value, last)))
                self._continuous = None
            self._value, self._since_s, self._run = value, stamp_s, 0
            self.repeated = False
            return None
        if self._run == 0:        # a run starts: was the sensor changing before it?
            self._noisy = (len(self._changed) == self.HISTORY
                           and sum(self._changed) >= self.NOISY_FRACTION * self.HISTORY)
        self._run += 1
        held_s = stamp_s - self._since_s
        if self.stuck_s <= 0.0:
            self.repeated = False
            return None
        if self._noisy and held_s >= self.stuck_s:
            self.repeated = True
            return held_s
        # a quantised sensor's repeat may be a new reading on the same step: fused
        if self._continuous is None:
            self._continuous = _continuous_valued(self._steps, self.MIN_STEPS)
        self.repeated = self._continuous
        return None


#: How near whole multiples of a quantum the changes of a quantised sensor are.
LATTICE_TOLERANCE = 0.02


def _on_a_lattice(steps: list[float]) -> bool:
    """
    Whether the positive changes ``steps`` are whole multiples of one quantum.

    The quantum is taken as the smallest change, or a half or a third of it (a sensor
    that never moved by one quantum in the window). A continuous sensor's 20 or more
    changes fit none: for each, the chance of lying within :data:`LATTICE_TOLERANCE` of a
    multiple is 0.04 at most.
    """
    smallest = min(steps)
    for parts in (1, 2, 3):
        quantum = smallest / parts
        if all(abs(x / quantum - round(x / quantum)) < LATTICE_TOLERANCE for x in steps):
            return True
    return False


def _continuous_valued(steps: deque[tuple[float, ...]], min_steps: int) -> bool:
    """Whether every component's recent changes say continuous values (not quantised)."""
    if len(steps) < min_steps:
        return False
    for c in range(len(steps[0])):
        changes = [s[c] for s in steps if s[c] > 0.0]
        if len(changes) < min_steps or _on_a_lattice(changes):
            return False
    return True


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
