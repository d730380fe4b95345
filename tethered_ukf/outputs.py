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
sample, about 0.001 deg over 60 ms) is far below them. With the kernel loaded the whole
of :meth:`OutputPredictor.follow` runs compiled (:func:`tethered_ukf.outputs_numba.follow`,
``Kernel.follow``: the old columns dropped, the correction, the new steps; equal to
rounding); otherwise, or when it declines, the code here runs, the chain's steps by
``Estimator._propagate_mean``, compiled (:func:`tethered_ukf.outputs_numba.propagate_mean`)
or in floats (``TetheredHelicopterModel.f_mean``).

:func:`describe` turns a state and the horizon's square-root covariance into the
published quantities: position, rotation and body velocity are nonlinear in the state,
so their joint covariance comes from the posterior sigma points ``x +- sqrt(nx) S`` (an
unscented transform with alpha = 1, beta = 2), with the rotation of each point taken
exactly as the rotation vector of ``q_i q^-1`` (fixed ENU axes). When the estimator's
compiled kernel is loaded (``ukf.kernel``, :mod:`tethered_ukf.srukf_kernel`), the same
transform runs compiled (:mod:`tethered_ukf.outputs_numba`, equal to rounding); the code
here is the reference, and runs when the kernel is absent or declines.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
import dataclasses
from dataclasses import dataclass, field
from functools import cached_property
import math
from typing import Any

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
_GAMMA = math.sqrt(model.NX)
#: The state rows the position, rotation and body velocity depend on (q1..q3, v, q): a
#: posterior point that moves none of them (a bias column of the lower-triangular S) has
#: the mean's values there, which are not computed again.
_MOVING_ROWS = model.Q.stop
#: (p ⊗ c)_i = sum_j M(c)[i, j] p_j: M(c) = _RIGHT_PRODUCT @ c (right multiplication by c).
_RIGHT_PRODUCT = quat.HAMILTON.reshape(4, 4, 4)
_GIMBAL_LOCK_COS = 1e-8


def _euler(q: np.ndarray) -> np.ndarray:
    """Return :func:`tethered_ukf.quaternion.euler_from_quaternion` of one (4,), in floats."""
    # once per estimate: float arithmetic instead of a dozen numpy calls on one column
    q0, q4, q5, q6 = q.tolist()
    r23 = 2.0 * (q5 * q6 - q0 * q4)
    r33 = q0 * q0 - q4 * q4 - q5 * q5 + q6 * q6
    r13 = 2.0 * (q4 * q6 + q0 * q5)
    roll = math.atan2(-r23, r33)
    pitch = math.asin(min(max(r13, -1.0), 1.0))
    yaw = math.atan2(-2.0 * (q4 * q5 - q0 * q6), q0 * q0 + q4 * q4 - q5 * q5 - q6 * q6)
    if math.hypot(r23, r33) < _GIMBAL_LOCK_COS:
        # gimbal lock: the whole rotation about the locked axis in roll (as there)
        r21 = 2.0 * (q4 * q5 + q0 * q6)
        r22 = q0 * q0 - q4 * q4 + q5 * q5 - q6 * q6
        roll, yaw = math.atan2(float((r13 > 0.0) - (r13 < 0.0)) * r21, r22), 0.0
    return np.array((roll, pitch, yaw))


