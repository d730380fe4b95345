"""
The filter's first state, from the first measurements.

* Attitude by TRIAD from gravity and the magnetic field: at hover the accelerometer reads
  the specific force ``R(q)^T [0, 0, g]`` (thrust and tether tension balance gravity), the
  magnetometer ``R(q)^T B0`` plus its (unknown, here zero) bias. Gravity is trusted fully
  (it fixes roll and pitch); the field only fixes the heading.
* Tether angles q1, q2 straight from the encoders (eqs. 47-48).
* Tether length q3 by inverting the altimeter equation (eqs. 49-50), which is affine in
  q3: ``q_alt s3_z = q3 (R c3_H) . s3 + (R r_PH->PA) . s3``.
* Velocity: the platform's when known (a hovering helicopter moves with the anchor only
  through the tether, so this is the best guess), zero otherwise; biases zero.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from . import quaternion as quat
from .model import ModelParameters, tether_direction_body

__all__ = ['attitude_from_gravity_and_field', 'tether_length_from_altimeter']


def attitude_from_gravity_and_field(accel_body_m_s2: np.ndarray, field_body_T: np.ndarray,
                                    field_enu_T: np.ndarray) -> np.ndarray:
    """
    Return the body-to-ENU quaternion ``[q0, q4, q5, q6]`` that best explains both vectors.

    TRIAD with gravity as the primary vector: the specific force direction maps exactly to
    up, and the field direction fixes the rotation about it.

    Raises ``ValueError`` when the two body vectors are parallel (no heading information)
    or zero.
    """
    a = np.asarray(accel_body_m_s2, dtype=float)
    m = np.asarray(field_body_T, dtype=float)
    b0 = np.asarray(field_enu_T, dtype=float)

    def triad(first: np.ndarray, second: np.ndarray, what: str) -> np.ndarray:
        n1 = np.linalg.norm(first)
        cross = np.cross(first, second)
        n2 = np.linalg.norm(cross)
        if n1 == 0.0 or n2 < 1e-6 * n1 * np.linalg.norm(second):
            raise ValueError(f'cannot find the attitude: the {what} vectors are zero or '
                             'parallel to gravity')
        t1 = first / n1
        t2 = cross / n2
        return np.column_stack((t1, t2, np.cross(t1, t2)))

    body = triad(a, m, 'measured')
    world = triad(np.array([0.0, 0.0, 1.0]), b0, 'reference')
    R = world @ body.T
    q = quat.from_xyzw(Rotation.from_matrix(R).as_quat())
    return q if q[0] >= 0.0 else -q


def tether_length_from_altimeter(range_m: float, q1_rad: float, q2_rad: float,
                                 q: np.ndarray, q_platform: np.ndarray,
                                 params: ModelParameters) -> float:
    """
    Invert eqs. 49-50 for the tether length q3 (m), given the angles and attitudes.

    Raises ``ValueError`` when the tether is parallel to the platform plane (the range does
    not depend on q3 there) or the result is not positive.
    """
    R = quat.rotation_matrix(np.asarray(q, dtype=float))
    s3 = quat.rotation_matrix(np.asarray(q_platform, dtype=float))[:, 2]
    c3 = R @ tether_direction_body(q1_rad, q2_rad)
    slope = float(c3 @ s3)
    if abs(slope) < 1e-3:
        raise ValueError('cannot find the tether length from the altimeter: the tether is '
                         'parallel to the platform plane')
    q3 = (range_m * s3[2] - float((R @ params.altimeter_from_joint_m) @ s3)) / slope
    if not q3 > 0.0:
        raise ValueError(f'the altimeter range {range_m:.3f} m gives a tether length '
                         f'{q3:.3f} m, which is not positive')
    return q3
