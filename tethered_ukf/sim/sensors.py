"""
The helicopter's sensors (paper Table I), sampled from the true state.

Noise conventions are the filter's: the accelerometer's per-sample standard deviation is
its density times the square root of the IMU rate (400 µg/√Hz at 100 Hz:
``400e-6 * 9.80665 * 10 = 0.0392 m/s²``), the gyroscope's is 0.05 °/s rms per sample, the
encoders' 0.5 ° rms, the altimeter's 0.1 m rms and the magnetometer's 0.4 µT rms per axis.

As in the paper, every run draws its sensor errors from the seed (:class:`SensorErrors`):
each noise standard deviation uniformly in ``(0, sigma]`` (per axis), and each bias a
constant uniformly in ``[-2 sigma, 2 sigma]`` per axis. Biases exist only where the
filter's state models them - accelerometer, gyroscope and magnetometer; the encoders and
the altimeter are zero-mean. With ideal sensors there is neither noise nor bias.

All models are vectorised over the samples of a batch; the noise of each sensor comes
from its own random stream, so the draws do not depend on how the run is batched.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np

from tethered_ukf.sim.physics import rotation_matrix

__all__ = ['NominalNoise', 'SensorErrors', 'SensorGeometry', 'accelerometer', 'altimeter',
           'altimeter_range', 'earth_field', 'encoders', 'gyroscope', 'magnetometer',
           'specific_force', 'to_sensor_axes']

_G0 = 9.80665   # the g of the µg unit (standard gravity), whatever the simulated g


@dataclass(frozen=True)
class NominalNoise:
    """Per-sample standard deviations sigma of Table I, SI units."""

    accel_m_s2: float
    gyro_rad_s: float
    encoder_rad: float
    altimeter_m: float
    magnetometer_T: float

    @classmethod
    def from_parameters(cls, p: Mapping[str, Any]) -> NominalNoise:
        """
        Convert the ``noise.*`` parameters to per-sample SI standard deviations.

        Parameters
        ----------
        p
            Validated simulator parameters (the IMU rate sets the accelerometer's).

        Returns
        -------
        NominalNoise
            The sigmas.

        """
        return cls(p['noise.accel_density_ug_rthz'] * 1e-6 * _G0 * math.sqrt(p['rates.imu_hz']),
                   math.radians(p['noise.gyro_rms_deg_s']),
                   math.radians(p['noise.encoder_rms_deg']),
                   p['noise.altimeter_rms_m'],
                   p['noise.magnetometer_rms_ut'] * 1e-6)


@dataclass(frozen=True)
class SensorErrors:
    """
    The errors one run draws: biases and noise standard deviations, SI units.

    Biases: accelerometer (m/s², body axes), gyroscope (rad/s), magnetometer (T). Noise
    standard deviations per axis: accelerometer, gyroscope, magnetometer; per angle: the
    two encoders (rad); the altimeter (m).
    """

    accel_bias_m_s2: np.ndarray
    gyro_bias_rad_s: np.ndarray
    mag_bias_T: np.ndarray
    accel_std_m_s2: np.ndarray
    gyro_std_rad_s: np.ndarray
    mag_std_T: np.ndarray
    encoder_std_rad: np.ndarray
    altimeter_std_m: np.ndarray

    @classmethod
    def ideal(cls) -> SensorErrors:
        """No bias and no noise."""
        z3, z2, z1 = np.zeros(3), np.zeros(2), np.zeros(1)
        return cls(z3, z3, z3, z3, z3, z3, z2, z1)

    @classmethod
    def draw(cls, nominal: NominalNoise, rng: np.random.Generator, random_std: bool = True,
             bias_bound_sigmas: float = 2.0) -> SensorErrors:
        """
        Draw a run's errors as the paper does.

        Parameters
        ----------
        nominal
            The sigmas of Table I.
        rng
            Generator for the draws.
        random_std
            True: each std uniform in ``(0, sigma]``; False: each std is sigma.
        bias_bound_sigmas
            Biases uniform in ``[-k sigma, k sigma]`` per axis.

        Returns
        -------
        SensorErrors
            The drawn errors.

        """
        def std(sigma: float, n: int) -> np.ndarray:
            # 1 - U[0, 1) lies in (0, 1]: a standard deviation is never exactly zero.
            u = rng.uniform(0.0, 1.0, n)
            return sigma * (1.0 - u) if random_std else np.full(n, sigma)

        def bias(sigma: float) -> np.ndarray:
            k = bias_bound_sigmas * sigma
            return rng.uniform(-k, k, 3)

        # A fixed order of draws, so the same seed always gives the same errors.
        accel_bias = bias(nominal.accel_m_s2)
        gyro_bias = bias(nominal.gyro_rad_s)
        mag_bias = bias(nominal.magnetometer_T)
        return cls(accel_bias, gyro_bias, mag_bias,
                   std(nominal.accel_m_s2, 3), std(nominal.gyro_rad_s, 3),
                   std(nominal.magnetometer_T, 3), std(nominal.encoder_rad, 2),
                   std(nominal.altimeter_m, 1))

    def named(self) -> list[tuple[str, float]]:
        """
        Every entry by name, SI units, in the order of the truth biases message.

        Returns
        -------
        list
            ``(name, value)``: ``accel_bias_x .. _z``, ``gyro_bias_*``, ``mag_bias_*``,
            ``accel_noise_std_*``, ``gyro_noise_std_*``, ``mag_noise_std_*``,
            ``encoder_noise_std_q1``, ``encoder_noise_std_q2``, ``altimeter_noise_std``.

        """
        return [(stem + suffix, float(value))
                for stem, attribute, suffixes in _NAMED
                for suffix, value in zip(suffixes, getattr(self, attribute))]

    @classmethod
    def from_named(cls, named: Mapping[str, float]) -> SensorErrors:
        """
        Inverse of :meth:`named` (e.g. from a truth biases message read from a bag).

        Parameters
        ----------
        named
            Entry name -> value.

        Returns
        -------
        SensorErrors
            The errors.

        Raises
        ------
        KeyError
            An entry is missing.

        """
        return cls(**{attribute: np.array([named[stem + s] for s in suffixes])
                      for stem, attribute, suffixes in _NAMED})


_XYZ = ('_x', '_y', '_z')
# message entry stem, SensorErrors attribute, per-axis suffixes
_NAMED = (
    ('accel_bias', 'accel_bias_m_s2', _XYZ),
    ('gyro_bias', 'gyro_bias_rad_s', _XYZ),
    ('mag_bias', 'mag_bias_T', _XYZ),
    ('accel_noise_std', 'accel_std_m_s2', _XYZ),
    ('gyro_noise_std', 'gyro_std_rad_s', _XYZ),
    ('mag_noise_std', 'mag_std_T', _XYZ),
    ('encoder_noise_std', 'encoder_std_rad', ('_q1', '_q2')),
    ('altimeter_noise_std', 'altimeter_std_m', ('',)),
)


@dataclass(frozen=True)
class SensorGeometry:
    """
    Where the sensors are, body frame (FLU), m, and the gravity the IMU feels.

    ``imu_rotation`` and ``magnetometer_rotation`` (3, 3) take each sensor's axes to
    base_link (``mounting.*_rpy_deg``, :func:`tethered_ukf.mounting.rotation_from_rpy_deg`);
    the identity by default.
    """

    imu_from_com_m: np.ndarray
    altimeter_from_joint_m: np.ndarray
    com_above_joint_m: float
    gravity_m_s2: float
    imu_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    magnetometer_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    @classmethod
    def from_parameters(cls, p: Mapping[str, Any]) -> SensorGeometry:
        """
        Build from validated simulator parameters.

        Parameters
        ----------
        p
            Dotted parameter name -> value.

        Returns
        -------
        SensorGeometry
            The geometry.

        """
        from tethered_ukf.mounting import rotation_from_rpy_deg
        return cls(np.array(p['geometry.imu_from_com_m']),
                   np.array(p['geometry.altimeter_from_joint_m']),
                   p['geometry.com_above_joint_m'], p['geometry.gravity_m_s2'],
                   rotation_from_rpy_deg(p['mounting.imu_rpy_deg']),
                   rotation_from_rpy_deg(p['mounting.magnetometer_rpy_deg']))


def to_sensor_axes(values: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """
    Express base_link readings in a mounted sensor's own axes.

    The errors (bias, noise) are drawn in base_link axes and added before this rotation,
    so the truth biases stay those the filter estimates (its state is in base_link) and a
    correctly configured mounting gives the filter the very samples of an unrotated run.

    Parameters
    ----------
    values
        ``(n, 3)`` readings in base_link axes.
    rotation
        ``(3, 3)`` sensor axes to base_link.

    Returns
    -------
    numpy.ndarray
        ``(n, 3)`` ``R^T v`` per row (the input itself for the identity).

    """
    if np.array_equal(rotation, np.eye(3)):
        return values
    return values @ rotation


def specific_force(quaternion: np.ndarray, acceleration_m_s2: np.ndarray,
                   rates_rad_s: np.ndarray, angular_acceleration_rad_s2: np.ndarray,
                   lever_arm_m: np.ndarray, gravity_m_s2: float) -> np.ndarray:
    """
    Compute the true specific force at a point of the body, body axes (an accelerometer).

    Parameters
    ----------
    quaternion
        ``(n, 4)`` attitude ``[w, x, y, z]``, body to world.
    acceleration_m_s2
        ``(n, 3)`` inertial acceleration of HO, world ENU.
    rates_rad_s
        ``(n, 3)`` body angular velocity.
    angular_acceleration_rad_s2
        ``(n, 3)`` body angular acceleration.
    lever_arm_m
        ``(3,)`` the point from HO, body axes.
    gravity_m_s2
        g.

    Returns
    -------
    numpy.ndarray
        ``(n, 3)``: ``R^T (a - [0, 0, -g]) + w' x r + w x (w x r)``; ``+g`` on ``h3`` at
        hover.

    """
    rot = rotation_matrix(quaternion)
    at_com = np.einsum('nji,nj->ni', rot, acceleration_m_s2 + np.array([0.0, 0.0, gravity_m_s2]))
    r = np.broadcast_to(lever_arm_m, rates_rad_s.shape)
    return (at_com + np.cross(angular_acceleration_rad_s2, r)
            + np.cross(rates_rad_s, np.cross(rates_rad_s, r)))


def accelerometer(true_specific_force: np.ndarray, errors: SensorErrors,
                  rng: np.random.Generator) -> np.ndarray:
    """
    Accelerometer readings: specific force plus bias plus white noise, m/s².

    Parameters
    ----------
    true_specific_force
        ``(n, 3)`` from :func:`specific_force`.
    errors
        The run's errors.
    rng
        The accelerometer's noise stream.

    Returns
    -------
    numpy.ndarray
        ``(n, 3)`` m/s², IMU axes (= body axes).

    """
    noise = rng.standard_normal(true_specific_force.shape) * errors.accel_std_m_s2
    return true_specific_force + errors.accel_bias_m_s2 + noise


def gyroscope(rates_rad_s: np.ndarray, errors: SensorErrors,
              rng: np.random.Generator) -> np.ndarray:
    """
    Gyroscope readings: body rates plus bias plus white noise, rad/s.

    Parameters
    ----------
    rates_rad_s
        ``(n, 3)`` true body angular velocity.
    errors
        The run's errors.
    rng
        The gyroscope's noise stream.

    Returns
    -------
    numpy.ndarray
        ``(n, 3)`` rad/s.

    """
    noise = rng.standard_normal(rates_rad_s.shape) * errors.gyro_std_rad_s
    return rates_rad_s + errors.gyro_bias_rad_s + noise


def encoders(q1_rad: np.ndarray, q2_rad: np.ndarray, errors: SensorErrors,
             rng: np.random.Generator, bits: int = 0) -> np.ndarray:
    """
    Tether joint encoder readings: the true angles plus zero-mean noise, rad.

    Parameters
    ----------
    q1_rad, q2_rad
        ``(n,)`` true joint angles.
    errors
        The run's errors (only the encoder standard deviations; encoders have no bias).
    rng
        The encoders' noise stream.
    bits
        Quantise to ``2 pi / 2**bits`` (a 12-bit MAE3: 0.088°); 0 does not quantise.

    Returns
    -------
    numpy.ndarray
        ``(n, 2)`` rad.

    """
    angles = np.column_stack([q1_rad, q2_rad])
    angles = angles + rng.standard_normal(angles.shape) * errors.encoder_std_rad
    if bits:
        step = 2.0 * math.pi / 2 ** bits
        angles = np.round(angles / step) * step
    return angles


def earth_field(p: Mapping[str, Any]) -> np.ndarray:
    """
    Return the local field B0 of the World Magnetic Model, world ENU, T.

    Parameters
    ----------
    p
        Validated simulator parameters (``wmm.*``).

    Returns
    -------
    numpy.ndarray
        ``(3,)`` T.

    """
    from tethered_ukf.magnetic import earth_field_enu
    return np.asarray(earth_field_enu(p['wmm.latitude_deg'], p['wmm.longitude_deg'],
                                      p['wmm.altitude_m'], p['wmm.decimal_year'],
                                      model=p['wmm.model']), dtype=float)


def magnetometer(quaternion: np.ndarray, b0_T: np.ndarray, errors: SensorErrors,
                 rng: np.random.Generator) -> np.ndarray:
    """
    Magnetometer readings: ``R^T B0 + bias + noise``, body axes, T (paper eq. 51).

    Parameters
    ----------
    quaternion
        ``(n, 4)`` attitude, body to world.
    b0_T
        ``(3,)`` the Earth field, world ENU.
    errors
        The run's errors.
    rng
        The magnetometer's noise stream.

    Returns
    -------
    numpy.ndarray
        ``(n, 3)`` T.

    """
    field = np.einsum('nji,j->ni', rotation_matrix(quaternion), b0_T)
    noise = rng.standard_normal(field.shape) * errors.mag_std_T
    return field + errors.mag_bias_T + noise


def altimeter_range(joint_m: np.ndarray, quaternion: np.ndarray, anchor_m: np.ndarray,
                    platform_quaternion: np.ndarray,
                    altimeter_from_joint_m: np.ndarray) -> np.ndarray:
    """
    Compute the true vertical distance from PA down to the platform plane (paper eq. 49).

    The plane passes through the anchor PS and is spanned by the platform's s1, s2; the
    range is measured along the vertical n3: ``PA - PS = x s1 + y s2 + q_alt n3``, so
    ``q_alt = ((PA - PS) . s3) / (n3 . s3)``.

    Parameters
    ----------
    joint_m
        ``(n, 3)`` PH, world ENU.
    quaternion
        ``(n, 4)`` helicopter attitude, body to world.
    anchor_m
        ``(n, 3)`` PS, world ENU.
    platform_quaternion
        ``(n, 4)`` platform attitude, S to world.
    altimeter_from_joint_m
        ``(3,)`` PA from PH, body axes.

    Returns
    -------
    numpy.ndarray
        ``(n,)`` m (negative when PA is below the plane).

    """
    altimeter = joint_m + rotation_matrix(quaternion) @ altimeter_from_joint_m
    s3 = rotation_matrix(platform_quaternion)[:, :, 2]
    return np.einsum('ij,ij->i', altimeter - anchor_m, s3) / s3[:, 2]


def altimeter(true_range_m: np.ndarray, errors: SensorErrors, rng: np.random.Generator,
              min_range_m: float, max_range_m: float) -> np.ndarray:
    """
    Radar altimeter readings: true range plus zero-mean noise, m, limited to its span.

    Parameters
    ----------
    true_range_m
        ``(n,)`` from :func:`altimeter_range`.
    errors
        The run's errors (the altimeter has no bias).
    rng
        The altimeter's noise stream.
    min_range_m, max_range_m
        The sensor's span.

    Returns
    -------
    numpy.ndarray
        ``(n,)`` m; ``-inf`` below the minimum range and ``+inf`` beyond the maximum
        (REP-117's "too close" and "no return").

    """
    reading = true_range_m + rng.standard_normal(true_range_m.shape) * errors.altimeter_std_m
    reading = np.where(reading < min_range_m, -np.inf, reading)
    return np.where(reading > max_range_m, np.inf, reading)
