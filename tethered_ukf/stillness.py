"""
Whether the vehicle was at rest over a cold start's window, as far as its IMU can tell.

A cold start reads the tilt from the accelerometer's mean over its window, and that mean
holds the vehicle's own mean acceleration, which no accelerometer tells from a tilt (a
horizontal 0.2 m/s^2 reads as a 1.2 deg tilt); the velocity is measured by none of the
window's samples well (the encoders' slope over 0.5 s: about 0.1 m/s at 10 m). A start in
flight, a reset in gusts, must allow for both (``initial.acceleration_m_s2``,
``initial.velocity_m_s``). A vehicle at rest, powered up on its platform or hovering
trimmed in calm air, has neither, and a start that allows for them anyway pays in tilt and
tether position for its first seconds (README "The start": 10-20 % of the calm flight's
RMS in roll, pitch, q1-q3).

At rest here means what an inertial zero-velocity detector means by it (PX4's EKF2 sets
``vehicle_at_rest`` from the IMU's variance and then fuses a zero velocity): over the
window, the gyro's and the accelerometer's scatter within ``initial.rest_variance_ratio``
of their configured noise (the largest eigenvalue of the whitened sample covariance; a
still IMU reads about 1, and 50 samples of pure noise exceed 2 with a probability of the
order of 1e-3), and the mean body rate within three sigma of the gyro bias it may carry (no
steady turn). Gusts move a tethered helicopter's gyro 8-1600x its noise variance at the
start; rotor vibration shakes the accelerometer 500x.

What it cannot see: a motion whose acceleration does not change over the window (a winch
reeling in at a constant rate, a uniform drift). A start taken at rest then starts with a
velocity error its covariance does not cover; the innovations show it within a second
or two and the integrity monitor reports it (README "What is still handled badly").
``initial.rest_variance_ratio: 0`` never assumes rest.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_triangular

from .samples import ImuSample

__all__ = ['WindowRest', 'window_rest']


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

    """

    at_rest: bool
    gyro_ratio: float
    accel_ratio: float
    turn_sigmas: float

    def describe(self) -> str:
        """One line for the start's event."""
        motion = (f'gyro {self.gyro_ratio:.2f}x, accelerometer {self.accel_ratio:.2f}x their '
                  'noise variance')
        return (f'at rest: {motion}' if self.at_rest else
                f'not at rest: {motion}, mean rate {self.turn_sigmas:.1f} sigma')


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
        return WindowRest(False, float('inf'), accel_ratio, float('inf'))
    noise = np.asarray(gyro_cov_rad2_s2, dtype=float)
    L = np.linalg.cholesky(noise)
    half = solve_triangular(L, np.cov(w.T), lower=True)
    whitened = solve_triangular(L, half.T, lower=True)
    gyro_ratio = float(np.linalg.eigvalsh(0.5 * (whitened + whitened.T))[-1])
    mean_std = np.sqrt(np.asarray(gyro_bias_std_rad_s, dtype=float) ** 2
                       + np.diag(noise) / len(w))
    turn = float(np.max(np.abs(w.mean(axis=0) - gyro_bias_rad_s) / mean_std))
    at_rest = (variance_ratio > 0.0 and gyro_ratio <= variance_ratio
               and accel_ratio <= variance_ratio and turn <= 3.0)
    return WindowRest(at_rest, gyro_ratio, float(accel_ratio), turn)
