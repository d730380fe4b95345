"""
What the estimator publishes: :class:`Estimate`, and how the filter state becomes one.

The filter runs on the delayed fusion horizon (:mod:`tethered_ukf.horizon`); the
published estimate is stamped with the newest IMU sample. :class:`OutputPredictor`
carries the horizon's mean forward over the IMU samples of the lag, the role of PX4
EKF2's output predictor: each new IMU sample extends the predicted chain by one step of
the process model (eqs. 33-46, noise-free), and each time the horizon advances, the
difference between its new posterior and the chain's state at the same stamp is applied
to the whole chain (additively, and for the attitude as a rotation on the left), so the
output is the horizon's estimate propagated through the newest IMU data, to first order
in the correction, and never drifts from it. The published covariances are those of the
horizon (at most the lag older); the process noise over the lag (gyro 0.05 deg/s rms per
sample, about 0.001 deg over 60 ms) is far below them.

:func:`describe` turns a state and the horizon's square-root covariance into the
published quantities: position, rotation and body velocity are nonlinear in the state,
so their joint covariance comes from the posterior sigma points ``x +- sqrt(nx) S`` (an
unscented transform with alpha = 1, beta = 2), with the rotation of each point taken
exactly as the rotation vector of ``q_i q^-1`` (fixed ENU axes).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
import math

import numpy as np

from . import model
from . import quaternion as quat
from .samples import ImuSample

__all__ = ['Estimate', 'OutputPredictor', 'describe']

#: Weights of the unscented transform of the published quantities: the 2 nx + 1 posterior
#: points x +- sqrt(nx) S (alpha = 1, beta = 2, kappa = 0).
_OUTPUT_WM = np.full(2 * model.NX + 1, 0.5 / model.NX)
_OUTPUT_WM[0] = 0.0
_OUTPUT_WC = _OUTPUT_WM.copy()
_OUTPUT_WC[0] = 2.0


@dataclass(frozen=True)
class Estimate:
    """
    The estimate after one filter step, stamped with the IMU sample it was propagated to.

    Attributes
    ----------
    stamp_s, stamp_ns
        Time of the data this describes, s, and as the IMU message's exact integer ns.
    state, covariance
        (19,) state ``[q1, q2, q3, v, q, ba, bg, bm]`` and its (19, 19) covariance.
    tether, tether_std
        ``[q1 (rad), q2 (rad), q3 (m)]`` and their standard deviations.
    position_enu_m
        p_PS->HO, the centre of mass relative to the anchor, ENU axes.
    quaternion
        Unit body-to-ENU attitude ``[q0, q4, q5, q6]``.
    euler_rad
        roll, pitch, yaw by the paper's eqs. 54-56.
    pose_covariance
        (6, 6) covariance of ``[position (m), rotation (rad)]``; the rotation is a small
        rotation about the fixed ENU axes (the ``nav_msgs/Odometry`` convention), from the
        filter's own posterior sigma points (an unscented transform, exact rotation
        vectors, no linearisation).
    velocity_enu_m_s, velocity_body_m_s
        Velocity of HO (inertial, ENU) and the same vector in the body axes.
    angular_rate_body_rad_s
        Bias-corrected body rate of the latest IMU sample.
    twist_covariance
        (6, 6) covariance of ``[velocity_body, angular_rate_body]`` (the angular block
        adds the gyroscope's white noise to the bias uncertainty).
    accel_bias_m_s2, gyro_bias_rad_s, mag_bias_T
        Bias estimates.
    platform_known
        Whether platform motion was fed to this step.
    sensors
        The sensors fused by the filter steps of this tick: a subset of ``encoders``,
        ``altimeter``, ``magnetometer`` (empty when none was).
    innovation, nis
        Innovation of the last measurement update of this tick and the normalised
        innovation squared per sensor fused in this tick (the magnetometer's in its 2-D
        tangent plane, see :mod:`tethered_ukf.fusion`).
    step_time_s
        Wall time of this tick: the filter steps it ran and this estimate's computation.
    fusion_stamp_s
        Time of the fusion horizon the filter had reached (``stamp_s`` minus the lag):
        the estimate is that state carried forward to ``stamp_s`` by the IMU samples in
        between (:class:`OutputPredictor`), while the covariances are the horizon's.
    initialising
        True for the estimates of the first ``initialising_s`` after an initialisation
        (the biases are not yet observed).
    health, health_reasons
        ``ok``, ``warn`` or ``error`` and why, from the integrity monitor
        (:mod:`tethered_ukf.integrity`): never ``ok`` while the innovations say the
        estimate is wrong.

    """

    stamp_s: float
    stamp_ns: int
    state: np.ndarray
    covariance: np.ndarray
    tether: np.ndarray
    tether_std: np.ndarray
    position_enu_m: np.ndarray
    quaternion: np.ndarray
    euler_rad: np.ndarray
    pose_covariance: np.ndarray
    velocity_enu_m_s: np.ndarray
    velocity_body_m_s: np.ndarray
    angular_rate_body_rad_s: np.ndarray
    twist_covariance: np.ndarray
    accel_bias_m_s2: np.ndarray
    gyro_bias_rad_s: np.ndarray
    mag_bias_T: np.ndarray
    platform_known: bool
    sensors: tuple[str, ...]
    innovation: np.ndarray | None
    nis: Mapping[str, float]
    step_time_s: float
    fusion_stamp_s: float = math.nan
    initialising: bool = False
    health: str = 'ok'
    health_reasons: tuple[str, ...] = ()


def describe(x: np.ndarray, x_horizon: np.ndarray, S: np.ndarray, imu: ImuSample,
             com_above_joint_m: float, gyro_noise_rms_rad_s: float, **fields) -> Estimate:
    """
    Turn a state into an :class:`Estimate` (see the module notes).

    Parameters
    ----------
    x
        (19,) the published state (the horizon's, carried to ``imu``).
    x_horizon, S
        The horizon's mean and lower-triangular covariance factor: the covariances.
    imu
        The IMU sample the estimate is stamped with (its rate is the published rate).
    com_above_joint_m
        d, for the position of HO.
    gyro_noise_rms_rad_s
        Added to the angular-rate variance.
    fields
        The remaining :class:`Estimate` fields (``platform_known``, ``sensors``, ...).

    """
    nx = model.NX
    g = math.sqrt(nx)
    # The 2 nx + 1 posterior points and, as one more column, the published state: the
    # same vectorised transform gives the published position and body velocity.
    X = np.empty((nx, 2 * nx + 2))
    X[:, :2 * nx + 1] = x_horizon[:, None]
    X[:, 1:nx + 1] += g * S
    X[:, nx + 1:2 * nx + 1] -= g * S
    X[:, -1] = x
    q_points = quat.normalise(X[model.Q])
    r = quat.rotation_matrix(q_points)                      # (m, 3, 3)
    arm = X[model.P.stop - 1] * model.tether_direction_body(X[0], X[1])
    arm[2] += com_above_joint_m
    position_points = np.einsum('mij,jm->im', r, arm)     # eq. 2 with the d lever
    v_body_points = np.einsum('mji,jm->im', r, X[model.V])
    rotation = quat.to_rotation_vector(quat.multiply(q_points[:, :-1],
                                                     quat.conjugate(x_horizon[model.Q])))
    Z = np.empty((12, 2 * nx + 1))
    Z[0:3] = position_points[:, :-1]
    Z[3:6] = rotation
    Z[6:9] = v_body_points[:, :-1]
    Z[9:12] = -X[model.BG, :-1]
    z_mean = Z @ _OUTPUT_WM
    z_mean[3:6] = 0.0                     # the rotation is measured from the mean
    dZ = Z - z_mean[:, None]
    C = (dZ * _OUTPUT_WC) @ dZ.T
    twist_cov = C[6:, 6:].copy()
    twist_cov[3:, 3:] += np.eye(3) * gyro_noise_rms_rad_s ** 2
    P = S @ S.T
    q = q_points[:, -1].copy()
    return Estimate(
        stamp_s=imu.stamp_s,
        stamp_ns=imu.stamp_ns if imu.stamp_ns is not None else round(imu.stamp_s * 1e9),
        state=x.copy(), covariance=P,
        tether=x[model.P].copy(), tether_std=np.sqrt(np.diag(P)[model.P]),
        position_enu_m=position_points[:, -1].copy(),
        quaternion=q, euler_rad=quat.euler_from_quaternion(q),
        pose_covariance=C[:6, :6], velocity_enu_m_s=x[model.V].copy(),
        velocity_body_m_s=v_body_points[:, -1].copy(),
        angular_rate_body_rad_s=np.asarray(imu.gyro_rad_s) - x[model.BG],
        twist_covariance=twist_cov, accel_bias_m_s2=x[model.BA].copy(),
        gyro_bias_rad_s=x[model.BG].copy(), mag_bias_T=x[model.BM].copy(), **fields)


Propagate = Callable[[np.ndarray, ImuSample, ImuSample], np.ndarray]


class OutputPredictor:
    """
    The horizon's mean carried forward to the newest IMU sample (see the module notes).

    Parameters
    ----------
    propagate
        ``propagate(x, previous_imu, imu) -> x``: one noise-free step of the process model.

    """

    def __init__(self, propagate: Propagate) -> None:
        self._propagate = propagate
        self.clear()

    def clear(self) -> None:
        """Forget the chain (after a reset)."""
        self._stamps: list[float] = []
        # (19, n): the chain's states as columns, oldest first (a few columns: the lag)
        self._chain = np.empty((model.NX, 0))
        self._last_imu: ImuSample | None = None

    def follow(self, x_horizon: np.ndarray, horizon_imu: ImuSample,
               pending: tuple[ImuSample, ...]) -> np.ndarray:
        """
        Return the output state at the newest IMU sample.

        Parameters
        ----------
        x_horizon
            The filter's posterior at ``horizon_imu``.
        horizon_imu
            The IMU sample the horizon has reached.
        pending
            The IMU samples after it, oldest first (the newest last).

        """
        t_h = horizon_imu.stamp_s
        stamps = self._stamps
        old = 0
        while old < len(stamps) and stamps[old] < t_h:
            old += 1
        if old:
            del stamps[:old]
            self._chain = self._chain[:, old:]
        if not stamps or stamps[0] != t_h:
            # No chain through the horizon (start, reset): build it from the horizon.
            self._stamps = stamps = [t_h]
            self._chain = x_horizon[:, None].copy()
            self._last_imu = horizon_imu
        else:
            self._correct(x_horizon)
        for imu in pending:
            if imu.stamp_s > stamps[-1]:
                x = self._propagate(self._chain[:, -1], self._last_imu, imu)
                self._chain = np.column_stack((self._chain, x))
                stamps.append(imu.stamp_s)
                self._last_imu = imu
        return self._chain[:, -1].copy()

    def _correct(self, x_horizon: np.ndarray) -> None:
        """Shift the chain by the horizon's correction at its first stamp."""
        chain = self._chain.copy()                             # (19, n)
        error = x_horizon - chain[:, 0]
        rotation = quat.multiply(x_horizon[model.Q], quat.conjugate(chain[model.Q, 0]))
        chain += error[:, None]
        chain[model.Q] = quat.normalise(quat.multiply(rotation[:, None], chain[model.Q]
                                                      - error[model.Q, None]))
        self._chain = chain
