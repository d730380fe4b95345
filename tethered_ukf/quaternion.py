"""
Vectorised rotation helpers: scalar-first Hamilton quaternions, body to inertial.

A quaternion is ``q = [q0, q4, q5, q6]`` (the paper's names: ``q0`` the scalar part),
and it rotates body (H, FLU) vectors into the inertial frame (N, ENU): ``v_N = R(q) v_H``.
Arrays hold one quaternion (or vector) per COLUMN, so a single one has shape ``(4,)``
(``(3,)`` for vectors) and ``m`` of them ``(4, m)`` (``(3, m)``), the layout of the SR-UKF
sigma points. Every function broadcasts a single column against ``m`` columns, and none
loops over ``m`` in Python.

Euler angles follow the paper (eqs. 54-56): ``R = Rx(roll) @ Ry(pitch) @ Rz(yaw)``, which
is scipy's intrinsic ``'XYZ'`` sequence. ROS messages order quaternions ``x, y, z, w``;
convert with :func:`to_xyzw` / :func:`from_xyzw` at the message boundary only.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    'IDENTITY',
    'conjugate',
    'cross',
    'euler_from_quaternion',
    'from_rotation_matrix',
    'from_rotation_vector',
    'from_xyzw',
    'integrate',
    'multiply',
    'normalise',
    'quaternion_from_euler',
    'rotate',
    'rotate_inverse',
    'rotation_matrix',
    'skew',
    'to_rotation_vector',
    'to_xyzw',
]

#: The identity rotation ``[1, 0, 0, 0]`` (read-only).
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
IDENTITY.flags.writeable = False

# _HAMILTON[i, 4 j + k]: coefficient of p_j q_k in (p ⊗ q)_i, i.e.
#   (p ⊗ q)_0 = p0q0 - p1q1 - p2q2 - p3q3     (p ⊗ q)_1 = p0q1 + p1q0 + p2q3 - p3q2
#   (p ⊗ q)_2 = p0q2 - p1q3 + p2q0 + p3q1     (p ⊗ q)_3 = p0q3 + p1q2 - p2q1 + p3q0
_HAMILTON = np.array([
    [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 0], [0, 0, 0, -1]],
    [[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, -1, 0]],
    [[0, 0, 1, 0], [0, 0, 0, -1], [1, 0, 0, 0], [0, 1, 0, 0]],
    [[0, 0, 0, 1], [0, 0, 1, 0], [0, -1, 0, 0], [1, 0, 0, 0]],
], dtype=float).reshape(4, 16)
#: The table of the Hamilton product, ``HAMILTON[i, 4 j + k]`` (for the output transform).
HAMILTON = _HAMILTON


def _eq39_table() -> np.ndarray:
    # R(q) = I + 2 * sum_kn A[3 i + j, 4 k + n] q_k q_n, with q = [q0, q4, q5, q6] indexed
    # 0..3; each entry (sign, k, n) below is one term of eq. 39
    terms = {
        (0, 0): ((-1, 2, 2), (-1, 3, 3)),      # 0.5 - q5² - q6²  (times 2, minus the I)
        (0, 1): ((1, 1, 2), (-1, 0, 3)),       # q4q5 - q0q6
        (0, 2): ((1, 1, 3), (1, 0, 2)),        # q4q6 + q0q5
        (1, 0): ((1, 1, 2), (1, 0, 3)),        # q4q5 + q0q6
        (1, 1): ((-1, 1, 1), (-1, 3, 3)),      # 0.5 - q4² - q6²
        (1, 2): ((1, 2, 3), (-1, 0, 1)),       # q5q6 - q0q4
        (2, 0): ((1, 1, 3), (-1, 0, 2)),       # q4q6 - q0q5
        (2, 1): ((1, 2, 3), (1, 0, 1)),        # q5q6 + q0q4
        (2, 2): ((-1, 1, 1), (-1, 2, 2)),      # 0.5 - q4² - q5²
    }
    a = np.zeros((9, 16))
    for (i, j), entry in terms.items():
        for sign, k, n in entry:
            a[3 * i + j, 4 * k + n] = sign
    return a


_EQ39_QUADRATIC = _eq39_table()
#: The table of eq. 39 for the model's inner loop (:mod:`tethered_ukf.model`).
EQ39_QUADRATIC = _EQ39_QUADRATIC

# below this rotation angle (rad) sin(a/2)/a uses its Taylor series 1/2 - a²/48, whose
# truncation error a⁴/3840 is below 1e-19 there
_SMALL_ANGLE = 1e-4

# cos(pitch) below which Euler angles are treated as gimbal-locked: there eqs. 54/56 lose
# ~eps/cos(pitch) rad, and setting yaw to zero costs at most ~π cos(pitch) rad
_GIMBAL_LOCK_COS = 1e-8


def _check(a: np.ndarray, rows: int, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim not in (1, 2) or a.shape[0] != rows:
        raise ValueError(f'{name} must have shape ({rows},) or ({rows}, m), got {a.shape}')
    return a


def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """
    Direction cosine matrix ``R(q)`` from body to inertial (paper eq. 39).

    Parameters
    ----------
    q
        (4,) or (4, m) unit quaternions ``[q0, q4, q5, q6]``. Eq. 39 assumes a unit
        quaternion; normalise first if ``q`` may not be one.

    Returns
    -------
    (3, 3) for a single quaternion, (m, 3, 3) for ``m`` columns (dimensionless).

    """
    q = _check(q, 4, 'q')
    # eq. 39 is I + 2 (quadratic form in q): one small matmul on the outer products
    outer = (q[:, np.newaxis] * q[np.newaxis]).reshape((16,) + q.shape[1:])
    r = _EQ39_QUADRATIC @ outer
    r *= 2.0
    r[[0, 4, 8]] += 1.0
    if q.ndim == 1:
        return r.reshape(3, 3)
    # (m, 3, 3) view of the (3, 3, m) result, no copy
    return r.reshape(3, 3, -1).transpose(2, 0, 1)


def multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """
    Hamilton product ``p ⊗ q`` (apply ``q`` first, then ``p``).

    Parameters
    ----------
    p, q
        (4,) or (4, m) quaternions; a single column broadcasts against ``m``.

    Returns
    -------
    (4,) or (4, m) product.

    """
    p = _check(p, 4, 'p')
    q = _check(q, 4, 'q')
    if p.ndim != q.ndim:
        p, q = (a[:, np.newaxis] if a.ndim == 1 else a for a in (p, q))
    # the product is bilinear: out_i = sum_jk H[i, j, k] p_j q_k, one small matmul on the
    # outer products instead of 28 row operations
    outer = p[:, np.newaxis] * q[np.newaxis]
    return _HAMILTON @ outer.reshape((16,) + outer.shape[2:])


def conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate ``[q0, -q4, -q5, -q6]``: the inverse rotation of a unit quaternion."""
    q = _check(q, 4, 'q')
    c = -q
    c[0] = q[0]
    return c


