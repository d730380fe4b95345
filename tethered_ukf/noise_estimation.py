"""
Online estimates of the sensors' white noise, from the second differences of their samples.

Data sheets give a sensor's noise as a typical or largest value; the part on the aircraft
is often quieter (the paper's own simulation draws each noise std uniformly in
``(0, sigma]``), sometimes noisier (vibration). A filter that assumes too much noise
weighs its measurements too little; one that assumes too little is overconfident.
:class:`NoiseEstimates` measures each channel's noise from the stream itself, without the
filter (so a filter error cannot feed back into its own noise):

For samples ``x_k = s(t_k) + n_k`` at a constant spacing ``T``, ``s`` smooth and ``n``
white with std ``sigma``, the second difference
``d_k = x_{k+1} - 2 x_k + x_{k-1} = s''(t_k) T^2 + (n_{k+1} - 2 n_k + n_{k-1})`` has the
variance ``6 sigma^2 + (s'' T^2)^2``. At this vehicle's rates the signal term is small (at
100 Hz an angular acceleration changing by 10 rad/s^3 adds 1e-3 rad/s to a gyro's
difference, against 0.05 deg/s = 8.7e-4 rad/s of noise; it can only make the estimate
larger, the safe side). A triplet is used only when its two spacings agree within
:data:`SPACING_TOLERANCE` (a gap or a dropped sample breaks it), and the estimate is the
mean of the squared differences over a window with its largest :data:`TRIM` share left
out (a spike, a step: a handful of huge differences), corrected for that trimming under a
Gaussian (:data:`TRIM_CORRECTION`). A quantised sensor at rest, half of whose differences
are 0, still gets about its quantisation noise (a median would give 0), down to a noise
of about 0.4 quantisation steps; below that the clamp's floor holds it.

The filter takes each estimate clamped to ``[min_ratio, max_ratio]`` times the configured
``noise.*`` (``adaptive_noise.*`` in the configuration; README "The filter"). Imports no
rclpy.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
import dataclasses
import math
from typing import Any

import numpy as np
from scipy import stats

from . import model
from .samples import AltimeterSample, EncoderSample, ImuSample, MagnetometerSample
from .settings import EstimatorSettings

__all__ = ['ChannelNoise', 'NoiseEstimates', 'SPACING_TOLERANCE', 'TRIM', 'TRIM_CORRECTION']

#: Largest relative difference of a triplet's two spacings.
SPACING_TOLERANCE = 0.1
#: Share of the largest squared differences left out of the mean.
TRIM = 0.1
_G0 = 9.80665      # the unit g of ug/sqrt(Hz) (config.py's noise.accel_density_ug_rthz)


def _trim_correction(trim: float) -> float:
    """Return E[z^2 | |z| <= a] for a standard normal z, P(|z| > a) = ``trim``."""
    a = float(stats.norm.isf(trim / 2.0))
    kept = 1.0 - trim
    # E[z^2; |z| <= a] = P(|z| <= a) - 2 a phi(a)
    return (kept - 2.0 * a * float(stats.norm.pdf(a))) / kept


#: The trimmed mean of squares of a Gaussian over its variance.
TRIM_CORRECTION = _trim_correction(TRIM)


class ChannelNoise:
    """
    The white-noise std of one sensor's channels, from a window of second differences.

    Parameters
    ----------
    channels
        Values per sample.
    window
        Second differences kept (the newest).
    min_samples
        Second differences needed before :meth:`std` answers (at most ``window``).

    """

    def __init__(self, channels: int, window: int, min_samples: int) -> None:
        if window < 3:
            raise ValueError(f'a noise window needs 3 or more samples, got {window}')
        self._squares = np.zeros((int(window), int(channels)))
        self._count = 0
        self._next = 0
        self.min_samples = max(min(int(min_samples), int(window)), 3)
        self._last: list[tuple[float, np.ndarray]] = []

    @property
    def count(self) -> int:
        """Return the second differences in the window."""
        return self._count

    def add(self, stamp_s: float, values: Sequence[float] | np.ndarray) -> None:
        """Take one sample (stamps increasing; a non-finite value breaks the run)."""
        x = np.asarray(values, dtype=float)
        last = self._last
        if not np.all(np.isfinite(x)) or (last and stamp_s <= last[-1][0]):
            last.clear()
            return
        last.append((float(stamp_s), x))
        if len(last) < 3:
            return
        (t0, x0), (t1, x1), (t2, x2) = last[-3:]
        del last[0]
        h0, h1 = t1 - t0, t2 - t1
        if abs(h1 - h0) > SPACING_TOLERANCE * max(h0, h1):
            return
        self._squares[self._next] = (x2 - 2.0 * x1 + x0) ** 2
        self._next = (self._next + 1) % len(self._squares)
        self._count = min(self._count + 1, len(self._squares))

    def std(self) -> np.ndarray | None:
        """Return the noise std of each channel (the values' units), or None (too few yet)."""
        n = self._count
        if n < self.min_samples:
            return None
        squares = self._squares[:n]
        kept = max(int(round((1.0 - TRIM) * n)), 1)
        smallest = np.partition(squares, kept - 1, axis=0)[:kept]
        return np.sqrt(smallest.mean(axis=0) / (6.0 * TRIM_CORRECTION))

    def clear(self) -> None:
        """Forget everything (a new sensor, a new time base)."""
        self._count = self._next = 0
        self._last.clear()


class NoiseEstimates:
    """
    The estimated noise of the IMU and of the aiding sensors, as the filter's std arrays.

    Parameters
    ----------
    process_std
        (15,) the configured process noise std (densities: :mod:`tethered_ukf.model`).
    measurement_std
        (6,) the configured measurement noise std: encoders rad, altimeter m,
        magnetometer T.
    rate_hz
        The IMU rate (a sample's std over the root of the rate is the density).
    window, min_samples
        Second differences each sensor's estimate uses (the newest), and how many it
        needs before it replaces the configured std.
    min_ratio, max_ratio
        The clamp of each estimate, relative to the configured std.

    """

    def __init__(self, process_std: np.ndarray, measurement_std: np.ndarray, rate_hz: float,
                 window: int, min_samples: int, min_ratio: float, max_ratio: float) -> None:
        self.configured_process = np.array(process_std, dtype=float)
        self.configured_measurement = np.array(measurement_std, dtype=float)
        self.rate_hz = float(rate_hz)
        self.min_ratio, self.max_ratio = float(min_ratio), float(max_ratio)
        self.imu = ChannelNoise(6, window, min_samples)  # accelerometer m/s^2, gyro rad/s
        self.aiding = {'encoders': ChannelNoise(2, window, min_samples),
                       'altimeter': ChannelNoise(1, window, min_samples),
                       'magnetometer': ChannelNoise(3, window, min_samples)}
        self._since_update = 0

    @classmethod
    def from_settings(cls, settings: EstimatorSettings) -> NoiseEstimates:
        """Make the estimates of ``settings.adaptive_*`` about its configured noise."""
        s = settings
        return cls(s.process_noise_std, s.measurement_noise_std, s.rate_hz,
                   s.adaptive_window_samples, s.adaptive_min_samples, *s.adaptive_ratio)

    def take(self, imu: ImuSample, aiding: Iterable[tuple[str, Any]]) -> bool:
        """
        Take one filter step's samples; return whether a new estimate is due.

        ``imu`` is skipped when held (its values were not measured). Due once per second
        of IMU samples: the estimates move slowly, and the filter's noise is set then.
        """
        if not imu.held:
            self.add_imu(imu.stamp_s, imu.accel_m_s2, imu.gyro_rad_s)
        for sensor, sample in aiding:
            if isinstance(sample, EncoderSample):
                self.add(sensor, sample.stamp_s, (sample.q1_rad, sample.q2_rad))
            elif isinstance(sample, AltimeterSample):
                self.add(sensor, sample.stamp_s, (sample.range_m,))
            elif isinstance(sample, MagnetometerSample):
                self.add(sensor, sample.stamp_s, sample.field_T)
        self._since_update += 1
        if self._since_update < self.rate_hz:
            return False
        self._since_update = 0
        return True

    def settings_for(self, settings: EstimatorSettings) -> EstimatorSettings:
        """
        Return ``settings`` with the measured noise in place of the configured.

        With the platform motion unknown the accelerometer rows keep the anchor's
        acceleration density added (``noise.platform_accel_density_m_s2_rthz``). The
        gyroscope's per-sample rms (``gyro_noise_rms_rad_s``, rad/s: the published
        angular-rate covariance, the start's rest test) is its noisiest axis's, measured.
        """
        process = self.process_std()
        unknown = np.array(settings.process_noise_std_unknown_platform, dtype=float)
        extra = unknown[model.NA] ** 2 - np.asarray(settings.process_noise_std)[model.NA] ** 2
        unknown[model.NA] = np.sqrt(process[model.NA] ** 2 + np.maximum(extra, 0.0))
        unknown[model.NG] = process[model.NG]
        # one value for the three axes: the largest, so that no axis is overconfident
        gyro_rms = (settings.gyro_noise_rms_rad_s if self.imu.std() is None
                    else float(np.max(process[model.NG])) * math.sqrt(self.rate_hz))
        return dataclasses.replace(settings, process_noise_std=process,
                                   process_noise_std_unknown_platform=unknown,
                                   measurement_noise_std=self.measurement_std(),
                                   gyro_noise_rms_rad_s=gyro_rms)

    def report(self) -> dict[str, list[float] | None]:
        """
        Return the measured noise (unclamped) under the ``noise.*`` names and in their units.

        Per axis or channel; None where a sensor has too few samples yet. The IMU's
        accelerometer as a density (ug/sqrt(Hz)), its gyro per sample (deg/s).
        """
        imu = self.imu.std()
        aiding = {name: channel.std() for name, channel in self.aiding.items()}

        def listed(values: np.ndarray | None, scale: float) -> list[float] | None:
            return None if values is None else [float(v) * scale for v in values]

        per_density = 1e6 / (_G0 * math.sqrt(self.rate_hz))
        return {
            'noise.accel_density_ug_rthz': None if imu is None else listed(imu[0:3],
                                                                           per_density),
            'noise.gyro_rms_deg_s': None if imu is None else listed(imu[3:6], 180.0 / math.pi),
            'noise.encoder_rms_deg': listed(aiding['encoders'], 180.0 / math.pi),
            'noise.altimeter_rms_m': listed(aiding['altimeter'], 1.0),
            'noise.magnetometer_rms_ut': listed(aiding['magnetometer'], 1e6),
        }

    def retune(self, settings: EstimatorSettings) -> None:
        """Take a new configured noise (a run-time parameter change); the windows stay."""
        self.configured_process = np.array(settings.process_noise_std, dtype=float)
        self.configured_measurement = np.array(settings.measurement_noise_std, dtype=float)

    _ROWS = {'encoders': slice(0, 2), 'altimeter': slice(2, 3), 'magnetometer': slice(3, 6)}

    def add_imu(self, stamp_s: float, accel_m_s2: np.ndarray, gyro_rad_s: np.ndarray) -> None:
        """Take a measured IMU sample (not a held one)."""
        self.imu.add(stamp_s, np.concatenate((accel_m_s2, gyro_rad_s)))

    def add(self, sensor: str, stamp_s: float, values: Sequence[float] | np.ndarray) -> None:
        """Take an aiding sample's values (encoders rad, altimeter m, magnetometer T)."""
        channel = self.aiding.get(sensor)
        if channel is not None:
            channel.add(stamp_s, values)

    def _clamp(self, estimate: np.ndarray, configured: np.ndarray) -> np.ndarray:
        return np.clip(estimate, self.min_ratio * configured, self.max_ratio * configured)

    def process_std(self) -> np.ndarray:
        """Return the (15,) process noise std: the IMU rows estimated where known."""
        out = self.configured_process.copy()
        std = self.imu.std()
        if std is not None:
            # a sample's std over the root of the rate: the model's density
            out[0:6] = self._clamp(std / math.sqrt(self.rate_hz), out[0:6])
        return out

    def measurement_std(self) -> np.ndarray:
        """Return the (6,) measurement noise std, estimated where known."""
        out = self.configured_measurement.copy()
        for sensor, rows in self._ROWS.items():
            std = self.aiding[sensor].std()
            if std is not None:
                out[rows] = self._clamp(std, out[rows])
        return out

    def clear(self) -> None:
        """Forget every window (a new time base)."""
        self.imu.clear()
        for channel in self.aiding.values():
            channel.clear()
