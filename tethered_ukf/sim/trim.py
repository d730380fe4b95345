"""
The trim a simulation starts in: at rest, tether vertical, in the wind it meets.

A vehicle flying in wind is in trim, not in the calm-air hover: tilted into the wind,
its thrust balancing weight, tether and drag. At rest with zero rates the forces on the
helicopter (:mod:`tethered_ukf.sim.physics`) are gravity ``-m g n3``, the tether ``-TC n3`` at PH
(the tether starts vertical at its initial length: PH straight above PS, HO = PH + d h3),
the drag ``D(R, -w(t))`` on the air-relative velocity (linear plus quadratic per body
axis, so it depends on the attitude R) and the rotor ``T h3``. The trim is the fixed point

    ``T h3 = m g n3 + TC n3 - D(R)``,  ``R = [h1 h2 h3]`` at the scenario's yaw,

with R built from h3 and the yaw as the hover controller builds its wanted attitude
(:func:`~tethered_ukf.sim.controller.wanted_rotation`), so that the controller's first
command at the trim has no attitude error. D turns with R only through the body axes'
different coefficients, a small part of T, so the iteration from level contracts fast:
h3 settles to 1e-14 in 4 to 9 steps on the five seeds of ``hard_gusts`` (up to 8.6 m/s
of air, 8° of tilt). The forces are evaluated by the truth dynamics
itself (:meth:`~tethered_ukf.sim.physics.HelicopterDynamics.derivative` with the rotor
off), so the trim balances exactly what the simulator integrates.

At rest means inertially at rest, not moving with the anchor: every reference the hover
controller flies has zero velocity (:mod:`tethered_ukf.sim.controller` damps the inertial
velocity), so a vehicle started with the velocity of a heaving anchor (0.19 m/s in
``hard_fast_moves``) is braked at once, 0.7 m/s² RMS over the first 0.5 s, where starting
at rest gives none. (Steps start at rest; only heave moves the anchor at t=0.)

Moments about HO: the drag acts at HO and the rates are zero (no damping, no gyroscopic
term), which leaves the tether's: once h3 tilts, HO is no longer on the tether's line.
The torque state cancels it, as the controller's feed-forward does
(:func:`~tethered_ukf.sim.controller.tether_moment`).

In calm air (or without drag) the trim is level, and its state is, bit for bit, the
hover the simulator started in before it trimmed: thrust ``m g + TC``, torques zero.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from scipy.spatial.transform import Rotation

from tethered_ukf.sim.controller import tether_moment, wanted_rotation
from tethered_ukf.sim.physics import HelicopterDynamics, rotation_matrix, STATE_SIZE, THRUST

__all__ = ['Trim', 'TrimError', 'solve_trim']

_N3 = np.array([0.0, 0.0, 1.0])
# h3 moves less than this between two steps: a few dozen ulp, near the rounding floor of
# the quaternion round trip; the force left over is then below 1e-14 |T|, 2e-12 N.
_TOLERANCE = 1e-14
_MAX_ITERATIONS = 100


class TrimError(RuntimeError):
    """No trim: the fixed-point iteration did not settle."""


@dataclass(frozen=True)
class Trim:
    """
    The trim at one instant (world ENU, SI units).

    ``position_m`` is HO, ``velocity_m_s`` its inertial velocity (zero),
    ``quaternion`` the attitude ``[w, x, y, z]`` body to world, ``thrust_n`` the rotor
    thrust along h3, ``torque_n_m`` the body control torque (minus the tether's moment about
    HO), ``drag_n`` the drag force at the trim, world axes, and ``iterations`` the
    fixed-point steps taken (0: level, no drag to balance).
    """

    position_m: np.ndarray
    velocity_m_s: np.ndarray
    quaternion: np.ndarray
    thrust_n: float
    torque_n_m: np.ndarray
    drag_n: np.ndarray
    iterations: int

    def state(self) -> list[float]:
        """Return it as a physics state, with zero rates (see :mod:`tethered_ukf.sim.physics`)."""
        x = [0.0] * STATE_SIZE
        x[0:3] = self.position_m.tolist()
        x[3:6] = self.velocity_m_s.tolist()
        x[6:10] = self.quaternion.tolist()
        x[THRUST] = self.thrust_n
        x[14:17] = self.torque_n_m.tolist()
        return x


def solve_trim(dynamics: HelicopterDynamics, tether_length_m: float, yaw_rad: float,
               t_s: float = 0.0) -> Trim:
    """
    Trim at time ``t_s``: at rest, tether vertical, balanced in the air it meets.

    Parameters
    ----------
    dynamics
        The truth dynamics (vehicle, platform, wind).
    tether_length_m
        Initial tether length |PH - PS|, m (the tether is vertical).
    yaw_rad
        Heading of h1 from east about n3, rad.
    t_s
        The instant, s (the anchor and the wind's gust are taken there).

    Returns
    -------
    Trim
        The trim.

    Raises
    ------
    TrimError
        The iteration does not settle (a drag too strong for the thrust to balance).

    """
    v = dynamics.vehicle
    ax, ay, az = dynamics.platform.position(t_s)
    v0 = np.zeros(3)
    air = v0 if dynamics.wind is None else v0 - np.array(dynamics.wind.velocity(t_s))
    drag = any(v.drag_linear_n_s_m) or any(v.drag_quadratic_n_s2_m2)
    half = 0.5 * yaw_rad
    level = np.array([math.cos(half), 0.0, 0.0, math.sin(half)])
    d, length = v.com_above_joint_m, tether_length_m
    if not drag or not air.any():
        return Trim(np.array([ax, ay, az + (length + d)]), v0, level,
                    v.mass_kg * v.gravity_m_s2 + v.tension_n, np.zeros(3), np.zeros(3), 0)

    anchor = np.array([ax, ay, az])
    off = (0.0, 0.0, 0.0, 0.0)
    quat, h3 = level, _N3
    for iteration in range(1, _MAX_ITERATIONS + 1):
        x = [0.0] * STATE_SIZE
        position = anchor + length * _N3 + d * h3
        x[0:3], x[3:6], x[6:10] = position.tolist(), v0.tolist(), quat.tolist()
        # rotor off, at rest: m a = tether + drag - m g n3, so the rotor must give -m a
        force = -v.mass_kg * np.array(dynamics.derivative(t_s, x, off)[3:6])
        wanted = force / np.linalg.norm(force)
        if np.max(np.abs(wanted - h3)) <= _TOLERANCE:
            break
        xyzw = Rotation.from_matrix(wanted_rotation(wanted, yaw_rad)).as_quat()
        quat = np.concatenate([xyzw[3:], xyzw[:3]]) * math.copysign(1.0, xyzw[3])
        rot = rotation_matrix(quat)
        # the attitude as the physics sees it: the quaternion's, not the matrix's
        h3 = rot[:, 2]
    else:
        raise TrimError(f'no trim after {_MAX_ITERATIONS} steps: h3 still moves by '
                        f'{np.max(np.abs(wanted - h3)):.2e} (air velocity {air} m/s)')
    rot = rotation_matrix(quat)
    thrust = float(force @ h3)
    drag_n = force - (v.mass_kg * v.gravity_m_s2 + v.tension_n) * _N3
    return Trim(position, v0, quat, thrust, -tether_moment(v, rot, _N3), -drag_n, iteration)
