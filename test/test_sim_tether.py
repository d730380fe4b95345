"""Tether geometry: the truth's q1, q2, q3 reproduce the true positions and directions."""

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tethered_ukf.sim.parameters import load_sim_parameters
from tethered_ukf.sim.scenario import Scenario
from tethered_ukf.sim.simulator import Simulation
from tethered_ukf.sim.tether import direction_from_angles, TautTether, tether_geometry

D = 0.3


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


angle = st.floats(-1.3, 1.3)


@settings(max_examples=200, deadline=None)
@given(q1=angle, q2=angle, q3=st.floats(0.5, 200.0),
       euler=st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1)),
       anchor=st.tuples(*[st.floats(-50.0, 50.0)] * 3))
def test_angles_and_length_are_recovered_from_positions(q1, q2, q3, euler, anchor):
    # Place the helicopter from (q1, q2, q3) with the paper's joint C = Rx(q1) Ry(q2)...
    rot = Rotation.from_euler('ZYX', euler)
    c3_body = (rx(q1) @ ry(q2))[:, 2]
    joint = np.array(anchor) + q3 * rot.apply(c3_body)
    com = joint + D * rot.apply([0.0, 0.0, 1.0])
    wxyz = np.roll(rot.as_quat(), 1)[None]
    # ...and recover them from the positions alone.
    zero = np.zeros((1, 3))
    geo = tether_geometry(com[None], zero, wxyz, zero, np.array(anchor)[None], zero, D)
    assert geo.q1_rad[0] == pytest.approx(q1, abs=1e-9)
    assert geo.q2_rad[0] == pytest.approx(q2, abs=1e-9)
    assert geo.q3_m[0] == pytest.approx(q3, rel=1e-12)
    np.testing.assert_allclose(geo.joint_m[0], joint, atol=1e-9)
    np.testing.assert_allclose(direction_from_angles(q1, q2), c3_body, atol=1e-12)


@pytest.fixture(scope='module')
def moving_run():
    # Platform steps, yaw changes and deck motion: the tether angles and length all move.
    params = load_sim_parameters()
    overrides = {'platform.roll_amplitude_deg': 5.0, 'platform.pitch_amplitude_deg': 3.0,
                 'platform.heave_amplitude_m': 0.5, 'duration_s': 30.0}
    sim = Simulation(params, Scenario.load('experiment1', overrides), ideal_sensors=True)
    return sim, sim.run()


def test_truth_tether_is_consistent_with_the_true_positions(moving_run):
    sim, run = moving_run
    geo, anchor = run.tether, run.platform.position_m
    rot = Rotation.from_quat(run.quaternion[:, [1, 2, 3, 0]])
    joint = run.position_m - D * rot.apply([0.0, 0.0, 1.0])
    np.testing.assert_allclose(np.linalg.norm(joint - anchor, axis=1), geo.q3_m, rtol=1e-12)
    # PS + q3 R Rx(q1) Ry(q2) e3 is PH.
    c3 = np.array([(rx(a) @ ry(b))[:, 2] for a, b in zip(geo.q1_rad, geo.q2_rad)])
    np.testing.assert_allclose(anchor + geo.q3_m[:, None] * rot.apply(c3), joint, atol=1e-9)
    assert np.degrees(np.ptp(geo.q1_rad)) > 5.0 and np.degrees(np.ptp(geo.q2_rad)) > 5.0


def test_truth_tether_rates_are_the_derivatives_of_the_angles(moving_run):
    sim, run = moving_run
    geo = run.tether
    dt = 1.0 / sim.rates_hz['truth']
    for value, rate in ((geo.q1_rad, geo.q1_rate_rad_s), (geo.q2_rad, geo.q2_rate_rad_s),
                        (geo.q3_m, geo.q3_rate_m_s)):
        central = (value[2:] - value[:-2]) / (2 * dt)
        scale = np.abs(rate).max()
        assert scale > 0.01
        assert np.abs(central - rate[1:-1]).max() < 0.01 * scale


def test_tether_force_points_from_the_joint_to_the_anchor():
    tether = TautTether(40.0, D)
    f = np.array(tether.force(3.0, 4.0, 12.0, (0.0, 0.0, 0.0)))
    assert np.linalg.norm(f) == pytest.approx(40.0)
    np.testing.assert_allclose(f / 40.0, -np.array([3.0, 4.0, 12.0]) / 13.0)
    assert TautTether(40.0, D).force(1.0, 1.0, 1.0, (1.0, 1.0, 1.0)) == (0.0, 0.0, 0.0)