def normalise(q: np.ndarray) -> np.ndarray:
    """
    Scale each column to unit norm.

    Raises
    ------
    ValueError
        If a column has zero (or non-finite) norm, which names no rotation.

    """
    q = _check(q, 4, 'q')
    n = np.sqrt(np.einsum('i...,i...->...', q, q))
    if not (np.isfinite(n) & (n > 0.0)).all():
        raise ValueError('cannot normalise a zero or non-finite quaternion')
    return q / n


def from_rotation_matrix(R: np.ndarray) -> np.ndarray:
    """
    Return the unit quaternion of a direction cosine matrix, the inverse of eq. 39.

    Shepperd's method: of ``4 q0² = 1 + tr R`` and ``4 qi² = 1 + 2 R_ii - tr R`` the
    largest is taken as the pivot, so no division is by a small number; the other three
    components come from the off-diagonal sums and differences. The result has
    ``q0 >= 0``.

    Parameters
    ----------
    R
        (3, 3) or (m, 3, 3) rotation matrices, body to inertial (``v_N = R v_H``).

    Returns
    -------
    (4,) or (4, m) unit quaternions.

    """
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3) or R.ndim not in (2, 3):
        raise ValueError(f'R must have shape (3, 3) or (m, 3, 3), got {R.shape}')
    r = R.reshape(-1, 3, 3)
    trace = r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2]
    # 4 q_j q_k for the pivot row j, one row per pivot: (pivot, component, m)
    candidates = np.array([
        [1.0 + trace, r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]],
        [r[:, 2, 1] - r[:, 1, 2], 1.0 + 2.0 * r[:, 0, 0] - trace, r[:, 0, 1] + r[:, 1, 0],
         r[:, 0, 2] + r[:, 2, 0]],
        [r[:, 0, 2] - r[:, 2, 0], r[:, 0, 1] + r[:, 1, 0], 1.0 + 2.0 * r[:, 1, 1] - trace,
         r[:, 1, 2] + r[:, 2, 1]],
        [r[:, 1, 0] - r[:, 0, 1], r[:, 0, 2] + r[:, 2, 0], r[:, 1, 2] + r[:, 2, 1],
         1.0 + 2.0 * r[:, 2, 2] - trace],
    ])
    pivot = np.argmax(np.array([candidates[j, j] for j in range(4)]), axis=0)
    q = candidates[pivot, :, np.arange(r.shape[0])].T
    q = q / np.sqrt(np.einsum('ij,ij->j', q, q))
    q = np.where(q[0] < 0.0, -q, q)
    return q[:, 0] if R.ndim == 2 else q


