"""
The taut tether: its force on the helicopter and the true joint angles and length.

The winch on the platform keeps a constant tension ``TC`` (paper §II), so the tether is a
straight line from the anchor PS to the joint PH, which is a distance ``d`` below the
centre of mass HO along ``h3``: ``PH = HO - d h3``. Its force on the helicopter is
``-TC u`` at PH, with ``u`` the unit vector from PS to PH; because PH is not HO it also
makes a torque ``(-d e3) x f_H`` about HO (body axes).

The truth variables come from this geometry alone (not from the filter's model): the
tether direction in H is ``c3_H = R^T (PH - PS) / |PH - PS| = [s2, -s1 c2, c1 c2]``
(``C = Rx(q1) Ry(q2)``, DESIGN §4), so ``q2 = asin(c3_x)``, ``q1 = atan2(-c3_y, c3_z)``,
and the length is ``q3 = |PH - PS|``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ['TautTether', 'TetherGeometry', 'direction_from_angles', 'tether_geometry']


class TautTether:
    """
    Constant-tension tether from the platform anchor to the helicopter joint PH.

    Parameters
    ----------
    tension_n
        TC, N (0 disables the tether force).
    joint_below_com_m
        d, m: PH is this far below HO along h3.

    """

    def __init__(self, tension_n: float, joint_below_com_m: float) -> None:
        self.tension_n = float(tension_n)
        self.joint_below_com_m = float(joint_below_com_m)

    def force(self, ph_x: float, ph_y: float, ph_z: float,
              anchor: tuple[float, float, float]) -> tuple[float, float, float]:
        """
        Tether force on the helicopter at PH, world ENU, N.

        Parameters
        ----------
        ph_x, ph_y, ph_z
            Joint PH, world ENU, m.
        anchor
            Anchor PS, world ENU, m.

        Returns
        -------
        tuple
            ``-TC (PH - PS) / |PH - PS|``; zero when the two points coincide.

        """
        dx = ph_x - anchor[0]
        dy = ph_y - anchor[1]
        dz = ph_z - anchor[2]
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        if length < 1e-9:
            return 0.0, 0.0, 0.0
        k = -self.tension_n / length
        return k * dx, k * dy, k * dz


@dataclass(frozen=True)
class TetherGeometry:
    """
    True tether variables at ``n`` instants.

    Angles in rad, lengths in m, rates in rad/s and m/s; ``direction_body`` is ``c3_H``
    and ``joint_m`` the position of PH (world ENU).
    """

    q1_rad: np.ndarray
    q2_rad: np.ndarray
    q3_m: np.ndarray
    q1_rate_rad_s: np.ndarray
    q2_rate_rad_s: np.ndarray
    q3_rate_m_s: np.ndarray
    direction_body: np.ndarray   # (n, 3)
    joint_m: np.ndarray          # (n, 3)


def tether_geometry(com_m: np.ndarray, velocity_m_s: np.ndarray, quaternion: np.ndarray,
                    rates_rad_s: np.ndarray, anchor_m: np.ndarray,
                    anchor_velocity_m_s: np.ndarray,
                    joint_below_com_m: float) -> TetherGeometry:
    """
    Joint angles, length and their rates from the true positions and attitudes.

    Parameters
    ----------
    com_m
        ``(n, 3)`` HO, world ENU, m.
    velocity_m_s
        ``(n, 3)`` inertial velocity of HO, world ENU, m/s.
    quaternion
        ``(n, 4)`` attitude, scalar first, body to world.
    rates_rad_s
        ``(n, 3)`` body angular velocity, rad/s.
    anchor_m
        ``(n, 3)`` PS, world ENU, m.
    anchor_velocity_m_s
        ``(n, 3)`` velocity of PS, world ENU, m/s.
    joint_below_com_m
        d, m.

    Returns
    -------
    TetherGeometry
        q1, q2, q3 and their time derivatives.

    """
    rotation = Rotation.from_quat(np.asarray(quaternion)[:, [1, 2, 3, 0]])
    d = float(joint_below_com_m)
    e3 = np.array([0.0, 0.0, 1.0])
    h3 = rotation.apply(e3)
    joint = com_m - d * h3
    # dPH/dt = v - d R (w x e3)
    joint_velocity = velocity_m_s - d * rotation.apply(np.cross(rates_rad_s, e3))
    rel = rotation.inv().apply(joint - anchor_m)
    # d/dt (R^T r) = R^T r' - w x (R^T r)
    rel_rate = (rotation.inv().apply(joint_velocity - anchor_velocity_m_s)
                - np.cross(rates_rad_s, rel))
    q3 = np.linalg.norm(rel, axis=1)
    c = rel / q3[:, None]
    q3_rate = np.einsum('ij,ij->i', c, rel_rate)
    c_rate = (rel_rate - q3_rate[:, None] * c) / q3[:, None]
    q2 = np.arcsin(np.clip(c[:, 0], -1.0, 1.0))
    q1 = np.arctan2(-c[:, 1], c[:, 2])
    q2_rate = c_rate[:, 0] / np.cos(q2)
    q1_rate = ((-c_rate[:, 1] * c[:, 2] + c[:, 1] * c_rate[:, 2])
               / (c[:, 1] ** 2 + c[:, 2] ** 2))
    return TetherGeometry(q1, q2, q3, q1_rate, q2_rate, q3_rate, c, joint)


def direction_from_angles(q1_rad: np.ndarray, q2_rad: np.ndarray) -> np.ndarray:
    """
    Tether direction ``c3_H`` in the body frame for joint angles q1, q2.

    Parameters
    ----------
    q1_rad, q2_rad
        Joint angles, rad (same shape).

    Returns
    -------
    numpy.ndarray
        ``(..., 3)`` third column of ``Rx(q1) Ry(q2)``: ``[s2, -s1 c2, c1 c2]``.

    """
    q1 = np.asarray(q1_rad, dtype=float)
    q2 = np.asarray(q2_rad, dtype=float)
    return np.stack([np.sin(q2), -np.sin(q1) * np.cos(q2), np.cos(q1) * np.cos(q2)], axis=-1)
