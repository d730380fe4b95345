"""The tether controller's law on its own: tether direction, inclination, hover inputs."""

import math

import numpy as np
import pytest
from tethered_ukf.quaternion import quaternion_from_euler, rotate_inverse
from tethered_ukf.sim.controller import ControllerParams, HoverController
from tethered_ukf.sim.parameters import load_sim_parameters
from tethered_ukf.sim.physics import VehicleParams
from tethered_ukf.tether_control import (inclination_rad, tether_direction_enu,
                                         TetherController, TetherState)

DEG = math.pi / 180.0


def state(q1_deg, q2_deg, q3_m=10.0, roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0,
          velocity=(0.0, 0.0, 0.0)):
    q = quaternion_from_euler(roll_deg * DEG, pitch_deg * DEG, yaw_deg * DEG)
    return TetherState(q1_deg * DEG, q2_deg * DEG, q3_m, q, np.array(velocity, dtype=float),
                       np.zeros(3))


def hover():
    p = load_sim_parameters()
    vehicle = VehicleParams.from_parameters(p)
    return HoverController(ControllerParams.from_parameters(p), vehicle, 0.01), vehicle


def test_angles_are_from_the_vertical_not_from_the_helicopter():
    # Rolled 4, pitched 8, yawed 30 deg, the joint angles of a vertical tether are those of
    # R^T e3 in the body: the body sees a tilted tether, the world a vertical one.
    q = quaternion_from_euler(4 * DEG, 8 * DEG, 30 * DEG)
    c_body = rotate_inverse(q, np.array([0.0, 0.0, 1.0]))
    q1, q2 = math.atan2(-c_body[1], c_body[2]), math.asin(c_body[0])
    assert abs(q1) > 3 * DEG and abs(q2) > 3 * DEG
    s = TetherState(q1, q2, 10.0, q, np.zeros(3), np.zeros(3))
    assert tether_direction_enu(s.q1_rad, s.q2_rad, s.quaternion) == pytest.approx(
        [0.0, 0.0, 1.0], abs=1e-12)
    assert TetherController(10.0).inclination_rad(s) == pytest.approx(0.0, abs=1e-12)
    # Level, the same joint angle is an 8 deg inclination, towards -x (c3_H = [s2, ., .]).
    level = state(0.0, -8.0)
    c = tether_direction_enu(level.q1_rad, level.q2_rad, level.quaternion)
    assert c == pytest.approx([-math.sin(8 * DEG), 0.0, math.cos(8 * DEG)], abs=1e-12)
    assert math.degrees(TetherController(10.0).inclination_rad(level)) == pytest.approx(8.0)
    # q1 tilts it about the body x axis: +q1 moves PH towards -y (c3_H y = -s1 c2).
    c = tether_direction_enu(5 * DEG, 0.0, quaternion_from_euler(0.0, 0.0, 0.0))
    assert c[1] == pytest.approx(-math.sin(5 * DEG)) and c[0] == pytest.approx(0.0)


def test_inclination_of_vectors_and_arrays():
    vectors = np.array([[0.0, 0.0, 2.0], [math.sin(0.3), 0.0, math.cos(0.3)],
                        [0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1e-9, 0.0, 1.0]])
    assert inclination_rad(vectors) == pytest.approx([0.0, 0.3, math.pi / 2, math.pi, 1e-9],
                                                     rel=1e-9, abs=1e-15)
    assert float(inclination_rad(vectors[1])) == pytest.approx(0.3)


def test_the_reference_is_the_joint_above_the_anchor_whatever_the_tilt():
    ctrl = TetherController(10.0)
    assert ctrl.position_reference_m == pytest.approx([0.0, 0.0, 10.0])
    # Vertical tether, helicopter rolled 6 deg: no position error at all (a reference on
    # HO would see d sin(6 deg) = 3 cm of error and push the tether off the vertical).
    fed = ctrl.controller_input(state(-6.0, 0.0, roll_deg=6.0, velocity=(0.1, 0.2, 0.3)))
    assert fed.position_m == pytest.approx(fed.position_reference_m, abs=1e-12)
    assert fed.tether_direction == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)
    assert fed.velocity_m_s == pytest.approx([0.1, 0.2, 0.3])
    # 9.5 m of tether, vertical: the error is the 0.5 m of length, straight up.
    fed = ctrl.controller_input(state(0.0, 0.0, q3_m=9.5))
    assert fed.position_reference_m - fed.position_m == pytest.approx([0.0, 0.0, 0.5])


@pytest.mark.parametrize('length', [0.0, -1.0, math.nan, math.inf])
def test_a_length_that_cannot_be_held_is_refused(length):
    with pytest.raises(ValueError, match='tether length to hold must be positive'):
        TetherController(length)


def test_holding_gives_the_trim_command():
    hc, vehicle = hover()
    fed = TetherController(10.0).hold_input(math.radians(10.0))
    thrust, torque = hc.update(fed, fed.position_reference_m, math.radians(10.0))
    # Weight plus the winch's tension along h3, no torque.
    assert thrust == pytest.approx(vehicle.mass_kg * vehicle.gravity_m_s2 + vehicle.tension_n)
    assert torque == pytest.approx(np.zeros(3), abs=1e-9)


def test_an_inclined_tether_is_flown_back_over_the_anchor():
    hc, vehicle = hover()
    ctrl = TetherController(10.0)
    # Level, the tether leaning 5 deg towards +x (q2 = +5 deg: PH east of the anchor).
    fed = ctrl.controller_input(state(0.0, 5.0))
    error = fed.position_reference_m - fed.position_m
    assert error[0] == pytest.approx(-10.0 * math.sin(5 * DEG))
    thrust, torque = hc.update(fed, fed.position_reference_m, 0.0)
    # To accelerate west h3 must lean towards -x: a negative pitch torque (about +y).
    assert torque[1] < -1.0 and abs(torque[0]) < 0.05 * abs(torque[1])
    # Leaning towards -y (q1 = +5 deg): h3 must lean towards +y, a negative roll torque.
    thrust, torque = hc.update(ctrl.controller_input(state(5.0, 0.0)),
                               ctrl.position_reference_m, 0.0)
    assert torque[0] < -1.0 and abs(torque[1]) < 0.05 * abs(torque[0])