def _pose_and_body_velocity(x: np.ndarray,
                            d: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the unit quaternion, the position of HO (eq. 2, ENU) and R^T v of a state."""
    # in floats (once per estimate); the sums in the order of the vectorised code's
    p1, p2, p3, v0, v1, v2, q0, q4, q5, q6 = x[:model.Q.stop].tolist()
    n = math.sqrt(((q0 * q0 + q4 * q4) + q5 * q5) + q6 * q6)
    if not (math.isfinite(n) and n > 0.0):
        raise ValueError('cannot normalise a zero or non-finite quaternion')
    q0, q4, q5, q6 = q0 / n, q4 / n, q5 / n, q6 / n
    # eq. 39
    r00 = 1.0 + 2.0 * (-q5 * q5 - q6 * q6)
    r01 = 2.0 * (q4 * q5 - q0 * q6)
    r02 = 2.0 * (q4 * q6 + q0 * q5)
    r10 = 2.0 * (q4 * q5 + q0 * q6)
    r11 = 1.0 + 2.0 * (-q4 * q4 - q6 * q6)
    r12 = 2.0 * (q5 * q6 - q0 * q4)
    r20 = 2.0 * (q4 * q6 - q0 * q5)
    r21 = 2.0 * (q5 * q6 + q0 * q4)
    r22 = 1.0 + 2.0 * (-q4 * q4 - q5 * q5)
    s1, c1, s2, c2 = math.sin(p1), math.cos(p1), math.sin(p2), math.cos(p2)
    a0, a1, a2 = p3 * s2, p3 * (-s1 * c2), p3 * (c1 * c2) + d
    return (np.array((q0, q4, q5, q6)),
            np.array((r00 * a0 + r01 * a1 + r02 * a2, r10 * a0 + r11 * a1 + r12 * a2,
                      r20 * a0 + r21 * a1 + r22 * a2)),
            np.array((r00 * v0 + r10 * v1 + r20 * v2, r01 * v0 + r11 * v1 + r21 * v2,
                      r02 * v0 + r12 * v1 + r22 * v2)))


@dataclass(frozen=True)
class Estimate:
    """
    The estimate after one filter step, stamped with the IMU sample it was propagated to.

    The published quantities derived from the state and the horizon's covariance factor
    (all but the first block below) are computed when first read and kept: a consumer
    that reads none of them (a tick whose estimate is not published) does not pay for
    their unscented transform. Their values are the same whenever they are read.

    Attributes
    ----------
    stamp_s, stamp_ns
        Time of the data this describes, s, and as the IMU message's exact integer ns.
    state
        (19,) state ``[q1, q2, q3, v, q, ba, bg, bm]``.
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
        Wall time of this tick: the filter steps it ran, the output predictor and the
        integrity monitor (not the published quantities computed when first read).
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
    horizon_state, sqrt_covariance
        The horizon's mean (19,) and lower-triangular covariance factor (19, 19).
    gyro_rad_s, com_above_joint_m, gyro_noise_rms_rad_s
        The IMU sample's body rate, d, and the gyroscope noise added to the angular-rate
        variance: what the published quantities are computed from.
    kernel
        The estimator's compiled kernel (:class:`tethered_ukf.srukf_kernel.Kernel`), which
        computes the pose and twist covariances when it is loaded (the same transform, to
        rounding), or None: then, and whenever it declines, this module's numpy code does.
    covariance
        (19, 19) covariance of the state (the horizon's).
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

    """

    stamp_s: float
    stamp_ns: int
    state: np.ndarray
    platform_known: bool
    sensors: tuple[str, ...]
    innovation: np.ndarray | None
    nis: Mapping[str, float]
    step_time_s: float
    fusion_stamp_s: float = math.nan
    initialising: bool = False
    health: str = 'ok'
    health_reasons: tuple[str, ...] = ()
    horizon_state: np.ndarray = field(default=None, repr=False)
    sqrt_covariance: np.ndarray = field(default=None, repr=False)
    gyro_rad_s: np.ndarray = field(default=None, repr=False)
    com_above_joint_m: float = 0.0
    gyro_noise_rms_rad_s: float = 0.0
    kernel: Any = field(default=None, repr=False, compare=False)

    @cached_property
    def covariance(self) -> np.ndarray:
        """Return the (19, 19) covariance of the state."""
        S = self.sqrt_covariance
        return S @ S.T

    @cached_property
    def tether(self) -> np.ndarray:
        """Return ``[q1 (rad), q2 (rad), q3 (m)]``."""
        return self.state[model.P].copy()

    @cached_property
    def tether_std(self) -> np.ndarray:
        """Return the standard deviations of q1, q2 (rad) and q3 (m)."""
        return np.sqrt(np.diag(self.covariance)[model.P])

    @cached_property
    def _pose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return _pose_and_body_velocity(self.state, self.com_above_joint_m)

    @cached_property
    def quaternion(self) -> np.ndarray:
        """Return the unit body-to-ENU attitude ``[q0, q4, q5, q6]``."""
        return self._pose[0]

    @cached_property
    def position_enu_m(self) -> np.ndarray:
        """Return p_PS->HO, m, ENU axes."""
        return self._pose[1]

    @cached_property
    def velocity_body_m_s(self) -> np.ndarray:
        """Return the velocity of HO in the body axes, m/s."""
        return self._pose[2]

    @cached_property
    def euler_rad(self) -> np.ndarray:
        """Return roll, pitch, yaw, rad (eqs. 54-56)."""
        return _euler(self.quaternion)

    @cached_property
    def velocity_enu_m_s(self) -> np.ndarray:
        """Return the velocity of HO, ENU, m/s."""
        return self.state[model.V].copy()

    @cached_property
    def angular_rate_body_rad_s(self) -> np.ndarray:
        """Return the bias-corrected body rate of the latest IMU sample, rad/s."""
        return np.asarray(self.gyro_rad_s) - self.state[model.BG]

    @cached_property
    def accel_bias_m_s2(self) -> np.ndarray:
        """Return the accelerometer bias estimate, m/s^2."""
        return self.state[model.BA].copy()

    @cached_property
    def gyro_bias_rad_s(self) -> np.ndarray:
        """Return the gyroscope bias estimate, rad/s."""
        return self.state[model.BG].copy()

    @cached_property
    def mag_bias_T(self) -> np.ndarray:
        """Return the magnetometer bias estimate, T."""
        return self.state[model.BM].copy()

    @cached_property
    def _covariances(self) -> tuple[np.ndarray, np.ndarray]:
        if self.kernel is not None:
            compiled = self.kernel.published_covariances(
                self.horizon_state, self.sqrt_covariance, self.com_above_joint_m,
                self.gyro_noise_rms_rad_s)
            if compiled is not None:
                return compiled
        return _published_covariances(self.horizon_state, self.sqrt_covariance,
                                      self.com_above_joint_m, self.gyro_noise_rms_rad_s)

    @cached_property
    def pose_covariance(self) -> np.ndarray:
        """Return the (6, 6) covariance of ``[position (m), rotation (rad)]``."""
        return self._covariances[0]

    @cached_property
    def twist_covariance(self) -> np.ndarray:
        """Return the (6, 6) covariance of ``[velocity_body, angular_rate_body]``."""
        return self._covariances[1]


def _published_covariances(x_horizon: np.ndarray, S: np.ndarray, com_above_joint_m: float,
                           gyro_noise_rms_rad_s: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the pose and twist covariances: the unscented transform of the module notes.

    Only the points of the columns of ``S`` that move q1..q3, v or q are transformed; the
    others (the bias columns of the lower-triangular factor) have the mean's position,
    rotation and body velocity, filled in from it.
    """
    nx = model.NX
    g = _GAMMA
    rows = _MOVING_ROWS
    # columns of S that move the rows the transform reads (all, were S not triangular)
    k = rows if not np.count_nonzero(S[:rows, rows:]) else nx
    gS = g * S[:rows, :k]
    X = np.empty((rows, 2 * k + 1))
    X[:] = x_horizon[:rows, None]
    X[:, 1:k + 1] += gS
    X[:, k + 1:] -= gS
    q = X[model.Q]
    n2 = ((q[0] * q[0] + q[1] * q[1]) + q[2] * q[2]) + q[3] * q[3]
    if not (n2.min() > 0.0 and n2.max() < math.inf):
        raise ValueError('cannot normalise a zero or non-finite quaternion')
    q = q / np.sqrt(n2)
    r = quat.EQ39_QUADRATIC @ (q[:, None] * q[None]).reshape(16, -1)      # eq. 39, (9, m)
    r *= 2.0
    r[0::4] += 1.0
    r = r.reshape(3, 3, -1)
    s1, s2 = np.sin(X[0:2])
    c1, c2 = np.cos(X[0:2])
    arm = np.array((s2, -s1 * c2, c1 * c2))
    arm *= X[2]
    arm[2] += com_above_joint_m
    moved = np.empty((9, 2 * k + 1))
    moved[0:3] = (r * arm).sum(axis=1)                                   # eq. 2, the d lever
    moved[6:9] = (r * X[model.V, None]).sum(axis=0)                      # R^T v
    # the rotation vector of q_i q^-1 (fixed ENU axes), q and -q alike
    rq = (_RIGHT_PRODUCT @ quat.conjugate(x_horizon[model.Q])) @ q
    negative = rq[0] < 0.0
    if negative.any():
        rq[:, negative] *= -1.0
    v = rq[1:]
    s = np.sqrt((v[0] * v[0] + v[1] * v[1]) + v[2] * v[2])
    angle = 2.0 * np.arctan2(s, rq[0])
    if s.all():
        moved[3:6] = (angle / s) * v
    else:
        # angle / s -> 2 / q0 as s -> 0
        moved[3:6] = np.where(s > 0.0, angle / np.where(s > 0.0, s, 1.0),
                              2.0 / np.where(rq[0] > 0.0, rq[0], 1.0)) * v
    Z = np.empty((12, 2 * nx + 1))
    Z[:9, :k + 1] = moved[:, :k + 1]
    Z[:9, k + 1:nx + 1] = moved[:, :1]
    Z[:9, nx + 1:nx + 1 + k] = moved[:, k + 1:]
    Z[:9, nx + 1 + k:] = moved[:, :1]
    gS_bg = g * S[model.BG]
    Z[9:12] = -x_horizon[model.BG, None]
    Z[9:12, 1:nx + 1] -= gS_bg
    Z[9:12, nx + 1:] += gS_bg
    z_mean = Z @ _OUTPUT_WM
    z_mean[3:6] = 0.0                     # the rotation is measured from the mean
    dZ = Z - z_mean[:, None]
    C = (dZ * _OUTPUT_WC) @ dZ.T
    twist_cov = C[6:, 6:].copy()
    twist_cov.reshape(-1)[21::7] += gyro_noise_rms_rad_s ** 2         # rows/columns 3..5
    return C[:6, :6], twist_cov


def describe(x: np.ndarray, x_horizon: np.ndarray, S: np.ndarray, imu: ImuSample,
             com_above_joint_m: float, gyro_noise_rms_rad_s: float, **fields) -> Estimate:
    """
    Turn a state into an :class:`Estimate` (see the module notes).

    The arrays are copied: the estimate keeps its values whatever the filter does next.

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
        The remaining :class:`Estimate` fields (``platform_known``, ``sensors``, ...,
        ``kernel``).

    """
    unknown, missing = fields.keys() - _FIELDS, _REQUIRED - fields.keys()
    if unknown or missing:
        raise TypeError(f'describe() got unknown fields {sorted(unknown)} or lacks '
                        f'{sorted(missing)}')
    # Estimate's frozen __init__ sets its 18 fields one object.__setattr__ at a time (once
    # per tick); the instance's __dict__ filled at once holds the same fields and values
    estimate = object.__new__(Estimate)
    estimate.__dict__.update(
        _DEFAULTS, stamp_s=imu.stamp_s,
        stamp_ns=imu.stamp_ns if imu.stamp_ns is not None else round(imu.stamp_s * 1e9),
        state=x.copy(), horizon_state=x_horizon.copy(), sqrt_covariance=S.copy(),
        gyro_rad_s=np.array(imu.gyro_rad_s, dtype=float), com_above_joint_m=com_above_joint_m,
        gyro_noise_rms_rad_s=gyro_noise_rms_rad_s, **fields)
    return estimate


#: Estimate's defaults (it has no default factories: test_fast_paths), the fields
#: describe's callers may give (all but its own) and those they must.
_DEFAULTS = {f.name: f.default for f in dataclasses.fields(Estimate)
             if f.default is not dataclasses.MISSING}
_OWN = {'stamp_s', 'stamp_ns', 'state', 'horizon_state', 'sqrt_covariance', 'gyro_rad_s',
        'com_above_joint_m', 'gyro_noise_rms_rad_s'}
_FIELDS = frozenset(f.name for f in dataclasses.fields(Estimate)) - _OWN
_REQUIRED = frozenset(f.name for f in dataclasses.fields(Estimate)
                      if f.default is dataclasses.MISSING) - _OWN


Propagate = Callable[[np.ndarray, ImuSample, ImuSample], np.ndarray]


def _product(p: tuple[float, ...], q: tuple[float, ...]) -> tuple[float, ...]:
    """Return the Hamilton product ``p ⊗ q`` of two quaternions given as floats."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (pw * qw - px * qx - py * qy - pz * qz, pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx, pw * qz + px * qy - py * qx + pz * qw)


def _unit(q: tuple[float, ...]) -> tuple[float, ...]:
    w, x, y, z = q
    n = math.sqrt(((w * w + x * x) + y * y) + z * z)
    if not (math.isfinite(n) and n > 0.0):
        raise ValueError('cannot normalise a zero or non-finite quaternion')
    return (w / n, x / n, y / n, z / n)


#: A compiled chain step (``Estimator._follow_compiled``): ``(rows, n, old, shift, turn,
#: x_horizon, rebuild, steps) -> (rows, n, shift, turn, x_out)`` or None (declined), with
#: ``steps`` the ``(previous, imu)`` pairs to append (outputs_numba.follow).
CompiledFollow = Callable[..., Any]


class OutputPredictor:
    """
    The horizon's mean carried forward to the newest IMU sample (see the module notes).

    Each correction shifts every state of the chain by the same error and turns every
    attitude by the same rotation, so the chain is kept in the frame of the corrections
    so far: a column stores ``x - E`` and ``G^-1 ⊗ q``, where ``E`` sums the errors and
    ``G`` composes the rotations, and reads back as ``stored + E`` and ``G ⊗ stored``
    (normalised). A correction then updates ``E`` and ``G`` alone instead of every column:
    the same chain, to rounding (the normalisations of the eager form only rescale).

    Parameters
    ----------
    propagate
        ``propagate(x, previous_imu, imu) -> x``: one noise-free step of the process model.
    compiled
        Optional: the same arithmetic compiled (:func:`tethered_ukf.outputs_numba.follow`
        behind the estimator's kernel), tried first on every call; when it declines, the
        code here runs (equal to rounding: ``test/test_outputs_kernel.py``).
    ready
        Optional: whether ``compiled`` can run now (the kernel loaded); when it says no,
        the code here runs without preparing the compiled call's arguments.

    """

    def __init__(self, propagate: Propagate, compiled: CompiledFollow | None = None,
                 ready: Callable[[], bool] | None = None) -> None:
        self._propagate = propagate
        self._compiled = compiled
        self._ready = ready
        self.clear()

    def clear(self) -> None:
        """Forget the chain (after a reset)."""
        self._stamps: list[float] = []
        # the chain's columns in the corrections' frame, oldest first (a few: the lag): one
        # (19,) array each for the code here (dropping the oldest is a list deletion), or
        # the rows of one C-ordered array for the compiled step (None: the other form)
        self._stored: list[np.ndarray] | None = []
        self._rows: np.ndarray | None = None
        self._shift = np.zeros(model.NX)           # E; its attitude rows stay zero
        self._turn = (1.0, 0.0, 0.0, 0.0)          # G
        self._last_imu: ImuSample | None = None

    def _columns(self) -> list[np.ndarray]:
        """Return the chain as the list of columns (converted from the compiled rows)."""
        if self._stored is None:
            self._stored = [row.copy() for row in self._rows[:len(self._stamps)]]
            self._rows = None
        return self._stored

    def _state(self, j: int) -> np.ndarray:
        """Return column ``j`` of the chain."""
        x = self._stored[j] + self._shift
        x[model.Q] = _unit(_product(self._turn, tuple(x[model.Q].tolist())))
        return x

    def _store(self, x: np.ndarray) -> None:
        """Append ``x`` to the chain, in the corrections' frame."""
        column = x - self._shift
        w, qx, qy, qz = self._turn
        column[model.Q] = _product((w, -qx, -qy, -qz), tuple(x[model.Q].tolist()))
        self._stored.append(column)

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
        rebuild = len(stamps) == old or stamps[old] != t_h
        if self._compiled is not None and (self._ready is None or self._ready()):
            x = self._follow_compiled(x_horizon, horizon_imu, pending, old, rebuild)
            if x is not None:
                return x
        stored = self._columns()
        if old:
            del stamps[:old]
            del stored[:old]
        if rebuild:
            # No chain through the horizon (start, reset): build it from the horizon.
            stamps[:] = [t_h]
            stored.clear()
            self._shift[:] = 0.0
            self._turn = (1.0, 0.0, 0.0, 0.0)
            self._store(x_horizon)
            self._last_imu = horizon_imu
        else:
            # the correction at the chain's first stamp: the error and the rotation that
            # take its state to the horizon's
            head = self._state(0)
            error = x_horizon - head
            error[model.Q] = 0.0
            self._shift += error
            hw, hx, hy, hz = head[model.Q].tolist()
            rotation = _product(tuple(x_horizon[model.Q].tolist()), (hw, -hx, -hy, -hz))
            self._turn = _unit(_product(rotation, self._turn))
        x = None
        for imu in pending:
            if imu.stamp_s > stamps[-1]:
                x = self._propagate(self._state(len(stamps) - 1) if x is None else x,
                                    self._last_imu, imu)
                self._store(x)
                stamps.append(imu.stamp_s)
                self._last_imu = imu
        return self._state(len(stamps) - 1) if x is None else x.copy()

    def _follow_compiled(self, x_horizon: np.ndarray, horizon_imu: ImuSample,
                         pending: tuple[ImuSample, ...], old: int,
                         rebuild: bool) -> np.ndarray | None:
        """Run :meth:`follow`'s arithmetic compiled; None when it declines (nothing done)."""
        stamps = self._stamps
        last_stamp = horizon_imu.stamp_s if rebuild else stamps[-1]
        previous = horizon_imu if rebuild else self._last_imu
        steps = []
        for imu in pending:
            if imu.stamp_s > last_stamp:
                steps.append((previous, imu))
                previous, last_stamp = imu, imu.stamp_s
        rows = self._rows
        if rows is None:
            stored = self._stored
            rows = np.array(stored) if stored else np.empty((0, model.NX))
        done = self._compiled(rows, len(stamps), old, self._shift, self._turn, x_horizon,
                              rebuild, steps)
        if done is None:
            return None
        self._rows, _, self._shift, turn, x = done
        self._stored = None
        self._turn = tuple(turn.tolist())
        if rebuild:
            stamps[:] = [horizon_imu.stamp_s]
            self._last_imu = horizon_imu
        elif old:
            del stamps[:old]
        for _, imu in steps:
            stamps.append(imu.stamp_s)
        if steps:
            self._last_imu = steps[-1][1]
        return x
