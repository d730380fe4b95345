"""
Cascaded hover controller: position -> attitude -> torque.

The outer loop is a PID on position (world frame) with a triple closed-loop pole at
``-omega_p``: ``a = 3 omega_p^2 e + 3 omega_p e' + omega_p^3 integral(e)``. The wanted
force ``m (a + g n3)``, plus the tether pull when feed-forward is on (the winch tension
is known and the encoders give the direction), sets the thrust direction and, with the
yaw reference, the wanted attitude. The inner loop is a geometric attitude controller on
SO(3) (Lee, Leok and McClamroch 2010): ``M = -K_R e_R - K_w w + w x J w``, with the
tether's moment about HO cancelled by feed-forward. The thrust is the wanted force
projected on the current ``h3``.

The controller sees a :class:`ControllerInput`; with truth feedback the simulator fills it
from the true state, and the closed loop of experiment 2 (:mod:`tethered_ukf.closed_loop`)
fills it, and the position reference, from the filter's estimate.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from tethered_ukf.sim.physics import rotation_matrix, VehicleParams

__all__ = ['ControllerInput', 'ControllerParams', 'HoverController', 'tether_moment',
           'wanted_rotation']


@dataclass(frozen=True)
class ControllerParams:
    """Gains and limits (see :data:`SIM_PARAMS` ``controller.*``), SI units."""

    enabled: bool
    position_bandwidth_rad_s: float
    integral_limit_m_s2: float
    max_tilt_rad: float
    attitude_bandwidth_rad_s: float
    yaw_bandwidth_rad_s: float
    attitude_damping: float
    tether_feedforward: bool

    @classmethod
    def from_parameters(cls, p: Mapping[str, Any]) -> ControllerParams:
        """
        Build from validated simulator parameters.

        Parameters
        ----------
        p
            Dotted parameter name -> value.

        Returns
        -------
        ControllerParams
            The gains.

        """
        return cls(p['controller.enabled'], p['controller.position_bandwidth_rad_s'],
                   p['controller.integral_limit_m_s2'],
                   math.radians(p['controller.max_tilt_deg']),
                   p['controller.attitude_bandwidth_rad_s'],
                   p['controller.yaw_bandwidth_rad_s'], p['controller.attitude_damping'],
                   p['controller.tether_feedforward'])


@dataclass(frozen=True)
class ControllerInput:
    """
    What the controller is fed.

    ``position_m`` is HO relative to the origin of the position reference (the world
    origin, or the anchor PS when the reference is relative to it), world ENU axes;
    ``velocity_m_s`` the inertial velocity of HO, world ENU; ``quaternion`` the attitude
    ``[w, x, y, z]`` body to world; ``rates_rad_s`` the body angular velocity;
    ``tether_direction`` the unit vector from PS to PH in world axes (None: unknown);
    ``position_reference_m`` the wanted ``position_m`` when the feedback sets it (a
    closed loop's controller, :mod:`tethered_ukf.tether_control`; None: the simulator's
    own reference).
    """

    position_m: np.ndarray
    velocity_m_s: np.ndarray
    quaternion: np.ndarray
    rates_rad_s: np.ndarray
    tether_direction: np.ndarray | None = None
    position_reference_m: np.ndarray | None = None


class HoverController:
    """
    Position, attitude and torque loops with a position integrator.

    Parameters
    ----------
    params
        Gains and limits.
    vehicle
        Mass, inertia, gravity, tether tension and joint offset.
    dt_s
        Controller period, s (the integrator step).

    """

    def __init__(self, params: ControllerParams, vehicle: VehicleParams, dt_s: float) -> None:
        self.params = params
        self.vehicle = vehicle
        self.dt_s = float(dt_s)
        w = params.position_bandwidth_rad_s
        self._kp, self._kd, self._ki = 3.0 * w * w, 3.0 * w, w ** 3
        inertia = np.diag(vehicle.inertia_kg_m2)
        wn = np.array([params.attitude_bandwidth_rad_s] * 2 + [params.yaw_bandwidth_rad_s])
        self._k_att = inertia * wn ** 2
        self._k_rate = inertia * 2.0 * params.attitude_damping * wn
        self._integral = np.zeros(3)

    def reset(self) -> None:
        """Clear the position integrator."""
        self._integral[:] = 0.0

    def preset(self, accel_m_s2: np.ndarray) -> np.ndarray:
        """
        Start the position integrator holding an acceleration: the trim in wind.

        At zero position error and zero velocity the next :meth:`update` then asks for
        ``m (accel + g n3)`` (plus the tether feed-forward), so a vehicle started in trim
        (:meth:`tethered_ukf.sim.simulator.Simulation.trim`) is commanded that very trim
        instead of winding the integrator up from zero against the drag.

        The integrator is clipped to ``integral_limit_m_s2 / ki`` per axis, as
        :meth:`update` clips it: a trim that needs more than ``integral_limit_m_s2`` on an
        axis is held only up to it, and the vehicle starts with that much of a transient.
        (The shipped gusty scenario needs at most 1.8 m/s² of the 3 m/s² limit on its
        five seeds.)

        Parameters
        ----------
        accel_m_s2
            ``(3,)`` acceleration the integral term should give, world ENU, m/s².

        Returns
        -------
        numpy.ndarray
            ``(3,)`` the acceleration it gives, after the clip, m/s².

        """
        limit = self.params.integral_limit_m_s2 / self._ki
        self._integral = np.clip(np.asarray(accel_m_s2, dtype=float) / self._ki, -limit, limit)
        return self._ki * self._integral

    def update(self, feedback: ControllerInput, position_ref_m: np.ndarray,
               yaw_ref_rad: float) -> tuple[float, np.ndarray]:
        """
        One controller step.

        Parameters
        ----------
        feedback
            The state as the controller knows it.
        position_ref_m
            Wanted ``feedback.position_m``, m (the velocity reference is zero).
        yaw_ref_rad
            Wanted yaw (h1 heading from east about n3), rad.

        Returns
        -------
        tuple
            Thrust command (N) and body torque command (N m, ``(3,)``), before
            saturation.

        """
        p, veh = self.params, self.vehicle
        m, g = veh.mass_kg, veh.gravity_m_s2
        error = np.asarray(position_ref_m, dtype=float) - feedback.position_m
        limit = p.integral_limit_m_s2 / self._ki
        self._integral = np.clip(self._integral + error * self.dt_s, -limit, limit)
        accel = self._kp * error - self._kd * feedback.velocity_m_s + self._ki * self._integral
        force = m * (accel + np.array([0.0, 0.0, g]))
        tether = feedback.tether_direction if p.tether_feedforward else None
        if tether is not None:
            force = force + veh.tension_n * tether
        # Keep the thrust direction within the tilt limit (and upwards).
        force[2] = max(force[2], 0.1 * m * g)
        horizontal = math.hypot(force[0], force[1])
        max_horizontal = force[2] * math.tan(p.max_tilt_rad)
        if horizontal > max_horizontal:
            force[:2] *= max_horizontal / horizontal

        rot = rotation_matrix(feedback.quaternion)
        rot_wanted = wanted_rotation(force / np.linalg.norm(force), yaw_ref_rad)
        e = 0.5 * (rot_wanted.T @ rot - rot.T @ rot_wanted)
        e_rot = np.array([e[2, 1], e[0, 2], e[1, 0]])
        w = feedback.rates_rad_s
        inertia = veh.inertia_kg_m2
        torque = -self._k_att * e_rot - self._k_rate * w + _cross(w, inertia @ w)
        if tether is not None:
            torque -= tether_moment(veh, rot, tether)
        thrust = float(force @ rot[:, 2])
        return thrust, torque


def wanted_rotation(h3_wanted: np.ndarray, yaw_rad: float) -> np.ndarray:
    """
    Attitude with a given thrust direction and heading: the attitude loop's target.

    ``h2 = h3 x heading / |h3 x heading|`` and ``h1 = h2 x h3``, with the heading
    ``[cos yaw, sin yaw, 0]``: h1 is the heading tilted into the plane normal to h3.

    Parameters
    ----------
    h3_wanted
        Unit thrust direction, world ENU.
    yaw_rad
        Heading of h1 from east about n3, rad.

    Returns
    -------
    numpy.ndarray
        ``(3, 3)`` body-to-world rotation ``[h1 h2 h3]``.

    """
    heading = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    h2_wanted = _cross(h3_wanted, heading)
    h2_wanted /= np.linalg.norm(h2_wanted)
    h1_wanted = _cross(h2_wanted, h3_wanted)
    return np.column_stack([h1_wanted, h2_wanted, h3_wanted])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return ``a x b`` of two 3-vectors: numpy's products and differences, in floats."""
    # np.cross costs about 20 us on (3,) arrays, three times a controller step at 100 Hz
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def tether_moment(vehicle: VehicleParams, rot: np.ndarray,
                  tether_direction: np.ndarray) -> np.ndarray:
    """
    Moment of the tether about HO, body axes, N m.

    The tether pulls PH, ``d`` below HO along h3, with ``-TC c3``: ``(-d e3) x f_body =
    (d f_y, -d f_x, 0)``, as :mod:`tethered_ukf.sim.physics` applies it. The controller's
    feed-forward subtracts it from its torque.

    Parameters
    ----------
    vehicle
        Tension TC and joint offset d.
    rot
        ``(3, 3)`` body-to-world rotation.
    tether_direction
        Unit vector from PS to PH, world ENU.

    Returns
    -------
    numpy.ndarray
        ``(3,)`` N m.

    """
    f_body = rot.T @ (-vehicle.tension_n * tether_direction)
    d = vehicle.com_above_joint_m
    return np.array([d * f_body[1], -d * f_body[0], 0.0])
