"""
IMU vibration against the configured noise: a filter told the wrong noise is overconfident.

The filter takes the accelerometer and the gyroscope as inputs with the configured noise
(``noise.accel_density_ug_rthz``, ``noise.gyro_rms_deg_s``). On an airframe whose rotor
shakes the IMU by ten or twenty times that (config/hard_vibration.yaml: 0.85-1.22 m/s^2
rms against 0.039 per sample), the velocity and the biases are then claimed more precise
than they are (NEES 25-30 over a 50 s flight against 18 degrees of freedom) while the
innovations stay unremarkable. PX4's EKF2 reports vibration metrics for the same reason.

The measure is the per-sample noise seen by the third difference of consecutive samples,
``x[k+2] - 3 x[k+1] + 3 x[k] - x[k-1]``, whose variance is ``20 sigma^2`` for white noise
and which leaves out the vehicle's own motion up to a constant second derivative: its gain
is ``(2 sin(pi f / fs))^3``, 0.03 at 5 Hz and 3.4 at a 27 Hz rotor (100 Hz samples).
Measured over whole simulated flights (seeds 1-3, the largest value of each): rotor
vibration (config/hard_vibration.yaml) reads 34-35x, experiment 1, its gusty and its
fast-move variants 1.0-1.2x (the noise alone, drawn up to its setting: the moves do not
show); the default threshold is 3. Its mean square per axis, averaged
exponentially over ``integrity.window_s``, over 20, is the measured noise variance. The
largest axis's root over the configured per-sample noise is the ratio; above
``integrity.vibration_warn_ratio`` the estimate is flagged (WARN) with both figures.
"""

from __future__ import annotations

import math

from .samples import ImuSample

__all__ = ['VibrationMonitor']

#: Consecutive samples further apart than this many nominal periods start a new history
#: (the second difference of a smooth signal over a gap is not noise).
_MAX_SPACING = 2.5


class VibrationMonitor:
    """
    The IMU's per-sample noise, measured, against the configured (see the module notes).

    Parameters
    ----------
    accel_std_m_s2, gyro_std_rad_s
        The configured per-sample noise of the accelerometer and the gyroscope.
    rate_hz
        The nominal IMU rate.
    window_s
        Time constant of the average, s.
    warn_ratio
        Measured over configured beyond which :meth:`reason` reports; 0 turns it off.

    """

    def __init__(self, accel_std_m_s2: float, gyro_std_rad_s: float, rate_hz: float,
                 window_s: float, warn_ratio: float) -> None:
        self._std = (float(accel_std_m_s2), float(gyro_std_rad_s))
        self._period_s = 1.0 / float(rate_hz)
        self._alpha = min(1.0, self._period_s / float(window_s))
        self.warn_ratio = float(warn_ratio)
        self._history: list[tuple[float, list[float]]] = []
        #: Mean square of the third difference over 20, per axis: accel x, y, z, gyro x, y, z.
        self._ms = [0.0] * 6
        self._count = 0

    @property
    def level(self) -> tuple[float, float]:
        """Return the measured per-sample noise: accelerometer m/s^2, gyroscope rad/s."""
        return math.sqrt(max(self._ms[:3])), math.sqrt(max(self._ms[3:]))

    @property
    def ratio(self) -> float:
        """Return the larger of the two measured-over-configured ratios (0 before a window)."""
        if self._count * self._alpha < 1.0:
            return 0.0
        accel, gyro = self.level
        return max(accel / self._std[0], gyro / self._std[1])

    def add(self, sample: ImuSample) -> None:
        """Take one plausible IMU sample, in stamp order."""
        values = [*sample.accel_m_s2.tolist(), *sample.gyro_rad_s.tolist()]
        history = self._history
        if history and sample.stamp_s - history[-1][0] > _MAX_SPACING * self._period_s:
            history.clear()
        history.append((sample.stamp_s, values))
        if len(history) < 4:
            return
        (_, a), (_, b), (_, c) = history[0], history[1], history[2]
        del history[0]
        alpha, ms = self._alpha, self._ms
        for i in range(6):
            d = values[i] - 3.0 * (c[i] - b[i]) - a[i]      # x3 - 3 x2 + 3 x1 - x0
            ms[i] += alpha * (d * d / 20.0 - ms[i])
        self._count += 1

    def reason(self) -> str | None:
        """Return the warning while the vibration exceeds ``warn_ratio``, else None."""
        if not self.warn_ratio > 0.0:
            return None
        ratio = self.ratio
        if ratio <= self.warn_ratio:
            return None
        accel, gyro = self.level
        return (f'IMU vibration: accelerometer {accel:.2g} m/s^2, gyroscope '
                f'{math.degrees(gyro):.2g} deg/s per sample, {ratio:.0f}x the configured '
                'noise: the estimate may be overconfident (raise noise.accel_density_ug_rthz'
                ' and noise.gyro_rms_deg_s, or damp the IMU)')