def from_rotation_vector(phi: np.ndarray) -> np.ndarray:
    """
    Return the unit quaternion ``exp(½ [0, φ])`` of a rotation vector ``φ`` (rad).

    The rotation is by ``|φ|`` rad about ``φ/|φ|``. Exact for any angle, and smooth
    through ``φ = 0`` (a series replaces ``sin(|φ|/2)/|φ|`` for tiny angles).

    Parameters
    ----------
    phi
        (3,) or (3, m) rotation vectors in rad.

    Returns
    -------
    (4,) or (4, m) unit quaternions.

    """
    phi = _check(phi, 3, 'phi')
    angle = np.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    small = angle < _SMALL_ANGLE
    k = np.where(small, 0.5 - angle * angle / 48.0,
                 np.sin(0.5 * angle) / np.where(small, 1.0, angle))
    out = np.empty((4,) + phi.shape[1:])
    out[0] = np.cos(0.5 * angle)
    out[1:] = k * phi
    return out


def to_rotation_vector(q: np.ndarray) -> np.ndarray:
    """
    Rotation vector (rad) of a unit quaternion, the inverse of :func:`from_rotation_vector`.

    ``q`` and ``-q`` give the same result: the angle is in ``[0, π]``.

    Parameters
    ----------
    q
        (4,) or (4, m) unit quaternions.

    Returns
    -------
    (3,) or (3, m) rotation vectors in rad.

    """
    q = _check(q, 4, 'q')
    # q and -q are the same rotation: take the one with q0 >= 0 for the short way round
    q = np.where(q[0] < 0.0, -q, q)
    s = np.sqrt(np.sum(q[1:] * q[1:], axis=0))
    angle = 2.0 * np.arctan2(s, q[0])
    # angle / s -> 2 / q0 as s -> 0 (arctan2 keeps angle / s accurate for tiny s > 0)
    k = np.where(s > 0.0, angle / np.where(s > 0.0, s, 1.0),
                 2.0 / np.where(q[0] > 0.0, q[0], 1.0))
    return k * q[1:]


def integrate(q: np.ndarray, omega_rad_s: np.ndarray, dt_s: float) -> np.ndarray:
    """
    Propagate the attitude over ``dt_s`` with a constant body rate (paper eq. 35).

    Returns ``q ⊗ exp(½ [0, ω dt])``, the exact solution of ``q̇ = ½ q ⊗ [0, ω]``
    (= the paper's ``-½ Ω(ω) q``, eqs. 35 and 43) for ``ω`` constant over ``dt``. It is a
    rotation of the 4-vector ``q`` (right multiplication by a unit quaternion), so it
    keeps ``|q|`` exactly, unlike forward Euler.

    Parameters
    ----------
    q
        (4,) or (4, m) quaternions, body to inertial.
    omega_rad_s
        (3,) or (3, m) body angular rate (H frame) in rad/s.
    dt_s
        Time step in s.

    Returns
    -------
    (4,) or (4, m) propagated quaternions.

    """
    omega = _check(omega_rad_s, 3, 'omega_rad_s')
    return multiply(q, from_rotation_vector(omega * dt_s))


def skew(v: np.ndarray) -> np.ndarray:
    """
    Return the cross-product matrix ``[v×]``, so that ``[v×] w = v × w``.

    Parameters
    ----------
    v
        (3,) or (3, m) vectors.

    Returns
    -------
    (3, 3) or (m, 3, 3).

    """
    v = _check(v, 3, 'v')
    x, y, z = v
    zero = np.zeros_like(x)
    s = np.array([[zero, -z, y], [z, zero, -x], [-y, x, zero]])
    return s if v.ndim == 1 else s.transpose(2, 0, 1)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise cross product ``a × b`` of (3,) or (3, m) arrays (broadcasts)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    # every row mixes a and b, so all three share the broadcast shape
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """
    Rotate body vectors into the inertial frame: ``R(q) @ v`` column by column.

    Parameters
    ----------
    q
        (4,) or (4, m) unit quaternions, body to inertial.
    v
        (3,) or (3, m) vectors in the body frame (any unit).

    Returns
    -------
    (3,) or (3, m) vectors in the inertial frame (same unit as ``v``).

    """
    q = _check(q, 4, 'q')
    v = _check(v, 3, 'v')
    if v.ndim < q.ndim:
        v = v[:, np.newaxis]
    # v + 2 q0 (u × v) + 2 u × (u × v), u = vector part: eq. 39 applied without
    # building the m 3x3 matrices
    u = q[1:]
    t = 2.0 * cross(u, v)
    return v + q[0] * t + cross(u, t)


def rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """
    Rotate inertial vectors into the body frame: ``R(q)ᵀ @ v`` column by column.

    Parameters
    ----------
    q
        (4,) or (4, m) unit quaternions, body to inertial.
    v
        (3,) or (3, m) vectors in the inertial frame.

    Returns
    -------
    (3,) or (3, m) vectors in the body frame.

    """
    return rotate(conjugate(q), v)


def euler_from_quaternion(q: np.ndarray) -> np.ndarray:
    """
    Roll, pitch, yaw (rad) of ``R = Rx(roll) Ry(pitch) Rz(yaw)`` (paper eqs. 54-56).

    ::

        roll  = atan2(-2(q5q6 - q0q4), q0² - q4² - q5² + q6²)
        pitch = asin(2(q4q6 + q0q5))
        yaw   = atan2(-2(q4q5 - q0q6), q0² + q4² - q5² - q6²)

    This is scipy's intrinsic ``'XYZ'`` sequence. Roll and yaw are in ``(-π, π]``, pitch
    in ``[-π/2, π/2]``. At pitch = ±90° (gimbal lock) only ``roll ± yaw`` is defined and
    both atan2 arguments above vanish, so within ``cos(pitch) < 1e-8`` of it this returns
    ``yaw = 0`` and puts the whole rotation about the locked axis into roll (the rotation
    rebuilt from the angles then differs from ``q`` by at most ~3e-8 rad; elsewhere the
    equations are used exactly as written).

    Parameters
    ----------
    q
        (4,) or (4, m) unit quaternions, body to inertial.

    Returns
    -------
    (3,) or (3, m) array ``[roll, pitch, yaw]`` in rad.

    """
    q = _check(q, 4, 'q')
    q0, q4, q5, q6 = q
    r23 = 2.0 * (q5 * q6 - q0 * q4)
    r33 = q0 * q0 - q4 * q4 - q5 * q5 + q6 * q6
    r13 = 2.0 * (q4 * q6 + q0 * q5)
    roll = np.arctan2(-r23, r33)
    # rounding can push |r13| a hair above 1 at gimbal lock
    pitch = np.arcsin(np.clip(r13, -1.0, 1.0))
    yaw = np.arctan2(-2.0 * (q4 * q5 - q0 * q6), q0 * q0 + q4 * q4 - q5 * q5 - q6 * q6)
    locked = np.hypot(r23, r33) < _GIMBAL_LOCK_COS
    if np.any(locked):
        # R = Rx(roll ± yaw) Ry(±90°) there; its row 2 is [±sin(roll ± yaw), cos(...), 0]
        r21 = 2.0 * (q4 * q5 + q0 * q6)
        r22 = q0 * q0 - q4 * q4 + q5 * q5 - q6 * q6
        roll = np.where(locked, np.arctan2(np.sign(r13) * r21, r22), roll)
        yaw = np.where(locked, 0.0, yaw)
    return np.stack(np.broadcast_arrays(roll, pitch, yaw))


def quaternion_from_euler(roll_rad: ArrayLike, pitch_rad: ArrayLike,
                          yaw_rad: ArrayLike) -> np.ndarray:
    """
    Return the unit quaternion of ``R = Rx(roll) Ry(pitch) Rz(yaw)`` (eqs. 54-56 inverted).

    ``quaternion_from_euler(*euler_from_quaternion(q))`` is ``±q``.

    Parameters
    ----------
    roll_rad, pitch_rad, yaw_rad
        Scalars or (m,) arrays, in rad (they broadcast).

    Returns
    -------
    (4,) or (4, m) unit quaternions ``qx(roll) ⊗ qy(pitch) ⊗ qz(yaw)``.

    """
    hr, hp, hy = (0.5 * np.asarray(a, dtype=float) for a in (roll_rad, pitch_rad, yaw_rad))
    cr, sr = np.cos(hr), np.sin(hr)
    cp, sp = np.cos(hp), np.sin(hp)
    cy, sy = np.cos(hy), np.sin(hy)
    # qx(roll) ⊗ qy(pitch) ⊗ qz(yaw), expanded
    return np.stack(np.broadcast_arrays(
        cr * cp * cy - sr * sp * sy,
        sr * cp * cy + cr * sp * sy,
        cr * sp * cy - sr * cp * sy,
        cr * cp * sy + sr * sp * cy,
    ))


def to_xyzw(q: np.ndarray) -> np.ndarray:
    """Reorder ``[w, x, y, z]`` (scalar first, this package) to ROS's ``[x, y, z, w]``."""
    q = _check(q, 4, 'q')
    return q[[1, 2, 3, 0]]


def from_xyzw(q_xyzw: np.ndarray) -> np.ndarray:
    """Reorder ROS's ``[x, y, z, w]`` to ``[w, x, y, z]`` (scalar first, this package)."""
    q = _check(q_xyzw, 4, 'q_xyzw')
    return q[[3, 0, 1, 2]]
