"""Truth dynamics: conservation laws, RK4 accuracy, hover equilibrium, wind and control."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tethered_ukf.sim.parameters import load_sim_parameters
from tethered_ukf.sim.physics import (angular_momentum, HelicopterDynamics, mechanical_energy,
                                      VehicleParams)
from tethered_ukf.sim.platform_motion import PlatformTrajectory
from tethered_ukf.sim.scenario import Scenario
from tethered_ukf.sim.simulator import Simulation

ANCHOR = (1.0, -2.0, 0.5)
# No drag and no rotational damping, an inertia tensor with products (so that the
# Euler equations couple the axes), and no control: what is left must conserve.
PASSIVE = {'vehicle.drag_linear_n_s_m': [0.0] * 3, 'vehicle.drag_quadratic_n_s2_m2': [0.0] * 3,
           'vehicle.rotational_damping_n_m_s': [0.0] * 3,
           'vehicle.inertia_products_kg_m2': [0.05, -0.08, 0.03]}


def passive_dynamics(**overrides):
    params = load_sim_parameters(None, {**PASSIVE, **overrides})
    vehicle = VehicleParams.from_parameters(params)
    return vehicle, HelicopterDynamics(vehicle, PlatformTrajectory(ANCHOR))


def initial(rates=(0.6, -1.5, 0.9), velocity=(3.0, -1.0, 4.0)):
    x = [0.0] * 17
    x[0:3] = [ANCHOR[0] + 0.5, ANCHOR[1] + 0.2, ANCHOR[2] + 10.3]
    x[3:6] = list(velocity)
    q = Rotation.from_euler('XYZ', [0.2, -0.1, 0.7]).as_quat()
    x[6:10] = [q[3], q[0], q[1], q[2]]
    x[10:13] = list(rates)
    return x


def integrate(dynamics, x, duration_s, dt):
    zero = (0.0, 0.0, 0.0, 0.0)
    for i in range(round(duration_s / dt)):
        x, _ = dynamics.step(i * dt, x, zero, dt)
    return x


def test_energy_and_vertical_angular_momentum_are_conserved_with_gravity_and_tether():
    vehicle, dyn = passive_dynamics()
    x0 = initial()
    x1 = integrate(dyn, x0, 1.2, 1e-3)
    e0, e1 = mechanical_energy(vehicle, x0, ANCHOR), mechanical_energy(vehicle, x1, ANCHOR)
    kinetic0 = 0.5 * vehicle.mass_kg * np.dot(x0[3:6], x0[3:6])
    kinetic1 = 0.5 * vehicle.mass_kg * np.dot(x1[3:6], x1[3:6])
    assert abs(kinetic1 - kinetic0) > 100.0          # energy really changes form
    assert abs(e1 - e0) < 1e-8 * abs(e0)
    # Gravity's moment about PS is horizontal and the tether's line passes through PS:
    # the vertical angular momentum about the anchor is conserved, the rest is not.
    l0, l1 = angular_momentum(vehicle, x0, ANCHOR), angular_momentum(vehicle, x1, ANCHOR)
    assert abs(l1[2] - l0[2]) < 1e-8 * np.linalg.norm(l0)
    assert np.linalg.norm(l1[:2] - l0[:2]) > 1.0
    # ...and the tether's moment about HO exchanges spin and orbital momentum.
    spin0 = Rotation.from_quat(np.roll(x0[6:10], -1)).apply(vehicle.inertia_kg_m2 @ x0[10:13])
    spin1 = Rotation.from_quat(np.roll(x1[6:10], -1)).apply(vehicle.inertia_kg_m2 @ x1[10:13])
    assert np.linalg.norm(spin1 - spin0) > 0.05


def test_without_gravity_the_tether_conserves_all_angular_momentum_about_the_anchor():
    vehicle, dyn = passive_dynamics(**{'geometry.gravity_m_s2': 0.0})
    x0 = initial(velocity=(3.0, 2.0, 0.5))
    x1 = integrate(dyn, x0, 2.0, 1e-3)
    l0, l1 = angular_momentum(vehicle, x0, ANCHOR), angular_momentum(vehicle, x1, ANCHOR)
    assert np.linalg.norm(l1 - l0) < 1e-8 * np.linalg.norm(l0)
    e0, e1 = mechanical_energy(vehicle, x0, ANCHOR), mechanical_energy(vehicle, x1, ANCHOR)
    assert abs(e1 - e0) < 1e-8 * abs(e0)


def test_free_rigid_body_tumbles_with_constant_momentum_and_energy():
    vehicle, dyn = passive_dynamics(**{'geometry.gravity_m_s2': 0.0, 'tether.tension_n': 0.0})
    # Mostly about the intermediate axis (z: Ixx < Izz < Iyy): a spin that tumbles.
    x0 = initial(rates=(0.05, 0.05, 3.0), velocity=(1.0, 0.0, 0.0))
    x1 = integrate(dyn, x0, 2.0, 1e-3)
    assert x1[12] < 0.0                  # the spin axis has turned over
    l0, l1 = angular_momentum(vehicle, x0, ANCHOR), angular_momentum(vehicle, x1, ANCHOR)
    assert np.linalg.norm(l1 - l0) < 1e-9 * np.linalg.norm(l0)
    rot0 = 0.5 * np.dot(x0[10:13], vehicle.inertia_kg_m2 @ x0[10:13])
    rot1 = 0.5 * np.dot(x1[10:13], vehicle.inertia_kg_m2 @ x1[10:13])
    assert abs(rot1 - rot0) < 1e-9 * rot0
    assert np.linalg.norm(x1[6:10]) == pytest.approx(1.0, abs=1e-15)


def test_free_fall_is_a_parabola():
    vehicle, dyn = passive_dynamics(**{'tether.tension_n': 0.0})
    x0 = initial(rates=(0.0, 0.0, 0.0))
    x1 = integrate(dyn, x0, 1.0, 1e-3)
    g = vehicle.gravity_m_s2
    expected = np.add(x0[0:3], x0[3:6]) + [0.0, 0.0, -0.5 * g]
    np.testing.assert_allclose(x1[0:3], expected, atol=1e-9)
    np.testing.assert_allclose(x1[3:6], np.add(x0[3:6], [0.0, 0.0, -g]), atol=1e-9)


def test_rk4_error_shrinks_with_the_fourth_power_of_the_step():
    _, dyn = passive_dynamics()
    x0 = initial()
    reference = np.array(integrate(dyn, x0, 0.6, 1e-4))
    errors = [np.linalg.norm(np.array(integrate(dyn, x0, 0.6, dt)) - reference)
              for dt in (0.02, 0.01, 0.005)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(11.0 < r < 22.0 for r in ratios), (errors, ratios)


def simulate(scenario='hover', scenario_overrides=None, **param_overrides):
    params = load_sim_parameters(None, param_overrides)
    sim = Simulation(params, Scenario.load(scenario, scenario_overrides), ideal_sensors=True)
    return sim, sim.run()


def test_hover_equilibrium_holds_with_the_tether():
    sim, run = simulate('hover')
    v = sim.vehicle
    deviation = run.position_m - run.position_m[0]
    assert np.abs(deviation).max() < 1e-9
    assert np.abs(run.velocity_m_s).max() < 1e-9
    assert np.abs(run.quaternion - [1.0, 0.0, 0.0, 0.0]).max() < 1e-12
    np.testing.assert_allclose(run.command[:, 0], v.mass_kg * v.gravity_m_s2 + v.tension_n,
                               rtol=1e-12)
    assert np.abs(run.tether.q1_rad).max() < 1e-12
    assert np.abs(run.tether.q3_m - 10.0).max() < 1e-9
    assert run.position_m[0, 2] == pytest.approx(10.0 + v.com_above_joint_m)


def test_hover_recovers_from_a_push():
    # A 1 m/s sideways, 0.5 m/s upward kick and a 0.5 rad/s roll rate at t = 0.
    params = load_sim_parameters()
    sim = Simulation(params, Scenario.load('hover', {'duration_s': 20.0}), ideal_sensors=True)
    x = sim.initial_state()
    start = np.array(x[0:3])
    x[3:6] = [0.0, 1.0, 0.5]
    x[10] = 0.5
    sim.initial_state = lambda: list(x)
    run = sim.run()
    deviation = np.linalg.norm(run.position_m - start, axis=1)
    assert 0.2 < deviation.max() < 1.5
    assert deviation[run.time_s > 15.0].max() < 0.02
    assert np.abs(run.rates_rad_s[run.time_s > 15.0]).max() < 0.01


@pytest.mark.slow
def test_steady_wind_is_rejected_and_gusts_stay_small():
    wind = {'wind.mean_m_s': [4.0, -3.0, 0.0], 'wind.gust_std_m_s': [0.0, 0.0, 0.0],
            'duration_s': 30.0}
    _, run = simulate('hover', wind)
    late = run.time_s > 20.0
    error = run.position_m[late] - run.position_m[0]
    assert np.abs(error).max() < 0.02            # the integrator removes the offset
    # Drag pushes downwind (+x, -y): the helicopter leans into the wind (h3 upwind).
    h3 = Rotation.from_quat(run.quaternion[late][:, [1, 2, 3, 0]]).apply([0.0, 0.0, 1.0])
    assert (h3[:, 0] < -0.01).all() and (h3[:, 1] > 0.01).all()

    gusts = {'wind.mean_m_s': [0.0, 0.0, 0.0], 'wind.gust_std_m_s': [1.5, 1.5, 0.5],
             'duration_s': 40.0}
    _, run = simulate('hover', gusts)
    gust_std = run.wind_m_s.std(axis=0)
    assert gust_std[0] == pytest.approx(1.5, rel=0.5)
    position_std = run.position_m.std(axis=0)
    assert (position_std > 1e-4).all() and (position_std < 0.1).all()


def test_controller_tracks_the_yaw_reference_of_experiment1():
    _, run = simulate('experiment1')
    yaw = Rotation.from_quat(run.quaternion[:, [1, 2, 3, 0]]).as_euler('ZYX')[:, 0]
    at = {t: math.degrees(yaw[np.searchsorted(run.time_s, t)]) for t in (4.9, 12.0, 24.0)}
    assert abs(at[4.9]) < 0.05
    assert at[12.0] == pytest.approx(10.0, abs=0.2)
    assert at[24.0] == pytest.approx(-10.0, abs=0.2)
