"""
Rotor vibration on the IMU and noise on the platform odometry (both off by default).

Vibration (``vibration.*``): what the IMU of a small helicopter on its dampers reads on
top of the rigid-body motion. Per axis (base_link axes) and per sensor (accelerometer,
gyroscope) it is the sum of

* a sinusoid at the main-rotor frequency (once per revolution, ``vibration.rotor_hz``)
  with amplitude ``vibration.accel_amplitude_m_s2`` / ``vibration.gyro_amplitude_deg_s``,
* its harmonic at twice the frequency (the blade passage of a two-bladed rotor) with
  ``vibration.harmonic_ratio`` times that amplitude,
* band noise around the rotor frequency: a second-order resonance (AR(2)) driven by white
  noise, ``vibration.band_width_hz`` wide, with the standard deviation
  ``vibration.accel_band_std_m_s2`` / ``vibration.gyro_band_std_deg_s``,

each sinusoid with its own phase, drawn from the seed. The vibration is sampled at the
IMU's instants as a point sample, without an anti-alias filter: at 100 Hz whatever lies
above 50 Hz folds back (a 27 Hz rotor's 54 Hz harmonic reads as 46 Hz). It is an additive
sensor error: it does not move the helicopter.

Platform odometry noise (``noise.platform_*``): white Gaussian noise on the velocity
(per world axis) and on the attitude (a rotation vector in world axes, ``q <- exp(dθ/2) q``)
of each ``platform/odom`` sample; the position is left exact (the estimator does not use
it). The message's covariance says so.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import math
from typing import Any

import numpy as np

__all__ = ['PlatformOdometryNoise', 'VibrationParams', 'VibrationSource', 'aliased_hz']


def aliased_hz(frequency_hz: float, sample_rate_hz: float) -> float:
    """
    Return the frequency in [0, rate / 2] that a point sample of ``frequency_hz`` shows.

    Parameters
    ----------
    frequency_hz
        The signal's frequency, Hz.
    sample_rate_hz
        The sampling rate, Hz.

    Returns
    -------
    float
        The apparent frequency, Hz (54 Hz at 100 Hz: 46 Hz).

    """
    folded = math.fmod(frequency_hz, sample_rate_hz)
    return min(folded, sample_rate_hz - folded)


@dataclass(frozen=True)
class VibrationParams:
    """
    The rotor vibration's parameters in SI units (see the module notes).

    Attributes
    ----------
    rotor_hz
        Main-rotor frequency, Hz.
    accel_amplitude_m_s2, gyro_amplitude_rad_s
        (3,) amplitude of the once-per-revolution sinusoid per base_link axis.
    harmonic_ratio
        Amplitude of the twice-per-revolution sinusoid over the fundamental's.
    accel_band_std_m_s2, gyro_band_std_rad_s
        (3,) standard deviation of the band noise per axis.
    band_width_hz
        Width of the band noise's resonance (-3 dB), Hz.

    """

    rotor_hz: float
    accel_amplitude_m_s2: np.ndarray
    gyro_amplitude_rad_s: np.ndarray
    harmonic_ratio: float
    accel_band_std_m_s2: np.ndarray
    gyro_band_std_rad_s: np.ndarray
    band_width_hz: float

    @classmethod
    def from_parameters(cls, p: Mapping[str, Any]) -> VibrationParams:
        """
        Convert the ``vibration.*`` simulator parameters.

        Parameters
        ----------
        p
            Validated simulator parameters.

        Returns
        -------
        VibrationParams
            SI values.

        """
        rad = math.pi / 180.0
        return cls(float(p['vibration.rotor_hz']),
                   np.array(p['vibration.accel_amplitude_m_s2'], dtype=float),
                   np.array(p['vibration.gyro_amplitude_deg_s'], dtype=float) * rad,
                   float(p['vibration.harmonic_ratio']),
                   np.array(p['vibration.accel_band_std_m_s2'], dtype=float),
                   np.array(p['vibration.gyro_band_std_deg_s'], dtype=float) * rad,
                   float(p['vibration.band_width_hz']))

    @property
    def enabled(self) -> bool:
        """Whether any vibration is configured."""
        return bool(np.any(self.amplitudes() > 0.0) or np.any(self.band_std() > 0.0))

    def amplitudes(self) -> np.ndarray:
        """Return the (6,) fundamental amplitudes, ``[gyro (3) rad/s, accel (3) m/s²]``."""
        return np.concatenate((self.gyro_amplitude_rad_s, self.accel_amplitude_m_s2))

    def band_std(self) -> np.ndarray:
        """Return the (6,) band-noise standard deviations, ``[gyro, accel]``."""
        return np.concatenate((self.gyro_band_std_rad_s, self.accel_band_std_m_s2))

    def variance(self) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the vibration's variance per axis: ``(gyro (3) rad²/s², accel (3) m²/s⁴)``.

        A sinusoid of amplitude A has the variance A²/2 (over a whole number of periods,
        and in expectation over its random phase), so each axis has
        ``A² (1 + ratio²) / 2 + band_std²``.
        """
        var = 0.5 * self.amplitudes() ** 2 * (1.0 + self.harmonic_ratio ** 2) \
            + self.band_std() ** 2
        return var[:3], var[3:]


