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

Only white noise shows whole in the second differences: a sensor that smooths its noise
(a low-pass filter inside it) shows a fraction of it there, though a filter sees all of it
at the low frequencies it works at. So each estimate is also taken at twice the spacing
(every other sample), which white noise gives the same: where it is more than
:data:`WHITE_LIMIT` times the narrow one, the noise is not white (smoothed; or narrow-band
vibration, or a signal's curvature), the wider (larger) estimate is taken, and it may only
raise the configured noise, never lower it. Slow errors (an encoder's nonlinearity, a
misalignment) show in neither: a setting that covers them should keep
``noise.adaptive_min_ratio`` at the share of it that is white.

The filter takes each estimate clamped to ``[min_ratio, max_ratio]`` times the configured
``noise.*`` (``noise.adaptive*`` in the configuration; README "Measured noise"). Imports no
rclpy.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
import dataclasses
import math
from statistics import NormalDist
from typing import Any

import numpy as np

from . import model
from .plausibility import stuck_value
from .samples import ImuSample
from .settings import EstimatorSettings

__all__ = ['ChannelNoise', 'measured_text', 'NoiseEstimates', 'SPACING_TOLERANCE', 'TRIM',
           'TRIM_CORRECTION', 'WHITE_LIMIT']

#: Largest relative difference of a triplet's two spacings.
SPACING_TOLERANCE = 0.1
#: Share of the largest squared differences left out of the mean.
TRIM = 0.1
#: Largest ratio of the wide differences' variance to the narrow's still taken as white
#: noise (white: 1, within 0.1-0.25 over 500-1000 samples; a sensor's internal smoothing,
#: vibration or gust-driven curvature 2 and more).
WHITE_LIMIT = 1.5
_G0 = 9.80665      # the unit g of ug/sqrt(Hz) (config.py's noise.accel_density_ug_rthz)


def measured_text(values: Sequence[float] | None) -> str:
    """Return one measured noise as ``/diagnostics`` and the replay summary show it."""
    return 'too few samples' if values is None else '/'.join(f'{v:.3g}' for v in values)


def _trim_correction(trim: float) -> float:
    """Return E[z^2 | |z| <= a] for a standard normal z, P(|z| > a) = ``trim``."""
    # the standard library's normal: scipy.stats would load scipy.spatial into the node
    normal = NormalDist()
    a = normal.inv_cdf(1.0 - trim / 2.0)
    kept = 1.0 - trim
    # E[z^2; |z| <= a] = P(|z| <= a) - 2 a phi(a)
    return (kept - 2.0 * a * normal.pdf(a)) / kept


#: The trimmed mean of squares of a Gaussian over its variance.
TRIM_CORRECTION = _trim_correction(TRIM)


class ChannelNoise:
    """
    The white-noise std of one sensor's channels, from a window of second differences.

    The samples are kept as they come and differenced only when :meth:`std` is asked
    (once a second): taking a sample is a row written, a few microseconds on the IMU's
    every step, where differencing each one cost about 20 us.

    Parameters
    ----------
    channels
        Values per sample.
    window
        Second differences kept (of the newest ``window`` + 2 samples).
    min_samples
        Second differences needed before :meth:`std` answers (at most ``window``).
    skip_repeats
        Leave out the triplets whose three samples are identical in every channel: a
        frozen driver republishing its last reading, not noise (for the IMU, whose six
        live axes practically never all repeat; a quantised aiding sensor at rest does,
        legitimately, and :class:`tethered_ukf.plausibility.StuckSensor` judges those).

    """

    def __init__(self, channels: int, window: int, min_samples: int,
                 skip_repeats: bool = False) -> None:
        if window < 3:
            raise ValueError(f'a noise window needs 3 or more samples, got {window}')
        size = int(window) + 2
        # a channel a row: the differences and the partition run along contiguous rows
        self._values = np.zeros((int(channels), size))
        # NaN: no sample (the run is broken there)
        self._stamps = np.full(size, np.nan)
        self._next = 0
        self._stored = 0
        self._last_s = -math.inf
        self.min_samples = max(min(int(min_samples), int(window)), 3)
        self.skip_repeats = bool(skip_repeats)

    @property
    def count(self) -> int:
        """Return the second differences in the window."""
        return int(np.count_nonzero(self._differences()[1]))

    def _slot(self, stamp_s: float) -> np.ndarray | None:
        """Return the row for a sample at ``stamp_s``, or None (not after the last)."""
        i = self._next
        self._next = (i + 1) % len(self._stamps)
        self._stored = min(self._stored + 1, len(self._stamps))
        stamp_s = float(stamp_s)
        if not stamp_s > self._last_s:       # a new run starts after it
            self._stamps[i] = math.nan
            self._last_s = -math.inf
            return None
        self._stamps[i] = self._last_s = stamp_s
        return self._values[:, i]

    def add(self, stamp_s: float, values: Sequence[float] | np.ndarray) -> None:
        """Take one sample (stamps increasing; a non-finite value breaks the run)."""
        row = self._slot(stamp_s)
        if row is not None:
            # a non-finite value makes its three differences non-finite: left out
            row[:] = values

    def add_parts(self, stamp_s: float, *parts: np.ndarray) -> None:
        """Take one sample given as consecutive parts (an IMU's accelerometer and gyro)."""
        row = self._slot(stamp_s)
        if row is not None:
            start = 0
            for part in parts:
                row[start:start + len(part)] = part
                start += len(part)

    def _window(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the stored stamps (n,) and values (channels, n), oldest first."""
        n = self._stored
        if n < len(self._stamps):
            return self._stamps[:n], self._values[:, :n]
        i = self._next
        return (np.concatenate((self._stamps[i:], self._stamps[:i])),
                np.concatenate((self._values[:, i:], self._values[:, :i]), axis=1))

    def _differences(self, step: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the (channels, n) second differences of the window and which are valid.

        ``step``: 1, of consecutive samples; 2, of every other sample (the wide ones).
        Valid: of samples of one run (no break between), evenly spaced, finite.
        """
        k = int(step)
        if self._stored < 2 * k + 1:
            return self._values[:, :0], np.zeros(0, dtype=bool)
        t, x = self._window()
        h0, h1 = t[k:-k] - t[:-2 * k], t[2 * k:] - t[k:-k]
        with np.errstate(invalid='ignore'):
            d = x[:, 2 * k:] - 2.0 * x[:, k:-k] + x[:, :-2 * k]
            # (NaN stamps, a break, compare False; a sum is finite when every term is)
            valid = (np.abs(h1 - h0) <= SPACING_TOLERANCE * np.maximum(h0, h1)) \
                & np.isfinite(d.sum(axis=0))
        for skipped in range(1, k):          # the samples between: no break there either
            valid &= np.isfinite(t[skipped:len(t) - 2 * k + skipped]) \
                & np.isfinite(t[k + skipped:len(t) - k + skipped])
        if self.skip_repeats:
            middle = x[:, k:-k]
            valid &= ~((x[:, 2 * k:] == middle) & (middle == x[:, :-2 * k])).all(axis=0)
        return d, valid

    def _mean_squares(self, wide: bool) -> np.ndarray | None:
        """Return each channel's trimmed mean of squared differences, or None (too few)."""
        d, valid = self._differences(2 if wide else 1)
        n = int(np.count_nonzero(valid))
        if n < self.min_samples:
            return None
        kept = max(int(round((1.0 - TRIM) * n)), 1)
        # the invalid ones as the largest: never among the kept smallest
        squares = np.where(valid, d * d, np.inf)
        return np.partition(squares, kept - 1, axis=1)[:, :kept].mean(axis=1)

    def std(self) -> np.ndarray | None:
        """Return the noise std of each channel (the values' units), or None (too few yet)."""
        measured = self.measure()
        return None if measured is None else measured[0]

    def measure(self) -> tuple[np.ndarray, np.ndarray] | None:
        """
        Return each channel's noise std and whether it is not white, or None (too few).

        Not white: the channels whose wide differences (every other sample) vary more
        than :data:`WHITE_LIMIT` times the narrow ones. White noise gives 1; a
        sensor that smooths its noise (a low-pass filter inside it) gives more, and so
        do narrow-band vibration and a signal's curvature. Their std is the wide
        differences' (the larger), and :class:`NoiseEstimates` lets it raise the
        configured noise only, never lower it: the narrow differences of a smoothed
        sensor see a fraction of its noise (a 4-sample average: a fifth).
        """
        narrow = self._mean_squares(False)
        if narrow is None:
            return None
        wide = self._mean_squares(True)
        if wide is None:
            wide = narrow
        not_white = wide > WHITE_LIMIT * narrow
        return np.sqrt(np.where(not_white, wide, narrow) / (6.0 * TRIM_CORRECTION)), not_white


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
        # accelerometer m/s^2, gyro rad/s; a frozen IMU (no stuck test guards it), taken
        # as noise, brought its rows to the clamp's floor within half a window
        self.imu = ChannelNoise(6, window, min_samples, skip_repeats=True)
        self.aiding = {'encoders': ChannelNoise(2, window, min_samples),
                       'altimeter': ChannelNoise(1, window, min_samples),
                       'magnetometer': ChannelNoise(3, window, min_samples)}
        self._since_update = 0
        #: Aiding sensors whose measured noise may only raise the setting (:meth:`distrust`).
        self.distrusted: set[str] = set()
        # the std of each window at the last update (None: too few), and the windows not
        # yet differenced in the update under way: one a step, so that no step takes them
        # all (about 50-100 us each)
        self._std: dict[str, tuple[np.ndarray, np.ndarray] | None] = dict.fromkeys(
            ('imu', *self.aiding))
        self._pending: list[str] = []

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
        of IMU samples (the estimates move slowly, and the filter's noise is set then),
        each sensor's window differenced on its own step of the four before it.
        """
        if not imu.held:
            self.add_imu(imu.stamp_s, imu.accel_m_s2, imu.gyro_rad_s)
        for sensor, sample in aiding:
            if sensor in self.aiding:
                # the sample's values as floats, as the stuck test takes them
                self.aiding[sensor].add(sample.stamp_s, stuck_value(sensor, sample))
        self._since_update += 1
        if self._since_update >= self.rate_hz and not self._pending:
            self._since_update = 0
            self._pending = list(self._std)
        if not self._pending:
            return False
        name = self._pending.pop(0)
        self._std[name] = (self.imu if name == 'imu' else self.aiding[name]).measure()
        return not self._pending

    def settings_for(self, settings: EstimatorSettings) -> EstimatorSettings:
        """
        Return ``settings`` with the noise measured at the last update (:meth:`take`).

        With the platform motion unknown the accelerometer rows keep the anchor's
        acceleration density added (``noise.platform_accel_density_m_s2_rthz``). The
        gyroscope's per-sample rms (``gyro_noise_rms_rad_s``, rad/s: the published
        angular-rate covariance, the start's rest test) is its noisiest axis's, measured.
        """
        imu = self._std['imu']
        process = self._process(imu)
        unknown = np.array(settings.process_noise_std_unknown_platform, dtype=float)
        extra = unknown[model.NA] ** 2 - np.asarray(settings.process_noise_std)[model.NA] ** 2
        unknown[model.NA] = np.sqrt(process[model.NA] ** 2 + np.maximum(extra, 0.0))
        unknown[model.NG] = process[model.NG]
        # one value for the three axes: the largest, so that no axis is overconfident
        gyro_rms = (settings.gyro_noise_rms_rad_s if imu is None
                    else float(np.max(process[model.NG])) * math.sqrt(self.rate_hz))
        return dataclasses.replace(settings, process_noise_std=process,
                                   process_noise_std_unknown_platform=unknown,
                                   measurement_noise_std=self._measurement(self._std),
                                   gyro_noise_rms_rad_s=gyro_rms)

    def report(self) -> dict[str, list[float] | None]:
        """
        Return the measured noise (unclamped) under the ``noise.*`` names and in their units.

        Per axis or channel, as measured at the last once-a-second update (:meth:`take`:
        what the filter runs on, and no window differenced again here, 0.25-0.5 ms in the
        node's 1 Hz diagnostics); None where a sensor had too few samples then. The IMU's
        accelerometer as a density (ug/sqrt(Hz)), its gyro per sample (deg/s).
        """
        def std(name: str) -> np.ndarray | None:
            measured = self._std[name]
            return None if measured is None else measured[0]

        imu = std('imu')
        aiding = {name: std(name) for name in self.aiding}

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
        self.imu.add_parts(stamp_s, accel_m_s2, gyro_rad_s)

    def add(self, sensor: str, stamp_s: float, values: Sequence[float] | np.ndarray) -> None:
        """Take an aiding sample's values (encoders rad, altimeter m, magnetometer T)."""
        channel = self.aiding.get(sensor)
        if channel is not None:
            channel.add(stamp_s, values)

    def _clamp(self, estimate: np.ndarray, configured: np.ndarray,
               not_white: np.ndarray) -> np.ndarray:
        # noise that is not white may only raise the configured (ChannelNoise.measure)
        lowest = np.where(not_white, 1.0, self.min_ratio) * configured
        return np.clip(estimate, lowest, self.max_ratio * configured)

    def process_std(self) -> np.ndarray:
        """Return the (15,) process noise std: the IMU rows estimated where known."""
        return self._process(self.imu.measure())

    def _process(self, measured: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
        out = self.configured_process.copy()
        if measured is not None:
            std, not_white = measured
            # a sample's std over the root of the rate: the model's density
            out[0:6] = self._clamp(std / math.sqrt(self.rate_hz), out[0:6], not_white)
        return out

    def louder_than(self, ratio: float) -> list[tuple[str, float]]:
        """
        Return the aiding sensors measured (at the last update) beyond ``ratio`` x configured.

        ``(sensor, largest measured / configured)`` each (the IMU has its own monitor,
        :mod:`tethered_ukf.vibration_monitor`).
        """
        out = []
        for sensor, rows in self._ROWS.items():
            measured = self._std[sensor]
            if measured is not None:
                std = measured[0]
                worst = float(np.max(std / self.configured_measurement[rows]))
                if worst > ratio:
                    out.append((sensor, worst))
        return out

    def measurement_std(self) -> np.ndarray:
        """Return the (6,) measurement noise std, estimated where known."""
        return self._measurement({name: c.measure() for name, c in self.aiding.items()})

    def _measurement(self, measured: dict[str, tuple[np.ndarray, np.ndarray] | None]
                     ) -> np.ndarray:
        out = self.configured_measurement.copy()
        for sensor, rows in self._ROWS.items():
            if measured[sensor] is not None:
                std, not_white = measured[sensor]
                out[rows] = self._clamp(std, out[rows], not_white | (sensor in self.distrusted))
        return out

    def distrust(self, sensor: str) -> bool:
        """
        Let ``sensor``'s measured noise only raise its setting from now on; say if it did lower it.

        For a sensor the gates locked out (:mod:`tethered_ukf.gating`): its measured noise
        is its own, but the innovations hold the model's errors too (an anchor's unseen
        acceleration, a miscalibration), which the setting covers and the measurement does
        not. A filter told the measured 0.03 deg of an encoder in fast platform moves with
        the platform motion unknown gated it out for most of the flight (q1 8.8 deg rms).
        """
        if sensor not in self._ROWS or sensor in self.distrusted:
            return False
        self.distrusted.add(sensor)
        measured = self._std.get(sensor)
        return measured is not None and bool(np.any(
            measured[0] < self.configured_measurement[self._ROWS[sensor]]))
