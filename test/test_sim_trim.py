"""The simulator starts trimmed in the wind of t=0, its controller holding that trim."""

import math

import numpy as np
import pytest

from tethered_ukf.sim.controller import ControllerInput, ControllerParams, HoverController
from tethered_ukf.sim.parameters import load_sim_parameters
from tethered_ukf.sim.physics import rotation_matrix
from tethered_ukf.sim.scenario import Scenario
from tethered_ukf.sim.simulator import Simulation

SEEDS = (1, 2, 3, 4, 5)
STEADY = {'wind.gust_std_m_s': [0.0, 0.0, 0.0]}     # hard_gusts' mean wind, no gusts


def simulation(scenario='hard_gusts', seed=1, params=None, **overrides):
    return Simulation(load_sim_parameters(None, params),
                      Scenario.load(scenario, {'duration_s': 0.5, **overrides}), seed=seed,
                      ideal_sensors=True)


def rms(a):
    return float(np.sqrt(np.mean(np.sum(a * a, axis=1))))


@pytest.mark.parametrize('seed', SEEDS)
def test_the_trim_balances_forces_and_moments_at_t0(seed):
    sim = simulation(seed=seed)
    v = sim.vehicle
    x = sim.initial_state()
    rate = np.array(sim.dynamics.derivative(0.0, x, sim.dynamics.saturate(x[13], x[14:17])))
    assert np.abs(v.mass_kg * rate[3:6]).max() < 1e-9                  # net force, N
    assert np.abs(v.inertia_kg_m2 @ rate[10:13]).max() < 1e-9          # net moment, N m
    assert x[3:6] == [0.0, 0.0, 0.0] and x[10:13] == [0.0, 0.0, 0.0]
    # PH straight above the anchor at the initial tether length, HO d above it along h3
    h3 = rotation_matrix(x[6:10])[:, 2]
    joint = np.array(x[0:3]) - v.com_above_joint_m * h3
    np.testing.assert_allclose(joint, [0.0, 0.0, 10.0], rtol=0, atol=1e-12)
    # Leaning into the wind: the rotor's horizontal pull is upwind, against the drag,
    # which grows with the air speed (linear plus quadratic, 0.25 to 0.6 N s²/m²).
    wind = np.array(sim.wind.velocity(0.0))
    drag = sim.trim().drag_n
    assert drag @ wind > 0.0 and h3[:2] @ wind[:2] < 0.0
    assert x[13] * h3[:2] == pytest.approx(-drag[:2], abs=1e-9)
    speed = float(np.linalg.norm(wind))
    assert 0.5 * speed < np.linalg.norm(drag) < (1.0 + 0.6 * speed) * speed


def test_calm_air_is_the_level_hover_bit_for_bit():
    # The state the simulator started in before it trimmed, to the bit (a -0.0 would show).
    for scenario, params in (('experiment1', None), ('hover', None),
                             # wind but no drag: nothing to balance either
                             ('hard_gusts', {'vehicle.drag_linear_n_s_m': [0.0] * 3,
                                             'vehicle.drag_quadratic_n_s2_m2': [0.0] * 3})):
        sim = simulation(scenario, params=params)
        v, s = sim.vehicle, sim.scenario
        anchor = s.platform.position(0.0)
        half = 0.5 * s.initial_yaw_rad
        old = [0.0] * 17
        old[0:3] = [anchor[0], anchor[1], anchor[2] + (s.tether_length_m + v.com_above_joint_m)]
        old[6:10] = [math.cos(half), 0.0, 0.0, math.sin(half)]
        old[13] = v.mass_kg * v.gravity_m_s2 + v.tension_n
        assert np.array(sim.initial_state()).tobytes() == np.array(old).tobytes(), scenario
        trim = sim.trim()
        assert trim.iterations == 0
        assert sim.controller_trim_m_s2(trim).tobytes() == np.zeros(3).tobytes()


