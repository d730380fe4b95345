"""
Truth dynamics of the tethered helicopter: a 6-DOF rigid body integrated with RK4.

This is deliberately independent of the filter's process model (``tethered_ukf.model``):
it integrates forces and torques (Newton-Euler), not IMU readings, and its tether is a
force, not a kinematic constraint.

State (17 floats, plain Python list for speed; world frame N is ENU, body H is FLU)::

    0:3   HO position, world, m          3:6   HO inertial velocity, world, m/s
    6:10  attitude quaternion [w, x, y, z], scalar first, body to world
    10:13 body angular velocity, rad/s   13    rotor thrust along h3, N
    14:17 body torques from the controls, N m

Forces: gravity ``-m g n3``; thrust ``T h3``; aerodynamic drag on the air-relative
velocity (linear plus quadratic per body axis); the tether, ``-TC u`` at PH. Torques
about HO: the (lagged) control torques, rotational damping ``-c w`` and the tether's
moment arm ``-d h3``. Rotation: ``J w' = M - w x J w`` with the full inertia tensor;
``q' = q (x) [0, w] / 2``. Actuators: first-order lags towards the (saturated) commands.

The derivative is written with scalar floats: a single 17-state step gains nothing from
numpy and loses a lot to its per-call overhead; 50 s at 1 kHz runs in a couple of
seconds.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from tethered_ukf.sim.platform_motion import PlatformTrajectory
from tethered_ukf.sim.tether import TautTether
from tethered_ukf.sim.wind import Wind

__all__ = ['STATE_SIZE', 'HelicopterDynamics', 'VehicleParams', 'angular_momentum',
           'mechanical_energy', 'rotation_matrix']

STATE_SIZE = 17
POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
RATES = slice(10, 13)
THRUST = 13
TORQUE = slice(14, 17)


@dataclass(frozen=True)
class VehicleParams:
    """Rigid-body, aerodynamic, actuator and tether parameters, SI units."""

    mass_kg: float
    inertia_kg_m2: np.ndarray            # (3, 3) tensor about HO, body axes
    drag_linear_n_s_m: tuple[float, float, float]
    drag_quadratic_n_s2_m2: tuple[float, float, float]
    rotational_damping_n_m_s: tuple[float, float, float]
    thrust_time_constant_s: float
    torque_time_constant_s: float
    thrust_max_n: float
    torque_max_n_m: tuple[float, float, float]
    com_above_joint_m: float
    gravity_m_s2: float
    tension_n: float

    @classmethod
    def from_parameters(cls, p: Mapping[str, Any]) -> VehicleParams:
        """
        Build from validated simulator parameters (:data:`SIM_PARAMS`).

        Parameters
        ----------
        p
            Dotted parameter name -> value.

        Returns
        -------
        VehicleParams
            The vehicle.

        """
        ixx, iyy, izz = p['vehicle.inertia_kg_m2']
        ixy, ixz, iyz = p['vehicle.inertia_products_kg_m2']
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        return cls(p['vehicle.mass_kg'], inertia, tuple(p['vehicle.drag_linear_n_s_m']),
                   tuple(p['vehicle.drag_quadratic_n_s2_m2']),
                   tuple(p['vehicle.rotational_damping_n_m_s']),
                   p['vehicle.thrust_time_constant_s'], p['vehicle.torque_time_constant_s'],
                   p['vehicle.thrust_max_n'], tuple(p['vehicle.torque_max_n_m']),
                   p['geometry.com_above_joint_m'], p['geometry.gravity_m_s2'],
                   p['tether.tension_n'])


def rotation_matrix(q: Any) -> np.ndarray:
    """
    Body-to-world rotation matrices of scalar-first quaternions (normalised here).

    Parameters
    ----------
    q
        ``(4,)`` or ``(n, 4)`` quaternions ``[w, x, y, z]``.

    Returns
    -------
    numpy.ndarray
        ``(3, 3)`` or ``(n, 3, 3)``.

    """
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


class HelicopterDynamics:
    """
    Equations of motion of the tethered helicopter, and one RK4 step.

    Parameters
    ----------
    vehicle
        The vehicle.
    platform
        Motion of the anchor PS (the tether pulls towards it).
    wind
        Air velocity (None: calm air).

    """

    def __init__(self, vehicle: VehicleParams, platform: PlatformTrajectory,
                 wind: Wind | None = None) -> None:
        self.vehicle = vehicle
        self.platform = platform
        self.wind = wind if wind is not None and not wind.calm else None
        self.tether = TautTether(vehicle.tension_n, vehicle.com_above_joint_m)
        j = np.asarray(vehicle.inertia_kg_m2, dtype=float)
        self._j = tuple(j.ravel().tolist())
        self._j_inv = tuple(np.linalg.inv(j).ravel().tolist())
        self._inv_m = 1.0 / vehicle.mass_kg
        self._drag = any(vehicle.drag_linear_n_s_m) or any(vehicle.drag_quadratic_n_s2_m2)
        torque_max = vehicle.torque_max_n_m
        self._limits = (0.0, vehicle.thrust_max_n, tuple(torque_max))

    def saturate(self, thrust_n: float, torque_n_m: Any) -> tuple[float, ...]:
        """
        Clip a command to the actuator limits.

        Parameters
        ----------
        thrust_n
            Commanded thrust, N.
        torque_n_m
            Commanded body torques, N m.

        Returns
        -------
        tuple
            ``(thrust, tx, ty, tz)`` within ``[0, thrust_max]`` and ``±torque_max``.

        """
        low, high, tmax = self._limits
        thrust = min(max(float(thrust_n), low), high)
        return (thrust,) + tuple(min(max(float(t), -m), m) for t, m in zip(torque_n_m, tmax))

    def derivative(self, t: float, x: list[float], cmd: tuple[float, ...]) -> list[float]:
        """
        Time derivative of the state.

        Parameters
        ----------
        t
            Time, s (for the platform and the wind).
        x
            State (see the module docstring).
        cmd
            Saturated command ``(thrust, tx, ty, tz)``, held over the step.

        Returns
        -------
        list
            ``dx/dt``, 17 floats.

        """
        v = self.vehicle
        (rx, ry, rz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz,
         thrust, tx, ty, tz) = x
        s = 2.0 / (qw * qw + qx * qx + qy * qy + qz * qz)
        xx, yy, zz = qx * qx * s, qy * qy * s, qz * qz * s
        xy, xz, yz = qx * qy * s, qx * qz * s, qy * qz * s
        sx, sy, sz = qw * qx * s, qw * qy * s, qw * qz * s
        r00, r01, r02 = 1.0 - yy - zz, xy - sz, xz + sy
        r10, r11, r12 = xy + sz, 1.0 - xx - zz, yz - sx
        r20, r21, r22 = xz - sy, yz + sx, 1.0 - xx - yy

        fx, fy, fz = thrust * r02, thrust * r12, thrust * r22
        cx, cy, cz = v.rotational_damping_n_m_s
        mx, my, mz = tx - cx * wx, ty - cy * wy, tz - cz * wz

        if v.tension_n > 0.0:
            d = v.com_above_joint_m
            gx, gy, gz = self.tether.force(rx - d * r02, ry - d * r12, rz - d * r22,
                                           self.platform.position(t))
            fx += gx
            fy += gy
            fz += gz
            # Moment of the tether about HO: (-d e3) x f_body = (d f_y, -d f_x, 0).
            mx += d * (r01 * gx + r11 * gy + r21 * gz)
            my -= d * (r00 * gx + r10 * gy + r20 * gz)

        if self._drag:
            ux, uy, uz = vx, vy, vz
            if self.wind is not None:
                ax, ay, az = self.wind.velocity(t)
                ux, uy, uz = vx - ax, vy - ay, vz - az
            bx = r00 * ux + r10 * uy + r20 * uz
            by = r01 * ux + r11 * uy + r21 * uz
            bz = r02 * ux + r12 * uy + r22 * uz
            (l0, l1, l2), (k0, k1, k2) = v.drag_linear_n_s_m, v.drag_quadratic_n_s2_m2
            bx, by, bz = (-(l0 + k0 * abs(bx)) * bx, -(l1 + k1 * abs(by)) * by,
                          -(l2 + k2 * abs(bz)) * bz)
            fx += r00 * bx + r01 * by + r02 * bz
            fy += r10 * bx + r11 * by + r12 * bz
            fz += r20 * bx + r21 * by + r22 * bz

        inv_m = self._inv_m
        j00, j01, j02, j10, j11, j12, j20, j21, j22 = self._j
        hx = j00 * wx + j01 * wy + j02 * wz
        hy = j10 * wx + j11 * wy + j12 * wz
        hz = j20 * wx + j21 * wy + j22 * wz
        ex = mx - (wy * hz - wz * hy)
        ey = my - (wz * hx - wx * hz)
        ez = mz - (wx * hy - wy * hx)
        i00, i01, i02, i10, i11, i12, i20, i21, i22 = self._j_inv
        tt, tq = v.thrust_time_constant_s, v.torque_time_constant_s
        return [
            vx, vy, vz,
            fx * inv_m, fy * inv_m, fz * inv_m - v.gravity_m_s2,
            -0.5 * (qx * wx + qy * wy + qz * wz),
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy + qz * wx - qx * wz),
            0.5 * (qw * wz + qx * wy - qy * wx),
            i00 * ex + i01 * ey + i02 * ez,
            i10 * ex + i11 * ey + i12 * ez,
            i20 * ex + i21 * ey + i22 * ez,
            (cmd[0] - thrust) / tt,
            (cmd[1] - tx) / tq, (cmd[2] - ty) / tq, (cmd[3] - tz) / tq,
        ]

    def step(self, t: float, x: list[float], cmd: tuple[float, ...],
             dt: float) -> tuple[list[float], list[float]]:
        """
        Advance one classical RK4 step and renormalise the quaternion.

        Parameters
        ----------
        t
            Time at the start of the step, s.
        x
            State at ``t``.
        cmd
            Saturated command, held over the step.
        dt
            Step, s.

        Returns
        -------
        tuple
            The state at ``t + dt``, and the derivative at ``t`` (the first RK4 stage,
            which the simulator records as the true accelerations).

        """
        f = self.derivative
        h2 = 0.5 * dt
        k1 = f(t, x, cmd)
        k2 = f(t + h2, [a + h2 * b for a, b in zip(x, k1)], cmd)
        k3 = f(t + h2, [a + h2 * b for a, b in zip(x, k2)], cmd)
        k4 = f(t + dt, [a + dt * b for a, b in zip(x, k3)], cmd)
        h6 = dt / 6.0
        y = [a + h6 * (b + 2.0 * (c + e) + g) for a, b, c, e, g in zip(x, k1, k2, k3, k4)]
        norm = math.sqrt(y[6] * y[6] + y[7] * y[7] + y[8] * y[8] + y[9] * y[9])
        y[6] /= norm
        y[7] /= norm
        y[8] /= norm
        y[9] /= norm
        return y, k1


def mechanical_energy(vehicle: VehicleParams, x: Any, anchor_m: Any) -> float:
    """
    Kinetic plus potential energy, J: gravity ``m g z`` and the tether ``TC |PH - PS|``.

    The constant-tension tether force is the gradient of ``TC |PH - PS|``, so with the
    anchor fixed, no drag and no controls this sum is conserved.

    Parameters
    ----------
    vehicle
        The vehicle.
    x
        State.
    anchor_m
        PS, world ENU, m.

    Returns
    -------
    float
        Energy in J.

    """
    x = np.asarray(x, dtype=float)
    r, vel, w = x[POS], x[VEL], x[RATES]
    rot = rotation_matrix(x[QUAT])
    joint = r - vehicle.com_above_joint_m * rot[:, 2]
    kinetic = 0.5 * vehicle.mass_kg * vel @ vel + 0.5 * w @ vehicle.inertia_kg_m2 @ w
    potential = (vehicle.mass_kg * vehicle.gravity_m_s2 * r[2]
                 + vehicle.tension_n * float(np.linalg.norm(joint - np.asarray(anchor_m))))
    return float(kinetic + potential)


def angular_momentum(vehicle: VehicleParams, x: Any, about_m: Any) -> np.ndarray:
    """
    Angular momentum about a fixed point, world axes, kg m^2/s.

    Parameters
    ----------
    vehicle
        The vehicle.
    x
        State.
    about_m
        The point, world ENU, m.

    Returns
    -------
    numpy.ndarray
        ``m (r - p) x v + R J w``.

    """
    x = np.asarray(x, dtype=float)
    rot = rotation_matrix(x[QUAT])
    orbital = vehicle.mass_kg * np.cross(x[POS] - np.asarray(about_m), x[VEL])
    return orbital + rot @ (vehicle.inertia_kg_m2 @ x[RATES])
