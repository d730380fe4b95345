"""
Whether the vehicle was at rest over a cold start's window, as far as its IMU can tell.

A cold start reads the tilt from the accelerometer's mean over its window, and that mean
holds the vehicle's own mean acceleration, which no accelerometer tells from a tilt (a
horizontal 0.2 m/s^2 reads as a 1.2 deg tilt): a start in flight, a reset in gusts, must
allow for it (``initial.acceleration_m_s2``). A vehicle whose IMU reads nothing but its
noise over the window, no change of acceleration and no turn, has no such acceleration to
speak of, and a start that allows for it anyway pays in tilt for its first seconds (README
"The start": 5-10 % of the calm experiment's roll and pitch RMS).

At rest here means what an inertial zero-velocity detector means by it (README "The
start"): over the window, the gyro's and the accelerometer's scatter within
``initial.rest_variance_ratio`` of their configured noise (the largest eigenvalue of the
whitened sample covariance: 1.3 on average for 50 samples of pure noise, above 2 with a
probability of about 1e-3; the ratio assumes a window of about that many samples), and
the mean body rate within three sigma of the gyro bias it may carry (no steady turn). An
IMU whose samples repeat bit for bit (a frozen driver) tells nothing and is not at rest.
Gusts move a tethered helicopter's gyro 8-1600x its noise variance at the start; rotor
vibration shakes the accelerometer about 500x.

What it cannot see: a motion whose acceleration does not change over the window (a winch
reeling in at a constant rate, a uniform drift). So a start at rest keeps the in-flight
velocity sigma unless told otherwise (``initial.rest_velocity_m_s``, for a vehicle that
only ever starts still on its anchor, on the deck with the winch stopped): with 0.02 m/s,
a start while the winch reels in at 0.3 m/s was 15 sigma off in vertical velocity and 4-5
sigma in q3 for seconds. The test is relative to the noise settings: set above the IMU's
real noise (to cover an airframe's vibration), they let a motion below them pass.
``initial.rest_variance_ratio: 0`` never assumes rest.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np
from scipy.linalg import solve_triangular

from .samples import ImuSample

__all__ = ['WindowRest', 'whitened', 'window_rest']


@dataclass(frozen=True)
class WindowRest:
    """
    What a start's window says about the vehicle's rest.

    Attributes
    ----------
    at_rest
        The window passed every test.
    gyro_ratio, accel_ratio
        Largest variance ratios of the gyro's and the accelerometer's scatter to their
        configured noise.
    turn_sigmas
        The largest axis of the mean body rate (bias removed) in sigmas of that mean.
    frozen
        Some axis of the gyro or the accelerometer did not change at all.
    tested
        The test was made (``initial.rest_variance_ratio`` above 0).

    """

    at_rest: bool
    gyro_ratio: float
    accel_ratio: float
    turn_sigmas: float
    frozen: bool = False
    tested: bool = True

    def describe(self) -> str:
        """One line for the start's event."""
        if not math.isfinite(self.gyro_ratio):
            return 'not at rest: one IMU sample, no scatter to tell'
        motion = (f'gyro {self.gyro_ratio:.2f}x, accelerometer {self.accel_ratio:.2f}x their '
                  'noise variance')
        if self.at_rest:
            return f'at rest: {motion}'
        if self.frozen:
            return f'not at rest: the IMU repeats its samples ({motion})'
        if not self.tested:
            return 'rest test off (initial.rest_variance_ratio 0)'
        return f'not at rest: {motion}, mean rate {self.turn_sigmas:.1f} sigma'


def window_rest(window: Sequence[ImuSample], gyro_cov_rad2_s2: np.ndarray,
                gyro_bias_rad_s: np.ndarray, gyro_bias_std_rad_s: np.ndarray,
                accel_ratio: float, variance_ratio: float) -> WindowRest:
    """
    Test a cold start's window for rest (module notes).

    Parameters
    ----------
    window
        The start's IMU samples.
    gyro_cov_rad2_s2
        (3, 3) per-sample gyro noise covariance: the configured one, or the messages' own
        (``inputs.use_message_covariance``), rad^2/s^2.
    gyro_bias_rad_s, gyro_bias_std_rad_s
        (3,) the gyro bias the start takes (zero, or a reset's carried estimate) and its
        standard deviation, rad/s.
    accel_ratio
        The accelerometer's scatter ratio
        (:func:`tethered_ukf.initialisation.accel_sample_covariance`).
    variance_ratio
        ``initial.rest_variance_ratio``; 0: never at rest.

    """
    w = np.array([s.gyro_rad_s for s in window], dtype=float).reshape(-1, 3)
    if len(w) < 2:
        return WindowRest(False, math.inf, accel_ratio, math.inf)
    noise = np.asarray(gyro_cov_rad2_s2, dtype=float)
    gyro_ratio = float(np.linalg.eigvalsh(whitened(noise, np.cov(w.T))[1])[-1])
    mean_std = np.sqrt(np.asarray(gyro_bias_std_rad_s, dtype=float) ** 2
                       + np.diag(noise) / len(w))
    turn = float(np.max(np.abs(w.mean(axis=0) - gyro_bias_rad_s) / mean_std))
    f = np.array([s.accel_m_s2 for s in window], dtype=float).reshape(-1, 3)
    frozen = bool(np.any(np.ptp(w, axis=0) == 0.0) or np.any(np.ptp(f, axis=0) == 0.0))
    tested = variance_ratio > 0.0
    at_rest = (tested and not frozen and gyro_ratio <= variance_ratio
               and accel_ratio <= variance_ratio and turn <= 3.0)
    return WindowRest(at_rest, gyro_ratio, float(accel_ratio), turn, frozen, tested)


def whitened(configured: np.ndarray, scatter: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``L`` and ``W = L^-1 S L^-T``: a (3, 3) scatter ``S`` in the noise's whitened axes.

    ``L Lᵀ`` is the ``configured`` noise covariance; ``W``'s eigenvalues are the scatter's
    variance ratios to it along its principal axes.
    """
    L = np.linalg.cholesky(np.asarray(configured, dtype=float))
    half = solve_triangular(L, np.asarray(scatter, dtype=float), lower=True)
    W = solve_triangular(L, half.T, lower=True)
    return L, 0.5 * (W + W.T)