@pytest.mark.parametrize('seed', (1, 4))
def test_the_controller_first_commands_the_trim(seed):
    sim = simulation(seed=seed)
    x = sim.initial_state()
    run = sim.run()
    np.testing.assert_allclose(run.command[0], [x[13]] + x[14:17], rtol=0, atol=1e-9)
    # and that trim is tilted and torqued: seed 4 meets 8.6 m/s of air at t=0
    assert np.abs(x[14:16]).max() > (1.0 if seed == 4 else 0.1)


def test_steady_wind_stays_in_trim_until_the_platform_moves():
    # Before trimming, the mean wind of hard_gusts pushed the calm hover at 0.5 m/s² and
    # the integrator took seconds to catch up; in trim nothing moves until the step at 5 s.
    sim = simulation(duration_s=4.9, **STEADY)
    run = sim.run()
    assert np.abs(run.acceleration_m_s2).max() < 1e-9
    assert np.abs(run.position_m - run.position_m[0]).max() < 1e-9
    assert np.abs(run.command - run.command[0]).max() < 1e-9
    assert np.linalg.norm(sim.trim().drag_n) > 6.0       # a real load, held from the start


@pytest.mark.parametrize('seed', SEEDS)
def test_the_start_moves_only_as_much_as_the_gusts_push(seed):
    # The gusts' own push: the drag change a vehicle held in the t=0 trim, at rest, would
    # feel over the first 0.5 s (the rotor off, so the forces are the truth dynamics' own).
    # The vehicle moves with it and the controller answers slowly (1.2 rad/s), so the true
    # acceleration is of that size; measured 0.68 to 1.15 times it on these seeds. The
    # calm-air start of before added the whole drag of t=0 and came out 1.3 to 3.8 times.
    sim = simulation(seed=seed)
    run = sim.run()
    x0 = sim.initial_state()
    off = (0.0, 0.0, 0.0, 0.0)
    rotor_off = np.array([sim.dynamics.derivative(t, x0, off)[3:6] for t in run.time_s])
    push = rotor_off - rotor_off[0]
    assert rms(run.acceleration_m_s2) < 1.25 * rms(push) + 1e-3


def test_hard_gusts_trims_are_within_the_integrator_limit():
    limit = load_sim_parameters()['controller.integral_limit_m_s2']
    needed = [np.abs(s.controller_trim_m_s2(s.trim())).max()
              for s in (simulation(seed=k) for k in SEEDS)]
    assert max(needed) < 0.7 * limit, needed        # 1.73 of 3 m/s² (seed 4)


def test_preset_holds_the_acceleration_and_clips_like_update():
    p = load_sim_parameters()
    params = ControllerParams.from_parameters(p)
    sim = simulation()
    v = sim.vehicle
    controller = HoverController(params, v, 0.01)
    held = controller.preset(np.array([5.0, -1.0, 0.5]))
    np.testing.assert_allclose(held, [3.0, -1.0, 0.5], rtol=1e-12)     # limit 3 m/s²
    up = ControllerInput(np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]),
                         np.zeros(3), np.array([0.0, 0.0, 1.0]))
    thrust, _ = controller.update(up, np.zeros(3), 0.0)
    force = v.mass_kg * np.array([3.0, -1.0, 0.5 + v.gravity_m_s2]) + [0.0, 0.0, v.tension_n]
    assert thrust == pytest.approx(force[2], rel=1e-12)     # level: thrust = force . n3
    controller.reset()
    assert controller.update(up, np.zeros(3), 0.0)[0] == pytest.approx(
        v.mass_kg * v.gravity_m_s2 + v.tension_n, rel=1e-12)
    # Without feed-forward the integrator must hold the tether too: 40 N / 13 kg = 3.08
    # m/s² up, more than the limit, so it holds 3 and says so by what it returns.
    sim = simulation('experiment1', params={'controller.tether_feedforward': False})
    accel = sim.controller_trim_m_s2(sim.trim())
    assert accel == pytest.approx([0.0, 0.0, v.tension_n / v.mass_kg], abs=1e-12)
    assert HoverController(sim.controller_params, v, 0.01).preset(accel)[2] == \
        pytest.approx(3.0, rel=1e-12)