class VibrationSource:
    """
    One run's vibration: drawn phases and the band noise's state, sampled batch by batch.

    Parameters
    ----------
    params
        The vibration.
    sample_rate_hz
        The IMU rate, Hz: the band noise advances one step per IMU sample.
    rng
        The vibration's own random stream (phases first, then the band noise's driving
        noise), so a seed gives the same vibration whatever the batch size.

    """

    def __init__(self, params: VibrationParams, sample_rate_hz: float,
                 rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._phase = rng.uniform(0.0, 2.0 * math.pi, (2, 6))
        # AR(2) resonance at the frequency the rotor shows at this rate, pole radius r.
        omega = 2.0 * math.pi * aliased_hz(params.rotor_hz, sample_rate_hz) / sample_rate_hz
        r = math.exp(-math.pi * params.band_width_hz / sample_rate_hz)
        self._a1, self._a2 = 2.0 * r * math.cos(omega), -r * r
        a1, a2 = self._a1, self._a2
        # stationary variance of x_k = a1 x_{k-1} + a2 x_{k-2} + e_k per unit var(e)
        gain = (1.0 - a2) / ((1.0 + a2) * ((1.0 - a2) ** 2 - a1 ** 2))
        std = params.band_std()
        self._drive = std / math.sqrt(gain)
        # start in the stationary state: lag-0 and lag-1 covariances gamma0, gamma1
        g0 = std ** 2
        g1 = a1 / (1.0 - a2) * g0
        z = rng.standard_normal((2, 6))
        rho = np.divide(g1, g0, out=np.zeros(6), where=g0 > 0.0)
        self._x1 = std * z[0]                                       # x_{k-1}
        self._x2 = rho * self._x1 + std * np.sqrt(1.0 - rho ** 2) * z[1]   # x_{k-2}

    def sample(self, time_s: np.ndarray) -> np.ndarray:
        """
        Return the vibration at consecutive IMU samples, ``(n, 6)``: gyro rad/s, accel m/s².

        Parameters
        ----------
        time_s
            ``(n,)`` the samples' simulation times, s (the sinusoids' argument).

        Returns
        -------
        numpy.ndarray
            ``(n, 6)``, base_link axes.

        """
        p = self.params
        t = np.asarray(time_s, dtype=float)[:, np.newaxis]
        w = 2.0 * math.pi * p.rotor_hz
        amp = p.amplitudes()
        out = (amp * np.sin(w * t + self._phase[0])
               + p.harmonic_ratio * amp * np.sin(2.0 * w * t + self._phase[1]))
        drive = self._rng.standard_normal((len(t), 6)) * self._drive
        band = np.empty_like(drive)
        a1, a2, x1, x2 = self._a1, self._a2, self._x1, self._x2
        for k in range(len(t)):
            x = a1 * x1 + a2 * x2 + drive[k]
            band[k] = x
            x1, x2 = x, x1
        self._x1, self._x2 = x1, x2
        return out + band


@dataclass(frozen=True)
class PlatformOdometryNoise:
    """
    White noise on the platform odometry: velocity (m/s) and attitude (rad) per axis.

    Attributes
    ----------
    velocity_std_m_s
        Per world axis.
    attitude_std_rad
        Per world axis, of the rotation vector applied to the true attitude.

    """

    velocity_std_m_s: float
    attitude_std_rad: float

    @classmethod
    def from_parameters(cls, p: Mapping[str, Any]) -> PlatformOdometryNoise:
        """Convert ``noise.platform_velocity_rms_m_s`` and ``noise.platform_attitude_rms_deg``."""
        return cls(float(p['noise.platform_velocity_rms_m_s']),
                   math.radians(p['noise.platform_attitude_rms_deg']))

    @property
    def enabled(self) -> bool:
        """Whether any noise is configured."""
        return self.velocity_std_m_s > 0.0 or self.attitude_std_rad > 0.0

    def apply(self, quaternion: np.ndarray, velocity_m_s: np.ndarray,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """
        Return noisy copies of ``(n, 4)`` attitudes ``[w, x, y, z]`` and ``(n, 3)`` velocities.

        Both are drawn for every sample (velocity first), so the draws do not depend on the
        batching.
        """
        n = len(quaternion)
        dv = rng.standard_normal((n, 3)) * self.velocity_std_m_s
        dtheta = rng.standard_normal((n, 3)) * self.attitude_std_rad
        angle = np.linalg.norm(dtheta, axis=1)
        half = 0.5 * angle
        # sin(a/2)/a, 1/2 at a = 0
        scale = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
        dq = np.column_stack([np.cos(half), dtheta * scale[:, np.newaxis]])
        return _multiply(dq, quaternion), velocity_m_s + dv


def _multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (n, 4) quaternions ``[w, x, y, z]``, row by row."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.column_stack([aw * bw - ax * bx - ay * by - az * bz,
                            aw * bx + ax * bw + ay * bz - az * by,
                            aw * by - ax * bz + ay * bw + az * bx,
                            aw * bz + ax * by - ay * bx + az * bw])
