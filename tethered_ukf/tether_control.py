"""
The tether controller of experiment 2: keep the tether vertical and its length held.

The controller flies on a :class:`TetherState`: the tether angles ``q1, q2`` (measured in
the helicopter's body frame by the joint encoders, paper eqs. 1, 47-48), the tether length
``q3``, the attitude and the velocity, as the estimator publishes them
(:class:`tethered_ukf.outputs.Estimate`) or as the simulator's truth gives them. It does
not close a loop of its own: it sets the input and the references of the simulator's
cascaded hover controller (:class:`tethered_ukf.sim.controller.HoverController`), whose
PID on position then does the work.

The law. The tether is vertical when it is so in the inertial frame, not in the body:
its direction in ENU is ``c3_N = R(q) c3_H(q1, q2)`` (``c3_H = [s2, -s1 c2, c1 c2]``), and
the joint PH sits at ``r = q3 c3_N`` from the anchor PS. The hover controller is
therefore given the joint's position relative to the anchor, ``r``, with the reference
``L e3``: the position error ``L e3 - q3 c3_N`` is zero exactly when the tether is
vertical (``c3_N = e3``) at the held length ``L``, whatever the helicopter's tilt. (A
reference on the centre of mass HO, ``L e3 + d e3``, would leave the tether inclined by
``d sin(tilt) / L`` whenever the helicopter tilts, 0.15 deg per 5 deg of tilt at d = 0.3 m,
L = 10 m.) The velocity fed back is that of HO: with the platform motion unknown the
estimator's velocity is in effect relative to the anchor (:mod:`tethered_ukf.estimator`),
and on truth feedback the controller is given the true velocity relative to the anchor,
the same quantity. The tension feed-forward of the hover controller uses ``c3_N``; the yaw
reference is the scenario's, passed through.

Before the first estimate (and after a filter reset) there is nothing to fly on: the
controller then feeds the hover controller the reference itself, level, at the yaw
reference and at rest, which makes it hold the trim command (weight plus tension, no
torque) until an estimate arrives (:meth:`TetherController.hold_input`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np

from . import model
from . import quaternion as quat
from .bag import JointStateRecord, OdometryRecord
from .conversions import TETHER_NAMES
from .outputs import Estimate
from .sim.controller import ControllerInput

__all__ = ['TetherController', 'TetherState', 'inclination_rad', 'tether_direction_enu']

_E3 = np.array([0.0, 0.0, 1.0])


def tether_direction_enu(q1_rad: float, q2_rad: float, quaternion: np.ndarray) -> np.ndarray:
    """
    Return the unit tether direction PS -> PH in ENU, ``c3_N = R(q) c3_H(q1, q2)``.

    Parameters
    ----------
    q1_rad, q2_rad
        Joint angles measured in the body frame, rad.
    quaternion
        (4,) attitude ``[w, x, y, z]``, body (FLU) to ENU; normalised here.

    Returns
    -------
    numpy.ndarray
        (3,) unit vector.

    """
    q = quat.normalise(np.asarray(quaternion, dtype=float))
    return quat.rotate(q, model.tether_direction_body(q1_rad, q2_rad))


def inclination_rad(direction_enu: np.ndarray) -> np.ndarray:
    """
    Return the angle of tether directions from the inertial vertical, rad.

    Parameters
    ----------
    direction_enu
        (3,) or (n, 3) tether directions PS -> PH, ENU (need not be unit).

    Returns
    -------
    numpy.ndarray
        () or (n,) angles in ``[0, pi]``: 0 is a vertical tether above the anchor.

    """
    c = np.asarray(direction_enu, dtype=float)
    horizontal = np.hypot(c[..., 0], c[..., 1])
    # atan2 keeps its precision near the vertical, where acos(c_z) loses it.
    return np.arctan2(horizontal, c[..., 2])


@dataclass(frozen=True)
class TetherState:
    """
    What the tether controller flies on (an estimate, or the truth), SI units.

    Attributes
    ----------
    q1_rad, q2_rad, q3_m
        Tether angles in the body frame (rad) and length (m).
    quaternion
        (4,) attitude ``[w, x, y, z]``, body to ENU.
    velocity_enu_m_s
        (3,) velocity of HO relative to the anchor, ENU, m/s.
    rates_body_rad_s
        (3,) body angular velocity, rad/s.

    """

    q1_rad: float
    q2_rad: float
    q3_m: float
    quaternion: np.ndarray
    velocity_enu_m_s: np.ndarray
    rates_body_rad_s: np.ndarray

    @classmethod
    def from_estimate(cls, estimate: Estimate) -> TetherState:
        """Take the published tether, attitude, velocity and bias-corrected rates."""
        q1, q2, q3 = (float(v) for v in estimate.tether)
        return cls(q1, q2, q3, np.asarray(estimate.quaternion, dtype=float),
                   np.asarray(estimate.velocity_enu_m_s, dtype=float),
                   np.asarray(estimate.angular_rate_body_rad_s, dtype=float))

    @classmethod
    def from_records(cls, odom: OdometryRecord, tether: JointStateRecord,
                     names: Sequence[str] = TETHER_NAMES) -> TetherState:
        """
        Take the state from the estimator's topics, as a client of them receives it.

        Parameters
        ----------
        odom
            ``tethered_ukf/odom`` (nav_msgs/Odometry): the attitude, and the twist in
            ``base_link`` (REP-105): body velocity and bias-corrected body rates.
        tether
            ``tethered_ukf/tether`` (sensor_msgs/JointState): q1, q2 (rad), q3 (m).
        names
            The JointState entries of q1, q2, q3.

        Raises
        ------
        ValueError
            The two messages describe different instants (their stamps differ).
        tethered_ukf.bag.RecordError
            The JointState lacks an entry.

        """
        if odom.stamp_ns != tether.stamp_ns:
            raise ValueError(f'odometry stamped {odom.stamp_ns} ns and tether stamped '
                             f'{tether.stamp_ns} ns are not one estimate')
        q1, q2, q3 = (float(v) for v in tether.positions(names))
        q = quat.normalise(np.asarray(odom.orientation_wxyz, dtype=float))
        return cls(q1, q2, q3, q, quat.rotate(q, np.asarray(odom.linear_velocity_m_s,
                                                            dtype=float)),
                   np.asarray(odom.angular_velocity_rad_s, dtype=float))


class TetherController:
    """
    References and input of the hover controller that keep the tether vertical.

    Parameters
    ----------
    length_m
        The tether length to hold, m (> 0).

    Raises
    ------
    ValueError
        A length that is not a positive finite number.

    """

    def __init__(self, length_m: float) -> None:
        length = float(length_m)
        if not math.isfinite(length) or length <= 0.0:
            raise ValueError(f'the tether length to hold must be positive, got {length_m!r}')
        self.length_m = length
        #: The joint PH's wanted position relative to the anchor: straight above it, m.
        self.position_reference_m = length * _E3

    def controller_input(self, state: TetherState) -> ControllerInput:
        """
        Return the hover controller's input for one tether state.

        Parameters
        ----------
        state
            The tether state flown on.

        Returns
        -------
        ControllerInput
            ``position_m``: the joint PH relative to the anchor, ``q3 c3_N`` (ENU, m);
            velocity, attitude and rates as given; ``tether_direction``: ``c3_N``;
            ``position_reference_m``: :attr:`position_reference_m`.

        """
        direction = tether_direction_enu(state.q1_rad, state.q2_rad, state.quaternion)
        return ControllerInput(position_m=state.q3_m * direction,
                               velocity_m_s=np.array(state.velocity_enu_m_s, dtype=float),
                               quaternion=quat.normalise(np.array(state.quaternion,
                                                                  dtype=float)),
                               rates_rad_s=np.array(state.rates_body_rad_s, dtype=float),
                               tether_direction=direction,
                               position_reference_m=self.position_reference_m.copy())

    def hold_input(self, yaw_rad: float) -> ControllerInput:
        """
        Return the input that holds the trim command: at the reference, level, at rest.

        Parameters
        ----------
        yaw_rad
            The yaw reference (so that the attitude loop sees no yaw error), rad.

        Returns
        -------
        ControllerInput
            Position at the reference, zero velocity and rates, a level attitude at
            ``yaw_rad`` and a vertical tether.

        """
        half = 0.5 * float(yaw_rad)
        return ControllerInput(position_m=self.position_reference_m.copy(),
                               velocity_m_s=np.zeros(3),
                               quaternion=np.array([math.cos(half), 0.0, 0.0, math.sin(half)]),
                               rates_rad_s=np.zeros(3), tether_direction=_E3.copy(),
                               position_reference_m=self.position_reference_m.copy())

    def inclination_rad(self, state: TetherState) -> float:
        """Return the tether's angle from the inertial vertical for ``state``, rad."""
        return float(inclination_rad(tether_direction_enu(state.q1_rad, state.q2_rad,
                                                          state.quaternion)))
