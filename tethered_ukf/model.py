"""
Tethered-helicopter process and observation models (paper eqs. 33-53, DESIGN §4).

Everything here is vectorised over sigma-point COLUMNS: a state array ``X`` has shape
``(NX, m) = (19, m)``, a process-noise array ``(NV, m) = (15, m)`` and a measurement-noise
array ``(NN, m) = (6, m)``; single columns ``(19,)`` etc. work too. No Python loop runs
over ``m``. :class:`TetheredHelicopterModel` gives the two callables the SR-UKF core calls,
``f(X, V, u)`` and ``h(X, N, u)``; the pure functions below are the individual equations,
each named after what it computes so the code can be found from the maths.

State (eq. 32), slices of ``X``: ``P`` tether angles q1, q2 (rad) and length q3 (m);
``V`` inertial velocity of the centre of mass HO (ENU, m/s); ``Q`` attitude quaternion
``[q0, q4, q5, q6]`` body (FLU) to inertial (ENU); ``BA`` accelerometer bias (m/s²);
``BG`` gyro bias (rad/s); ``BM`` magnetometer bias (T).

The process noise ``V`` (``f``'s second argument, not the velocity slice; rows
``[na, ng, nba, nbg, nbm]``, 3 each) is in continuous-time DENSITY units, so its
square-root covariance ``Sv`` does not depend on the step ``dt``:

* ``na = V[NA] / √dt`` (m/s² per √Hz -> m/s² per sample): the accelerometer noise of one
  sample is density·√(1/dt); 400 µg/√Hz at 100 Hz is 0.0392 m/s² per sample, and the
  velocity spread after one step is density·√dt.
* ``ng = V[NG] / √dt`` likewise (rad/s per √Hz); a gyro specified as σ rad/s rms per
  sample at rate 1/dt has density σ·√dt.
* bias random walks (eqs. 36-38) ``b += V[NB*] · √dt`` (unit per √s).

Measurement noise ``N`` (rows ``[n_q1, n_q2, n_alt, nm]``) is in the measurement's own
units: rad, rad, m, T. The magnetometer noise is added to ``B_H`` before normalisation,
as eq. 51 says, so its effect on the unit vector is ``nm / |B0|`` across the field.
All six rows are always present (the augmented state keeps a constant size, DESIGN §5);
:meth:`TetheredHelicopterModel.h` returns only the rows of the sensors measured this step.

Integration (eq. 44): forward Euler, ``x_k = x_{k-1} + ẋ(x_{k-1}) dt``, for the tether
state, velocity and biases. Deliberate deviation: the quaternion is propagated with the
exact solution of eq. 35 for a body rate constant over the step,
``q_k = q_{k-1} ⊗ exp(½ [0, ω̃ dt])`` (:func:`tethered_ukf.quaternion.integrate`), which
keeps ``|q|`` instead of growing it by ``√(1 + |ω̃ dt|²/4)`` per step as Euler does.

Sigma-point quaternions are not unit (``x ± γ S`` leaves the unit sphere). The rotation
of a column is that of its DIRECTION ``q / |q|``; the propagated column keeps its norm
(the exact integration is a rotation of the 4-vector). So the norm direction is neither
observed nor driven and its variance stays as it was, rather than collapsing to a
near-singular covariance as renormalising every sigma point would make it; the estimator
should renormalise its mean quaternion after each update.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from . import quaternion as quat
from .quaternion import euler_from_quaternion as euler_angles

__all__ = [
    'BA', 'BG', 'BM', 'N_ALT', 'N_MAG', 'N_Q1', 'N_Q2', 'NA', 'NBA', 'NBG', 'NBM', 'NG',
    'NN', 'NV', 'NX', 'P', 'Q', 'V',
    'MeasurementInput', 'ModelParameters', 'ProcessInput', 'StepInput',
    'TetheredHelicopterModel',
    'altimeter_range', 'euler_angles', 'inertial_acceleration',
    'imu_lever_arm_acceleration', 'joint_rotation', 'magnetometer_direction',
    'measurement_size', 'position_from_anchor', 'tether_direction_body', 'tether_rates',
]

#: State size and layout (eq. 32).
NX = 19
P = slice(0, 3)
V = slice(3, 6)
Q = slice(6, 10)
BA = slice(10, 13)
BG = slice(13, 16)
BM = slice(16, 19)

#: Process-noise size and layout: ``[na, ng, nba, nbg, nbm]`` (eqs. 36-38, 41, 42).
NV = 15
NA = slice(0, 3)
NG = slice(3, 6)
NBA = slice(6, 9)
NBG = slice(9, 12)
NBM = slice(12, 15)

#: Measurement-noise size and layout: ``[n_q1, n_q2, n_alt, nm]`` (eqs. 47-51).
NN = 6
N_Q1 = 0
N_Q2 = 1
N_ALT = 2
N_MAG = slice(3, 6)


def _vector(value: ArrayLike, size: int, name: str) -> np.ndarray:
    a = np.array(value, dtype=float)
    if a.shape != (size,):
        raise ValueError(f'{name} must have shape ({size},), got {a.shape}')
    if not np.all(np.isfinite(a)):
        raise ValueError(f'{name} must be finite, got {a}')
    return a


def _scalar(value: Any, name: str, positive: bool = False) -> float:
    x = float(value)
    if not np.isfinite(x) or (positive and x <= 0.0):
        raise ValueError(f'{name} must be finite{" and > 0" if positive else ""}, got {value!r}')
    return x


def _unit_quaternion(value: ArrayLike, name: str) -> np.ndarray:
    a = _vector(value, 4, name)
    n = float(np.sqrt(a @ a))
    if n < 1e-6:
        raise ValueError(f'{name} must be a non-zero quaternion [w, x, y, z], got {a}')
    return a / n


def _columns(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    # a (k,) array next to (k, m) ones must become (k, 1) to broadcast by column
    if any(a.ndim == 2 for a in arrays):
        return tuple(a[:, np.newaxis] if a.ndim == 1 else a for a in arrays)
    return arrays


@dataclass(frozen=True, eq=False)
class ModelParameters:
    """
    Geometry and constants of the tethered helicopter (paper Fig. 1, eqs. 34, 40, 45-51).

    Attributes
    ----------
    com_above_joint_m
        The distance d (m) of the centre of mass HO above the tether
        joint PH along h3 (eq. 45): ``HO = PH + d h3``.
    imu_from_com_m
        (3,) IMU position from HO, in H (FLU), m (eq. 40).
    altimeter_from_joint_m
        (3,) altimeter position PA from PH, in H (FLU), m (eq. 49).
    gravity_m_s2
        Acceleration of gravity, m/s² (eq. 34); gravity is ``[0, 0, -g]``.
    earth_field_enu_T
        (3,) local Earth field B0 in ENU, T (eq. 51), e.g. from
        :func:`tethered_ukf.magnetic.earth_field_enu`.

    """

    com_above_joint_m: float
    imu_from_com_m: np.ndarray
    altimeter_from_joint_m: np.ndarray
    gravity_m_s2: float
    earth_field_enu_T: np.ndarray

    def __post_init__(self) -> None:
        # frozen: store validated float copies through object.__setattr__ (plain writable
        # arrays, since scipy's Cython routines refuse read-only buffers)
        set_ = object.__setattr__
        set_(self, 'com_above_joint_m', _scalar(self.com_above_joint_m, 'com_above_joint_m'))
        set_(self, 'imu_from_com_m', _vector(self.imu_from_com_m, 3, 'imu_from_com_m'))
        set_(self, 'altimeter_from_joint_m',
             _vector(self.altimeter_from_joint_m, 3, 'altimeter_from_joint_m'))
        set_(self, 'gravity_m_s2', _scalar(self.gravity_m_s2, 'gravity_m_s2', positive=True))
        b0 = _vector(self.earth_field_enu_T, 3, 'earth_field_enu_T')
        if not 0.0 < float(np.sqrt(b0 @ b0)) < 1e-3:
            raise ValueError('earth_field_enu_T must be a non-zero field in Tesla '
                             f'(Earth: 22-67 µT), got {b0}')
        set_(self, 'earth_field_enu_T', b0)


@dataclass
class ProcessInput:
    """
    Exogenous inputs of one time update (eqs. 34-46).

    Attributes
    ----------
    accel_m_s2
        (3,) accelerometer specific force in H, m/s² (≈ [0, 0, +g] at rest).
    gyro_rad_s
        (3,) gyro body rate in H, rad/s, the sample used over this step.
    gyro_prev_rad_s
        (3,) the previous gyro sample, rad/s; ``dω̃/dt`` in eq. 40 is
        ``(gyro - gyro_prev) / dt`` (the bias cancels in the difference). Equal to
        ``gyro_rad_s`` on the first step.
    dt_s
        Step length, s.
    angular_accel_rad_s2
        (3,) ``dω̃/dt`` of eq. 40 when given; otherwise ``(gyro - gyro_prev) / dt_s``. A
        step split at a measurement's stamp passes the whole IMU interval's value.
    platform_velocity_enu_m_s
        (3,) velocity of the anchor PS, ENU, m/s (eq. 46);
        zeros when the platform motion is unknown.
    platform_quat
        (4,) platform attitude qS ``[w, x, y, z]``, S to N (eq. 50); the
        identity when unknown. Normalised on construction.

    """

    accel_m_s2: np.ndarray
    gyro_rad_s: np.ndarray
    gyro_prev_rad_s: np.ndarray
    dt_s: float
    platform_velocity_enu_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    platform_quat: np.ndarray = field(default_factory=lambda: quat.IDENTITY.copy())
    angular_accel_rad_s2: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.angular_accel_rad_s2 is not None:
            self.angular_accel_rad_s2 = _vector(self.angular_accel_rad_s2, 3,
                                                'angular_accel_rad_s2')
        self.accel_m_s2 = _vector(self.accel_m_s2, 3, 'accel_m_s2')
        self.gyro_rad_s = _vector(self.gyro_rad_s, 3, 'gyro_rad_s')
        self.gyro_prev_rad_s = _vector(self.gyro_prev_rad_s, 3, 'gyro_prev_rad_s')
        self.dt_s = _scalar(self.dt_s, 'dt_s', positive=True)
        self.platform_velocity_enu_m_s = _vector(self.platform_velocity_enu_m_s, 3,
                                                 'platform_velocity_enu_m_s')
        self.platform_quat = _unit_quaternion(self.platform_quat, 'platform_quat')

    @classmethod
    def trusted(cls, accel_m_s2: np.ndarray, gyro_rad_s: np.ndarray,
                gyro_prev_rad_s: np.ndarray, dt_s: float,
                platform_velocity_enu_m_s: np.ndarray, platform_quat: np.ndarray,
                angular_accel_rad_s2: np.ndarray | None = None) -> ProcessInput:
        """
        Build one from values the caller has already validated, without checking them.

        For the estimator's inner loop, whose samples were checked when they arrived
        (finite, shaped, a unit platform quaternion, a positive step): validating the same
        vectors again on every step cost as much as the process model itself.
        """
        u = cls.__new__(cls)
        u.accel_m_s2 = np.asarray(accel_m_s2, dtype=float)
        u.gyro_rad_s = np.asarray(gyro_rad_s, dtype=float)
        u.gyro_prev_rad_s = np.asarray(gyro_prev_rad_s, dtype=float)
        u.dt_s = float(dt_s)
        u.platform_velocity_enu_m_s = np.asarray(platform_velocity_enu_m_s, dtype=float)
        u.platform_quat = np.asarray(platform_quat, dtype=float)
        u.angular_accel_rad_s2 = (None if angular_accel_rad_s2 is None
                                  else np.asarray(angular_accel_rad_s2, dtype=float))
        return u


@dataclass
class MeasurementInput:
    """
    Which sensors are in this step's measurement, and the exogenous input of eq. 50.

    Attributes
    ----------
    altimeter
        The radar altimeter row is present (eq. 50).
    magnetometer
        The three unit-field rows are present (eq. 52).
    platform_quat
        (4,) platform attitude qS ``[w, x, y, z]``; the identity when unknown.
    encoders
        The two encoder rows are present (eqs. 47-48; the paper always has them, a
        sample fused at its own stamp may come without them).

    """

    altimeter: bool = False
    magnetometer: bool = False
    platform_quat: np.ndarray = field(default_factory=lambda: quat.IDENTITY.copy())
    encoders: bool = True

    def __post_init__(self) -> None:
        self.altimeter = bool(self.altimeter)
        self.magnetometer = bool(self.magnetometer)
        self.encoders = bool(self.encoders)
        self.platform_quat = _unit_quaternion(self.platform_quat, 'platform_quat')

    @classmethod
    def trusted(cls, altimeter: bool = False, magnetometer: bool = False,
                platform_quat: np.ndarray | None = None,
                encoders: bool = True) -> MeasurementInput:
        """Build one from a unit ``platform_quat`` the caller has checked (no validation)."""
        u = cls.__new__(cls)
        u.altimeter, u.magnetometer, u.encoders = altimeter, magnetometer, encoders
        u.platform_quat = (quat.IDENTITY.copy() if platform_quat is None
                           else np.asarray(platform_quat, dtype=float))
        return u

    @property
    def size(self) -> int:
        """Return the number of rows ``h`` returns: 0 to 6 (eq. 53)."""
        return measurement_size(self.altimeter, self.magnetometer, self.encoders)


@dataclass
class StepInput:
    """The ``u`` the SR-UKF core passes to both ``f`` and ``h`` for one filter step."""

    process: ProcessInput
    measurement: MeasurementInput


def measurement_size(altimeter: bool, magnetometer: bool, encoders: bool = True) -> int:
    """Rows of ``y`` (eq. 53): the 2 encoders, plus 1 altimeter, plus 3 magnetometer."""
    return 2 * int(bool(encoders)) + int(bool(altimeter)) + 3 * int(bool(magnetometer))


def tether_direction_body(q1: ArrayLike, q2: ArrayLike) -> np.ndarray:
    """
    Return the tether direction c3 in H: the third column of ``C = Rx(q1) Ry(q2)`` (eq. 1).

    Parameters
    ----------
    q1, q2
        Joint angles in rad, scalars or (m,) arrays.

    Returns
    -------
    (3,) or (3, m) unit vectors ``[s2, -s1 c2, c1 c2]`` (PS to PH, body axes).

    """
    q1 = np.asarray(q1, dtype=float)
    q2 = np.asarray(q2, dtype=float)
    s1, c1, s2, c2 = np.sin(q1), np.cos(q1), np.sin(q2), np.cos(q2)
    if q1.shape == q2.shape:
        return np.array((s2, -s1 * c2, c1 * c2))
    return np.stack(np.broadcast_arrays(s2, -s1 * c2, c1 * c2))


def joint_rotation(q1: ArrayLike, q2: ArrayLike) -> np.ndarray:
    """
    Return the universal-joint rotation ``C = Rx(q1) @ Ry(q2)``, tether frame in H (eq. 1).

    Parameters
    ----------
    q1, q2
        Joint angles in rad, scalars or (m,) arrays.

    Returns
    -------
    (3, 3), or (m, 3, 3) for arrays.

    """
    q1 = np.asarray(q1, dtype=float)
    q2 = np.asarray(q2, dtype=float)
    s1, c1, s2, c2 = np.broadcast_arrays(np.sin(q1), np.cos(q1), np.sin(q2), np.cos(q2))
    zero = np.zeros_like(s1)
    c = np.array([[c2, zero, s2],
                  [s1 * s2, c1, -s1 * c2],
                  [-c1 * s2, s1, c1 * c2]])
    return c if c.ndim == 2 else c.transpose(2, 0, 1)


def position_from_anchor(p: np.ndarray, q: np.ndarray, d: float) -> np.ndarray:
    """
    Return the position of HO relative to the anchor PS in N (eq. 2 plus the d lever).

    ``p_PS→HO = q3 R(q) c3_H + d R(q) e3``.

    Parameters
    ----------
    p
        (3,) or (3, m) tether state ``[q1 (rad), q2 (rad), q3 (m)]``.
    q
        (4,) or (4, m) unit attitude quaternions, body to inertial.
    d
        Distance of HO above PH along h3, m.

    Returns
    -------
    (3,) or (3, m) position in ENU, m.

    """
    p, q = _columns(np.asarray(p, dtype=float), np.asarray(q, dtype=float))
    r_h = p[2] * tether_direction_body(p[0], p[1])
    r_h[2] += d
    return quat.rotate(q, r_h)


def _apply(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    # R v per column for r (m, 3, 3) from quaternion.rotation_matrix and v (3,) or (3, m)
    return np.einsum('mij,jm->im', r, v if v.ndim == 2 else v[:, np.newaxis])


def _apply_transpose(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    # Rᵀ v per column
    return np.einsum('mji,jm->im', r, v if v.ndim == 2 else v[:, np.newaxis])


def _tether_rates_body(p: np.ndarray, v_rel_body: np.ndarray, omega: np.ndarray,
                       d: float) -> np.ndarray:
    # eq. 46 given Rᵀ (v - vS): see tether_rates
    q1, q2, q3 = p
    s1, c1, s2, c2 = np.sin(q1), np.cos(q1), np.sin(q2), np.cos(q2)
    # the arm of ω: from the point of the body that moves with the tether end, d e3 + q3 c3_H
    a0, a1, a2 = q3 * s2, -q3 * s1 * c2, d + q3 * c1 * c2
    o0, o1, o2 = omega
    w0 = v_rel_body[0] - (o1 * a2 - o2 * a1)
    w1 = v_rel_body[1] - (o2 * a0 - o0 * a2)
    w2 = v_rel_body[2] - (o0 * a1 - o1 * a0)
    # every row has the shape of w, so np.array stacks them (faster than np.stack)
    return np.array((
        -(c1 * w1 + s1 * w2) / (q3 * c2),
        (c2 * w0 + s1 * s2 * w1 - c1 * s2 * w2) / q3,
        s2 * w0 - s1 * c2 * w1 + c1 * c2 * w2,
    ))


def tether_rates(p: np.ndarray, q: np.ndarray, v: np.ndarray, omega: np.ndarray,
                 v_platform: np.ndarray, d: float) -> np.ndarray:
    """
    Return ``ṗ = [q̇1, q̇2, q̇3] = M(p, q) [v; ω; vS]`` (paper eqs. 45-46).

    Differentiating ``HO = PS + q3 c3 + d h3`` (eq. 45) and rotating into H::

        q3 ∂c3_H/∂q1 q̇1 + q3 ∂c3_H/∂q2 q̇2 + c3_H q̇3
            = w = R(q)ᵀ (v - vS) - ω × (d e3 + q3 c3_H)

    with ``∂c3_H/∂q1 = -c2 [0, c1, s1]`` and ``∂c3_H/∂q2 = [c2, s1 s2, -c1 s2]``. The three
    columns are orthogonal (norms ``q3 c2``, ``q3``, 1), so the 3×3 solve is three dot
    products: ``q̇1 = -(c1 w2 + s1 w3) / (q3 c2)``, ``q̇2 = ∂2·w / q3``, ``q̇3 = c3_H·w``.
    Singular at ``q2 = ±90°`` or ``q3 = 0``.

    Parameters
    ----------
    p
        (3,) or (3, m) tether state ``[q1 (rad), q2 (rad), q3 (m)]``.
    q
        (4,) or (4, m) unit attitude quaternions, body to inertial.
    v
        (3,) or (3, m) inertial velocity of HO, ENU, m/s.
    omega
        (3,) or (3, m) body angular rate, H, rad/s.
    v_platform
        (3,) or (3, m) velocity of the anchor PS, ENU, m/s.
    d
        Distance of HO above PH along h3, m.

    Returns
    -------
    (3,) or (3, m) ``[q̇1 (rad/s), q̇2 (rad/s), q̇3 (m/s)]``.

    """
    p, q, v, omega, v_platform = _columns(*(np.asarray(a, dtype=float)
                                            for a in (p, q, v, omega, v_platform)))
    return _tether_rates_body(p, quat.rotate_inverse(q, v - v_platform), omega, d)


def imu_lever_arm_acceleration(omega: np.ndarray, omega_dot: np.ndarray,
                               r_imu: np.ndarray) -> np.ndarray:
    """
    Return ``Δa = ω̇ × r + ω × (ω × r)``, the IMU's acceleration relative to HO (eq. 40).

    Parameters
    ----------
    omega
        (3,) or (3, m) body rate, rad/s.
    omega_dot
        (3,) or (3, m) body angular acceleration, rad/s².
    r_imu
        (3,) or (3, m) IMU position from HO in H, m.

    Returns
    -------
    (3,) or (3, m) acceleration in H, m/s².

    """
    omega, omega_dot, r_imu = _columns(*(np.asarray(a, dtype=float)
                                         for a in (omega, omega_dot, r_imu)))
    # ω × (ω × r) = ω (ω·r) - r |ω|²: two dot products instead of two cross products
    w_dot_r = omega[0] * r_imu[0] + omega[1] * r_imu[1] + omega[2] * r_imu[2]
    w_sq = omega[0] * omega[0] + omega[1] * omega[1] + omega[2] * omega[2]
    return quat.cross(omega_dot, r_imu) + omega * w_dot_r - r_imu * w_sq


def inertial_acceleration(q: np.ndarray, specific_force_com: np.ndarray,
                          gravity_m_s2: float) -> np.ndarray:
    """
    Return ``v̇ = R(q) (ã - Δa) + [0, 0, -g]`` (eq. 34).

    Parameters
    ----------
    q
        (4,) or (4, m) unit attitude quaternions, body to inertial.
    specific_force_com
        (3,) or (3, m) ``ã - Δa``, the specific force at HO in H, m/s².
    gravity_m_s2
        G, m/s².

    Returns
    -------
    (3,) or (3, m) acceleration of HO in ENU, m/s².

    """
    a = quat.rotate(q, specific_force_com)
    a[2] -= gravity_m_s2
    return a


def _platform_normal(q_platform: np.ndarray) -> np.ndarray:
    # s3 = R(qS) e3, the third column of eq. 39
    w, x, y, z = q_platform
    return np.stack(np.broadcast_arrays(2.0 * (x * z + w * y), 2.0 * (y * z - w * x),
                                        1.0 - 2.0 * (x * x + y * y)))


def _altimeter_range_r(p: np.ndarray, r: np.ndarray, s3: np.ndarray,
                       r_joint_alt: np.ndarray) -> np.ndarray:
    # eqs. 49-50 with r = R(q) as (m, 3, 3) and p (3, m): see altimeter_range
    r_h = p[2] * tether_direction_body(p[0], p[1]) + r_joint_alt[:, np.newaxis]
    pa = _apply(r, r_h)
    if s3.ndim == 1:
        s3 = s3[:, np.newaxis]
    return (pa[0] * s3[0] + pa[1] * s3[1] + pa[2] * s3[2]) / s3[2]


def altimeter_range(p: np.ndarray, q: np.ndarray, q_platform: np.ndarray,
                    params: ModelParameters) -> np.ndarray:
    """
    Return the vertical distance q_alt from the altimeter PA down to the platform (eqs. 49-50).

    Eq. 49, ``x s1 + y s2 + q_alt n3 = r`` with ``r = PA - PS = R(q) (q3 c3_H + r_PH→PA)``,
    is a 3×3 linear system in ``(x, y, q_alt)``. Its dot product with the platform normal
    ``s3 = s1 × s2`` removes ``x`` and ``y``: ``q_alt = (r · s3) / (n3 · s3)``, the exact
    solution (Cramer's rule), valid while the platform is not vertical (``s3[2] ≠ 0``).

    Parameters
    ----------
    p
        (3,) or (3, m) tether state ``[q1 (rad), q2 (rad), q3 (m)]``.
    q
        (4,) or (4, m) unit attitude quaternions, body to inertial.
    q_platform
        (4,) or (4, m) unit platform attitude qS, S to N.
    params
        The geometry; uses ``altimeter_from_joint_m``.

    Returns
    -------
    float or (m,) range in m, positive when PA is above the platform plane.

    """
    p, q, q_platform = (np.asarray(a, dtype=float) for a in (p, q, q_platform))
    single = p.ndim == 1 and q.ndim == 1 and q_platform.ndim == 1
    p, q, q_platform = (a if a.ndim == 2 else a[:, np.newaxis] for a in (p, q, q_platform))
    out = _altimeter_range_r(p, quat.rotation_matrix(q), _platform_normal(q_platform),
                             params.altimeter_from_joint_m)
    return float(out[0]) if single else out


def _magnetometer_direction_r(r: np.ndarray, bias_T: np.ndarray, earth_field_enu_T: np.ndarray,
                              noise_T: np.ndarray | None) -> np.ndarray:
    # eqs. 51-52 with r = R(q) as (m, 3, 3): see magnetometer_direction
    b = _apply_transpose(r, earth_field_enu_T) + bias_T
    if noise_T is not None:
        b = b + noise_T
    return b / np.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])


def magnetometer_direction(q: np.ndarray, bias_T: np.ndarray, earth_field_enu_T: np.ndarray,
                           noise_T: np.ndarray | None = None) -> np.ndarray:
    """
    Return the unit magnetometer vector ``B_H / |B_H|`` (eqs. 51-52).

    ``B_H = R(q)ᵀ B0 + bm + nm`` (eq. 51), the noise added before normalisation.

    Parameters
    ----------
    q
        (4,) or (4, m) unit attitude quaternions, body to inertial.
    bias_T
        (3,) or (3, m) magnetometer bias bm, T.
    earth_field_enu_T
        (3,) local field B0 in ENU, T.
    noise_T
        (3,) or (3, m) magnetometer noise nm, T, or None.

    Returns
    -------
    (3,) or (3, m) unit vectors in H (dimensionless).

    """
    q, bias_T = (np.asarray(a, dtype=float) for a in (q, bias_T))
    arrays = [q, bias_T] + ([] if noise_T is None else [np.asarray(noise_T, dtype=float)])
    single = all(a.ndim == 1 for a in arrays)
    q, bias_T, *rest = (a if a.ndim == 2 else a[:, np.newaxis] for a in arrays)
    out = _magnetometer_direction_r(quat.rotation_matrix(q), bias_T,
                                    np.asarray(earth_field_enu_T, dtype=float),
                                    rest[0] if rest else None)
    return out[:, 0] if single else out


def _rotation_rows(q: np.ndarray) -> np.ndarray:
    """Return ``R(q / |q|)`` as a (3, 3, m) array (eq. 39), refusing a zero column."""
    n2 = np.einsum('ij,ij->j', q, q)
    if not n2.min() > 0.0:
        raise ValueError('a sigma point has a zero attitude quaternion')
    # eq. 39 is quadratic in q: on the direction q / |q| it is I + 2 A (q q^T) / |q|^2,
    # one small matmul on the outer products
    r = quat.EQ39_QUADRATIC @ (q[:, np.newaxis] * q[np.newaxis]).reshape(16, -1)
    r *= 2.0 / n2
    r[0::4] += 1.0
    return r.reshape(3, 3, -1)


# Row orders of a cross product a x b = a[_C1] * b[_C2] - a[_C2] * b[_C1], on (3, m) arrays.
_C1 = np.array([1, 2, 0])
_C2 = np.array([2, 0, 1])


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # a x b per column of (3, m) arrays: take() with index arrays is 7x faster than np.cross
    return a.take(_C1, 0) * b.take(_C2, 0) - a.take(_C2, 0) * b.take(_C1, 0)


def _propagate(X: np.ndarray, noise: np.ndarray, pu: ProcessInput,
               prm: ModelParameters) -> np.ndarray:
    """
    Return ``f`` on (19, m) states and (15, m) or (15, 1) noise (eqs. 33-46).

    The same equations as the pure functions above, written straight on blocks of rows
    of the sigma points (the filter's inner loop: no validation, few array operations,
    since on 81 columns each numpy call costs more than its arithmetic).
    """
    dt = pu.dt_s
    sqrt_dt = math.sqrt(dt)
    r = _rotation_rows(X[Q])                                                     # eq. 39
    # eqs. 41-42 at once: the accelerometer and gyro rows are adjacent in the input, the
    # biases (BA, BG) in X and the noises (NA, NG) in V
    imu = np.concatenate((pu.accel_m_s2, pu.gyro_rad_s))
    aw = imu[:, np.newaxis] - X[BA.start:BG.stop]
    aw -= noise[NA.start:NG.stop] * (1.0 / sqrt_dt)
    a_t, w_t = aw[:3], aw[3:]
    # the raw difference: the bias cancels, and the noise of the previous sample is not
    # in this step's noise vector
    w_dot = (pu.angular_accel_rad_s2 if pu.angular_accel_rad_s2 is not None
             else (pu.gyro_rad_s - pu.gyro_prev_rad_s) / dt)
    r_imu = prm.imu_from_com_m
    # eq. 40, Δa = ω̇ × r + ω (ω·r) - r |ω|², where ω̇ × r is one vector for every column
    w_sq = np.einsum('ij,ij->j', w_t, w_t)
    specific = a_t - w_t * (r_imu @ w_t)
    specific += r_imu[:, np.newaxis] * w_sq
    specific -= _cross_rows(w_dot, r_imu)[:, np.newaxis]
    v_dot = np.einsum('ijm,jm->im', r, specific)                                 # eq. 34
    v_dot[2] -= prm.gravity_m_s2
    v_rel_body = np.einsum('jim,jm->im', r,
                           X[V] - pu.platform_velocity_enu_m_s[:, np.newaxis])

    # eq. 46 (see tether_rates): w = Rᵀ (v - vS) - ω × (d e3 + q3 c3_H), then three dot
    # products with the orthogonal columns of the tether's Jacobian
    sin12, cos12 = np.sin(X[0:2]), np.cos(X[0:2])
    s1, s2 = sin12
    c1, c2 = cos12
    q3 = X[2]
    s1c2 = s1 * c2
    c1c2 = c1 * c2
    c3 = np.array((s2, -s1c2, c1c2))
    arm = q3 * c3
    arm[2] += prm.com_above_joint_m
    w = v_rel_body - _cross_rows(w_t, arm)
    w0, w1, w2 = w
    inv_q3 = 1.0 / q3
    out = np.empty_like(X)
    dt_q3 = dt * inv_q3                                                          # eq. 44
    out[0] = X[0] - (c1 * w1 + s1 * w2) * (dt_q3 / c2)
    out[1] = X[1] + (c2 * w0 + s2 * (s1 * w1 - c1 * w2)) * dt_q3
    out[2] = q3 + np.einsum('ij,ij->j', c3, w) * dt
    out[V] = X[V] + v_dot * dt
    # eq. 35, q ⊗ exp(½ [0, ω dt]) with |ω dt| = a: the vector part is ω dt sin(a/2) / a,
    # which floating point gives to an ulp for any a > 0 (sin of a tiny angle is exact);
    # at a = 0 the floor makes it 0 · 0 = 0, the limit
    angle = np.sqrt(w_sq) * dt
    half = 0.5 * angle
    dq = np.empty((4, X.shape[1]))
    dq[0] = np.cos(half)
    dq[1:] = w_t * (np.sin(half) * dt / np.maximum(angle, 1e-300))
    out[Q] = quat.multiply(X[Q], dq)
    # eqs. 36-38: the three bias walks are adjacent rows of X and of the noise
    out[BA.start:BM.stop] = X[BA.start:BM.stop] + noise[NBA.start:NBM.stop] * sqrt_dt
    return out


class TetheredHelicopterModel:
    """
    The SR-UKF's process model ``f`` (eqs. 33-46) and observation model ``h`` (47-53).

    ``f(X, V, u)`` and ``h(X, N, u)`` take ``u`` as a :class:`StepInput` (``f`` reads
    ``u.process``, ``h`` reads ``u.measurement``) or directly as a :class:`ProcessInput`
    / :class:`MeasurementInput`. See the module docstring for the noise conventions.
    """

    def __init__(self, params: ModelParameters) -> None:
        if not isinstance(params, ModelParameters):
            raise TypeError(f'params must be ModelParameters, got {type(params).__name__}')
        self.params = params

    @staticmethod
    def _state(X: np.ndarray) -> tuple[np.ndarray, bool]:
        X = np.asarray(X, dtype=float)
        if X.ndim == 1:
            X = X[:, np.newaxis]
            single = True
        else:
            single = False
        if X.ndim != 2 or X.shape[0] != NX:
            raise ValueError(f'X must have shape ({NX},) or ({NX}, m), got {X.shape}')
        return X, single

    @staticmethod
    def _noise(noise: np.ndarray | None, rows: int, m: int, name: str) -> np.ndarray:
        if noise is None:
            return np.zeros((rows, 1))
        noise = np.asarray(noise, dtype=float)
        if noise.ndim == 1:
            noise = noise[:, np.newaxis]
        if noise.ndim != 2 or noise.shape[0] != rows or noise.shape[1] not in (1, m):
            raise ValueError(f'{name} must have shape ({rows},) or ({rows}, {m}), '
                             f'got {noise.shape}')
        return noise

    def f(self, X: np.ndarray, process_noise: np.ndarray | None,
          u: StepInput | ProcessInput) -> np.ndarray:
        """
        Propagate sigma points over one step (eqs. 33-46, integrated per eq. 44).

        Parameters
        ----------
        X
            (19,) or (19, m) states at step k-1.
        process_noise
            (15,) or (15, m) process-noise sigma points V (densities, see the
            module docstring), or None for no noise.
        u
            :class:`StepInput` or :class:`ProcessInput`.

        Returns
        -------
        States at step k, the shape of ``X``.

        """
        pu = getattr(u, 'process', u)
        X, single = self._state(X)
        noise = self._noise(process_noise, NV, X.shape[1], 'process_noise')
        out = _propagate(X, noise, pu, self.params)
        return out[:, 0] if single else out

    def f_mean(self, x: np.ndarray, u: StepInput | ProcessInput) -> np.ndarray:
        """
        Propagate one state over one step without noise: ``f(x, None, u)`` in floats.

        The output predictor's step (once per published estimate): the equations of
        :func:`_propagate` written on Python floats, since numpy's per-call cost on one
        column is five times the arithmetic. Agrees with :meth:`f` to rounding.

        Parameters
        ----------
        x
            (19,) state at step k-1.
        u
            :class:`StepInput` or :class:`ProcessInput`.

        Returns
        -------
        (19,) state at step k.

        """
        pu = getattr(u, 'process', u)
        prm = self.params
        (p1, p2, p3, v0, v1, v2, qw, qx, qy, qz, ba0, ba1, ba2, bg0, bg1, bg2, bm0, bm1,
         bm2) = np.asarray(x, dtype=float).tolist()
        dt = pu.dt_s
        n2 = qw * qw + qx * qx + qy * qy + qz * qz
        if not n2 > 0.0:
            raise ValueError('a sigma point has a zero attitude quaternion')
        k = 2.0 / n2                                                             # eq. 39
        r00, r01, r02 = 1.0 - k * (qy * qy + qz * qz), k * (qx * qy - qw * qz), \
            k * (qx * qz + qw * qy)
        r10, r11, r12 = k * (qx * qy + qw * qz), 1.0 - k * (qx * qx + qz * qz), \
            k * (qy * qz - qw * qx)
        r20, r21, r22 = k * (qx * qz - qw * qy), k * (qy * qz + qw * qx), \
            1.0 - k * (qx * qx + qy * qy)
        acc, gyro = pu.accel_m_s2, pu.gyro_rad_s
        # tolist(): Python floats of the float64 values, exactly, in one call
        acc0, acc1, acc2 = np.asarray(acc, dtype=float).tolist()
        gyro0, gyro1, gyro2 = np.asarray(gyro, dtype=float).tolist()
        a0, a1, a2 = acc0 - ba0, acc1 - ba1, acc2 - ba2                          # eq. 41
        w0, w1, w2 = gyro0 - bg0, gyro1 - bg1, gyro2 - bg2                       # eq. 42
        wd = (pu.angular_accel_rad_s2 if pu.angular_accel_rad_s2 is not None
              else (pu.gyro_rad_s - pu.gyro_prev_rad_s) / dt)
        d0, d1, d2 = np.asarray(wd, dtype=float).tolist()
        rx, ry, rz = prm.imu_from_com_m.tolist()
        # eq. 40: specific force at HO, ã - ω̇ × r - ω (ω·r) + r |ω|²
        w_dot_r = w0 * rx + w1 * ry + w2 * rz
        w_sq = w0 * w0 + w1 * w1 + w2 * w2
        s0 = a0 - w0 * w_dot_r + rx * w_sq - (d1 * rz - d2 * ry)
        s1 = a1 - w1 * w_dot_r + ry * w_sq - (d2 * rx - d0 * rz)
        s2 = a2 - w2 * w_dot_r + rz * w_sq - (d0 * ry - d1 * rx)
        vd0 = r00 * s0 + r01 * s1 + r02 * s2                                     # eq. 34
        vd1 = r10 * s0 + r11 * s1 + r12 * s2
        vd2 = r20 * s0 + r21 * s1 + r22 * s2 - prm.gravity_m_s2
        vp = pu.platform_velocity_enu_m_s
        vp0, vp1, vp2 = np.asarray(vp, dtype=float).tolist()
        e0, e1, e2 = v0 - vp0, v1 - vp1, v2 - vp2
        b0 = r00 * e0 + r10 * e1 + r20 * e2                                      # Rᵀ (v - vS)
        b1 = r01 * e0 + r11 * e1 + r21 * e2
        b2 = r02 * e0 + r12 * e1 + r22 * e2
        sn1, cs1, sn2, cs2 = math.sin(p1), math.cos(p1), math.sin(p2), math.cos(p2)
        c0, c1, c2 = sn2, -sn1 * cs2, cs1 * cs2                                  # eq. 46
        m0, m1, m2 = p3 * c0, p3 * c1, p3 * c2 + prm.com_above_joint_m
        t0 = b0 - (w1 * m2 - w2 * m1)
        t1 = b1 - (w2 * m0 - w0 * m2)
        t2 = b2 - (w0 * m1 - w1 * m0)
        dt_q3 = dt / p3
        angle = math.sqrt(w_sq) * dt                                             # eq. 35
        half = 0.5 * angle
        dw = math.cos(half)
        scale = math.sin(half) * dt / max(angle, 1e-300)
        dx, dy, dz = w0 * scale, w1 * scale, w2 * scale
        return np.array((
            p1 - (cs1 * t1 + sn1 * t2) * (dt_q3 / cs2),                          # eq. 44
            p2 + (cs2 * t0 + sn2 * (sn1 * t1 - cs1 * t2)) * dt_q3,
            p3 + (c0 * t0 + c1 * t1 + c2 * t2) * dt,
            v0 + vd0 * dt, v1 + vd1 * dt, v2 + vd2 * dt,
            qw * dw - qx * dx - qy * dy - qz * dz,
            qw * dx + qx * dw + qy * dz - qz * dy,
            qw * dy - qx * dz + qy * dw + qz * dx,
            qw * dz + qx * dy - qy * dx + qz * dw,
            ba0, ba1, ba2, bg0, bg1, bg2, bm0, bm1, bm2))                        # 36-38

    def h(self, X: np.ndarray, measurement_noise: np.ndarray | None,
          u: StepInput | MeasurementInput) -> np.ndarray:
        """
        Predict the measurement of this step (eqs. 47-53).

        Parameters
        ----------
        X
            (19,) or (19, m) states.
        measurement_noise
            (6,) or (6, m) measurement-noise sigma points N,
            ``[n_q1, n_q2, n_alt, nm(3)]`` in rad, rad, m, T, or None; the rows of absent
            sensors are ignored.
        u
            :class:`StepInput` or :class:`MeasurementInput`.

        Returns
        -------
        (ny,) or (ny, m) with rows ``[q1, q2]`` if the encoders are present, then
        ``q_alt`` (m) if the altimeter is present, then the unit magnetometer vector
        (3 rows) if the magnetometer is.

        """
        mu = getattr(u, 'measurement', u)
        X, single = self._state(X)
        m = X.shape[1]
        noise = self._noise(measurement_noise, NN, m, 'measurement_noise')
        y = np.empty((mu.size, m))
        row = 0
        if mu.encoders:
            y[0] = X[0] + noise[N_Q1]                                            # eq. 47
            y[1] = X[1] + noise[N_Q2]                                            # eq. 48
            row = 2
        if mu.altimeter or mu.magnetometer:
            # R(q / |q|) as (3, 3, m): the equations of altimeter_range and
            # magnetometer_direction written on it directly (the filter's inner loop)
            r = _rotation_rows(X[Q])
        if mu.altimeter:
            s3 = _platform_normal(mu.platform_quat)
            r_h = X[2] * tether_direction_body(X[0], X[1])
            r_h += self.params.altimeter_from_joint_m[:, np.newaxis]
            pa = np.einsum('ijm,jm->im', r, r_h)                                 # eq. 49
            y[row] = (s3 @ pa) / s3[2] + noise[N_ALT]                            # eq. 50
            row += 1
        if mu.magnetometer:
            b = np.einsum('jim,j->im', r, self.params.earth_field_enu_T)        # eq. 51
            b += X[BM]
            b += noise[N_MAG]
            y[row:row + 3] = b / np.sqrt(np.einsum('ij,ij->j', b, b))           # eq. 52
        return y[:, 0] if single else y
